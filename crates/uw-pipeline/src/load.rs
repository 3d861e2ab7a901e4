//! The load stage: decoding a stereo pair (and optional target masks) from PNG files or bytes,
//! with errors that name the input and the fix, and a bound on the decoded size.

use crate::reconstruct::StereoInput;
use image::{DynamicImage, GrayImage, ImageReader, Limits, RgbImage};
use std::io::Cursor;
use std::path::Path;
use uw_core::error::{Error, Result};

/// Largest image side accepted (pixels): more than any stereo camera we know of, small enough
/// that a hostile header cannot make us allocate gigabytes.
pub const MAX_IMAGE_SIDE: u32 = 16384;

/// Largest decoded image (bytes) accepted: 16384 x 16384 x 3 channels x 16 bit would be 1.5 GiB;
/// 512 MiB is plenty for two-camera rigs.
pub const MAX_DECODED_BYTES: u64 = 512 << 20;

fn limits() -> Limits {
    let mut l = Limits::default();
    l.max_image_width = Some(MAX_IMAGE_SIDE);
    l.max_image_height = Some(MAX_IMAGE_SIDE);
    l.max_alloc = Some(MAX_DECODED_BYTES);
    l
}

/// Decodes an image from bytes (`what` names it in errors: a file name, `"left image"`).
pub fn decode_image(bytes: &[u8], what: &str) -> Result<DynamicImage> {
    let mut reader = ImageReader::new(Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|source| Error::Io { path: what.into(), source })?;
    reader.limits(limits());
    reader.decode().map_err(|source| Error::Image { path: what.into(), source })
}

/// Reads and decodes an image file, bounded as [`decode_image`].
pub fn read_image(path: &Path) -> Result<DynamicImage> {
    let bytes = std::fs::read(path).map_err(|source| Error::Io { path: path.into(), source })?;
    decode_image(&bytes, &path.display().to_string())
}

/// Reads a colour image (grey or 16-bit files are converted).
pub fn read_rgb(path: &Path) -> Result<RgbImage> {
    Ok(read_image(path)?.to_rgb8())
}

/// Reads a grey image (a mask: non-zero = target).
pub fn read_grey(path: &Path) -> Result<GrayImage> {
    Ok(read_image(path)?.to_luma8())
}

/// Reads a raw stereo pair and optional raw target masks from files.
pub fn load_pair(left: &Path, right: &Path, left_mask: Option<&Path>, right_mask: Option<&Path>) -> Result<StereoInput> {
    Ok(StereoInput {
        left: read_rgb(left)?,
        right: read_rgb(right)?,
        left_mask: left_mask.map(read_grey).transpose()?,
        right_mask: right_mask.map(read_grey).transpose()?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A valid PNG decodes to its pixels; garbage and a header claiming 100000 x 100000 pixels
    /// are errors naming the input, without allocating the claimed size.
    #[test]
    fn decoding_is_bounded_and_errors_name_the_input() {
        let img = RgbImage::from_fn(7, 5, |x, y| image::Rgb([x as u8, y as u8, 9]));
        let mut png = Vec::new();
        img.write_to(&mut Cursor::new(&mut png), image::ImageFormat::Png).unwrap();
        assert_eq!(decode_image(&png, "a.png").unwrap().to_rgb8(), img);
        let e = decode_image(b"not an image", "left image").unwrap_err().to_string();
        assert!(e.contains("left image"), "{e}");
        // A valid header (correct CRC) claiming 100000 x 100000 pixels: refused by the limits.
        let mut big = png.clone();
        big[16..20].copy_from_slice(&100_000u32.to_be_bytes());
        big[20..24].copy_from_slice(&100_000u32.to_be_bytes());
        let crc = crc32(&big[12..29]);
        big[29..33].copy_from_slice(&crc.to_be_bytes());
        let e = decode_image(&big, "big.png").unwrap_err().to_string();
        assert!(e.contains("big.png") && e.to_lowercase().contains("limit"), "{e}");
    }

    /// CRC-32 (IEEE) of a PNG chunk's type and data.
    fn crc32(bytes: &[u8]) -> u32 {
        let mut c = !0u32;
        for &b in bytes {
            c ^= b as u32;
            for _ in 0..8 {
                c = if c & 1 != 0 { 0xEDB8_8320 ^ (c >> 1) } else { c >> 1 };
            }
        }
        !c
    }
}

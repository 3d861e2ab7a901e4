//! The load stage: decoding a stereo pair (and optional target masks) from PNG files or bytes,
//! with errors that name the input and bounded memory ([`uw_core::image_io`]: a header claiming
//! an absurd size is refused before anything is allocated).

use crate::reconstruct::StereoInput;
use image::{DynamicImage, GrayImage, RgbImage};
use std::path::Path;
use uw_core::error::Result;
use uw_core::image_io::{PngLimits, decode_png, read_png};

/// Decodes a PNG from bytes (`what` names it in errors: a file name, `"left image"`).
pub fn decode_image(bytes: &[u8], what: &str) -> Result<DynamicImage> {
    decode_png(bytes, Path::new(what), &PngLimits::default())
}

/// Reads and decodes a PNG file, bounded as [`decode_image`].
pub fn read_image(path: &Path) -> Result<DynamicImage> {
    read_png(path, &PngLimits::default())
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
pub fn load_pair(
    left: &Path,
    right: &Path,
    left_mask: Option<&Path>,
    right_mask: Option<&Path>,
) -> Result<StereoInput> {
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
    use std::io::Cursor;

    /// A valid PNG decodes to its pixels; garbage is an error naming the input.
    #[test]
    fn decodes_png_and_names_bad_input() {
        let img = RgbImage::from_fn(7, 5, |x, y| image::Rgb([x as u8, y as u8, 9]));
        let mut png = Vec::new();
        img.write_to(&mut Cursor::new(&mut png), image::ImageFormat::Png).unwrap();
        assert_eq!(decode_image(&png, "a.png").unwrap().to_rgb8(), img);
        let e = decode_image(b"not an image", "left image").unwrap_err().to_string();
        assert!(e.contains("left image") && e.contains("PNG"), "{e}");
    }
}

//! Decoding PNG images (the only codec the workspace builds) with bounded memory.
//!
//! A PNG's header states its size, and a few hundred bytes can claim 100000 × 100000 pixels.
//! [`decode_png`] and [`read_png`] read that header first and refuse a size above their
//! [`PngLimits`] before the decoder allocates anything; the decoder then runs under the same
//! limits (`image::Limits`) as a second guard. Errors name the file and say how to proceed.

use crate::error::{Error, Result};
use image::DynamicImage;
use image::codecs::png::PngDecoder;
use std::io::{BufRead, Read, Seek, SeekFrom};
use std::path::Path;

/// The eight bytes every PNG file starts with.
const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n'];

/// Default of [`PngLimits::max_side_px`]: the largest camera side a rig accepts.
pub const MAX_PNG_SIDE: u32 = 65_536;

/// Default of [`PngLimits::max_decoded_bytes`]: 512 MiB, the `image` crate's own default
/// allocation limit (so callers moving from `image::open` to [`read_png`] refuse no image that
/// `image::open` accepted). A 16-bit RGB image of 100 megapixels takes 600 MB.
pub const MAX_PNG_DECODED_BYTES: u64 = 512 << 20;

/// What a PNG may claim before it is refused unread.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PngLimits {
    /// Largest width and height, pixels.
    pub max_side_px: u32,
    /// Largest decoded size, bytes (width × height × channels × bytes per sample, counting a
    /// palette image as RGBA).
    pub max_decoded_bytes: u64,
}

impl Default for PngLimits {
    fn default() -> Self {
        PngLimits { max_side_px: MAX_PNG_SIDE, max_decoded_bytes: MAX_PNG_DECODED_BYTES }
    }
}

/// Size and format a PNG header claims ([`png_header`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PngHeader {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Channels after decoding (1 grey, 2 grey + alpha, 3 RGB, 4 RGBA; a palette image counts
    /// as 4).
    pub channels: u8,
    /// Bytes per sample after decoding (1, or 2 for 16-bit images).
    pub sample_bytes: u8,
    /// Upper bound of the decoded size in bytes (u128: `u32 × u32 × 8` overflows u64).
    pub decoded_bytes: u128,
}

/// The bytes [`png_header`] needs: the signature (8) and the `IHDR` chunk's length, type and
/// first 10 data bytes (18).
pub const PNG_HEADER_BYTES: usize = 26;

/// What the first [`PNG_HEADER_BYTES`] bytes of a PNG claim, without decoding anything: `None`
/// where they are not a PNG signature followed by a valid `IHDR` (too short, another chunk
/// first, an unknown colour type). A caller receiving a PNG piece by piece can refuse a size it
/// does not want before the rest has arrived.
pub fn png_header(head: &[u8]) -> Option<PngHeader> {
    if head.len() < PNG_HEADER_BYTES || head[..8] != PNG_SIGNATURE || &head[12..16] != b"IHDR" {
        return None;
    }
    let be = |i: usize| u32::from_be_bytes([head[i], head[i + 1], head[i + 2], head[i + 3]]);
    let (width, height, depth, colour) = (be(16), be(20), head[24], head[25]);
    let channels: u8 = match colour {
        0 => 1,
        2 => 3,
        3 => 4, // palette, expanded to RGB or RGBA
        4 => 2,
        6 => 4,
        _ => return None,
    };
    let sample_bytes: u8 = if depth == 16 { 2 } else { 1 };
    Some(PngHeader {
        width,
        height,
        channels,
        sample_bytes,
        decoded_bytes: width as u128 * height as u128 * channels as u128 * sample_bytes as u128,
    })
}

/// Checks the signature and reads the `IHDR` chunk from the first 26 bytes. `None` where the
/// bytes are too short or not a valid IHDR (the decoder then reports the precise problem).
fn parse_header(head: &[u8], name: &Path) -> Result<Option<PngHeader>> {
    if head.len() < PNG_SIGNATURE.len() || head[..8] != PNG_SIGNATURE {
        return Err(Error::Format {
            path: name.into(),
            reason: "not a PNG file (it lacks the PNG signature); uw reads PNG images only: convert it to PNG".into(),
        });
    }
    Ok(png_header(head))
}

fn check(header: &PngHeader, limits: &PngLimits, name: &Path) -> Result<()> {
    let PngHeader { width: w, height: h, decoded_bytes, .. } = *header;
    if w > limits.max_side_px
        || h > limits.max_side_px
        || decoded_bytes > limits.max_decoded_bytes as u128
    {
        return Err(Error::Format {
            path: name.into(),
            reason: format!(
                "the PNG header claims {w}x{h} pixels ({} MiB decoded), above the limit of {} px per side and {} MiB; \
                 the file is corrupt or not a camera image (to decode it anyway, raise PngLimits)",
                decoded_bytes >> 20,
                limits.max_side_px,
                limits.max_decoded_bytes >> 20
            ),
        });
    }
    Ok(())
}

fn decode_from<R: BufRead + Seek>(
    mut r: R,
    name: &Path,
    limits: &PngLimits,
) -> Result<DynamicImage> {
    let io = |source| Error::Io { path: name.into(), source };
    let mut head = Vec::with_capacity(26);
    r.by_ref().take(26).read_to_end(&mut head).map_err(io)?;
    r.seek(SeekFrom::Start(0)).map_err(io)?;
    if let Some(header) = parse_header(&head, name)? {
        check(&header, limits, name)?;
    }
    let image_err = |source| Error::Image { path: name.into(), source };
    let mut decoder_limits = image::Limits::default();
    decoder_limits.max_image_width = Some(limits.max_side_px);
    decoder_limits.max_image_height = Some(limits.max_side_px);
    // Room for the decoder's own buffers on top of the image.
    decoder_limits.max_alloc = Some(limits.max_decoded_bytes.saturating_add(64 << 20));
    let decoder = PngDecoder::with_limits(r, decoder_limits).map_err(image_err)?;
    DynamicImage::from_decoder(decoder).map_err(image_err)
}

/// Decodes PNG bytes; `name` labels the input in errors.
///
/// # Limits
///
/// An image whose header claims more than `limits` (by default [`MAX_PNG_SIDE`] pixels per side
/// and [`MAX_PNG_DECODED_BYTES`] decoded) is refused before anything is allocated for it; the
/// decoder itself runs under the same limits. Other damage (bad CRC, truncation, bad
/// compressed data) gives an [`Error::Image`] naming `name`; nothing panics.
pub fn decode_png(bytes: &[u8], name: &Path, limits: &PngLimits) -> Result<DynamicImage> {
    decode_from(std::io::Cursor::new(bytes), name, limits)
}

/// Reads a PNG file, streaming (the file is not read into memory first), under `limits` as in
/// [`decode_png`].
pub fn read_png(path: impl AsRef<Path>, limits: &PngLimits) -> Result<DynamicImage> {
    let path = path.as_ref();
    let file =
        std::fs::File::open(path).map_err(|source| Error::Io { path: path.into(), source })?;
    decode_from(std::io::BufReader::new(file), path, limits)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn png(img: &DynamicImage) -> Vec<u8> {
        let mut out = std::io::Cursor::new(Vec::new());
        img.write_to(&mut out, image::ImageFormat::Png).unwrap();
        out.into_inner()
    }

    /// Valid images decode to exactly what `image` itself decodes, for grey, RGB and 16-bit.
    #[test]
    fn valid_images_decode_as_image_does() {
        let grey = DynamicImage::ImageLuma8(image::GrayImage::from_fn(7, 5, |x, y| {
            image::Luma([(x * 30 + y) as u8])
        }));
        let rgb = DynamicImage::ImageRgb8(image::RgbImage::from_fn(4, 3, |x, y| {
            image::Rgb([x as u8, y as u8, 9])
        }));
        let g16 = DynamicImage::ImageLuma16(image::ImageBuffer::from_fn(3, 3, |x, y| {
            image::Luma([(x * 9000 + y) as u16])
        }));
        for img in [grey, rgb, g16] {
            let bytes = png(&img);
            let ours = decode_png(&bytes, Path::new("m.png"), &PngLimits::default()).unwrap();
            assert_eq!(ours, image::load_from_memory(&bytes).unwrap());
            assert_eq!(ours, img);
        }
    }

    /// The header's claimed size is checked against the limits: a 7x5 image passes a 7-px
    /// side limit, fails a 6-px one, and fails a 34-byte decoded-size limit (7·5 = 35 bytes).
    #[test]
    fn limits_apply_to_the_claimed_size() {
        let bytes = png(&DynamicImage::ImageLuma8(image::GrayImage::new(7, 5)));
        let p = Path::new("small.png");
        assert!(
            decode_png(&bytes, p, &PngLimits { max_side_px: 7, max_decoded_bytes: 35 }).is_ok()
        );
        for limits in [
            PngLimits { max_side_px: 6, ..Default::default() },
            PngLimits { max_decoded_bytes: 34, ..Default::default() },
        ] {
            let e = decode_png(&bytes, p, &limits).unwrap_err().to_string();
            assert!(e.contains("small.png") && e.contains("7x5") && e.contains("PngLimits"), "{e}");
        }
    }
}

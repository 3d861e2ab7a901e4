//! Portable Float Map (PFM) images, the format of Middlebury ground-truth disparities.
//!
//! Layout: a header `Pf` (one channel) or `PF` (three), then `width height`, then a scale whose
//! sign gives the byte order (negative: little-endian), each on its own line, then raw `f32`
//! samples with the **bottom** row first. Invalid disparities are stored as `inf`.

use crate::error::{Error, Result};
use image::{ImageBuffer, Luma};
use std::io::Write;
use std::path::Path;

/// A single-channel `f32` image (disparity, depth, confidence).
pub type FloatImage = ImageBuffer<Luma<f32>, Vec<f32>>;

/// Largest width or height [`decode_pfm`] accepts, to refuse absurd headers before allocating.
pub const PFM_MAX_SIDE: usize = 1 << 16;

/// Encodes a single-channel float image as little-endian PFM.
pub fn encode_pfm(img: &FloatImage) -> Vec<u8> {
    let (w, h) = img.dimensions();
    let mut out = format!("Pf\n{w} {h}\n-1.0\n").into_bytes();
    out.reserve(w as usize * h as usize * 4);
    for y in (0..h).rev() {
        for x in 0..w {
            out.extend_from_slice(&img.get_pixel(x, y).0[0].to_le_bytes());
        }
    }
    out
}

/// Decodes a PFM file's bytes; three-channel files are refused (we only store scalar maps).
/// `name` labels the input in errors.
///
/// # Limits
///
/// Width and height must be integers in `1..=`[`PFM_MAX_SIDE`]; the scale a finite, non-zero
/// number. The image is allocated only after the data are known to hold all `width·height·4`
/// bytes, so the decoded image is never larger than the input (bytes after the samples are
/// ignored). Broken input gives an [`Error::Format`] naming `name` and the field, never a panic.
pub fn decode_pfm(bytes: &[u8], name: &Path) -> Result<FloatImage> {
    let bad = |reason: String| Error::Format { path: name.into(), reason };
    let mut pos = 0;
    let mut token = || -> Option<&[u8]> {
        while pos < bytes.len() && bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        let start = pos;
        while pos < bytes.len() && !bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        (pos > start).then(|| &bytes[start..pos])
    };
    let magic = token().ok_or_else(|| bad("empty file, expected a PFM header".into()))?;
    match magic {
        b"Pf" => {}
        b"PF" => return Err(bad("three-channel PFM; expected a single-channel map (Pf)".into())),
        _ => {
            return Err(bad(format!(
                "not a PFM file (header {:?})",
                String::from_utf8_lossy(magic)
            )));
        }
    }
    let mut num = |what: &str| -> Result<String> {
        let t = token().ok_or_else(|| bad(format!("truncated header: missing {what}")))?;
        Ok(String::from_utf8_lossy(t).into_owned())
    };
    let w_s = num("width")?;
    let h_s = num("height")?;
    let scale_s = num("scale")?;
    let parse_side = |s: &str, what: &str| -> Result<usize> {
        let v: usize =
            s.parse().map_err(|_| bad(format!("{what} {s:?} is not a positive integer")))?;
        if v == 0 || v > PFM_MAX_SIDE {
            return Err(bad(format!("{what} {v} is outside 1..={PFM_MAX_SIDE}")));
        }
        Ok(v)
    };
    let w = parse_side(&w_s, "width")?;
    let h = parse_side(&h_s, "height")?;
    let scale: f64 =
        scale_s.parse().map_err(|_| bad(format!("scale {scale_s:?} is not a number")))?;
    if scale == 0.0 || !scale.is_finite() {
        return Err(bad(format!(
            "scale {scale} must be a non-zero number (its sign gives the byte order)"
        )));
    }
    // Exactly one whitespace byte separates the header from the data.
    let data = &bytes[(pos + 1).min(bytes.len())..];
    // Cannot overflow on 64-bit targets (2^34 at most), but is checked for 32-bit ones.
    let need = w.checked_mul(h).and_then(|n| n.checked_mul(4)).ok_or_else(|| {
        bad(format!("{w}x{h} samples do not fit in memory on this machine; is the header corrupt?"))
    })?;
    if data.len() < need {
        return Err(bad(format!(
            "truncated data: {w}x{h} needs {need} bytes, found {}",
            data.len()
        )));
    }
    let little = scale < 0.0;
    let mut img = FloatImage::new(w as u32, h as u32);
    for (i, chunk) in data[..need].chunks_exact(4).enumerate() {
        let b = [chunk[0], chunk[1], chunk[2], chunk[3]];
        let v = if little { f32::from_le_bytes(b) } else { f32::from_be_bytes(b) };
        let (x, row_from_bottom) = (i % w, i / w);
        img.put_pixel(x as u32, (h - 1 - row_from_bottom) as u32, Luma([v]));
    }
    Ok(img)
}

/// Writes a PFM file.
pub fn write_pfm(path: impl AsRef<Path>, img: &FloatImage) -> Result<()> {
    let path = path.as_ref();
    let io = |source| Error::Io { path: path.into(), source };
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).map_err(io)?);
    f.write_all(&encode_pfm(img)).map_err(io)?;
    f.flush().map_err(io)
}

/// Reads a PFM file.
pub fn read_pfm(path: impl AsRef<Path>) -> Result<FloatImage> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|source| Error::Io { path: path.into(), source })?;
    decode_pfm(&bytes, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_keeps_every_value_including_inf_and_orientation() {
        let mut img = FloatImage::new(5, 3);
        for (x, y, p) in img.enumerate_pixels_mut() {
            p.0[0] = x as f32 * 10.0 + y as f32 + 0.25;
        }
        img.put_pixel(4, 2, Luma([f32::INFINITY]));
        let back = decode_pfm(&encode_pfm(&img), Path::new("mem.pfm")).unwrap();
        assert_eq!(back.as_raw(), img.as_raw());
        // The first data row in the file is the bottom image row.
        let bytes = encode_pfm(&img);
        let header = b"Pf\n5 3\n-1.0\n".len();
        let first = f32::from_le_bytes(bytes[header..header + 4].try_into().unwrap());
        assert_eq!(first, img.get_pixel(0, 2).0[0]);
    }

    #[test]
    fn big_endian_files_are_read() {
        let mut bytes = b"Pf\n2 1\n1.0\n".to_vec();
        bytes.extend_from_slice(&1.5f32.to_be_bytes());
        bytes.extend_from_slice(&(-2.0f32).to_be_bytes());
        let img = decode_pfm(&bytes, Path::new("be.pfm")).unwrap();
        assert_eq!(img.as_raw(), &vec![1.5, -2.0]);
    }

    #[test]
    fn broken_files_give_errors_naming_the_file_and_the_problem() {
        let p = Path::new("gt.pfm");
        let cases: [(&[u8], &str); 6] = [
            (b"", "empty"),
            (b"P6\n1 1\n255\n", "not a PFM"),
            (b"PF\n1 1\n-1\n", "three-channel"),
            (b"Pf\n0 1\n-1\n", "width 0"),
            (b"Pf\n99999999 1\n-1\n", "outside"),
            (b"Pf\n4 4\n-1\n\0\0\0\0", "truncated data"),
        ];
        for (bytes, want) in cases {
            let e = decode_pfm(bytes, p).unwrap_err().to_string();
            assert!(e.contains("gt.pfm") && e.contains(want), "{e:?} should mention {want:?}");
        }
    }
}

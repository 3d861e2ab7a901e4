//! Frame pairs pushed over HTTP: the body of `POST /v1/pairs`, checked and decoded.
//!
//! The body is `multipart/form-data` with the parts
//!
//! - `left`, `right`: the two images, PNG files, or raw pixels when `encoding` is given;
//! - `left_stamp_ns`, `right_stamp_ns`: capture stamps, ns since the epoch (also accepted as
//!   query parameters);
//! - optional `left_mask`, `right_mask`: target masks (PNG, non-zero = target);
//! - for raw frames: `encoding` (`rgb8`, `bgr8`, `mono8`, ...), `width`, `height`.
//!
//! ```sh
//! curl -F left=@left.png -F right=@right.png -F left_stamp_ns=1767225600000000000 \
//!      -F right_stamp_ns=1767225600000400000 http://127.0.0.1:8080/v1/pairs
//! ```
//!
//! Everything is checked before a pair is accepted: each failure is an [`IngestError`] with a
//! 4xx status, a label (for `/metrics`) and a message that names the part and the fix.

use crate::http::{Head, HttpLimits, multipart_boundary, parse_multipart};
use crate::msgs::{Decoded, ImageLimits, RawLayout, decode_png, decode_raw};
use image::{GrayImage, RgbImage};

/// A request refused, with the status to answer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IngestError {
    /// HTTP status (4xx).
    pub status: u16,
    /// Short label for metrics (`not_png`, `size_mismatch`, ...).
    pub label: &'static str,
    /// What is wrong and how to fix it.
    pub message: String,
}

impl IngestError {
    fn new(status: u16, label: &'static str, message: impl Into<String>) -> Self {
        IngestError { status, label, message: message.into() }
    }
}

impl std::fmt::Display for IngestError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} ({})", self.message, self.status)
    }
}

impl std::error::Error for IngestError {}

/// A checked, decoded pair.
#[derive(Debug, Clone, PartialEq)]
pub struct PushedPair {
    /// Left stamp, ns.
    pub left_ns: u64,
    /// Right stamp, ns.
    pub right_ns: u64,
    /// Left image.
    pub left: RgbImage,
    /// Right image.
    pub right: RgbImage,
    /// Left target mask.
    pub left_mask: Option<GrayImage>,
    /// Right target mask.
    pub right_mask: Option<GrayImage>,
}

/// What a pair must satisfy besides being well-formed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct IngestRules {
    /// Image size limits.
    pub limits: ImageLimits,
    /// Multipart limits.
    pub http: HttpLimits,
    /// Largest left/right stamp difference, ns.
    pub tolerance_ns: u64,
    /// The image size the rig is calibrated for (`None`: any).
    pub size: Option<(u32, u32)>,
}

impl Default for IngestRules {
    fn default() -> Self {
        IngestRules {
            limits: ImageLimits::default(),
            http: HttpLimits::default(),
            tolerance_ns: 10_000_000,
            size: None,
        }
    }
}

fn field_text<'a>(body: &'a [u8], part: &crate::http::Part) -> Option<&'a str> {
    std::str::from_utf8(&body[part.range.clone()]).ok().map(str::trim)
}

/// Checks and decodes the body of a `POST /v1/pairs` (see the module documentation).
pub fn parse_pair(
    head: &Head,
    body: &[u8],
    rules: &IngestRules,
) -> Result<PushedPair, IngestError> {
    let ct = head.header("content-type").ok_or_else(|| {
        IngestError::new(415, "bad_content_type", "no Content-Type: send multipart/form-data with parts left, right, left_stamp_ns, right_stamp_ns")
    })?;
    let boundary = multipart_boundary(ct)
        .map_err(|e| IngestError::new(415, "bad_content_type", e.to_string()))?;
    let parts = parse_multipart(body, &boundary, &rules.http)
        .map_err(|e| IngestError::new(400, "bad_multipart", e.to_string()))?;
    let part = |name: &str| parts.iter().find(|p| p.name == name);
    let text = |name: &str| {
        part(name)
            .and_then(|p| field_text(body, p))
            .map(str::to_string)
            .or_else(|| head.query(name).map(str::to_string))
    };
    let stamp = |name: &str| -> Result<u64, IngestError> {
        let t = text(name).ok_or_else(|| {
            IngestError::new(400, "missing_timestamp", format!("missing {name}: give left_stamp_ns and right_stamp_ns (capture time, ns since the epoch) as form fields or query parameters"))
        })?;
        t.parse::<u64>().map_err(|_| {
            IngestError::new(
                400,
                "missing_timestamp",
                format!(
                    "{name} = {:?} is not a whole number of nanoseconds",
                    t.chars().take(32).collect::<String>()
                ),
            )
        })
    };
    let (left_ns, right_ns) = (stamp("left_stamp_ns")?, stamp("right_stamp_ns")?);
    if left_ns.abs_diff(right_ns) > rules.tolerance_ns {
        return Err(IngestError::new(
            400,
            "stamp_mismatch",
            format!(
                "left and right stamps differ by {:.3} ms, more than the pairing tolerance of {:.3} ms: these are not one stereo pair",
                left_ns.abs_diff(right_ns) as f64 / 1e6,
                rules.tolerance_ns as f64 / 1e6
            ),
        ));
    }
    let raw = match text("encoding") {
        Some(enc) => {
            let shown = enc.clone();
            let dim = |n: &str| -> Result<u32, IngestError> {
                text(n).and_then(|t| t.parse().ok()).ok_or_else(|| {
                    IngestError::new(
                        400,
                        "bad_raw_frame",
                        format!("a raw frame ({shown}) needs a whole-number {n} field"),
                    )
                })
            };
            Some((enc, dim("width")?, dim("height")?))
        }
        None => None,
    };
    let image = |name: &str| -> Result<Decoded, IngestError> {
        let p = part(name).ok_or_else(|| {
            IngestError::new(
                400,
                "missing_image",
                format!(
                    "no `{name}` part: send both images (-F left=@left.png -F right=@right.png)"
                ),
            )
        })?;
        let bytes = &body[p.range.clone()];
        let what = format!("{name} image");
        let classify = |e: crate::error::CaptureError| {
            let msg = e.to_string();
            let label = if msg.contains("above the limit")
                || msg.contains("larger than")
                || msg.contains("exceeds")
            {
                "absurd_size"
            } else {
                "bad_image"
            };
            IngestError::new(if label == "absurd_size" { 413 } else { 400 }, label, msg)
        };
        match &raw {
            Some((enc, w, h)) if !name.ends_with("mask") => {
                let bpp_step = |enc: &str| match enc {
                    "rgb8" | "bgr8" => 3,
                    "rgba8" | "bgra8" => 4,
                    "mono16" => 2,
                    _ => 1,
                };
                let step = w.saturating_mul(bpp_step(enc.as_str()));
                decode_raw(
                    &RawLayout { width: *w, height: *h, encoding: enc, step, big_endian: false },
                    bytes,
                    &rules.limits,
                    &what,
                )
                .map_err(classify)
            }
            _ => {
                if !bytes.starts_with(&[0x89, b'P', b'N', b'G']) {
                    return Err(IngestError::new(
                        400,
                        "not_png",
                        format!(
                            "{what}: not a PNG (it lacks the PNG signature); send PNG images, or raw frames with encoding, width and height fields"
                        ),
                    ));
                }
                decode_png(bytes, &rules.limits, &what).map_err(classify)
            }
        }
    };
    let to_rgb = |d: Decoded, n: &str| {
        d.into_rgb(n).map_err(|e| IngestError::new(400, "bad_image", e.to_string()))
    };
    let left = to_rgb(image("left")?, "left image")?;
    let right = to_rgb(image("right")?, "right image")?;
    if left.dimensions() != right.dimensions() {
        return Err(IngestError::new(
            400,
            "size_mismatch",
            format!(
                "the left image is {}x{} but the right one is {}x{}; send the two images of one stereo pair",
                left.width(),
                left.height(),
                right.width(),
                right.height()
            ),
        ));
    }
    if let Some((w, h)) = rules.size
        && left.dimensions() != (w, h)
    {
        return Err(IngestError::new(
            400,
            "size_mismatch",
            format!(
                "the images are {}x{} but the rig is calibrated for {w}x{h}; send images of this rig's cameras",
                left.width(),
                left.height()
            ),
        ));
    }
    let mask = |name: &str| -> Result<Option<GrayImage>, IngestError> {
        if part(name).is_none() {
            return Ok(None);
        }
        let m = image(name)?
            .into_grey(name)
            .map_err(|e| IngestError::new(400, "bad_image", e.to_string()))?;
        if m.dimensions() != left.dimensions() {
            return Err(IngestError::new(
                400,
                "size_mismatch",
                format!(
                    "{name} is {}x{} but the images are {}x{}",
                    m.width(),
                    m.height(),
                    left.width(),
                    left.height()
                ),
            ));
        }
        Ok(Some(m))
    };
    Ok(PushedPair {
        left_ns,
        right_ns,
        left_mask: mask("left_mask")?,
        right_mask: mask("right_mask")?,
        left,
        right,
    })
}

/// Builds a `multipart/form-data` body (what a client sends): `(content type, body)`.
pub fn multipart_body(fields: &[(&str, Option<&str>, &[u8])]) -> (String, Vec<u8>) {
    let boundary = "uw-pair-7d1f0c2b9a";
    let mut body = Vec::new();
    for (name, filename, data) in fields {
        body.extend_from_slice(
            format!("--{boundary}\r\nContent-Disposition: form-data; name=\"{name}\"").as_bytes(),
        );
        if let Some(f) = filename {
            body.extend_from_slice(
                format!("; filename=\"{f}\"\r\nContent-Type: application/octet-stream").as_bytes(),
            );
        }
        body.extend_from_slice(b"\r\n\r\n");
        body.extend_from_slice(data);
        body.extend_from_slice(b"\r\n");
    }
    body.extend_from_slice(format!("--{boundary}--\r\n").as_bytes());
    (format!("multipart/form-data; boundary={boundary}"), body)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::http::parse_head;

    fn png(w: u32, h: u32) -> Vec<u8> {
        let img = RgbImage::from_fn(w, h, |x, y| image::Rgb([x as u8, y as u8, 3]));
        let mut b = Vec::new();
        img.write_to(&mut std::io::Cursor::new(&mut b), image::ImageFormat::Png).unwrap();
        b
    }

    fn post(fields: &[(&str, Option<&str>, &[u8])]) -> Result<PushedPair, IngestError> {
        let (ct, body) = multipart_body(fields);
        let head = parse_head(
            format!(
                "POST /v1/pairs HTTP/1.1\r\nContent-Type: {ct}\r\nContent-Length: {}\r\n\r\n",
                body.len()
            )
            .as_bytes(),
            &HttpLimits::default(),
        )
        .unwrap();
        parse_pair(&head, &body, &IngestRules::default())
    }

    /// A good pair decodes; every kind of bad pair is refused with its label and a message
    /// naming the fix.
    #[test]
    fn pairs_are_checked() {
        let (l, r) = (png(8, 6), png(8, 6));
        let ok = post(&[
            ("left", Some("l.png"), &l),
            ("right", Some("r.png"), &r),
            ("left_stamp_ns", None, b"100"),
            ("right_stamp_ns", None, b"200"),
        ])
        .unwrap();
        assert_eq!((ok.left.dimensions(), ok.left_ns, ok.right_ns), ((8, 6), 100, 200));
        let e = |f: &[(&str, Option<&str>, &[u8])]| post(f).unwrap_err();
        assert_eq!(e(&[("left", None, &l), ("right", None, &r)]).label, "missing_timestamp");
        assert_eq!(
            e(&[
                ("left", None, b"GIF89a"),
                ("right", None, &r),
                ("left_stamp_ns", None, b"1"),
                ("right_stamp_ns", None, b"1")
            ])
            .label,
            "not_png"
        );
        let small = png(4, 6);
        let m = e(&[
            ("left", None, &l),
            ("right", None, &small),
            ("left_stamp_ns", None, b"1"),
            ("right_stamp_ns", None, b"1"),
        ]);
        assert_eq!(m.label, "size_mismatch");
        assert!(m.message.contains("8x6") && m.message.contains("4x6"), "{}", m.message);
        let far = e(&[
            ("left", None, &l),
            ("right", None, &r),
            ("left_stamp_ns", None, b"1"),
            ("right_stamp_ns", None, b"900000000"),
        ]);
        assert_eq!(far.label, "stamp_mismatch");
        // A PNG header claiming 100000 x 100000 pixels.
        let mut huge = l.clone();
        huge[16..20].copy_from_slice(&100_000u32.to_be_bytes());
        huge[20..24].copy_from_slice(&100_000u32.to_be_bytes());
        let a = e(&[
            ("left", None, &huge),
            ("right", None, &r),
            ("left_stamp_ns", None, b"1"),
            ("right_stamp_ns", None, b"1"),
        ]);
        assert_eq!((a.label, a.status), ("absurd_size", 413), "{}", a.message);
        // Raw frames need their size.
        let raw = vec![0u8; 8 * 6 * 3];
        let ok = post(&[
            ("left", None, &raw),
            ("right", None, &raw),
            ("encoding", None, b"rgb8"),
            ("width", None, b"8"),
            ("height", None, b"6"),
            ("left_stamp_ns", None, b"1"),
            ("right_stamp_ns", None, b"1"),
        ])
        .unwrap();
        assert_eq!(ok.right.dimensions(), (8, 6));
        assert_eq!(
            e(&[
                ("left", None, &raw),
                ("right", None, &raw),
                ("encoding", None, b"rgb8"),
                ("left_stamp_ns", None, b"1"),
                ("right_stamp_ns", None, b"1")
            ])
            .label,
            "bad_raw_frame"
        );
    }
}

//! Frame pairs pushed over HTTP: the `multipart/form-data` body of `POST /v1/pairs`, checked
//! while it arrives and decoded within a memory budget.
//!
//! The body has the parts
//!
//! - `left`, `right`: the two images, PNG files, or raw pixels when `encoding` is given;
//! - `left_stamp_ns`, `right_stamp_ns`: capture stamps, ns since the epoch (also accepted as
//!   query parameters);
//! - optional `left_mask`, `right_mask`: target masks (PNG, non-zero = target);
//! - for raw frames: `encoding` (`rgb8`, `bgr8`, `mono8`, ...), `width`, `height`.
//!
//! Other parts are read and dropped.
//!
//! ```sh
//! curl -F left=@left.png -F right=@right.png -F left_stamp_ns=1767225600000000000 \
//!      -F right_stamp_ns=1767225600000400000 http://127.0.0.1:8080/v1/pairs
//! ```
//!
//! # What is checked, and when
//!
//! [`read_form`] splits the body into parts (`multer`) and feeds them to a [`FormReader`]
//! (sans-io: bytes in, a checked [`Form`] out). While a part arrives:
//!
//! - a PNG's header (its first [`PNG_HEADER_BYTES`] bytes) is compared with the rig's image size
//!   and the absolute [`ImageLimits`]: a file that claims 16000 x 16000 pixels is refused after
//!   26 bytes, before anything is decoded or the rest of the body is read;
//! - an image part may not be larger than the most an image of the rig's size can take
//!   ([`IngestRules::max_image_part_bytes`]), a text field not larger than 64 bytes, the whole
//!   body not larger than [`IngestRules::max_body_bytes`].
//!
//! Once the body is complete, [`FormReader::finish`] checks stamps, raw-frame fields and sizes
//! and returns a [`Form`] whose [`Form::decoded_bytes`] is what decoding it will allocate, so
//! that a server can reserve that much of a budget before it calls [`Form::decode`].
//!
//! Every failure is an [`IngestError`]: a [`Refusal`] (which alone decides the 4xx status, the
//! label for `/metrics` and whether the connection is closed) and a message that names the part
//! and the fix; nothing panics on any input (fuzzed: `examples/fuzz.rs form`).

use crate::msgs::{ImageLimits, RawLayout, bytes_per_pixel, decode_raw};
use bytes::Bytes;
use image::{DynamicImage, GrayImage, RgbImage};
use std::path::Path;
use uw_core::image_io::{PNG_HEADER_BYTES, PngHeader, PngLimits, png_header};

/// Why a request was refused: its HTTP status, its `/metrics` label and whether the body itself
/// failed follow from the variant alone.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Refusal {
    /// The multipart body is broken (boundary, part headers, data outside a part).
    BadMultipart,
    /// A form field or query parameter that is not one of the accepted ones, or given twice.
    BadField,
    /// The body is larger than the limit (`--max-body-mb`).
    TooLarge,
    /// A capture stamp (`left_stamp_ns`, `right_stamp_ns`) is missing or not a number.
    MissingTimestamp,
    /// The two stamps are too far apart to be one pair.
    StampMismatch,
    /// A raw frame's encoding, width or height is missing, unsupported or disagrees with its size.
    BadRawFrame,
    /// The left or right image is missing.
    MissingImage,
    /// The images disagree with each other or with the rig's calibrated size.
    SizeMismatch,
    /// A part is not a PNG (nor a raw frame).
    NotPng,
    /// An image's header declares a size beyond the decode limits.
    AbsurdSize,
    /// An image could not be decoded.
    BadImage,
    /// The request is malformed (a query that does not parse).
    Malformed,
    /// The Content-Type is missing or not `multipart/form-data` with a boundary.
    BadContentType,
    /// The body could not be read from the connection.
    Io,
    /// The body arrived slower than the minimum rate (`--min-body-rate-kib`).
    TooSlow,
}

impl Refusal {
    /// Every refusal, in declaration order.
    pub const ALL: [Refusal; 15] = [
        Refusal::BadMultipart,
        Refusal::BadField,
        Refusal::TooLarge,
        Refusal::MissingTimestamp,
        Refusal::StampMismatch,
        Refusal::BadRawFrame,
        Refusal::MissingImage,
        Refusal::SizeMismatch,
        Refusal::NotPng,
        Refusal::AbsurdSize,
        Refusal::BadImage,
        Refusal::Malformed,
        Refusal::BadContentType,
        Refusal::Io,
        Refusal::TooSlow,
    ];

    /// The HTTP status to answer (4xx).
    pub const fn status(self) -> u16 {
        match self {
            Refusal::BadMultipart => 400,
            Refusal::BadField => 400,
            Refusal::TooLarge => 413,
            Refusal::MissingTimestamp => 400,
            Refusal::StampMismatch => 400,
            Refusal::BadRawFrame => 400,
            Refusal::MissingImage => 400,
            Refusal::SizeMismatch => 400,
            Refusal::NotPng => 400,
            Refusal::AbsurdSize => 413,
            Refusal::BadImage => 400,
            Refusal::Malformed => 400,
            Refusal::BadContentType => 415,
            Refusal::Io => 400,
            Refusal::TooSlow => 408,
        }
    }

    /// The short label for metrics (`uw_bad_requests_total{reason=...}`).
    pub const fn label(self) -> &'static str {
        match self {
            Refusal::BadMultipart => "bad_multipart",
            Refusal::BadField => "bad_field",
            Refusal::TooLarge => "too_large",
            Refusal::MissingTimestamp => "missing_timestamp",
            Refusal::StampMismatch => "stamp_mismatch",
            Refusal::BadRawFrame => "bad_raw_frame",
            Refusal::MissingImage => "missing_image",
            Refusal::SizeMismatch => "size_mismatch",
            Refusal::NotPng => "not_png",
            Refusal::AbsurdSize => "absurd_size",
            Refusal::BadImage => "bad_image",
            Refusal::Malformed => "malformed",
            Refusal::BadContentType => "bad_content_type",
            Refusal::Io => "io",
            Refusal::TooSlow => "too_slow",
        }
    }

    /// Whether the body itself failed (too large, too slow, unreadable): nothing more can be
    /// read from the connection, so it is closed rather than drained.
    pub const fn body_failed(self) -> bool {
        matches!(self, Refusal::TooLarge | Refusal::TooSlow | Refusal::Io)
    }
}

/// A request refused: why (which decides the status) and what to fix.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IngestError {
    /// Why.
    pub kind: Refusal,
    /// What is wrong and how to fix it.
    pub message: String,
}

impl IngestError {
    /// An error of `kind` with its message.
    pub fn new(kind: Refusal, message: impl Into<String>) -> Self {
        IngestError { kind, message: message.into() }
    }

    /// The HTTP status to answer ([`Refusal::status`]).
    pub fn status(&self) -> u16 {
        self.kind.status()
    }

    /// The metrics label ([`Refusal::label`]).
    pub fn label(&self) -> &'static str {
        self.kind.label()
    }
}

impl std::fmt::Display for IngestError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} ({})", self.message, self.status())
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
    /// Absolute image size limits (whatever the rig).
    pub limits: ImageLimits,
    /// Largest left/right stamp difference, ns.
    pub tolerance_ns: u64,
    /// The image size the rig is calibrated for (`None`: any within `limits`).
    pub size: Option<(u32, u32)>,
    /// Largest body, bytes.
    pub max_body_bytes: u64,
    /// Most parts in a body.
    pub max_parts: usize,
}

impl Default for IngestRules {
    /// Default image limits, 10 ms tolerance, any size, 64 MiB, 16 parts.
    fn default() -> Self {
        IngestRules {
            limits: ImageLimits::default(),
            tolerance_ns: 10_000_000,
            size: None,
            max_body_bytes: 64 << 20,
            max_parts: 16,
        }
    }
}

impl IngestRules {
    /// The most one image part may take: a 16-bit RGBA PNG of the rig's size stored without
    /// compression (8 bytes a pixel, a filter byte a row, 1/256 for zlib and chunk framing, plus
    /// 64 KiB), which also covers every raw encoding (at most 4 bytes a pixel). Without a size,
    /// the body limit.
    pub fn max_image_part_bytes(&self) -> u64 {
        match self.size {
            Some((w, h)) => {
                let raw = 8 * w as u64 * h as u64 + h as u64;
                (raw + raw / 256 + (64 << 10)).min(self.max_body_bytes)
            }
            None => self.max_body_bytes,
        }
    }

    /// A body limit that fits two images and two masks of `size` at
    /// [`Self::max_image_part_bytes`] and the text fields.
    pub fn body_bytes_for(size: (u32, u32)) -> u64 {
        let r = IngestRules { size: Some(size), max_body_bytes: u64::MAX, ..Default::default() };
        4 * r.max_image_part_bytes() + (64 << 10)
    }
}

/// Most bytes of a text field (stamps, encoding, width, height).
const MAX_FIELD_BYTES: usize = 64;

/// The image parts, in the order of [`Form`]'s slots.
const IMAGE_PARTS: [&str; 4] = ["left", "right", "left_mask", "right_mask"];

/// The text parts.
const TEXT_PARTS: [&str; 5] = ["left_stamp_ns", "right_stamp_ns", "encoding", "width", "height"];

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Slot {
    Image(usize),
    Text(usize),
    Ignored,
}

/// The bytes of one image part and what its header said.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
struct ImagePart {
    bytes: Vec<u8>,
    header: Option<PngHeader>,
    /// The first bytes have been looked at (a PNG header checked, or known not to be one).
    looked: bool,
}

/// Collects the parts of one body and checks them as they arrive (see the module
/// documentation). Call [`Self::begin_part`], [`Self::part_data`] (any number of times) and
/// [`Self::end_part`] for each part, then [`Self::finish`].
#[derive(Debug)]
pub struct FormReader<'r> {
    rules: &'r IngestRules,
    images: [Option<ImagePart>; 4],
    texts: [Option<Vec<u8>>; 5],
    current: Option<Slot>,
    parts: usize,
}

fn what(slot: usize) -> String {
    match slot {
        0 => "left image".into(),
        1 => "right image".into(),
        s => IMAGE_PARTS[s].into(),
    }
}

impl<'r> FormReader<'r> {
    /// A reader for one body under `rules`.
    pub fn new(rules: &'r IngestRules) -> Self {
        FormReader {
            rules,
            images: Default::default(),
            texts: Default::default(),
            current: None,
            parts: 0,
        }
    }

    /// A part named `name` (its `Content-Disposition` name) starts.
    pub fn begin_part(&mut self, name: Option<&str>) -> Result<(), IngestError> {
        self.parts += 1;
        if self.parts > self.rules.max_parts {
            return Err(IngestError::new(
                Refusal::BadMultipart,
                format!(
                    "the body has more than {} parts; send left, right, their stamps and optional masks",
                    self.rules.max_parts
                ),
            ));
        }
        let name = name.ok_or_else(|| {
            IngestError::new(
                Refusal::BadMultipart,
                "a part has no name (Content-Disposition: form-data; name=\"left\")",
            )
        })?;
        let slot = if let Some(i) = IMAGE_PARTS.iter().position(|p| *p == name) {
            Slot::Image(i)
        } else if let Some(i) = TEXT_PARTS.iter().position(|p| *p == name) {
            Slot::Text(i)
        } else {
            Slot::Ignored
        };
        let dup = match slot {
            Slot::Image(i) => self.images[i].replace(ImagePart::default()).is_some(),
            Slot::Text(i) => self.texts[i].replace(Vec::new()).is_some(),
            Slot::Ignored => false,
        };
        if dup {
            return Err(IngestError::new(
                Refusal::BadMultipart,
                format!("the part `{name}` is given twice; send each part once"),
            ));
        }
        self.current = Some(slot);
        Ok(())
    }

    /// The next bytes of the current part.
    pub fn part_data(&mut self, chunk: &[u8]) -> Result<(), IngestError> {
        match self.current {
            None => Err(IngestError::new(Refusal::BadMultipart, "data outside a part")),
            Some(Slot::Ignored) => Ok(()),
            Some(Slot::Text(i)) => {
                let t = self.texts[i].get_or_insert_with(Vec::new);
                if t.len() + chunk.len() > MAX_FIELD_BYTES {
                    return Err(IngestError::new(
                        Refusal::BadField,
                        format!(
                            "the field `{}` is longer than {MAX_FIELD_BYTES} bytes; it is a number or an encoding name",
                            TEXT_PARTS[i]
                        ),
                    ));
                }
                t.extend_from_slice(chunk);
                Ok(())
            }
            Some(Slot::Image(i)) => {
                let limit = self.rules.max_image_part_bytes();
                let rules = self.rules;
                let part = self.images[i].get_or_insert_with(ImagePart::default);
                if (part.bytes.len() + chunk.len()) as u64 > limit {
                    let size = rules.size.map_or(String::new(), |(w, h)| {
                        format!(" (the most a {w}x{h} image of the rig can take)")
                    });
                    return Err(IngestError::new(
                        Refusal::TooLarge,
                        format!("the {} part is larger than {limit} bytes{size}", what(i)),
                    ));
                }
                part.bytes.extend_from_slice(chunk);
                if !part.looked {
                    look(i, part, rules)?;
                }
                Ok(())
            }
        }
    }

    /// The current part ended.
    pub fn end_part(&mut self) -> Result<(), IngestError> {
        self.current = None;
        Ok(())
    }

    /// The body is complete: checks stamps (from the fields or `query`), raw-frame fields and
    /// sizes, and returns the form ready to decode.
    pub fn finish(self, query: &[(String, String)]) -> Result<Form, IngestError> {
        let rules = *self.rules;
        let texts = self.texts;
        let text = |name: &str| -> Option<String> {
            let i = TEXT_PARTS.iter().position(|p| *p == name).expect("a text part");
            match &texts[i] {
                Some(b) => Some(String::from_utf8_lossy(b).trim().to_string()),
                None => query.iter().find(|(k, _)| k == name).map(|(_, v)| v.trim().to_string()),
            }
        };
        let stamp = |name: &str| -> Result<u64, IngestError> {
            let t = text(name).ok_or_else(|| {
                IngestError::new(Refusal::MissingTimestamp, format!("missing {name}: give left_stamp_ns and right_stamp_ns (capture time, ns since the epoch) as form fields or query parameters"))
            })?;
            t.parse::<u64>().map_err(|_| {
                IngestError::new(
                    Refusal::MissingTimestamp,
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
                Refusal::StampMismatch,
                format!(
                    "left and right stamps differ by {:.3} ms, more than the pairing tolerance of {:.3} ms: these are not one stereo pair",
                    left_ns.abs_diff(right_ns) as f64 / 1e6,
                    rules.tolerance_ns as f64 / 1e6
                ),
            ));
        }
        let raw = match text("encoding") {
            Some(encoding) => {
                let bpp = bytes_per_pixel(&encoding).filter(|_| encoding != "32FC1").ok_or_else(|| {
                    IngestError::new(Refusal::BadRawFrame, format!("unsupported raw encoding {:?}; use rgb8, bgr8, rgba8, bgra8, mono8 or mono16", encoding.chars().take(16).collect::<String>()))
                })?;
                let dim = |n: &str| -> Result<u32, IngestError> {
                    text(n).and_then(|t| t.parse().ok()).ok_or_else(|| {
                        IngestError::new(
                            Refusal::BadRawFrame,
                            format!("a raw frame ({encoding}) needs a whole-number {n} field"),
                        )
                    })
                };
                let (w, h) = (dim("width")?, dim("height")?);
                check_size(w, h, "the raw frames are", &rules)?;
                Some(Raw { encoding, width: w, height: h, bpp })
            }
            None => None,
        };
        let mut images = self.images;
        let mut kinds: [Option<Kind>; 4] = [None; 4];
        for (i, slot) in images.iter_mut().enumerate() {
            let Some(part) = slot else {
                if i < 2 {
                    return Err(IngestError::new(
                        Refusal::MissingImage,
                        format!(
                            "no `{}` part: send both images (-F left=@left.png -F right=@right.png)",
                            IMAGE_PARTS[i]
                        ),
                    ));
                }
                continue;
            };
            if !part.looked {
                // Shorter than a PNG header: look at what there is.
                look(i, part, &rules)?;
            }
            kinds[i] = Some(match (&raw, part.header) {
                (Some(r), None) if i < 2 => {
                    let need = r.width as u64 * r.height as u64 * r.bpp as u64;
                    if part.bytes.len() as u64 != need {
                        return Err(IngestError::new(
                            Refusal::BadRawFrame,
                            format!(
                                "the {} is {} bytes, but a {}x{} {} frame is {need}",
                                what(i),
                                part.bytes.len(),
                                r.width,
                                r.height,
                                r.encoding
                            ),
                        ));
                    }
                    Kind::Raw(r.width, r.height)
                }
                (_, Some(h)) => Kind::Png(h),
                (_, None) => return Err(not_png(i)),
            });
        }
        let dims = |k: &Kind| match k {
            Kind::Png(h) => (h.width, h.height),
            Kind::Raw(w, h) => (*w, *h),
        };
        let (l, r) =
            (dims(kinds[0].as_ref().expect("left")), dims(kinds[1].as_ref().expect("right")));
        if l != r {
            return Err(IngestError::new(
                Refusal::SizeMismatch,
                format!(
                    "the left image is {}x{} but the right one is {}x{}; send the two images of one stereo pair",
                    l.0, l.1, r.0, r.1
                ),
            ));
        }
        for i in 2..4 {
            if let Some(k) = &kinds[i]
                && dims(k) != l
            {
                let (w, h) = dims(k);
                return Err(IngestError::new(
                    Refusal::SizeMismatch,
                    format!("{} is {w}x{h} but the images are {}x{}", IMAGE_PARTS[i], l.0, l.1),
                ));
            }
        }
        let pixels = l.0 as u64 * l.1 as u64;
        let mut decoded_bytes = 0u64;
        for (i, k) in kinds.iter().enumerate() {
            let out_channels: u64 = if i < 2 { 3 } else { 1 };
            decoded_bytes += match k {
                None => 0,
                Some(Kind::Raw(..)) => out_channels * pixels,
                Some(Kind::Png(h)) => {
                    let native = h.sample_bytes == 1 && h.channels as u64 == out_channels;
                    h.decoded_bytes as u64 + if native { 0 } else { out_channels * pixels }
                }
            };
        }
        Ok(Form { left_ns, right_ns, images, kinds, raw, limits: rules.limits, decoded_bytes })
    }
}

/// Raw-frame fields.
#[derive(Debug, Clone, PartialEq, Eq)]
struct Raw {
    encoding: String,
    width: u32,
    height: u32,
    bpp: usize,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Png(PngHeader),
    Raw(u32, u32),
}

fn not_png(i: usize) -> IngestError {
    let raw = if i < 2 { ", or raw frames with encoding, width and height fields" } else { "" };
    IngestError::new(
        Refusal::NotPng,
        format!("{}: not a PNG (it lacks the PNG signature); send PNG images{raw}", what(i)),
    )
}

/// `subject` (e.g. "the left image is") has `w x h` pixels: within the limits and the rig's size?
fn check_size(w: u32, h: u32, subject: &str, rules: &IngestRules) -> Result<(), IngestError> {
    let what = subject.trim_end_matches(" is").trim_end_matches(" are");
    if let Err(e) = rules.limits.check(w, h, what) {
        return Err(IngestError::new(Refusal::AbsurdSize, e.to_string()));
    }
    if let Some((rw, rh)) = rules.size
        && (w, h) != (rw, rh)
    {
        return Err(IngestError::new(
            Refusal::SizeMismatch,
            format!(
                "{subject} {w}x{h} but the rig is calibrated for {rw}x{rh}; send images of this rig's cameras"
            ),
        ));
    }
    Ok(())
}

/// Looks at the first bytes of image part `i`: a PNG header is checked against the limits and
/// the rig's size as soon as it is complete; a mask (always PNG) that does not start with the
/// PNG signature is refused at once, an image may still be a raw frame (decided at the end).
fn look(i: usize, part: &mut ImagePart, rules: &IngestRules) -> Result<(), IngestError> {
    const SIG: [u8; 8] = [0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n'];
    let b = &part.bytes;
    let n = b.len().min(8);
    if b[..n] != SIG[..n] {
        // Not a PNG: a raw frame if `encoding` is (or will be) given, else refused at the end.
        part.looked = true;
        if i >= 2 {
            return Err(not_png(i));
        }
        return Ok(());
    }
    if b.len() < PNG_HEADER_BYTES {
        return Ok(());
    }
    part.looked = true;
    let Some(h) = png_header(b) else {
        return Err(IngestError::new(
            Refusal::BadImage,
            format!(
                "{}: the PNG does not start with a valid IHDR chunk; the file is damaged",
                what(i)
            ),
        ));
    };
    check_size(h.width, h.height, &format!("the {} is", what(i)), rules)?;
    part.header = Some(h);
    Ok(())
}

/// A complete, checked body, not yet decoded.
#[derive(Debug)]
pub struct Form {
    left_ns: u64,
    right_ns: u64,
    images: [Option<ImagePart>; 4],
    kinds: [Option<Kind>; 4],
    raw: Option<Raw>,
    limits: ImageLimits,
    decoded_bytes: u64,
}

impl Form {
    /// Bytes that [`Self::decode`] allocates at most at once (decoded images and their
    /// conversion to 8-bit RGB or grey), from the headers.
    pub fn decoded_bytes(&self) -> u64 {
        self.decoded_bytes
    }

    /// The stamps, ns.
    pub fn stamps(&self) -> (u64, u64) {
        (self.left_ns, self.right_ns)
    }

    /// Decodes the images (the encoded bytes of each are freed once it is decoded).
    pub fn decode(mut self) -> Result<PushedPair, IngestError> {
        let mut decoded: [Option<DynamicImage>; 4] = Default::default();
        for (i, slot) in decoded.iter_mut().enumerate() {
            let (Some(part), Some(kind)) = (self.images[i].take(), self.kinds[i]) else {
                continue;
            };
            let name = what(i);
            let bad = |m: String| IngestError::new(Refusal::BadImage, m);
            *slot = Some(match kind {
                Kind::Png(h) => {
                    let limits = PngLimits {
                        max_side_px: self.limits.max_side_px,
                        max_decoded_bytes: h.decoded_bytes as u64,
                    };
                    uw_core::image_io::decode_png(&part.bytes, Path::new(&name), &limits)
                        .map_err(|e| bad(e.to_string()))?
                }
                Kind::Raw(w, h) => {
                    let r = self.raw.as_ref().expect("raw fields for a raw part");
                    let layout = RawLayout {
                        width: w,
                        height: h,
                        encoding: &r.encoding,
                        step: w.saturating_mul(r.bpp as u32),
                        big_endian: false,
                    };
                    match decode_raw(&layout, &part.bytes, &self.limits, &name)
                        .map_err(|e| bad(e.to_string()))?
                    {
                        crate::msgs::Decoded::Rgb(i) => DynamicImage::ImageRgb8(i),
                        crate::msgs::Decoded::Grey(g) => DynamicImage::ImageLuma8(g),
                        crate::msgs::Decoded::Float(_) => {
                            return Err(bad(format!(
                                "{name}: a float image is not a camera image"
                            )));
                        }
                    }
                }
            });
        }
        let [l, r, lm, rm] = decoded;
        Ok(PushedPair {
            left_ns: self.left_ns,
            right_ns: self.right_ns,
            left: l.expect("left checked").into_rgb8(),
            right: r.expect("right checked").into_rgb8(),
            left_mask: lm.map(DynamicImage::into_luma8),
            right_mask: rm.map(DynamicImage::into_luma8),
        })
    }
}

/// Percent-decodes a query component (`+` is a space); `None` for a bad escape or non-UTF-8.
pub fn percent_decode(s: &str) -> Option<String> {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        match b[i] {
            b'%' => {
                let h = b.get(i + 1..i + 3)?;
                let hex = |c: u8| (c as char).to_digit(16);
                out.push((hex(h[0])? * 16 + hex(h[1])?) as u8);
                i += 3;
            }
            b'+' => {
                out.push(b' ');
                i += 1;
            }
            c => {
                out.push(c);
                i += 1;
            }
        }
    }
    String::from_utf8(out).ok()
}

/// The parameters of a query string (`a=1&b=x%20y`), percent-decoded.
pub fn parse_query(query: &str) -> Result<Vec<(String, String)>, IngestError> {
    let mut q = Vec::new();
    for kv in query.split('&').filter(|s| !s.is_empty()) {
        let (k, v) = kv.split_once('=').unwrap_or((kv, ""));
        let (Some(k), Some(v)) = (percent_decode(k), percent_decode(v)) else {
            return Err(IngestError::new(
                Refusal::Malformed,
                "a query parameter has a bad percent escape",
            ));
        };
        q.push((k, v));
    }
    Ok(q)
}

/// The boundary of a `multipart/form-data` content type.
pub fn form_boundary(content_type: Option<&str>) -> Result<String, IngestError> {
    let hint = "send multipart/form-data with parts left, right, left_stamp_ns, right_stamp_ns (e.g. curl -F left=@left.png -F right=@right.png)";
    let ct = content_type.ok_or_else(|| {
        IngestError::new(Refusal::BadContentType, format!("no Content-Type: {hint}"))
    })?;
    let essence = ct.split(';').next().unwrap_or("").trim();
    if !essence.eq_ignore_ascii_case("multipart/form-data") {
        return Err(IngestError::new(
            Refusal::BadContentType,
            format!(
                "the body is {:?}, not multipart/form-data: {hint}",
                essence.chars().take(40).collect::<String>()
            ),
        ));
    }
    multer::parse_boundary(ct).map_err(|e| {
        IngestError::new(Refusal::BadContentType, format!("multipart/form-data: {e}; {hint}"))
    })
}

fn multer_error(e: multer::Error) -> IngestError {
    match e {
        multer::Error::StreamReadFailed(inner) => match inner.downcast::<IngestError>() {
            Ok(ours) => *ours,
            Err(other) => {
                IngestError::new(Refusal::Io, format!("the body could not be read: {other}"))
            }
        },
        multer::Error::StreamSizeExceeded { limit } => IngestError::new(
            Refusal::TooLarge,
            format!("the body is larger than the limit of {limit} bytes"),
        ),
        other => IngestError::new(Refusal::BadMultipart, format!("multipart body: {other}")),
    }
}

/// Reads a `POST /v1/pairs` body from `body` (chunks as they arrive) under `rules`: the parts are
/// checked as they come ([`FormReader`]) and the checked form is returned, not yet decoded.
/// `content_type` is the request's `Content-Type`, `query` its query parameters. An error the
/// stream yields that is an [`IngestError`] (a deadline, a limit) is returned as it is.
pub async fn read_form<'a, S, E>(
    body: S,
    content_type: Option<&str>,
    query: &[(String, String)],
    rules: &IngestRules,
) -> Result<Form, IngestError>
where
    S: futures_util::Stream<Item = Result<Bytes, E>> + Send + 'a,
    E: Into<Box<dyn std::error::Error + Send + Sync>> + 'a,
{
    let boundary = form_boundary(content_type)?;
    let constraints = multer::Constraints::new()
        .size_limit(multer::SizeLimit::new().whole_stream(rules.max_body_bytes));
    let mut mp = multer::Multipart::with_constraints(body, boundary, constraints);
    let mut form = FormReader::new(rules);
    while let Some(mut field) = mp.next_field().await.map_err(multer_error)? {
        form.begin_part(field.name())?;
        while let Some(chunk) = field.chunk().await.map_err(multer_error)? {
            form.part_data(&chunk)?;
        }
        form.end_part()?;
    }
    form.finish(query)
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

/// Runs a future whose inputs are all ready (an in-memory body) to completion on this thread,
/// without a runtime; `None` if it is still pending after `max_polls` polls (it waits for
/// something that will never come).
pub fn run_ready<F: std::future::Future>(f: F, max_polls: usize) -> Option<F::Output> {
    let mut f = std::pin::pin!(f);
    let mut cx = std::task::Context::from_waker(std::task::Waker::noop());
    for _ in 0..max_polls {
        if let std::task::Poll::Ready(v) = f.as_mut().poll(&mut cx) {
            return Some(v);
        }
    }
    None
}

/// Reads and decodes an in-memory body delivered in `chunks` (tests, fuzzing, clients that
/// check a body before sending it).
pub fn pair_from_chunks(
    chunks: Vec<Bytes>,
    content_type: Option<&str>,
    query: &[(String, String)],
    rules: &IngestRules,
) -> Result<PushedPair, IngestError> {
    let stream =
        futures_util::stream::iter(chunks.into_iter().map(Ok::<_, std::convert::Infallible>));
    run_ready(read_form(stream, content_type, query, rules), 1 << 20)
        .unwrap_or_else(|| {
            Err(IngestError::new(
                Refusal::BadMultipart,
                "the multipart reader stalled on a complete body",
            ))
        })?
        .decode()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn png(w: u32, h: u32) -> Vec<u8> {
        let img = RgbImage::from_fn(w, h, |x, y| image::Rgb([x as u8, y as u8, 3]));
        let mut b = Vec::new();
        img.write_to(&mut std::io::Cursor::new(&mut b), image::ImageFormat::Png).unwrap();
        b
    }

    fn post_with(
        fields: &[(&str, Option<&str>, &[u8])],
        rules: &IngestRules,
    ) -> Result<PushedPair, IngestError> {
        let (ct, body) = multipart_body(fields);
        // Odd chunk sizes: parts and boundaries split across chunks.
        let chunks = body.chunks(7).map(Bytes::copy_from_slice).collect();
        pair_from_chunks(chunks, Some(&ct), &[], rules)
    }

    fn post(fields: &[(&str, Option<&str>, &[u8])]) -> Result<PushedPair, IngestError> {
        post_with(fields, &IngestRules::default())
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
            ("comment", None, b"ignored"),
        ])
        .unwrap();
        assert_eq!((ok.left.dimensions(), ok.left_ns, ok.right_ns), ((8, 6), 100, 200));
        assert_eq!(ok.left.get_pixel(5, 4).0, [5, 4, 3]);
        let e = |f: &[(&str, Option<&str>, &[u8])]| post(f).unwrap_err();
        assert_eq!(e(&[("left", None, &l), ("right", None, &r)]).label(), "missing_timestamp");
        assert_eq!(
            e(&[
                ("left", None, b"GIF89a"),
                ("right", None, &r),
                ("left_stamp_ns", None, b"1"),
                ("right_stamp_ns", None, b"1")
            ])
            .label(),
            "not_png"
        );
        let small = png(4, 6);
        let m = e(&[
            ("left", None, &l),
            ("right", None, &small),
            ("left_stamp_ns", None, b"1"),
            ("right_stamp_ns", None, b"1"),
        ]);
        assert_eq!(m.label(), "size_mismatch");
        assert!(m.message.contains("8x6") && m.message.contains("4x6"), "{}", m.message);
        let far = e(&[
            ("left", None, &l),
            ("right", None, &r),
            ("left_stamp_ns", None, b"1"),
            ("right_stamp_ns", None, b"900000000"),
        ]);
        assert_eq!(far.label(), "stamp_mismatch");
        let twice = e(&[("left", None, &l), ("left", None, &l)]);
        assert!(twice.message.contains("twice"), "{twice:?}");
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
            .label(),
            "bad_raw_frame"
        );
        let short = e(&[
            ("left", None, &raw[..10]),
            ("right", None, &raw),
            ("encoding", None, b"rgb8"),
            ("width", None, b"8"),
            ("height", None, b"6"),
            ("left_stamp_ns", None, b"1"),
            ("right_stamp_ns", None, b"1"),
        ]);
        assert!(short.message.contains("is 10 bytes"), "{short:?}");
        // Stamps may come as query parameters; masks decode to grey.
        let (ct, body) = multipart_body(&[
            ("left", None, &l),
            ("right", None, &r),
            ("left_mask", None, &png(8, 6)),
        ]);
        let q = parse_query("left_stamp_ns=5&right_stamp_ns=6&x=a%20b+c").unwrap();
        assert_eq!(q[2], ("x".into(), "a b c".into()));
        let p =
            pair_from_chunks(vec![body.into()], Some(&ct), &q, &IngestRules::default()).unwrap();
        assert_eq!((p.left_ns, p.right_ns, p.left_mask.unwrap().dimensions()), (5, 6, (8, 6)));
        assert_eq!(
            pair_from_chunks(vec![], Some("application/json"), &[], &IngestRules::default())
                .unwrap_err()
                .status(),
            415
        );
    }

    /// A PNG whose header claims a size other than the rig's is refused as soon as its first 26
    /// bytes have arrived (nothing decoded, the rest never read), with the size named; one that
    /// claims more than the absolute limits is refused with 413; a part larger than an image of
    /// the rig can take is refused with 413.
    #[test]
    fn sizes_are_refused_from_the_header_before_the_rest_arrives() {
        let rules = IngestRules { size: Some((8, 6)), ..Default::default() };
        let mut bomb = png(8, 6);
        bomb[16..20].copy_from_slice(&16_000u32.to_be_bytes());
        bomb[20..24].copy_from_slice(&16_000u32.to_be_bytes());
        let mut f = FormReader::new(&rules);
        f.begin_part(Some("left")).unwrap();
        f.part_data(&bomb[..20]).unwrap();
        let e = f.part_data(&bomb[20..PNG_HEADER_BYTES]).unwrap_err();
        assert_eq!((e.status(), e.label()), (400, "size_mismatch"), "{e:?}");
        assert!(e.message.contains("16000x16000") && e.message.contains("8x6"), "{}", e.message);
        // Without a rig size, the absolute limit.
        let mut huge = png(8, 6);
        huge[16..20].copy_from_slice(&100_000u32.to_be_bytes());
        huge[20..24].copy_from_slice(&100_000u32.to_be_bytes());
        let any = IngestRules::default();
        let mut f = FormReader::new(&any);
        f.begin_part(Some("right")).unwrap();
        let e = f.part_data(&huge[..PNG_HEADER_BYTES]).unwrap_err();
        assert_eq!((e.status(), e.label()), (413, "absurd_size"), "{e:?}");
        // A part larger than any 8x6 image.
        let mut f = FormReader::new(&rules);
        f.begin_part(Some("left")).unwrap();
        let limit = rules.max_image_part_bytes() as usize;
        assert!(limit < 70 << 10, "{limit}");
        let e = f.part_data(&vec![0u8; limit + 1]).unwrap_err();
        assert_eq!((e.status(), e.label()), (413, "too_large"));
        // A mask that is not a PNG is refused at its first bytes.
        let mut f = FormReader::new(&rules);
        f.begin_part(Some("left_mask")).unwrap();
        assert_eq!(f.part_data(b"GIF8").unwrap_err().label(), "not_png");
    }

    /// Refusals are classified by variant: the errors above carry their kind, every kind has
    /// a 4xx status and its own label, and exactly the body's own failures (too large, too slow,
    /// unreadable) close the connection.
    #[test]
    fn refusals_are_classified_by_variant() {
        let rules = IngestRules::default();
        let mut f = FormReader::new(&rules);
        f.begin_part(Some("left_mask")).unwrap();
        assert_eq!(f.part_data(b"GIF8").unwrap_err().kind, Refusal::NotPng);
        let mut labels = std::collections::HashSet::new();
        for k in Refusal::ALL {
            assert!((400..500).contains(&k.status()), "{k:?}");
            assert!(labels.insert(k.label()), "{k:?}: label {} twice", k.label());
            let e = IngestError::new(k, "x");
            assert_eq!((e.status(), e.label()), (k.status(), k.label()));
        }
        let closing: Vec<_> = Refusal::ALL.into_iter().filter(|k| k.body_failed()).collect();
        assert_eq!(closing, [Refusal::TooLarge, Refusal::Io, Refusal::TooSlow]);
    }

    /// What decoding allocates is known before it starts: a pair of 8-bit RGB images and one
    /// 16-bit grey mask of 8x6 pixels.
    #[test]
    fn decoded_bytes_are_known_before_decoding() {
        let (l, r) = (png(8, 6), png(8, 6));
        let mut m16 = Vec::new();
        DynamicImage::ImageLuma16(image::ImageBuffer::from_pixel(8, 6, image::Luma([40000u16])))
            .write_to(&mut std::io::Cursor::new(&mut m16), image::ImageFormat::Png)
            .unwrap();
        let rules = IngestRules::default();
        let mut f = FormReader::new(&rules);
        for (name, data) in [
            ("left", &l[..]),
            ("right", &r[..]),
            ("right_mask", &m16[..]),
            ("left_stamp_ns", b"1"),
            ("right_stamp_ns", b"2"),
        ] {
            f.begin_part(Some(name)).unwrap();
            f.part_data(data).unwrap();
            f.end_part().unwrap();
        }
        let form = f.finish(&[]).unwrap();
        // 2 x 8x6x3 RGB, the mask 8x6x2 decoded then 8x6 converted.
        assert_eq!(form.decoded_bytes(), 2 * 144 + 96 + 48);
        let p = form.decode().unwrap();
        let want = image::load_from_memory(&m16).unwrap().to_luma8();
        assert_eq!(p.right_mask.unwrap(), want);
    }
}

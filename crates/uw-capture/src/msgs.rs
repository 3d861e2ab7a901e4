//! Conversions between our types and the Foxglove message schemas (`foxglove::messages`,
//! protobuf), plus ROS 2 `sensor_msgs/msg/Image` (CDR) on the reading side.
//!
//! Images: `RawImage` (`rgb8`, `bgr8`, `rgba8`, `bgra8`, `mono8`/`8UC1`, `mono16`/`16UC1`,
//! `32FC1`) and `CompressedImage` (`png`). Decoding checks the claimed size against
//! [`ImageLimits`] and the data length before anything is allocated. Disparity is written as a
//! `32FC1` image with NaN where it is invalid (viewers treat NaN as no data; our maps use `inf`).

use crate::error::{CaptureError, Result};
use foxglove::messages::{
    CameraCalibration, Color, CompressedImage, FrameTransform, PackedElementField, Point3, Pose,
    Quaternion, RawImage, SceneEntity, SceneUpdate, Timestamp, TriangleListPrimitive,
    Vector3 as FgVector3, packed_element_field::NumericType,
};
use foxglove::{Decode, Encode};
use image::{DynamicImage, GrayImage, RgbImage};
use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};
use uw_core::camera::{Distortion, PinholeCamera};
use uw_core::cloud::PointCloud as UwCloud;
use uw_core::mesh::TriMesh;
use uw_core::pfm::FloatImage;
use uw_core::rig::StereoCalibration;

/// Largest image side accepted from a message, pixels.
pub const MAX_IMAGE_SIDE: u32 = 65_536;

/// What an image message may claim before it is refused undecoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ImageLimits {
    /// Largest width and height.
    pub max_side_px: u32,
    /// Largest pixel count.
    pub max_pixels: u64,
}

impl Default for ImageLimits {
    /// 65536 px per side, 2^28 pixels (a 16k x 16k image).
    fn default() -> Self {
        ImageLimits { max_side_px: MAX_IMAGE_SIDE, max_pixels: 1 << 28 }
    }
}

impl ImageLimits {
    /// Refuses `width x height` above the limits or empty, naming `what`.
    pub fn check(&self, width: u32, height: u32, what: &str) -> Result<()> {
        if width == 0 || height == 0 {
            return Err(CaptureError::decode(what, format!("empty image ({width}x{height})")));
        }
        if width > self.max_side_px
            || height > self.max_side_px
            || width as u64 * height as u64 > self.max_pixels
        {
            return Err(CaptureError::decode(
                what,
                format!(
                    "claims {width}x{height} pixels, above the limit ({} px per side, {} pixels); is the message corrupt?",
                    self.max_side_px, self.max_pixels
                ),
            ));
        }
        Ok(())
    }
}

/// A decoded image of any of the supported encodings.
#[derive(Debug, Clone, PartialEq)]
pub enum Decoded {
    /// 8-bit colour.
    Rgb(RgbImage),
    /// 8-bit grey (16-bit images are scaled to 8 bits).
    Grey(GrayImage),
    /// One float per pixel (`32FC1`).
    Float(FloatImage),
}

impl Decoded {
    /// As a colour image (grey replicated; floats refused).
    pub fn into_rgb(self, what: &str) -> Result<RgbImage> {
        match self {
            Decoded::Rgb(i) => Ok(i),
            Decoded::Grey(g) => Ok(DynamicImage::ImageLuma8(g).to_rgb8()),
            Decoded::Float(_) => {
                Err(CaptureError::decode(what, "a 32FC1 float image is not a camera image"))
            }
        }
    }

    /// As a grey image (colour converted; floats refused).
    pub fn into_grey(self, what: &str) -> Result<GrayImage> {
        match self {
            Decoded::Rgb(i) => Ok(DynamicImage::ImageRgb8(i).to_luma8()),
            Decoded::Grey(g) => Ok(g),
            Decoded::Float(_) => {
                Err(CaptureError::decode(what, "a 32FC1 float image is not a grey image"))
            }
        }
    }

    /// `(width, height)`.
    pub fn dimensions(&self) -> (u32, u32) {
        match self {
            Decoded::Rgb(i) => i.dimensions(),
            Decoded::Grey(i) => i.dimensions(),
            Decoded::Float(i) => i.dimensions(),
        }
    }
}

/// Nanoseconds since the epoch as a Foxglove timestamp.
pub fn timestamp(ns: u64) -> Timestamp {
    Timestamp::new((ns / 1_000_000_000).min(u32::MAX as u64) as u32, (ns % 1_000_000_000) as u32)
}

/// A Foxglove timestamp in nanoseconds since the epoch.
pub fn nanos(t: &Timestamp) -> u64 {
    t.total_nanos()
}

/// Encodes any Foxglove message to protobuf bytes.
pub fn encode<T: Encode>(msg: &T) -> Vec<u8> {
    let mut buf = Vec::with_capacity(msg.encoded_len().unwrap_or(64));
    // Encoding into a growable Vec cannot run out of space.
    let _ = msg.encode(&mut buf);
    buf
}

/// Decodes a Foxglove message from protobuf bytes; `what` names it in errors.
pub fn decode<T: Decode>(bytes: &[u8], what: &str) -> Result<T> {
    T::decode(bytes).map_err(|e| {
        CaptureError::decode(what, format!("not a valid protobuf message of its schema: {e}"))
    })
}

/// A colour image as `RawImage` (`rgb8`).
pub fn raw_rgb(img: &RgbImage, stamp_ns: u64, frame_id: &str) -> RawImage {
    RawImage {
        timestamp: Some(timestamp(stamp_ns)),
        frame_id: frame_id.into(),
        width: img.width(),
        height: img.height(),
        encoding: "rgb8".into(),
        step: img.width() * 3,
        data: img.as_raw().clone().into(),
    }
}

/// A grey image as `RawImage` (`mono8`).
pub fn raw_mono(img: &GrayImage, stamp_ns: u64, frame_id: &str) -> RawImage {
    RawImage {
        timestamp: Some(timestamp(stamp_ns)),
        frame_id: frame_id.into(),
        width: img.width(),
        height: img.height(),
        encoding: "mono8".into(),
        step: img.width(),
        data: img.as_raw().clone().into(),
    }
}

/// A float map as `RawImage` (`32FC1`, little endian); non-finite values become NaN.
pub fn raw_f32(img: &FloatImage, stamp_ns: u64, frame_id: &str) -> RawImage {
    let mut data = Vec::with_capacity(img.as_raw().len() * 4);
    for &v in img.as_raw() {
        data.extend_from_slice(&(if v.is_finite() { v } else { f32::NAN }).to_le_bytes());
    }
    RawImage {
        timestamp: Some(timestamp(stamp_ns)),
        frame_id: frame_id.into(),
        width: img.width(),
        height: img.height(),
        encoding: "32FC1".into(),
        step: img.width() * 4,
        data: data.into(),
    }
}

/// An image as `CompressedImage` (`png`).
pub fn png_image(img: &DynamicImage, stamp_ns: u64, frame_id: &str) -> Result<CompressedImage> {
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|e| CaptureError::decode(frame_id, format!("cannot encode PNG: {e}")))?;
    Ok(CompressedImage {
        timestamp: Some(timestamp(stamp_ns)),
        frame_id: frame_id.into(),
        data: png.into(),
        format: "png".into(),
    })
}

/// Bytes per pixel of a raw encoding, and whether it is supported.
pub(crate) fn bytes_per_pixel(encoding: &str) -> Option<usize> {
    Some(match encoding {
        "rgb8" | "bgr8" | "8UC3" => 3,
        "rgba8" | "bgra8" | "8UC4" => 4,
        "mono8" | "8UC1" => 1,
        "mono16" | "16UC1" => 2,
        "32FC1" => 4,
        _ => return None,
    })
}

/// How raw pixel rows are laid out (the header fields of a `RawImage` or ROS `Image`).
#[derive(Debug, Clone, Copy)]
pub struct RawLayout<'a> {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Pixel encoding (`rgb8`, `mono16`, `32FC1`, ...).
    pub encoding: &'a str,
    /// Bytes from one row's start to the next.
    pub step: u32,
    /// Byte order of 16-bit and float data.
    pub big_endian: bool,
}

/// Decodes raw pixel rows (`RawImage` or ROS `Image`): checks the encoding, size, step and data
/// length first.
pub fn decode_raw(
    layout: &RawLayout<'_>,
    data: &[u8],
    limits: &ImageLimits,
    what: &str,
) -> Result<Decoded> {
    let RawLayout { width, height, encoding, step, big_endian } = *layout;
    let bpp = bytes_per_pixel(encoding).ok_or_else(|| {
        CaptureError::decode(what, format!("unsupported raw encoding {encoding:?}; use rgb8, bgr8, rgba8, bgra8, mono8, mono16 or 32FC1"))
    })?;
    limits.check(width, height, what)?;
    let (w, h, step) = (width as usize, height as usize, step as usize);
    if step < w * bpp {
        return Err(CaptureError::decode(
            what,
            format!("step {step} is less than width x {bpp} bytes = {}", w * bpp),
        ));
    }
    let need = step as u64 * (h as u64 - 1) + (w * bpp) as u64;
    if (data.len() as u64) < need {
        return Err(CaptureError::decode(
            what,
            format!(
                "{w}x{h} {encoding} needs {need} bytes of pixel data, the message has {}",
                data.len()
            ),
        ));
    }
    let row = |y: usize| &data[y * step..y * step + w * bpp];
    Ok(match encoding {
        "mono8" | "8UC1" => Decoded::Grey(GrayImage::from_fn(width, height, |x, y| {
            image::Luma([row(y as usize)[x as usize]])
        })),
        "mono16" | "16UC1" => Decoded::Grey(GrayImage::from_fn(width, height, |x, y| {
            let b = &row(y as usize)[2 * x as usize..2 * x as usize + 2];
            let v = if big_endian {
                u16::from_be_bytes([b[0], b[1]])
            } else {
                u16::from_le_bytes([b[0], b[1]])
            };
            image::Luma([(v >> 8) as u8])
        })),
        "32FC1" => {
            let mut v = Vec::with_capacity(w * h);
            for y in 0..h {
                for c in row(y).chunks_exact(4) {
                    let b = [c[0], c[1], c[2], c[3]];
                    let f = if big_endian { f32::from_be_bytes(b) } else { f32::from_le_bytes(b) };
                    v.push(if f.is_nan() { f32::INFINITY } else { f });
                }
            }
            Decoded::Float(FloatImage::from_raw(width, height, v).expect("w*h floats"))
        }
        _ => {
            let (order, stride): ([usize; 3], usize) = match encoding {
                "rgb8" => ([0, 1, 2], 3),
                "bgr8" | "8UC3" => ([2, 1, 0], 3),
                "rgba8" => ([0, 1, 2], 4),
                _ => ([2, 1, 0], 4), // bgra8, 8UC4
            };
            let mut out = Vec::with_capacity(w * h * 3);
            for y in 0..h {
                for px in row(y).chunks_exact(stride) {
                    out.extend(order.iter().map(|&k| px[k]));
                }
            }
            Decoded::Rgb(RgbImage::from_raw(width, height, out).expect("w*h*3 bytes"))
        }
    })
}

/// Decodes a `RawImage`.
pub fn decode_raw_image(m: &RawImage, limits: &ImageLimits, what: &str) -> Result<Decoded> {
    decode_raw(
        &RawLayout {
            width: m.width,
            height: m.height,
            encoding: &m.encoding,
            step: m.step,
            big_endian: false,
        },
        &m.data,
        limits,
        what,
    )
}

/// Decodes a `CompressedImage` (PNG only; bounded as [`uw_pipeline::load::decode_image`]).
pub fn decode_compressed_image(
    m: &CompressedImage,
    limits: &ImageLimits,
    what: &str,
) -> Result<Decoded> {
    let f = m.format.to_ascii_lowercase();
    if !(f == "png" || f.ends_with("; png") || f.ends_with(" png") || f.is_empty()) {
        return Err(CaptureError::decode(
            what,
            format!(
                "compressed format {:?} is not supported (uw decodes PNG only); record PNG or raw images",
                m.format
            ),
        ));
    }
    decode_png(&m.data, limits, what)
}

/// Decodes PNG bytes into [`Decoded`] (8-bit grey or colour; 16-bit scaled to 8 bits).
pub fn decode_png(bytes: &[u8], limits: &ImageLimits, what: &str) -> Result<Decoded> {
    if let Some((w, h)) = png_size(bytes) {
        limits.check(w, h, what)?;
    }
    let img = uw_pipeline::load::decode_image(bytes, what)?;
    Ok(match img {
        DynamicImage::ImageLuma8(g) => Decoded::Grey(g),
        DynamicImage::ImageLuma16(_)
        | DynamicImage::ImageLumaA8(_)
        | DynamicImage::ImageLumaA16(_) => Decoded::Grey(img.to_luma8()),
        other => Decoded::Rgb(other.to_rgb8()),
    })
}

/// The size a PNG's header claims (`None` if the header is not there).
fn png_size(b: &[u8]) -> Option<(u32, u32)> {
    if b.len() < 24 || &b[12..16] != b"IHDR" {
        return None;
    }
    Some((
        u32::from_be_bytes([b[16], b[17], b[18], b[19]]),
        u32::from_be_bytes([b[20], b[21], b[22], b[23]]),
    ))
}

/// A ROS 2 `sensor_msgs/msg/Image` in CDR (little or big endian), parsed without allocation
/// beyond the pixels: `(stamp_ns, frame_id, decoded)`.
pub fn decode_ros2_image(
    cdr: &[u8],
    limits: &ImageLimits,
    what: &str,
) -> Result<(u64, String, Decoded)> {
    let bad = |r: &str| CaptureError::decode(what, format!("not a CDR sensor_msgs/msg/Image: {r}"));
    if cdr.len() < 4 {
        return Err(bad("shorter than the encapsulation header"));
    }
    let big = match cdr[1] {
        0 | 2 => true,
        1 | 3 => false,
        _ => return Err(bad("unknown CDR encapsulation")),
    };
    // Alignment is relative to the start of the payload (after the 4-byte header).
    let body = &cdr[4..];
    let mut pos = 0usize;
    let align = |pos: &mut usize, n: usize| *pos = pos.div_ceil(n) * n;
    let u32_at = |pos: &mut usize| -> Result<u32> {
        align(pos, 4);
        let b = body.get(*pos..*pos + 4).ok_or_else(|| bad("truncated"))?;
        *pos += 4;
        let a = [b[0], b[1], b[2], b[3]];
        Ok(if big { u32::from_be_bytes(a) } else { u32::from_le_bytes(a) })
    };
    let sec = u32_at(&mut pos)? as i32;
    let nsec = u32_at(&mut pos)?;
    let string = |pos: &mut usize| -> Result<String> {
        let n = u32_at(pos)? as usize;
        let b = body
            .get(*pos..pos.checked_add(n).ok_or_else(|| bad("string length overflows"))?)
            .ok_or_else(|| bad("truncated string"))?;
        *pos += n;
        Ok(String::from_utf8_lossy(b.strip_suffix(&[0]).unwrap_or(b)).into_owned())
    };
    let frame_id = string(&mut pos)?;
    let height = u32_at(&mut pos)?;
    let width = u32_at(&mut pos)?;
    let encoding = string(&mut pos)?;
    let is_big = *body.get(pos).ok_or_else(|| bad("truncated"))? != 0;
    pos += 1;
    let step = u32_at(&mut pos)?;
    let n = u32_at(&mut pos)? as usize;
    let data = body
        .get(pos..pos.saturating_add(n))
        .ok_or_else(|| bad("pixel data shorter than its length"))?;
    let stamp = if sec < 0 { 0 } else { sec as u64 * 1_000_000_000 + nsec.min(999_999_999) as u64 };
    let img = decode_raw(
        &RawLayout { width, height, encoding: &encoding, step, big_endian: is_big },
        data,
        limits,
        what,
    )?;
    Ok((stamp, frame_id, img))
}

/// The `CameraCalibration` of a raw camera with rectification `r` (`rect_from_cam`) and
/// projection `p` (3x4 row-major, the rectified camera with `Tx = −f·B` for the right one).
pub fn camera_calibration(
    cam: &PinholeCamera,
    r: &Matrix3<f64>,
    p: [f64; 12],
    stamp_ns: u64,
    frame_id: &str,
) -> CameraCalibration {
    let d = &cam.distortion;
    CameraCalibration {
        timestamp: Some(timestamp(stamp_ns)),
        frame_id: frame_id.into(),
        width: cam.width,
        height: cam.height,
        distortion_model: "plumb_bob".into(),
        d: vec![d.k1, d.k2, d.p1, d.p2, d.k3],
        k: vec![cam.fx, 0.0, cam.cx, 0.0, cam.fy, cam.cy, 0.0, 0.0, 1.0],
        r: (0..9).map(|i| r[(i / 3, i % 3)]).collect(),
        p: p.to_vec(),
    }
}

/// The raw pinhole camera of a `CameraCalibration` (`plumb_bob`, or no distortion).
pub fn pinhole_from_calibration(c: &CameraCalibration, what: &str) -> Result<PinholeCamera> {
    let bad = |r: String| CaptureError::decode(what, r);
    if c.k.len() != 9 || !c.k.iter().all(|v| v.is_finite()) {
        return Err(bad(format!("K must hold 9 finite numbers, has {}", c.k.len())));
    }
    if c.k[0] == 0.0 {
        return Err(bad(
            "K[0] = 0: an uncalibrated camera (ROS convention); give a rig file".into()
        ));
    }
    let d = match (c.distortion_model.as_str(), c.d.len()) {
        (_, 0) => Distortion::default(),
        ("plumb_bob" | "rational_polynomial", n) if n >= 5 => {
            Distortion { k1: c.d[0], k2: c.d[1], p1: c.d[2], p2: c.d[3], k3: c.d[4] }
        }
        ("plumb_bob", n) if n >= 4 => {
            Distortion { k1: c.d[0], k2: c.d[1], p1: c.d[2], p2: c.d[3], k3: 0.0 }
        }
        (m, n) => {
            return Err(bad(format!(
                "distortion model {m:?} with {n} coefficients is not supported; use plumb_bob (k1 k2 p1 p2 k3)"
            )));
        }
    };
    if c.distortion_model == "rational_polynomial" && c.d.iter().skip(5).any(|&v| v != 0.0) {
        return Err(bad(
            "rational_polynomial with non-zero k4..k6 is not supported; use plumb_bob".into(),
        ));
    }
    let cam = PinholeCamera {
        width: c.width,
        height: c.height,
        fx: c.k[0],
        fy: c.k[4],
        cx: c.k[2],
        cy: c.k[5],
        distortion: d,
    };
    uw_core::rig::validate_camera_extent(&cam, what)?;
    Ok(cam)
}

fn mat3(v: &[f64], what: &str, name: &str) -> Result<Matrix3<f64>> {
    if v.len() != 9 || !v.iter().all(|x| x.is_finite()) {
        return Err(CaptureError::decode(
            what,
            format!("{name} must hold 9 finite numbers, has {}", v.len()),
        ));
    }
    Ok(Matrix3::from_row_slice(v))
}

/// The stereo calibration of a left and right `CameraCalibration` pair (ROS stereo convention):
/// `R` rotates each raw camera into the common rectified frame and the right `P[3] = −f'·B`,
/// so `left_from_right = (R_l^T R_r, R_l^T (B, 0, 0))`.
pub fn stereo_from_calibrations(
    left: &CameraCalibration,
    right: &CameraCalibration,
    depth_m: Option<f64>,
) -> Result<StereoCalibration> {
    let (l, r) = (
        pinhole_from_calibration(left, "left calibration")?,
        pinhole_from_calibration(right, "right calibration")?,
    );
    let rl = mat3(&left.r, "left calibration", "R")?;
    let rr = mat3(&right.r, "right calibration", "R")?;
    if right.p.len() != 12 || !right.p.iter().all(|v| v.is_finite()) || right.p[0] == 0.0 {
        return Err(CaptureError::decode(
            "right calibration",
            "P must hold 12 finite numbers with P[0] = f' > 0",
        ));
    }
    let b = -right.p[3] / right.p[0];
    if b.is_nan() || b <= 0.0 {
        return Err(CaptureError::Input(format!(
            "the right camera's P[3] = {} gives no baseline: the calibration messages carry no stereo extrinsics; give a rig file (--rig)",
            right.p[3]
        )));
    }
    let rot = |m: Matrix3<f64>, what: &str| -> Result<UnitQuaternion<f64>> {
        let det = m.determinant();
        if (det - 1.0).abs() > 1e-3 || (m.transpose() * m - Matrix3::identity()).abs().max() > 1e-3
        {
            return Err(CaptureError::decode(what, "R is not a rotation matrix"));
        }
        Ok(UnitQuaternion::from_matrix(&m))
    };
    let (ql, qr) = (rot(rl, "left calibration")?, rot(rr, "right calibration")?);
    let left_from_right = Isometry3::from_parts(
        Translation3::from(ql.inverse() * Vector3::new(b, 0.0, 0.0)),
        ql.inverse() * qr,
    );
    let calib = StereoCalibration {
        depth_m,
        left: l,
        right: r,
        left_from_right,
        rms_px: None,
        uncertainty: None,
    };
    calib.validate("calibration messages")?;
    Ok(calib)
}

/// An isometry as a `FrameTransform` (`parent_from_child`).
pub fn frame_transform(
    parent: &str,
    child: &str,
    parent_from_child: &Isometry3<f64>,
    stamp_ns: u64,
) -> FrameTransform {
    let t = parent_from_child.translation.vector;
    let q = parent_from_child.rotation;
    FrameTransform {
        timestamp: Some(timestamp(stamp_ns)),
        parent_frame_id: parent.into(),
        child_frame_id: child.into(),
        translation: Some(FgVector3 { x: t.x, y: t.y, z: t.z }),
        rotation: Some(Quaternion { x: q.i, y: q.j, z: q.k, w: q.w }),
    }
}

/// The isometry of a `FrameTransform`.
pub fn isometry_from(t: &FrameTransform) -> Isometry3<f64> {
    let tr = t.translation.unwrap_or_default();
    let q = t.rotation.unwrap_or(Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 });
    Isometry3::from_parts(
        Translation3::new(tr.x, tr.y, tr.z),
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z)),
    )
}

/// A cloud as `PointCloud`: `x y z` float32 then `red green blue alpha` uint8 (stride 16).
pub fn point_cloud(
    cloud: &UwCloud,
    stamp_ns: u64,
    frame_id: &str,
) -> foxglove::messages::PointCloud {
    let field = |name: &str, offset: u32, t: NumericType| PackedElementField {
        name: name.into(),
        offset,
        r#type: t as i32,
    };
    let mut data = Vec::with_capacity(cloud.len() * 16);
    for (i, p) in cloud.positions.iter().enumerate() {
        for c in [p.x, p.y, p.z] {
            data.extend_from_slice(&(c as f32).to_le_bytes());
        }
        let rgb = cloud.colors.as_ref().map_or([200, 200, 200], |c| c[i]);
        data.extend_from_slice(&[rgb[0], rgb[1], rgb[2], 255]);
    }
    foxglove::messages::PointCloud {
        timestamp: Some(timestamp(stamp_ns)),
        frame_id: frame_id.into(),
        pose: Some(identity_pose()),
        point_stride: 16,
        fields: vec![
            field("x", 0, NumericType::Float32),
            field("y", 4, NumericType::Float32),
            field("z", 8, NumericType::Float32),
            field("red", 12, NumericType::Uint8),
            field("green", 13, NumericType::Uint8),
            field("blue", 14, NumericType::Uint8),
            field("alpha", 15, NumericType::Uint8),
        ],
        data: data.into(),
    }
}

/// Positions and colours of a `PointCloud` whose `x y z` are float32 or float64 and whose
/// colours (if any) are uint8 `red green blue`.
pub fn cloud_points(
    m: &foxglove::messages::PointCloud,
    what: &str,
) -> Result<Vec<([f32; 3], [u8; 3])>> {
    let stride = m.point_stride as usize;
    let find = |n: &str| m.fields.iter().find(|f| f.name == n);
    let (Some(fx), Some(fy), Some(fz)) = (find("x"), find("y"), find("z")) else {
        return Err(CaptureError::decode(what, "a point cloud needs x, y and z fields"));
    };
    let size = |f: &PackedElementField| match NumericType::try_from(f.r#type) {
        Ok(NumericType::Float32) => Some(4),
        Ok(NumericType::Float64) => Some(8),
        Ok(NumericType::Uint8) => Some(1),
        _ => None,
    };
    for f in [fx, fy, fz] {
        let s = size(f).filter(|&s| s >= 4).ok_or_else(|| {
            CaptureError::decode(what, format!("field {} must be float32 or float64", f.name))
        })?;
        if stride == 0 || f.offset as usize + s > stride {
            return Err(CaptureError::decode(
                what,
                format!("field {} (offset {}) does not fit the stride {stride}", f.name, f.offset),
            ));
        }
    }
    let colour: Option<[&PackedElementField; 3]> = match (find("red"), find("green"), find("blue"))
    {
        (Some(r), Some(g), Some(b))
            if [r, g, b].iter().all(|f| size(f) == Some(1) && (f.offset as usize) < stride) =>
        {
            Some([r, g, b])
        }
        _ => None,
    };
    let read = |p: &[u8], f: &PackedElementField| -> f32 {
        let o = f.offset as usize;
        if size(f) == Some(8) {
            f64::from_le_bytes(p[o..o + 8].try_into().expect("8 bytes")) as f32
        } else {
            f32::from_le_bytes(p[o..o + 4].try_into().expect("4 bytes"))
        }
    };
    Ok(m.data
        .chunks_exact(stride)
        .map(|p| {
            let rgb = colour.map_or([200, 200, 200], |c| c.map(|f| p[f.offset as usize]));
            ([read(p, fx), read(p, fy), read(p, fz)], rgb)
        })
        .collect())
}

fn identity_pose() -> Pose {
    Pose {
        position: Some(FgVector3 { x: 0.0, y: 0.0, z: 0.0 }),
        orientation: Some(Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }),
    }
}

/// A mesh as a `SceneUpdate` with one entity `id` holding one indexed triangle list (vertex
/// colours when the mesh has them, else `colour`).
pub fn scene_update(
    mesh: &TriMesh,
    id: &str,
    stamp_ns: u64,
    frame_id: &str,
    colour: [f64; 4],
) -> SceneUpdate {
    let points = mesh.positions.iter().map(|p| Point3 { x: p.x, y: p.y, z: p.z }).collect();
    let colors = mesh.colors.as_ref().map_or_else(Vec::new, |cs| {
        cs.iter()
            .map(|c| Color {
                r: c[0] as f64 / 255.0,
                g: c[1] as f64 / 255.0,
                b: c[2] as f64 / 255.0,
                a: 1.0,
            })
            .collect()
    });
    let indices = mesh.triangles.iter().flat_map(|t| t.iter().copied()).collect();
    let list = TriangleListPrimitive {
        pose: Some(identity_pose()),
        points,
        color: Some(Color { r: colour[0], g: colour[1], b: colour[2], a: colour[3] }),
        colors,
        indices,
    };
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![SceneEntity {
            timestamp: Some(timestamp(stamp_ns)),
            frame_id: frame_id.into(),
            id: id.into(),
            frame_locked: true,
            triangles: vec![list],
            ..Default::default()
        }],
    }
}

/// The mesh of the first triangle list of a `SceneUpdate` (indexed or not), in the entity's
/// frame (the primitive's pose applied).
pub fn mesh_from_scene_update(u: &SceneUpdate, what: &str) -> Result<TriMesh> {
    let list = u
        .entities
        .iter()
        .flat_map(|e| e.triangles.iter())
        .next()
        .ok_or_else(|| CaptureError::decode(what, "the scene update has no triangle list"))?;
    let pose = list.pose.as_ref().map(|p| {
        let t = FrameTransform {
            translation: p.position,
            rotation: p.orientation,
            ..Default::default()
        };
        isometry_from(&t)
    });
    let n = list.points.len();
    let positions: Vec<Vector3<f64>> = list
        .points
        .iter()
        .map(|p| {
            let v = Vector3::new(p.x, p.y, p.z);
            pose.map_or(v, |iso| iso.transform_point(&v.into()).coords)
        })
        .collect();
    let triangles: Vec<[u32; 3]> = if list.indices.is_empty() {
        (0..n as u32 / 3).map(|i| [3 * i, 3 * i + 1, 3 * i + 2]).collect()
    } else {
        if list.indices.len() % 3 != 0 {
            return Err(CaptureError::decode(
                what,
                format!("{} indices is not a list of triangles", list.indices.len()),
            ));
        }
        list.indices.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
    };
    let mesh = TriMesh { positions, triangles, ..Default::default() };
    mesh.validate().map_err(|e| CaptureError::decode(what, e.to_string()))?;
    Ok(mesh)
}

/// The two `CameraCalibration` messages of a rectification (raw cameras, `R1`/`R2`, rectified
/// projections with the right `Tx = −f·B`).
pub fn calibration_messages(
    rect: &uw_core::rectify::StereoRectification,
    stamp_ns: u64,
) -> (CameraCalibration, CameraCalibration) {
    let p = |c: &PinholeCamera, tx: f64| {
        [c.fx, 0.0, c.cx, tx, 0.0, c.fy, c.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    };
    let l = camera_calibration(
        &rect.raw_left,
        rect.rect_from_left.matrix(),
        p(&rect.left, 0.0),
        stamp_ns,
        "camera_left",
    );
    let r = camera_calibration(
        &rect.raw_right,
        rect.rect_from_right.matrix(),
        p(&rect.right, -rect.right.fx * rect.baseline_m),
        stamp_ns,
        "camera_right",
    );
    (l, r)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every raw encoding we write decodes back to the same pixels; floats keep their bits
    /// (invalid `inf` round-trips through NaN); a PNG round-trips.
    #[test]
    fn images_round_trip() {
        let lim = ImageLimits::default();
        let rgb = RgbImage::from_fn(7, 5, |x, y| image::Rgb([x as u8 * 30, y as u8 * 40, 7]));
        let m = decode::<RawImage>(&encode(&raw_rgb(&rgb, 5, "cam")), "t").unwrap();
        assert_eq!(decode_raw_image(&m, &lim, "t").unwrap(), Decoded::Rgb(rgb.clone()));
        let grey = GrayImage::from_fn(7, 5, |x, y| image::Luma([(x * y) as u8]));
        assert_eq!(
            decode_raw_image(&raw_mono(&grey, 5, "cam"), &lim, "t").unwrap(),
            Decoded::Grey(grey)
        );
        let mut f = FloatImage::from_fn(4, 3, |x, y| image::Luma([x as f32 + 0.25 * y as f32]));
        f.put_pixel(1, 1, image::Luma([f32::INFINITY]));
        assert_eq!(decode_raw_image(&raw_f32(&f, 5, "d"), &lim, "t").unwrap(), Decoded::Float(f));
        let png = png_image(&DynamicImage::ImageRgb8(rgb.clone()), 9, "cam").unwrap();
        assert_eq!(decode_compressed_image(&png, &lim, "t").unwrap(), Decoded::Rgb(rgb));
        assert_eq!(nanos(&png.timestamp.unwrap()), 9);
        // bgr8 swaps channels.
        let bgr = RawImage {
            width: 1,
            height: 1,
            encoding: "bgr8".into(),
            step: 3,
            data: vec![1u8, 2, 3].into(),
            ..Default::default()
        };
        assert_eq!(
            decode_raw_image(&bgr, &lim, "t").unwrap(),
            Decoded::Rgb(RgbImage::from_raw(1, 1, vec![3, 2, 1]).unwrap())
        );
    }

    /// Claimed sizes above the limits, short data, a small step and unknown encodings are clear
    /// errors naming the message, before any allocation.
    #[test]
    fn bad_raw_images_are_refused_with_the_reason() {
        let lim = ImageLimits::default();
        let m = |w, h, enc: &str, step, n: usize| RawImage {
            width: w,
            height: h,
            encoding: enc.into(),
            step,
            data: vec![0u8; n].into(),
            ..Default::default()
        };
        let e = |r: RawImage| decode_raw_image(&r, &lim, "/left/image").unwrap_err().to_string();
        assert!(e(m(100_000, 100_000, "rgb8", 300_000, 10)).contains("above the limit"));
        assert!(e(m(10, 10, "rgb8", 30, 299)).contains("needs 300 bytes"));
        assert!(e(m(10, 10, "rgb8", 20, 300)).contains("step 20"));
        assert!(e(m(10, 10, "yuv9", 30, 300)).contains("unsupported raw encoding"));
        assert!(e(m(0, 10, "mono8", 0, 0)).contains("empty"));
        let jpeg = CompressedImage {
            format: "jpeg".into(),
            data: vec![0xFF, 0xD8].into(),
            ..Default::default()
        };
        assert!(
            decode_compressed_image(&jpeg, &lim, "/l")
                .unwrap_err()
                .to_string()
                .contains("PNG only")
        );
        assert!(
            decode_raw_image(&m(10, 10, "rgb8", 30, 300), &lim, "x").is_ok(),
            "exactly enough data is fine"
        );
    }

    /// A ROS 2 CDR image (little endian, with padding after the strings) decodes to its pixels
    /// and stamp; a truncated one is an error.
    #[test]
    fn ros2_image_cdr_decodes() {
        let mut b = vec![0u8, 1, 0, 0];
        let mut body = Vec::new();
        let pad = |v: &mut Vec<u8>, n: usize| {
            while !v.len().is_multiple_of(n) {
                v.push(0)
            }
        };
        body.extend_from_slice(&12i32.to_le_bytes());
        body.extend_from_slice(&5u32.to_le_bytes());
        {
            let s = "cam\0";
            body.extend_from_slice(&(s.len() as u32).to_le_bytes());
            body.extend_from_slice(s.as_bytes());
        }
        pad(&mut body, 4);
        body.extend_from_slice(&2u32.to_le_bytes()); // height
        body.extend_from_slice(&3u32.to_le_bytes()); // width
        let enc = "mono8\0";
        body.extend_from_slice(&(enc.len() as u32).to_le_bytes());
        body.extend_from_slice(enc.as_bytes());
        body.push(0); // is_bigendian
        pad(&mut body, 4);
        body.extend_from_slice(&3u32.to_le_bytes()); // step
        body.extend_from_slice(&6u32.to_le_bytes());
        body.extend_from_slice(&[1, 2, 3, 4, 5, 6]);
        b.extend_from_slice(&body);
        let (stamp, frame, img) = decode_ros2_image(&b, &ImageLimits::default(), "/ros").unwrap();
        assert_eq!((stamp, frame.as_str()), (12_000_000_005, "cam"));
        assert_eq!(img, Decoded::Grey(GrayImage::from_raw(3, 2, vec![1, 2, 3, 4, 5, 6]).unwrap()));
        assert!(decode_ros2_image(&b[..b.len() - 2], &ImageLimits::default(), "/ros").is_err());
    }

    /// A stereo calibration written as two `CameraCalibration`s (rectification rotations and the
    /// right projection's `Tx`) comes back with the same cameras and `left_from_right` (1e-9).
    #[test]
    fn stereo_calibration_round_trips_through_camera_calibrations() {
        let calib = crate::fuzz::housing_calibration();
        let rect = uw_core::rectify::stereo_rectify(&calib, &Default::default()).unwrap();
        let (msg_l, msg_r) = calibration_messages(&rect, 0);
        let back = stereo_from_calibrations(&msg_l, &msg_r, calib.depth_m).unwrap();
        assert_eq!(back.left, calib.left);
        assert_eq!(back.right, calib.right);
        let d = back.left_from_right.inverse() * calib.left_from_right;
        assert!(d.translation.vector.norm() < 1e-9 && d.rotation.angle() < 1e-9, "{d:?}");
        let mono = CameraCalibration {
            p: vec![msg_r.p[0], 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0],
            ..msg_r
        };
        assert!(
            stereo_from_calibrations(&msg_l, &mono, None)
                .unwrap_err()
                .to_string()
                .contains("--rig")
        );
    }

    /// A mesh survives `SceneUpdate` and a cloud survives `PointCloud` (float32 precision).
    #[test]
    fn mesh_and_cloud_round_trip() {
        let mesh = TriMesh {
            positions: vec![
                Vector3::new(0.0, 0.0, 0.5),
                Vector3::new(0.1, 0.0, 0.5),
                Vector3::new(0.0, 0.1, 0.6),
            ],
            triangles: vec![[0, 1, 2]],
            ..Default::default()
        };
        let u = decode::<SceneUpdate>(
            &encode(&scene_update(&mesh, "m", 1, "camera_left", [1.0; 4])),
            "t",
        )
        .unwrap();
        assert_eq!(mesh_from_scene_update(&u, "t").unwrap(), mesh);
        let mut cloud = UwCloud::from_positions(mesh.positions.clone());
        cloud.colors = Some(vec![[1, 2, 3], [4, 5, 6], [7, 8, 9]]);
        let pts = cloud_points(&point_cloud(&cloud, 1, "camera_left"), "t").unwrap();
        assert_eq!(pts.len(), 3);
        assert_eq!(pts[2], ([0.0, 0.1, 0.6], [7, 8, 9]));
    }
}

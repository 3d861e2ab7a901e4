//! Import (and export) of stereo calibrations in OpenCV's `FileStorage` YAML, as written by
//! `cv::FileStorage` after `stereoCalibrate` (e.g. OpenCV's `stereo_calib.cpp` sample).
//!
//! # Accepted subset
//!
//! ```yaml
//! %YAML:1.0
//! ---
//! image_width: 640          # or  image_size: [ 640, 480 ]  /  imageSize: [ 640, 480 ]
//! image_height: 480
//! M1: !!opencv-matrix       # or K1, cameraMatrix1: left camera matrix, 3x3
//!    rows: 3
//!    cols: 3
//!    dt: d
//!    data: [ 5.2e+02, 0., 3.2e+02, 0., 5.2e+02, 2.4e+02, 0., 0., 1. ]
//! D1: !!opencv-matrix       # or distCoeffs1: 4, 5, 8, 12 or 14 coefficients (1xN or Nx1)
//!    ...
//! M2, D2 (K2, cameraMatrix2, distCoeffs2): the right camera
//! R: !!opencv-matrix        # 3x3 rotation, right_from_left (x_right = R x_left + T)
//! T: !!opencv-matrix        # 3x1 translation in the units of the board's object points
//! ```
//!
//! Other keys (`R1`, `P1`, `Q`, `E`, `F`, strings, nested maps) are ignored. `data` may span
//! lines. OpenCV's `R, T` map left-camera coordinates into the right camera, so the rig's
//! `left_from_right` is their inverse. `T` is in whatever unit the object points had (often mm);
//! [`OpenCvImportOptions::translation_unit_m`] converts it to metres.

use crate::camera::{Distortion, PinholeCamera};
use crate::error::{Error, Result};
use crate::pose::isometry_from_rt;
use crate::rig::StereoCalibration;
use nalgebra::{Matrix3, Vector3};
use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::Path;

/// How to interpret an OpenCV stereo calibration file.
#[derive(Debug, Clone, PartialEq)]
pub struct OpenCvImportOptions {
    /// Metres per unit of `T` (1.0 if the board was given in metres, 0.001 for millimetres).
    pub translation_unit_m: f64,
    /// Image size `(width, height)` to use when the file has none (or to override it).
    pub image_size: Option<(u32, u32)>,
    /// Working depth to tag the calibration with (`None`: in-air calibration).
    pub depth_m: Option<f64>,
}

impl Default for OpenCvImportOptions {
    fn default() -> Self {
        OpenCvImportOptions { translation_unit_m: 1.0, image_size: None, depth_m: None }
    }
}

/// One top-level entry of the file.
#[derive(Debug, Clone, PartialEq)]
enum Node {
    /// A scalar, as written.
    Scalar(String),
    /// A flow sequence `[a, b, ...]`.
    Seq(Vec<String>),
    /// A `!!opencv-matrix` (or another tagged / nested map): its fields, with their lines.
    Map { tag: String, fields: HashMap<String, (usize, String)> },
}

#[derive(Debug)]
struct Entry {
    line: usize,
    node: Node,
}

/// The parsed top level of a FileStorage YAML file.
#[derive(Debug)]
struct Document {
    entries: HashMap<String, Entry>,
}

fn strip_comment(s: &str) -> &str {
    // '#' starts a comment outside quotes; FileStorage never writes '#' inside numbers.
    let mut in_quote = false;
    for (i, c) in s.char_indices() {
        match c {
            '"' => in_quote = !in_quote,
            '#' if !in_quote => return &s[..i],
            _ => {}
        }
    }
    s
}

/// Collects a flow sequence starting at `first` (which contains `[`), reading more lines from
/// `lines` until the closing `]`.
fn flow_sequence<'a>(
    first: &str,
    start_line: usize,
    lines: &mut std::iter::Peekable<impl Iterator<Item = (usize, &'a str)>>,
    what: &str,
) -> std::result::Result<Vec<String>, String> {
    let mut text = first.trim().to_string();
    // Only the newest line can hold the `]` (re-scanning all of `text` would be quadratic).
    let mut closed = text.contains(']');
    while !closed {
        match lines.next() {
            Some((_, l)) => {
                let l = strip_comment(l).trim();
                closed = l.contains(']');
                text.push(' ');
                text.push_str(l);
            }
            None => {
                return Err(format!("line {start_line}: `{what}`: `[` is never closed with `]`"));
            }
        }
    }
    let open =
        text.find('[').ok_or_else(|| format!("line {start_line}: `{what}`: expected `[`"))?;
    let close = text.rfind(']').filter(|&c| c > open).unwrap_or(text.len());
    Ok(text[open + 1..close]
        .split(',')
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .collect())
}

fn parse_document(text: &str) -> std::result::Result<Document, String> {
    let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l)).peekable();
    match lines.peek() {
        Some((_, l)) if l.trim_start().starts_with("%YAML") => {
            lines.next();
        }
        _ => {
            return Err("line 1: expected the OpenCV FileStorage header `%YAML:1.0` (is this an OpenCV YAML file? \
                        XML and JSON FileStorage files are not supported; re-save as .yml)"
                .into());
        }
    }
    let mut entries: HashMap<String, Entry> = HashMap::new();
    while let Some((ln, raw)) = lines.next() {
        let line = strip_comment(raw);
        if line.trim().is_empty() || line.trim() == "---" || line.trim() == "..." {
            continue;
        }
        if line.starts_with(' ') || line.starts_with('\t') {
            // Indented lines that do not belong to a matrix we are reading: part of an ignored
            // nested structure.
            continue;
        }
        let (key, rest) = line
            .split_once(':')
            .ok_or_else(|| format!("line {ln}: expected `key: value`, got `{}`", line.trim()))?;
        let key = key.trim().trim_matches('"').to_string();
        let rest = rest.trim();
        let node = if rest.starts_with("!!") || rest.is_empty() || rest == "{" {
            let tag = rest.trim_start_matches("!!").trim().to_string();
            let mut fields = HashMap::new();
            while let Some(&(fl, next)) = lines.peek() {
                let next_c = strip_comment(next);
                if next_c.trim().is_empty() {
                    lines.next();
                    continue;
                }
                if !(next_c.starts_with(' ') || next_c.starts_with('\t')) {
                    break;
                }
                lines.next();
                let Some((fk, fv)) = next_c.split_once(':') else { continue };
                let fk = fk.trim().to_string();
                let fv = fv.trim();
                let value = if fv.starts_with('[') {
                    flow_sequence(fv, fl, &mut lines, &format!("{key}.{fk}"))?.join(",")
                } else {
                    fv.to_string()
                };
                fields.insert(fk, (fl, value));
            }
            Node::Map { tag, fields }
        } else if rest.starts_with('[') {
            Node::Seq(flow_sequence(rest, ln, &mut lines, &key)?)
        } else {
            Node::Scalar(rest.trim_matches('"').to_string())
        };
        if let Some(first) = entries.get(&key) {
            return Err(format!(
                "line {ln}: key `{key}` appears again (first on line {}); keep one of them",
                first.line
            ));
        }
        entries.insert(key, Entry { line: ln, node });
    }
    Ok(Document { entries })
}

fn parse_number(s: &str, what: &str, line: usize) -> std::result::Result<f64, String> {
    // FileStorage writes non-finite values as .nan / .inf / -.inf.
    let v = match s.trim() {
        ".nan" | ".NaN" | ".NAN" => f64::NAN,
        ".inf" | ".Inf" | "+.inf" => f64::INFINITY,
        "-.inf" | "-.Inf" => f64::NEG_INFINITY,
        t => {
            t.parse::<f64>().map_err(|_| format!("line {line}: `{what}`: `{t}` is not a number"))?
        }
    };
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("line {line}: `{what}` is {v}; the calibration that wrote this file failed"))
    }
}

/// A matrix read from the document.
struct Mat {
    rows: usize,
    cols: usize,
    data: Vec<f64>,
}

impl Document {
    fn find(&self, names: &[&str]) -> Option<(&str, &Entry)> {
        names.iter().find_map(|n| self.entries.get_key_value(*n).map(|(k, e)| (k.as_str(), e)))
    }

    fn matrix(&self, names: &[&str], meaning: &str) -> std::result::Result<(String, Mat), String> {
        let (key, entry) = self.find(names).ok_or_else(|| {
            format!(
                "missing key `{}` ({meaning}); also accepted: {}",
                names[0],
                names[1..].join(", ")
            )
        })?;
        let Node::Map { tag, fields } = &entry.node else {
            return Err(format!(
                "line {}: `{key}` must be a `!!opencv-matrix` with rows, cols, dt, data",
                entry.line
            ));
        };
        if tag != "opencv-matrix" {
            return Err(format!(
                "line {}: `{key}` has tag `!!{tag}`, expected `!!opencv-matrix`",
                entry.line
            ));
        }
        let field = |f: &str| {
            fields.get(f).ok_or_else(|| format!("line {}: `{key}` has no `{f}` field", entry.line))
        };
        let int = |f: &str| -> std::result::Result<usize, String> {
            let (l, v) = field(f)?;
            v.parse::<usize>()
                .map_err(|_| format!("line {l}: `{key}.{f}`: `{v}` is not a non-negative integer"))
        };
        let rows = int("rows")?;
        let cols = int("cols")?;
        let (dl, dt) = field("dt")?;
        if !matches!(dt.as_str(), "d" | "f" | "i" | "s" | "u" | "c" | "w") {
            return Err(format!(
                "line {dl}: `{key}.dt`: unsupported element type `{dt}` (expected d or f)"
            ));
        }
        let (l, data) = field("data")?;
        let data: Vec<f64> = data
            .split(',')
            .map(|s| s.trim())
            .filter(|s| !s.is_empty())
            .enumerate()
            .map(|(i, s)| parse_number(s, &format!("{key}.data[{i}]"), *l))
            .collect::<std::result::Result<_, _>>()?;
        if rows.checked_mul(cols) != Some(data.len()) {
            let product = rows
                .checked_mul(cols)
                .map_or("more than this machine can count".to_string(), |n| n.to_string());
            return Err(format!(
                "line {l}: `{key}.data` has {} numbers but rows x cols = {rows} x {cols} = {product}",
                data.len(),
            ));
        }
        Ok((key.to_string(), Mat { rows, cols, data }))
    }

    fn integer(&self, names: &[&str]) -> std::result::Result<Option<u32>, String> {
        match self.find(names) {
            None => Ok(None),
            Some((k, e)) => match &e.node {
                Node::Scalar(s) => s.parse::<u32>().map(Some).map_err(|_| {
                    format!("line {}: `{k}`: `{s}` is not a positive integer", e.line)
                }),
                _ => Err(format!("line {}: `{k}` must be an integer", e.line)),
            },
        }
    }

    fn image_size(&self) -> std::result::Result<Option<(u32, u32)>, String> {
        if let Some((k, e)) = self.find(&["image_size", "imageSize", "image_Size", "img_size"]) {
            let items: Vec<String> = match &e.node {
                Node::Seq(v) => v.clone(),
                Node::Map { fields, .. } => fields
                    .get("data")
                    .map(|d| d.1.split(',').map(|s| s.trim().to_string()).collect())
                    .unwrap_or_default(),
                Node::Scalar(s) => vec![s.clone()],
            };
            if items.len() != 2 {
                return Err(format!(
                    "line {}: `{k}` must be [width, height], got {} values",
                    e.line,
                    items.len()
                ));
            }
            // `as u32` below is exact: the filter keeps integers in 1..=u32::MAX only.
            let side = |s: &str| {
                s.parse::<f64>()
                    .ok()
                    .filter(|v| (1.0..=u32::MAX as f64).contains(v) && v.fract() == 0.0)
            };
            let (w, h) = (side(&items[0]), side(&items[1]));
            return match (w, h) {
                (Some(w), Some(h)) => Ok(Some((w as u32, h as u32))),
                _ => Err(format!(
                    "line {}: `{k}`: [{}, {}] is not a positive integer size",
                    e.line, items[0], items[1]
                )),
            };
        }
        let w = self.integer(&["image_width", "imageWidth", "width"])?;
        let h = self.integer(&["image_height", "imageHeight", "height"])?;
        match (w, h) {
            (Some(w), Some(h)) => Ok(Some((w, h))),
            (None, None) => Ok(None),
            _ => Err("only one of image_width / image_height is given; give both".into()),
        }
    }
}

fn camera_from(
    doc: &Document,
    k_names: &[&str],
    d_names: &[&str],
    side: &str,
    size: (u32, u32),
) -> std::result::Result<PinholeCamera, String> {
    let (kk, k) = doc.matrix(k_names, &format!("{side} camera matrix, 3x3"))?;
    if k.rows != 3 || k.cols != 3 {
        return Err(format!("`{kk}` must be 3x3, got {}x{}", k.rows, k.cols));
    }
    let m = &k.data;
    if m[1].abs() > 1e-9 * m[0].abs() {
        return Err(format!(
            "`{kk}` has skew {} (element [0][1]); skewed pixels are not supported",
            m[1]
        ));
    }
    if m[3] != 0.0 || m[6] != 0.0 || m[7] != 0.0 || (m[8] - 1.0).abs() > 1e-12 {
        return Err(format!("`{kk}` is not a camera matrix [fx 0 cx; 0 fy cy; 0 0 1]"));
    }
    let (dk, d) =
        doc.matrix(d_names, &format!("{side} distortion coefficients k1 k2 p1 p2 [k3 ...]"))?;
    if d.rows != 1 && d.cols != 1 {
        return Err(format!("`{dk}` must be a row or column vector, got {}x{}", d.rows, d.cols));
    }
    let dist = Distortion::from_opencv(&d.data).map_err(|e| format!("`{dk}`: {e}"))?;
    let cam = PinholeCamera {
        width: size.0,
        height: size.1,
        fx: m[0],
        fy: m[4],
        cx: m[2],
        cy: m[5],
        distortion: dist,
    };
    crate::rig::validate_camera_extent(&cam, &kk).map_err(|e| e.to_string())?;
    Ok(cam)
}

/// Largest OpenCV calibration file [`load_opencv_stereo`] and
/// [`stereo_calibration_from_opencv_yaml`] accept, bytes (a stereo calibration is a few
/// kilobytes; files that also hold rectification maps are refused).
pub const MAX_OPENCV_FILE_BYTES: usize = 16 << 20;

/// Parses an OpenCV stereo calibration (FileStorage YAML text). `source` names the file in errors.
///
/// # Limits
///
/// Text longer than [`MAX_OPENCV_FILE_BYTES`] is refused unparsed; parsing takes time and
/// memory linear in the text. Errors name the key and line: missing keys, duplicate keys,
/// `rows x cols` that does not match the number of values (or overflows), non-numbers, `.nan`
/// / `.inf`. The result must pass [`StereoCalibration::validate`] (finite, in-range intrinsics;
/// see [`crate::rig::validate_camera_extent`] for the bounds on absurd values).
pub fn stereo_calibration_from_opencv_yaml(
    text: &str,
    source: &Path,
    opts: &OpenCvImportOptions,
) -> Result<StereoCalibration> {
    let fail = |reason: String| Error::Format { path: source.into(), reason };
    if text.len() > MAX_OPENCV_FILE_BYTES {
        return Err(fail(format!("more than {MAX_OPENCV_FILE_BYTES} bytes; {TOO_BIG_HINT}")));
    }
    let doc = parse_document(text).map_err(fail)?;
    let size = match opts.image_size {
        Some(s) => s,
        None => doc.image_size().map_err(fail)?.ok_or_else(|| {
            fail("missing image size: add `image_width` and `image_height` (or `image_size: [w, h]`), \
                  or give it on the command line (--image-size WxH)"
                .into())
        })?,
    };
    let left = camera_from(
        &doc,
        &["M1", "K1", "cameraMatrix1", "camera_matrix_1"],
        &["D1", "distCoeffs1", "dist_coeffs_1"],
        "left",
        size,
    )
    .map_err(fail)?;
    let right = camera_from(
        &doc,
        &["M2", "K2", "cameraMatrix2", "camera_matrix_2"],
        &["D2", "distCoeffs2", "dist_coeffs_2"],
        "right",
        size,
    )
    .map_err(fail)?;
    let (rk, r) = doc.matrix(&["R"], "rotation right_from_left, 3x3").map_err(fail)?;
    if r.rows != 3 || r.cols != 3 {
        return Err(fail(format!("`{rk}` must be 3x3, got {}x{}", r.rows, r.cols)));
    }
    let (tk, t) = doc.matrix(&["T"], "translation right_from_left, 3x1").map_err(fail)?;
    if t.data.len() != 3 || (t.rows != 1 && t.cols != 1) {
        return Err(fail(format!("`{tk}` must be 3x1, got {}x{}", t.rows, t.cols)));
    }
    crate::error::ensure_positive("translation_unit_m", opts.translation_unit_m)?;
    let rot = Matrix3::from_row_slice(&r.data);
    let tr = Vector3::from_column_slice(&t.data) * opts.translation_unit_m;
    if tr.norm() == 0.0 {
        return Err(fail(format!(
            "`{tk}` is zero: the two cameras are at the same place; a stereo calibration needs a baseline"
        )));
    }
    let right_from_left = isometry_from_rt(&rot, &tr, "R/T").map_err(|e| fail(e.to_string()))?;
    if let Some(d) = opts.depth_m {
        crate::error::ensure_positive("depth_m", d)?;
    }
    let rms = doc.find(&["rms", "RMS", "reprojection_error", "avg_reprojection_error"]).and_then(
        |(_, e)| match &e.node {
            Node::Scalar(s) => s.parse::<f64>().ok().filter(|v| v.is_finite() && *v >= 0.0),
            _ => None,
        },
    );
    let cal = StereoCalibration {
        depth_m: opts.depth_m,
        left,
        right,
        left_from_right: right_from_left.inverse(),
        rms_px: rms,
        uncertainty: None,
    };
    cal.validate("").map_err(|e| fail(e.to_string()))?;
    Ok(cal)
}

const TOO_BIG_HINT: &str = "an OpenCV stereo calibration is a few kilobytes: save only M1 D1 M2 D2 R T (and the image size)";

/// Reads an OpenCV stereo calibration file (see the module docs and
/// [`stereo_calibration_from_opencv_yaml`] for the limits).
pub fn load_opencv_stereo(
    path: impl AsRef<Path>,
    opts: &OpenCvImportOptions,
) -> Result<StereoCalibration> {
    let path = path.as_ref();
    let bytes = crate::rig::read_capped(path, MAX_OPENCV_FILE_BYTES, TOO_BIG_HINT)?;
    let text = String::from_utf8(bytes).map_err(|e| Error::Format {
        path: path.into(),
        reason: format!("not UTF-8 text ({e}); expected OpenCV FileStorage YAML"),
    })?;
    stereo_calibration_from_opencv_yaml(&text, path, opts)
}

/// Writes `cal` as OpenCV FileStorage YAML (`image_width`, `image_height`, `M1`, `D1`, `M2`, `D2`,
/// `R`, `T` with `T` in metres), readable by `cv::FileStorage` and by
/// [`stereo_calibration_from_opencv_yaml`]. Both cameras must have the same image size.
pub fn stereo_calibration_to_opencv_yaml(cal: &StereoCalibration) -> Result<String> {
    if (cal.left.width, cal.left.height) != (cal.right.width, cal.right.height) {
        return Err(Error::Mismatch(format!(
            "OpenCV stereo files hold one image size; left is {}x{}, right {}x{}",
            cal.left.width, cal.left.height, cal.right.width, cal.right.height
        )));
    }
    let mut s = String::from("%YAML:1.0\n---\n");
    let _ = writeln!(s, "image_width: {}\nimage_height: {}", cal.left.width, cal.left.height);
    let mat = |s: &mut String, name: &str, rows: usize, cols: usize, data: &[f64]| {
        let items: Vec<String> = data.iter().map(|v| format!("{v:e}")).collect();
        let _ = writeln!(
            s,
            "{name}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: [ {} ]",
            items.join(", ")
        );
    };
    for (m, d, cam) in [("M1", "D1", &cal.left), ("M2", "D2", &cal.right)] {
        let k = cam.k_matrix();
        let kd: Vec<f64> = (0..9).map(|i| k[(i / 3, i % 3)]).collect();
        mat(&mut s, m, 3, 3, &kd);
        mat(&mut s, d, 1, 5, &cam.distortion.to_opencv());
    }
    let rl = cal.left_from_right.inverse();
    let r = rl.rotation.to_rotation_matrix();
    let rd: Vec<f64> = (0..9).map(|i| r[(i / 3, i % 3)]).collect();
    mat(&mut s, "R", 3, 3, &rd);
    mat(&mut s, "T", 3, 1, rl.translation.vector.as_slice());
    if let Some(rms) = cal.rms_px {
        let _ = writeln!(s, "rms: {rms:e}");
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    const FIXTURE: &str = include_str!("../tests/data/opencv_stereo.yml");

    fn load(text: &str) -> Result<StereoCalibration> {
        stereo_calibration_from_opencv_yaml(
            text,
            Path::new("stereo.yml"),
            &OpenCvImportOptions { translation_unit_m: 0.001, ..Default::default() },
        )
    }

    #[test]
    fn fixture_imports_with_opencv_conventions() {
        // Property: the hand-written OpenCV file gives the stated intrinsics exactly and a
        // left_from_right that is the inverse of (R, T) (T in mm -> m), to 1e-12.
        let c = load(FIXTURE).unwrap();
        assert_eq!((c.left.width, c.left.height), (1280, 1024));
        assert_eq!(c.left.fx, 1.1056e3);
        assert_eq!(c.right.cy, 5.1043e2);
        assert_eq!(c.left.distortion.k3, -1.2e-2);
        assert_eq!(c.right.distortion.p2, 3.1e-4);
        let right_from_left = c.left_from_right.inverse();
        assert!(
            (right_from_left.translation.vector - Vector3::new(-0.12034, 0.00051, 0.00102)).norm()
                < 1e-12
        );
        assert!((c.baseline_m() - 0.120_35).abs() < 1e-4);
        assert_eq!(c.rms_px, Some(0.2314));
    }

    #[test]
    fn export_then_import_round_trips() {
        // Property: import -> export -> import reproduces every parameter to 1e-12 relative.
        let c = load(FIXTURE).unwrap();
        let text = stereo_calibration_to_opencv_yaml(&c).unwrap();
        let back = stereo_calibration_from_opencv_yaml(
            &text,
            Path::new("x.yml"),
            &OpenCvImportOptions::default(),
        )
        .unwrap();
        for (a, b) in [(&c.left, &back.left), (&c.right, &back.right)] {
            assert_eq!((a.width, a.height), (b.width, b.height));
            let va = crate::calib::zhang::intrinsics_vector(a);
            let vb = crate::calib::zhang::intrinsics_vector(b);
            for (x, y) in va.iter().zip(vb) {
                assert!((x - y).abs() <= 1e-12 * x.abs().max(1e-3), "{x} vs {y}");
            }
        }
        assert!(
            (c.left_from_right.to_homogeneous() - back.left_from_right.to_homogeneous())
                .abs()
                .max()
                < 1e-12
        );
        assert_eq!(c.rms_px, back.rms_px);
    }

    #[test]
    fn broken_files_give_errors_naming_the_field_and_line() {
        // Property: each kind of damage yields an error naming the key (and line where there is one).
        let cases: [(String, &[&str]); 7] = [
            (FIXTURE.replace("D2:", "X2:"), &["missing key `D2`", "right distortion"]),
            (
                FIXTURE.replace(
                    "rows: 3\n   cols: 3\n   dt: d\n   data: [ 9.99",
                    "rows: 3\n   cols: 2\n   dt: d\n   data: [ 9.99",
                ),
                &["R.data", "3 x 2"],
            ),
            (FIXTURE.replace("5.1043e+02", ".nan"), &["M2.data[5]", "NaN"]),
            (FIXTURE.replace("-1.2034000000000000e+02", "abc"), &["T.data[0]", "not a number"]),
            (FIXTURE.replace("%YAML:1.0", "{"), &["line 1", "%YAML"]),
            (FIXTURE.replace("image_width: 1280\n", ""), &["image_height"]),
            (FIXTURE.replace("   data: [ 9.99", "   data: [ -9.99"), &["R/T", "orthonormal"]),
        ];
        for (text, needles) in &cases {
            let err = load(text).unwrap_err().to_string();
            for n in *needles {
                assert!(err.contains(n), "error `{err}` lacks `{n}`");
            }
            assert!(err.contains("stereo.yml"), "{err}");
        }
        // A data list that runs past its line still parses; one that never closes is an error.
        let err = load(&FIXTURE.replace("1.0200000000000000e+00 ]", "1.0200000000000000e+00"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("never closed"), "{err}");
    }
}

//! Stereo rig files: the physical (exact) description of a rig and the calibrations made with it.
//!
//! A rig file is versioned JSON:
//!
//! ```json
//! {
//!   "format": "uw-rig",
//!   "version": 1,
//!   "name": "housing",
//!   "physical": { "left": {...Housing}, "right": {...Housing}, "left_from_right": {...Pose},
//!                 "projector": { "housing": {...}, "left_from_projector": {...} } },
//!   "calibrations": [ { "depth_m": 0.6, "left": {...}, "right": {...}, "left_from_right": {...} } ]
//! }
//! ```
//!
//! `physical` is the exact refractive model (what the simulator renders with and what exact
//! triangulation uses); `calibrations` are central-camera approximations, each made (or fitted)
//! at one working depth. Either may be absent, but not both.

use crate::camera::PinholeCamera;
use crate::error::{Error, Result};
use crate::refraction::Housing;
use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The format tag written into every rig file.
pub const RIG_FORMAT: &str = "uw-rig";
/// The rig file version this build writes and reads.
pub const RIG_VERSION: u32 = 1;
/// Largest rig file [`Rig::load`] and [`Rig::from_json`] accept, bytes.
pub const MAX_RIG_FILE_BYTES: usize = 4 << 20;

/// A projector mounted on the rig.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ProjectorMount {
    /// The projector optics (its "image" is the pattern) and its port.
    pub housing: Housing,
    /// Pose of the projector in the left camera frame.
    #[serde(with = "crate::pose::serde_isometry")]
    pub left_from_projector: Isometry3<f64>,
}

impl ProjectorMount {
    /// The ray that pattern pixel `pattern_px` emits into the water, in the left camera frame
    /// (exact refraction through the projector's port; `None` for total internal reflection).
    pub fn ray_in_left(&self, pattern_px: nalgebra::Vector2<f64>) -> Option<crate::camera::Ray> {
        use crate::camera::CameraModel;
        let r = self.housing.backproject(pattern_px)?;
        Some(crate::camera::Ray {
            origin: self.left_from_projector.transform_point(&r.origin.into()).coords,
            dir: self.left_from_projector.transform_vector(&r.dir),
        })
    }

    /// The pattern pixel that lights the water point `p_left` (left camera frame), exactly;
    /// `None` if no light path from the projector reaches it.
    pub fn pattern_pixel(&self, p_left: &nalgebra::Vector3<f64>) -> Option<nalgebra::Vector2<f64>> {
        use crate::camera::CameraModel;
        let p = self.left_from_projector.inverse_transform_point(&(*p_left).into()).coords;
        self.housing.project(&p)
    }
}

/// The exact physical description of a stereo rig.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PhysicalRig {
    /// Left camera and its port.
    pub left: Housing,
    /// Right camera and its port.
    pub right: Housing,
    /// Pose of the right camera in the left camera frame.
    #[serde(with = "crate::pose::serde_isometry")]
    pub left_from_right: Isometry3<f64>,
    /// Optional pattern projector.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub projector: Option<ProjectorMount>,
}

/// A central-camera stereo calibration, valid around `depth_m`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StereoCalibration {
    /// Working depth (metres, along the left optical axis) at which the calibration was made;
    /// `None` for an in-air calibration that holds at every depth.
    pub depth_m: Option<f64>,
    /// Left camera (pinhole + distortion).
    pub left: PinholeCamera,
    /// Right camera (pinhole + distortion).
    pub right: PinholeCamera,
    /// Pose of the right camera in the left camera frame.
    #[serde(with = "crate::pose::serde_isometry")]
    pub left_from_right: Isometry3<f64>,
    /// RMS reprojection error of the stereo fit, pixels, if known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rms_px: Option<f64>,
    /// One standard deviation of every fitted parameter, from the fit's covariance, if known
    /// (absent in rig files written before it was stored, and in calibrations not fitted by
    /// `uw`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub uncertainty: Option<CalibrationUncertainty>,
}

/// One standard deviation of each intrinsic parameter (pixels for `fx fy cx cy`, unitless for
/// the distortion coefficients); `None` for a parameter held fixed in the fit.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[allow(missing_docs)] // the fields are the intrinsics of `PinholeCamera`, named the same
pub struct IntrinsicsStd {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fx: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fy: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cx: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cy: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub k1: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub k2: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub p1: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub p2: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub k3: Option<f64>,
}

impl IntrinsicsStd {
    /// From values in `fx fy cx cy k1 k2 p1 p2 k3` order.
    pub fn from_array(v: [Option<f64>; 9]) -> Self {
        let [fx, fy, cx, cy, k1, k2, p1, p2, k3] = v;
        IntrinsicsStd { fx, fy, cx, cy, k1, k2, p1, p2, k3 }
    }

    /// The values in `fx fy cx cy k1 k2 p1 p2 k3` order.
    pub fn to_array(&self) -> [Option<f64>; 9] {
        [self.fx, self.fy, self.cx, self.cy, self.k1, self.k2, self.p1, self.p2, self.k3]
    }
}

/// Standard deviations of a stereo calibration's parameters from the covariance of its final
/// fit (`σ² (JᵀJ)⁻¹`, as OpenCV's `calibrateCameraExtended` reports them). They measure how
/// well the views determine each parameter given the corners' scatter; a systematic error
/// (the wrong distortion model, a bent board, refraction not captured by the model) is not in
/// them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibrationUncertainty {
    /// Left camera.
    pub left: IntrinsicsStd,
    /// Right camera.
    pub right: IntrinsicsStd,
    /// Rotation of `left_from_right`: standard deviations of its rotation vector's components
    /// (right-from-left, as fitted), degrees.
    pub rotation_deg: [f64; 3],
    /// Translation of `left_from_right` (right-from-left, as fitted), metres.
    pub translation_m: [f64; 3],
    /// Baseline (distance between the projection centres), metres.
    pub baseline_m: f64,
    /// The fitted distortion terms, e.g. `k1 k2` or `k1 k2 k3 p1 p2`.
    #[serde(default)]
    pub distortion_model: String,
}

impl StereoCalibration {
    /// Distance between the two projection centres, metres.
    pub fn baseline_m(&self) -> f64 {
        self.left_from_right.translation.vector.norm()
    }

    /// Checks every field; `prefix` names the calibration in errors (`calibrations[1]` gives
    /// `calibrations[1].left.fx`). Beyond [`PinholeCamera::validate`] each camera must pass
    /// [`validate_camera_extent`]; the depth must be `> 0`, the RMS error `>= 0` and the
    /// baseline `> 0`.
    pub fn validate(&self, prefix: &str) -> Result<()> {
        let p = |f: &str| if prefix.is_empty() { f.to_string() } else { format!("{prefix}.{f}") };
        if let Some(d) = self.depth_m {
            crate::error::ensure_positive(&p("depth_m"), d)?;
        }
        validate_camera_extent(&self.left, &p("left"))?;
        validate_camera_extent(&self.right, &p("right"))?;
        if let Some(rms) = self.rms_px {
            crate::error::ensure_finite(&p("rms_px"), rms)?;
            if rms < 0.0 {
                return Err(Error::invalid(
                    p("rms_px"),
                    format!("an RMS error is >= 0, got {rms}"),
                ));
            }
        }
        validate_baseline(&self.left_from_right, &p("left_from_right"))
    }
}

/// Most pixels a camera of a rig may have (2²⁸, e.g. 16384 × 16384): more is a broken file,
/// and would make every per-pixel map (rectification, disparity) take gigabytes.
pub const MAX_CAMERA_PIXELS: u64 = 1 << 28;

/// Largest focal length accepted, in multiples of the image's larger side (a field of view of
/// about 0.06°): a bigger one is a unit mistake (millimetres for pixels) or a broken file.
pub const MAX_FOCAL_IN_SIDES: f64 = 1000.0;

/// [`PinholeCamera::validate`], plus the checks that catch numbers which are finite but absurd:
/// at most [`MAX_CAMERA_PIXELS`] pixels, focal lengths at most [`MAX_FOCAL_IN_SIDES`] times the
/// larger image side, and the principal point within one image size of the image (a point
/// further out means the calibration was made at another resolution or is broken). `prefix`
/// names the camera in errors.
pub fn validate_camera_extent(cam: &PinholeCamera, prefix: &str) -> Result<()> {
    cam.validate(prefix)?;
    let p = |f: &str| if prefix.is_empty() { f.to_string() } else { format!("{prefix}.{f}") };
    let (w, h) = (cam.width as f64, cam.height as f64);
    if cam.width as u64 * cam.height as u64 > MAX_CAMERA_PIXELS {
        return Err(Error::invalid(
            p("width/height"),
            format!(
                "image size {}x{} is more than {MAX_CAMERA_PIXELS} pixels; is the file corrupt?",
                cam.width, cam.height
            ),
        ));
    }
    let max_f = MAX_FOCAL_IN_SIDES * w.max(h);
    for (name, f) in [("fx", cam.fx), ("fy", cam.fy)] {
        if f > max_f {
            return Err(Error::invalid(
                p(name),
                format!(
                    "focal length {f} px is more than {MAX_FOCAL_IN_SIDES} times the {}x{} image's larger side; \
                     focal lengths are in pixels (not millimetres)",
                    cam.width, cam.height
                ),
            ));
        }
    }
    for (name, c, side) in [("cx", cam.cx, w), ("cy", cam.cy, h)] {
        if !(-side..=2.0 * side).contains(&c) {
            return Err(Error::invalid(
                p(name),
                format!(
                    "principal point {c} px is more than one image size ({side} px) outside the image; \
                     was the calibration made at another image size?"
                ),
            ));
        }
    }
    Ok(())
}

/// Reads at most `cap` bytes of `path`; a longer file is refused (naming the cap and `hint`)
/// without reading the rest, so a wrong or hostile path cannot exhaust memory.
pub fn read_capped(path: &Path, cap: usize, hint: &str) -> Result<Vec<u8>> {
    use std::io::Read as _;
    let io = |source| Error::Io { path: path.into(), source };
    let file = std::fs::File::open(path).map_err(io)?;
    let mut bytes = Vec::new();
    file.take(cap as u64 + 1).read_to_end(&mut bytes).map_err(io)?;
    if bytes.len() > cap {
        return Err(Error::Format {
            path: path.into(),
            reason: format!("more than {cap} bytes; {hint}"),
        });
    }
    Ok(bytes)
}

fn validate_baseline(left_from_right: &Isometry3<f64>, name: &str) -> Result<()> {
    let b = left_from_right.translation.vector.norm();
    if b.is_nan() || b <= 0.0 {
        return Err(Error::invalid(
            name,
            format!(
                "the two cameras are at the same place (baseline {b} m); a stereo pair needs a baseline > 0"
            ),
        ));
    }
    Ok(())
}

/// A stereo rig file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rig {
    /// Always [`RIG_FORMAT`].
    pub format: String,
    /// File version, [`RIG_VERSION`].
    pub version: u32,
    /// Human-readable name.
    #[serde(default)]
    pub name: String,
    /// Exact refractive description, if known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub physical: Option<PhysicalRig>,
    /// Central-camera calibrations, each tagged with its depth.
    #[serde(default)]
    pub calibrations: Vec<StereoCalibration>,
}

impl Rig {
    /// An empty rig with the current format tag and version.
    pub fn new(name: impl Into<String>) -> Self {
        Rig {
            format: RIG_FORMAT.into(),
            version: RIG_VERSION,
            name: name.into(),
            physical: None,
            calibrations: Vec::new(),
        }
    }

    /// The calibration to use at `working_depth_m`: the depth-tagged (under-water) one whose
    /// depth is nearest. A calibration without a depth (in air) matches any depth, and is used
    /// only when the rig has no depth-tagged one: a rig calibrated in air and then under water
    /// (`calibrate --in-air`, then `--append` without `--fit-port`) rectifies under-water pairs
    /// with the under-water calibration, not with the in-air focal length. Fails if the rig has
    /// none.
    pub fn calibration_for_depth(&self, working_depth_m: f64) -> Result<&StereoCalibration> {
        let tagged = self.calibrations.iter().any(|c| c.depth_m.is_some());
        self.calibrations
            .iter()
            .filter(|c| !tagged || c.depth_m.is_some())
            .min_by(|a, b| {
                let da = a.depth_m.map_or(0.0, |d| (d - working_depth_m).abs());
                let db = b.depth_m.map_or(0.0, |d| (d - working_depth_m).abs());
                da.total_cmp(&db)
            })
            .ok_or_else(|| {
                Error::invalid(
                    "calibrations",
                    "the rig has no calibration; run `uw-recon calibrate` or add one",
                )
            })
    }

    /// Checks versions and every numeric field (see [`StereoCalibration::validate`]) and that
    /// all calibrations and the physical description agree on the image sizes; errors name the
    /// field (`calibrations[1].left.fx`).
    pub fn validate(&self) -> Result<()> {
        if self.format != RIG_FORMAT {
            return Err(Error::invalid(
                "format",
                format!("expected \"{RIG_FORMAT}\", got {:?}", self.format),
            ));
        }
        if self.version != RIG_VERSION {
            return Err(Error::invalid(
                "version",
                format!(
                    "this build reads rig version {RIG_VERSION}, the file has {}",
                    self.version
                ),
            ));
        }
        if self.physical.is_none() && self.calibrations.is_empty() {
            return Err(Error::invalid(
                "physical/calibrations",
                "a rig needs a physical description or a calibration",
            ));
        }
        if let Some(p) = &self.physical {
            p.left.validate("physical.left")?;
            p.right.validate("physical.right")?;
            validate_camera_extent(&p.left.camera, "physical.left.camera")?;
            validate_camera_extent(&p.right.camera, "physical.right.camera")?;
            validate_baseline(&p.left_from_right, "physical.left_from_right")?;
            if let Some(pr) = &p.projector {
                pr.housing.validate("physical.projector.housing")?;
                validate_camera_extent(&pr.housing.camera, "physical.projector.housing.camera")?;
            }
        }
        for (i, c) in self.calibrations.iter().enumerate() {
            c.validate(&format!("calibrations[{i}]"))?;
        }
        // One rig is one camera pair at one resolution: every description must agree on the
        // image sizes (the first one given is the reference).
        let size = |c: &PinholeCamera| (c.width, c.height);
        let mut sizes =
            self.physical.iter().map(|p| ("physical", size(&p.left.camera), size(&p.right.camera)));
        let reference = sizes.next().or_else(|| {
            self.calibrations.first().map(|c| ("calibrations[0]", size(&c.left), size(&c.right)))
        });
        if let Some((ref_name, ref_l, ref_r)) = reference {
            for (i, c) in self.calibrations.iter().enumerate() {
                for (side, got, want) in
                    [("left", size(&c.left), ref_l), ("right", size(&c.right), ref_r)]
                {
                    if got != want {
                        return Err(Error::invalid(
                            format!("calibrations[{i}].{side}.width/height"),
                            format!(
                                "image size {}x{} differs from {ref_name}'s {side} camera ({}x{}); a rig holds one camera \
                                 pair at one resolution: put calibrations made at another image size in their own rig file",
                                got.0, got.1, want.0, want.1
                            ),
                        ));
                    }
                }
            }
        }
        Ok(())
    }

    /// Reads and validates a rig file (at most [`MAX_RIG_FILE_BYTES`]; see [`Rig::from_json`]).
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let bytes = read_capped(
            path,
            MAX_RIG_FILE_BYTES,
            "a rig file is a few kilobytes: is this the right file?",
        )?;
        let text = String::from_utf8(bytes).map_err(|e| Error::Format {
            path: path.into(),
            reason: format!("not UTF-8 text ({e}); a rig file is JSON"),
        })?;
        Self::from_json(&text, path)
    }

    /// Parses and validates rig JSON; `source` names the input in errors.
    ///
    /// # Limits
    ///
    /// Text longer than [`MAX_RIG_FILE_BYTES`] is refused unparsed (rig files are a few
    /// kilobytes). A syntax or type error names the line, column and the text of that line; a
    /// bad value names its field (see [`Rig::validate`]).
    pub fn from_json(text: &str, source: &Path) -> Result<Self> {
        let fail = |reason: String| Error::Format { path: source.into(), reason };
        if text.len() > MAX_RIG_FILE_BYTES {
            return Err(fail(format!(
                "more than {MAX_RIG_FILE_BYTES} bytes; a rig file is a few kilobytes: is this the right file?"
            )));
        }
        let rig: Rig = serde_json::from_str(text).map_err(|e| {
            let line = text.lines().nth(e.line().saturating_sub(1)).unwrap_or("").trim();
            // Control characters of a broken file must not reach the terminal.
            let shown: String = line
                .chars()
                .take(80)
                .map(|c| if c.is_control() { '\u{fffd}' } else { c })
                .collect();
            let more = if line.chars().nth(80).is_some() { "..." } else { "" };
            fail(format!("not a valid uw rig file: {e} (`{shown}{more}`)"))
        })?;
        rig.validate().map_err(|e| fail(e.to_string()))?;
        Ok(rig)
    }

    /// Writes the rig as pretty JSON.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let text = serde_json::to_string_pretty(self).expect("rig serialises");
        std::fs::write(path, text + "\n").map_err(|source| Error::Io { path: path.into(), source })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn calibration(depth_m: Option<f64>) -> StereoCalibration {
        let cam = PinholeCamera::ideal(640, 480, 500.0);
        StereoCalibration {
            depth_m,
            left: cam,
            right: cam,
            left_from_right: Isometry3::new(Vector3::new(0.1, 0.0, 0.0), Vector3::zeros()),
            rms_px: Some(0.2),
            uncertainty: None,
        }
    }

    #[test]
    fn save_load_round_trips_and_nearest_depth_is_picked() {
        let mut rig = Rig::new("t");
        rig.calibrations = vec![calibration(Some(0.4)), calibration(Some(0.7))];
        let dir = std::env::temp_dir().join(format!("uw-rig-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("rig.json");
        rig.save(&path).unwrap();
        let back = Rig::load(&path).unwrap();
        assert_eq!(back.calibrations.len(), 2);
        assert!((back.calibrations[1].left_from_right.translation.x - 0.1).abs() < 1e-15);
        assert_eq!(back.calibration_for_depth(0.5).unwrap().depth_m, Some(0.4));
        assert_eq!(back.calibration_for_depth(0.6).unwrap().depth_m, Some(0.7));
        std::fs::remove_dir_all(&dir).ok();
    }

    /// In a rig holding an in-air (untagged) calibration and under-water (depth-tagged) ones,
    /// every working depth gets the nearest under-water one; the in-air one only serves a rig
    /// that has nothing else.
    #[test]
    fn an_in_air_calibration_does_not_win_over_under_water_ones() {
        let mut rig = Rig::new("t");
        rig.calibrations = vec![calibration(None), calibration(Some(0.4)), calibration(Some(0.8))];
        for (depth, want) in [(0.1, 0.4), (0.5, 0.4), (0.7, 0.8), (3.0, 0.8)] {
            assert_eq!(rig.calibration_for_depth(depth).unwrap().depth_m, Some(want), "{depth}");
        }
        rig.calibrations.truncate(1);
        assert_eq!(rig.calibration_for_depth(0.6).unwrap().depth_m, None);
    }

    #[test]
    fn validation_errors_name_the_field_and_the_version() {
        let mut rig = Rig::new("t");
        rig.calibrations = vec![calibration(Some(0.6)), calibration(Some(-1.0))];
        let e = rig.validate().unwrap_err().to_string();
        assert!(e.contains("calibrations[1].depth_m"), "{e}");
        rig.calibrations[1] = calibration(None);
        rig.calibrations[1].right.cx = f64::NAN;
        assert!(rig.validate().unwrap_err().to_string().contains("calibrations[1].right.cx"));
        let mut rig = Rig::new("t");
        rig.calibrations.push(calibration(None));
        rig.version = 99;
        assert!(rig.validate().unwrap_err().to_string().contains("version"));
        assert!(Rig::new("empty").validate().is_err());
        assert!(Rig::new("empty").calibration_for_depth(0.5).is_err());
    }
}

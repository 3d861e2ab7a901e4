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

/// A projector mounted on the rig.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ProjectorMount {
    /// The projector optics (its "image" is the pattern) and its port.
    pub housing: Housing,
    /// Pose of the projector in the left camera frame.
    #[serde(with = "crate::pose::serde_isometry")]
    pub left_from_projector: Isometry3<f64>,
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
}

impl StereoCalibration {
    /// Distance between the two projection centres, metres.
    pub fn baseline_m(&self) -> f64 {
        self.left_from_right.translation.vector.norm()
    }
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

    /// The calibration to use at `working_depth_m`: the one whose depth is nearest; a calibration
    /// without a depth (in air) matches any depth. Fails if the rig has none.
    pub fn calibration_for_depth(&self, working_depth_m: f64) -> Result<&StereoCalibration> {
        self.calibrations
            .iter()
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

    /// Checks versions and every numeric field; errors name the field (`calibrations[1].left.fx`).
    pub fn validate(&self) -> Result<()> {
        if self.format != RIG_FORMAT {
            return Err(Error::invalid("format", format!("expected \"{RIG_FORMAT}\", got {:?}", self.format)));
        }
        if self.version != RIG_VERSION {
            return Err(Error::invalid(
                "version",
                format!("this build reads rig version {RIG_VERSION}, the file has {}", self.version),
            ));
        }
        if self.physical.is_none() && self.calibrations.is_empty() {
            return Err(Error::invalid("physical/calibrations", "a rig needs a physical description or a calibration"));
        }
        if let Some(p) = &self.physical {
            p.left.validate("physical.left")?;
            p.right.validate("physical.right")?;
            if let Some(pr) = &p.projector {
                pr.housing.validate("physical.projector.housing")?;
            }
        }
        for (i, c) in self.calibrations.iter().enumerate() {
            if let Some(d) = c.depth_m {
                crate::error::ensure_positive(&format!("calibrations[{i}].depth_m"), d)?;
            }
            c.left.validate(&format!("calibrations[{i}].left"))?;
            c.right.validate(&format!("calibrations[{i}].right"))?;
        }
        Ok(())
    }

    /// Reads and validates a rig file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io { path: path.into(), source })?;
        let rig: Rig = serde_json::from_str(&text).map_err(|e| Error::Format {
            path: path.into(),
            reason: format!("not a valid uw rig file: {e}"),
        })?;
        rig.validate().map_err(|e| Error::Format { path: path.into(), reason: e.to_string() })?;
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

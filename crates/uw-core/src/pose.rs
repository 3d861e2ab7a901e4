//! Rigid transforms and their on-disk form.
//!
//! In memory a pose is an [`Isometry3<f64>`] named `b_from_a`. On disk it is
//! `{"rotation": [[r00, r01, r02], [r10, r11, r12], [r20, r21, r22]], "translation_m": [x, y, z]}`
//! with the rotation matrix row-major, which reads the same as OpenCV's `R` and `T`.

use crate::error::{Error, Result};
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// Serialisable form of a rigid transform.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseRecord {
    /// Row-major rotation matrix.
    pub rotation: [[f64; 3]; 3],
    /// Translation in metres.
    pub translation_m: [f64; 3],
}

impl PoseRecord {
    /// From an isometry.
    pub fn from_isometry(iso: &Isometry3<f64>) -> Self {
        let r = iso.rotation.to_rotation_matrix();
        let m = r.matrix();
        PoseRecord {
            rotation: [
                [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
                [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
                [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
            ],
            translation_m: [iso.translation.x, iso.translation.y, iso.translation.z],
        }
    }

    /// To an isometry; fails (naming `name`) if a value is not finite or the matrix is not a
    /// rotation within 1e-6.
    pub fn to_isometry(&self, name: &str) -> Result<Isometry3<f64>> {
        isometry_from_rt(
            &Matrix3::from_fn(|i, j| self.rotation[i][j]),
            &Vector3::from(self.translation_m),
            name,
        )
    }
}

/// Builds `b_from_a` from a rotation matrix and a translation, checking both. The matrix must be
/// orthonormal with determinant +1 within 1e-6; it is re-orthonormalised exactly.
pub fn isometry_from_rt(r: &Matrix3<f64>, t: &Vector3<f64>, name: &str) -> Result<Isometry3<f64>> {
    if r.iter().chain(t.iter()).any(|v| !v.is_finite()) {
        return Err(Error::invalid(name, "rotation and translation must be finite numbers"));
    }
    let err = (r.transpose() * r - Matrix3::identity()).abs().max();
    if err > 1e-6 || (r.determinant() - 1.0).abs() > 1e-6 {
        return Err(Error::invalid(
            name,
            format!(
                "rotation is not orthonormal with det +1 (|RᵀR - I| = {err:.2e}, det = {:.6}); \
                 is it transposed or a reflection?",
                r.determinant()
            ),
        ));
    }
    let rot = Rotation3::from_matrix_eps(r, 1e-12, 100, Rotation3::identity());
    Ok(Isometry3::from_parts(Translation3::from(*t), UnitQuaternion::from_rotation_matrix(&rot)))
}

/// `serde(with = ...)` adapter storing an [`Isometry3<f64>`] as a [`PoseRecord`].
pub mod serde_isometry {
    use super::*;

    /// Serialises as [`PoseRecord`].
    pub fn serialize<S: Serializer>(iso: &Isometry3<f64>, s: S) -> Result<S::Ok, S::Error> {
        PoseRecord::from_isometry(iso).serialize(s)
    }

    /// Deserialises from [`PoseRecord`], rejecting non-rotations.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Isometry3<f64>, D::Error> {
        let rec = PoseRecord::deserialize(d)?;
        rec.to_isometry("pose").map_err(serde::de::Error::custom)
    }
}

/// Rotation about an axis given as a rotation vector (Rodrigues), in radians.
pub fn rotation_from_rodrigues(rvec: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(*rvec)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_record_round_trips_and_rejects_non_rotations() {
        let iso = Isometry3::new(Vector3::new(0.1, -0.02, 0.3), Vector3::new(0.05, -0.2, 0.1));
        let back = PoseRecord::from_isometry(&iso).to_isometry("p").unwrap();
        assert!((back.to_homogeneous() - iso.to_homogeneous()).abs().max() < 1e-12);
        let mut rec = PoseRecord::from_isometry(&iso);
        rec.rotation[0][0] *= -1.0;
        let e = rec.to_isometry("left_from_right").unwrap_err().to_string();
        assert!(e.contains("left_from_right") && e.contains("orthonormal"), "{e}");
        rec.rotation[0][0] = f64::NAN;
        assert!(rec.to_isometry("x").is_err());
    }
}

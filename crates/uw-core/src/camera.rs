//! Central (pinhole) camera with OpenCV's radial-tangential distortion, and the [`CameraModel`]
//! trait shared by central cameras and refractive (axial) housings.
//!
//! # Model
//!
//! A point `X = (x, y, z)` in the camera frame (`z > 0`) has normalised coordinates
//! `(a, b) = (x/z, y/z)`. With `r² = a² + b²` the distorted coordinates are (OpenCV, Brown-Conrady)
//!
//! ```text
//! radial = 1 + k1 r² + k2 r⁴ + k3 r⁶
//! a' = a·radial + 2 p1 a b + p2 (r² + 2a²)
//! b' = b·radial + p1 (r² + 2b²) + 2 p2 a b
//! u  = fx a' + cx,   v = fy b' + cy
//! ```

use crate::error::{Result, ensure_finite, ensure_positive};
use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// A ray in 3D: all points `origin + t * dir` for `t >= 0`. `dir` has unit length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ray {
    /// Start of the ray (for a refractive housing: where it leaves the port into the water).
    pub origin: Vector3<f64>,
    /// Unit direction.
    pub dir: Vector3<f64>,
}

impl Ray {
    /// The point at parameter `t` along the ray.
    pub fn at(&self, t: f64) -> Vector3<f64> {
        self.origin + self.dir * t
    }

    /// Intersection parameter with the plane `n·X = d`, if the ray meets it going forward.
    pub fn intersect_plane(&self, n: &Vector3<f64>, d: f64) -> Option<f64> {
        let denom = n.dot(&self.dir);
        if denom.abs() < 1e-15 {
            return None;
        }
        let t = (d - n.dot(&self.origin)) / denom;
        (t >= 0.0).then_some(t)
    }
}

/// What every camera model (central pinhole, refractive housing, projector) offers: mapping pixels
/// to rays in the scene and scene points to pixels, both in the device's own frame.
pub trait CameraModel {
    /// Image size `(width, height)` in pixels.
    fn image_size(&self) -> (u32, u32);
    /// The ray in the scene medium that images at pixel `px`, in the device frame.
    /// `None` where no such ray exists (e.g. total internal reflection).
    fn backproject(&self, px: Vector2<f64>) -> Option<Ray>;
    /// The pixel at which the scene point `p` (device frame) images; `None` if it is behind the
    /// device or its light cannot reach the sensor. The pixel may lie outside the image.
    fn project(&self, p: &Vector3<f64>) -> Option<Vector2<f64>>;
}

/// OpenCV distortion coefficients (order on disk: `k1, k2, p1, p2, k3`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Distortion {
    /// Radial, r².
    pub k1: f64,
    /// Radial, r⁴.
    pub k2: f64,
    /// Tangential.
    pub p1: f64,
    /// Tangential.
    pub p2: f64,
    /// Radial, r⁶.
    pub k3: f64,
}

impl Distortion {
    /// As OpenCV's 5-vector `(k1, k2, p1, p2, k3)`.
    pub fn to_opencv(&self) -> [f64; 5] {
        [self.k1, self.k2, self.p1, self.p2, self.k3]
    }

    /// From OpenCV's vector; 4, 5 or more coefficients (extra rational terms must be zero).
    pub fn from_opencv(d: &[f64]) -> Result<Self> {
        if d.len() < 4 {
            return Err(crate::Error::invalid(
                "distortion",
                format!("expected at least 4 coefficients (k1 k2 p1 p2 [k3]), got {}", d.len()),
            ));
        }
        if d.len() > 5 && d[5..].iter().any(|&x| x != 0.0) {
            return Err(crate::Error::invalid(
                "distortion",
                "coefficients beyond k3 (rational, thin-prism, tilt models) are not supported",
            ));
        }
        Ok(Distortion {
            k1: d[0],
            k2: d[1],
            p1: d[2],
            p2: d[3],
            k3: d.get(4).copied().unwrap_or(0.0),
        })
    }

    /// True when all coefficients are zero.
    pub fn is_zero(&self) -> bool {
        self.to_opencv().iter().all(|&x| x == 0.0)
    }

    /// Distorts normalised coordinates.
    pub fn distort(&self, n: Vector2<f64>) -> Vector2<f64> {
        let (a, b) = (n.x, n.y);
        let r2 = a * a + b * b;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        Vector2::new(
            a * radial + 2.0 * self.p1 * a * b + self.p2 * (r2 + 2.0 * a * a),
            b * radial + self.p1 * (r2 + 2.0 * b * b) + 2.0 * self.p2 * a * b,
        )
    }

    /// Jacobian of [`Distortion::distort`] with respect to the normalised coordinates.
    pub fn distort_jacobian(&self, n: Vector2<f64>) -> Matrix2<f64> {
        let (a, b) = (n.x, n.y);
        let r2 = a * a + b * b;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        // d radial / d r2
        let dr = self.k1 + r2 * (2.0 * self.k2 + 3.0 * self.k3 * r2);
        let daa = radial + a * dr * 2.0 * a + 2.0 * self.p1 * b + self.p2 * 6.0 * a;
        let dab = a * dr * 2.0 * b + 2.0 * self.p1 * a + self.p2 * 2.0 * b;
        let dba = b * dr * 2.0 * a + self.p1 * 2.0 * a + 2.0 * self.p2 * b;
        let dbb = radial + b * dr * 2.0 * b + self.p1 * 6.0 * b + 2.0 * self.p2 * a;
        Matrix2::new(daa, dab, dba, dbb)
    }

    /// Inverts [`Distortion::distort`] by Newton's method from the undistorted guess.
    /// Returns `None` if it does not converge to `1e-12` (far outside the model's valid field).
    pub fn undistort(&self, d: Vector2<f64>) -> Option<Vector2<f64>> {
        if self.is_zero() {
            return Some(d);
        }
        let mut n = d;
        for _ in 0..50 {
            let r = self.distort(n) - d;
            if r.norm() < 1e-14 {
                return Some(n);
            }
            let step = self.distort_jacobian(n).try_inverse()? * r;
            // Damp very large steps: the polynomial can fold over far from the centre.
            let max_step = 0.5 * (1.0 + n.norm());
            let s = if step.norm() > max_step { step * (max_step / step.norm()) } else { step };
            n -= s;
        }
        ((self.distort(n) - d).norm() < 1e-12).then_some(n)
    }
}

/// A central camera: pinhole intrinsics plus OpenCV distortion.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PinholeCamera {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length in pixels along x.
    pub fx: f64,
    /// Focal length in pixels along y.
    pub fy: f64,
    /// Principal point x (pixels).
    pub cx: f64,
    /// Principal point y (pixels).
    pub cy: f64,
    /// Lens distortion.
    #[serde(default)]
    pub distortion: Distortion,
}

impl PinholeCamera {
    /// A distortion-free camera with square pixels and the principal point at the image centre.
    pub fn ideal(width: u32, height: u32, f_px: f64) -> Self {
        PinholeCamera {
            width,
            height,
            fx: f_px,
            fy: f_px,
            cx: (width as f64 - 1.0) / 2.0,
            cy: (height as f64 - 1.0) / 2.0,
            distortion: Distortion::default(),
        }
    }

    /// A distortion-free camera with the given horizontal field of view in degrees.
    pub fn from_hfov(width: u32, height: u32, hfov_deg: f64) -> Self {
        let f = width as f64 / 2.0 / (hfov_deg.to_radians() / 2.0).tan();
        Self::ideal(width, height, f)
    }

    /// Checks that every parameter is finite and in range; `prefix` names the camera in errors
    /// (e.g. `"left"` gives `left.fx`).
    pub fn validate(&self, prefix: &str) -> Result<()> {
        let p = |f: &str| if prefix.is_empty() { f.to_string() } else { format!("{prefix}.{f}") };
        if self.width == 0 || self.height == 0 || self.width > 65_536 || self.height > 65_536 {
            return Err(crate::Error::invalid(
                p("width/height"),
                format!(
                    "image size {}x{} must be within 1..=65536 per side",
                    self.width, self.height
                ),
            ));
        }
        ensure_positive(&p("fx"), self.fx)?;
        ensure_positive(&p("fy"), self.fy)?;
        ensure_finite(&p("cx"), self.cx)?;
        ensure_finite(&p("cy"), self.cy)?;
        for (name, v) in ["k1", "k2", "p1", "p2", "k3"].iter().zip(self.distortion.to_opencv()) {
            ensure_finite(&p(&format!("distortion.{name}")), v)?;
        }
        Ok(())
    }

    /// The intrinsic matrix `K`.
    pub fn k_matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// Normalised (undistorted) coordinates to pixels, applying distortion.
    pub fn normalized_to_pixel(&self, n: Vector2<f64>) -> Vector2<f64> {
        let d = self.distortion.distort(n);
        Vector2::new(self.fx * d.x + self.cx, self.fy * d.y + self.cy)
    }

    /// Pixels to normalised (undistorted) coordinates; `None` if the distortion cannot be inverted
    /// there.
    pub fn pixel_to_normalized(&self, px: Vector2<f64>) -> Option<Vector2<f64>> {
        let d = Vector2::new((px.x - self.cx) / self.fx, (px.y - self.cy) / self.fy);
        self.distortion.undistort(d)
    }

    /// The same camera for an image scaled by `s` (both axes), e.g. for pyramids.
    pub fn scaled(&self, s: f64) -> Self {
        PinholeCamera {
            width: ((self.width as f64) * s).round() as u32,
            height: ((self.height as f64) * s).round() as u32,
            fx: self.fx * s,
            fy: self.fy * s,
            cx: (self.cx + 0.5) * s - 0.5,
            cy: (self.cy + 0.5) * s - 0.5,
            distortion: self.distortion,
        }
    }
}

impl CameraModel for PinholeCamera {
    fn image_size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    fn backproject(&self, px: Vector2<f64>) -> Option<Ray> {
        let n = self.pixel_to_normalized(px)?;
        Some(Ray { origin: Vector3::zeros(), dir: Vector3::new(n.x, n.y, 1.0).normalize() })
    }

    fn project(&self, p: &Vector3<f64>) -> Option<Vector2<f64>> {
        if p.z <= 0.0 {
            return None;
        }
        Some(self.normalized_to_pixel(Vector2::new(p.x / p.z, p.y / p.z)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn camera() -> PinholeCamera {
        PinholeCamera {
            width: 1280,
            height: 1024,
            fx: 1100.0,
            fy: 1102.0,
            cx: 641.0,
            cy: 509.0,
            distortion: Distortion { k1: -0.21, k2: 0.08, p1: 0.001, p2: -0.0007, k3: -0.01 },
        }
    }

    proptest! {
        /// project(backproject(px)) returns px within 1e-8 px over the whole image.
        #[test]
        fn project_of_backproject_is_identity(u in 0.0f64..1279.0, v in 0.0f64..1023.0) {
            let cam = camera();
            let ray = cam.backproject(Vector2::new(u, v)).unwrap();
            let px = cam.project(&ray.at(2.5)).unwrap();
            prop_assert!((px - Vector2::new(u, v)).norm() < 1e-8, "{px:?} vs ({u}, {v})");
        }

        /// The analytic distortion Jacobian matches central differences to 1e-6.
        #[test]
        fn distortion_jacobian_matches_finite_differences(a in -0.6f64..0.6, b in -0.5f64..0.5) {
            let d = camera().distortion;
            let n = Vector2::new(a, b);
            let j = d.distort_jacobian(n);
            let h = 1e-6;
            for k in 0..2 {
                let mut e = Vector2::zeros();
                e[k] = h;
                let fd = (d.distort(n + e) - d.distort(n - e)) / (2.0 * h);
                prop_assert!((j.column(k) - fd).norm() < 1e-6);
            }
        }
    }

    #[test]
    fn validate_names_the_broken_field() {
        let mut cam = camera();
        cam.fy = f64::NAN;
        let err = cam.validate("left").unwrap_err().to_string();
        assert!(err.contains("left.fy"), "{err}");
        let mut cam = camera();
        cam.distortion.k2 = f64::INFINITY;
        assert!(cam.validate("right").unwrap_err().to_string().contains("right.distortion.k2"));
    }

    #[test]
    fn opencv_order_round_trips() {
        let d = camera().distortion;
        assert_eq!(Distortion::from_opencv(&d.to_opencv()).unwrap(), d);
        assert!(Distortion::from_opencv(&[0.1, 0.2, 0.0]).is_err());
        assert!(Distortion::from_opencv(&[0.1, 0.2, 0.0, 0.0, 0.0, 0.3, 0.0, 0.0]).is_err());
    }
}

//! Flat-port refraction: a camera (or projector) behind a planar glass port, modelled exactly.
//!
//! # Model
//!
//! The camera inside the housing is central (pinhole + OpenCV distortion, [`PinholeCamera`]) with
//! its projection centre at the origin of the device frame. The port is a glass slab bounded by
//! the planes `n·X = d` (inner surface, `d = lens_to_glass_m`) and `n·X = d + t`
//! (outer surface, `t = glass_thickness_m`), with `n` the unit port normal pointing into the water.
//! A ray is refracted at both surfaces by Snell's law in vector form: for a unit direction `v`
//! with `c = n·v > 0` passing from index `n₁` to `n₂`, with `η = n₁/n₂`,
//!
//! ```text
//! v' = η v + (cos θ' − η c) n,    cos θ' = sqrt(1 − η² (1 − c²))
//! ```
//!
//! and there is no transmitted ray (total internal reflection) when `η² (1 − c²) > 1`.
//!
//! The refracted camera is *axial*: every ray meets the line through the centre along `n`. So the
//! forward projection of a water point `P` happens in the plane spanned by that axis and `P`. With
//! `h = n·P` (distance along the axis) and `R` (distance from the axis), the air ray leaves the
//! centre at angle `θa` to the axis and, with `sin θg = (n_air/n_glass) sin θa` and
//! `sin θw = (n_air/n_water) sin θa`, reaches radius
//!
//! ```text
//! F(s) = d tan θa + t tan θg + (h − d − t) tan θw,    s = sin θa
//! ```
//!
//! `F` is continuous, strictly increasing and convex in `s` on `[0, s_max)`, `F(0) = 0`, so
//! `F(s) = R` has exactly one root. [`Housing::project`] brackets it and refines it with a
//! safeguarded Newton/bisection iteration down to adjacent floating-point numbers (no early exit
//! on a tolerance), then projects the air ray with the inner camera.
//!
//! # Projectors
//!
//! A projector behind the same kind of port is the same model read the other way round: its
//! [`Housing::camera`] is the projector optics with the *pattern* as its image, `backproject(px)`
//! is the ray that pattern pixel `px` emits into the water, and `project(P)` is the pattern pixel
//! that lights the water point `P` (see [`crate::rig::ProjectorMount`]).

use crate::camera::{CameraModel, PinholeCamera, Ray};
use crate::error::{Error, Result, ensure_finite};
use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// Refractive index of air at room conditions (Ciddor 1996, 550 nm, 15 °C, 101.325 kPa).
pub const N_AIR: f64 = 1.000_277;
/// Refractive index of PMMA (acrylic) at 550 nm.
pub const N_ACRYLIC: f64 = 1.493;
/// Refractive index of soda-lime (float) glass at 550 nm, the usual aquarium glass.
pub const N_SODA_LIME_GLASS: f64 = 1.518;

/// Refractive index of natural water from salinity, temperature and wavelength: the empirical
/// formula of X. Quan and E. S. Fry, "Empirical equation for the index of refraction of seawater",
/// Applied Optics 34(18), 3477–3480 (1995), a fit of Austin & Halikas' data:
///
/// ```text
/// n(S, T, λ) = n0 + (n1 + n2 T + n3 T²) S + n4 T² + (n5 + n6 S + n7 T)/λ + n8/λ² + n9/λ³
/// ```
///
/// with `S` in ‰ (≈ PSU), `T` in °C, `λ` in nm and `n0 = 1.31405`, `n1 = 1.779e-4`,
/// `n2 = −1.05e-6`, `n3 = 1.6e-8`, `n4 = −2.02e-6`, `n5 = 15.868`, `n6 = 0.01155`,
/// `n7 = −0.00423`, `n8 = −4382`, `n9 = 1.1455e6`. It is the index relative to air; valid for
/// 0–30 °C, 0–35 ‰, 400–700 nm (accuracy ~3e-5 there). Fresh water at 20 °C, 589 nm: 1.3330;
/// sea water (35 ‰) at 15 °C, 532 nm: 1.3411.
///
/// Fails naming the argument when it is outside (a little beyond) the valid range.
pub fn water_index(salinity_psu: f64, temperature_c: f64, wavelength_nm: f64) -> Result<f64> {
    let check = |name: &str, v: f64, lo: f64, hi: f64| -> Result<()> {
        ensure_finite(name, v)?;
        if v < lo || v > hi {
            return Err(Error::invalid(
                name,
                format!("{v} is outside the range {lo}..{hi} of the Quan & Fry (1995) formula"),
            ));
        }
        Ok(())
    };
    check("salinity_psu", salinity_psu, 0.0, 42.0)?;
    check("temperature_c", temperature_c, -2.0, 35.0)?;
    check("wavelength_nm", wavelength_nm, 380.0, 750.0)?;
    let (s, t, l) = (salinity_psu, temperature_c, wavelength_nm);
    Ok(1.31405 + (1.779e-4 - 1.05e-6 * t + 1.6e-8 * t * t) * s - 2.02e-6 * t * t
        + (15.868 + 0.01155 * s - 0.00423 * t) / l
        - 4382.0 / (l * l)
        + 1.1455e6 / (l * l * l))
}

/// A planar port: air gap, glass slab, water, each with its refractive index.
///
/// All lengths are in metres, in the frame of the camera behind the port.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FlatPort {
    /// Distance from the lens centre (projection centre) to the inner glass surface, measured
    /// along the port normal.
    pub lens_to_glass_m: f64,
    /// Glass thickness along the normal.
    pub glass_thickness_m: f64,
    /// Refractive index inside the housing (air, ~1.0003).
    pub n_air: f64,
    /// Refractive index of the port (acrylic ~1.49, BK7 glass ~1.517).
    pub n_glass: f64,
    /// Refractive index of the water (fresh ~1.333, sea ~1.339; depends on temperature too, see
    /// [`water_index`]).
    pub n_water: f64,
    /// Unit normal of the port in the camera frame, pointing from the camera into the water.
    /// `[0, 0, 1]` when the port is perpendicular to the optical axis.
    pub normal: [f64; 3],
}

impl FlatPort {
    /// A port perpendicular to the optical axis.
    pub fn perpendicular(
        lens_to_glass_m: f64,
        glass_thickness_m: f64,
        n_glass: f64,
        n_water: f64,
    ) -> Self {
        FlatPort {
            lens_to_glass_m,
            glass_thickness_m,
            n_air: N_AIR,
            n_glass,
            n_water,
            normal: [0.0, 0.0, 1.0],
        }
    }

    /// The same port with its normal tilted from the optical axis by `tilt_x_rad` about the
    /// camera x axis then `tilt_y_rad` about the y axis.
    pub fn tilted(mut self, tilt_x_rad: f64, tilt_y_rad: f64) -> Self {
        let r = nalgebra::Rotation3::from_euler_angles(tilt_x_rad, tilt_y_rad, 0.0);
        let n = r * Vector3::z();
        self.normal = [n.x, n.y, n.z];
        self
    }

    /// The port normal as a vector.
    pub fn normal_vec(&self) -> Vector3<f64> {
        Vector3::from(self.normal)
    }

    /// Checks every field; `prefix` names the port in errors (e.g. `physical.left.port` gives
    /// `physical.left.port.n_glass`).
    pub fn validate(&self, prefix: &str) -> Result<()> {
        let p = |f: &str| if prefix.is_empty() { f.to_string() } else { format!("{prefix}.{f}") };
        for (name, v) in [
            ("lens_to_glass_m", self.lens_to_glass_m),
            ("glass_thickness_m", self.glass_thickness_m),
        ] {
            ensure_finite(&p(name), v)?;
            if v < 0.0 {
                return Err(Error::invalid(p(name), format!("must be >= 0 metres, got {v}")));
            }
        }
        for (name, v) in
            [("n_air", self.n_air), ("n_glass", self.n_glass), ("n_water", self.n_water)]
        {
            ensure_finite(&p(name), v)?;
            if !(1.0..=4.0).contains(&v) {
                return Err(Error::invalid(
                    p(name),
                    format!(
                        "a refractive index must be in 1..4 (air 1.0003, water 1.333, glass 1.5), got {v}"
                    ),
                ));
            }
        }
        for (i, v) in self.normal.iter().enumerate() {
            ensure_finite(&format!("{}[{i}]", p("normal")), *v)?;
        }
        let n = self.normal_vec();
        if (n.norm() - 1.0).abs() > 1e-9 {
            return Err(Error::invalid(
                p("normal"),
                format!("must be a unit vector, its length is {}; normalise it", n.norm()),
            ));
        }
        if n.z <= 0.0 {
            return Err(Error::invalid(
                p("normal"),
                format!("must point from the camera into the water (z > 0), got {:?}", self.normal),
            ));
        }
        Ok(())
    }

    /// Refracts the air ray `v` (unit, from the centre, `n·v > 0`) through both surfaces.
    /// Returns the exit point on the outer surface and the unit direction in water, or `None` for
    /// total internal reflection or a ray that misses the port.
    pub fn trace_from_centre(&self, v: &Vector3<f64>) -> Option<Ray> {
        let n = self.normal_vec();
        let c = n.dot(v);
        if c <= 0.0 {
            return None;
        }
        let p1 = v * (self.lens_to_glass_m / c);
        let vg = refract(v, &n, self.n_air / self.n_glass)?;
        let p2 = p1 + vg * (self.glass_thickness_m / n.dot(&vg));
        let vw = refract(&vg, &n, self.n_glass / self.n_water)?;
        Some(Ray { origin: p2, dir: vw })
    }

    /// The air-side ray direction (unit, in the camera frame) whose refracted continuation passes
    /// through the water point `p`; `None` if `p` is not beyond the outer surface or no ray reaches
    /// it. Exact: see the module documentation.
    pub fn solve_air_direction(&self, p: &Vector3<f64>) -> Option<Vector3<f64>> {
        let n = self.normal_vec();
        let h = n.dot(p);
        let d = self.lens_to_glass_m;
        let t = self.glass_thickness_m;
        let lw = h - d - t;
        // Also rejects NaN.
        if lw.is_nan() || lw <= 0.0 {
            return None;
        }
        let radial = p - n * h;
        let r = radial.norm();
        // On the axis, or so close that the radial direction is numerically meaningless: the ray
        // along the normal is undeviated.
        if r <= 1e-15 * h {
            return Some(n);
        }
        let e = radial / r;
        let k = [1.0, self.n_air / self.n_glass, self.n_air / self.n_water];
        let l = [d, t, lw];
        let s = solve_radius(&k, &l, r)?;
        Some(n * (1.0 - s * s).sqrt() + e * s)
    }
}

/// Snell's law in vector form (see the module docs); `eta = n_from / n_to`, `n` along the
/// propagation direction.
fn refract(v: &Vector3<f64>, n: &Vector3<f64>, eta: f64) -> Option<Vector3<f64>> {
    let c = n.dot(v);
    let sin2 = eta * eta * (1.0 - c * c);
    if sin2 >= 1.0 {
        return None;
    }
    let cos_t = (1.0 - sin2).sqrt();
    Some((v * eta + n * (cos_t - eta * c)).normalize())
}

/// Solves `F(s) = Σ l_i tan(asin(k_i s)) = r` for `s = sin θa` in `[0, s_max)`, where
/// `s_max = min(1, 1/k_i)`. `F` is strictly increasing, so the root is unique; returns `None` when
/// `r` exceeds `sup F` (the point is outside the housing's field of view).
///
/// Safeguarded Newton: the bracket `[lo, hi]` with `F(lo) < r < F(hi)` shrinks every step (a
/// Newton step that leaves it, or does not at least halve the residual bound, is replaced by
/// bisection), and the loop runs until the bracket holds adjacent floats, so the result is the
/// root to machine precision. At most ~1100 bisections can happen (the float exponent range), so
/// it always terminates.
fn solve_radius(k: &[f64; 3], l: &[f64; 3], r: f64) -> Option<f64> {
    let eval = |s: f64| -> (f64, f64) {
        let mut f = -r;
        let mut df = 0.0;
        for i in 0..3 {
            if l[i] == 0.0 {
                continue;
            }
            let si = k[i] * s;
            let ci2 = 1.0 - si * si;
            if ci2 <= 0.0 {
                return (f64::INFINITY, f64::INFINITY);
            }
            let ci = ci2.sqrt();
            f += l[i] * si / ci;
            df += l[i] * k[i] / (ci2 * ci);
        }
        (f, df)
    };
    let s_max =
        k.iter().zip(l).filter(|&(_, &li)| li > 0.0).fold(1.0f64, |m, (&ki, _)| m.min(1.0 / ki));
    let (f_max, _) = eval(s_max);
    if f_max <= 0.0 {
        return None;
    }
    let (mut lo, mut hi) = (0.0f64, s_max);
    // Paraxial start: F(s) ≈ s Σ l_i k_i.
    let slope0: f64 = (0..3).map(|i| l[i] * k[i]).sum();
    let mut x = (r / slope0).min(0.5 * s_max);
    for _ in 0..2000 {
        let (f, df) = eval(x);
        if f == 0.0 {
            return Some(x);
        }
        if f < 0.0 {
            lo = x;
        } else {
            hi = x;
        }
        let mid = lo + 0.5 * (hi - lo);
        if mid <= lo || mid >= hi {
            break;
        }
        let newton = x - f / df;
        x = if newton.is_finite() && newton > lo && newton < hi { newton } else { mid };
        // Newton converges from above on this convex increasing F; once it stalls at a float the
        // bracket collapses through the bisection fallback below.
        if x == lo || x == hi {
            x = mid;
        }
        if (hi - lo) <= f64::EPSILON * hi {
            let (fl, _) = eval(lo);
            let (fh, _) = eval(hi);
            return Some(if fl.abs() <= fh.abs() { lo } else { hi });
        }
    }
    let (fl, _) = eval(lo);
    let (fh, _) = eval(hi);
    Some(if fl.abs() <= fh.abs() { lo } else { hi })
}

/// A camera in a housing: the central camera inside, and the port it looks through. `port: None`
/// means the camera looks straight into the scene medium (in air).
///
/// The same type describes a projector behind a port (its "image" is the pattern; see the module
/// documentation).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Housing {
    /// The camera (or projector optics) inside the housing, as calibrated in air.
    pub camera: PinholeCamera,
    /// The flat port, if any.
    pub port: Option<FlatPort>,
}

impl Housing {
    /// A camera without a port (in air).
    pub fn in_air(camera: PinholeCamera) -> Self {
        Housing { camera, port: None }
    }

    /// Checks the camera and the port; `prefix` names the housing in errors.
    pub fn validate(&self, prefix: &str) -> Result<()> {
        let p = |f: &str| if prefix.is_empty() { f.to_string() } else { format!("{prefix}.{f}") };
        self.camera.validate(&p("camera"))?;
        if let Some(port) = &self.port {
            port.validate(&p("port"))?;
        }
        Ok(())
    }
}

impl CameraModel for Housing {
    fn image_size(&self) -> (u32, u32) {
        (self.camera.width, self.camera.height)
    }

    /// Undistorts the pixel to the air ray, then refracts it at the inner and outer glass
    /// surfaces; the returned ray starts on the outer surface.
    fn backproject(&self, px: Vector2<f64>) -> Option<Ray> {
        let air = self.camera.backproject(px)?;
        match &self.port {
            None => Some(air),
            Some(port) => port.trace_from_centre(&air.dir),
        }
    }

    /// Solves the exact refracted light path (1-D root in the plane of the port axis and `p`),
    /// then projects the air ray with the inner camera.
    fn project(&self, p: &Vector3<f64>) -> Option<Vector2<f64>> {
        match &self.port {
            None => self.camera.project(p),
            Some(port) => {
                let v = port.solve_air_direction(p)?;
                self.camera.project(&v)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Distortion;
    use proptest::prelude::*;

    fn camera() -> PinholeCamera {
        PinholeCamera {
            width: 1280,
            height: 1024,
            fx: 1000.0,
            fy: 1001.0,
            cx: 639.0,
            cy: 513.0,
            distortion: Distortion { k1: -0.12, k2: 0.05, p1: 0.0005, p2: -0.0003, k3: -0.005 },
        }
    }

    fn housing(gap: f64, thick: f64, ng: f64, nw: f64, tx: f64, ty: f64) -> Housing {
        Housing {
            camera: camera(),
            port: Some(FlatPort::perpendicular(gap, thick, ng, nw).tilted(tx, ty)),
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(400))]
        /// project(backproject(px) at depth z) returns px within 1e-6 px, over random housings
        /// (gap 0..0.1 m, glass 1..30 mm, indices, tilts up to 3°), random pixels (a quarter of
        /// them on the image corners) and depths 0.2..3 m.
        #[test]
        fn project_of_backproject_is_identity(
            gap in 0.0f64..0.1, thick in 0.001f64..0.03, ng in 1.45f64..1.75, nw in 1.30f64..1.36,
            tx in -0.05f64..0.05, ty in -0.05f64..0.05,
            u in 0.0f64..1279.0, v in 0.0f64..1023.0, corner in 0u8..8, depth in 0.2f64..3.0,
        ) {
            let h = housing(gap, thick, ng, nw, tx, ty);
            let (u, v) = match corner {
                0 => (0.0, 0.0), 1 => (1279.0, 0.0), 2 => (0.0, 1023.0), 3 => (1279.0, 1023.0),
                _ => (u, v),
            };
            let px = Vector2::new(u, v);
            let ray = h.backproject(px).unwrap();
            // Point at the given depth along the optical axis (z in the camera frame).
            let t = (depth - ray.origin.z) / ray.dir.z;
            prop_assume!(t > 0.0);
            let p = ray.at(t);
            let back = h.project(&p).unwrap();
            prop_assert!((back - px).norm() < 1e-6, "{back:?} vs {px:?}");
        }
    }

    /// Brute force, sharing nothing with the root solve: march a pixel ray through the slab with
    /// an independent Snell's law in angle form (perpendicular port), and locate the pixel whose
    /// ray passes through a point by bisection on the pixel coordinate along the image radius.
    /// The forward projection must agree within 1e-6 px.
    #[test]
    fn project_matches_brute_force_pixel_search() {
        let cam = PinholeCamera::ideal(1280, 1024, 1000.0);
        let (gap, thick, ng, nw) = (0.02, 0.012, N_ACRYLIC, 1.3330);
        let h = Housing { camera: cam, port: Some(FlatPort::perpendicular(gap, thick, ng, nw)) };
        // Radius reached at axial distance z by the ray leaving the centre at pixel radius rho_px,
        // marching through each medium with sin θ_next = n_prev/n_next sin θ_prev.
        let radius_at = |rho_px: f64, z: f64| -> f64 {
            let th_a = (rho_px / cam.fx).atan();
            let th_g = (N_AIR / ng * th_a.sin()).asin();
            let th_w = (N_AIR / nw * th_a.sin()).asin();
            gap * th_a.tan() + thick * th_g.tan() + (z - gap - thick) * th_w.tan()
        };
        for &(x, y, z) in &[
            (0.1f64, 0.05f64, 0.5f64),
            (-0.3, 0.2, 0.6),
            (0.01, -0.002, 2.0),
            (0.5, -0.4, 0.8),
            (0.0, 0.3, 1.2),
        ] {
            let p = Vector3::new(x, y, z);
            let r = (x * x + y * y).sqrt();
            let (mut lo, mut hi) = (0.0, 2000.0);
            for _ in 0..200 {
                let mid = 0.5 * (lo + hi);
                if radius_at(mid, z) < r { lo = mid } else { hi = mid }
            }
            let rho = 0.5 * (lo + hi);
            let expect = Vector2::new(cam.cx + rho * x / r, cam.cy + rho * y / r);
            let got = h.project(&p).unwrap();
            assert!((got - expect).norm() < 1e-6, "{p:?}: {got:?} vs {expect:?}");
        }
    }

    /// Brute force for a tilted port, sharing nothing with the root solve: the pixel whose
    /// back-projected ray (Snell marching) passes nearest to the point, found by a shrinking grid
    /// search over pixels (11x11 samples, window / 4 per level, down to 1e-9 px). The forward
    /// projection must agree within 1e-6 px.
    #[test]
    fn project_matches_grid_search_for_tilted_port() {
        let h = housing(0.04, 0.015, 1.52, 1.34, 0.04, -0.03);
        let dist = |px: Vector2<f64>, p: &Vector3<f64>| -> f64 {
            let r = h.backproject(px).unwrap();
            let d = p - r.origin;
            (d - r.dir * d.dot(&r.dir)).norm()
        };
        for p in [
            Vector3::new(0.2, 0.1, 0.5),
            Vector3::new(-0.4, -0.3, 0.7),
            Vector3::new(0.05, -0.5, 1.5),
        ] {
            let (mut best, mut half) = (Vector2::new(640.0, 512.0), 700.0);
            while half > 1e-9 {
                let mut cand = (f64::INFINITY, best);
                for i in -5..=5 {
                    for j in -5..=5 {
                        let q = best + Vector2::new(i as f64, j as f64) * (half / 5.0);
                        let d = dist(q, &p);
                        if d < cand.0 {
                            cand = (d, q);
                        }
                    }
                }
                best = cand.1;
                half /= 4.0;
            }
            let got = h.project(&p).unwrap();
            assert!((got - best).norm() < 1e-6, "{p:?}: {got:?} vs {best:?}");
        }
    }

    /// The backprojected ray obeys Snell's law at both surfaces: the tangential component of
    /// n_medium·dir is conserved (to 1e-12), and the ray lies on the outer surface plane.
    #[test]
    fn backprojection_conserves_tangential_momentum() {
        let h = housing(0.03, 0.01, 1.5, 1.34, 0.03, -0.02);
        let port = h.port.unwrap();
        let n = port.normal_vec();
        for &(u, v) in &[(0.0, 0.0), (640.0, 512.0), (1279.0, 300.0), (100.0, 1000.0)] {
            let air = h.camera.backproject(Vector2::new(u, v)).unwrap().dir;
            let w = h.backproject(Vector2::new(u, v)).unwrap();
            let ta = (air - n * n.dot(&air)) * port.n_air;
            let tw = (w.dir - n * n.dot(&w.dir)) * port.n_water;
            assert!((ta - tw).norm() < 1e-12, "{ta:?} vs {tw:?}");
            assert!(
                (n.dot(&w.origin) - port.lens_to_glass_m - port.glass_thickness_m).abs() < 1e-12
            );
        }
    }

    /// Without a port the housing is exactly the pinhole camera (same pixels, 0 tolerance).
    #[test]
    fn no_port_is_plain_pinhole() {
        let h = Housing::in_air(camera());
        let p = Vector3::new(0.2, -0.1, 0.9);
        assert_eq!(h.project(&p), h.camera.project(&p));
        assert_eq!(
            h.backproject(Vector2::new(3.0, 4.0)),
            h.camera.backproject(Vector2::new(3.0, 4.0))
        );
    }

    /// Points on the port axis project to the pixel of the normal (exactly undeviated), points
    /// between the centre and the outer surface project to None.
    #[test]
    fn axis_and_inside_points() {
        let h = housing(0.02, 0.01, 1.5, 1.333, 0.0, 0.0);
        let px = h.project(&Vector3::new(0.0, 0.0, 1.0)).unwrap();
        assert!((px - Vector2::new(639.0, 513.0)).norm() < 1e-12);
        assert!(h.project(&Vector3::new(0.0, 0.0, 0.025)).is_none());
        assert!(h.project(&Vector3::new(0.1, 0.0, -1.0)).is_none());
    }

    /// Total internal reflection: with water "thinner" than air (an index below the inside
    /// medium), steep rays have no transmitted ray (None), and far off-axis points cannot be seen.
    #[test]
    fn total_internal_reflection_gives_none() {
        let mut port = FlatPort::perpendicular(0.01, 0.01, 1.5, 1.333);
        port.n_air = 1.6; // e.g. an oil-filled housing
        let h = Housing { camera: PinholeCamera::ideal(1280, 1024, 300.0), port: Some(port) };
        assert!(h.backproject(Vector2::new(0.0, 0.0)).is_none());
        assert!(h.backproject(Vector2::new(639.5, 511.5)).is_some());
        // Grazing rays in the water still reach any radius, so far points do project.
        assert!(h.project(&Vector3::new(1000.0, 0.0, 1.0)).is_some());
        // With the lens on the glass, air rays up to 90° reach only a finite radius at z = 1 m
        // (tan of the limiting glass/water angles): beyond it there is no light path.
        let h0 = Housing {
            camera: PinholeCamera::ideal(1280, 1024, 300.0),
            port: Some(FlatPort::perpendicular(0.0, 0.01, 1.5, 1.333)),
        };
        assert!(h0.project(&Vector3::new(1000.0, 0.0, 1.0)).is_none());
        assert!(h0.project(&Vector3::new(0.5, 0.0, 1.0)).is_some());
    }

    /// Validation names the broken field.
    #[test]
    fn validate_names_the_field() {
        let ok = FlatPort::perpendicular(0.01, 0.01, 1.49, 1.333);
        assert!(ok.validate("left.port").is_ok());
        type Breaker = fn(&mut FlatPort);
        let cases: [(Breaker, &str); 6] = [
            (|p| p.glass_thickness_m = -0.01, "left.port.glass_thickness_m"),
            (|p| p.lens_to_glass_m = f64::NAN, "left.port.lens_to_glass_m"),
            (|p| p.n_water = 0.9, "left.port.n_water"),
            (|p| p.normal = [0.0, 0.0, 2.0], "left.port.normal"),
            (|p| p.normal = [0.0, 0.0, -1.0], "left.port.normal"),
            (|p| p.normal[1] = f64::INFINITY, "left.port.normal[1]"),
        ];
        for (break_it, field) in cases {
            let mut p = ok;
            break_it(&mut p);
            let err = p.validate("left.port").unwrap_err().to_string();
            assert!(err.contains(field), "{err} should name {field}");
        }
    }

    /// Quan & Fry (1995): fresh water 20 °C 589 nm is 1.3330 (within 2e-4 of the handbook value
    /// 1.3330), sea water is higher than fresh by ~0.0064 at 35 ‰, out-of-range inputs error.
    #[test]
    fn water_index_matches_known_values() {
        let fresh = water_index(0.0, 20.0, 589.3).unwrap();
        assert!((fresh - 1.3330).abs() < 2e-4, "{fresh}");
        let sea = water_index(35.0, 20.0, 589.3).unwrap();
        assert!((sea - fresh - 0.0064).abs() < 5e-4, "{sea} {fresh}");
        assert!(water_index(0.0, 20.0, 1500.0).unwrap_err().to_string().contains("wavelength_nm"));
    }
}

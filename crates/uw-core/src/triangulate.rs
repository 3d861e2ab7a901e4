//! Triangulation: 3-D points from a disparity map (approximate, rectified pinhole model) and from
//! raw pixel matches through the exact refractive housings.
//!
//! # Approximate model (what the paper uses)
//!
//! The calibration at one working depth is treated as a pinhole pair and rectified (Bouguet,
//! [`crate::rectify`]). For a left rectified pixel `(u, v)` with left-to-right disparity `d`,
//! in the left rectified frame
//!
//! ```text
//! Z = f·B / (d − (cx1 − cx2)),   X = (u − cx1)·Z / fx,   Y = (v − cy)·Z / fy
//! ```
//!
//! and the point is mapped back to the left raw camera frame with `R1ᵀ` (`left_from_rect`).
//! Behind flat ports this model is exact only near its calibration depth: refraction makes the
//! cameras non-central, so the error grows away from it (see the tests).
//!
//! # Exact model (beyond the paper)
//!
//! A match (left raw pixel, right raw pixel) is back-projected through each [`Housing`] (Snell at
//! both glass surfaces) to a ray in water; the right ray is moved into the left frame with
//! `left_from_right`, and the point is the midpoint of the shortest segment between the two rays.
//! The segment's length (`gap_m`) measures how well the match and the model agree: 0 for a
//! perfect match under a perfect model.

use crate::camera::{CameraModel, Ray};
use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::pfm::FloatImage;
use crate::rectify::StereoRectification;
use crate::refraction::Housing;
use crate::rig::PhysicalRig;
use image::RgbImage;
use nalgebra::{Isometry3, Vector2, Vector3};

/// The frame triangulated points are expressed in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PointFrame {
    /// The left raw (calibrated) camera frame: rectified points rotated back with `R1ᵀ`.
    #[default]
    RawLeft,
    /// The left rectified camera frame.
    RectifiedLeft,
}

/// Options of [`triangulate_disparity`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DisparityOptions {
    /// Output frame.
    pub frame: PointFrame,
    /// Points with rectified depth `Z` outside `[min_depth_m, max_depth_m]` are dropped.
    pub min_depth_m: f64,
    /// See `min_depth_m`.
    pub max_depth_m: f64,
    /// Pixels whose confidence is below this are dropped (only when a confidence map is given).
    pub min_confidence: f32,
}

impl Default for DisparityOptions {
    fn default() -> Self {
        DisparityOptions {
            frame: PointFrame::RawLeft,
            min_depth_m: 0.0,
            max_depth_m: f64::INFINITY,
            min_confidence: 0.0,
        }
    }
}

/// A cloud triangulated from a disparity map, with the pixel each point came from.
#[derive(Debug, Clone, PartialEq)]
pub struct DisparityCloud {
    /// The points (colours and confidence set where the inputs had them).
    pub cloud: PointCloud,
    /// Left rectified pixel `(x, y)` of each point.
    pub pixels: Vec<[u32; 2]>,
}

/// The point of left rectified pixel `(u, v)` with disparity `d`, in the left rectified frame
/// (see the module documentation). `None` where `d` is not finite or gives `Z ≤ 0`.
pub fn point_from_disparity(
    rect: &StereoRectification,
    u: f64,
    v: f64,
    d: f64,
) -> Option<Vector3<f64>> {
    if !d.is_finite() {
        return None;
    }
    let z = rect.depth_from_disparity(d);
    if !(z.is_finite() && z > 0.0) {
        return None;
    }
    let c = &rect.left;
    Some(Vector3::new((u - c.cx) * z / c.fx, (v - c.cy) * z / c.fy, z))
}

/// Triangulates every valid pixel of a left-to-right disparity map (`inf` or NaN = invalid) of
/// the rectified pair `rect` (approximate model, see the module documentation).
///
/// `confidence` (same size) is copied to the points and thresholded with
/// `opts.min_confidence`; `colors` (the left rectified image, same size) gives the colours.
pub fn triangulate_disparity(
    disparity: &FloatImage,
    confidence: Option<&FloatImage>,
    colors: Option<&RgbImage>,
    rect: &StereoRectification,
    opts: &DisparityOptions,
) -> Result<DisparityCloud> {
    let (w, h) = disparity.dimensions();
    if (w, h) != (rect.left.width, rect.left.height) {
        return Err(Error::Mismatch(format!(
            "disparity map is {w}x{h} but the rectified left camera is {}x{}; match images rectified with this rig",
            rect.left.width, rect.left.height
        )));
    }
    if let Some(c) = confidence
        && c.dimensions() != (w, h)
    {
        return Err(Error::Mismatch(format!(
            "confidence map is {}x{} but the disparity map is {w}x{h}",
            c.width(),
            c.height()
        )));
    }
    if let Some(c) = colors
        && c.dimensions() != (w, h)
    {
        return Err(Error::Mismatch(format!(
            "colour image is {}x{} but the disparity map is {w}x{h}",
            c.width(),
            c.height()
        )));
    }
    if opts.min_depth_m.is_nan() || opts.max_depth_m.is_nan() || opts.min_depth_m > opts.max_depth_m
    {
        return Err(Error::invalid(
            "depth range",
            format!(
                "[{}, {}] m is empty; min_depth_m must be <= max_depth_m",
                opts.min_depth_m, opts.max_depth_m
            ),
        ));
    }
    let left_from_rect = rect.left_from_rect();
    let mut out = DisparityCloud { cloud: PointCloud::default(), pixels: Vec::new() };
    let mut cols = Vec::new();
    let mut confs = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let d = disparity.get_pixel(x, y).0[0] as f64;
            let conf = confidence.map(|c| c.get_pixel(x, y).0[0]);
            // NaN confidence counts as below the threshold.
            if conf.is_some_and(|c| c.is_nan() || c < opts.min_confidence) {
                continue;
            }
            let Some(p) = point_from_disparity(rect, x as f64, y as f64, d) else { continue };
            if p.z < opts.min_depth_m || p.z > opts.max_depth_m {
                continue;
            }
            let p = match opts.frame {
                PointFrame::RectifiedLeft => p,
                PointFrame::RawLeft => left_from_rect.rotation * p,
            };
            out.cloud.positions.push(p);
            out.pixels.push([x, y]);
            if let Some(c) = colors {
                cols.push(c.get_pixel(x, y).0);
            }
            if let Some(c) = conf {
                confs.push(c);
            }
        }
    }
    out.cloud.colors = colors.map(|_| cols);
    out.cloud.confidence = confidence.map(|_| confs);
    Ok(out)
}

/// The closest approach of two rays.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayIntersection {
    /// Midpoint of the shortest segment between the rays.
    pub point: Vector3<f64>,
    /// Length of that segment, metres (0 when the rays meet).
    pub gap_m: f64,
    /// Distance along the first ray from its origin to its end of the segment, metres.
    pub range_a_m: f64,
    /// Same along the second ray.
    pub range_b_m: f64,
}

/// Midpoint triangulation of two rays (unit directions): minimises `|a.o + s·a.d − b.o − t·b.d|`,
///
/// ```text
/// w = a.o − b.o,  c = a.d·b.d,  s = (c·(b.d·w) − a.d·w) / (1 − c²),  t = (b.d·w − c·(a.d·w)) / (1 − c²)
/// ```
///
/// `None` if the rays are (nearly) parallel or the closest points lie behind either origin.
pub fn intersect_rays(a: &Ray, b: &Ray) -> Option<RayIntersection> {
    let w = a.origin - b.origin;
    let c = a.dir.dot(&b.dir);
    let denom = 1.0 - c * c;
    if denom < 1e-14 {
        return None;
    }
    let (dw, ew) = (a.dir.dot(&w), b.dir.dot(&w));
    let s = (c * ew - dw) / denom;
    let t = (ew - c * dw) / denom;
    if s < 0.0 || t < 0.0 {
        return None;
    }
    let pa = a.at(s);
    let pb = b.at(t);
    Some(RayIntersection {
        point: (pa + pb) * 0.5,
        gap_m: (pa - pb).norm(),
        range_a_m: s,
        range_b_m: t,
    })
}

/// A ray of `housing`, moved into another frame with `to_from_housing`.
fn ray_in_frame(
    housing: &Housing,
    px: Vector2<f64>,
    to_from_housing: &Isometry3<f64>,
) -> Option<Ray> {
    let r = housing.backproject(px)?;
    // Isometry * Vector3 only rotates; the origin is a point and must be translated too.
    Some(Ray {
        origin: to_from_housing.transform_point(&r.origin.into()).coords,
        dir: to_from_housing.rotation * r.dir,
    })
}

/// Exact refractive triangulation of one match (left raw pixel, right raw pixel) of the rig:
/// both pixels back-projected through their housings into water, intersected in the left
/// camera frame. `None` if either pixel has no ray in water or the rays diverge.
pub fn triangulate_refractive(
    phys: &PhysicalRig,
    left_px: Vector2<f64>,
    right_px: Vector2<f64>,
) -> Option<RayIntersection> {
    let a = phys.left.backproject(left_px)?;
    let b = ray_in_frame(&phys.right, right_px, &phys.left_from_right)?;
    intersect_rays(&a, &b)
}

/// [`triangulate_refractive`] for many matches.
pub fn triangulate_refractive_matches(
    phys: &PhysicalRig,
    matches: &[(Vector2<f64>, Vector2<f64>)],
) -> Vec<Option<RayIntersection>> {
    matches.iter().map(|(l, r)| triangulate_refractive(phys, *l, *r)).collect()
}

/// Error of estimated points against ground truth (pairs with a missing estimate are counted
/// in `missing`, not in the statistics).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PointErrorStats {
    /// Number of compared points.
    pub count: usize,
    /// Number of truth points without an estimate.
    pub missing: usize,
    /// Root-mean-square 3-D distance, metres.
    pub rms_m: f64,
    /// Mean 3-D distance, metres.
    pub mean_m: f64,
    /// Largest 3-D distance, metres.
    pub max_m: f64,
    /// Root-mean-square error along z (depth), metres.
    pub rms_z_m: f64,
}

/// Compares estimates with ground truth point by point.
pub fn compare_to_truth(
    estimated: &[Option<Vector3<f64>>],
    truth: &[Vector3<f64>],
) -> Result<PointErrorStats> {
    if estimated.len() != truth.len() {
        return Err(Error::Mismatch(format!(
            "{} estimates for {} ground-truth points",
            estimated.len(),
            truth.len()
        )));
    }
    let mut s = PointErrorStats::default();
    let (mut sq, mut sqz) = (0.0, 0.0);
    for (e, t) in estimated.iter().zip(truth) {
        let Some(e) = e else {
            s.missing += 1;
            continue;
        };
        let d = (e - t).norm();
        s.count += 1;
        sq += d * d;
        sqz += (e.z - t.z).powi(2);
        s.mean_m += d;
        s.max_m = s.max_m.max(d);
    }
    if s.count > 0 {
        let n = s.count as f64;
        s.rms_m = (sq / n).sqrt();
        s.mean_m /= n;
        s.rms_z_m = (sqz / n).sqrt();
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::{AnalysisOptions, CentreModel, analyze};
    use crate::presets::builtin_rig;
    use crate::rectify::{RectifyOptions, Side, stereo_rectify};

    fn housing_rig() -> PhysicalRig {
        builtin_rig("housing").unwrap().physical.unwrap()
    }

    /// A 7x5 grid of points on the plane z = depth (left frame) that both cameras see.
    fn grid_at_depth(depth_m: f64) -> Vec<Vector3<f64>> {
        let mut pts = Vec::new();
        for i in 0..7 {
            for j in 0..5 {
                let x = (i as f64 / 6.0 - 0.5) * 0.5 * depth_m + 0.05;
                let y = (j as f64 / 4.0 - 0.5) * 0.4 * depth_m;
                pts.push(Vector3::new(x, y, depth_m));
            }
        }
        pts
    }

    /// Exact projections of a left-frame point into both raw images.
    fn project_pair(phys: &PhysicalRig, p: &Vector3<f64>) -> (Vector2<f64>, Vector2<f64>) {
        let pl = phys.left.project(p).unwrap();
        let pr = phys
            .right
            .project(&phys.left_from_right.inverse().transform_point(&(*p).into()).coords)
            .unwrap();
        (pl, pr)
    }

    /// Two rays through a known point meet there (gap 0, error < 1e-12 m); parallel rays fail.
    #[test]
    fn midpoint_of_crossing_and_skew_rays() {
        let p = Vector3::new(0.1, -0.2, 1.5);
        let oa = Vector3::new(0.0, 0.0, 0.0);
        let ob = Vector3::new(0.3, 0.1, 0.0);
        let a = Ray { origin: oa, dir: (p - oa).normalize() };
        let b = Ray { origin: ob, dir: (p - ob).normalize() };
        let x = intersect_rays(&a, &b).unwrap();
        assert!((x.point - p).norm() < 1e-12 && x.gap_m < 1e-12);
        // Skew by 2 cm along the common perpendicular: midpoint stays, the gap is 2 cm.
        let n = a.dir.cross(&b.dir).normalize();
        let b2 = Ray { origin: ob + n * 0.02, dir: b.dir };
        let x2 = intersect_rays(&a, &b2).unwrap();
        assert!((x2.point - (p + n * 0.01)).norm() < 1e-12);
        assert!((x2.gap_m - 0.02).abs() < 1e-12);
        assert!(intersect_rays(&a, &Ray { origin: ob, dir: a.dir }).is_none());
    }

    /// Points projected with the exact housing model are recovered by exact refractive
    /// triangulation to < 1e-9 m with a gap < 1e-9 m, at 0.4, 0.8 and 1.2 m.
    #[test]
    fn exact_triangulation_recovers_exact_projections() {
        let phys = housing_rig();
        for depth in [0.4, 0.8, 1.2] {
            let truth = grid_at_depth(depth);
            let matches: Vec<_> = truth.iter().map(|p| project_pair(&phys, p)).collect();
            let got = triangulate_refractive_matches(&phys, &matches);
            for (g, p) in got.iter().zip(&truth) {
                assert!(g.is_some_and(|g| g.gap_m < 1e-9), "depth {depth}: {p:?} gives {g:?}");
            }
            let est: Vec<_> = got.iter().map(|g| g.map(|g| g.point)).collect();
            let stats = compare_to_truth(&est, &truth).unwrap();
            assert_eq!(stats.count, truth.len());
            assert!(stats.max_m < 1e-9, "depth {depth}: max error {} m", stats.max_m);
        }
    }

    /// The approximate model (pinhole pair calibrated at 0.6 m, rectified, Z = fB/d) on exact
    /// projections: mm-level near its calibration depth, and the error grows away from it
    /// (at 1.2 m it is more than 3x the error at 0.6 m, at 0.3 m larger than at 0.6 m).
    #[test]
    fn approximate_model_error_grows_away_from_calibration_depth() {
        let phys = housing_rig();
        let opts = AnalysisOptions {
            calib_depth_m: 0.6,
            range_m: (0.6, 0.6),
            centre: CentreModel::Fixed,
            fit_grid: (9, 7),
            eval_grid: (3, 3),
            ..AnalysisOptions::default()
        };
        let calib = analyze(&phys, &opts).unwrap().calibration;
        let rect = stereo_rectify(&calib, &RectifyOptions::default()).unwrap();
        let left_from_rect = rect.left_from_rect();
        let err_at = |depth: f64| {
            let truth = grid_at_depth(depth);
            let est: Vec<_> = truth
                .iter()
                .map(|p| {
                    let (pl, pr) = project_pair(&phys, p);
                    let ql = rect.rectify_point(Side::Left, pl)?;
                    let qr = rect.rectify_point(Side::Right, pr)?;
                    point_from_disparity(&rect, ql.x, ql.y, ql.x - qr.x)
                        .map(|q| left_from_rect * nalgebra::Point3::from(q))
                        .map(|q| q.coords)
                })
                .collect();
            compare_to_truth(&est, &truth).unwrap()
        };
        let (e03, e06, e12) = (err_at(0.3), err_at(0.6), err_at(1.2));
        eprintln!(
            "approximate model rms error: 0.3 m {:.3} mm, 0.6 m {:.3} mm, 1.2 m {:.3} mm",
            e03.rms_m * 1e3,
            e06.rms_m * 1e3,
            e12.rms_m * 1e3
        );
        assert_eq!(e06.missing, 0, "{e06:?}");
        assert!(e06.rms_m < 3e-3, "at 0.6 m: {e06:?}");
        assert!(e12.rms_m > 3.0 * e06.rms_m, "0.6 m: {} m, 1.2 m: {} m", e06.rms_m, e12.rms_m);
        assert!(e03.rms_m > e06.rms_m, "0.3 m: {} m, 0.6 m: {} m", e03.rms_m, e06.rms_m);
    }

    /// A synthetic disparity map of the plane Z = 0.7 m (rectified frame) triangulates to
    /// Z = 0.7 m (1e-6 m, f32 disparities); invalid pixels, low confidence and the depth window
    /// drop points; colours and confidence follow their pixels; the raw-frame output is R1ᵀ
    /// of the rectified one.
    #[test]
    fn disparity_map_of_a_plane() {
        let calib = crate::rig::StereoCalibration {
            depth_m: None,
            left: crate::camera::PinholeCamera::ideal(64, 48, 60.0),
            right: crate::camera::PinholeCamera::ideal(64, 48, 60.0),
            left_from_right: Isometry3::new(
                Vector3::new(0.1, 0.0, 0.005),
                Vector3::new(0.0, 0.02, 0.0),
            ),
            rms_px: None,
            uncertainty: None,
        };
        let rect = stereo_rectify(&calib, &RectifyOptions::default()).unwrap();
        let z = 0.7;
        let d0 = rect.focal_px() * rect.baseline_m / z + (rect.left.cx - rect.right.cx);
        let mut disp = FloatImage::from_pixel(64, 48, image::Luma([d0 as f32]));
        disp.put_pixel(3, 4, image::Luma([f32::INFINITY]));
        let mut conf = FloatImage::from_pixel(64, 48, image::Luma([0.9]));
        conf.put_pixel(5, 5, image::Luma([0.1]));
        let colors = RgbImage::from_fn(64, 48, |x, y| image::Rgb([x as u8, y as u8, 7]));
        let o = DisparityOptions {
            frame: PointFrame::RectifiedLeft,
            min_confidence: 0.5,
            ..Default::default()
        };
        let r = triangulate_disparity(&disp, Some(&conf), Some(&colors), &rect, &o).unwrap();
        assert_eq!(r.cloud.len(), 64 * 48 - 2);
        r.cloud.validate().unwrap();
        for (p, px) in r.cloud.positions.iter().zip(&r.pixels) {
            assert!((p.z - z).abs() < 1e-6, "z = {}", p.z);
            assert!((p.x - (px[0] as f64 - rect.left.cx) * p.z / rect.left.fx).abs() < 1e-12);
        }
        let cols = r.cloud.colors.as_ref().unwrap();
        assert!(r.pixels.iter().zip(cols).all(|(px, c)| *c == [px[0] as u8, px[1] as u8, 7]));
        assert!(r.cloud.confidence.as_ref().unwrap().iter().all(|&c| c == 0.9));
        assert!(!r.pixels.contains(&[3, 4]) && !r.pixels.contains(&[5, 5]));

        let raw =
            triangulate_disparity(&disp, None, None, &rect, &DisparityOptions::default()).unwrap();
        assert_eq!(raw.cloud.len(), 64 * 48 - 1);
        let i = raw.pixels.iter().position(|p| *p == [10, 10]).unwrap();
        let j = r.pixels.iter().position(|p| *p == [10, 10]).unwrap();
        assert!(
            (raw.cloud.positions[i] - rect.left_from_rect().rotation * r.cloud.positions[j]).norm()
                < 1e-12
        );

        let window = DisparityOptions { min_depth_m: 0.8, ..Default::default() };
        assert!(triangulate_disparity(&disp, None, None, &rect, &window).unwrap().cloud.is_empty());
        let small = FloatImage::new(10, 10);
        assert!(matches!(
            triangulate_disparity(&small, None, None, &rect, &o),
            Err(Error::Mismatch(_))
        ));
    }
}

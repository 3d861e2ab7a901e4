//! The ground truth of a render: depth and the target masks at the raw pixel centres;
//! disparity, vertical offset, target and non-occlusion masks in the rectified left frame, all by
//! exact rays into the world; and the central calibration the simulator fits (memoised).

use super::world::World;
use image::GrayImage;
use nalgebra::Vector2;
use uw_core::analysis::{AnalysisOptions, analyze};
use uw_core::camera::{CameraModel, Ray};
use uw_core::error::Result;
use uw_core::par::par_rows;
use uw_core::pfm::FloatImage;
use uw_core::rectify::{Side, StereoRectification};
use uw_core::rig::PhysicalRig;

/// Depth (first surface) and the target mask at the raw left pixel centres, and the target mask
/// at the raw right pixel centres, by the exact back-projection of each pixel.
pub(super) fn raw_truth(phys: &PhysicalRig, world: &World) -> (FloatImage, GrayImage, GrayImage) {
    let (w, h) = phys.left.image_size();
    let mut gt = vec![[f32::INFINITY; 2]; (w * h) as usize];
    par_rows(&mut gt, w as usize, |y, row| {
        for (x, o) in row.iter_mut().enumerate() {
            if let Some(r) = phys.left.backproject(Vector2::new(x as f64, y as f64))
                && let Some(hit) = world.intersect(&r, f64::INFINITY)
            {
                *o = [hit.p.z as f32, if hit.target { 1.0 } else { 0.0 }];
            }
        }
    });
    let depth = FloatImage::from_raw(w, h, gt.iter().map(|v| v[0]).collect()).expect("w*h");
    let mask =
        GrayImage::from_raw(w, h, gt.iter().map(|v| if v[1] == 1.0 { 255 } else { 0 }).collect())
            .expect("w*h");
    // The right camera's mask, the same test through the right housing (rays into the left frame).
    let (wr, hr) = phys.right.image_size();
    let mut seen_right = vec![0u8; (wr * hr) as usize];
    par_rows(&mut seen_right, wr as usize, |y, row| {
        for (x, o) in row.iter_mut().enumerate() {
            if let Some(rc) = phys.right.backproject(Vector2::new(x as f64, y as f64)) {
                let r = Ray {
                    origin: phys.left_from_right.transform_point(&rc.origin.into()).coords,
                    dir: phys.left_from_right.transform_vector(&rc.dir),
                };
                if world.intersect(&r, f64::INFINITY).is_some_and(|h| h.target) {
                    *o = 255;
                }
            }
        }
    });
    let mask_right = GrayImage::from_raw(wr, hr, seen_right).expect("w*h");
    (depth, mask, mask_right)
}

/// The truth of a render in the rectified left frame of `rr`.
pub(super) struct RectifiedTruth {
    /// Disparity `x − x'` of the first surface (`inf` where invalid).
    pub(super) disparity: FloatImage,
    /// Residual vertical offset `y' − y`.
    pub(super) vertical_offset: FloatImage,
    /// 255 where the first surface is the target.
    pub(super) mask: GrayImage,
    /// 255 where the right camera sees the first surface point (not occluded).
    pub(super) nonocc: GrayImage,
}

/// Disparity, vertical offset, target and non-occlusion masks at the rectified left pixel
/// centres: rectified pixel → raw left pixel → exact ray → surface point → exact projection into
/// the raw right image → rectified right pixel.
pub(super) fn rectified_truth(
    rr: &StereoRectification,
    phys: &PhysicalRig,
    world: &World,
) -> RectifiedTruth {
    let (rw, rh) = (rr.left.width, rr.left.height);
    let right_from_left = phys.left_from_right.inverse();
    let mut dv = vec![[f32::INFINITY, f32::INFINITY, 0.0, 0.0]; (rw * rh) as usize];
    par_rows(&mut dv, rw as usize, |y, row| {
        for (x, o) in row.iter_mut().enumerate() {
            let Some(raw) = rr.unrectify_point(Side::Left, Vector2::new(x as f64, y as f64)) else {
                continue;
            };
            let Some(r) = phys.left.backproject(raw) else { continue };
            let Some(hit) = world.intersect(&r, f64::INFINITY) else { continue };
            o[2] = if hit.target { 1.0 } else { 0.0 };
            let pr = right_from_left.transform_point(&hit.p.into()).coords;
            let Some(q) = phys.right.project(&pr) else { continue };
            let Some(qr) = rr.rectify_point(Side::Right, q) else { continue };
            o[0] = (x as f64 - qr.x) as f32;
            o[1] = (qr.y - y as f64) as f32;
            // Visible to the right camera: its exact ray to the point meets nothing before.
            if let Some(rc) = phys.right.backproject(q) {
                let ray = Ray {
                    origin: phys.left_from_right.transform_point(&rc.origin.into()).coords,
                    dir: phys.left_from_right.transform_vector(&rc.dir),
                };
                let dist = (hit.p - ray.origin).norm();
                if world.bvh.intersect(&ray, 1e-9, dist - 1e-4).is_none() {
                    o[3] = 1.0;
                }
            }
        }
    });
    RectifiedTruth {
        disparity: FloatImage::from_raw(rw, rh, dv.iter().map(|v| v[0]).collect()).expect("w*h"),
        vertical_offset: FloatImage::from_raw(rw, rh, dv.iter().map(|v| v[1]).collect())
            .expect("w*h"),
        mask: GrayImage::from_raw(
            rw,
            rh,
            dv.iter().map(|v| if v[2] == 1.0 { 255 } else { 0 }).collect(),
        )
        .expect("w*h"),
        nonocc: GrayImage::from_raw(
            rw,
            rh,
            dv.iter().map(|v| if v[3] == 1.0 { 255 } else { 0 }).collect(),
        )
        .expect("w*h"),
    }
}

/// The calibration the simulator fits for a rig at a depth (memoised: the fit depends only on
/// the housings and the depth, and takes longer than a small render).
pub(super) fn fit_calibration(
    phys: &PhysicalRig,
    calib_depth_m: f64,
) -> Result<uw_core::rig::StereoCalibration> {
    use std::sync::{Mutex, OnceLock};
    type Key = (String, u64);
    static CACHE: OnceLock<Mutex<Vec<(Key, uw_core::rig::StereoCalibration)>>> = OnceLock::new();
    let key = (serde_json::to_string(phys).unwrap_or_default(), calib_depth_m.to_bits());
    let cache = CACHE.get_or_init(|| Mutex::new(Vec::new()));
    // A panic elsewhere while the lock was held cannot leave a half-written entry (entries are
    // pushed whole), so a poisoned cache is still a valid cache.
    let lock = || cache.lock().unwrap_or_else(|p| p.into_inner());
    if let Some((_, c)) = lock().iter().find(|(k, _)| *k == key) {
        return Ok(c.clone());
    }
    // Only the fit is needed: evaluate the approximation at the calibration depth alone.
    let opts = AnalysisOptions {
        calib_depth_m,
        range_m: (calib_depth_m, calib_depth_m),
        eval_grid: (3, 3),
        ..Default::default()
    };
    let calib = analyze(phys, &opts)?.calibration;
    let mut c = lock();
    if c.len() >= 64 {
        c.remove(0);
    }
    c.push((key, calib.clone()));
    Ok(calib)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::test_support::{board_plane, rig, spec};
    use crate::scene::{BubblePreset, PatternKind, SceneKind, render_scene};

    #[test]
    fn disparity_triangulates_to_the_board_plane_with_the_exact_model() {
        // Property: for rectified pixels with ground truth, the exact left ray of (x, y) and the
        // exact right ray of the rectified right pixel (x − d, y + v) both meet the analytic
        // board plane at the same point (within 1e-5 m); the vertical offset is not zero
        // everywhere (refraction vs the central calibration) but stays below 2 px.
        let r = render_scene(
            &rig(),
            &spec(SceneKind::Board, PatternKind::None, BubblePreset::None, (160, 120)),
        )
        .unwrap();
        let (n, d, _) = board_plane(&r);
        let rect = &r.rectifier.as_ref().unwrap().rect;
        let phys = r.rig.physical.unwrap();
        let (disp, vert) = (r.disparity.as_ref().unwrap(), r.vertical_offset.as_ref().unwrap());
        let (mut checked, mut max_v) = (0, 0f64);
        for y in (0..120).step_by(7) {
            for x in (0..160).step_by(7) {
                let dv = disp.get_pixel(x, y).0[0];
                if !dv.is_finite() {
                    continue;
                }
                let vv = vert.get_pixel(x, y).0[0] as f64;
                max_v = max_v.max(vv.abs());
                let raw_l =
                    rect.unrectify_point(Side::Left, Vector2::new(x as f64, y as f64)).unwrap();
                let rl = phys.left.backproject(raw_l).unwrap();
                let pl = rl.at(rl.intersect_plane(&n, d).unwrap());
                let raw_r = rect
                    .unrectify_point(Side::Right, Vector2::new(x as f64 - dv as f64, y as f64 + vv))
                    .unwrap();
                let rr = phys.right.backproject(raw_r).unwrap();
                let rr = Ray {
                    origin: phys.left_from_right.transform_point(&rr.origin.into()).coords,
                    dir: phys.left_from_right.transform_vector(&rr.dir),
                };
                let pr = rr.at(rr.intersect_plane(&n, d).unwrap());
                assert!((pl - pr).norm() < 1e-5, "({x}, {y}): {pl:?} vs {pr:?}");
                checked += 1;
            }
        }
        assert!(checked > 60, "only {checked} pixels with ground truth");
        assert!(max_v > 1e-4 && max_v < 2.0, "max vertical offset {max_v}");
    }

    #[test]
    fn mask_and_depth_match_the_analytic_board() {
        // Property: the mask is exactly the set of raw left pixels whose exact ray meets the
        // 0.30 x 0.24 m board rectangle (at most 0.5 % disagreement, at the edges), and depth
        // there is the z of that intersection (1e-5 m).
        let r = render_scene(
            &rig(),
            &spec(SceneKind::Board, PatternKind::Wave, BubblePreset::None, (160, 120)),
        )
        .unwrap();
        let (n, d, left_from_object) = board_plane(&r);
        let phys = r.rig.physical.unwrap();
        let mut disagree = 0;
        for y in 0..120u32 {
            for x in 0..160u32 {
                let ray = phys.left.backproject(Vector2::new(x as f64, y as f64)).unwrap();
                let hit = ray.intersect_plane(&n, d).map(|t| ray.at(t)).filter(|p| {
                    let q = left_from_object.inverse_transform_point(&(*p).into());
                    q.x.abs() <= 0.15 && q.y.abs() <= 0.12
                });
                let m = r.mask.get_pixel(x, y).0[0] == 255;
                if m != hit.is_some() {
                    disagree += 1;
                } else if let Some(p) = hit {
                    assert!((r.depth.get_pixel(x, y).0[0] as f64 - p.z).abs() < 1e-5);
                }
            }
        }
        assert!(disagree <= 96, "{disagree} pixels disagree");
        let frac = r.mask.pixels().filter(|p| p.0[0] == 255).count() as f64 / (160.0 * 120.0);
        assert!(frac > 0.2 && frac < 0.95, "board covers {frac}");
        // The right mask: the same property for raw right pixels (rays moved into the left frame).
        let mut disagree_r = 0;
        for y in 0..120u32 {
            for x in 0..160u32 {
                let rc = phys.right.backproject(Vector2::new(x as f64, y as f64)).unwrap();
                let ray = Ray {
                    origin: phys.left_from_right.transform_point(&rc.origin.into()).coords,
                    dir: phys.left_from_right.transform_vector(&rc.dir),
                };
                let hit = ray.intersect_plane(&n, d).map(|t| ray.at(t)).is_some_and(|p| {
                    let q = left_from_object.inverse_transform_point(&p.into());
                    q.x.abs() <= 0.15 && q.y.abs() <= 0.12
                });
                disagree_r += usize::from((r.mask_right.get_pixel(x, y).0[0] == 255) != hit);
            }
        }
        assert!(disagree_r <= 96, "{disagree_r} right pixels disagree");
        // The board is centred between the cameras, so it sits further left in the right view.
        let mean_x = |m: &GrayImage| {
            let on: Vec<f64> =
                m.enumerate_pixels().filter(|p| p.2.0[0] == 255).map(|p| p.0 as f64).collect();
            on.iter().sum::<f64>() / on.len() as f64
        };
        assert!(mean_x(&r.mask_right) < mean_x(&r.mask) - 2.0);
    }
}

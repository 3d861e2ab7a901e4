//! Mask-limited disparity ranges on a simulator pair: time and accuracy of census + SGM without a
//! mask, with the target mask as ROI, and with the mask plus per-pixel bounds from both masks.
//!
//! Renders `fish` at 0.6 m (640x480, wave pattern, the `housing` rig), rectifies the pair and the
//! two raw target masks, and runs three variants over the same global range (depths 0.3..2 m):
//!
//! - `plain`: `sgm` on the whole image;
//! - `mask_roi`: `sgm` with the rectified left mask (work limited to its bounding box);
//! - `mask_bounds`: `sgm_bounded` with the mask and `DisparityBounds::from_masks` (left and right
//!   rectified masks, 3 px margin): fewer disparities, and none outside a pixel's row extent;
//! - `mask_bounds_depth`: the same bounds intersected with the depths `depth_m ± 0.25 m`
//!   (`DisparityBounds::from_depth_range`), as a known working distance gives.
//!
//! Accuracy is measured inside the rectified left mask against the simulator's exact disparity.
//! Prints JSON. Usage:
//! `cargo run --release -p uw-core --example mask_ranges [-- depth_m [scene [repeats]]]`.

use image::{GrayImage, Luma};
use std::time::Instant;
use uw_core::presets::builtin_rig;
use uw_core::rectify::Side;
use uw_core::stereo::metrics::disparity_metrics;
use uw_core::stereo::sgm::{SgmParams, sgm};
use uw_core::stereo::{DisparityBounds, DisparityResult, sgm_bounded};
use uw_sim::scene::{SceneKind, SceneSpec, render_scene};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let depth_m: f64 = args.get(1).map(|s| s.parse()).transpose()?.unwrap_or(0.6);
    let kind: SceneKind = match args.get(2).map(String::as_str) {
        None | Some("fish") => SceneKind::Fish,
        Some("board") => SceneKind::Board,
        Some("head") => SceneKind::Head,
        Some(other) => return Err(format!("scene {other:?}: use fish, board or head").into()),
    };
    let repeats: usize = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(3);
    let scene_name = format!("{kind:?}").to_lowercase();
    let mut spec = SceneSpec::new(kind, depth_m);
    spec.size = Some((640, 480));
    let t0 = Instant::now();
    let r = render_scene(&builtin_rig("housing")?, &spec)?;
    let render_s = t0.elapsed().as_secs_f64();
    let rect = r.rectifier.as_ref().ok_or("the scene was rendered without rectification")?;
    let (l_rgb, r_rgb) = r.rectified.as_ref().ok_or("no rectified pair")?;
    let (left, right) = (image::imageops::grayscale(l_rgb), image::imageops::grayscale(r_rgb));
    let binarise = |m: GrayImage| {
        GrayImage::from_fn(m.width(), m.height(), |x, y| {
            Luma([if m.get_pixel(x, y).0[0] >= 128 { 255 } else { 0 }])
        })
    };
    let mask_l = binarise(rect.rectify(Side::Left, &r.mask, "left mask")?);
    let mask_r = binarise(rect.rectify(Side::Right, &r.mask_right, "right mask")?);
    let truth = r.disparity.as_ref().ok_or("no ground-truth disparity")?;
    let (w, h) = left.dimensions();

    // The global range a user sets from the working volume (0.3..2 m), 16-aligned as SGBM wants.
    let depth_bounds = DisparityBounds::from_depth_range(&rect.rect, w, h, 0.3, 2.0)?;
    let (lo, n) = depth_bounds.global_range(None).ok_or("empty depth range")?;
    let min_disparity = lo.max(0);
    let num_disparities = (n - (min_disparity - lo) as u32).div_ceil(16) * 16;
    let params = SgmParams { min_disparity, num_disparities, ..Default::default() };
    let hi = (min_disparity + num_disparities as i32 - 1) as f32;
    let bounds =
        DisparityBounds::from_masks(&mask_l, Some(&mask_r), min_disparity as f32, hi, 3.0)?;
    let searched = bounds.global_range(Some(&mask_l));
    // Mask bounds within a depth interval around the target (known working depth ± 0.25 m).
    let near = DisparityBounds::from_depth_range(
        &rect.rect,
        w,
        h,
        (depth_m - 0.25).max(0.05),
        depth_m + 0.25,
    )?;
    let bounds_depth = bounds.intersect(&near)?;
    let searched_depth = bounds_depth.global_range(Some(&mask_l));

    let timed = |f: &dyn Fn() -> uw_core::error::Result<DisparityResult>| -> uw_core::error::Result<(f64, DisparityResult)> {
        let mut out = f()?;
        let mut best = f64::INFINITY;
        for _ in 0..repeats {
            let t = Instant::now();
            out = f()?;
            best = best.min(t.elapsed().as_secs_f64());
        }
        Ok((best, out))
    };
    type Variant<'a> = (&'a str, Box<dyn Fn() -> uw_core::error::Result<DisparityResult> + 'a>);
    let variants: Vec<Variant> = vec![
        ("plain", Box::new(|| sgm(&left, &right, &params, None))),
        ("mask_roi", Box::new(|| sgm(&left, &right, &params, Some(&mask_l)))),
        (
            "mask_bounds",
            Box::new(|| sgm_bounded(&left, &right, &params, Some(&mask_l), Some(&bounds))),
        ),
        (
            "mask_bounds_depth",
            Box::new(|| sgm_bounded(&left, &right, &params, Some(&mask_l), Some(&bounds_depth))),
        ),
    ];
    let mut results = serde_json::Map::new();
    let mut plain_s = f64::NAN;
    for (name, f) in &variants {
        let (s, out) = timed(f.as_ref())?;
        if *name == "plain" {
            plain_s = s;
        }
        let m = disparity_metrics(&out.disparity, truth, Some(&mask_l))?;
        results.insert(
            name.to_string(),
            serde_json::json!({
                "seconds": s,
                "speedup_vs_plain": plain_s / s,
                "bad_1_percent": m.bad_1_percent,
                "bad_2_percent": m.bad_2_percent,
                "bad_2_all_percent": m.bad_2_all_percent,
                "epe_px": m.epe_px,
                "density_percent": m.density_percent,
                "gt_pixels": m.gt_pixels,
            }),
        );
    }
    let mask_px = mask_l.pixels().filter(|p| p.0[0] != 0).count();
    let report = serde_json::json!({
        "scene": scene_name,
        "depth_m": depth_m,
        "size": [w, h],
        "render_seconds": render_s,
        "mask_pixels": mask_px,
        "global_range": {"min_disparity": min_disparity, "num_disparities": num_disparities},
        "bounds_range_in_mask": searched.map(|(a, n)| serde_json::json!({"min_disparity": a, "num_disparities": n})),
        "bounds_depth_range_in_mask": searched_depth.map(|(a, n)| serde_json::json!({"min_disparity": a, "num_disparities": n})),
        "repeats": repeats,
        "results": results,
    });
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(())
}

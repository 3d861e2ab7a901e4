//! The texture check of the classical matchers (issue 25) on simulator renders: density and
//! errors with and without it, on a fish before a dark, noise-free background matched without a
//! mask (where SGM fills the flat background with wrong matches) and on suite-like scenes
//! (fish, head, seabed, board; the default underwater sensor, with and without the mask).
//!
//! For each scene and each setting of the check (off; the large window alone; the centre window
//! without the flat margin; the default; other thresholds) it reports: points in the cloud, density and bad-2
//! inside the true target mask, the share of the cloud farther than 5 mm from the true surface
//! (before any ICP), and the trimmed shape RMSE before ICP.
//!
//! `cargo run --release -p uw-pipeline --example texture_check -- [WIDTH] [--json OUT]`
//! (default 640 px wide, 480 high).

use std::sync::Arc;
use uw_core::geometry::bvh::Bvh;
use uw_core::stereo::TextureCheck;
use uw_eval::{GroundTruth, score};
use uw_pipeline::{Pipeline, ReconstructOptions, SemiDense, Sgm, StereoInput};
use uw_sim::scene::{PatternKind, SceneKind, SceneRender, SceneSpec, render_scene};

/// A scene of the study.
struct Case {
    name: &'static str,
    spec: SceneSpec,
    masked: bool,
}

fn cases(width: u32) -> Vec<Case> {
    let height = width * 3 / 4;
    let base = |kind: SceneKind, depth: f64, seed: u64| {
        let mut s = SceneSpec::new(kind, depth);
        s.pattern = PatternKind::Wave;
        s.size = Some((width, height));
        s.seed = seed;
        s.rectify = true;
        s
    };
    // Dark and noise-free: no sensor noise, no backscatter veil, no caustics or forward
    // scatter, a black background; the target keeps its texture and the pattern.
    let mut dark = base(SceneKind::Fish, 0.6, 11);
    dark.effects.read_noise = 0.0;
    dark.effects.full_well_e = 0.0;
    dark.effects.background = 0.0;
    dark.water.backscatter_rgb = [0.0; 3];
    dark.water.caustics = 0.0;
    dark.water.forward_scatter = 0.0;
    let mut out = vec![Case { name: "fish-dark-noise-free-unmasked", spec: dark, masked: false }];
    for (name, kind, depth, seed) in [
        ("fish", SceneKind::Fish, 0.6, 21),
        ("head", SceneKind::Head, 0.8, 22),
        ("seabed", SceneKind::Seabed, 0.8, 23),
        ("board", SceneKind::Board, 0.6, 24),
    ] {
        for masked in [true, false] {
            let n: &'static str =
                Box::leak(format!("{name}-{}", if masked { "masked" } else { "unmasked" }).into());
            out.push(Case { name: n, spec: base(kind.clone(), depth, seed), masked });
        }
    }
    out
}

/// Share (percent) of `cloud` farther than `limit_m` from the triangles of `bvh`.
fn share_off(cloud: &[nalgebra::Vector3<f64>], bvh: &Bvh, limit_m: f64) -> f64 {
    let off = cloud
        .iter()
        .filter(|p| {
            bvh.closest_point(p, limit_m, None).is_none_or(|c| (c.point - **p).norm() > limit_m)
        })
        .count();
    100.0 * off as f64 / cloud.len().max(1) as f64
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let width: u32 = args.get(1).filter(|a| !a.starts_with("--")).map_or(Ok(640), |s| s.parse())?;
    let json_out = args.iter().position(|a| a == "--json").and_then(|i| args.get(i + 1)).cloned();
    let rig = uw_core::presets::builtin_rig("housing")?;
    // (threshold, centre window, flat margin): the check off, the large window alone (as
    // first built), the default, and the default with other thresholds.
    let d = TextureCheck::default();
    let checks = [
        TextureCheck::off(),
        TextureCheck { centre_half_window: d.half_window, flat_margin: 0, ..d },
        TextureCheck { flat_margin: 0, ..d },
        d,
        TextureCheck { min_gradient: 0.25, ..d },
        TextureCheck { min_gradient: 1.0, ..d },
        TextureCheck { min_gradient: 2.0, ..d },
    ];
    println!(
        "{:<32} {:>10} {:>6} {:>6} {:>6} {:>8} {:>7} {:>7} {:>9} {:>9}",
        "scene",
        "matcher",
        "thresh",
        "centre",
        "margin",
        "points",
        "dens %",
        "bad2 %",
        ">5mm %",
        "rmse mm"
    );
    let mut rows = Vec::new();
    for case in cases(width) {
        let r: SceneRender = render_scene(&rig, &case.spec)?;
        let truth = GroundTruth {
            disparity: r.disparity.clone(),
            mesh: Some(r.mesh.clone()),
            depth_m: Some(case.spec.depth_m),
        };
        let bvh = Bvh::new(&r.mesh);
        let input = StereoInput {
            left: r.left.clone(),
            right: r.right.clone(),
            left_mask: case.masked.then(|| r.mask.clone()),
            right_mask: None,
        };
        let opts = ReconstructOptions {
            min_depth_m: case.spec.depth_m - 0.25,
            max_depth_m: case.spec.depth_m + 0.35,
            working_depth_m: Some(case.spec.depth_m),
            ..Default::default()
        };
        for matcher in ["sgm", "semi-dense"] {
            for &texture in &checks {
                let est: Arc<dyn uw_pipeline::DisparityEstimator> = if matcher == "sgm" {
                    Arc::new(Sgm { texture, ..Default::default() })
                } else {
                    Arc::new(SemiDense { texture, ..Default::default() })
                };
                let pipe = Pipeline::new(opts.clone()).with_estimator(est);
                let rec = pipe.reconstruct_with_truth(
                    &rig_of(&r),
                    &input,
                    Some(&r.mask),
                    &mut |_, _| {},
                )?;
                let s = score(&rec, &truth)?;
                let off = share_off(&rec.cloud.positions, &bvh, 0.005);
                println!(
                    "{:<32} {:>10} {:>6.2} {:>6} {:>6} {:>8} {:>7.1} {:>7.2} {:>9.2} {:>9.3}",
                    case.name,
                    matcher,
                    texture.min_gradient,
                    texture.centre_half_window,
                    texture.flat_margin,
                    s.points.unwrap_or(0),
                    s.density_percent.unwrap_or(f64::NAN),
                    s.bad_2_percent.unwrap_or(f64::NAN),
                    off,
                    s.rmse_before_icp_mm.unwrap_or(f64::NAN)
                );
                rows.push(serde_json::json!({
                    "scene": case.name, "matcher": matcher, "min_gradient": texture.min_gradient,
                    "centre_half_window": texture.centre_half_window, "flat_margin": texture.flat_margin,
                    "points": s.points,
                    "density_percent": s.density_percent, "bad_2_percent": s.bad_2_percent,
                    "cloud_over_5mm_percent": off, "rmse_before_icp_mm": s.rmse_before_icp_mm,
                }));
            }
        }
    }
    if let Some(path) = json_out {
        std::fs::write(&path, serde_json::to_string_pretty(&rows)? + "\n")?;
    }
    Ok(())
}

/// The rig a render was made with (its scaled cameras and fitted calibration).
fn rig_of(r: &SceneRender) -> uw_core::rig::Rig {
    r.rig.clone()
}

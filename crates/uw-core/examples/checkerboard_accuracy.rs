//! Corner accuracy of `detect_checkerboard` on `uw_sim` calibration sets, against blur
//! and noise. Writes each set (PNGs + truth.json) under `OUT_DIR/<condition>/` so that
//! `benches/checkerboard_vs_opencv.py --synth-dir OUT_DIR` can run OpenCV on the same images.
//!
//! `cargo run --release -p uw-core --example checkerboard_accuracy -- [OUT_DIR] [VIEWS]`
//! (defaults `out/checker_sets`, 10 views; 640x512 through the built-in `housing` rig).

use nalgebra::Vector2;
use uw_core::calib::checkerboard::{DetectOptions, detect_checkerboard};
use uw_core::presets::builtin_rig;
use uw_sim::{CalibSetSpec, CalibTruth, Checkerboard, RenderEffects, render_calibration_set};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let out = std::path::PathBuf::from(args.get(1).map_or("out/checker_sets", |s| s.as_str()));
    let views: usize = args.get(2).map_or(Ok(10), |s| s.parse())?;
    let rig = builtin_rig("housing")?;
    let only = std::env::var("UW_ONLY").unwrap_or_default();
    let mut conditions: Vec<(String, RenderEffects)> = Vec::new();
    for blur in [0.0, 1.0, 2.0, 3.0] {
        conditions.push((
            format!("clean_blur{blur}"),
            RenderEffects { blur_sigma_px: blur, ..RenderEffects::clean() },
        ));
    }
    for blur in [0.8, 2.0] {
        for noise in [0.01, 0.03] {
            conditions.push((
                format!("underwater_blur{blur}_noise{noise}"),
                RenderEffects {
                    blur_sigma_px: blur,
                    read_noise: noise,
                    ..RenderEffects::underwater()
                },
            ));
        }
    }
    println!(
        "{:<34} {:>9} {:>9} {:>8} {:>8} {:>9}",
        "condition", "full ok", "partial", "rms px", "max px", "ms/image"
    );
    for (name, effects) in conditions {
        if !name.contains(&only) {
            continue;
        }
        let mut spec = CalibSetSpec::new(Checkerboard::new(9, 6, 0.025), false);
        spec.views = views;
        spec.image_scale = 0.5;
        spec.effects = effects;
        let dir = out.join(&name);
        // Reuse a set rendered by an earlier run (same spec) to save time.
        let truth = match CalibTruth::load(dir.join("truth.json")) {
            Ok(t) if t.views.len() == views && t.effects == effects => t,
            _ => render_calibration_set(&rig, &spec, &dir)?.truth,
        };
        let (mut full, mut found, mut partial, mut partial_accepted) = (0, 0, 0, 0);
        let mut sq = Vec::new();
        let mut secs = 0.0;
        for v in &truth.views {
            for (file, truth) in [(&v.left_image, &v.left), (&v.right_image, &v.right)] {
                let img = image::open(dir.join(file))?.into_luma8();
                let t0 = std::time::Instant::now();
                let res = detect_checkerboard(&img, (9, 6), &DetectOptions::default());
                secs += t0.elapsed().as_secs_f64();
                if truth.visible() < truth.corners_px.len() {
                    partial += 1;
                    partial_accepted += res.is_ok() as usize;
                    continue;
                }
                full += 1;
                if let Ok(c) = res {
                    found += 1;
                    for (p, t) in c.points.iter().zip(&truth.corners_px) {
                        let t = t.expect("full view");
                        sq.push((p - Vector2::new(t[0], t[1])).norm());
                    }
                }
            }
        }
        let rms = (sq.iter().map(|e| e * e).sum::<f64>() / sq.len().max(1) as f64).sqrt();
        let max = sq.iter().copied().fold(0.0, f64::max);
        let n = (full + partial) as f64;
        println!(
            "{name:<34} {:>9} {:>9} {rms:>8.3} {max:>8.3} {:>9.1}",
            format!("{found}/{full}"),
            format!("{partial_accepted}/{partial} acc"),
            1000.0 * secs / n
        );
    }
    Ok(())
}

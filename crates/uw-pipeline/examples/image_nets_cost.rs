//! The cost of the default learned stages per 640x480 pair (issue 21's speed goal: U-Net +
//! restorer <= 40 ms on ONNX Runtime with 2 threads): the shipped U-Net on both rectified views
//! (the segment stage, at its 320 px working width) and the shipped restorer on the rectified
//! left view inside the U-Net's mask box (the texture stage), on the fish at 0.6 m (seed 11,
//! as `uw-recon synth scene --scene fish --depth-m 0.6 --seed 11 --size 640x480` makes it).
//! One warm-up call each (session creation, first allocation), then medians over `--reps`.
//! Prints one JSON object.
//!
//! ```text
//! VIRTUAL_ENV=/work/main/.venv RAYON_NUM_THREADS=2 nice -n 10 cargo run --release -p uw-pipeline \
//!     --features ort --example image_nets_cost -- [--reps 10] [--backend ort|cpu|wgpu]
//! ```
//! ONNX Runtime's intra-op pool has `RAYON_NUM_THREADS` threads (`uw_gpu::ort::environment`).

use uw_gpu::Backend;
use uw_pipeline::image_net::ImageModel;
use uw_pipeline::{CnnRestorer, Segmenter, TextureRestorer, UnetSegmenter};
use uw_sim::scene::{SceneKind, SceneSpec, render_scene};

/// Median seconds of `reps` calls of `f`, and the last result.
fn timed<T>(reps: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let mut times = Vec::with_capacity(reps);
    let mut out = None;
    for _ in 0..reps {
        let t = std::time::Instant::now();
        out = Some(f());
        times.push(t.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    (times[times.len() / 2], out.expect("reps >= 1"))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let arg =
        |name: &str| args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).cloned();
    let reps: usize = arg("--reps").map(|s| s.parse()).transpose()?.unwrap_or(10).max(1);
    let backend: Backend = arg("--backend").unwrap_or_else(|| "ort".into()).parse()?;
    let rig = uw_core::presets::builtin_rig("housing")?;
    let mut spec = SceneSpec::new(SceneKind::Fish, 0.6);
    spec.size = Some((640, 480));
    spec.seed = 11;
    spec.rectify = true;
    let scene = render_scene(&rig, &spec)?;
    let (left, right) = scene.rectified.clone().ok_or("the scene was rendered without rectify")?;
    let seg = UnetSegmenter::new(&ImageModel::Shipped, backend)?;
    let res = CnnRestorer::new(&ImageModel::Shipped, backend)?;
    let masks = seg.segment(&left, &right)?;
    let mask = masks.left.clone().ok_or("the U-Net gave no left mask")?;
    res.restore(&left, Some(&mask))?;
    let (segment_s, m) = timed(reps, || seg.segment(&left, &right));
    m?;
    let (restore_s, t) = timed(reps, || res.restore(&left, Some(&mask)));
    t?;
    let (pair_s, p) = timed(reps, || -> uw_pipeline::Result<()> {
        let m = seg.segment(&left, &right)?;
        res.restore(&left, m.left.as_ref())?;
        Ok(())
    });
    p?;
    let on = mask.pixels().filter(|p| p.0[0] != 0).count();
    let out = serde_json::json!({
        "size": [left.width(), left.height()],
        "segment_ms": 1e3 * segment_s,
        "restore_ms": 1e3 * restore_s,
        "pair_ms": 1e3 * pair_s,
        "goal_ms": 40.0,
        "mask_fraction": on as f64 / (left.width() * left.height()) as f64,
        "unet": seg.details(),
        "restorer": res.details(),
        "threads": uw_core::par::threads(),
        "reps": reps,
    });
    println!("{}", serde_json::to_string_pretty(&out)?);
    Ok(())
}

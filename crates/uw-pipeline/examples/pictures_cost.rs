//! What the pictures add to a reconstruction: the default pipeline (SGM, grid mesh) on the
//! 640x480 fish (0.6 m, seed 11, as `uw-recon synth scene --scene fish --depth-m 0.6 --seed 11
//! --size 640x480` makes it), then, as medians over `--reps` runs,
//!
//! - `write_s`: the whole write stage (`write_outputs`, every file, `shape.png` included; from
//!   `common::post_match_figures`, printed in full as `post_match`),
//! - `shape_s`: drawing `shape.png` alone (`shape_picture`: three 480x400 views) and
//!   `shape_png_s` with its PNG encoding (in `write_outputs` it runs beside the other PNGs'
//!   encoding, so the stage grows by less than this),
//! - `error_png_s`: `error.png` (`uw_eval::write_error_png`: closest points on the truth mesh
//!   for every point, the map, the histogram, PNG encoding and the file),
//!
//! and their share of the reconstruction's own time. Prints one JSON object.
//!
//! ```text
//! RAYON_NUM_THREADS=2 nice -n 10 cargo run --release -p uw-pipeline --example pictures_cost -- [--reps 5]
//! ```

use uw_pipeline::{Pipeline, ReconstructOptions, StereoInput, shape_picture};
use uw_sim::scene::{SceneKind, SceneSpec, render_scene};

mod common;
use common::{post_match_figures, timed};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let arg =
        |name: &str| args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).cloned();
    let reps: usize = arg("--reps").map(|s| s.parse()).transpose()?.unwrap_or(5).max(1);
    let rig = uw_core::presets::builtin_rig("housing")?;
    let mut spec = SceneSpec::new(SceneKind::Fish, 0.6);
    spec.size = Some((640, 480));
    spec.seed = 11;
    let scene = render_scene(&rig, &spec)?;
    let input = StereoInput {
        left: scene.left.clone(),
        right: scene.right.clone(),
        left_mask: Some(scene.mask.clone()),
        right_mask: Some(scene.mask_right.clone()),
    };
    let opts = ReconstructOptions { min_depth_m: 0.4, max_depth_m: 0.9, ..Default::default() };
    let pipeline = Pipeline::new(opts);
    let (recon_s, rec) = timed(reps, || pipeline.reconstruct(&scene.rig, &input, &mut |_, _| {}));
    let rec = rec?;
    let dir = std::env::temp_dir().join(format!("uw-pictures-cost-{}", std::process::id()));
    let post = post_match_figures(&rec, reps, "pictures")?;
    let write_s = post["write_s"].as_f64().ok_or("no write_s")?;
    let (shape_s, img) = timed(reps, || shape_picture(&rec));
    let img = img?.ok_or("no shape picture for a non-empty reconstruction")?;
    let (encode_s, png) = timed(reps, || uw_core::export::encode_png(&img));
    let png_bytes = png?.len();
    let shape_png_s = shape_s + encode_s;
    std::fs::create_dir_all(&dir)?;
    let path = dir.join("error.png");
    let (error_png_s, stats) = timed(reps, || uw_eval::write_error_png(&rec, &scene.mesh, &path));
    let (stats, _) = stats?;
    let error_bytes = std::fs::metadata(&path)?.len();
    std::fs::remove_dir_all(&dir)?;
    let out = serde_json::json!({
        "points": rec.cloud.len(),
        "triangles": rec.mesh.as_ref().map(|m| m.triangles.len()),
        "reconstruct_s": recon_s,
        "write_s": write_s,
        "shape_s": shape_s,
        "shape_encode_s": encode_s,
        "shape_png_s": shape_png_s,
        "shape_png_bytes": png_bytes,
        "error_png_s": error_png_s,
        "error_png_bytes": error_bytes,
        "pictures_over_reconstruct": (shape_png_s + error_png_s) / recon_s,
        "error_map": stats,
        "post_match": post,
        "threads": uw_core::par::threads(),
        "reps": reps,
    });
    println!("{}", serde_json::to_string_pretty(&out)?);
    Ok(())
}

//! Helpers shared by the pipeline's benchmark examples.

use std::time::Instant;
use uw_pipeline::{Reconstruction, write_outputs};

/// The median of `v` (upper median for an even count).
pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Median seconds of `reps` calls of `f`, and the last call's result.
pub fn timed<T>(reps: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let mut times = Vec::new();
    let mut out = None;
    for _ in 0..reps {
        let t = Instant::now();
        out = Some(f());
        times.push(t.elapsed().as_secs_f64());
    }
    (median(times), out.expect("reps >= 1"))
}

/// The stage times of `rec`, the median write stage (every output file, into a temporary folder
/// named by `tag`, removed after) and the goal-4 figure: outliers + normals + mesh + write, and
/// that over the match time.
pub fn post_match_figures(
    rec: &Reconstruction,
    reps: usize,
    tag: &str,
) -> Result<serde_json::Value, Box<dyn std::error::Error>> {
    let dir = std::env::temp_dir().join(format!("uw-bench-{}-{tag}", std::process::id()));
    let (write_s, files) = timed(reps, || write_outputs(rec, &dir, None));
    files?;
    std::fs::remove_dir_all(&dir)?;
    let t = |s: &str| rec.timings.iter().find(|(n, _)| n == s).map_or(0.0, |(_, v)| *v);
    let post = t("outliers") + t("normals") + t("mesh") + write_s;
    Ok(serde_json::json!({
        "points": rec.cloud.len(),
        "triangles": rec.mesh.as_ref().map(|m| m.triangles.len()),
        "stage_seconds": rec.timings,
        "write_s": write_s,
        "outliers_normals_mesh_write_s": post,
        "post_over_match": post / t("match"),
    }))
}

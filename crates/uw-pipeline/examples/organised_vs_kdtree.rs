//! Times the outliers and normals stages both ways on one dense cloud: the k-d tree functions of
//! `uw_core::cloud` (k nearest) against `uw_core::cloud::organised` (the image window of radius
//! `window_radius_for_k(k)`), on the points of a simulator seabed filling a 640x480 view: by
//! default the cloud of the render's true disparity (every pixel, 307 200 points: a perfect dense
//! matcher), with `--cloud sgm` the cloud SGM gives through the pipeline (outlier removal off;
//! about 205k points, and the median error of both methods' normals against the truth).
//!
//! Also the pipeline's stages on the SGM cloud both ways (default options: outliers, normals,
//! grid mesh), the write stage of every output file, and binary PLY writing of the cloud with
//! its normals.
//!
//! Prints one JSON object (median seconds per path, the match time, agreement of the normals) and,
//! with `--points FILE`, writes the cloud as little-endian f64 `x y z` triples for
//! `benches/organised_vs_open3d.py`, which runs this example and Open3D on the same points.
//!
//! ```text
//! nice -n 10 cargo run --release -p uw-pipeline --example organised_vs_kdtree -- [--reps 5] [--k 16]
//!     [--cloud truth|sgm] [--scene seabed|board|fish|head] [--depth-m 0.6] [--points FILE]
//! ```

use nalgebra::Vector3;
use uw_core::cloud::organised::{DEFAULT_MAX_DEPTH_CHANGE, OrganisedCloud, window_radius_for_k};
use uw_core::cloud::{estimate_normals, statistical_outlier_indices};
use uw_core::export::{PlyOptions, write_ply_cloud};
use uw_core::triangulate::{DisparityOptions, triangulate_disparity};
use uw_pipeline::{NeighbourSearch, Pipeline, ReconstructOptions, StereoInput};
use uw_sim::scene::{SceneKind, SceneSpec, render_scene};

mod common;
use common::{median, post_match_figures, timed};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let arg =
        |name: &str| args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).cloned();
    let reps: usize = arg("--reps").map(|s| s.parse()).transpose()?.unwrap_or(5).max(1);
    let k: usize = arg("--k").map(|s| s.parse()).transpose()?.unwrap_or(16);
    let std_ratio = 2.0;

    let depth_m: f64 = arg("--depth-m").map(|s| s.parse()).transpose()?.unwrap_or(0.6);
    let kind = SceneKind::parse(&arg("--scene").unwrap_or_else(|| "seabed".into()))?;
    let mut spec = SceneSpec::new(kind, depth_m);
    spec.size = Some((640, 480));
    spec.supersample = 1;
    spec.seed = 5;
    let scene = render_scene(&uw_core::presets::builtin_rig("housing")?, &spec)?;
    let input = StereoInput {
        left: scene.left.clone(),
        right: scene.right.clone(),
        left_mask: None,
        right_mask: None,
    };
    let opts = ReconstructOptions {
        outlier_k: 0,
        mesh: false,
        min_depth_m: depth_m - 0.2,
        max_depth_m: depth_m + 0.3,
        ..Default::default()
    };
    let rec = Pipeline::new(opts).reconstruct(&scene.rig, &input, &mut |_, _| {})?;
    let match_s =
        rec.timings.iter().find(|(s, _)| s == "match").map(|(_, t)| *t).unwrap_or(f64::NAN);
    let size = rec.rectified_left.dimensions();
    let r: usize =
        arg("--radius").map(|s| s.parse()).transpose()?.unwrap_or_else(|| window_radius_for_k(k));
    // The noise-free cloud of the true disparity: every pixel of a view the seabed fills
    // (640x480 = 307 200 points), what a perfect dense matcher would give.
    let gt = scene.disparity.as_ref().ok_or("the render has no true disparity")?;
    let tc =
        triangulate_disparity(gt, None, None, &rec.rectification, &DisparityOptions::default())?;
    let torg = OrganisedCloud::new(&tc.cloud.positions, &tc.pixels, size)?;
    let tn = torg.normals(r, DEFAULT_MAX_DEPTH_CHANGE, &Vector3::zeros())?;
    let use_truth = arg("--cloud").as_deref() != Some("sgm");
    let (pts, pixels) = if use_truth {
        (&tc.cloud.positions, &tc.pixels)
    } else {
        (&rec.cloud.positions, &rec.pixels)
    };

    let (kd_sor_s, kd_keep) = timed(reps, || statistical_outlier_indices(pts, k, std_ratio));
    let (org_sor_s, org_keep) = timed(reps, || {
        OrganisedCloud::new(pts, pixels, size)?.statistical_outlier_indices(r, std_ratio)
    });
    let (kd_n_s, kd_n) = timed(reps, || estimate_normals(pts, k, &Vector3::zeros()));
    let (org_n_s, org_n) = timed(reps, || {
        OrganisedCloud::new(pts, pixels, size)?.normals(
            r,
            DEFAULT_MAX_DEPTH_CHANGE,
            &Vector3::zeros(),
        )
    });
    let rp = ReconstructOptions::default().normals_window_radius_px;
    let (org_np_s, org_np) = timed(reps, || {
        OrganisedCloud::new(pts, pixels, size)?.normals(
            rp,
            DEFAULT_MAX_DEPTH_CHANGE,
            &Vector3::zeros(),
        )
    });
    let (kd_keep, org_keep, kd_n, org_n, org_np) = (kd_keep?, org_keep?, kd_n?, org_n?, org_np?);
    let within = |deg: f64| {
        kd_n.iter().zip(&org_n).filter(|(a, b)| a.dot(b) >= deg.to_radians().cos()).count() as f64
            / pts.len() as f64
    };
    let both = {
        let set: std::collections::HashSet<usize> = kd_keep.iter().copied().collect();
        org_keep.iter().filter(|i| set.contains(i)).count()
    };
    // For the SGM cloud: median angle of each method's normals to the organised normals of the
    // true cloud at the same pixel (on the true cloud the two methods agree: see
    // `normals_within_5deg` with the default `--cloud truth`).
    let median_err = |normals: &[Vector3<f64>]| {
        let errs: Vec<f64> = pixels
            .iter()
            .zip(normals)
            .filter_map(|(&[x, y], n)| {
                torg.point_at(x as usize, y as usize)
                    .map(|j| n.dot(&tn[j]).clamp(-1.0, 1.0).acos().to_degrees())
            })
            .collect();
        median(errs)
    };
    let (kd_err, org_err, org_p_err) = if use_truth {
        (None, None, None)
    } else {
        (Some(median_err(&kd_n)), Some(median_err(&org_n)), Some(median_err(&org_np)))
    };

    // The pipeline's stages on the SGM cloud, default options (outliers on, mesh on), both ways.
    // With the organised default also the write stage (every output file, to a temporary
    // folder) and the goal-4 figure: outliers + normals + mesh + write over the match time.
    let stages = |neighbours| -> Result<serde_json::Value, Box<dyn std::error::Error>> {
        let o = ReconstructOptions {
            neighbours,
            min_depth_m: depth_m - 0.2,
            max_depth_m: depth_m + 0.3,
            ..Default::default()
        };
        let rec = Pipeline::new(o).reconstruct(&scene.rig, &input, &mut |_, _| {})?;
        post_match_figures(&rec, reps, "organised")
    };
    let pipeline_kdtree = stages(NeighbourSearch::KdTree)?;
    let pipeline_organised = stages(NeighbourSearch::Organised)?;

    // Writing the cloud with its normals as binary PLY (what Open3D's write_point_cloud is
    // timed on in the bench).
    let with_normals = uw_core::cloud::PointCloud {
        positions: pts.clone(),
        normals: Some(org_np.clone()),
        colors: None,
        confidence: None,
    };
    let ply_path =
        std::env::temp_dir().join(format!("uw-organised-bench-{}.ply", std::process::id()));
    let (ply_write_s, written) =
        timed(reps, || write_ply_cloud(&ply_path, &with_normals, &PlyOptions::default()));
    written?;
    std::fs::remove_file(&ply_path)?;
    if let Some(path) = arg("--points") {
        let bytes: Vec<u8> = pts
            .iter()
            .flat_map(|p| p.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>())
            .collect();
        std::fs::write(&path, bytes)?;
    }
    let json = serde_json::json!({
        "points": pts.len(),
        "grid": [size.0, size.1],
        "k": k,
        "window_radius_px": r,
        "std_ratio": std_ratio,
        "threads": uw_core::par::threads(),
        "reps": reps,
        "match_s": match_s,
        "kdtree_outliers_s": kd_sor_s,
        "organised_outliers_s": org_sor_s,
        "kdtree_normals_s": kd_n_s,
        "organised_normals_s": org_n_s,
        "kdtree_kept": kd_keep.len(),
        "organised_kept": org_keep.len(),
        "kept_by_both": both,
        "normals_within_5deg": within(5.0),
        "normals_within_10deg": within(10.0),
        "normals_within_20deg": within(20.0),
        "cloud": if use_truth { "truth disparity" } else { "sgm" },
        "sgm_points": rec.cloud.len(),
        "kdtree_normal_median_error_deg": kd_err,
        "organised_normal_median_error_deg": org_err,
        "pipeline_normals_radius_px": rp,
        "organised_normals_pipeline_radius_s": org_np_s,
        "organised_pipeline_radius_normal_median_error_deg": org_p_err,
        "ply_cloud_with_normals_write_s": ply_write_s,
        "pipeline_kdtree": pipeline_kdtree,
        "pipeline_organised": pipeline_organised,
    });
    println!("{}", serde_json::to_string_pretty(&json)?);
    Ok(())
}

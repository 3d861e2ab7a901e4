//! The mesh stage both ways on the same cleaned SGM cloud: the Delaunay mesh of the valid pixels
//! (`uw_core::mesh::mesh_from_disparity`, the pipeline's mesh before the grid mesh) against the
//! mesh straight from the disparity grid (`uw_core::mesh::mesh_from_grid`), on simulator
//! renders: the 640x480 fish (0.6 m, seed 11, as `uw-recon synth scene --scene fish --depth-m 0.6
//! --seed 11 --size 640x480` makes it) and a seabed filling the 640x480 view (0.6 m, seed 5).
//!
//! Per mesh: median seconds, triangles, image coverage (the triangles' area in pixels over the
//! pixels of the true target mask: what the holes leave), single-use edges (rim and hole
//! borders), 3-D area, and the surface's shape error: the RMSE to the true mesh (before and
//! after point-to-plane ICP, as the suite scores clouds) of the triangle centroids (every
//! `stride`-th triangle, at most 60k samples). Then the post-match stages and the write stage
//! of the default pipeline on each scene, against its match time. Prints one JSON object.
//!
//! ```text
//! nice -n 10 cargo run --release -p uw-pipeline --example grid_vs_delaunay_mesh -- [--reps 5]
//! ```

use std::collections::HashMap;
use uw_core::cloud::organised::OrganisedCloud;
use uw_core::mesh::{DisparityMeshOptions, TriMesh, mesh_from_disparity, mesh_from_grid};
use uw_core::triangulate::DisparityCloud;
use uw_eval::{IcpOptions, shape_metrics};
use uw_pipeline::{MeshMethod, Pipeline, ReconstructOptions, StereoInput};
use uw_sim::scene::{SceneKind, SceneSpec, render_scene};

mod common;
use common::{post_match_figures, timed};

/// Figures of one mesh of the cloud seen through `pixels`.
fn mesh_figures(
    m: &TriMesh,
    pixels: &[[u32; 2]],
    mask_px: usize,
    truth: &TriMesh,
) -> Result<serde_json::Value, Box<dyn std::error::Error>> {
    let (mut px_area, mut area) = (0.0, 0.0);
    let mut edges: HashMap<(u32, u32), u32> = HashMap::new();
    for t in &m.triangles {
        let q = t.map(|i| pixels[i as usize].map(|v| v as f64));
        px_area += 0.5
            * ((q[1][0] - q[0][0]) * (q[2][1] - q[0][1])
                - (q[2][0] - q[0][0]) * (q[1][1] - q[0][1]))
                .abs();
        let p = t.map(|i| m.positions[i as usize]);
        area += 0.5 * (p[1] - p[0]).cross(&(p[2] - p[0])).norm();
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            *edges.entry((a.min(b), a.max(b))).or_insert(0) += 1;
        }
    }
    let stride = m.triangles.len().div_ceil(60_000).max(1);
    let centroids: Vec<_> = m
        .triangles
        .iter()
        .step_by(stride)
        .map(|t| t.iter().map(|&i| m.positions[i as usize]).sum::<nalgebra::Vector3<f64>>() / 3.0)
        .collect();
    let shape = shape_metrics(&centroids, truth, &IcpOptions::default())?;
    Ok(serde_json::json!({
        "triangles": m.triangles.len(),
        "vertices": m.positions.len(),
        "coverage_of_mask_percent": 100.0 * px_area / mask_px as f64,
        "single_use_edges": edges.values().filter(|&&u| u == 1).count(),
        "edges_used_more_than_twice": edges.values().filter(|&&u| u > 2).count(),
        "area_m2": area,
        "centroid_samples": centroids.len(),
        "surface_rmse_mm": shape.rmse_mm,
        "surface_rmse_before_icp_mm": shape.rmse_before_icp_mm,
    }))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let arg =
        |name: &str| args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).cloned();
    let reps: usize = arg("--reps").map(|s| s.parse()).transpose()?.unwrap_or(5).max(1);
    let rig = uw_core::presets::builtin_rig("housing")?;
    let mut out = serde_json::Map::new();
    for (name, kind, seed) in [("fish", SceneKind::Fish, 11), ("seabed", SceneKind::Seabed, 5)] {
        let mut spec = SceneSpec::new(kind, 0.6);
        spec.size = Some((640, 480));
        spec.seed = seed;
        let scene = render_scene(&rig, &spec)?;
        let input = StereoInput {
            left: scene.left.clone(),
            right: scene.right.clone(),
            left_mask: Some(scene.mask.clone()),
            right_mask: Some(scene.mask_right.clone()),
        };
        let mask_px = scene.mask.pixels().filter(|p| p.0[0] != 0).count();
        let opts = ReconstructOptions {
            mesh: false,
            min_depth_m: 0.4,
            max_depth_m: 0.9,
            ..Default::default()
        };
        let rec = Pipeline::new(opts.clone()).reconstruct(&scene.rig, &input, &mut |_, _| {})?;
        let size = rec.rectified_left.dimensions();
        let dc = DisparityCloud { cloud: rec.cloud.clone(), pixels: rec.pixels.clone() };
        let mopts = DisparityMeshOptions::default();
        let mask = rec.rectified_mask.as_ref();
        let (delaunay_s, delaunay) = timed(reps, || mesh_from_disparity(&dc, size, mask, &mopts));
        let (grid_s, grid) = timed(reps, || {
            mesh_from_grid(
                &OrganisedCloud::new(&dc.cloud.positions, &dc.pixels, size)?,
                dc.cloud.colors.as_deref(),
                mask,
                &mopts,
            )
        });
        let (delaunay, grid) = (delaunay?, grid?);
        let vertices = shape_metrics(&dc.cloud.positions, &scene.mesh, &IcpOptions::default())?;

        // The default pipeline (grid mesh) and the Delaunay one, stage by stage, and the write stage.
        let mut pipeline = serde_json::Map::new();
        for (label, method) in [("grid", MeshMethod::Grid), ("delaunay", MeshMethod::Delaunay)] {
            let o = ReconstructOptions { mesh_method: method, ..opts.clone() };
            let o = ReconstructOptions { mesh: true, ..o };
            let rec = Pipeline::new(o).reconstruct(&scene.rig, &input, &mut |_, _| {})?;
            pipeline
                .insert(label.into(), post_match_figures(&rec, reps, &format!("{name}-{label}"))?);
        }
        out.insert(
            name.into(),
            serde_json::json!({
                "points": dc.cloud.len(),
                "mask_pixels": mask_px,
                "vertex_rmse_mm": vertices.rmse_mm,
                "vertex_rmse_before_icp_mm": vertices.rmse_before_icp_mm,
                "delaunay_s": delaunay_s,
                "grid_s": grid_s,
                "delaunay_over_grid": delaunay_s / grid_s,
                "delaunay": mesh_figures(&delaunay, &dc.pixels, mask_px, &scene.mesh)?,
                "grid": mesh_figures(&grid, &dc.pixels, mask_px, &scene.mesh)?,
                "pipeline": pipeline,
            }),
        );
    }
    out.insert("threads".into(), serde_json::json!(uw_core::par::threads()));
    out.insert("reps".into(), serde_json::json!(reps));
    println!("{}", serde_json::to_string_pretty(&out)?);
    Ok(())
}

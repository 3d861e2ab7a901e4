//! The pipeline end to end on simulator renders (`uw-sim`), scored with `uw-eval`: the same
//! rectification as the ground truth, accuracy bounds per matcher, exact triangulation, outputs,
//! bad input.

use image::{GrayImage, RgbImage};
use std::sync::Arc;
use uw_core::triangulate::{DisparityOptions, triangulate_disparity};
use uw_eval::{GroundTruth, load_scene_dir, score, shape_rmse_mm};
use uw_pipeline::reconstruct::exact_points;
use uw_pipeline::{
    NeighbourSearch, Pipeline, ReconstructOptions, SemiDense, StereoInput, reconstruct,
    summary_json, write_outputs,
};
use uw_sim::scene::{PatternKind, SceneKind, SceneRender, SceneSpec, render_scene};

/// A 320x240 fish at 0.6 m with the wave pattern, 1 sample per pixel (fast in debug).
fn fish() -> SceneRender {
    let mut spec = SceneSpec::new(SceneKind::Fish, 0.6);
    spec.pattern = PatternKind::Wave;
    spec.size = Some((320, 240));
    spec.supersample = 1;
    spec.seed = 3;
    render_scene(&uw_core::presets::builtin_rig("housing").unwrap(), &spec).unwrap()
}

fn input(r: &SceneRender) -> StereoInput {
    StereoInput {
        left: r.left.clone(),
        right: r.right.clone(),
        left_mask: Some(r.mask.clone()),
        right_mask: None,
    }
}

fn opts() -> ReconstructOptions {
    ReconstructOptions { min_depth_m: 0.4, max_depth_m: 0.9, ..Default::default() }
}

/// End to end on a rendered fish: the pipeline rectifies exactly as the simulator's ground
/// truth does (identical rectified images), the truth disparity scores 0 and its cloud lies on the
/// truth mesh (RMSE < 0.1 mm), SGM reaches EPE < 1 px with bad-2 < 1.5 % and density > 70 %
/// inside the mask and RMSE < 6 mm, and every output exists.
#[test]
fn fish_scene_end_to_end() {
    let r = fish();
    let rig = &r.rig;
    let mut seen = Vec::new();
    let rec =
        reconstruct(rig, &input(&r), &opts(), &mut |s, f| seen.push((s.to_string(), f))).unwrap();
    let (sl, sr) = r.rectified.as_ref().unwrap();
    assert_eq!(
        rec.rectified_left.as_raw(),
        sl.as_raw(),
        "pipeline and ground truth must use the same rectification"
    );
    assert_eq!(rec.rectified_right.as_raw(), sr.as_raw());
    let stages: Vec<&str> = rec.timings.iter().map(|(s, _)| s.as_str()).collect();
    assert_eq!(
        stages,
        ["rectify", "match", "refine", "triangulate", "outliers", "normals", "mesh"]
    );
    assert_eq!(seen.len(), 2 * stages.len());

    let truth = GroundTruth {
        disparity: r.disparity.clone(),
        mesh: Some(r.mesh.clone()),
        depth_m: Some(0.6),
    };
    let mut perfect = rec.clone();
    perfect.disparity.disparity = r.disparity.clone().unwrap();
    let s0 = score(&perfect, &truth).unwrap();
    assert_eq!((s0.bad_0_5_percent, s0.epe_px), (Some(0.0), Some(0.0)), "{s0:?}");
    assert!(s0.density_percent.unwrap() > 99.0, "{s0:?}");

    // The truth disparity triangulated with the approximate model lies on the truth mesh
    // (the central model fitted at the scene's depth): RMSE < 0.1 mm (measured 0.03 mm).
    let dc = triangulate_disparity(
        r.disparity.as_ref().unwrap(),
        None,
        None,
        &rec.rectification,
        &DisparityOptions::default(),
    )
    .unwrap();
    let (rmse_truth, _) = shape_rmse_mm(&dc.cloud.positions, &r.mesh).unwrap();
    eprintln!("truth-disparity cloud: {} points, RMSE {rmse_truth:.4} mm", dc.cloud.len());
    assert!(rmse_truth < 0.1, "{rmse_truth} mm");

    let s = score(&rec, &truth).unwrap();
    eprintln!("{s:?}");
    // 1 px of disparity is z²/(f·B) ≈ 10 mm here; EPE ~0.4 px: RMSE below 6 mm.
    assert!(s.rmse_mm.unwrap() < 6.0, "{s:?}");
    assert!(
        s.epe_px.unwrap() < 1.0
            && s.bad_2_percent.unwrap() < 1.5
            && s.density_percent.unwrap() > 70.0,
        "{s:?}"
    );
    assert_eq!(s.points, Some(rec.cloud.len()));
    let mesh = rec.mesh.as_ref().unwrap();
    assert!(mesh.triangles.len() > rec.cloud.len(), "{} triangles", mesh.triangles.len());
    // Every point is in front of the camera, near the fish (0.6 m ± its size).
    assert!(rec.cloud.positions.iter().all(|p| (0.4..0.9).contains(&p.z)));

    let dir = std::env::temp_dir().join(format!("uw-pipeline-out-{}", std::process::id()));
    let files = write_outputs(&rec, &dir, Some(&summary_json(&rec))).unwrap();
    for name in [
        "cloud.ply",
        "mesh.ply",
        "mesh.obj",
        "mesh.mtl",
        "mesh.png",
        "mesh.glb",
        "disparity.pfm",
        "disparity.png",
        "shape.png",
        "summary.json",
    ] {
        assert!(files.contains(&dir.join(name)) && dir.join(name).is_file(), "{name}");
    }
    // shape.png: three views side by side (3 x 480 px + gaps), with shaded pixels in each.
    let shape = image::open(dir.join("shape.png")).unwrap().to_rgb8();
    assert_eq!(shape.width(), 3 * 480 + 16);
    let bg = uw_core::render::SheetOptions::default().background;
    for i in 0..3 {
        let x0 = i * (480 + 8);
        let shaded = (x0..x0 + 480)
            .flat_map(|x| (shape.height() - 400..shape.height()).map(move |y| (x, y)))
            .filter(|&(x, y)| {
                let p = shape.get_pixel(x, y);
                *p != bg && p.0[0] > 60 && p.0[0] < 250
            })
            .count();
        assert!(shaded > 2000, "view {i}: {shaded} shaded pixels");
    }
    let back = uw_core::export::read_ply(dir.join("cloud.ply")).unwrap();
    assert_eq!(back.positions.len(), rec.cloud.len());
    assert!(back.colors.is_some() && back.normals.is_some());
    std::fs::remove_dir_all(&dir).ok();
}

/// The semi-dense matcher through the same pipeline: EPE < 1 px, density > 75 % inside the
/// mask, RMSE < 8 mm (1 px ≈ 10 mm here).
#[test]
fn semi_dense_matcher_runs_through_the_pipeline() {
    let r = fish();
    let p = Pipeline::new(opts()).with_estimator(Arc::new(SemiDense::default()));
    let rec = p.reconstruct(&r.rig, &input(&r), &mut |_, _| {}).unwrap();
    assert_eq!(rec.matcher, "semi-dense");
    let truth =
        GroundTruth { disparity: r.disparity.clone(), mesh: Some(r.mesh.clone()), depth_m: None };
    let s = score(&rec, &truth).unwrap();
    assert!(
        s.epe_px.unwrap() < 1.0 && s.density_percent.unwrap() > 75.0 && s.rmse_mm.unwrap() < 8.0,
        "{s:?}"
    );
}

/// Exact triangulation of the ground-truth disparity: the two refracted rays of each match nearly
/// meet (mean gap < 5 µm, measured 1 µm; the only model error left is the ignored vertical offset),
/// and the approximate cloud of the same matches is kept for comparison.
#[test]
fn exact_triangulation_of_true_matches_closes_the_rays() {
    let r = fish();
    let o = ReconstructOptions {
        triangulation: uw_pipeline::config::Triangulation::Exact,
        mesh: false,
        outlier_k: 0,
        ..opts()
    };
    // Run the pipeline, then re-triangulate the truth through the same rectification.
    let rec = reconstruct(&r.rig, &input(&r), &o, &mut |_, _| {}).unwrap();
    let ex = rec.exact.unwrap();
    assert!(ex.points > 1000 && ex.failed * 100 < ex.points, "{ex:?}");
    assert_eq!(rec.approximate_cloud.as_ref().unwrap().len(), rec.cloud.len());
    let gt = r.disparity.as_ref().unwrap();
    let pixels: Vec<[u32; 2]> = (0..gt.height())
        .flat_map(|y| (0..gt.width()).map(move |x| [x, y]))
        .filter(|&[x, y]| gt.get_pixel(x, y).0[0].is_finite())
        .collect();
    let pts = exact_points(r.rig.physical.as_ref().unwrap(), &rec.rectification, gt, &pixels);
    let gaps: Vec<f64> = pts.iter().flatten().map(|(_, g)| *g).collect();
    assert!(gaps.len() * 100 > pixels.len() * 99);
    let mean_gap = gaps.iter().sum::<f64>() / gaps.len() as f64;
    assert!(mean_gap < 5e-6, "mean gap {} mm", mean_gap * 1e3);
}

/// The organised outliers and normals (the default) against the k-d tree path on the rendered
/// fish (320x240, SGM):
/// - on the noise-free cloud of the true disparity, the organised normals (the default 9x9
///   window) are within 5° of the k-d tree PCA normals (k = 16) for at least 85 % of the points
///   (measured 90.1 %; the rest is curvature the wider window smooths);
/// - on the SGM cloud, measured against those true normals at the same pixel, the organised
///   median error is below the k-d tree's (measured 29.5° against 36.4°) and below 35°;
/// - the k-d tree run ([`NeighbourSearch::KdTree`]) and the organised one keep point counts
///   within 1.5 % (measured 4812 and 4839, 0.6 %) and both clouds score RMSE < 6 mm against the
///   truth mesh (measured 3.33 and 3.36 mm).
#[test]
fn organised_neighbours_agree_with_the_kd_tree() {
    use nalgebra::Vector3;
    use uw_core::cloud::organised::{DEFAULT_MAX_DEPTH_CHANGE, OrganisedCloud};
    let r = fish();
    let rec = reconstruct(&r.rig, &input(&r), &opts(), &mut |_, _| {}).unwrap();
    let size = rec.rectified_left.dimensions();
    let tc = triangulate_disparity(
        r.disparity.as_ref().unwrap(),
        None,
        None,
        &rec.rectification,
        &DisparityOptions::default(),
    )
    .unwrap();
    let torg = OrganisedCloud::new(&tc.cloud.positions, &tc.pixels, size).unwrap();
    let tn = torg
        .normals(opts().normals_window_radius_px, DEFAULT_MAX_DEPTH_CHANGE, &Vector3::zeros())
        .unwrap();
    let tn_kd =
        uw_core::cloud::estimate_normals(&tc.cloud.positions, 16, &Vector3::zeros()).unwrap();
    let agree5 = tn.iter().zip(&tn_kd).filter(|(a, b)| a.dot(b) >= 5f64.to_radians().cos()).count()
        as f64
        / tn.len() as f64;

    let org = rec.cloud.normals.as_ref().unwrap();
    assert!(org.iter().all(|n| (n.norm() - 1.0).abs() < 1e-9), "normals must be unit, never NaN");
    let kd = uw_core::cloud::estimate_normals(&rec.cloud.positions, 16, &Vector3::zeros()).unwrap();
    let median_err = |normals: &[Vector3<f64>]| {
        let mut e: Vec<f64> = rec
            .pixels
            .iter()
            .zip(normals)
            .filter_map(|(&[x, y], n)| {
                torg.point_at(x as usize, y as usize)
                    .map(|j| n.dot(&tn[j]).clamp(-1.0, 1.0).acos().to_degrees())
            })
            .collect();
        e.sort_by(f64::total_cmp);
        e[e.len() / 2]
    };
    let (e_org, e_kd) = (median_err(org), median_err(&kd));
    eprintln!(
        "truth cloud {} points: within 5 deg {agree5:.4}; SGM cloud median error organised {e_org:.2} deg, k-d tree {e_kd:.2} deg",
        tn.len()
    );

    let kd_opts = ReconstructOptions { neighbours: NeighbourSearch::KdTree, ..opts() };
    let rec_kd = reconstruct(&r.rig, &input(&r), &kd_opts, &mut |_, _| {}).unwrap();
    let (a, b) = (rec.cloud.len() as f64, rec_kd.cloud.len() as f64);
    eprintln!("kept: organised {a}, k-d tree {b}");
    let truth = GroundTruth {
        disparity: r.disparity.clone(),
        mesh: Some(r.mesh.clone()),
        depth_m: Some(0.6),
    };
    for rc in [&rec, &rec_kd] {
        let s = score(rc, &truth).unwrap();
        eprintln!("{s:?}");
        assert!(s.rmse_mm.unwrap() < 6.0, "{s:?}");
    }
    assert!(agree5 >= 0.85, "only {agree5} of the true-cloud normals agree within 5 deg");
    assert!(
        e_org < e_kd && e_org < 35.0,
        "organised median error {e_org} deg vs k-d tree {e_kd} deg"
    );
    assert!((a - b).abs() <= 0.015 * b, "organised kept {a}, k-d tree {b}");
}

/// Bad input fails with errors that say what to fix: size mismatch between the images, a
/// rig for another resolution, a mask of the wrong size, an unbuilt matcher... never a panic.
#[test]
fn bad_input_errors_name_the_problem() {
    let r = fish();
    let mut i = input(&r);
    i.right = RgbImage::new(160, 120);
    let e = reconstruct(&r.rig, &i, &opts(), &mut |_, _| {}).unwrap_err().to_string();
    assert!(e.contains("right image is 160x120"), "{e}");
    let small = StereoInput {
        left: RgbImage::new(160, 120),
        right: RgbImage::new(160, 120),
        left_mask: None,
        right_mask: None,
    };
    let e = reconstruct(&r.rig, &small, &opts(), &mut |_, _| {}).unwrap_err().to_string();
    assert!(e.contains("left image is 160x120") && e.contains("calibration"), "{e}");
    let mut i = input(&r);
    i.left_mask = Some(GrayImage::new(10, 10));
    assert!(
        reconstruct(&r.rig, &i, &opts(), &mut |_, _| {})
            .unwrap_err()
            .to_string()
            .contains("left mask is 10x10")
    );
    let o = ReconstructOptions { min_depth_m: 0.01, ..opts() };
    let e = reconstruct(&r.rig, &input(&r), &o, &mut |_, _| {}).unwrap_err().to_string();
    assert!(e.contains("disparity range larger than the image"), "{e}");
}

/// `load_scene_dir` reads what `write_scene` writes (same pixels and rig) and names a missing
/// file in its error.
#[test]
fn scene_dir_round_trip_and_missing_file() {
    let r = fish();
    let dir = std::env::temp_dir().join(format!("uw-pipeline-scene-{}", std::process::id()));
    uw_sim::scene::write_scene(&r, &dir).unwrap();
    let (rig, inp, gt) = load_scene_dir(&dir).unwrap();
    // serde_json (without `float_roundtrip`) may parse a float 1 ulp off: compare to 1e-12.
    fn close(a: &serde_json::Value, b: &serde_json::Value) -> bool {
        match (a, b) {
            (serde_json::Value::Number(x), serde_json::Value::Number(y)) => {
                let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
                (x - y).abs() <= 1e-12 * x.abs().max(1.0)
            }
            (serde_json::Value::Array(x), serde_json::Value::Array(y)) => {
                x.len() == y.len() && x.iter().zip(y).all(|(a, b)| close(a, b))
            }
            (serde_json::Value::Object(x), serde_json::Value::Object(y)) => {
                x.len() == y.len() && x.iter().all(|(k, v)| y.get(k).is_some_and(|w| close(v, w)))
            }
            _ => a == b,
        }
    }
    let (a, b) = (
        serde_json::to_value(&rig.calibrations).unwrap(),
        serde_json::to_value(&r.rig.calibrations).unwrap(),
    );
    assert!(close(&a, &b), "{a} vs {b}");
    assert_eq!(inp.left.as_raw(), r.left.as_raw());
    assert_eq!(inp.left_mask.as_ref().unwrap().as_raw(), r.mask.as_raw());
    assert_eq!(gt.depth_m, Some(0.6));
    assert_eq!(gt.mesh.as_ref().unwrap().triangles.len(), r.mesh.triangles.len());
    let a = gt.disparity.unwrap();
    let b = r.disparity.as_ref().unwrap();
    assert!(
        a.as_raw()
            .iter()
            .zip(b.as_raw())
            .all(|(x, y)| x == y || (x.is_infinite() && y.is_infinite()))
    );
    // The loaded rig.json with default options rectifies as the ground truth was made: the
    // pipeline's rectified images equal the scene's left_rect.png / right_rect.png (at most
    // 0.1 % of the values 1 grey level off, from the 1-ulp JSON parse).
    let rec = reconstruct(&rig, &inp, &opts(), &mut |_, _| {}).unwrap();
    for (mine, file) in
        [(&rec.rectified_left, "left_rect.png"), (&rec.rectified_right, "right_rect.png")]
    {
        let theirs = image::open(dir.join(file)).unwrap().to_rgb8();
        let diff: Vec<i16> = mine
            .as_raw()
            .iter()
            .zip(theirs.as_raw())
            .map(|(a, b)| *a as i16 - *b as i16)
            .filter(|d| *d != 0)
            .collect();
        assert!(
            diff.len() * 1000 <= mine.as_raw().len() && diff.iter().all(|d| d.abs() <= 1),
            "{file}: {} values differ",
            diff.len()
        );
    }
    std::fs::remove_file(dir.join("right.png")).unwrap();
    let e = load_scene_dir(&dir).unwrap_err().to_string();
    assert!(e.contains("right.png") && e.contains("missing"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

/// An eraser that returns a flat grey image: nothing left to match.
#[derive(Debug)]
struct Flatten;

impl uw_pipeline::texture::TextureRestorer for Flatten {
    fn name(&self) -> &str {
        "flatten"
    }
    fn restore(
        &self,
        image: &RgbImage,
        _mask: Option<&GrayImage>,
    ) -> uw_pipeline::Result<RgbImage> {
        Ok(RgbImage::from_pixel(image.width(), image.height(), image::Rgb([90, 90, 90])))
    }
}

/// The erase stage feeds the match stage and nothing else: with an eraser that flattens both
/// views, SGM finds (almost) nothing inside the mask (density < 5 %, against > 70 % on the
/// captured views), the stage is timed as `erase`, the report names the eraser, and the texture
/// is still the captured rectified left view (no texture stage configured).
#[test]
fn the_erase_stage_feeds_only_the_matcher() {
    let r = fish();
    let truth =
        GroundTruth { disparity: r.disparity.clone(), mesh: Some(r.mesh.clone()), depth_m: None };
    let plain = Pipeline::new(opts()).reconstruct(&r.rig, &input(&r), &mut |_, _| {}).unwrap();
    let erased = Pipeline::new(opts()).with_eraser(Arc::new(Flatten)).reconstruct(
        &r.rig,
        &input(&r),
        &mut |_, _| {},
    );
    let dens_plain = score(&plain, &truth).unwrap().density_percent.unwrap();
    assert!(dens_plain > 70.0, "{dens_plain}");
    match erased {
        // Nothing matched is a clear error of the triangulation: that is the property too.
        Err(e) => assert!(e.to_string().contains("points"), "{e}"),
        Ok(rec) => {
            let d = score(&rec, &truth).ok().and_then(|s| s.density_percent).unwrap_or(0.0);
            assert!(d < 5.0, "density on flattened views {d}");
            assert!(rec.timings.iter().any(|(s, _)| s == "erase"));
            assert_eq!(rec.eraser.as_deref(), Some("flatten"));
            assert_eq!(rec.texture.as_raw(), rec.rectified_left.as_raw());
        }
    }
}

/// Issue 19's precision, kept: on the rendered fish (320x240, 0.6 m, seed 3) the default
/// pipeline (SGM, the refine stage, exact triangulation through the rig's physical section)
/// keeps its trimmed shape RMSE before ICP within 1.25x of the measured value, and the refine
/// stage is what gets it there: without it the same RMSE is at least 1.3x larger.
#[test]
fn the_default_pipeline_keeps_its_measured_precision() {
    /// Measured on this scene with the default options but the depth range: 2.01 mm (3.37 mm
    /// without the refine stage; 1 px of disparity is about 10 mm here).
    const MEASURED_DEFAULT_MM: f64 = 2.01;
    let r = fish();
    let truth = GroundTruth {
        disparity: r.disparity.clone(),
        mesh: Some(r.mesh.clone()),
        depth_m: Some(0.6),
    };
    let run = |o: ReconstructOptions| {
        let rec = Pipeline::new(o).reconstruct(&r.rig, &input(&r), &mut |_, _| {}).unwrap();
        score(&rec, &truth).unwrap().rmse_before_icp_mm.unwrap()
    };
    let with = run(opts());
    let without = run(ReconstructOptions { refine: None, ..opts() });
    eprintln!("trimmed RMSE before ICP: {with:.4} mm with the refine stage, {without:.4} without");
    assert!(with < 1.25 * MEASURED_DEFAULT_MM, "{with} mm");
    assert!(without > 1.3 * with, "{without} vs {with} mm");
}

/// `sweep`, the exact-refraction plane sweep, through the pipeline on the rendered fish (320x240,
/// 0.6 m, seed 3, the refine stage on as by default):
/// - its trimmed shape RMSE before ICP stays within 1.25x of the measured value, and within 2x of
///   the default SGM pipeline's on the same scene;
/// - the exact triangulation closes the rays the sweep compared (it passes the match's vertical
///   offset: mean ray gap below 0.2 µm, measured 0.02 µm; the true disparities without the offset
///   leave 1 µm, see above);
/// - a rig without its physical section is refused with a message naming it and the fix.
#[test]
fn the_sweep_matches_through_the_exact_rays() {
    /// Measured on this scene: 2.07 mm (the default SGM pipeline: 2.01 mm).
    const MEASURED_MM: f64 = 2.07;
    let r = fish();
    let truth = GroundTruth {
        disparity: r.disparity.clone(),
        mesh: Some(r.mesh.clone()),
        depth_m: Some(0.6),
    };
    let sweep = uw_pipeline::estimate::by_name("sweep").unwrap();
    let rec = Pipeline::new(opts())
        .with_estimator(sweep.clone())
        .reconstruct(&r.rig, &input(&r), &mut |_, _| {})
        .unwrap();
    assert_eq!(rec.matcher, "sweep");
    let rmse = score(&rec, &truth).unwrap().rmse_before_icp_mm.unwrap();
    let sgm = Pipeline::new(opts()).reconstruct(&r.rig, &input(&r), &mut |_, _| {}).unwrap();
    let rmse_sgm = score(&sgm, &truth).unwrap().rmse_before_icp_mm.unwrap();
    let ex = rec.exact.unwrap();
    eprintln!("sweep {rmse:.4} mm, sgm {rmse_sgm:.4} mm, {ex:?}");
    assert!(rmse < 1.25 * MEASURED_MM && rmse < 2.0 * rmse_sgm, "{rmse} vs {rmse_sgm} mm");
    assert!(ex.mean_gap_mm < 2e-4, "{ex:?}");
    let mut flat = r.rig.clone();
    flat.physical = None;
    let e = Pipeline::new(opts())
        .with_estimator(sweep)
        .reconstruct(&flat, &input(&r), &mut |_, _| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("physical") && e.contains("fit-port"), "{e}");
}

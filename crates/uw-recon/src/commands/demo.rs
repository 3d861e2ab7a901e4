//! `uw-recon demo`: the main job on a built-in default, with no input files.
//!
//! On the built-in `housing` rig (cameras behind a flat acrylic port, in sea water) it
//!
//! 1. analyses the depth-dependent error of the central approximation (the paper's figure),
//! 2. renders a checkerboard calibration set through the exact refraction model,
//! 3. detects the board and calibrates the stereo pair from those images,
//! 4. compares the result with what the analysis predicts and with the ground truth,
//! 5. rectifies a pair and measures the vertical disparity left by refraction,
//! 6. renders the built-in scene (a fish at 0.6 m lit by the wave pattern) with ground truth,
//!    reconstructs it with every matcher (rectify, match, triangulate exactly through the ports,
//!    clean, mesh) and scores disparity and shape (RMSE after ICP) against the truth, once with
//!    the calibration the simulator's analysis fits and once with the calibration of step 3,
//!
//! and writes everything (PNG plots, CSV, rig file, rectified images, the scene with its truth,
//! point clouds and textured meshes as PLY/OBJ/GLB, per reconstruction `shape.png` (the shape
//! from three sides) and `error.png` (the signed error of every reconstructed pixel against the
//! true surface, with its histogram), `shape_error.png` (SGM's shaded view beside its error
//! map), `report.md`, `summary.json`) into `--out`.
//! 7. runs the trained networks on the same pair: the U-Net's masks (against the true ones, in
//!    `segmentation.png`), the restored texture (before/after in `texture_before_after.png`,
//!    PSNR/SSIM inside the true mask against the clean render) and the mesh textured with it
//!    (`reconstruction_sgm_unet/`); skipped with a note when the weights were not built in.

use crate::commands::reconstruct::shown;
use crate::commands::{calibrate, refraction};
use anyhow::{Context, Result};
use serde_json::json;
use std::path::PathBuf;
use std::time::Instant;
use uw_core::analysis::{AnalysisOptions, CentreModel, analyze};
use uw_core::calib::board::Checkerboard;
use uw_core::presets::rig_from_name_or_path;
use uw_core::rectify::{RectifyOptions, StereoRectifier, vertical_disparity_vs_depth};
use uw_eval::error_map::{ERROR_PNG, ErrorStats, save_png, shape_error_picture, write_error_png};
use uw_eval::{GroundTruth, Scores, load_scene_dir, score};
use uw_pipeline::{Pipeline, ReconstructOptions, reconstruct, write_outputs};
use uw_sim::calib::{CalibSetSpec, render_calibration_set};
use uw_sim::scene::{PatternKind, SceneKind, SceneSpec, render_scene, write_scene};

/// Arguments of `uw-recon demo`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Output directory.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Built-in rig (`housing`, `tank`) or a rig JSON file with a `physical` section.
    #[arg(long, default_value = "housing")]
    pub rig: String,
    /// Calibration depth, metres.
    #[arg(long, default_value_t = 0.6)]
    pub calib_depth_m: f64,
    /// Number of calibration views to render.
    #[arg(long, default_value_t = 12)]
    pub views: usize,
    /// Image scale relative to the rig's cameras (0.5 renders 640x512 for the built-in rigs).
    #[arg(long, default_value_t = 0.5)]
    pub scale: f64,
    /// Random seed of the calibration set.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Depth of the built-in scene's target (a fish), metres.
    #[arg(long, default_value_t = 0.6)]
    pub scene_depth_m: f64,
    /// Print the summary as JSON (progress still goes to stderr).
    #[arg(long)]
    pub json: bool,
}

/// Progress on stderr, so that `--json` output stays clean.
struct Progress {
    total: usize,
    step: usize,
    start: Instant,
    stage: Instant,
}

impl Progress {
    fn new(total: usize) -> Self {
        Progress { total, step: 0, start: Instant::now(), stage: Instant::now() }
    }
    fn begin(&mut self, what: &str) {
        self.step += 1;
        self.stage = Instant::now();
        eprintln!("[{}/{}] {what} ...", self.step, self.total);
    }
    fn done(&self, detail: &str) -> f64 {
        let s = self.stage.elapsed().as_secs_f64();
        eprintln!("      {detail} ({s:.1} s)");
        s
    }
}

/// Runs the subcommand.
pub fn run(args: Args) -> Result<()> {
    if !(args.scale > 0.0 && args.scale <= 2.0) {
        anyhow::bail!("--scale {}: must be in (0, 2]", args.scale);
    }
    if !(args.scene_depth_m >= 0.3 && args.scene_depth_m <= 1.0) {
        anyhow::bail!(
            "--scene-depth-m {}: the built-in scene is reconstructed over 0.3-1.0 m; give a depth in it",
            args.scene_depth_m
        );
    }
    if args.views < 4 {
        anyhow::bail!(
            "--views {}: a stereo calibration needs at least 4 views (10-20 advised)",
            args.views
        );
    }
    let out = &args.out;
    std::fs::create_dir_all(out).with_context(|| format!("--out {}", out.display()))?;
    let rig = rig_from_name_or_path(&args.rig).with_context(|| format!("--rig {}", args.rig))?;
    let phys = rig.physical.with_context(|| {
        format!("--rig {}: the demo needs a rig with a `physical` section", args.rig)
    })?;
    let mut p = Progress::new(6);

    // 1. Depth-dependent calibration analysis.
    p.begin(&format!(
        "refraction analysis of `{}` calibrated at {} m",
        rig.name, args.calib_depth_m
    ));
    let opts = AnalysisOptions {
        calib_depth_m: args.calib_depth_m,
        range_m: (0.3, 1.3),
        ..AnalysisOptions::default()
    };
    let free = analyze(&phys, &AnalysisOptions { centre: CentreModel::Free, ..opts })?;
    let fixed = analyze(&phys, &AnalysisOptions { centre: CentreModel::Fixed, ..opts })?;
    let analysis_dir = out.join("analysis");
    std::fs::create_dir_all(&analysis_dir)?;
    refraction::write_outputs(&analysis_dir, &rig, &free, &fixed, &free, args.calib_depth_m)?;
    let working = (0.4, 0.8);
    let a_secs = p.done(&format!(
        "max depth error {:.3} % in {}-{} m, {:.3} % in 0.3-1.3 m (free centre); {:.3} % / {:.3} % with a fixed centre",
        free.max_depth_error_in(working.0, working.1),
        working.0,
        working.1,
        free.max_depth_error_percent,
        fixed.max_depth_error_in(working.0, working.1),
        fixed.max_depth_error_percent
    ));

    // 2. Calibration set through the exact model.
    p.begin(&format!("rendering {} calibration views at scale {}", args.views, args.scale));
    let calib_dir = out.join("calib");
    let mut spec = CalibSetSpec::new(Checkerboard::new(9, 6, 0.025), false);
    spec.views = args.views;
    spec.calib_depth_m = args.calib_depth_m;
    spec.seed = args.seed;
    spec.image_scale = args.scale;
    let report = render_calibration_set(&rig, &spec, &calib_dir)?;
    let rendered = report.truth.rig.physical.context("rendered rig has a physical section")?;
    let r_secs = p.done(&format!(
        "{} pairs of {}x{} in {}",
        report.truth.views.len(),
        rendered.left.camera.width,
        rendered.left.camera.height,
        calib_dir.display()
    ));

    // 3. Detection and stereo calibration from the images.
    p.begin("detecting the 9x6 board and calibrating");
    let rig_path = out.join("rig.json");
    let cal_args = calibrate::Args {
        dir: calib_dir.clone(),
        board: (9, 6),
        square_mm: 25.0,
        out: rig_path.clone(),
        append: false,
        name: format!("{} (calibrated by uw-recon demo)", rig.name),
        drop_outliers: false,
        outlier_factor: 3.0,
        fix_k3: false,
        fix_tangential: false,
        all_distortion_terms: false,
        depth_range_m: (0.3, 1.0),
        keep_mono_intrinsics: false,
        in_air: false,
        fit_port: false,
        glass_mm: None,
        n_glass: None,
        n_water: None,
        port_start_mm: 10.0,
        fit_port_tilt: false,
        json: false,
    };
    let cal = calibrate::calibrate_dir(&cal_args)?;
    let c = &cal.calibration;
    // What the analysis predicts a calibration at this depth gives (free centre), at this scale.
    let predicted_fx = free.calibration.left.fx * args.scale;
    let fx_dev_percent = 100.0 * (c.left.fx / predicted_fx - 1.0);
    let in_air_fx = phys.left.camera.fx * args.scale;
    let c_secs = p.done(&format!(
        "{} stereo views used, {} rejected; RMS {:.3} px (left {:.3}, right {:.3}); fx {:.1} px = {:.3} x in-air, \
         {:+.2} % from the analysis' prediction; baseline {:.2} mm",
        cal.result.views.len(),
        cal.rejected.len(),
        cal.result.rms_px,
        cal.result.left.rms_px,
        cal.result.right.rms_px,
        c.left.fx,
        c.left.fx / in_air_fx,
        fx_dev_percent,
        c.baseline_m() * 1e3
    ));

    // 4. Rectification: images of view 0, and the vertical disparity of true correspondences.
    p.begin("rectifying and measuring vertical disparity vs depth");
    let rect_opts = RectifyOptions::default();
    let rectifier = StereoRectifier::new(c, &rect_opts)?;
    let load = |name: &str| -> Result<image::GrayImage> {
        let path = calib_dir.join(name);
        Ok(uw_pipeline::load::read_image(&path)
            .with_context(|| format!("cannot read {}", path.display()))?
            .into_luma8())
    };
    let (rl, rr) = rectifier.rectify_pair(&load("left_000.png")?, &load("right_000.png")?)?;
    rl.save(out.join("rectified_left_000.png"))?;
    rr.save(out.join("rectified_right_000.png"))?;
    let depths = [0.4, 0.5, 0.6, 0.7, 0.8];
    let vd = vertical_disparity_vs_depth(&rendered, c, &rect_opts, &depths, (41, 33))?;
    let worst_vd = vd.iter().map(|v| v.rms_px).fold(0.0, f64::max);
    let v_secs = p.done(&format!(
        "vertical disparity RMS {} px at {:?} m",
        vd.iter().map(|v| format!("{:.3}", v.rms_px)).collect::<Vec<_>>().join(" / "),
        depths
    ));

    // 5. The built-in scene: render with truth, reconstruct with every matcher, score.
    p.begin(&format!(
        "rendering a fish at {} m (wave pattern) and reconstructing it",
        args.scene_depth_m
    ));
    let scene_dir = out.join("scene");
    let mut spec = SceneSpec::new(SceneKind::Fish, args.scene_depth_m);
    spec.pattern = PatternKind::Wave;
    spec.calib_depth_m = Some(args.calib_depth_m);
    spec.size = Some((rendered.left.camera.width, rendered.left.camera.height));
    // Demo scenes use seeds 100+; the suite's evaluation seeds start at 10 000, tests use < 100.
    spec.seed = 100 + args.seed;
    let scene = render_scene(&rig, &spec)?;
    write_scene(&scene, &scene_dir)?;
    let (scene_rig, input, truth) = load_scene_dir(&scene_dir)?;
    let depth_range =
        (0.3_f64.max(args.scene_depth_m - 0.25), 1.0_f64.min(args.scene_depth_m + 0.3));
    let ropts = ReconstructOptions {
        working_depth_m: Some(args.scene_depth_m),
        min_depth_m: depth_range.0,
        max_depth_m: depth_range.1,
        triangulation: uw_pipeline::config::Triangulation::Exact,
        ..ReconstructOptions::default()
    };
    let mut runs: Vec<(String, Scores, PathBuf, Option<ErrorStats>)> = Vec::new();
    for matcher in ["sgm", "semi-dense", "sweep"] {
        let pipeline =
            Pipeline::new(ropts.clone()).with_estimator(uw_pipeline::estimate::by_name(matcher)?);
        let recon = pipeline.reconstruct(&scene_rig, &input, &mut |_, _| {})?;
        let s = score(&recon, &truth)?;
        let dir = out.join(format!("reconstruction_{matcher}"));
        write_outputs(&recon, &dir, None)?;
        // error.png beside the outputs; for SGM also the shaded view next to its error map.
        let stats = match &truth.mesh {
            Some(mesh) if !recon.cloud.is_empty() => {
                let (st, map) = write_error_png(&recon, mesh, &dir.join(ERROR_PNG))?;
                if matcher == "sgm" {
                    let title = format!(
                        "The demo fish at {} m: SGM, exact triangulation; {} points",
                        args.scene_depth_m,
                        recon.cloud.len()
                    );
                    save_png(&shape_error_picture(&recon, &map, &title)?, &out.join(SHAPE_ERROR))?;
                }
                Some(st)
            }
            _ => None,
        };
        runs.push((matcher.to_string(), s, dir, stats));
    }
    // The same pair with the rig calibrated from images in step 3 (its rectification differs from
    // the one the truth disparity is in, so only the shape is scored).
    let own_rig = uw_core::Rig::load(&rig_path)?;
    let own = reconstruct(
        &own_rig,
        &input,
        &ReconstructOptions {
            triangulation: uw_pipeline::config::Triangulation::Approximate,
            ..ropts.clone()
        },
        &mut |_, _| {},
    )?;
    let own_scores = score(&own, &GroundTruth { disparity: None, ..truth.clone() })?;
    let mm = |v: Option<f64>| v.map_or("n/a".to_string(), |r| format!("{r:.2} mm"));
    let s_secs = p.done(&format!(
        "{}; own calibration (sgm, approximate): RMSE {}",
        runs.iter()
            .map(|(m, s, _, _)| format!(
                "{m}: bad-2 {} %, density {} %, RMSE {} exact / {} approximate, {} points, {} s",
                shown(s.bad_2_percent, 2),
                shown(s.density_percent, 1),
                mm(s.rmse_mm),
                mm(s.rmse_approximate_mm),
                s.points.unwrap_or(0),
                shown(s.seconds, 2)
            ))
            .collect::<Vec<_>>()
            .join("; "),
        mm(own_scores.rmse_mm)
    ));

    // 6. The trained networks on the same pair.
    p.begin("U-Net masks and the recovered texture (the trained networks)");
    let nets = networks(&scene_rig, &input, &truth, &ropts, &scene_dir, out)?;
    p.done(&nets.1);
    let (nets_json, nets_md) = (nets.0, nets.2);

    let total = p.start.elapsed().as_secs_f64();
    let summary = json!({
        "rig": rig.name,
        "out": out,
        "calib_depth_m": args.calib_depth_m,
        "analysis": {
            "max_depth_error_percent_0_4_0_8": free.max_depth_error_in(working.0, working.1),
            "max_depth_error_percent": free.max_depth_error_percent,
            "max_reprojection_px": free.max_reprojection_px,
            "fixed_centre_max_depth_error_percent": fixed.max_depth_error_percent,
            "fixed_centre_max_reprojection_px": fixed.max_reprojection_px,
            "range_m": [opts.range_m.0, opts.range_m.1],
            "plot": analysis_dir.join("error_vs_depth.png"),
            "seconds": a_secs,
        },
        "calibration_set": { "dir": calib_dir, "views": report.truth.views.len(),
            "image_size": [rendered.left.camera.width, rendered.left.camera.height], "seconds": r_secs },
        "calibration": {
            "rig": rig_path,
            "rms_px": cal.summary["rms_px"],
            "views_used": cal.summary["views_used"],
            "views_rejected": cal.summary["views_rejected"],
            "depth_m": c.depth_m,
            "left_fx_px": c.left.fx,
            "predicted_left_fx_px": predicted_fx,
            "fx_deviation_from_prediction_percent": fx_dev_percent,
            "baseline_mm": c.baseline_m() * 1e3,
            "seconds": c_secs,
        },
        "rectification": {
            "vertical_disparity": vd,
            "worst_rms_px": worst_vd,
            "images": [out.join("rectified_left_000.png"), out.join("rectified_right_000.png")],
            "seconds": v_secs,
        },
        "reconstruction": {
            "scene": { "dir": scene_dir, "object": "fish", "depth_m": args.scene_depth_m, "pattern": "wave", "seed": spec.seed,
                "image_size": [input.left.width(), input.left.height()] },
            "depth_range_m": [depth_range.0, depth_range.1],
            "matchers": runs.iter().map(|(m, s, dir, e)| json!({ "matcher": m, "out": dir, "scores": s, "error_map": e })).collect::<Vec<_>>(),
            "shape_error": out.join(SHAPE_ERROR),
            "own_calibration": { "matcher": "sgm", "triangulation": "approximate", "scores": own_scores },
            "networks": nets_json,
            "seconds": s_secs,
        },
        "seconds": total,
    });
    std::fs::write(out.join("summary.json"), serde_json::to_string_pretty(&summary)? + "\n")?;
    let md = format!(
        "# uw demo: {rig}\n\n\
         ## Depth-dependent calibration (central approximation vs exact refraction)\n\n\
         Calibrated at {cd} m; worst over the image. Free centre (what a checkerboard calibration does): \
         max depth error {a48:.3} % over 0.4-0.8 m, {a:.3} % over 0.3-1.3 m, max reprojection {ar:.2} px. \
         Fixed centre: {f:.3} % / {fr:.2} px. Plot: `analysis/error_vs_depth.png`.\n\n\
         ## Calibration from rendered images\n\n\
         {nv} stereo views used, {nr} rejected (partial boards are rejected by design). \
         RMS reprojection {rms:.3} px (left {lrms:.3}, right {rrms:.3}). Left fx {fx:.1} px: {ratio:.3} x the \
         in-air focal length, {dev:+.2} % from the analysis' prediction. Baseline {b:.2} mm. Rig file: `rig.json`.\n\n\
         The RMS is not zero under water because a central camera cannot represent the axial refractive \
         camera exactly at every depth the boards span (see the analysis above).\n\n\
         ## Rectification\n\n\
         Vertical disparity (RMS, px) of true correspondences after rectifying with that calibration:\n\n\
         | depth (m) | {dh} |\n|---|{sep}\n| RMS px | {dv} |\n\n\
         Rectified view 0: `rectified_left_000.png`, `rectified_right_000.png`.\n\n\
         ## Reconstruction of the built-in scene\n\n\
         A fish at {sd} m under the wave pattern (`scene/`: raw pair, truth disparity, depth, masks, mesh), \
         reconstructed over {r0:.2}-{r1:.2} m with the simulator's calibration, triangulated exactly through the \
         ports; masks from the simulator. Disparity scores inside the target mask; RMSE after point-to-plane ICP \
         to the true surface.\n\n\
         | matcher | bad-1 % | bad-2 % | EPE px | density % | RMSE exact mm | RMSE approximate mm | points | seconds | outputs |\n\
         |---|---|---|---|---|---|---|---|---|---|\n{rows}\n\n\
         ### Pictures\n\n\
         The SGM reconstruction shaded in the rectified left camera's view, beside the signed distance of every \
         reconstructed pixel to the true surface (as reconstructed, no ICP; red = behind the surface, farther from the \
         camera; blue = in front; grey = not reconstructed):\n\n\
         ![shaded SGM mesh and its signed error](shape_error.png)\n\n\
         Signed error (mm) per matcher, as reconstructed: {err_rows}.\n\n\
         {pictures}\n\n\
         With the rig calibrated from the rendered checkerboards above (SGM, approximate triangulation): \
         RMSE {own}, {ownp} points.\n\n\
         {nets_md}\n\n\
         Total time {total:.1} s.\n",
        rig = rig.name,
        cd = args.calib_depth_m,
        a48 = free.max_depth_error_in(working.0, working.1),
        a = free.max_depth_error_percent,
        ar = free.max_reprojection_px,
        f = fixed.max_depth_error_percent,
        fr = fixed.max_reprojection_px,
        nv = cal.result.views.len(),
        nr = cal.rejected.len(),
        rms = cal.result.rms_px,
        lrms = cal.result.left.rms_px,
        rrms = cal.result.right.rms_px,
        fx = c.left.fx,
        ratio = c.left.fx / in_air_fx,
        dev = fx_dev_percent,
        b = c.baseline_m() * 1e3,
        dh = depths.iter().map(|d| format!("{d}")).collect::<Vec<_>>().join(" | "),
        sep = "---|".repeat(depths.len()),
        dv = vd.iter().map(|v| format!("{:.3}", v.rms_px)).collect::<Vec<_>>().join(" | "),
        sd = args.scene_depth_m,
        r0 = depth_range.0,
        r1 = depth_range.1,
        err_rows = runs
            .iter()
            .filter_map(|(m, _, _, e)| e.map(|e| format!(
                "{m}: mean {:+.3}, median {:+.3}, 95 % of |e| <= {:.3}",
                e.mean_mm, e.median_mm, e.p95_abs_mm
            )))
            .collect::<Vec<_>>()
            .join("; "),
        pictures = runs
            .iter()
            .map(|(m, _, dir, _)| {
                let d = dir.file_name().map(|f| f.to_string_lossy().to_string()).unwrap_or_default();
                format!(
                    "{m}: the shape from three sides (`{d}/shape.png`) and its error map with the histogram (`{d}/error.png`):\n\n![{m} shape]({d}/shape.png)\n\n![{m} signed error]({d}/error.png)"
                )
            })
            .collect::<Vec<_>>()
            .join("\n\n"),
        rows = runs
            .iter()
            .map(|(m, s, dir, _)| format!(
                "| {m} | {} | {} | {} | {} | {} | {} | {} | {} | `{}/` (cloud.ply, mesh.glb, mesh.obj) |",
                shown(s.bad_1_percent, 2),
                shown(s.bad_2_percent, 2),
                shown(s.epe_px, 3),
                shown(s.density_percent, 1),
                shown(s.rmse_mm, 2),
                shown(s.rmse_approximate_mm, 2),
                s.points.unwrap_or(0),
                shown(s.seconds, 2),
                dir.file_name().map(|f| f.to_string_lossy().to_string()).unwrap_or_default()
            ))
            .collect::<Vec<_>>()
            .join("\n"),
        own = mm(own_scores.rmse_mm),
        ownp = own_scores.points.unwrap_or(0),
    );
    std::fs::write(out.join("report.md"), md)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        println!("demo finished in {total:.1} s; report: {}", out.join("report.md").display());
    }
    Ok(())
}

/// The shaded view of the SGM reconstruction next to its signed-error map (the README's picture).
const SHAPE_ERROR: &str = "shape_error.png";

/// Step 6: the U-Net's masks instead of the simulator's and the restored texture, SGM, on the
/// demo pair. Returns the JSON, a one-line summary and the report's section.
fn networks(
    rig: &uw_core::Rig,
    input: &uw_pipeline::StereoInput,
    truth: &GroundTruth,
    ropts: &ReconstructOptions,
    scene_dir: &std::path::Path,
    out: &std::path::Path,
) -> Result<(serde_json::Value, String, String)> {
    use std::sync::Arc;
    use uw_eval::image_metrics::{psnr_db, ssim};
    use uw_pipeline::image_net::ImageModel;
    use uw_pipeline::segment::UNET_SHIPPED;
    use uw_pipeline::texture::RESTORE_SHIPPED;
    use uw_pipeline::{CnnRestorer, TextureRestorer, UnetSegmenter};

    if !(UNET_SHIPPED && RESTORE_SHIPPED) {
        let why = "the U-Net or the restoration weights (models/unet, models/restore) were not in this build";
        return Ok((
            json!({ "skipped": why }),
            format!("skipped: {why}"),
            format!("## Trained networks\n\nSkipped: {why}."),
        ));
    }
    let backend = uw_gpu::Backend::Auto;
    let unet = UnetSegmenter::new(&ImageModel::Shipped, backend)?;
    let restorer = Arc::new(CnnRestorer::new(&ImageModel::Shipped, backend)?);
    let seg_backend = unet.net().backend().name().to_string();
    let pipeline = Pipeline::new(ropts.clone())
        .with_estimator(uw_pipeline::estimate::by_name("sgm")?)
        .with_segmenter(Arc::new(unet))
        .with_restorer(restorer.clone());
    let recon = pipeline.reconstruct(rig, input, &mut |_, _| {})?;
    let s = score(&recon, truth)?;
    let dir = out.join("reconstruction_sgm_unet");
    write_outputs(&recon, &dir, None)?;
    uw_eval::write_error_png_into(&dir, &recon, truth.mesh.as_ref())?;
    // The masks: true boundary green, the U-Net's magenta, on the rectified left view.
    let mut over = recon.rectified_left.clone();
    for (mask, colour) in
        [(&recon.truth_mask, [0u8, 255, 0]), (&recon.rectified_mask, [255, 0, 255])]
    {
        for (x, y) in mask.iter().flat_map(uw_eval::image_metrics::boundary) {
            over.put_pixel(x, y, image::Rgb(colour));
        }
    }
    over.save(out.join("segmentation.png"))?;
    // Texture before / after, side by side (rectified left view).
    let (w, h) = recon.rectified_left.dimensions();
    let mut ba = image::RgbImage::new(2 * w, h);
    image::imageops::replace(&mut ba, &recon.rectified_left, 0, 0);
    image::imageops::replace(&mut ba, &recon.texture, w as i64, 0);
    ba.save(out.join("texture_before_after.png"))?;
    // Restoration scored on the raw left view against the clean render, inside the true mask.
    let clean = image::open(scene_dir.join("clean_left.png"))
        .with_context(|| format!("reading {}", scene_dir.join("clean_left.png").display()))?
        .to_rgb8();
    let restored = restorer.restore(&input.left, input.left_mask.as_ref())?;
    let m = input.left_mask.as_ref();
    let (pin, pout) = (psnr_db(&input.left, &clean, m)?, psnr_db(&restored, &clean, m)?);
    let (sin, sout) = (ssim(&input.left, &clean, m)?, ssim(&restored, &clean, m)?);
    let iou = recon.mask_iou;
    let seg_s = recon.timings.iter().find(|(n, _)| n == "segment").map_or(0.0, |t| t.1);
    let tex_s = recon.timings.iter().find(|(n, _)| n == "texture").map_or(0.0, |t| t.1);
    let line = format!(
        "U-Net mask IoU {} ({seg_s:.2} s, {seg_backend}); texture PSNR {pin:.2} -> {pout:.2} dB, SSIM {sin:.3} -> {sout:.3} ({tex_s:.2} s); SGM with the U-Net's masks: bad-2 {} %, RMSE {}",
        iou.map_or("n/a".into(), |v| format!("{v:.3}")),
        shown(s.bad_2_percent, 2),
        s.rmse_mm.map_or("n/a".into(), |r| format!("{r:.2} mm"))
    );
    let md = format!(
        "## Trained networks\n\n\
         The same pair with the U-Net's masks (both views, {seg_s:.2} s on `{seg_backend}`) instead of the simulator's, and the \
         texture restored by the bubble and pattern removal network ({tex_s:.2} s). `segmentation.png`: the true \
         boundary in green, the U-Net's in magenta (mask IoU {iou}, rectified left view). `texture_before_after.png`: \
         the rectified left view as captured and restored. Restoration inside the true mask against the clean render \
         (pattern off, no bubbles): PSNR {pin:.2} -> {pout:.2} dB, SSIM {sin:.3} -> {sout:.3}. SGM with the U-Net's masks \
         (scored inside the true mask): bad-2 {b2} %, density {dens} %, RMSE {rmse}; the mesh with the recovered \
         texture is in `reconstruction_sgm_unet/`.",
        iou = iou.map_or("n/a".into(), |v| format!("{v:.3}")),
        b2 = shown(s.bad_2_percent, 2),
        dens = shown(s.density_percent, 1),
        rmse = s.rmse_mm.map_or("n/a".into(), |r| format!("{r:.2} mm")),
    );
    let j = json!({
        "mask_iou": iou, "segment_seconds": seg_s, "segment_backend": seg_backend, "texture_seconds": tex_s,
        "psnr_input_db": pin, "psnr_db": pout, "ssim_input": sin, "ssim": sout,
        "sgm_unet_scores": s, "out": dir, "segmentation": out.join("segmentation.png"), "texture_before_after": out.join("texture_before_after.png"),
    });
    Ok((j, line, md))
}

//! `uw-recon reconstruct`: the main job. A raw stereo pair of a calibrated rig -> disparity ->
//! 3-D cloud -> textured mesh (`uw_pipeline`), with every output written into `--out`.
//!
//! `uw-recon reconstruct --rig rig.json --left L.png --right R.png --out DIR` reconstructs one
//! pair; `uw-recon reconstruct --scene-dir SCENE --out DIR` takes a `uw-recon synth scene`
//! folder (rig, pair, masks, ground truth) and also scores the result against its truth.
//! The JSON summary always has the keys `bad_2_percent`, `bad_1_percent`, `epe_px`,
//! `density_percent`, `rmse_mm`, `points`, `seconds` (`null` where there is no ground truth),
//! `mask` (where the masks came from: `given`, `unet`, `none` or the PNG given), `mask_iou`
//! (the left mask used against the true one in the rectified frame; `null` without either),
//! `texture` (`raw` or `recovered`) and `config` (the [`uw_pipeline::Config`] that ran). The
//! pipeline's flags, `--preset`, `--config` and `--print-config`: [`super::nets`]. The disparity
//! scores count the pixels inside the true mask whatever `--mask` is. `--out` gets `shape.png`
//! (the shape from three sides) and, with a truth mesh, `error.png` (the signed error of every
//! reconstructed pixel on the rectified left view; positive = behind the true surface, farther
//! from the camera), whose statistics are the summary's `error_map` (`mean_mm`, `median_mm`,
//! `p95_abs_mm`, `rmse_mm`, `points`; `null` without a truth mesh).

use anyhow::{Context, Result, bail};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::time::Instant;
use uw_eval::{GroundTruth, Scores, load_scene_dir, score, score_parts};
use uw_pipeline::load::{read_grey, read_rgb};
use uw_pipeline::{Config, MaskSource, Reconstruction, StereoInput, summary_json, write_outputs};

/// Arguments of `uw-recon reconstruct`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A `uw-recon synth scene` output folder (rig.json, left.png, right.png, mask.png, ground
    /// truth): reconstruct and score. Replaces --rig/--left/--right.
    #[arg(long, conflicts_with_all = ["rig", "left", "right", "middlebury"])]
    pub scene_dir: Option<PathBuf>,
    /// A Middlebury stereo folder (calib.txt, im0.png, im1.png, disp0.pfm or disp0GT.pfm,
    /// mask0nocc.png): already rectified; reconstruct and score against its disparity (within
    /// the non-occluded mask when present). The depth range comes from calib.txt's vmin/vmax (or
    /// ndisp) unless --depth-range-m is given. Replaces --rig/--left/--right.
    #[arg(long, conflicts_with_all = ["rig", "left", "right", "mask_left", "mask_right", "exact"])]
    pub middlebury: Option<PathBuf>,
    /// Rig file (JSON) with a calibration for the working depth.
    #[arg(long, required_unless_present_any = ["scene_dir", "middlebury"])]
    pub rig: Option<PathBuf>,
    /// Raw left image (PNG).
    #[arg(long, required_unless_present_any = ["scene_dir", "middlebury"])]
    pub left: Option<PathBuf>,
    /// Raw right image (PNG, same size as the left one).
    #[arg(long, required_unless_present_any = ["scene_dir", "middlebury"])]
    pub right: Option<PathBuf>,
    /// Target mask of the raw left image (PNG, non-zero = target): limits the matching to it.
    #[arg(long)]
    pub mask_left: Option<PathBuf>,
    /// Target mask of the raw right image (narrows the disparity search with --mask-left).
    #[arg(long)]
    pub mask_right: Option<PathBuf>,
    /// Output directory (created if needed).
    #[arg(long)]
    pub out: PathBuf,
    /// The pipeline: --preset, --config FILE.toml, --print-config and the stage flags.
    #[command(flatten)]
    pub pipeline: super::nets::PipelineArgs,
    /// Print the summary as JSON on stdout (progress still goes to stderr).
    #[arg(long)]
    pub json: bool,
}

fn load_rgb(path: &Path, what: &str) -> Result<image::RgbImage> {
    if !path.is_file() {
        bail!("{what} {}: file not found; give an existing PNG image", path.display());
    }
    read_rgb(path).with_context(|| {
        format!("{what} {}: cannot read the image (is it a PNG file?)", path.display())
    })
}

fn load_mask(path: &Path, what: &str) -> Result<image::GrayImage> {
    if !path.is_file() {
        bail!(
            "{what} {}: file not found; give an existing PNG mask (non-zero = target)",
            path.display()
        );
    }
    read_grey(path).with_context(|| {
        format!("{what} {}: cannot read the mask (is it a PNG file?)", path.display())
    })
}

/// Progress on stderr: one line per stage with its time.
struct Progress {
    start: Instant,
    step: usize,
    total: usize,
    /// A stage line is printed without its end.
    open: bool,
}

impl Progress {
    fn report(&mut self, stage: &str, fraction: f64) {
        if fraction == 0.0 {
            self.step += 1;
            eprint!("[{}/{}] {stage} ...", self.step, self.total);
            self.open = true;
        } else {
            self.open = false;
            eprintln!(" done ({:.2} s elapsed)", self.start.elapsed().as_secs_f64());
        }
    }
}

/// Runs the subcommand.
pub fn run(args: Args) -> Result<()> {
    let args = &args;
    let config = args.pipeline.config()?;
    if args.pipeline.print(&config, args.json)? {
        return Ok(());
    }
    if let Some(dir) = &args.middlebury {
        return run_middlebury(args, dir, config);
    }
    if config.masks.source == MaskSource::Given
        && args.mask_left.is_none()
        && args.scene_dir.is_none()
        && args.pipeline.mask_file().is_none()
    {
        bail!(
            "--mask truth: no masks came with the input; give --mask-left (and --mask-right) or \
             --scene-dir, or use --mask auto|unet|none"
        );
    }
    // Built before any image is read: a bad matcher, model or backend fails first.
    let mut pipeline = config.build()?;
    let t0 = Instant::now();
    let (rig, mut input, truth, names) = match &args.scene_dir {
        Some(dir) => {
            let (rig, scene, truth) =
                load_scene_dir(dir).with_context(|| format!("--scene-dir {}", dir.display()))?;
            (rig, scene, Some(truth), ["left.png".to_string(), "right.png".to_string()])
        }
        None => {
            let rig_path = args.rig.as_ref().expect("clap requires --rig");
            let rig = uw_core::Rig::load(rig_path)
                .with_context(|| format!("--rig {}", rig_path.display()))?;
            let (lp, rp) = (
                args.left.as_ref().expect("clap requires --left"),
                args.right.as_ref().expect("clap requires --right"),
            );
            let left = load_rgb(lp, "--left")?;
            let right = load_rgb(rp, "--right")?;
            (
                rig,
                StereoInput { left, right, left_mask: None, right_mask: None },
                None,
                [lp.display().to_string(), rp.display().to_string()],
            )
        }
    };
    // A scene folder's masks are its ground truth: scored against, and matched with only when
    // asked for (`--mask truth`). Masks named on the command line come with the input.
    let scene_masks = (input.left_mask.take(), input.right_mask.take());
    let mut truth_mask = scene_masks.0.clone();
    if let Some(p) = &args.mask_left {
        input.left_mask = Some(load_mask(p, "--mask-left")?);
        truth_mask = truth_mask.or(input.left_mask.clone());
    }
    if let Some(p) = &args.mask_right {
        input.right_mask = Some(load_mask(p, "--mask-right")?);
    }
    if input.left_mask.is_none() && config.masks.source == MaskSource::Given {
        (input.left_mask, input.right_mask) = scene_masks;
    }
    if input.left.dimensions() != input.right.dimensions() {
        bail!(
            "{} is {}x{} but {} is {}x{}; give the left and right images of one stereo pair",
            names[0],
            input.left.width(),
            input.left.height(),
            names[1],
            input.right.width(),
            input.right.height()
        );
    }
    let load_seconds = t0.elapsed().as_secs_f64();
    if config.depth.working_m.is_none()
        && let Some(d) = truth.as_ref().and_then(|t| t.depth_m)
    {
        pipeline.set_working_depth(d);
    }
    let opts = pipeline.options.clone();
    let calib = rig.calibration_for_depth(opts.working_depth()).context("--rig")?;
    let (w, h) = input.left.dimensions();
    if (calib.left.width, calib.left.height) != (w, h) {
        bail!(
            "{} is {w}x{h} but the rig's calibration{} is for {}x{} images; use the rig calibrated at this resolution \
             (or resize the images to {}x{})",
            names[0],
            calib.depth_m.map(|d| format!(" at {d} m")).unwrap_or_default(),
            calib.left.width,
            calib.left.height,
            calib.left.width,
            calib.left.height
        );
    }
    if let Some(p) = args.pipeline.mask_file() {
        let m = load_mask(p, "--mask")?;
        uw_eval::image_metrics::check_binary_mask(&m, p, (w, h))
            .map_err(|e| anyhow::anyhow!("--mask: {e}"))?;
        input.left_mask = Some(m);
        input.right_mask = None;
    }
    let approximation =
        pipeline.approximation_notice(&rig).context("checking the rig's central approximation")?;
    if let Some(m) = approximation.message() {
        eprintln!("{m}");
    }
    let total = pipeline.planned_stages(false, input.left_mask.is_some()).len();
    let mut progress = Progress { start: t0, step: 0, total, open: false };
    eprintln!(
        "reconstructing {}x{} with {} (depths {}-{} m)",
        w,
        h,
        pipeline.estimator.name(),
        opts.min_depth_m,
        opts.max_depth_m
    );
    let recon = pipeline.reconstruct_with_truth(&rig, &input, truth_mask.as_ref(), &mut |s, f| {
        progress.report(s, f)
    });
    if progress.open {
        eprintln!(" failed");
    }
    let mut recon = recon?;
    recon.timings.insert(0, ("load".to_string(), load_seconds));

    let t_score = Instant::now();
    if truth.is_some() {
        eprint!("scoring against the ground truth ...");
    }
    let scores = truth.as_ref().map(|t: &GroundTruth| score(&recon, t)).transpose()?;
    let score_seconds = t_score.elapsed().as_secs_f64();
    if truth.is_some() {
        eprintln!(" done ({:.2} s elapsed)", t0.elapsed().as_secs_f64());
    }
    let mut summary = summary_json(&recon);
    summary["input"] = match &args.scene_dir {
        Some(d) => json!({ "scene_dir": d }),
        None => {
            json!({ "rig": args.rig, "left": args.left, "right": args.right, "mask_left": args.mask_left, "mask_right": args.mask_right })
        }
    };
    summary["depth_range_m"] = json!([opts.min_depth_m, opts.max_depth_m]);
    summary["approximation"] = json!(approximation);
    summary["score_seconds"] = json!(score_seconds);
    if let Some(p) = args.pipeline.mask_file()
        && recon.masks_from == MaskSource::Given
    {
        summary["mask"] = json!(p);
    }
    let truth_mesh = truth.as_ref().and_then(|t| t.mesh.as_ref());
    finish(args, &recon, scores.as_ref(), truth_mesh, summary, t0)
}

/// Adds the scores to `summary` (the documented keys, `null` where unknown), writes the outputs
/// (with `shape.png`, and `error.png` where a truth mesh is given:
/// [`uw_eval::write_error_png_into`]) and
/// `summary.json` into `--out`, and prints the summary.
fn finish(
    args: &Args,
    recon: &Reconstruction,
    scores: Option<&Scores>,
    truth_mesh: Option<&uw_core::mesh::TriMesh>,
    mut summary: serde_json::Value,
    t0: Instant,
) -> Result<()> {
    let metric =
        |v: Option<f64>| v.filter(|x| x.is_finite()).map_or(serde_json::Value::Null, |x| json!(x));
    // The scores' keys (`points` and `seconds` are the summary's own, scored or not).
    let values = scores.map(Scores::values).unwrap_or_default();
    for (k, v) in Scores::FIELDS.iter().zip(values) {
        if *k != "points" && *k != "seconds" {
            summary[*k] = metric(v);
        }
    }
    summary["scored"] = json!(scores.is_some());
    summary["out"] = json!(args.out);
    eprint!("writing outputs ...");
    let t_write = Instant::now();
    let mut files = write_outputs(recon, &args.out, None)
        .with_context(|| format!("--out {}", args.out.display()))?;
    let t_error = Instant::now();
    let error_map = uw_eval::write_error_png_into(&args.out, recon, truth_mesh)
        .with_context(|| format!("--out {}: error.png", args.out.display()))?;
    if let Some((path, _)) = &error_map {
        files.push(path.clone());
    }
    summary["error_map"] = error_map.as_ref().map_or(serde_json::Value::Null, |(_, s)| json!(s));
    summary["error_png_seconds"] = json!(t_error.elapsed().as_secs_f64());
    let write_seconds = t_write.elapsed().as_secs_f64();
    summary["write_seconds"] = json!(write_seconds);
    summary["stage_seconds"]["write"] = json!(write_seconds);
    summary["files"] = json!(files);
    summary["total_seconds"] = json!(t0.elapsed().as_secs_f64());
    let p = args.out.join("summary.json");
    std::fs::write(&p, serde_json::to_string_pretty(&summary)? + "\n")
        .with_context(|| format!("cannot write {}", p.display()))?;
    eprintln!(" done ({:.2} s elapsed)", t0.elapsed().as_secs_f64());
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        println!(
            "{} points, {} triangles in {:.2} s -> {}",
            recon.cloud.len(),
            recon.mesh.as_ref().map_or(0, |m| m.triangles.len()),
            recon.seconds,
            args.out.display()
        );
        if let Some(s) = scores {
            println!(
                "bad-2 {} %  bad-1 {} %  EPE {} px  density {} %  RMSE {} mm",
                shown(s.bad_2_percent, 2),
                shown(s.bad_1_percent, 2),
                shown(s.epe_px, 3),
                shown(s.density_percent, 1),
                shown(s.rmse_mm, 3)
            );
        }
    }
    Ok(())
}

/// `--middlebury DIR`: an already rectified pair with its calibration and ground truth.
fn run_middlebury(args: &Args, dir: &Path, mut config: Config) -> Result<()> {
    use uw_eval::middlebury::load_middlebury;
    use uw_pipeline::RectifiedInput;
    let t0 = Instant::now();
    let pair = load_middlebury(dir).with_context(|| format!("--middlebury {}", dir.display()))?;
    let c = &pair.calib;
    // Disparity interval of the scene -> depths (z = B f / (d + doffs)); a 2 px margin as the
    // pipeline adds its own on top.
    let (d_lo, d_hi) = match (c.vmin, c.vmax) {
        (Some(a), Some(b)) if b > a => ((a - 2.0).max(0.0), b + 2.0),
        _ => (0.0, c.ndisp as f64),
    };
    // Keep d + doffs >= 1 px so the far end is a finite depth.
    let d_lo = d_lo.max(1.0 - c.doffs);
    if !args.pipeline.depth_range_given()? {
        config.depth.range_m = [c.depth_from_disparity_m(d_hi), c.depth_from_disparity_m(d_lo)];
    }
    let [min_depth_m, max_depth_m] = config.depth.range_m;
    if config.masks.source == MaskSource::Given {
        bail!(
            "--mask {}: a Middlebury folder has no target masks and its images are already \
             rectified; use --mask auto, unet or none",
            args.pipeline.mask_file().map_or("truth".into(), |p| p.display().to_string())
        );
    }
    let pipeline = config.build()?;
    let (w, h) = pair.left.dimensions();
    eprintln!(
        "reconstructing Middlebury {} ({w}x{h}) with {} (depths {min_depth_m:.3}-{max_depth_m:.3} m)",
        dir.display(),
        pipeline.estimator.name()
    );
    let total = pipeline.planned_stages(true, false).len();
    let mut progress = Progress { start: t0, step: 0, total, open: false };
    let input = RectifiedInput {
        left: pair.left.clone(),
        right: pair.right.clone(),
        left_mask: None,
        right_mask: None,
    };
    let recon = pipeline
        .reconstruct_rectified(&pair.rectification, &input, &mut |s, f| progress.report(s, f));
    if progress.open {
        eprintln!(" failed");
    }
    let recon = recon.with_context(|| format!("--middlebury {}", dir.display()))?;
    // Middlebury scores non-occluded pixels: 255 in mask0nocc.png.
    let nocc = pair.mask.as_ref().map(|m| {
        image::GrayImage::from_fn(m.width(), m.height(), |x, y| {
            image::Luma([if m.get_pixel(x, y).0[0] == 255 { 255 } else { 0 }])
        })
    });
    let truth = GroundTruth { disparity: pair.disparity.clone(), mesh: None, depth_m: None };
    let s = score_parts(
        &recon.disparity.disparity,
        nocc.as_ref(),
        &recon.cloud.positions,
        None,
        recon.seconds,
        &truth,
    )?;
    let mut summary = summary_json(&recon);
    summary["evaluation_mask"] =
        json!(if nocc.is_some() { "mask0nocc.png == 255" } else { "all pixels with finite truth" });
    summary["input"] = json!({ "middlebury": dir });
    summary["depth_range_m"] = json!([min_depth_m, max_depth_m]);
    // No ground-truth surface in a Middlebury folder: `rmse_mm` stays null.
    finish(args, &recon, pair.disparity.is_some().then_some(&s), None, summary, t0)
}

/// `v` with `decimals` decimals, or `n/a`.
pub(crate) fn shown(v: Option<f64>, decimals: usize) -> String {
    v.filter(|x| x.is_finite()).map_or("n/a".into(), |x| format!("{x:.decimals$}"))
}

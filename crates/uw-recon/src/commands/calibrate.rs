//! `uw-recon calibrate`: stereo calibration from checkerboard image pairs in a directory.

use anyhow::{Context, bail};
use serde_json::json;
use std::path::PathBuf;
use uw_core::Rig;
use uw_core::calib::Checkerboard;
use uw_core::calib::folder::{
    ImageCalibration, RejectedView, ReportedOutlier, calibrate_stereo_folder,
};
use uw_core::calib::stereo::StereoOptions;
use uw_core::calib::zhang::CalibrationOptions;

/// Arguments of `uw-recon calibrate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Directory with `left_<id>.png` / `right_<id>.png` image pairs (e.g. left_000.png).
    pub dir: PathBuf,
    /// Inner corners per row and column, `COLSxROWS` (squares minus one), e.g. `9x6`.
    #[arg(long, value_parser = super::parse_board)]
    pub board: (usize, usize),
    /// Side of one board square in millimetres.
    #[arg(long)]
    pub square_mm: f64,
    /// Rig file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Append the calibration to the existing rig file `--out` instead of replacing it.
    #[arg(long)]
    pub append: bool,
    /// Rig name for a new rig file.
    #[arg(long, default_value = "calibrated")]
    pub name: String,
    /// Drop views whose RMS is above 3x the median and fit again.
    #[arg(long)]
    pub drop_outliers: bool,
    /// Outlier threshold as a multiple of the median view RMS.
    #[arg(long, default_value_t = 3.0)]
    pub outlier_factor: f64,
    /// Hold k3 at zero.
    #[arg(long)]
    pub fix_k3: bool,
    /// Hold p1, p2 at zero.
    #[arg(long)]
    pub fix_tangential: bool,
    /// Fit every distortion term not held fixed (k1 k2 k3 p1 p2). By default k3 and the
    /// tangential pair are fitted only when they lower the reprojection error of views held
    /// out of the fit significantly (the summary says which the data asked for).
    #[arg(long)]
    pub all_distortion_terms: bool,
    /// Working depth range, metres, MIN:MAX: with a rig that has a physical section (--append
    /// to it), the central approximation is checked against the exact model over this range
    /// and a warning printed where it exceeds the bound.
    #[arg(long, default_value = "0.3:1.0", value_parser = super::nets::parse_range)]
    pub depth_range_m: (f64, f64),
    /// Keep the mono intrinsics in the stereo fit (default: refine them jointly with the pose).
    #[arg(long)]
    pub keep_mono_intrinsics: bool,
    /// Store the calibration without a depth tag (an in-air calibration valid at any depth).
    #[arg(long)]
    pub in_air: bool,
    /// Fit the flat ports from these under-water views: each camera's lens-to-glass distance
    /// by bundle adjustment of the exact refractive model over the corners, with the cameras of
    /// the in-air calibration already in the rig file (`--append` to a rig made by `calibrate
    /// AIR_DIR --in-air`). The rig file then has its physical section, and `reconstruct`
    /// triangulates exactly by default. Needs --glass-mm, --n-glass and --n-water. Use 30-40
    /// views in each set, tilted and reaching the image corners: with 20 the distance comes out
    /// 0.2-0.7 mm off on simulated sets (docs/results/2026-12-25-port-fit.md).
    #[arg(long)]
    pub fit_port: bool,
    /// Port (glass) thickness in millimetres, held fixed in the port fit.
    #[arg(long, requires = "fit_port")]
    pub glass_mm: Option<f64>,
    /// Refractive index of the port (acrylic 1.493, soda-lime glass 1.518, BK7 1.517).
    #[arg(long, requires = "fit_port")]
    pub n_glass: Option<f64>,
    /// Refractive index of the water (fresh 1.333-1.334, sea 1.339-1.341 at 550 nm).
    #[arg(long, requires = "fit_port")]
    pub n_water: Option<f64>,
    /// Start value of the lens-to-glass distance in the port fit, millimetres.
    #[arg(long, default_value_t = 10.0, requires = "fit_port")]
    pub port_start_mm: f64,
    /// Also fit each port's tilt (two angles per camera).
    #[arg(long, requires = "fit_port")]
    pub fit_port_tilt: bool,
    /// Print as JSON.
    #[arg(long)]
    pub json: bool,
}

/// The port fit's options from the arguments; an error names a missing or invalid one.
fn port_options(args: &Args) -> anyhow::Result<uw_core::calib::port::PortFitOptions> {
    let need = |v: Option<f64>, flag: &str, hint: &str| {
        v.ok_or_else(|| anyhow::anyhow!("--fit-port needs {flag} ({hint})"))
    };
    let opts = uw_core::calib::port::PortFitOptions {
        glass_thickness_m: need(args.glass_mm, "--glass-mm", "the port's thickness")? / 1000.0,
        n_glass: need(args.n_glass, "--n-glass", "acrylic 1.493, soda-lime glass 1.518")?,
        n_water: need(args.n_water, "--n-water", "fresh 1.333, sea 1.340")?,
        initial_lens_to_glass_m: args.port_start_mm / 1000.0,
        fit_tilt: args.fit_port_tilt,
        ..Default::default()
    };
    opts.validate().map_err(|e| {
        anyhow::anyhow!("{e} (from --glass-mm, --n-glass, --n-water or --port-start-mm)")
    })?;
    Ok(opts)
}

/// What [`calibrate_dir`] found and wrote.
#[derive(Debug)]
pub struct Outcome {
    /// The JSON summary that `--json` prints.
    pub summary: serde_json::Value,
    /// The new calibration (as stored in the rig file).
    pub calibration: uw_core::StereoCalibration,
    /// The full stereo fit.
    pub result: uw_core::calib::stereo::StereoResult,
    /// Views (or cameras of views) not used, with reasons.
    pub rejected: Vec<RejectedView>,
    /// Outlier views, kept or dropped.
    pub outliers: Vec<ReportedOutlier>,
    /// Number of calibrations in the written rig file.
    pub rig_calibrations: usize,
    /// The central approximation checked against the rig's exact model.
    pub approximation: uw_core::analysis::ApproximationCheck,
    /// The fitted ports (`--fit-port`).
    pub port_fit: Option<uw_core::calib::port::PortFit>,
}

/// Detects the board in every pair of `args.dir` and calibrates
/// ([`uw_core::calib::folder::calibrate_stereo_folder`]), then writes the rig file; prints
/// nothing (the `demo` command reuses it).
pub fn calibrate_dir(args: &Args) -> anyhow::Result<Outcome> {
    if !(args.square_mm.is_finite() && args.square_mm > 0.0) {
        bail!("--square-mm must be a positive number of millimetres, got {}", args.square_mm);
    }
    if args.fit_port && args.in_air {
        bail!("--fit-port fits the ports from under-water views; drop --in-air");
    }
    let port_opts = args.fit_port.then(|| port_options(args)).transpose()?;
    if args.fit_port && !(args.append && args.out.exists()) {
        bail!(
            "--fit-port uses the in-air calibration of the rig file --out: calibrate in air first (`uw-recon calibrate AIR_DIR --in-air --out {}`), then add --append",
            args.out.display()
        );
    }
    let (cols, rows) = args.board;
    let board =
        Checkerboard::new(u32::try_from(cols)?, u32::try_from(rows)?, args.square_mm / 1000.0);
    let opts = StereoOptions {
        mono: CalibrationOptions {
            fix_k3: args.fix_k3,
            fix_tangential: args.fix_tangential,
            select_model: !args.all_distortion_terms,
            outlier_factor: args.outlier_factor,
            drop_outliers: args.drop_outliers,
            ..Default::default()
        },
        refine_intrinsics: !args.keep_mono_intrinsics,
    };
    let image_cal = calibrate_stereo_folder(&args.dir, &board, &opts)?;
    let mut cal = image_cal.result.calibration.clone();
    if args.in_air {
        cal.depth_m = None;
    }

    let mut rig = if args.append && args.out.exists() {
        Rig::load(&args.out).with_context(|| format!("cannot append to {}", args.out.display()))?
    } else {
        Rig::new(args.name.clone())
    };
    let port_fit = match &port_opts {
        None => {
            rig.calibrations.push(cal.clone());
            None
        }
        Some(po) => {
            let fit = uw_core::calib::port::fit_ports_into_rig(&mut rig, &image_cal, po)
                .with_context(|| {
                    format!("port fit with the in-air cameras of {}", args.out.display())
                })?;
            Some(fit)
        }
    };
    let ImageCalibration { result: res, view_ids: ids, rejected, outliers, .. } = image_cal;
    rig.validate()?;
    rig.save(&args.out)?;
    let bound =
        uw_core::analysis::ApproximationBound { range_m: args.depth_range_m, ..Default::default() };
    let approximation = uw_core::analysis::check_approximation(&rig, &cal, &bound)?;

    let views_used: Vec<&str> = res.views.iter().map(|v| ids[v.view].as_str()).collect();
    let per_view: Vec<_> = res
        .views
        .iter()
        .map(|v| json!({"view": ids[v.view], "left_rms_px": v.left_rms_px, "right_rms_px": v.right_rms_px, "rms_px": v.rms_px}))
        .collect();
    let unc = cal.uncertainty.as_ref();
    let cam = |c: &uw_core::PinholeCamera, std: Option<&uw_core::rig::IntrinsicsStd>| json!({"fx": c.fx, "fy": c.fy, "cx": c.cx, "cy": c.cy, "distortion": c.distortion.to_opencv(), "width": c.width, "height": c.height, "std": std});
    let out = json!({
        "rms_px": {"left": res.left.rms_px, "right": res.right.rms_px, "stereo": res.rms_px},
        "views_used": views_used,
        "views_rejected": rejected,
        "outliers": outliers,
        "per_view": per_view,
        "depth_m": cal.depth_m,
        "median_board_depth_m": res.calibration.depth_m,
        "baseline_m": cal.baseline_m(),
        "left": cam(&cal.left, unc.map(|u| &u.left)),
        "right": cam(&cal.right, unc.map(|u| &u.right)),
        "left_from_right": uw_core::pose::PoseRecord::from_isometry(&cal.left_from_right),
        "uncertainty": unc,
        "distortion_model": res.model_selection.as_ref().map_or_else(
            || json!({"chosen": unc.map(|u| u.distortion_model.clone()), "selected": false}),
            |m| json!({"chosen": m.chosen.name(), "selected": true, "folds": m.folds, "explanation": m.explanation, "scores": m.scores}),
        ),
        "approximation": approximation,
        "port_fit": port_fit.as_ref().map(|f| json!({
            "left": f.ports[0],
            "right": f.ports[1],
            "start_rms_px": f.start_rms_px,
            "rms_px": f.rms_px,
            "iterations": f.iterations,
            "converged": f.converged,
            "largest_prior_shift_sigma": f.largest_prior_shift_sigma,
            "baseline_m": f.physical.left_from_right.translation.vector.norm(),
        })),
        "refine_intrinsics": opts.refine_intrinsics,
        "converged": res.converged && res.left.converged && res.right.converged,
        "rig": args.out.display().to_string(),
        "calibration_index": rig.calibrations.len() - 1,
    });
    Ok(Outcome {
        summary: out,
        calibration: cal,
        result: res,
        rejected,
        outliers,
        rig_calibrations: rig.calibrations.len(),
        approximation,
        port_fit,
    })
}

/// `value ± std` with `digits` decimals, or the value alone (held fixed).
fn pm(value: f64, std: Option<f64>, digits: usize) -> String {
    match std {
        Some(s) => format!("{value:.digits$} ± {s:.digits$}"),
        None => format!("{value:.digits$} (fixed)"),
    }
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let Outcome {
        summary,
        calibration: cal,
        result: res,
        rejected,
        outliers,
        rig_calibrations,
        approximation,
        port_fit,
    } = calibrate_dir(&args)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        println!(
            "calibrated from {} stereo views ({} left, {} right mono views); {} rejected",
            res.views.len(),
            res.left.views.len(),
            res.right.views.len(),
            rejected.len()
        );
        for r in &rejected {
            println!("  rejected {} {}: {}", r.camera, r.id, r.reason);
        }
        for o in outliers.iter().filter(|o| !o.dropped) {
            println!("  outlier (kept) {} {}: {}", o.camera, o.id, o.reason);
        }
        println!(
            "RMS reprojection error: left {:.3} px, right {:.3} px, stereo {:.3} px",
            res.left.rms_px, res.right.rms_px, res.rms_px
        );
        match &res.model_selection {
            Some(m) => println!("{}", m.explanation),
            None => println!(
                "distortion model {} (every term not held fixed; no selection)",
                cal.uncertainty.as_ref().map_or("?", |u| u.distortion_model.as_str())
            ),
        }
        let unc = cal.uncertainty.as_ref();
        for (name, c, std) in
            [("left", &cal.left, unc.map(|u| u.left)), ("right", &cal.right, unc.map(|u| u.right))]
        {
            let d = c.distortion;
            let s = std.unwrap_or_default();
            println!(
                "{name}: fx {} fy {} cx {} cy {} px; k1 {} k2 {} p1 {} p2 {} k3 {}",
                pm(c.fx, s.fx, 2),
                pm(c.fy, s.fy, 2),
                pm(c.cx, s.cx, 2),
                pm(c.cy, s.cy, 2),
                pm(d.k1, s.k1, 5),
                pm(d.k2, s.k2, 5),
                pm(d.p1, s.p1, 6),
                pm(d.p2, s.p2, 6),
                pm(d.k3, s.k3, 5)
            );
        }
        if unc.is_some() {
            println!("  (± one standard deviation from the fit's covariance)");
        }
        let t = cal.left_from_right.translation.vector * 1000.0;
        println!(
            "baseline {} mm (right camera at [{:.2}, {:.2}, {:.2}] mm in the left frame), rotation {:.3} deg",
            pm(cal.baseline_m() * 1000.0, unc.map(|u| u.baseline_m * 1000.0), 3),
            t.x,
            t.y,
            t.z,
            cal.left_from_right.rotation.angle().to_degrees()
        );
        match cal.depth_m {
            Some(d) => println!("working depth {:.1} mm (median board distance)", d * 1000.0),
            None => println!("in-air calibration (no depth tag)"),
        }
        if let Some(f) = &port_fit {
            for (name, p) in [("left", &f.ports[0]), ("right", &f.ports[1])] {
                let d = p.lens_to_glass_m;
                let tilt = p.tilt_rad.map_or(String::new(), |t| {
                    format!(
                        ", tilt {} / {} deg",
                        pm(t[0].value.to_degrees(), t[0].std.map(f64::to_degrees), 3),
                        pm(t[1].value.to_degrees(), t[1].std.map(f64::to_degrees), 3)
                    )
                });
                println!(
                    "{name} port: lens to glass {} mm{tilt}",
                    pm(d.value * 1000.0, d.std.map(|s| s * 1000.0), 3)
                );
            }
            println!(
                "port fit: RMS {:.3} px over both cameras ({:.3} px with the start distance), {} iterations{}; the rig now has its physical section (exact triangulation)",
                f.rms_px,
                f.start_rms_px,
                f.iterations,
                if f.converged { "" } else { ", NOT converged" }
            );
            if f.largest_prior_shift_sigma > 3.0 {
                println!(
                    "warning: the under-water views moved an in-air parameter by {:.1} of its standard deviations: did the cameras move in their housings, or are --glass-mm, --n-glass, --n-water wrong?",
                    f.largest_prior_shift_sigma
                );
            }
        }
        println!("{}", approximation.summary());
        println!(
            "wrote {} (calibration {rig_calibrations} of {rig_calibrations})",
            args.out.display()
        );
    }
    if args.json
        && let Some(w) = approximation.warning()
    {
        eprintln!("warning: {w}");
    }
    Ok(())
}

//! `uw-recon refraction`: the depth-dependent calibration analysis of a refractive rig.
//!
//! - `analyze`: fits the central approximation at one calibration depth and reports its error
//!   against the exact flat-port model over a depth range (table, CSV, PNG, JSON), and the
//!   calibration depth that minimises the worst depth error over that range.
//! - `sweep-air-gap`: the same worst errors as a function of the lens-to-glass distance.

use crate::plot::{LinePlot, SeriesStyle};
use anyhow::{Context, Result, bail};
use std::io::Write;
use std::path::PathBuf;
use uw_core::analysis::{
    AnalysisOptions, CentreModel, DepthAnalysis, air_gap_sweep, analyze, recommend_calib_depth,
};
use uw_core::presets::rig_from_name_or_path;
use uw_core::rig::{PhysicalRig, Rig};

/// Arguments of `uw-recon refraction`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub command: Sub,
}

/// The `refraction` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum Sub {
    /// Error of the central (pinhole + radial distortion) approximation vs depth.
    Analyze(AnalyzeArgs),
    /// Worst approximation error vs the lens-to-glass distance (air gap).
    SweepAirGap(SweepArgs),
}

/// Arguments shared by both subcommands.
#[derive(Debug, clap::Args)]
pub struct Common {
    /// Built-in rig (`housing`, `tank`) or a rig JSON file with a `physical` section.
    #[arg(long, default_value = "housing")]
    pub housing: String,
    /// Depth (m, along the left optical axis) at which the board is shown in calibration.
    #[arg(long, default_value_t = 0.6)]
    pub calib_depth_m: f64,
    /// Depth range to evaluate, `MIN:MAX` in metres.
    #[arg(long, default_value = "0.3:1.3")]
    pub range_m: String,
    /// Step between evaluated depths, metres.
    #[arg(long, default_value_t = 0.05)]
    pub depth_step_m: f64,
    /// Print the result as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `uw-recon refraction analyze`.
#[derive(Debug, clap::Args)]
pub struct AnalyzeArgs {
    #[command(flatten)]
    pub common: Common,
    /// Keep the approximation's projection centre at the lens (default: free along the axis, as
    /// a calibration with free board poses gives).
    #[arg(long)]
    pub fixed_centre: bool,
    /// Write `error_vs_depth.csv`, `error_vs_depth.png` and `calibrated_rig.json` here.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Arguments of `uw-recon refraction sweep-air-gap`.
#[derive(Debug, clap::Args)]
pub struct SweepArgs {
    #[command(flatten)]
    pub common: Common,
    /// Lens-to-glass distances to try, millimetres, comma separated.
    #[arg(long, default_value = "2,5,10,20,30,50,75,100", value_delimiter = ',')]
    pub gaps_mm: Vec<f64>,
    /// Write `air_gap_sweep.csv` here.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Runs the subcommand.
pub fn run(args: Args) -> Result<()> {
    match args.command {
        Sub::Analyze(a) => run_analyze(a),
        Sub::SweepAirGap(a) => run_sweep(a),
    }
}

fn parse_range(s: &str) -> Result<(f64, f64)> {
    let (a, b) = s
        .split_once(':')
        .with_context(|| format!("--range-m {s:?}: expected MIN:MAX, e.g. 0.3:1.3"))?;
    let lo: f64 = a.trim().parse().with_context(|| format!("--range-m: {a:?} is not a number"))?;
    let hi: f64 = b.trim().parse().with_context(|| format!("--range-m: {b:?} is not a number"))?;
    if !(lo > 0.0 && hi >= lo) {
        bail!("--range-m {s}: need 0 < MIN <= MAX");
    }
    Ok((lo, hi))
}

fn load(c: &Common) -> Result<(Rig, PhysicalRig, AnalysisOptions)> {
    let rig =
        rig_from_name_or_path(&c.housing).with_context(|| format!("--housing {}", c.housing))?;
    let phys = rig.physical.with_context(|| {
        format!(
            "--housing {}: the rig has no `physical` section (the exact model the analysis needs)",
            c.housing
        )
    })?;
    let opts = AnalysisOptions {
        calib_depth_m: c.calib_depth_m,
        range_m: parse_range(&c.range_m)?,
        depth_step_m: c.depth_step_m,
        ..AnalysisOptions::default()
    };
    opts.validate().context("analysis options")?;
    Ok((rig, phys, opts))
}

fn rows_json(a: &DepthAnalysis) -> serde_json::Value {
    serde_json::to_value(&a.rows).expect("rows serialise")
}

fn run_analyze(args: AnalyzeArgs) -> Result<()> {
    let (rig, phys, opts) = load(&args.common)?;
    let centre = if args.fixed_centre { CentreModel::Fixed } else { CentreModel::Free };
    let other_centre = if args.fixed_centre { CentreModel::Free } else { CentreModel::Fixed };
    let main = analyze(&phys, &AnalysisOptions { centre, ..opts })?;
    let other = analyze(&phys, &AnalysisOptions { centre: other_centre, ..opts })?;
    let rec = recommend_calib_depth(&phys, &AnalysisOptions { centre, ..opts }, &[])?;
    let (free, fixed) = if args.fixed_centre { (&other, &main) } else { (&main, &other) };

    if let Some(dir) = &args.out {
        write_outputs(dir, &rig, free, fixed, &main, opts.calib_depth_m)?;
    }

    if args.common.json {
        let out = serde_json::json!({
            "rig": rig.name,
            "centre": centre,
            "calib_depth_m": opts.calib_depth_m,
            "range_m": [opts.range_m.0, opts.range_m.1],
            "max_depth_error_percent": main.max_depth_error_percent,
            "max_reprojection_px": main.max_reprojection_px,
            "recommended_calib_depth_m": rec.calib_depth_m,
            "recommended_max_depth_error_percent": rec.max_depth_error_percent,
            "left": main.left,
            "right": main.right,
            "rows": rows_json(&main),
            "alternative": {
                "centre": other_centre,
                "max_depth_error_percent": other.max_depth_error_percent,
                "max_reprojection_px": other.max_reprojection_px,
                "rows": rows_json(&other),
            },
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    println!(
        "rig {:?}: calibrated at {} m, evaluated {}..{} m (errors are the worst over the image)",
        rig.name, opts.calib_depth_m, opts.range_m.0, opts.range_m.1
    );
    for (label, a) in [("free centre", free), ("fixed centre", fixed)] {
        println!(
            "  {label:<12}: left f x{:.4}, k1 {:+.4}, k2 {:+.4}, k3 {:+.4}, centre {:+.2} mm, fit rms {:.3} px",
            a.left.camera.fx / phys.left.camera.fx,
            a.left.camera.distortion.k1,
            a.left.camera.distortion.k2,
            a.left.camera.distortion.k3,
            a.left.centre_offset_m * 1e3,
            a.left.rms_px
        );
    }
    println!("{:>8} | {:>11} {:>9} | {:>11} {:>9}", "", "free centre", "", "fixed", "centre");
    println!(
        "{:>8} | {:>11} {:>9} | {:>11} {:>9}",
        "depth m", "depth err %", "reproj px", "depth err %", "reproj px"
    );
    for (a, b) in free.rows.iter().zip(&fixed.rows) {
        println!(
            "{:>8.3} | {:>11.4} {:>9.3} | {:>11.4} {:>9.3}",
            a.depth_m,
            a.depth_error_percent,
            a.reprojection_px,
            b.depth_error_percent,
            b.reprojection_px
        );
    }
    println!(
        "max ({}): depth error {:.4} %, reprojection {:.3} px",
        if args.fixed_centre { "fixed centre" } else { "free centre" },
        main.max_depth_error_percent,
        main.max_reprojection_px
    );
    println!(
        "recommended calibration depth for {}..{} m: {} m (worst depth error {:.4} %)",
        opts.range_m.0, opts.range_m.1, rec.calib_depth_m, rec.max_depth_error_percent
    );
    if let Some(dir) = &args.out {
        println!(
            "wrote error_vs_depth.csv, error_vs_depth.png, calibrated_rig.json to {}",
            dir.display()
        );
    }
    Ok(())
}

/// Writes `error_vs_depth.csv`, `error_vs_depth.png` (free and fixed centre) and
/// `calibrated_rig.json` (the rig with `main`'s simulated calibration) into `dir`.
pub(crate) fn write_outputs(
    dir: &std::path::Path,
    rig: &Rig,
    free: &DepthAnalysis,
    fixed: &DepthAnalysis,
    main: &DepthAnalysis,
    calib_depth_m: f64,
) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("--out {}", dir.display()))?;
    let csv = dir.join("error_vs_depth.csv");
    let mut f = std::fs::File::create(&csv).with_context(|| csv.display().to_string())?;
    writeln!(
        f,
        "depth_m,free_depth_error_percent,free_depth_error_rms_percent,free_reprojection_px,free_reprojection_rms_px,\
         free_point_error_mm,fixed_depth_error_percent,fixed_depth_error_rms_percent,fixed_reprojection_px,\
         fixed_reprojection_rms_px,fixed_point_error_mm,num_points"
    )?;
    for (a, b) in free.rows.iter().zip(&fixed.rows) {
        writeln!(
            f,
            "{:.4},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{}",
            a.depth_m,
            a.depth_error_percent,
            a.depth_error_rms_percent,
            a.reprojection_px,
            a.reprojection_rms_px,
            a.point_error_mm,
            b.depth_error_percent,
            b.depth_error_rms_percent,
            b.reprojection_px,
            b.reprojection_rms_px,
            b.point_error_mm,
            a.num_points
        )?;
    }
    let png = dir.join("error_vs_depth.png");
    plot(free, fixed, &rig.name).save(&png).with_context(|| png.display().to_string())?;
    let mut calibrated = rig.clone();
    calibrated.name = format!("{} (simulated calibration at {} m)", rig.name, calib_depth_m);
    calibrated.calibrations = vec![main.calibration.clone()];
    calibrated.save(dir.join("calibrated_rig.json"))?;
    Ok(())
}

/// Two stacked panels (depth error %, reprojection px), each with free and fixed centre curves.
struct Figure(image::RgbImage);

impl Figure {
    fn save(&self, path: &std::path::Path) -> Result<()> {
        self.0.save_with_format(path, image::ImageFormat::Png)?;
        Ok(())
    }
}

fn plot(free: &DepthAnalysis, fixed: &DepthAnalysis, name: &str) -> Figure {
    let xs: Vec<f64> = free.rows.iter().map(|r| r.depth_m).collect();
    let col = |a: &DepthAnalysis, f: fn(&uw_core::analysis::DepthRow) -> f64| {
        a.rows.iter().map(f).collect::<Vec<_>>()
    };
    let panel = |title: String, y: &str, f: fn(&uw_core::analysis::DepthRow) -> f64| {
        LinePlot::new(title)
            .size(800, 400)
            .x_label("depth (m)")
            .y_label(y)
            .series("free centre", &xs, &col(free, f), SeriesStyle::line_markers())
            .series("fixed centre", &xs, &col(fixed, f), SeriesStyle::line_markers())
            .render()
            .expect("finite rows render")
    };
    let top = panel(
        format!("{name}: max depth error, calibrated at {} m", free.calib_depth_m),
        "depth error (%)",
        |r| r.depth_error_percent,
    );
    let bottom = panel(
        format!("{name}: max reprojection error, calibrated at {} m", free.calib_depth_m),
        "reprojection (px)",
        |r| r.reprojection_px,
    );
    let mut img = image::RgbImage::new(top.width(), top.height() + bottom.height());
    image::imageops::replace(&mut img, &top, 0, 0);
    image::imageops::replace(&mut img, &bottom, 0, top.height() as i64);
    Figure(img)
}

fn run_sweep(args: SweepArgs) -> Result<()> {
    let (rig, phys, opts) = load(&args.common)?;
    if args.gaps_mm.iter().any(|g| !(g.is_finite() && *g >= 0.0)) {
        bail!("--gaps-mm: every gap must be a number >= 0");
    }
    let gaps_m: Vec<f64> = args.gaps_mm.iter().map(|g| g * 1e-3).collect();
    let rows = air_gap_sweep(&phys, &gaps_m, &opts)?;
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir).with_context(|| format!("--out {}", dir.display()))?;
        let csv = dir.join("air_gap_sweep.csv");
        let mut f = std::fs::File::create(&csv).with_context(|| csv.display().to_string())?;
        writeln!(
            f,
            "air_gap_mm,free_max_depth_error_percent,free_max_reprojection_px,free_centre_offset_mm,\
             fixed_max_depth_error_percent,fixed_max_reprojection_px"
        )?;
        for r in &rows {
            writeln!(
                f,
                "{},{:.6},{:.6},{:.6},{:.6},{:.6}",
                r.air_gap_m * 1e3,
                r.free_max_depth_error_percent,
                r.free_max_reprojection_px,
                r.free_centre_offset_m * 1e3,
                r.fixed_max_depth_error_percent,
                r.fixed_max_reprojection_px
            )?;
        }
    }
    if args.common.json {
        let out = serde_json::json!({
            "rig": rig.name,
            "calib_depth_m": opts.calib_depth_m,
            "range_m": [opts.range_m.0, opts.range_m.1],
            "rows": rows,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    println!(
        "rig {:?} with the air gap varied: calibrated at {} m, worst errors over {}..{} m",
        rig.name, opts.calib_depth_m, opts.range_m.0, opts.range_m.1
    );
    println!(
        "{:>7} | {:>11} {:>9} {:>10} | {:>11} {:>9}",
        "", "free centre", "", "", "fixed", "centre"
    );
    println!(
        "{:>7} | {:>11} {:>9} {:>10} | {:>11} {:>9}",
        "gap mm", "depth err %", "reproj px", "centre mm", "depth err %", "reproj px"
    );
    for r in &rows {
        println!(
            "{:>7.1} | {:>11.4} {:>9.3} {:>10.2} | {:>11.4} {:>9.3}",
            r.air_gap_m * 1e3,
            r.free_max_depth_error_percent,
            r.free_max_reprojection_px,
            r.free_centre_offset_m * 1e3,
            r.fixed_max_depth_error_percent,
            r.fixed_max_reprojection_px
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `--range-m` parses `MIN:MAX` and rejects reversed, non-positive or malformed ranges.
    #[test]
    fn range_parsing() {
        assert_eq!(parse_range("0.3:1.3").unwrap(), (0.3, 1.3));
        for bad in ["1.3:0.3", "0:1", "0.3", "a:1", "0.3:"] {
            assert!(parse_range(bad).is_err(), "{bad}");
        }
    }

    /// `analyze --out` writes the CSV (one row per depth + header), the PNG and a rig file that
    /// loads and carries the depth-tagged calibration.
    #[test]
    fn analyze_writes_outputs() {
        let dir = std::env::temp_dir().join(format!("uw-refraction-test-{}", std::process::id()));
        let args = AnalyzeArgs {
            common: Common {
                housing: "housing".into(),
                calib_depth_m: 0.6,
                range_m: "0.5:0.7".into(),
                depth_step_m: 0.1,
                json: true,
            },
            fixed_centre: false,
            out: Some(dir.clone()),
        };
        run_analyze(args).unwrap();
        let csv = std::fs::read_to_string(dir.join("error_vs_depth.csv")).unwrap();
        assert_eq!(csv.lines().count(), 4, "{csv}");
        assert!(image::open(dir.join("error_vs_depth.png")).is_ok());
        let rig = Rig::load(dir.join("calibrated_rig.json")).unwrap();
        assert_eq!(rig.calibrations[0].depth_m, Some(0.6));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

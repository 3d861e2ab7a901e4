//! `uw-recon rig`: rig file utilities.

use anyhow::{Context, bail};
use std::path::PathBuf;
use uw_core::Rig;
use uw_core::rig_opencv::{OpenCvImportOptions, load_opencv_stereo};

/// Arguments of `uw-recon rig`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub command: RigCommand,
}

/// Subcommands of `uw-recon rig`.
#[derive(Debug, clap::Subcommand)]
pub enum RigCommand {
    /// Import an OpenCV stereo calibration (FileStorage YAML: M1 D1 M2 D2 R T, image size).
    ImportOpencv(ImportArgs),
}

/// Arguments of `uw-recon rig import-opencv`.
#[derive(Debug, clap::Args)]
pub struct ImportArgs {
    /// OpenCV FileStorage YAML file (`%YAML:1.0`).
    pub file: PathBuf,
    /// Rig file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Working depth of the calibration in metres (omit for an in-air calibration).
    #[arg(long)]
    pub depth_m: Option<f64>,
    /// Unit of OpenCV's `T` (that of the board's object points): `m`, `mm` or `cm`.
    #[arg(long, default_value = "mm")]
    pub t_unit: String,
    /// Image size `WxH` when the file has none (or to override it).
    #[arg(long, value_parser = parse_size)]
    pub image_size: Option<(u32, u32)>,
    /// Append to the existing rig file `--out` instead of replacing it.
    #[arg(long)]
    pub append: bool,
    /// Rig name for a new rig file.
    #[arg(long, default_value = "imported")]
    pub name: String,
    /// Print as JSON.
    #[arg(long)]
    pub json: bool,
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let err = || format!("`{s}`: expected WIDTHxHEIGHT, e.g. 1280x1024");
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(err)?;
    let w: u32 = w.trim().parse().map_err(|_| err())?;
    let h: u32 = h.trim().parse().map_err(|_| err())?;
    if w == 0 || h == 0 {
        return Err(err());
    }
    Ok((w, h))
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        RigCommand::ImportOpencv(a) => import_opencv(a),
    }
}

fn import_opencv(a: ImportArgs) -> anyhow::Result<()> {
    let unit = match a.t_unit.as_str() {
        "m" => 1.0,
        "cm" => 0.01,
        "mm" => 0.001,
        u => bail!("--t-unit `{u}`: expected m, cm or mm"),
    };
    let opts = OpenCvImportOptions {
        translation_unit_m: unit,
        image_size: a.image_size,
        depth_m: a.depth_m,
    };
    let cal = load_opencv_stereo(&a.file, &opts)?;
    let mut rig = if a.append && a.out.exists() {
        Rig::load(&a.out).with_context(|| format!("cannot append to {}", a.out.display()))?
    } else {
        Rig::new(a.name.clone())
    };
    rig.calibrations.push(cal.clone());
    rig.validate()?;
    rig.save(&a.out)?;
    if a.json {
        let out = serde_json::json!({
            "rig": a.out.display().to_string(),
            "calibration_index": rig.calibrations.len() - 1,
            "depth_m": cal.depth_m,
            "baseline_m": cal.baseline_m(),
            "image_size": [cal.left.width, cal.left.height],
            "rms_px": cal.rms_px,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "imported {} ({}x{}, baseline {:.2} mm, {}) into {} (calibration {} of {})",
            a.file.display(),
            cal.left.width,
            cal.left.height,
            cal.baseline_m() * 1000.0,
            cal.depth_m.map_or("in air".to_string(), |d| format!("depth {d} m")),
            a.out.display(),
            rig.calibrations.len(),
            rig.calibrations.len()
        );
    }
    Ok(())
}

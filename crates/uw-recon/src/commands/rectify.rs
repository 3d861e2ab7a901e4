//! `uw-recon rectify`: rectify a raw stereo pair with the rig's calibration for a working depth.

use anyhow::{Context, Result, bail};
use image::{DynamicImage, ImageBuffer, Pixel};
use std::path::{Path, PathBuf};
use uw_core::rectify::{RectifyOptions, StereoRectifier};
use uw_core::remap::RemapSample;

/// Arguments of `uw-recon rectify`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Rig file (JSON) or built-in rig name. Without calibrations, the central approximation is
    /// fitted from the physical model at --depth-m.
    #[arg(long)]
    pub rig: String,
    /// Raw left image (PNG: 8/16-bit grey or 8-bit RGB).
    #[arg(long)]
    pub left: PathBuf,
    /// Raw right image (same size and format as the left one).
    #[arg(long)]
    pub right: PathBuf,
    /// Output directory: left_rect.png, right_rect.png, rectification.json.
    #[arg(long)]
    pub out: PathBuf,
    /// Working depth in metres: selects the calibration made nearest to it. Optional when the
    /// rig has a single calibration.
    #[arg(long)]
    pub depth_m: Option<f64>,
    /// Free scaling: 0 keeps only valid pixels (no black borders), 1 keeps every source pixel.
    #[arg(long, default_value_t = 0.0)]
    pub alpha: f64,
    /// Print the result as JSON.
    #[arg(long)]
    pub json: bool,
}

fn load(path: &Path) -> Result<DynamicImage> {
    uw_pipeline::load::read_image(path)
        .with_context(|| format!("{}: cannot read the image (is it a PNG file?)", path.display()))
}

fn write<P>(img: &ImageBuffer<P, Vec<P::Subpixel>>, path: &Path) -> Result<()>
where
    P: Pixel + image::PixelWithColorType,
    [P::Subpixel]: image::EncodableLayout,
{
    img.save(path).with_context(|| format!("{}: cannot write the rectified image", path.display()))
}

fn rectify_as<P>(
    r: &StereoRectifier,
    l: &ImageBuffer<P, Vec<P::Subpixel>>,
    rr: &ImageBuffer<P, Vec<P::Subpixel>>,
    args: &Args,
    out_l: &Path,
    out_r: &Path,
) -> Result<()>
where
    P: Pixel + image::PixelWithColorType,
    P::Subpixel: RemapSample,
    [P::Subpixel]: image::EncodableLayout,
{
    let left = r.rectify(uw_core::rectify::Side::Left, l, &args.left.display().to_string())?;
    let right = r.rectify(uw_core::rectify::Side::Right, rr, &args.right.display().to_string())?;
    write(&left, out_l)?;
    write(&right, out_r)
}

/// Runs the subcommand.
pub fn run(args: Args) -> Result<()> {
    let rig = uw_core::presets::rig_from_name_or_path(&args.rig)?;
    let fitted;
    let calib = match args.depth_m {
        // A rig known only physically (e.g. a built-in one): simulate its calibration at the
        // working depth, which is what a checkerboard calibration there would give.
        Some(d) if rig.calibrations.is_empty() && rig.physical.is_some() => {
            let opts = uw_core::analysis::AnalysisOptions {
                calib_depth_m: d,
                range_m: (d, d),
                ..Default::default()
            };
            fitted = uw_core::analysis::analyze(rig.physical.as_ref().expect("checked"), &opts)?
                .calibration;
            &fitted
        }
        Some(d) => {
            uw_core::error::ensure_positive("--depth-m", d)?;
            rig.calibration_for_depth(d)?
        }
        None if rig.calibrations.len() == 1 => &rig.calibrations[0],
        None if rig.calibrations.is_empty() => bail!(
            "{}: the rig has no calibration; pass --depth-m to fit one from its physical model, or run \
             `uw-recon calibrate`",
            args.rig
        ),
        None => {
            let depths: Vec<String> = rig
                .calibrations
                .iter()
                .map(|c| c.depth_m.map_or("in air".into(), |d| format!("{d} m")))
                .collect();
            bail!(
                "{}: the rig has {} calibrations ({}); pass --depth-m to choose one",
                args.rig,
                depths.len(),
                depths.join(", ")
            )
        }
    };
    let rectifier =
        StereoRectifier::new(calib, &RectifyOptions { alpha: args.alpha, ..Default::default() })?;
    let (l, r) = (load(&args.left)?, load(&args.right)?);
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("{}: cannot create the output directory", args.out.display()))?;
    let (out_l, out_r) = (args.out.join("left_rect.png"), args.out.join("right_rect.png"));
    let unsupported = |p: &Path, img: &DynamicImage| {
        anyhow::anyhow!(
            "{}: colour type {:?} is not supported; save it as 8-bit or 16-bit grey or 8-bit RGB",
            p.display(),
            img.color()
        )
    };
    match (&l, &r) {
        (DynamicImage::ImageLuma8(a), DynamicImage::ImageLuma8(b)) => {
            rectify_as(&rectifier, a, b, &args, &out_l, &out_r)?
        }
        (DynamicImage::ImageLuma16(a), DynamicImage::ImageLuma16(b)) => {
            rectify_as(&rectifier, a, b, &args, &out_l, &out_r)?
        }
        (DynamicImage::ImageRgb8(a), DynamicImage::ImageRgb8(b)) => {
            rectify_as(&rectifier, a, b, &args, &out_l, &out_r)?
        }
        (
            DynamicImage::ImageLuma8(_) | DynamicImage::ImageLuma16(_) | DynamicImage::ImageRgb8(_),
            _,
        ) => {
            if matches!(
                r,
                DynamicImage::ImageLuma8(_)
                    | DynamicImage::ImageLuma16(_)
                    | DynamicImage::ImageRgb8(_)
            ) {
                bail!(
                    "{} is {:?} but {} is {:?}; both images of a pair must have the same format",
                    args.left.display(),
                    l.color(),
                    args.right.display(),
                    r.color()
                );
            }
            return Err(unsupported(&args.right, &r));
        }
        _ => return Err(unsupported(&args.left, &l)),
    }
    let record = rectifier.rect.record();
    let report = serde_json::json!({
        "calibration_depth_m": calib.depth_m,
        "left": out_l,
        "right": out_r,
        "rectification": record,
    });
    let json_path = args.out.join("rectification.json");
    std::fs::write(&json_path, serde_json::to_string_pretty(&report)? + "\n")
        .with_context(|| format!("{}: cannot write", json_path.display()))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        let c = &rectifier.rect.left;
        println!(
            "rectified {}x{}: f = {:.2} px, cx = {:.2} / {:.2}, cy = {:.2}, baseline = {:.2} mm",
            c.width,
            c.height,
            c.fx,
            c.cx,
            rectifier.rect.right.cx,
            c.cy,
            rectifier.rect.baseline_m * 1e3
        );
        println!("wrote {}, {}, {}", out_l.display(), out_r.display(), json_path.display());
    }
    Ok(())
}

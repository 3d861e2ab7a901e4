//! `uw-recon segment` and `uw-recon restore`: the segmentation U-Net and the texture restorer
//! on single images, optionally scored against a `uw-recon synth scene` folder's truth.
//!
//! * `uw-recon segment IN.png -o OUT.png [--right R.png --out-right OUT_R.png] [--model M.onnx]
//!   [--backend auto|wgpu|ort|cpu] [--working-width PX] [--scene-dir DIR] [--json]` writes the
//!   255/0 target mask of IN (and of R). With `--scene-dir` IN defaults to `DIR/left.png` and
//!   the mask is scored against `DIR/mask.png` (raw left frame): `mask_iou` and
//!   `boundary_f_score` (2 px tolerance, [`uw_eval::image_metrics`]).
//! * `uw-recon restore IN.png -o OUT.png [--mask MASK.png] [--model M.onnx] [--backend ...]
//!   [--scene-dir DIR] [--json]` writes the restored image (only the mask's box plus a margin
//!   is changed when a mask is given, [`uw_pipeline::texture`]). With `--scene-dir` IN defaults
//!   to `DIR/left.png`, the mask to `DIR/mask.png`, and the input and the output are scored
//!   inside that mask against the clean texture `DIR/clean_left.png`: `psnr_input_db`,
//!   `psnr_db`, `ssim_input`, `ssim` (PSNR 8-bit peak 255; SSIM the mean over R, G, B,
//!   [`uw_eval::image_metrics`]; a PSNR of identical images is `inf`, printed as JSON `null`).
//!
//! Without `--model` the shipped weights are used (`models/unet/model.onnx`,
//! `models/restore/model.onnx`); a build without them says so and asks for `--model`.

use anyhow::{Context, Result, bail};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::time::Instant;
use uw_eval::image_metrics::{boundary_f_score, check_binary_mask, mask_iou, psnr_db, ssim};
use uw_eval::scene_dir::{CLEAN_TEXTURE, TARGET_MASK};
use uw_pipeline::TextureRestorer;
use uw_pipeline::estimate::cnn::parse_backend;

/// Arguments of `uw-recon segment`.
#[derive(Debug, clap::Args)]
pub struct SegmentArgs {
    /// The image (PNG; default with --scene-dir: DIR/left.png).
    pub input: Option<PathBuf>,
    /// Output mask (PNG, 255 = target).
    #[arg(short, long)]
    pub out: PathBuf,
    /// Also segment this image (e.g. the right view).
    #[arg(long, requires = "out_right")]
    pub right: Option<PathBuf>,
    /// Output mask of --right.
    #[arg(long, requires = "right")]
    pub out_right: Option<PathBuf>,
    /// The U-Net's ONNX file (default: the shipped models/unet/model.onnx).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Where the network runs: auto, wgpu, ort or cpu.
    #[arg(long, default_value = "auto")]
    pub backend: String,
    /// Width the network runs at (the image is resized to it keeping the aspect ratio; 0: the
    /// native size).
    #[arg(long, default_value_t = uw_pipeline::segment::UNET_WORKING_WIDTH)]
    pub working_width: u32,
    /// A `uw-recon synth scene` folder: IN defaults to its left.png and the mask is scored
    /// against its mask.png.
    #[arg(long)]
    pub scene_dir: Option<PathBuf>,
    /// Print the result as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `uw-recon restore`.
#[derive(Debug, clap::Args)]
pub struct RestoreArgs {
    /// The image (PNG; default with --scene-dir: DIR/left.png).
    pub input: Option<PathBuf>,
    /// Output image (PNG).
    #[arg(short, long)]
    pub out: PathBuf,
    /// Target mask (PNG, 0 / 255): only its bounding box plus a margin is restored (default with
    /// --scene-dir: DIR/mask.png; else the whole image).
    #[arg(long)]
    pub mask: Option<PathBuf>,
    /// The restoration network's ONNX file (default: the shipped models/restore/model.onnx).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Where the network runs: auto, wgpu, ort or cpu.
    #[arg(long, default_value = "auto")]
    pub backend: String,
    /// A `uw-recon synth scene` folder: IN defaults to its left.png, the mask to its mask.png,
    /// and input and output are scored inside the mask against its clean_left.png.
    #[arg(long)]
    pub scene_dir: Option<PathBuf>,
    /// Print the result as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

fn read_rgb(p: &Path, what: &str) -> Result<image::RgbImage> {
    if !p.is_file() {
        bail!("{what} {}: file not found; give an existing PNG image", p.display());
    }
    uw_pipeline::load::read_rgb(p).with_context(|| {
        format!("{what} {}: cannot read the image (is it a PNG file?)", p.display())
    })
}

fn read_mask(p: &Path, what: &str, size: (u32, u32)) -> Result<image::GrayImage> {
    if !p.is_file() {
        bail!(
            "{what} {}: file not found; give an existing PNG mask (0 = background, 255 = target)",
            p.display()
        );
    }
    let m = uw_pipeline::load::read_grey(p).with_context(|| {
        format!("{what} {}: cannot read the mask (is it a PNG file?)", p.display())
    })?;
    check_binary_mask(&m, p, size).with_context(|| what.to_string())?;
    Ok(m)
}

fn write_png(img: &impl PngWrite, p: &Path, what: &str) -> Result<()> {
    if !p.extension().is_some_and(|e| e.eq_ignore_ascii_case("png")) {
        bail!("{what} {}: only PNG is written; give a path ending in .png", p.display());
    }
    if let Some(d) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(d)
            .with_context(|| format!("{what}: cannot create {}", d.display()))?;
    }
    img.write(p).with_context(|| format!("{what} {}: cannot write the PNG", p.display()))
}

trait PngWrite {
    fn write(&self, p: &Path) -> image::ImageResult<()>;
}
impl PngWrite for image::RgbImage {
    fn write(&self, p: &Path) -> image::ImageResult<()> {
        self.save(p)
    }
}
impl PngWrite for image::GrayImage {
    fn write(&self, p: &Path) -> image::ImageResult<()> {
        self.save(p)
    }
}

/// IN, or `DIR/left.png` with --scene-dir.
fn input_path(input: &Option<PathBuf>, scene_dir: &Option<PathBuf>) -> Result<PathBuf> {
    match (input, scene_dir) {
        (Some(p), _) => Ok(p.clone()),
        (None, Some(d)) => Ok(d.join("left.png")),
        (None, None) => bail!(
            "give the input image (IN.png) or --scene-dir DIR (a `uw-recon synth scene` folder)"
        ),
    }
}

fn scene_file(dir: &Path, name: &str) -> Result<PathBuf> {
    let p = dir.join(name);
    if !p.is_file() {
        bail!(
            "--scene-dir {}: {name} is missing; give a folder written by `uw-recon synth scene --out DIR`",
            dir.display()
        );
    }
    Ok(p)
}

/// A finite number or `null`.
fn num(v: f64) -> serde_json::Value {
    if v.is_finite() { json!(v) } else { serde_json::Value::Null }
}

/// Runs `uw-recon segment`.
pub fn run_segment(a: SegmentArgs) -> Result<()> {
    let t0 = Instant::now();
    let backend = parse_backend(&a.backend).map_err(|e| anyhow::anyhow!("--backend: {e}"))?;
    let mut seg = super::nets::unet(a.model.as_deref(), backend).context("--model")?;
    seg.working_width = (a.working_width > 0).then_some(a.working_width);
    let setup = t0.elapsed().as_secs_f64();
    let t = Instant::now();
    let in_path = input_path(&a.input, &a.scene_dir)?;
    let left = read_rgb(&in_path, "input")?;
    let right = a.right.as_ref().map(|p| read_rgb(p, "--right")).transpose()?;
    let truth = match &a.scene_dir {
        Some(d) => {
            Some(read_mask(&scene_file(d, TARGET_MASK)?, "--scene-dir mask", left.dimensions())?)
        }
        None => None,
    };
    let load = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let mask = seg.mask(&left).with_context(|| format!("segmenting {}", in_path.display()))?;
    let mask_right =
        right.as_ref().map(|r| seg.mask(r)).transpose().context("segmenting --right")?;
    let seconds = t.elapsed().as_secs_f64();
    let t = Instant::now();
    write_png(&mask, &a.out, "--out")?;
    if let (Some(m), Some(p)) = (&mask_right, &a.out_right) {
        write_png(m, p, "--out-right")?;
    }
    let write = t.elapsed().as_secs_f64();
    let fraction = |m: &image::GrayImage| {
        m.as_raw().iter().filter(|&&v| v != 0).count() as f64 / m.as_raw().len() as f64
    };
    let (iou, bf) = match &truth {
        Some(t) => (Some(mask_iou(&mask, t)?), Some(boundary_f_score(&mask, t, 2)?)),
        None => (None, None),
    };
    let mut s = seg.net().details();
    s["input"] = json!(in_path);
    s["out"] = json!(a.out);
    s["right"] = json!(a.right);
    s["out_right"] = json!(a.out_right);
    s["size"] = json!([left.width(), left.height()]);
    s["working_width"] = json!(seg.working_width);
    s["target_fraction"] = json!(fraction(&mask));
    s["target_fraction_right"] = json!(mask_right.as_ref().map(fraction));
    s["scene_dir"] = json!(a.scene_dir);
    s["mask_iou"] = json!(iou);
    s["boundary_f_score"] = json!(bf);
    s["stage_seconds"] =
        json!({ "setup": setup, "load": load, "segment": seconds, "write": write });
    s["seconds"] = json!(t0.elapsed().as_secs_f64());
    if a.json {
        println!("{}", serde_json::to_string_pretty(&s)?);
    } else {
        println!(
            "{} -> {} ({:.1} % target, {:.2} s on {})",
            in_path.display(),
            a.out.display(),
            100.0 * fraction(&mask),
            seconds,
            seg.net().backend()
        );
        if let (Some(i), Some(b)) = (iou, bf) {
            println!("mask IoU {i:.4}  boundary F (2 px) {b:.4}");
        }
    }
    Ok(())
}

/// Runs `uw-recon restore`.
pub fn run_restore(a: RestoreArgs) -> Result<()> {
    let t0 = Instant::now();
    let backend = parse_backend(&a.backend).map_err(|e| anyhow::anyhow!("--backend: {e}"))?;
    let r = super::nets::restorer(a.model.as_deref(), backend).context("--model")?;
    let setup = t0.elapsed().as_secs_f64();
    let t = Instant::now();
    let in_path = input_path(&a.input, &a.scene_dir)?;
    let img = read_rgb(&in_path, "input")?;
    let mask_path = match (&a.mask, &a.scene_dir) {
        (Some(p), _) => Some(p.clone()),
        (None, Some(d)) => Some(scene_file(d, TARGET_MASK)?),
        (None, None) => None,
    };
    let mask = mask_path.as_ref().map(|p| read_mask(p, "--mask", img.dimensions())).transpose()?;
    let clean = match &a.scene_dir {
        Some(d) => Some(read_rgb(&scene_file(d, CLEAN_TEXTURE)?, "--scene-dir clean texture")?),
        None => None,
    };
    if let Some(c) = &clean
        && c.dimensions() != img.dimensions()
    {
        bail!(
            "--scene-dir: {CLEAN_TEXTURE} is {}x{} but {} is {}x{}; give the scene's own left image",
            c.width(),
            c.height(),
            in_path.display(),
            img.width(),
            img.height()
        );
    }
    let load = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let out = r
        .restore(&img, mask.as_ref())
        .with_context(|| format!("restoring {}", in_path.display()))?;
    let seconds = t.elapsed().as_secs_f64();
    let t = Instant::now();
    write_png(&out, &a.out, "--out")?;
    let write = t.elapsed().as_secs_f64();
    let mut s = r.net().details();
    s["input"] = json!(in_path);
    s["out"] = json!(a.out);
    s["mask"] = json!(mask_path);
    s["work_box"] = json!(r.work_box(mask.as_ref(), img.width(), img.height()));
    s["size"] = json!([img.width(), img.height()]);
    s["scene_dir"] = json!(a.scene_dir);
    let t_score = Instant::now();
    let scores = match &clean {
        Some(c) => {
            let m = mask.as_ref();
            Some([psnr_db(c, &img, m)?, psnr_db(c, &out, m)?, ssim(c, &img, m)?, ssim(c, &out, m)?])
        }
        None => None,
    };
    for (i, k) in ["psnr_input_db", "psnr_db", "ssim_input", "ssim"].iter().enumerate() {
        s[*k] = scores.map_or(serde_json::Value::Null, |v| num(v[i]));
    }
    s["stage_seconds"] = json!({ "setup": setup, "load": load, "restore": seconds, "write": write, "score": t_score.elapsed().as_secs_f64() });
    s["seconds"] = json!(t0.elapsed().as_secs_f64());
    if a.json {
        println!("{}", serde_json::to_string_pretty(&s)?);
    } else {
        println!(
            "{} -> {} ({:.2} s on {})",
            in_path.display(),
            a.out.display(),
            seconds,
            r.net().backend()
        );
        if let Some([pi, po, si, so]) = scores {
            println!("inside the mask: PSNR {pi:.2} -> {po:.2} dB  SSIM {si:.4} -> {so:.4}");
        }
    }
    Ok(())
}

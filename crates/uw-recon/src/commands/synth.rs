//! `uw-recon synth`: synthetic data rendered through the exact refractive model.
//!
//! `uw-recon synth calib --rig housing --views 20 --out DIR` writes `DIR/left_000.png`,
//! `DIR/right_000.png`, ... and `DIR/truth.json` (layout: `uw_core::synth::calib`).

use anyhow::Context;
use std::path::PathBuf;
use uw_core::synth::{CalibSetSpec, Checkerboard, RenderEffects, render_calibration_set};

/// Arguments of `uw-recon synth`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub what: What,
}

/// What to synthesise.
#[derive(Debug, clap::Subcommand)]
pub enum What {
    /// Render a stereo checkerboard calibration set with ground truth (truth.json).
    Calib(CalibArgs),
}

/// Arguments of `uw-recon synth calib`.
#[derive(Debug, clap::Args)]
pub struct CalibArgs {
    /// Rig: a built-in name (`housing`, `tank`) or a rig JSON file with a `physical` section.
    #[arg(long)]
    pub rig: String,
    /// Number of stereo views.
    #[arg(long, default_value_t = 20)]
    pub views: usize,
    /// Output directory (created if needed).
    #[arg(long)]
    pub out: PathBuf,
    /// Inner corners, COLSxROWS (9x6 means 10x7 squares).
    #[arg(long, default_value = "9x6")]
    pub board: String,
    /// Square side in millimetres.
    #[arg(long, default_value_t = 25.0)]
    pub square_mm: f64,
    /// Typical board distance along the left optical axis, metres.
    #[arg(long, default_value_t = 0.6)]
    pub calib_depth_m: f64,
    /// Random seed (poses, sampling jitter, noise); the same seed gives the same bytes.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Remove the ports: render the cameras in air (in-air light, no water effects).
    #[arg(long)]
    pub in_air: bool,
    /// No lighting, blur, noise, attenuation or gamma (for corner-accuracy tests).
    #[arg(long)]
    pub clean: bool,
    /// Gaussian optical blur sigma in pixels (default: 0.8, 0 with --clean).
    #[arg(long)]
    pub blur_px: Option<f64>,
    /// Read noise, standard deviation as a fraction of full scale (default 0.01).
    #[arg(long)]
    pub noise: Option<f64>,
    /// Water attenuation coefficient, 1/m (default 0.5 underwater).
    #[arg(long)]
    pub attenuation_per_m: Option<f64>,
    /// Sub-pixel samples per side (S x S per pixel).
    #[arg(long, default_value_t = 4)]
    pub supersample: u32,
    /// Scale both cameras' images (e.g. 0.5 for 640x512 from a 1280x1024 rig).
    #[arg(long, default_value_t = 1.0)]
    pub scale: f64,
    /// Largest board tilt, degrees.
    #[arg(long, default_value_t = 40.0)]
    pub max_tilt_deg: f64,
    /// Every n-th view is partly out of view (0: none).
    #[arg(long, default_value_t = 5)]
    pub partial_every: usize,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.what {
        What::Calib(a) => calib(a),
    }
}

fn calib(a: CalibArgs) -> anyhow::Result<()> {
    let rig = uw_core::presets::rig_from_name_or_path(&a.rig).with_context(|| format!("--rig {}", a.rig))?;
    let (cols, rows) = Checkerboard::parse_size(&a.board)?;
    let mut spec = CalibSetSpec::new(Checkerboard::new(cols, rows, a.square_mm * 1e-3), a.in_air);
    spec.views = a.views;
    spec.calib_depth_m = a.calib_depth_m;
    spec.seed = a.seed;
    spec.supersample = a.supersample;
    spec.image_scale = a.scale;
    spec.max_tilt_deg = a.max_tilt_deg;
    spec.partial_every = a.partial_every;
    if a.clean {
        spec.effects = RenderEffects::clean();
    }
    if let Some(b) = a.blur_px {
        spec.effects.blur_sigma_px = b;
    }
    if let Some(n) = a.noise {
        spec.effects.read_noise = n;
    }
    if let Some(c) = a.attenuation_per_m {
        spec.effects.attenuation_per_m = c;
    }
    let report = render_calibration_set(&rig, &spec, &a.out)?;
    let t = &report.truth;
    let phys = t.rig.physical.as_ref().expect("rendered rig is physical");
    let n = t.board.num_corners();
    let visible: Vec<[usize; 2]> = t.views.iter().map(|v| [v.left.visible(), v.right.visible()]).collect();
    let full = visible.iter().filter(|v| v[0] == n && v[1] == n).count();
    if a.json {
        let out = serde_json::json!({
            "out": a.out,
            "truth": a.out.join("truth.json"),
            "rig": t.rig.name,
            "views": t.views.len(),
            "image_size": [phys.left.camera.width, phys.left.camera.height],
            "board": { "cols": cols, "rows": rows, "square_mm": a.square_mm },
            "in_air": t.in_air,
            "clean": a.clean,
            "corners_per_view": n,
            "visible_corners": visible,
            "full_views": full,
            "render_secs": report.render_secs,
            "total_secs": report.total_secs,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "rendered {} stereo views ({}x{}, {}) of a {cols}x{rows} board ({} mm squares) into {}",
            t.views.len(),
            phys.left.camera.width,
            phys.left.camera.height,
            if t.in_air { "in air" } else { "through the ports" },
            a.square_mm,
            a.out.display()
        );
        println!("{full} views show all {n} corners in both cameras; the others show (left, right): {}", {
            let partial: Vec<String> = visible.iter().filter(|v| v[0] < n || v[1] < n).map(|v| format!("({}, {})", v[0], v[1])).collect();
            if partial.is_empty() { "-".to_string() } else { partial.join(" ") }
        });
        println!("render {:.2} s, total {:.2} s; truth in {}", report.render_secs, report.total_secs, a.out.join("truth.json").display());
    }
    Ok(())
}

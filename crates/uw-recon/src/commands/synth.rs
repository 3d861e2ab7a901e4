//! `uw-recon synth`: synthetic data rendered through the exact refractive model.
//!
//! `uw-recon synth calib --rig housing --views 20 --out DIR` writes `DIR/left_000.png`,
//! `DIR/right_000.png`, ... and `DIR/truth.json` (layout: `uw_sim::calib`).
//!
//! `uw-recon synth scene --scene fish --depth-m 0.6 --pattern wave --bubbles much-near --seed 7
//! --rig housing --size 640x480 --out DIR` renders one stereo pair with ground truth (layout:
//! `uw_sim::scene::write_scene`; among them `clean_left.png` / `clean_right.png`, the same views
//! rendered in the same pass with the pattern off and no bubbles (same geometry, light and
//! noise): the clean texture that `uw-recon restore --scene-dir` scores against, at no extra
//! render cost). `--format middlebury` writes the Middlebury layout
//! instead (`calib.txt`, `im0.png`, `im1.png`, `disp0.pfm`, `mask0nocc.png`:
//! `uw_eval::middlebury`), `--format both` writes both into the same folder.
//!
//! `uw-recon synth sequence --frames 360 --fps 30 --out seq.mcap` renders a swimming fish as an
//! MCAP recording (`commands::sequence`).

use super::look::LookArgs;
use anyhow::Context;
use std::path::PathBuf;
use uw_sim::{CalibSetSpec, Checkerboard, RenderEffects, render_calibration_set};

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
    /// Render a stereo pair of a scene (board, fish, head, seabed, mesh) with ground truth.
    Scene(SceneArgs),
    /// Render a swimming fish as an MCAP recording of two cameras (jitter, drops, ground truth).
    Sequence(super::sequence::SequenceArgs),
}

/// Arguments of `uw-recon synth scene`.
#[derive(Debug, clap::Args)]
pub struct SceneArgs {
    /// Target: board, fish, head, seabed or mesh:PATH (OBJ or PLY).
    #[arg(long, default_value = "board")]
    pub scene: String,
    /// Where the target is, how it is lit, the rig and the seed.
    #[command(flatten)]
    pub look: LookArgs,
    /// Image size WIDTHxHEIGHT (cameras scaled by width, height cropped); default: the rig's.
    #[arg(long)]
    pub size: Option<String>,
    /// Image texture for the target (PNG) instead of the procedural one.
    #[arg(long)]
    pub texture: Option<PathBuf>,
    /// Depth at which the simulated calibration is fitted (default: --depth-m).
    #[arg(long)]
    pub calib_depth_m: Option<f64>,
    /// No noise (read and shot noise off).
    #[arg(long)]
    pub no_noise: bool,
    /// Output directory (created if needed).
    #[arg(long)]
    pub out: PathBuf,
    /// Output layout: uw (ours), middlebury (calib.txt, im0/im1.png, disp0.pfm, mask0nocc.png)
    /// or both.
    #[arg(long, default_value = "uw", value_parser = ["uw", "middlebury", "both"])]
    pub format: String,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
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
        What::Scene(a) => scene(a),
        What::Sequence(a) => super::sequence::run(a),
    }
}

fn scene(a: SceneArgs) -> anyhow::Result<()> {
    use uw_sim::scene::{parse_size, render_scene, write_scene};
    let (rig, mut spec) = a.look.build(&a.scene)?;
    spec.size = a.size.as_deref().map(parse_size).transpose()?;
    spec.texture = a.texture.clone();
    spec.calib_depth_m = a.calib_depth_m;
    if a.no_noise {
        spec.effects.read_noise = 0.0;
        spec.effects.full_well_e = 0.0;
    }
    let t0 = std::time::Instant::now();
    let r = render_scene(&rig, &spec)?;
    let mut files = Vec::new();
    if a.format != "middlebury" {
        files.extend(write_scene(&r, &a.out)?);
    }
    if a.format != "uw" {
        files.extend(uw_eval::middlebury::write_scene_middlebury(&r, &a.out)?);
    }
    let total = t0.elapsed().as_secs_f64();
    let (w, h) = r.left.dimensions();
    let target = r.mask.pixels().filter(|p| p.0[0] == 255).count() as f64 / (w as f64 * h as f64);
    let (mut dmin, mut dmax, mut vmax) = (f32::INFINITY, f32::NEG_INFINITY, 0f32);
    if let (Some(d), Some(v)) = (&r.disparity, &r.vertical_offset) {
        for (dp, vp) in d.pixels().zip(v.pixels()) {
            if dp.0[0].is_finite() {
                dmin = dmin.min(dp.0[0]);
                dmax = dmax.max(dp.0[0]);
                vmax = vmax.max(vp.0[0].abs());
            }
        }
    }
    if a.json {
        let out = serde_json::json!({
            "out": a.out,
            "scene": spec.scene.name(),
            "image_size": [w, h],
            "pattern": spec.pattern,
            "bubbles": spec.bubbles,
            "bubble_count": r.bubbles.len(),
            "seed": spec.seed,
            "format": a.format,
            "target_fraction": target,
            "disparity_range_px": [dmin, dmax],
            "max_abs_vertical_offset_px": vmax,
            "files": files,
            "render_secs": r.render_secs,
            "truth_secs": r.truth_secs,
            "total_secs": total,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "rendered {} ({}x{}, pattern {:?}, {} bubbles, seed {}) into {}",
            spec.scene.name(),
            w,
            h,
            spec.pattern,
            r.bubbles.len(),
            spec.seed,
            a.out.display()
        );
        println!(
            "target covers {:.1} % of the left image; disparity {dmin:.2}..{dmax:.2} px, |vertical offset| <= {vmax:.3} px",
            100.0 * target
        );
        println!(
            "render {:.2} s, ground truth {:.2} s, total {total:.2} s; {} files",
            r.render_secs,
            r.truth_secs,
            files.len()
        );
    }
    Ok(())
}

fn calib(a: CalibArgs) -> anyhow::Result<()> {
    let rig = uw_core::presets::rig_from_name_or_path(&a.rig)
        .with_context(|| format!("--rig {}", a.rig))?;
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
    let visible: Vec<[usize; 2]> =
        t.views.iter().map(|v| [v.left.visible(), v.right.visible()]).collect();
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
        println!(
            "{full} views show all {n} corners in both cameras; the others show (left, right): {}",
            {
                let partial: Vec<String> = visible
                    .iter()
                    .filter(|v| v[0] < n || v[1] < n)
                    .map(|v| format!("({}, {})", v[0], v[1]))
                    .collect();
                if partial.is_empty() { "-".to_string() } else { partial.join(" ") }
            }
        );
        println!(
            "render {:.2} s, total {:.2} s; truth in {}",
            report.render_secs,
            report.total_secs,
            a.out.join("truth.json").display()
        );
    }
    Ok(())
}

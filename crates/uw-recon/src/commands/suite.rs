//! `uw-recon suite --out DIR`: the paper's experiment matrix on the simulator, for every matcher.
//!
//! # Matrix
//!
//! - **Base**: objects (board, fish, head) × depths 0.4, 0.5, 0.6, 0.7, 0.8 m × projector pattern
//!   (wave grid on / off), no bubbles.
//! - **Bubbles**: the paper's four bubble environments (little / much × near the camera / near the
//!   target, [`BubblePreset`]) at 0.5, 0.6 and 0.7 m with the pattern on, for every object. Their
//!   reference "no bubbles" cases are the base cases at the same depths (the same scene, rendered
//!   once).
//!
//! Each case is rendered once into `DIR/scenes/<case>/` ([`write_scene`] layout); a later run
//! with the same settings finds the folder's `scene.json` identical to the one it would write and
//! reuses it (so a rerun only matches and scores). Every matcher then reconstructs the case with
//! [`uw_pipeline::Pipeline::reconstruct`] (the scene's calibration, one depth range for every case,
//! `--depth-range-m`, default 0.25-1.0 m; no mesh) and is scored against the ground truth with
//! [`uw_eval::score`] (disparity metrics in the rectified left frame within the rectified target
//! mask; shape RMSE after point-to-plane ICP against the ground-truth mesh). The rows are `sgm`
//! and `semi-dense` over the depth range's disparities, and `sgm+mask-ranges`, SGM with
//! per-pixel ranges from both target masks (`ReconstructOptions::mask_ranges`). `+erased`
//! matches on both views restored by the shipped restoration network first (the paper's
//! "erased" images), e.g. `--matchers sgm,sgm+erased,mc-cnn-fast,mc-cnn-fast+erased`; `+unet`
//! takes the target masks from the shipped U-Net instead of the scene's true masks (scored in
//! the true mask all the same), e.g. `ms-cnn-fcn+unet+erased`, the paper's whole system.
//! `<matcher>-raw` is a learned matcher with the decision it had before tuning (no confidence
//! model), for the ablation. `+no-refine` runs without the refine stage (on by default), e.g.
//! `--matchers sgm,sgm+no-refine,sweep,sweep+no-refine`.
//!
//! Timings (`seconds`: the whole reconstruction, without scoring) are comparable only with
//! `--jobs 1` on an otherwise idle machine. `--report-only` rewrites the tables and plots from
//! `summary.json`.
//!
//! # Seeds
//!
//! Evaluation seeds are `10_000 + k`, `k` the case's position in the canonical matrix (objects in
//! the order board, fish, head, seabed; per object the 10 base cases by depth then pattern, then
//! the 12 bubble cases by depth then preset), so a case keeps its seed whatever `--objects`
//! selects. Tests and tuning use small seeds (0..100, e.g. 7); no evaluation seed is below 10 000.
//!
//! # Outputs
//!
//! `results.csv` (one row per case × matcher), `matches/<case>/<matcher>.pfm` (the disparity
//! map each row was scored on) with `matches/<case>/mask_rect.png` (the rectified target mask), `summary.md` (tables: per matcher, pattern on/off,
//! per depth, per bubble condition, per object, worst cases), `summary.json` (the same plus every
//! row), `cases.json` (each case's folder, seed and the disparity search range each matcher
//! used, for `benches/suite_vs_opencv.py`), `matches/<case>/<matcher>_error.png` (the signed
//! error of every reconstructed pixel against the true surface, `uw_eval::error_map`; the
//! fish's at 0.6 m are shown in `summary.md`), and PNG plots: `points_vs_rmse.png` (the paper's
//! scatter), `rmse_bars_per_bubbles.png` and `bad2_bars_per_bubbles.png` (the paper's bubble
//! figure: grouped bars per condition, one per matcher, ±1 s.d. over the cases),
//! `rmse_per_bubbles.png`, `bad2_per_bubbles.png` (the same means as lines),
//! `bad2_vs_depth.png`.

mod report;

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;
use uw_core::Rig;
use uw_eval::{GroundTruth, Scores, load_scene_dir, score};
use uw_pipeline::{Pipeline, ReconstructOptions, Segmenter, StereoInput, TextureRestorer};
use uw_sim::scene::{
    BubblePreset, PatternKind, SceneKind, SceneSpec, parse_size, render_scene, write_scene,
};

/// Arguments of `uw-recon suite`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Output directory (scenes are cached in DIR/scenes and reused by later runs).
    #[arg(long)]
    pub out: PathBuf,
    /// Image size WIDTHxHEIGHT (default 640x480; 320x240 with --quick).
    #[arg(long)]
    pub size: Option<String>,
    /// Matchers, comma-separated: sgm, semi-dense, sgm+mask-ranges (default: these three); also sgm-5, sgm-3, sweep, mc-cnn-fast,
    /// ms-cnn-lin, ms-cnn-fcn (shipped default weights), matcher@model for another shipped
    /// model (ms-cnn-lin@ms-cnn-lin: before the bubble transfer), each with or without +mask-ranges.
    #[arg(long)]
    pub matchers: Option<String>,
    /// Objects, comma-separated: board, fish, head, seabed.
    #[arg(long, default_value = "board,fish,head")]
    pub objects: String,
    /// A tiny matrix for smoke tests: the first object only, 0.5 and 0.7 m with the pattern, and
    /// one bubble case (much-far at 0.6 m).
    #[arg(long)]
    pub quick: bool,
    /// Built-in rig (`housing`, `tank`) or a rig JSON file with a `physical` section.
    #[arg(long, default_value = "housing")]
    pub rig: String,
    /// Sub-pixel samples per side when rendering.
    #[arg(long, default_value_t = 2)]
    pub supersample: u32,
    /// Depth range every matcher searches, metres, MIN:MAX (the same for every case, as a user
    /// with one rig would set it; the head's nose is at 0.28 m in the 0.4 m case).
    #[arg(long, default_value = "0.25:1.0", value_parser = parse_depth_range)]
    pub depth_range_m: (f64, f64),
    /// Cases evaluated in parallel (timings are only comparable with 1).
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
    /// The eraser of `+erased` variants: an ONNX restoration model (default: the shipped
    /// `models/restore`, which removes bubbles and the pattern); loaded once for the whole run.
    #[arg(long)]
    pub erase_model: Option<PathBuf>,
    /// Print the summary as JSON on stdout (progress goes to stderr).
    #[arg(long)]
    pub json: bool,
    /// Only rewrite summary.md, results.csv and the plots from DIR/summary.json of an earlier
    /// run (no rendering or matching).
    #[arg(long)]
    pub report_only: bool,
}

fn parse_depth_range(s: &str) -> Result<(f64, f64), String> {
    let bad = || format!("`{s}`: expected MIN:MAX in metres with 0 < MIN < MAX, e.g. 0.25:1.0");
    let (a, b) = s.split_once(':').ok_or_else(bad)?;
    let (a, b): (f64, f64) =
        (a.trim().parse().map_err(|_| bad())?, b.trim().parse().map_err(|_| bad())?);
    if a.is_finite() && b.is_finite() && a > 0.0 && b > a { Ok((a, b)) } else { Err(bad()) }
}

/// Objects of the canonical matrix, in seed order (append new ones at the end: seeds stay put).
const OBJECTS: [&str; 4] = ["board", "fish", "head", "seabed"];
/// Depths of the base matrix, decimetres (exact tenths via `/ 10.0`).
const BASE_DEPTHS_DM: [u32; 5] = [4, 5, 6, 7, 8];
/// Depths of the bubble matrix, decimetres.
const BUBBLE_DEPTHS_DM: [u32; 3] = [5, 6, 7];
/// The bubble conditions of the paper besides "none".
const BUBBLES: [BubblePreset; 4] = [
    BubblePreset::LittleNear,
    BubblePreset::LittleFar,
    BubblePreset::MuchNear,
    BubblePreset::MuchFar,
];
/// First evaluation seed; see the module docs.
pub const EVAL_SEED_BASE: u64 = 10_000;

/// One scene of the matrix.
#[derive(Debug, Clone, Serialize)]
pub struct Case {
    /// Position in the canonical matrix (the seed is `EVAL_SEED_BASE + index`).
    pub index: usize,
    /// Folder name under `DIR/scenes`.
    pub name: String,
    /// `board`, `fish`, `head` or `seabed`.
    pub object: String,
    /// Target distance, metres.
    pub depth_m: f64,
    /// Projector pattern.
    pub pattern: PatternKind,
    /// Bubble preset.
    pub bubbles: BubblePreset,
    /// Render seed.
    pub seed: u64,
}

/// Name of a pattern as the CLI and the CSV write it.
pub fn pattern_name(p: PatternKind) -> &'static str {
    match p {
        PatternKind::None => "none",
        PatternKind::Wave => "wave",
        PatternKind::Dots => "dots",
    }
}

/// Name of a bubble preset as the CLI and the CSV write it.
pub fn bubbles_name(b: BubblePreset) -> &'static str {
    match b {
        BubblePreset::None => "none",
        BubblePreset::LittleNear => "little-near",
        BubblePreset::LittleFar => "little-far",
        BubblePreset::MuchNear => "much-near",
        BubblePreset::MuchFar => "much-far",
    }
}

/// The full canonical matrix (all objects), in seed order.
pub fn canonical_matrix() -> Vec<Case> {
    let mut out = Vec::new();
    let mut push = |object: &str, dm: u32, pattern: PatternKind, bubbles: BubblePreset| {
        let index = out.len();
        let depth_m = dm as f64 / 10.0;
        out.push(Case {
            index,
            name: format!(
                "{object}_{depth_m:.2}m_{}_{}",
                pattern_name(pattern),
                bubbles_name(bubbles)
            ),
            object: object.to_string(),
            depth_m,
            pattern,
            bubbles,
            seed: EVAL_SEED_BASE + index as u64,
        });
    };
    for o in OBJECTS {
        for dm in BASE_DEPTHS_DM {
            for p in [PatternKind::Wave, PatternKind::None] {
                push(o, dm, p, BubblePreset::None);
            }
        }
        for dm in BUBBLE_DEPTHS_DM {
            for b in BUBBLES {
                push(o, dm, PatternKind::Wave, b);
            }
        }
    }
    out
}

/// The cases to run: the canonical matrix restricted to `objects` (or the quick subset).
pub fn select_cases(objects: &[String], quick: bool) -> Vec<Case> {
    let all = canonical_matrix();
    if quick {
        let o = &objects[0];
        return all
            .into_iter()
            .filter(|c| &c.object == o && c.pattern == PatternKind::Wave)
            .filter(|c| {
                (c.bubbles == BubblePreset::None && (c.depth_m == 0.5 || c.depth_m == 0.7))
                    || (c.bubbles == BubblePreset::MuchFar && c.depth_m == 0.6)
            })
            .collect();
    }
    all.into_iter().filter(|c| objects.contains(&c.object)).collect()
}

/// The matchers of the default rows, in report order.
const DEFAULT_MATCHERS: [&str; 2] = ["sgm", "semi-dense"];

/// A matcher configuration evaluated as its own row.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Variant {
    /// The matcher: a built-in name ([`uw_pipeline::estimate::BUILTIN`] or
    /// [`uw_pipeline::estimate::LEARNED`], with its shipped weights).
    pub matcher: &'static str,
    /// Per-pixel disparity ranges from the target masks ([`ReconstructOptions::mask_ranges`]).
    pub mask_ranges: bool,
    /// Match on "erased" views: both rectified images through the shipped restoration network
    /// first ([`Pipeline::with_eraser`]; the paper's bubble-removed matching).
    pub erased: bool,
    /// Target masks from the shipped U-Net ([`Pipeline::with_segmenter`]) instead of the
    /// scene's true masks (which still define where the case is scored).
    pub unet: bool,
    /// Without the refine stage (`+no-refine`; it is on by default).
    pub no_refine: bool,
}

impl Variant {
    /// `sgm`, `semi-dense`, `sgm+mask-ranges`, ...
    pub fn name(&self) -> String {
        let mut n = self.matcher.to_string();
        if self.mask_ranges {
            n.push_str("+mask-ranges");
        }
        if self.unet {
            n.push_str("+unet");
        }
        if self.erased {
            n.push_str("+erased");
        }
        if self.no_refine {
            n.push_str("+no-refine");
        }
        n
    }

    /// The default rows: every matcher on the depth range's disparities, and SGM with per-pixel
    /// ranges from the target masks (the paper's mask-limited search).
    pub fn all() -> Vec<Variant> {
        let mut v: Vec<Variant> = DEFAULT_MATCHERS
            .iter()
            .map(|&matcher| Variant {
                matcher,
                mask_ranges: false,
                erased: false,
                unet: false,
                no_refine: false,
            })
            .collect();
        v.push(Variant {
            matcher: "sgm",
            mask_ranges: true,
            erased: false,
            unet: false,
            no_refine: false,
        });
        v
    }

    /// Every variant `--matchers` accepts: each matcher with and without mask ranges, on the
    /// views as captured or erased.
    pub fn accepted() -> Vec<Variant> {
        let mut v = Variant::all();
        for matcher in uw_pipeline::estimate::BUILTIN
            .into_iter()
            .chain(uw_pipeline::estimate::LEARNED)
            .chain(uw_pipeline::estimate::LEARNED_WITH_MODEL)
            .chain(uw_pipeline::estimate::LEARNED_RAW)
        {
            for mask_ranges in [false, true] {
                for unet in [false, true] {
                    for erased in [false, true] {
                        for no_refine in [false, true] {
                            let m = Variant { matcher, mask_ranges, erased, unet, no_refine };
                            if !v.contains(&m) {
                                v.push(m);
                            }
                        }
                    }
                }
            }
        }
        v
    }

    /// Parses a comma-separated list of [`Variant::name`]s.
    pub fn parse_list(s: &str) -> Result<Vec<Variant>> {
        let all = Variant::accepted();
        let mut out = Vec::new();
        for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let Some(v) = all.iter().find(|v| v.name() == part) else {
                let names: Vec<String> = all.iter().map(Variant::name).collect();
                bail!(
                    "--matchers: unknown matcher {part:?}; use a comma-separated list of {}",
                    names.join(", ")
                );
            };
            if !out.contains(v) {
                out.push(*v);
            }
        }
        if out.is_empty() {
            bail!("--matchers: empty list; use e.g. sgm,semi-dense");
        }
        Ok(out)
    }

    /// Pipeline options: this variant over `depth_range_m`, with the scene's calibration
    /// (`working_depth_m`); no mesh (the scores do not use it).
    fn options(
        &self,
        depth_range_m: (f64, f64),
        working_depth_m: Option<f64>,
    ) -> ReconstructOptions {
        ReconstructOptions {
            mask_ranges: self.mask_ranges,
            min_depth_m: depth_range_m.0,
            max_depth_m: depth_range_m.1,
            working_depth_m,
            mesh: false,
            poisson: false,
            refine: if self.no_refine { None } else { ReconstructOptions::default().refine },
            ..Default::default()
        }
    }
}

/// One result row: a case scored for one matcher. Metric fields are `None` when the matcher
/// failed on the case (`error` says why).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Row {
    /// Case folder name.
    pub case: String,
    /// Object.
    pub object: String,
    /// Target distance, metres.
    pub depth_m: f64,
    /// `wave` or `none`.
    pub pattern: String,
    /// Bubble preset name.
    pub bubbles: String,
    /// Variant name.
    pub matcher: String,
    /// The scores (all `None` when the matcher failed), flattened into the row's JSON.
    #[serde(flatten)]
    pub scores: Scores,
    /// Render seed of the case.
    pub seed: u64,
    /// Why the matcher failed, if it did.
    pub error: Option<String>,
}

/// Per-case record for `cases.json`.
#[derive(Debug, Clone, Serialize)]
struct CaseRecord {
    #[serde(flatten)]
    case: Case,
    dir: PathBuf,
    reused: bool,
    render_seconds: f64,
    /// Per variant: the disparity search range `[min_disparity, num_disparities]` used.
    disparity_range: Vec<(String, Option<(i32, u32)>)>,
}

/// A finished case: its record and one row per variant.
type CaseOutcome = (CaseRecord, Vec<Row>);

/// Renders `case` into `dir` unless `dir/scene.json` already describes exactly this render.
/// Returns whether the folder was reused.
fn prepare_scene(rig: &Rig, spec: &SceneSpec, dir: &Path) -> Result<bool> {
    let want_spec = serde_json::to_value(spec)?;
    if let Ok(text) = std::fs::read_to_string(dir.join("scene.json"))
        && let Ok(have) = serde_json::from_str::<serde_json::Value>(&text)
        && have["spec"] == want_spec
        && have["rig"] == serde_json::Value::String(rig.name.clone())
        && have["version"] == serde_json::json!(uw_sim::scene::SCENE_VERSION)
        && [
            "left.png",
            "right.png",
            "left_rect.png",
            "right_rect.png",
            "disparity.pfm",
            "mask.png",
            "mask_right.png",
            "mesh.ply",
            "rig.json",
        ]
        .iter()
        .all(|f| dir.join(f).is_file())
    {
        return Ok(true);
    }
    let r = render_scene(rig, spec).with_context(|| format!("rendering {}", dir.display()))?;
    // Write into a temporary folder and rename, so an interrupted run leaves no half scene that a
    // later run could mistake for a complete one.
    let tmp = dir.with_extension("partial");
    let _ = std::fs::remove_dir_all(&tmp);
    write_scene(&r, &tmp)?;
    let _ = std::fs::remove_dir_all(dir);
    std::fs::rename(&tmp, dir)
        .with_context(|| format!("moving {} to {}", tmp.display(), dir.display()))?;
    Ok(false)
}

/// The image networks a variant runs besides its matcher.
#[derive(Clone, Copy)]
struct ImageNets<'a> {
    /// The eraser of `+erased` variants.
    eraser: Option<&'a Arc<dyn TextureRestorer>>,
    /// The U-Net of `+unet` variants.
    segmenter: Option<&'a Arc<dyn Segmenter>>,
}

fn spec_for(case: &Case, size: (u32, u32), supersample: u32) -> Result<SceneSpec> {
    let mut spec = SceneSpec::new(SceneKind::parse(&case.object)?, case.depth_m);
    spec.pattern = case.pattern;
    spec.bubbles = case.bubbles;
    spec.seed = case.seed;
    spec.size = Some(size);
    spec.supersample = supersample;
    Ok(spec)
}

/// Reconstructs and scores one case with one variant; writes the disparity map it was scored on
/// (`match_dir/<variant>.pfm`) and the rectified target mask (`match_dir/mask_rect.png`), so
/// other tools can score the same maps (`benches/suite_vs_opencv.py` checks its metrics on them).
fn evaluate(
    rig: &Rig,
    input: &StereoInput,
    truth: &GroundTruth,
    v: &Variant,
    nets: ImageNets<'_>,
    depth_range_m: (f64, f64),
    match_dir: &Path,
) -> Result<(Scores, Option<(i32, u32)>)> {
    let mut pipeline = Pipeline::new(v.options(depth_range_m, truth.depth_m))
        .with_estimator(uw_pipeline::estimate::by_name(v.matcher)?);
    if let Some(e) = nets.eraser {
        pipeline = pipeline.with_eraser(Arc::clone(e));
    }
    if let Some(s) = nets.segmenter {
        pipeline = pipeline.with_segmenter(Arc::clone(s));
    }
    let recon = pipeline.reconstruct(rig, input, &mut |_, _| {})?;
    let range = Some(recon.disparity_range);
    let scores = score(&recon, truth)?;
    std::fs::create_dir_all(match_dir)
        .with_context(|| format!("creating {}", match_dir.display()))?;
    if let Some(mesh) = &truth.mesh
        && !recon.cloud.is_empty()
    {
        // The file name is report::error_png's, which summary.md links.
        let p = match_dir.join(format!("{}_error.png", v.name()));
        uw_eval::write_error_png(&recon, mesh, &p)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    uw_core::pfm::write_pfm(
        match_dir.join(format!("{}.pfm", v.name())),
        &recon.disparity.disparity,
    )?;
    if let Some(m) = &recon.rectified_mask {
        let p = match_dir.join("mask_rect.png");
        m.save(&p).with_context(|| format!("writing {}", p.display()))?;
    }
    Ok((scores, range))
}

fn row_for(case: &Case, v: &Variant, r: &Result<(Scores, Option<(i32, u32)>)>) -> Row {
    let s = r.as_ref().ok().map(|(s, _)| s);
    Row {
        case: case.name.clone(),
        object: case.object.clone(),
        depth_m: case.depth_m,
        pattern: pattern_name(case.pattern).into(),
        bubbles: bubbles_name(case.bubbles).into(),
        matcher: v.name(),
        scores: s.copied().unwrap_or_default(),
        seed: case.seed,
        error: r.as_ref().err().map(|e| format!("{e:#}")),
    }
}

/// `--report-only`: the outputs again from an earlier run's `summary.json`.
fn report_only(args: &Args) -> Result<()> {
    let path = args.out.join("summary.json");
    let text = std::fs::read_to_string(&path).with_context(|| {
        format!("{}: run `uw-recon suite --out {}` first", path.display(), args.out.display())
    })?;
    let v: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
    let meta: report::Meta = serde_json::from_value(v["meta"].clone())
        .with_context(|| format!("{}: field `meta`", path.display()))?;
    let rows: Vec<Row> = serde_json::from_value(v["rows"].clone())
        .with_context(|| format!("{}: field `rows`", path.display()))?;
    let files = report::write_all(&args.out, &meta, &rows)?;
    if args.json {
        let mut s = report::summary_json(&meta, &rows);
        s["files"] = serde_json::to_value(&files)?;
        println!("{}", serde_json::to_string_pretty(&s)?);
    } else {
        println!("rewrote {} files from {} ({} rows)", files.len(), path.display(), rows.len());
    }
    Ok(())
}

/// Runs the subcommand.
pub fn run(args: Args) -> Result<()> {
    if args.report_only {
        return report_only(&args);
    }
    let t_start = Instant::now();
    let size = match &args.size {
        Some(s) => parse_size(s).with_context(|| format!("--size {s}"))?,
        None if args.quick => (320, 240),
        None => (640, 480),
    };
    let variants = match &args.matchers {
        Some(s) => Variant::parse_list(s)?,
        None => Variant::all(),
    };
    let objects: Vec<String> =
        args.objects.split(',').map(|s| s.trim().to_string()).filter(|s| !s.is_empty()).collect();
    if objects.is_empty() {
        bail!("--objects: empty list; use e.g. board,fish,head");
    }
    for o in &objects {
        if !OBJECTS.contains(&o.as_str()) {
            bail!(
                "--objects: unknown object {o:?}; use a comma-separated list of {}",
                OBJECTS.join(", ")
            );
        }
    }
    if args.jobs == 0 {
        bail!("--jobs 0: need at least 1");
    }
    // The eraser of the +erased variants, loaded once, and how the report names it.
    let eraser: Option<(Arc<dyn TextureRestorer>, String)> = match (
        variants.iter().any(|v| v.erased),
        &args.erase_model,
    ) {
        (false, Some(_)) => bail!(
            "--erase-model is for +erased variants; add one to --matchers (e.g. sgm+erased) or drop it"
        ),
        (false, None) => None,
        (true, model) => {
            let name = model
                .as_ref()
                .map_or("the shipped restoration model (models/restore)".to_string(), |p| {
                    format!("the restoration model {}", p.display())
                });
            let r = super::nets::restorer(model.as_deref(), uw_gpu::Backend::Auto).with_context(
                || match model {
                    Some(p) => format!("--erase-model {}", p.display()),
                    None => format!("{name} (+erased)"),
                },
            )?;
            Some((Arc::new(r), name))
        }
    };
    // The U-Net of the +unet variants, loaded once.
    let segmenter: Option<Arc<dyn Segmenter>> = if variants.iter().any(|v| v.unet) {
        let u = super::nets::unet(None, uw_gpu::Backend::Auto)
            .context("the shipped U-Net (models/unet) for the +unet variants")?;
        Some(Arc::new(u))
    } else {
        None
    };
    let rig = uw_core::presets::rig_from_name_or_path(&args.rig)
        .with_context(|| format!("--rig {}", args.rig))?;
    let cases = select_cases(&objects, args.quick);
    let specs: Vec<SceneSpec> =
        cases.iter().map(|c| spec_for(c, size, args.supersample)).collect::<Result<_>>()?;
    for s in &specs {
        s.validate().context("--size / --supersample")?;
    }
    let scenes = args.out.join("scenes");
    std::fs::create_dir_all(&scenes).with_context(|| format!("creating {}", scenes.display()))?;

    let total_steps = cases.len() * (1 + variants.len());
    eprintln!(
        "suite: {} cases x {} matchers ({}) at {}x{}, {} job(s); scenes in {}",
        cases.len(),
        variants.len(),
        variants.iter().map(Variant::name).collect::<Vec<_>>().join(", "),
        size.0,
        size.1,
        args.jobs,
        scenes.display()
    );
    let next = AtomicUsize::new(0);
    let done_steps = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<CaseOutcome>>> = Mutex::new(vec![None; cases.len()]);
    let first_error: Mutex<Option<anyhow::Error>> = Mutex::new(None);
    let progress = |i: usize, what: &str| {
        let d = done_steps.fetch_add(1, Ordering::SeqCst) + 1;
        let el = t_start.elapsed().as_secs_f64();
        let eta = el / d as f64 * (total_steps - d) as f64;
        eprintln!(
            "[case {}/{}] {} {what} ({:.0} s elapsed, ETA {:.0} s)",
            i + 1,
            cases.len(),
            cases[i].name,
            el,
            eta
        );
    };
    let worker = || {
        loop {
            let i = next.fetch_add(1, Ordering::SeqCst);
            if i >= cases.len() || first_error.lock().expect("lock").is_some() {
                return;
            }
            let case = &cases[i];
            let dir = scenes.join(&case.name);
            let t0 = Instant::now();
            let reused = match prepare_scene(&rig, &specs[i], &dir) {
                Ok(r) => r,
                Err(e) => {
                    first_error.lock().expect("lock").get_or_insert(e);
                    return;
                }
            };
            let render_seconds = t0.elapsed().as_secs_f64();
            progress(i, if reused { "scene reused" } else { "rendered" });
            let loaded = load_scene_dir(&dir).with_context(|| format!("loading {}", dir.display()));
            let (case_rig, input, truth) = match loaded {
                Ok(x) => x,
                Err(e) => {
                    first_error.lock().expect("lock").get_or_insert(e);
                    return;
                }
            };
            let mut rows = Vec::new();
            let mut ranges = Vec::new();
            for v in &variants {
                let r = evaluate(
                    &case_rig,
                    &input,
                    &truth,
                    v,
                    ImageNets {
                        eraser: eraser.as_ref().filter(|_| v.erased).map(|(e, _)| e),
                        segmenter: segmenter.as_ref().filter(|_| v.unet),
                    },
                    args.depth_range_m,
                    &args.out.join("matches").join(&case.name),
                );
                let row = row_for(case, v, &r);
                let what = match (&row.scores.bad_2_percent, &row.error) {
                    (Some(b2), _) => format!(
                        "{}: bad-2 {b2:.2} %, RMSE {} mm, {} points, {:.2} s",
                        v.name(),
                        row.scores.rmse_mm.map_or("-".into(), |r| format!("{r:.2}")),
                        row.scores.points.unwrap_or(0),
                        row.scores.seconds.unwrap_or(f64::NAN)
                    ),
                    (None, e) => format!("{}: FAILED: {}", v.name(), e.as_deref().unwrap_or("?")),
                };
                progress(i, &what);
                ranges.push((v.name(), r.as_ref().ok().and_then(|(_, range)| *range)));
                rows.push(row);
            }
            let rec = CaseRecord {
                case: case.clone(),
                dir: dir.clone(),
                reused,
                render_seconds,
                disparity_range: ranges,
            };
            results.lock().expect("lock")[i] = Some((rec, rows));
        }
    };
    std::thread::scope(|s| {
        for _ in 0..args.jobs.min(cases.len()).max(1) {
            s.spawn(worker);
        }
    });
    if let Some(e) = first_error.into_inner().expect("lock") {
        return Err(e);
    }
    let (records, rows): (Vec<CaseRecord>, Vec<Vec<Row>>) =
        results.into_inner().expect("lock").into_iter().map(|r| r.expect("every case ran")).unzip();
    let rows: Vec<Row> = rows.into_iter().flatten().collect();
    let wall = t_start.elapsed().as_secs_f64();

    let variant_names: Vec<String> = variants.iter().map(Variant::name).collect();
    let meta = report::Meta {
        size,
        rig: rig.name.clone(),
        cases: cases.len(),
        matchers: variant_names.clone(),
        quick: args.quick,
        jobs: args.jobs,
        depth_range_m: args.depth_range_m,
        wall_seconds: wall,
        rendered: records.iter().filter(|r| !r.reused).count(),
        render_seconds: records.iter().map(|r| r.render_seconds).sum(),
        eraser: eraser.as_ref().map(|(_, name)| name.clone()),
        seed_rule: format!(
            "seed = {EVAL_SEED_BASE} + position in the canonical matrix (board, fish, head, seabed; per object 10 base cases by depth then pattern, then 12 bubble cases by depth then preset); tests and tuning use seeds below 100"
        ),
    };
    let files = report::write_all(&args.out, &meta, &rows)?;
    let cases_path = args.out.join("cases.json");
    std::fs::write(
        &cases_path,
        serde_json::to_string_pretty(
            &serde_json::json!({ "size": [size.0, size.1], "cases": records }),
        )? + "\n",
    )
    .with_context(|| format!("writing {}", cases_path.display()))?;

    let summary = report::summary_json(&meta, &rows);
    if args.json {
        let mut s = summary;
        s["files"] = serde_json::to_value(files.iter().chain([&cases_path]).collect::<Vec<_>>())?;
        println!("{}", serde_json::to_string_pretty(&s)?);
    } else {
        println!(
            "suite: {} cases x {} matchers at {}x{} in {:.0} s ({} rendered, {} reused); results in {}",
            cases.len(),
            variants.len(),
            size.0,
            size.1,
            wall,
            meta.rendered,
            cases.len() - meta.rendered,
            args.out.display()
        );
        for m in report::per_group(&rows, |r| r.matcher.clone()) {
            println!(
                "  {:<18} bad-2 {:>6} %  EPE {:>6} px  density {:>6} %  RMSE {:>6} mm  points {:>7}  {:>6} s/case  ({} failed)",
                m.key,
                report::fmt(m.mean.bad_2_percent, 2),
                report::fmt(m.mean.epe_px, 3),
                report::fmt(m.mean.density_percent, 1),
                report::fmt(m.mean.rmse_mm, 2),
                report::fmt(m.mean.points.map(|p| p as f64), 0),
                report::fmt(m.mean.seconds, 2),
                m.failed
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matrix_has_the_papers_cases_and_seeds_that_do_not_depend_on_the_selection() {
        // Properties: the default objects give 3 x (5 depths x 2 patterns + 3 depths x 4 bubble
        // presets) = 66 cases with unique names and unique seeds >= 10000; selecting one object
        // gives that object's cases with the same seeds as in the full run; --quick is 3 cases of
        // the first object (two without bubbles, one with).
        let objs = |s: &[&str]| s.iter().map(|o| o.to_string()).collect::<Vec<_>>();
        let all = select_cases(&objs(&["board", "fish", "head"]), false);
        assert_eq!(all.len(), 66);
        let mut names: Vec<&str> = all.iter().map(|c| c.name.as_str()).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), 66);
        let mut seeds: Vec<u64> = all.iter().map(|c| c.seed).collect();
        seeds.sort();
        seeds.dedup();
        assert_eq!(seeds.len(), 66);
        assert!(seeds[0] >= EVAL_SEED_BASE);
        assert_eq!(all.iter().filter(|c| c.bubbles == BubblePreset::None).count(), 30);
        assert_eq!(
            all.iter()
                .filter(|c| c.bubbles != BubblePreset::None && c.pattern == PatternKind::Wave)
                .count(),
            36
        );
        let fish = select_cases(&objs(&["fish"]), false);
        assert_eq!(fish.len(), 22);
        for c in &fish {
            let same = all.iter().find(|a| a.name == c.name).unwrap();
            assert_eq!(same.seed, c.seed, "{}", c.name);
        }
        let quick = select_cases(&objs(&["head", "board"]), true);
        assert_eq!(quick.len(), 3);
        assert!(quick.iter().all(|c| c.object == "head"));
        assert_eq!(quick.iter().filter(|c| c.bubbles != BubblePreset::None).count(), 1);
        // Depths are exact tenths (no 0.30000000000000004 in folder names or CSV).
        assert!(all.iter().any(|c| c.name == "board_0.70m_none_none"));
    }

    #[test]
    fn matcher_lists_parse_by_name_and_reject_unknown_names() {
        // Property: every accepted variant parses back from its name; duplicates collapse;
        // an unknown name is an error listing the accepted ones.
        for v in Variant::accepted() {
            assert_eq!(Variant::parse_list(&v.name()).unwrap(), vec![v]);
        }
        let v = Variant::parse_list("sgm, sgm+mask-ranges,sgm").unwrap();
        assert_eq!(v.len(), 2);
        let e = Variant::parse_list("mc-cnn-fast+erased,sgm+mask-ranges+erased").unwrap();
        assert!(e[0].erased && !e[0].mask_ranges && e[1].erased && e[1].mask_ranges, "{e:?}");
        // `+no-refine` turns the refine stage off, and only for its own variant.
        let r = Variant::parse_list("sweep+no-refine,sweep").unwrap();
        assert!(r[0].no_refine && r[0].matcher == "sweep" && !r[1].no_refine, "{r:?}");
        assert!(r[0].options((0.3, 1.0), None).refine.is_none());
        assert!(r[1].options((0.3, 1.0), None).refine.is_some());
        let e = Variant::parse_list("sgbm").unwrap_err().to_string();
        assert!(e.contains("semi-dense") && e.contains("sgm+mask-ranges"), "{e}");
        assert!(Variant::parse_list(",").is_err());
    }
}

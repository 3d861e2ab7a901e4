//! The pipeline's flags that `reconstruct`, `process` and `serve` share, and the one
//! [`uw_pipeline::Config`] they make: `--preset`, `--config FILE.toml`, then each flag given
//! (flags override the file, the file overrides the preset; see [`uw_pipeline::config`]).
//! `--print-config` prints what will run and exits.
//!
//! Masks follow the pipeline's one rule: masks that come with the input are used (`--mask-left`
//! / `--mask-right`, a recording's mask frames, masks posted to the server); without them the
//! U-Net runs when its weights are shipped, else the whole image is matched. `--mask unet`
//! always segments, `--mask truth` (or `given`) insists on the input's masks, `--mask none`
//! never masks, and (`reconstruct` only) `--mask PATH.png` is the raw left view's mask. A scene
//! folder's `mask.png` is its ground truth: it is scored against, and used for matching only
//! with `--mask truth`.

use anyhow::{Context, Result, anyhow};
use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use uw_pipeline::image_net::ImageModel;
use uw_pipeline::{CnnRestorer, Config, UnetSegmenter};

/// `--mask`: a source of the config, or (`reconstruct`) a mask file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum MaskArg {
    /// A [`uw_pipeline::MaskSource`] by name.
    Source(String),
    /// A raw left mask PNG.
    Path(PathBuf),
}

/// Parses `--mask` for clap.
pub fn parse_mask(s: &str) -> Result<MaskArg, String> {
    Ok(match s {
        "auto" | "unet" | "truth" | "given" | "none" => MaskArg::Source(s.to_string()),
        p if p.to_ascii_lowercase().ends_with(".png") => MaskArg::Path(PathBuf::from(p)),
        _ => {
            return Err(format!(
                "`{s}`: use auto, unet, truth (the masks given with the input), none or a mask \
                 PNG path (non-zero = target)"
            ));
        }
    })
}

/// What the match stage sees.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MatchOn {
    /// The rectified views as captured.
    Raw,
    /// The rectified views through the restoration network.
    Erased,
}

/// The pipeline's flags (every one optional: what is not given comes from `--config`, then
/// `--preset`, then the defaults).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct PipelineArgs {
    /// Start from a named preset: fast (sgm-3, raw texture), balanced (the defaults) or quality
    /// (erased matching, exact triangulation, Poisson mesh).
    #[arg(long)]
    pub preset: Option<String>,
    /// A TOML file of pipeline settings (`--print-config` writes one with every key); flags
    /// given override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Print the configuration that would run (TOML; JSON with --json) and exit.
    #[arg(long)]
    pub print_config: bool,
    /// Matcher: sgm (8 paths), sgm-5 (OpenCV MODE_SGBM's 5 directions), sgm-3 (MODE_SGBM_3WAY's
    /// 3, fastest), semi-dense, sweep (the exact-refraction plane sweep: NCC along the refracted
    /// rays; needs the rig's physical section), or a learned CNN: mc-cnn-fast, ms-cnn-lin,
    /// ms-cnn-fcn (shipped weights unless --model). Default: sgm.
    #[arg(long)]
    pub matcher: Option<String>,
    /// No sub-pixel refinement after the matcher (the refine stage is on by default).
    #[arg(long)]
    pub no_refine: bool,
    /// Learned matchers: a shipped model's name or the feature network's ONNX file.
    #[arg(long)]
    pub model: Option<String>,
    /// ms-cnn-fcn with a --model file: the similarity head's ONNX file (1x1 convs on
    /// [left; right]).
    #[arg(long, requires = "model")]
    pub head: Option<PathBuf>,
    /// Learned matchers: where the network runs: auto (GPU if a hardware one, else ONNX Runtime,
    /// else the CPU reference), wgpu, ort or cpu.
    #[arg(long)]
    pub backend: Option<String>,
    /// Learned matchers: none (winner-take-all, left-right check) or sgm (SGM on the CNN cost;
    /// the default).
    #[arg(long)]
    pub aggregate: Option<String>,
    /// Depth range searched, metres, MIN:MAX (default 0.3:1.0).
    #[arg(long, value_parser = parse_range)]
    pub depth_range_m: Option<(f64, f64)>,
    /// Working depth whose calibration is used (default: the middle of the depth range; a
    /// scene folder's depth with --scene-dir).
    #[arg(long)]
    pub working_depth_m: Option<f64>,
    /// Triangulate every match exactly through the flat ports, and fail where the rig has no
    /// physical section (by default exact triangulation is used wherever the rig has one, and
    /// the summary reports both models).
    #[arg(long, conflicts_with = "approximate")]
    pub exact: bool,
    /// Triangulate with the central approximation (the paper's model) even where the rig has
    /// its physical section.
    #[arg(long)]
    pub approximate: bool,
    /// Also mesh with screened Poisson (poisson.ply, poisson.glb).
    #[arg(long)]
    pub poisson: bool,
    /// Do not narrow the per-pixel disparity search with the masks.
    #[arg(long)]
    pub no_mask_ranges: bool,
    /// Target masks: auto (the masks given with the input, else the U-Net when shipped, else
    /// none), unet, truth (the masks given with the input; `given` is the same), none, or
    /// (reconstruct) a PNG of the raw left view's mask.
    #[arg(long, value_parser = parse_mask)]
    pub mask: Option<MaskArg>,
    /// The texture of the mesh and the colours of the cloud: recovered (the restoration CNN's
    /// output) or raw (the rectified left image). Default: recovered when the restoration weights
    /// are shipped, else raw.
    #[arg(long)]
    pub texture: Option<String>,
    /// The U-Net's ONNX file (instead of the shipped models/unet/model.onnx).
    #[arg(long)]
    pub unet_model: Option<PathBuf>,
    /// The restoration network's ONNX file (instead of the shipped models/restore/model.onnx).
    #[arg(long)]
    pub restore_model: Option<PathBuf>,
    /// Where the U-Net and the restoration network run: auto, wgpu, ort or cpu.
    #[arg(long)]
    pub net_backend: Option<String>,
    /// What the matcher sees: raw (the rectified views as captured) or erased (both views
    /// through the restoration network first: the paper's matching on erased images).
    #[arg(long, value_enum)]
    pub match_on: Option<MatchOn>,
}

impl PipelineArgs {
    /// The settings the flags give, as `(short key, value, flag)`, in a fixed order.
    fn settings(&self) -> Vec<(&'static str, Value, &'static str)> {
        let mut s: Vec<(&'static str, Value, &'static str)> = Vec::new();
        let mut put = |k: &'static str, v: Option<Value>, flag: &'static str| {
            if let Some(v) = v {
                s.push((k, v, flag));
            }
        };
        put("matcher", self.matcher.as_ref().map(|m| json!(m)), "--matcher");
        put("refine", self.no_refine.then_some(json!(false)), "--no-refine");
        put("model", self.model.as_ref().map(|m| json!(m)), "--model");
        put("head", self.head.as_ref().map(|h| json!(h)), "--head");
        put("backend", self.backend.as_ref().map(|b| json!(b.to_ascii_lowercase())), "--backend");
        put(
            "aggregate",
            self.aggregate.as_ref().map(|a| {
                let a = a.to_ascii_lowercase();
                json!(if a == "wta" { "none".to_string() } else { a })
            }),
            "--aggregate",
        );
        put("depth_range_m", self.depth_range_m.map(|(a, b)| json!([a, b])), "--depth-range-m");
        put("working_depth_m", self.working_depth_m.map(|d| json!(d)), "--working-depth-m");
        put("triangulation", self.exact.then(|| json!("exact")), "--exact");
        put("triangulation", self.approximate.then(|| json!("approximate")), "--approximate");
        put("poisson", self.poisson.then_some(json!(true)), "--poisson");
        put("mask_ranges", self.no_mask_ranges.then_some(json!(false)), "--no-mask-ranges");
        let source = match &self.mask {
            Some(MaskArg::Source(s)) => {
                Some(json!(if s == "truth" { "given" } else { s.as_str() }))
            }
            Some(MaskArg::Path(_)) => Some(json!("given")),
            None => None,
        };
        put("mask", source, "--mask");
        put("texture", self.texture.as_ref().map(|t| json!(t.to_ascii_lowercase())), "--texture");
        put("unet_model", self.unet_model.as_ref().map(|p| json!(p)), "--unet-model");
        put("restore_model", self.restore_model.as_ref().map(|p| json!(p)), "--restore-model");
        put(
            "net_backend",
            self.net_backend.as_ref().map(|b| json!(b.to_ascii_lowercase())),
            "--net-backend",
        );
        put("match_on_erased", self.match_on.map(|m| json!(m == MatchOn::Erased)), "--match-on");
        s
    }

    /// The configuration these flags give: `--preset`, `--config`, then each flag. Errors name
    /// the flag or the file.
    pub fn config(&self) -> Result<Config> {
        let mut c = Config::layered_file(self.preset.as_deref(), self.config.as_deref(), &[])
            .map_err(|e| match &self.config {
                Some(p) => anyhow!(e).context(format!("--config {}", p.display())),
                None => anyhow!(e).context("--preset"),
            })?;
        let settings = self.settings();
        for (key, value, flag) in &settings {
            if let ("backend" | "net_backend", Some(b)) = (*key, value.as_str()) {
                uw_pipeline::estimate::cnn::parse_backend(b).map_err(|e| anyhow!("{flag}: {e}"))?;
            }
            c.set(key, value).map_err(|e| anyhow!("{flag}: {e}"))?;
        }
        c.validate().map_err(|e| {
            // Name the flag that set the offending setting, when a flag did.
            let flag = match e.as_core() {
                Some(uw_core::Error::InvalidParameter { name, .. }) => {
                    settings.iter().find(|(k, _, _)| {
                        uw_pipeline::config::FLAT_KEYS.iter().any(|(s, d)| s == k && d == name)
                    })
                }
                _ => None,
            };
            match flag {
                Some((_, _, f)) => anyhow!("{f}: {e}"),
                None => anyhow!("{e} (from --config or --preset)"),
            }
        })?;
        Ok(c)
    }

    /// The mask file of `--mask PATH.png`, if that is what was given.
    pub fn mask_file(&self) -> Option<&Path> {
        match &self.mask {
            Some(MaskArg::Path(p)) => Some(p),
            _ => None,
        }
    }

    /// Whether the depth range was asked for (by the flag or the config file), rather than
    /// left to a default that the input may supply (Middlebury's calib.txt).
    pub fn depth_range_given(&self) -> Result<bool> {
        if self.depth_range_m.is_some() {
            return Ok(true);
        }
        let Some(p) = &self.config else { return Ok(false) };
        let text =
            std::fs::read_to_string(p).with_context(|| format!("--config {}", p.display()))?;
        let t: toml::Table =
            toml::from_str(&text).with_context(|| format!("--config {}", p.display()))?;
        Ok(t.get("depth").and_then(|d| d.get("range_m")).is_some())
    }

    /// For `--print-config`: prints `config` (TOML, or JSON with `json`) and returns `true`.
    pub fn print(&self, config: &Config, json: bool) -> Result<bool> {
        if !self.print_config {
            return Ok(false);
        }
        let c = config.resolved();
        if json {
            println!("{}", serde_json::to_string_pretty(&c)?);
        } else {
            print!("{}", c.to_toml());
        }
        Ok(true)
    }
}

/// Parses `MIN:MAX` (metres).
pub fn parse_range(s: &str) -> Result<(f64, f64), String> {
    let bad = || format!("`{s}`: expected MIN:MAX in metres, e.g. 0.3:1.0");
    let (a, b) = s.split_once(':').ok_or_else(bad)?;
    let a: f64 = a.trim().parse().map_err(|_| bad())?;
    let b: f64 = b.trim().parse().map_err(|_| bad())?;
    if !(a.is_finite() && b.is_finite() && a > 0.0 && b > a) {
        return Err(format!("`{s}`: need 0 < MIN < MAX"));
    }
    Ok((a, b))
}

/// The U-Net from a file or the shipped weights.
pub fn unet(model: Option<&Path>, backend: uw_gpu::Backend) -> uw_pipeline::Result<UnetSegmenter> {
    UnetSegmenter::new(&ImageModel::from_path(model), backend)
}

/// The restorer from a file or the shipped weights.
pub fn restorer(
    model: Option<&Path>,
    backend: uw_gpu::Backend,
) -> uw_pipeline::Result<CnnRestorer> {
    CnnRestorer::new(&ImageModel::from_path(model), backend)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        p: PipelineArgs,
    }

    fn config_of(args: &[&str]) -> Result<Config> {
        Cli::try_parse_from(std::iter::once("x").chain(args.iter().copied()))?.p.config()
    }

    /// Flags override the preset; each flag lands on its setting.
    #[test]
    fn flags_land_on_their_settings() {
        let c = config_of(&[
            "--preset",
            "fast",
            "--matcher",
            "semi-dense",
            "--depth-range-m",
            "0.4:0.9",
            "--exact",
            "--no-mask-ranges",
            "--mask",
            "truth",
            "--texture",
            "raw",
        ])
        .unwrap();
        let mut want = Config::preset("fast").unwrap();
        want.matcher.name = "semi-dense".into();
        want.depth.range_m = [0.4, 0.9];
        want.triangulation = uw_pipeline::config::Triangulation::Exact;
        want.masks.ranges = false;
        want.masks.source = uw_pipeline::MaskSource::Given;
        want.texture.source = uw_pipeline::config::TextureSource::Raw;
        assert_eq!(c, want);
    }

    /// A flag that only fits the learned matchers is refused with a classical one, naming it.
    #[test]
    fn learned_flags_with_a_classical_matcher_are_refused() {
        let e =
            format!("{:#}", config_of(&["--matcher", "sgm", "--aggregate", "none"]).unwrap_err());
        assert!(e.contains("matcher.aggregate") && e.contains("learned"), "{e}");
        let e = format!("{:#}", config_of(&["--backend", "gpu9"]).unwrap_err());
        assert!(e.contains("--backend") && e.contains("gpu9"), "{e}");
    }

    /// A config file is a layer between the preset and the flags; its errors name the file.
    #[test]
    fn config_file_is_the_middle_layer() {
        let dir = std::env::temp_dir().join(format!("uw-config-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("c.toml");
        std::fs::write(&f, "preset = \"quality\"\n[matcher]\nname = \"sgm-5\"\n").unwrap();
        let fs = f.to_str().unwrap();
        let c = config_of(&["--config", fs, "--matcher", "semi-dense"]).unwrap();
        assert_eq!(c.matcher.name, "semi-dense");
        assert!(c.mesh.poisson && c.erase.enabled, "the file's preset is its base");
        std::fs::write(&f, "[matcher]\nnme = \"sgm\"\n").unwrap();
        let e = format!("{:#}", config_of(&["--config", fs]).unwrap_err());
        assert!(e.contains("c.toml") && e.contains("nme"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}

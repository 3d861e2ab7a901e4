//! [`Config`]: every choice and parameter of a reconstruction in one serde struct, with the
//! defaults in one place. The command line (`reconstruct`, `process`, `serve`), a
//! `--config FILE.toml`, the named presets ([`PRESETS`]), Python's keyword arguments and
//! `uwcore.batch` all produce a `Config` and nothing else; [`Config::build`] makes the
//! [`Pipeline`].
//!
//! # Layers
//!
//! A config is made in layers, each overriding the one before: the defaults
//! ([`Config::default`], the `balanced` preset), a preset ([`Config::preset`]), a TOML file
//! ([`Config::from_toml`]: its `preset = "..."` key picks the layer below it), then single
//! settings by their dotted key ([`Config::set`]: `matcher.name = "sgm"`), which is what
//! command-line flags and Python keyword arguments become ([`FLAT_KEYS`] names the short
//! forms both use).
//!
//! # Masks: one rule everywhere
//!
//! Masks that come with the input are used. [`MaskSource::Auto`], the default, takes them when
//! a pair has them, else runs the U-Net when it is available (shipped weights or
//! `networks.unet_model`), else matches the whole image; `given` insists on masks with the
//! input (an error names the fix when a pair has none), `unet` always segments, `none` never
//! masks. The rule lives in the pipeline ([`crate::Pipeline`]), so every caller gets it.
//!
//! # Example
//!
//! ```
//! use uw_pipeline::config::{Config, MaskSource};
//! let mut c = Config::from_toml("preset = \"fast\"\n[masks]\nsource = \"none\"\n").unwrap();
//! c.set("depth_range_m", &serde_json::json!([0.4, 0.9])).unwrap();
//! assert_eq!(c.matcher.name, "sgm-3");
//! assert_eq!(c.masks.source, MaskSource::None);
//! assert_eq!(c.depth.range_m, [0.4, 0.9]);
//! ```

use std::path::PathBuf;
use std::sync::Arc;

use crate::error::Result;
use serde::{Deserialize, Serialize};
use uw_core::error::Error as CoreError;
use uw_core::stereo::RefineParams;
use uw_core::stereo::sweep::SweepParams;

use crate::estimate::cnn::{Aggregate, CnnConfig, CnnEstimator, SHIPPED, model_source, parse_kind};
use crate::estimate::{self, DisparityEstimator};
use crate::image_net::ImageModel;
use crate::options::{MeshMethod, NeighbourSearch, ReconstructOptions};
use crate::segment::{UNET_SHIPPED, UnetSegmenter};
use crate::texture::{CnnRestorer, RESTORE_SHIPPED, TextureRestorer};
use crate::{Pipeline, Segmenter};

/// Where the target masks of a pair come from (see the module documentation's rule).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MaskSource {
    /// The masks that come with the pair, else the U-Net (when available), else none.
    #[default]
    Auto,
    /// The U-Net on both rectified views, whatever came with the pair.
    Unet,
    /// The masks that come with the pair; a pair without them is an error.
    #[serde(alias = "truth")]
    Given,
    /// No masks: the whole image is matched.
    None,
}

impl MaskSource {
    /// `auto`, `unet`, `given` or `none`.
    pub fn name(self) -> &'static str {
        match self {
            MaskSource::Auto => "auto",
            MaskSource::Unet => "unet",
            MaskSource::Given => "given",
            MaskSource::None => "none",
        }
    }
}

/// The texture of the mesh and the colours of the cloud.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TextureSource {
    /// `recovered` when the restoration network is available (shipped weights or
    /// `networks.restore_model`), else `raw`.
    #[default]
    Auto,
    /// The restoration network's output.
    Recovered,
    /// The rectified left image as captured.
    Raw,
}

impl TextureSource {
    /// `auto`, `recovered` or `raw`.
    pub fn name(self) -> &'static str {
        match self {
            TextureSource::Auto => "auto",
            TextureSource::Recovered => "recovered",
            TextureSource::Raw => "raw",
        }
    }
}

/// Which model triangulates the matches.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Triangulation {
    /// Exact where the rig has its physical section for the images' size, else the
    /// approximation.
    #[default]
    Auto,
    /// The central approximation (the paper's pinhole camera with a longer focal length).
    Approximate,
    /// Exact refractive ray intersection through the flat ports (needs the rig's `physical`
    /// section).
    Exact,
}

impl Triangulation {
    /// `auto`, `approximate` or `exact`.
    pub fn name(self) -> &'static str {
        match self {
            Triangulation::Auto => "auto",
            Triangulation::Approximate => "approximate",
            Triangulation::Exact => "exact",
        }
    }
}

/// Where the networks run: the names of [`uw_gpu::Backend`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NetBackend {
    /// A hardware GPU, else ONNX Runtime, else the CPU reference.
    #[default]
    Auto,
    /// The WGSL kernels on wgpu (Vulkan).
    Wgpu,
    /// ONNX Runtime on the CPU.
    Ort,
    /// The CPU reference.
    Cpu,
}

impl NetBackend {
    /// The backend it names.
    pub fn backend(self) -> uw_gpu::Backend {
        match self {
            NetBackend::Auto => uw_gpu::Backend::Auto,
            NetBackend::Wgpu => uw_gpu::Backend::Wgpu,
            NetBackend::Ort => uw_gpu::Backend::Ort,
            NetBackend::Cpu => uw_gpu::Backend::Cpu,
        }
    }
}

/// The match stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MatcherConfig {
    /// `sgm` (8 paths), `sgm-5`, `sgm-3`, `semi-dense`, `sweep` (the exact-refraction plane
    /// sweep, [`crate::estimate::Sweep`]; needs the rig's physical section), or a learned one: `mc-cnn-fast`,
    /// `ms-cnn-lin`, `ms-cnn-fcn` (optionally `name@shipped-model`).
    pub name: String,
    /// Learned matchers: a shipped model's name or the feature network's ONNX file (default:
    /// the matcher's shipped model).
    pub model: Option<String>,
    /// `ms-cnn-fcn` with a model file: the similarity head's ONNX file.
    pub head: Option<PathBuf>,
    /// Learned matchers: where the network runs.
    pub backend: NetBackend,
    /// Learned matchers: `sgm` (SGM on the CNN cost) or `none` (winner-take-all); default
    /// [`crate::estimate::cnn::default_aggregate`].
    pub aggregate: Option<AggregateName>,
    /// The `sweep` matcher's settings.
    pub sweep: SweepConfig,
}

impl Default for MatcherConfig {
    fn default() -> Self {
        MatcherConfig {
            name: "sgm".into(),
            model: None,
            head: None,
            backend: NetBackend::Auto,
            aggregate: None,
            sweep: SweepConfig::default(),
        }
    }
}

/// The `sweep` matcher's settings ([`SweepParams`]; defaults checked on validation seeds, see
/// `docs/results/2026-12-25-sweep.md`).
///
/// Stored as `f64` although the sweep computes in `f32`: `0.8f32` would print as
/// `0.800000011920929` wherever the config passes through a JSON value (the summary's
/// `config`), and no longer equal the `0.8` that `--print-config` writes. For the same reason
/// the defaults are written out here; a test keeps them equal to [`SweepParams::default`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SweepConfig {
    /// NCC window half-size (5: 11x11).
    pub window_radius: usize,
    /// Spacing of the depth planes in disparity, px.
    pub step_px: f64,
    /// Smallest normalised cross-correlation of a kept match.
    pub min_score: f64,
    /// Smallest standard deviation of a window, grey levels.
    pub min_texture: f64,
    /// Largest left-right disagreement of a kept match, px (0: no check, one view swept).
    pub consistency_px: f64,
}

impl Default for SweepConfig {
    fn default() -> Self {
        SweepConfig {
            window_radius: 5,
            step_px: 1.0,
            min_score: 0.8,
            min_texture: 2.0,
            consistency_px: 1.0,
        }
    }
}

impl SweepConfig {
    /// The sweep's parameters.
    pub fn params(&self) -> SweepParams {
        SweepParams {
            window_radius: self.window_radius,
            step_px: self.step_px as f32,
            min_score: self.min_score as f32,
            min_texture: self.min_texture as f32,
            consistency_px: self.consistency_px as f32,
            ..SweepParams::default()
        }
    }
}

/// The aggregation of a learned matcher's cost volume ([`Aggregate`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AggregateName {
    /// Winner-take-all with a left-right check.
    None,
    /// SGM on the quantised cost.
    Sgm,
}

impl From<AggregateName> for Aggregate {
    fn from(a: AggregateName) -> Self {
        match a {
            AggregateName::None => Aggregate::None,
            AggregateName::Sgm => Aggregate::Sgm,
        }
    }
}

/// The segment stage and the use of masks in the match stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MaskConfig {
    /// Where the masks come from.
    pub source: MaskSource,
    /// Narrow each pixel's disparity search to where the right mask lies on its row.
    pub ranges: bool,
}

impl Default for MaskConfig {
    fn default() -> Self {
        MaskConfig { source: MaskSource::Auto, ranges: true }
    }
}

/// The U-Net and the restoration network (the segment, erase and texture stages).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NetworksConfig {
    /// Where both networks run.
    pub backend: NetBackend,
    /// The U-Net's ONNX file (default: the shipped `models/unet/model.onnx`).
    pub unet_model: Option<PathBuf>,
    /// The restoration network's ONNX file (default: the shipped `models/restore/model.onnx`).
    pub restore_model: Option<PathBuf>,
}

/// The texture stage.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TextureConfig {
    /// Recovered or raw texture.
    pub source: TextureSource,
}

/// The erase stage (the paper's matching on "erased" images).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EraseConfig {
    /// Match on both views restored by the restoration network.
    pub enabled: bool,
}

/// The depths searched.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DepthConfig {
    /// `[min, max]` depth searched, metres (z along the rectified left axis).
    pub range_m: [f64; 2],
    /// Depth whose calibration is used (default: the middle of the range; a scene folder's
    /// depth for `reconstruct --scene-dir`).
    pub working_m: Option<f64>,
    /// Extra disparities searched on each side of the range, pixels.
    pub margin_px: f64,
}

impl Default for DepthConfig {
    fn default() -> Self {
        let o = ReconstructOptions::default();
        DepthConfig {
            range_m: [o.min_depth_m, o.max_depth_m],
            working_m: o.working_depth_m,
            margin_px: o.disparity_margin_px,
        }
    }
}

/// Which neighbours the outliers and normals stages use ([`NeighbourSearch`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Neighbours {
    /// The image window in the disparity grid.
    #[default]
    Organised,
    /// The k nearest neighbours by k-d tree.
    KdTree,
}

/// The cloud stages: confidence threshold, outliers and normals.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CloudConfig {
    /// Pixels with a matcher confidence below this are not triangulated.
    pub min_confidence: f32,
    /// Statistical outlier removal: neighbours per point (0 disables the stage).
    pub outlier_k: usize,
    /// Kept when the mean neighbour distance is at most `mean + outlier_std_ratio · std`.
    pub outlier_std_ratio: f64,
    /// Neighbour search of the outliers and normals stages.
    pub neighbours: Neighbours,
    /// Window radius of the organised normals, pixels.
    pub normals_window_radius_px: usize,
    /// Neighbours of the k-d tree normals.
    pub normals_k: usize,
    /// Organised normals: the largest range change to a neighbour, as a fraction of the range.
    pub normals_max_depth_change: f64,
}

impl Default for CloudConfig {
    fn default() -> Self {
        let o = ReconstructOptions::default();
        CloudConfig {
            min_confidence: o.min_confidence,
            outlier_k: o.outlier_k,
            outlier_std_ratio: o.outlier_std_ratio,
            neighbours: Neighbours::Organised,
            normals_window_radius_px: o.normals_window_radius_px,
            normals_k: o.normals_k,
            normals_max_depth_change: o.normals_max_depth_change,
        }
    }
}

/// Triangulation of the 2.5-D mesh ([`MeshMethod`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MeshKind {
    /// Two triangles per 2x2 quad of valid pixels.
    #[default]
    Grid,
    /// The Delaunay triangulation of the valid pixels (bridges small holes).
    Delaunay,
}

/// The mesh stages.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MeshConfig {
    /// Build the 2.5-D mesh.
    pub enabled: bool,
    /// Its triangulation.
    pub method: MeshKind,
    /// Also run screened Poisson on the cleaned, oriented cloud.
    pub poisson: bool,
}

impl Default for MeshConfig {
    fn default() -> Self {
        MeshConfig { enabled: true, method: MeshKind::Grid, poisson: false }
    }
}

/// The refine stage ([`uw_core::stereo::refine`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RefineConfig {
    /// Refine every matcher's disparities on the images.
    pub enabled: bool,
    /// Window half-size (6: 13x13).
    pub radius: usize,
    /// Gauss-Newton iterations.
    pub iterations: usize,
    /// Largest move from the matcher's disparity, px (a pixel that would move farther is left
    /// alone).
    pub max_shift_px: f32,
    /// Largest RMS residual of a window's disparity plane, px (above: a depth edge; left alone).
    pub max_plane_residual_px: f32,
    /// Smallest standard deviation of a window, grey levels (below: too little texture; left
    /// alone).
    pub min_contrast: f32,
    /// Follow the curvature of the disparity field inside a window, not only its slope.
    pub curvature: bool,
}

impl Default for RefineConfig {
    fn default() -> Self {
        let p = RefineParams::default();
        RefineConfig {
            enabled: true,
            radius: p.radius,
            iterations: p.iterations,
            max_shift_px: p.max_shift_px,
            max_plane_residual_px: p.max_plane_residual_px,
            min_contrast: p.min_contrast,
            curvature: p.curvature,
        }
    }
}

impl RefineConfig {
    /// The stage's parameters, `None` when disabled.
    pub fn params(&self) -> Option<RefineParams> {
        self.enabled.then(|| RefineParams {
            radius: self.radius,
            iterations: self.iterations,
            max_shift_px: self.max_shift_px,
            max_plane_residual_px: self.max_plane_residual_px,
            min_contrast: self.min_contrast,
            curvature: self.curvature,
            ..RefineParams::default()
        })
    }
}

/// Every choice and parameter of a reconstruction (see the module documentation).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// The preset this config started from (`None`: the defaults, which are `balanced`).
    pub preset: Option<String>,
    /// The match stage.
    pub matcher: MatcherConfig,
    /// The refine stage after it.
    pub refine: RefineConfig,
    /// Masks: their source and the per-pixel disparity windows.
    pub masks: MaskConfig,
    /// The erase stage.
    pub erase: EraseConfig,
    /// The texture stage.
    pub texture: TextureConfig,
    /// The U-Net and the restoration network.
    pub networks: NetworksConfig,
    /// The depths searched.
    pub depth: DepthConfig,
    /// The triangulation model.
    pub triangulation: Triangulation,
    /// Confidence threshold, outliers, normals.
    pub cloud: CloudConfig,
    /// The meshes.
    pub mesh: MeshConfig,
}

/// The named presets, from fastest to most thorough, with what each is for.
pub const PRESETS: [(&str, &str); 3] = [
    (
        "fast",
        "video rate: sgm-3 (OpenCV's 3-way SGM), the captured texture, no erase; masks as the \
         defaults",
    ),
    ("balanced", "the defaults: 8-path SGM, masks by the rule, the recovered texture"),
    (
        "quality",
        "the balanced stages plus matching on erased views, exact refractive triangulation and a \
         screened Poisson mesh",
    ),
];

/// Short keys that command-line flags and Python keyword arguments share, and the dotted key
/// each sets ([`Config::set`]).
pub const FLAT_KEYS: [(&str, &str); 18] = [
    ("matcher", "matcher.name"),
    ("refine", "refine.enabled"),
    ("model", "matcher.model"),
    ("head", "matcher.head"),
    ("backend", "matcher.backend"),
    ("aggregate", "matcher.aggregate"),
    ("mask", "masks.source"),
    ("mask_ranges", "masks.ranges"),
    ("match_on_erased", "erase.enabled"),
    ("texture", "texture.source"),
    ("net_backend", "networks.backend"),
    ("unet_model", "networks.unet_model"),
    ("restore_model", "networks.restore_model"),
    ("depth_range_m", "depth.range_m"),
    ("working_depth_m", "depth.working_m"),
    ("triangulation", "triangulation"),
    ("mesh", "mesh.enabled"),
    ("poisson", "mesh.poisson"),
];

impl Config {
    /// The preset called `name` ([`PRESETS`]); the error lists them.
    pub fn preset(name: &str) -> Result<Config> {
        let mut c = Config { preset: Some(name.to_string()), ..Config::default() };
        match name {
            "balanced" => {}
            "fast" => {
                c.matcher.name = "sgm-3".into();
                c.texture.source = TextureSource::Raw;
            }
            "quality" => {
                c.erase.enabled = true;
                c.triangulation = Triangulation::Exact;
                c.mesh.poisson = true;
            }
            _ => {
                let names: Vec<&str> = PRESETS.iter().map(|p| p.0).collect();
                return Err(CoreError::invalid(
                    "preset",
                    format!("unknown preset {name:?}; use one of {}", names.join(", ")),
                )
                .into());
            }
        }
        Ok(c)
    }

    /// A config from TOML text: the preset its `preset` key names (the defaults without one),
    /// overridden by the file's settings. Unknown keys and wrong types are errors that name them.
    pub fn from_toml(text: &str) -> Result<Config> {
        Config::layered(None, Some(text), &[])
    }

    /// [`Self::from_toml`] of a file; errors name the file.
    pub fn load(path: &std::path::Path) -> Result<Config> {
        Config::layered_file(None, Some(path), &[])
    }

    /// The layers in order (module documentation): `preset` (`None`: the defaults; a file's own
    /// `preset` key must agree with it), the TOML text `file`, then each `(key, value)` of
    /// `settings` ([`Self::set`]). What the command line and Python both call.
    pub fn layered(
        preset: Option<&str>,
        file: Option<&str>,
        settings: &[(&str, serde_json::Value)],
    ) -> Result<Config> {
        let file_value =
            match file {
                Some(text) => {
                    let table: toml::Table = toml::from_str(text)
                        .map_err(|e| CoreError::invalid("config", e.to_string()))?;
                    Some(serde_json::to_value(&table).map_err(|e| {
                        CoreError::invalid("config", format!("not representable: {e}"))
                    })?)
                }
                None => None,
            };
        let file_preset = match file_value.as_ref().and_then(|v| v.get("preset")) {
            None => None,
            Some(serde_json::Value::String(p)) => Some(p.as_str()),
            Some(v) => {
                return Err(CoreError::invalid(
                    "config",
                    format!("preset = {v}: give a preset's name"),
                )
                .into());
            }
        };
        let base = match (preset, file_preset) {
            (Some(a), Some(b)) if a != b => {
                return Err(CoreError::invalid(
                    "preset",
                    format!(
                        "{a:?} was asked for but the config file says preset = {b:?}; give one"
                    ),
                )
                .into());
            }
            (Some(p), _) | (None, Some(p)) => Config::preset(p)?,
            (None, None) => Config::default(),
        };
        let mut c = match file_value {
            Some(v) => base.merged(v)?,
            None => base,
        };
        for (k, v) in settings {
            c.set(k, v)?;
        }
        Ok(c)
    }

    /// [`Self::layered`] with the TOML read from `file`; errors about the file name it.
    pub fn layered_file(
        preset: Option<&str>,
        file: Option<&std::path::Path>,
        settings: &[(&str, serde_json::Value)],
    ) -> Result<Config> {
        let text = match file {
            Some(p) => Some(
                std::fs::read_to_string(p)
                    .map_err(|source| CoreError::Io { path: p.to_path_buf(), source })?,
            ),
            None => None,
        };
        // The file's own errors name the file; the settings' errors name the setting.
        let from_file = Config::layered(preset, text.as_deref(), &[]).map_err(|e| match file {
            Some(p) => CoreError::Format {
                path: p.to_path_buf(),
                reason: format!("{e}; `uw-recon reconstruct --print-config` lists every key"),
            }
            .into(),
            None => e,
        })?;
        let mut c = from_file;
        for (k, v) in settings {
            c.set(k, v)?;
        }
        Ok(c)
    }

    /// This config with `overrides` (a JSON object in the config's shape) laid over it.
    pub fn merged(&self, overrides: serde_json::Value) -> Result<Config> {
        let base = serde_json::to_value(self).expect("a Config serialises");
        let mut all = base.clone();
        merge_json(&mut all, overrides.clone());
        serde_json::from_value(all).map_err(|e| {
            // serde's message names the value, not where it is: find the first setting that
            // fails on its own and name it.
            let mut leaves = Vec::new();
            leaf_paths(&overrides, &mut Vec::new(), &mut leaves);
            let at = leaves.into_iter().find(|(_, one)| {
                let mut b = base.clone();
                merge_json(&mut b, one.clone());
                serde_json::from_value::<Config>(b).is_err()
            });
            match at {
                Some((path, _)) => crate::Error::invalid(path, e.to_string()),
                None => crate::Error::invalid("config", e.to_string()),
            }
        })
    }

    /// Sets one setting by its dotted key (`matcher.name`, `depth.range_m`) or a short key of
    /// [`FLAT_KEYS`] (`matcher`, `depth_range_m`, ...); `value` is JSON of the setting's type
    /// (`null` clears an optional one). The error names the key and what it takes.
    pub fn set(&mut self, key: &str, value: &serde_json::Value) -> Result<()> {
        let dotted = FLAT_KEYS.iter().find(|(k, _)| *k == key).map_or(key, |(_, d)| *d);
        let path: Vec<&str> = dotted.split('.').collect();
        let mut root = serde_json::to_value(&*self).expect("a Config serialises");
        {
            let mut slot = &mut root;
            for (i, p) in path.iter().enumerate() {
                let obj = slot.as_object_mut().filter(|o| o.contains_key(*p)).ok_or_else(|| {
                    CoreError::invalid(
                        "config",
                        format!(
                            "unknown setting {key:?} (at {:?}); see `uw-recon reconstruct \
                             --print-config` for every key",
                            path[..=i].join(".")
                        ),
                    )
                })?;
                slot = obj.get_mut(*p).expect("checked");
            }
            *slot = value.clone();
        }
        *self = serde_json::from_value(root)
            .map_err(|e| CoreError::invalid(dotted, format!("{value}: {e}")))?;
        Ok(())
    }

    /// The config as TOML (every key that is set, the format `--config` reads), after a comment
    /// line saying what it is.
    pub fn to_toml(&self) -> String {
        let body = toml::to_string(self).expect("a Config is TOML");
        format!(
            "# uw pipeline configuration (uw_pipeline::Config): read by --config FILE.toml; \
             unset optional keys are left out\n{body}"
        )
    }

    /// The texture source this build resolves `auto` to.
    pub fn texture_source(&self) -> TextureSource {
        match self.texture.source {
            TextureSource::Auto if RESTORE_SHIPPED || self.networks.restore_model.is_some() => {
                TextureSource::Recovered
            }
            TextureSource::Auto => TextureSource::Raw,
            t => t,
        }
    }

    /// Whether the pipeline gets a segment stage: `unet`, or `auto` with the U-Net available.
    pub fn segments(&self) -> bool {
        match self.masks.source {
            MaskSource::Unet => true,
            MaskSource::Auto => UNET_SHIPPED || self.networks.unet_model.is_some(),
            MaskSource::Given | MaskSource::None => false,
        }
    }

    /// This config with what this build decides at build time made explicit (`texture.source`
    /// resolved): what [`Self::build`] will run, for `--print-config`.
    pub fn resolved(&self) -> Config {
        let mut c = self.clone();
        c.texture.source = self.texture_source();
        c
    }

    /// The geometric stages' options ([`ReconstructOptions`]) this config gives.
    pub fn options(&self) -> ReconstructOptions {
        let d = ReconstructOptions::default();
        ReconstructOptions {
            working_depth_m: self.depth.working_m,
            min_depth_m: self.depth.range_m[0],
            max_depth_m: self.depth.range_m[1],
            masks: self.masks.source,
            mask_ranges: self.masks.ranges,
            triangulation: self.triangulation,
            refine: self.refine.params(),
            mesh: self.mesh.enabled,
            poisson: self.mesh.poisson,
            disparity_margin_px: self.depth.margin_px,
            min_confidence: self.cloud.min_confidence,
            outlier_k: self.cloud.outlier_k,
            outlier_std_ratio: self.cloud.outlier_std_ratio,
            normals_k: self.cloud.normals_k,
            normals_window_radius_px: self.cloud.normals_window_radius_px,
            neighbours: match self.cloud.neighbours {
                Neighbours::Organised => NeighbourSearch::Organised,
                Neighbours::KdTree => NeighbourSearch::KdTree,
            },
            normals_max_depth_change: self.cloud.normals_max_depth_change,
            mesh_method: match self.mesh.method {
                MeshKind::Grid => MeshMethod::Grid,
                MeshKind::Delaunay => MeshMethod::Delaunay,
            },
            ..d
        }
    }

    /// Checks what can be checked without loading anything: the geometric options, and
    /// settings that only make sense together. Errors name the setting and the fix.
    pub fn validate(&self) -> Result<()> {
        self.options().validate()?;
        estimate::check_name(&self.matcher.name).map_err(|e| renamed("matcher.name", e))?;
        let learned = parse_kind(&self.matcher.name).is_ok() || self.matcher.name.contains('@');
        if !learned {
            for (key, given) in [
                ("matcher.model", self.matcher.model.is_some()),
                ("matcher.head", self.matcher.head.is_some()),
                ("matcher.aggregate", self.matcher.aggregate.is_some()),
                ("matcher.backend", self.matcher.backend != NetBackend::Auto),
            ] {
                if given {
                    return Err(CoreError::invalid(
                        key,
                        format!(
                            "is for the learned matchers ({}); matcher {:?} takes none",
                            estimate::LEARNED.join(", "),
                            self.matcher.name
                        ),
                    )
                    .into());
                }
            }
        }
        if self.matcher.sweep != SweepConfig::default()
            && !self.matcher.name.eq_ignore_ascii_case("sweep")
        {
            return Err(CoreError::invalid(
                "matcher.sweep",
                format!("is for the sweep matcher; matcher {:?} takes none", self.matcher.name),
            )
            .into());
        }
        self.matcher.sweep.params().validate().map_err(|e| prefixed("matcher", e.into()))?;
        if self.matcher.head.is_some() && self.matcher.model.is_none() {
            return Err(CoreError::invalid(
                "matcher.head",
                "a head file goes with a features file; give matcher.model (the features ONNX) too",
            )
            .into());
        }
        if self.networks.unet_model.is_some() && !self.segments() {
            return Err(CoreError::invalid(
                "networks.unet_model",
                format!(
                    "is for masks from the U-Net (masks.source = unet or auto), but masks.source = \
                     {}; drop it or ask for the U-Net's masks",
                    self.masks.source.name()
                ),
            )
            .into());
        }
        if self.networks.restore_model.is_some()
            && self.texture_source() == TextureSource::Raw
            && !self.erase.enabled
        {
            return Err(CoreError::invalid(
                "networks.restore_model",
                "is for texture.source = recovered or erase.enabled = true; drop it or ask for one \
                 of them",
            )
            .into());
        }
        Ok(())
    }

    /// The pipeline this config describes: the estimator, the segmenter, the restorer and the
    /// eraser loaded (one restoration network serves both stages), the geometric options set.
    /// A missing model or an unavailable backend fails here, before any pair is read; the error
    /// names the setting.
    pub fn build(&self) -> Result<Pipeline> {
        self.validate()?;
        let estimator = self.estimator().map_err(|e| prefixed("matcher", e))?;
        let mut pipeline = Pipeline::new(self.options()).with_estimator(estimator);
        let backend = self.networks.backend.backend();
        if self.segments() {
            let model = ImageModel::from_path(self.networks.unet_model.as_deref());
            let seg: Arc<dyn Segmenter> = Arc::new(
                UnetSegmenter::new(&model, backend)
                    .map_err(|e| prefixed("masks.source unet", e))?,
            );
            pipeline = pipeline.with_segmenter(seg);
        }
        let wants_restorer =
            self.texture_source() == TextureSource::Recovered || self.erase.enabled;
        if wants_restorer {
            let model = ImageModel::from_path(self.networks.restore_model.as_deref());
            let what =
                if self.erase.enabled { "erase.enabled" } else { "texture.source recovered" };
            let r: Arc<dyn TextureRestorer> =
                Arc::new(CnnRestorer::new(&model, backend).map_err(|e| prefixed(what, e))?);
            if self.texture_source() == TextureSource::Recovered {
                pipeline = pipeline.with_restorer(Arc::clone(&r));
            }
            if self.erase.enabled {
                pipeline = pipeline.with_eraser(r);
            }
        }
        pipeline.config = Some(Arc::new(self.resolved()));
        Ok(pipeline)
    }

    /// The match stage's estimator.
    fn estimator(&self) -> Result<Arc<dyn DisparityEstimator>> {
        let m = &self.matcher;
        // `learned@shipped-model` is the same as `learned` with `model = shipped-model`.
        let (base, at_model) = match m.name.split_once('@') {
            Some((b, model)) => (b, Some(model)),
            None => (m.name.as_str(), None),
        };
        if base.eq_ignore_ascii_case("sweep") {
            return Ok(Arc::new(estimate::Sweep {
                params: m.sweep.params(),
                ..Default::default()
            }));
        }
        let Ok(kind) = parse_kind(base) else {
            return estimate::by_name(&m.name);
        };
        let model = match (at_model, &m.model) {
            (Some(_), Some(_)) => {
                return Err(CoreError::invalid(
                    "model",
                    format!("{:?} names its model after @; drop matcher.model", m.name),
                )
                .into());
            }
            (Some(a), None) => {
                if !SHIPPED.iter().any(|(n, _)| *n == a) {
                    let names: Vec<&str> = SHIPPED.iter().map(|(n, _)| *n).collect();
                    return Err(CoreError::invalid(
                        "name",
                        format!(
                            "{:?}: no shipped model {a:?}; after @ give one of {}",
                            m.name,
                            names.join(", ")
                        ),
                    )
                    .into());
                }
                Some(a.to_string())
            }
            (None, m) => m.clone(),
        };
        let mut cfg = CnnConfig::new(kind);
        let head = m.head.as_ref().map(|h| h.to_string_lossy().into_owned());
        cfg.model = model_source(model.as_deref(), head.as_deref());
        cfg.backend = m.backend.backend();
        if let Some(a) = m.aggregate {
            cfg.aggregate = a.into();
        }
        Ok(Arc::new(CnnEstimator::new(&cfg)?))
    }
}

/// `e` with the parameter it names replaced by `name`.
fn renamed(name: &str, e: crate::Error) -> crate::Error {
    match e {
        crate::Error::Core(CoreError::InvalidParameter { reason, .. }) => {
            crate::Error::invalid(name, reason)
        }
        other => other,
    }
}

/// `e` with the parameter it names prefixed by `what` (the setting that loaded it).
fn prefixed(what: &str, e: crate::Error) -> crate::Error {
    match e {
        crate::Error::Core(CoreError::InvalidParameter { name, reason }) => {
            crate::Error::invalid(format!("{what}: {name}"), reason)
        }
        other => other,
    }
}

/// Every leaf of `v` (a value that is not an object) as `(dotted path, an object holding only
/// that leaf at that path)`.
fn leaf_paths(
    v: &serde_json::Value,
    at: &mut Vec<String>,
    out: &mut Vec<(String, serde_json::Value)>,
) {
    match v {
        serde_json::Value::Object(o) if !o.is_empty() => {
            for (k, x) in o {
                at.push(k.clone());
                leaf_paths(x, at, out);
                at.pop();
            }
        }
        leaf => {
            let mut one = leaf.clone();
            for k in at.iter().rev() {
                one = serde_json::json!({ k.as_str(): one });
            }
            out.push((at.join("."), one));
        }
    }
}

/// Lays `over` onto `base`: objects merge key by key, anything else replaces.
fn merge_json(base: &mut serde_json::Value, over: serde_json::Value) {
    match (base, over) {
        (serde_json::Value::Object(b), serde_json::Value::Object(o)) => {
            for (k, v) in o {
                match b.get_mut(&k) {
                    Some(slot) => merge_json(slot, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (slot, v) => *slot = v,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The defaults are the `balanced` preset, and they give the pipeline's own defaults.
    #[test]
    fn defaults_are_balanced_and_match_the_options_defaults() {
        let mut b = Config::preset("balanced").unwrap();
        b.preset = None;
        assert_eq!(b, Config::default());
        assert_eq!(Config::default().options(), ReconstructOptions::default());
    }

    /// The sweep's settings reach its estimator; they are refused for another matcher and
    /// out of range, naming the setting.
    #[test]
    fn the_sweep_settings_reach_the_sweep_and_only_it() {
        let mut c = Config::default();
        c.set("matcher", &serde_json::json!("sweep")).unwrap();
        c.set("matcher.sweep.min_score", &serde_json::json!(0.9)).unwrap();
        assert_eq!(SweepConfig::default().params(), SweepParams::default());
        // The summary's config passes through a JSON value: the settings read back unchanged.
        let v = serde_json::to_value(&c).unwrap();
        assert_eq!(serde_json::from_value::<Config>(v).unwrap(), c);
        assert_eq!(
            serde_json::to_value(SweepConfig::default()).unwrap()["min_score"],
            serde_json::json!(0.8)
        );
        let e = c.estimator().unwrap();
        assert_eq!(e.name(), "sweep");
        assert!(format!("{e:?}").contains("min_score: 0.9"), "{e:?}");
        c.validate().unwrap();
        c.matcher.sweep.min_score = 3.0;
        let err = c.validate().unwrap_err().to_string();
        assert!(err.contains("sweep.min_score"), "{err}");
        c.matcher.sweep.min_score = 0.9;
        c.matcher.name = "sgm".into();
        let err = c.validate().unwrap_err().to_string();
        assert!(err.contains("matcher.sweep") && err.contains("sgm"), "{err}");
    }

    /// Property: every config survives TOML and back unchanged (what `--print-config` writes
    /// is what `--config` reads), for each preset and for one with every optional set.
    #[test]
    fn toml_round_trip_is_lossless() {
        let mut full = Config::preset("quality").unwrap();
        full.matcher = MatcherConfig {
            name: "ms-cnn-fcn".into(),
            model: Some("f.onnx".into()),
            head: Some("h.onnx".into()),
            backend: NetBackend::Ort,
            aggregate: Some(AggregateName::None),
            sweep: SweepConfig::default(),
        };
        full.networks.unet_model = Some("u.onnx".into());
        full.depth.working_m = Some(0.65);
        let mut sweep = Config::default();
        sweep.matcher.name = "sweep".into();
        sweep.matcher.sweep.consistency_px = 0.5;
        full.cloud.min_confidence = 0.25;
        for c in PRESETS.iter().map(|p| Config::preset(p.0).unwrap()).chain([full, sweep]) {
            let text = c.to_toml();
            assert_eq!(Config::from_toml(&text).unwrap(), c, "{text}");
        }
    }

    /// A file's preset is the layer under its settings; unknown keys, wrong types and unknown
    /// names are errors that name them.
    #[test]
    fn files_layer_over_their_preset_and_refuse_unknown_keys() {
        let c =
            Config::from_toml("preset = \"fast\"\n[texture]\nsource = \"recovered\"\n").unwrap();
        assert_eq!(c.matcher.name, "sgm-3");
        assert_eq!(c.texture.source, TextureSource::Recovered);
        let e = Config::from_toml("[masks]\nsauce = \"unet\"\n").unwrap_err().to_string();
        assert!(e.contains("masks.sauce") && e.contains("unknown field"), "{e}");
        let e = Config::from_toml("[depth]\nrange_m = \"near\"\n").unwrap_err().to_string();
        assert!(e.contains("depth.range_m") && e.contains("near"), "{e}");
        let e = Config::from_toml("preset = \"turbo\"\n").unwrap_err().to_string();
        assert!(e.contains("fast, balanced, quality"), "{e}");
        let e = Config::from_toml("[masks]\nsource = \"magic\"\n").unwrap_err().to_string();
        assert!(e.contains("magic") && e.contains("unet"), "{e}");
        // `truth`, the older name of `given`, still reads.
        let c = Config::from_toml("[masks]\nsource = \"truth\"\n").unwrap();
        assert_eq!(c.masks.source, MaskSource::Given);
    }

    /// `set` takes dotted and short keys, `null` clears, and a bad key or value is named.
    #[test]
    fn set_by_dotted_or_short_key() {
        let mut c = Config::default();
        c.set("matcher", &serde_json::json!("semi-dense")).unwrap();
        c.set("depth.working_m", &serde_json::json!(0.7)).unwrap();
        c.set("triangulation", &serde_json::json!("exact")).unwrap();
        assert_eq!(c.matcher.name, "semi-dense");
        assert_eq!(c.depth.working_m, Some(0.7));
        assert_eq!(c.triangulation, Triangulation::Exact);
        c.set("working_depth_m", &serde_json::Value::Null).unwrap();
        assert_eq!(c.depth.working_m, None);
        let e = c.set("matcher.colour", &serde_json::json!(1)).unwrap_err().to_string();
        assert!(e.contains("matcher.colour"), "{e}");
        let e = c.set("mesh", &serde_json::json!("yes")).unwrap_err().to_string();
        assert!(e.contains("mesh.enabled"), "{e}");
        // Every short key names a real setting.
        let d = Config::default();
        for (short, _) in FLAT_KEYS {
            let v = {
                let mut probe = serde_json::to_value(&d).unwrap();
                let dotted = FLAT_KEYS.iter().find(|(k, _)| *k == short).unwrap().1;
                for p in dotted.split('.') {
                    probe = probe[p].clone();
                }
                probe
            };
            let mut c = d.clone();
            c.set(short, &v).unwrap_or_else(|e| panic!("{short}: {e}"));
            assert_eq!(c, d, "{short}");
        }
    }

    /// Settings that only make sense together are refused before anything loads.
    #[test]
    fn inconsistent_settings_are_refused() {
        let mut c = Config::default();
        c.matcher.model = Some("x.onnx".into());
        assert!(c.validate().unwrap_err().to_string().contains("matcher.model"));
        let mut c = Config::default();
        c.masks.source = MaskSource::None;
        c.networks.unet_model = Some("u.onnx".into());
        assert!(c.validate().unwrap_err().to_string().contains("networks.unet_model"));
        let mut c = Config::default();
        c.texture.source = TextureSource::Raw;
        c.networks.restore_model = Some("r.onnx".into());
        assert!(c.validate().unwrap_err().to_string().contains("networks.restore_model"));
        let mut c = Config::default();
        c.depth.range_m = [1.0, 0.5];
        assert!(c.validate().unwrap_err().to_string().contains("depth range"));
    }

    /// `build` gives the stages the config names: the classical matcher by name, no segmenter
    /// for `given`/`none`, the raw texture without a restorer, and keeps the resolved config.
    #[test]
    fn build_makes_the_named_stages() {
        let mut c = Config::preset("fast").unwrap();
        c.masks.source = MaskSource::Given;
        let p = c.build().unwrap();
        assert_eq!(p.estimator.name(), "sgm-3");
        assert!(p.segmenter.is_none() && p.restorer.is_none() && p.eraser.is_none());
        assert_eq!(p.options.masks, MaskSource::Given);
        assert_eq!(p.config.as_deref(), Some(&c.resolved()));
        c.matcher.name = "bm".into();
        let e = c.build().unwrap_err().to_string();
        assert!(e.contains("unknown matcher"), "{e}");
    }
}

//! The learned matchers as a [`DisparityEstimator`]: MC-CNN-fast, ms-cnn-lin and ms-cnn-fcn
//! (`uw_gpu`'s networks and backends), decided by winner-take-all or aggregated by SGM.
//!
//! # What an estimate does
//!
//! 1. **Crop.** The work is the target mask's bounding box (the whole image without a mask).
//!    The network runs on the left image's box enlarged by the network's receptive-field radius
//!    ([`receptive_radius`]) and on the right image's box widened by the disparities searched
//!    (left pixel `x` meets right pixels `x - dmax ..= x - dmin`) and enlarged by the same
//!    radius, both clipped to the image. Inside the box every feature therefore sees exactly the
//!    pixels it sees on the whole image, and the result inside the mask equals that of an
//!    uncropped run (the tests hold it bit for bit on the CPU backend).
//! 2. **Cost.** Each box pixel searches its own window: the pair's searched range
//!    ([`MatchPair::searched_range`]) intersected with its [`MatchPair::bounds`] window
//!    `floor(lo) ..= ceil(hi)` and with `d <= x` (the right pixel inside the image). The cost
//!    volume is `uw_gpu`'s convention: lower is better (`-cos` for the dot-product nets, minus
//!    the head's output for ms-cnn-fcn), `+inf` where there is no candidate.
//! 3. **Decide** ([`Aggregate`]):
//!    * `none` (the paper's decision): winner-take-all with the sub-pixel parabola
//!      ([`uw_gpu::cost::wta_pixel`]), a left-right consistency check (the right image's
//!      winner-take-all over the same costs must agree within [`CnnEstimator::lr_max_diff`] px)
//!      and a confidence from the cost margin: `(c2 - c1) / spread` clamped to `[0, 1]`, with
//!      `c1` the best cost, `c2` the best cost more than one disparity away from it and
//!      `spread` the costs' 1st-99th percentile range.
//!    * `sgm`: the costs are quantised onto SGM's census scale, `round((c - p1%) / (p99% -
//!      p1%) * 62)` clamped to `0..=62` (`+inf` -> 62), with `p1%`/`p99%` the 1st/99th
//!      percentile of the box's finite costs (a scale that fits any head, trained or not), and
//!      aggregated by [`uw_core::stereo::sgm_volume`] (8 paths, left-right check, uniqueness,
//!      speckle filter), which also keeps every pixel inside its bounds. P1/P2: see
//!      [`CNN_SGM_P1`].
//!
//! Pixels outside the mask, and pixels without a candidate or failing the checks, get `inf`.
//!
//! # Input convention
//! The networks take one channel: the grey image's `v / 255` at zero mean and unit standard
//! deviation over the whole image ([`uw_core::stereo::Standardiser`], what the training data
//! uses); a crop is scaled with its whole image's statistics, so cropping changes no value.
//!
//! # Threads
//! A backend's feature extractor needs `&mut` (ONNX Runtime sessions and GPU buffers are
//! per-instance state), while [`DisparityEstimator::estimate`] takes `&self` from many threads.
//! The estimator keeps a pool of extractors behind a `Mutex`: a call takes one out (or builds
//! one if all are busy), runs without holding the lock, and puts it back. Pairs therefore run
//! concurrently, the backend is set up once per concurrent caller rather than once per pair
//! (building an ONNX Runtime session or compiling GPU pipelines costs more than a small crop),
//! and every instance computes the same numbers from the same weights, so the result does not
//! depend on which one a call gets.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use image::{GrayImage, Luma};
use uw_core::error::{Error, Result};
use uw_core::pfm::FloatImage;
use uw_core::stereo::census::MAX_COST;
use uw_core::stereo::sgm::SgmParams;
use uw_core::stereo::{CostVolume as SgmVolume, DisparityResult, Standardiser, sgm_volume};
pub use uw_gpu;
use uw_gpu::cost::wta_pixel;
use uw_gpu::{
    Backend, CostVolumeSpec, Direction, DisparityRange, FeatureExtractor, Layer, Matcher, MlpHead,
    Network, Similarity, StereoNet, Tensor,
};

use super::{DisparityEstimator, MatchPair};

/// The learned matchers' names, as [`super::by_name`] knows them.
pub const NAMES: [&str; 3] = ["mc-cnn-fast", "ms-cnn-lin", "ms-cnn-fcn"];

/// SGM's small-jump penalty on the quantised CNN cost (`0..=62`, 1st-99th percentile of the
/// costs). The quantised volume spans the census scale that SGM's defaults are made for, so the
/// census defaults carry over: `P1 = 7` (one ninth of the scale), `P2 = 100` before SGM's
/// gradient adaptation (above the largest single cost, so a jump needs the evidence of more
/// than one pixel). On the simulator fish of [`default_aggregate`] (random MC-CNN-fast),
/// bad-1 / density: 7/100 0.06 % / 99.7 %, 4/60 0.19 % / 99.1 %, 10/150 0.09 % / 99.6 %,
/// 7/200 0.06 % / 99.7 %. (On a 320x240 seabed at the same depths every setting stayed poor,
/// 38-47 % bad-1, winner-take-all 28 %; not investigated.)
pub const CNN_SGM_P1: u16 = 7;
/// SGM's large-jump penalty on the quantised CNN cost; see [`CNN_SGM_P1`].
pub const CNN_SGM_P2: u16 = 100;

/// How the cost volume becomes a disparity map.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Aggregate {
    /// Winner-take-all + parabola + left-right check + margin confidence.
    None,
    /// Quantised onto the census scale and aggregated by SGM.
    Sgm,
}

impl Aggregate {
    /// `none` or `sgm`.
    pub fn name(self) -> &'static str {
        match self {
            Aggregate::None => "none",
            Aggregate::Sgm => "sgm",
        }
    }
}

impl std::str::FromStr for Aggregate {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "none" | "wta" => Ok(Aggregate::None),
            "sgm" => Ok(Aggregate::Sgm),
            _ => Err(Error::invalid(
                "aggregate",
                format!("unknown aggregation `{s}`; use none (winner-take-all) or sgm"),
            )),
        }
    }
}

/// Parses a backend name (`auto`, `wgpu`, `ort`, `cpu`); the error names the choices.
pub fn parse_backend(s: &str) -> Result<Backend> {
    s.to_ascii_lowercase().parse::<Backend>().map_err(|_| {
        Error::invalid("backend", format!("unknown backend `{s}`; use auto, wgpu, ort or cpu"))
    })
}

/// Parses a learned matcher's name.
pub fn parse_kind(s: &str) -> Result<Matcher> {
    s.to_ascii_lowercase().parse::<Matcher>().map_err(|_| {
        Error::invalid(
            "matcher",
            format!("unknown learned matcher `{s}`; use {}", NAMES.join(", ")),
        )
    })
}

/// Where the weights come from.
#[derive(Clone, Debug, PartialEq)]
pub enum ModelSource {
    /// The weights embedded in the binary ([`SHIPPED`]), by name; `None`: the matcher's default
    /// ([`default_model`]).
    Shipped(Option<String>),
    /// ONNX files: the feature network, and for ms-cnn-fcn its head (1x1 convs on
    /// `cat([left, right], channel)`).
    Files {
        /// The feature network.
        features: PathBuf,
        /// The similarity head (ms-cnn-fcn only).
        head: Option<PathBuf>,
    },
    /// Random weights at the matcher's sizes (seeded, [`StereoNet::random`]): tests and timing
    /// without trained files. Random MC-CNN-fast convolutions are a usable descriptor.
    Random(u64),
}

/// The shipped models, `models/<name>/` at build time: `(name, matcher)`.
pub const SHIPPED: [(&str, Matcher); 5] = [
    ("mc-cnn-fast", Matcher::McCnnFast),
    ("ms-cnn-lin", Matcher::MsCnnLin),
    ("ms-cnn-lin-trans", Matcher::MsCnnLin),
    ("ms-cnn-fcn", Matcher::MsCnnFcn),
    ("ms-cnn-fcn-trans", Matcher::MsCnnFcn),
];

/// The shipped model a matcher uses by default: `mc-cnn-fast`, and the bubble-transferred
/// `ms-cnn-lin-trans` and `ms-cnn-fcn-trans`.
pub fn default_model(kind: Matcher) -> &'static str {
    match kind {
        Matcher::McCnnFast => "mc-cnn-fast",
        Matcher::MsCnnLin => "ms-cnn-lin-trans",
        Matcher::MsCnnFcn => "ms-cnn-fcn-trans",
    }
}

type Embedded = Option<(&'static [u8], Option<&'static [u8]>)>;

/// The embedded bytes (features, head) of shipped model `name`; `None` if it was not in
/// `models/` when this crate was built (see `build.rs`).
fn embedded(name: &str) -> Embedded {
    match name {
        #[cfg(uw_model_mc_cnn_fast)]
        "mc-cnn-fast" => {
            Some((include_bytes!("../../../../models/mc-cnn-fast/features.onnx") as &[u8], None))
        }
        #[cfg(uw_model_ms_cnn_lin)]
        "ms-cnn-lin" => {
            Some((include_bytes!("../../../../models/ms-cnn-lin/features.onnx") as &[u8], None))
        }
        #[cfg(uw_model_ms_cnn_lin_trans)]
        "ms-cnn-lin-trans" => Some((
            include_bytes!("../../../../models/ms-cnn-lin-trans/features.onnx") as &[u8],
            None,
        )),
        #[cfg(uw_model_ms_cnn_fcn)]
        "ms-cnn-fcn" => Some((
            include_bytes!("../../../../models/ms-cnn-fcn/features.onnx") as &[u8],
            Some(include_bytes!("../../../../models/ms-cnn-fcn/head.onnx") as &[u8]),
        )),
        #[cfg(uw_model_ms_cnn_fcn_trans)]
        "ms-cnn-fcn-trans" => Some((
            include_bytes!("../../../../models/ms-cnn-fcn-trans/features.onnx") as &[u8],
            Some(include_bytes!("../../../../models/ms-cnn-fcn-trans/head.onnx") as &[u8]),
        )),
        _ => None,
    }
}

/// Everything a learned estimator is made of.
#[derive(Clone, Debug, PartialEq)]
pub struct CnnConfig {
    /// Which network family (fixes the similarity: dot product or head).
    pub kind: Matcher,
    /// Where the weights come from.
    pub model: ModelSource,
    /// Where the network runs (`Auto`: resolved when the estimator is built).
    pub backend: Backend,
    /// How the cost volume is decided.
    pub aggregate: Aggregate,
}

impl CnnConfig {
    /// `kind` with its shipped default model on `auto` with the default aggregation
    /// ([`default_aggregate`]).
    pub fn new(kind: Matcher) -> Self {
        CnnConfig {
            kind,
            model: ModelSource::Shipped(None),
            backend: Backend::Auto,
            aggregate: default_aggregate(kind),
        }
    }
}

/// The aggregation [`super::by_name`] uses: SGM for every net. Measured with random
/// MC-CNN-fast weights (the trained ones did not exist yet), bad-1 / density inside the mask:
/// simulator fish (320x240, 0.6 m, wave pattern, seed 3, depths 0.4-0.9 m) SGM 0.06 % / 99.7 %
/// against winner-take-all's 31.4 % / 70.1 %; the default `uw-recon synth scene` board
/// (1280x1024) SGM 0.00 % / 100 % against 2.77 % / 89.3 %; the random-dot pair of
/// `tests/cnn.rs` 0.55 % / 96.8 % against 2.23 % / 97.7 %.
pub fn default_aggregate(_kind: Matcher) -> Aggregate {
    Aggregate::Sgm
}

/// A learned matcher as a pipeline stage (see the module documentation).
#[derive(Debug)]
pub struct CnnEstimator {
    kind: Matcher,
    model: String,
    net: StereoNet,
    backend: Backend,
    requested: Backend,
    aggregate: Aggregate,
    radius: Option<usize>,
    /// Run the network on the mask's box only (`true`, the default); `false` runs it on the
    /// whole images (same results inside the mask: the tests compare the two).
    pub crop: bool,
    /// Largest left-right disagreement (px) that `Aggregate::None` keeps.
    pub lr_max_diff: f32,
    /// SGM parameters of `Aggregate::Sgm` (range replaced by the pair's; P1/P2:
    /// [`CNN_SGM_P1`], [`CNN_SGM_P2`]).
    pub sgm: SgmParams,
    pool: Mutex<Vec<FeatureExtractor>>,
}

impl CnnEstimator {
    /// Loads the weights and prepares them on the backend (an unavailable backend fails here,
    /// not on the first pair). Errors name the input (`model`, `head`, `backend`) and the fix.
    pub fn new(config: &CnnConfig) -> Result<Self> {
        let (net, model) = load_net(config.kind, &config.model)?;
        let radius = receptive_radius(&net.features);
        let first = FeatureExtractor::new(net.features.clone(), config.backend)
            .map_err(|e| backend_err(config.backend, e))?;
        let backend = first.backend();
        Ok(CnnEstimator {
            kind: config.kind,
            model,
            net,
            backend,
            requested: config.backend,
            aggregate: config.aggregate,
            radius,
            crop: true,
            lr_max_diff: 1.0,
            sgm: SgmParams { p1: CNN_SGM_P1, p2: CNN_SGM_P2, ..Default::default() },
            pool: Mutex::new(vec![first]),
        })
    }

    /// The matcher family.
    pub fn kind(&self) -> Matcher {
        self.kind
    }

    /// What the weights are: `shipped:<name>`, the file path(s), or `random:<seed>`.
    pub fn model(&self) -> &str {
        &self.model
    }

    /// The backend in use (never `Auto`).
    pub fn backend(&self) -> Backend {
        self.backend
    }

    /// The aggregation.
    pub fn aggregate(&self) -> Aggregate {
        self.aggregate
    }

    /// The network and its similarity.
    pub fn net(&self) -> &StereoNet {
        &self.net
    }

    /// Features `[1, C, H, W]` of a grey image (standardised, see the module documentation),
    /// whole image.
    pub fn features(&self, image: &GrayImage) -> Result<Tensor> {
        let t = crop_tensor(
            image,
            &Standardiser::of(image),
            0,
            0,
            image.width() as usize,
            image.height() as usize,
        );
        self.with_extractor(|x| x.extract(&t))
    }

    /// The cost volume (lower is better, `+inf` invalid; `uw_gpu`'s layout, entry `k` =
    /// disparity `min_disparity + k`) of two feature maps of the same shape, left to right,
    /// with this estimator's similarity.
    pub fn cost_volume(
        &self,
        left: &Tensor,
        right: &Tensor,
        min_disparity: i32,
        num_disparities: u32,
    ) -> Result<uw_gpu::CostVolume> {
        cost_volume_of(&self.net.similarity, left, right, min_disparity, num_disparities)
    }

    fn with_extractor<T>(
        &self,
        f: impl FnOnce(&mut FeatureExtractor) -> uw_gpu::Result<T>,
    ) -> Result<T> {
        let taken = self.pool.lock().unwrap_or_else(|e| e.into_inner()).pop();
        let mut x = match taken {
            Some(x) => x,
            None => FeatureExtractor::new(self.net.features.clone(), self.backend)
                .map_err(|e| backend_err(self.backend, e))?,
        };
        let out = f(&mut x).map_err(|e| {
            Error::Numerical(format!("{} on {}: {e}", self.kind.name(), self.backend))
        });
        self.pool.lock().unwrap_or_else(|e| e.into_inner()).push(x);
        out
    }
}

/// Cost volume of two feature maps with `similarity` over a global range (CPU reference).
pub fn cost_volume_of(
    similarity: &Similarity,
    left: &Tensor,
    right: &Tensor,
    min_disparity: i32,
    num_disparities: u32,
) -> Result<uw_gpu::CostVolume> {
    if num_disparities == 0 {
        return Err(Error::invalid("num_disparities", "must be at least 1"));
    }
    let max = i64::from(min_disparity) + i64::from(num_disparities) - 1;
    let max = i32::try_from(max).map_err(|_| {
        Error::invalid(
            "num_disparities",
            format!("{num_disparities} from {min_disparity} overflows"),
        )
    })?;
    let spec = CostVolumeSpec {
        similarity: similarity.clone(),
        range: DisparityRange::Global { min: min_disparity, max },
        direction: Direction::LeftToRight,
    };
    uw_gpu::cpu::cost_volume(left, right, &spec)
        .map_err(|e| Error::invalid("features", e.to_string()))
}

fn backend_err(backend: Backend, e: uw_gpu::Error) -> Error {
    Error::invalid("backend", format!("`{backend}`: {e}"))
}

/// The model a user named: nothing (the shipped default), a shipped model's name (when no
/// head file is given), or ONNX file paths.
pub fn model_source(model: Option<&str>, head: Option<&str>) -> ModelSource {
    match (model, head) {
        (None, _) => ModelSource::Shipped(None),
        (Some(m), None) if SHIPPED.iter().any(|(n, _)| *n == m) => {
            ModelSource::Shipped(Some(m.to_string()))
        }
        (Some(m), h) => {
            ModelSource::Files { features: PathBuf::from(m), head: h.map(PathBuf::from) }
        }
    }
}

/// A learned estimator from names as a user gives them: `matcher` (`mc-cnn-fast`, ...),
/// `model` (none: shipped default; a shipped model's name; or a features ONNX path), `head`
/// (ms-cnn-fcn with a features path: the head ONNX path), `backend` (`auto`, ...),
/// `aggregate` (`none`, `sgm`; none: [`default_aggregate`]).
pub fn estimator_named(
    matcher: &str,
    model: Option<&str>,
    head: Option<&str>,
    backend: &str,
    aggregate: Option<&str>,
) -> Result<CnnEstimator> {
    let kind = parse_kind(matcher)?;
    let mut cfg = CnnConfig::new(kind);
    cfg.model = model_source(model, head);
    if model.is_none()
        && let Some(h) = head
    {
        return Err(Error::invalid(
            "head",
            format!(
                "{h}: a head file goes with a features file; give model= (the features ONNX) too"
            ),
        ));
    }
    cfg.backend = parse_backend(backend)?;
    if let Some(a) = aggregate {
        cfg.aggregate = a.parse()?;
    }
    CnnEstimator::new(&cfg)
}

/// The feature network alone of `kind` from `source` (a head file, if any, is not read), with
/// its label: for computing features without matching.
pub fn feature_network(kind: Matcher, source: &ModelSource) -> Result<(Network, String)> {
    match source {
        ModelSource::Files { features, .. } if kind == Matcher::MsCnnFcn => {
            let b = std::fs::read(features).map_err(|e| {
                Error::invalid(
                    "model",
                    format!(
                        "{}: cannot read the ONNX file ({e}); give an existing file",
                        features.display()
                    ),
                )
            })?;
            let net = Network::from_onnx_bytes(b)
                .map_err(|e| Error::invalid("model", format!("{}: not a usable feature network ({e}); export it with python/uwcore/nets.py", features.display())))?;
            Ok((net, features.display().to_string()))
        }
        _ => load_net(kind, source).map(|(n, l)| (n.features, l)),
    }
}

/// The similarity a user named for comparing features: `None`, a dot-product matcher or one of
/// its shipped models: the dot product; `ms-cnn-fcn` (its default weights) or a shipped fcn
/// model's name: that model's head; anything else: a head ONNX file.
pub fn similarity_named(head: Option<&str>) -> Result<Similarity> {
    let Some(h) = head else {
        return Ok(Similarity::Dot);
    };
    let shipped = match parse_kind(h) {
        Ok(kind) => Some(default_model(kind)),
        Err(_) => SHIPPED.iter().find(|(n, _)| *n == h).map(|(n, _)| *n),
    };
    match shipped {
        Some(name) => {
            let kind =
                SHIPPED.iter().find(|(n, _)| *n == name).map(|(_, k)| *k).expect("a shipped name");
            Ok(load_net(kind, &ModelSource::Shipped(Some(name.to_string())))?.0.similarity)
        }
        None => {
            let p = Path::new(h);
            let b = std::fs::read(p).map_err(|e| {
                Error::invalid("head", format!("{h}: cannot read the ONNX file ({e}); give a head file, a matcher name ({}) or none", NAMES.join(", ")))
            })?;
            let net = Network::from_onnx_bytes(b).map_err(|e| {
                Error::invalid("head", format!("{h}: not a usable ONNX network ({e})"))
            })?;
            let head = MlpHead::from_network(&net).map_err(|e| {
                Error::invalid(
                    "head",
                    format!("{h}: not a matching head ({e}); export it with nets.make_fcn_head"),
                )
            })?;
            Ok(Similarity::Mlp(head))
        }
    }
}

/// Loads the network of `source` for `kind`; returns it with its label.
pub fn load_net(kind: Matcher, source: &ModelSource) -> Result<(StereoNet, String)> {
    let fcn = kind == Matcher::MsCnnFcn;
    let (net, label) = match source {
        ModelSource::Random(seed) => (StereoNet::random(kind, *seed), format!("random:{seed}")),
        ModelSource::Shipped(name) => {
            let name = name.as_deref().unwrap_or(default_model(kind));
            let Some(&(_, k)) = SHIPPED.iter().find(|(n, _)| *n == name) else {
                let names: Vec<&str> = SHIPPED.iter().map(|(n, _)| *n).collect();
                return Err(Error::invalid(
                    "model",
                    format!(
                        "no shipped model `{name}`; use one of {}, or give ONNX files",
                        names.join(", ")
                    ),
                ));
            };
            if k != kind {
                return Err(Error::invalid(
                    "model",
                    format!(
                        "the shipped model `{name}` is a {} net, not {}; pick a {} model",
                        k.name(),
                        kind.name(),
                        kind.name()
                    ),
                ));
            }
            let Some((f, h)) = embedded(name) else {
                let files = if fcn { "features.onnx and head.onnx" } else { "features.onnx" };
                return Err(Error::invalid(
                    "model",
                    format!(
                        "the shipped weights models/{name}/ ({files}) were not in the source tree when this program was built; \
                         put them there and rebuild (`touch crates/uw-pipeline/build.rs` if the folder is new), or give the ONNX files \
                         (--model PATH.onnx{})",
                        if fcn { " --head PATH.onnx" } else { "" }
                    ),
                ));
            };
            let net = StereoNet::from_onnx_bytes(f, h).map_err(|e| {
                Error::invalid(
                    "model",
                    format!("shipped model `{name}`: {e}; rebuild with valid files"),
                )
            })?;
            (net, format!("shipped:{name}"))
        }
        ModelSource::Files { features, head } => {
            match (fcn, head) {
                (false, Some(h)) => {
                    return Err(Error::invalid(
                        "head",
                        format!(
                            "{}: {} compares features by dot product and takes no head; drop the head (only ms-cnn-fcn has one)",
                            h.display(),
                            kind.name()
                        ),
                    ));
                }
                (true, None) => {
                    return Err(Error::invalid(
                        "head",
                        format!(
                            "ms-cnn-fcn needs its similarity head with the features {}: give the head ONNX (--head PATH.onnx, 1x1 convs on [left; right])",
                            features.display()
                        ),
                    ));
                }
                _ => {}
            }
            let read = |what: &str, p: &PathBuf| {
                std::fs::read(p).map_err(|e| {
                    Error::invalid(
                        what,
                        format!(
                            "{}: cannot read the ONNX file ({e}); give an existing file",
                            p.display()
                        ),
                    )
                })
            };
            let fb = read("model", features)?;
            // Parsed on its own first so that an error names the file that is wrong.
            Network::from_onnx_bytes(fb.clone())
                .map_err(|e| Error::invalid("model", format!("{}: not a usable feature network ({e}); export it with python/uwcore/nets.py", features.display())))?;
            let hb = match head {
                Some(h) => {
                    let b = read("head", h)?;
                    let hnet = Network::from_onnx_bytes(b.clone()).map_err(|e| {
                        Error::invalid(
                            "head",
                            format!("{}: not a usable ONNX network ({e})", h.display()),
                        )
                    })?;
                    MlpHead::from_network(&hnet).map_err(|e| {
                        Error::invalid(
                            "head",
                            format!(
                                "{}: not a matching head ({e}); export it with nets.make_fcn_head",
                                h.display()
                            ),
                        )
                    })?;
                    Some(b)
                }
                None => None,
            };
            let mut net = StereoNet::from_onnx_bytes(&fb, hb.as_deref()).map_err(|e| {
                let files = match head {
                    Some(h) => format!("{} with head {}", features.display(), h.display()),
                    None => features.display().to_string(),
                };
                Error::invalid("model", format!("{files}: {e}"))
            })?;
            if let Some(stem) = features.file_stem() {
                net.features.name = stem.to_string_lossy().into_owned();
            }
            let label = match head {
                Some(h) => format!("{} + {}", features.display(), h.display()),
                None => features.display().to_string(),
            };
            (net, label)
        }
    };
    if net.features.input_channels != 1 {
        return Err(Error::invalid(
            "model",
            format!(
                "{label}: takes {} input channels; a matcher takes grey images (1)",
                net.features.input_channels
            ),
        ));
    }
    Ok((net, label))
}

/// A bound on how far (px, any direction) a feature reaches into its input: the sum along the
/// deepest path of each conv's and pool's reach (`max(pad_begin, dilation*(k-1) - pad_begin)`)
/// plus each pad's width, plus one. `None` where the network has strides, crops or upsampling
/// (then the estimator runs it on the whole images).
pub fn receptive_radius(net: &Network) -> Option<usize> {
    let mut r = vec![0usize; net.num_values()];
    for (i, n) in net.nodes.iter().enumerate() {
        let inp = n
            .inputs
            .iter()
            .map(|&v| r.get(v).copied())
            .collect::<Option<Vec<_>>>()?
            .into_iter()
            .max()?;
        let reach = |k: usize, dil: usize, pb: usize| {
            pb.max((dil * (k.saturating_sub(1))).saturating_sub(pb))
        };
        let add = match &n.layer {
            Layer::Conv(c) => {
                if c.stride != [1, 1] {
                    return None;
                }
                let [_, _, kh, kw] = c.weight.shape();
                reach(kh, c.dilation[0], c.pads[0]).max(reach(kw, c.dilation[1], c.pads[1]))
            }
            Layer::MaxPool(p) => {
                if p.stride != [1, 1] {
                    return None;
                }
                reach(p.kernel[0], 1, p.pads[0]).max(reach(p.kernel[1], 1, p.pads[1]))
            }
            Layer::AvgPool(p) => {
                if p.stride != [1, 1] {
                    return None;
                }
                p.kernel[0].saturating_sub(1).max(p.kernel[1].saturating_sub(1))
            }
            Layer::Pad { pads, .. } => pads.iter().copied().max().unwrap_or(0),
            Layer::Relu
            | Layer::Concat
            | Layer::L2Normalize
            | Layer::Softmax
            | Layer::Sigmoid
            | Layer::Add => 0,
            Layer::Crop { .. } | Layer::Upsample { .. } => return None,
        };
        r[i + 1] = inp + add;
    }
    r.get(net.output).map(|v| v + 1)
}

/// Columns `[x0, x0 + w)`, rows `[y0, y0 + h)` of `img` as a `[1, 1, h, w]` tensor, mapped
/// by `norm` (the statistics of the whole image).
fn crop_tensor(
    img: &GrayImage,
    norm: &Standardiser,
    x0: usize,
    y0: usize,
    w: usize,
    h: usize,
) -> Tensor {
    let iw = img.width() as usize;
    let raw = img.as_raw();
    let lut = norm.lut();
    let mut data = Vec::with_capacity(w * h);
    for y in 0..h {
        data.extend(raw[(y0 + y) * iw + x0..][..w].iter().map(|&v| lut[v as usize]));
    }
    Tensor::new([1, 1, h, w], data).expect("h*w values")
}

/// Rows `[a, b)` of a `[1, C, H, W]` map.
fn rows(t: &Tensor, a: usize, b: usize) -> Tensor {
    let [_, c, h, w] = t.shape();
    if (a, b) == (0, h) {
        return t.clone();
    }
    let mut data = Vec::with_capacity(c * (b - a) * w);
    for ch in 0..c {
        data.extend_from_slice(&t.data()[(ch * h + a) * w..(ch * h + b) * w]);
    }
    Tensor::new([1, c, b - a, w], data).expect("c*(b-a)*w values")
}

/// Copies `src` (`[1, C, h, sw]`) into columns `[x0, x0 + sw)` of a zero `[1, C, h, w]` map.
fn embed(src: &Tensor, w: usize, x0: usize) -> Tensor {
    let [_, c, h, sw] = src.shape();
    if (sw, x0) == (w, 0) {
        return src.clone();
    }
    let mut out = Tensor::zeros([1, c, h, w]);
    let (s, d) = (src.data(), out.data_mut());
    for ch in 0..c {
        for y in 0..h {
            d[(ch * h + y) * w + x0..][..sw].copy_from_slice(&s[(ch * h + y) * sw..][..sw]);
        }
    }
    out
}

/// Bounding box `[x0, x1) x [y0, y1)` of the mask (the image without one); `None` if empty.
fn mask_box(mask: Option<&GrayImage>, w: usize, h: usize) -> Option<[usize; 4]> {
    let Some(m) = mask else {
        return Some([0, w, 0, h]);
    };
    let (mut x0, mut x1, mut y0, mut y1) = (usize::MAX, 0, usize::MAX, 0);
    for (x, y, p) in m.enumerate_pixels() {
        if p.0[0] != 0 {
            let (x, y) = (x as usize, y as usize);
            (x0, x1, y0, y1) = (x0.min(x), x1.max(x + 1), y0.min(y), y1.max(y + 1));
        }
    }
    (x1 > x0).then_some([x0, x1, y0, y1])
}

/// The dense costs of the box: `cost[(y*bw + x)*n + (d - lo)]`, `+inf` outside each window.
struct BoxCosts {
    x0: usize,
    y0: usize,
    bw: usize,
    bh: usize,
    lo: i32,
    n: usize,
    cost: Vec<f32>,
}

impl DisparityEstimator for CnnEstimator {
    fn name(&self) -> &str {
        self.kind.name()
    }

    fn details(&self) -> serde_json::Value {
        serde_json::json!({
            "matcher": self.kind.name(),
            "model": self.model,
            "backend": self.backend.name(),
            "backend_requested": self.requested.name(),
            "aggregate": self.aggregate.name(),
        })
    }

    fn estimate(&self, pair: &MatchPair<'_>) -> Result<DisparityResult> {
        let (w, h) = pair.left.dimensions();
        let mut out = DisparityResult {
            disparity: FloatImage::from_pixel(w, h, Luma([f32::INFINITY])),
            confidence: FloatImage::new(w, h),
        };
        let Some(costs) = self.box_costs(pair)? else {
            return Ok(out);
        };
        match self.aggregate {
            Aggregate::None => self.decide_wta(&costs, pair.mask, &mut out),
            Aggregate::Sgm => {
                let (p1, p99) = percentiles(&costs.cost);
                let scale = f32::from(MAX_COST) / (p99 - p1).max(1e-6);
                let mut vol = SgmVolume::new(w, h, costs.lo, costs.n as u32, MAX_COST)?;
                for y in 0..costs.bh {
                    for x in 0..costs.bw {
                        let src = &costs.cost[(y * costs.bw + x) * costs.n..][..costs.n];
                        let dst = vol.pixel_mut((costs.x0 + x) as u32, (costs.y0 + y) as u32);
                        for (d, &c) in dst.iter_mut().zip(src) {
                            if c.is_finite() {
                                *d = ((c - p1) * scale).round().clamp(0.0, f32::from(MAX_COST))
                                    as u8;
                            }
                        }
                    }
                }
                let params = SgmParams {
                    min_disparity: costs.lo,
                    num_disparities: costs.n as u32,
                    ..self.sgm
                };
                out = sgm_volume(&vol, pair.left, &params, pair.mask, pair.bounds)?;
            }
        }
        Ok(out)
    }
}

impl CnnEstimator {
    /// Features on the crops and the dense costs of the mask's box; `None` when nothing is
    /// searched.
    fn box_costs(&self, pair: &MatchPair<'_>) -> Result<Option<BoxCosts>> {
        let (w, h) = (pair.left.width() as usize, pair.left.height() as usize);
        if pair.right.dimensions() != pair.left.dimensions() {
            return Err(Error::Mismatch(format!(
                "left image is {}x{} but right is {}x{}; rectify both with the same rig",
                w,
                h,
                pair.right.width(),
                pair.right.height()
            )));
        }
        if let Some(m) = pair.mask
            && m.dimensions() != pair.left.dimensions()
        {
            return Err(Error::Mismatch(format!(
                "mask is {}x{}, images are {w}x{h}",
                m.width(),
                m.height()
            )));
        }
        if let Some(b) = pair.bounds
            && ((b.width as usize, b.height as usize) != (w, h)
                || b.lo.len() != w * h
                || b.hi.len() != w * h)
        {
            return Err(Error::Mismatch(format!(
                "disparity bounds are {}x{} but the images are {w}x{h}; make the bounds for the rectified images",
                b.width, b.height
            )));
        }
        let (lo, n) = pair.searched_range();
        if n == 0 || w == 0 || h == 0 {
            return Ok(None);
        }
        if n as usize > uw_gpu::cost::MAX_DISPARITIES {
            return Err(Error::invalid(
                "num_disparities",
                format!("{n} is above {}; narrow the depth range", uw_gpu::cost::MAX_DISPARITIES),
            ));
        }
        let Some([x0, x1, y0, y1]) = mask_box(pair.mask, w, h) else {
            return Ok(None);
        };
        let (bw, bh) = (x1 - x0, y1 - y0);
        let hi = i64::from(lo) + i64::from(n) - 1;
        // Each box pixel's window, absolute disparities.
        let mut win = Vec::with_capacity(bw * bh);
        let (mut used_lo, mut used_hi) = (i64::MAX, i64::MIN);
        for y in y0..y1 {
            for x in x0..x1 {
                let (mut a, mut b) = (i64::from(lo), hi.min(x as i64));
                if let Some(bd) = pair.bounds {
                    let (l, u) = (bd.lo[y * w + x], bd.hi[y * w + x]);
                    if l <= u {
                        a = a.max(l.floor() as i64);
                        b = b.min(u.ceil() as i64);
                    } else {
                        b = a - 1;
                    }
                }
                if a <= b {
                    used_lo = used_lo.min(a);
                    used_hi = used_hi.max(b);
                }
                win.push((a, b));
            }
        }
        if used_lo > used_hi {
            return Ok(None);
        }
        // Crops: left box + radius; right box shifted by the disparities used, + radius.
        let r = match (self.crop, self.radius) {
            (true, Some(r)) => r as i64,
            _ => i64::MAX / 4,
        };
        let clip = |v: i64, max: usize| v.clamp(0, max as i64) as usize;
        let (cy0, cy1) = (clip(y0 as i64 - r, h), clip(y1 as i64 + r, h));
        let (lx0, lx1) = (clip(x0 as i64 - r, w), clip(x1 as i64 + r, w));
        // d <= x keeps x0 - used_hi >= 0 below x1 - used_lo: the right crop is never empty.
        let (rx0, rx1) = (clip(x0 as i64 - used_hi - r, w), clip(x1 as i64 - used_lo + r, w));
        let (ux0, ux1) = (lx0.min(rx0), lx1.max(rx1));
        let (uw, ch) = (ux1 - ux0, cy1 - cy0);
        let lt = crop_tensor(pair.left, &Standardiser::of(pair.left), lx0, cy0, lx1 - lx0, ch);
        let rt = crop_tensor(pair.right, &Standardiser::of(pair.right), rx0, cy0, rx1 - rx0, ch);
        let (fl, fr) = self.with_extractor(|x| Ok((x.extract(&lt)?, x.extract(&rt)?)))?;
        let (fl, fr) = (embed(&fl, uw, lx0 - ux0), embed(&fr, uw, rx0 - ux0));
        // The cost of row y reads row y of both feature maps only, so the box's rows split into
        // bands that run on the shared pool (the CPU reference is one thread per call; each
        // entry is computed alone, so the bands give the same bits as one call). On wgpu the
        // device takes the whole box at once.
        let n = n as usize;
        let bands: Vec<(usize, usize)> = if self.backend == Backend::Wgpu {
            vec![(0, bh)]
        } else {
            let step = bh.div_ceil(4 * uw_core::par::threads().max(1)).max(1);
            (0..bh).step_by(step).map(|a| (a, (a + step).min(bh))).collect()
        };
        let band_cost = |&(ya, yb): &(usize, usize)| -> Result<Vec<f32>> {
            let bandh = yb - ya;
            // Per-pixel ranges over the band of the union crop: the box pixels' windows, none
            // elsewhere.
            let (mut dmin, mut dmax) = (vec![0i32; uw * bandh], vec![-1i32; uw * bandh]);
            for y in 0..bandh {
                for x in x0..x1 {
                    let (a, b) = win[(ya + y) * bw + x - x0];
                    if a <= b {
                        (dmin[y * uw + x - ux0], dmax[y * uw + x - ux0]) = (a as i32, b as i32);
                    }
                }
            }
            let spec = CostVolumeSpec {
                similarity: self.net.similarity.clone(),
                range: DisparityRange::PerPixel { min: dmin, max: dmax },
                direction: Direction::LeftToRight,
            };
            let r0 = y0 - cy0 + ya;
            let (bl, br) = (rows(&fl, r0, r0 + bandh), rows(&fr, r0, r0 + bandh));
            let vol = if self.backend == Backend::Wgpu {
                self.with_extractor(|x| x.cost_volume(&bl, &br, &spec))?
            } else {
                uw_gpu::cpu::cost_volume(&bl, &br, &spec).map_err(|e| {
                    Error::Numerical(format!("{} cost volume: {e}", self.kind.name()))
                })?
            };
            let mut cost = vec![f32::INFINITY; bandh * bw * n];
            for y in 0..bandh {
                for x in 0..bw {
                    let (a, b) = win[(ya + y) * bw + x];
                    if a > b {
                        continue;
                    }
                    let src = vol.pixel(x0 + x - ux0, y);
                    let dst = &mut cost[(y * bw + x) * n..][..n];
                    let k0 = (a - i64::from(lo)) as usize;
                    let len = (b - a + 1) as usize;
                    dst[k0..k0 + len].copy_from_slice(&src[..len]);
                }
            }
            Ok(cost)
        };
        let parts = uw_core::par::par_map(&bands, band_cost);
        let mut cost = Vec::with_capacity(bw * bh * n);
        for p in parts {
            cost.extend(p?);
        }
        Ok(Some(BoxCosts { x0, y0, bw, bh, lo, n, cost }))
    }

    /// Winner-take-all, left-right check, margin confidence into `out` (mask pixels only).
    fn decide_wta(&self, c: &BoxCosts, mask: Option<&GrayImage>, out: &mut DisparityResult) {
        let (p1, p99) = percentiles(&c.cost);
        let spread = (p99 - p1).max(1e-6);
        let w = out.disparity.width() as usize;
        // Right image's winner-take-all over the same costs: right pixel xr meets left xr + d.
        let rw = c.bw + c.n + 1;
        let mut best_r = vec![(f32::INFINITY, i64::MAX); rw];
        for y in 0..c.bh {
            best_r.fill((f32::INFINITY, i64::MAX));
            let rx_base = c.x0 as i64 - (c.lo as i64 + c.n as i64 - 1);
            for x in 0..c.bw {
                for (k, &v) in c.cost[(y * c.bw + x) * c.n..][..c.n].iter().enumerate() {
                    if v.is_finite() {
                        let d = i64::from(c.lo) + k as i64;
                        let j = ((c.x0 + x) as i64 - d - rx_base) as usize;
                        let e = &mut best_r[j];
                        if v < e.0 || (v == e.0 && d < e.1) {
                            *e = (v, d);
                        }
                    }
                }
            }
            for x in 0..c.bw {
                let (gx, gy) = (c.x0 + x, c.y0 + y);
                if mask.is_some_and(|m| m.as_raw()[gy * w + gx] == 0) {
                    continue;
                }
                let cell = &c.cost[(y * c.bw + x) * c.n..][..c.n];
                let (sub, c1) = wta_pixel(cell);
                if !sub.is_finite() {
                    continue;
                }
                let k = cell.iter().position(|&v| v == c1).expect("the minimum is an entry");
                let d = i64::from(c.lo) + k as i64;
                let j = (gx as i64 - d - rx_base) as usize;
                if (best_r[j].1 - d).abs() as f32 > self.lr_max_diff {
                    continue;
                }
                let c2 = cell
                    .iter()
                    .enumerate()
                    .filter(|&(i, v)| i.abs_diff(k) > 1 && v.is_finite())
                    .map(|(_, &v)| v)
                    .fold(f32::INFINITY, f32::min);
                let conf = if c2.is_finite() { ((c2 - c1) / spread).clamp(0.0, 1.0) } else { 1.0 };
                out.disparity.put_pixel(gx as u32, gy as u32, Luma([c.lo as f32 + sub]));
                out.confidence.put_pixel(gx as u32, gy as u32, Luma([conf]));
            }
        }
    }
}

/// The 1st and 99th percentile of the finite values (a strided sample of at most 2^20 of
/// them, deterministic); `(0, 1)` if there are none.
fn percentiles(v: &[f32]) -> (f32, f32) {
    let finite = v.iter().filter(|x| x.is_finite()).count();
    if finite == 0 {
        return (0.0, 1.0);
    }
    let step = finite.div_ceil(1 << 20);
    let mut s: Vec<f32> = v.iter().copied().filter(|x| x.is_finite()).step_by(step).collect();
    s.sort_unstable_by(f32::total_cmp);
    let at = |q: f64| s[((s.len() - 1) as f64 * q).round() as usize];
    (at(0.01), at(0.99))
}

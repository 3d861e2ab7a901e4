//! The learned matchers as a [`DisparityEstimator`]: MC-CNN-fast, ms-cnn-lin and ms-cnn-fcn
//! (`uw_gpu`'s networks and backends), decided by winner-take-all or aggregated by SGM.
//!
//! Three parts: [`model`] (where the weights come from), [`cost`] (features on the crops and
//! the box's cost volume, [`CnnEstimator::costs`]) and the decision, which is
//! `uw_core::stereo::decide`'s ([`CnnEstimator::decide`]).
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
//!    * `none` (the paper's decision, [`winner_take_all`]): winner-take-all with the
//!      sub-pixel parabola, a left-right consistency check (the right image's
//!      winner-take-all over the same costs must agree within [`Decision::lr_max_diff`] px)
//!      and a confidence from the cost margin: `(c2 - c1) / spread` clamped to `[0, 1]`, with
//!      `c1` the best cost, `c2` the best cost more than one disparity away from it and
//!      `spread` the costs' 1st-99th percentile range.
//!    * `sgm`: the costs are quantised onto SGM's census scale ([`quantise`],
//!      [`Decision::quantisation`]; by default `round((c - p1%) / (p99% - p1%) * 62)`
//!      clamped to `0..=62`, `+inf` -> 62, with `p1%`/`p99%` the 1st/99th percentile of the
//!      box's finite costs: a scale that fits any head, trained or not), and aggregated by
//!      [`uw_core::stereo::sgm_volume`] (8 paths, left-right check, uniqueness, speckle
//!      filter), which also keeps every pixel inside its bounds. P1/P2: see [`CNN_SGM_P1`].
//! 4. **Confidence** (with a [`ConfidenceModel`], [`Decision::confidence`]): the cues of
//!    every decided pixel's cost curve and neighbourhood ([`cues`]: margin, peak ratio,
//!    left-right agreement, bump over the local median, texture, the decision's own
//!    confidence) give a probability that the pixel is right; pixels below the model's
//!    threshold are dropped.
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

use std::sync::Mutex;

use crate::error::Result;
use image::{GrayImage, Luma};
use uw_core::error::Error as CoreError;
use uw_core::pfm::FloatImage;
use uw_core::stereo::decide::{
    ConfidenceModel, CostBox, Quantisation, cues, quantise, winner_take_all,
};
use uw_core::stereo::sgm::SgmParams;
use uw_core::stereo::{DisparityResult, Standardiser, sgm_volume};
pub use uw_gpu;
use uw_gpu::{Backend, FeatureExtractor, Matcher, StereoNet, Tensor};

use super::{DisparityEstimator, MatchPair};

pub mod cost;
pub mod model;

pub use cost::cost_volume_of;
pub use model::{
    ModelSource, SHIPPED, default_model, feature_network, load_net, model_source, parse_backend,
    parse_kind, receptive_radius, similarity_named,
};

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
    type Err = crate::Error;
    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "none" | "wta" => Ok(Aggregate::None),
            "sgm" => Ok(Aggregate::Sgm),
            _ => Err(CoreError::invalid(
                "aggregate",
                format!("unknown aggregation `{s}`; use none (winner-take-all) or sgm"),
            )
            .into()),
        }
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
    radius: Option<usize>,
    /// Run the network on the mask's box only (`true`, the default); `false` runs it on the
    /// whole images (same results inside the mask: the tests compare the two).
    pub crop: bool,
    /// How the costs become a disparity map.
    pub decision: Decision,
    pool: Mutex<Vec<FeatureExtractor>>,
}

/// How a cost volume becomes a disparity map: the knobs of [`CnnEstimator::decide`] (see the
/// module documentation), apart from the network so that one set of costs can be decided in
/// many ways (`uw_eval::tune` does).
#[derive(Clone, Debug, PartialEq)]
pub struct Decision {
    /// Winner-take-all or SGM.
    pub aggregate: Aggregate,
    /// Largest left-right disagreement (px) that `Aggregate::None` keeps.
    pub lr_max_diff: f32,
    /// SGM parameters of `Aggregate::Sgm` (range replaced by the pair's; P1/P2:
    /// [`CNN_SGM_P1`], [`CNN_SGM_P2`]).
    pub sgm: SgmParams,
    /// How `Aggregate::Sgm` maps the costs onto SGM's scale.
    pub quantisation: Quantisation,
    /// The confidence that drops unreliable pixels after the decision (`None`: keep every
    /// decided pixel with the decision's own confidence).
    pub confidence: Option<ConfidenceModel>,
}

impl Decision {
    /// `aggregate` with the defaults: left-right check 1 px, P1/P2 [`CNN_SGM_P1`] /
    /// [`CNN_SGM_P2`], the 1st-99th percentile quantisation, no confidence model.
    pub fn new(aggregate: Aggregate) -> Self {
        Decision {
            aggregate,
            lr_max_diff: 1.0,
            sgm: SgmParams { p1: CNN_SGM_P1, p2: CNN_SGM_P2, ..Default::default() },
            quantisation: Quantisation::default(),
            confidence: None,
        }
    }

    /// Decides `costs` (computed on `pair`) into a disparity map: the aggregation, then, with
    /// a [`ConfidenceModel`], the confidence and the drop of the pixels below its threshold.
    pub fn decide(&self, costs: &CostBox, pair: &MatchPair<'_>) -> Result<DisparityResult> {
        let (w, h) = (pair.left.width() as usize, pair.left.height() as usize);
        let mut out = match self.aggregate {
            Aggregate::None => winner_take_all(costs, w, h, pair.mask, self.lr_max_diff)?,
            Aggregate::Sgm => {
                let vol = quantise(costs, w, h, &self.quantisation)?;
                let params = SgmParams {
                    min_disparity: costs.min_disparity,
                    num_disparities: costs.num_disparities as u32,
                    ..self.sgm
                };
                sgm_volume(&vol, pair.left, &params, pair.mask, pair.bounds)?
            }
        };
        if let Some(m) = &self.confidence {
            m.validate()?;
            let c = cues(costs, &out, pair.left)?;
            m.apply(&c, &mut out);
        }
        Ok(out)
    }
}

impl CnnEstimator {
    /// Loads the weights and prepares them on the backend (an unavailable backend fails here,
    /// not on the first pair). Errors name the input (`model`, `head`, `backend`) and the fix.
    pub fn new(config: &CnnConfig) -> Result<Self> {
        let (net, model) = load_net(config.kind, &config.model)?;
        let radius = receptive_radius(&net.features);
        let first = FeatureExtractor::new(net.features.clone(), config.backend)
            .map_err(|e| backend_err(config.kind, config.backend, e))?;
        let backend = first.backend();
        Ok(CnnEstimator {
            kind: config.kind,
            model,
            net,
            backend,
            requested: config.backend,
            radius,
            crop: true,
            decision: Decision::new(config.aggregate),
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
        self.decision.aggregate
    }

    /// The network and its similarity.
    pub fn net(&self) -> &StereoNet {
        &self.net
    }

    /// Features `[1, C, H, W]` of a grey image (standardised, see the module documentation),
    /// whole image.
    pub fn features(&self, image: &GrayImage) -> Result<Tensor> {
        let t = cost::crop_tensor(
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

    pub(crate) fn with_extractor<T>(
        &self,
        f: impl FnOnce(&mut FeatureExtractor) -> uw_gpu::Result<T>,
    ) -> Result<T> {
        let taken = self.pool.lock().unwrap_or_else(|e| e.into_inner()).pop();
        let mut x = match taken {
            Some(x) => x,
            None => FeatureExtractor::new(self.net.features.clone(), self.backend)
                .map_err(|e| backend_err(self.kind, self.backend, e))?,
        };
        let out = f(&mut x)
            .map_err(|e| crate::Error::from_gpu("input", self.kind.name(), self.backend, e));
        self.pool.lock().unwrap_or_else(|e| e.into_inner()).push(x);
        out
    }
}

/// Starting a backend failed: a device error, or (not a device fault) an invalid `backend`.
fn backend_err(kind: Matcher, backend: Backend, e: uw_gpu::Error) -> crate::Error {
    crate::Error::from_gpu("backend", kind.name(), backend, e)
}

/// A learned estimator from names as a user gives them: `matcher` (`mc-cnn-fast`, ...),
/// `model` (none: shipped default; a shipped model's name; or a features ONNX path), `head`
/// (ms-cnn-fcn with a features path: the head ONNX path), `backend` (`auto`, ...),
/// `aggregate` (`none`, `sgm`; none: [`default_aggregate`]). A shipped model aggregated by SGM
/// gets its [`tuned_decision`] when it has one.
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
        return Err(CoreError::invalid(
            "head",
            format!(
                "{h}: a head file goes with a features file; give model= (the features ONNX) too"
            ),
        )
        .into());
    }
    cfg.backend = parse_backend(backend)?;
    if let Some(a) = aggregate {
        cfg.aggregate = a.parse()?;
    }
    let mut est = CnnEstimator::new(&cfg)?;
    if let ModelSource::Shipped(name) = &cfg.model {
        let name = name.as_deref().unwrap_or(default_model(kind));
        if let Some(d) = tuned_decision(name).filter(|d| d.aggregate == cfg.aggregate) {
            est.decision = d;
        }
    }
    Ok(est)
}

/// The decision tuned for a shipped model on validation renders of the suite's bubble matrix
/// (`crates/uw-eval/examples/tune_cnn.rs`: SGM's P1/P2 and the quantisation by the lowest mean
/// bad-2 with missing pixels counted, then a confidence model fitted on training renders with
/// the densest threshold as clean as census SGM on the validation renders); `None` for a model
/// not tuned (it keeps [`Decision::new`]). `docs/results/learned-bubbles.md` has the runs.
pub fn tuned_decision(model: &str) -> Option<Decision> {
    let _ = model;
    None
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
            "aggregate": self.decision.aggregate.name(),
            "sgm_p1": self.decision.sgm.p1,
            "sgm_p2": self.decision.sgm.p2,
            "quantisation": self.decision.quantisation,
            "confidence_threshold": self.decision.confidence.map(|c| c.threshold),
        })
    }

    fn estimate(&self, pair: &MatchPair<'_>) -> Result<DisparityResult> {
        let (w, h) = pair.left.dimensions();
        match self.costs(pair)? {
            Some(costs) => self.decide(&costs, pair),
            None => Ok(DisparityResult {
                disparity: FloatImage::from_pixel(w, h, Luma([f32::INFINITY])),
                confidence: FloatImage::new(w, h),
                vertical: None,
            }),
        }
    }
}

impl CnnEstimator {
    /// Decides `costs` ([`Self::costs`] of the same pair) with [`Self::decision`].
    pub fn decide(&self, costs: &CostBox, pair: &MatchPair<'_>) -> Result<DisparityResult> {
        self.decision.decide(costs, pair)
    }
}

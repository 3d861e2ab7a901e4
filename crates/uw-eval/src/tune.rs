//! Tuning the learned matchers' decision (SGM penalties, cost quantisation, the confidence
//! model and its threshold) on renders of the suite's kind of scenes, **never on evaluation
//! seeds**.
//!
//! # Cases and seeds
//!
//! [`matrix`] lays out the suite's bubble matrix (objects × depths × the bubble conditions,
//! none included, the pattern on) with the seeds of a training or validation split:
//! `split start + 900 000 + k`, `k` the case's position (training 1 900 000 +, validation
//! 2 900 000 +; clear of the stereo trainings' scenes and validation triplets). Any other split
//! is refused, so a threshold can only come from validation (or training) renders. A case is
//! rendered once into its own folder ([`load_or_render`]) and read back later.
//!
//! # Decisions from one set of costs
//!
//! The network's cost volume is the expensive part; deciding it is cheap. [`Replay`] wraps a
//! [`CnnEstimator`] as a pipeline stage that computes a pair's costs once and decides them with
//! whatever [`Decision`] it holds now, so a grid of SGM settings or confidence thresholds runs
//! through the whole pipeline (triangulation, outliers, the suite's scoring) at the cost of
//! one network pass per case. It also keeps each decision's [`Cues`] for fitting.
//!
//! # The confidence model
//!
//! [`samples`] labels every decided target pixel of a case: right when it is within 2 px of the
//! true disparity and the target is not hidden there (the simulator's rectified bubble
//! coverage below 0.5), wrong otherwise. [`fit_logistic`] fits a logistic model of the cues to
//! training cases; [`choose_threshold`] picks its threshold on validation cases: the lowest
//! probability that keeps the pooled share of wrong kept pixels at or below a target (the
//! classical matcher's on the same cases, in `examples/tune_cnn.rs`).

use std::path::Path;
use std::sync::{Arc, Mutex};

use crate::error::Result;
use image::GrayImage;
use nalgebra::{DMatrix, DVector};
use uw_core::error::Error as CoreError;
use uw_core::rig::Rig;
use uw_core::stereo::DisparityResult;
use uw_core::stereo::decide::{CostBox, Cues, NUM_CUES, cues};
use uw_pipeline::estimate::cnn::{CnnEstimator, Decision};
use uw_pipeline::estimate::{DisparityEstimator, MatchPair};
use uw_pipeline::{Reconstruction, StereoInput};
use uw_sim::datagen::Split;
use uw_sim::scene::{BubblePreset, PatternKind, SceneKind, SceneSpec, render_scene, write_scene};

use crate::score::GroundTruth;

/// Offset of the tuning seeds inside their split (see the module documentation).
pub const SEED_OFFSET: u64 = 900_000;

/// The bubble conditions of the matrix, in seed order.
pub const CONDITIONS: [BubblePreset; 5] = [
    BubblePreset::None,
    BubblePreset::LittleNear,
    BubblePreset::LittleFar,
    BubblePreset::MuchNear,
    BubblePreset::MuchFar,
];

/// One scene of the tuning matrix.
#[derive(Debug, Clone, PartialEq)]
pub struct TuneCase {
    /// Folder name: `<object>_<depth>m_<bubbles>_<seed>`.
    pub name: String,
    /// The bubble condition.
    pub bubbles: BubblePreset,
    /// The scene.
    pub spec: SceneSpec,
}

/// The suite-like matrix `objects × depths × CONDITIONS` (pattern on) with seeds of `split`
/// (training or validation only: any other split, the evaluation one above all, is refused),
/// at `size` with `supersample`.
pub fn matrix(
    split: Split,
    objects: &[SceneKind],
    depths_m: &[f64],
    size: (u32, u32),
    supersample: u32,
) -> Result<Vec<TuneCase>> {
    if !matches!(split, Split::Train | Split::Validation) {
        return Err(CoreError::invalid(
            "split",
            format!(
                "tuning renders {} seeds only from the train or validation split; the {} split is not for tuning",
                split.name(),
                split.name()
            ),
        ).into());
    }
    let mut out = Vec::new();
    for kind in objects {
        for &depth in depths_m {
            for bubbles in CONDITIONS {
                let seed = split.seed(SEED_OFFSET + out.len() as u64)?;
                split.check(seed)?;
                let mut spec = SceneSpec::new(kind.clone(), depth);
                spec.pattern = PatternKind::Wave;
                spec.bubbles = bubbles;
                spec.seed = seed;
                spec.size = Some(size);
                spec.supersample = supersample;
                let name = format!("{}_{depth:.2}m_{}_{seed}", kind.name(), bubbles.name());
                out.push(TuneCase { name, bubbles, spec });
            }
        }
    }
    Ok(out)
}

/// A case ready to reconstruct: its rig, input (the true masks as the input masks, as the suite
/// runs it), truth and the rectified bubble coverage of the left view (0..255).
#[derive(Debug, Clone)]
pub struct LoadedCase {
    /// The case.
    pub case: TuneCase,
    /// The scene's rig.
    pub rig: Rig,
    /// Raw images and true masks.
    pub input: StereoInput,
    /// Truth for scoring.
    pub truth: GroundTruth,
    /// `bubble_alpha_rect.png`: bubble coverage of the rectified left view.
    pub hidden: GrayImage,
}

/// Reads the case from `root/<name>/` when its `scene.json` holds the same spec, else renders
/// it there first (through a temporary folder, so an interrupted render leaves nothing that
/// looks complete).
pub fn load_or_render(case: &TuneCase, root: &Path, rig: &Rig) -> Result<LoadedCase> {
    let dir = root.join(&case.name);
    let want = serde_json::to_value(&case.spec).expect("a scene spec serialises");
    let same = std::fs::read_to_string(dir.join("scene.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .is_some_and(|v| v["spec"] == want);
    if !same {
        let r = render_scene(rig, &case.spec)?;
        let tmp = dir.with_extension("partial");
        let _ = std::fs::remove_dir_all(&tmp);
        write_scene(&r, &tmp)?;
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::rename(&tmp, &dir)
            .map_err(|source| CoreError::Io { path: dir.clone(), source })?;
    }
    let (rig, input, truth) = crate::load_scene_dir(&dir)?;
    let p = dir.join("bubble_alpha_rect.png");
    let hidden = image::open(&p).map_err(|source| CoreError::Image { path: p, source })?.to_luma8();
    Ok(LoadedCase { case: case.clone(), rig, input, truth, hidden })
}

/// What [`Replay`] kept of its last decision: the decided map before the confidence drop and
/// its cues.
#[derive(Debug, Clone)]
pub struct Decided {
    /// The decision's map (before any confidence model is applied).
    pub result: DisparityResult,
    /// The cues of its pixels.
    pub cues: Cues,
}

/// A learned matcher that computes a pair's costs once and decides them with the [`Decision`]
/// it holds now (see the module documentation). Meant for one pair at a time: a pair with
/// other images or another range recomputes the costs.
#[derive(Debug)]
pub struct Replay {
    net: Arc<CnnEstimator>,
    decision: Mutex<Decision>,
    costs: Mutex<Option<(u64, Option<CostBox>)>>,
    last: Mutex<Option<Decided>>,
}

/// A cheap fingerprint of a match pair (sizes, range, a sample of pixels): enough to tell the
/// pairs of a tuning run apart.
fn fingerprint(pair: &MatchPair<'_>) -> u64 {
    let mut h = uw_core::digest::Fnv1a::new();
    let mut eat = |v: u64| h.update_u64(v);
    let (w, hh) = pair.left.dimensions();
    eat(u64::from(w));
    eat(u64::from(hh));
    eat(pair.range.0 as u64);
    eat(u64::from(pair.range.1));
    for img in [pair.left, pair.right] {
        for v in img.as_raw().iter().step_by(97) {
            eat(u64::from(*v));
        }
    }
    if let Some(m) = pair.mask {
        for v in m.as_raw().iter().step_by(89) {
            eat(u64::from(*v));
        }
    }
    h.finish()
}

impl Replay {
    /// Wraps `net` (its own decision is not used).
    pub fn new(net: Arc<CnnEstimator>) -> Self {
        let decision = net.decision.clone();
        Replay {
            net,
            decision: Mutex::new(decision),
            costs: Mutex::new(None),
            last: Mutex::new(None),
        }
    }

    /// The decision the next estimate uses.
    pub fn set_decision(&self, d: Decision) {
        *self.decision.lock().unwrap_or_else(|e| e.into_inner()) = d;
    }

    /// The last decision's map and cues (`None` before the first estimate or when nothing was
    /// searched).
    pub fn last(&self) -> Option<Decided> {
        self.last.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }
}

impl DisparityEstimator for Replay {
    fn name(&self) -> &str {
        self.net.name()
    }

    fn details(&self) -> serde_json::Value {
        self.net.details()
    }

    fn estimate(&self, pair: &MatchPair<'_>) -> uw_pipeline::Result<DisparityResult> {
        let key = fingerprint(pair);
        let costs = {
            let mut slot = self.costs.lock().unwrap_or_else(|e| e.into_inner());
            if slot.as_ref().is_none_or(|(k, _)| *k != key) {
                *slot = Some((key, self.net.costs(pair)?));
            }
            slot.as_ref().expect("just filled").1.clone()
        };
        let (w, h) = pair.left.dimensions();
        let Some(costs) = costs else {
            *self.last.lock().unwrap_or_else(|e| e.into_inner()) = None;
            return Ok(DisparityResult {
                disparity: uw_core::pfm::FloatImage::from_pixel(w, h, image::Luma([f32::INFINITY])),
                confidence: uw_core::pfm::FloatImage::new(w, h),
                vertical: None,
            });
        };
        let d = self.decision.lock().unwrap_or_else(|e| e.into_inner()).clone();
        let plain = Decision { confidence: None, ..d.clone() };
        let mut out = plain.decide(&costs, pair)?;
        let c = cues(&costs, &out, pair.left)?;
        *self.last.lock().unwrap_or_else(|e| e.into_inner()) =
            Some(Decided { result: out.clone(), cues: c.clone() });
        if let Some(m) = &d.confidence {
            m.validate()?;
            m.apply(&c, &mut out);
        }
        Ok(out)
    }
}

/// Labelled cues of one case: every decided pixel inside the true target mask with a finite
/// truth, at most `max` of them (an even stride over the box).
#[derive(Debug, Clone, Default)]
pub struct Samples {
    /// One row of cues per pixel.
    pub cues: Vec<[f32; NUM_CUES]>,
    /// Whether the pixel's disparity is right (within 2 px, target not hidden).
    pub good: Vec<bool>,
}

impl Samples {
    /// Appends `other`.
    pub fn extend(&mut self, other: Samples) {
        self.cues.extend(other.cues);
        self.good.extend(other.good);
    }
}

/// The labelled cues of a decided case (see [`Samples`]); `recon` supplies the rectified true
/// mask, `truth` the disparity and `hidden` the bubble coverage (same rectified frame).
pub fn samples(
    decided: &Decided,
    recon: &Reconstruction,
    truth: &GroundTruth,
    hidden: &GrayImage,
    max: usize,
) -> Result<Samples> {
    let gt = truth.disparity.as_ref().ok_or_else(|| {
        CoreError::invalid("truth", "the case has no true disparity (disparity.pfm)")
    })?;
    let mask = recon.truth_mask.as_ref().or(recon.rectified_mask.as_ref());
    let (w, _) = gt.dimensions();
    if gt.dimensions() != decided.result.disparity.dimensions()
        || hidden.dimensions() != gt.dimensions()
    {
        return Err(CoreError::Mismatch(format!(
            "truth {:?}, disparity {:?}, bubble coverage {:?}",
            gt.dimensions(),
            decided.result.disparity.dimensions(),
            hidden.dimensions()
        ))
        .into());
    }
    let c = &decided.cues;
    let mut idx = Vec::new();
    for y in 0..c.height {
        for x in 0..c.width {
            let (gx, gy) = (c.x0 + x, c.y0 + y);
            let j = gy * w as usize + gx;
            let on = mask.is_none_or(|m| m.as_raw()[j] != 0);
            if on && gt.as_raw()[j].is_finite() && !c.at(x, y)[0].is_nan() {
                idx.push((x, y, j));
            }
        }
    }
    let step = idx.len().div_ceil(max.max(1)).max(1);
    let mut s = Samples::default();
    for &(x, y, j) in idx.iter().step_by(step) {
        let d = decided.result.disparity.as_raw()[j];
        let right = (d - gt.as_raw()[j]).abs() <= 2.0 && hidden.as_raw()[j] < 128;
        s.cues.push(*c.at(x, y));
        s.good.push(right);
    }
    Ok(s)
}

/// Fits `p(good) = sigmoid(bias + w · x)` by Newton's method (iteratively reweighted least
/// squares) on standardised cues with an L2 penalty `l2` on the weights (not the bias);
/// returns `(bias, weights)` for the raw cues. Errors without both kinds of label.
pub fn fit_logistic(s: &Samples, l2: f64, iterations: usize) -> Result<(f32, [f32; NUM_CUES])> {
    let n = s.cues.len();
    let pos = s.good.iter().filter(|&&g| g).count();
    if n == 0 || pos == 0 || pos == n {
        return Err(CoreError::invalid(
            "samples",
            format!("{n} samples with {pos} right ones: a fit needs both right and wrong pixels"),
        )
        .into());
    }
    let k = NUM_CUES;
    let mut mean = [0f64; NUM_CUES];
    let mut sd = [0f64; NUM_CUES];
    for r in &s.cues {
        for i in 0..k {
            mean[i] += f64::from(r[i]) / n as f64;
        }
    }
    for r in &s.cues {
        for i in 0..k {
            sd[i] += (f64::from(r[i]) - mean[i]).powi(2) / n as f64;
        }
    }
    let sd: Vec<f64> = sd.iter().map(|v| v.sqrt().max(1e-9)).collect();
    let x = DMatrix::from_fn(n, k + 1, |r, c| {
        if c == 0 { 1.0 } else { (f64::from(s.cues[r][c - 1]) - mean[c - 1]) / sd[c - 1] }
    });
    let y = DVector::from_fn(n, |r, _| if s.good[r] { 1.0 } else { 0.0 });
    let mut beta = DVector::<f64>::zeros(k + 1);
    for _ in 0..iterations {
        let z = &x * &beta;
        let p = z.map(|v| 1.0 / (1.0 + (-v).exp()));
        let wts = p.map(|v| (v * (1.0 - v)).max(1e-9));
        let mut grad = x.transpose() * (&y - &p);
        let mut hess = DMatrix::<f64>::zeros(k + 1, k + 1);
        for r in 0..n {
            let row = x.row(r);
            hess += row.transpose() * row * wts[r];
        }
        for i in 1..=k {
            grad[i] -= l2 * beta[i];
            hess[(i, i)] += l2;
        }
        let Some(step) = hess.lu().solve(&grad) else {
            return Err(CoreError::Numerical("logistic fit: singular Hessian".into()).into());
        };
        beta += &step;
        if step.amax() < 1e-8 {
            break;
        }
    }
    let mut weights = [0f32; NUM_CUES];
    let mut bias = beta[0];
    for i in 0..k {
        weights[i] = (beta[i + 1] / sd[i]) as f32;
        bias -= beta[i + 1] * mean[i] / sd[i];
    }
    Ok((bias as f32, weights))
}

/// One point of the threshold curve: keeping the pixels with `p >= threshold` keeps `kept` of
/// them, `wrong` of which are wrong.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ThresholdPoint {
    /// The smallest kept probability.
    pub threshold: f32,
    /// Share of the decided pixels kept, `0..=1`.
    pub kept: f64,
    /// Share of the kept pixels that are wrong, `0..=1`.
    pub wrong: f64,
}

/// The threshold curve of `probabilities` / `good` at the thresholds `0, 0.02, ..., 0.98`.
pub fn threshold_curve(probabilities: &[f32], good: &[bool]) -> Vec<ThresholdPoint> {
    (0..50)
        .map(|i| {
            let t = i as f32 * 0.02;
            let (mut kept, mut wrong) = (0usize, 0usize);
            for (&p, &g) in probabilities.iter().zip(good) {
                if p >= t {
                    kept += 1;
                    wrong += usize::from(!g);
                }
            }
            let n = probabilities.len().max(1) as f64;
            ThresholdPoint {
                threshold: t,
                kept: kept as f64 / n,
                wrong: if kept > 0 { wrong as f64 / kept as f64 } else { 0.0 },
            }
        })
        .collect()
}

/// The lowest threshold of [`threshold_curve`] whose share of wrong kept pixels is at most
/// `max_wrong` (the densest that is as clean as asked); `None` if no threshold gets there.
pub fn choose_threshold(
    probabilities: &[f32],
    good: &[bool],
    max_wrong: f64,
) -> Option<ThresholdPoint> {
    threshold_curve(probabilities, good).into_iter().find(|p| p.wrong <= max_wrong && p.kept > 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_matrix_refuses_evaluation_seeds_and_keeps_its_seeds_in_the_split() {
        // Properties: the validation matrix's seeds are validation seeds 2 900 000 + k, one
        // per case, unique; the training one's are training seeds; the evaluation split (the
        // suite's) and the test split are refused with a message naming the split.
        let v = matrix(
            Split::Validation,
            &[SceneKind::Fish, SceneKind::Head],
            &[0.5, 0.6],
            (64, 48),
            1,
        )
        .unwrap();
        assert_eq!(v.len(), 2 * 2 * 5);
        for (k, c) in v.iter().enumerate() {
            assert_eq!(c.spec.seed, 2_900_000 + k as u64);
            assert_eq!(Split::of(c.spec.seed), Some(Split::Validation));
        }
        let t = matrix(Split::Train, &[SceneKind::Board], &[0.6], (64, 48), 1).unwrap();
        assert!(t.iter().all(|c| Split::of(c.spec.seed) == Some(Split::Train)));
        for s in [Split::Evaluation, Split::Test] {
            let e = matrix(s, &[SceneKind::Fish], &[0.6], (64, 48), 1).unwrap_err().to_string();
            assert!(e.contains(s.name()) && e.contains("not for tuning"), "{e}");
        }
    }

    #[test]
    fn the_logistic_fit_recovers_a_known_model_and_the_threshold_meets_its_target() {
        // Properties: labels drawn from p = sigmoid(1 - 2 x0 + 0.5 x3) on 20 000 deterministic
        // points are fitted to within 0.15 of each true coefficient (the others near 0); the
        // chosen threshold is the lowest whose kept share of wrong pixels is at most the
        // target, and no threshold reaches an impossible target.
        let mut s = Samples::default();
        let mut rng = uw_core::rng::Rng::new(7);
        for _ in 0..20_000 {
            let mut c = [0f32; NUM_CUES];
            for v in &mut c {
                *v = rng.range(-2.0, 2.0) as f32;
            }
            let z = 1.0 - 2.0 * c[0] + 0.5 * c[3];
            let p = 1.0 / (1.0 + (-z).exp());
            s.good.push(rng.uniform() < f64::from(p));
            s.cues.push(c);
        }
        let (b, w) = fit_logistic(&s, 1e-3, 30).unwrap();
        let want = [-2.0, 0.0, 0.0, 0.5, 0.0, 0.0];
        assert!((b - 1.0).abs() < 0.15, "bias {b}");
        for i in 0..NUM_CUES {
            assert!((w[i] - want[i]).abs() < 0.15, "weight {i}: {} vs {}", w[i], want[i]);
        }
        let p: Vec<f32> = s
            .cues
            .iter()
            .map(|c| 1.0 / (1.0 + (-(b + w.iter().zip(c).map(|(a, x)| a * x).sum::<f32>())).exp()))
            .collect();
        let curve = threshold_curve(&p, &s.good);
        let pick = choose_threshold(&p, &s.good, 0.1).unwrap();
        assert!(pick.wrong <= 0.1 && pick.kept > 0.2, "{pick:?}");
        let i = curve.iter().position(|q| q.threshold == pick.threshold).unwrap();
        assert!(i == 0 || curve[i - 1].wrong > 0.1, "not the lowest: {:?}", curve[i - 1]);
        assert!(choose_threshold(&p, &s.good, -0.5).is_none());
        let one_kind = Samples { cues: s.cues[..10].to_vec(), good: vec![true; 10] };
        assert!(fit_logistic(&one_kind, 1e-3, 5).unwrap_err().to_string().contains("both"));
    }
}

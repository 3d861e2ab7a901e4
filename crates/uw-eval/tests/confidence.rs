//! The learned matchers' confidence on rendered bubble scenes: fitted on training renders, its
//! threshold chosen on validation renders (`uw_eval::tune`), it drops the pixels that matched a
//! bubble in front of the target and keeps most of the right ones.

use std::sync::Arc;

use uw_core::stereo::decide::ConfidenceModel;
use uw_eval::tune::{self, LoadedCase, Replay, Samples};
use uw_pipeline::estimate::cnn::uw_gpu::{Backend, Matcher};
use uw_pipeline::estimate::cnn::{Aggregate, CnnConfig, CnnEstimator, ModelSource};
use uw_pipeline::{DisparityEstimator, Pipeline, ReconstructOptions, Reconstruction};
use uw_sim::datagen::Split;
use uw_sim::scene::{BubblePreset, SceneKind};

fn cases(split: Split, dir: &std::path::Path) -> Vec<LoadedCase> {
    let rig = uw_core::presets::builtin_rig("housing").unwrap();
    tune::matrix(split, &[SceneKind::Fish], &[0.5], (192, 144), 1)
        .unwrap()
        .iter()
        .filter(|c| c.bubbles != BubblePreset::None)
        .map(|c| tune::load_or_render(c, dir, &rig).unwrap())
        .collect()
}

fn run(c: &LoadedCase, r: &Arc<Replay>) -> Reconstruction {
    let opts = ReconstructOptions {
        min_depth_m: 0.3,
        max_depth_m: 0.9,
        working_depth_m: c.truth.depth_m,
        mesh: false,
        ..Default::default()
    };
    Pipeline::new(opts)
        .with_estimator(Arc::clone(r) as Arc<dyn DisparityEstimator>)
        .reconstruct(&c.rig, &c.input, &mut |_, _| {})
        .unwrap()
}

/// `(bubble, right, decided)`: decided target pixels that matched something in front of the
/// target where a bubble hides it (disparity > truth + 2 px, coverage >= 0.5), those within
/// 2 px of the truth and not hidden, and all decided target pixels.
fn counts(recon: &Reconstruction, c: &LoadedCase) -> (usize, usize, usize) {
    let gt = c.truth.disparity.as_ref().unwrap();
    let mask = recon.truth_mask.as_ref().unwrap();
    let (mut bubble, mut right, mut n) = (0, 0, 0);
    for (j, &d) in recon.disparity.disparity.as_raw().iter().enumerate() {
        let t = gt.as_raw()[j];
        if !(d.is_finite() && t.is_finite() && mask.as_raw()[j] != 0) {
            continue;
        }
        n += 1;
        let hidden = c.hidden.as_raw()[j] >= 128;
        bubble += usize::from(hidden && d > t + 2.0);
        right += usize::from(!hidden && (d - t).abs() <= 2.0);
    }
    (bubble, right, n)
}

#[test]
fn the_confidence_drops_pixels_matched_on_bubbles() {
    // Property: random-weight MC-CNN-fast + SGM on a fish at 0.5 m behind the four bubble
    // presets (192x144) keeps pixels whose disparity is a bubble's (in front of the target
    // where a bubble hides it); a confidence model fitted on the training renders, with the
    // threshold that halves the validation renders' share of wrong pixels, drops most of those
    // bubble pixels (at most 40 % kept; measured 91 -> 14, 15 %) while keeping most of the right
    // ones (at least 45 %; measured 7354 -> 4460, 61 %).
    let dir = std::env::temp_dir().join(format!("uw-confidence-test-{}", std::process::id()));
    let train = cases(Split::Train, &dir);
    let val = cases(Split::Validation, &dir);
    let cfg = CnnConfig {
        kind: Matcher::McCnnFast,
        model: ModelSource::Random(1),
        backend: Backend::Cpu,
        aggregate: Aggregate::Sgm,
    };
    let net = Arc::new(CnnEstimator::new(&cfg).unwrap());
    let mut fit = Samples::default();
    for c in &train {
        let r = Arc::new(Replay::new(Arc::clone(&net)));
        let recon = run(c, &r);
        fit.extend(tune::samples(&r.last().unwrap(), &recon, &c.truth, &c.hidden, 5000).unwrap());
    }
    let (bias, weights) = tune::fit_logistic(&fit, 1e-3, 30).unwrap();
    let probe = ConfidenceModel { bias, weights, threshold: 0.0 };
    let replays: Vec<Arc<Replay>> =
        val.iter().map(|_| Arc::new(Replay::new(Arc::clone(&net)))).collect();
    let mut held = Samples::default();
    let mut before = (0, 0, 0);
    for (c, r) in val.iter().zip(&replays) {
        let recon = run(c, r);
        held.extend(tune::samples(&r.last().unwrap(), &recon, &c.truth, &c.hidden, 5000).unwrap());
        let k = counts(&recon, c);
        before = (before.0 + k.0, before.1 + k.1, before.2 + k.2);
    }
    let p: Vec<f32> = held.cues.iter().map(|c| probe.probability(c)).collect();
    let wrong = held.good.iter().filter(|&&g| !g).count() as f64 / held.good.len() as f64;
    let pick = tune::choose_threshold(&p, &held.good, wrong / 2.0)
        .expect("a threshold halves the wrong share");
    let model = ConfidenceModel { threshold: pick.threshold, ..probe };
    let mut after = (0, 0, 0);
    for (c, r) in val.iter().zip(&replays) {
        let mut d = net.decision.clone();
        d.confidence = Some(model);
        r.set_decision(d);
        let k = counts(&run(c, r), c);
        after = (after.0 + k.0, after.1 + k.1, after.2 + k.2);
    }
    let _ = std::fs::remove_dir_all(&dir);
    assert!(before.0 >= 20, "too few bubble pixels to test: {before:?}");
    let bubble_kept = after.0 as f64 / before.0 as f64;
    let right_kept = after.1 as f64 / before.1 as f64;
    assert!(
        bubble_kept <= 0.4,
        "bubble pixels kept {bubble_kept:.3} ({before:?} -> {after:?}, threshold {pick:?})"
    );
    assert!(
        right_kept >= 0.45,
        "right pixels kept {right_kept:.3} ({before:?} -> {after:?}, threshold {pick:?})"
    );
}

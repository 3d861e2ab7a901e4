//! The learned matchers as a pipeline stage (`uw_pipeline::estimate::cnn`): accuracy with
//! random weights on a pair of known disparity, the mask crop, per-pixel bounds, threads, and
//! the errors for bad models. None of these needs trained (or shipped) weights.

use image::{GrayImage, Luma, RgbImage};
use std::path::PathBuf;
use uw_core::rng::Rng;
use uw_core::stereo::{DisparityBounds, DisparityResult};
use uw_pipeline::estimate::cnn::uw_gpu::{Backend, Matcher, Network, StereoNet};
use uw_pipeline::estimate::cnn::{Aggregate, CnnConfig, CnnEstimator, ModelSource, parse_backend};
use uw_pipeline::estimate::{DisparityEstimator, MatchPair};

const W: u32 = 112;
const H: u32 = 72;
/// Disparity of the background and of the raised square.
const D_BACK: u32 = 8;
const D_SQUARE: u32 = 15;
const RANGE: (i32, u32) = (0, 24);

fn in_square(x: i64, y: i64) -> bool {
    (48..84).contains(&x) && (20..52).contains(&y)
}

/// A random-dot pair (2x2 dots) of a plane at disparity 8 with a square at disparity 15 in
/// front of it; returns left, right and the truth of the left pixels (`inf` where the left pixel
/// is occluded in the right image).
fn dot_pair() -> (GrayImage, GrayImage, Vec<f32>) {
    let mut rng = Rng::new(7);
    let tex = |rng: &mut Rng| -> Vec<u8> {
        (0..(W as usize / 2 + 40) * (H as usize / 2 + 1))
            .map(|_| rng.range(0.0, 255.0) as u8)
            .collect()
    };
    let (tb, ts) = (tex(&mut rng), tex(&mut rng));
    let tw = W as usize / 2 + 40;
    let at = |t: &[u8], x: i64, y: i64| t[(y as usize / 2) * tw + (x.max(0) as usize / 2)];
    let left = GrayImage::from_fn(W, H, |x, y| {
        let (x, y) = (x as i64, y as i64);
        Luma([if in_square(x, y) { at(&ts, x, y) } else { at(&tb, x, y) }])
    });
    // Right pixel xr sees the square where xr + 15 is in it, else the plane at xr + 8.
    let right = GrayImage::from_fn(W, H, |x, y| {
        let (x, y) = (x as i64, y as i64);
        Luma([if in_square(x + D_SQUARE as i64, y) {
            at(&ts, x + D_SQUARE as i64, y)
        } else {
            at(&tb, x + D_BACK as i64, y)
        }])
    });
    let truth = (0..H as i64)
        .flat_map(|y| (0..W as i64).map(move |x| (x, y)))
        .map(|(x, y)| {
            if in_square(x, y) {
                D_SQUARE as f32
            } else if in_square(x - D_BACK as i64 + D_SQUARE as i64, y) {
                f32::INFINITY // occluded by the square in the right image
            } else {
                D_BACK as f32
            }
        })
        .collect();
    (left, right, truth)
}

fn estimator(kind: Matcher, aggregate: Aggregate) -> CnnEstimator {
    CnnEstimator::new(&CnnConfig {
        kind,
        model: ModelSource::Random(11),
        backend: Backend::Cpu,
        aggregate,
    })
    .unwrap()
}

fn run(
    e: &CnnEstimator,
    l: &GrayImage,
    r: &GrayImage,
    mask: Option<&GrayImage>,
    bounds: Option<&DisparityBounds>,
) -> DisparityResult {
    let (lc, rc) = (RgbImage::new(l.width(), l.height()), RgbImage::new(l.width(), l.height()));
    let pair = MatchPair {
        left: l,
        right: r,
        left_rgb: &lc,
        right_rgb: &rc,
        range: RANGE,
        mask,
        bounds,
        geometry: None,
    };
    e.estimate(&pair).unwrap()
}

/// (bad-1 % of the estimated scored pixels, density % of the scored pixels): scored are the
/// non-occluded pixels whose truth is inside the searched range (x >= truth + 1).
fn score(d: &DisparityResult, truth: &[f32]) -> (f64, f64) {
    let (mut n, mut est, mut bad) = (0, 0, 0);
    for (i, (&t, &v)) in truth.iter().zip(d.disparity.as_raw()).enumerate() {
        let x = i % W as usize;
        if !t.is_finite() || x < t as usize + 1 {
            continue;
        }
        n += 1;
        if v.is_finite() {
            est += 1;
            bad += usize::from((v - t).abs() > 1.0);
        }
    }
    (100.0 * bad as f64 / est.max(1) as f64, 100.0 * est as f64 / n as f64)
}

/// Random MC-CNN-fast convolutions are a usable descriptor: on the random-dot pair, both
/// aggregations find the known disparity with bad-1 below 5 % of the estimated pixels and a
/// density above 60 % (measured: see the eprintln; a cost of the wrong sign, a volume read at the
/// wrong disparity or a broken left-right check all give bad-1 above 50 % or density near 0).
#[test]
fn random_mc_cnn_fast_finds_the_known_disparity_with_both_aggregations() {
    let (l, r, truth) = dot_pair();
    for agg in [Aggregate::None, Aggregate::Sgm] {
        let d = run(&estimator(Matcher::McCnnFast, agg), &l, &r, None, None);
        let (bad1, density) = score(&d, &truth);
        eprintln!("{agg:?}: bad-1 {bad1:.2} %, density {density:.1} %");
        assert!(bad1 < 5.0 && density > 60.0, "{agg:?}: bad-1 {bad1:.2} %, density {density:.1} %");
        assert!(d.confidence.as_raw().iter().all(|c| (0.0..=1.0).contains(c)));
    }
}

fn disc_mask() -> GrayImage {
    GrayImage::from_fn(W, H, |x, y| {
        let (dx, dy) = (x as f32 - 66.0, y as f32 - 36.0);
        Luma([if dx * dx + dy * dy < 22.0 * 22.0 { 255 } else { 0 }])
    })
}

/// The mask crop changes nothing inside the mask: on the CPU reference backend, the disparity
/// and confidence of the cropped run equal the uncropped run's bit for bit (tolerance 0: the crop
/// keeps every input pixel a box feature reads, the receptive-field margin, so every sum is the
/// same in the same order), for every net (ms-cnn's dilated branch and edge-padded pool check
/// the margin) and both aggregations; outside the mask there is no disparity.
#[test]
fn mask_crop_equals_the_uncropped_run_inside_the_mask() {
    let (l, r, _) = dot_pair();
    let mask = disc_mask();
    for kind in [Matcher::McCnnFast, Matcher::MsCnnLin, Matcher::MsCnnFcn] {
        for agg in [Aggregate::None, Aggregate::Sgm] {
            // SGM's speckle filter off: a random fcn head's matches are scattered enough for it
            // to remove every one, which would make the comparison vacuous.
            let mut cropped = estimator(kind, agg);
            cropped.decision.sgm.speckle_size = 0;
            let mut whole = estimator(kind, agg);
            whole.decision.sgm.speckle_size = 0;
            whole.crop = false;
            let (a, b) =
                (run(&cropped, &l, &r, Some(&mask), None), run(&whole, &l, &r, Some(&mask), None));
            let mut finite = 0;
            for (i, &m) in mask.as_raw().iter().enumerate() {
                let (da, db) = (a.disparity.as_raw()[i], b.disparity.as_raw()[i]);
                if m == 0 {
                    assert!(
                        da.is_infinite() && a.confidence.as_raw()[i] == 0.0,
                        "{kind:?} {agg:?}: pixel {i} outside the mask has {da}"
                    );
                } else {
                    assert!(
                        da.to_bits() == db.to_bits()
                            && a.confidence.as_raw()[i] == b.confidence.as_raw()[i],
                        "{kind:?} {agg:?}: pixel {i}: {da} vs {db}"
                    );
                    finite += usize::from(da.is_finite());
                }
            }
            // Not a vacuous comparison (a random fcn head with winner-take-all keeps the fewest:
            // about 250 of the disc's 1500 pixels).
            assert!(finite > 100, "{kind:?} {agg:?}: only {finite} pixels matched in the mask");
        }
    }
}

/// Per-pixel bounds are never violated: with windows that exclude the truth on half of the
/// image ([0, 4] on the left half, [truth - 2, truth + 1] elsewhere, empty on one row), every
/// finite disparity lies inside its pixel's `[floor(lo), ceil(hi)]` (winner-take-all: exactly,
/// its parabola never leaves the window; SGM: within its documented 0.5 px sub-pixel slack),
/// and pixels with an empty window get none.
#[test]
fn per_pixel_bounds_are_never_violated() {
    let (l, r, truth) = dot_pair();
    let mut b = DisparityBounds::uniform(W, H, 0.0, 4.0);
    for (i, t) in truth.iter().enumerate() {
        let (x, y) = (i % W as usize, i / W as usize);
        if y == 30 {
            (b.lo[i], b.hi[i]) = (1.0, 0.0);
        } else if x >= W as usize / 2 {
            let t = if t.is_finite() { *t } else { D_BACK as f32 };
            (b.lo[i], b.hi[i]) = (t - 2.0 + 0.3, t + 1.0 - 0.2);
        }
    }
    for agg in [Aggregate::None, Aggregate::Sgm] {
        let d = run(&estimator(Matcher::McCnnFast, agg), &l, &r, None, Some(&b));
        let slack = if agg == Aggregate::Sgm { 0.5 } else { 0.0 };
        let mut finite = 0;
        for (i, &v) in d.disparity.as_raw().iter().enumerate() {
            if !v.is_finite() {
                continue;
            }
            finite += 1;
            let (lo, hi) = (b.lo[i].floor(), b.hi[i].ceil());
            assert!(lo <= hi, "{agg:?}: pixel {i} has no window but got {v}");
            assert!(
                v >= lo - slack && v <= hi + slack,
                "{agg:?}: pixel {i}: {v} outside [{lo}, {hi}]"
            );
        }
        assert!(finite > 2000, "{agg:?}: {finite}");
    }
}

/// One estimator shared by four threads at once gives every thread the result of a lone call,
/// bit for bit (the extractor pool hands each call its own instance of the same weights).
#[test]
fn shared_between_threads_and_deterministic() {
    let (l, r, _) = dot_pair();
    let e = estimator(Matcher::McCnnFast, Aggregate::Sgm);
    let alone = run(&e, &l, &r, None, None);
    let results: Vec<DisparityResult> = std::thread::scope(|s| {
        let hs: Vec<_> = (0..4).map(|_| s.spawn(|| run(&e, &l, &r, None, None))).collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for d in results {
        assert_eq!(d.disparity.as_raw(), alone.disparity.as_raw());
        assert_eq!(d.confidence.as_raw(), alone.confidence.as_raw());
    }
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("uw-cnn-test-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

fn files(kind: Matcher, features: PathBuf, head: Option<PathBuf>) -> Result<CnnEstimator, String> {
    CnnEstimator::new(&CnnConfig {
        kind,
        model: ModelSource::Files { features, head },
        backend: Backend::Cpu,
        aggregate: Aggregate::None,
    })
    .map_err(|e| e.to_string())
}

/// Bad models and choices are refused, never a panic, and the message names the input and the
/// fix: a missing or garbage features file names its path; a head for a dot-product net, a
/// missing head for ms-cnn-fcn, and a feature network given as the head name the head; an
/// unknown backend lists the backends. Files written from random networks load and report
/// their paths as the model.
#[test]
fn bad_models_are_refused_naming_the_file_and_the_fix() {
    let missing = tmp("no-such.onnx");
    let e = files(Matcher::McCnnFast, missing.clone(), None).unwrap_err();
    assert!(e.contains(&missing.display().to_string()) && e.contains("existing file"), "{e}");
    let garbage = tmp("garbage.onnx");
    std::fs::write(&garbage, b"not an onnx file").unwrap();
    let e = files(Matcher::McCnnFast, garbage.clone(), None).unwrap_err();
    assert!(e.contains(&garbage.display().to_string()), "{e}");

    let net = StereoNet::random(Matcher::MsCnnFcn, 3);
    let (feat, head) = (tmp("fcn-features.onnx"), tmp("fcn-head.onnx"));
    std::fs::write(&feat, net.features.to_onnx().encode()).unwrap();
    let uw_pipeline::estimate::cnn::uw_gpu::Similarity::Mlp(h) = &net.similarity else {
        panic!("fcn has a head")
    };
    std::fs::write(&head, h.to_network().unwrap().to_onnx().encode()).unwrap();
    let ok = files(Matcher::MsCnnFcn, feat.clone(), Some(head.clone())).unwrap();
    assert!(
        ok.model().contains(&feat.display().to_string())
            && ok.model().contains(&head.display().to_string()),
        "{}",
        ok.model()
    );
    assert_eq!(ok.details()["backend"], "cpu");

    let e = files(Matcher::McCnnFast, feat.clone(), Some(head.clone())).unwrap_err();
    assert!(
        e.contains("head") && e.contains("dot product") && e.contains(&head.display().to_string()),
        "{e}"
    );
    let e = files(Matcher::MsCnnFcn, feat.clone(), None).unwrap_err();
    assert!(e.contains("--head"), "{e}");
    let e = files(Matcher::MsCnnFcn, feat.clone(), Some(feat.clone())).unwrap_err();
    assert!(e.contains("`head`") && e.contains(&feat.display().to_string()), "{e}");
    // A 3-channel network is not a grey-image matcher.
    let rgb = tmp("rgb.onnx");
    std::fs::write(&rgb, Network::mc_cnn_fast(3, 8, 2, 1).to_onnx().encode()).unwrap();
    let e = files(Matcher::McCnnFast, rgb.clone(), None).unwrap_err();
    assert!(e.contains(&rgb.display().to_string()) && e.contains("grey"), "{e}");

    let e = parse_backend("cuda").unwrap_err().to_string();
    assert!(e.contains("auto, wgpu, ort or cpu"), "{e}");
    let e = "max".parse::<Aggregate>().unwrap_err().to_string();
    assert!(e.contains("none") && e.contains("sgm"), "{e}");
    std::fs::remove_dir_all(missing.parent().unwrap()).ok();
}

//! The checkerboard detector on renders of the simulator (`uw-sim`: exact refraction through the
//! built-in housing, lens distortion, water and sensor effects), against its truth corners.

use nalgebra::Vector2;
use uw_core::calib::board::Checkerboard;
use uw_core::calib::checkerboard::{Corners, DetectFailure, DetectOptions, detect_checkerboard};
use uw_core::presets::builtin_rig;
use uw_sim::RenderEffects;
use uw_sim::calib::{CalibSetSpec, CameraTruth, render_single_view};

/// 640x512 views of a 9x6 board of 25 mm squares at ~0.6 m behind the flat port.
fn spec(effects: RenderEffects) -> CalibSetSpec {
    let mut s = CalibSetSpec::new(Checkerboard::new(9, 6, 0.025), false);
    s.image_scale = 0.5;
    s.supersample = 4;
    s.effects = effects;
    s
}

/// Per-corner errors against the truth, in the truth's (board-tied) order.
fn errors(c: &Corners, truth: &CameraTruth) -> Vec<f64> {
    c.points
        .iter()
        .zip(&truth.corners_px)
        .map(|(p, t)| {
            let t = t.expect("all corners of a full view are in the image");
            (p - Vector2::new(t[0], t[1])).norm()
        })
        .collect()
}

fn rms(e: &[f64]) -> f64 {
    (e.iter().map(|x| x * x).sum::<f64>() / e.len() as f64).sqrt()
}

#[test]
fn clean_refractive_renders_left_and_right_match_truth_order_with_rms_below_0_1_px() {
    // Views 0 and 1, both cameras: the order is the truth's (so left and right agree) and the
    // RMS error is below the 0.1 px target (max below 0.25 px).
    let rig = builtin_rig("housing").unwrap();
    let spec = spec(RenderEffects::clean());
    for view in 0..2 {
        for right in [false, true] {
            let (img, truth) = render_single_view(&rig, &spec, view, right).unwrap();
            let c = detect_checkerboard(&img, (9, 6), &DetectOptions::default()).unwrap();
            let e = errors(&c, &truth);
            let worst = e.iter().copied().fold(0.0, f64::max);
            assert!(
                rms(&e) < 0.1 && worst < 0.25,
                "view {view} right {right}: rms {} max {worst}",
                rms(&e)
            );
        }
    }
}

#[test]
fn underwater_renders_with_2px_blur_are_found_with_rms_below_0_25_px() {
    // The synth's underwater effects (attenuation, veil, spotlight, vignetting, shot and read
    // noise, gamma) with the optical blur raised to σ = 2 px.
    let rig = builtin_rig("housing").unwrap();
    let spec = spec(RenderEffects { blur_sigma_px: 2.0, ..RenderEffects::underwater() });
    for view in [0, 2] {
        let (img, truth) = render_single_view(&rig, &spec, view, false).unwrap();
        let c = detect_checkerboard(&img, (9, 6), &DetectOptions::default())
            .unwrap_or_else(|e| panic!("view {view}: {e}"));
        let e = rms(&errors(&c, &truth));
        assert!(e < 0.25, "view {view}: rms {e}");
    }
}

#[test]
fn partial_synth_view_is_rejected_with_a_reason() {
    // View 4 (partial_every = 5) has 35-90% of the corners in the left image: never Ok.
    let rig = builtin_rig("housing").unwrap();
    let spec = spec(RenderEffects::underwater());
    let (img, truth) = render_single_view(&rig, &spec, 4, false).unwrap();
    assert!(truth.visible() < 54);
    let err = detect_checkerboard(&img, (9, 6), &DetectOptions::default()).unwrap_err();
    assert!(
        matches!(err, DetectFailure::Incomplete { .. } | DetectFailure::NoStructure { .. }),
        "{err:?}"
    );
}

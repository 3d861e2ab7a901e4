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

/// The shadow fixture (`tests/data/board_with_shadow_640x480.png`, see the README there): a
/// path-traced board tilted ~30° before a grey wall with its hard shadow. The detector used to
/// report "found 55 of 54 corners (a 7x9 grid)": an L-corner of a border square against the
/// white margin passed the circle test at its largest radius, which reached the darker wall.
/// Property: all 54 corners, in the board-tied order, within 0.15 px RMS and 0.4 px max of the
/// corners projected from the fixture's pose (OpenCV's findChessboardCornersSB: 0.144 / 0.25;
/// the pose is given to 4 decimals, which alone moves the projections by up to ~0.03 px).
#[test]
fn shadow_fixture_is_found_with_all_54_corners_in_order() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/board_with_shadow_640x480.png");
    let img = image::open(path).unwrap().to_luma8();
    let c = detect_checkerboard(&img, (9, 6), &DetectOptions::default()).unwrap();
    let r = nalgebra::Matrix3::new(
        0.8846, 0.3501, -0.3080, -0.2203, 0.8959, 0.3857, 0.4110, -0.2734, 0.8697,
    );
    let t = nalgebra::Vector3::new(-0.0546, -0.0408, 0.8117);
    let (f, cx, cy) = (502.30, 319.5, 239.5);
    let mut e = Vec::new();
    for row in 0..6 {
        for col in 0..9 {
            let p = r * nalgebra::Vector3::new(col as f64 * 0.025, row as f64 * 0.025, 0.0) + t;
            let truth = Vector2::new(f * p.x / p.z + cx, f * p.y / p.z + cy);
            e.push((c.at(col, row) - truth).norm());
        }
    }
    let worst = e.iter().copied().fold(0.0, f64::max);
    assert!(rms(&e) < 0.15 && worst < 0.4, "rms {} max {worst}", rms(&e));
}

/// One camera's view `view` of a stress-set condition with a bar in view
/// (`examples/checkerboard_stress.rs`: 640x512, 4 samples per pixel, tilts to 40 degrees):
/// the bar `width_m` wide, `gap_m` in front of the board. Returns the detector's per-corner
/// errors against the exact corners (in order), or panics naming the view.
fn bar_view_errors(in_air: bool, view: usize, right: bool, width_m: f64, gap_m: f64) -> Vec<f64> {
    let rig = builtin_rig("housing").unwrap();
    let mut spec = CalibSetSpec::new(Checkerboard::new(9, 6, 0.025), in_air);
    spec.views = 20;
    spec.image_scale = 0.5;
    spec.effects = if in_air { RenderEffects::in_air() } else { RenderEffects::underwater() };
    spec.supersample = 4;
    spec.max_tilt_deg = 40.0;
    spec.stress = uw_sim::calib::StressSpec {
        bar_width_m: width_m,
        bar_gap_m: gap_m,
        bar_visible: true,
        ambient: 0.2,
        ..Default::default()
    };
    let (img, truth) = render_single_view(&rig, &spec, view, right).unwrap();
    let c = detect_checkerboard(&img, (9, 6), &DetectOptions::default())
        .unwrap_or_else(|e| panic!("in_air {in_air} view {view} right {right}: {e}"));
    errors(&c, &truth)
}

/// Two views of the checkerboard stress set (`examples/checkerboard_stress.rs`, condition
/// `wire`: a 2 mm wire 2 cm in front of the board, in view) where the wire crossing the board's
/// outline makes X-like points beside it, so that the grid grew one column wider than the
/// pattern, with holes where the wire crosses inner corners. OpenCV's findChessboardCornersSB
/// finds both. Property: all 54 corners, in order, within 0.3 px RMS and 1.5 px max of the
/// exact ones (the stress set's corners under the wire: 0.14 px RMS, 1.0 px max).
#[test]
fn a_wire_across_board_and_outline_leaves_the_pattern_found() {
    for (in_air, view) in [(true, 2), (false, 0)] {
        let e = bar_view_errors(in_air, view, false, 0.002, 0.02);
        let worst = e.iter().copied().fold(0.0, f64::max);
        assert!(rms(&e) < 0.3 && worst < 1.5, "in_air {in_air}: rms {} max {worst}", rms(&e));
    }
}

/// View 11 (right camera) of the stress set's `bar_visible` condition, in air and under water:
/// a 12 mm bar 4 cm in front of the board crosses it diagonally and splits its corners into two
/// triangles that no board edge joins (grid growing stopped at 21 and 43 of 54 corners).
/// OpenCV's findChessboardCornersSB finds both views, with errors of up to 3.3 px next to the
/// bar. Property: all 54 corners, in order, within 0.3 px RMS and 1.0 px max of the exact ones
/// (measured: 0.20 px RMS, 0.61 px max).
#[test]
fn a_bar_splitting_the_board_in_two_leaves_it_found() {
    for in_air in [true, false] {
        let e = bar_view_errors(in_air, 11, true, 0.012, 0.04);
        let worst = e.iter().copied().fold(0.0, f64::max);
        assert!(rms(&e) < 0.3 && worst < 1.0, "in_air {in_air}: rms {} max {worst}", rms(&e));
    }
}

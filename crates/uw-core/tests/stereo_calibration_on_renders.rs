//! Stereo calibration on corners planned by the simulator (`uw-sim`'s exact projections through
//! the built-in housing): an independent implementation of the camera and refraction models.

use uw_core::calib::board::Checkerboard;
use uw_core::calib::stereo::{StereoOptions, calibrate_stereo};
use uw_core::calib::zhang::ViewObservations;
use uw_core::presets::builtin_rig;
use uw_core::rig::PhysicalRig;
use uw_sim::calib::{CalibSetSpec, plan_view, rendered_rig};

/// Views of the built-in `housing` rig planned by the simulator (exact corner projections),
/// whole boards only, as mono observations per camera.
fn synth_views(
    in_air: bool,
    n: usize,
) -> (Vec<ViewObservations>, Vec<ViewObservations>, PhysicalRig, (u32, u32)) {
    let rig = builtin_rig("housing").unwrap();
    let mut spec = CalibSetSpec::new(Checkerboard::new(9, 6, 0.025), in_air);
    spec.views = n;
    spec.image_scale = 0.5;
    let phys = rendered_rig(&rig, &spec).unwrap();
    let obj = spec.board.corners();
    let (mut l, mut r) = (Vec::new(), Vec::new());
    for i in 0..n {
        let v = plan_view(&phys, &spec, i).unwrap();
        for (truth, out) in [(&v.left, &mut l), (&v.right, &mut r)] {
            if truth.corners_px.iter().all(|c| c.is_some()) {
                let image_points =
                    truth.corners_px.iter().map(|c| nalgebra::Vector2::from(c.unwrap())).collect();
                out.push(ViewObservations { view: i, object_points: obj.clone(), image_points });
            }
        }
    }
    let size = (phys.left.camera.width, phys.left.camera.height);
    (l, r, phys, size)
}

#[test]
fn simulator_corners_in_air_give_the_rig_back_exactly() {
    // Property: exact corners from the simulator's own projection (an independent
    // implementation) of the in-air `housing` rig -> fx and baseline within 1e-9 relative,
    // distortion within 1e-9, RMS < 1e-6 px.
    let (l, r, phys, size) = synth_views(true, 12);
    let res = calibrate_stereo(&l, &r, size, size, &StereoOptions::default()).unwrap();
    let c = &res.calibration;
    assert!((c.left.fx / phys.left.camera.fx - 1.0).abs() < 1e-9);
    assert!((c.right.cy / phys.right.camera.cy - 1.0).abs() < 1e-9);
    assert!((c.left.distortion.k1 - phys.left.camera.distortion.k1).abs() < 1e-9);
    assert!((c.baseline_m() / phys.left_from_right.translation.vector.norm() - 1.0).abs() < 1e-9);
    assert!(res.rms_px < 1e-6);
}

#[test]
fn simulator_corners_under_water_fit_a_pinhole_at_the_calibration_depth() {
    // Property: refracted corners (flat ports, boards at 0.85-1.2 x 0.6 m) are fitted by the
    // central approximation to RMS < 0.005 px (measured: 0.0015 px at 640x512), with a longer
    // focal length than in air
    // (water magnifies by ~1.33) and a depth tag within the planned 0.51-0.72 m.
    let (l, r, phys, size) = synth_views(false, 12);
    let res = calibrate_stereo(&l, &r, size, size, &StereoOptions::default()).unwrap();
    let c = &res.calibration;
    assert!(res.rms_px < 0.005, "rms {}", res.rms_px);
    assert!(c.left.fx / phys.left.camera.fx > 1.2);
    let d = c.depth_m.unwrap();
    assert!((0.51..0.72).contains(&d), "depth {d}");
}

#[test]
fn rendered_in_air_set_fits_no_tangential_terms_and_stays_within_its_reported_uncertainty() {
    // Property (issue 25): 12 in-air views of the built-in housing rig rendered at 640x512
    // (in-air sensor: 0.8 px blur, shot and read noise), corners by our detector, calibrated
    // with the default model selection: the tangential terms are not fitted (the lens has
    // none); every fitted intrinsic is within 3 reported standard deviations of the truth; and
    // the exact corners, projected through the fit's own poses and intrinsics, lie within 1.5x
    // the reported stereo RMS (a model that overfits explains its noisy corners but not the
    // true ones).
    use nalgebra::{Point3, Vector2};
    use uw_core::calib::checkerboard::{DetectOptions, detect_checkerboard};
    use uw_core::camera::CameraModel;
    use uw_sim::calib::render_single_view;
    let rig = builtin_rig("housing").unwrap();
    let mut spec = CalibSetSpec::new(Checkerboard::new(9, 6, 0.025), true);
    spec.image_scale = 0.5;
    spec.supersample = 2;
    spec.partial_every = 0;
    let obj = spec.board.corners();
    let (mut l, mut r, mut exact) = (Vec::new(), Vec::new(), Vec::new());
    for view in 0..12 {
        for right in [false, true] {
            let (img, truth) = render_single_view(&rig, &spec, view, right).unwrap();
            let c = detect_checkerboard(&img, (9, 6), &DetectOptions::default()).unwrap();
            let obs = ViewObservations {
                view,
                object_points: obj.clone(),
                image_points: c.points.clone(),
            };
            if right {
                r.push(obs)
            } else {
                l.push(obs)
            }
            let t: Vec<Vector2<f64>> =
                truth.corners_px.iter().map(|p| Vector2::from(p.unwrap())).collect();
            exact.push((right, view, t));
        }
    }
    let phys = rendered_rig(&rig, &spec).unwrap();
    let size = (phys.left.camera.width, phys.left.camera.height);
    let res = calibrate_stereo(&l, &r, size, size, &StereoOptions::default()).unwrap();
    let sel = res.model_selection.as_ref().unwrap();
    assert!(!sel.chosen.tangential, "{}", sel.explanation);
    let c = &res.calibration;
    let u = c.uncertainty.as_ref().unwrap();
    for (cam, std, truth) in
        [(&c.left, u.left, &phys.left.camera), (&c.right, u.right, &phys.right.camera)]
    {
        let est = uw_core::calib::zhang::intrinsics_vector(cam);
        let tru = uw_core::calib::zhang::intrinsics_vector(truth);
        for (k, ((e, t), s)) in est.iter().zip(tru).zip(std.to_array()).enumerate() {
            if let Some(s) = s {
                assert!((e - t).abs() <= 3.0 * s, "parameter {k}: {e} vs {t} (std {s})");
            }
        }
    }
    let mut sq = 0.0;
    let mut n = 0;
    for (right, view, t) in &exact {
        let fit = res.views.iter().find(|f| f.view == *view).unwrap();
        let (cam, pose) = if *right {
            (&c.right, c.left_from_right.inverse() * fit.left_from_board)
        } else {
            (&c.left, fit.left_from_board)
        };
        for (o, p) in obj.iter().zip(t) {
            sq += (cam.project(&(pose * Point3::from(*o)).coords).unwrap() - p).norm_squared();
            n += 1;
        }
    }
    let true_rms = (sq / n as f64).sqrt();
    assert!(true_rms < 1.5 * res.rms_px, "true corners {true_rms} px vs reported {}", res.rms_px);
}

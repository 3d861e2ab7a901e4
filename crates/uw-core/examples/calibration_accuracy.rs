//! Intrinsics from a rendered in-air calibration set against the truth (issue 25): the
//! distortion model fitted with every term (the old default), with the tangential terms fixed,
//! and chosen on held-out views (the new default). For each: the principal point's error, the
//! focal length's error, the reported RMS, and how the calibration reprojects the exact corners
//! (the true corners through the calibrated intrinsics, each view's pose refitted to them; and
//! through the fit's own poses), and whether the truth lies within 2 reported standard
//! deviations.
//!
//! `cargo run --release -p uw-core --example calibration_accuracy -- [OUT_DIR] [VIEWS] [SEED]`
//! (defaults `out/calib_air`, 20 views, seed 0; the built-in `housing` rig in air at 640x512).

use nalgebra::{Point3, Vector2};
use uw_core::calib::checkerboard::{DetectOptions, detect_checkerboard};
use uw_core::calib::stereo::{StereoOptions, calibrate_stereo};
use uw_core::calib::zhang::{CalibrationOptions, ViewObservations, fit_pose_rms};
use uw_core::camera::{CameraModel, PinholeCamera};
use uw_core::presets::builtin_rig;
use uw_sim::{CalibSetSpec, CalibTruth, Checkerboard, render_calibration_set};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let out = std::path::PathBuf::from(args.get(1).map_or("out/calib_air", |s| s.as_str()));
    let views: usize = args.get(2).map_or(Ok(20), |s| s.parse())?;
    let seed: u64 = args.get(3).map_or(Ok(0), |s| s.parse())?;
    let rig = builtin_rig("housing")?;
    let mut spec = CalibSetSpec::new(Checkerboard::new(9, 6, 0.025), true);
    spec.views = views;
    spec.seed = seed;
    spec.image_scale = 0.5;
    let truth = match CalibTruth::load(out.join("truth.json")) {
        Ok(t) if t.views.len() == views && t.seed == seed && t.in_air => t,
        _ => render_calibration_set(&rig, &spec, &out)?.truth,
    };
    let phys = truth.rig.physical.expect("rendered rigs are physical");
    let obj = spec.board.corners();
    let (mut left, mut right) = (Vec::new(), Vec::new());
    let mut truths = Vec::new();
    for v in &truth.views {
        for (side, file, t) in [(0, &v.left_image, &v.left), (1, &v.right_image, &v.right)] {
            let img = image::open(out.join(file))?.into_luma8();
            let Ok(c) = detect_checkerboard(&img, (9, 6), &DetectOptions::default()) else {
                continue;
            };
            let obs = ViewObservations {
                view: v.index,
                object_points: obj.clone(),
                image_points: c.points.clone(),
            };
            if side == 0 {
                left.push(obs)
            } else {
                right.push(obs)
            }
            let exact: Vec<Vector2<f64>> =
                t.corners_px.iter().map(|c| Vector2::from(c.expect("found, so full"))).collect();
            truths.push((side, v.index, exact));
        }
    }
    let size = (phys.left.camera.width, phys.left.camera.height);
    println!(
        "{} left and {} right views detected of {views}; truth: fx {:.3} cx {:.3} cy {:.3} px",
        left.len(),
        right.len(),
        phys.left.camera.fx,
        phys.left.camera.cx,
        phys.left.camera.cy
    );
    println!(
        "{:<22} {:>8} {:>8} {:>8} {:>9} {:>10} {:>10} {:>11} {:>9}",
        "model",
        "dcx px",
        "dcy px",
        "dfx px",
        "rms px",
        "true refit",
        "true poses",
        "in 2 sigma",
        "chosen"
    );
    for (name, mono) in [
        ("all terms (old)", CalibrationOptions { select_model: false, ..Default::default() }),
        (
            "fix tangential",
            CalibrationOptions { select_model: false, fix_tangential: true, ..Default::default() },
        ),
        ("selected (default)", CalibrationOptions::default()),
    ] {
        let res = calibrate_stereo(
            &left,
            &right,
            size,
            size,
            &StereoOptions { mono, ..Default::default() },
        )?;
        let c = &res.calibration;
        let unc = c.uncertainty.as_ref();
        let (mut refit, mut posed, mut n) = (0.0, 0.0, 0usize);
        for (side, view, exact) in &truths {
            let cam: &PinholeCamera = if *side == 0 { &c.left } else { &c.right };
            let obs = ViewObservations {
                view: *view,
                object_points: obj.clone(),
                image_points: exact.clone(),
            };
            refit += fit_pose_rms(cam, &obs)?.powi(2) * exact.len() as f64;
            // The fit's own pose of this view (the joint fit's left pose; right via the pose
            // between the cameras).
            let Some(fit) = res.views.iter().find(|f| f.view == *view) else { continue };
            let pose = if *side == 0 {
                fit.left_from_board
            } else {
                c.left_from_right.inverse() * fit.left_from_board
            };
            for (o, t) in obj.iter().zip(exact) {
                let p = cam.project(&(pose * Point3::from(*o)).coords).expect("in front");
                posed += (p - t).norm_squared();
            }
            n += exact.len();
        }
        let refit = (refit / n as f64).sqrt();
        let posed = (posed / n as f64).sqrt();
        // Truth within 2 sigma, over the intrinsics the fit estimated (both cameras).
        let (mut inside, mut total) = (0, 0);
        if let Some(u) = unc {
            for (cam, std, true_cam) in
                [(&c.left, u.left, &phys.left.camera), (&c.right, u.right, &phys.right.camera)]
            {
                let est = uw_core::calib::zhang::intrinsics_vector(cam);
                let tru = uw_core::calib::zhang::intrinsics_vector(true_cam);
                for ((e, t), s) in est.iter().zip(tru).zip(std.to_array()) {
                    if let Some(s) = s {
                        total += 1;
                        inside += ((e - t).abs() <= 2.0 * s) as usize;
                    }
                }
            }
        }
        println!(
            "{name:<22} {:>8.3} {:>8.3} {:>8.3} {:>9.4} {:>10.4} {:>10.4} {:>11} {:>9}",
            c.left.cx - phys.left.camera.cx,
            c.left.cy - phys.left.camera.cy,
            c.left.fx - phys.left.camera.fx,
            res.rms_px,
            refit,
            posed,
            format!("{inside}/{total}"),
            unc.map_or("-".to_string(), |u| u.distortion_model.clone())
        );
        if let Some(m) = &res.model_selection {
            println!("  {}", m.explanation);
        }
        if let Some(u) = unc {
            println!(
                "  std left: fx {:.3} cx {:.3} cy {:.3} px, k1 {:.2e}; baseline {:.4} mm",
                u.left.fx.unwrap_or(f64::NAN),
                u.left.cx.unwrap_or(f64::NAN),
                u.left.cy.unwrap_or(f64::NAN),
                u.left.k1.unwrap_or(f64::NAN),
                u.baseline_m * 1e3
            );
        }
    }
    Ok(())
}

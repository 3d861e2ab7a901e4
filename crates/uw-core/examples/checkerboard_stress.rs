//! The checkerboard stress set (issue 25): calibration views rendered by `uw_sim` under the
//! conditions that break detectors on real rigs (cast shadows on a wall and on the board, light
//! gradients, glare, blur, low resolution with little supersampling, tilts to 60°, bars that
//! hide part of the board), under water and in air. Writes each condition as a calibration set
//! (PNGs + `truth.json`) under `OUT_DIR/<condition>/` and prints how `detect_checkerboard` does
//! on it; `benches/checkerboard_vs_opencv.py --synth-dir OUT_DIR` scores OpenCV's detectors on
//! the same images.
//!
//! `cargo run --release -p uw-core --example checkerboard_stress -- [OUT_DIR] [VIEWS]`
//! (defaults `out/checker_stress`, 15 views per condition, every 5th view partly out of view;
//! `UW_ONLY=substring` renders only the conditions whose name contains it).

use nalgebra::Vector2;
use uw_core::calib::checkerboard::{DetectOptions, detect_checkerboard};
use uw_core::camera::PinholeCamera;
use uw_core::presets::{builtin_camera, builtin_rig};
use uw_core::rig::Rig;
use uw_sim::calib::StressSpec;
use uw_sim::{CalibSetSpec, Checkerboard, RenderEffects, render_calibration_set};

/// One condition of the set.
struct Condition {
    name: String,
    /// `true`: 320x240 (a 640x480 camera at half scale); `false`: 640x512.
    low_res: bool,
    in_air: bool,
    effects: RenderEffects,
    supersample: u32,
    max_tilt_deg: f64,
    stress: StressSpec,
}

/// The built-in housing rig with 640x480 cameras (65° horizontal field of view, the built-in
/// lens distortion), for 320x240 renders at half scale.
fn vga_rig() -> anyhow::Result<Rig> {
    let mut rig = builtin_rig("housing")?;
    rig.name = "housing-vga".into();
    let p = rig.physical.as_mut().expect("built-in rigs are physical");
    let mut cam = PinholeCamera::from_hfov(640, 480, 65.0);
    cam.distortion = builtin_camera().distortion;
    p.left.camera = cam;
    p.right.camera = cam;
    Ok(rig)
}

/// A wall behind the board with the board's shadow beside it (light moved 25 cm right, 20 cm
/// up), as in the shadow fixture.
fn wall_shadow() -> StressSpec {
    StressSpec {
        wall_depth_m: 1.3,
        wall_albedo: 0.35,
        light_offset_m: [0.25, -0.2, 0.0],
        ambient: 0.15,
        ..StressSpec::default()
    }
}

fn conditions() -> Vec<Condition> {
    let mut out = Vec::new();
    for in_air in [true, false] {
        let medium = if in_air { "air" } else { "water" };
        let base = if in_air { RenderEffects::in_air() } else { RenderEffects::underwater() };
        let c = |name: &str, low_res, effects, supersample, max_tilt_deg, stress| Condition {
            name: format!("{medium}_{name}"),
            low_res,
            in_air,
            effects,
            supersample,
            max_tilt_deg,
            stress,
        };
        let none = StressSpec::default();
        out.push(c("plain", false, base, 4, 40.0, none));
        out.push(c("tilt60", false, base, 4, 60.0, none));
        out.push(c("wall_shadow", false, base, 4, 40.0, wall_shadow()));
        out.push(c(
            "bar_shadow",
            false,
            base,
            4,
            40.0,
            StressSpec {
                bar_width_m: 0.02,
                bar_gap_m: 0.15,
                light_offset_m: [0.2, -0.15, 0.0],
                ambient: 0.2,
                ..wall_shadow()
            },
        ));
        out.push(c(
            "bar_visible",
            false,
            base,
            4,
            40.0,
            StressSpec {
                bar_width_m: 0.012,
                bar_gap_m: 0.04,
                bar_visible: true,
                ambient: 0.2,
                ..StressSpec::default()
            },
        ));
        out.push(c(
            "wire",
            false,
            base,
            4,
            40.0,
            StressSpec {
                bar_width_m: 0.002,
                bar_gap_m: 0.02,
                bar_visible: true,
                ambient: 0.2,
                ..StressSpec::default()
            },
        ));
        out.push(c(
            "glare",
            false,
            base,
            4,
            40.0,
            StressSpec { glare: 0.7, glare_radius_squares: 1.5, ..StressSpec::default() },
        ));
        out.push(c(
            "gradient",
            false,
            RenderEffects { light_sigma_deg: 12.0, vignetting: 0.5, ..base },
            4,
            40.0,
            StressSpec { light_offset_m: [0.12, 0.08, 0.0], ..StressSpec::default() },
        ));
        out.push(c("blur2", false, RenderEffects { blur_sigma_px: 2.0, ..base }, 4, 40.0, none));
        out.push(c(
            "blur3_noise",
            false,
            RenderEffects { blur_sigma_px: 3.0, read_noise: 0.03, ..base },
            4,
            40.0,
            none,
        ));
        out.push(c("lowres_ss1", true, base, 1, 40.0, none));
        out.push(c("lowres_ss2", true, base, 2, 40.0, none));
        out.push(c("lowres_tilt60_ss2", true, base, 2, 60.0, none));
        out.push(c("lowres_wall_shadow_ss2", true, base, 2, 40.0, wall_shadow()));
        out.push(c(
            "lowres_blur_noise_ss1",
            true,
            RenderEffects { blur_sigma_px: 1.2, read_noise: 0.02, ..base },
            1,
            40.0,
            none,
        ));
    }
    out
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let out = std::path::PathBuf::from(args.get(1).map_or("out/checker_stress", |s| s.as_str()));
    let views: usize = args.get(2).map_or(Ok(15), |s| s.parse())?;
    let only = std::env::var("UW_ONLY").unwrap_or_default();
    let (housing, vga) = (builtin_rig("housing")?, vga_rig()?);
    println!(
        "{:<30} {:>9} {:>9} {:>8} {:>8} {:>9}",
        "condition", "full ok", "partial", "rms px", "max px", "ms/image"
    );
    for cond in conditions() {
        if !cond.name.contains(&only) {
            continue;
        }
        let mut spec = CalibSetSpec::new(Checkerboard::new(9, 6, 0.025), cond.in_air);
        spec.views = views;
        spec.image_scale = 0.5;
        spec.effects = cond.effects;
        spec.supersample = cond.supersample;
        spec.max_tilt_deg = cond.max_tilt_deg;
        spec.stress = cond.stress;
        let dir = out.join(&cond.name);
        let rig = if cond.low_res { &vga } else { &housing };
        // UW_REUSE=1: keep a set an earlier run rendered with the same spec.
        let reuse = std::env::var_os("UW_REUSE").is_some();
        let truth = match uw_sim::CalibTruth::load(dir.join("truth.json")) {
            Ok(t)
                if reuse
                    && t.views.len() == views
                    && t.effects == spec.effects
                    && t.supersample == spec.supersample =>
            {
                t
            }
            _ => render_calibration_set(rig, &spec, &dir)?.truth,
        };
        let (mut full, mut found, mut partial, mut partial_accepted) = (0, 0, 0, 0);
        let mut errs = Vec::new();
        let mut secs = 0.0;
        let truth_rig = truth.rig.clone();
        for v in &truth.views {
            for (file, truth) in [(&v.left_image, &v.left), (&v.right_image, &v.right)] {
                let img = image::open(dir.join(file))?.into_luma8();
                let t0 = std::time::Instant::now();
                let res = detect_checkerboard(&img, (9, 6), &DetectOptions::default());
                secs += t0.elapsed().as_secs_f64();
                if truth.visible() < truth.corners_px.len() {
                    partial += 1;
                    partial_accepted += res.is_ok() as usize;
                    if let (Ok(c), true) = (&res, std::env::var_os("UW_VERBOSE").is_some()) {
                        // Accepted with corners hidden or out of view: how far are the hidden
                        // ones from where they project?
                        let phys = truth_rig.physical.as_ref().expect("rendered rigs are physical");
                        let h = if file.starts_with("left") { &phys.left } else { &phys.right };
                        let worst = spec
                            .board
                            .corners()
                            .iter()
                            .zip(&c.points)
                            .zip(&truth.corners_px)
                            .filter(|(_, t)| t.is_none())
                            .filter_map(|((o, p), _)| {
                                let q = uw_core::camera::CameraModel::project(
                                    h,
                                    &(truth.cam_from_board * nalgebra::Point3::from(*o)).coords,
                                )?;
                                Some((p - q).norm())
                            })
                            .fold(0.0, f64::max);
                        println!(
                            "  {} {file}: accepted with {} corners hidden; worst of them off by {worst:.2} px",
                            cond.name,
                            truth.corners_px.len() - truth.visible()
                        );
                    }
                    continue;
                }
                full += 1;
                match res {
                    Ok(c) => {
                        found += 1;
                        for (k, (p, t)) in c.points.iter().zip(&truth.corners_px).enumerate() {
                            let t = t.expect("full view");
                            let e = (p - Vector2::new(t[0], t[1])).norm();
                            if e > 0.5 && std::env::var_os("UW_VERBOSE").is_some() {
                                println!(
                                    "  {} {file}: corner {k} off by {e:.2} px at {p:.1?}",
                                    cond.name
                                );
                            }
                            errs.push(e);
                        }
                    }
                    Err(e) if std::env::var_os("UW_VERBOSE").is_some() => {
                        println!("  {} {file}: {e}", cond.name);
                    }
                    Err(_) => {}
                }
            }
        }
        let rms = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len().max(1) as f64).sqrt();
        let max = errs.iter().copied().fold(0.0, f64::max);
        println!(
            "{:<30} {:>9} {:>9} {rms:>8.3} {max:>8.3} {:>9.1}",
            cond.name,
            format!("{found}/{full}"),
            format!("{partial_accepted}/{partial} acc"),
            1000.0 * secs / (full + partial).max(1) as f64,
        );
    }
    Ok(())
}

//! The port fit on simulated calibration sets (issue 19, part 4): calibrate the `housing` rig's
//! cameras in air, fit the ports from an under-water set, and reconstruct a rendered fish with
//! the calibrated rig (exact triangulation through the fitted ports, and the central
//! approximation of the same calibration) against the true rig.
//!
//! ```sh
//! cargo run --release -p uw-eval --example port_fit -- [--seeds 10200,10210] [--views 20] \
//!     [--fish-size 640x512] [--tilt] [--fixed-extrinsics] [--json out.json]
//! ```
//!
//! Per seed `s`: the in-air set is rendered with seed `s`, the under-water set with `s + 1`, the
//! fish with `s + 2` (all evaluation seeds, `uw_sim::datagen::Split`). The calibration runs at
//! the rig's 1280x1024; the fish is reconstructed at `--fish-size` (the calibrated rig scaled to
//! it, as a user who calibrates at full resolution and runs at half would). Scores: the signed
//! mean point-to-surface error (positive: behind the true surface) and the trimmed RMSE before
//! ICP, with the truth's masks and the raw texture.

use anyhow::{Context, Result};
use uw_core::Rig;
use uw_core::calib::Checkerboard;
use uw_core::calib::folder::calibrate_stereo_folder;
use uw_core::calib::port::{PortFitOptions, fit_ports_from_water};
use uw_core::calib::stereo::StereoOptions;
use uw_core::calib::zhang::CalibrationOptions;
use uw_pipeline::config::{TextureSource, Triangulation};
use uw_pipeline::{Config, MaskSource, StereoInput};
use uw_sim::calib::{CalibSetSpec, render_calibration_set};
use uw_sim::scene::{SceneKind, SceneSpec, render_scene};

/// `rig` with every camera scaled by `s` (the ports are metric and stay).
fn scaled(rig: &Rig, s: f64) -> Rig {
    let mut r = rig.clone();
    if let Some(p) = r.physical.as_mut() {
        p.left.camera = p.left.camera.scaled(s);
        p.right.camera = p.right.camera.scaled(s);
        if let Some(pr) = p.projector.as_mut() {
            pr.housing.camera = pr.housing.camera.scaled(s);
        }
    }
    for c in &mut r.calibrations {
        c.left = c.left.scaled(s);
        c.right = c.right.scaled(s);
    }
    r
}

#[derive(Debug, serde::Serialize)]
struct Row {
    seed: u64,
    true_lens_to_glass_mm: f64,
    fitted_mm: [f64; 2],
    std_mm: [Option<f64>; 2],
    tilt_deg: Option<[[f64; 2]; 2]>,
    port_rms_px: f64,
    start_rms_px: f64,
    air_rms_px: f64,
    water_rms_px: f64,
    baseline_error_mm: f64,
    /// (signed mean mm, trimmed RMSE before ICP mm, points) per variant.
    true_rig_exact: (f64, f64, usize),
    calibrated_exact: (f64, f64, usize),
    calibrated_approximate: (f64, f64, usize),
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let get =
        |flag: &str| args.iter().position(|a| a == flag).and_then(|i| args.get(i + 1)).cloned();
    let seeds: Vec<u64> = get("--seeds")
        .unwrap_or_else(|| "10200".into())
        .split(',')
        .map(|v| v.trim().parse())
        .collect::<Result<_, _>>()?;
    let views: usize = get("--views").map_or(Ok(20), |v| v.parse())?;
    let fish_size = uw_sim::scene::parse_size(&get("--fish-size").unwrap_or("640x512".into()))?;
    let tilt = args.iter().any(|a| a == "--tilt");
    let truth = uw_core::presets::builtin_rig("housing")?;
    let phys = truth.physical.expect("built-in rigs are physical");
    let port = phys.left.port.expect("the housing rig has ports");
    let scale = fish_size.0 as f64 / phys.left.camera.width as f64;
    let tmp = std::env::temp_dir().join(format!("uw-port-fit-{}", std::process::id()));
    let board = Checkerboard::new(9, 6, 0.025);
    let opts = StereoOptions { mono: CalibrationOptions::default(), refine_intrinsics: true };
    let mut rows = Vec::new();
    for &seed in &seeds {
        let mut sets = Vec::new();
        for (name, in_air, s) in [("air", true, seed), ("water", false, seed + 1)] {
            let dir = tmp.join(format!("{seed}-{name}"));
            let mut spec = CalibSetSpec::new(board, in_air);
            spec.views = views;
            spec.seed = s;
            eprintln!("seed {seed}: rendering the {name} set ...");
            render_calibration_set(&truth, &spec, &dir)?;
            let cal = calibrate_stereo_folder(&dir, &board, &opts)
                .with_context(|| format!("calibrating {}", dir.display()))?;
            std::fs::remove_dir_all(&dir).ok();
            sets.push(cal);
        }
        let (air, water) = (&sets[0], &sets[1]);
        let mut air_cal = air.result.calibration.clone();
        air_cal.depth_m = None;
        let po = PortFitOptions {
            glass_thickness_m: port.glass_thickness_m,
            n_glass: port.n_glass,
            n_water: port.n_water,
            fit_tilt: tilt,
            refine_extrinsics: !args.iter().any(|a| a == "--fixed-extrinsics"),
            ..Default::default()
        };
        let fit = fit_ports_from_water(&air_cal, &water.result, &water.observations, &po)?;
        let mut calibrated = Rig::new("calibrated");
        calibrated.physical = Some(fit.physical);
        calibrated.calibrations.push(water.result.calibration.clone());
        let mut central = calibrated.clone();
        central.physical = None;

        eprintln!("seed {seed}: rendering and reconstructing the fish ...");
        let mut spec = SceneSpec::new(SceneKind::Fish, 0.6);
        spec.seed = seed + 2;
        spec.size = Some(fish_size);
        let render = render_scene(&truth, &spec)?;
        let mesh = render.mesh.clone();
        let input = StereoInput {
            left: render.left.clone(),
            right: render.right.clone(),
            left_mask: Some(render.mask.clone()),
            right_mask: Some(render.mask_right.clone()),
        };
        let run = |rig: &Rig, tri: Triangulation| -> Result<(f64, f64, usize)> {
            let mut cfg = Config::default();
            cfg.masks.source = MaskSource::Given;
            cfg.texture.source = TextureSource::Raw;
            cfg.triangulation = tri;
            cfg.depth.working_m = Some(0.6);
            cfg.depth.range_m = [0.35, 0.9];
            let recon = cfg.build()?.reconstruct(rig, &input, &mut |_, _| {})?;
            let map = uw_eval::reconstruction_error_map(&recon, &mesh)?;
            let (_, before) = uw_eval::shape_rmse_mm(&recon.cloud.positions, &mesh)?;
            Ok((map.stats.mean_mm, before, map.stats.points))
        };
        let row = Row {
            seed,
            true_lens_to_glass_mm: port.lens_to_glass_m * 1e3,
            fitted_mm: fit.ports.map(|p| p.lens_to_glass_m.value * 1e3),
            std_mm: fit.ports.map(|p| p.lens_to_glass_m.std.map(|s| s * 1e3)),
            tilt_deg: tilt.then(|| {
                fit.ports.map(|p| p.tilt_rad.expect("fitted").map(|t| t.value.to_degrees()))
            }),
            port_rms_px: fit.rms_px,
            start_rms_px: fit.start_rms_px,
            air_rms_px: air.result.rms_px,
            water_rms_px: water.result.rms_px,
            baseline_error_mm: (fit.physical.left_from_right.translation.vector
                - phys.left_from_right.translation.vector)
                .norm()
                * 1e3,
            true_rig_exact: run(&render.rig, Triangulation::Exact)?,
            calibrated_exact: run(&scaled(&calibrated, scale), Triangulation::Exact)?,
            calibrated_approximate: run(&scaled(&central, scale), Triangulation::Approximate)?,
        };
        if args.iter().any(|a| a == "--ablate") {
            // Which part of the calibration the error comes from: the fitted rig with the true
            // port distance, and the true rig with the fitted distance.
            let mut true_d = calibrated.clone();
            let mut fitted_d = truth.clone();
            if let (Some(t), Some(f)) = (true_d.physical.as_mut(), fitted_d.physical.as_mut()) {
                t.left.port = phys.left.port;
                t.right.port = phys.right.port;
                f.left.port = fit.physical.left.port;
                f.right.port = fit.physical.right.port;
            }
            fitted_d.calibrations = calibrated.calibrations.clone();
            let mut true_ext = calibrated.clone();
            true_ext.physical.as_mut().unwrap().left_from_right = phys.left_from_right;
            eprintln!(
                "ablation: calibrated rig with the true distance {:?}; true rig with the fitted distance {:?}; calibrated with the true extrinsics {:?}",
                run(&scaled(&true_d, scale), Triangulation::Exact)?,
                run(&scaled(&fitted_d, scale), Triangulation::Exact)?,
                run(&scaled(&true_ext, scale), Triangulation::Exact)?
            );
        }
        eprintln!("{}", serde_json::to_string(&row)?);
        rows.push(row);
    }
    std::fs::remove_dir_all(&tmp).ok();
    println!(
        "| seed | lens to glass, mm (true {:.1}) L / R | port RMS px (start) | signed mean mm: true rig exact / calibrated exact / calibrated approx. | RMSE mm, same |",
        port.lens_to_glass_m * 1e3
    );
    println!("|---|---|---|---|---|");
    for r in &rows {
        let sd = |s: Option<f64>| s.map_or("?".into(), |s| format!("{s:.2}"));
        println!(
            "| {} | {:.2} ± {} / {:.2} ± {} | {:.3} ({:.3}) | {:+.3} / {:+.3} / {:+.3} | {:.3} / {:.3} / {:.3} |",
            r.seed,
            r.fitted_mm[0],
            sd(r.std_mm[0]),
            r.fitted_mm[1],
            sd(r.std_mm[1]),
            r.port_rms_px,
            r.start_rms_px,
            r.true_rig_exact.0,
            r.calibrated_exact.0,
            r.calibrated_approximate.0,
            r.true_rig_exact.1,
            r.calibrated_exact.1,
            r.calibrated_approximate.1
        );
    }
    if let Some(path) = get("--json") {
        std::fs::write(&path, serde_json::to_string_pretty(&rows)?)?;
    }
    Ok(())
}

//! End-to-end: `uw-recon demo` renders, calibrates and rectifies a simulated under-water rig.

#[path = "../support/scratch.rs"]
mod scratch;

use std::process::Command;

#[test]
fn demo_calibrates_the_simulated_rig_close_to_the_analysis_prediction() {
    // Properties (small, fast settings): the calibration from rendered images has an RMS below
    // 0.2 px (measured 0.08), its focal length is within 0.2 % of what the refraction analysis
    // predicts for a calibration at that depth (0.02 %), the baseline within 0.3 mm of the true
    // 100 mm (0.04), the analysis' worst depth error below 0.3 % (0.12) and rectification leaves
    // under 0.2 px RMS vertical disparity over 0.4-0.8 m (0.075). The built-in fish at 0.6 m is
    // reconstructed by every matcher with bad-2 below 1 % inside the mask (measured 0 / 0.03 /
    // 0.11 %), density above 90 % (SGM, 96 %; the sweep, 95 %) / 93 % (semi-dense, 98 %), more
    // than 8000 points (12 000) and a shape RMSE after ICP below 2.5 mm (7.6 mm per pixel of
    // disparity at this depth and scale: measured 0.58 / 0.63 / 0.59 mm with the refine stage);
    // with the rig calibrated from the images, below 2.5 mm too
    // (1.4). A broken detector, calibration, analysis, rectification,
    // matcher, triangulation or ICP breaks at least one of these.
    let out = scratch::scratch_path("out");
    let o = Command::new(env!("CARGO_BIN_EXE_uw-recon"))
        .args(["demo", "--views", "8", "--scale", "0.35", "--json", "--out"])
        .arg(&out)
        .output()
        .expect("run uw-recon");
    assert!(o.status.success(), "demo failed: {}", String::from_utf8_lossy(&o.stderr));
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON summary");
    let cal = &s["calibration"];
    assert!(cal["rms_px"]["stereo"].as_f64().unwrap() < 0.2, "{cal}");
    assert!(cal["fx_deviation_from_prediction_percent"].as_f64().unwrap().abs() < 0.2, "{cal}");
    assert!((cal["baseline_mm"].as_f64().unwrap() - 100.0).abs() < 0.3, "{cal}");
    assert!(s["rectification"]["worst_rms_px"].as_f64().unwrap() < 0.2, "{s}");
    assert!(s["analysis"]["max_depth_error_percent"].as_f64().unwrap() < 0.3, "{s}");
    let rec = &s["reconstruction"];
    for (m, max_bad2, min_density) in
        [("sgm", 1.0, 90.0), ("semi-dense", 1.0, 93.0), ("sweep", 1.0, 90.0)]
    {
        let run = rec["matchers"]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["matcher"] == m)
            .unwrap_or_else(|| panic!("no {m} run: {rec}"));
        let sc = &run["scores"];
        assert!(sc["bad_2_percent"].as_f64().unwrap() < max_bad2, "{m}: {sc}");
        assert!(sc["density_percent"].as_f64().unwrap() > min_density, "{m}: {sc}");
        assert!(sc["rmse_mm"].as_f64().unwrap() < 2.5, "{m}: {sc}");
        assert!(sc["points"].as_u64().unwrap() > 8000, "{m}: {sc}");
    }
    assert!(rec["own_calibration"]["scores"]["rmse_mm"].as_f64().unwrap() < 2.5, "{rec}");
    for f in [
        "report.md",
        "summary.json",
        "rig.json",
        "analysis/error_vs_depth.png",
        "rectified_left_000.png",
        "scene/disparity.pfm",
        "reconstruction_sgm/cloud.ply",
        "reconstruction_sgm/mesh.glb",
        "reconstruction_semi-dense/mesh.obj",
        "reconstruction_sgm/shape.png",
        "reconstruction_sgm/error.png",
        "reconstruction_semi-dense/error.png",
        "reconstruction_sweep/mesh.glb",
        "shape_error.png",
    ] {
        assert!(out.join(f).is_file(), "missing {f}");
    }
    std::fs::remove_dir_all(&out).ok();
}

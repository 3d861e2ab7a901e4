//! End-to-end: `uw-recon demo` renders, calibrates and rectifies a simulated under-water rig.

use std::process::Command;

#[test]
fn demo_calibrates_the_simulated_rig_close_to_the_analysis_prediction() {
    // Properties (small, fast settings): the calibration from rendered images has an RMS below
    // 0.5 px, its focal length is within 1 % of what the refraction analysis predicts for a
    // calibration at that depth, the baseline within 1 % of the true 100 mm, and rectification
    // leaves under 0.5 px RMS vertical disparity over 0.4-0.8 m. A broken detector, calibration,
    // analysis or rectification breaks at least one of these.
    let out = std::env::temp_dir().join(format!("uw-demo-test-{}", std::process::id()));
    let o = Command::new(env!("CARGO_BIN_EXE_uw-recon"))
        .args(["demo", "--views", "8", "--scale", "0.35", "--json", "--out"])
        .arg(&out)
        .output()
        .expect("run uw-recon");
    assert!(o.status.success(), "demo failed: {}", String::from_utf8_lossy(&o.stderr));
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON summary");
    let cal = &s["calibration"];
    assert!(cal["rms_px"]["stereo"].as_f64().unwrap() < 0.5, "{cal}");
    assert!(cal["fx_deviation_from_prediction_percent"].as_f64().unwrap().abs() < 1.0, "{cal}");
    assert!((cal["baseline_mm"].as_f64().unwrap() - 100.0).abs() < 1.0, "{cal}");
    assert!(s["rectification"]["worst_rms_px"].as_f64().unwrap() < 0.5, "{s}");
    assert!(s["analysis"]["max_depth_error_percent"].as_f64().unwrap() < 0.8, "{s}");
    for f in ["report.md", "summary.json", "rig.json", "analysis/error_vs_depth.png", "rectified_left_000.png"] {
        assert!(out.join(f).is_file(), "missing {f}");
    }
    std::fs::remove_dir_all(&out).ok();
}

//! End-to-end tests of `uw-recon suite` on a tiny matrix.

#[path = "../support/scratch.rs"]
mod scratch;

use std::process::Command;

fn uw_recon() -> Command {
    Command::new(env!("CARGO_BIN_EXE_uw-recon"))
}

/// Column index of `name` in the CSV header.
fn col(header: &[&str], name: &str) -> usize {
    header
        .iter()
        .position(|h| *h == name)
        .unwrap_or_else(|| panic!("no column {name} in {header:?}"))
}

#[test]
fn quick_suite_writes_csv_summary_and_png_plots_with_plausible_scores() {
    // Properties: --quick at 320x240 (1 sample per pixel) runs 3 cases (board 0.5/0.7 m, pattern
    // on; much-far bubbles at 0.6 m) x every matcher, none failing; results.csv has the
    // documented header and one row per case x matcher with evaluation seeds >= 10000; SGM on
    // the patterned board without bubbles has bad-2 below 1 % and density above 80 % (measured
    // 0.05-0.4 % and 86-89 %), every row has > 10 000 points and a shape RMSE in (0, 7) mm
    // (measured 2.5-5.5 mm); the plots decode as PNG; a second run reuses every scene
    // (scene.json unchanged) and gives the same disparity scores (the pipeline is deterministic);
    // --report-only rewrites results.csv (same bytes) and the plots from summary.json.
    let out = scratch::scratch_path("quick");
    let run = || {
        let o = uw_recon()
            .args([
                "suite",
                "--quick",
                "--size",
                "320x240",
                "--supersample",
                "1",
                "--json",
                "--out",
            ])
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        (v, String::from_utf8_lossy(&o.stderr).to_string())
    };
    let (summary, stderr) = run();
    assert!(stderr.contains("[case 3/3]") && stderr.contains("ETA"), "progress: {stderr}");
    assert_eq!(summary["meta"]["cases"], 3);
    assert_eq!(summary["meta"]["rendered"], 3);
    let matchers = summary["meta"]["matchers"].as_array().unwrap().len();
    assert!(matchers >= 2, "{summary}");

    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(
        header,
        [
            "object",
            "depth_m",
            "pattern",
            "bubbles",
            "matcher",
            "bad_0_5_percent",
            "bad_1_percent",
            "bad_2_percent",
            "bad_4_percent",
            "bad_2_all_percent",
            "epe_px",
            "density_percent",
            "rmse_mm",
            "rmse_before_icp_mm",
            "rmse_approximate_mm",
            "rmse_approximate_before_icp_mm",
            "points",
            "seconds",
            "seed"
        ]
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 3 * matchers);
    assert!(
        summary["rows"].as_array().unwrap().iter().all(|r| r["error"].is_null()),
        "a matcher failed: {summary}"
    );
    let mut sgm_clean = 0;
    for r in &rows {
        assert_eq!(r.len(), header.len(), "{r:?}");
        assert_eq!(r[col(&header, "object")], "board");
        let seed: u64 = r[col(&header, "seed")].parse().unwrap();
        assert!(seed >= 10_000, "evaluation seed {seed}");
        // The much-far plume covers about half of the board (README, "Bubbles"): fewer points
        // and a worse shape are expected there; without bubbles the board must come out whole.
        let clean = r[col(&header, "bubbles")] == "none";
        let points: usize = r[col(&header, "points")].parse().unwrap();
        assert!(points > if clean { 10_000 } else { 1_000 }, "{r:?}");
        let rmse: f64 = r[col(&header, "rmse_mm")].parse().unwrap();
        assert!(rmse > 0.0 && rmse < if clean { 7.0 } else { 20.0 }, "shape RMSE {rmse} mm: {r:?}");
        let b2: f64 = r[col(&header, "bad_2_percent")].parse().unwrap();
        let density: f64 = r[col(&header, "density_percent")].parse().unwrap();
        assert!((0.0..=100.0).contains(&b2) && (0.0..=100.0).contains(&density), "{r:?}");
        if r[col(&header, "matcher")] == "sgm" && r[col(&header, "bubbles")] == "none" {
            sgm_clean += 1;
            assert!(b2 < 1.0, "SGM bad-2 {b2} % on the patterned board: {r:?}");
            assert!(density > 80.0, "SGM density {density} %: {r:?}");
        }
    }
    assert_eq!(sgm_clean, 2);
    for name in [
        "points_vs_rmse.png",
        "bad2_vs_depth.png",
        "rmse_per_bubbles.png",
        "bad2_per_bubbles.png",
        "rmse_bars_per_bubbles.png",
        "bad2_bars_per_bubbles.png",
        "matches/board_0.60m_wave_much-far/sgm_error.png",
    ] {
        let p = out.join(name);
        let img = image::open(&p).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(img.width() >= 200 && img.height() >= 150);
    }
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(
        md.contains("## Per matcher")
            && md.contains("## Per bubble condition")
            && md.contains("much-far")
            && md.contains("](rmse_bars_per_bubbles.png)")
            && md.contains("](matches/board_0.60m_wave_much-far/sgm_error.png)"),
        "{md}"
    );
    let cases: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("cases.json")).unwrap()).unwrap();
    assert_eq!(cases["cases"].as_array().unwrap().len(), 3);
    assert!(cases["cases"][0]["disparity_range"][0][1][1].as_u64().unwrap() > 0, "{cases}");

    let scene_json = std::fs::read(out.join("scenes/board_0.50m_wave_none/scene.json")).unwrap();
    let (again, _) = run();
    assert_eq!(again["meta"]["rendered"], 0, "scenes should be reused");
    assert_eq!(
        std::fs::read(out.join("scenes/board_0.50m_wave_none/scene.json")).unwrap(),
        scene_json
    );
    let b2 = |v: &serde_json::Value| {
        v["rows"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r["bad_2_percent"].as_f64())
            .collect::<Vec<_>>()
    };
    assert_eq!(b2(&summary), b2(&again));

    // --report-only rebuilds the CSV and plots from summary.json alone, byte-identical CSV.
    let csv_again = std::fs::read(out.join("results.csv")).unwrap();
    std::fs::remove_file(out.join("results.csv")).unwrap();
    std::fs::remove_file(out.join("bad2_vs_depth.png")).unwrap();
    let o = uw_recon().args(["suite", "--report-only", "--out"]).arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(std::fs::read(out.join("results.csv")).unwrap(), csv_again);
    image::open(out.join("bad2_vs_depth.png")).unwrap();
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn suite_bad_arguments_fail_naming_the_option() {
    // Property: an unknown matcher, object or a bad size, or an eraser that is not asked for or
    // does not load, fails (non-zero exit) before any work, naming the option and what it accepts.
    let out = scratch::scratch_path("bad");
    for (args, want) in [
        (vec!["--matchers", "sgbm"], "semi-dense"),
        (vec!["--objects", "cube"], "board, fish, head"),
        (vec!["--size", "640"], "WIDTHxHEIGHT"),
        (vec!["--jobs", "0"], "--jobs"),
        (vec!["--depth-range-m", "1.0:0.3"], "MIN:MAX"),
        (vec!["--erase-model", "erase.onnx"], "+erased"),
        (
            vec!["--matchers", "sgm+erased", "--erase-model", "/nonexistent/erase.onnx"],
            "--erase-model /nonexistent/erase.onnx",
        ),
    ] {
        let o = uw_recon().arg("suite").args(&args).arg("--out").arg(&out).output().unwrap();
        assert!(!o.status.success(), "{args:?} should fail");
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(e.contains(want), "{args:?}: {e}");
    }
    assert!(!out.join("results.csv").exists());
    std::fs::remove_dir_all(&out).ok();
}

//! End-to-end tests of `uw-recon synth scene`.

#[path = "../support/scratch.rs"]
mod scratch;

use std::process::Command;

fn uw_recon() -> Command {
    Command::new(env!("CARGO_BIN_EXE_uw-recon"))
}

#[test]
fn synth_scene_writes_every_output_and_a_consistent_json_summary() {
    // Property: the command writes the documented files at the requested size; the rig file
    // loads with its physical section and one calibration at the target depth; the disparity
    // PFM has the rectified size; scene.json records the seed.
    let out = scratch::scratch_path("ok");
    let o = uw_recon()
        .args([
            "synth",
            "scene",
            "--scene",
            "fish",
            "--depth-m",
            "0.6",
            "--pattern",
            "dots",
            "--bubbles",
            "little-far",
        ])
        .args([
            "--seed",
            "7",
            "--rig",
            "housing",
            "--size",
            "128x96",
            "--supersample",
            "1",
            "--json",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(summary["image_size"], serde_json::json!([128, 96]));
    // The little-far plume's count depends on the view and the target (hundreds here); the
    // summary's count is the number of bubbles written to bubbles.json.
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("bubbles.json")).unwrap()).unwrap();
    let n = written["bubbles"].as_array().unwrap().len();
    assert!(n > 0 && summary["bubble_count"] == n, "{} vs {n}", summary["bubble_count"]);
    for name in [
        "left.png",
        "right.png",
        "left_rect.png",
        "right_rect.png",
        "clean_left.png",
        "mask.png",
        "mask_right.png",
    ] {
        let img = image::open(out.join(name)).unwrap();
        assert_eq!((img.width(), img.height()), (128, 96), "{name}");
    }
    let d = uw_core::pfm::read_pfm(out.join("disparity.pfm")).unwrap();
    assert_eq!(d.dimensions(), (128, 96));
    assert!(d.pixels().any(|p| p.0[0].is_finite() && p.0[0] > 0.0));
    uw_core::pfm::read_pfm(out.join("vertical_offset.pfm")).unwrap();
    uw_core::pfm::read_pfm(out.join("depth.pfm")).unwrap();
    let mesh = uw_core::export::read_ply(out.join("mesh.ply")).unwrap();
    assert!(mesh.triangles.len() > 1000);
    let rig = uw_core::Rig::load(out.join("rig.json")).unwrap();
    assert!(rig.physical.is_some());
    assert_eq!(rig.calibrations.len(), 1);
    assert_eq!(rig.calibrations[0].depth_m, Some(0.6));
    let scene: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("scene.json")).unwrap()).unwrap();
    assert_eq!(scene["seed"], 7);
    assert_eq!(scene["spec"]["scene"], "fish");
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn synth_scene_bad_arguments_fail_with_clear_messages() {
    // Property: a bad --scene, --bubbles or --size fails (non-zero exit) naming the option's
    // accepted values.
    let out = scratch::scratch_path("bad");
    for (args, want) in [
        (vec!["--scene", "cube"], "mesh:PATH"),
        (vec!["--bubbles", "lots"], "much-near"),
        (vec!["--size", "640"], "WIDTHxHEIGHT"),
        (vec!["--pattern", "stripes"], "wave, dots or none"),
    ] {
        let o = uw_recon()
            .args(["synth", "scene"])
            .args(&args)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert!(!o.status.success(), "{args:?} succeeded");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(want), "{args:?}: {err}");
    }
}

#[test]
fn synth_scene_format_middlebury_writes_a_loadable_middlebury_folder() {
    // Property: --format middlebury writes exactly the Middlebury files, which load_middlebury
    // reads back at the requested size with a finite ground truth disparity somewhere and
    // positive depth; --format both adds our layout beside it in the same folder.
    let out = scratch::scratch_path("mb");
    let o = uw_recon()
        .args([
            "synth",
            "scene",
            "--scene",
            "board",
            "--size",
            "96x72",
            "--supersample",
            "1",
            "--format",
            "middlebury",
            "--json",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    names.sort();
    assert_eq!(names, ["calib.txt", "disp0.pfm", "im0.png", "im1.png", "mask0nocc.png"]);
    let m = uw_eval::load_middlebury(&out).unwrap();
    assert_eq!(m.left.dimensions(), (96, 72));
    let d = m.disparity.unwrap();
    let finite: Vec<f32> = d.pixels().map(|p| p.0[0]).filter(|v| v.is_finite()).collect();
    assert!(!finite.is_empty());
    assert!(finite.iter().all(|&v| m.calib.depth_from_disparity_m(v as f64) > 0.0));
    let o = uw_recon()
        .args([
            "synth",
            "scene",
            "--scene",
            "board",
            "--size",
            "96x72",
            "--supersample",
            "1",
            "--format",
            "both",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.join("left_rect.png").is_file() && out.join("calib.txt").is_file());
    let bad = uw_recon()
        .args(["synth", "scene", "--format", "kitti", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("middlebury"));
    std::fs::remove_dir_all(&out).ok();
}

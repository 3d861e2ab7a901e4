//! End-to-end tests of `uw-recon synth calib`.

#[path = "../support/scratch.rs"]
mod scratch;

use std::process::Command;

fn uw_recon() -> Command {
    Command::new(env!("CARGO_BIN_EXE_uw-recon"))
}

#[test]
fn synth_calib_writes_the_documented_files_and_json_summary() {
    // Property: the command writes left/right PNG pairs and a truth.json that loads, and its
    // --json summary agrees with them (views, image size, corner counts).
    let out = scratch::scratch_path("ok");
    let o = uw_recon()
        .args([
            "synth",
            "calib",
            "--rig",
            "tank",
            "--views",
            "2",
            "--scale",
            "0.25",
            "--supersample",
            "1",
            "--json",
        ])
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(summary["views"], 2);
    assert_eq!(summary["image_size"], serde_json::json!([320, 256]));
    for name in ["left_000.png", "right_000.png", "left_001.png", "right_001.png"] {
        let img = image::open(out.join(name)).unwrap();
        assert_eq!((img.width(), img.height()), (320, 256), "{name}");
    }
    let truth = uw_sim::CalibTruth::load(out.join("truth.json")).unwrap();
    assert_eq!(truth.views.len(), 2);
    assert_eq!(summary["visible_corners"][0][0], truth.views[0].left.visible());
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn synth_calib_bad_rig_file_fails_with_a_message_naming_it() {
    let dir = scratch::scratch_path("bad");
    std::fs::create_dir_all(&dir).unwrap();
    let rig = dir.join("broken.json");
    std::fs::write(&rig, "{ not json").unwrap();
    let o = uw_recon()
        .args(["synth", "calib", "--rig"])
        .arg(&rig)
        .arg("--out")
        .arg(dir.join("o"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("broken.json") && err.contains("rig"), "{err}");
    let o = uw_recon()
        .args(["synth", "calib", "--rig", "no-such-rig", "--out"])
        .arg(dir.join("o"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("neither a built-in rig"));
    std::fs::remove_dir_all(&dir).ok();
}

//! End-to-end tests of `uw-recon reconstruct` on a small rendered scene (320x240 fish at 0.6 m).

#[path = "../support/scratch.rs"]
mod scratch;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

fn uw_recon() -> Command {
    Command::new(env!("CARGO_BIN_EXE_uw-recon"))
}

/// One scene for all tests of this binary, rendered once.
fn scene() -> &'static Path {
    static SCENE: OnceLock<PathBuf> = OnceLock::new();
    SCENE.get_or_init(|| {
        let dir = scratch::scratch_path("scene");
        let o = uw_recon()
            .args([
                "synth",
                "scene",
                "--scene",
                "fish",
                "--depth-m",
                "0.6",
                "--pattern",
                "wave",
                "--seed",
                "5",
            ])
            .args(["--size", "320x240", "--supersample", "1", "--out"])
            .arg(&dir)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        dir
    })
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn scene_dir_reconstructs_scores_and_writes_every_output() {
    // Property: exit 0; the JSON has the documented metric keys with sane values (SGM on this
    // scene: EPE < 1 px, bad-2 < 1 %, density > 72 %; measured 0.39 px, 0.17 %, 82 %); every output
    // file exists and the cloud PLY has as many points as the summary says (Poisson mesh too);
    // progress went to stderr.
    let out = scratch::scratch_path("scene-out");
    let o = uw_recon()
        .args(["reconstruct", "--json", "--exact", "--poisson", "--scene-dir"])
        .arg(scene())
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for k in [
        "bad_2_percent",
        "bad_1_percent",
        "epe_px",
        "density_percent",
        "rmse_mm",
        "points",
        "seconds",
    ] {
        assert!(s.get(k).is_some(), "missing key {k} in {s}");
    }
    assert!(s["epe_px"].as_f64().unwrap() < 1.0, "{s}");
    assert!(s["bad_2_percent"].as_f64().unwrap() < 1.0, "{s}");
    assert!(s["density_percent"].as_f64().unwrap() > 72.0, "{s}");
    assert!(s["exact_triangulation"]["points"].as_u64().unwrap() > 4000, "{s}");
    for name in [
        "cloud.ply",
        "mesh.ply",
        "mesh.obj",
        "mesh.mtl",
        "mesh.png",
        "mesh.glb",
        "poisson.ply",
        "disparity.pfm",
        "disparity.png",
        "shape.png",
        "error.png",
        "summary.json",
    ] {
        assert!(out.join(name).is_file(), "{name}");
    }
    // error.png's statistics: as many points as the cloud, an RMSE no smaller than the one after
    // ICP would allow to be much better (same points, no alignment), a 95th percentile above
    // the median's magnitude.
    let e = &s["error_map"];
    assert_eq!(e["points"], s["points"], "{s}");
    let rmse = e["rmse_mm"].as_f64().unwrap();
    assert!(rmse > 0.0 && rmse < 20.0, "{s}");
    assert!(e["p95_abs_mm"].as_f64().unwrap() >= e["median_mm"].as_f64().unwrap().abs(), "{s}");
    for name in ["shape.png", "error.png"] {
        let img = image::open(out.join(name)).unwrap();
        assert!(
            img.width() > 600 && img.height() > 200,
            "{name}: {}x{}",
            img.width(),
            img.height()
        );
    }
    assert!(s["poisson_triangles"].as_u64().unwrap() > 7000, "{s}");
    let cloud = uw_core::export::read_ply(out.join("cloud.ply")).unwrap();
    assert_eq!(cloud.positions.len() as u64, s["points"].as_u64().unwrap());
    assert!(cloud.colors.is_some() && cloud.normals.is_some());
    assert!(stderr(&o).contains("match"), "{}", stderr(&o));
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn explicit_files_with_a_mask_reconstruct_without_scores() {
    // Property: the --rig/--left/--right form works on the same files; without ground truth the
    // metric keys are present and null, `points` is a positive count.
    let out = scratch::scratch_path("files-out");
    let d = scene();
    let o = uw_recon()
        .args(["reconstruct", "--json", "--depth-range-m", "0.4:0.9"])
        .arg("--rig")
        .arg(d.join("rig.json"))
        .arg("--left")
        .arg(d.join("left.png"))
        .arg("--right")
        .arg(d.join("right.png"))
        .arg("--mask-left")
        .arg(d.join("mask.png"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(s["bad_2_percent"].is_null() && s["rmse_mm"].is_null(), "{s}");
    assert!(s["points"].as_u64().unwrap() > 1000, "{s}");
    assert_eq!(s["scored"], false);
    // No truth: shape.png but no error.png.
    assert!(out.join("shape.png").is_file() && !out.join("error.png").exists());
    assert!(s["error_map"].is_null(), "{s}");
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn bad_input_fails_with_messages_naming_the_file_and_the_fix() {
    // Property: each bad input exits non-zero (no panic) with a message naming the culprit.
    let d = scene();
    let tmp = scratch::scratch_path("bad");
    std::fs::create_dir_all(&tmp).unwrap();
    let small = tmp.join("small.png");
    image::RgbImage::new(160, 120).save(&small).unwrap();
    let junk = tmp.join("junk.png");
    std::fs::write(&junk, b"not a png").unwrap();
    let out = tmp.join("out");
    let run = |left: &Path, right: &Path, extra: &[&str]| {
        uw_recon()
            .arg("reconstruct")
            .arg("--rig")
            .arg(d.join("rig.json"))
            .arg("--left")
            .arg(left)
            .arg("--right")
            .arg(right)
            .arg("--out")
            .arg(&out)
            .args(extra)
            .output()
            .unwrap()
    };
    let (l, r) = (d.join("left.png"), d.join("right.png"));
    let missing = tmp.join("nope.png");
    for (o, want) in [
        (run(&missing, &r, &[]), vec!["nope.png", "not found"]),
        (run(&junk, &r, &[]), vec!["junk.png", "cannot read"]),
        (run(&l, &small, &[]), vec!["small.png", "160x120", "one stereo pair"]),
        (run(&small, &small, &[]), vec!["small.png", "320x240", "resolution"]),
        (
            run(&l, &r, &["--depth-range-m", "0.02:1.0"]),
            vec!["disparity range larger than the image", "minimum depth"],
        ),
        (run(&l, &r, &["--depth-range-m", "1.0:0.5"]), vec!["MIN < MAX"]),
        (run(&l, &r, &["--mask-left", missing.to_str().unwrap()]), vec!["--mask-left", "nope.png"]),
    ] {
        let e = stderr(&o);
        assert!(!o.status.success(), "should fail: {e}");
        assert!(!e.contains("panicked"), "{e}");
        for w in want {
            assert!(e.contains(w), "expected {w:?} in: {e}");
        }
    }
    let o = uw_recon()
        .args(["reconstruct", "--scene-dir"])
        .arg(tmp.join("no-scene"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success() && stderr(&o).contains("no-scene"), "{}", stderr(&o));
    std::fs::remove_dir_all(&tmp).ok();
}

#[test]
fn middlebury_folder_reconstructs_and_scores_like_its_scene() {
    // Property: a simulator render written as a Middlebury folder (calib.txt, im0/im1, disp0.pfm,
    // mask0nocc.png) reconstructs from the rectified pair alone, with the depth range taken from
    // calib.txt's vmin/vmax, scores bad-2 < 2 % and density > 60 % (measured 0.9 %, 67 %), writes
    // its cloud, and reports no shape RMSE (Middlebury has no surface); a folder without calib.txt
    // is an error naming the file.
    let dir = scratch::scratch_path("mb-scene");
    let o = uw_recon()
        .args([
            "synth",
            "scene",
            "--scene",
            "head",
            "--depth-m",
            "0.6",
            "--pattern",
            "wave",
            "--seed",
            "5",
        ])
        .args(["--size", "320x240", "--supersample", "1", "--format", "middlebury", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let out = scratch::scratch_path("mb-out");
    let o = uw_recon()
        .args(["reconstruct", "--json", "--middlebury"])
        .arg(&dir)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(s["bad_2_percent"].as_f64().unwrap() < 2.0, "{s}");
    assert!(s["density_percent"].as_f64().unwrap() > 60.0, "{s}");
    assert!(s["rmse_mm"].is_null(), "{s}");
    assert!(s["points"].as_u64().unwrap() > 1000, "{s}");
    assert!(out.join("cloud.ply").is_file());

    std::fs::remove_file(dir.join("calib.txt")).unwrap();
    let o = uw_recon()
        .args(["reconstruct", "--middlebury"])
        .arg(&dir)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(stderr(&o).contains("calib.txt"), "{}", stderr(&o));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn learned_matcher_with_a_model_file_reconstructs_and_names_model_and_backend() {
    // Property: `--matcher mc-cnn-fast --model F.onnx --backend cpu` (random weights written
    // here, so no shipped or trained file is needed) exits 0 and its JSON names the matcher, the
    // model file, the backend in use and the aggregation; the match is usable (bad-2 < 10 %,
    // density > 50 %: random MC-CNN-fast features are a usable descriptor on this textured
    // scene). The learned options are refused with a classical matcher, a head for a
    // dot-product net names the head, and an unknown backend lists the backends.
    let dir = scratch::scratch_path("cnn-model");
    std::fs::create_dir_all(&dir).unwrap();
    let model = dir.join("features.onnx");
    let net = uw_gpu::StereoNet::random(uw_gpu::Matcher::McCnnFast, 3);
    std::fs::write(&model, net.features.to_onnx().encode()).unwrap();
    let out = dir.join("out");
    let o = uw_recon()
        .args([
            "reconstruct",
            "--json",
            "--matcher",
            "mc-cnn-fast",
            "--backend",
            "cpu",
            "--aggregate",
            "sgm",
            "--model",
        ])
        .arg(&model)
        .arg("--scene-dir")
        .arg(scene())
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(s["matcher"], "mc-cnn-fast", "{s}");
    assert_eq!(s["backend"], "cpu", "{s}");
    assert_eq!(s["aggregate"], "sgm", "{s}");
    assert_eq!(s["model"].as_str().unwrap(), model.display().to_string(), "{s}");
    assert!(
        s["bad_2_percent"].as_f64().unwrap() < 10.0
            && s["density_percent"].as_f64().unwrap() > 50.0,
        "{s}"
    );

    let run = |args: &[&str]| {
        uw_recon()
            .arg("reconstruct")
            .args(args)
            .arg("--scene-dir")
            .arg(scene())
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap()
    };
    let o = run(&["--matcher", "sgm", "--backend", "cpu"]);
    assert!(
        !o.status.success()
            && stderr(&o).contains("--backend")
            && stderr(&o).contains("is for the learned matchers"),
        "{}",
        stderr(&o)
    );
    let m = model.display().to_string();
    let o = run(&["--matcher", "mc-cnn-fast", "--model", &m, "--head", &m]);
    assert!(
        !o.status.success() && stderr(&o).contains("dot product") && stderr(&o).contains(&m),
        "{}",
        stderr(&o)
    );
    let o = run(&["--matcher", "mc-cnn-fast", "--model", &m, "--backend", "cuda"]);
    assert!(!o.status.success() && stderr(&o).contains("auto, wgpu, ort or cpu"), "{}", stderr(&o));
    std::fs::remove_dir_all(&dir).ok();
}

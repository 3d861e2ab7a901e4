//! End-to-end tests of `uw-recon segment`, `uw-recon restore` and of `reconstruct --mask /
//! --texture`, on a small rendered scene with tiny random-weight networks written here as ONNX
//! (no shipped or trained weights needed).

#[path = "../support/scratch.rs"]
mod scratch;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;
use uw_gpu::{Conv2d, Layer, MaxPool, Network, Node, Tensor, Upsample};

fn uw_recon() -> Command {
    Command::new(env!("CARGO_BIN_EXE_uw-recon"))
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn json(o: &Output) -> serde_json::Value {
    assert!(o.status.success(), "{}", stderr(o));
    serde_json::from_slice(&o.stdout).unwrap()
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
        assert!(o.status.success(), "{}", stderr(&o));
        dir
    })
}

/// A tiny U-Net with random weights: conv 3x3 (3 -> 4, ReLU), `pools` stride-2 max pools,
/// conv 3x3 (4 -> 4, ReLU), nearest upsampling back, concatenation with the first conv, conv
/// 1x1 (8 -> `out`).
fn tiny_unet(pools: usize, out: usize, seed: u64) -> Network {
    let mut rng = uw_core::rng::Rng::new(seed);
    let mut conv = |c_in: usize, c_out: usize, k: usize, relu: bool| {
        let b = (3.0 / (c_in * k * k) as f64).sqrt();
        let w = Tensor::from_fn([c_out, c_in, k, k], |_, _, _, _| rng.range(-b, b) as f32);
        Layer::Conv(Conv2d::same(w, vec![0.0; c_out], 1, relu))
    };
    let mut nodes = vec![Node { layer: conv(3, 4, 3, true), inputs: vec![0] }];
    let mut v = 1;
    for _ in 0..pools {
        nodes.push(Node { layer: Layer::MaxPool(MaxPool::k2(2)), inputs: vec![v] });
        v = nodes.len();
    }
    nodes.push(Node { layer: conv(4, 4, 3, true), inputs: vec![v] });
    v = nodes.len();
    nodes.push(Node {
        layer: Layer::Upsample { factor: 1 << pools, mode: Upsample::Nearest },
        inputs: vec![v],
    });
    v = nodes.len();
    nodes.push(Node { layer: Layer::Concat, inputs: vec![1, v] });
    v = nodes.len();
    nodes.push(Node { layer: conv(8, out, 1, false), inputs: vec![v] });
    let output = nodes.len();
    Network { name: "tiny-unet".into(), input_channels: 3, nodes, output, onnx: None }
}

/// The networks as ONNX files in `dir`: (U-Net with 2 outputs, restorer with 3, a 3-output
/// "U-Net" for the error path).
fn models(dir: &Path) -> (PathBuf, PathBuf) {
    std::fs::create_dir_all(dir).unwrap();
    let (u, r) = (dir.join("unet.onnx"), dir.join("restore.onnx"));
    std::fs::write(&u, tiny_unet(4, 2, 1).to_onnx().encode()).unwrap();
    std::fs::write(&r, tiny_unet(2, 3, 2).to_onnx().encode()).unwrap();
    (u, r)
}

fn finite(s: &serde_json::Value, k: &str) -> f64 {
    let v = s[k].as_f64().unwrap_or_else(|| panic!("{k} is not a number in {s}"));
    assert!(v.is_finite(), "{k} = {v}");
    v
}

#[test]
fn segment_and_restore_score_a_scene_folder() {
    // Property: on a scene folder both commands exit 0, write an image of the input's size and
    // print finite scores in [0, 1] (IoU, boundary F, SSIM) and dB (PSNR); --right writes the
    // right view's mask too; the JSON names the model file and the backend.
    let dir = scratch::scratch_path("scored");
    let (unet, restore) = models(&dir);
    let out = dir.join("mask.png");
    let s = json(
        &uw_recon()
            .args(["segment", "--json", "--backend", "cpu", "--model"])
            .arg(&unet)
            .arg("--scene-dir")
            .arg(scene())
            .arg("-o")
            .arg(&out)
            .arg("--right")
            .arg(scene().join("right.png"))
            .arg("--out-right")
            .arg(dir.join("mask_right.png"))
            .output()
            .unwrap(),
    );
    for k in ["mask_iou", "boundary_f_score", "target_fraction"] {
        let v = finite(&s, k);
        assert!((0.0..=1.0).contains(&v), "{k} = {v}");
    }
    assert_eq!(s["backend"], "cpu", "{s}");
    assert_eq!(s["model"].as_str().unwrap(), unet.display().to_string());
    assert_eq!(s["multiple"], serde_json::json!([16, 16]), "{s}");
    assert!(finite(&s["stage_seconds"], "segment") >= 0.0);
    assert_eq!(image::open(&out).unwrap().to_luma8().dimensions(), (320, 240));
    assert_eq!(
        image::open(dir.join("mask_right.png")).unwrap().to_luma8().dimensions(),
        (320, 240)
    );

    let out = dir.join("restored.png");
    let s = json(
        &uw_recon()
            .args(["restore", "--json", "--backend", "cpu", "--model"])
            .arg(&restore)
            .arg("--scene-dir")
            .arg(scene())
            .arg("-o")
            .arg(&out)
            .output()
            .unwrap(),
    );
    for k in ["psnr_input_db", "psnr_db"] {
        assert!(finite(&s, k) > 0.0, "{k} in {s}");
    }
    for k in ["ssim_input", "ssim"] {
        let v = finite(&s, k);
        assert!(v > -1.0 && v <= 1.0, "{k} = {v}");
    }
    assert!(finite(&s["stage_seconds"], "restore") >= 0.0);
    assert_eq!(image::open(&out).unwrap().to_rgb8().dimensions(), (320, 240));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_inputs_fail_with_messages_naming_the_file_and_the_fix() {
    // Property: an unreadable PNG, a mask of another size, a non-binary mask, a network with the
    // wrong channel count and missing shipped weights are errors (exit != 0, no panic) whose
    // message names the file and says what to give.
    let dir = scratch::scratch_path("bad");
    let (unet, restore) = models(&dir);
    let run = |args: &[&std::ffi::OsStr]| uw_recon().args(args).output().unwrap();
    let os = |s: &str| std::ffi::OsString::from(s);
    let garbage = dir.join("garbage.png");
    std::fs::write(&garbage, b"not a png").unwrap();
    let out = dir.join("o.png");
    let o = run(&[
        &os("segment"),
        garbage.as_os_str(),
        &os("--model"),
        unet.as_os_str(),
        &os("-o"),
        out.as_os_str(),
    ]);
    assert!(
        !o.status.success() && stderr(&o).contains("garbage.png") && stderr(&o).contains("PNG"),
        "{}",
        stderr(&o)
    );
    assert!(!stderr(&o).contains("panicked"), "{}", stderr(&o));

    let small = dir.join("small_mask.png");
    image::GrayImage::new(10, 10).save(&small).unwrap();
    let left = scene().join("left.png");
    let o = run(&[
        &os("restore"),
        left.as_os_str(),
        &os("--model"),
        restore.as_os_str(),
        &os("--mask"),
        small.as_os_str(),
        &os("-o"),
        out.as_os_str(),
    ]);
    assert!(
        !o.status.success()
            && stderr(&o).contains("small_mask.png")
            && stderr(&o).contains("10x10"),
        "{}",
        stderr(&o)
    );

    let grey = dir.join("grey_mask.png");
    image::GrayImage::from_fn(320, 240, |x, _| image::Luma([(x % 256) as u8])).save(&grey).unwrap();
    let o = run(&[
        &os("restore"),
        left.as_os_str(),
        &os("--model"),
        restore.as_os_str(),
        &os("--mask"),
        grey.as_os_str(),
        &os("-o"),
        out.as_os_str(),
    ]);
    assert!(
        !o.status.success()
            && stderr(&o).contains("grey_mask.png")
            && stderr(&o).contains("not a binary mask"),
        "{}",
        stderr(&o)
    );

    // The restorer (3 outputs) given as the U-Net.
    let o = run(&[
        &os("segment"),
        left.as_os_str(),
        &os("--model"),
        restore.as_os_str(),
        &os("-o"),
        out.as_os_str(),
    ]);
    assert!(
        !o.status.success()
            && stderr(&o).contains("restore.onnx")
            && stderr(&o).contains("outputs 3 channels"),
        "{}",
        stderr(&o)
    );
    if !uw_pipeline::segment::UNET_SHIPPED {
        let o = run(&[&os("segment"), left.as_os_str(), &os("-o"), out.as_os_str()]);
        assert!(
            !o.status.success()
                && stderr(&o).contains("models/unet/model.onnx")
                && stderr(&o).contains("--model"),
            "{}",
            stderr(&o)
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn reconstruct_takes_its_masks_and_texture_from_the_flags() {
    // Property: `--mask truth` reports mask_iou 1 (the mask used is the truth), `--mask none`
    // reports null, `--mask PATH` (the scene's own mask) reports 1, `--mask unet --unet-model F`
    // runs the segment stage and reports an IoU in [0, 1] and its time; `--texture raw` makes the
    // mesh texture the rectified left image, `--texture recovered --restore-model F` a different
    // one and times the texture stage. Every run keeps the documented keys.
    let dir = scratch::scratch_path("flags");
    let (unet, restore) = models(&dir);
    let out = dir.join("out");
    let run = |extra: &[&std::ffi::OsStr]| {
        json(
            &uw_recon()
                .args(["reconstruct", "--json", "--depth-range-m", "0.4:0.9", "--scene-dir"])
                .arg(scene())
                .arg("--out")
                .arg(&out)
                .args(extra)
                .output()
                .unwrap(),
        )
    };
    let os = std::ffi::OsStr::new;
    let s = run(&[os("--mask"), os("truth"), os("--texture"), os("raw")]);
    assert_eq!(s["mask"], "given", "{s}");
    assert_eq!(s["texture"], "raw", "{s}");
    assert_eq!(s["mask_iou"].as_f64(), Some(1.0), "{s}");
    assert!(s["bad_2_percent"].as_f64().is_some(), "{s}");
    let tex = image::open(out.join("mesh.png")).unwrap().to_rgb8();
    assert_eq!(tex, image::open(out.join("rectified_left.png")).unwrap().to_rgb8());

    let s = run(&[os("--mask"), os("none"), os("--texture"), os("raw")]);
    assert_eq!(s["mask"], "none", "{s}");
    assert!(s["mask_iou"].is_null(), "{s}");
    assert!(s["points"].as_u64().unwrap() > 0);

    let path = scene().join("mask.png");
    let s = run(&[os("--mask"), path.as_os_str(), os("--texture"), os("raw")]);
    assert_eq!(s["mask"].as_str().unwrap(), path.display().to_string());
    assert_eq!(s["mask_iou"].as_f64(), Some(1.0), "{s}");

    let s = run(&[
        os("--mask"),
        os("unet"),
        os("--unet-model"),
        unet.as_os_str(),
        os("--net-backend"),
        os("cpu"),
        os("--texture"),
        os("recovered"),
        os("--restore-model"),
        restore.as_os_str(),
    ]);
    assert_eq!(s["mask"], "unet", "{s}");
    assert_eq!(s["segmenter"], "unet", "{s}");
    assert_eq!(s["restorer"], "cnn", "{s}");
    let iou = finite(&s, "mask_iou");
    assert!((0.0..=1.0).contains(&iou), "{iou}");
    assert!(
        finite(&s["stage_seconds"], "segment") >= 0.0
            && finite(&s["stage_seconds"], "texture") >= 0.0,
        "{s}"
    );
    assert_eq!(s["restorer_details"]["backend"], "cpu", "{s}");
    let tex = image::open(out.join("mesh.png")).unwrap().to_rgb8();
    assert_ne!(tex, image::open(out.join("rectified_left.png")).unwrap().to_rgb8());

    // A U-Net that sees no target (P(target) = 0 everywhere) is an error that says so.
    let blind = dir.join("blind.onnx");
    let mut net = tiny_unet(1, 2, 3);
    if let Some(Node { layer: Layer::Conv(c), .. }) = net.nodes.last_mut() {
        c.weight = Tensor::zeros(c.weight.shape());
        c.bias = vec![1.0, 0.0];
    }
    std::fs::write(&blind, net.to_onnx().encode()).unwrap();
    let o = uw_recon()
        .args(["reconstruct", "--mask", "unet", "--unet-model"])
        .arg(&blind)
        .arg("--scene-dir")
        .arg(scene())
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success() && stderr(&o).contains("found no target"), "{}", stderr(&o));

    let o = uw_recon()
        .args(["reconstruct", "--mask", "truth", "--rig"])
        .arg(scene().join("rig.json"))
        .arg("--left")
        .arg(scene().join("left.png"))
        .arg("--right")
        .arg(scene().join("right.png"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        !o.status.success()
            && stderr(&o).contains("--mask truth")
            && stderr(&o).contains("--mask-left"),
        "{}",
        stderr(&o)
    );
    std::fs::remove_dir_all(&dir).ok();
}

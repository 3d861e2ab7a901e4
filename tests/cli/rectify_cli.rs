//! End-to-end tests of `uw-recon rectify` on small synthetic images.

#[path = "../support/scratch.rs"]
mod scratch;

use image::{GrayImage, ImageBuffer, Luma, Rgb, RgbImage};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use std::path::PathBuf;
use std::process::Command;
use uw_core::{PinholeCamera, Rig, StereoCalibration};

fn rig_file(dir: &std::path::Path) -> PathBuf {
    let mut rig = Rig::new("test");
    let cam = PinholeCamera::from_hfov(320, 240, 60.0);
    rig.calibrations.push(StereoCalibration {
        depth_m: Some(0.6),
        left: cam,
        right: cam,
        left_from_right: Isometry3::from_parts(
            Translation3::new(0.1, 0.0, 0.0),
            UnitQuaternion::from_euler_angles(0.0, -0.03, 0.0),
        ),
        rms_px: None,
        uncertainty: None,
    });
    let p = dir.join("rig.json");
    rig.save(&p).unwrap();
    p
}

fn uw() -> Command {
    Command::new(env!("CARGO_BIN_EXE_uw-recon"))
}

/// Rectified outputs keep the input's format (8-bit RGB and 16-bit grey), the JSON carries Q
/// and the baseline (0.1 m within 1e-12).
#[test]
fn rectify_writes_pngs_of_the_input_format_and_json() {
    let dir = scratch::scratch_dir("ok");
    let rig = rig_file(&dir);
    let rgb = RgbImage::from_fn(320, 240, |x, y| Rgb([x as u8, y as u8, (x ^ y) as u8]));
    let g16 =
        ImageBuffer::<Luma<u16>, Vec<u16>>::from_fn(320, 240, |x, y| Luma([(x * 200 + y) as u16]));
    for (tag, save) in [("rgb", 0), ("g16", 1)] {
        let (l, r) = (dir.join(format!("{tag}_l.png")), dir.join(format!("{tag}_r.png")));
        if save == 0 {
            rgb.save(&l).unwrap();
            rgb.save(&r).unwrap();
        } else {
            g16.save(&l).unwrap();
            g16.save(&r).unwrap();
        }
        let out = dir.join(format!("out_{tag}"));
        let o = uw()
            .args([
                "rectify",
                "--rig",
                rig.to_str().unwrap(),
                "--left",
                l.to_str().unwrap(),
                "--right",
                r.to_str().unwrap(),
            ])
            .args(["--out", out.to_str().unwrap(), "--depth-m", "0.7", "--json"])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert!((v["rectification"]["baseline_m"].as_f64().unwrap() - 0.1).abs() < 1e-12);
        assert_eq!(v["rectification"]["q"].as_array().unwrap().len(), 4);
        let img = image::open(out.join("left_rect.png")).unwrap();
        assert_eq!(
            img.color(),
            if save == 0 { image::ColorType::Rgb8 } else { image::ColorType::L16 }
        );
        assert_eq!((img.width(), img.height()), (320, 240));
        assert!(out.join("rectification.json").exists());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A size mismatch names the file and both sizes; an unreadable image names the file.
#[test]
fn rectify_errors_name_the_file() {
    let dir = scratch::scratch_dir("err");
    let rig = rig_file(&dir);
    let (l, r, bad) = (dir.join("l.png"), dir.join("r.png"), dir.join("bad.png"));
    GrayImage::new(320, 240).save(&l).unwrap();
    GrayImage::new(640, 480).save(&r).unwrap();
    std::fs::write(&bad, b"not a png").unwrap();
    let run = |right: &PathBuf| {
        let o = uw()
            .args([
                "rectify",
                "--rig",
                rig.to_str().unwrap(),
                "--left",
                l.to_str().unwrap(),
                "--right",
                right.to_str().unwrap(),
            ])
            .args(["--out", dir.join("out").to_str().unwrap()])
            .output()
            .unwrap();
        assert!(!o.status.success());
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let e = run(&r);
    assert!(e.contains("r.png") && e.contains("640x480") && e.contains("320x240"), "{e}");
    let e = run(&bad);
    assert!(e.contains("bad.png"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

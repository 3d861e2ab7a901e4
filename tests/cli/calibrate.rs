//! `uw-recon calibrate` and `uw-recon rig import-opencv` end to end: rendered checkerboard pairs
//! in, a rig file and a JSON summary out.

#[path = "../support/scratch.rs"]
mod scratch;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector2, Vector3};
use std::path::Path;
use std::process::Command;
use uw_core::{Distortion, PinholeCamera};

fn uw_recon() -> Command {
    Command::new(env!("CARGO_BIN_EXE_uw-recon"))
}

fn left_camera() -> PinholeCamera {
    PinholeCamera {
        width: 480,
        height: 360,
        fx: 420.0,
        fy: 421.0,
        cx: 241.0,
        cy: 178.5,
        distortion: Distortion { k1: -0.12, k2: 0.03, p1: 0.0005, p2: -0.0003, k3: 0.0 },
    }
}

fn right_camera() -> PinholeCamera {
    PinholeCamera { fx: 418.0, fy: 419.5, cx: 238.0, cy: 181.0, ..left_camera() }
}

fn left_from_right() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.1, 0.001, -0.002),
        UnitQuaternion::from_scaled_axis(Vector3::new(0.005, -0.03, 0.002)),
    )
}

const SQ: f64 = 0.025;
const COLS: usize = 9;
const ROWS: usize = 6;

/// Grey level of the board at board coordinates (x, y) metres: (COLS+1)x(ROWS+1) squares with the
/// top-left one black, the inner corner (0, 0) at the origin, a one-square white margin, grey
/// background beyond.
fn board_shade(x: f64, y: f64) -> f64 {
    let (i, j) = ((x / SQ).floor() as i64 + 1, (y / SQ).floor() as i64 + 1);
    if !(-1..=COLS as i64 + 1).contains(&i) || !(-1..=ROWS as i64 + 1).contains(&j) {
        return 120.0;
    }
    if i < 0 || j < 0 || i > COLS as i64 || j > ROWS as i64 {
        return 225.0;
    }
    if (i + j) % 2 == 0 { 25.0 } else { 225.0 }
}

/// Renders the board at `cam_from_board` with 3x3 supersampling; `rays[k]` holds the normalised
/// rays of the camera's subpixels (computed once per camera).
fn render(
    cam: &PinholeCamera,
    rays: &[Vector2<f64>],
    cam_from_board: &Isometry3<f64>,
) -> image::GrayImage {
    let board_from_cam = cam_from_board.inverse();
    let o = board_from_cam * Point3::origin();
    image::GrayImage::from_fn(cam.width, cam.height, |x, y| {
        let mut acc = 0.0;
        for s in 0..9 {
            let n = rays[((y * cam.width + x) * 9 + s) as usize];
            let d = board_from_cam * Vector3::new(n.x, n.y, 1.0);
            let t = -o.z / d.z;
            acc += if t > 0.0 { board_shade(o.x + t * d.x, o.y + t * d.y) } else { 120.0 };
        }
        image::Luma([(acc / 9.0).round() as u8])
    })
}

fn subpixel_rays(cam: &PinholeCamera) -> Vec<Vector2<f64>> {
    let mut v = Vec::with_capacity((cam.width * cam.height * 9) as usize);
    for y in 0..cam.height {
        for x in 0..cam.width {
            for s in 0..9 {
                let px = Vector2::new(
                    x as f64 + ((s % 3) as f64 - 1.0) / 3.0,
                    y as f64 + ((s / 3) as f64 - 1.0) / 3.0,
                );
                v.push(cam.pixel_to_normalized(px).unwrap());
            }
        }
    }
    v
}

/// 8 board poses in the left camera (tilted up to ~35 degrees, 0.45-0.65 m away), all seen whole
/// by both cameras.
fn poses() -> Vec<Isometry3<f64>> {
    let centre = Vector3::new(4.0 * SQ, 2.5 * SQ, 0.0);
    [
        ([0.0, 0.0, 0.0], [0.05, 0.0, 0.5]),
        ([0.5, 0.0, 0.1], [0.05, -0.02, 0.55]),
        ([-0.5, 0.1, -0.1], [0.04, 0.02, 0.5]),
        ([0.0, 0.55, 0.2], [0.06, 0.0, 0.6]),
        ([0.1, -0.55, -0.2], [0.03, 0.01, 0.55]),
        ([0.35, 0.35, 0.3], [0.0, -0.03, 0.62]),
        ([-0.35, -0.3, 0.0], [0.09, 0.03, 0.58]),
        ([0.3, -0.3, -0.3], [0.05, 0.04, 0.65]),
    ]
    .iter()
    .map(|(r, p)| {
        let rot = UnitQuaternion::from_scaled_axis(Vector3::from(*r));
        Isometry3::from_parts(Translation3::from(Vector3::from(*p) - rot * centre), rot)
    })
    .collect()
}

/// Writes the pairs; view 3's right image shows no board (to be rejected, not fatal).
fn write_set(dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    let (lc, rc) = (left_camera(), right_camera());
    let (lr, rr) = (subpixel_rays(&lc), subpixel_rays(&rc));
    let right_from_left = left_from_right().inverse();
    for (i, p) in poses().iter().enumerate() {
        render(&lc, &lr, p).save(dir.join(format!("left_{i:03}.png"))).unwrap();
        let right = if i == 3 {
            image::GrayImage::from_pixel(rc.width, rc.height, image::Luma([120]))
        } else {
            render(&rc, &rr, &(right_from_left * p))
        };
        right.save(dir.join(format!("right_{i:03}.png"))).unwrap();
    }
}

#[test]
fn calibrates_rendered_pairs_and_appends_to_the_rig() {
    // Property: on 8 rendered 480x360 pairs (one right image without a board) the CLI reports the
    // missing board as rejected, uses 7 stereo views, reaches RMS < 0.3 px, recovers fx and the
    // baseline within 1 % and the depth tag within 2 % of the median board distance; --append
    // adds a second calibration to the same rig file.
    let dir = scratch::scratch_path("set");
    write_set(&dir);
    let rig = dir.join("rig.json");
    let run = |append: bool| {
        let mut cmd = uw_recon();
        cmd.args(["calibrate"])
            .arg(&dir)
            .args(["--board", "9x6", "--square-mm", "25", "--json", "--out"])
            .arg(&rig);
        if append {
            cmd.arg("--append");
        }
        let out = cmd.output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap()
    };
    let j = run(false);
    eprintln!("calibrate --json: {j}");
    let rms = &j["rms_px"];
    for k in ["left", "right", "stereo"] {
        assert!(rms[k].as_f64().unwrap() < 0.3, "{j}");
    }
    assert_eq!(j["views_used"].as_array().unwrap().len(), 7, "{j}");
    let rej = j["views_rejected"].as_array().unwrap();
    assert_eq!(rej.len(), 1, "{j}");
    assert_eq!((rej[0]["view"].as_str(), rej[0]["camera"].as_str()), (Some("003"), Some("right")));
    assert!(!rej[0]["reason"].as_str().unwrap().is_empty());
    let fx = j["left"]["fx"].as_f64().unwrap();
    assert!((fx / left_camera().fx - 1.0).abs() < 0.01, "fx {fx}");
    let b = j["baseline_m"].as_f64().unwrap();
    assert!((b / left_from_right().translation.vector.norm() - 1.0).abs() < 0.01, "baseline {b}");
    let mut zs: Vec<f64> =
        poses().iter().map(|p| (p * Point3::new(4.0 * SQ, 2.5 * SQ, 0.0)).z).collect();
    zs.remove(3);
    zs.sort_by(f64::total_cmp);
    let median = zs[3];
    let depth = j["depth_m"].as_f64().unwrap();
    assert!((depth / median - 1.0).abs() < 0.02, "depth {depth} vs {median}");
    let loaded = uw_core::Rig::load(&rig).unwrap();
    assert_eq!(loaded.calibrations.len(), 1);
    run(true);
    assert_eq!(uw_core::Rig::load(&rig).unwrap().calibrations.len(), 2);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn imports_an_opencv_file_and_names_the_broken_field() {
    // Property: the OpenCV fixture imports into a loadable rig with the given depth and a
    // 120.35 mm baseline (within 0.01 mm); a file without `T` fails naming `T`.
    let dir = scratch::scratch_path("rig-import");
    std::fs::create_dir_all(&dir).unwrap();
    let fixture =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../uw-core/tests/data/opencv_stereo.yml");
    let rig = dir.join("rig.json");
    let out = uw_recon()
        .args(["rig", "import-opencv"])
        .arg(&fixture)
        .args(["--depth-m", "0.8", "--json", "--out"])
        .arg(&rig)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let r = uw_core::Rig::load(&rig).unwrap();
    assert_eq!(r.calibrations[0].depth_m, Some(0.8));
    assert!((r.calibrations[0].baseline_m() * 1000.0 - 120.3454).abs() < 0.01);
    let broken = dir.join("broken.yml");
    std::fs::write(&broken, std::fs::read_to_string(&fixture).unwrap().replace("T: !!", "X: !!"))
        .unwrap();
    let out = uw_recon()
        .args(["rig", "import-opencv"])
        .arg(&broken)
        .arg("--out")
        .arg(dir.join("x.json"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("`T`") && err.contains("broken.yml"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_port_fit_gives_a_calibrated_rig_its_physical_section() {
    // Property: after an in-air calibration, `calibrate --append --fit-port` on an under-water
    // set of the `housing` rig (10 views at 640x512) writes a rig whose physical section has the
    // given glass and indices and a lens-to-glass distance within 3 of its reported standard
    // deviations of the true 5 mm (so few small views determine it only to ~2 mm; the library
    // tests and `examples/port_fit` hold the precision, this checks the wiring), lowers the RMS
    // below the start distance's, replaces the in-air calibration by the under-water one (an
    // in-air one matches every depth and would rectify under-water images), and reports the
    // fit in the JSON summary. Without the in-air rig, or without --glass-mm, it fails naming the fix.
    let dir = scratch::scratch_path("port-fit");
    for (name, seed, air) in [("air", "10300", true), ("water", "10301", false)] {
        let mut cmd = uw_recon();
        cmd.args(["synth", "calib", "--rig", "housing", "--views", "10", "--scale", "0.5"])
            .args(["--seed", seed, "--out"])
            .arg(dir.join(name));
        if air {
            cmd.arg("--in-air");
        }
        let out = cmd.output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    }
    let rig = dir.join("rig.json");
    let calibrate = |set: &str, extra: &[&str]| {
        uw_recon()
            .arg("calibrate")
            .arg(dir.join(set))
            .args(["--board", "9x6", "--square-mm", "25", "--json", "--out"])
            .arg(&rig)
            .args(extra)
            .output()
            .unwrap()
    };
    let port = ["--fit-port", "--n-glass", "1.493", "--n-water", "1.3413"];
    let out = calibrate("water", &[&port[..], &["--glass-mm", "10"]].concat());
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--in-air") && err.contains("--append"), "{err}");
    let out = calibrate("air", &["--in-air"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let out = calibrate("water", &[&port[..], &["--append"]].concat());
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--glass-mm"), "{err}");
    let out = calibrate("water", &[&port[..], &["--append", "--glass-mm", "10"]].concat());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let fit = &j["port_fit"];
    for cam in ["left", "right"] {
        let d = fit[cam]["lens_to_glass_m"]["value"].as_f64().unwrap();
        let std = fit[cam]["lens_to_glass_m"]["std"].as_f64().unwrap();
        assert!((d - 0.005).abs() < 3.0 * std && std < 0.005, "{cam} {d} m: {fit}");
    }
    let rms = fit["rms_px"].as_f64().unwrap();
    assert!(rms < 0.3 && rms < fit["start_rms_px"].as_f64().unwrap(), "{fit}");
    let r = uw_core::Rig::load(&rig).unwrap();
    assert_eq!(r.calibrations.len(), 1);
    assert!(r.calibration_for_depth(0.6).unwrap().depth_m.is_some());
    let p = r.physical.expect("the port fit writes the physical section");
    for h in [p.left, p.right] {
        let port = h.port.unwrap();
        assert_eq!((port.glass_thickness_m, port.n_glass, port.n_water), (0.010, 1.493, 1.3413));
        assert_eq!((h.camera.width, h.camera.height), (640, 512));
    }
    std::fs::remove_dir_all(&dir).ok();
}

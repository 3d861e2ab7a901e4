//! `uw-recon detect` end to end: a PNG in, corners (or a reason naming the file) out.

#[path = "../support/scratch.rs"]
mod scratch;

use std::process::Command;

fn uw_recon() -> Command {
    Command::new(env!("CARGO_BIN_EXE_uw-recon"))
}

/// An axis-aligned 10x7-square board of 30 px squares (top-left square black) with a white
/// margin, lightly blurred by a 3x3 box so edges are not pixel-perfect steps. Inner corner (c, r)
/// lies at pixel-centre coordinates (x0 + 30 (c+1) − 0.5, y0 + 30 (r+1) − 0.5).
fn write_board(path: &std::path::Path) -> (f64, f64) {
    let (w, h, x0, y0, s) = (400u32, 300u32, 50i64, 40i64, 30i64);
    let raw = image::GrayImage::from_fn(w, h, |x, y| {
        let (bx, by) = ((x as i64 - x0).div_euclid(s), (y as i64 - y0).div_euclid(s));
        let on_board = (0..10).contains(&bx) && (0..7).contains(&by);
        image::Luma([if on_board && (bx + by) % 2 == 0 { 20 } else { 230 }])
    });
    let img = image::GrayImage::from_fn(w, h, |x, y| {
        let mut acc = 0u32;
        for dy in -1i64..=1 {
            for dx in -1i64..=1 {
                let xx = (x as i64 + dx).clamp(0, w as i64 - 1) as u32;
                let yy = (y as i64 + dy).clamp(0, h as i64 - 1) as u32;
                acc += raw.get_pixel(xx, yy)[0] as u32;
            }
        }
        image::Luma([(acc / 9) as u8])
    });
    img.save(path).unwrap();
    (x0 as f64 + s as f64 - 0.5, y0 as f64 + s as f64 - 0.5)
}

#[test]
fn json_output_has_54_corners_starting_at_the_top_left_within_0_1_px() {
    let dir = scratch::scratch_path("board");
    std::fs::create_dir_all(&dir).unwrap();
    let png = dir.join("board.png");
    let (x, y) = write_board(&png);
    let out = uw_recon()
        .args(["detect", png.to_str().unwrap(), "--board", "9x6", "--json"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let c = v["corners_px"].as_array().unwrap();
    assert_eq!(c.len(), 54);
    // Corner 0 is inner corner (0,0); corner 1 is one square to the right (row-major).
    let (cx, cy) = (c[0][0].as_f64().unwrap(), c[0][1].as_f64().unwrap());
    assert!((cx - x).abs() < 0.01 && (cy - y).abs() < 0.01, "{cx} {cy} vs {x} {y}");
    assert!((c[1][0].as_f64().unwrap() - (x + 30.0)).abs() < 0.01);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn unreadable_image_fails_naming_the_file() {
    let out = uw_recon()
        .args(["detect", "/nonexistent/left_0001.png", "--board", "9x6"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/nonexistent/left_0001.png"), "{err}");
}

#[test]
fn bad_board_argument_is_rejected_with_the_expected_format() {
    let out = uw_recon().args(["detect", "x.png", "--board", "9by6"]).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("COLSxROWS"));
}

//! Semi-dense (ELAS-like) matching against our census + SGM on the same random-dot pair, in one
//! process: best-of-N wall time and accuracy of each.
//!
//! The pair is the scene of `benches/sgm_vs_opencv.py` (a background plane slanted from 0.25 to
//! 0.55 of the disparity range across the image, a box at 0.8 of it over the middle third of the
//! columns and half of the rows, each with its own blurred two-level dot texture), rendered with
//! exact sub-pixel disparities (the right image samples the textures at the true real-valued
//! columns). Scored on the non-occluded pixels whose columns have every searched disparity.
//!
//! Usage: `cargo run --release -p uw-core --example semidense_vs_sgm -- [WxH] [disparities] [repeats] [--json] [--only=NAME]`.

use image::{GrayImage, Luma};
use std::time::Instant;
use uw_core::pfm::FloatImage;
use uw_core::rng::Rng;
use uw_core::stereo::DisparityResult;
use uw_core::stereo::metrics::{DisparityMetrics, disparity_metrics};
use uw_core::stereo::semidense::{SemiDenseParams, semi_dense};
use uw_core::stereo::sgm::{SgmParams, sgm};

/// Two-level random dots blurred with `[1 2 1]/4` on both axes; linear interpolation along x.
struct Texture {
    w: usize,
    v: Vec<f32>,
}

impl Texture {
    fn new(seed: u64, w: usize, h: usize, lo: f32, hi: f32) -> Texture {
        let mut rng = Rng::new(seed);
        let raw: Vec<f32> = (0..w * h).map(|_| if rng.uniform() < 0.5 { lo } else { hi }).collect();
        let at = |x: isize, y: isize| {
            raw[y.clamp(0, h as isize - 1) as usize * w + x.clamp(0, w as isize - 1) as usize]
        };
        let mut v = vec![0f32; w * h];
        for y in 0..h as isize {
            for x in 0..w as isize {
                let mut s = 0.0;
                for (dy, wy) in [(-1, 1.0), (0, 2.0), (1, 1.0)] {
                    for (dx, wx) in [(-1, 1.0), (0, 2.0), (1, 1.0)] {
                        s += wy * wx * at(x + dx, y + dy);
                    }
                }
                v[y as usize * w + x as usize] = s / 16.0;
            }
        }
        Texture { w, v }
    }

    fn at(&self, x: f64, y: u32) -> f32 {
        let x = x.clamp(0.0, (self.w - 2) as f64);
        let (i, t) = (x.floor() as usize, (x - x.floor()) as f32);
        let row = &self.v[y as usize * self.w..];
        row[i] * (1.0 - t) + row[i + 1] * t
    }
}

/// (left, right, truth, scoring mask).
fn scene(w: u32, h: u32, nd: u32) -> (GrayImage, GrayImage, FloatImage, GrayImage) {
    let dm = nd as f64;
    let (d0, slope, d_box) = (0.25 * dm, 0.3 * dm / w as f64, 0.8 * dm);
    let tw = 2 * w as usize + 2 * nd as usize + 16;
    let bg = Texture::new(5, tw, h as usize, 40.0, 210.0);
    let fg = Texture::new(6, tw, h as usize, 30.0, 220.0);
    let in_box = |x: f64, y: u32| {
        (w as f64 / 3.0..2.0 * w as f64 / 3.0).contains(&x) && (h / 4..3 * h / 4).contains(&y)
    };
    let truth = FloatImage::from_fn(w, h, |x, y| {
        Luma([if in_box(x as f64, y) { d_box } else { d0 + slope * x as f64 } as f32])
    });
    let left = GrayImage::from_fn(w, h, |x, y| {
        Luma([
            if in_box(x as f64, y) { fg.at(x as f64, y) } else { bg.at(x as f64, y) }.round() as u8
        ])
    });
    let right = GrayImage::from_fn(w, h, |xr, y| {
        let xr = xr as f64;
        Luma([if in_box(xr + d_box, y) {
            fg.at(xr + d_box, y)
        } else {
            bg.at((xr + d0) / (1.0 - slope), y)
        }
        .round() as u8])
    });
    let score = GrayImage::from_fn(w, h, |x, y| {
        let hidden = !in_box(x as f64, y) && in_box(x as f64 - (d0 + slope * x as f64) + d_box, y);
        Luma([if x >= nd && !hidden { 255 } else { 0 }])
    });
    (left, right, truth, score)
}

fn timed(repeats: usize, f: &dyn Fn() -> DisparityResult) -> (f64, DisparityResult) {
    let mut out = f();
    let mut best = f64::INFINITY;
    for _ in 0..repeats {
        let t = Instant::now();
        out = f();
        best = best.min(t.elapsed().as_secs_f64());
    }
    (best, out)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let json = args.iter().any(|a| a == "--json");
    let pos: Vec<&String> = args.iter().filter(|a| !a.starts_with("--")).collect();
    let (w, h) = match pos.first() {
        Some(s) => {
            let (a, b) = s.split_once('x').ok_or("size must be WxH")?;
            (a.parse()?, b.parse()?)
        }
        None => (640u32, 480u32),
    };
    let nd: u32 = pos.get(1).map(|s| s.parse()).transpose()?.unwrap_or(128);
    let repeats: usize = pos.get(2).map(|s| s.parse()).transpose()?.unwrap_or(5);
    let (left, right, truth, score) = scene(w, h, nd);
    let sgm8 = SgmParams { num_disparities: nd, ..Default::default() };
    let sgm4 = SgmParams { eight_paths: false, ..sgm8 };
    let sd = SemiDenseParams { num_disparities: nd, ..Default::default() };
    type Run<'a> = (&'static str, Box<dyn Fn() -> DisparityResult + 'a>);
    let runs: Vec<Run> = vec![
        ("uw_sgm_8path", Box::new(|| sgm(&left, &right, &sgm8, None).expect("sgm"))),
        ("uw_sgm_4path", Box::new(|| sgm(&left, &right, &sgm4, None).expect("sgm"))),
        ("uw_semi_dense", Box::new(|| semi_dense(&left, &right, &sd, None).expect("semi_dense"))),
    ];
    // `--only=NAME` runs one matcher (for profiling).
    let only = args.iter().find_map(|a| a.strip_prefix("--only="));
    let mut rows: Vec<(&str, f64, DisparityMetrics)> = Vec::new();
    for (name, f) in runs.iter().filter(|(n, _)| only.is_none_or(|o| o == *n)) {
        let (t, out) = timed(repeats, f.as_ref());
        rows.push((name, t, disparity_metrics(&out.disparity, &truth, Some(&score))?));
    }
    let t_sd = rows.iter().find(|r| r.0 == "uw_semi_dense").map_or(f64::NAN, |r| r.1);
    if json {
        let entries: Vec<serde_json::Value> = rows
            .iter()
            .map(|(n, t, m)| serde_json::json!({"matcher": n, "seconds": t, "metrics": m, "ratio_over_semi_dense": t / t_sd}))
            .collect();
        println!(
            "{}",
            serde_json::to_string_pretty(
                &serde_json::json!({"size": format!("{w}x{h}"), "disparities": nd, "repeats": repeats, "results": entries})
            )?
        );
    } else {
        println!(
            "{w}x{h}, {nd} disparities, best of {repeats}, {} threads available",
            std::thread::available_parallelism().map_or(1, |n| n.get())
        );
        println!(
            "{:15} {:>9} {:>8} {:>7} {:>7} {:>7} {:>9} {:>14}",
            "matcher", "ms", "bad0.5%", "bad1%", "bad2%", "epe_px", "density%", "time/semidense"
        );
        for (n, t, m) in &rows {
            println!(
                "{n:15} {:9.1} {:8.2} {:7.2} {:7.2} {:7.3} {:9.2} {:14.2}",
                t * 1e3,
                m.bad_0_5_percent,
                m.bad_1_percent,
                m.bad_2_percent,
                m.epe_px,
                m.density_percent,
                t / t_sd
            );
        }
    }
    Ok(())
}

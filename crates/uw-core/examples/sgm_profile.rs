//! Times census + SGM modes on a pair of PNGs (for `perf record`): `sgm_profile L R MODE N`.
use std::time::Instant;
use uw_core::stereo::sgm::{SgmParams, sgm};

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let l = image::open(&a[1]).unwrap().to_luma8();
    let r = image::open(&a[2]).unwrap().to_luma8();
    let n: usize = a[4].parse().unwrap();
    let mut p = SgmParams::default();
    match a[3].as_str() {
        "5" => p.five_paths = true,
        "3" => p.three_way = true,
        "4" => p.eight_paths = false,
        _ => {}
    }
    let mut best = f64::INFINITY;
    for _ in 0..n {
        let t = Instant::now();
        let out = sgm(&l, &r, &p, None).unwrap();
        best = best.min(t.elapsed().as_secs_f64());
        std::hint::black_box(out);
    }
    println!("best {best:.4} s");
}

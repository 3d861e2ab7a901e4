//! Quick conv timing without criterion (builds with the test profile, so it needs no release
//! build of wgpu): one 64 -> 64 3x3 layer at 640x480, for each kernel variant given as
//! `PXxCOV[s|r]` (s = storage-buffer weights, r = 3x3 loop not unrolled), e.g. `8x4 4x2s 2x4r`
//! (the generated variants are `uw_gpu::shaders::CONV_VARIANTS`). Reports GFLOP/s (median of
//! 3 runs after a warm-up), by wall clock and per CPU-second of this process (lavapipe runs on
//! the CPU; on a shared machine the wall clock mostly measures the other jobs). The criterion
//! bench `benches/conv.rs` is the reference measurement on an idle machine.
//!
//! The argument `cv` times the 640x480x128 dot cost volume + WTA (64 channels) instead.
//!
//! Run: `XDG_RUNTIME_DIR=/tmp cargo run -p uw-gpu --example conv_speed -- 8x4 4x2s cv`

use std::time::Instant;

use uw_gpu::gpu::{ConvKernel, GpuContext};
use uw_gpu::{Conv2d, CostVolumeSpec, Direction, DisparityRange, Similarity, Tensor};

fn main() {
    let g = GpuContext::new().expect("GPU adapter");
    let (h, w, ch) = (480, 640, 64);
    let x = Tensor::from_chw(ch, h, w, |c, y, x| ((c * 7 + y * 3 + x) % 13) as f32 / 13.0 - 0.5);
    let wt = Tensor::from_fn([ch, ch, 3, 3], |o, i, y, x| {
        ((o * 5 + i * 3 + y + x) % 11) as f32 / 50.0 - 0.1
    });
    let conv = Conv2d::same(wt, vec![0.01; ch], 1, true);
    let flops = conv.flops(x.shape());
    let xg = g.upload(&x).unwrap();
    let args: Vec<String> = std::env::args().skip(1).collect();
    let args = if args.is_empty() { vec!["4x2".to_string()] } else { args };
    for a in args {
        if a == "cv" {
            cost_volume(&g);
            continue;
        }
        // Suffix s: storage weights; r: uniform weights with the kx loop not unrolled.
        let storage = a.ends_with('s');
        let rolled = a.ends_with('r');
        let (p, c) = a.trim_end_matches(['s', 'r']).split_once('x').expect("PXxCOV");
        let k = ConvKernel {
            px: p.parse().unwrap(),
            cov: c.parse().unwrap(),
            uniform_weights: !storage,
            unroll_3x3: !rolled,
        };
        let run = || {
            let (t, c) = (Instant::now(), cpu_seconds());
            let _y = g.conv2d_with(&xg, &conv, k).unwrap();
            g.wait().unwrap();
            (t.elapsed().as_secs_f64(), cpu_seconds() - c)
        };
        run();
        let mut ts: Vec<(f64, f64)> = (0..3).map(|_| run()).collect();
        ts.sort_by(|a, b| a.0.total_cmp(&b.0));
        let (wall, cpu) = ts[1];
        println!(
            "{a:>6}: {wall:.3} s wall, {cpu:.2} CPU-s: {:.1} GFLOP/s wall, {:.1} GFLOP per CPU-second",
            flops / wall / 1e9,
            flops / cpu / 1e9
        );
    }
}

/// User + system CPU time of this process (all threads, lavapipe's included), from /proc.
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // Fields after the `(comm)`: state is field 3; utime and stime are fields 14 and 15.
    let rest = stat.rsplit_once(')').map_or("", |r| r.1);
    let f: Vec<u64> =
        rest.split_whitespace().skip(11).take(2).filter_map(|v| v.parse().ok()).collect();
    // Clock ticks are 100 Hz on Linux x86-64.
    f.iter().sum::<u64>() as f64 / 100.0
}

fn cost_volume(g: &GpuContext) {
    let (h, w, ch, nd) = (480, 640, 64, 128);
    let l = Tensor::from_chw(ch, h, w, |c, y, x| ((c * 7 + y * 3 + x) % 13) as f32 / 13.0 - 0.5);
    let r = Tensor::from_chw(ch, h, w, |c, y, x| ((c * 5 + y * 3 + x) % 11) as f32 / 11.0 - 0.5);
    let (lg, rg) = (g.upload(&l).unwrap(), g.upload(&r).unwrap());
    // Global range (cost/dot_global.wgsl), then the same range per pixel (cost/dot.wgsl).
    let per_pixel =
        DisparityRange::PerPixel { min: vec![0; h * w], max: vec![nd as i32 - 1; h * w] };
    for (keep, range) in [
        (false, DisparityRange::zero_to(nd)),
        (true, DisparityRange::zero_to(nd)),
        (false, per_pixel),
    ] {
        let kind =
            if matches!(range, DisparityRange::Global { .. }) { "global" } else { "per-pixel" };
        let spec = CostVolumeSpec {
            similarity: Similarity::Dot,
            range,
            direction: Direction::LeftToRight,
        };
        let b0 = g.bands_run();
        let (t, c) = (Instant::now(), cpu_seconds());
        let _ = g.match_features(&lg, &rg, &spec, keep).unwrap();
        let (wall, cpu) = (t.elapsed().as_secs_f64(), cpu_seconds() - c);
        let flops = 2.0 * (h * w * nd * ch) as f64;
        println!(
            "cost volume 640x480x128 (64 ch) {kind} range, keep_volume={keep}: {wall:.2} s wall, {cpu:.2} CPU-s, {} bands, {:.1} GFLOP per CPU-second",
            g.bands_run() - b0,
            flops / cpu / 1e9
        );
    }
}

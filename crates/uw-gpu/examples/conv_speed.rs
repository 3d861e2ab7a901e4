//! Quick conv timing without criterion (builds with the test profile, so it needs no release
//! build of wgpu): one 64 -> 64 3x3 layer at 640x480, for each kernel variant given as
//! `PXxCOV[s]` (s = storage-buffer weights), e.g. `4x2 4x2s 1x4 2x4`. Reports GFLOP/s (median of
//! 3 runs after a warm-up). The criterion bench `benches/conv.rs` is the reference measurement.
//!
//! Run: `XDG_RUNTIME_DIR=/tmp cargo run -p uw-gpu --example conv_speed -- 4x2 1x4`

use std::time::Instant;

use uw_gpu::{Conv2d, ConvKernel, GpuContext, Tensor};

fn main() {
    let g = GpuContext::new().expect("GPU adapter");
    let (h, w, ch) = (480, 640, 64);
    let x = Tensor::from_chw(ch, h, w, |c, y, x| ((c * 7 + y * 3 + x) % 13) as f32 / 13.0 - 0.5);
    let wt = Tensor::from_fn([ch, ch, 3, 3], |o, i, y, x| ((o * 5 + i * 3 + y + x) % 11) as f32 / 50.0 - 0.1);
    let conv = Conv2d::same(wt, vec![0.01; ch], 1, true);
    let flops = conv.flops(x.shape());
    let xg = g.upload(&x).unwrap();
    let args: Vec<String> = std::env::args().skip(1).collect();
    let args = if args.is_empty() { vec!["4x2".to_string()] } else { args };
    for a in args {
        let storage = a.ends_with('s');
        let (p, c) = a.trim_end_matches('s').split_once('x').expect("PXxCOV");
        let k = ConvKernel { px: p.parse().unwrap(), cov: c.parse().unwrap(), uniform_weights: !storage };
        let run = || {
            let t = Instant::now();
            let _y = g.conv2d_with(&xg, &conv, k).unwrap();
            g.wait().unwrap();
            t.elapsed().as_secs_f64()
        };
        run();
        let mut ts: Vec<f64> = (0..3).map(|_| run()).collect();
        ts.sort_by(f64::total_cmp);
        println!("{a:>6}: {:.3} s  {:.1} GFLOP/s", ts[1], flops / ts[1] / 1e9);
    }
}

//! Full-size run on the GPU backend: a 1280x1024 stereo pair, a 3x3 conv layer (C -> C) on each
//! side, then left-to-right and right-to-left cost volumes with 256 disparities + WTA. Tensors and
//! the volume exceed lavapipe's 128 MiB storage binding, so this exercises the row tiling at
//! scale. Prints timings and the number of row bands.
//!
//! Run: `XDG_RUNTIME_DIR=/tmp cargo run --release -p uw-gpu --example full_size [channels]`
//! (default 32 channels).

use std::time::Instant;

use uw_gpu::gpu::GpuContext;
use uw_gpu::{Conv2d, CostVolumeSpec, Direction, DisparityRange, Similarity, Tensor};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let ch: usize = std::env::args()
        .nth(1)
        .map_or(Ok(32), |s| s.parse())
        .map_err(|e| format!("channels: {e}"))?;
    let (h, w, nd) = (1024usize, 1280usize, 256usize);
    let g = GpuContext::new()?;
    println!(
        "device: {} ({}), max storage binding {} MiB",
        g.info().name,
        g.info().device_type,
        g.info().max_storage_buffer_binding_size >> 20
    );
    let shift = 40usize;
    let base = Tensor::from_chw(ch, h, w + shift, |c, y, x| {
        (((c * 7919 + y * 131 + x * 17) % 1009) as f32 / 1009.0) - 0.5
    });
    let left = Tensor::from_chw(ch, h, w, |c, y, x| base.at(c, y, x));
    let right = Tensor::from_chw(ch, h, w, |c, y, x| base.at(c, y, x + shift));
    let wt = Tensor::from_fn(
        [ch, ch, 3, 3],
        |o, i, ky, kx| if o == i && ky == 1 && kx == 1 { 1.0 } else { 0.0 },
    );
    let conv = Conv2d::same(wt, vec![0.0; ch], 1, false);
    let t0 = Instant::now();
    let (lg, rg) = (g.upload(&left)?, g.upload(&right)?);
    let (lg, rg) = (g.conv2d(&lg, &conv)?, g.conv2d(&rg, &conv)?);
    let (lg, rg) = (g.l2_normalize(&lg, 1e-6)?, g.l2_normalize(&rg, 1e-6)?);
    g.wait()?;
    let t1 = Instant::now();
    println!(
        "upload + 2 conv layers ({ch}->{ch}, 3x3) + L2 norm: {:.2} s, {} bands so far",
        (t1 - t0).as_secs_f64(),
        g.bands_run()
    );
    for dir in [Direction::LeftToRight, Direction::RightToLeft] {
        let spec = CostVolumeSpec {
            similarity: Similarity::Dot,
            range: DisparityRange::zero_to(nd),
            direction: dir,
        };
        let b0 = g.bands_run();
        let t = Instant::now();
        let out = g.match_features(&lg, &rg, &spec, false)?;
        let el = t.elapsed().as_secs_f64();
        // The identity conv keeps the features, so the true disparity is `shift` everywhere the
        // partner is inside the image.
        let ok = out.wta.disparity.iter().filter(|d| (**d - shift as f32).abs() < 0.5).count();
        println!(
            "{dir:?}: {nd} disparities, {:.2} s, {} bands, {:.1}% pixels at the true disparity",
            el,
            g.bands_run() - b0,
            100.0 * ok as f64 / (h * w) as f64
        );
    }
    Ok(())
}

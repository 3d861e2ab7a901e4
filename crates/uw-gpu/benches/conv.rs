//! One 64 -> 64 3x3 conv layer (same padding, ReLU) at 640x480 on the GPU backend (lavapipe in
//! CI), throughput in FLOP/s (criterion's "elem/s" = FLOP/s; 2 FLOP per multiply-add).
//! The clock stops after the device has finished (`GpuContext::wait`).
//! `UW_BENCH_BLOCKINGS=1` also times other register blockings (px x 4*cov channels).
//!
//! Run: `XDG_RUNTIME_DIR=/tmp cargo bench -p uw-gpu --bench conv`

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use uw_gpu::{Conv2d, GpuContext, Tensor};

fn bench(c: &mut Criterion) {
    let g = match GpuContext::new() {
        Ok(g) => g,
        Err(e) => {
            eprintln!("SKIP conv bench: {e}");
            return;
        }
    };
    eprintln!("device: {}", g.info().name);
    let (h, w, ch) = (480, 640, 64);
    let x = Tensor::from_chw(ch, h, w, |c, y, x| ((c * 7 + y * 3 + x) % 13) as f32 / 13.0 - 0.5);
    let wt = Tensor::from_fn([ch, ch, 3, 3], |o, i, y, x| ((o * 5 + i * 3 + y + x) % 11) as f32 / 50.0 - 0.1);
    let conv = Conv2d::same(wt, vec![0.01; ch], 1, true);
    let flops = conv.flops(x.shape());
    let xg = g.upload(&x).unwrap();
    let mut group = c.benchmark_group("conv3x3_64to64_640x480");
    group.sample_size(10).measurement_time(std::time::Duration::from_secs(8)).throughput(Throughput::Elements(flops as u64));
    let mut blockings = vec![(uw_gpu_default_px(), uw_gpu_default_cov())];
    if std::env::var_os("UW_BENCH_BLOCKINGS").is_some() {
        blockings.extend([(2, 2), (4, 1), (4, 4), (8, 1), (8, 2), (2, 4), (1, 4)]);
    }
    for (px, cov) in blockings {
        group.bench_function(format!("wgsl_px{px}_co{}", 4 * cov), |b| {
            b.iter(|| {
                let y = g.conv2d_blocked(&xg, &conv, px, cov).unwrap();
                g.wait().unwrap();
                y
            })
        });
    }
    group.finish();
}

fn uw_gpu_default_px() -> u32 {
    uw_gpu::CONV_BLOCKING.0
}
fn uw_gpu_default_cov() -> u32 {
    uw_gpu::CONV_BLOCKING.1
}

criterion_group!(benches, bench);
criterion_main!(benches);

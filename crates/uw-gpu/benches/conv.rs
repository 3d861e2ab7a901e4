//! One 64 -> 64 3x3 conv layer (same padding, ReLU) at 640x480 on the GPU backend (lavapipe in
//! CI), throughput in FLOP/s (criterion's "elem/s" = FLOP/s; 2 FLOP per multiply-add).
//! The clock stops after the device has finished (`GpuContext::wait`).
//! Times the default kernel (weights in uniform buffers) and the storage-weights one;
//! `UW_BENCH_BLOCKINGS=4x2,8x2,16x2` adds other register blockings (px x cov, 4*cov channels; the
//! 3x3-unrolled variants in `uw_gpu::shaders::CONV_VARIANTS`).
//!
//! Run: `XDG_RUNTIME_DIR=/tmp cargo bench -p uw-gpu --bench conv`

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use uw_gpu::gpu::{ConvKernel, GpuContext};
use uw_gpu::{Conv2d, Tensor};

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
    let wt = Tensor::from_fn([ch, ch, 3, 3], |o, i, y, x| {
        ((o * 5 + i * 3 + y + x) % 11) as f32 / 50.0 - 0.1
    });
    let conv = Conv2d::same(wt, vec![0.01; ch], 1, true);
    let flops = conv.flops(x.shape());
    let xg = g.upload(&x).unwrap();
    let mut group = c.benchmark_group("conv3x3_64to64_640x480");
    group
        .sample_size(10)
        .measurement_time(std::time::Duration::from_secs(8))
        .throughput(Throughput::Elements(flops as u64));
    let d = ConvKernel::default();
    let mut kernels =
        vec![d, ConvKernel { unroll_3x3: false, ..d }, ConvKernel { uniform_weights: false, ..d }];
    if let Ok(list) = std::env::var("UW_BENCH_BLOCKINGS") {
        // e.g. "1x4,2x2,4x2": px x cov, uniform weights.
        for item in list.split(',').filter(|s| !s.is_empty()) {
            let (p, c) = item.split_once('x').expect("UW_BENCH_BLOCKINGS items are PXxCOV");
            kernels.push(ConvKernel { px: p.parse().unwrap(), cov: c.parse().unwrap(), ..d });
        }
    }
    for k in kernels {
        let name = format!(
            "wgsl_px{}_co{}_{}{}",
            k.px,
            4 * k.cov,
            if k.uniform_weights { "uniformw" } else { "storagew" },
            if k.unroll_3x3 { "_unrolled" } else { "" }
        );
        group.bench_function(name, |b| {
            b.iter(|| {
                let y = g.conv2d_with(&xg, &conv, k).unwrap();
                g.wait().unwrap();
                y
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);

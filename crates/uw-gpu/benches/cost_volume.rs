//! Cost volume + WTA at 640x480 with 128 disparities and 64-channel features (dot product),
//! on the GPU backend (lavapipe in CI). Throughput in volume entries per second; the clock
//! stops after the result is back on the host. `dot_wta_per_pixel_kernel` is the same range
//! given per pixel, which runs the general kernel (`cost/dot.wgsl`; before `dot_global.wgsl`
//! every range did): the before/after ratio in one run.
//!
//! Run: `XDG_RUNTIME_DIR=/tmp cargo bench -p uw-gpu --bench cost_volume`

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use uw_gpu::gpu::GpuContext;
use uw_gpu::{CostVolumeSpec, Direction, DisparityRange, Similarity, Tensor};

fn bench(c: &mut Criterion) {
    let g = match GpuContext::new() {
        Ok(g) => g,
        Err(e) => {
            eprintln!("SKIP cost-volume bench: {e}");
            return;
        }
    };
    let (h, w, ch, nd) = (480, 640, 64, 128);
    let l = Tensor::from_chw(ch, h, w, |c, y, x| ((c * 7 + y * 3 + x) % 13) as f32 / 13.0 - 0.5);
    let r = Tensor::from_chw(ch, h, w, |c, y, x| ((c * 5 + y * 3 + x) % 11) as f32 / 11.0 - 0.5);
    let (lg, rg) = (g.upload(&l).unwrap(), g.upload(&r).unwrap());
    let mut group = c.benchmark_group("cost_volume_640x480x128_64ch");
    group
        .sample_size(10)
        .measurement_time(std::time::Duration::from_secs(10))
        .throughput(Throughput::Elements((h * w * nd) as u64));
    // The same range 0..=127 as a global range (cost/dot_global.wgsl) and spelled out per pixel
    // (cost/dot.wgsl, the kernel every range used before dot_global): the same volume.
    let per_pixel =
        DisparityRange::PerPixel { min: vec![0; h * w], max: vec![nd as i32 - 1; h * w] };
    for (name, range, keep) in [
        ("dot_wta", DisparityRange::zero_to(nd), false),
        ("dot_wta_readback", DisparityRange::zero_to(nd), true),
        ("dot_wta_per_pixel_kernel", per_pixel, false),
    ] {
        let spec = CostVolumeSpec {
            similarity: Similarity::Dot,
            range,
            direction: Direction::LeftToRight,
        };
        group.bench_function(name, |b| b.iter(|| g.match_features(&lg, &rg, &spec, keep).unwrap()));
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);

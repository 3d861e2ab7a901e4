//! Cost volume + WTA at 640x480 with 128 disparities and 64-channel features (dot product),
//! on the GPU backend (lavapipe in CI). Throughput in volume entries per second; the clock
//! stops after the result is back on the host.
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
    group.sample_size(10).measurement_time(std::time::Duration::from_secs(10)).throughput(Throughput::Elements((h * w * nd) as u64));
    for keep in [false, true] {
        let spec = CostVolumeSpec { similarity: Similarity::Dot, range: DisparityRange::zero_to(nd), direction: Direction::LeftToRight };
        group.bench_function(if keep { "dot_wta_readback" } else { "dot_wta" }, |b| b.iter(|| g.match_features(&lg, &rg, &spec, keep).unwrap()));
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);

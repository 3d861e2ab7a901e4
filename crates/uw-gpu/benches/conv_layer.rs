//! ONNX Runtime (CPU, 2 threads) vs the wgpu kernels (lavapipe in CI, or a real GPU), in the same
//! run: one 64 -> 64 3x3 conv layer (+ReLU) at 640x480, and the full MC-CNN-fast and ms-cnn-lin
//! feature extractors (random weights) at 640x480. Criterion's "elem/s" is FLOP/s (2 FLOP per
//! multiply-add); a summary line per case prints GFLOP/s of both and the ratio wgpu / ort.
//! The wgpu timings include the upload of the input and the read-back of the output (what a
//! caller of `FeatureExtractor::extract` pays). ONNX Runtime runs the networks as
//! `Network::to_onnx` writes them (they are built here, there is no user file).
//!
//! Run: `XDG_RUNTIME_DIR=/tmp cargo bench -p uw-gpu --bench conv_layer`

use std::time::{Duration, Instant};

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use uw_gpu::{
    Backend, BackendOptions, Conv2d, FeatureExtractor, Layer, Matcher, Network, Node, StereoNet,
    Tensor,
};

fn conv_layer_net() -> Network {
    let mut rng = uw_core::rng::Rng::new(5);
    let weight = Tensor::from_fn([64, 64, 3, 3], |_, _, _, _| rng.range(-0.05, 0.05) as f32);
    let conv = Conv2d::same(weight, vec![0.01; 64], 1, true);
    Network {
        name: "conv3x3_64to64".into(),
        input_channels: 64,
        nodes: vec![Node { layer: Layer::Conv(conv), inputs: vec![0] }],
        output: 1,
        onnx: None,
    }
}

fn input(c: usize, h: usize, w: usize) -> Tensor {
    let mut rng = uw_core::rng::Rng::new(9);
    Tensor::from_chw(c, h, w, |_, _, _| rng.uniform() as f32)
}

fn mean_seconds(ex: &mut FeatureExtractor, x: &Tensor, reps: usize) -> f64 {
    ex.extract(x).unwrap();
    let t = Instant::now();
    for _ in 0..reps {
        std::hint::black_box(ex.extract(x).unwrap());
    }
    t.elapsed().as_secs_f64() / reps as f64
}

fn bench(c: &mut Criterion) {
    let (h, w) = (480, 640);
    let cases = [
        ("conv3x3_64to64_640x480", conv_layer_net(), input(64, h, w)),
        ("mc-cnn-fast_640x480", StereoNet::random(Matcher::McCnnFast, 1).features, input(1, h, w)),
        ("ms-cnn-lin_640x480", StereoNet::random(Matcher::MsCnnLin, 1).features, input(1, h, w)),
    ];
    let mut summary = Vec::new();
    for (name, net, x) in cases {
        let flops = net.conv_flops(h, w);
        let mut group = c.benchmark_group(name);
        group
            .sample_size(10)
            .measurement_time(Duration::from_secs(10))
            .throughput(Throughput::Elements(flops as u64));
        let mut secs = Vec::new();
        for backend in [Backend::Ort, Backend::Wgpu] {
            let opts = BackendOptions { ort_threads: 2, ..Default::default() };
            let mut ex = match FeatureExtractor::with_options(net.clone(), backend, &opts) {
                Ok(ex) => ex,
                Err(e) => {
                    eprintln!("SKIP {name} on {}: {e}", backend.name());
                    continue;
                }
            };
            group.bench_function(backend.name(), |b| b.iter(|| ex.extract(&x).unwrap()));
            secs.push((backend, mean_seconds(&mut ex, &x, 3)));
        }
        group.finish();
        if let [(_, ort), (_, gpu)] = secs[..] {
            summary.push(format!(
                "{name}: ort(2 threads) {:.1} GFLOP/s, wgpu {:.1} GFLOP/s, wgpu/ort speed ratio {:.3}",
                flops / ort / 1e9,
                flops / gpu / 1e9,
                ort / gpu
            ));
        }
    }
    if let Ok(g) = uw_gpu::adapter_info() {
        eprintln!("wgpu device: {} ({}; {} {})", g.name, g.device_type, g.driver, g.driver_info);
    }
    for s in summary {
        eprintln!("{s}");
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);

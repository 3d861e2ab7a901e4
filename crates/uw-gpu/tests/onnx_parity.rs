//! Parity of the ONNX loader + CPU reference with ONNX Runtime on the PyTorch-exported fixtures
//! (tests/data/*.onnx, written by scripts/export_onnx_fixtures.py), and of the ort backend.
//!
//! ONNX Runtime comes from the `onnxruntime` wheel in `.venv` (scripts/setup.sh) or
//! `ORT_DYLIB_PATH`. Where it is missing the ONNX Runtime comparisons are skipped with a message,
//! except under CI (`CI` set), where that is a failure.

use std::path::PathBuf;

use uw_gpu::nn::ort::OrtNetwork;
use uw_gpu::nn::{
    Backend, CostVolume, Direction, FcnHead, FeatureExtractor, FeatureMap, Layer, Matcher, NetError, Network, Similarity,
    StereoNet, reference,
};

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data").join(name)
}

fn ort_present() -> bool {
    match uw_gpu::nn::ort::environment() {
        Ok(_) => true,
        Err(e) if std::env::var_os("CI").is_some() => panic!("ONNX Runtime is required under CI: {e}"),
        Err(e) => {
            eprintln!("skipping the ONNX Runtime comparison: {e}");
            false
        }
    }
}

/// A smooth random image in [0, 1] (seeded), `w x h`.
fn image(w: usize, h: usize, seed: u64) -> FeatureMap {
    let mut rng = uw_core::rng::Rng::new(seed);
    let coarse: Vec<f64> = (0..(w / 4 + 2) * (h / 4 + 2)).map(|_| rng.uniform()).collect();
    let cw = w / 4 + 2;
    let data = (0..h * w)
        .map(|i| {
            let (y, x) = (i / w, i % w);
            (0.7 * coarse[(y / 4) * cw + x / 4] + 0.3 * rng.uniform()) as f32
        })
        .collect();
    FeatureMap { channels: 1, height: h, width: w, data }
}

fn ort_on_file(path: &PathBuf, x: &FeatureMap) -> FeatureMap {
    let bytes = std::fs::read(path).unwrap();
    let mut o = OrtNetwork::from_onnx_bytes(&bytes, x.channels, 2).unwrap();
    o.run(x).unwrap()
}

/// Property: the loader folds every BatchNormalization into its conv and every ReLU into the conv
/// before it (no standalone BN or ReLU remains), keeping the multi-scale DAG shape.
#[test]
fn fixtures_load_with_bn_folded() {
    let ms = Network::load_onnx(&data("ms-cnn-lin.onnx")).unwrap();
    let convs: Vec<_> = ms.nodes.iter().filter_map(|n| if let Layer::Conv(c) = &n.layer { Some(c) } else { None }).collect();
    assert_eq!(convs.len(), 8);
    assert!(convs.iter().all(|c| c.relu && c.out_channels == 32));
    assert!(ms.nodes.iter().all(|n| !matches!(n.layer, Layer::Relu)));
    assert_eq!(ms.output_channels().unwrap(), 64);
    let mc = Network::load_onnx(&data("mc-cnn-fast.onnx")).unwrap();
    let relus: Vec<bool> = mc.nodes.iter().filter_map(|n| if let Layer::Conv(c) = &n.layer { Some(c.relu) } else { None }).collect();
    assert_eq!(relus, [true, true, true, false]);
    let head = FcnHead::load_onnx(&data("ms-cnn-fcn-head.onnx")).unwrap();
    assert_eq!(head.layers.len(), 3);
    assert_eq!(head.feature_channels(), 64);
}

/// Property: the CPU reference on the loaded (BN-folded) networks equals ONNX Runtime running the
/// PyTorch export itself, within 1e-4 max abs, on a 300x200 image (MC-CNN-fast, ms-cnn-lin) and
/// the ms-cnn-fcn features on a smaller one; and the ort backend (running our re-encoded ONNX)
/// agrees too.
#[test]
fn reference_matches_onnx_runtime_300x200() {
    if !ort_present() {
        return;
    }
    let img = image(300, 200, 7);
    for (name, x) in [("mc-cnn-fast.onnx", &img), ("ms-cnn-lin.onnx", &img), ("ms-cnn-fcn.onnx", &image(64, 40, 8))] {
        let net = Network::load_onnx(&data(name)).unwrap();
        let want = ort_on_file(&data(name), x);
        let cpu = reference::forward(&net, x).unwrap();
        let d = cpu.max_abs_diff(&want);
        eprintln!("{name}: CPU reference vs ONNX Runtime, max abs {d:.2e}");
        assert!(d < 1e-4, "{name}: CPU reference vs ONNX Runtime max abs {d}");
        let mut ex = FeatureExtractor::with_threads(net, Backend::Ort, 2).unwrap();
        assert_eq!(ex.backend(), Backend::Ort);
        let d = ex.extract(x).unwrap().max_abs_diff(&want);
        eprintln!("{name}: ort backend vs ONNX Runtime on the export, max abs {d:.2e}");
        assert!(d < 1e-4, "{name}: ort backend vs ONNX Runtime on the export, max abs {d}");
    }
}

/// Property: the ms-cnn-fcn cost volume (split first layer) equals ONNX Runtime running the
/// exported head on the concatenated [left; right shifted by d] features (1e-4).
#[test]
fn fcn_head_matches_onnx_runtime() {
    if !ort_present() {
        return;
    }
    let head = FcnHead::load_onnx(&data("ms-cnn-fcn-head.onnx")).unwrap();
    let c = head.feature_channels();
    let mut rng = uw_core::rng::Rng::new(5);
    let (h, w, disparities) = (6, 16, 5);
    let mut map = || FeatureMap { channels: c, height: h, width: w, data: (0..c * h * w).map(|_| rng.range(0.0, 1.0) as f32).collect() };
    let (left, right) = (map(), map());
    let vol = CostVolume::compute(&left, &right, disparities, Direction::LeftReference, &Similarity::Fcn(head)).unwrap();
    let bytes = std::fs::read(data("ms-cnn-fcn-head.onnx")).unwrap();
    let mut ort_head = OrtNetwork::from_onnx_bytes(&bytes, 2 * c, 1).unwrap();
    for d in 0..disparities {
        let mut shifted = FeatureMap::zeros(c, h, w);
        for ch in 0..c {
            for y in 0..h {
                for x in d..w {
                    shifted.data[(ch * h + y) * w + x] = right.data[(ch * h + y) * w + x - d];
                }
            }
        }
        let s = ort_head.run(&reference::concat(&[&left, &shifted]).unwrap()).unwrap();
        for y in 0..h {
            for x in d..w {
                let diff = (vol.at(d, y, x) + s.data[y * w + x]).abs();
                assert!(diff < 1e-4, "d={d} ({x},{y}): {diff}");
            }
        }
    }
}

/// Property: the random-weight matchers built in Rust, written as ONNX by us, run on ONNX
/// Runtime with the same result as the CPU reference (1e-4), for all three matchers.
#[test]
fn random_matchers_ort_equals_reference() {
    if !ort_present() {
        return;
    }
    let x = image(40, 24, 3);
    for kind in [Matcher::McCnnFast, Matcher::MsCnnLin, Matcher::MsCnnFcn] {
        let sn = StereoNet::random(kind, 11);
        let cpu = reference::forward(&sn.features, &x).unwrap();
        let mut ex = FeatureExtractor::with_threads(sn.features.clone(), Backend::Ort, 1).unwrap();
        let d = ex.extract(&x).unwrap().max_abs_diff(&cpu);
        assert!(d < 1e-4, "{}: {d}", kind.name());
    }
}

/// Property: a graph with operators we do not implement is refused with an error naming each of
/// them once.
#[test]
fn unknown_operators_are_named() {
    use uw_gpu::nn::onnx::{OnnxModel, OnnxNode};
    let mut model = StereoNet::random(Matcher::McCnnFast, 1).features.to_onnx();
    for (op, out) in [("Softmax", "s1"), ("Gemm", "s2"), ("Softmax", "s3")] {
        model.graph.nodes.push(OnnxNode {
            name: out.into(),
            op_type: op.into(),
            domain: String::new(),
            inputs: vec!["features".into()],
            outputs: vec![out.into()],
            attributes: vec![],
        });
    }
    let model = OnnxModel::parse(&model.encode()).unwrap();
    match Network::from_onnx(&model) {
        Err(NetError::UnsupportedOps { ops, .. }) => assert_eq!(ops, ["Gemm", "Softmax"]),
        other => panic!("expected UnsupportedOps, got {other:?}"),
    }
}

/// Property: the Auto backend resolves to a concrete backend and gives the reference result
/// (1e-4) on a small image.
#[test]
fn auto_backend_agrees_with_reference() {
    let sn = StereoNet::random(Matcher::MsCnnLin, 2);
    let x = image(24, 16, 1);
    let mut ex = FeatureExtractor::new(sn.features.clone(), Backend::Auto).unwrap();
    assert_ne!(ex.backend(), Backend::Auto);
    let d = ex.extract(&x).unwrap().max_abs_diff(&reference::forward(&sn.features, &x).unwrap());
    assert!(d < 1e-4, "{d}");
}

fn gpu() -> Option<std::sync::Arc<uw_gpu::GpuContext>> {
    match uw_gpu::nn::wgpu::context() {
        Ok(g) => Some(g),
        Err(e) if std::env::var_os("CI").is_some() => panic!("a Vulkan device (lavapipe) is required under CI: {e}"),
        Err(e) => {
            eprintln!("skipping the wgpu comparison: {e}");
            None
        }
    }
}

/// Property: the wgpu backend (lavapipe in CI) on the loaded networks equals ONNX Runtime on the
/// PyTorch exports within 1e-4 max abs: MC-CNN-fast and ms-cnn-lin on 300x200, ms-cnn-fcn on a
/// smaller image.
#[test]
fn wgpu_matches_onnx_runtime_300x200() {
    if gpu().is_none() || !ort_present() {
        return;
    }
    let img = image(300, 200, 7);
    for (name, x) in [("mc-cnn-fast.onnx", &img), ("ms-cnn-lin.onnx", &img), ("ms-cnn-fcn.onnx", &image(64, 40, 8))] {
        let net = Network::load_onnx(&data(name)).unwrap();
        let want = ort_on_file(&data(name), x);
        let mut ex = FeatureExtractor::new(net, Backend::Wgpu).unwrap();
        let d = ex.extract(x).unwrap().max_abs_diff(&want);
        eprintln!("{name}: wgpu vs ONNX Runtime, max abs {d:.2e}");
        assert!(d < 1e-4, "{name}: wgpu vs ONNX Runtime max abs {d}");
    }
}

/// Property: the cost volume on the device equals the CPU volume (1e-4, same invalid entries)
/// for the dot product and the FCN head, both directions; and the CPU volume equals the kernels'
/// own CPU reference (`uw_gpu::cpu::match_features`).
#[test]
fn volumes_agree_across_backends() {
    let mut rng = uw_core::rng::Rng::new(21);
    let (c, h, w, nd) = (8, 5, 24, 7);
    let mut map = || FeatureMap { channels: c, height: h, width: w, data: (0..c * h * w).map(|_| rng.range(-1.0, 1.0) as f32).collect() };
    let (left, right) = (map(), map());
    let sims = [Similarity::Dot, Similarity::Fcn(FcnHead::random(c, 16, 3, 4))];
    for sim in &sims {
        for dir in [Direction::LeftReference, Direction::RightReference] {
            let cpu = CostVolume::compute(&left, &right, nd, dir, sim).unwrap();
            // The kernels' CPU reference, [h][w][d] similarities.
            let spec = uw_gpu::CostVolumeSpec {
                similarity: match sim {
                    Similarity::Dot => uw_gpu::Similarity::Dot,
                    Similarity::Fcn(hd) => uw_gpu::Similarity::Mlp(hd.to_mlp().unwrap()),
                },
                range: uw_gpu::DisparityRange::Global { min: 0, max: nd as i32 - 1 },
                direction: match dir {
                    Direction::LeftReference => uw_gpu::Direction::LeftToRight,
                    Direction::RightReference => uw_gpu::Direction::RightToLeft,
                },
                keep_volume: true,
            };
            let t = |m: &FeatureMap| uw_gpu::Tensor::new([1, c, h, w], m.data.clone()).unwrap();
            let theirs = uw_gpu::cpu::match_features(&t(&left), &t(&right), &spec).unwrap().volume.unwrap();
            for y in 0..h {
                for x in 0..w {
                    for d in 0..nd {
                        let (a, s) = (cpu.at(d, y, x), theirs.pixel(x, y)[d]);
                        assert!(a.is_infinite() == s.is_infinite() && (a.is_infinite() || (a + s).abs() < 1e-4), "{sim:?} {dir:?}");
                    }
                }
            }
            if let Some(g) = gpu() {
                let dev = uw_gpu::nn::volume::compute_wgpu(&g, &left, &right, nd, dir, sim).unwrap();
                for (a, b) in cpu.data.iter().zip(&dev.data) {
                    assert!(a.is_infinite() == b.is_infinite() && (a.is_infinite() || (a - b).abs() < 1e-4), "{sim:?} {dir:?}: {a} vs {b}");
                }
            }
        }
    }
}

//! Parity of the ONNX loader + CPU reference with ONNX Runtime on the PyTorch-exported fixtures
//! (tests/data/*.onnx, written by scripts/export_onnx_fixtures.py), of the `ort` backend, and
//! of the `wgpu` backend.
//!
//! ONNX Runtime is found as `uw_gpu::ort_library` says (ORT_DYLIB_PATH, the active virtualenv,
//! beside the executable, a `.venv` above). Where it (or a Vulkan adapter) is missing those
//! comparisons print `SKIP`, except under CI (`CI` set), where that is a failure.

mod common;

use common::{data, image};
use uw_gpu::onnx::OnnxNode;
use uw_gpu::*;

/// The loader folds every BatchNormalization into its conv and every ReLU into the conv before
/// it (no standalone BN or ReLU remains), keeping the multi-scale DAG shape; a network keeps
/// the bytes of its file exactly.
#[test]
fn fixtures_load_with_bn_folded() {
    let ms = Network::load_onnx(&data("ms-cnn-lin.onnx")).unwrap();
    let convs: Vec<_> = ms
        .nodes
        .iter()
        .filter_map(|n| if let Layer::Conv(c) = &n.layer { Some(c) } else { None })
        .collect();
    assert_eq!(convs.len(), 8);
    assert!(convs.iter().all(|c| c.relu && c.out_channels() == 32));
    assert!(ms.nodes.iter().all(|n| !matches!(n.layer, Layer::Relu)));
    assert_eq!(ms.output_channels().unwrap(), 64);
    assert_eq!(ms.name, "ms-cnn-lin");
    assert_eq!(ms.onnx.as_deref(), Some(&std::fs::read(data("ms-cnn-lin.onnx")).unwrap()[..]));
    let mc = Network::load_onnx(&data("mc-cnn-fast.onnx")).unwrap();
    let relus: Vec<bool> = mc
        .nodes
        .iter()
        .filter_map(|n| if let Layer::Conv(c) = &n.layer { Some(c.relu) } else { None })
        .collect();
    assert_eq!(relus, [true, true, true, false]);
    let head =
        MlpHead::from_network(&Network::load_onnx(&data("ms-cnn-fcn-head.onnx")).unwrap()).unwrap();
    assert_eq!(head.layers.len(), 3);
    assert_eq!(head.feature_channels(), 64);
    let sn =
        StereoNet::from_onnx_files(&data("ms-cnn-fcn.onnx"), Some(&data("ms-cnn-fcn-head.onnx")))
            .unwrap();
    assert_eq!(sn.similarity, Similarity::Mlp(head));
}

/// A graph with operators we do not implement is refused with an error naming each of them
/// once.
#[test]
fn unknown_operators_are_named() {
    let mut model = StereoNet::random(Matcher::McCnnFast, 1).features.to_onnx();
    for (op, out) in [("Tanh", "s1"), ("Gemm", "s2"), ("Tanh", "s3")] {
        model.graph.nodes.push(OnnxNode {
            name: out.into(),
            op_type: op.into(),
            domain: String::new(),
            inputs: vec!["features".into()],
            outputs: vec![out.into()],
            attributes: vec![],
        });
    }
    match Network::from_onnx_bytes(model.encode()) {
        Err(Error::UnsupportedOps { ops, .. }) => assert_eq!(ops, ["Gemm", "Tanh"]),
        other => panic!("expected UnsupportedOps, got {other:?}"),
    }
}

/// The Auto backend resolves to a concrete backend and gives the reference result (1e-4) on a
/// small image.
#[test]
fn auto_backend_agrees_with_reference() {
    let sn = StereoNet::random(Matcher::MsCnnLin, 2);
    let x = image(24, 16, 1);
    let mut ex = FeatureExtractor::new(sn.features.clone(), Backend::Auto).unwrap();
    assert_ne!(ex.backend(), Backend::Auto);
    let d = ex.extract(&x).unwrap().max_abs_diff(&cpu::forward(&sn.features, &x).unwrap());
    assert!(d < 1e-4, "{d}");
}

#[cfg(feature = "ort")]
mod ort {
    use uw_gpu::ort::OrtSession;

    use super::common::{data, image, ort_present};
    use uw_gpu::*;

    fn ort_on_file(name: &str, x: &Tensor) -> Tensor {
        let bytes = std::fs::read(data(name)).unwrap();
        OrtSession::from_bytes(&bytes, x.channels(), 2).unwrap().run(x).unwrap()
    }

    /// The CPU reference on the loaded (BN-folded) networks equals ONNX Runtime running the
    /// PyTorch export itself, within 1e-4 max abs, on a 300x200 image (MC-CNN-fast,
    /// ms-cnn-lin) and the ms-cnn-fcn features on a smaller one; the `ort` backend, which runs
    /// the file as given, agrees with the reference too (1e-4).
    #[test]
    fn reference_matches_onnx_runtime_300x200() {
        if !ort_present() {
            return;
        }
        let img = image(300, 200, 7);
        for (name, x) in [
            ("mc-cnn-fast.onnx", &img),
            ("ms-cnn-lin.onnx", &img),
            ("ms-cnn-fcn.onnx", &image(64, 40, 8)),
        ] {
            let net = Network::load_onnx(&data(name)).unwrap();
            let want = ort_on_file(name, x);
            let cpu = cpu::forward(&net, x).unwrap();
            let d = cpu.max_abs_diff(&want);
            eprintln!("{name}: CPU reference vs ONNX Runtime, max abs {d:.2e}");
            assert!(d < 1e-4, "{name}: CPU reference vs ONNX Runtime max abs {d}");
            let opts = BackendOptions { ort_threads: 2, ..Default::default() };
            let mut ex = FeatureExtractor::with_options(net, Backend::Ort, &opts).unwrap();
            assert_eq!(ex.backend(), Backend::Ort);
            let d = ex.extract(x).unwrap().max_abs_diff(&cpu);
            assert!(d < 1e-4, "{name}: ort backend vs CPU reference, max abs {d}");
        }
    }

    /// The `ort` backend runs `Network::onnx`, the bytes as given, not a re-encoding of the
    /// parsed layers: give a loaded MC-CNN-fast the bytes of ms-cnn-lin and the backend
    /// returns ms-cnn-lin's features (equal to ONNX Runtime on that file, 1e-6), far from
    /// MC-CNN-fast's (> 0.01 max abs).
    #[test]
    fn ort_backend_runs_the_bytes_as_given() {
        if !ort_present() {
            return;
        }
        let x = image(40, 30, 2);
        let mut net = Network::load_onnx(&data("mc-cnn-fast.onnx")).unwrap();
        let mc = cpu::forward(&net, &x).unwrap();
        net.onnx = Some(std::fs::read(data("ms-cnn-lin.onnx")).unwrap().into());
        let opts = BackendOptions { ort_threads: 2, ..Default::default() };
        let got =
            FeatureExtractor::with_options(net, Backend::Ort, &opts).unwrap().extract(&x).unwrap();
        let d = got.max_abs_diff(&ort_on_file("ms-cnn-lin.onnx", &x));
        assert!(d <= 1e-6, "{d}");
        assert!(got.max_abs_diff(&mc) > 1e-2);
    }

    /// The ms-cnn-fcn cost volume (split first layer, CPU reference) equals minus ONNX Runtime
    /// running the exported head on the concatenated `[left; right shifted by d]` features
    /// (1e-4).
    #[test]
    fn fcn_head_matches_onnx_runtime() {
        if !ort_present() {
            return;
        }
        let head =
            MlpHead::from_network(&Network::load_onnx(&data("ms-cnn-fcn-head.onnx")).unwrap())
                .unwrap();
        let c = head.feature_channels();
        let mut rng = uw_core::rng::Rng::new(5);
        let (h, w, nd) = (6, 16, 5);
        let mut map = || Tensor::from_chw(c, h, w, |_, _, _| rng.range(0.0, 1.0) as f32);
        let (left, right) = (map(), map());
        let spec = CostVolumeSpec {
            similarity: Similarity::Mlp(head),
            range: DisparityRange::zero_to(nd),
            direction: Direction::LeftToRight,
        };
        let vol = cpu::cost_volume(&left, &right, &spec).unwrap();
        let bytes = std::fs::read(data("ms-cnn-fcn-head.onnx")).unwrap();
        let mut ort_head = OrtSession::from_bytes(&bytes, 2 * c, 1).unwrap();
        for d in 0..nd {
            let shifted =
                Tensor::from_chw(
                    c,
                    h,
                    w,
                    |ch, y, x| if x >= d { right.at(ch, y, x - d) } else { 0.0 },
                );
            let s = ort_head.run(&cpu::concat(&[&left, &shifted]).unwrap()).unwrap();
            for y in 0..h {
                for x in d..w {
                    let diff = (vol.at(x, y, d as i32) + s.at(0, y, x)).abs();
                    assert!(diff < 1e-4, "d={d} ({x},{y}): {diff}");
                }
            }
        }
    }

    /// The random-weight matchers built in Rust (no ONNX file: the backend writes them with
    /// `Network::to_onnx`) run on ONNX Runtime with the reference's result (1e-4), for all
    /// three matchers.
    #[test]
    fn random_matchers_ort_equals_reference() {
        if !ort_present() {
            return;
        }
        let x = image(40, 24, 3);
        for kind in [Matcher::McCnnFast, Matcher::MsCnnLin, Matcher::MsCnnFcn] {
            let sn = StereoNet::random(kind, 11);
            let cpu = cpu::forward(&sn.features, &x).unwrap();
            let opts = BackendOptions { ort_threads: 1, ..Default::default() };
            let mut ex =
                FeatureExtractor::with_options(sn.features.clone(), Backend::Ort, &opts).unwrap();
            let d = ex.extract(&x).unwrap().max_abs_diff(&cpu);
            assert!(d < 1e-4, "{}: {d}", kind.name());
        }
    }

    /// A bilinear `Resize` (linear, half_pixel) imported from ONNX equals ONNX Runtime on the
    /// same bytes (1e-5), as does the CPU reference of nearest upsampling (exact up to 1e-6).
    #[test]
    fn resize_import_matches_onnx_runtime() {
        if !ort_present() {
            return;
        }
        let x = image(9, 7, 4);
        for mode in [Upsample::Bilinear, Upsample::Nearest] {
            let net = Network {
                name: "resize".into(),
                input_channels: 1,
                nodes: vec![Node { layer: Layer::Upsample { factor: 3, mode }, inputs: vec![0] }],
                output: 1,
                onnx: None,
            };
            let bytes = net.to_onnx().encode();
            let loaded = Network::from_onnx_bytes(bytes.clone()).unwrap();
            assert_eq!(loaded.nodes[0].layer, net.nodes[0].layer);
            let want = OrtSession::from_bytes(&bytes, 1, 1).unwrap().run(&x).unwrap();
            let d = cpu::forward(&loaded, &x).unwrap().max_abs_diff(&want);
            assert!(d <= 1e-5, "{mode:?}: {d}");
        }
    }
}

#[cfg(feature = "wgpu")]
mod wgpu {
    use super::common::{data, gpu, image};
    use uw_gpu::*;

    /// The wgpu backend (lavapipe in CI) on the loaded networks equals the CPU reference within
    /// 1e-4 max abs (which equals ONNX Runtime on the exports within 1e-4, above): MC-CNN-fast
    /// and ms-cnn-lin on 300x200, ms-cnn-fcn on a smaller image.
    #[test]
    fn wgpu_matches_reference_300x200() {
        let Some(g) = gpu() else { return };
        let img = image(300, 200, 7);
        for (name, x) in [
            ("mc-cnn-fast.onnx", &img),
            ("ms-cnn-lin.onnx", &img),
            ("ms-cnn-fcn.onnx", &image(64, 40, 8)),
        ] {
            let net = Network::load_onnx(&data(name)).unwrap();
            let want = cpu::forward(&net, x).unwrap();
            let opts = BackendOptions { gpu: Some(g.clone()), ..Default::default() };
            let mut ex = FeatureExtractor::with_options(net, Backend::Wgpu, &opts).unwrap();
            let d = ex.extract(x).unwrap().max_abs_diff(&want);
            eprintln!("{name}: wgpu vs CPU reference, max abs {d:.2e}");
            assert!(d < 1e-4, "{name}: wgpu vs CPU reference max abs {d}");
        }
    }

    /// A network the GPU kernels cannot run (a conv with different strides on the two axes)
    /// is refused when prepared, with an error naming the node and the backends that can.
    #[test]
    fn wgpu_refuses_unsupported_layers() {
        let Some(g) = gpu() else { return };
        let mut net = Network::mc_cnn_fast(1, 4, 2, 1);
        if let Layer::Conv(c) = &mut net.nodes[1].layer {
            c.stride = [2, 1];
        }
        let opts = BackendOptions { gpu: Some(g), ..Default::default() };
        let e = FeatureExtractor::with_options(net, Backend::Wgpu, &opts).unwrap_err().to_string();
        assert!(e.contains("node 1") && e.contains("ort or cpu"), "{e}");
    }
}

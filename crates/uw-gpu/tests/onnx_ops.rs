//! The operators of the segmentation U-Net and the multi-scale restoration net (AveragePool,
//! Softmax over channels, Sigmoid, Add, Mul, strided Conv, with MaxPool, Resize x2 and Concat):
//!
//! * PyTorch exports (`tests/data/{unet,restore}-tiny.onnx`, written with their inputs and
//!   PyTorch's outputs by `scripts/export_onnx_op_fixtures.py`) load, and the CPU reference,
//!   ONNX Runtime and the wgpu backend reproduce PyTorch's outputs (1e-4 max abs);
//! * the same kinds of networks built in Rust (random weights) survive `to_onnx` ->
//!   `from_onnx`, and CPU, wgpu (with and without row bands) and ONNX Runtime agree (1e-4).
//!
//! Without ONNX Runtime or a Vulkan adapter those comparisons print `SKIP`, except under CI.

mod common;

use common::Rng;
use uw_gpu::*;

/// A `[1, C, H, W]` tensor written by the fixture script: four little-endian u32 dims, then
/// the f32 values.
fn read_bin(name: &str) -> Tensor {
    let b = std::fs::read(common::data(name)).unwrap();
    let u = |i: usize| u32::from_le_bytes(b[4 * i..4 * i + 4].try_into().unwrap()) as usize;
    let shape = [u(0), u(1), u(2), u(3)];
    let data = b[16..].chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect();
    Tensor::new(shape, data).unwrap()
}

const FIXTURES: [&str; 2] = ["unet-tiny", "restore-tiny"];

fn fixture(name: &str) -> (Network, Tensor, Tensor) {
    (
        Network::load_onnx(&common::data(&format!("{name}.onnx"))).unwrap(),
        read_bin(&format!("{name}.in.bin")),
        read_bin(&format!("{name}.out.bin")),
    )
}

/// He-uniform conv `cin -> cout`, `k x k`, stride `s`, padding `k/2`, seeded.
fn conv(r: &mut Rng, cin: usize, cout: usize, k: usize, s: usize, relu: bool) -> Layer {
    let bound = (6.0 / (cin * k * k) as f32).sqrt();
    let weight = Tensor::from_fn([cout, cin, k, k], |_, _, _, _| r.next() * bound);
    let bias = (0..cout).map(|_| 0.1 * r.next()).collect();
    Layer::Conv(Conv2d { weight, bias, stride: [s, s], dilation: [1, 1], pads: [k / 2; 4], relu })
}

struct Builder(Vec<Node>);

impl Builder {
    fn push(&mut self, layer: Layer, inputs: &[usize]) -> usize {
        self.0.push(Node { layer, inputs: inputs.to_vec() });
        self.0.len()
    }
    fn finish(self, name: &str, input_channels: usize) -> Network {
        let output = self.0.len();
        Network { name: name.into(), input_channels, nodes: self.0, output, onnx: None }
    }
}

/// A U-Net with `levels` levels (`base * 2^l` channels at level `l`): two 3x3 conv+ReLU at
/// level 0, then per level a 2x2 max-pool and a conv; a residual Add at the bottom; on the way
/// up Resize x2 (bilinear and nearest alternately), Concat with the skip, conv; a 1x1 conv to
/// `classes` and Softmax over channels.
fn unet(levels: usize, cin: usize, base: usize, classes: usize, seed: u64) -> Network {
    let mut r = Rng(seed);
    let mut b = Builder(vec![]);
    let ch = |l: usize| base << l;
    let v = b.push(conv(&mut r, cin, ch(0), 3, 1, true), &[0]);
    let mut skips = vec![b.push(conv(&mut r, ch(0), ch(0), 3, 1, true), &[v])];
    for l in 1..levels {
        let p = b.push(Layer::MaxPool(MaxPool::k2(2)), &[skips[l - 1]]);
        skips.push(b.push(conv(&mut r, ch(l - 1), ch(l), 3, 1, true), &[p]));
    }
    let deep = skips[levels - 1];
    let c2 = b.push(conv(&mut r, ch(levels - 1), ch(levels - 1), 3, 1, true), &[deep]);
    let mut v = b.push(Layer::Add, &[deep, c2]);
    for l in (0..levels - 1).rev() {
        let mode =
            if (levels - 2 - l).is_multiple_of(2) { Upsample::Bilinear } else { Upsample::Nearest };
        let u = b.push(Layer::Upsample { factor: 2, mode }, &[v]);
        let c = b.push(Layer::Concat, &[u, skips[l]]);
        v = b.push(conv(&mut r, ch(l + 1) + ch(l), ch(l), 3, 1, true), &[c]);
    }
    let h = b.push(conv(&mut r, ch(0), classes, 1, 1, false), &[v]);
    b.push(Layer::Softmax, &[h]);
    b.finish("unet", cin)
}

/// A `scales`-scale restoration net on `c` channels: an AveragePool 2x2 pyramid; a conv at the
/// coarsest scale; per finer scale Resize x2 (bilinear / nearest alternately), a stride-2 conv
/// of the next finer pyramid level, Concat with the pyramid level, conv (a Sigmoid gate at
/// scale 1); then a gated output: a Sigmoid map ("where") times a fill ("what"), both convs to
/// `c` channels, added to the input (`x + sigmoid(g) * fill`: Mul and Add of computed values).
fn restore(scales: usize, c: usize, seed: u64) -> Network {
    let mut r = Rng(seed);
    let mut b = Builder(vec![]);
    let mut pyr = vec![0];
    for l in 1..scales {
        let p = b.push(Layer::AvgPool(AvgPool::square(2)), &[pyr[l - 1]]);
        pyr.push(p);
    }
    let ch = 6;
    let mut f = b.push(conv(&mut r, c, ch, 3, 1, true), &[pyr[scales - 1]]);
    for l in (0..scales - 1).rev() {
        let mode =
            if (scales - 2 - l).is_multiple_of(2) { Upsample::Bilinear } else { Upsample::Nearest };
        let u = b.push(Layer::Upsample { factor: 2, mode }, &[f]);
        let mut parts = vec![pyr[l], u];
        let mut cin = c + ch;
        if l > 0 {
            parts.push(b.push(conv(&mut r, c, 4, 3, 2, true), &[pyr[l - 1]]));
            cin += 4;
        }
        let cat = b.push(Layer::Concat, &parts);
        f = b.push(conv(&mut r, cin, ch, 3, 1, true), &[cat]);
        if l == 1 {
            f = b.push(Layer::Sigmoid, &[f]);
        }
    }
    let g = b.push(conv(&mut r, ch, c, 3, 1, false), &[f]);
    let gate = b.push(Layer::Sigmoid, &[g]);
    let fill = b.push(conv(&mut r, ch, c, 3, 1, false), &[f]);
    let res = b.push(Layer::Mul, &[gate, fill]);
    b.push(Layer::Add, &[0, res]);
    b.finish("restore", c)
}

fn input(c: usize, h: usize, w: usize, seed: u64) -> Tensor {
    Tensor::from_chw(c, h, w, |ch, y, x| common::image(w, h, seed + ch as u64).at(0, y, x))
}

/// The PyTorch exports load with every BatchNormalization folded and every ReLU fused into its
/// conv; the new operators come through as their layers (U-Net: 2 max-pools, 1 Add of two
/// values, bilinear + nearest Resize, Softmax as the output; restoration: 2 average pools, a
/// stride-2 conv, an Add of the graph input and a value as the output).
#[test]
fn fixtures_load_with_the_new_layers() {
    let count = |n: &Network, f: fn(&Layer) -> bool| n.nodes.iter().filter(|x| f(&x.layer)).count();
    let (u, ..) = fixture("unet-tiny");
    assert_eq!(count(&u, |l| matches!(l, Layer::Conv(c) if c.relu)), 7);
    assert_eq!(count(&u, |l| matches!(l, Layer::Relu)), 0);
    assert_eq!(count(&u, |l| matches!(l, Layer::MaxPool(p) if *p == MaxPool::k2(2))), 2);
    assert_eq!(
        count(&u, |l| matches!(l, Layer::Upsample { factor: 2, mode: Upsample::Bilinear })),
        1
    );
    assert_eq!(
        count(&u, |l| matches!(l, Layer::Upsample { factor: 2, mode: Upsample::Nearest })),
        1
    );
    assert_eq!(count(&u, |l| matches!(l, Layer::Add)), 1);
    assert!(matches!(u.nodes[u.output - 1].layer, Layer::Softmax));
    assert_eq!(u.output_channels().unwrap(), 3);
    let (r, ..) = fixture("restore-tiny");
    assert_eq!(count(&r, |l| matches!(l, Layer::AvgPool(p) if *p == AvgPool::square(2))), 2);
    assert_eq!(
        count(&r, |l| matches!(l, Layer::Conv(c) if c.stride == [2, 2] && c.pads == [1; 4])),
        1
    );
    let last = &r.nodes[r.output - 1];
    assert!(matches!(last.layer, Layer::Add) && last.inputs[0] == 0, "{last:?}");
}

/// The CPU reference on the loaded (BN-folded) exports equals PyTorch's outputs on the stored
/// inputs within 1e-4 max abs; the U-Net's softmax sums to 1 at every pixel (1e-5).
#[test]
fn cpu_matches_pytorch_on_fixtures() {
    for name in FIXTURES {
        let (net, x, want) = fixture(name);
        let got = cpu::forward(&net, &x).unwrap();
        let d = got.max_abs_diff(&want);
        eprintln!("{name}: CPU reference vs PyTorch, max abs {d:.2e}");
        assert!(d <= 1e-4, "{name}: CPU reference vs PyTorch, max abs {d}");
    }
    let (net, x, _) = fixture("unet-tiny");
    let s = cpu::forward(&net, &x).unwrap();
    let hw = x.height() * x.width();
    for p in 0..hw {
        let sum: f32 = (0..3).map(|c| s.data()[c * hw + p]).sum();
        assert!((sum - 1.0).abs() <= 1e-5, "pixel {p}: {sum}");
    }
}

/// The Rust-built U-Nets (3 and 5 levels) and restoration net (3 scales) survive `to_onnx` ->
/// `from_onnx` layer for layer (the importer maps every new operator back to its layer), and
/// the CPU forward pass of the 5-level U-Net on 32x48 gives a per-pixel distribution over its
/// 4 classes (sums to 1 within 1e-5).
#[test]
fn rust_built_nets_round_trip_through_onnx() {
    for net in [unet(3, 1, 4, 3, 1), unet(5, 1, 4, 4, 3), restore(3, 3, 2)] {
        let back = Network::from_onnx_bytes(net.to_onnx().encode()).unwrap();
        assert_eq!(back.nodes, net.nodes, "{}", net.name);
        assert_eq!(back.output, net.output);
    }
    let s = cpu::forward(&unet(5, 1, 4, 4, 3), &input(1, 32, 48, 9)).unwrap();
    assert_eq!(s.shape(), [1, 4, 32, 48]);
    let hw = 32 * 48;
    assert!(
        (0..hw).all(|p| ((0..4).map(|c| s.data()[c * hw + p]).sum::<f32>() - 1.0).abs() <= 1e-5)
    );
}

#[cfg(feature = "ort")]
mod ort {
    use super::*;

    /// ONNX Runtime runs the exports as given (the `ort` backend) with PyTorch's outputs
    /// (1e-4), and the Rust-built U-Nets (3 levels at 24x32, 5 levels at 32x48) and
    /// restoration net (24x32, 3 channels) written by `to_onnx` with the CPU reference's (1e-4).
    #[test]
    fn ort_matches_pytorch_and_reference() {
        if !common::ort_present() {
            return;
        }
        let opts = BackendOptions { ort_threads: 1, ..Default::default() };
        for name in FIXTURES {
            let (net, x, want) = fixture(name);
            let d = FeatureExtractor::with_options(net, Backend::Ort, &opts)
                .unwrap()
                .extract(&x)
                .unwrap()
                .max_abs_diff(&want);
            assert!(d <= 1e-4, "{name}: ort vs PyTorch, max abs {d}");
        }
        for (net, x) in [
            (unet(3, 1, 4, 3, 1), input(1, 24, 32, 1)),
            (unet(5, 1, 4, 4, 5), input(1, 32, 48, 2)),
            (restore(3, 3, 2), input(3, 24, 32, 3)),
        ] {
            let want = cpu::forward(&net, &x).unwrap();
            let name = net.name.clone();
            let d = FeatureExtractor::with_options(net, Backend::Ort, &opts)
                .unwrap()
                .extract(&x)
                .unwrap()
                .max_abs_diff(&want);
            eprintln!("{name}: ort vs CPU reference, max abs {d:.2e}");
            assert!(d <= 1e-4, "{name}: ort vs CPU reference, max abs {d}");
        }
    }
}

#[cfg(feature = "wgpu")]
mod wgpu {
    use std::sync::Arc;

    use super::*;
    use uw_gpu::gpu::{GpuContext, GpuOptions};

    fn extractor(net: Network, g: &Arc<GpuContext>) -> FeatureExtractor {
        let opts = BackendOptions { gpu: Some(g.clone()), ..Default::default() };
        FeatureExtractor::with_options(net, Backend::Wgpu, &opts).unwrap()
    }

    /// The wgpu backend on the loaded PyTorch exports reproduces PyTorch's outputs within 1e-4
    /// max abs, with whole tensors and with every op split into row bands (8 KiB binding limit;
    /// checked by the band count).
    #[test]
    fn wgpu_matches_pytorch_on_fixtures() {
        let Some(g) = common::gpu() else { return };
        let Some(t) = common::required(
            "Vulkan adapter",
            GpuContext::with_options(&GpuOptions { max_binding_bytes: Some(8192) }),
        ) else {
            return;
        };
        let t = Arc::new(t);
        for name in FIXTURES {
            let (net, x, want) = fixture(name);
            for (what, ctx) in [("whole", &g), ("banded", &t)] {
                let before = ctx.bands_run();
                let d = extractor(net.clone(), ctx).extract(&x).unwrap().max_abs_diff(&want);
                let bands = ctx.bands_run() - before;
                eprintln!(
                    "{name} ({what}): wgpu vs PyTorch, max abs {d:.2e}, {bands} bands for {} nodes",
                    net.nodes.len()
                );
                assert!(d <= 1e-4, "{name} ({what}): wgpu vs PyTorch, max abs {d}");
                if what == "banded" {
                    assert!(
                        bands > net.nodes.len(),
                        "{name}: {bands} bands for {} nodes: banding did not happen",
                        net.nodes.len()
                    );
                }
            }
        }
    }

    /// The Rust-built 3-level U-Net (softmax output) and 3-scale restoration net (average-pool
    /// pyramid, stride-2 conv, upsampling, concat, sigmoid, gated output: mul and add) on the wgpu backend
    /// equal the CPU reference within 1e-4 max abs, whole and row-banded (8 KiB), at 24x32 and
    /// 40x56 (U-Net, 16 channels at level 2), a 5-level U-Net (4..64 channels, down to 2x3) at
    /// 32x48, and 24x32 with 3 channels (restoration).
    #[test]
    fn rust_built_nets_wgpu_equal_reference() {
        let Some(g) = common::gpu() else { return };
        let Some(t) = common::required(
            "Vulkan adapter",
            GpuContext::with_options(&GpuOptions { max_binding_bytes: Some(8192) }),
        ) else {
            return;
        };
        let t = Arc::new(t);
        let nets = [
            (unet(3, 1, 4, 3, 1), input(1, 24, 32, 1)),
            (unet(3, 1, 4, 3, 7), input(1, 40, 56, 4)),
            (unet(5, 1, 4, 4, 5), input(1, 32, 48, 2)),
            (restore(3, 3, 2), input(3, 24, 32, 3)),
        ];
        for (net, x) in nets {
            let want = cpu::forward(&net, &x).unwrap();
            for (what, ctx) in [("whole", &g), ("banded", &t)] {
                let before = ctx.bands_run();
                let d = extractor(net.clone(), ctx).extract(&x).unwrap().max_abs_diff(&want);
                let bands = ctx.bands_run() - before;
                eprintln!(
                    "{} {:?} ({what}): wgpu vs CPU reference, max abs {d:.2e}, {bands} bands for {} nodes",
                    net.name,
                    x.shape(),
                    net.nodes.len()
                );
                assert!(
                    d <= 1e-4,
                    "{} {:?} ({what}): wgpu vs CPU reference, max abs {d}",
                    net.name,
                    x.shape()
                );
                if what == "banded" {
                    assert!(
                        bands > net.nodes.len(),
                        "{}: {bands} bands for {} nodes: banding did not happen",
                        net.name,
                        net.nodes.len()
                    );
                }
            }
        }
    }
}

//! GPU kernels against the CPU reference (`uw_gpu::cpu`), each within a stated tolerance, on
//! small tensors (lavapipe is slow), plus tiling with a forced small binding limit.
//!
//! Without a Vulkan adapter these tests print `SKIP` and pass, except under CI (`CI` set),
//! where that fails (`tests/common`); any other device error, or a wrong kernel, fails.
#![cfg(feature = "wgpu")]

mod common;

use std::sync::{Arc, OnceLock};

use common::Rng;
use uw_gpu::cost::wta_pixel;
use uw_gpu::gpu::{CONV_VARIANTS, ConvKernel, ConvWeights, GpuContext, GpuOptions, GpuTensor};
use uw_gpu::tensor::max_abs_diff;
use uw_gpu::*;

fn gpu() -> Option<&'static GpuContext> {
    static G: OnceLock<Option<Arc<GpuContext>>> = OnceLock::new();
    G.get_or_init(common::gpu).as_deref()
}

/// A context that tiles as if bindings were limited to 8 KiB.
fn tiny() -> Option<&'static GpuContext> {
    static G: OnceLock<Option<GpuContext>> = OnceLock::new();
    G.get_or_init(|| {
        common::required(
            "Vulkan adapter",
            GpuContext::with_options(&GpuOptions { max_binding_bytes: Some(8192) }),
        )
    })
    .as_ref()
}

fn check(name: &str, got: &Tensor, want: &Tensor, tol: f32) {
    assert_eq!(got.shape(), want.shape(), "{name}: shape");
    let d = got.max_abs_diff(want);
    assert!(d <= tol, "{name}: max |gpu - cpu| = {d} > {tol}");
}

fn run_conv(g: &GpuContext, x: &Tensor, c: &Conv2d) -> Tensor {
    g.download(&g.conv2d(&g.upload(x).unwrap(), c).unwrap()).unwrap()
}

/// conv2d 3x3 (dilation 1 and 2, same and valid padding, with/without ReLU) and 1x1, with
/// channel counts that are not multiples of the 8-channel block: |gpu - cpu| <= 1e-4
/// (sums of <= 144 products of values in [-1, 1]).
#[test]
fn conv2d_matches_cpu() {
    let Some(g) = gpu() else { return };
    let mut r = Rng(1);
    let x = r.tensor([1, 16, 16, 24]);
    for (k, dil, same, relu, cout) in [
        (3, 1, true, true, 16),
        (3, 2, true, false, 12),
        (3, 1, false, false, 8),
        (3, 2, false, true, 5),
        (1, 1, true, true, 8),
        (1, 1, false, false, 20),
    ] {
        let c = r.conv(16, cout, k, dil, same, relu);
        let want = cpu::conv2d(&x, &c).unwrap();
        check(
            &format!("conv k{k} d{dil} same={same} relu={relu} cout={cout}"),
            &run_conv(g, &x, &c),
            &want,
            1e-4,
        );
    }
}

/// Every generated conv variant (`CONV_VARIANTS`: register blockings, uniform or storage
/// weights, 3x3 unrolled or not) gives the CPU result (|diff| <= 1e-4); dilation 2 and 20
/// output channels (not a multiple of any block).
#[test]
fn conv2d_kernels_agree() {
    let Some(g) = gpu() else { return };
    let mut r = Rng(2);
    let x = r.tensor([1, 8, 13, 21]);
    let c = r.conv(8, 20, 3, 2, true, true);
    let want = cpu::conv2d(&x, &c).unwrap();
    let xg = g.upload(&x).unwrap();
    for &(form, px, cov) in CONV_VARIANTS {
        let (uniform_weights, unroll_3x3) = match form {
            ConvWeights::Uniform3x3 => (true, true),
            ConvWeights::Uniform => (true, false),
            ConvWeights::Storage => (false, false),
        };
        let got = g
            .download(
                &g.conv2d_with(&xg, &c, ConvKernel { px, cov, uniform_weights, unroll_3x3 })
                    .unwrap(),
            )
            .unwrap();
        check(&format!("conv {form:?} px={px} cov={cov}"), &got, &want, 1e-4);
    }
    // A blocking that is not generated is an error, not a silent fallback.
    let e = g
        .conv2d_with(&xg, &c, ConvKernel { px: 1, cov: 1, ..ConvKernel::default() })
        .unwrap_err()
        .to_string();
    assert!(e.contains("not generated"), "{e}");
}

/// A larger case: 32 -> 32 channels, 3x3 dilation 2, 48x64 pixels: |diff| <= 2e-4 (288 terms).
#[test]
fn conv2d_larger_case_matches_cpu() {
    let Some(g) = gpu() else { return };
    let mut r = Rng(3);
    let x = r.tensor([1, 32, 48, 64]);
    let c = r.conv(32, 32, 3, 2, true, true);
    check("conv 32->32 48x64", &run_conv(g, &x, &c), &cpu::conv2d(&x, &c).unwrap(), 2e-4);
}

/// Pooling, crop, concat and nearest upsampling move values without arithmetic: exact.
/// Bilinear and L2 normalisation: |diff| <= 1e-6.
#[test]
fn layout_and_pool_ops_match_cpu() {
    let Some(g) = gpu() else { return };
    let mut r = Rng(4);
    let x = r.tensor([1, 8, 15, 23]);
    let y = r.tensor([1, 5, 15, 23]);
    let (xg, yg) = (g.upload(&x).unwrap(), g.upload(&y).unwrap());
    let dl = |t: &GpuTensor| g.download(t).unwrap();
    for s in [1, 2] {
        check(
            &format!("maxpool s{s}"),
            &dl(&g.max_pool(&xg, &MaxPool::k2(s)).unwrap()),
            &cpu::max_pool(&x, &MaxPool::k2(s)).unwrap(),
            0.0,
        );
    }
    check(
        "centre crop",
        &dl(&g.center_crop(&xg, 10, 16).unwrap()),
        &cpu::center_crop(&x, 10, 16).unwrap(),
        0.0,
    );
    check(
        "crop",
        &dl(&g.crop(&xg, 1, 6, 13, 9).unwrap()),
        &cpu::crop(&x, 1, 6, 13, 9).unwrap(),
        0.0,
    );
    check(
        "concat",
        &dl(&g.concat(&[&xg, &yg, &xg]).unwrap()),
        &cpu::concat(&[&x, &y, &x]).unwrap(),
        0.0,
    );
    for f in [2, 3] {
        check(
            &format!("nearest x{f}"),
            &dl(&g.upsample(&xg, f, Upsample::Nearest).unwrap()),
            &cpu::upsample(&x, f, Upsample::Nearest).unwrap(),
            0.0,
        );
        check(
            &format!("bilinear x{f}"),
            &dl(&g.upsample(&xg, f, Upsample::Bilinear).unwrap()),
            &cpu::upsample(&x, f, Upsample::Bilinear).unwrap(),
            1e-6,
        );
    }
    check(
        "l2norm",
        &dl(&g.l2_normalize(&xg, 1e-6).unwrap()),
        &cpu::l2_normalize(&x, 1e-6).unwrap(),
        1e-6,
    );
}

fn head(r: &mut Rng, c: usize, hidden: &[usize], output: HeadOutput) -> MlpHead {
    let mut dims = vec![2 * c];
    dims.extend_from_slice(hidden);
    dims.push(1);
    let layers = dims
        .windows(2)
        .map(|d| DenseLayer {
            out_dim: d[1],
            in_dim: d[0],
            weight: (0..d[0] * d[1]).map(|_| r.next() * 0.5).collect(),
            bias: (0..d[1]).map(|_| r.next()).collect(),
        })
        .collect();
    MlpHead { layers, output }
}

/// GPU WTA equals the CPU WTA applied to the GPU's own volume (same inputs): |diff| <= 1e-5,
/// `+inf` (no finite entry) at the same pixels.
fn check_wta(name: &str, out: &MatchOutput) {
    let v = out.volume.as_ref().expect("volume kept");
    for p in 0..v.height * v.width {
        let (k, c) = wta_pixel(&v.data[p * v.num_disp..(p + 1) * v.num_disp]);
        let (gd, gc) = (out.wta.disparity[p], out.wta.cost[p]);
        let want = k + v.dmin[p] as f32;
        assert!(
            gd == want || (gd - want).abs() <= 1e-5,
            "{name}: pixel {p}: disparity {gd} vs {want}"
        );
        assert!(gc == c || (gc - c).abs() <= 1e-5, "{name}: pixel {p}: cost {gc} vs {c}");
    }
}

fn specs(r: &mut Rng, c: usize, h: usize, w: usize) -> Vec<(String, CostVolumeSpec)> {
    let per_pixel = DisparityRange::PerPixel {
        min: (0..h * w).map(|p| (p % 5) as i32 - 2).collect(),
        max: (0..h * w)
            .map(|p| if p % 7 == 3 { -10 } else { (p % 5) as i32 + 2 + (p % 3) as i32 * 3 })
            .collect(),
    };
    let mut out = Vec::new();
    for dir in [Direction::LeftToRight, Direction::RightToLeft] {
        // The global ranges run dot_global.wgsl (8 px x 16 entries per invocation): 12 entries
        // (a partial block), and 25 from -3 (two blocks, partners past both image borders).
        let ranges = [
            ("global", DisparityRange::Global { min: 0, max: 11 }),
            ("per-pixel", per_pixel.clone()),
            ("global-wide", DisparityRange::Global { min: -3, max: 21 }),
        ];
        for (rn, range) in ranges {
            for (sn, sim) in [
                ("dot", Similarity::Dot),
                ("mlp-sigmoid", Similarity::Mlp(head(r, c, &[16, 8], HeadOutput::Sigmoid))),
                ("mlp-linear-1layer", Similarity::Mlp(head(r, c, &[], HeadOutput::Linear))),
            ] {
                out.push((
                    format!("{sn} {rn} {dir:?}"),
                    CostVolumeSpec { similarity: sim, range: range.clone(), direction: dir },
                ));
            }
        }
    }
    out
}

/// Cost volumes (dot and MLP head, both directions, global and per-pixel ranges, empty ranges,
/// out-of-image partners) match the CPU: finite entries within 1e-5, invalid entries exactly
/// +inf at the same places; WTA as in `check_wta`.
#[test]
fn cost_volume_matches_cpu() {
    let Some(g) = gpu() else { return };
    let mut r = Rng(5);
    let (c, h, w) = (8, 12, 20);
    let l = r.tensor([1, c, h, w]);
    let rt = r.tensor([1, c, h, w]);
    let (lg, rg) = (g.upload(&l).unwrap(), g.upload(&rt).unwrap());
    for (name, spec) in specs(&mut r, c, h, w) {
        let got = g.match_features(&lg, &rg, &spec, true).unwrap();
        let want = cpu::match_features(&l, &rt, &spec, true).unwrap();
        let (gv, wv) = (got.volume.as_ref().unwrap(), want.volume.as_ref().unwrap());
        assert_eq!(
            (gv.num_disp, &gv.dmin, gv.direction),
            (wv.num_disp, &wv.dmin, wv.direction),
            "{name}: layout"
        );
        let d = max_abs_diff(&gv.data, &wv.data);
        if d > 1e-5 {
            let i = (0..gv.data.len())
                .find(|&i| max_abs_diff(&gv.data[i..i + 1], &wv.data[i..i + 1]) > 1e-5)
                .unwrap();
            panic!(
                "{name}: volume max diff {d}; first at entry {i} (pixel {}, k {}): gpu {} cpu {}",
                i / gv.num_disp,
                i % gv.num_disp,
                gv.data[i],
                wv.data[i]
            );
        }
        check_wta(&name, &got);
    }
}

/// A right image that is the left shifted by 3 px (right(x) = left(x + 3)): dot-product WTA on
/// normalised features picks disparity 3 (the sub-pixel fit stays within 0.5 of it) with cost
/// -1 (|1 + c| <= 1e-5, minus the cosine of identical vectors), wherever the partner is in the
/// image.
#[test]
fn wta_recovers_a_known_shift() {
    let Some(g) = gpu() else { return };
    let mut r = Rng(6);
    let (c, h, w, shift) = (16, 6, 32, 3usize);
    let base = r.tensor([1, c, h, w + shift]);
    let left =
        cpu::l2_normalize(&Tensor::from_chw(c, h, w, |ch, y, x| base.at(ch, y, x)), 1e-6).unwrap();
    let right =
        cpu::l2_normalize(&Tensor::from_chw(c, h, w, |ch, y, x| base.at(ch, y, x + shift)), 1e-6)
            .unwrap();
    let (lg, rg) = (g.upload(&left).unwrap(), g.upload(&right).unwrap());
    for dir in [Direction::LeftToRight, Direction::RightToLeft] {
        let spec = CostVolumeSpec {
            similarity: Similarity::Dot,
            range: DisparityRange::Global { min: 0, max: 7 },
            direction: dir,
        };
        let out = g.match_features(&lg, &rg, &spec, false).unwrap();
        assert!(out.volume.is_none());
        for y in 0..h {
            let xs: Vec<usize> = match dir {
                Direction::LeftToRight => (shift + 4..w).collect(),
                Direction::RightToLeft => (0..w - shift - 4).collect(),
            };
            for x in xs {
                let (d, c) = (out.wta.disparity[y * w + x], out.wta.cost[y * w + x]);
                assert!((d - shift as f32).abs() <= 0.5, "{dir:?} ({x},{y}): disparity {d}");
                assert!((c + 1.0).abs() <= 1e-5, "{dir:?} ({x},{y}): cost {c}");
            }
        }
    }
}

/// With bindings limited to 8 KiB every op runs in many row bands (conv halo rows, pooling and
/// upsampling row maps, cost-volume row bands) and equals the untiled CPU result within the
/// tolerances above.
#[test]
fn tiled_ops_match_cpu() {
    let Some(g) = tiny() else { return };
    let before = g.bands_run();
    let mut r = Rng(7);
    let x = r.tensor([1, 8, 37, 24]);
    let xg = g.upload(&x).unwrap();
    let dl = |t: &GpuTensor| g.download(t).unwrap();
    for (dil, same) in [(1, true), (2, true), (2, false)] {
        let c = r.conv(8, 12, 3, dil, same, true);
        check(
            &format!("tiled conv d{dil} same={same}"),
            &dl(&g.conv2d(&xg, &c).unwrap()),
            &cpu::conv2d(&x, &c).unwrap(),
            1e-4,
        );
    }
    for s in [1, 2] {
        check(
            &format!("tiled maxpool s{s}"),
            &dl(&g.max_pool(&xg, &MaxPool::k2(s)).unwrap()),
            &cpu::max_pool(&x, &MaxPool::k2(s)).unwrap(),
            0.0,
        );
    }
    check(
        "tiled crop",
        &dl(&g.center_crop(&xg, 21, 20).unwrap()),
        &cpu::center_crop(&x, 21, 20).unwrap(),
        0.0,
    );
    check(
        "tiled bilinear",
        &dl(&g.upsample(&xg, 2, Upsample::Bilinear).unwrap()),
        &cpu::upsample(&x, 2, Upsample::Bilinear).unwrap(),
        1e-6,
    );
    check(
        "tiled nearest",
        &dl(&g.upsample(&xg, 3, Upsample::Nearest).unwrap()),
        &cpu::upsample(&x, 3, Upsample::Nearest).unwrap(),
        0.0,
    );
    check(
        "tiled l2norm",
        &dl(&g.l2_normalize(&xg, 1e-6).unwrap()),
        &cpu::l2_normalize(&x, 1e-6).unwrap(),
        1e-6,
    );

    let (c, h, w) = (8, 17, 20);
    let l = r.tensor([1, c, h, w]);
    let rt = r.tensor([1, c, h, w]);
    let (lg, rg) = (g.upload(&l).unwrap(), g.upload(&rt).unwrap());
    for (name, spec) in specs(&mut r, c, h, w).into_iter().step_by(2) {
        let got = g.match_features(&lg, &rg, &spec, true).unwrap();
        let want = cpu::match_features(&l, &rt, &spec, true).unwrap();
        let d =
            max_abs_diff(&got.volume.as_ref().unwrap().data, &want.volume.as_ref().unwrap().data);
        assert!(d <= 1e-5, "tiled {name}: volume max diff {d}");
        check_wta(&format!("tiled {name}"), &got);
    }
    // 9 feature-map ops + 9 volumes; each must have been split (8 KiB holds < 10 input rows).
    let bands = g.bands_run() - before;
    assert!(bands >= 3 * 18, "only {bands} bands for 18 ops: tiling did not happen");
}

/// Bad inputs give errors naming the input, not panics.
#[test]
fn bad_inputs_are_errors() {
    let Some(g) = gpu() else { return };
    let mut r = Rng(8);
    let x = g.upload(&r.tensor([1, 8, 6, 6])).unwrap();
    let c = r.conv(4, 4, 3, 1, true, false);
    let e = g.conv2d(&x, &c).unwrap_err().to_string();
    assert!(e.contains("conv.weight"), "{e}");
    assert!(
        g.max_pool(&x, &MaxPool::k2(3)).unwrap_err().to_string().contains("2x2, stride 1 or 2")
    );
    assert!(g.center_crop(&x, 7, 2).is_err());
    // Strides differing between the axes, or above the limit, are refused naming it.
    for stride in [[2, 1], [17, 17]] {
        let strided = Conv2d { stride, ..r.conv(8, 4, 3, 1, true, false) };
        let e = g.conv2d(&x, &strided).unwrap_err().to_string();
        assert!(e.contains("same stride (1..=16)"), "{e}");
    }
    let other = g.upload(&r.tensor([1, 8, 6, 5])).unwrap();
    for e in [g.add(&x, &other).unwrap_err(), g.mul(&x, &other).unwrap_err()] {
        assert!(e.to_string().contains("no broadcasting"), "{e}");
    }
    let e = g.avg_pool(&x, &AvgPool::square(7)).unwrap_err().to_string();
    assert!(e.contains("smaller than the window"), "{e}");
    let y = g.upload(&r.tensor([1, 8, 5, 6])).unwrap();
    assert!(
        g.match_features(
            &x,
            &y,
            &CostVolumeSpec {
                similarity: Similarity::Dot,
                range: DisparityRange::Global { min: 0, max: 3 },
                direction: Direction::LeftToRight
            },
            false
        )
        .is_err()
    );
}

/// Strided convolution on every generated kernel form (3x3 unrolled, generic, storage
/// weights) and on the default kernel for strides 2, 3 and 16, kernels 1, 3, 5 (pads 0..2),
/// dilation 2, odd input sizes (the last output column / row reads the bottom-right padding):
/// |gpu - cpu| <= 1e-4 (<= 200 products of values in [-1, 1]); and row-banded (8 KiB binding
/// limit: the input band of output rows [y0, y1) is rows [y0*s - p, (y1-1)*s - p + dil*(k-1)])
/// with the same tolerance, on a taller map; the banded runs must have been split.
#[test]
fn strided_conv_matches_cpu() {
    let Some(g) = gpu() else { return };
    let mut r = Rng(31);
    let x = r.tensor([1, 6, 19, 23]);
    let xg = g.upload(&x).unwrap();
    let strided = |r: &mut Rng, cout: usize, k: usize, dil: usize, pad: usize, s: usize| Conv2d {
        stride: [s, s],
        pads: [pad; 4],
        ..r.conv(6, cout, k, dil, false, true)
    };
    for (k, dil, pad, s, cout) in [
        (3, 1, 1, 2, 20),
        (3, 1, 0, 2, 8),
        (3, 2, 2, 2, 5),
        (1, 1, 0, 2, 16),
        (5, 1, 2, 3, 12),
        (3, 1, 1, 16, 4),
        (7, 2, 1, 2, 3),
    ] {
        let c = strided(&mut r, cout, k, dil, pad, s);
        let want = cpu::conv2d(&x, &c).unwrap();
        check(
            &format!("conv k{k} d{dil} p{pad} s{s}"),
            &g.download(&g.conv2d(&xg, &c).unwrap()).unwrap(),
            &want,
            1e-4,
        );
        for &(form, px, cov) in CONV_VARIANTS.iter().take(3) {
            if form == ConvWeights::Uniform3x3 && k != 3 {
                continue;
            }
            let (uniform_weights, unroll_3x3) =
                (form != ConvWeights::Storage, form == ConvWeights::Uniform3x3);
            let got = g
                .download(
                    &g.conv2d_with(&xg, &c, ConvKernel { px, cov, uniform_weights, unroll_3x3 })
                        .unwrap(),
                )
                .unwrap();
            check(&format!("conv {form:?} k{k} d{dil} p{pad} s{s}"), &got, &want, 1e-4);
        }
    }
    let Some(t) = tiny() else { return };
    let before = t.bands_run();
    let x = r.tensor([1, 8, 45, 21]);
    let xt = t.upload(&x).unwrap();
    let mut ops = 0;
    for (k, dil, pad, s) in [(3, 1, 1, 2), (3, 2, 2, 2), (5, 1, 2, 3), (1, 1, 0, 2), (3, 1, 0, 4)] {
        let c = Conv2d { stride: [s, s], pads: [pad; 4], ..r.conv(8, 12, k, dil, false, true) };
        check(
            &format!("tiled conv k{k} d{dil} p{pad} s{s}"),
            &t.download(&t.conv2d(&xt, &c).unwrap()).unwrap(),
            &cpu::conv2d(&x, &c).unwrap(),
            1e-4,
        );
        ops += 1;
    }
    let bands = t.bands_run() - before;
    assert!(bands >= 2 * ops, "only {bands} bands for {ops} strided convs: tiling did not happen");
}

/// Average pooling (2x2/2, 3x3/1, 3x2 window with strides 2x1, 4x4/4), softmax over channels,
/// ReLU, sigmoid, add and mul against the CPU reference on odd sizes (2x2/2 drops the last row and
/// column), untiled and tiled (8 KiB binding limit, every op split into bands): pooling and
/// add |diff| <= 1e-6 (sums of <= 16 values), ReLU and mul exact (one rounding of the same
/// product), softmax and sigmoid <= 1e-5
/// (`exp` of lavapipe vs Rust's); softmax on logits of +-80 stays finite and sums to 1.
#[test]
fn pool_softmax_pointwise_match_cpu() {
    let mut r = Rng(32);
    let x = r.tensor([1, 5, 41, 23]);
    let y = r.tensor([1, 5, 41, 23]);
    let z = Tensor::from_fn([1, 4, 41, 23], |_, c, _, _| {
        [80.0, -80.0, 79.5, 0.0][c] * r.next().signum()
    });
    for (tiled, g) in [(false, gpu()), (true, tiny())] {
        let Some(g) = g else { return };
        let before = g.bands_run();
        let (xg, yg, zg) = (g.upload(&x).unwrap(), g.upload(&y).unwrap(), g.upload(&z).unwrap());
        let dl = |t: GpuTensor| g.download(&t).unwrap();
        let pools = [
            AvgPool::square(2),
            AvgPool { kernel: [3, 3], stride: [1, 1] },
            AvgPool { kernel: [3, 2], stride: [2, 1] },
            AvgPool::square(4),
        ];
        for p in &pools {
            check(
                &format!("tiled={tiled} avgpool {p:?}"),
                &dl(g.avg_pool(&xg, p).unwrap()),
                &cpu::avg_pool(&x, p).unwrap(),
                1e-6,
            );
        }
        check(
            &format!("tiled={tiled} softmax"),
            &dl(g.softmax(&xg).unwrap()),
            &cpu::softmax(&x).unwrap(),
            1e-5,
        );
        let big = dl(g.softmax(&zg).unwrap());
        check(&format!("tiled={tiled} softmax +-80"), &big, &cpu::softmax(&z).unwrap(), 1e-5);
        let hw = 41 * 23;
        assert!(
            (0..hw)
                .all(|p| ((0..4).map(|c| big.data()[c * hw + p]).sum::<f32>() - 1.0).abs() <= 1e-5)
        );
        check(&format!("tiled={tiled} relu"), &dl(g.relu(&xg).unwrap()), &cpu::relu(&x), 0.0);
        check(
            &format!("tiled={tiled} sigmoid"),
            &dl(g.sigmoid(&zg).unwrap()),
            &cpu::sigmoid(&z),
            1e-5,
        );
        check(
            &format!("tiled={tiled} sigmoid"),
            &dl(g.sigmoid(&xg).unwrap()),
            &cpu::sigmoid(&x),
            1e-5,
        );
        check(
            &format!("tiled={tiled} add"),
            &dl(g.add(&xg, &yg).unwrap()),
            &cpu::add(&x, &y).unwrap(),
            1e-6,
        );
        check(
            &format!("tiled={tiled} mul"),
            &dl(g.mul(&xg, &yg).unwrap()),
            &cpu::mul(&x, &y).unwrap(),
            0.0,
        );
        let bands = g.bands_run() - before;
        if tiled {
            assert!(bands >= 2 * 12, "only {bands} bands for 12 ops: tiling did not happen");
        }
    }
}

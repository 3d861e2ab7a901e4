//! GPU kernels against the CPU reference (`uw_gpu::cpu`), each within a stated tolerance, on
//! small tensors (lavapipe is slow), plus tiling with a forced small binding limit.
//!
//! Skips (with a printed reason) only when no adapter exists at all; any other device error,
//! or a wrong kernel, fails.

use std::sync::OnceLock;

use uw_gpu::cost::wta_pixel;
use uw_gpu::*;

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f32 {
        // SplitMix64 -> uniform in [-1, 1).
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 40) as f32 / (1u64 << 23) as f32 - 1.0
    }
    fn tensor(&mut self, shape: [usize; 4]) -> Tensor {
        Tensor::from_fn(shape, |_, _, _, _| self.next())
    }
    fn conv(&mut self, cin: usize, cout: usize, k: usize, dil: usize, same: bool, relu: bool) -> Conv2d {
        let w = self.tensor([cout, cin, k, k]);
        let b = (0..cout).map(|_| self.next()).collect();
        if same { Conv2d::same(w, b, dil, relu) } else { Conv2d::valid(w, b, dil, relu) }
    }
}

fn gpu_with(limit: Option<u64>) -> Option<GpuContext> {
    match GpuContext::with_options(&GpuOptions { max_binding_bytes: limit }) {
        Ok(g) => Some(g),
        Err(GpuError::NoAdapter { details }) => {
            eprintln!("SKIP: no GPU adapter at all ({details}); install mesa-vulkan-drivers libvulkan1");
            None
        }
        Err(e) => panic!("an adapter exists but the device failed: {e}"),
    }
}

fn gpu() -> Option<&'static GpuContext> {
    static G: OnceLock<Option<GpuContext>> = OnceLock::new();
    G.get_or_init(|| gpu_with(None)).as_ref()
}

/// A context that tiles as if bindings were limited to 8 KiB.
fn tiny() -> Option<&'static GpuContext> {
    static G: OnceLock<Option<GpuContext>> = OnceLock::new();
    G.get_or_init(|| gpu_with(Some(8192))).as_ref()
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
    for (k, dil, same, relu, cout) in [(3, 1, true, true, 16), (3, 2, true, false, 12), (3, 1, false, false, 8), (3, 2, false, true, 5), (1, 1, true, true, 8), (1, 1, false, false, 20)] {
        let c = r.conv(16, cout, k, dil, same, relu);
        let want = cpu::conv2d(&x, &c).unwrap();
        check(&format!("conv k{k} d{dil} same={same} relu={relu} cout={cout}"), &run_conv(g, &x, &c), &want, 1e-4);
    }
}

/// Every register blocking the kernel accepts gives the same result (|diff| <= 1e-4).
#[test]
fn conv2d_blockings_agree() {
    let Some(g) = gpu() else { return };
    let mut r = Rng(2);
    let x = r.tensor([1, 8, 13, 21]);
    let c = r.conv(8, 12, 3, 1, true, true);
    let want = cpu::conv2d(&x, &c).unwrap();
    let xg = g.upload(&x).unwrap();
    for (px, cov) in [(1, 1), (2, 4), (4, 4), (8, 2), (4, 1)] {
        let got = g.download(&g.conv2d_blocked(&xg, &c, px, cov).unwrap()).unwrap();
        check(&format!("conv blocking px={px} cov={cov}"), &got, &want, 1e-4);
    }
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
        check(&format!("maxpool s{s}"), &dl(&g.maxpool2x2(&xg, s).unwrap()), &cpu::maxpool2x2(&x, s).unwrap(), 0.0);
    }
    check("crop", &dl(&g.center_crop(&xg, 10, 16).unwrap()), &cpu::center_crop(&x, 10, 16).unwrap(), 0.0);
    check("concat", &dl(&g.concat(&xg, &yg).unwrap()), &cpu::concat(&x, &y).unwrap(), 0.0);
    for f in [2, 3] {
        check(&format!("nearest x{f}"), &dl(&g.upsample(&xg, f, Upsample::Nearest).unwrap()), &cpu::upsample(&x, f, Upsample::Nearest).unwrap(), 0.0);
        check(&format!("bilinear x{f}"), &dl(&g.upsample(&xg, f, Upsample::Bilinear).unwrap()), &cpu::upsample(&x, f, Upsample::Bilinear).unwrap(), 1e-6);
    }
    check("l2norm", &dl(&g.l2_normalize(&xg, 1e-6).unwrap()), &cpu::l2_normalize(&x, 1e-6).unwrap(), 1e-6);
}

fn head(r: &mut Rng, c: usize, hidden: &[usize], output: HeadOutput) -> MlpHead {
    let mut dims = vec![2 * c];
    dims.extend_from_slice(hidden);
    dims.push(1);
    let layers = dims
        .windows(2)
        .map(|d| DenseLayer { out_dim: d[1], in_dim: d[0], weight: (0..d[0] * d[1]).map(|_| r.next() * 0.5).collect(), bias: (0..d[1]).map(|_| r.next()).collect() })
        .collect();
    MlpHead { layers, output }
}

/// GPU WTA equals the CPU WTA applied to the GPU's own volume (same inputs): |diff| <= 1e-5.
fn check_wta(name: &str, out: &MatchOutput) {
    let v = out.volume.as_ref().expect("volume kept");
    for p in 0..v.height * v.width {
        let (k, s) = wta_pixel(&v.data[p * v.num_disp..(p + 1) * v.num_disp]);
        let (gd, gs) = (out.disparity.data()[p], out.score.data()[p]);
        let want = k + v.dmin[p] as f32;
        assert!((gd.is_nan() && want.is_nan()) || (gd - want).abs() <= 1e-5, "{name}: pixel {p}: disparity {gd} vs {want}");
        assert!(gs == s || (gs - s).abs() <= 1e-5, "{name}: pixel {p}: score {gs} vs {s}");
    }
}

fn specs(r: &mut Rng, c: usize, h: usize, w: usize) -> Vec<(String, CostVolumeSpec)> {
    let per_pixel = DisparityRange::PerPixel {
        min: (0..h * w).map(|p| (p % 5) as i32 - 2).collect(),
        max: (0..h * w).map(|p| if p % 7 == 3 { -10 } else { (p % 5) as i32 + 2 + (p % 3) as i32 * 3 }).collect(),
    };
    let mut out = Vec::new();
    for dir in [Direction::LeftToRight, Direction::RightToLeft] {
        for (rn, range) in [("global", DisparityRange::Global { min: 0, max: 11 }), ("per-pixel", per_pixel.clone())] {
            for (sn, sim) in [
                ("dot", Similarity::Dot),
                ("mlp-sigmoid", Similarity::Mlp(head(r, c, &[16, 8], HeadOutput::Sigmoid))),
                ("mlp-linear-1layer", Similarity::Mlp(head(r, c, &[], HeadOutput::Linear))),
            ] {
                out.push((format!("{sn} {rn} {dir:?}"), CostVolumeSpec { similarity: sim, range: range.clone(), direction: dir, keep_volume: true }));
            }
        }
    }
    out
}

/// Cost volumes (dot and MLP head, both directions, global and per-pixel ranges, empty ranges,
/// out-of-image partners) match the CPU: finite entries within 1e-5, invalid entries exactly
/// -inf at the same places; WTA as in `check_wta`.
#[test]
fn cost_volume_matches_cpu() {
    let Some(g) = gpu() else { return };
    let mut r = Rng(5);
    let (c, h, w) = (8, 12, 20);
    let l = r.tensor([1, c, h, w]);
    let rt = r.tensor([1, c, h, w]);
    let (lg, rg) = (g.upload(&l).unwrap(), g.upload(&rt).unwrap());
    for (name, spec) in specs(&mut r, c, h, w) {
        let got = g.match_features(&lg, &rg, &spec).unwrap();
        let want = cpu::match_features(&l, &rt, &spec).unwrap();
        let (gv, wv) = (got.volume.as_ref().unwrap(), want.volume.as_ref().unwrap());
        assert_eq!((gv.num_disp, &gv.dmin), (wv.num_disp, &wv.dmin), "{name}: layout");
        let d = tensor::max_abs_diff(&gv.data, &wv.data);
        assert!(d <= 1e-5, "{name}: volume max diff {d}");
        check_wta(&name, &got);
    }
}

/// A right image that is the left shifted by 3 px (right(x) = left(x + 3)): dot-product WTA on
/// normalised features picks disparity 3 (the sub-pixel fit stays within 0.5 of it) with score
/// 1 (|1 - s| <= 1e-5, the cosine of identical vectors), wherever the partner is in the image.
#[test]
fn wta_recovers_a_known_shift() {
    let Some(g) = gpu() else { return };
    let mut r = Rng(6);
    let (c, h, w, shift) = (16, 6, 32, 3usize);
    let base = r.tensor([1, c, h, w + shift]);
    let left = cpu::l2_normalize(&Tensor::from_chw(c, h, w, |ch, y, x| base.at(ch, y, x)), 1e-6).unwrap();
    let right = cpu::l2_normalize(&Tensor::from_chw(c, h, w, |ch, y, x| base.at(ch, y, x + shift)), 1e-6).unwrap();
    let (lg, rg) = (g.upload(&left).unwrap(), g.upload(&right).unwrap());
    for dir in [Direction::LeftToRight, Direction::RightToLeft] {
        let spec = CostVolumeSpec { similarity: Similarity::Dot, range: DisparityRange::Global { min: 0, max: 7 }, direction: dir, keep_volume: false };
        let out = g.match_features(&lg, &rg, &spec).unwrap();
        assert!(out.volume.is_none());
        for y in 0..h {
            let xs: Vec<usize> = match dir {
                Direction::LeftToRight => (shift + 4..w).collect(),
                Direction::RightToLeft => (0..w - shift - 4).collect(),
            };
            for x in xs {
                let (d, sc) = (out.disparity.data()[y * w + x], out.score.data()[y * w + x]);
                assert!((d - shift as f32).abs() <= 0.5, "{dir:?} ({x},{y}): disparity {d}");
                assert!((sc - 1.0).abs() <= 1e-5, "{dir:?} ({x},{y}): score {sc}");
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
        check(&format!("tiled conv d{dil} same={same}"), &dl(&g.conv2d(&xg, &c).unwrap()), &cpu::conv2d(&x, &c).unwrap(), 1e-4);
    }
    for s in [1, 2] {
        check(&format!("tiled maxpool s{s}"), &dl(&g.maxpool2x2(&xg, s).unwrap()), &cpu::maxpool2x2(&x, s).unwrap(), 0.0);
    }
    check("tiled crop", &dl(&g.center_crop(&xg, 21, 20).unwrap()), &cpu::center_crop(&x, 21, 20).unwrap(), 0.0);
    check("tiled bilinear", &dl(&g.upsample(&xg, 2, Upsample::Bilinear).unwrap()), &cpu::upsample(&x, 2, Upsample::Bilinear).unwrap(), 1e-6);
    check("tiled nearest", &dl(&g.upsample(&xg, 3, Upsample::Nearest).unwrap()), &cpu::upsample(&x, 3, Upsample::Nearest).unwrap(), 0.0);
    check("tiled l2norm", &dl(&g.l2_normalize(&xg, 1e-6).unwrap()), &cpu::l2_normalize(&x, 1e-6).unwrap(), 1e-6);

    let (c, h, w) = (8, 17, 20);
    let l = r.tensor([1, c, h, w]);
    let rt = r.tensor([1, c, h, w]);
    let (lg, rg) = (g.upload(&l).unwrap(), g.upload(&rt).unwrap());
    for (name, spec) in specs(&mut r, c, h, w).into_iter().step_by(2) {
        let got = g.match_features(&lg, &rg, &spec).unwrap();
        let want = cpu::match_features(&l, &rt, &spec).unwrap();
        let d = tensor::max_abs_diff(&got.volume.as_ref().unwrap().data, &want.volume.as_ref().unwrap().data);
        assert!(d <= 1e-5, "tiled {name}: volume max diff {d}");
        check_wta(&format!("tiled {name}"), &got);
    }
    // 9 feature-map ops + 6 volumes; each must have been split (8 KiB holds < 10 input rows).
    let bands = g.bands_run() - before;
    assert!(bands >= 3 * 15, "only {bands} bands for 15 ops: tiling did not happen");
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
    assert!(g.maxpool2x2(&x, 3).is_err());
    assert!(g.center_crop(&x, 7, 2).is_err());
    let y = g.upload(&r.tensor([1, 8, 5, 6])).unwrap();
    assert!(g.match_features(&x, &y, &CostVolumeSpec { similarity: Similarity::Dot, range: DisparityRange::Global { min: 0, max: 3 }, direction: Direction::LeftToRight, keep_volume: false }).is_err());
}

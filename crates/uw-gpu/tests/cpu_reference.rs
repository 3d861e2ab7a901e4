//! The CPU reference against hand-computed values and textbook definitions (no device), so the
//! parity tests compare the GPU and ONNX Runtime against something known to be right.

mod common;

use common::Rng;
use uw_gpu::cost::{INVALID, wta_pixel};
use uw_gpu::ops::L2_EPS;
use uw_gpu::*;

fn t(c: usize, h: usize, w: usize, f: impl Fn(usize, usize, usize) -> f32) -> Tensor {
    Tensor::from_chw(c, h, w, f)
}

/// A 3x3 all-ones kernel with zero padding sums the 3x3 neighbourhood (exact for small ints);
/// with dilation 2 it sums the pixels two apart; valid padding shrinks by 2*dilation; a large
/// negative bias under ReLU gives zeros.
#[test]
fn conv_box_sums() {
    let x = t(1, 5, 6, |_, y, x| (y * 6 + x) as f32);
    let ones = Tensor::new([1, 1, 3, 3], vec![1.0; 9]).unwrap();
    let same = cpu::conv2d(&x, &Conv2d::same(ones.clone(), vec![0.5], 1, false)).unwrap();
    // Corner (0,0): 0 + 1 + 6 + 7 = 14 (+0.5 bias).
    assert_eq!(same.at(0, 0, 0), 14.5);
    // Interior (2,2): sum over rows 1..=3, cols 1..=3 = 9 * 14 = 126.
    assert_eq!(same.at(0, 2, 2), 126.5);
    let dil = cpu::conv2d(&x, &Conv2d::valid(ones.clone(), vec![0.0], 2, false)).unwrap();
    assert_eq!(dil.shape(), [1, 1, 1, 2]);
    // Rows 0,2,4 x cols 0,2,4 of y*6+x: 3*(0+2+4) + 3*6*(0+2+4) = 18 + 108 = 126.
    assert_eq!(dil.at(0, 0, 0), 126.0);
    let relu = cpu::conv2d(&x, &Conv2d::same(ones, vec![-1000.0], 1, true)).unwrap();
    assert!(relu.data().iter().all(|&v| v == 0.0));
}

/// The row-sliced conv equals the textbook loop over (o, i, ky, kx) with rectangular kernels,
/// strides, anisotropic dilation and asymmetric padding (|diff| <= 1e-5, sums of 12 products).
#[test]
fn conv_matches_direct_definition() {
    let mut r = Rng(3);
    let x = r.tensor([1, 2, 7, 9]);
    for (stride, dil, pads) in [
        ([1, 1], [1, 1], [1, 1, 1, 1]),
        ([2, 1], [1, 2], [0, 2, 1, 0]),
        ([1, 3], [2, 2], [2, 0, 2, 3]),
    ] {
        let c = Conv2d {
            weight: r.tensor([3, 2, 3, 2]),
            bias: vec![0.1, -0.2, 0.3],
            stride,
            dilation: dil,
            pads,
            relu: false,
        };
        let y = cpu::conv2d(&x, &c).unwrap();
        let [_, _, oh, ow] = y.shape();
        assert_eq!(
            [oh, ow],
            [
                (7 + pads[0] + pads[2] - (2 * dil[0] + 1)) / stride[0] + 1,
                (9 + pads[1] + pads[3] - (dil[1] + 1)) / stride[1] + 1
            ]
        );
        for o in 0..3 {
            for oy in 0..oh {
                for ox in 0..ow {
                    let mut s = c.bias[o];
                    for i in 0..2 {
                        for ky in 0..3 {
                            for kx in 0..2 {
                                let iy = (oy * stride[0] + ky * dil[0]) as isize - pads[0] as isize;
                                let ix = (ox * stride[1] + kx * dil[1]) as isize - pads[1] as isize;
                                if iy >= 0 && ix >= 0 && (iy as usize) < 7 && (ix as usize) < 9 {
                                    s += c.weight.data()[((o * 2 + i) * 3 + ky) * 2 + kx]
                                        * x.at(i, iy as usize, ix as usize);
                                }
                            }
                        }
                    }
                    let got = y.at(o, oy, ox);
                    assert!(
                        (got - s).abs() <= 1e-5,
                        "{stride:?} {dil:?} {pads:?} at {o},{oy},{ox}: {got} vs {s}"
                    );
                }
            }
        }
    }
}

/// Folding batch norm into the conv equals conv followed by batch norm (|diff| <= 1e-5); bad
/// lengths and a non-positive `var + eps` are errors, not NaNs or a division by zero.
#[test]
fn batch_norm_folding_is_exact() {
    let x = t(3, 6, 7, |c, y, x| ((c * 31 + y * 7 + x * 3) % 11) as f32 / 5.0 - 1.0);
    let w = Tensor::from_fn([4, 3, 3, 3], |o, i, y, x| {
        ((o * 5 + i * 3 + y * 2 + x) % 7) as f32 / 3.0 - 1.0
    });
    let conv = Conv2d::same(w, vec![0.1, -0.2, 0.3, 0.0], 1, false);
    let bn = BatchNorm {
        gamma: vec![1.5, 0.5, -1.0, 2.0],
        beta: vec![0.0, 1.0, -0.5, 0.25],
        mean: vec![0.1, 0.2, -0.3, 0.0],
        var: vec![1.0, 0.25, 4.0, 0.01],
        eps: 1e-5,
    };
    let plain = cpu::conv2d(&x, &conv).unwrap();
    let hw = plain.height() * plain.width();
    let mut want = plain.clone();
    for o in 0..4 {
        let s = bn.gamma[o] / (bn.var[o] + bn.eps).sqrt();
        for v in &mut want.data_mut()[o * hw..(o + 1) * hw] {
            *v = s * (*v - bn.mean[o]) + bn.beta[o];
        }
    }
    let folded = cpu::conv2d(&x, &fold_batch_norm(&conv, &bn).unwrap()).unwrap();
    assert!(folded.max_abs_diff(&want) <= 1e-5, "diff {}", folded.max_abs_diff(&want));
    assert!(fold_batch_norm(&conv, &BatchNorm { gamma: vec![1.0], ..bn.clone() }).is_err());
    let e = fold_batch_norm(&conv, &BatchNorm { var: vec![1.0, -1.0, 1.0, 1.0], ..bn })
        .unwrap_err()
        .to_string();
    assert!(e.contains("bn.var"), "{e}");
}

/// Nearest repeats; bilinear x2 with half-pixel centres gives 0.25/0.75 blends, clamped edges.
#[test]
fn upsampling_values() {
    let x = t(1, 1, 3, |_, _, x| [0.0, 4.0, 8.0][x]);
    let n = cpu::upsample(&x, 2, Upsample::Nearest).unwrap();
    assert_eq!(&n.data()[..6], &[0.0, 0.0, 4.0, 4.0, 8.0, 8.0]);
    let b = cpu::upsample(&x, 2, Upsample::Bilinear).unwrap();
    assert_eq!(&b.data()[..6], &[0.0, 1.0, 3.0, 5.0, 7.0, 8.0]);
    assert!(cpu::upsample(&x, 17, Upsample::Nearest).is_err());
}

/// Pooling (2x2 stride 1/2, and padded pooling where padding never wins), crops (centre and
/// ONNX-slice bounds), padding and L2 norm on hand-checked values (exact).
#[test]
fn pool_crop_pad_norm_values() {
    let x = t(1, 3, 4, |_, y, x| (y * 4 + x) as f32);
    assert_eq!(cpu::max_pool(&x, &MaxPool::k2(2)).unwrap().data(), &[5.0, 7.0]);
    assert_eq!(
        cpu::max_pool(&x, &MaxPool::k2(1)).unwrap().data(),
        &[5.0, 6.0, 7.0, 9.0, 10.0, 11.0]
    );
    // Padding top/left by 1 with a 2x2 window: output (y, x) is the max of rows y-1..y, cols x-1..x.
    let neg = t(1, 3, 4, |_, y, x| -((y * 4 + x) as f32));
    let padded =
        cpu::max_pool(&neg, &MaxPool { kernel: [2, 2], stride: [1, 1], pads: [1, 1, 0, 0] })
            .unwrap();
    assert_eq!(padded.shape(), [1, 1, 3, 4]);
    assert_eq!(padded.at(0, 0, 0), 0.0, "the only real pixel of the corner window is (0,0) = -0");
    assert_eq!(padded.at(0, 2, 3), -6.0, "max of -6, -7, -10, -11");
    assert_eq!(cpu::center_crop(&x, 1, 2).unwrap().data(), &[5.0, 6.0]);
    assert_eq!(cpu::slice_bounds(-3, -1, 4), (1, 3));
    assert_eq!(cpu::slice_bounds(2, i64::MAX, 4), (2, 4));
    assert_eq!(cpu::slice_bounds(i64::MIN, 1, 4), (0, 1));
    let p = cpu::pad(&t(1, 1, 2, |_, _, x| [1.0, 2.0][x]), [0, 1, 1, 1], PadMode::Edge).unwrap();
    assert_eq!(p.data(), &[1.0, 1.0, 2.0, 2.0, 1.0, 1.0, 2.0, 2.0]);
    let p = cpu::pad(&t(1, 1, 1, |_, _, _| 3.0), [1, 0, 0, 0], PadMode::Constant(-1.0)).unwrap();
    assert_eq!(p.data(), &[-1.0, 3.0]);
    let v = t(2, 1, 2, |c, _, x| [[3.0, 0.0], [4.0, 0.0]][c][x]);
    let n = cpu::l2_normalize(&v, L2_EPS).unwrap();
    assert_eq!(n.data(), &[0.6, 0.0, 0.8, 0.0], "unit norm; the zero vector stays zero");
}

/// The parabola through three samples of a convex quadratic finds its vertex exactly
/// (|err| <= 1e-5); invalid neighbours disable the fit; ties go to the smaller disparity; no
/// finite entry gives disparity +inf and cost +inf.
#[test]
fn wta_parabola() {
    let c: Vec<f32> = (0..6).map(|k| (k as f32 - 2.3).powi(2)).collect();
    let (d, _) = wta_pixel(&c);
    assert!((d - 2.3).abs() <= 1e-5, "{d}");
    assert_eq!(wta_pixel(&[INVALID, -1.0, -0.5]), (1.0, -1.0));
    assert_eq!(wta_pixel(&[0.0, 1.0, 0.0]).0, 0.0, "first minimum");
    assert_eq!(wta_pixel(&[INVALID, INVALID]), (f32::INFINITY, INVALID));
}

/// Cost volume layout: entry k of pixel p is disparity dmin[p] + k, its value minus the dot
/// product; partners outside the image and disparities above dmax are +inf (exact).
#[test]
fn cost_volume_layout_and_invalid_entries() {
    let (h, w) = (2, 8);
    let left = t(1, h, w, |_, _, x| x as f32);
    let right = t(1, h, w, |_, _, x| x as f32);
    let spec = CostVolumeSpec {
        similarity: Similarity::Dot,
        range: DisparityRange::PerPixel {
            min: vec![1; h * w],
            max: (0..h * w).map(|p| if p == 5 { 2 } else { 3 }).collect(),
        },
        direction: Direction::LeftToRight,
    };
    let out = cpu::match_features(&left, &right, &spec, true).unwrap();
    let v = out.volume.unwrap();
    assert_eq!((v.num_disp, v.direction), (3, Direction::LeftToRight));
    // Pixel x=5: d=1,2 -> -(5*4), -(5*3); d=3 is above its dmax.
    assert_eq!(v.pixel(5, 0), &[-20.0, -15.0, INVALID]);
    assert_eq!((v.at(5, 0, 1), v.at(5, 0, 0), v.at(5, 0, 9)), (-20.0, INVALID, INVALID));
    // Pixel x=1: d=1 -> right x=0 (-0), d=2,3 outside.
    assert_eq!(v.pixel(1, 0), &[0.0, INVALID, INVALID]);
    // Pixel x=0 has no partner at all.
    assert_eq!((out.wta.disparity[0], out.wta.cost[0]), (f32::INFINITY, INVALID));
    // Right-to-left: right pixel x meets left x + d.
    let rl = cpu::cost_volume(
        &left,
        &right,
        &CostVolumeSpec { direction: Direction::RightToLeft, ..spec },
    )
    .unwrap();
    assert_eq!(rl.pixel(5, 0), &[-30.0, -35.0, INVALID]);
    assert_eq!(rl.pixel(6, 0), &[-42.0, INVALID, INVALID]);
}

/// A right image that is the left shifted by 3 pixels gives WTA disparity 3 where the match
/// exists (dot of L2-normalised random features; exact), in both directions, and both volumes
/// hold the same pair costs: `cost_R(x, d) = cost_L(x + d, d)` (exact).
#[test]
fn dot_wta_recovers_shift() {
    let mut r = Rng(1);
    let base = r.tensor([1, 8, 4, 23]);
    // right(x) = left(x + 3): left pixel x is right pixel x - 3.
    let left =
        cpu::l2_normalize(&Tensor::from_chw(8, 4, 20, |c, y, x| base.at(c, y, x)), L2_EPS).unwrap();
    let right =
        cpu::l2_normalize(&Tensor::from_chw(8, 4, 20, |c, y, x| base.at(c, y, x + 3)), L2_EPS)
            .unwrap();
    let spec = CostVolumeSpec {
        similarity: Similarity::Dot,
        range: DisparityRange::zero_to(6),
        direction: Direction::LeftToRight,
    };
    let vl = cpu::cost_volume(&left, &right, &spec).unwrap();
    let vr = cpu::cost_volume(
        &left,
        &right,
        &CostVolumeSpec { direction: Direction::RightToLeft, ..spec },
    )
    .unwrap();
    let (wl, wr) = (vl.wta(), vr.wta());
    for y in 0..4 {
        for x in 3..20 {
            assert!(
                (wl.disparity[y * 20 + x] - 3.0).abs() <= 0.5,
                "left ({x},{y}): {}",
                wl.disparity[y * 20 + x]
            );
            assert!((wl.cost[y * 20 + x] + 1.0).abs() <= 1e-5, "cosine of identical vectors is 1");
        }
        for x in 0..17 {
            assert!((wr.disparity[y * 20 + x] - 3.0).abs() <= 0.5, "right ({x},{y})");
        }
    }
    assert_eq!(vr.at(7, 1, 2), vl.at(9, 1, 2));
    assert!(vl.at(4, 0, 5).is_infinite() && vl.at(5, 0, 5).is_finite());
    assert!(vr.at(15, 0, 5).is_infinite() && vr.at(14, 0, 5).is_finite());
}

/// The split first-layer head volume equals minus the unsplit head (`MlpHead::eval`) on every
/// valid pair, for a sigmoid and a 1-layer linear head, both directions (|diff| <= 1e-5); and
/// equals minus the head run as a network on `[left; right shifted by d]` (1e-5).
#[test]
fn mlp_volume_matches_unsplit_head() {
    let mut r = Rng(9);
    let (c, h, w) = (4, 3, 10);
    let (left, right) = (r.tensor([1, c, h, w]), r.tensor([1, c, h, w]));
    let mut sig = MlpHead::random(c, 6, 3, 9);
    sig.output = HeadOutput::Sigmoid;
    for head in [sig, MlpHead::random(c, 1, 1, 2)] {
        for dir in [Direction::LeftToRight, Direction::RightToLeft] {
            let spec = CostVolumeSpec {
                similarity: Similarity::Mlp(head.clone()),
                range: DisparityRange::Global { min: -1, max: 3 },
                direction: dir,
            };
            let v = cpu::cost_volume(&left, &right, &spec).unwrap();
            for y in 0..h {
                for x in 0..w {
                    for d in -1..=3i32 {
                        let (xl, xr) = if dir == Direction::LeftToRight {
                            (x as i32, x as i32 - d)
                        } else {
                            (x as i32 + d, x as i32)
                        };
                        let got = v.at(x, y, d);
                        if xl < 0 || xr < 0 || xl >= w as i32 || xr >= w as i32 {
                            assert_eq!(got, INVALID);
                            continue;
                        }
                        let lv: Vec<f32> = (0..c).map(|i| left.at(i, y, xl as usize)).collect();
                        let rv: Vec<f32> = (0..c).map(|i| right.at(i, y, xr as usize)).collect();
                        let want = -head.eval(&lv, &rv);
                        assert!(
                            (got - want).abs() <= 1e-5,
                            "{dir:?} ({x},{y}) d={d}: {got} vs {want}"
                        );
                    }
                }
            }
        }
    }
    // The linear head as a network on the concatenation.
    let head = MlpHead::random(c, 6, 3, 4);
    let net = head.to_network().unwrap();
    let v = cpu::cost_volume(
        &left,
        &right,
        &CostVolumeSpec {
            similarity: Similarity::Mlp(head),
            range: DisparityRange::zero_to(4),
            direction: Direction::LeftToRight,
        },
    )
    .unwrap();
    for d in 0..4usize {
        let shifted =
            Tensor::from_chw(c, h, w, |ch, y, x| if x >= d { right.at(ch, y, x - d) } else { 0.0 });
        let s = cpu::forward(&net, &cpu::concat(&[&left, &shifted]).unwrap()).unwrap();
        for y in 0..h {
            for x in d..w {
                assert!((v.at(x, y, d as i32) + s.at(0, y, x)).abs() <= 1e-5);
            }
        }
    }
}

/// The CPU backend runs a network and a cost volume through the one API
/// (`FeatureExtractor`), equal to the reference functions (exact: same code).
#[test]
fn cpu_backend_runs() {
    let net = Network::mc_cnn_fast(1, 8, 2, 3);
    let mut ex = FeatureExtractor::new(net.clone(), Backend::Cpu).unwrap();
    assert_eq!(ex.backend(), Backend::Cpu);
    let img = common::image(16, 12, 1);
    let f = ex.extract(&img).unwrap();
    assert_eq!(f, cpu::forward(&net, &img).unwrap());
    let spec = CostVolumeSpec {
        similarity: Similarity::Dot,
        range: DisparityRange::zero_to(4),
        direction: Direction::LeftToRight,
    };
    assert_eq!(ex.cost_volume(&f, &f, &spec).unwrap(), cpu::cost_volume(&f, &f, &spec).unwrap());
}

/// Backend names round-trip through `FromStr`; an unknown name is an error listing the four.
#[test]
fn backend_names() {
    for b in Backend::ALL {
        assert_eq!(b.name().parse::<Backend>().unwrap(), b);
        assert_eq!(b.to_string(), b.name());
    }
    let e = "gpu".parse::<Backend>().unwrap_err().to_string();
    assert!(e.contains("auto, wgpu, ort or cpu"), "{e}");
}

/// Ranges: the longest range sets the depth; too many disparities or absurd values are errors
/// naming the limit, never an overflow.
#[test]
fn disparity_range_limits() {
    assert_eq!(DisparityRange::Global { min: -2, max: 5 }.expand(1, 1).unwrap().2, 8);
    assert!(
        DisparityRange::Global { min: 0, max: 5000 }
            .expand(1, 1)
            .unwrap_err()
            .to_string()
            .contains("4096")
    );
    assert!(DisparityRange::Global { min: i32::MIN, max: i32::MAX }.expand(1, 1).is_err());
    assert!(DisparityRange::Global { min: 3, max: 2 }.expand(1, 1).is_err());
    let m = DisparityRange::from_mask(0, 3, &[true, false]);
    let (lo, hi, n) = m.expand(1, 2).unwrap();
    assert_eq!((lo, hi, n), (vec![0, 0], vec![3, -1], 4));
}

/// Softmax over channels: at every pixel the outputs equal `exp(x_c) / sum_k exp(x_k)`
/// computed directly in f64 (|diff| <= 1e-6) and sum to 1 (|1 - sum| <= 1e-6), also for logits
/// of +-80 (where a plain `exp` would overflow f32 without the max shift); hand value: logits
/// (0, ln 3) give (1/4, 3/4).
#[test]
fn softmax_values() {
    let mut r = Rng(21);
    let x = r.tensor([1, 5, 4, 6]);
    let big = Tensor::from_chw(3, 2, 3, |c, y, xx| [80.0, -80.0, 79.0][c] + (y + xx) as f32);
    for x in [&x, &big] {
        let s = cpu::softmax(x).unwrap();
        assert_eq!(s.shape(), x.shape());
        for y in 0..x.height() {
            for xx in 0..x.width() {
                let e: Vec<f64> = (0..x.channels()).map(|c| f64::from(x.at(c, y, xx))).collect();
                let m = e.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                let z: f64 = e.iter().map(|v| (v - m).exp()).sum();
                let sum: f32 = (0..x.channels()).map(|c| s.at(c, y, xx)).sum();
                assert!((sum - 1.0).abs() <= 1e-6, "sum {sum}");
                for (c, e) in e.iter().enumerate() {
                    let want = (e - m).exp() / z;
                    assert!((f64::from(s.at(c, y, xx)) - want).abs() <= 1e-6, "({c},{y},{xx})");
                }
            }
        }
    }
    let two = cpu::softmax(&t(2, 1, 1, |c, _, _| if c == 0 { 0.0 } else { 3f32.ln() })).unwrap();
    assert!((two.at(0, 0, 0) - 0.25).abs() < 1e-7 && (two.at(1, 0, 0) - 0.75).abs() < 1e-7);
}

/// Average pooling of the ramp `v = 10*y + x`: a 2x2 stride-2 window at (oy, ox) averages
/// rows 2oy..2oy+1, columns 2ox..2ox+1, i.e. `10*(2oy + 0.5) + 2ox + 0.5` (exact); an odd
/// 5x7 input drops the last row and column (floor); 3x3 stride 1 gives the centre value;
/// the second channel is scaled by -2. Zero, oversized kernels and strides and windows
/// larger than the input are errors naming the limit.
#[test]
fn avg_pool_of_a_ramp() {
    let x = t(2, 5, 7, |c, y, x| (10 * y + x) as f32 * if c == 0 { 1.0 } else { -2.0 });
    let p = cpu::avg_pool(&x, &AvgPool::square(2)).unwrap();
    assert_eq!(p.shape(), [1, 2, 2, 3]);
    for oy in 0..2 {
        for ox in 0..3 {
            let want = 10.0 * (2 * oy) as f32 + 5.0 + (2 * ox) as f32 + 0.5;
            assert_eq!(p.at(0, oy, ox), want);
            assert_eq!(p.at(1, oy, ox), -2.0 * want);
        }
    }
    let q = cpu::avg_pool(&x, &AvgPool { kernel: [3, 3], stride: [1, 1] }).unwrap();
    assert_eq!(q.shape(), [1, 2, 3, 5]);
    assert_eq!(q.at(0, 1, 2), x.at(0, 2, 3));
    for bad in [
        AvgPool { kernel: [0, 2], stride: [2, 2] },
        AvgPool { kernel: [2, 2], stride: [17, 1] },
        AvgPool { kernel: [32, 2], stride: [1, 1] },
    ] {
        let e = cpu::avg_pool(&x, &bad).unwrap_err().to_string();
        assert!(e.contains("1..=31") && e.contains("1..=16"), "{e}");
    }
    let e = cpu::avg_pool(&x, &AvgPool::square(6)).unwrap_err().to_string();
    assert!(e.contains("smaller than the window"), "{e}");
}

/// Add and Mul are element-wise (hand values) and refuse different shapes (no broadcasting);
/// sigmoid is `1 / (1 + e^-x)`: 0.5 at 0, `1/(1+e^-2)` at 2, 0 and 1 (not NaN) at -+200.
#[test]
fn add_mul_and_sigmoid_values() {
    let a = t(2, 2, 3, |c, y, x| (c * 100 + y * 10 + x) as f32);
    let b = t(2, 2, 3, |c, y, x| -((c + y + x) as f32) * 0.5);
    let s = cpu::add(&a, &b).unwrap();
    assert_eq!(s.at(1, 1, 2), 112.0 - 2.0);
    assert_eq!(s.at(0, 0, 0), 0.0);
    let m = cpu::mul(&a, &b).unwrap();
    assert_eq!(m.at(1, 1, 2), 112.0 * -2.0);
    assert_eq!(m.at(0, 1, 1), -11.0, "11 x -1");
    assert_eq!(m.at(0, 0, 0), 0.0);
    for e in [
        cpu::add(&a, &t(1, 2, 3, |_, _, _| 0.0)).unwrap_err().to_string(),
        cpu::mul(&a, &t(1, 2, 3, |_, _, _| 0.0)).unwrap_err().to_string(),
    ] {
        assert!(e.contains("no broadcasting"), "{e}");
    }
    let g = cpu::sigmoid(&t(1, 1, 4, |_, _, x| [0.0, 2.0, -200.0, 200.0][x]));
    assert_eq!(g.at(0, 0, 0), 0.5);
    assert!((g.at(0, 0, 1) - 1.0 / (1.0 + (-2f32).exp())).abs() < 1e-7);
    assert_eq!((g.at(0, 0, 2), g.at(0, 0, 3)), (0.0, 1.0));
}

/// A residual block through `cpu::forward`: `y = x + relu(conv(x))` as an `Add` node of the
/// network input and a node output equals the sum computed op by op (exact); a network whose
/// Add reads values of different channel counts is refused by `validate`.
#[test]
fn forward_residual_add() {
    let mut r = Rng(22);
    let x = r.tensor([1, 3, 6, 5]);
    let conv = r.conv(3, 3, 3, 1, true, true);
    let net = Network {
        name: "res".into(),
        input_channels: 3,
        nodes: vec![
            Node { layer: Layer::Conv(conv.clone()), inputs: vec![0] },
            Node { layer: Layer::Add, inputs: vec![0, 1] },
        ],
        output: 2,
        onnx: None,
    };
    let want = cpu::add(&x, &cpu::conv2d(&x, &conv).unwrap()).unwrap();
    assert_eq!(cpu::forward(&net, &x).unwrap().max_abs_diff(&want), 0.0);
    let mut bad = net.clone();
    if let Layer::Conv(c) = &mut bad.nodes[0].layer {
        *c = r.conv(3, 2, 1, 1, true, false);
    }
    let e = bad.validate().unwrap_err().to_string();
    assert!(e.contains("Add of 3 and 2 channels"), "{e}");
}

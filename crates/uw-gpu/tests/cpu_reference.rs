//! The CPU reference against hand-computed values (no device), so the parity tests compare the
//! GPU against something known to be right.

use uw_gpu::cost::{INVALID, wta_pixel};
use uw_gpu::*;

fn t(c: usize, h: usize, w: usize, f: impl Fn(usize, usize, usize) -> f32) -> Tensor {
    Tensor::from_chw(c, h, w, f)
}

/// A 3x3 all-ones kernel with zero padding sums the 3x3 neighbourhood (exact for small ints);
/// with dilation 2 it sums the pixels two apart; valid padding shrinks by 2*dilation.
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

/// Folding batch norm into the conv equals conv followed by batch norm (|diff| <= 1e-5).
#[test]
fn batch_norm_folding_is_exact() {
    let x = t(3, 6, 7, |c, y, x| ((c * 31 + y * 7 + x * 3) % 11) as f32 / 5.0 - 1.0);
    let w = Tensor::from_fn([4, 3, 3, 3], |o, i, y, x| ((o * 5 + i * 3 + y * 2 + x) % 7) as f32 / 3.0 - 1.0);
    let conv = Conv2d::same(w, vec![0.1, -0.2, 0.3, 0.0], 1, false);
    let bn = BatchNorm { gamma: vec![1.5, 0.5, -1.0, 2.0], beta: vec![0.0, 1.0, -0.5, 0.25], mean: vec![0.1, 0.2, -0.3, 0.0], var: vec![1.0, 0.25, 4.0, 0.01], eps: 1e-5 };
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
    let bad = BatchNorm { gamma: vec![1.0], ..bn };
    assert!(fold_batch_norm(&conv, &bad).is_err());
}

/// Nearest repeats; bilinear x2 with half-pixel centres gives 0.25/0.75 blends, clamped edges.
#[test]
fn upsampling_values() {
    let x = t(1, 1, 3, |_, _, x| [0.0, 4.0, 8.0][x]);
    let n = cpu::upsample(&x, 2, Upsample::Nearest).unwrap();
    assert_eq!(&n.data()[..6], &[0.0, 0.0, 4.0, 4.0, 8.0, 8.0]);
    let b = cpu::upsample(&x, 2, Upsample::Bilinear).unwrap();
    assert_eq!(&b.data()[..6], &[0.0, 1.0, 3.0, 5.0, 7.0, 8.0]);
}

/// Pooling, crop and L2 norm on hand-checked values.
#[test]
fn pool_crop_norm_values() {
    let x = t(1, 3, 4, |_, y, x| (y * 4 + x) as f32);
    assert_eq!(cpu::maxpool2x2(&x, 2).unwrap().data(), &[5.0, 7.0]);
    assert_eq!(cpu::maxpool2x2(&x, 1).unwrap().data(), &[5.0, 6.0, 7.0, 9.0, 10.0, 11.0]);
    assert_eq!(cpu::center_crop(&x, 1, 2).unwrap().data(), &[5.0, 6.0]);
    let v = t(2, 1, 1, |c, _, _| [3.0, 4.0][c]);
    assert_eq!(cpu::l2_normalize(&v, 1e-6).unwrap().data(), &[0.6, 0.8]);
}

/// The parabola through three samples of a concave quadratic finds its vertex exactly
/// (|err| <= 1e-5); invalid neighbours disable the fit; no valid entry gives NaN.
#[test]
fn wta_parabola() {
    let s: Vec<f32> = (0..6).map(|k| -(k as f32 - 2.3).powi(2)).collect();
    let (d, _) = wta_pixel(&s);
    assert!((d - 2.3).abs() <= 1e-5, "{d}");
    let (d, best) = wta_pixel(&[INVALID, 1.0, 0.5]);
    assert_eq!((d, best), (1.0, 1.0));
    assert!(wta_pixel(&[INVALID, INVALID]).0.is_nan());
}

/// Cost volume layout: entry k of pixel p is disparity dmin[p] + k; partners outside the image
/// and disparities above dmax are -inf; a shifted copy is found at its shift.
#[test]
fn cost_volume_layout_and_invalid_entries() {
    let (h, w) = (2, 8);
    let left = t(1, h, w, |_, _, x| x as f32);
    let right = t(1, h, w, |_, _, x| x as f32);
    let spec = CostVolumeSpec {
        similarity: Similarity::Dot,
        range: DisparityRange::PerPixel { min: vec![1; h * w], max: (0..h * w).map(|p| if p == 5 { 2 } else { 3 }).collect() },
        direction: Direction::LeftToRight,
        keep_volume: true,
    };
    let out = cpu::match_features(&left, &right, &spec).unwrap();
    let v = out.volume.unwrap();
    assert_eq!(v.num_disp, 3);
    // Pixel x=5: d=1,2 -> 5*4, 5*3; d=3 is above its dmax.
    assert_eq!(v.pixel(5, 0), &[20.0, 15.0, INVALID]);
    // Pixel x=1: d=1 -> right x=0 (0), d=2,3 outside.
    assert_eq!(v.pixel(1, 0), &[0.0, INVALID, INVALID]);
    // Pixel x=0 has no partner at all.
    assert!(out.disparity.data()[0].is_nan());
}

/// The CPU backend runs the whole API (the fallback when there is no adapter).
#[test]
fn cpu_backend_runs() {
    let b = Backend::cpu();
    let x = b.upload(&t(2, 4, 4, |c, y, x| (c + y + x) as f32)).unwrap();
    let w = Tensor::new([3, 2, 1, 1], vec![1.0; 6]).unwrap();
    let y = b.conv2d(&x, &Conv2d::same(w, vec![0.0; 3], 1, false)).unwrap();
    assert_eq!(y.shape(), [1, 3, 4, 4]);
    // All-ones 1x1 weights sum the channels: (0+1+1) + (1+1+1) = 5 at (1, 1).
    assert_eq!(b.download(&y).unwrap().at(2, 1, 1), 5.0);
}

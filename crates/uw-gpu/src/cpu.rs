//! CPU reference implementations of every kernel: the ground truth of the parity tests and the
//! fallback backend when no GPU adapter exists. Straightforward loops, written for clarity.

use crate::cost::{CostVolume, CostVolumeSpec, Direction, HeadOutput, INVALID, MatchOutput, MlpHead, Similarity, wta_pixel};
use crate::error::{Result, invalid};
use crate::ops::{Conv2d, Upsample, crop_offset, crop_output_shape, maxpool_output_shape};
use crate::tensor::Tensor;

/// 2-D convolution ([`Conv2d`] gives the equation).
pub fn conv2d(x: &Tensor, conv: &Conv2d) -> Result<Tensor> {
    x.check_feature_map("input")?;
    let os = conv.output_shape(x.shape())?;
    let (cin, h, w) = (x.channels(), x.height(), x.width());
    let (k, dil, pad) = (conv.kernel_size(), conv.dilation as isize, conv.pad as isize);
    let wt = conv.weight.data();
    let mut out = Tensor::zeros(os);
    let (oh, ow) = (os[2], os[3]);
    let od = out.data_mut();
    for o in 0..os[1] {
        let plane = &mut od[o * oh * ow..(o + 1) * oh * ow];
        plane.fill(conv.bias[o]);
        for i in 0..cin {
            for ky in 0..k {
                for kx in 0..k {
                    let wv = wt[((o * cin + i) * k + ky) * k + kx];
                    for y in 0..oh {
                        let iy = y as isize - pad + ky as isize * dil;
                        if iy < 0 || iy >= h as isize {
                            continue;
                        }
                        let row = &x.data()[(i * h + iy as usize) * w..][..w];
                        for xo in 0..ow {
                            let ix = xo as isize - pad + kx as isize * dil;
                            if ix >= 0 && ix < w as isize {
                                plane[y * ow + xo] += wv * row[ix as usize];
                            }
                        }
                    }
                }
            }
        }
        if conv.relu {
            plane.iter_mut().for_each(|v| *v = v.max(0.0));
        }
    }
    Ok(out)
}

/// 2x2 max pooling, stride 1 or 2.
pub fn maxpool2x2(x: &Tensor, stride: usize) -> Result<Tensor> {
    x.check_feature_map("input")?;
    let os = maxpool_output_shape(x.shape(), stride)?;
    Ok(Tensor::from_chw(os[1], os[2], os[3], |c, y, xo| {
        let (y0, x0) = (y * stride, xo * stride);
        x.at(c, y0, x0).max(x.at(c, y0, x0 + 1)).max(x.at(c, y0 + 1, x0)).max(x.at(c, y0 + 1, x0 + 1))
    }))
}

/// Centre crop to `h` x `w` (offset from [`crop_offset`]).
pub fn center_crop(x: &Tensor, h: usize, w: usize) -> Result<Tensor> {
    x.check_feature_map("input")?;
    let os = crop_output_shape(x.shape(), h, w)?;
    let (oy, ox) = crop_offset(x.shape(), h, w);
    Ok(Tensor::from_chw(os[1], h, w, |c, y, xx| x.at(c, y + oy, xx + ox)))
}

/// Concatenation along channels (`a` first).
pub fn concat(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    a.check_feature_map("a")?;
    b.check_feature_map("b")?;
    if a.height() != b.height() || a.width() != b.width() {
        return Err(invalid("b", format!("concat needs equal sizes: {:?} vs {:?}", a.shape(), b.shape())));
    }
    let mut data = a.data().to_vec();
    data.extend_from_slice(b.data());
    Tensor::new([1, a.channels() + b.channels(), a.height(), a.width()], data)
}

/// Source coordinate of output pixel `o` for bilinear upsampling by `f` (half-pixel centres),
/// as `(i0, i1, t)`: value = `(1-t) v[i0] + t v[i1]`.
pub fn bilinear_taps(o: usize, f: usize, n: usize) -> (usize, usize, f32) {
    let s = ((o as f32 + 0.5) / f as f32 - 0.5).max(0.0);
    let i0 = (s.floor() as usize).min(n - 1);
    let i1 = (i0 + 1).min(n - 1);
    (i0, i1, s - i0 as f32)
}

/// Upsampling by an integer `factor` (>= 1).
pub fn upsample(x: &Tensor, factor: usize, mode: Upsample) -> Result<Tensor> {
    x.check_feature_map("input")?;
    if factor == 0 || factor > 16 {
        return Err(invalid("factor", format!("upsampling factor must be 1..=16, got {factor}")));
    }
    let (h, w) = (x.height(), x.width());
    Ok(Tensor::from_chw(x.channels(), h * factor, w * factor, |c, y, xx| match mode {
        Upsample::Nearest => x.at(c, y / factor, xx / factor),
        Upsample::Bilinear => {
            let (y0, y1, ty) = bilinear_taps(y, factor, h);
            let (x0, x1, tx) = bilinear_taps(xx, factor, w);
            let top = x.at(c, y0, x0) * (1.0 - tx) + x.at(c, y0, x1) * tx;
            let bot = x.at(c, y1, x0) * (1.0 - tx) + x.at(c, y1, x1) * tx;
            top * (1.0 - ty) + bot * ty
        }
    }))
}

/// Per-pixel L2 normalisation over channels: `v / max(|v|, eps)`.
pub fn l2_normalize(x: &Tensor, eps: f32) -> Result<Tensor> {
    x.check_feature_map("input")?;
    let (c, hw) = (x.channels(), x.height() * x.width());
    let mut out = x.clone();
    for p in 0..hw {
        let n: f32 = (0..c).map(|i| x.data()[i * hw + p].powi(2)).sum::<f32>().sqrt().max(eps);
        for i in 0..c {
            out.data_mut()[i * hw + p] /= n;
        }
    }
    Ok(out)
}

pub(crate) fn check_pair(left: &Tensor, right: &Tensor) -> Result<()> {
    left.check_feature_map("left")?;
    right.check_feature_map("right")?;
    if left.shape() != right.shape() {
        return Err(invalid("right", format!("left and right features differ in shape: {:?} vs {:?}", left.shape(), right.shape())));
    }
    Ok(())
}

/// Evaluates the head on one pair `(l, r)` of `C`-vectors.
pub fn head_pair(head: &MlpHead, l: &[f32], r: &[f32]) -> f32 {
    let mut v: Vec<f32> = l.iter().chain(r).copied().collect();
    for (i, layer) in head.layers.iter().enumerate() {
        let last = i + 1 == head.layers.len();
        v = (0..layer.out_dim)
            .map(|o| {
                let z = layer.bias[o] + layer.weight[o * layer.in_dim..][..layer.in_dim].iter().zip(&v).map(|(a, b)| a * b).sum::<f32>();
                if last { z } else { z.max(0.0) }
            })
            .collect();
    }
    match head.output {
        HeadOutput::Sigmoid => 1.0 / (1.0 + (-v[0]).exp()),
        HeadOutput::Linear => v[0],
    }
}

/// Cost volume and winner-take-all ([`crate::cost`] documents the layout and invalid value).
pub fn match_features(left: &Tensor, right: &Tensor, spec: &CostVolumeSpec) -> Result<MatchOutput> {
    check_pair(left, right)?;
    let (c, h, w) = (left.channels(), left.height(), left.width());
    if let Similarity::Mlp(head) = &spec.similarity {
        head.validate(c)?;
    }
    let (dmin, dmax, nd) = spec.range.expand(h, w)?;
    let vec_at = |t: &Tensor, y: usize, x: usize| -> Vec<f32> { (0..c).map(|i| t.at(i, y, x)).collect() };
    let mut data = vec![INVALID; h * w * nd];
    let mut disp = Tensor::zeros([1, 1, h, w]);
    let mut score = Tensor::zeros([1, 1, h, w]);
    for y in 0..h {
        for x in 0..w {
            let p = y * w + x;
            let cell = &mut data[p * nd..(p + 1) * nd];
            for (k, e) in cell.iter_mut().enumerate() {
                let d = dmin[p] + k as i32;
                if d > dmax[p] {
                    break;
                }
                let (xl, xr) = match spec.direction {
                    Direction::LeftToRight => (x as i32, x as i32 - d),
                    Direction::RightToLeft => (x as i32 + d, x as i32),
                };
                if xl < 0 || xr < 0 || xl >= w as i32 || xr >= w as i32 {
                    continue;
                }
                let (lv, rv) = (vec_at(left, y, xl as usize), vec_at(right, y, xr as usize));
                *e = match &spec.similarity {
                    Similarity::Dot => lv.iter().zip(&rv).map(|(a, b)| a * b).sum(),
                    Similarity::Mlp(head) => head_pair(head, &lv, &rv),
                };
            }
            let (k, s) = wta_pixel(cell);
            disp.data_mut()[p] = k + dmin[p] as f32;
            score.data_mut()[p] = s;
        }
    }
    let volume = spec.keep_volume.then_some(CostVolume { height: h, width: w, num_disp: nd, dmin, data });
    Ok(MatchOutput { disparity: disp, score, volume })
}

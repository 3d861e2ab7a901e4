//! The CPU reference: every operation, the network forward pass and the cost volume, in plain
//! single-threaded loops. It is the ground truth of every parity test (GPU kernels, ONNX
//! Runtime) and the `cpu` backend; the `ort` backend uses its cost volume.
//!
//! All feature maps are batch-1 NCHW [`Tensor`]s; [`crate::ops`] defines each operation.

use crate::cost::{
    CostVolume, CostVolumeSpec, Direction, HeadOutput, INVALID, MatchOutput, Similarity,
};
use crate::error::{Result, invalid};
use crate::net::{Layer, Network};
use crate::ops::{
    AvgPool, Conv2d, L2_EPS, MaxPool, PadMode, Upsample, center_offset, crop_output_shape,
    upsample_output_shape,
};
use crate::tensor::Tensor;

/// 2-D convolution ([`Conv2d`] gives the equation): any kernel, strides, dilations, asymmetric
/// padding. Accumulates in `f32`, per output plane, input channel by channel.
pub fn conv2d(x: &Tensor, c: &Conv2d) -> Result<Tensor> {
    x.check_feature_map("input")?;
    let os = c.output_shape(x.shape())?;
    let [_, cin, h, w] = x.shape();
    let [_, cout, oh, ow] = os;
    let [kh, kw] = c.kernel();
    let [pt, pl, _, _] = c.pads;
    let (sy, sx, dy, dx) = (c.stride[0], c.stride[1], c.dilation[0], c.dilation[1]);
    let wt = c.weight.data();
    let mut y = Tensor::zeros(os);
    let yd = y.data_mut();
    for o in 0..cout {
        let out = &mut yd[o * oh * ow..(o + 1) * oh * ow];
        out.fill(c.bias[o]);
        for i in 0..cin {
            let inp = x.plane(i);
            for ky in 0..kh {
                for kx in 0..kw {
                    let wv = wt[((o * cin + i) * kh + ky) * kw + kx];
                    // Output columns whose input column `ox*sx + kx*dx - pl` lies inside the image.
                    let off_x = (kx * dx) as isize - pl as isize;
                    let x0 = if off_x >= 0 { 0 } else { ((-off_x) as usize).div_ceil(sx) };
                    let x_end = if (w as isize) <= off_x {
                        0
                    } else {
                        ((w as isize - off_x) as usize).div_ceil(sx).min(ow)
                    };
                    if x0 >= x_end {
                        continue;
                    }
                    for oy in 0..oh {
                        let iy = (oy * sy + ky * dy) as isize - pt as isize;
                        if iy < 0 || iy >= h as isize {
                            continue;
                        }
                        let row = &inp[iy as usize * w..(iy as usize + 1) * w];
                        let orow = &mut out[oy * ow..(oy + 1) * ow];
                        if sx == 1 {
                            let start = (x0 as isize + off_x) as usize;
                            for (o, &v) in
                                orow[x0..x_end].iter_mut().zip(&row[start..start + (x_end - x0)])
                            {
                                *o += wv * v;
                            }
                        } else {
                            for (ox, o) in orow.iter_mut().enumerate().take(x_end).skip(x0) {
                                *o += wv * row[(ox as isize * sx as isize + off_x) as usize];
                            }
                        }
                    }
                }
            }
        }
    }
    if c.relu {
        relu_in_place(&mut y);
    }
    Ok(y)
}

/// `max(0, x)`.
pub fn relu(x: &Tensor) -> Tensor {
    let mut y = x.clone();
    relu_in_place(&mut y);
    y
}

fn relu_in_place(x: &mut Tensor) {
    x.data_mut().iter_mut().for_each(|v| *v = v.max(0.0));
}

/// Max pooling ([`MaxPool`]); padded positions never win (they count as `-inf`).
pub fn max_pool(x: &Tensor, p: &MaxPool) -> Result<Tensor> {
    x.check_feature_map("input")?;
    let os = p.output_shape(x.shape())?;
    let [_, c, h, w] = x.shape();
    let [pt, pl, _, _] = p.pads;
    Ok(Tensor::from_chw(c, os[2], os[3], |ch, oy, ox| {
        let inp = x.plane(ch);
        let mut m = f32::NEG_INFINITY;
        for ky in 0..p.kernel[0] {
            let iy = (oy * p.stride[0] + ky) as isize - pt as isize;
            if iy < 0 || iy >= h as isize {
                continue;
            }
            for kx in 0..p.kernel[1] {
                let ix = (ox * p.stride[1] + kx) as isize - pl as isize;
                if ix >= 0 && ix < w as isize {
                    m = m.max(inp[iy as usize * w + ix as usize]);
                }
            }
        }
        m
    }))
}

/// Average pooling without padding ([`AvgPool`]): the mean of each full `kh x kw` window.
pub fn avg_pool(x: &Tensor, p: &AvgPool) -> Result<Tensor> {
    x.check_feature_map("input")?;
    let os = p.output_shape(x.shape())?;
    let w = x.width();
    let inv = 1.0 / (p.kernel[0] * p.kernel[1]) as f32;
    Ok(Tensor::from_chw(os[1], os[2], os[3], |ch, oy, ox| {
        let inp = x.plane(ch);
        let mut s = 0.0f32;
        for ky in 0..p.kernel[0] {
            let row = &inp[(oy * p.stride[0] + ky) * w..];
            s += row[ox * p.stride[1]..ox * p.stride[1] + p.kernel[1]].iter().sum::<f32>();
        }
        s * inv
    }))
}

/// Softmax over channels at each pixel: `exp(x[c] - m) / sum_k exp(x[k] - m)`, `m` the pixel's
/// maximum (so no `exp` overflows); every pixel's outputs are in `[0, 1]` and sum to 1.
pub fn softmax(x: &Tensor) -> Result<Tensor> {
    x.check_feature_map("input")?;
    let (c, hw) = (x.channels(), x.height() * x.width());
    let mut m = vec![f32::NEG_INFINITY; hw];
    for ch in 0..c {
        for (m, &v) in m.iter_mut().zip(x.plane(ch)) {
            *m = m.max(v);
        }
    }
    let mut out = x.clone();
    let mut sum = vec![0.0f32; hw];
    for plane in out.data_mut().chunks_exact_mut(hw) {
        for ((v, s), &m) in plane.iter_mut().zip(&mut sum).zip(&m) {
            *v = (*v - m).exp();
            *s += *v;
        }
    }
    for plane in out.data_mut().chunks_exact_mut(hw) {
        for (v, s) in plane.iter_mut().zip(&sum) {
            *v /= s;
        }
    }
    Ok(out)
}

/// `1 / (1 + exp(-x))`, element-wise.
pub fn sigmoid(x: &Tensor) -> Tensor {
    let mut y = x.clone();
    y.data_mut().iter_mut().for_each(|v| *v = 1.0 / (1.0 + (-*v).exp()));
    y
}

/// Element-wise `a + b`; the shapes must be equal (no broadcasting).
pub fn add(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    binary(a, b, ("add", "add input"), |x, y| x + y)
}

/// Element-wise `a * b`; the shapes must be equal (no broadcasting).
pub fn mul(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    binary(a, b, ("mul", "mul input"), |x, y| x * y)
}

/// `f(a, b)` element by element of two tensors of the same shape; `what` names the operation
/// and its input in errors.
fn binary(
    a: &Tensor,
    b: &Tensor,
    (what, input): (&str, &'static str),
    f: impl Fn(f32, f32) -> f32,
) -> Result<Tensor> {
    a.check_feature_map(input)?;
    if a.shape() != b.shape() {
        return Err(invalid(
            what,
            format!("inputs differ in shape: {:?} vs {:?} (no broadcasting)", a.shape(), b.shape()),
        ));
    }
    let mut y = a.clone();
    y.data_mut().iter_mut().zip(b.data()).for_each(|(v, &u)| *v = f(*v, u));
    Ok(y)
}

/// ONNX `Slice` bound resolution on one axis of length `len`: negative values count from the
/// end, out-of-range values are clamped; returns `[start, end)` with `end >= start`.
pub fn slice_bounds(start: i64, end: i64, len: usize) -> (usize, usize) {
    let len = len as i64;
    let clamp = |v: i64| if v < 0 { v.saturating_add(len).max(0) } else { v.min(len) } as usize;
    let (s, e) = (clamp(start), clamp(end));
    (s, e.max(s))
}

/// The window `[y0, y0+h) x [x0, x0+w)`.
pub fn crop(x: &Tensor, y0: usize, x0: usize, h: usize, w: usize) -> Result<Tensor> {
    x.check_feature_map("input")?;
    let os = crop_output_shape(x.shape(), y0, x0, h, w)?;
    Ok(Tensor::from_chw(os[1], h, w, |c, y, xx| x.at(c, y + y0, xx + x0)))
}

/// Centre crop to `h` x `w` (offset from [`center_offset`]).
pub fn center_crop(x: &Tensor, h: usize, w: usize) -> Result<Tensor> {
    let (oy, ox) = center_offset(x.shape(), h, w);
    crop(x, oy, ox, h, w)
}

/// Concatenation along channels, in order.
pub fn concat(xs: &[&Tensor]) -> Result<Tensor> {
    let Some(first) = xs.first() else { return Err(invalid("concat", "needs at least one input")) };
    let (h, w) = (first.height(), first.width());
    for x in xs {
        x.check_feature_map("concat input")?;
        if (x.height(), x.width()) != (h, w) {
            return Err(invalid(
                "concat",
                format!("inputs differ in size: {:?} vs {:?}", first.shape(), x.shape()),
            ));
        }
    }
    let mut data = Vec::with_capacity(xs.iter().map(|x| x.data().len()).sum());
    for x in xs {
        data.extend_from_slice(x.data());
    }
    Tensor::new([1, xs.iter().map(|x| x.channels()).sum(), h, w], data)
}

/// Spatial padding by `[top, left, bottom, right]` with a constant or the nearest edge pixel.
pub fn pad(x: &Tensor, pads: [usize; 4], mode: PadMode) -> Result<Tensor> {
    x.check_feature_map("input")?;
    let [t, l, b, r] = pads;
    let [_, c, h, w] = x.shape();
    Ok(Tensor::from_chw(c, h + t + b, w + l + r, |ch, ro, co| {
        let (ri, ci) = (ro as isize - t as isize, co as isize - l as isize);
        let inside = ri >= 0 && (ri as usize) < h && ci >= 0 && (ci as usize) < w;
        match (inside, mode) {
            (true, _) => x.at(ch, ri as usize, ci as usize),
            (false, PadMode::Constant(v)) => v,
            (false, PadMode::Edge) => {
                x.at(ch, ri.clamp(0, h as isize - 1) as usize, ci.clamp(0, w as isize - 1) as usize)
            }
        }
    }))
}

/// Source taps of output pixel `o` for bilinear upsampling by `f` (half-pixel centres), as
/// `(i0, i1, t)`: value = `(1-t) v[i0] + t v[i1]`.
pub fn bilinear_taps(o: usize, f: usize, n: usize) -> (usize, usize, f32) {
    let s = ((o as f32 + 0.5) / f as f32 - 0.5).max(0.0);
    let i0 = (s.floor() as usize).min(n - 1);
    let i1 = (i0 + 1).min(n - 1);
    (i0, i1, s - i0 as f32)
}

/// Upsampling by an integer `factor` (1..=16, [`Upsample`]).
pub fn upsample(x: &Tensor, factor: usize, mode: Upsample) -> Result<Tensor> {
    x.check_feature_map("input")?;
    let os = upsample_output_shape(x.shape(), factor)?;
    let (h, w) = (x.height(), x.width());
    Ok(Tensor::from_chw(os[1], os[2], os[3], |c, y, xx| match mode {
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

/// Per-pixel L2 normalisation over channels: `v / max(|v|, eps)` (the one rule of every
/// backend; networks use [`L2_EPS`]).
pub fn l2_normalize(x: &Tensor, eps: f32) -> Result<Tensor> {
    x.check_feature_map("input")?;
    let (c, hw) = (x.channels(), x.height() * x.width());
    let mut norm = vec![0.0f32; hw];
    for ch in 0..c {
        for (s, v) in norm.iter_mut().zip(x.plane(ch)) {
            *s += v * v;
        }
    }
    norm.iter_mut().for_each(|s| *s = 1.0 / s.sqrt().max(eps));
    let mut out = x.clone();
    for plane in out.data_mut().chunks_exact_mut(hw) {
        for (v, s) in plane.iter_mut().zip(&norm) {
            *v *= s;
        }
    }
    Ok(out)
}

/// Runs `net` on `input` (`[1, C, H, W]`) and returns its output value.
pub fn forward(net: &Network, input: &Tensor) -> Result<Tensor> {
    net.validate()?;
    input.check_feature_map("input")?;
    if input.channels() != net.input_channels {
        return Err(invalid(
            "input",
            format!(
                "network `{}` takes {} input channels, the image has {}",
                net.name,
                net.input_channels,
                input.channels()
            ),
        ));
    }
    // Free each value after its last use: the multi-scale net keeps only a few maps alive.
    let mut last_use = vec![0usize; net.num_values()];
    for (i, n) in net.nodes.iter().enumerate() {
        for &v in &n.inputs {
            last_use[v] = i + 1;
        }
    }
    last_use[net.output] = usize::MAX;
    let mut values: Vec<Option<Tensor>> = vec![None; net.num_values()];
    values[0] = Some(input.clone());
    for (i, n) in net.nodes.iter().enumerate() {
        let get = |v: usize| values[v].as_ref().expect("value computed before use");
        let x = get(n.inputs[0]);
        let y = match &n.layer {
            Layer::Conv(c) => conv2d(x, c)?,
            Layer::Relu => relu(x),
            Layer::MaxPool(p) => max_pool(x, p)?,
            Layer::Crop { starts, ends } => {
                let (y0, y1) = slice_bounds(starts[0], ends[0], x.height());
                let (x0, x1) = slice_bounds(starts[1], ends[1], x.width());
                crop(x, y0, x0, y1 - y0, x1 - x0)?
            }
            Layer::Upsample { factor, mode } => upsample(x, *factor, *mode)?,
            Layer::Concat => concat(&n.inputs.iter().map(|&v| get(v)).collect::<Vec<_>>())?,
            Layer::L2Normalize => l2_normalize(x, L2_EPS)?,
            Layer::Pad { pads, mode } => pad(x, *pads, *mode)?,
            Layer::AvgPool(p) => avg_pool(x, p)?,
            Layer::Softmax => softmax(x)?,
            Layer::Sigmoid => sigmoid(x),
            Layer::Add => add(x, get(n.inputs[1]))?,
            Layer::Mul => mul(x, get(n.inputs[1]))?,
        };
        values[i + 1] = Some(y);
        for &v in &n.inputs {
            if last_use[v] == i + 1 {
                values[v] = None;
            }
        }
    }
    Ok(values[net.output].take().expect("output computed"))
}

pub(crate) fn check_pair(left: &Tensor, right: &Tensor) -> Result<()> {
    left.check_feature_map("left")?;
    right.check_feature_map("right")?;
    if left.shape() != right.shape() {
        return Err(invalid(
            "right",
            format!(
                "left and right features differ in shape: {:?} vs {:?}",
                left.shape(),
                right.shape()
            ),
        ));
    }
    Ok(())
}

/// Pixel-major copy `[y][x][c]` of a feature map (so one pixel's vector is contiguous).
fn pixel_major(t: &Tensor) -> Vec<f32> {
    let (c, hw) = (t.channels(), t.height() * t.width());
    let mut out = vec![0.0f32; hw * c];
    for ch in 0..c {
        for (p, &v) in t.plane(ch).iter().enumerate() {
            out[p * c + ch] = v;
        }
    }
    out
}

/// Dot product with eight partial sums (lets the compiler vectorise it).
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f32 = ca.remainder().iter().zip(cb.remainder()).map(|(x, y)| x * y).sum();
    for (x, y) in ca.zip(cb) {
        for k in 0..8 {
            acc[k] += x[k] * y[k];
        }
    }
    acc.iter().sum::<f32>() + tail
}

/// The cost volume ([`crate::cost`] has the convention): costs `-similarity`, `[h][w][d]` from
/// each pixel's `dmin`, `+inf` where there is no match.
///
/// The MLP head runs with its first layer split per image (`W_l l + b` and `W_r r` once per
/// pixel, then the sum, ReLU and the remaining layers per entry), as on the GPU;
/// [`crate::MlpHead::eval`] is the unsplit definition the tests compare with.
pub fn cost_volume(left: &Tensor, right: &Tensor, spec: &CostVolumeSpec) -> Result<CostVolume> {
    check_pair(left, right)?;
    let (c, h, w) = (left.channels(), left.height(), left.width());
    let (dmin, dmax, nd) = spec.range.expand(h, w)?;
    // Per pixel: `dim` values of the left and right image, compared by `pair(l, r)`.
    let (lv, rv, dim) = match &spec.similarity {
        Similarity::Dot => (pixel_major(left), pixel_major(right), c),
        Similarity::Mlp(head) => {
            head.validate(c)?;
            let l0 = &head.layers[0];
            let hid = l0.out_dim;
            let project = |f: &Tensor, off: usize, with_bias: bool| {
                let fm = pixel_major(f);
                let mut p = vec![0.0f32; h * w * hid];
                for (px, out) in p.chunks_exact_mut(hid).enumerate() {
                    let v = &fm[px * c..(px + 1) * c];
                    for (o, e) in out.iter_mut().enumerate() {
                        *e = dot(&l0.weight[o * 2 * c + off..o * 2 * c + off + c], v)
                            + if with_bias { l0.bias[o] } else { 0.0 };
                    }
                }
                p
            };
            (project(left, 0, true), project(right, c, false), hid)
        }
    };
    let max_hidden = match &spec.similarity {
        Similarity::Mlp(head) => head.layers.iter().map(|l| l.out_dim).max().unwrap_or(1),
        Similarity::Dot => 1,
    };
    let (mut cur, mut next) = (vec![0.0f32; max_hidden], vec![0.0f32; max_hidden]);
    let mut data = vec![INVALID; h * w * nd];
    for y in 0..h {
        for x in 0..w {
            let p = y * w + x;
            let cell = &mut data[p * nd..(p + 1) * nd];
            for (k, e) in cell.iter_mut().enumerate() {
                let d = i64::from(dmin[p]) + k as i64;
                if d > i64::from(dmax[p]) {
                    break;
                }
                let (xl, xr) = match spec.direction {
                    Direction::LeftToRight => (x as i64, x as i64 - d),
                    Direction::RightToLeft => (x as i64 + d, x as i64),
                };
                if xl < 0 || xr < 0 || xl >= w as i64 || xr >= w as i64 {
                    continue;
                }
                let a = &lv[(y * w + xl as usize) * dim..][..dim];
                let b = &rv[(y * w + xr as usize) * dim..][..dim];
                let s = match &spec.similarity {
                    Similarity::Dot => dot(a, b),
                    Similarity::Mlp(head) => {
                        for ((o, &u), &v) in cur.iter_mut().zip(a).zip(b) {
                            *o = u + v;
                        }
                        let mut width = dim;
                        for l in &head.layers[1..] {
                            cur[..width].iter_mut().for_each(|v| *v = v.max(0.0));
                            for (o, e) in next[..l.out_dim].iter_mut().enumerate() {
                                *e = l.bias[o]
                                    + dot(
                                        &l.weight[o * l.in_dim..(o + 1) * l.in_dim],
                                        &cur[..width],
                                    );
                            }
                            width = l.out_dim;
                            std::mem::swap(&mut cur, &mut next);
                        }
                        match head.output {
                            HeadOutput::Sigmoid => 1.0 / (1.0 + (-cur[0]).exp()),
                            HeadOutput::Linear => cur[0],
                        }
                    }
                };
                *e = -s;
            }
        }
    }
    Ok(CostVolume { direction: spec.direction, height: h, width: w, num_disp: nd, dmin, data })
}

/// [`cost_volume`] and its winner-take-all ([`CostVolume::wta`]); the volume is kept when
/// `keep_volume`.
pub fn match_features(
    left: &Tensor,
    right: &Tensor,
    spec: &CostVolumeSpec,
    keep_volume: bool,
) -> Result<MatchOutput> {
    let v = cost_volume(left, right, spec)?;
    Ok(MatchOutput { wta: v.wta(), volume: keep_volume.then_some(v) })
}

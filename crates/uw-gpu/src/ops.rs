//! Descriptions of the operations (backend independent) and their output shapes. The CPU
//! reference ([`crate::cpu`]) implements every one in general; the GPU kernels implement the
//! forms the matchers use and refuse others with an error naming the limit.
//!
//! All feature maps are batch-1 NCHW `f32` [`Tensor`]s.

use crate::error::{Result, invalid};
use crate::tensor::Tensor;

/// A 2-D convolution (group 1) with zero padding and an optional fused ReLU:
///
/// `out[o,y,x] = act(b[o] + sum_{i,ky,kx} W[o,i,ky,kx] * in[i, y*sy - pt + ky*dy, x*sx - pl + kx*dx])`
///
/// with `in` = 0 outside the image. Output rows `(H + pt + pb - dy*(kh-1) - 1) / sy + 1`, columns
/// likewise. [`Conv2d::same`] keeps the size for odd kernels, [`Conv2d::valid`] pads nothing.
/// GPU kernel: square kernel up to 7x7, the same stride (1..=16) on both axes, equal dilation
/// and equal padding on all sides, `dilation*(k-1) <= 12`.
#[derive(Clone, Debug, PartialEq)]
pub struct Conv2d {
    /// Weights `[out, in, kh, kw]` (ONNX / PyTorch order).
    pub weight: Tensor,
    /// Bias, one per output channel.
    pub bias: Vec<f32>,
    /// Stride (rows, columns).
    pub stride: [usize; 2],
    /// Dilation (rows, columns).
    pub dilation: [usize; 2],
    /// Zero padding: top, left, bottom, right (ONNX order `[y_begin, x_begin, y_end, x_end]`).
    pub pads: [usize; 4],
    /// Apply ReLU after the bias.
    pub relu: bool,
}

impl Conv2d {
    /// Stride-1 convolution keeping the image size (`pad = dilation*(k-1)/2` on every side, odd
    /// square `k`).
    pub fn same(weight: Tensor, bias: Vec<f32>, dilation: usize, relu: bool) -> Self {
        let pad = dilation * (weight.shape()[2].saturating_sub(1)) / 2;
        Self { weight, bias, stride: [1, 1], dilation: [dilation; 2], pads: [pad; 4], relu }
    }
    /// Stride-1 convolution without padding ("valid").
    pub fn valid(weight: Tensor, bias: Vec<f32>, dilation: usize, relu: bool) -> Self {
        Self { weight, bias, stride: [1, 1], dilation: [dilation; 2], pads: [0; 4], relu }
    }
    /// Kernel size `[kh, kw]`.
    pub fn kernel(&self) -> [usize; 2] {
        let s = self.weight.shape();
        [s[2], s[3]]
    }
    /// Input channels.
    pub fn in_channels(&self) -> usize {
        self.weight.shape()[1]
    }
    /// Output channels.
    pub fn out_channels(&self) -> usize {
        self.weight.shape()[0]
    }

    /// Checks the parameters against an input of `shape`; returns the output shape.
    pub fn output_shape(&self, shape: [usize; 4]) -> Result<[usize; 4]> {
        let ws = self.weight.shape();
        if ws.contains(&0) {
            return Err(invalid("conv.weight", format!("shape {ws:?} has an empty dimension")));
        }
        if self.stride.contains(&0) || self.dilation.contains(&0) {
            return Err(invalid(
                "conv",
                format!("stride {:?} and dilation {:?} must be >= 1", self.stride, self.dilation),
            ));
        }
        if ws[1] != shape[1] {
            return Err(invalid(
                "conv.weight",
                format!("expects {} input channels, input has {}", ws[1], shape[1]),
            ));
        }
        if self.bias.len() != ws[0] {
            return Err(invalid(
                "conv.bias",
                format!("needs {} values, has {}", ws[0], self.bias.len()),
            ));
        }
        let [pt, pl, pb, pr] = self.pads;
        let oh =
            window_output(shape[2], pt, pb, ws[2], self.stride[0], self.dilation[0], "conv rows")?;
        let ow = window_output(
            shape[3],
            pl,
            pr,
            ws[3],
            self.stride[1],
            self.dilation[1],
            "conv columns",
        )?;
        Ok([1, ws[0], oh, ow])
    }

    /// Number of floating-point operations (multiply and add counted separately) on `shape`
    /// (0 if the shape does not fit).
    pub fn flops(&self, shape: [usize; 4]) -> f64 {
        let o = self.output_shape(shape).unwrap_or([0; 4]);
        let [kh, kw] = self.kernel();
        2.0 * (o[1] * o[2] * o[3]) as f64 * (self.in_channels() * kh * kw) as f64
    }
}

/// Output length of a sliding window: `(len + p0 + p1 - (dil*(k-1) + 1)) / stride + 1`, with
/// checked arithmetic (an error, never an overflow, for absurd parameters).
pub(crate) fn window_output(
    len: usize,
    p0: usize,
    p1: usize,
    k: usize,
    stride: usize,
    dil: usize,
    what: &str,
) -> Result<usize> {
    let span = k.checked_sub(1).and_then(|k1| dil.checked_mul(k1)).and_then(|s| s.checked_add(1));
    let padded = len.checked_add(p0).and_then(|v| v.checked_add(p1));
    match (span, padded) {
        (Some(span), Some(padded)) if padded >= span && stride > 0 => {
            Ok((padded - span) / stride + 1)
        }
        _ => Err(invalid(
            what,
            format!(
                "input of {len} (+{p0}+{p1} padding) is smaller than the window ({k} taps, dilation {dil}) or the stride is 0"
            ),
        )),
    }
}

/// Batch-norm parameters of one layer (`y = gamma * (x - mean) / sqrt(var + eps) + beta`).
#[derive(Clone, Debug, PartialEq)]
pub struct BatchNorm {
    /// Scale `gamma`, per channel.
    pub gamma: Vec<f32>,
    /// Shift `beta`, per channel.
    pub beta: Vec<f32>,
    /// Running mean, per channel.
    pub mean: Vec<f32>,
    /// Running variance, per channel.
    pub var: Vec<f32>,
    /// Epsilon (ONNX default 1e-5).
    pub eps: f32,
}

/// Folds a batch norm that follows `conv` into its weights and bias (inference only):
/// with `s = gamma / sqrt(var + eps)`, `W'[o] = s[o] * W[o]` and `b'[o] = s[o] * (b[o] - mean[o]) + beta[o]`.
/// A ReLU on `conv` stays after the folded bias. Errors (never divides by zero) when the
/// parameter lengths differ from the conv's output channels or `var + eps` is not positive.
pub fn fold_batch_norm(conv: &Conv2d, bn: &BatchNorm) -> Result<Conv2d> {
    let o = conv.out_channels();
    if o == 0 {
        return Err(invalid(
            "conv.weight",
            "a conv with zero output channels cannot take a batch norm",
        ));
    }
    for (name, v) in
        [("bn.gamma", &bn.gamma), ("bn.beta", &bn.beta), ("bn.mean", &bn.mean), ("bn.var", &bn.var)]
    {
        if v.len() != o {
            return Err(invalid(
                name,
                format!("needs {o} values (conv output channels), has {}", v.len()),
            ));
        }
    }
    let not_positive = |v: f32| {
        let s = v + bn.eps;
        s.is_nan() || s <= 0.0
    };
    if let Some((i, v)) = bn.var.iter().enumerate().find(|(_, v)| not_positive(**v)) {
        return Err(invalid(
            "bn.var",
            format!("var[{i}] + eps = {v} + {} is not positive", bn.eps),
        ));
    }
    let mut out = conv.clone();
    let per_o = conv.weight.data().len() / o;
    for oc in 0..o {
        let s = bn.gamma[oc] / (bn.var[oc] + bn.eps).sqrt();
        for v in &mut out.weight.data_mut()[oc * per_o..(oc + 1) * per_o] {
            *v *= s;
        }
        out.bias[oc] = s * (conv.bias[oc] - bn.mean[oc]) + bn.beta[oc];
    }
    Ok(out)
}

/// Max pooling; padded positions count as `-inf` (never win).
/// GPU kernel: 2x2, stride 1 or 2 on both axes, no padding.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MaxPool {
    /// Window (rows, columns).
    pub kernel: [usize; 2],
    /// Stride (rows, columns).
    pub stride: [usize; 2],
    /// Padding: top, left, bottom, right.
    pub pads: [usize; 4],
}

impl MaxPool {
    /// 2x2 window, stride `s` on both axes, no padding.
    pub fn k2(s: usize) -> Self {
        Self { kernel: [2, 2], stride: [s, s], pads: [0; 4] }
    }

    /// Output shape on an input of `shape`.
    pub fn output_shape(&self, shape: [usize; 4]) -> Result<[usize; 4]> {
        if self.kernel.contains(&0) || self.stride.contains(&0) {
            return Err(invalid(
                "pool",
                format!("kernel {:?} and stride {:?} must be >= 1", self.kernel, self.stride),
            ));
        }
        if self.pads[0] >= self.kernel[0]
            || self.pads[2] >= self.kernel[0]
            || self.pads[1] >= self.kernel[1]
            || self.pads[3] >= self.kernel[1]
        {
            return Err(invalid(
                "pool.pads",
                format!("pads {:?} must be smaller than the window {:?}", self.pads, self.kernel),
            ));
        }
        let [pt, pl, pb, pr] = self.pads;
        let oh = window_output(shape[2], pt, pb, self.kernel[0], self.stride[0], 1, "pool rows")?;
        let ow =
            window_output(shape[3], pl, pr, self.kernel[1], self.stride[1], 1, "pool columns")?;
        Ok([1, shape[1], oh, ow])
    }
}

/// Average pooling without padding (ONNX `AveragePool` with zero `pads` and `ceil_mode = 0`,
/// PyTorch `F.avg_pool2d(x, k, s)`):
///
/// `out[c,y,x] = (1 / (kh*kw)) * sum_{ky<kh, kx<kw} in[c, y*sy + ky, x*sx + kx]`
///
/// Output rows `(H - kh) / sy + 1` (floor: trailing rows that do not fill a window are dropped),
/// columns likewise. Every window lies inside the image, so `count_include_pad` does not matter.
/// GPU kernel: any kernel up to [`crate::onnx::limits::MAX_KERNEL`] and stride up to
/// [`crate::onnx::limits::MAX_STRIDE`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AvgPool {
    /// Window (rows, columns).
    pub kernel: [usize; 2],
    /// Stride (rows, columns).
    pub stride: [usize; 2],
}

impl AvgPool {
    /// `k x k` window, stride `k` (`F.avg_pool2d(x, k)`).
    pub fn square(k: usize) -> Self {
        Self { kernel: [k, k], stride: [k, k] }
    }

    /// Output shape on an input of `shape`; an error (naming the limit) for a zero or oversized
    /// kernel or stride, or an input smaller than the window.
    pub fn output_shape(&self, shape: [usize; 4]) -> Result<[usize; 4]> {
        let (kmax, smax) = (crate::onnx::limits::MAX_KERNEL, crate::onnx::limits::MAX_STRIDE);
        if self.kernel.iter().any(|k| !(1..=kmax).contains(k))
            || self.stride.iter().any(|s| !(1..=smax).contains(s))
        {
            return Err(invalid(
                "avgpool",
                format!(
                    "kernel {:?} must be 1..={kmax} and stride {:?} 1..={smax} on each axis",
                    self.kernel, self.stride
                ),
            ));
        }
        let oh = window_output(shape[2], 0, 0, self.kernel[0], self.stride[0], 1, "avgpool rows")?;
        let ow =
            window_output(shape[3], 0, 0, self.kernel[1], self.stride[1], 1, "avgpool columns")?;
        Ok([1, shape[1], oh, ow])
    }
}

/// Upsampling mode (integer factor, ONNX `Resize` semantics with `half_pixel` coordinates for
/// bilinear: source `(x + 0.5)/f - 0.5`, clamped at the border; nearest: source `floor(x / f)`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Upsample {
    /// Nearest neighbour.
    Nearest,
    /// Bilinear, half-pixel centres (`align_corners = false`).
    Bilinear,
}

/// Largest integer upsampling factor (kernels and ONNX import).
pub const MAX_UPSAMPLE: usize = 16;

/// Output shape of upsampling `shape` by `factor` (1..=[`MAX_UPSAMPLE`]).
pub fn upsample_output_shape(shape: [usize; 4], factor: usize) -> Result<[usize; 4]> {
    if factor == 0 || factor > MAX_UPSAMPLE {
        return Err(invalid(
            "factor",
            format!("upsampling factor must be 1..={MAX_UPSAMPLE}, got {factor}"),
        ));
    }
    Ok([1, shape[1], shape[2] * factor, shape[3] * factor])
}

/// Fill of padded pixels ([`crate::cpu::pad`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PadMode {
    /// A constant value.
    Constant(f32),
    /// The nearest edge pixel (ONNX `edge`, PyTorch `replicate`).
    Edge,
}

/// Checks a crop window `[y0, y0+h) x [x0, x0+w)` against `shape`.
pub fn crop_output_shape(
    shape: [usize; 4],
    y0: usize,
    x0: usize,
    h: usize,
    w: usize,
) -> Result<[usize; 4]> {
    if h == 0 || w == 0 || y0.saturating_add(h) > shape[2] || x0.saturating_add(w) > shape[3] {
        return Err(invalid(
            "crop",
            format!("{w}x{h} at ({x0}, {y0}) does not fit in the {}x{} input", shape[3], shape[2]),
        ));
    }
    Ok([1, shape[1], h, w])
}

/// Offset (rows, cols) of a centre crop to `h` x `w`: `((H - h)/2, (W - w)/2)` (floor).
pub fn center_offset(shape: [usize; 4], h: usize, w: usize) -> (usize, usize) {
    (shape[2].saturating_sub(h) / 2, shape[3].saturating_sub(w) / 2)
}

/// Per-pixel L2 normalisation rule of every backend: `v / max(|v|_2, eps)` over channels.
/// Networks use [`L2_EPS`] (PyTorch `F.normalize`'s default); a zero vector stays zero.
pub const L2_EPS: f32 = 1e-12;

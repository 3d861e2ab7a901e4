//! Descriptions of the operations (backend independent) and their output shapes.
//!
//! All feature maps are batch-1 NCHW `f32` [`Tensor`]s.

use crate::error::{Result, invalid};
use crate::tensor::Tensor;

/// A square 2-D convolution, stride 1, symmetric zero padding, optional fused ReLU:
///
/// `out[o,y,x] = act(b[o] + sum_{i,ky,kx} W[o,i,ky,kx] * in[i, y - pad + ky*dil, x - pad + kx*dil])`
///
/// with `in` = 0 outside the image. Output size `H + 2*pad - dil*(k-1)` by the same in `x`.
/// `pad = dil*(k-1)/2` keeps the size ("same"), `pad = 0` is "valid".
#[derive(Clone, Debug, PartialEq)]
pub struct Conv2d {
    /// Weights `[out, in, k, k]` (ONNX / PyTorch order).
    pub weight: Tensor,
    /// Bias, one per output channel.
    pub bias: Vec<f32>,
    /// Dilation (1 or 2 in our networks; any value >= 1 works).
    pub dilation: usize,
    /// Zero padding on each side, in pixels.
    pub pad: usize,
    /// Apply ReLU after the bias.
    pub relu: bool,
}

impl Conv2d {
    /// Convolution keeping the image size (`pad = dilation*(k-1)/2`, odd `k`).
    pub fn same(weight: Tensor, bias: Vec<f32>, dilation: usize, relu: bool) -> Self {
        let pad = dilation * (weight.shape()[2].saturating_sub(1)) / 2;
        Self { weight, bias, dilation, pad, relu }
    }
    /// Convolution without padding ("valid").
    pub fn valid(weight: Tensor, bias: Vec<f32>, dilation: usize, relu: bool) -> Self {
        Self { weight, bias, dilation, pad: 0, relu }
    }
    /// Kernel size `k`.
    pub fn kernel_size(&self) -> usize {
        self.weight.shape()[2]
    }
    /// Input channels.
    pub fn in_channels(&self) -> usize {
        self.weight.shape()[1]
    }
    /// Output channels.
    pub fn out_channels(&self) -> usize {
        self.weight.shape()[0]
    }
    /// Rows (and columns) of input each output row needs on either side: the halo of a tile.
    pub fn halo(&self) -> usize {
        self.dilation * (self.kernel_size() - 1)
    }

    /// Checks the parameters against an input of `shape`; returns the output shape.
    pub fn output_shape(&self, shape: [usize; 4]) -> Result<[usize; 4]> {
        let ws = self.weight.shape();
        if ws[2] != ws[3] || ws[2] == 0 {
            return Err(invalid("conv.weight", format!("kernel must be square and non-empty, got {ws:?}")));
        }
        if ws[2] > 7 || self.dilation == 0 || self.dilation > 8 {
            return Err(invalid(
                "conv",
                format!("kernel size {} / dilation {} unsupported (k <= 7, 1 <= dilation <= 8)", ws[2], self.dilation),
            ));
        }
        if ws[1] != shape[1] {
            return Err(invalid("conv.weight", format!("expects {} input channels, input has {}", ws[1], shape[1])));
        }
        if self.bias.len() != ws[0] {
            return Err(invalid("conv.bias", format!("needs {} values, has {}", ws[0], self.bias.len())));
        }
        let eff = self.halo();
        let (h, w) = (shape[2] + 2 * self.pad, shape[3] + 2 * self.pad);
        if h <= eff || w <= eff {
            return Err(invalid("input", format!("{}x{} is too small for a {}x{} kernel with dilation {}", shape[3], shape[2], ws[2], ws[2], self.dilation)));
        }
        Ok([1, ws[0], h - eff, w - eff])
    }

    /// Number of floating-point operations (multiply and add counted separately) on `shape`.
    pub fn flops(&self, shape: [usize; 4]) -> f64 {
        let o = self.output_shape(shape).unwrap_or([0; 4]);
        2.0 * (o[1] * o[2] * o[3]) as f64 * (self.in_channels() * self.kernel_size().pow(2)) as f64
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
/// A ReLU on `conv` stays after the folded bias.
pub fn fold_batch_norm(conv: &Conv2d, bn: &BatchNorm) -> Result<Conv2d> {
    let o = conv.out_channels();
    for (name, v) in [("bn.gamma", &bn.gamma), ("bn.beta", &bn.beta), ("bn.mean", &bn.mean), ("bn.var", &bn.var)] {
        if v.len() != o {
            return Err(invalid(name, format!("needs {o} values (conv output channels), has {}", v.len())));
        }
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

/// 2x2 max pooling with stride 1 or 2, no padding: output `(H - 2)/s + 1` by `(W - 2)/s + 1`.
pub fn maxpool_output_shape(shape: [usize; 4], stride: usize) -> Result<[usize; 4]> {
    if stride != 1 && stride != 2 {
        return Err(invalid("stride", format!("max-pool stride must be 1 or 2, got {stride}")));
    }
    if shape[2] < 2 || shape[3] < 2 {
        return Err(invalid("input", "max-pool 2x2 needs at least 2x2 pixels"));
    }
    Ok([1, shape[1], (shape[2] - 2) / stride + 1, (shape[3] - 2) / stride + 1])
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

/// Output shape of a centre crop to `h` x `w`: offset `((H - h)/2, (W - w)/2)` (floor).
pub fn crop_output_shape(shape: [usize; 4], h: usize, w: usize) -> Result<[usize; 4]> {
    if h == 0 || w == 0 || h > shape[2] || w > shape[3] {
        return Err(invalid("crop", format!("{w}x{h} does not fit in the {}x{} input", shape[3], shape[2])));
    }
    Ok([1, shape[1], h, w])
}

/// Offset (rows, cols) of a centre crop.
pub fn crop_offset(shape: [usize; 4], h: usize, w: usize) -> (usize, usize) {
    ((shape[2] - h) / 2, (shape[3] - w) / 2)
}

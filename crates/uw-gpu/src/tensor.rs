//! The one host tensor type: NCHW `f32`, the layout of PyTorch and ONNX, so weights load
//! without transposes. Feature maps are batch-1 tensors `[1, C, H, W]`; conv weights are
//! `[out, in, kh, kw]`.

use crate::error::{Result, invalid};

/// A grey `f32` image (what the learned matchers take; `uw_core::pfm::FloatImage` is the same
/// type).
pub type GreyImage = image::ImageBuffer<image::Luma<f32>, Vec<f32>>;

/// A dense host tensor in NCHW order (`data[((n*C + c)*H + y)*W + x]`), `f32`.
///
/// Only batch 1 is used by the kernels (a stereo pipeline processes one image at a time); the
/// 4-D shape is kept so ONNX weights `[out, in, kh, kw]` use the same type.
#[derive(Clone, Debug, PartialEq)]
pub struct Tensor {
    shape: [usize; 4],
    data: Vec<f32>,
}

impl Tensor {
    /// Wraps `data` with `shape` (`[n, c, h, w]`); errors if the lengths disagree.
    pub fn new(shape: [usize; 4], data: Vec<f32>) -> Result<Self> {
        let n = shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
        if n != Some(data.len()) {
            let n = n.map_or_else(|| "more than usize::MAX".to_string(), |n| n.to_string());
            return Err(invalid(
                "data",
                format!("shape {shape:?} needs {n} values but {} were given", data.len()),
            ));
        }
        Ok(Self { shape, data })
    }

    /// All-zero tensor of `shape`.
    pub fn zeros(shape: [usize; 4]) -> Self {
        Self { shape, data: vec![0.0; shape.iter().product()] }
    }

    /// Tensor whose value at `(n, c, y, x)` is `f(n, c, y, x)`.
    pub fn from_fn(
        shape: [usize; 4],
        mut f: impl FnMut(usize, usize, usize, usize) -> f32,
    ) -> Self {
        let mut data = Vec::with_capacity(shape.iter().product());
        for n in 0..shape[0] {
            for c in 0..shape[1] {
                for y in 0..shape[2] {
                    for x in 0..shape[3] {
                        data.push(f(n, c, y, x));
                    }
                }
            }
        }
        Self { shape, data }
    }

    /// A batch-1 feature map `[1, c, h, w]` from a closure of `(c, y, x)`.
    pub fn from_chw(
        c: usize,
        h: usize,
        w: usize,
        mut f: impl FnMut(usize, usize, usize) -> f32,
    ) -> Self {
        Self::from_fn([1, c, h, w], |_, c, y, x| f(c, y, x))
    }

    /// A one-channel feature map `[1, 1, h, w]` holding a grey image.
    pub fn from_image(img: &GreyImage) -> Self {
        Self {
            shape: [1, 1, img.height() as usize, img.width() as usize],
            data: img.as_raw().clone(),
        }
    }

    /// Shape `[n, c, h, w]`.
    pub fn shape(&self) -> [usize; 4] {
        self.shape
    }
    /// Channels.
    pub fn channels(&self) -> usize {
        self.shape[1]
    }
    /// Height (rows).
    pub fn height(&self) -> usize {
        self.shape[2]
    }
    /// Width (columns).
    pub fn width(&self) -> usize {
        self.shape[3]
    }
    /// The values, NCHW.
    pub fn data(&self) -> &[f32] {
        &self.data
    }
    /// Mutable values, NCHW.
    pub fn data_mut(&mut self) -> &mut [f32] {
        &mut self.data
    }
    /// Consumes the tensor, returning its values.
    pub fn into_data(self) -> Vec<f32> {
        self.data
    }
    /// The `h x w` plane of channel `c` (batch 0).
    pub fn plane(&self, c: usize) -> &[f32] {
        let n = self.shape[2] * self.shape[3];
        &self.data[c * n..(c + 1) * n]
    }
    /// Value at batch 0, channel `c`, row `y`, column `x`.
    pub fn at(&self, c: usize, y: usize, x: usize) -> f32 {
        self.data[(c * self.shape[2] + y) * self.shape[3] + x]
    }
    /// Size in bytes.
    pub fn byte_len(&self) -> u64 {
        (self.data.len() * 4) as u64
    }

    /// Checks that this is a batch-1 feature map; `input` names it in the error.
    pub(crate) fn check_feature_map(&self, input: &'static str) -> Result<()> {
        check_feature_shape(self.shape, input)
    }

    /// Largest absolute difference to `other` (NaN-aware: NaN == NaN, ±inf == ±inf);
    /// `f32::INFINITY` if shapes differ. For parity tests.
    pub fn max_abs_diff(&self, other: &Tensor) -> f32 {
        if self.shape != other.shape {
            return f32::INFINITY;
        }
        max_abs_diff(&self.data, &other.data)
    }
}

/// Largest absolute difference of two slices, treating equal non-finite values as equal.
pub fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    if a.len() != b.len() {
        return f32::INFINITY;
    }
    a.iter().zip(b).fold(0.0f32, |m, (&x, &y)| {
        if x == y || (x.is_nan() && y.is_nan()) {
            m
        } else {
            let d = (x - y).abs();
            if d.is_nan() { f32::INFINITY } else { m.max(d) }
        }
    })
}

pub(crate) fn check_feature_shape(shape: [usize; 4], input: &'static str) -> Result<()> {
    if shape[0] != 1 {
        return Err(invalid(input, format!("batch must be 1 (shape {shape:?})")));
    }
    if shape.contains(&0) {
        return Err(invalid(input, format!("shape {shape:?} has an empty dimension")));
    }
    Ok(())
}

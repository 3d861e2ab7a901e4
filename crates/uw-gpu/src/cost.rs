//! Cost (similarity) volumes and winner-take-all: types shared by the CPU and GPU backends.
//!
//! # Volume layout
//! A [`CostVolume`] is `[h][w][d]` `f32` (`data[(y*w + x)*num_disp + k]`), row-major over pixels
//! of the *reference* image (left for [`Direction::LeftToRight`], right for `RightToLeft`), and
//! `k` counts from that pixel's own minimum disparity: entry `k` is disparity `dmin[y*w+x] + k`.
//! Values are *similarities* (higher = better match). Entries that have no match (the partner
//! pixel is outside the image, or `dmin + k` is above the pixel's `dmax`) hold
//! [`INVALID`] = `-inf`, so they never win a maximum; SGM in `uw-core` takes `cost = -similarity`
//! (or `1 - similarity` for the sigmoid head), where these become `+inf`.

use crate::error::{Result, invalid};
use crate::tensor::Tensor;

/// Value of volume entries without a match: `-inf` (never the maximum).
pub const INVALID: f32 = f32::NEG_INFINITY;

/// Which image is the reference (whose pixels index the volume).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Direction {
    /// Left pixel `x` is compared with right pixel `x - d`.
    LeftToRight,
    /// Right pixel `x` is compared with left pixel `x + d`.
    RightToLeft,
}

/// Disparity search range(s) in pixels (inclusive).
#[derive(Clone, Debug, PartialEq)]
pub enum DisparityRange {
    /// The same `[min, max]` for every pixel.
    Global {
        /// Smallest disparity.
        min: i32,
        /// Largest disparity (inclusive).
        max: i32,
    },
    /// One range per reference pixel (`y*w + x`), e.g. from a prior depth map. A pixel with
    /// `max < min` has no candidates (all entries [`INVALID`]).
    PerPixel {
        /// Smallest disparity per pixel.
        min: Vec<i32>,
        /// Largest disparity per pixel (inclusive).
        max: Vec<i32>,
    },
}

impl DisparityRange {
    /// Per-pixel range from a global one and a validity mask (`y*w + x`): masked-out pixels get
    /// an empty range.
    pub fn from_mask(min: i32, max: i32, mask: &[bool]) -> Self {
        Self::PerPixel {
            min: mask.iter().map(|_| min).collect(),
            max: mask.iter().map(|&m| if m { max } else { min - 1 }).collect(),
        }
    }

    /// Expands to per-pixel `(min, max)` arrays for an `h` x `w` reference image, and returns the
    /// volume depth `num_disp` = the longest range (at least 1).
    pub fn expand(&self, h: usize, w: usize) -> Result<(Vec<i32>, Vec<i32>, usize)> {
        let (min, max) = match self {
            Self::Global { min, max } => {
                if max < min {
                    return Err(invalid("range", format!("global disparity range [{min}, {max}] is empty")));
                }
                (vec![*min; h * w], vec![*max; h * w])
            }
            Self::PerPixel { min, max } => {
                if min.len() != h * w || max.len() != h * w {
                    return Err(invalid(
                        "range",
                        format!("per-pixel ranges need {} values each ({w}x{h}), got {} and {}", h * w, min.len(), max.len()),
                    ));
                }
                (min.clone(), max.clone())
            }
        };
        let n = min.iter().zip(&max).map(|(&a, &b)| (b - a + 1).max(0)).max().unwrap_or(0).max(1) as usize;
        if n > 4096 {
            return Err(invalid("range", format!("{n} disparities per pixel is more than the 4096 supported")));
        }
        Ok((min, max, n))
    }
}

/// One dense layer of the matching head: `y = W x + b`, `W` row-major `[out][in]` (the same
/// order as an ONNX 1x1 conv weight `[out, in, 1, 1]`).
#[derive(Clone, Debug, PartialEq)]
pub struct DenseLayer {
    /// Output size.
    pub out_dim: usize,
    /// Input size.
    pub in_dim: usize,
    /// Weights, `out_dim * in_dim`, row-major.
    pub weight: Vec<f32>,
    /// Bias, `out_dim`.
    pub bias: Vec<f32>,
}

/// Output activation of the matching head.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HeadOutput {
    /// `1 / (1 + exp(-z))`.
    Sigmoid,
    /// `z`.
    Linear,
}

/// The ms-cnn-fcn matching head: an MLP on the concatenated pair `[left(C); right(C)]`
/// (1x1 convs), ReLU between layers, one output.
#[derive(Clone, Debug, PartialEq)]
pub struct MlpHead {
    /// Layers; the first has `in_dim = 2C`, the last `out_dim = 1`.
    pub layers: Vec<DenseLayer>,
    /// Activation of the last layer.
    pub output: HeadOutput,
}

/// Largest hidden layer the GPU head supports (private arrays per invocation).
pub const MAX_HIDDEN: usize = 128;

impl MlpHead {
    /// Checks the layer chain for `c`-channel features.
    pub fn validate(&self, c: usize) -> Result<()> {
        let Some(first) = self.layers.first() else {
            return Err(invalid("head.layers", "the matching head needs at least one layer"));
        };
        if first.in_dim != 2 * c {
            return Err(invalid("head.layers[0]", format!("input size must be 2*C = {}, is {}", 2 * c, first.in_dim)));
        }
        for (i, l) in self.layers.iter().enumerate() {
            if l.weight.len() != l.out_dim * l.in_dim || l.bias.len() != l.out_dim {
                return Err(invalid("head.layers", format!("layer {i}: weight/bias sizes do not match {}x{}", l.out_dim, l.in_dim)));
            }
            if i > 0 && l.in_dim != self.layers[i - 1].out_dim {
                return Err(invalid("head.layers", format!("layer {i} takes {} inputs, layer {} gives {}", l.in_dim, i - 1, self.layers[i - 1].out_dim)));
            }
            if i + 1 < self.layers.len() && l.out_dim > MAX_HIDDEN {
                return Err(invalid("head.layers", format!("layer {i} has {} outputs; at most {MAX_HIDDEN} are supported", l.out_dim)));
            }
        }
        if self.layers.last().map(|l| l.out_dim) != Some(1) {
            return Err(invalid("head.layers", "the last layer must have one output"));
        }
        Ok(())
    }
}

/// How to compare a left and a right feature vector.
#[derive(Clone, Debug, PartialEq)]
pub enum Similarity {
    /// `sum_c L[c] R[c]`; the cosine when the features are L2-normalised.
    Dot,
    /// The learned head.
    Mlp(MlpHead),
}

/// What to compute.
#[derive(Clone, Debug, PartialEq)]
pub struct CostVolumeSpec {
    /// Similarity measure.
    pub similarity: Similarity,
    /// Disparity ranges (of reference pixels).
    pub range: DisparityRange,
    /// Reference image.
    pub direction: Direction,
    /// Read the whole volume back to the host (for SGM); otherwise only the WTA result is kept.
    pub keep_volume: bool,
}

/// A similarity volume on the host; see the module docs for the layout.
#[derive(Clone, Debug, PartialEq)]
pub struct CostVolume {
    /// Rows.
    pub height: usize,
    /// Columns.
    pub width: usize,
    /// Entries per pixel (the longest range).
    pub num_disp: usize,
    /// Disparity of entry 0, per pixel (`y*w + x`).
    pub dmin: Vec<i32>,
    /// `[h][w][num_disp]` similarities, [`INVALID`] where there is no match.
    pub data: Vec<f32>,
}

impl CostVolume {
    /// The entries of pixel `(x, y)`.
    pub fn pixel(&self, x: usize, y: usize) -> &[f32] {
        let i = (y * self.width + x) * self.num_disp;
        &self.data[i..i + self.num_disp]
    }
}

/// Result of matching: the winner-take-all decision, and the volume if asked for.
#[derive(Clone, Debug, PartialEq)]
pub struct MatchOutput {
    /// Sub-pixel disparity `[1, 1, h, w]`; NaN where the pixel has no valid candidate.
    pub disparity: Tensor,
    /// Best similarity `[1, 1, h, w]`; [`INVALID`] where there is none.
    pub score: Tensor,
    /// The volume, if [`CostVolumeSpec::keep_volume`].
    pub volume: Option<CostVolume>,
}

/// Winner-take-all over one pixel's entries, with a parabola through the best and its two
/// neighbours: `delta = (s[k-1] - s[k+1]) / (2 (s[k-1] - 2 s[k] + s[k+1]))`, clamped to
/// `[-0.5, 0.5]`, used only when both neighbours are valid and the parabola is concave.
/// Ties go to the smaller disparity. Returns `(k + delta, s[k])` or `(NaN, INVALID)`.
pub fn wta_pixel(s: &[f32]) -> (f32, f32) {
    let mut best = INVALID;
    let mut k = usize::MAX;
    for (i, &v) in s.iter().enumerate() {
        if v > best {
            best = v;
            k = i;
        }
    }
    if k == usize::MAX {
        return (f32::NAN, INVALID);
    }
    let mut delta = 0.0;
    if k > 0 && k + 1 < s.len() {
        let (a, c) = (s[k - 1], s[k + 1]);
        let den = a - 2.0 * best + c;
        if a > INVALID && c > INVALID && den < 0.0 {
            delta = (0.5 * (a - c) / den).clamp(-0.5, 0.5);
        }
    }
    (k as f32 + delta, best)
}

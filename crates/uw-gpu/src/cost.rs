//! Cost volumes and winner-take-all: the types every backend returns, and the one convention.
//!
//! # Convention
//! A [`CostVolume`] holds **costs, lower is better**: `cost = -similarity`, where the similarity
//! is the dot product of the two feature vectors ([`Similarity::Dot`]; the cosine for
//! L2-normalised features, so costs lie in `[-1, 1]`) or the output of the learned head
//! ([`Similarity::Mlp`], sigmoid in `(0, 1)` or linear). Entries without a match hold
//! [`INVALID`] = `+inf`: the partner pixel is outside the image, the disparity is above the
//! pixel's range maximum, or the pixel's range is empty.
//!
//! Layout: `data[(y*w + x)*num_disp + k]`, row-major over the pixels of the *reference* image
//! (left for [`Direction::LeftToRight`], right for `RightToLeft`); entry `k` is disparity
//! `d = dmin[y*w + x] + k` (each pixel's own origin; `dmin` is the range minimum, so with a
//! global range `[min, max]` entry `k` is disparity `min + k` everywhere). Left-to-right: left
//! pixel `x` is compared with right pixel `x - d`; right-to-left: right pixel `x` with left
//! pixel `x + d` (the head always sees `[left; right]`). A row band of the volume is contiguous,
//! which is why the GPU can compute, decide and read it back band by band.
//!
//! [`CostVolume::wta`] (and the GPU's fused decision) takes the first minimum (the smallest
//! disparity on ties) with a parabola fit, see [`wta_pixel`]; pixels without any finite entry
//! get disparity `+inf` (the project's invalid-disparity value) and cost `+inf`.

use crate::error::{Result, invalid};
use crate::net::{Layer, Network};
use crate::ops::Conv2d;
use crate::tensor::{GreyImage, Tensor};

/// Value of volume entries without a match: `+inf` (never the minimum).
pub const INVALID: f32 = f32::INFINITY;

/// Largest number of disparities per pixel (entries of one volume cell).
pub const MAX_DISPARITIES: usize = 4096;

/// Largest `|disparity|` a range may name.
pub const MAX_ABS_DISPARITY: i32 = 1 << 20;

/// Which image is the reference (whose pixels index the volume).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Direction {
    /// Left pixel `x` is compared with right pixel `x - d`.
    LeftToRight,
    /// Right pixel `x` is compared with left pixel `x + d`.
    RightToLeft,
}

/// Disparity search range(s) in pixels (inclusive), of the reference image's pixels.
#[derive(Clone, Debug, PartialEq)]
pub enum DisparityRange {
    /// The same `[min, max]` for every pixel.
    Global {
        /// Smallest disparity.
        min: i32,
        /// Largest disparity (inclusive).
        max: i32,
    },
    /// One range per reference pixel (`y*w + x`), e.g. from a prior depth map or a mask. A pixel
    /// with `max < min` has no candidates (all entries [`INVALID`]).
    PerPixel {
        /// Smallest disparity per pixel.
        min: Vec<i32>,
        /// Largest disparity per pixel (inclusive).
        max: Vec<i32>,
    },
}

impl DisparityRange {
    /// `[0, n-1]` for every pixel: the classic `n` disparities (`n = 0` or above
    /// [`MAX_DISPARITIES`] is refused when the range is used).
    pub fn zero_to(n: usize) -> Self {
        Self::Global { min: 0, max: i32::try_from(n).unwrap_or(i32::MAX).saturating_sub(1) }
    }

    /// Per-pixel range from a global one and a validity mask (`y*w + x`): masked-out pixels get
    /// an empty range.
    pub fn from_mask(min: i32, max: i32, mask: &[bool]) -> Self {
        Self::PerPixel {
            min: mask.iter().map(|_| min).collect(),
            max: mask.iter().map(|&m| if m { max } else { min.saturating_sub(1) }).collect(),
        }
    }

    /// Expands to per-pixel `(min, max)` arrays for an `h` x `w` reference image, and returns the
    /// volume depth `num_disp` = the longest range (at least 1). Errors name the limit
    /// ([`MAX_DISPARITIES`], [`MAX_ABS_DISPARITY`]).
    pub fn expand(&self, h: usize, w: usize) -> Result<(Vec<i32>, Vec<i32>, usize)> {
        let (min, max) = match self {
            Self::Global { min, max } => {
                if max < min {
                    return Err(invalid(
                        "range",
                        format!("global disparity range [{min}, {max}] is empty"),
                    ));
                }
                (vec![*min; h * w], vec![*max; h * w])
            }
            Self::PerPixel { min, max } => {
                if min.len() != h * w || max.len() != h * w {
                    return Err(invalid(
                        "range",
                        format!(
                            "per-pixel ranges need {} values each ({w}x{h}), got {} and {}",
                            h * w,
                            min.len(),
                            max.len()
                        ),
                    ));
                }
                (min.clone(), max.clone())
            }
        };
        if let Some(v) =
            min.iter().chain(&max).find(|v| v.unsigned_abs() > MAX_ABS_DISPARITY as u32)
        {
            return Err(invalid("range", format!("disparity {v} is beyond +-{MAX_ABS_DISPARITY}")));
        }
        let n = min
            .iter()
            .zip(&max)
            .map(|(&a, &b)| (i64::from(b) - i64::from(a) + 1).max(0))
            .max()
            .unwrap_or(0)
            .max(1) as usize;
        if n > MAX_DISPARITIES {
            return Err(invalid(
                "range",
                format!("{n} disparities per pixel is more than the {MAX_DISPARITIES} supported"),
            ));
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
    /// `z` (what `python/uwcore/nets.py`'s `make_fcn_head` exports).
    Linear,
}

/// The ms-cnn-fcn matching head: an MLP on the concatenated pair `[left(C); right(C)]`
/// (1x1 convs), ReLU after every layer but the last, one output: the similarity.
///
/// Every backend evaluates it with the first layer split, `W [l; r] + b = (W_l l + b) + W_r r`:
/// both halves are computed once per pixel, so only the sum, the ReLU and the remaining (small)
/// layers run per disparity.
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
        if Some(first.in_dim) != c.checked_mul(2) {
            return Err(invalid(
                "head.layers[0]",
                format!("input size must be 2*C = 2*{c}, is {}", first.in_dim),
            ));
        }
        for (i, l) in self.layers.iter().enumerate() {
            if Some(l.weight.len()) != l.out_dim.checked_mul(l.in_dim)
                || l.bias.len() != l.out_dim
                || l.out_dim == 0
            {
                return Err(invalid(
                    "head.layers",
                    format!("layer {i}: weight/bias sizes do not match {}x{}", l.out_dim, l.in_dim),
                ));
            }
            if i > 0 && l.in_dim != self.layers[i - 1].out_dim {
                return Err(invalid(
                    "head.layers",
                    format!(
                        "layer {i} takes {} inputs, layer {} gives {}",
                        l.in_dim,
                        i - 1,
                        self.layers[i - 1].out_dim
                    ),
                ));
            }
            if i + 1 < self.layers.len() && l.out_dim > MAX_HIDDEN {
                return Err(invalid(
                    "head.layers",
                    format!(
                        "layer {i} has {} outputs; at most {MAX_HIDDEN} are supported",
                        l.out_dim
                    ),
                ));
            }
        }
        if self.layers.last().map(|l| l.out_dim) != Some(1) {
            return Err(invalid("head.layers", "the last layer must have one output"));
        }
        Ok(())
    }

    /// Feature channels per image (half the first layer's input).
    pub fn feature_channels(&self) -> usize {
        self.layers.first().map_or(0, |l| l.in_dim / 2)
    }

    /// The definition: the head on one pair `(l, r)` of `C`-vectors, the similarity (higher is
    /// better). Straight loops, no split; the tests hold the split forms to it.
    pub fn eval(&self, l: &[f32], r: &[f32]) -> f32 {
        let mut v: Vec<f32> = l.iter().chain(r).copied().collect();
        for (i, layer) in self.layers.iter().enumerate() {
            let last = i + 1 == self.layers.len();
            v = (0..layer.out_dim)
                .map(|o| {
                    let z = layer.bias[o]
                        + layer.weight[o * layer.in_dim..][..layer.in_dim]
                            .iter()
                            .zip(&v)
                            .map(|(a, b)| a * b)
                            .sum::<f32>();
                    if last { z } else { z.max(0.0) }
                })
                .collect();
        }
        match self.output {
            HeadOutput::Sigmoid => 1.0 / (1.0 + (-v[0]).exp()),
            HeadOutput::Linear => v[0],
        }
    }

    /// Reads a head from a network made of a chain of 1x1, stride-1, unpadded convs with ReLU
    /// after every layer but the last, ending in one channel (what `nets.make_fcn_head`
    /// exports); the output is linear.
    pub fn from_network(net: &Network) -> Result<Self> {
        let n = net.nodes.len();
        let mut layers = Vec::with_capacity(n);
        for (i, node) in net.nodes.iter().enumerate() {
            match &node.layer {
                Layer::Conv(c)
                    if node.inputs == [i]
                        && c.kernel() == [1, 1]
                        && c.stride == [1, 1]
                        && c.pads == [0; 4]
                        && c.relu == (i + 1 < n) =>
                {
                    layers.push(DenseLayer {
                        out_dim: c.out_channels(),
                        in_dim: c.in_channels(),
                        weight: c.weight.data().to_vec(),
                        bias: c.bias.clone(),
                    })
                }
                _ => {
                    return Err(invalid(
                        format!("{} node {i}", net.name),
                        "not a matching head: need 1x1 convs on the previous value, ReLU after all but the last",
                    ));
                }
            }
        }
        if net.output != n {
            return Err(invalid(&net.name, "the head's output must be its last layer"));
        }
        let head = MlpHead { layers, output: HeadOutput::Linear };
        head.validate(head.feature_channels())?;
        Ok(head)
    }

    /// The head as a [`Network`] on `2C` input channels (1x1 convs), to run it elsewhere on
    /// concatenated features (tests against ONNX Runtime). Only for linear heads.
    pub fn to_network(&self) -> Result<Network> {
        if self.output != HeadOutput::Linear {
            return Err(invalid(
                "head.output",
                "only a linear head is a plain network (the sigmoid is not a supported layer)",
            ));
        }
        let n = self.layers.len();
        let nodes = self
            .layers
            .iter()
            .enumerate()
            .map(|(i, l)| {
                let weight = Tensor::new([l.out_dim, l.in_dim, 1, 1], l.weight.clone())?;
                Ok(crate::net::Node {
                    layer: Layer::Conv(Conv2d::valid(weight, l.bias.clone(), 1, i + 1 < n)),
                    inputs: vec![i],
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Network {
            name: "head".into(),
            input_channels: 2 * self.feature_channels(),
            output: nodes.len(),
            nodes,
            onnx: None,
        })
    }

    /// A random linear head (seeded, He-uniform): `2C -> hidden -> ... -> 1`, `layers` layers.
    pub fn random(feature_channels: usize, hidden: usize, layers: usize, seed: u64) -> Self {
        let mut rng = uw_core::rng::Rng::new(seed);
        let n = layers.max(1);
        let mut c = 2 * feature_channels;
        let layers = (0..n)
            .map(|l| {
                let o = if l + 1 == n { 1 } else { hidden };
                let b = (6.0 / c as f64).sqrt();
                let layer = DenseLayer {
                    out_dim: o,
                    in_dim: c,
                    weight: (0..o * c).map(|_| rng.range(-b, b) as f32).collect(),
                    bias: (0..o).map(|_| rng.range(-0.1, 0.1) as f32).collect(),
                };
                c = o;
                layer
            })
            .collect();
        MlpHead { layers, output: HeadOutput::Linear }
    }
}

/// How to compare a left and a right feature vector (the cost is minus this).
#[derive(Clone, Debug, PartialEq)]
pub enum Similarity {
    /// `sum_c L[c] R[c]`; the cosine when the features are L2-normalised (MC-CNN-fast,
    /// ms-cnn-lin).
    Dot,
    /// The learned head (ms-cnn-fcn).
    Mlp(MlpHead),
}

/// What volume to compute.
#[derive(Clone, Debug, PartialEq)]
pub struct CostVolumeSpec {
    /// Similarity measure (cost = -similarity).
    pub similarity: Similarity,
    /// Disparity ranges (of reference pixels).
    pub range: DisparityRange,
    /// Reference image.
    pub direction: Direction,
}

/// A cost volume on the host; the module docs give the convention.
#[derive(Clone, Debug, PartialEq)]
pub struct CostVolume {
    /// Reference image.
    pub direction: Direction,
    /// Rows.
    pub height: usize,
    /// Columns.
    pub width: usize,
    /// Entries per pixel (the longest range).
    pub num_disp: usize,
    /// Disparity of entry 0, per pixel (`y*w + x`).
    pub dmin: Vec<i32>,
    /// `[h][w][num_disp]` costs (lower is better), [`INVALID`] (`+inf`) where there is no match.
    pub data: Vec<f32>,
}

impl CostVolume {
    /// The entries of pixel `(x, y)`: entry `k` is disparity `dmin + k`.
    pub fn pixel(&self, x: usize, y: usize) -> &[f32] {
        let i = (y * self.width + x) * self.num_disp;
        &self.data[i..i + self.num_disp]
    }

    /// The cost of disparity `d` at pixel `(x, y)`, [`INVALID`] outside the stored range.
    pub fn at(&self, x: usize, y: usize, d: i32) -> f32 {
        let k = i64::from(d) - i64::from(self.dmin[y * self.width + x]);
        if k < 0 || k >= self.num_disp as i64 { INVALID } else { self.pixel(x, y)[k as usize] }
    }

    /// Winner-take-all with the parabola fit ([`wta_pixel`]) at every pixel.
    pub fn wta(&self) -> Wta {
        let n = self.height * self.width;
        let mut disparity = Vec::with_capacity(n);
        let mut cost = Vec::with_capacity(n);
        for (p, cell) in self.data.chunks_exact(self.num_disp.max(1)).enumerate().take(n) {
            let (k, c) = wta_pixel(cell);
            disparity.push(k + self.dmin[p] as f32);
            cost.push(c);
        }
        Wta { width: self.width, height: self.height, disparity, cost }
    }
}

/// A winner-take-all decision, per reference pixel `y*w + x`.
#[derive(Clone, Debug, PartialEq)]
pub struct Wta {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Sub-pixel disparity (positive: the left pixel is right of its partner); `+inf` where the
    /// pixel has no finite entry.
    pub disparity: Vec<f32>,
    /// The best cost; [`INVALID`] where there is none.
    pub cost: Vec<f32>,
}

impl Wta {
    /// The disparity as a grey image (`+inf` invalid, as the project writes PFM).
    pub fn disparity_image(&self) -> GreyImage {
        GreyImage::from_raw(self.width as u32, self.height as u32, self.disparity.clone())
            .expect("w*h values")
    }
}

/// Result of matching: the winner-take-all decision, and the volume if asked for.
#[derive(Clone, Debug, PartialEq)]
pub struct MatchOutput {
    /// The decision.
    pub wta: Wta,
    /// The volume, if asked for (`keep_volume`).
    pub volume: Option<CostVolume>,
}

/// Winner-take-all over one pixel's costs with the sub-pixel parabola: the CPU reference of
/// the WTA kernel is the decision `uw_core` makes ([`uw_core::stereo::decide::wta_pixel`]).
pub use uw_core::stereo::decide::wta_pixel;

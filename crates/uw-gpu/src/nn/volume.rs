//! Matching cost volumes from left/right feature maps, and the winner-take-all decision (CPU).
//!
//! Convention: cost = -similarity (lower is better); a disparity whose match falls outside the
//! other image has cost `+inf`. For the left-reference volume, `cost(d, y, x)` compares left
//! pixel `x` with right pixel `x - d`; for the right-reference volume, right pixel `x` with left
//! pixel `x + d`.
//!
//! Similarities:
//! - [`Similarity::Dot`]: `s = <f_L, f_R>` (cosine for L2-normalised features; MC-CNN-fast,
//!   ms-cnn-lin).
//! - [`Similarity::Fcn`]: `s = head([f_L; f_R])`, a chain of 1x1 convs (ms-cnn-fcn). The first
//!   layer is linear in the concatenation, `W [f_L; f_R] + b = W_L f_L + (W_R f_R + b)`, so both
//!   halves are computed once per pixel and only the sum, ReLU and the remaining (small) layers run
//!   per disparity: `O(H W (C h + D h))` instead of `O(H W D C h)` for the first layer.

use image::{ImageBuffer, Luma};

use crate::nn::reference::FeatureMap;
use super::error::{NetError as Error, Result};
use super::net::{Conv, Layer, Network, Node};

/// One 1x1 layer of an [`FcnHead`]: `y = W x + b`, then ReLU if `relu`.
#[derive(Debug, Clone, PartialEq)]
pub struct HeadLayer {
    /// Output channels.
    pub out_channels: usize,
    /// Input channels.
    pub in_channels: usize,
    /// `[out][in]` row-major.
    pub weight: Vec<f32>,
    /// One per output.
    pub bias: Vec<f32>,
    /// ReLU after this layer.
    pub relu: bool,
}

/// The ms-cnn-fcn similarity head: 1x1 convs on `[f_L; f_R]` (left features first) ending in one
/// channel, the similarity score.
#[derive(Debug, Clone, PartialEq)]
pub struct FcnHead {
    /// Layers, first to last.
    pub layers: Vec<HeadLayer>,
}

impl FcnHead {
    /// Reads a head from a network made of a chain of 1x1, stride-1, unpadded convs ending in one
    /// channel (what `nets.make_fcn_head` exports).
    pub fn from_network(net: &Network) -> Result<Self> {
        let mut layers = Vec::new();
        for (i, n) in net.nodes.iter().enumerate() {
            match &n.layer {
                Layer::Conv(c)
                    if n.inputs == [i] && c.kernel == [1, 1] && c.stride == [1, 1] && c.pads == [0; 4] =>
                {
                    layers.push(HeadLayer {
                        out_channels: c.out_channels,
                        in_channels: c.in_channels,
                        weight: c.weight.clone(),
                        bias: c.bias.clone(),
                        relu: c.relu,
                    })
                }
                _ => {
                    return Err(Error::Mismatch(format!(
                        "`{}` is not an FCN head: node {i} is not a 1x1 conv on the previous value",
                        net.name
                    )));
                }
            }
        }
        let head = FcnHead { layers };
        head.validate()?;
        if net.output != net.nodes.len() {
            return Err(Error::Mismatch(format!("`{}`: the head's output must be its last layer", net.name)));
        }
        Ok(head)
    }

    /// Loads a head from ONNX.
    pub fn load_onnx(path: &std::path::Path) -> Result<Self> {
        Self::from_network(&Network::load_onnx(path)?)
    }

    /// A random head (seeded, He-uniform): `layers` 1x1 convs, `2 * feature_channels -> hidden ->
    /// ... -> 1`, ReLU between.
    pub fn random(feature_channels: usize, hidden: usize, layers: usize, seed: u64) -> Self {
        let mut rng = uw_core::rng::Rng::new(seed);
        let mut c = 2 * feature_channels;
        let layers = (0..layers.max(1))
            .map(|l| {
                let last = l + 1 == layers.max(1);
                let o = if last { 1 } else { hidden };
                let b = (6.0 / c as f64).sqrt();
                let layer = HeadLayer {
                    out_channels: o,
                    in_channels: c,
                    weight: (0..o * c).map(|_| rng.range(-b, b) as f32).collect(),
                    bias: (0..o).map(|_| rng.range(-0.1, 0.1) as f32).collect(),
                    relu: !last,
                };
                c = o;
                layer
            })
            .collect();
        FcnHead { layers }
    }

    fn validate(&self) -> Result<()> {
        let first = self.layers.first().ok_or_else(|| Error::Mismatch("empty FCN head".into()))?;
        if first.in_channels % 2 != 0 {
            return Err(Error::Mismatch(format!("FCN head input has {} channels, not 2 x features", first.in_channels)));
        }
        for w in self.layers.windows(2) {
            if w[1].in_channels != w[0].out_channels {
                return Err(Error::Mismatch("FCN head layer sizes do not chain".into()));
            }
        }
        if self.layers.last().map(|l| l.out_channels) != Some(1) {
            return Err(Error::Mismatch("FCN head must end in one channel".into()));
        }
        Ok(())
    }

    /// Feature channels per image (half the head's input).
    pub fn feature_channels(&self) -> usize {
        self.layers[0].in_channels / 2
    }

    /// The head as a [`Network`] on `2 * feature_channels` inputs (to run it elsewhere, e.g.
    /// ONNX Runtime, on concatenated features).
    pub fn to_network(&self) -> Network {
        let nodes = self
            .layers
            .iter()
            .enumerate()
            .map(|(i, l)| Node {
                layer: Layer::Conv(Conv {
                    out_channels: l.out_channels,
                    in_channels: l.in_channels,
                    kernel: [1, 1],
                    stride: [1, 1],
                    dilation: [1, 1],
                    pads: [0; 4],
                    weight: l.weight.clone(),
                    bias: l.bias.clone(),
                    relu: l.relu,
                }),
                inputs: vec![i],
            })
            .collect::<Vec<_>>();
        Network { name: "fcn-head".into(), input_channels: self.layers[0].in_channels, output: nodes.len(), nodes }
    }
}

/// How left and right features are compared.
#[derive(Debug, Clone, PartialEq)]
pub enum Similarity {
    /// Dot product.
    Dot,
    /// A learned 1x1-conv head.
    Fcn(FcnHead),
}

/// Which image the volume is indexed by.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Left pixel `x` against right pixel `x - d`.
    LeftReference,
    /// Right pixel `x` against left pixel `x + d`.
    RightReference,
}

/// A `D x H x W` cost volume, `cost[d][y][x]`.
#[derive(Debug, Clone, PartialEq)]
pub struct CostVolume {
    /// Number of disparities (`0..disparities`).
    pub disparities: usize,
    /// Rows.
    pub height: usize,
    /// Columns.
    pub width: usize,
    /// Reference image.
    pub direction: Direction,
    /// Costs, `[d][y][x]`; `+inf` where the match is outside the other image.
    pub data: Vec<f32>,
}

impl CostVolume {
    /// Computes the volume on the CPU (see the module docs for the definitions).
    pub fn compute(
        left: &FeatureMap,
        right: &FeatureMap,
        disparities: usize,
        direction: Direction,
        similarity: &Similarity,
    ) -> Result<Self> {
        if (left.channels, left.height, left.width) != (right.channels, right.height, right.width) {
            return Err(Error::Mismatch(format!(
                "left features {}x{}x{} vs right {}x{}x{}",
                left.channels, left.height, left.width, right.channels, right.height, right.width
            )));
        }
        if disparities == 0 {
            return Err(Error::invalid("disparities", "must be at least 1"));
        }
        let (h, w) = (left.height, left.width);
        let mut data = vec![f32::INFINITY; disparities * h * w];
        // The reference map `a` at x is compared with `b` at x - sign*d.
        let (a, b) = match direction {
            Direction::LeftReference => (left, right),
            Direction::RightReference => (right, left),
        };
        let valid = |d: usize| -> (usize, usize) {
            match direction {
                Direction::LeftReference => (d.min(w), w),
                Direction::RightReference => (0, w.saturating_sub(d)),
            }
        };
        let other = |x: usize, d: usize| match direction {
            Direction::LeftReference => x - d,
            Direction::RightReference => x + d,
        };
        match similarity {
            Similarity::Dot => {
                let n = h * w;
                // Row-major over y keeps one row of every channel of both maps in cache for all d.
                for y in 0..h {
                    for d in 0..disparities {
                        let (x0, x1) = valid(d);
                        if x0 >= x1 {
                            continue;
                        }
                        let row = &mut data[(d * h + y) * w..(d * h + y + 1) * w];
                        row[x0..x1].fill(0.0);
                        for c in 0..a.channels {
                            let ra = &a.data[c * n + y * w..c * n + (y + 1) * w];
                            let rb = &b.data[c * n + y * w..c * n + (y + 1) * w];
                            let (b0, b1) = (other(x0, d), other(x1 - 1, d) + 1);
                            for ((o, &va), &vb) in row[x0..x1].iter_mut().zip(&ra[x0..x1]).zip(&rb[b0..b1]) {
                                *o -= va * vb;
                            }
                        }
                    }
                }
            }
            Similarity::Fcn(head) => {
                head.validate()?;
                let c = head.feature_channels();
                if c != left.channels {
                    return Err(Error::Mismatch(format!(
                        "FCN head expects {c} feature channels per image, the features have {}",
                        left.channels
                    )));
                }
                let l0 = &head.layers[0];
                let hid = l0.out_channels;
                // Pixel-major projections: pa = W_a f_a + b, pb = W_b f_b, [y][x][hid].
                let (off_a, off_b) = match direction {
                    Direction::LeftReference => (0, c),
                    Direction::RightReference => (c, 0),
                };
                let project = |f: &FeatureMap, off: usize, with_bias: bool| {
                    let n = h * w;
                    // Channel-major accumulation (contiguous axpy per weight), then transposed to
                    // pixel-major for the per-disparity loop.
                    let mut planes = vec![0.0f32; hid * n];
                    for (o, plane) in planes.chunks_exact_mut(n).enumerate() {
                        plane.fill(if with_bias { l0.bias[o] } else { 0.0 });
                        for k in 0..c {
                            let wk = l0.weight[o * 2 * c + off + k];
                            for (p, &v) in plane.iter_mut().zip(&f.data[k * n..(k + 1) * n]) {
                                *p += wk * v;
                            }
                        }
                    }
                    let mut p = vec![0.0f32; n * hid];
                    for (o, plane) in planes.chunks_exact(n).enumerate() {
                        for (px, &v) in plane.iter().enumerate() {
                            p[px * hid + o] = v;
                        }
                    }
                    p
                };
                let pa = project(a, off_a, true);
                let pb = project(b, off_b, false);
                let max_hidden = head.layers.iter().map(|l| l.out_channels).max().unwrap_or(1);
                // For one (y, d) the valid reference pixels x0..x1 and their partners are two
                // contiguous pixel-major runs, so the first layer is one long vector add.
                let mut cur = vec![0.0f32; w * max_hidden];
                let mut next = vec![0.0f32; w * max_hidden];
                for y in 0..h {
                    for d in 0..disparities {
                        let (x0, x1) = valid(d);
                        if x0 >= x1 {
                            continue;
                        }
                        let n = x1 - x0;
                        let b0 = other(x0, d);
                        let va = &pa[(y * w + x0) * hid..(y * w + x1) * hid];
                        let vb = &pb[(y * w + b0) * hid..(y * w + b0 + n) * hid];
                        for ((o, &p), &q) in cur[..n * hid].iter_mut().zip(va).zip(vb) {
                            let s = p + q;
                            *o = if l0.relu { s.max(0.0) } else { s };
                        }
                        let mut width = hid;
                        for l in &head.layers[1..] {
                            for px in 0..n {
                                let xin = &cur[px * width..(px + 1) * width];
                                for o in 0..l.out_channels {
                                    let s = l.bias[o] + dot(&l.weight[o * l.in_channels..(o + 1) * l.in_channels], xin);
                                    next[px * l.out_channels + o] = if l.relu { s.max(0.0) } else { s };
                                }
                            }
                            width = l.out_channels;
                            std::mem::swap(&mut cur, &mut next);
                        }
                        let row = &mut data[(d * h + y) * w + x0..(d * h + y) * w + x1];
                        for (o, &v) in row.iter_mut().zip(&cur[..n]) {
                            *o = -v;
                        }
                    }
                }
            }
        }
        Ok(CostVolume { disparities, height: h, width: w, direction, data })
    }

    /// The cost at `(d, y, x)`.
    pub fn at(&self, d: usize, y: usize, x: usize) -> f32 {
        self.data[(d * self.height + y) * self.width + x]
    }

    /// Winner-take-all: per pixel the disparity of least cost (the smallest on ties); `inf`
    /// where no disparity is valid.
    pub fn winner_take_all(&self) -> ImageBuffer<Luma<f32>, Vec<f32>> {
        let (h, w) = (self.height, self.width);
        let mut best = vec![f32::INFINITY; h * w];
        let mut disp = vec![f32::INFINITY; h * w];
        for d in 0..self.disparities {
            let plane = &self.data[d * h * w..(d + 1) * h * w];
            for ((b, o), &c) in best.iter_mut().zip(disp.iter_mut()).zip(plane) {
                if c < *b {
                    *b = c;
                    *o = d as f32;
                }
            }
        }
        ImageBuffer::from_raw(w as u32, h as u32, disp).expect("buffer size matches")
    }
}

impl FcnHead {
    /// The head in the form of the device kernels ([`crate::cost::MlpHead`], linear output):
    /// ReLU after every layer but the last is what both forms assume.
    pub fn to_mlp(&self) -> Result<crate::cost::MlpHead> {
        let n = self.layers.len();
        if self.layers.iter().enumerate().any(|(i, l)| l.relu != (i + 1 < n)) {
            return Err(Error::Mismatch("the FCN head must have ReLU after every layer but the last".into()));
        }
        Ok(crate::cost::MlpHead {
            layers: self
                .layers
                .iter()
                .map(|l| crate::cost::DenseLayer {
                    out_dim: l.out_channels,
                    in_dim: l.in_channels,
                    weight: l.weight.clone(),
                    bias: l.bias.clone(),
                })
                .collect(),
            output: crate::cost::HeadOutput::Linear,
        })
    }
}

/// [`CostVolume::compute`] on the GPU (the kernels of [`crate::gpu`]), converted to this
/// module's layout (`[d][y][x]` costs = -similarity, `+inf` invalid).
pub fn compute_wgpu(
    ctx: &crate::device::GpuContext,
    left: &FeatureMap,
    right: &FeatureMap,
    disparities: usize,
    direction: Direction,
    similarity: &Similarity,
) -> Result<CostVolume> {
    use crate::cost::{CostVolumeSpec, DisparityRange};
    let err = |e: crate::error::GpuError| Error::Backend { backend: "wgpu", reason: e.to_string() };
    if disparities == 0 {
        return Err(Error::invalid("disparities", "must be at least 1"));
    }
    let spec = CostVolumeSpec {
        similarity: match similarity {
            Similarity::Dot => crate::cost::Similarity::Dot,
            Similarity::Fcn(h) => crate::cost::Similarity::Mlp(h.to_mlp()?),
        },
        range: DisparityRange::Global { min: 0, max: disparities as i32 - 1 },
        direction: match direction {
            Direction::LeftReference => crate::cost::Direction::LeftToRight,
            Direction::RightReference => crate::cost::Direction::RightToLeft,
        },
        keep_volume: true,
    };
    let l = ctx.upload(&super::wgpu::to_tensor(left)?).map_err(err)?;
    let r = ctx.upload(&super::wgpu::to_tensor(right)?).map_err(err)?;
    let out = ctx.match_features(&l, &r, &spec).map_err(err)?;
    let v = out.volume.ok_or_else(|| Error::Backend { backend: "wgpu", reason: "no volume returned".into() })?;
    let (h, w) = (v.height, v.width);
    let mut data = vec![f32::INFINITY; disparities * h * w];
    for p in 0..h * w {
        for (k, &s) in v.data[p * v.num_disp..(p + 1) * v.num_disp].iter().enumerate().take(disparities) {
            if s.is_finite() {
                data[k * h * w + p] = -s;
            }
        }
    }
    Ok(CostVolume { disparities, height: h, width: w, direction, data })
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

#[cfg(test)]
mod tests {
    use super::*;

    fn random_map(c: usize, h: usize, w: usize, seed: u64) -> FeatureMap {
        let mut rng = uw_core::rng::Rng::new(seed);
        FeatureMap { channels: c, height: h, width: w, data: (0..c * h * w).map(|_| rng.range(-1.0, 1.0) as f32).collect() }
    }

    /// Property: a right image that is the left shifted by 3 pixels gives WTA disparity 3 where
    /// the match exists (dot of L2-normalised random features; exact).
    #[test]
    fn dot_wta_recovers_shift() {
        let left = crate::nn::reference::l2_normalize(random_map(8, 4, 20, 1));
        let mut right = random_map(8, 4, 20, 2);
        for c in 0..8 {
            for y in 0..4 {
                for x in 0..17 {
                    right.data[(c * 4 + y) * 20 + x] = left.data[(c * 4 + y) * 20 + x + 3];
                }
            }
        }
        let right = crate::nn::reference::l2_normalize(right);
        let v = CostVolume::compute(&left, &right, 6, Direction::LeftReference, &Similarity::Dot).unwrap();
        let disp = v.winner_take_all();
        for y in 0..4 {
            for x in 3..20 {
                assert_eq!(disp.get_pixel(x, y).0[0], 3.0, "at ({x},{y})");
            }
        }
        assert!(v.at(5, 0, 4).is_infinite() && v.at(5, 0, 5).is_finite());
        let r = CostVolume::compute(&left, &right, 6, Direction::RightReference, &Similarity::Dot).unwrap();
        // Both directions hold the same pair costs: cost_R(d, y, x) = cost_L(d, y, x + d).
        assert_eq!(r.at(2, 1, 7), v.at(2, 1, 9));
        assert!(r.at(5, 0, 15).is_infinite() && r.at(5, 0, 14).is_finite());
    }

    /// Property: the split first-layer evaluation of the FCN head equals running the head network
    /// on the concatenated features at every disparity (tolerance 1e-5).
    #[test]
    fn fcn_head_matches_network_on_concatenation() {
        let head = FcnHead::random(4, 6, 3, 9);
        let (left, right) = (random_map(4, 3, 10, 3), random_map(4, 3, 10, 4));
        let v = CostVolume::compute(&left, &right, 4, Direction::LeftReference, &Similarity::Fcn(head.clone())).unwrap();
        let vr = CostVolume::compute(&left, &right, 4, Direction::RightReference, &Similarity::Fcn(head.clone())).unwrap();
        let net = head.to_network();
        for d in 0..4 {
            // Right features shifted right by d so that column x holds right pixel x - d.
            let mut shifted = FeatureMap::zeros(4, 3, 10);
            for c in 0..4 {
                for y in 0..3 {
                    for x in d..10 {
                        shifted.data[(c * 3 + y) * 10 + x] = right.data[(c * 3 + y) * 10 + x - d];
                    }
                }
            }
            let s = crate::nn::reference::forward(&net, &crate::nn::reference::concat(&[&left, &shifted]).unwrap()).unwrap();
            for y in 0..3 {
                for x in d..10 {
                    let want = -s.data[y * 10 + x];
                    assert!((v.at(d, y, x) - want).abs() < 1e-5);
                    assert!((vr.at(d, y, x - d) - want).abs() < 1e-5);
                }
            }
        }
    }
}

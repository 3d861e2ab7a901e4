//! CPU reference forward pass of a [`Network`]: plain loops, f32 accumulation in the same order
//! for every output, no threads. It is the ground truth the other backends are tested against and
//! the fallback where neither a GPU nor ONNX Runtime is available.

use super::error::{NetError as Error, Result};
use super::net::{Conv, Layer, Network, PadMode};

/// A `channels x height x width` f32 tensor (NCHW, batch 1), row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureMap {
    /// Channels.
    pub channels: usize,
    /// Rows.
    pub height: usize,
    /// Columns.
    pub width: usize,
    /// Values, `[c][y][x]`.
    pub data: Vec<f32>,
}

impl FeatureMap {
    /// All zeros.
    pub fn zeros(channels: usize, height: usize, width: usize) -> Self {
        FeatureMap { channels, height, width, data: vec![0.0; channels * height * width] }
    }

    /// One channel from a float image (`image` crate `Luma<f32>` buffer).
    pub fn from_image(img: &image::ImageBuffer<image::Luma<f32>, Vec<f32>>) -> Self {
        FeatureMap { channels: 1, height: img.height() as usize, width: img.width() as usize, data: img.as_raw().clone() }
    }

    /// The plane of channel `c`.
    pub fn plane(&self, c: usize) -> &[f32] {
        let n = self.height * self.width;
        &self.data[c * n..(c + 1) * n]
    }

    /// Largest absolute difference to `other` (infinite if the shapes differ).
    pub fn max_abs_diff(&self, other: &FeatureMap) -> f32 {
        if (self.channels, self.height, self.width) != (other.channels, other.height, other.width) {
            return f32::INFINITY;
        }
        self.data.iter().zip(&other.data).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max)
    }
}

/// Runs `net` on `input` and returns its output value.
pub fn forward(net: &Network, input: &FeatureMap) -> Result<FeatureMap> {
    net.validate()?;
    if input.channels != net.input_channels {
        return Err(Error::Mismatch(format!(
            "network `{}` takes {} input channels, the image has {}",
            net.name, net.input_channels, input.channels
        )));
    }
    // Free each value after its last use: the multi-scale net keeps only a few maps alive.
    let mut last_use = vec![0usize; net.num_values()];
    for (i, n) in net.nodes.iter().enumerate() {
        for &v in &n.inputs {
            last_use[v] = i + 1;
        }
    }
    last_use[net.output] = usize::MAX;
    let mut values: Vec<Option<FeatureMap>> = vec![None; net.num_values()];
    values[0] = Some(input.clone());
    for (i, n) in net.nodes.iter().enumerate() {
        let get = |v: usize| values[v].as_ref().expect("value computed before use");
        let x = get(n.inputs[0]);
        let y = match &n.layer {
            Layer::Conv(c) => conv2d(x, c)?,
            Layer::Relu => relu(x.clone()),
            Layer::MaxPool { kernel, stride, pads } => max_pool(x, *kernel, *stride, *pads)?,
            Layer::Crop { starts, ends } => crop(x, *starts, *ends),
            Layer::Upsample { factor } => upsample_nearest(x, *factor),
            Layer::Concat => concat(&n.inputs.iter().map(|&v| get(v)).collect::<Vec<_>>())?,
            Layer::L2Normalize => l2_normalize(x.clone()),
            Layer::Pad { pads, mode } => pad(x, *pads, *mode),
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

fn out_size(len: usize, pad: usize, k: usize, stride: usize, dilation: usize, what: &str) -> Result<usize> {
    let span = dilation * (k - 1) + 1;
    let padded = len + pad;
    if padded < span {
        return Err(Error::Mismatch(format!("{what}: input of {len} (+{pad} padding) is smaller than the window {span}")));
    }
    Ok((padded - span) / stride + 1)
}

/// 2-D convolution with zero padding, `y[o] = b[o] + sum_{i,ky,kx} w[o,i,ky,kx] x[i, y*s + ky*d - p]`,
/// then ReLU if the conv says so.
pub fn conv2d(x: &FeatureMap, c: &Conv) -> Result<FeatureMap> {
    if x.channels != c.in_channels {
        return Err(Error::Mismatch(format!("conv expects {} channels, gets {}", c.in_channels, x.channels)));
    }
    let [pt, pl, pb, pr] = c.pads;
    let oh = out_size(x.height, pt + pb, c.kernel[0], c.stride[0], c.dilation[0], "conv rows")?;
    let ow = out_size(x.width, pl + pr, c.kernel[1], c.stride[1], c.dilation[1], "conv columns")?;
    let mut y = FeatureMap::zeros(c.out_channels, oh, ow);
    let [kh, kw] = c.kernel;
    let (sy, sx, dy, dx) = (c.stride[0], c.stride[1], c.dilation[0], c.dilation[1]);
    for o in 0..c.out_channels {
        let out = &mut y.data[o * oh * ow..(o + 1) * oh * ow];
        out.fill(c.bias[o]);
        for i in 0..c.in_channels {
            let inp = x.plane(i);
            for ky in 0..kh {
                for kx in 0..kw {
                    let w = c.weight[((o * c.in_channels + i) * kh + ky) * kw + kx];
                    // Output columns whose input column `ox*sx + kx*dx - pl` lies inside the image.
                    let off_x = (kx * dx) as isize - pl as isize;
                    let x0 = if off_x >= 0 { 0 } else { ((-off_x) as usize).div_ceil(sx) };
                    let x_end = if (x.width as isize) <= off_x {
                        0
                    } else {
                        (((x.width as isize - off_x) as usize).div_ceil(sx)).min(ow)
                    };
                    if x0 >= x_end {
                        continue;
                    }
                    for oy in 0..oh {
                        let iy = (oy * sy + ky * dy) as isize - pt as isize;
                        if iy < 0 || iy >= x.height as isize {
                            continue;
                        }
                        let row = &inp[iy as usize * x.width..(iy as usize + 1) * x.width];
                        let orow = &mut out[oy * ow..(oy + 1) * ow];
                        if sx == 1 {
                            let start = (x0 as isize + off_x) as usize;
                            for (o, &v) in orow[x0..x_end].iter_mut().zip(&row[start..start + (x_end - x0)]) {
                                *o += w * v;
                            }
                        } else {
                            for ox in x0..x_end {
                                orow[ox] += w * row[(ox as isize * sx as isize + off_x) as usize];
                            }
                        }
                    }
                }
            }
        }
    }
    Ok(if c.relu { relu(y) } else { y })
}

/// `max(0, x)`.
pub fn relu(mut x: FeatureMap) -> FeatureMap {
    x.data.iter_mut().for_each(|v| *v = v.max(0.0));
    x
}

/// Max pooling over `kernel` windows; padded positions never win (they count as `-inf`).
pub fn max_pool(x: &FeatureMap, kernel: [usize; 2], stride: [usize; 2], pads: [usize; 4]) -> Result<FeatureMap> {
    let [pt, pl, pb, pr] = pads;
    let oh = out_size(x.height, pt + pb, kernel[0], stride[0], 1, "pool rows")?;
    let ow = out_size(x.width, pl + pr, kernel[1], stride[1], 1, "pool columns")?;
    let mut y = FeatureMap::zeros(x.channels, oh, ow);
    for c in 0..x.channels {
        let inp = x.plane(c);
        for oy in 0..oh {
            for ox in 0..ow {
                let mut m = f32::NEG_INFINITY;
                for ky in 0..kernel[0] {
                    let iy = (oy * stride[0] + ky) as isize - pt as isize;
                    if iy < 0 || iy >= x.height as isize {
                        continue;
                    }
                    for kx in 0..kernel[1] {
                        let ix = (ox * stride[1] + kx) as isize - pl as isize;
                        if ix >= 0 && ix < x.width as isize {
                            m = m.max(inp[iy as usize * x.width + ix as usize]);
                        }
                    }
                }
                y.data[(c * oh + oy) * ow + ox] = m;
            }
        }
    }
    Ok(y)
}

/// ONNX `Slice` bound resolution on one axis of length `len`.
pub(crate) fn slice_bounds(start: i64, end: i64, len: usize) -> (usize, usize) {
    let len = len as i64;
    let clamp = |v: i64| if v < 0 { (v + len).max(0) } else { v.min(len) } as usize;
    let (s, e) = (clamp(start), clamp(end));
    (s, e.max(s))
}

/// Crop with ONNX `Slice` semantics on the two spatial axes.
pub fn crop(x: &FeatureMap, starts: [i64; 2], ends: [i64; 2]) -> FeatureMap {
    let (y0, y1) = slice_bounds(starts[0], ends[0], x.height);
    let (x0, x1) = slice_bounds(starts[1], ends[1], x.width);
    let (h, w) = (y1 - y0, x1 - x0);
    let mut y = FeatureMap::zeros(x.channels, h, w);
    for c in 0..x.channels {
        for r in 0..h {
            let src = &x.plane(c)[(y0 + r) * x.width + x0..(y0 + r) * x.width + x1];
            y.data[(c * h + r) * w..(c * h + r + 1) * w].copy_from_slice(src);
        }
    }
    y
}

/// Spatial padding by `[top, left, bottom, right]` with a constant or the nearest edge pixel.
pub fn pad(x: &FeatureMap, pads: [usize; 4], mode: PadMode) -> FeatureMap {
    let [t, l, b, r] = pads;
    let (h, w) = (x.height + t + b, x.width + l + r);
    let fill = match mode {
        PadMode::Constant(v) => v,
        PadMode::Edge => 0.0,
    };
    let mut y = FeatureMap { channels: x.channels, height: h, width: w, data: vec![fill; x.channels * h * w] };
    if x.height == 0 || x.width == 0 {
        return y;
    }
    for c in 0..x.channels {
        for r_out in 0..h {
            let r_in = r_out as isize - t as isize;
            let inside_r = r_in >= 0 && (r_in as usize) < x.height;
            for c_out in 0..w {
                let c_in = c_out as isize - l as isize;
                let inside = inside_r && c_in >= 0 && (c_in as usize) < x.width;
                let v = match (inside, mode) {
                    (true, _) => x.plane(c)[r_in as usize * x.width + c_in as usize],
                    (false, PadMode::Constant(v)) => v,
                    (false, PadMode::Edge) => {
                        let rr = r_in.clamp(0, x.height as isize - 1) as usize;
                        let cc = c_in.clamp(0, x.width as isize - 1) as usize;
                        x.plane(c)[rr * x.width + cc]
                    }
                };
                y.data[(c * h + r_out) * w + c_out] = v;
            }
        }
    }
    y
}

/// Nearest-neighbour upsampling: `y[r][c] = x[r / f][c / f]`.
pub fn upsample_nearest(x: &FeatureMap, f: usize) -> FeatureMap {
    let (h, w) = (x.height * f, x.width * f);
    let mut y = FeatureMap::zeros(x.channels, h, w);
    for c in 0..x.channels {
        for r in 0..h {
            for col in 0..w {
                y.data[(c * h + r) * w + col] = x.plane(c)[(r / f) * x.width + col / f];
            }
        }
    }
    y
}

/// Channel concatenation.
pub fn concat(xs: &[&FeatureMap]) -> Result<FeatureMap> {
    let (h, w) = (xs[0].height, xs[0].width);
    if xs.iter().any(|x| (x.height, x.width) != (h, w)) {
        return Err(Error::Mismatch(format!(
            "concat of maps with different sizes {:?}",
            xs.iter().map(|x| (x.height, x.width)).collect::<Vec<_>>()
        )));
    }
    let mut data = Vec::with_capacity(xs.iter().map(|x| x.data.len()).sum());
    for x in xs {
        data.extend_from_slice(&x.data);
    }
    Ok(FeatureMap { channels: xs.iter().map(|x| x.channels).sum(), height: h, width: w, data })
}

/// `x / ||x||_2` over channels per pixel; zero vectors stay zero.
pub fn l2_normalize(mut x: FeatureMap) -> FeatureMap {
    let n = x.height * x.width;
    let mut norm = vec![0.0f32; n];
    for c in 0..x.channels {
        for (s, v) in norm.iter_mut().zip(&x.data[c * n..(c + 1) * n]) {
            *s += v * v;
        }
    }
    norm.iter_mut().for_each(|s| *s = if *s > 0.0 { 1.0 / s.sqrt() } else { 0.0 });
    for c in 0..x.channels {
        for (v, s) in x.data[c * n..(c + 1) * n].iter_mut().zip(&norm) {
            *v *= s;
        }
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(c: usize, h: usize, w: usize) -> FeatureMap {
        let data = (0..c * h * w).map(|i| ((i * 37 % 101) as f32) / 50.0 - 1.0).collect();
        FeatureMap { channels: c, height: h, width: w, data }
    }

    /// Property: the row-sliced conv equals the textbook quadruple loop, with strides, dilation
    /// and asymmetric padding (tolerance 1e-5).
    #[test]
    fn conv_matches_direct_definition() {
        let x = ramp(2, 7, 9);
        let mut rng = uw_core::rng::Rng::new(3);
        for (stride, dil, pads) in [([1, 1], [1, 1], [1, 1, 1, 1]), ([2, 1], [1, 2], [0, 2, 1, 0]), ([1, 3], [2, 2], [2, 0, 2, 3])] {
            let c = Conv {
                out_channels: 3,
                in_channels: 2,
                kernel: [3, 2],
                stride,
                dilation: dil,
                pads,
                weight: (0..36).map(|_| rng.range(-1.0, 1.0) as f32).collect(),
                bias: vec![0.1, -0.2, 0.3],
                relu: false,
            };
            let y = conv2d(&x, &c).unwrap();
            for o in 0..3 {
                for oy in 0..y.height {
                    for ox in 0..y.width {
                        let mut s = c.bias[o];
                        for i in 0..2 {
                            for ky in 0..3 {
                                for kx in 0..2 {
                                    let iy = (oy * stride[0] + ky * dil[0]) as isize - pads[0] as isize;
                                    let ix = (ox * stride[1] + kx * dil[1]) as isize - pads[1] as isize;
                                    if iy >= 0 && ix >= 0 && (iy as usize) < 7 && (ix as usize) < 9 {
                                        s += c.weight[((o * 2 + i) * 3 + ky) * 2 + kx] * x.plane(i)[iy as usize * 9 + ix as usize];
                                    }
                                }
                            }
                        }
                        let got = y.data[(o * y.height + oy) * y.width + ox];
                        assert!((got - s).abs() < 1e-5, "{stride:?} {dil:?} {pads:?} at {o},{oy},{ox}: {got} vs {s}");
                    }
                }
            }
        }
    }

    /// Property: stride-1 2x2 pooling padded at the top-left then cropped keeps the size, and each
    /// output is the max of its 2x2 window (exact).
    #[test]
    fn pool_and_crop() {
        let x = ramp(1, 4, 5);
        let p = crop(&max_pool(&x, [2, 2], [1, 1], [1, 1, 1, 1]).unwrap(), [0, 0], [-1, -1]);
        assert_eq!((p.height, p.width), (4, 5));
        let at = |y: isize, c: isize| if y < 0 || c < 0 { f32::NEG_INFINITY } else { x.data[y as usize * 5 + c as usize] };
        for y in 0..4isize {
            for c in 0..5isize {
                let m = at(y, c).max(at(y - 1, c)).max(at(y, c - 1)).max(at(y - 1, c - 1));
                assert_eq!(p.data[(y * 5 + c) as usize], m);
            }
        }
    }

    /// Property: L2-normalised pixels have unit norm (1e-5), zero pixels stay zero.
    #[test]
    fn l2_unit_norm() {
        let mut x = ramp(3, 2, 2);
        for c in 0..3 {
            x.data[c * 4] = 0.0;
        }
        let y = l2_normalize(x);
        for p in 0..4 {
            let n: f32 = (0..3).map(|c| y.data[c * 4 + p].powi(2)).sum();
            assert!(if p == 0 { n == 0.0 } else { (n - 1.0).abs() < 1e-5 });
        }
    }
}

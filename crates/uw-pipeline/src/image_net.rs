//! What the segmentation U-Net ([`crate::segment::UnetSegmenter`]) and the texture restorer
//! ([`crate::texture::CnnRestorer`]) share: an image-to-image ONNX network on one backend,
//! the model's source (shipped or a file), its size constraint and the RGB encoding.
//!
//! # Model I/O contract
//! Input `[1, 3, H, W]` f32: `RGB / 255 − 0.5` per channel (R, G, B in that order); a stage may
//! also accept other channel counts of the same encoding ([`NetSpec::in_channels`]: the U-Net's
//! stereo form takes `[1, 6, H, W]`, the rectified left then right view). Output
//! `[1, C, H, W]` at the input's size (`C = 2` for the U-Net, 3 for the restorer). `H` and `W`
//! must be multiples of the network's downsampling factor ([`downsampling_factor`]: `2^n` for
//! `n` stride-2 layers on the deepest path); the stages edge-pad to it and crop the result.
//!
//! # Threads
//! As the learned matchers ([`crate::estimate::cnn`]): a pool of extractors behind a `Mutex`,
//! one taken per call, so one stage serves several pairs at once.

use std::path::PathBuf;
use std::sync::Mutex;

use crate::error::Result;
use image::RgbImage;
use uw_core::error::Error as CoreError;
use uw_gpu::{Backend, FeatureExtractor, Layer, Network, Tensor};

/// Where an image network's weights come from.
#[derive(Debug, Clone, PartialEq)]
pub enum ImageModel {
    /// The weights embedded at build time (`models/<name>/model.onnx`).
    Shipped,
    /// An ONNX file.
    File(PathBuf),
    /// A network built in Rust (tests, experiments).
    Network(Box<Network>),
}

impl ImageModel {
    /// `None`: the shipped model; else the ONNX file at `path`.
    pub fn from_path(path: Option<&std::path::Path>) -> Self {
        match path {
            Some(p) => ImageModel::File(p.to_path_buf()),
            None => ImageModel::Shipped,
        }
    }
}

/// The factor `[y, x]` that an input's height and width must be multiples of: the largest
/// product of strides (convolutions and pools) divided by upsampling factors along any path
/// from the input, at least 1. A U-Net with four stride-2 poolings gives `[16, 16]`.
pub fn downsampling_factor(net: &Network) -> Result<[usize; 2]> {
    net.validate().map_err(|e| CoreError::invalid("model", e.to_string()))?;
    // Scale of each value relative to the input (input / value size), per axis.
    let mut scale = vec![[1.0f64; 2]; net.num_values()];
    let mut most = [1.0f64; 2];
    for (i, n) in net.nodes.iter().enumerate() {
        let inp = n
            .inputs
            .iter()
            .map(|&v| scale[v])
            .fold([0.0f64; 2], |a, s| [a[0].max(s[0]), a[1].max(s[1])]);
        let s = match &n.layer {
            Layer::Conv(c) => [inp[0] * c.stride[0] as f64, inp[1] * c.stride[1] as f64],
            Layer::MaxPool(p) => [inp[0] * p.stride[0] as f64, inp[1] * p.stride[1] as f64],
            Layer::AvgPool(p) => [inp[0] * p.stride[0] as f64, inp[1] * p.stride[1] as f64],
            Layer::Upsample { factor, .. } => [inp[0] / *factor as f64, inp[1] / *factor as f64],
            Layer::Relu
            | Layer::Sigmoid
            | Layer::Softmax
            | Layer::Add
            | Layer::Mul
            | Layer::Concat
            | Layer::Crop { .. }
            | Layer::Pad { .. }
            | Layer::L2Normalize => inp,
        };
        most = [most[0].max(s[0]), most[1].max(s[1])];
        scale[i + 1] = s;
    }
    Ok(most.map(|m| (m.round() as usize).max(1)))
}

/// The smallest multiple of `m` that is at least `v`.
pub fn round_up(v: usize, m: usize) -> usize {
    v.div_ceil(m.max(1)) * m.max(1)
}

/// The `[1, 3, h, w]` input tensor (`RGB / 255 − 0.5`) of the window of `img` whose top-left
/// pixel is `(x0, y0)`; pixels beyond the image repeat its edge (edge padding).
pub fn rgb_tensor(img: &RgbImage, x0: i64, y0: i64, w: usize, h: usize) -> Tensor {
    views_tensor(&[img], x0, y0, w, h)
}

/// The `[1, 3·n, h, w]` input tensor of `n` views stacked as channels (view 0's R, G, B, then
/// view 1's, ...), each encoded and windowed as [`rgb_tensor`] does. The views are expected to
/// have one size (the stereo U-Net's rectified pair); each is edge-padded on its own.
pub fn views_tensor(views: &[&RgbImage], x0: i64, y0: i64, w: usize, h: usize) -> Tensor {
    let plane = w * h;
    let mut data = vec![0f32; 3 * views.len() * plane];
    for (k, img) in views.iter().enumerate() {
        let (iw, ih) = (img.width() as i64, img.height() as i64);
        let raw = img.as_raw();
        let out = &mut data[3 * k * plane..][..3 * plane];
        for y in 0..h {
            let sy = (y0 + y as i64).clamp(0, ih - 1) as usize;
            for x in 0..w {
                let sx = (x0 + x as i64).clamp(0, iw - 1) as usize;
                let p = &raw[3 * (sy * iw as usize + sx)..][..3];
                for c in 0..3 {
                    out[c * plane + y * w + x] = p[c] as f32 / 255.0 - 0.5;
                }
            }
        }
    }
    Tensor::new([1, 3 * views.len(), h, w], data).expect("3*n*h*w values")
}

/// An image network on a backend with its pool of extractors.
#[derive(Debug)]
pub struct ImageNet {
    net: Network,
    label: String,
    backend: Backend,
    requested: Backend,
    factor: [usize; 2],
    pool: Mutex<Vec<FeatureExtractor>>,
}

/// What a stage expects of its network, for loading and error messages.
#[derive(Debug, Clone, Copy)]
pub struct NetSpec {
    /// Stage name in messages (`segmentation U-Net`, `texture restorer`).
    pub what: &'static str,
    /// Folder under `models/` of the shipped weights.
    pub shipped: &'static str,
    /// The shipped ONNX bytes, if they were in the tree at build time.
    pub embedded: Option<&'static [u8]>,
    /// Input channel counts accepted (read from the model's declared input shape).
    pub in_channels: &'static [usize],
    /// What the input channels mean (for the error).
    pub in_meaning: &'static str,
    /// Output channels required.
    pub out_channels: usize,
    /// What the output channels mean (for the error).
    pub out_meaning: &'static str,
}

impl ImageNet {
    /// Loads `model` and prepares it on `backend`; errors name the file (or shipped model), what
    /// is wrong and the fix.
    pub fn load(spec: &NetSpec, model: &ImageModel, backend: Backend) -> Result<Self> {
        let (net, label) = match model {
            ImageModel::Shipped => {
                let Some(bytes) = spec.embedded else {
                    return Err(CoreError::invalid(
                        "model",
                        format!(
                            "the shipped {} weights models/{}/model.onnx were not in the source tree when this program was built; \
                             put them there and rebuild (`touch crates/uw-pipeline/build.rs` if the folder is new), or give an ONNX \
                             file (--model PATH.onnx)",
                            spec.what, spec.shipped
                        ),
                    ).into());
                };
                let net = Network::from_onnx_bytes(bytes).map_err(|e| {
                    CoreError::invalid(
                        "model",
                        format!(
                            "shipped {} models/{}/model.onnx: {e}; rebuild with a valid file",
                            spec.what, spec.shipped
                        ),
                    )
                })?;
                (net, format!("shipped:{}", spec.shipped))
            }
            ImageModel::File(p) => {
                let bytes = std::fs::read(p).map_err(|e| {
                    CoreError::invalid(
                        "model",
                        format!(
                            "{}: cannot read the ONNX file ({e}); give an existing file",
                            p.display()
                        ),
                    )
                })?;
                let mut net = Network::from_onnx_bytes(bytes).map_err(|e| {
                    CoreError::invalid(
                        "model",
                        format!("{}: not a usable {} ({e})", p.display(), spec.what),
                    )
                })?;
                if let Some(stem) = p.file_stem() {
                    net.name = stem.to_string_lossy().into_owned();
                }
                (net, p.display().to_string())
            }
            ImageModel::Network(n) => ((**n).clone(), format!("network:{}", n.name)),
        };
        Self::new(spec, net, label, backend)
    }

    fn new(spec: &NetSpec, net: Network, label: String, backend: Backend) -> Result<Self> {
        let channels =
            net.validate().map_err(|e| CoreError::invalid("model", format!("{label}: {e}")))?;
        if !spec.in_channels.contains(&net.input_channels) {
            return Err(CoreError::invalid(
                "model",
                format!(
                    "{label}: takes {} input channels; a {} takes {}",
                    net.input_channels, spec.what, spec.in_meaning
                ),
            )
            .into());
        }
        let out = channels[net.output];
        if out != spec.out_channels {
            return Err(CoreError::invalid(
                "model",
                format!(
                    "{label}: outputs {out} channels; a {} outputs {} ({})",
                    spec.what, spec.out_channels, spec.out_meaning
                ),
            )
            .into());
        }
        let factor = downsampling_factor(&net)?;
        let first = FeatureExtractor::new(net.clone(), backend)
            .map_err(|e| crate::Error::from_gpu("backend", label.clone(), backend, e))?;
        Ok(ImageNet {
            backend: first.backend(),
            requested: backend,
            net,
            label,
            factor,
            pool: Mutex::new(vec![first]),
        })
    }

    /// What the weights are: `shipped:<name>`, the file path, or `network:<name>`.
    pub fn label(&self) -> &str {
        &self.label
    }

    /// The backend in use (never `Auto`).
    pub fn backend(&self) -> Backend {
        self.backend
    }

    /// The backend asked for (may be `Auto`).
    pub fn requested_backend(&self) -> Backend {
        self.requested
    }

    /// The network.
    pub fn network(&self) -> &Network {
        &self.net
    }

    /// `[y, x]` multiples the input must have ([`downsampling_factor`]).
    pub fn factor(&self) -> [usize; 2] {
        self.factor
    }

    /// Input channels of the network (one of [`NetSpec::in_channels`]).
    pub fn input_channels(&self) -> usize {
        self.net.input_channels
    }

    /// Runs the network on `x` (`[1, C, H, W]`, multiples of [`Self::factor`]); checks that the
    /// output has the input's size.
    pub fn run(&self, x: &Tensor) -> Result<Tensor> {
        let taken = self.pool.lock().unwrap_or_else(|e| e.into_inner()).pop();
        let mut ex = match taken {
            Some(ex) => ex,
            None => FeatureExtractor::new(self.net.clone(), self.backend).map_err(|e| {
                crate::Error::from_gpu("backend", self.label.clone(), self.backend, e)
            })?,
        };
        let out = ex
            .extract(x)
            .map_err(|e| crate::Error::from_gpu("input", self.label.clone(), self.backend, e));
        self.pool.lock().unwrap_or_else(|e| e.into_inner()).push(ex);
        let out = out?;
        let [_, _, h, w] = x.shape();
        if out.height() != h || out.width() != w {
            return Err(CoreError::Mismatch(format!(
                "{}: returned a {}x{} map for a {w}x{h} input; an image network must keep the input's size",
                self.label,
                out.width(),
                out.height()
            )).into());
        }
        Ok(out)
    }

    /// `{"model", "backend", "backend_requested", "multiple"}` for reports.
    pub fn details(&self) -> serde_json::Value {
        serde_json::json!({
            "model": self.label,
            "backend": self.backend.name(),
            "backend_requested": self.requested.name(),
            "multiple": self.factor,
        })
    }
}

#[cfg(test)]
pub(crate) mod test_nets {
    //! Small networks built from the layers uw-gpu has, for the stages' tests.
    use uw_gpu::{Conv2d, Layer, MaxPool, Network, Node, Tensor, Upsample};

    fn conv1x1(
        c_in: usize,
        c_out: usize,
        f: impl Fn(usize, usize) -> f32,
        bias: Vec<f32>,
    ) -> Layer {
        Layer::Conv(Conv2d::same(
            Tensor::from_fn([c_out, c_in, 1, 1], |o, i, _, _| f(o, i)),
            bias,
            1,
            false,
        ))
    }

    /// A network whose output is `head(identity(x), pooled branch · 0)`: `pools` stride-2 max
    /// pools, upsampled back and concatenated with zero weight, so the factor is `2^pools` and the
    /// output is `head` applied to the input pixel alone. `head` maps the 3 input channels to
    /// `out` channels (weights `head(o, i)`, biases `bias`).
    pub fn pooled_identity(
        pools: usize,
        out: usize,
        head: impl Fn(usize, usize) -> f32,
        bias: Vec<f32>,
    ) -> Network {
        pooled_identity_in(3, pools, out, head, bias)
    }

    /// [`pooled_identity`] with `c_in` input channels (`head(o, i)` for `i < c_in`).
    pub fn pooled_identity_in(
        c_in: usize,
        pools: usize,
        out: usize,
        head: impl Fn(usize, usize) -> f32,
        bias: Vec<f32>,
    ) -> Network {
        let mut nodes = vec![Node {
            layer: conv1x1(c_in, c_in, |o, i| (o == i) as u8 as f32, vec![0.0; c_in]),
            inputs: vec![0],
        }];
        let mut v = 0;
        for _ in 0..pools {
            nodes.push(Node { layer: Layer::MaxPool(MaxPool::k2(2)), inputs: vec![v] });
            v = nodes.len();
        }
        for _ in 0..pools {
            nodes.push(Node {
                layer: Layer::Upsample { factor: 2, mode: Upsample::Nearest },
                inputs: vec![v],
            });
            v = nodes.len();
        }
        nodes.push(Node { layer: Layer::Concat, inputs: vec![1, v] });
        let cat = nodes.len();
        nodes.push(Node {
            layer: conv1x1(2 * c_in, out, |o, i| if i < c_in { head(o, i) } else { 0.0 }, bias),
            inputs: vec![cat],
        });
        let output = nodes.len();
        Network { name: "pooled-identity".into(), input_channels: c_in, nodes, output, onnx: None }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Four stride-2 pools give 16 on both axes; none gives 1; the edge padding repeats the last
    /// pixel.
    #[test]
    fn factor_counts_the_stride_two_layers_and_padding_repeats_the_edge() {
        let n4 = test_nets::pooled_identity(4, 3, |o, i| (o == i) as u8 as f32, vec![0.0; 3]);
        assert_eq!(downsampling_factor(&n4).unwrap(), [16, 16]);
        let n0 = test_nets::pooled_identity(0, 3, |o, i| (o == i) as u8 as f32, vec![0.0; 3]);
        assert_eq!(downsampling_factor(&n0).unwrap(), [1, 1]);
        assert_eq!(round_up(333, 16), 336);
        assert_eq!(round_up(320, 16), 320);
        let img = RgbImage::from_fn(3, 2, |x, y| image::Rgb([(10 * x + y) as u8, 0, 255]));
        let t = rgb_tensor(&img, -1, 0, 5, 3);
        // Row 2 repeats row 1, column 0 repeats column 0, column 4 repeats column 2.
        assert_eq!(t.at(0, 2, 4), 21.0 / 255.0 - 0.5);
        assert_eq!(t.at(0, 0, 0), -0.5);
        assert_eq!(t.at(2, 1, 1), 0.5);
        // Two views: channels 0-2 are the first view's, 3-5 the second's, same windowing.
        let other = RgbImage::from_fn(3, 2, |x, _| image::Rgb([0, (100 + x) as u8, 0]));
        let t2 = views_tensor(&[&img, &other], -1, 0, 5, 3);
        assert_eq!(t2.shape(), [1, 6, 3, 5]);
        assert_eq!(t2.at(0, 2, 4), t.at(0, 2, 4));
        assert_eq!(t2.at(4, 2, 4), 102.0 / 255.0 - 0.5);
        assert_eq!(t2.at(4, 0, 0), 100.0 / 255.0 - 0.5);
    }
}

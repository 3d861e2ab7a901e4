//! Declarative network specs: a small DAG of layers with their weights, loaded from ONNX (as
//! PyTorch exports it), written back to ONNX (so that ONNX Runtime runs exactly the same network),
//! or built with random weights for the three learned matchers.
//!
//! # The matchers (fully convolutional inference form)
//!
//! - **MC-CNN-fast**: `layers` x [3x3 conv, `channels` ch, pad 1, ReLU except after the last],
//!   then L2 normalisation over channels. A pixel's feature sees the 9x9 patch around it
//!   (4 layers), as the patch network does.
//! - **ms-cnn-lin / ms-cnn-fcn**: two branches of `layers` x [3x3 conv + BN + ReLU]: the
//!   high-resolution branch (dilation 1, pad 1) on the image, standing for the patch's centre crop;
//!   the low-resolution branch on a 2x2 max-pool with stride 1 of the image edge-padded by one
//!   row and column at the bottom and right (so pixel p pools rows/columns p..p+1 and the map keeps
//!   `H x W`) followed by dilation-2 convs (pad 2): the stride-2 pooling of the patch network
//!   becomes stride-1 pooling plus dilation-2 convolutions. A pixel's feature equals the patch
//!   network's feature of the 18x18 patch `[p-8, p+9]` (high branch: its 9x9 centre crop). Outputs are concatenated
//!   (high first). `ms-cnn-lin` L2-normalises the concatenation and compares by dot product;
//!   `ms-cnn-fcn` feeds the concatenated left and right features to a head of 1x1 convs
//!   ([`super::volume::FcnHead`]).
//!
//! Batch normalisation is folded into the preceding conv at load time:
//! `w' = w * g / sqrt(var + eps)`, `b' = (b - mean) * g / sqrt(var + eps) + beta`.

//! Declarative network specs: a small DAG of layers with their weights, loaded from ONNX (as
//! PyTorch exports it) or built with random weights for the three learned matchers. A network
//! loaded from ONNX keeps the bytes it was read from, so the ONNX Runtime backend runs the
//! user's file as given; one built here is written out by [`Network::to_onnx`] for it.
//!
//! # The matchers (fully convolutional inference form)
//!
//! - **MC-CNN-fast**: `layers` x [3x3 conv, `channels` ch, pad 1, ReLU except after the last],
//!   then L2 normalisation over channels. A pixel's feature sees the 9x9 patch around it
//!   (4 layers), as the patch network does.
//! - **ms-cnn-lin / ms-cnn-fcn**: two branches of `layers` x [3x3 conv + BN + ReLU]: the
//!   high-resolution branch (dilation 1, pad 1) on the image, standing for the patch's centre crop;
//!   the low-resolution branch on a 2x2 max-pool with stride 1 of the image edge-padded by one
//!   row and column at the bottom and right (so pixel p pools rows/columns p..p+1 and the map keeps
//!   `H x W`) followed by dilation-2 convs (pad 2): the stride-2 pooling of the patch network
//!   becomes stride-1 pooling plus dilation-2 convolutions. A pixel's feature equals the patch
//!   network's feature of the 18x18 patch `[p-8, p+9]` (high branch: its 9x9 centre crop). Outputs are concatenated
//!   (high first). `ms-cnn-lin` L2-normalises the concatenation and compares by dot product;
//!   `ms-cnn-fcn` feeds the concatenated left and right features to a head of 1x1 convs
//!   ([`crate::MlpHead`]).
//!
//! Batch normalisation is folded into the preceding conv at load time
//! ([`crate::fold_batch_norm`]): `w' = w * g / sqrt(var + eps)`, `b' = (b - mean) * g / sqrt(var + eps) + beta`.
//!
//! Import is bounded ([`crate::onnx::limits`]): kernels, strides, dilations, pads, resize
//! scales and channel counts outside the limits are refused with an error naming the node.

use std::collections::HashMap;
use std::sync::Arc;

use crate::error::{Error, Result, invalid, onnx as err};
use crate::onnx::{
    AttrValue, OnnxGraph, OnnxModel, OnnxNode, OnnxTensor, OnnxValueInfo, TensorData, limits,
};
use crate::ops::{
    AvgPool, BatchNorm, Conv2d, MAX_UPSAMPLE, MaxPool, PadMode, Upsample, fold_batch_norm,
};
use crate::tensor::Tensor;

/// One layer of a [`Network`].
#[derive(Debug, Clone, PartialEq)]
pub enum Layer {
    /// Convolution (+ ReLU); one input.
    Conv(Conv2d),
    /// `max(0, x)`; one input.
    Relu,
    /// Max pooling; padding counts as `-inf`. One input.
    MaxPool(MaxPool),
    /// Crop rows `[starts[0], ends[0])` and columns `[starts[1], ends[1])`, with ONNX `Slice`
    /// semantics: negative values count from the end, out-of-range values are clamped.
    Crop {
        /// Start row and column.
        starts: [i64; 2],
        /// End row and column (exclusive).
        ends: [i64; 2],
    },
    /// Upsampling by an integer factor (ONNX `Resize`: nearest with `asymmetric` + `floor`, or
    /// linear with `half_pixel`).
    Upsample {
        /// Factor on both axes (1..=16).
        factor: usize,
        /// Nearest or bilinear.
        mode: Upsample,
    },
    /// Concatenation along channels, inputs in order.
    Concat,
    /// Spatial padding (ONNX `Pad` on the two spatial axes): top, left, bottom, right.
    Pad {
        /// Rows/columns added: top, left, bottom, right.
        pads: [usize; 4],
        /// What the new pixels hold.
        mode: PadMode,
    },
    /// `x / max(||x||_2, L2_EPS)` over channels at each pixel (ONNX `LpNormalization`, `p = 2`,
    /// `axis = 1`; [`crate::ops::L2_EPS`]).
    L2Normalize,
    /// Average pooling without padding ([`AvgPool`] gives the formula; ONNX `AveragePool`).
    /// One input.
    AvgPool(AvgPool),
    /// Softmax over channels at each pixel (ONNX `Softmax` with `axis = 1`, opset >= 13;
    /// PyTorch `torch.softmax(x, 1)`): `out[c] = exp(x[c] - m) / sum_k exp(x[k] - m)` with
    /// `m = max_k x[k]` (the maximum cancels; it keeps `exp` finite). One input.
    Softmax,
    /// `1 / (1 + exp(-x))`, element-wise (ONNX `Sigmoid`). One input.
    Sigmoid,
    /// Element-wise sum of two values of the same shape (ONNX `Add` of two computed values,
    /// e.g. the residual `x + net(x)`; no broadcasting). Two inputs.
    Add,
    /// Element-wise product of two values of the same shape (ONNX `Mul` of two computed
    /// values, e.g. a gated output `gate * fill`; no broadcasting). Two inputs.
    Mul,
}

/// A node: a layer applied to earlier values. Value 0 is the network input; node `i` produces
/// value `i + 1`.
#[derive(Debug, Clone, PartialEq)]
pub struct Node {
    /// The layer.
    pub layer: Layer,
    /// Value ids of its inputs (each smaller than this node's own value id).
    pub inputs: Vec<usize>,
}

/// A feed-forward network on one `C x H x W` image (batch 1).
#[derive(Debug, Clone, PartialEq)]
pub struct Network {
    /// Name (e.g. `mc-cnn-fast`).
    pub name: String,
    /// Channels of the input.
    pub input_channels: usize,
    /// Nodes in topological order.
    pub nodes: Vec<Node>,
    /// Value id of the output.
    pub output: usize,
    /// The ONNX bytes this network was loaded from, exactly as given (the ONNX Runtime backend
    /// runs these); `None` for a network built in Rust.
    pub onnx: Option<Arc<[u8]>>,
}

/// The operators [`Network::from_onnx`] understands.
pub const SUPPORTED_OPS: &str = "Conv, BatchNormalization, Relu, MaxPool, AveragePool, Concat, Slice, Pad, Resize, Upsample, LpNormalization, Softmax, Sigmoid, Add, Mul, Identity, Dropout, Constant";

/// The learned matchers the project ships.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Matcher {
    /// Siamese 4-layer CNN, L2-normalised features, dot product.
    McCnnFast,
    /// Multi-scale CNN, L2-normalised features, dot product.
    MsCnnLin,
    /// Multi-scale CNN with a 1x1-conv similarity head.
    MsCnnFcn,
}

impl Matcher {
    /// The CLI / file name (`mc-cnn-fast`, `ms-cnn-lin`, `ms-cnn-fcn`).
    pub fn name(self) -> &'static str {
        match self {
            Matcher::McCnnFast => "mc-cnn-fast",
            Matcher::MsCnnLin => "ms-cnn-lin",
            Matcher::MsCnnFcn => "ms-cnn-fcn",
        }
    }
}

impl std::str::FromStr for Matcher {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "mc-cnn-fast" => Ok(Matcher::McCnnFast),
            "ms-cnn-lin" => Ok(Matcher::MsCnnLin),
            "ms-cnn-fcn" => Ok(Matcher::MsCnnFcn),
            _ => Err(invalid(
                "net",
                format!("unknown network `{s}`; use mc-cnn-fast, ms-cnn-lin or ms-cnn-fcn"),
            )),
        }
    }
}

impl Network {
    /// Number of values (input plus one per node).
    pub fn num_values(&self) -> usize {
        self.nodes.len() + 1
    }

    /// Checks that every node reads earlier values with the right channel counts and that the
    /// layer parameters are usable; returns the channel count of every value. Never panics,
    /// whatever the fields hold.
    pub fn validate(&self) -> Result<Vec<usize>> {
        let mut ch = vec![self.input_channels];
        if self.input_channels == 0 {
            return Err(invalid(&self.name, "the network input has zero channels"));
        }
        for (i, n) in self.nodes.iter().enumerate() {
            let vid = i + 1;
            let node = || format!("{} node {i}", self.name);
            if n.inputs.is_empty() || n.inputs.iter().any(|&v| v >= vid) {
                return Err(invalid(
                    node(),
                    format!("reads value ids {:?}, not all before it", n.inputs),
                ));
            }
            match n.layer {
                Layer::Concat => {}
                Layer::Add | Layer::Mul if n.inputs.len() != 2 => {
                    return Err(invalid(node(), format!("{:?} needs exactly two inputs", n.layer)));
                }
                Layer::Add | Layer::Mul => {}
                _ if n.inputs.len() != 1 => return Err(invalid(node(), "needs exactly one input")),
                _ => {}
            }
            let c_in = ch[n.inputs[0]];
            let c = match &n.layer {
                Layer::Conv(c) => {
                    let [o, ci, kh, kw] = c.weight.shape();
                    if ci != c_in {
                        return Err(invalid(
                            node(),
                            format!("conv expects {ci} input channels, gets {c_in}"),
                        ));
                    }
                    if c.bias.len() != o || [o, ci, kh, kw].contains(&0) {
                        return Err(invalid(
                            node(),
                            format!(
                                "conv weight {:?} / {} biases do not fit",
                                c.weight.shape(),
                                c.bias.len()
                            ),
                        ));
                    }
                    if c.stride.contains(&0) || c.dilation.contains(&0) {
                        return Err(invalid(node(), "zero stride or dilation"));
                    }
                    o
                }
                Layer::MaxPool(p) => {
                    if p.stride.contains(&0) || p.kernel.contains(&0) {
                        return Err(invalid(node(), "zero pool stride or kernel"));
                    }
                    c_in
                }
                Layer::Upsample { factor, .. } if *factor == 0 || *factor > MAX_UPSAMPLE => {
                    return Err(invalid(
                        node(),
                        format!("upsample factor {factor} (1..={MAX_UPSAMPLE})"),
                    ));
                }
                Layer::AvgPool(p) => {
                    p.output_shape([1, c_in, usize::MAX, usize::MAX])
                        .map_err(|e| invalid(node(), e.to_string()))?;
                    c_in
                }
                Layer::Add | Layer::Mul if ch[n.inputs[1]] != c_in => {
                    return Err(invalid(
                        node(),
                        format!(
                            "{:?} of {c_in} and {} channels (no broadcasting)",
                            n.layer, ch[n.inputs[1]]
                        ),
                    ));
                }
                Layer::Concat => n
                    .inputs
                    .iter()
                    .try_fold(0usize, |a, &v| a.checked_add(ch[v]))
                    .ok_or_else(|| invalid(node(), "channel count overflows"))?,
                _ => c_in,
            };
            ch.push(c);
        }
        if self.output >= ch.len() {
            return Err(invalid(
                &self.name,
                format!("output value {} does not exist", self.output),
            ));
        }
        Ok(ch)
    }

    /// Channels of the output.
    pub fn output_channels(&self) -> Result<usize> {
        Ok(self.validate()?[self.output])
    }

    /// Multiply-adds times two (FLOPs) of all convolutions on an `h x w` input, assuming the
    /// convs keep the spatial size (true for the matchers).
    pub fn conv_flops(&self, h: usize, w: usize) -> f64 {
        self.nodes
            .iter()
            .filter_map(|n| match &n.layer {
                Layer::Conv(c) => Some(2.0 * c.weight.data().len() as f64),
                _ => None,
            })
            .sum::<f64>()
            * (h * w) as f64
    }

    // ---- random-weight builders ----

    /// MC-CNN-fast with random weights (He-uniform, seeded): `layers` 3x3 convs of `channels`.
    pub fn mc_cnn_fast(input_channels: usize, channels: usize, layers: usize, seed: u64) -> Self {
        let mut rng = uw_core::rng::Rng::new(seed);
        let mut nodes = Vec::new();
        let mut c_in = input_channels;
        for l in 0..layers {
            nodes.push(Node {
                layer: Layer::Conv(random_conv(&mut rng, c_in, channels, 1, l + 1 < layers)),
                inputs: vec![l],
            });
            c_in = channels;
        }
        nodes.push(Node { layer: Layer::L2Normalize, inputs: vec![layers] });
        let output = nodes.len();
        Network {
            name: Matcher::McCnnFast.name().into(),
            input_channels,
            nodes,
            output,
            onnx: None,
        }
    }

    /// The multi-scale feature network with random weights (seeded): two branches of `layers`
    /// 3x3 conv + ReLU (BN already folded), concatenated; L2-normalised when `normalize`
    /// (ms-cnn-lin), raw for ms-cnn-fcn.
    pub fn ms_cnn(
        input_channels: usize,
        channels: usize,
        layers: usize,
        normalize: bool,
        seed: u64,
    ) -> Self {
        let mut rng = uw_core::rng::Rng::new(seed);
        let mut nodes = Vec::new();
        let push = |nodes: &mut Vec<Node>, layer, input| {
            nodes.push(Node { layer, inputs: vec![input] });
            nodes.len()
        };
        let mut v = 0;
        let mut c_in = input_channels;
        for _ in 0..layers {
            v = push(&mut nodes, Layer::Conv(random_conv(&mut rng, c_in, channels, 1, true)), v);
            c_in = channels;
        }
        let high = v;
        v = push(&mut nodes, Layer::Pad { pads: [0, 0, 1, 1], mode: PadMode::Edge }, 0);
        v = push(&mut nodes, Layer::MaxPool(MaxPool::k2(1)), v);
        c_in = input_channels;
        for _ in 0..layers {
            v = push(&mut nodes, Layer::Conv(random_conv(&mut rng, c_in, channels, 2, true)), v);
            c_in = channels;
        }
        nodes.push(Node { layer: Layer::Concat, inputs: vec![high, v] });
        let mut output = nodes.len();
        if normalize {
            output = push(&mut nodes, Layer::L2Normalize, output);
        }
        let name = if normalize { Matcher::MsCnnLin } else { Matcher::MsCnnFcn }.name();
        Network { name: name.into(), input_channels, nodes, output, onnx: None }
    }

    // ---- ONNX import ----

    /// Loads a network from an ONNX file (PyTorch export, opset 9 or later, batch 1); named after
    /// the file stem. Errors name the file.
    pub fn load_onnx(path: &std::path::Path) -> Result<Self> {
        let bytes =
            std::fs::read(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })?;
        let mut net = Self::from_onnx_bytes(bytes).map_err(|e| match e {
            Error::UnsupportedOps { .. } => e,
            e => Error::Format { path: path.to_path_buf(), reason: e.to_string() },
        })?;
        if let Some(stem) = path.file_stem() {
            net.name = stem.to_string_lossy().into_owned();
        }
        Ok(net)
    }

    /// Loads a network from ONNX bytes; the network keeps them ([`Network::onnx`]) for the ONNX
    /// Runtime backend.
    pub fn from_onnx_bytes(bytes: impl Into<Arc<[u8]>>) -> Result<Self> {
        let bytes: Arc<[u8]> = bytes.into();
        let mut net = Self::from_onnx(&OnnxModel::parse(&bytes)?)?;
        net.onnx = Some(bytes);
        Ok(net)
    }

    /// Builds a network from a parsed ONNX model: folds BatchNormalization into the preceding
    /// Conv and Relu into the Conv before it; refuses unknown operators, naming all of them, and
    /// parameters outside [`limits`], naming the node.
    pub fn from_onnx(model: &OnnxModel) -> Result<Self> {
        let g = &model.graph;
        let unknown: Vec<String> = {
            let mut u: Vec<String> = g
                .nodes
                .iter()
                .filter(|n| !(n.domain.is_empty() || n.domain == "ai.onnx"))
                .map(|n| format!("{}::{}", n.domain, n.op_type))
                .chain(
                    g.nodes
                        .iter()
                        .filter(|n| !SUPPORTED_OPS.split(", ").any(|s| s == n.op_type))
                        .map(|n| n.op_type.clone()),
                )
                .collect();
            u.sort();
            u.dedup();
            u
        };
        if !unknown.is_empty() {
            return Err(Error::UnsupportedOps { ops: unknown, supported: SUPPORTED_OPS });
        }
        // `Constant` nodes (PyTorch emits them for Slice bounds and Resize scales) are read up
        // front so that the name -> tensor map can borrow from one owner.
        let constant_values = g
            .nodes
            .iter()
            .filter(|n| n.op_type == "Constant")
            .map(|n| match (n.attr("value"), n.outputs.first()) {
                (Some(AttrValue::Tensor(t)), Some(out)) => {
                    Ok(OnnxTensor { name: out.clone(), ..t.clone() })
                }
                _ => Err(node_err(n, "only the `value` (tensor) form of Constant is supported")),
            })
            .collect::<Result<Vec<_>>>()?;
        let consts: HashMap<&str, &OnnxTensor> =
            g.initializers.iter().chain(&constant_values).map(|t| (t.name.as_str(), t)).collect();
        let data_inputs: Vec<&OnnxValueInfo> =
            g.inputs.iter().filter(|i| !consts.contains_key(i.name.as_str())).collect();
        let [input] = data_inputs.as_slice() else {
            return Err(err(format!(
                "expected exactly one image input, found {:?}",
                data_inputs.iter().map(|i| &i.name).collect::<Vec<_>>()
            )));
        };
        let input_channels = match input.dims.as_slice() {
            [_, Some(c), _, _] if *c > 0 && *c as u64 <= limits::MAX_CHANNELS as u64 => *c as usize,
            _ => {
                return Err(err(format!(
                    "input `{}` must be 4-D NCHW with a fixed channel count (1..={}), has dims {:?}",
                    input.name,
                    limits::MAX_CHANNELS,
                    input.dims
                )));
            }
        };
        let [output] = g.outputs.as_slice() else {
            return Err(err(format!("expected exactly one output, found {}", g.outputs.len())));
        };
        // Consumers of each value, to know whether a conv output may be fused with what follows.
        let mut uses: HashMap<&str, usize> = HashMap::new();
        for n in &g.nodes {
            for i in n.inputs.iter().filter(|i| !i.is_empty()) {
                *uses.entry(i.as_str()).or_default() += 1;
            }
        }
        *uses.entry(output.name.as_str()).or_default() += 1;

        let mut net =
            Network { name: g.name.clone(), input_channels, nodes: vec![], output: 0, onnx: None };
        let mut ids: HashMap<String, usize> = HashMap::from([(input.name.clone(), 0)]);
        let value = |ids: &HashMap<String, usize>, n: &OnnxNode, k: usize| -> Result<usize> {
            let name = n.inputs.get(k).ok_or_else(|| node_err(n, &format!("missing input {k}")))?;
            ids.get(name)
                .copied()
                .ok_or_else(|| node_err(n, &format!("input `{name}` is not a computed value")))
        };
        for n in &g.nodes {
            let out_name = n.outputs.first().ok_or_else(|| node_err(n, "no output"))?;
            // The conv producing this node's input, if only this node reads it (so it may be
            // folded or fused into that conv).
            let x_fusable = |ids: &HashMap<String, usize>| -> Option<usize> {
                let x = ids.get(n.inputs.first()?)?;
                let xname = n.inputs.first()?;
                (*x > 0 && uses.get(xname.as_str()).copied() == Some(1)).then_some(*x)
            };
            match n.op_type.as_str() {
                "Constant" => continue,
                "Identity" | "Dropout" => {
                    let x = value(&ids, n, 0)?;
                    ids.insert(out_name.clone(), x);
                    continue;
                }
                "Conv" => {
                    let x = value(&ids, n, 0)?;
                    let w = const_input(&consts, n, 1)?
                        .ok_or_else(|| node_err(n, "weight must be a constant"))?;
                    let [oc, ic, kh, kw] = match w.dims.as_slice() {
                        &[a, b, c, d] => [a, b, c, d].map(|v| usize::try_from(v).unwrap_or(0)),
                        _ => {
                            return Err(node_err(
                                n,
                                "only 2-D convolutions (4-D weights) are supported",
                            ));
                        }
                    };
                    if !(1..=limits::MAX_CHANNELS).contains(&oc)
                        || !(1..=limits::MAX_CHANNELS).contains(&ic)
                    {
                        return Err(node_err(
                            n,
                            &format!(
                                "weight dims {:?}: channels must be 1..={}",
                                w.dims,
                                limits::MAX_CHANNELS
                            ),
                        ));
                    }
                    if !(1..=limits::MAX_KERNEL).contains(&kh)
                        || !(1..=limits::MAX_KERNEL).contains(&kw)
                    {
                        return Err(node_err(
                            n,
                            &format!(
                                "weight dims {:?}: kernel must be 1..={} on each axis",
                                w.dims,
                                limits::MAX_KERNEL
                            ),
                        ));
                    }
                    if n.int("group", 1)? != 1 {
                        return Err(node_err(n, "group != 1 is not supported"));
                    }
                    let auto_pad = n.string("auto_pad", "NOTSET")?;
                    if auto_pad != "NOTSET" {
                        return Err(node_err(
                            n,
                            &format!(
                                "auto_pad={auto_pad} is not supported; export with explicit pads"
                            ),
                        ));
                    }
                    let ks = n.ints("kernel_shape", &[kh as i64, kw as i64])?;
                    if ks != [kh as i64, kw as i64] {
                        return Err(node_err(
                            n,
                            &format!(
                                "kernel_shape {ks:?} disagrees with the weight shape {:?}",
                                w.dims
                            ),
                        ));
                    }
                    let bias = match const_input(&consts, n, 2)? {
                        Some(b) if b.numel() == oc => b.f32s()?.to_vec(),
                        Some(b) => {
                            return Err(node_err(
                                n,
                                &format!(
                                    "bias `{}` has {} values for {oc} output channels",
                                    b.name,
                                    b.numel()
                                ),
                            ));
                        }
                        None => vec![0.0; oc],
                    };
                    let conv = Conv2d {
                        weight: Tensor::new([oc, ic, kh, kw], w.f32s()?.to_vec())?,
                        bias,
                        stride: pair(n, "strides", limits::MAX_STRIDE)?,
                        dilation: pair(n, "dilations", limits::MAX_DILATION)?,
                        pads: quad(n)?,
                        relu: false,
                    };
                    net.nodes.push(Node { layer: Layer::Conv(conv), inputs: vec![x] });
                }
                "BatchNormalization" => {
                    if n.int("training_mode", 0)? != 0
                        || n.outputs.iter().skip(1).any(|o| !o.is_empty())
                    {
                        return Err(node_err(
                            n,
                            "training-mode BatchNormalization; export the model in eval mode",
                        ));
                    }
                    let get = |k| -> Result<Vec<f32>> {
                        Ok(const_input(&consts, n, k)?
                            .ok_or_else(|| node_err(n, "parameters must be constants"))?
                            .f32s()?
                            .to_vec())
                    };
                    let bn = BatchNorm {
                        gamma: get(1)?,
                        beta: get(2)?,
                        mean: get(3)?,
                        var: get(4)?,
                        eps: n.float("epsilon", 1e-5)?,
                    };
                    let Some(x) = x_fusable(&ids) else {
                        return Err(node_err(
                            n,
                            "BatchNormalization must follow a Conv whose output it alone uses",
                        ));
                    };
                    let Layer::Conv(c) = &mut net.nodes[x - 1].layer else {
                        return Err(node_err(n, "BatchNormalization must follow a Conv"));
                    };
                    if c.relu {
                        return Err(node_err(n, "BatchNormalization after ReLU cannot be folded"));
                    }
                    *c = fold_batch_norm(c, &bn).map_err(|e| node_err(n, &e.to_string()))?;
                    ids.insert(out_name.clone(), x);
                    continue;
                }
                "Relu" => {
                    if let Some(x) = x_fusable(&ids)
                        && let Layer::Conv(c) = &mut net.nodes[x - 1].layer
                        && !c.relu
                    {
                        c.relu = true;
                        ids.insert(out_name.clone(), x);
                        continue;
                    }
                    let x = value(&ids, n, 0)?;
                    net.nodes.push(Node { layer: Layer::Relu, inputs: vec![x] });
                }
                "MaxPool" => {
                    let x = value(&ids, n, 0)?;
                    if n.outputs.len() > 1 && !n.outputs[1].is_empty() {
                        return Err(node_err(n, "MaxPool indices output is not supported"));
                    }
                    if n.int("ceil_mode", 0)? != 0 {
                        return Err(node_err(n, "ceil_mode=1 is not supported"));
                    }
                    if pair(n, "dilations", limits::MAX_DILATION)? != [1, 1] {
                        return Err(node_err(n, "dilated pooling is not supported"));
                    }
                    let auto_pad = n.string("auto_pad", "NOTSET")?;
                    if auto_pad != "NOTSET" {
                        return Err(node_err(n, &format!("auto_pad={auto_pad} is not supported")));
                    }
                    if n.attr("kernel_shape").is_none() {
                        return Err(node_err(n, "kernel_shape is required"));
                    }
                    let pool = MaxPool {
                        kernel: pair(n, "kernel_shape", limits::MAX_KERNEL)?,
                        stride: pair(n, "strides", limits::MAX_STRIDE)?,
                        pads: quad(n)?,
                    };
                    if pool.pads[0].max(pool.pads[2]) >= pool.kernel[0]
                        || pool.pads[1].max(pool.pads[3]) >= pool.kernel[1]
                    {
                        return Err(node_err(
                            n,
                            &format!(
                                "pads {:?} must be smaller than the window {:?}",
                                pool.pads, pool.kernel
                            ),
                        ));
                    }
                    net.nodes.push(Node { layer: Layer::MaxPool(pool), inputs: vec![x] });
                }
                "AveragePool" => {
                    let x = value(&ids, n, 0)?;
                    if n.int("ceil_mode", 0)? != 0 {
                        return Err(node_err(n, "ceil_mode=1 is not supported"));
                    }
                    if pair(n, "dilations", limits::MAX_DILATION)? != [1, 1] {
                        return Err(node_err(n, "dilated pooling is not supported"));
                    }
                    let auto_pad = n.string("auto_pad", "NOTSET")?;
                    if auto_pad != "NOTSET" && auto_pad != "VALID" {
                        return Err(node_err(
                            n,
                            &format!(
                                "auto_pad={auto_pad} is not supported (NOTSET with zero pads, or VALID)"
                            ),
                        ));
                    }
                    if n.attr("kernel_shape").is_none() {
                        return Err(node_err(n, "kernel_shape is required"));
                    }
                    // Without padding every window is full, so count_include_pad changes nothing.
                    if quad(n)? != [0; 4] {
                        return Err(node_err(
                            n,
                            "padded AveragePool is not supported (pads must be 0; count_include_pad is then irrelevant)",
                        ));
                    }
                    let pool = AvgPool {
                        kernel: pair(n, "kernel_shape", limits::MAX_KERNEL)?,
                        stride: pair(n, "strides", limits::MAX_STRIDE)?,
                    };
                    net.nodes.push(Node { layer: Layer::AvgPool(pool), inputs: vec![x] });
                }
                "Softmax" => {
                    let x = value(&ids, n, 0)?;
                    if model.default_opset() < 13 {
                        return Err(node_err(
                            n,
                            "Softmax before opset 13 normalises over all axes from `axis` on; export with opset >= 13",
                        ));
                    }
                    let axis = n.int("axis", -1)?;
                    if axis != 1 && axis != -3 {
                        return Err(node_err(
                            n,
                            &format!(
                                "axis={axis}: only softmax over channels (axis 1) is supported"
                            ),
                        ));
                    }
                    net.nodes.push(Node { layer: Layer::Softmax, inputs: vec![x] });
                }
                "Sigmoid" => {
                    let x = value(&ids, n, 0)?;
                    net.nodes.push(Node { layer: Layer::Sigmoid, inputs: vec![x] });
                }
                "Add" | "Mul" => {
                    let op = n.op_type.as_str();
                    if n.inputs.len() != 2 {
                        return Err(node_err(n, &format!("{op} needs two inputs")));
                    }
                    if let Some(c) = n.inputs.iter().find(|i| consts.contains_key(i.as_str())) {
                        return Err(node_err(
                            n,
                            &format!(
                                "{op} of the constant `{c}` is not supported; only two computed values of the same shape"
                            ),
                        ));
                    }
                    let inputs = vec![value(&ids, n, 0)?, value(&ids, n, 1)?];
                    let layer = if op == "Add" { Layer::Add } else { Layer::Mul };
                    net.nodes.push(Node { layer, inputs });
                }
                "Concat" => {
                    let axis = n.int("axis", 1)?;
                    if axis != 1 && axis != -3 {
                        return Err(node_err(
                            n,
                            "only concatenation along channels (axis 1) is supported",
                        ));
                    }
                    let inputs = (0..n.inputs.len())
                        .map(|k| value(&ids, n, k))
                        .collect::<Result<Vec<_>>>()?;
                    net.nodes.push(Node { layer: Layer::Concat, inputs });
                }
                "Slice" => {
                    let x = value(&ids, n, 0)?;
                    let ints = |k: usize, attr: &str| -> Result<Option<Vec<i64>>> {
                        if model.default_opset() < 10 {
                            return n.attr(attr).map(|_| n.ints(attr, &[])).transpose();
                        }
                        const_input(&consts, n, k)?
                            .map(|t| t.i64s().map(<[i64]>::to_vec))
                            .transpose()
                    };
                    let starts =
                        ints(1, "starts")?.ok_or_else(|| node_err(n, "starts must be constant"))?;
                    let ends =
                        ints(2, "ends")?.ok_or_else(|| node_err(n, "ends must be constant"))?;
                    let axes =
                        ints(3, "axes")?.unwrap_or_else(|| (0..starts.len() as i64).collect());
                    let steps = if model.default_opset() < 10 { None } else { ints(4, "steps")? };
                    if steps.as_ref().is_some_and(|s| s.iter().any(|&s| s != 1)) {
                        return Err(node_err(n, "Slice steps other than 1 are not supported"));
                    }
                    if axes.len() != starts.len() || ends.len() != starts.len() {
                        return Err(node_err(n, "starts, ends and axes must have the same length"));
                    }
                    let (mut s, mut e) = ([0i64, 0], [i64::MAX, i64::MAX]);
                    for ((&a, &st), &en) in axes.iter().zip(&starts).zip(&ends) {
                        match a {
                            2 | -2 => (s[0], e[0]) = (st, en),
                            3 | -1 => (s[1], e[1]) = (st, en),
                            _ => {
                                return Err(node_err(
                                    n,
                                    "only spatial slicing (axes 2 and 3) is supported",
                                ));
                            }
                        }
                    }
                    net.nodes
                        .push(Node { layer: Layer::Crop { starts: s, ends: e }, inputs: vec![x] });
                }
                "Pad" => {
                    let x = value(&ids, n, 0)?;
                    let mode = n.string("mode", "constant")?;
                    let (pads, cval) = if model.default_opset() < 11 {
                        (n.ints("pads", &[])?, n.float("value", 0.0)?)
                    } else {
                        let p = const_input(&consts, n, 1)?
                            .ok_or_else(|| node_err(n, "pads must be a constant"))?
                            .i64s()?
                            .to_vec();
                        let v = match const_input(&consts, n, 2)? {
                            Some(t) => t.f32s()?.first().copied().unwrap_or(0.0),
                            None => 0.0,
                        };
                        if const_input(&consts, n, 3)?.is_some() {
                            return Err(node_err(
                                n,
                                "the axes input is not supported; pad all four axes",
                            ));
                        }
                        (p, v)
                    };
                    let [0, 0, t, l, 0, 0, b, r] = pads.as_slice().try_into().unwrap_or([1; 8])
                    else {
                        return Err(node_err(
                            n,
                            &format!(
                                "pads {pads:?}: only spatial padding of a 4-D tensor is supported"
                            ),
                        ));
                    };
                    let pads = [t, l, b, r]
                        .map(|v| usize::try_from(v).ok().filter(|&v| v <= limits::MAX_PAD));
                    let [Some(t), Some(l), Some(b), Some(r)] = pads else {
                        return Err(node_err(
                            n,
                            &format!(
                                "pads {:?}: each must be 0..={} (negative pads crop; use Slice)",
                                [t, l, b, r],
                                limits::MAX_PAD
                            ),
                        ));
                    };
                    let mode = match mode.as_str() {
                        "constant" => PadMode::Constant(cval),
                        "edge" => PadMode::Edge,
                        other => {
                            return Err(node_err(
                                n,
                                &format!("mode={other} is not supported (constant, edge)"),
                            ));
                        }
                    };
                    net.nodes.push(Node {
                        layer: Layer::Pad { pads: [t, l, b, r], mode },
                        inputs: vec![x],
                    });
                }
                "Resize" | "Upsample" => {
                    let x = value(&ids, n, 0)?;
                    let mode = match n.string("mode", "nearest")?.as_str() {
                        "nearest" => Upsample::Nearest,
                        "linear" | "bilinear" => Upsample::Bilinear,
                        other => {
                            return Err(node_err(
                                n,
                                &format!("mode={other} is not supported; use nearest or linear"),
                            ));
                        }
                    };
                    if n.op_type == "Resize" {
                        let ctm = n.string("coordinate_transformation_mode", "half_pixel")?;
                        let nm = n.string("nearest_mode", "round_prefer_floor")?;
                        // With an integer factor, nearest asymmetric+floor is exact replication
                        // (what PyTorch exports for `interpolate(mode="nearest")`); linear
                        // half_pixel is `align_corners=False` (pytorch_half_pixel equals it
                        // for outputs longer than one pixel, always the case for factor >= 2).
                        let ok = match mode {
                            Upsample::Nearest => ctm == "asymmetric" && nm == "floor",
                            Upsample::Bilinear => {
                                ctm == "half_pixel" || ctm == "pytorch_half_pixel"
                            }
                        };
                        if !ok {
                            return Err(node_err(
                                n,
                                &format!(
                                    "coordinate_transformation_mode={ctm}, nearest_mode={nm}: only nearest asymmetric + floor, or linear half_pixel"
                                ),
                            ));
                        }
                    }
                    let scales_idx = if n.op_type == "Resize" { 2 } else { 1 };
                    let scales = const_input(&consts, n, scales_idx)?
                        .filter(|t| t.numel() > 0)
                        .ok_or_else(|| {
                            node_err(n, "scales must be a constant (sizes are not supported)")
                        })?
                        .f32s()?
                        .to_vec();
                    let f = match scales.as_slice() {
                        [1.0, 1.0, a, b]
                            if a == b
                                && (1.0..=MAX_UPSAMPLE as f32).contains(a)
                                && a.fract() == 0.0 =>
                        {
                            *a as usize
                        }
                        _ => {
                            return Err(node_err(
                                n,
                                &format!(
                                    "scales {scales:?}: only [1, 1, k, k] with integer k in 1..={MAX_UPSAMPLE}"
                                ),
                            ));
                        }
                    };
                    net.nodes
                        .push(Node { layer: Layer::Upsample { factor: f, mode }, inputs: vec![x] });
                }
                "LpNormalization" => {
                    let x = value(&ids, n, 0)?;
                    if n.int("p", 2)? != 2 || ![1, -3].contains(&n.int("axis", -1)?) {
                        return Err(node_err(n, "only p=2 over axis 1 (channels) is supported"));
                    }
                    net.nodes.push(Node { layer: Layer::L2Normalize, inputs: vec![x] });
                }
                other => return Err(node_err(n, &format!("operator {other} not handled"))),
            }
            ids.insert(out_name.clone(), net.nodes.len());
        }
        net.output = *ids
            .get(&output.name)
            .ok_or_else(|| err(format!("output `{}` is not produced by any node", output.name)))?;
        net.validate()?;
        Ok(net)
    }

    // ---- ONNX export ----

    /// Writes the network as an ONNX model (opset 17): input `image` `[1, C, H, W]` with
    /// symbolic H and W, output `features`.
    pub fn to_onnx(&self) -> OnnxModel {
        let mut g = OnnxGraph { name: self.name.clone(), ..Default::default() };
        let vname = |v: usize| if v == 0 { "image".to_string() } else { format!("v{v}") };
        let int_t = |name: String, v: Vec<i64>| OnnxTensor {
            name,
            dims: vec![v.len() as i64],
            data: TensorData::I64(v),
        };
        for (i, n) in self.nodes.iter().enumerate() {
            let out = vname(i + 1);
            let ins: Vec<String> = n.inputs.iter().map(|&v| vname(v)).collect();
            let mut node = |op: &str,
                            inputs: Vec<String>,
                            output: String,
                            attributes: Vec<(String, AttrValue)>| {
                g.nodes.push(OnnxNode {
                    name: format!("n{}_{op}", i + 1),
                    op_type: op.into(),
                    domain: String::new(),
                    inputs,
                    outputs: vec![output],
                    attributes,
                })
            };
            let ints = |v: &[usize]| AttrValue::Ints(v.iter().map(|&x| x as i64).collect());
            match &n.layer {
                Layer::Conv(c) => {
                    let (w, b) = (format!("w{}", i + 1), format!("b{}", i + 1));
                    let conv_out = if c.relu { format!("{out}_pre") } else { out.clone() };
                    node(
                        "Conv",
                        vec![ins[0].clone(), w.clone(), b.clone()],
                        conv_out.clone(),
                        vec![
                            ("kernel_shape".into(), ints(&c.kernel())),
                            ("strides".into(), ints(&c.stride)),
                            ("dilations".into(), ints(&c.dilation)),
                            ("pads".into(), ints(&c.pads)),
                            ("group".into(), AttrValue::Int(1)),
                        ],
                    );
                    if c.relu {
                        node("Relu", vec![conv_out], out, vec![]);
                    }
                    let dims = c.weight.shape().iter().map(|&d| d as i64).collect();
                    g.initializers.push(OnnxTensor {
                        name: w,
                        dims,
                        data: TensorData::F32(c.weight.data().to_vec()),
                    });
                    g.initializers.push(OnnxTensor {
                        name: b,
                        dims: vec![c.bias.len() as i64],
                        data: TensorData::F32(c.bias.clone()),
                    });
                }
                Layer::Relu => node("Relu", ins, out, vec![]),
                Layer::MaxPool(p) => node(
                    "MaxPool",
                    ins,
                    out,
                    vec![
                        ("kernel_shape".into(), ints(&p.kernel)),
                        ("strides".into(), ints(&p.stride)),
                        ("pads".into(), ints(&p.pads)),
                    ],
                ),
                Layer::Crop { starts, ends } => {
                    let names: Vec<String> = ["starts", "ends", "axes"]
                        .iter()
                        .map(|s| format!("{s}{}", i + 1))
                        .collect();
                    g.initializers.push(int_t(names[0].clone(), starts.to_vec()));
                    g.initializers.push(int_t(names[1].clone(), ends.to_vec()));
                    g.initializers.push(int_t(names[2].clone(), vec![2, 3]));
                    let mut inputs = ins;
                    inputs.extend(names);
                    node("Slice", inputs, out, vec![]);
                }
                Layer::Upsample { factor, mode } => {
                    let s = format!("scales{}", i + 1);
                    let f = *factor as f32;
                    g.initializers.push(OnnxTensor {
                        name: s.clone(),
                        dims: vec![4],
                        data: TensorData::F32(vec![1.0, 1.0, f, f]),
                    });
                    let text = |v: &str| AttrValue::String(v.as_bytes().to_vec());
                    let attributes = match mode {
                        Upsample::Nearest => vec![
                            ("mode".into(), text("nearest")),
                            ("coordinate_transformation_mode".into(), text("asymmetric")),
                            ("nearest_mode".into(), text("floor")),
                        ],
                        Upsample::Bilinear => vec![
                            ("mode".into(), text("linear")),
                            ("coordinate_transformation_mode".into(), text("half_pixel")),
                        ],
                    };
                    node("Resize", vec![ins[0].clone(), String::new(), s], out, attributes);
                }
                Layer::Concat => node("Concat", ins, out, vec![("axis".into(), AttrValue::Int(1))]),
                Layer::Pad { pads, mode } => {
                    let p = format!("pads{}", i + 1);
                    let [t, l, b, r] = pads.map(|v| v as i64);
                    g.initializers.push(int_t(p.clone(), vec![0, 0, t, l, 0, 0, b, r]));
                    let mut inputs = vec![ins[0].clone(), p];
                    let mode_name = match mode {
                        PadMode::Constant(v) => {
                            let c = format!("pad_value{}", i + 1);
                            g.initializers.push(OnnxTensor {
                                name: c.clone(),
                                dims: vec![],
                                data: TensorData::F32(vec![*v]),
                            });
                            inputs.push(c);
                            "constant"
                        }
                        PadMode::Edge => "edge",
                    };
                    node(
                        "Pad",
                        inputs,
                        out,
                        vec![("mode".into(), AttrValue::String(mode_name.as_bytes().to_vec()))],
                    );
                }
                Layer::L2Normalize => node(
                    "LpNormalization",
                    ins,
                    out,
                    vec![("axis".into(), AttrValue::Int(1)), ("p".into(), AttrValue::Int(2))],
                ),
                Layer::AvgPool(p) => node(
                    "AveragePool",
                    ins,
                    out,
                    vec![
                        ("kernel_shape".into(), ints(&p.kernel)),
                        ("strides".into(), ints(&p.stride)),
                        ("pads".into(), ints(&[0; 4])),
                    ],
                ),
                Layer::Softmax => {
                    node("Softmax", ins, out, vec![("axis".into(), AttrValue::Int(1))])
                }
                Layer::Sigmoid => node("Sigmoid", ins, out, vec![]),
                Layer::Add => node("Add", ins, out, vec![]),
                Layer::Mul => node("Mul", ins, out, vec![]),
            }
        }
        let out_name = vname(self.output);
        // ONNX wants the graph output to be a node output; the identity covers output = input.
        g.nodes.push(OnnxNode {
            name: "output".into(),
            op_type: "Identity".into(),
            domain: String::new(),
            inputs: vec![out_name],
            outputs: vec!["features".into()],
            attributes: vec![],
        });
        g.inputs.push(OnnxValueInfo {
            name: "image".into(),
            elem_type: 1,
            dims: vec![Some(1), Some(self.input_channels as i64), None, None],
        });
        g.outputs.push(OnnxValueInfo {
            name: "features".into(),
            elem_type: 1,
            dims: vec![Some(1), None, None, None],
        });
        OnnxModel {
            ir_version: 8,
            opsets: vec![(String::new(), 17)],
            producer_name: "uw-gpu".into(),
            graph: g,
        }
    }
}

fn node_err(n: &OnnxNode, msg: &str) -> Error {
    err(format!("node `{}` ({}): {msg}", n.name, n.op_type))
}

fn const_input<'a>(
    consts: &HashMap<&str, &'a OnnxTensor>,
    n: &OnnxNode,
    k: usize,
) -> Result<Option<&'a OnnxTensor>> {
    match n.inputs.get(k) {
        None => Ok(None),
        Some(name) if name.is_empty() => Ok(None),
        Some(name) => consts
            .get(name.as_str())
            .copied()
            .map(Some)
            .ok_or_else(|| node_err(n, &format!("input `{name}` must be a constant"))),
    }
}

/// A two-value attribute (default `[1, 1]`), each in `1..=max`.
fn pair(n: &OnnxNode, name: &str, max: usize) -> Result<[usize; 2]> {
    match n.ints(name, &[1, 1])?.as_slice() {
        &[a, b] if (1..=max as i64).contains(&a) && (1..=max as i64).contains(&b) => {
            Ok([a as usize, b as usize])
        }
        v => Err(node_err(n, &format!("{name} {v:?}: need two values in 1..={max}"))),
    }
}

/// The `pads` attribute (default zeros), each in `0..=MAX_PAD`.
fn quad(n: &OnnxNode) -> Result<[usize; 4]> {
    let max = limits::MAX_PAD as i64;
    match n.ints("pads", &[0, 0, 0, 0])?.as_slice() {
        &[a, b, c, d] if [a, b, c, d].iter().all(|v| (0..=max).contains(v)) => {
            Ok([a, b, c, d].map(|v| v as usize))
        }
        v => Err(node_err(n, &format!("pads {v:?}: need four values in 0..={max}"))),
    }
}

fn random_conv(
    rng: &mut uw_core::rng::Rng,
    c_in: usize,
    c_out: usize,
    dilation: usize,
    relu: bool,
) -> Conv2d {
    // He-uniform keeps activations of a deep random ReLU stack in a sane range.
    let bound = (6.0 / (c_in * 9) as f64).sqrt();
    let weight = Tensor::from_fn([c_out, c_in, 3, 3], |_, _, _, _| rng.range(-bound, bound) as f32);
    let bias = (0..c_out).map(|_| rng.range(-0.1, 0.1) as f32).collect();
    Conv2d::same(weight, bias, dilation, relu)
}

//! The wgpu backend of [`super::FeatureExtractor`]: a [`Network`] mapped onto the WGSL kernels of
//! [`crate::gpu`] / [`crate::device`] (conv2d, 2x2 max-pool, centre crop, concat, upsample,
//! L2 normalisation), and the matching cost volume on the same device.
//!
//! The mapping is checked when the extractor is built: square convs with stride 1 and equal
//! padding on all sides, 2x2 max-pools with stride 1 or 2 and no padding, crops that are centre
//! crops, nearest upsampling, and `Pad` only on the network input (done on the host before the
//! upload; it is one grey image).

use std::sync::Arc;

use super::error::{NetError, Result};
use super::net::{Layer, Network};
use super::reference::{self, FeatureMap};
use crate::device::{GpuContext, GpuTensor};
use crate::ops::{Conv2d, Upsample};
use crate::tensor::Tensor;

const BACKEND: &str = "wgpu";

fn gpu_err(e: crate::error::GpuError) -> NetError {
    NetError::Backend { backend: BACKEND, reason: e.to_string() }
}

fn unsupported(i: usize, what: &str) -> NetError {
    NetError::BackendUnavailable {
        backend: BACKEND,
        reason: format!("node {i}: {what} has no wgpu kernel; use the ort or cpu backend for this network"),
    }
}

/// Opens the default adapter (a real GPU, or lavapipe).
pub fn context() -> Result<Arc<GpuContext>> {
    GpuContext::new().map(Arc::new).map_err(|e| NetError::BackendUnavailable { backend: BACKEND, reason: e.to_string() })
}

/// Whether a hardware GPU (not a software rasteriser such as lavapipe) is present.
pub fn real_gpu_present() -> bool {
    GpuContext::new().is_ok_and(|g| g.info().device_type != "Cpu")
}

/// A network prepared for the GPU.
pub struct WgpuNetwork {
    ctx: Arc<GpuContext>,
    net: Network,
    convs: Vec<Option<Conv2d>>,
}

impl std::fmt::Debug for WgpuNetwork {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WgpuNetwork").field("device", &self.ctx.info().name).field("net", &self.net.name).finish()
    }
}

pub(crate) fn to_tensor(x: &FeatureMap) -> Result<Tensor> {
    Tensor::new([1, x.channels, x.height, x.width], x.data.clone()).map_err(gpu_err)
}

pub(crate) fn from_tensor(t: Tensor) -> FeatureMap {
    let [_, c, h, w] = t.shape();
    FeatureMap { channels: c, height: h, width: w, data: t.into_data() }
}

impl WgpuNetwork {
    /// Checks that every layer maps onto a kernel and converts the convs.
    pub fn new(ctx: Arc<GpuContext>, net: &Network) -> Result<Self> {
        net.validate()?;
        let mut convs = Vec::with_capacity(net.nodes.len());
        for (i, n) in net.nodes.iter().enumerate() {
            let conv = match &n.layer {
                Layer::Conv(c) => {
                    let [p, ..] = c.pads;
                    if c.kernel[0] != c.kernel[1] || c.kernel[0] % 2 == 0 {
                        return Err(unsupported(i, &format!("a {:?} kernel (square, odd only)", c.kernel)));
                    }
                    if c.stride != [1, 1] || c.dilation[0] != c.dilation[1] || c.pads.iter().any(|&q| q != p) {
                        return Err(unsupported(i, "a strided, anisotropically dilated or unevenly padded conv"));
                    }
                    let k = c.kernel[0];
                    let weight = Tensor::new([c.out_channels, c.in_channels, k, k], c.weight.clone()).map_err(gpu_err)?;
                    Some(Conv2d { weight, bias: c.bias.clone(), dilation: c.dilation[0], pad: p, relu: c.relu })
                }
                Layer::MaxPool { kernel, stride, pads } => {
                    if *kernel != [2, 2] || stride[0] != stride[1] || ![1, 2].contains(&stride[0]) || *pads != [0; 4] {
                        return Err(unsupported(i, "a max-pool other than 2x2, stride 1 or 2, unpadded"));
                    }
                    None
                }
                Layer::Pad { .. } if n.inputs != [0] => return Err(unsupported(i, "padding of an intermediate value")),
                Layer::Relu => return Err(unsupported(i, "a ReLU not after a conv")),
                _ => None,
            };
            convs.push(conv);
        }
        Ok(WgpuNetwork { ctx, net: net.clone(), convs })
    }

    /// The device context.
    pub fn context(&self) -> &Arc<GpuContext> {
        &self.ctx
    }

    /// Runs the network; the result stays on the device.
    pub fn run_on_device(&self, x: &FeatureMap) -> Result<GpuTensor> {
        let g = &*self.ctx;
        let mut values: Vec<Option<GpuTensor>> = vec![None; self.net.num_values()];
        values[0] = Some(g.upload(&to_tensor(x)?).map_err(gpu_err)?);
        // Host-side padding of the input, uploaded once per Pad node.
        let mut padded: Vec<Option<GpuTensor>> = vec![None; self.net.num_values()];
        for (i, n) in self.net.nodes.iter().enumerate() {
            if let Layer::Pad { pads, mode } = n.layer {
                padded[i + 1] = Some(g.upload(&to_tensor(&reference::pad(x, pads, mode))?).map_err(gpu_err)?);
            }
        }
        for (i, n) in self.net.nodes.iter().enumerate() {
            let get = |v: usize| values[v].as_ref().expect("computed before use");
            let a = get(n.inputs[0]);
            let y = match &n.layer {
                Layer::Conv(_) => g.conv2d(a, self.convs[i].as_ref().expect("converted")),
                Layer::MaxPool { stride, .. } => g.maxpool2x2(a, stride[0]),
                Layer::Crop { starts, ends } => {
                    let [_, _, h, w] = a.shape();
                    let (y0, y1) = reference::slice_bounds(starts[0], ends[0], h);
                    let (x0, x1) = reference::slice_bounds(starts[1], ends[1], w);
                    let (ch, cw) = (y1 - y0, x1 - x0);
                    if (y0, x0) != ((h - ch) / 2, (w - cw) / 2) {
                        return Err(unsupported(i, "a crop that is not a centre crop"));
                    }
                    g.center_crop(a, ch, cw)
                }
                Layer::Upsample { factor } => g.upsample(a, *factor, Upsample::Nearest),
                Layer::Concat => {
                    let mut acc = a.clone();
                    for &v in &n.inputs[1..] {
                        acc = g.concat(&acc, get(v)).map_err(gpu_err)?;
                    }
                    Ok(acc)
                }
                // A zero vector stays zero with eps > 0; any non-zero norm is far above 1e-30.
                Layer::L2Normalize => g.l2_normalize(a, 1e-30),
                Layer::Pad { .. } => Ok(padded[i + 1].take().expect("uploaded above")),
                Layer::Relu => unreachable!("refused in new"),
            }
            .map_err(gpu_err)?;
            values[i + 1] = Some(y);
        }
        Ok(values[self.net.output].take().expect("output computed"))
    }

    /// Runs the network and reads the features back.
    pub fn run(&self, x: &FeatureMap) -> Result<FeatureMap> {
        let y = self.run_on_device(x)?;
        Ok(from_tensor(self.ctx.download(&y).map_err(gpu_err)?))
    }
}

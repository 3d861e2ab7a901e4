//! A [`Network`] mapped onto the WGSL kernels (conv2d, 2x2 max-pool, average pool, crop, concat,
//! upsample, L2 normalisation, softmax over channels, ReLU, sigmoid, add); the wgpu engine of
//! [`crate::FeatureExtractor`].
//!
//! The mapping is checked when the network is prepared: convs the GPU conv runs
//! ([`super::kernels::gpu_conv_shape`]), 2x2 max-pools with stride 1 or 2 and no padding, and
//! `Pad` only on the network input (done on the host before the upload; it is one grey image).
//! Anything else is refused with an error naming the node and pointing to the `ort` or `cpu`
//! backend.

use std::sync::Arc;

use super::device::{GpuContext, GpuTensor};
use super::kernels::gpu_conv_shape;
use crate::cpu;
use crate::error::{Error, Result};
use crate::net::{Layer, Network};
use crate::ops::L2_EPS;
use crate::tensor::Tensor;

fn unsupported(net: &Network, i: usize, what: &str) -> Error {
    Error::BackendUnavailable {
        backend: "wgpu",
        reason: format!(
            "`{}` node {i}: {what} has no wgpu kernel; use the ort or cpu backend for this network",
            net.name
        ),
    }
}

/// A network prepared for the GPU.
pub struct WgpuNetwork {
    ctx: Arc<GpuContext>,
    net: Network,
}

impl std::fmt::Debug for WgpuNetwork {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WgpuNetwork")
            .field("device", &self.ctx.info().name)
            .field("net", &self.net.name)
            .finish()
    }
}

impl WgpuNetwork {
    /// Checks that every layer maps onto a kernel.
    pub fn new(ctx: Arc<GpuContext>, net: &Network) -> Result<Self> {
        net.validate()?;
        for (i, n) in net.nodes.iter().enumerate() {
            match &n.layer {
                Layer::Conv(c) => {
                    gpu_conv_shape(c).map_err(|e| unsupported(net, i, &e.to_string()))?;
                }
                Layer::MaxPool(p)
                    if p.kernel != [2, 2]
                        || p.stride[0] != p.stride[1]
                        || !(1..=2).contains(&p.stride[0])
                        || p.pads != [0; 4] =>
                {
                    return Err(unsupported(
                        net,
                        i,
                        "a max-pool other than 2x2, stride 1 or 2, unpadded",
                    ));
                }
                Layer::Pad { .. } if n.inputs != [0] => {
                    return Err(unsupported(net, i, "padding of an intermediate value"));
                }
                _ => {}
            }
        }
        Ok(WgpuNetwork { ctx, net: net.clone() })
    }

    /// The device context.
    pub fn context(&self) -> &Arc<GpuContext> {
        &self.ctx
    }

    /// Runs the network; the result stays on the device.
    pub fn run_on_device(&self, x: &Tensor) -> Result<GpuTensor> {
        let g = &*self.ctx;
        let net = &self.net;
        if x.channels() != net.input_channels {
            return Err(crate::error::invalid(
                "input",
                format!(
                    "network `{}` takes {} channels, input has {}",
                    net.name,
                    net.input_channels,
                    x.channels()
                ),
            ));
        }
        let mut values: Vec<Option<GpuTensor>> = vec![None; net.num_values()];
        values[0] = Some(g.upload(x)?);
        // Host-side padding of the input, uploaded once per Pad node.
        let mut padded: Vec<Option<GpuTensor>> = vec![None; net.num_values()];
        for (i, n) in net.nodes.iter().enumerate() {
            if let Layer::Pad { pads, mode } = n.layer {
                padded[i + 1] = Some(g.upload(&cpu::pad(x, pads, mode)?)?);
            }
        }
        // Device buffers are freed after their last use, as in the CPU forward pass.
        let mut last_use = vec![0usize; net.num_values()];
        for (i, n) in net.nodes.iter().enumerate() {
            for &v in &n.inputs {
                last_use[v] = i + 1;
            }
        }
        last_use[net.output] = usize::MAX;
        for (i, n) in net.nodes.iter().enumerate() {
            let get = |v: usize| values[v].as_ref().expect("computed before use");
            let a = get(n.inputs[0]);
            let y = match &n.layer {
                Layer::Conv(c) => g.conv2d(a, c)?,
                Layer::MaxPool(p) => g.max_pool(a, p)?,
                Layer::Crop { starts, ends } => {
                    let [_, _, h, w] = a.shape();
                    let (y0, y1) = cpu::slice_bounds(starts[0], ends[0], h);
                    let (x0, x1) = cpu::slice_bounds(starts[1], ends[1], w);
                    g.crop(a, y0, x0, y1 - y0, x1 - x0)?
                }
                Layer::Upsample { factor, mode } => g.upsample(a, *factor, *mode)?,
                Layer::Concat => g.concat(&n.inputs.iter().map(|&v| get(v)).collect::<Vec<_>>())?,
                Layer::L2Normalize => g.l2_normalize(a, L2_EPS)?,
                Layer::Pad { .. } => padded[i + 1].take().expect("uploaded above"),
                Layer::Relu => g.relu(a)?,
                Layer::AvgPool(p) => g.avg_pool(a, p)?,
                Layer::Softmax => g.softmax(a)?,
                Layer::Sigmoid => g.sigmoid(a)?,
                Layer::Add => g.add(a, get(n.inputs[1]))?,
                Layer::Mul => g.mul(a, get(n.inputs[1]))?,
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

    /// Runs the network and reads the features back.
    pub fn run(&self, x: &Tensor) -> Result<Tensor> {
        let y = self.run_on_device(x)?;
        self.ctx.download(&y)
    }
}

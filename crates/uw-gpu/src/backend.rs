//! One entry point for both backends: the GPU when an adapter exists, else the CPU reference.

use std::sync::Arc;

use crate::cost::{CostVolumeSpec, MatchOutput};
use crate::cpu;
use crate::device::{GpuContext, GpuTensor};
use crate::error::{GpuError, Result};
use crate::ops::{Conv2d, Upsample};
use crate::tensor::Tensor;

/// Where the kernels run.
#[derive(Clone, Debug)]
pub enum Backend {
    /// The CPU reference implementations ([`crate::cpu`]); `reason` says why the GPU is not
    /// used (the adapter error), if it was requested.
    Cpu {
        /// Why there is no GPU (`None` when the CPU was chosen explicitly).
        reason: Option<String>,
    },
    /// WGSL kernels on a wgpu device.
    Gpu(Arc<GpuContext>),
}

/// A tensor living where its backend computes.
#[derive(Clone, Debug)]
pub enum BTensor {
    /// Host memory.
    Host(Tensor),
    /// Device memory.
    Device(GpuTensor),
}

impl BTensor {
    /// Shape `[1, c, h, w]`.
    pub fn shape(&self) -> [usize; 4] {
        match self {
            Self::Host(t) => t.shape(),
            Self::Device(t) => t.shape(),
        }
    }
}

impl Backend {
    /// The GPU if an adapter opens, else the CPU with the adapter error as `reason`.
    pub fn auto() -> Self {
        match GpuContext::new() {
            Ok(g) => Self::Gpu(Arc::new(g)),
            Err(e) => Self::Cpu { reason: Some(e.to_string()) },
        }
    }

    /// The CPU backend.
    pub fn cpu() -> Self {
        Self::Cpu { reason: None }
    }

    /// The GPU backend, or the error (e.g. [`GpuError::NoAdapter`]).
    pub fn gpu() -> Result<Self> {
        Ok(Self::Gpu(Arc::new(GpuContext::new()?)))
    }

    /// `"gpu"` or `"cpu"`.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Cpu { .. } => "cpu",
            Self::Gpu(_) => "gpu",
        }
    }

    /// Puts a host tensor where this backend computes.
    pub fn upload(&self, t: &Tensor) -> Result<BTensor> {
        match self {
            Self::Cpu { .. } => Ok(BTensor::Host(t.clone())),
            Self::Gpu(g) => Ok(BTensor::Device(g.upload(t)?)),
        }
    }

    /// Brings a tensor back to the host.
    pub fn download(&self, t: &BTensor) -> Result<Tensor> {
        match (self, t) {
            (_, BTensor::Host(t)) => Ok(t.clone()),
            (Self::Gpu(g), BTensor::Device(t)) => g.download(t),
            (Self::Cpu { .. }, BTensor::Device(_)) => Err(mismatch()),
        }
    }

    fn host<'a>(&self, t: &'a BTensor) -> Result<&'a Tensor> {
        match t {
            BTensor::Host(t) => Ok(t),
            BTensor::Device(_) => Err(mismatch()),
        }
    }

    fn dev<'a>(&self, t: &'a BTensor) -> Result<&'a GpuTensor> {
        match t {
            BTensor::Device(t) => Ok(t),
            BTensor::Host(_) => Err(mismatch()),
        }
    }

    fn unary(
        &self,
        x: &BTensor,
        c: impl FnOnce(&Tensor) -> Result<Tensor>,
        g: impl FnOnce(&GpuContext, &GpuTensor) -> Result<GpuTensor>,
    ) -> Result<BTensor> {
        match self {
            Self::Cpu { .. } => Ok(BTensor::Host(c(self.host(x)?)?)),
            Self::Gpu(ctx) => Ok(BTensor::Device(g(ctx, self.dev(x)?)?)),
        }
    }

    /// 2-D convolution (3x3 or 1x1 etc., see [`Conv2d`]).
    pub fn conv2d(&self, x: &BTensor, conv: &Conv2d) -> Result<BTensor> {
        self.unary(x, |t| cpu::conv2d(t, conv), |g, t| g.conv2d(t, conv))
    }
    /// 2x2 max pooling, stride 1 or 2.
    pub fn maxpool2x2(&self, x: &BTensor, stride: usize) -> Result<BTensor> {
        self.unary(x, |t| cpu::maxpool2x2(t, stride), |g, t| g.maxpool2x2(t, stride))
    }
    /// Centre crop to `h` x `w`.
    pub fn center_crop(&self, x: &BTensor, h: usize, w: usize) -> Result<BTensor> {
        self.unary(x, |t| cpu::center_crop(t, h, w), |g, t| g.center_crop(t, h, w))
    }
    /// Integer-factor upsampling.
    pub fn upsample(&self, x: &BTensor, factor: usize, mode: Upsample) -> Result<BTensor> {
        self.unary(x, |t| cpu::upsample(t, factor, mode), |g, t| g.upsample(t, factor, mode))
    }
    /// Per-pixel L2 normalisation over channels.
    pub fn l2_normalize(&self, x: &BTensor, eps: f32) -> Result<BTensor> {
        self.unary(x, |t| cpu::l2_normalize(t, eps), |g, t| g.l2_normalize(t, eps))
    }
    /// Channel concatenation (`a` first).
    pub fn concat(&self, a: &BTensor, b: &BTensor) -> Result<BTensor> {
        match self {
            Self::Cpu { .. } => Ok(BTensor::Host(cpu::concat(self.host(a)?, self.host(b)?)?)),
            Self::Gpu(g) => Ok(BTensor::Device(g.concat(self.dev(a)?, self.dev(b)?)?)),
        }
    }
    /// Cost volume + winner-take-all (see [`crate::cost`]).
    pub fn match_features(&self, left: &BTensor, right: &BTensor, spec: &CostVolumeSpec) -> Result<MatchOutput> {
        match self {
            Self::Cpu { .. } => cpu::match_features(self.host(left)?, self.host(right)?, spec),
            Self::Gpu(g) => g.match_features(self.dev(left)?, self.dev(right)?, spec),
        }
    }
}

fn mismatch() -> GpuError {
    crate::error::invalid("tensor", "the tensor lives on another backend; upload it with this backend's `upload`")
}

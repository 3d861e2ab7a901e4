//! `uw-gpu`: CNN feature extraction and cost volumes as WGSL compute shaders on `wgpu`, with a
//! CPU reference for every kernel and an ONNX Runtime backend.
//!
//! * Tensors are NCHW `f32` ([`Tensor`] on the host, [`GpuTensor`] on the device), batch 1 (a
//!   stereo pipeline runs one image at a time), the layout of PyTorch/ONNX so weights load as
//!   they are.
//! * Kernels ([`ops`] describes them): conv2d (any odd square kernel, stride 1, dilation, zero
//!   padding or valid, bias, ReLU; [`fold_batch_norm`]), 2x2 max-pool (stride 1/2), centre
//!   crop, channel concat, nearest/bilinear upsampling, per-pixel L2 normalisation, cost volume
//!   (dot product or the ms-cnn-fcn MLP head, both directions, global or per-pixel ranges) and
//!   winner-take-all with a sub-pixel parabola.
//! * [`Backend::auto`] uses the GPU (Vulkan: a real driver or Mesa's lavapipe) and falls back to
//!   the CPU reference ([`cpu`]) when there is no adapter.
//! * Large tensors are split into row bands that fit the device's storage-binding limit
//!   (with the convolution's halo rows), transparently.
//!
//! * The learned matchers (network specs loaded from ONNX, the wgpu / ONNX Runtime / CPU
//!   backends behind one `nn::FeatureExtractor`) are in [`nn`].
//!
//! Binding order of every kernel: see `shaders/README.md` (params uniform at binding 0, inputs,
//! output last).

pub mod backend;
pub mod cost;
pub mod cpu;
pub mod device;
pub mod error;
pub mod gpu;
pub mod nn;
pub mod ops;
pub mod shaders;
pub mod tensor;

pub use backend::{BTensor, Backend};
pub use cost::{CostVolume, CostVolumeSpec, DenseLayer, Direction, DisparityRange, HeadOutput, MatchOutput, MlpHead, Similarity};
pub use device::{DeviceInfo, GpuContext, GpuOptions, GpuTensor};
pub use error::{GpuError, Result};
pub use gpu::ConvKernel;
pub use ops::{BatchNorm, Conv2d, Upsample, fold_batch_norm};
pub use tensor::Tensor;

/// Adapter information for `uw-recon info`: `Ok(info)` of the GPU that [`Backend::auto`] would
/// use, or the error saying why there is none.
pub fn adapter_info() -> Result<DeviceInfo> {
    GpuContext::new().map(|g| g.info().clone())
}

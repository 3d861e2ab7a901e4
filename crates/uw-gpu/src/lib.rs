//! `uw-gpu`: the learned matchers of `uw` and everything they run on.
//!
//! # What this crate owns
//! * **Networks**: feature networks loaded from ONNX as PyTorch exports them ([`Network`],
//!   [`onnx`]; MC-CNN-fast, ms-cnn-lin, ms-cnn-fcn and its head [`MlpHead`]), or built with
//!   random weights; batch norm folded at load. The same layers (plus average pooling, softmax
//!   over channels, sigmoid and residual adds) run a segmentation U-Net and a multi-scale
//!   restoration net ([`Layer`] has each one's formula).
//! * **Backends** behind one choice, [`Backend`] (`auto | wgpu | ort | cpu`):
//!   - `wgpu` (cargo feature `wgpu`): WGSL compute kernels on any Vulkan device (lavapipe in
//!     CI), [`gpu::GpuContext`]: conv2d (strided too), max-pool, average pool, crop, concat,
//!     upsample, L2 normalisation, softmax over channels, ReLU, sigmoid, add, cost volume (dot or MLP head, both directions, global or per-pixel ranges) fused with
//!     winner-take-all; tensors above the device's storage-binding limit are split into row
//!     bands with their halo, transparently.
//!   - `ort` (cargo feature `ort`): ONNX Runtime on the CPU, running the user's ONNX file as
//!     given; `libonnxruntime` is found at run time ([`ort_library`]).
//!   - `cpu`: the one CPU reference ([`cpu`]), ground truth of every parity test.
//! * **Cost volumes and their decision**: one type, [`CostVolume`], one convention (below),
//!   [`CostVolume::wta`] with a sub-pixel parabola.
//! * **The pipeline's entry point**: [`LearnedMatcher`]: two grey images and a disparity
//!   range in, a [`CostVolume`] out.
//!
//! Not here: classical matching, SGM and everything geometric (`uw-core`), the pipeline's
//! stages (the pipeline crate), training (`python/uwcore`).
//!
//! With `--no-default-features` the crate builds the CPU reference and ONNX loading only;
//! asking for a backend that is not compiled in gives [`Error::NotCompiled`] naming the
//! feature (`cargo build -p uw-gpu --no-default-features`).
//!
//! # Conventions
//! * Tensors ([`Tensor`], the one host type; [`gpu::GpuTensor`] is a device buffer of one): NCHW
//!   `f32`, feature maps batch 1 `[1, C, H, W]`, conv weights `[out, in, kh, kw]`, as
//!   PyTorch/ONNX.
//! * L2 normalisation, every backend: `v / max(|v|_2, eps)`, networks with [`ops::L2_EPS`].
//! * **Cost volume** ([`cost`] has the details): **costs, lower is better**, `cost =
//!   -similarity` (dot product, or the MLP head's output); layout `data[(y*w + x)*num_disp +
//!   k]` over the reference image's pixels, entry `k` = disparity `dmin[y*w + x] + k`;
//!   left-to-right compares left `x` with right `x - d`, right-to-left right `x` with left
//!   `x + d`; entries without a match are [`cost::INVALID`] = `+inf`.
//! * Winner-take-all: first minimum, parabola fit clamped to `+-0.5`; disparity `+inf` where a
//!   pixel has no finite entry (the project's invalid-disparity value).
//! * Binding order of every kernel: `shaders/README.md` (params uniform at binding 0, inputs,
//!   output last).

pub mod backend;
pub mod cost;
pub mod cpu;
pub mod error;
pub mod gpu;
pub mod matcher;
pub mod net;
pub mod onnx;
pub mod ops;
pub mod ort;
pub mod shaders;
pub mod tensor;

pub use backend::{Backend, BackendOptions, FeatureExtractor};
pub use cost::{
    CostVolume, CostVolumeSpec, DenseLayer, Direction, DisparityRange, HeadOutput, MatchOutput,
    MlpHead, Similarity, Wta,
};
pub use error::{Error, Result};
pub use matcher::{LearnedMatcher, StereoNet};
pub use net::{Layer, Matcher, Network, Node};
pub use ops::{AvgPool, BatchNorm, Conv2d, MaxPool, PadMode, Upsample, fold_batch_norm};
pub use ort::{OrtSource, ort_library};
pub use tensor::{GreyImage, Tensor};

/// The GPU adapter that the `wgpu` backend opens (for `uw-recon info`), or the error saying why
/// there is none (no adapter, or the `wgpu` feature is off).
pub fn adapter_info() -> Result<gpu::DeviceInfo> {
    #[cfg(feature = "wgpu")]
    return gpu::GpuContext::new().map(|g| g.info().clone());
    #[cfg(not(feature = "wgpu"))]
    Err(Error::NotCompiled { backend: "wgpu", feature: "wgpu" })
}

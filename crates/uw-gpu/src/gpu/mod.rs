//! The wgpu backend (cargo feature `wgpu`): the device and its row tiling ([`device`]), the
//! kernels ([`kernels`]) and networks mapped onto them ([`net`]). [`DeviceInfo`] is always
//! compiled.

mod info;
pub use info::DeviceInfo;

#[cfg(feature = "wgpu")]
pub mod device;
#[cfg(feature = "wgpu")]
pub mod kernels;
#[cfg(feature = "wgpu")]
pub mod net;

#[cfg(feature = "wgpu")]
pub use crate::shaders::{CONV_VARIANTS, ConvWeights, conv_shader_path};
#[cfg(feature = "wgpu")]
pub use device::{GpuContext, GpuOptions, GpuTensor};
#[cfg(feature = "wgpu")]
pub use kernels::ConvKernel;
#[cfg(feature = "wgpu")]
pub use net::WgpuNetwork;

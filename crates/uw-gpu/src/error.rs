//! The one error type of `uw-gpu`.

/// Errors of `uw-gpu`. Messages name the input that is wrong and what to do about it.
#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    /// No Vulkan adapter exists: no driver is installed (or none is usable).
    #[error(
        "no GPU adapter found ({details}); install a Vulkan driver, e.g. Mesa's software driver: \
         `apt-get install -y mesa-vulkan-drivers libvulkan1` (uw falls back to the CPU backend)"
    )]
    NoAdapter {
        /// What wgpu reported.
        details: String,
    },
    /// The adapter exists but refused to create a device.
    #[error("the GPU adapter `{adapter}` refused to create a device: {details}")]
    RequestDevice {
        /// Adapter name.
        adapter: String,
        /// What wgpu reported.
        details: String,
    },
    /// A tensor or parameter has the wrong shape or value.
    #[error("invalid input `{input}`: {message}")]
    InvalidInput {
        /// Which input (argument) is wrong.
        input: &'static str,
        /// What is wrong and what is expected.
        message: String,
    },
    /// A tensor (or one tile of it) does not fit the device's buffer limits.
    #[error(
        "`{what}` needs {bytes} bytes but the device allows at most {limit} bytes per buffer; \
         use a smaller image or fewer channels/disparities"
    )]
    TooLarge {
        /// What was being allocated.
        what: String,
        /// Bytes needed.
        bytes: u64,
        /// Device limit.
        limit: u64,
    },
    /// Reading a buffer back from the device failed, or the device was lost.
    #[error("reading results back from the GPU failed: {0}")]
    Readback(String),
}

/// Shorthand for results of this crate.
pub type Result<T> = std::result::Result<T, GpuError>;

pub(crate) fn invalid(input: &'static str, message: impl Into<String>) -> GpuError {
    GpuError::InvalidInput { input, message: message.into() }
}

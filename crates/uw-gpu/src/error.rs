//! The one error type of `uw-gpu`.

use std::path::PathBuf;

/// Errors of `uw-gpu`. Messages name the input that is wrong and what to do about it.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// ONNX bytes that are not a valid model of the supported subset, or exceed a loader limit
    /// (`onnx::limits`).
    #[error("ONNX: {0}")]
    Onnx(String),
    /// An ONNX file that could not be loaded; `reason` is the [`Error::Onnx`] message.
    #[error("{path}: {reason}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// Operators in an ONNX graph that are not implemented.
    #[error("ONNX: unsupported operator(s) {ops:?}; supported: {supported}")]
    UnsupportedOps {
        /// The operator types, each once.
        ops: Vec<String>,
        /// The operators that are implemented.
        supported: &'static str,
    },
    /// A tensor, network or parameter has the wrong shape or value.
    #[error("invalid input `{input}`: {message}")]
    InvalidInput {
        /// Which input (argument, node, field) is wrong.
        input: String,
        /// What is wrong and what is expected.
        message: String,
    },
    /// No Vulkan adapter exists: no driver is installed (or none is usable).
    #[error(
        "no GPU adapter found ({details}); install a Vulkan driver, e.g. Mesa's software driver: \
         `apt-get install -y mesa-vulkan-drivers libvulkan1`, or use the `ort` or `cpu` backend"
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
    /// A backend that this build of `uw-gpu` does not contain (its cargo feature is off).
    #[error(
        "backend `{backend}` is not compiled into this build of uw-gpu: rebuild with the cargo \
         feature `{feature}` (on by default; e.g. `cargo build -p uw-gpu --features {feature}`), \
         or use the `cpu` backend"
    )]
    NotCompiled {
        /// The backend.
        backend: &'static str,
        /// The cargo feature that adds it.
        feature: &'static str,
    },
    /// `libonnxruntime` was not found in any of the places searched.
    #[error(
        "ONNX Runtime library (libonnxruntime.so*) not found; searched: {searched}. Fix: \
         `pip install onnxruntime==1.32.0` into the active virtualenv (or a `.venv` above the \
         executable or the current directory), or set ORT_DYLIB_PATH=/path/to/libonnxruntime.so.1.32.0"
    )]
    OrtNotFound {
        /// Every place looked at, in order.
        searched: String,
    },
    /// A backend is present but cannot be used here (library fails to load, ...).
    #[error("backend `{backend}` unavailable: {reason}")]
    BackendUnavailable {
        /// The backend.
        backend: &'static str,
        /// Why, and how to make it available.
        reason: String,
    },
    /// The backend failed while running.
    #[error("backend `{backend}`: {reason}")]
    Backend {
        /// The backend.
        backend: &'static str,
        /// The backend's message.
        reason: String,
    },
}

impl Error {
    /// Whether the device or runtime failed rather than the input: no adapter, a device that
    /// refused to start or was lost, a failed read-back, a backend not compiled in, ONNX Runtime
    /// not found, not loadable or failing while it runs. `false` for a bad file, model, tensor
    /// or parameter (and a tensor too large for the device's buffers: a smaller input fits).
    pub fn is_device(&self) -> bool {
        match self {
            Error::NoAdapter { .. }
            | Error::RequestDevice { .. }
            | Error::Readback(_)
            | Error::NotCompiled { .. }
            | Error::OrtNotFound { .. }
            | Error::BackendUnavailable { .. }
            | Error::Backend { .. } => true,
            Error::Io { .. }
            | Error::Onnx(_)
            | Error::Format { .. }
            | Error::UnsupportedOps { .. }
            | Error::InvalidInput { .. }
            | Error::TooLarge { .. } => false,
        }
    }
}

/// Shorthand for results of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// [`Error::InvalidInput`] naming `input`.
pub(crate) fn invalid(input: impl Into<String>, message: impl Into<String>) -> Error {
    Error::InvalidInput { input: input.into(), message: message.into() }
}

/// [`Error::Onnx`].
pub(crate) fn onnx(message: impl Into<String>) -> Error {
    Error::Onnx(message.into())
}

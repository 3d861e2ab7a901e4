//! The error type of `uw-gpu`'s network loading and inference.

use std::path::PathBuf;

/// Everything that can go wrong loading or running a network. Messages name the input and the fix.
#[derive(Debug, thiserror::Error)]
pub enum NetError {
    /// A file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A file was read but is not a valid model of the supported kind.
    #[error("{path}: {reason}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// An ONNX graph could not be read or uses something we do not support.
    #[error("ONNX: {0}")]
    Onnx(String),
    /// Operators in an ONNX graph that we do not implement.
    #[error("ONNX: unsupported operator(s) {ops:?}; supported: {supported}")]
    UnsupportedOps {
        /// The operator types, each once.
        ops: Vec<String>,
        /// The operators we do implement.
        supported: &'static str,
    },
    /// Two inputs that must agree do not (channel counts, image sizes, ...).
    #[error("mismatch: {0}")]
    Mismatch(String),
    /// A parameter is out of range.
    #[error("invalid parameter `{name}`: {reason}")]
    InvalidParameter {
        /// The parameter.
        name: String,
        /// What is wrong and what would be accepted.
        reason: String,
    },
    /// A backend is not available on this machine (no library, no device).
    #[error("backend {backend} unavailable: {reason}")]
    BackendUnavailable {
        /// The backend.
        backend: &'static str,
        /// Why, and how to make it available.
        reason: String,
    },
    /// The backend failed while running.
    #[error("backend {backend}: {reason}")]
    Backend {
        /// The backend.
        backend: &'static str,
        /// The backend's message.
        reason: String,
    },
}

/// `Result` with [`Error`].
pub type Result<T, E = NetError> = std::result::Result<T, E>;

impl NetError {
    pub(crate) fn onnx(msg: String) -> Self {
        NetError::Onnx(msg)
    }

    pub(crate) fn invalid(name: impl Into<String>, reason: impl Into<String>) -> Self {
        NetError::InvalidParameter { name: name.into(), reason: reason.into() }
    }
}

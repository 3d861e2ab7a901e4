//! The error type of `uw-capture`.

use std::path::PathBuf;

/// Everything that can go wrong reading or writing frames. Messages name the input (file, topic,
/// request part) and, where possible, the fix.
#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    /// An error of the geometry and image layer (`uw-core`).
    #[error(transparent)]
    Core(#[from] uw_core::Error),
    /// An error of the pipeline (a learned stage's device among them).
    #[error(transparent)]
    Pipeline(#[from] uw_pipeline::Error),
    /// An error of the scoring (`uw-eval`).
    #[error(transparent)]
    Eval(#[from] uw_eval::Error),
    /// A file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// An MCAP recording is not readable (or not writable) at all.
    #[error("{path}: {reason}")]
    Mcap {
        /// The recording.
        path: PathBuf,
        /// What is wrong, and where.
        reason: String,
    },
    /// A message or request part is not what its schema or content type says.
    #[error("{what}: {reason}")]
    Decode {
        /// The message (topic and time) or request part.
        what: String,
        /// What is wrong.
        reason: String,
    },
    /// Input that is well-formed but not usable (missing left or right images, no calibration).
    #[error("{0}")]
    Input(String),
}

/// `Result` with [`CaptureError`].
pub type Result<T, E = CaptureError> = std::result::Result<T, E>;

impl CaptureError {
    /// Shorthand for [`CaptureError::Decode`].
    pub fn decode(what: impl Into<String>, reason: impl Into<String>) -> Self {
        CaptureError::Decode { what: what.into(), reason: reason.into() }
    }

    /// The `uw-core` error inside, however deep, if it is one.
    pub fn as_core(&self) -> Option<&uw_core::Error> {
        match self {
            CaptureError::Core(e) => Some(e),
            CaptureError::Pipeline(e) => e.as_core(),
            CaptureError::Eval(e) => e.as_core(),
            _ => None,
        }
    }

    /// Whether a learned stage's device or runtime failed (the input may be fine).
    pub fn is_device(&self) -> bool {
        match self {
            CaptureError::Pipeline(e) => e.is_device(),
            CaptureError::Eval(e) => e.is_device(),
            _ => false,
        }
    }

    /// Shorthand for [`CaptureError::Io`].
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        CaptureError::Io { path: path.into(), source }
    }
}

//! The error type of `uw-core`.

use std::path::PathBuf;

/// Everything that can go wrong in `uw-core`. Messages carry the offending value and, where
/// possible, the fix.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A parameter is out of its valid range or not finite.
    #[error("invalid parameter `{name}`: {reason}")]
    InvalidParameter {
        /// Name of the parameter (a field path such as `left.fx` where it comes from a file).
        name: String,
        /// What is wrong and what would be accepted.
        reason: String,
    },
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A file was read but its content is not what was expected.
    #[error("{path}: {reason}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong with it, naming the field where possible.
        reason: String,
    },
    /// An image could not be decoded or encoded.
    #[error("{path}: {source}")]
    Image {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: image::ImageError,
    },
    /// Two inputs that must agree do not (image sizes, counts, ...).
    #[error("mismatch: {0}")]
    Mismatch(String),
    /// A numerical method did not reach its goal.
    #[error("numerical failure: {0}")]
    Numerical(String),
}

/// `Result` with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// Shorthand for [`Error::InvalidParameter`].
    pub fn invalid(name: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::InvalidParameter { name: name.into(), reason: reason.into() }
    }
}

/// Fails with [`Error::InvalidParameter`] unless `value` is finite.
pub fn ensure_finite(name: &str, value: f64) -> Result<()> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(Error::invalid(name, format!("must be a finite number, got {value}")))
    }
}

/// Fails with [`Error::InvalidParameter`] unless `value` is finite and `> 0`.
pub fn ensure_positive(name: &str, value: f64) -> Result<()> {
    ensure_finite(name, value)?;
    if value > 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(name, format!("must be > 0, got {value}")))
    }
}

//! The error type of `uw-eval`: the layers below it (`uw-core`, and the pipeline whose output
//! it scores, with the pipeline's device failures).

/// Everything that can go wrong scoring, aligning or loading evaluation data.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A parameter, file, size or numerical method of `uw-core`.
    #[error(transparent)]
    Core(#[from] uw_core::Error),
    /// A pipeline failure (a learned stage's device among them, [`uw_pipeline::Error::Device`]).
    #[error(transparent)]
    Pipeline(#[from] uw_pipeline::Error),
}

/// `Result` with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// Shorthand for [`uw_core::Error::InvalidParameter`].
    pub fn invalid(name: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::Core(uw_core::Error::invalid(name, reason))
    }

    /// The `uw-core` error inside, however deep, if it is one.
    pub fn as_core(&self) -> Option<&uw_core::Error> {
        match self {
            Error::Core(e) => Some(e),
            Error::Pipeline(e) => e.as_core(),
        }
    }

    /// Whether a learned stage's device or runtime failed.
    pub fn is_device(&self) -> bool {
        matches!(self, Error::Pipeline(e) if e.is_device())
    }
}

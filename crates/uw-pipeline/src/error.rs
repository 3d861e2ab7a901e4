//! The error type of `uw-pipeline`: the layers below it (`uw-core`'s geometry, images and
//! files) plus the failures of a compute device or runtime that runs a learned stage.

/// Everything that can go wrong running the pipeline.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A parameter, file, size or numerical method of the layers below (`uw-core`).
    #[error(transparent)]
    Core(#[from] uw_core::Error),
    /// The device or runtime that runs a learned stage failed or is not there: no GPU adapter,
    /// a device that refused to start or was lost, a failed read-back, ONNX Runtime missing,
    /// not loadable or failing in a session, a backend not compiled in
    /// ([`uw_gpu::Error::is_device`]). The input was fine; another backend (or machine) may
    /// run it.
    #[error("{stage} on `{backend}`: {source}")]
    Device {
        /// The stage or network that was running (`mc-cnn-fast`, `segment`, ...).
        stage: String,
        /// The backend it ran on (`wgpu`, `ort`, `cpu`).
        backend: String,
        /// What the device layer reported.
        #[source]
        source: uw_gpu::Error,
    },
}

/// `Result` with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// Shorthand for [`uw_core::Error::InvalidParameter`].
    pub fn invalid(name: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::Core(uw_core::Error::invalid(name, reason))
    }

    /// A `uw-gpu` error of `stage` on `backend`: [`Error::Device`] where the device or runtime
    /// failed ([`uw_gpu::Error::is_device`]), else an invalid `what` (the model or its input is
    /// wrong, e.g. an ONNX file of unsupported operators or a tensor too large for the device's
    /// buffers).
    pub fn from_gpu(
        what: &str,
        stage: impl Into<String>,
        backend: impl std::fmt::Display,
        e: uw_gpu::Error,
    ) -> Self {
        if e.is_device() {
            Error::Device { stage: stage.into(), backend: backend.to_string(), source: e }
        } else {
            Error::invalid(what, format!("{} on `{backend}`: {e}", stage.into()))
        }
    }

    /// The `uw-core` error inside, if it is one.
    pub fn as_core(&self) -> Option<&uw_core::Error> {
        match self {
            Error::Core(e) => Some(e),
            Error::Device { .. } => None,
        }
    }

    /// Whether this is a device or runtime failure ([`Error::Device`]).
    pub fn is_device(&self) -> bool {
        matches!(self, Error::Device { .. })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A missing adapter is a device failure that keeps its source; an unsupported operator is
    /// the model's fault and becomes an invalid `model`.
    #[test]
    fn gpu_errors_split_by_variant() {
        let e = Error::from_gpu(
            "backend",
            "segment",
            "wgpu",
            uw_gpu::Error::NoAdapter { details: "none".into() },
        );
        assert!(e.is_device(), "{e:?}");
        assert!(matches!(
            &e,
            Error::Device { stage, backend, source: uw_gpu::Error::NoAdapter { .. } }
                if stage == "segment" && backend == "wgpu"
        ));
        let e = Error::from_gpu(
            "model",
            "restore",
            "cpu",
            uw_gpu::Error::UnsupportedOps { ops: vec!["Foo".into()], supported: "Conv" },
        );
        assert!(!e.is_device(), "{e:?}");
        assert!(matches!(
            e.as_core(),
            Some(uw_core::Error::InvalidParameter { name, .. }) if name == "model"
        ));
    }
}

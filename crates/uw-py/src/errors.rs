//! Maps the error kinds of the uw crates to Python exception classes (one class per kind, all
//! deriving from `uwcore.UwError`), so Python code can catch exactly what it expects. The
//! mapping goes by variant, never by message:
//!
//! | Rust | Python |
//! |---|---|
//! | `uw_core::Error::InvalidParameter` | `InvalidParameterError` |
//! | `uw_core::Error::Io` | `OSError` |
//! | `uw_core::Error::Format`, `Image` | `FormatError` |
//! | `uw_core::Error::Mismatch` | `MismatchError` |
//! | `uw_core::Error::Numerical` | `NumericalError` |
//! | `uw_pipeline::Error::Device` (no GPU adapter, a device refused or lost, a failed read-back, ONNX Runtime missing or failing, a backend not compiled in) | `DeviceError` |
//!
//! The errors of the crates above (`uw_eval::Error`, `uw_capture::CaptureError`) map through
//! the layer they wrap.

use pyo3::create_exception;
use pyo3::exceptions::{PyException, PyOSError};
use pyo3::prelude::*;

create_exception!(_uwcore, UwError, PyException, "Base class of every uw error.");
create_exception!(
    _uwcore,
    InvalidParameterError,
    UwError,
    "A parameter is out of range or not finite."
);
create_exception!(_uwcore, FormatError, UwError, "A file's content is not what was expected.");
create_exception!(
    _uwcore,
    MismatchError,
    UwError,
    "Inputs that must agree do not (sizes, counts)."
);
create_exception!(_uwcore, NumericalError, UwError, "A numerical method did not reach its goal.");
create_exception!(
    _uwcore,
    DeviceError,
    UwError,
    "The device or runtime that runs a learned stage failed or is missing (no GPU adapter, a \
     device lost, ONNX Runtime not loadable); the input was fine, another backend may run it."
);

/// A uw error that has its Python exception.
pub trait UwErr: std::fmt::Display {
    /// The matching Python exception, with this error's message.
    fn to_py_err(self) -> PyErr;
}

impl UwErr for uw_core::Error {
    fn to_py_err(self) -> PyErr {
        use uw_core::Error as E;
        let msg = self.to_string();
        match self {
            E::InvalidParameter { .. } => InvalidParameterError::new_err(msg),
            E::Io { .. } => PyOSError::new_err(msg),
            E::Format { .. } | E::Image { .. } => FormatError::new_err(msg),
            E::Mismatch(_) => MismatchError::new_err(msg),
            E::Numerical(_) => NumericalError::new_err(msg),
        }
    }
}

impl UwErr for uw_pipeline::Error {
    fn to_py_err(self) -> PyErr {
        match self {
            uw_pipeline::Error::Core(e) => e.to_py_err(),
            e @ uw_pipeline::Error::Device { .. } => DeviceError::new_err(e.to_string()),
        }
    }
}

impl UwErr for uw_eval::Error {
    fn to_py_err(self) -> PyErr {
        match self {
            uw_eval::Error::Core(e) => e.to_py_err(),
            uw_eval::Error::Pipeline(e) => e.to_py_err(),
        }
    }
}

/// Converts a uw error into the matching Python exception.
pub fn to_py(e: impl UwErr) -> PyErr {
    e.to_py_err()
}

/// `?`-friendly conversion of uw results.
pub trait IntoPy<T> {
    /// Converts the error side with [`to_py`].
    fn py(self) -> PyResult<T>;
}

impl<T, E: UwErr> IntoPy<T> for Result<T, E> {
    fn py(self) -> PyResult<T> {
        self.map_err(to_py)
    }
}

/// Registers the exception classes on the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("UwError", py.get_type::<UwError>())?;
    m.add("InvalidParameterError", py.get_type::<InvalidParameterError>())?;
    m.add("FormatError", py.get_type::<FormatError>())?;
    m.add("MismatchError", py.get_type::<MismatchError>())?;
    m.add("NumericalError", py.get_type::<NumericalError>())?;
    m.add("DeviceError", py.get_type::<DeviceError>())?;
    Ok(())
}

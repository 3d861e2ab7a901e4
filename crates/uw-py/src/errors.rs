//! Maps `uw_core::Error` kinds to Python exception classes (one class per kind, all deriving from
//! `uwcore.UwError`), so Python code can catch exactly what it expects.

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

/// Converts a core error into the matching Python exception.
pub fn to_py(e: uw_core::Error) -> PyErr {
    use uw_core::Error as E;
    let msg = e.to_string();
    match e {
        E::InvalidParameter { .. } => InvalidParameterError::new_err(msg),
        E::Io { .. } => PyOSError::new_err(msg),
        E::Format { .. } | E::Image { .. } => FormatError::new_err(msg),
        E::Mismatch(_) => MismatchError::new_err(msg),
        E::Numerical(_) => NumericalError::new_err(msg),
    }
}

/// `?`-friendly conversion of core results.
pub trait IntoPy<T> {
    /// Converts the error side with [`to_py`].
    fn py(self) -> PyResult<T>;
}

impl<T> IntoPy<T> for uw_core::Result<T> {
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
    Ok(())
}

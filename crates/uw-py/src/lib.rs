//! pyo3 glue for `uwcore._uwcore`. Only conversions live here; all behaviour is in `uw-core`.

use pyo3::prelude::*;

mod calib;
mod checkerboard;

/// The native module behind `import uwcore`.
#[pymodule]
fn _uwcore(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    checkerboard::register(m)?;
    calib::register(m)?;
    Ok(())
}

//! pyo3 glue for `uwcore._uwcore`. Only conversions live here; all behaviour is in `uw-core`.

use pyo3::prelude::*;

mod rectify;

/// The native module behind `import uwcore`.
#[pymodule]
fn _uwcore(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    rectify::register(m)?;
    Ok(())
}

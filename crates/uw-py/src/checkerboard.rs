//! Bindings of `uw_core::calib::checkerboard`.

use numpy::{PyArray2, PyArrayMethods, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use uw_core::calib::checkerboard::{DetectOptions, detect_checkerboard as detect};

pyo3::create_exception!(
    _uwcore,
    CheckerboardNotFound,
    PyValueError,
    "No complete checkerboard was found; the message says why and what to change."
);

/// Inner corners of a `cols x rows` checkerboard in an 8-bit grey image, refined to sub-pixel.
///
/// Returns an `(cols*rows, 2)` float64 array of `(x, y)` pixel positions (centre of the top-left
/// pixel is `(0, 0)`), row-major over the corner grid. Raises `CheckerboardNotFound` (a
/// `ValueError`) with the reason when the board is not fully found.
#[pyfunction]
#[pyo3(signature = (img, cols, rows))]
fn detect_checkerboard<'py>(
    py: Python<'py>,
    img: PyReadonlyArray2<'py, u8>,
    cols: usize,
    rows: usize,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let shape = img.shape();
    let (h, w) = (shape[0], shape[1]);
    if w > u32::MAX as usize || h > u32::MAX as usize {
        return Err(PyValueError::new_err(format!("img: {h}x{w} is too large")));
    }
    let data: Vec<u8> = img.as_array().iter().copied().collect();
    let gray = image::GrayImage::from_raw(w as u32, h as u32, data)
        .ok_or_else(|| PyValueError::new_err("img: buffer does not match its shape"))?;
    let corners = detect(&gray, (cols, rows), &DetectOptions::default())
        .map_err(|e| CheckerboardNotFound::new_err(e.to_string()))?;
    let out = PyArray2::<f64>::zeros(py, [corners.points.len(), 2], false);
    {
        let mut rw = out.readwrite();
        let mut a = rw.as_array_mut();
        for (k, p) in corners.points.iter().enumerate() {
            a[[k, 0]] = p.x;
            a[[k, 1]] = p.y;
        }
    }
    Ok(out)
}

/// Adds this module's functions and exceptions to `m`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(detect_checkerboard, m)?)?;
    m.add("CheckerboardNotFound", m.py().get_type::<CheckerboardNotFound>())?;
    Ok(())
}

//! Typed result records and the numpy conversions they are built from.
//!
//! Every function that returns more than one value returns a *record*: a frozen pyo3 class
//! (`#[pyclass(frozen, get_all)]`) whose attributes are numpy arrays, numbers, strings, other
//! records or lists of them, declared with [`record!`]. Each record has `to_dict()` (nested
//! records become dicts, arrays stay arrays) for scripts that want JSON, and a `__repr__` that
//! shows array shapes instead of their contents. Field names follow the Rust types they come
//! from (`uw_pipeline::Reconstruction`, `uw_sim::scene::SceneRender`, `uw_core::mesh::TriMesh`).

use nalgebra::{Isometry3, SMatrix, Vector3};
use numpy::ndarray::{Array2, Array3};
use numpy::{Element, IntoPyArray, PyArray2, PyArray3};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};
use uw_core::pfm::FloatImage;

/// Declares a record class: the struct with `#[pyclass(frozen, get_all)]`, its `to_dict()` and
/// `__repr__`, plus any further `#[pymethods]` given after the fields.
macro_rules! record {
    (
        $(#[$doc:meta])*
        $rust:ident => $py:literal {
            $($(#[$fdoc:meta])* $field:ident : $ty:ty),+ $(,)?
        }
        $($methods:tt)*
    ) => {
        $(#[$doc])*
        #[pyo3::pyclass(name = $py, module = "uwcore", frozen, get_all)]
        #[derive(Debug)]
        pub struct $rust {
            $($(#[$fdoc])* pub $field: $ty,)+
        }

        #[pyo3::pymethods]
        impl $rust {
            /// The fields as a dict: nested records become dicts, lists stay lists, arrays stay
            /// arrays (`json.dumps(r.to_dict(), default=lambda a: a.tolist())` makes JSON).
            fn to_dict<'py>(slf: &pyo3::Bound<'py, Self>) -> pyo3::PyResult<pyo3::Bound<'py, pyo3::types::PyDict>> {
                $crate::records::to_dict(slf.as_any(), &[$(stringify!($field)),+])
            }

            fn __repr__(slf: &pyo3::Bound<'_, Self>) -> pyo3::PyResult<String> {
                $crate::records::repr(slf.as_any(), $py, &[$(stringify!($field)),+])
            }

            $($methods)*
        }
    };
}
pub(crate) use record;

/// A value made plain for `to_dict`: records (anything with `to_dict`) as dicts, lists, tuples
/// and dicts element by element; everything else as it is.
fn plain<'py>(v: Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    let py = v.py();
    if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let items = v.try_iter()?.map(|x| plain(x?)).collect::<PyResult<Vec<_>>>()?;
        return Ok(if v.is_instance_of::<PyList>() {
            PyList::new(py, items)?.into_any()
        } else {
            PyTuple::new(py, items)?.into_any()
        });
    }
    if let Ok(d) = v.cast::<PyDict>() {
        let out = PyDict::new(py);
        for (k, x) in d.iter() {
            out.set_item(k, plain(x)?)?;
        }
        return Ok(out.into_any());
    }
    if !v.is_instance_of::<pyo3::types::PyType>() && v.hasattr("to_dict")? {
        return v.call_method0("to_dict");
    }
    Ok(v)
}

/// `to_dict()` of a record with these fields.
pub fn to_dict<'py>(obj: &Bound<'py, PyAny>, fields: &[&str]) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(obj.py());
    for f in fields {
        d.set_item(*f, plain(obj.getattr(*f)?)?)?;
    }
    Ok(d)
}

/// Short text of one field value: arrays as `array(dtype, shape)`, long lists by length.
fn short(v: &Bound<'_, PyAny>) -> PyResult<String> {
    if let Ok(a) = v.cast::<numpy::PyUntypedArray>() {
        use numpy::PyUntypedArrayMethods;
        return Ok(format!("array({}, {:?})", a.dtype(), a.shape()));
    }
    if let Ok(l) = v.cast::<PyList>()
        && l.len() > 4
    {
        return Ok(format!("[{} items]", l.len()));
    }
    let r = v.repr()?.to_string();
    Ok(if r.len() > 80 {
        format!(
            "{}...",
            &r[..r.char_indices().take(77).last().map_or(0, |(i, c)| i + c.len_utf8())]
        )
    } else {
        r
    })
}

/// `__repr__` of a record: `Name(field=value, ...)` with [`short`] values.
pub fn repr(obj: &Bound<'_, PyAny>, name: &str, fields: &[&str]) -> PyResult<String> {
    let parts = fields
        .iter()
        .map(|f| Ok(format!("{f}={}", short(&obj.getattr(*f)?)?)))
        .collect::<PyResult<Vec<_>>>()?;
    Ok(format!("{name}({})", parts.join(", ")))
}

// --- numpy out ---------------------------------------------------------------------------------

/// `(H, W)` float32 of a float image.
pub fn float_image(py: Python<'_>, img: &FloatImage) -> Py<PyArray2<f32>> {
    let (w, h) = img.dimensions();
    Array2::from_shape_vec((h as usize, w as usize), img.as_raw().clone())
        .expect("image buffer is w*h")
        .into_pyarray(py)
        .unbind()
}

/// `(H, W, 3)` uint8 of an RGB image.
pub fn rgb_image(py: Python<'_>, img: &image::RgbImage) -> Py<PyArray3<u8>> {
    let (w, h) = img.dimensions();
    Array3::from_shape_vec((h as usize, w as usize, 3), img.as_raw().clone())
        .expect("image buffer is w*h*3")
        .into_pyarray(py)
        .unbind()
}

/// `(H, W)` uint8 of a grey image.
pub fn grey_image(py: Python<'_>, img: &image::GrayImage) -> Py<PyArray2<u8>> {
    let (w, h) = img.dimensions();
    Array2::from_shape_vec((h as usize, w as usize), img.as_raw().clone())
        .expect("image buffer is w*h")
        .into_pyarray(py)
        .unbind()
}

/// `(H, W)` bool of a mask (non-zero = true).
pub fn mask_image(py: Python<'_>, m: &image::GrayImage) -> Py<PyArray2<bool>> {
    let (w, h) = m.dimensions();
    Array2::from_shape_vec((h as usize, w as usize), m.as_raw().iter().map(|&v| v != 0).collect())
        .expect("image buffer is w*h")
        .into_pyarray(py)
        .unbind()
}

/// `(N, K)` array of fixed-size rows.
pub fn rows<T: Copy + Element + Default, const K: usize>(
    py: Python<'_>,
    rows: &[[T; K]],
) -> Py<PyArray2<T>> {
    let mut a = Array2::from_elem((rows.len(), K), T::default());
    for (i, r) in rows.iter().enumerate() {
        for k in 0..K {
            a[(i, k)] = r[k];
        }
    }
    a.into_pyarray(py).unbind()
}

/// `(N, 3)` float64 of 3-vectors.
pub fn vectors(py: Python<'_>, v: &[Vector3<f64>]) -> Py<PyArray2<f64>> {
    let mut a = Array2::<f64>::zeros((v.len(), 3));
    for (i, p) in v.iter().enumerate() {
        for k in 0..3 {
            a[(i, k)] = p[k];
        }
    }
    a.into_pyarray(py).unbind()
}

/// A matrix as a float64 array of its shape.
pub fn matrix<const R: usize, const C: usize>(
    py: Python<'_>,
    m: &SMatrix<f64, R, C>,
) -> Py<PyArray2<f64>> {
    Array2::from_shape_fn((R, C), |(i, j)| m[(i, j)]).into_pyarray(py).unbind()
}

/// A rigid transform as its 4x4 homogeneous matrix.
pub fn isometry(py: Python<'_>, iso: &Isometry3<f64>) -> Py<PyArray2<f64>> {
    matrix(py, &iso.to_homogeneous())
}

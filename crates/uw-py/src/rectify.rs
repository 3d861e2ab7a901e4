//! Bindings of `uw_core::rectify` and `uw_core::remap`.

use crate::camera::{PyPinholeCamera, PyStereoCalibration};
use crate::records::{matrix, record};
use numpy::ndarray::{Array2, ArrayD, IxDyn};
use numpy::{
    Element, IntoPyArray, PyArray2, PyArrayDyn, PyReadonlyArray2, PyReadonlyArrayDyn,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};

record! {
    /// What `stereo_rectify` returns (`uw_core::rectify::StereoRectification`).
    PyStereoRectification => "StereoRectification" {
        /// Rectified left camera (no distortion).
        left: PyPinholeCamera,
        /// Rectified right camera.
        right: PyPinholeCamera,
        /// Common focal length, px.
        focal_px: f64,
        /// Baseline, metres.
        baseline_m: f64,
        /// The `alpha` used.
        alpha: f64,
        /// Rotation from the raw left to the rectified left frame (OpenCV's R1), 3x3.
        rect_from_left: Py<PyArray2<f64>>,
        /// Rotation from the raw right to the rectified right frame (R2), 3x3.
        rect_from_right: Py<PyArray2<f64>>,
        /// Left projection matrix (P1), 3x4.
        p1: Py<PyArray2<f64>>,
        /// Right projection matrix (P2), 3x4.
        p2: Py<PyArray2<f64>>,
        /// Disparity-to-depth matrix (Q), 4x4.
        q: Py<PyArray2<f64>>,
        /// With `maps`: raw left x per rectified pixel, float32 (h, w).
        left_map_x: Option<Py<PyArray2<f32>>>,
        /// Raw left y per rectified pixel.
        left_map_y: Option<Py<PyArray2<f32>>>,
        /// Raw right x per rectified pixel.
        right_map_x: Option<Py<PyArray2<f32>>>,
        /// Raw right y per rectified pixel.
        right_map_y: Option<Py<PyArray2<f32>>>,
    }
}

record! {
    /// What `rectify_pair` returns: both images rectified, the dtype and channels of the input.
    PyRectifiedPair => "RectifiedPair" {
        /// The rectified left image.
        rectified_left: Py<PyAny>,
        /// The rectified right image.
        rectified_right: Py<PyAny>,
    }
}
use uw_core::StereoCalibration;
use uw_core::rectify::{
    RectifyOptions, RemapMaps, Side, StereoRectification, StereoRectifier,
    stereo_rectify as rectify,
};
use uw_core::remap::{RemapSample, remap_raw};

fn err(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// A calibration from a dict (the rig file's `calibrations[i]` form) or from a rig file path /
/// built-in rig name, choosing the calibration for `depth_m` (or fitting one from the physical
/// model when the rig has none).
fn calibration(
    py: Python<'_>,
    calib: &Bound<'_, PyAny>,
    depth_m: Option<f64>,
) -> PyResult<StereoCalibration> {
    if let Ok(c) = calib.extract::<PyStereoCalibration>() {
        return Ok(c.inner);
    }
    if let Ok(s) = calib.cast::<PyString>() {
        let name = s.to_str()?;
        let rig = uw_core::presets::rig_from_name_or_path(name).map_err(err)?;
        if rig.calibrations.is_empty() {
            let (Some(phys), Some(d)) = (rig.physical.as_ref(), depth_m) else {
                return Err(PyValueError::new_err(format!(
                    "{name}: the rig has no calibration; pass depth_m to fit one from its physical model"
                )));
            };
            let opts = uw_core::analysis::AnalysisOptions {
                calib_depth_m: d,
                range_m: (d, d),
                ..Default::default()
            };
            return Ok(uw_core::analysis::analyze(phys, &opts).map_err(err)?.calibration);
        }
        return match depth_m {
            Some(d) => rig.calibration_for_depth(d).cloned().map_err(err),
            None if rig.calibrations.len() == 1 => Ok(rig.calibrations[0].clone()),
            None => Err(PyValueError::new_err(format!(
                "{name}: the rig has {} calibrations; pass depth_m to choose one",
                rig.calibrations.len()
            ))),
        };
    }
    if calib.cast::<PyDict>().is_err() {
        return Err(PyValueError::new_err(
            "calib: expected a StereoCalibration, a calibration dict or a rig file path / built-in rig name",
        ));
    }
    let text: String = py.import("json")?.call_method1("dumps", (calib,))?.extract()?;
    let c: StereoCalibration = serde_json::from_str(&text).map_err(|e| {
        PyValueError::new_err(format!("calib: not a valid stereo calibration: {e}"))
    })?;
    c.left.validate("calib.left").map_err(err)?;
    c.right.validate("calib.right").map_err(err)?;
    Ok(c)
}

fn options(alpha: f64, zero_disparity: bool, new_size: Option<(u32, u32)>) -> RectifyOptions {
    RectifyOptions { alpha, zero_disparity, new_size }
}

/// A remap's `(map_x, map_y)` as numpy arrays.
type MapPair = (Py<PyArray2<f32>>, Py<PyArray2<f32>>);

fn map_arrays(py: Python<'_>, m: RemapMaps) -> PyResult<MapPair> {
    let shape = (m.height as usize, m.width as usize);
    let x = Array2::from_shape_vec(shape, m.map_x).map_err(err)?;
    let y = Array2::from_shape_vec(shape, m.map_y).map_err(err)?;
    Ok((x.into_pyarray(py).unbind(), y.into_pyarray(py).unbind()))
}

fn rectification_out(
    py: Python<'_>,
    r: &StereoRectification,
    with_maps: bool,
) -> PyResult<PyStereoRectification> {
    let (lx, ly, rx, ry) = if with_maps {
        let (lx, ly) = map_arrays(py, r.maps(Side::Left))?;
        let (rx, ry) = map_arrays(py, r.maps(Side::Right))?;
        (Some(lx), Some(ly), Some(rx), Some(ry))
    } else {
        (None, None, None, None)
    };
    Ok(PyStereoRectification {
        left: PyPinholeCamera { inner: r.left },
        right: PyPinholeCamera { inner: r.right },
        focal_px: r.focal_px(),
        baseline_m: r.baseline_m,
        alpha: r.options.alpha,
        rect_from_left: matrix(py, r.rect_from_left.matrix()),
        rect_from_right: matrix(py, r.rect_from_right.matrix()),
        p1: matrix(py, &r.p1()),
        p2: matrix(py, &r.p2()),
        q: matrix(py, &r.q()),
        left_map_x: lx,
        left_map_y: ly,
        right_map_x: rx,
        right_map_y: ry,
    })
}

/// Bouguet stereo rectification of a calibration: a `StereoRectification`.
#[pyfunction]
#[pyo3(signature = (calib, alpha=0.0, depth_m=None, zero_disparity=true, new_size=None, maps=true))]
fn stereo_rectify<'py>(
    py: Python<'py>,
    calib: &Bound<'py, PyAny>,
    alpha: f64,
    depth_m: Option<f64>,
    zero_disparity: bool,
    new_size: Option<(u32, u32)>,
    maps: bool,
) -> PyResult<PyStereoRectification> {
    let c = calibration(py, calib, depth_m)?;
    let r = rectify(&c, &options(alpha, zero_disparity, new_size)).map_err(err)?;
    rectification_out(py, &r, maps)
}

/// Image (h, w) or (h, w, c) of one dtype, borrowed, with its contiguous data.
fn with_image<'py, T: Element + RemapSample + Clone>(
    py: Python<'py>,
    img: PyReadonlyArrayDyn<'py, T>,
    f: impl FnOnce(&[T], u32, u32, usize) -> PyResult<(Vec<T>, Vec<usize>)>,
) -> PyResult<Bound<'py, PyArrayDyn<T>>> {
    let shape = img.shape().to_vec();
    let (h, w, c) = match shape.as_slice() {
        [h, w] => (*h, *w, 1),
        [h, w, c] => (*h, *w, *c),
        _ => {
            return Err(PyValueError::new_err(format!(
                "img: expected shape (h, w) or (h, w, c), got {shape:?}"
            )));
        }
    };
    if w > 65_536 || h > 65_536 {
        return Err(PyValueError::new_err(format!("img: {h}x{w} is larger than 65536 per side")));
    }
    let owned;
    let data: &[T] = match img.as_slice() {
        Ok(s) => s,
        Err(_) => {
            owned = img.as_array().iter().cloned().collect::<Vec<T>>();
            &owned
        }
    };
    let (out, mut out_shape) = f(data, w as u32, h as u32, c)?;
    if shape.len() == 3 {
        out_shape.push(c);
    }
    Ok(ArrayD::from_shape_vec(IxDyn(&out_shape), out).map_err(err)?.into_pyarray(py))
}

/// Bilinear remap with a zero border (as `cv2.remap(img, map_x, map_y, cv2.INTER_LINEAR)`).
#[pyfunction]
fn remap<'py>(
    py: Python<'py>,
    img: &Bound<'py, PyAny>,
    map_x: PyReadonlyArray2<'py, f32>,
    map_y: PyReadonlyArray2<'py, f32>,
) -> PyResult<Bound<'py, PyAny>> {
    if map_x.shape() != map_y.shape() {
        return Err(PyValueError::new_err(format!(
            "map_x has shape {:?} but map_y {:?}; they must match",
            map_x.shape(),
            map_y.shape()
        )));
    }
    let shape = map_x.shape().to_vec();
    let owned = |m: &PyReadonlyArray2<'_, f32>| m.as_array().iter().copied().collect::<Vec<f32>>();
    let (ox, oy);
    let mx = match map_x.as_slice() {
        Ok(s) => s,
        Err(_) => {
            ox = owned(&map_x);
            &ox
        }
    };
    let my = match map_y.as_slice() {
        Ok(s) => s,
        Err(_) => {
            oy = owned(&map_y);
            &oy
        }
    };
    macro_rules! go {
        ($t:ty) => {
            if let Ok(a) = img.extract::<PyReadonlyArrayDyn<'py, $t>>() {
                return Ok(with_image(py, a, |data, w, h, c| {
                    let out = py
                        .detach(|| remap_raw(data, w, h, c, mx, my, shape[1] as u32))
                        .map_err(err)?;
                    Ok((out, shape.clone()))
                })?
                .into_any());
            }
        };
    }
    go!(u8);
    go!(u16);
    go!(f32);
    Err(PyValueError::new_err("img: expected a numpy array of dtype uint8, uint16 or float32"))
}

/// Rectifies a raw pair with a calibration: a `RectifiedPair`.
#[pyfunction]
#[pyo3(signature = (calib, left, right, alpha=0.0, depth_m=None))]
fn rectify_pair<'py>(
    py: Python<'py>,
    calib: &Bound<'py, PyAny>,
    left: &Bound<'py, PyAny>,
    right: &Bound<'py, PyAny>,
    alpha: f64,
    depth_m: Option<f64>,
) -> PyResult<PyRectifiedPair> {
    let c = calibration(py, calib, depth_m)?;
    let rect = py.detach(|| StereoRectifier::new(&c, &options(alpha, true, None))).map_err(err)?;
    let one = |img: &Bound<'py, PyAny>, side: Side| -> PyResult<Bound<'py, PyAny>> {
        let shape = vec![rect.rect.left.height as usize, rect.rect.left.width as usize];
        macro_rules! go {
            ($t:ty) => {
                if let Ok(a) = img.extract::<PyReadonlyArrayDyn<'py, $t>>() {
                    let shape = shape.clone();
                    return Ok(with_image(py, a, |data, w, h, ch| {
                        rect.rect
                            .check_raw_size(side, w, h, &format!("{} image", side.name()))
                            .map_err(err)?;
                        let table = rect.table(side);
                        let out = py.detach(|| table.apply_slice(data, ch)).map_err(err)?;
                        Ok((out, shape))
                    })?
                    .into_any());
                }
            };
        }
        go!(u8);
        go!(u16);
        go!(f32);
        Err(PyValueError::new_err(format!(
            "{}: expected a numpy array of dtype uint8, uint16 or float32",
            side.name()
        )))
    };
    Ok(PyRectifiedPair {
        rectified_left: one(left, Side::Left)?.unbind(),
        rectified_right: one(right, Side::Right)?.unbind(),
    })
}

/// Raw pixels `(n, 2)` of one camera -> rectified pixels `(n, 2)` (`inverse=True`: the other way);
/// rows that cannot be mapped are NaN.
#[pyfunction]
#[pyo3(signature = (calib, side, points, alpha=0.0, depth_m=None, inverse=false))]
fn rectify_points<'py>(
    py: Python<'py>,
    calib: &Bound<'py, PyAny>,
    side: &str,
    points: PyReadonlyArray2<'py, f64>,
    alpha: f64,
    depth_m: Option<f64>,
    inverse: bool,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let side = match side {
        "left" => Side::Left,
        "right" => Side::Right,
        s => {
            return Err(PyValueError::new_err(format!(
                "side: expected \"left\" or \"right\", got {s:?}"
            )));
        }
    };
    if points.shape()[1] != 2 {
        return Err(PyValueError::new_err(format!(
            "points: expected shape (n, 2), got {:?}",
            points.shape()
        )));
    }
    let c = calibration(py, calib, depth_m)?;
    let r = rectify(&c, &options(alpha, true, None)).map_err(err)?;
    let p = points.as_array();
    let out = Array2::from_shape_fn((p.nrows(), 2), |(i, k)| {
        let q = nalgebra::Vector2::new(p[[i, 0]], p[[i, 1]]);
        let m = if inverse { r.unrectify_point(side, q) } else { r.rectify_point(side, q) };
        m.map_or(f64::NAN, |m| m[k])
    });
    Ok(out.into_pyarray(py))
}

/// Adds this module's functions to `m`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyStereoRectification>()?;
    m.add_class::<PyRectifiedPair>()?;
    m.add_function(wrap_pyfunction!(stereo_rectify, m)?)?;
    m.add_function(wrap_pyfunction!(remap, m)?)?;
    m.add_function(wrap_pyfunction!(rectify_pair, m)?)?;
    m.add_function(wrap_pyfunction!(rectify_points, m)?)?;
    Ok(())
}

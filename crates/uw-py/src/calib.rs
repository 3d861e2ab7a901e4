//! Bindings of `uw_core::calib::{zhang, stereo}`: mono and stereo calibration from corners.

use nalgebra::{Isometry3, Vector2, Vector3};
use numpy::{PyArray2, PyArrayMethods, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use uw_core::PinholeCamera;
use uw_core::calib::stereo::{StereoOptions, calibrate_stereo as stereo};
use uw_core::calib::zhang::{CalibrationOptions, MonoCalibration, OutlierView, ViewObservations, calibrate_camera as mono};

fn array2<'py>(py: Python<'py>, rows: usize, cols: usize, data: impl Fn(usize, usize) -> f64) -> Bound<'py, PyArray2<f64>> {
    let out = PyArray2::<f64>::zeros(py, [rows, cols], false);
    {
        let mut rw = out.readwrite();
        let mut a = rw.as_array_mut();
        for i in 0..rows {
            for j in 0..cols {
                a[[i, j]] = data(i, j);
            }
        }
    }
    out
}

fn board_points(a: &PyReadonlyArray2<'_, f64>) -> PyResult<Vec<Vector3<f64>>> {
    let s = a.shape();
    if s[1] != 3 && s[1] != 2 {
        return Err(PyValueError::new_err(format!("object_points: expected shape (N, 3) or (N, 2), got ({}, {})", s[0], s[1])));
    }
    let v = a.as_array();
    Ok((0..s[0]).map(|i| Vector3::new(v[[i, 0]], v[[i, 1]], if s[1] == 3 { v[[i, 2]] } else { 0.0 })).collect())
}

/// Per-view observations of one camera; `None` entries (board not detected) are skipped.
fn observations(obj: &[Vector3<f64>], views: &[Option<PyReadonlyArray2<'_, f64>>], what: &str) -> PyResult<Vec<ViewObservations>> {
    let mut out = Vec::new();
    for (i, v) in views.iter().enumerate() {
        let Some(v) = v else { continue };
        let s = v.shape();
        if s[1] != 2 || s[0] != obj.len() {
            return Err(PyValueError::new_err(format!(
                "{what}[{i}]: expected shape ({}, 2) to match object_points, got ({}, {})",
                obj.len(),
                s[0],
                s[1]
            )));
        }
        let a = v.as_array();
        out.push(ViewObservations {
            view: i,
            object_points: obj.to_vec(),
            image_points: (0..s[0]).map(|k| Vector2::new(a[[k, 0]], a[[k, 1]])).collect(),
        });
    }
    Ok(out)
}

fn err(e: uw_core::Error) -> PyErr {
    crate::errors::to_py(e)
}

fn camera_dict<'py>(py: Python<'py>, c: &PinholeCamera) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let k = c.k_matrix();
    d.set_item("camera_matrix", array2(py, 3, 3, |i, j| k[(i, j)]))?;
    d.set_item("dist_coeffs", c.distortion.to_opencv().to_vec())?;
    for (name, v) in [("fx", c.fx), ("fy", c.fy), ("cx", c.cx), ("cy", c.cy)] {
        d.set_item(name, v)?;
    }
    d.set_item("image_size", (c.width, c.height))?;
    Ok(d)
}

fn outliers_list<'py>(py: Python<'py>, o: &[OutlierView]) -> PyResult<Vec<Bound<'py, PyDict>>> {
    o.iter()
        .map(|o| {
            let d = PyDict::new(py);
            d.set_item("view", o.view)?;
            d.set_item("rms_px", o.rms_px)?;
            d.set_item("reason", &o.reason)?;
            Ok(d)
        })
        .collect()
}

fn poses_arrays<'py>(py: Python<'py>, poses: &[Isometry3<f64>]) -> (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>) {
    let r: Vec<Vector3<f64>> = poses.iter().map(|p| p.rotation.scaled_axis()).collect();
    let t: Vec<Vector3<f64>> = poses.iter().map(|p| p.translation.vector).collect();
    (array2(py, r.len(), 3, |i, j| r[i][j]), array2(py, t.len(), 3, |i, j| t[i][j]))
}

fn mono_dict<'py>(py: Python<'py>, m: &MonoCalibration) -> PyResult<Bound<'py, PyDict>> {
    let d = camera_dict(py, &m.camera)?;
    d.set_item("rms_px", m.rms_px)?;
    d.set_item("views", m.views.iter().map(|v| v.view).collect::<Vec<_>>())?;
    d.set_item("per_view_rms_px", m.views.iter().map(|v| v.rms_px).collect::<Vec<_>>())?;
    let poses: Vec<Isometry3<f64>> = m.views.iter().map(|v| v.cam_from_board).collect();
    let (r, t) = poses_arrays(py, &poses);
    d.set_item("rvecs", r)?;
    d.set_item("tvecs", t)?;
    d.set_item("outliers", outliers_list(py, &m.outliers)?)?;
    d.set_item("dropped_views", m.dropped_views.clone())?;
    d.set_item("converged", m.converged)?;
    Ok(d)
}

fn mono_options(fix_k3: bool, fix_tangential: bool, drop_outliers: bool) -> CalibrationOptions {
    CalibrationOptions { fix_k3, fix_tangential, drop_outliers, ..Default::default() }
}

/// Calibrates one camera from views of a planar board (Zhang's closed form + Levenberg-Marquardt).
///
/// `object_points`: `(N, 3)` board points in metres with z = 0 (or `(N, 2)`), shared by all views.
/// `image_points_per_view`: list of `(N, 2)` pixel arrays, `None` for views without a detection.
/// `image_size`: `(width, height)`. Returns a dict with `camera_matrix`, `dist_coeffs` (OpenCV
/// order k1 k2 p1 p2 k3), `fx fy cx cy`, `rms_px`, `views`, `per_view_rms_px`, `rvecs`, `tvecs`
/// (board in camera, per used view), `outliers`, `dropped_views`, `converged`.
#[pyfunction]
#[pyo3(signature = (object_points, image_points_per_view, image_size, *, fix_k3=false, fix_tangential=false, drop_outliers=false))]
fn calibrate_camera<'py>(
    py: Python<'py>,
    object_points: PyReadonlyArray2<'py, f64>,
    image_points_per_view: Vec<Option<PyReadonlyArray2<'py, f64>>>,
    image_size: (u32, u32),
    fix_k3: bool,
    fix_tangential: bool,
    drop_outliers: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let obj = board_points(&object_points)?;
    let views = observations(&obj, &image_points_per_view, "image_points_per_view")?;
    let opts = mono_options(fix_k3, fix_tangential, drop_outliers);
    let res = py.detach(|| mono(&views, image_size.0, image_size.1, &opts)).map_err(err)?;
    mono_dict(py, &res)
}

/// Calibrates a stereo pair: each camera alone, then the right camera's pose in the left one
/// (joint LM over the pose and the board poses, and the intrinsics unless
/// `refine_intrinsics=False`). Lists are per view; `None` where a camera did not see the board
/// (stereo uses views seen by both). Returns a dict with `left`, `right` (as
/// [`calibrate_camera`]), `R`, `T` (OpenCV's convention: `x_right = R x_left + T`, metres),
/// `left_from_right` (`rotation` 3x3, `translation_m`), `baseline_m`, `rms_px`, `depth_m`
/// (median board distance along the left optical axis), `views`, `per_view_rms_px`, `outliers`.
#[pyfunction]
#[pyo3(signature = (object_points, left_image_points, right_image_points, image_size, *, refine_intrinsics=true, fix_k3=false, fix_tangential=false, drop_outliers=false))]
#[allow(clippy::too_many_arguments)]
fn calibrate_stereo<'py>(
    py: Python<'py>,
    object_points: PyReadonlyArray2<'py, f64>,
    left_image_points: Vec<Option<PyReadonlyArray2<'py, f64>>>,
    right_image_points: Vec<Option<PyReadonlyArray2<'py, f64>>>,
    image_size: (u32, u32),
    refine_intrinsics: bool,
    fix_k3: bool,
    fix_tangential: bool,
    drop_outliers: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let obj = board_points(&object_points)?;
    let l = observations(&obj, &left_image_points, "left_image_points")?;
    let r = observations(&obj, &right_image_points, "right_image_points")?;
    let opts = StereoOptions { mono: mono_options(fix_k3, fix_tangential, drop_outliers), refine_intrinsics };
    let res = py.detach(|| stereo(&l, &r, image_size, image_size, &opts)).map_err(err)?;
    let c = &res.calibration;
    let d = PyDict::new(py);
    let left = camera_dict(py, &c.left)?;
    left.set_item("rms_px", res.left.rms_px)?;
    let right = camera_dict(py, &c.right)?;
    right.set_item("rms_px", res.right.rms_px)?;
    d.set_item("left", left)?;
    d.set_item("right", right)?;
    d.set_item("left_mono", mono_dict(py, &res.left)?)?;
    d.set_item("right_mono", mono_dict(py, &res.right)?)?;
    let rl = c.left_from_right.inverse();
    let rr = rl.rotation.to_rotation_matrix();
    d.set_item("R", array2(py, 3, 3, |i, j| rr[(i, j)]))?;
    d.set_item("T", rl.translation.vector.as_slice().to_vec())?;
    let lr = c.left_from_right.rotation.to_rotation_matrix();
    let pose = PyDict::new(py);
    pose.set_item("rotation", array2(py, 3, 3, |i, j| lr[(i, j)]))?;
    pose.set_item("translation_m", c.left_from_right.translation.vector.as_slice().to_vec())?;
    d.set_item("left_from_right", pose)?;
    d.set_item("baseline_m", c.baseline_m())?;
    d.set_item("rms_px", res.rms_px)?;
    d.set_item("depth_m", c.depth_m)?;
    d.set_item("views", res.views.iter().map(|v| v.view).collect::<Vec<_>>())?;
    d.set_item("per_view_rms_px", res.views.iter().map(|v| v.rms_px).collect::<Vec<_>>())?;
    d.set_item("outliers", outliers_list(py, &res.outliers)?)?;
    d.set_item("dropped_views", res.dropped_views.clone())?;
    d.set_item("converged", res.converged)?;
    Ok(d)
}

/// Adds this module's functions to `m`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(calibrate_camera, m)?)?;
    m.add_function(wrap_pyfunction!(calibrate_stereo, m)?)?;
    Ok(())
}

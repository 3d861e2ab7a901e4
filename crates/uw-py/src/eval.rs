//! Bindings of `uw_eval`: shape accuracy by point-to-plane ICP onto a ground-truth mesh,
//! and Middlebury dataset folders as numpy arrays.

use crate::errors::{IntoPy, InvalidParameterError};
use nalgebra::{Isometry3, Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion, Vector3};
use numpy::ndarray::{Array2, Array3};
use numpy::{IntoPyArray, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use uw_eval::{IcpOptions, middlebury};
use uw_core::mesh::TriMesh;

fn bad(msg: String) -> PyErr {
    InvalidParameterError::new_err(msg)
}

fn rows3<T: Copy + numpy::Element, U>(name: &str, a: &PyReadonlyArray2<'_, T>, f: impl Fn(T, T, T) -> U) -> PyResult<Vec<U>> {
    let a = a.as_array();
    if a.ncols() != 3 {
        return Err(bad(format!("{name} must have shape (N, 3), got {:?}", a.shape())));
    }
    Ok(a.outer_iter().map(|r| f(r[0], r[1], r[2])).collect())
}

fn mesh_in(positions: &PyReadonlyArray2<'_, f64>, triangles: &PyReadonlyArray2<'_, u32>) -> PyResult<TriMesh> {
    Ok(TriMesh {
        positions: rows3("mesh_positions", positions, Vector3::new)?,
        triangles: rows3("mesh_triangles", triangles, |a, b, c| [a, b, c])?,
        ..Default::default()
    })
}

/// A 4x4 rigid transform (rotation block orthonormal to 1e-6, det +1, last row 0 0 0 1).
fn isometry_in(a: &PyReadonlyArray2<'_, f64>) -> PyResult<Isometry3<f64>> {
    let v = a.as_array();
    if v.shape() != [4, 4] {
        return Err(bad(format!("initial_target_from_source must be a 4x4 matrix, got shape {:?}", v.shape())));
    }
    let m = Matrix4::from_fn(|i, j| v[(i, j)]);
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into();
    let last = [m[(3, 0)], m[(3, 1)], m[(3, 2)], m[(3, 3)]];
    if !m.iter().all(|x| x.is_finite()) || (r.transpose() * r - Matrix3::identity()).norm() > 1e-6 || r.determinant() <= 0.0 || last != [0.0, 0.0, 0.0, 1.0] {
        return Err(bad("initial_target_from_source must be a rigid transform [R t; 0 0 0 1] with R a rotation".into()));
    }
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Ok(Isometry3::from_parts(Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]), rot))
}

#[allow(clippy::too_many_arguments)]
fn options(
    max_iterations: Option<usize>,
    max_correspondence_m: Option<f64>,
    trim_fraction: Option<f64>,
    tolerance_m: Option<f64>,
    relative_rmse: Option<f64>,
    initial_target_from_source: Option<PyReadonlyArray2<'_, f64>>,
) -> PyResult<IcpOptions> {
    let d = IcpOptions::default();
    Ok(IcpOptions {
        max_iterations: max_iterations.unwrap_or(d.max_iterations),
        max_correspondence_m: max_correspondence_m.unwrap_or(d.max_correspondence_m),
        trim_fraction: trim_fraction.unwrap_or(d.trim_fraction),
        tolerance_m: tolerance_m.unwrap_or(d.tolerance_m),
        relative_rmse: relative_rmse.unwrap_or(d.relative_rmse),
        initial_target_from_source: initial_target_from_source.as_ref().map(isometry_in).transpose()?.unwrap_or(d.initial_target_from_source),
    })
}

/// Point-to-plane ICP of `points` (N, 3) onto the triangle mesh (`mesh_positions` (V, 3)
/// float64, `mesh_triangles` (M, 3) uint32), exact point-to-triangle distances, trimmed.
/// Options left `None` take the library defaults (50 iterations, 0.02 m, 0.05, 1e-7 m, 1e-6,
/// identity). Returns a dict: `target_from_source` (4x4 float64), `rmse_m`, `rmse_before_m`,
/// `inliers`, `inliers_before`, `iterations`, `converged`.
#[pyfunction]
#[pyo3(signature = (points, mesh_positions, mesh_triangles, *, max_iterations=None, max_correspondence_m=None, trim_fraction=None, tolerance_m=None, relative_rmse=None, initial_target_from_source=None))]
#[allow(clippy::too_many_arguments)]
fn icp_point_to_plane<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    mesh_positions: PyReadonlyArray2<'py, f64>,
    mesh_triangles: PyReadonlyArray2<'py, u32>,
    max_iterations: Option<usize>,
    max_correspondence_m: Option<f64>,
    trim_fraction: Option<f64>,
    tolerance_m: Option<f64>,
    relative_rmse: Option<f64>,
    initial_target_from_source: Option<PyReadonlyArray2<'py, f64>>,
) -> PyResult<Bound<'py, PyDict>> {
    let pts = rows3("points", &points, Vector3::new)?;
    let mesh = mesh_in(&mesh_positions, &mesh_triangles)?;
    let opts = options(max_iterations, max_correspondence_m, trim_fraction, tolerance_m, relative_rmse, initial_target_from_source)?;
    let r = py.detach(|| uw_eval::icp_point_to_plane(&pts, &mesh, &opts)).py()?;
    let h = r.target_from_source.to_homogeneous();
    let d = PyDict::new(py);
    d.set_item("target_from_source", Array2::from_shape_fn((4, 4), |(i, j)| h[(i, j)]).into_pyarray(py))?;
    d.set_item("rmse_m", r.rmse_m)?;
    d.set_item("rmse_before_m", r.rmse_before_m)?;
    d.set_item("inliers", r.inliers)?;
    d.set_item("inliers_before", r.inliers_before)?;
    d.set_item("iterations", r.iterations)?;
    d.set_item("converged", r.converged)?;
    Ok(d)
}

/// Shape accuracy as the paper reports it: RMSE (mm) of `points` to the ground-truth mesh after
/// ICP, and before. Same arguments as `icp_point_to_plane`. Returns a dict: `rmse_mm`,
/// `rmse_before_icp_mm`, `points`, `inliers`, `iterations`, `converged`.
#[pyfunction]
#[pyo3(signature = (points, mesh_positions, mesh_triangles, *, max_iterations=None, max_correspondence_m=None, trim_fraction=None, tolerance_m=None, relative_rmse=None, initial_target_from_source=None))]
#[allow(clippy::too_many_arguments)]
fn shape_metrics<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    mesh_positions: PyReadonlyArray2<'py, f64>,
    mesh_triangles: PyReadonlyArray2<'py, u32>,
    max_iterations: Option<usize>,
    max_correspondence_m: Option<f64>,
    trim_fraction: Option<f64>,
    tolerance_m: Option<f64>,
    relative_rmse: Option<f64>,
    initial_target_from_source: Option<PyReadonlyArray2<'py, f64>>,
) -> PyResult<Bound<'py, PyDict>> {
    let pts = rows3("points", &points, Vector3::new)?;
    let mesh = mesh_in(&mesh_positions, &mesh_triangles)?;
    let opts = options(max_iterations, max_correspondence_m, trim_fraction, tolerance_m, relative_rmse, initial_target_from_source)?;
    let s = py.detach(|| uw_eval::shape_metrics(&pts, &mesh, &opts)).py()?;
    let d = PyDict::new(py);
    d.set_item("rmse_mm", s.rmse_mm)?;
    d.set_item("rmse_before_icp_mm", s.rmse_before_icp_mm)?;
    d.set_item("points", s.points)?;
    d.set_item("inliers", s.inliers)?;
    d.set_item("iterations", s.iterations)?;
    d.set_item("converged", s.converged)?;
    Ok(d)
}

fn matrix3_out<'py>(py: Python<'py>, m: &Matrix3<f64>) -> Bound<'py, numpy::PyArray2<f64>> {
    Array2::from_shape_fn((3, 3), |(i, j)| m[(i, j)]).into_pyarray(py)
}

/// Loads a Middlebury folder (`calib.txt`, `im0.png`, `im1.png`, optional `disp0.pfm` /
/// `disp0GT.pfm` and `mask0nocc.png`). Returns a dict: `left`, `right` (uint8 (H, W, 3)),
/// `disparity` (float32 (H, W), inf unknown, or None), `mask` (uint8 (H, W): 255 non-occluded,
/// 128 occluded, 0 no ground truth; or None), `calib` (dict: `cam0`, `cam1` 3x3 float64,
/// `doffs`, `baseline_mm`, `width`, `height`, `ndisp`, and `isint`, `vmin`, `vmax`, `dyavg`,
/// `dymax` or None), `focal_px`, `baseline_m`. Depth: `baseline_m * focal_px / (d + doffs)`.
#[pyfunction]
fn load_middlebury(py: Python<'_>, dir: PathBuf) -> PyResult<Bound<'_, PyDict>> {
    let m = py.detach(|| middlebury::load_middlebury(&dir)).py()?;
    let (w, h) = (m.calib.width as usize, m.calib.height as usize);
    let rgb = |img: image::RgbImage| Array3::from_shape_vec((h, w, 3), img.into_raw()).map_err(|e| bad(e.to_string()));
    let d = PyDict::new(py);
    d.set_item("left", rgb(m.left)?.into_pyarray(py))?;
    d.set_item("right", rgb(m.right)?.into_pyarray(py))?;
    match m.disparity {
        Some(disp) => d.set_item("disparity", Array2::from_shape_vec((h, w), disp.into_raw()).map_err(|e| bad(e.to_string()))?.into_pyarray(py))?,
        None => d.set_item("disparity", py.None())?,
    }
    match m.mask {
        Some(mask) => d.set_item("mask", Array2::from_shape_vec((h, w), mask.into_raw()).map_err(|e| bad(e.to_string()))?.into_pyarray(py))?,
        None => d.set_item("mask", py.None())?,
    }
    let c = &m.calib;
    let cd = PyDict::new(py);
    cd.set_item("cam0", matrix3_out(py, &c.cam0))?;
    cd.set_item("cam1", matrix3_out(py, &c.cam1))?;
    cd.set_item("doffs", c.doffs)?;
    cd.set_item("baseline_mm", c.baseline_mm)?;
    cd.set_item("width", c.width)?;
    cd.set_item("height", c.height)?;
    cd.set_item("ndisp", c.ndisp)?;
    cd.set_item("isint", c.isint)?;
    cd.set_item("vmin", c.vmin)?;
    cd.set_item("vmax", c.vmax)?;
    cd.set_item("dyavg", c.dyavg)?;
    cd.set_item("dymax", c.dymax)?;
    d.set_item("calib", cd)?;
    d.set_item("focal_px", c.focal_px())?;
    d.set_item("baseline_m", c.baseline_mm * 1e-3)?;
    Ok(d)
}

/// Registers the functions on the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(icp_point_to_plane, m)?)?;
    m.add_function(wrap_pyfunction!(shape_metrics, m)?)?;
    m.add_function(wrap_pyfunction!(load_middlebury, m)?)?;
    Ok(())
}

//! Bindings of `uw_eval`: shape accuracy by point-to-plane ICP onto a ground-truth mesh,
//! and Middlebury dataset folders as numpy arrays.

use crate::errors::{IntoPy, InvalidParameterError};
use crate::records::{float_image, grey_image, isometry, matrix, record, rgb_image};
use nalgebra::{Isometry3, Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion, Vector3};
use numpy::{PyArray2, PyArray3, PyReadonlyArray2};
use pyo3::prelude::*;
use std::path::PathBuf;
use uw_core::mesh::TriMesh;
use uw_eval::{IcpOptions, middlebury};

fn bad(msg: String) -> PyErr {
    InvalidParameterError::new_err(msg)
}

record! {
    /// What `icp_point_to_plane` returns (`uw_eval::IcpResult`).
    PyIcpResult => "IcpResult" {
        /// The rigid transform found, 4x4 float64 (source points into the mesh frame).
        target_from_source: Py<PyArray2<f64>>,
        /// RMS point-to-mesh distance of the inliers after ICP, metres.
        rmse_m: f64,
        /// The same at the initial pose, metres.
        rmse_before_m: f64,
        /// Inlier pairs after ICP.
        inliers: usize,
        /// Inlier pairs at the initial pose.
        inliers_before: usize,
        /// Iterations run.
        iterations: usize,
        /// Whether a stopping tolerance was reached.
        converged: bool,
    }
}

record! {
    /// What `shape_metrics` returns (`uw_eval::ShapeMetrics`): report figures in millimetres.
    PyShapeMetrics => "ShapeMetrics" {
        /// RMSE after ICP, mm.
        rmse_mm: f64,
        /// RMSE before ICP, mm.
        rmse_before_icp_mm: f64,
        /// Points given.
        points: usize,
        /// Inliers after ICP.
        inliers: usize,
        /// ICP iterations.
        iterations: usize,
        /// Whether ICP converged.
        converged: bool,
    }
}

record! {
    /// A Middlebury `calib.txt` (`uw_eval::middlebury::MiddleburyCalib`); `baseline_mm` is the
    /// file's own field (the file is in millimetres); `MiddleburyPair.baseline_m` is metres.
    PyMiddleburyCalib => "MiddleburyCalib" {
        /// Left intrinsic matrix, 3x3 float64.
        cam0: Py<PyArray2<f64>>,
        /// Right intrinsic matrix, 3x3 float64.
        cam1: Py<PyArray2<f64>>,
        /// `cx1 - cx0`, px.
        doffs: f64,
        /// Baseline as in the file, mm.
        baseline_mm: f64,
        /// Image width, px.
        width: u32,
        /// Image height, px.
        height: u32,
        /// Disparity search bound, px.
        ndisp: u32,
        /// Whether the ground truth is integer.
        isint: Option<bool>,
        /// Lowest disparity of the truth.
        vmin: Option<f64>,
        /// Highest disparity of the truth.
        vmax: Option<f64>,
        /// Mean vertical disparity of the pair.
        dyavg: Option<f64>,
        /// Largest vertical disparity of the pair.
        dymax: Option<f64>,
    }
}

record! {
    /// What `load_middlebury` returns (`uw_eval::middlebury::MiddleburyPair`).
    PyMiddleburyPair => "MiddleburyPair" {
        /// Left image `im0.png`, uint8 (H, W, 3).
        left: Py<PyArray3<u8>>,
        /// Right image `im1.png`, uint8 (H, W, 3).
        right: Py<PyArray3<u8>>,
        /// Ground-truth disparity, float32 (H, W), `inf` unknown.
        disparity: Option<Py<PyArray2<f32>>>,
        /// `mask0nocc.png`, uint8 (H, W): 255 non-occluded, 128 occluded, 0 no truth.
        mask: Option<Py<PyArray2<u8>>>,
        /// The calibration file.
        calib: Py<PyMiddleburyCalib>,
        /// Focal length, px.
        focal_px: f64,
        /// Baseline, metres.
        baseline_m: f64,
    }
}

fn rows3<T: Copy + numpy::Element, U>(
    name: &str,
    a: &PyReadonlyArray2<'_, T>,
    f: impl Fn(T, T, T) -> U,
) -> PyResult<Vec<U>> {
    let a = a.as_array();
    if a.ncols() != 3 {
        return Err(bad(format!("{name} must have shape (N, 3), got {:?}", a.shape())));
    }
    Ok(a.outer_iter().map(|r| f(r[0], r[1], r[2])).collect())
}

fn mesh_in(
    positions: &PyReadonlyArray2<'_, f64>,
    triangles: &PyReadonlyArray2<'_, u32>,
) -> PyResult<TriMesh> {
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
        return Err(bad(format!(
            "initial_target_from_source must be a 4x4 matrix, got shape {:?}",
            v.shape()
        )));
    }
    let m = Matrix4::from_fn(|i, j| v[(i, j)]);
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into();
    let last = [m[(3, 0)], m[(3, 1)], m[(3, 2)], m[(3, 3)]];
    if !m.iter().all(|x| x.is_finite())
        || (r.transpose() * r - Matrix3::identity()).norm() > 1e-6
        || r.determinant() <= 0.0
        || last != [0.0, 0.0, 0.0, 1.0]
    {
        return Err(bad(
            "initial_target_from_source must be a rigid transform [R t; 0 0 0 1] with R a rotation"
                .into(),
        ));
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
        initial_target_from_source: initial_target_from_source
            .as_ref()
            .map(isometry_in)
            .transpose()?
            .unwrap_or(d.initial_target_from_source),
    })
}

/// Point-to-plane ICP of `points` (N, 3) onto the triangle mesh (`mesh_positions` (V, 3)
/// float64, `mesh_triangles` (M, 3) uint32), exact point-to-triangle distances, trimmed.
/// Options left `None` take the library defaults (50 iterations, 0.02 m, 0.05, 1e-7 m, 1e-6,
/// identity). Returns an `IcpResult`.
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
) -> PyResult<PyIcpResult> {
    let pts = rows3("points", &points, Vector3::new)?;
    let mesh = mesh_in(&mesh_positions, &mesh_triangles)?;
    let opts = options(
        max_iterations,
        max_correspondence_m,
        trim_fraction,
        tolerance_m,
        relative_rmse,
        initial_target_from_source,
    )?;
    let r = py.detach(|| uw_eval::icp_point_to_plane(&pts, &mesh, &opts)).py()?;
    Ok(PyIcpResult {
        target_from_source: isometry(py, &r.target_from_source),
        rmse_m: r.rmse_m,
        rmse_before_m: r.rmse_before_m,
        inliers: r.inliers,
        inliers_before: r.inliers_before,
        iterations: r.iterations,
        converged: r.converged,
    })
}

/// Shape accuracy as the paper reports it: RMSE (mm) of `points` to the ground-truth mesh after
/// ICP, and before. Same arguments as `icp_point_to_plane`. Returns `ShapeMetrics`.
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
) -> PyResult<PyShapeMetrics> {
    let pts = rows3("points", &points, Vector3::new)?;
    let mesh = mesh_in(&mesh_positions, &mesh_triangles)?;
    let opts = options(
        max_iterations,
        max_correspondence_m,
        trim_fraction,
        tolerance_m,
        relative_rmse,
        initial_target_from_source,
    )?;
    let s = py.detach(|| uw_eval::shape_metrics(&pts, &mesh, &opts)).py()?;
    Ok(PyShapeMetrics {
        rmse_mm: s.rmse_mm,
        rmse_before_icp_mm: s.rmse_before_icp_mm,
        points: s.points,
        inliers: s.inliers,
        iterations: s.iterations,
        converged: s.converged,
    })
}

/// Loads a Middlebury folder (`calib.txt`, `im0.png`, `im1.png`, optional `disp0.pfm` /
/// `disp0GT.pfm` and `mask0nocc.png`) into a `MiddleburyPair`. Depth in metres:
/// `baseline_m * focal_px / (disparity + calib.doffs)`.
#[pyfunction]
fn load_middlebury(py: Python<'_>, dir: PathBuf) -> PyResult<PyMiddleburyPair> {
    let m = py.detach(|| middlebury::load_middlebury(&dir)).py()?;
    let c = &m.calib;
    let calib = PyMiddleburyCalib {
        cam0: matrix(py, &c.cam0),
        cam1: matrix(py, &c.cam1),
        doffs: c.doffs,
        baseline_mm: c.baseline_mm,
        width: c.width,
        height: c.height,
        ndisp: c.ndisp,
        isint: c.isint,
        vmin: c.vmin,
        vmax: c.vmax,
        dyavg: c.dyavg,
        dymax: c.dymax,
    };
    Ok(PyMiddleburyPair {
        left: rgb_image(py, &m.left),
        right: rgb_image(py, &m.right),
        disparity: m.disparity.as_ref().map(|d| float_image(py, d)),
        mask: m.mask.as_ref().map(|g| grey_image(py, g)),
        calib: Py::new(py, calib)?,
        focal_px: c.focal_px(),
        baseline_m: c.baseline_mm * 1e-3,
    })
}

/// Registers the functions on the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyIcpResult>()?;
    m.add_class::<PyShapeMetrics>()?;
    m.add_class::<PyMiddleburyCalib>()?;
    m.add_class::<PyMiddleburyPair>()?;
    m.add_function(wrap_pyfunction!(icp_point_to_plane, m)?)?;
    m.add_function(wrap_pyfunction!(shape_metrics, m)?)?;
    m.add_function(wrap_pyfunction!(load_middlebury, m)?)?;
    Ok(())
}

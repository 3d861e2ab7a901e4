//! Bindings of `uw_core::calib::{zhang, stereo, folder, port}`: mono and stereo calibration from
//! corners, stereo calibration straight from images or a folder of image pairs, and the port fit.

use crate::camera::{PyPinholeCamera, PyStereoCalibration};
use crate::errors::{IntoPy, MismatchError};
use crate::records::{isometry, record};
use nalgebra::{Isometry3, Vector2, Vector3};
use numpy::ndarray::Array3;
use numpy::{IntoPyArray, PyArray2, PyArray3, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use std::path::PathBuf;
use uw_core::calib::Checkerboard;
use uw_core::calib::folder::{
    ImageCalibration, StereoViewImages, ViewImage, calibrate_stereo_folder as folder,
    calibrate_stereo_images as images,
};
use uw_core::calib::stereo::{StereoOptions, StereoResult, calibrate_stereo as stereo};
use uw_core::calib::zhang::{
    CalibrationOptions, MonoCalibration, OutlierView, ViewObservations, calibrate_camera as mono,
};

record! {
    /// A view whose reprojection error was far above the others' (`uw_core::calib::zhang::OutlierView`).
    PyOutlierView => "OutlierView" {
        /// Index of the view in the input lists.
        view: usize,
        /// Its RMS reprojection error, px.
        rms_px: f64,
        /// The explanation.
        reason: String,
    }
}

record! {
    /// What `calibrate_camera` returns (`uw_core::calib::zhang::MonoCalibration`).
    PyMonoCalibration => "MonoCalibration" {
        /// The calibrated camera (`k_matrix()`, `distortion` in OpenCV order k1 k2 p1 p2 k3).
        camera: PyPinholeCamera,
        /// RMS reprojection error over the used views, px.
        rms_px: f64,
        /// Indices of the views used.
        views: Vec<usize>,
        /// RMS reprojection error of each used view, px.
        per_view_rms_px: Vec<f64>,
        /// Board pose in the camera for each used view, (V, 4, 4) float64.
        cam_from_board: Py<PyArray3<f64>>,
        /// Views much worse than the others.
        outliers: Vec<Py<PyOutlierView>>,
        /// Views dropped as outliers (with `drop_outliers`).
        dropped_views: Vec<usize>,
        /// Levenberg-Marquardt iterations.
        iterations: usize,
        /// Whether the fit converged.
        converged: bool,
    }
}

record! {
    /// What `calibrate_stereo` returns (`uw_core::calib::stereo::StereoResult`).
    PyStereoCalibrationResult => "StereoCalibrationResult" {
        /// The stereo calibration (depth tag: the median board distance along the left axis).
        calibration: PyStereoCalibration,
        /// The left camera's own calibration.
        left: Py<PyMonoCalibration>,
        /// The right camera's own calibration.
        right: Py<PyMonoCalibration>,
        /// Right camera pose in the left frame, 4x4 float64.
        left_from_right: Py<PyArray2<f64>>,
        /// Its inverse: OpenCV's `[R T; 0 0 0 1]` (`x_right = R x_left + T`, metres).
        right_from_left: Py<PyArray2<f64>>,
        /// Baseline, metres.
        baseline_m: f64,
        /// Median board distance along the left optical axis, metres.
        depth_m: Option<f64>,
        /// RMS reprojection error of the joint fit, px.
        rms_px: f64,
        /// Indices of the views used by the joint fit.
        views: Vec<usize>,
        /// RMS reprojection error of each of those views (both cameras), px.
        per_view_rms_px: Vec<f64>,
        /// Outliers of the joint fit.
        outliers: Vec<Py<PyOutlierView>>,
        /// Views dropped from the joint fit.
        dropped_views: Vec<usize>,
        /// Whether the joint fit converged.
        converged: bool,
    }
}

record! {
    /// A view (or one camera of it) that `calibrate_stereo_images` / `calibrate_stereo_folder`
    /// did not use (`uw_core::calib::folder::RejectedView`).
    PyRejectedView => "RejectedView" {
        /// Index of the view in the input (sorted by id for a folder).
        view: usize,
        /// The view's id: the `<id>` of `left_<id>.png`, or the index as text.
        id: String,
        /// "left", "right" or "stereo".
        camera: String,
        /// Why: the detector's reason, the missing file, or `outlier: ...`.
        reason: String,
    }
}

record! {
    /// An outlier view of the mono or joint fits (`uw_core::calib::folder::ReportedOutlier`).
    PyReportedOutlier => "ReportedOutlier" {
        /// Index of the view in the input.
        view: usize,
        /// The view's id.
        id: String,
        /// "left", "right" (mono fits) or "stereo" (joint fit).
        camera: String,
        /// RMS reprojection error of the view, px.
        rms_px: f64,
        /// The explanation.
        reason: String,
        /// Whether the view was dropped and the fit repeated.
        dropped: bool,
    }
}

record! {
    /// What `calibrate_stereo_images` and `calibrate_stereo_folder` return
    /// (`uw_core::calib::folder::ImageCalibration`).
    PyImageCalibration => "ImageCalibration" {
        /// The stereo fit; its view indices index `view_ids`.
        stereo: Py<PyStereoCalibrationResult>,
        /// The id of every input view, by index.
        view_ids: Vec<String>,
        /// Views or cameras not used, with reasons (dropped outliers included).
        rejected: Vec<Py<PyRejectedView>>,
        /// Outliers of the mono and joint fits, kept or dropped.
        outliers: Vec<Py<PyReportedOutlier>>,
    }
}

record! {
    /// What `fit_ports_folder` returns (`uw_core::calib::port::PortFit`).
    PyPortFit => "PortFit" {
        /// The rig with its fitted physical section, the under-water calibration in place of the
        /// in-air one.
        rig: Py<crate::camera::PyRig>,
        /// Lens centre to inner glass surface, left and right camera, metres.
        lens_to_glass_m: (f64, f64),
        /// One standard deviation of each, metres (None where the covariance failed).
        lens_to_glass_std_m: (Option<f64>, Option<f64>),
        /// Port tilts about x then y, radians, left then right (None unless fitted).
        tilt_rad: Option<((f64, f64), (f64, f64))>,
        /// RMS reprojection error over both images after the fit, px.
        rms_px: f64,
        /// The same with the start distance (poses adjusted), px.
        start_rms_px: f64,
        /// Largest change of a refined in-air parameter, in its in-air standard deviations.
        largest_prior_shift_sigma: f64,
        /// Whether the joint fit met its convergence test.
        converged: bool,
    }
}

fn board_points_in(a: &PyReadonlyArray2<'_, f64>) -> PyResult<Vec<Vector3<f64>>> {
    let s = a.shape();
    if s[1] != 3 && s[1] != 2 {
        return Err(PyValueError::new_err(format!(
            "object_points: expected shape (N, 3) or (N, 2), got ({}, {})",
            s[0], s[1]
        )));
    }
    let v = a.as_array();
    Ok((0..s[0])
        .map(|i| Vector3::new(v[[i, 0]], v[[i, 1]], if s[1] == 3 { v[[i, 2]] } else { 0.0 }))
        .collect())
}

/// Per-view observations of one camera; `None` entries (board not detected) are skipped.
fn observations(
    obj: &[Vector3<f64>],
    views: &[Option<PyReadonlyArray2<'_, f64>>],
    what: &str,
) -> PyResult<Vec<ViewObservations>> {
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

fn outliers_out(py: Python<'_>, o: &[OutlierView]) -> PyResult<Vec<Py<PyOutlierView>>> {
    o.iter()
        .map(|o| {
            Py::new(py, PyOutlierView { view: o.view, rms_px: o.rms_px, reason: o.reason.clone() })
        })
        .collect()
}

fn poses_out(py: Python<'_>, poses: &[Isometry3<f64>]) -> Py<PyArray3<f64>> {
    let mut a = Array3::<f64>::zeros((poses.len(), 4, 4));
    for (k, p) in poses.iter().enumerate() {
        let h = p.to_homogeneous();
        for i in 0..4 {
            for j in 0..4 {
                a[(k, i, j)] = h[(i, j)];
            }
        }
    }
    a.into_pyarray(py).unbind()
}

fn mono_out(py: Python<'_>, m: &MonoCalibration) -> PyResult<PyMonoCalibration> {
    Ok(PyMonoCalibration {
        camera: PyPinholeCamera { inner: m.camera },
        rms_px: m.rms_px,
        views: m.views.iter().map(|v| v.view).collect(),
        per_view_rms_px: m.views.iter().map(|v| v.rms_px).collect(),
        cam_from_board: poses_out(
            py,
            &m.views.iter().map(|v| v.cam_from_board).collect::<Vec<_>>(),
        ),
        outliers: outliers_out(py, &m.outliers)?,
        dropped_views: m.dropped_views.clone(),
        iterations: m.iterations,
        converged: m.converged,
    })
}

fn stereo_out(py: Python<'_>, res: &StereoResult) -> PyResult<PyStereoCalibrationResult> {
    let c = &res.calibration;
    Ok(PyStereoCalibrationResult {
        calibration: PyStereoCalibration { inner: c.clone() },
        left: Py::new(py, mono_out(py, &res.left)?)?,
        right: Py::new(py, mono_out(py, &res.right)?)?,
        left_from_right: isometry(py, &c.left_from_right),
        right_from_left: isometry(py, &c.left_from_right.inverse()),
        baseline_m: c.baseline_m(),
        depth_m: c.depth_m,
        rms_px: res.rms_px,
        views: res.views.iter().map(|v| v.view).collect(),
        per_view_rms_px: res.views.iter().map(|v| v.rms_px).collect(),
        outliers: outliers_out(py, &res.outliers)?,
        dropped_views: res.dropped_views.clone(),
        converged: res.converged,
    })
}

fn image_calibration_out(py: Python<'_>, r: &ImageCalibration) -> PyResult<PyImageCalibration> {
    Ok(PyImageCalibration {
        stereo: Py::new(py, stereo_out(py, &r.result)?)?,
        view_ids: r.view_ids.clone(),
        rejected: r
            .rejected
            .iter()
            .map(|v| {
                Py::new(
                    py,
                    PyRejectedView {
                        view: v.view,
                        id: v.id.clone(),
                        camera: v.camera.into(),
                        reason: v.reason.clone(),
                    },
                )
            })
            .collect::<PyResult<_>>()?,
        outliers: r
            .outliers
            .iter()
            .map(|o| {
                let camera = o.camera.into();
                Py::new(
                    py,
                    PyReportedOutlier {
                        view: o.view,
                        id: o.id.clone(),
                        camera,
                        rms_px: o.rms_px,
                        reason: o.reason.clone(),
                        dropped: o.dropped,
                    },
                )
            })
            .collect::<PyResult<_>>()?,
    })
}

fn stereo_options(
    refine_intrinsics: bool,
    fix_k3: bool,
    fix_tangential: bool,
    drop_outliers: bool,
) -> StereoOptions {
    StereoOptions {
        mono: CalibrationOptions { fix_k3, fix_tangential, drop_outliers, ..Default::default() },
        refine_intrinsics,
    }
}

/// Calibrates one camera from views of a planar board (Zhang's closed form + Levenberg-Marquardt).
///
/// `object_points`: `(N, 3)` board points in metres with z = 0 (or `(N, 2)`), shared by all views.
/// `image_points_per_view`: list of `(N, 2)` pixel arrays, `None` for views without a detection.
/// `image_size`: `(width, height)`. Returns a `MonoCalibration`.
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
) -> PyResult<PyMonoCalibration> {
    let obj = board_points_in(&object_points)?;
    let views = observations(&obj, &image_points_per_view, "image_points_per_view")?;
    let opts = CalibrationOptions { fix_k3, fix_tangential, drop_outliers, ..Default::default() };
    let res = py.detach(|| mono(&views, image_size.0, image_size.1, &opts)).py()?;
    mono_out(py, &res)
}

/// Calibrates a stereo pair: each camera alone, then the right camera's pose in the left one
/// (joint LM over the pose and the board poses, and the intrinsics unless
/// `refine_intrinsics=False`). Lists are per view; `None` where a camera did not see the board
/// (stereo uses views seen by both). Returns a `StereoCalibrationResult`.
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
) -> PyResult<PyStereoCalibrationResult> {
    let obj = board_points_in(&object_points)?;
    let l = observations(&obj, &left_image_points, "left_image_points")?;
    let r = observations(&obj, &right_image_points, "right_image_points")?;
    let opts = stereo_options(refine_intrinsics, fix_k3, fix_tangential, drop_outliers);
    let res = py.detach(|| stereo(&l, &r, image_size, image_size, &opts)).py()?;
    stereo_out(py, &res)
}

fn grey_in(name: String, a: &PyReadonlyArray2<'_, u8>) -> PyResult<ViewImage> {
    let v = a.as_array();
    let (h, w) = v.dim();
    let image = image::GrayImage::from_vec(w as u32, h as u32, v.iter().copied().collect())
        .ok_or_else(|| MismatchError::new_err(format!("{name}: cannot make a {w}x{h} image")))?;
    Ok(ViewImage { name, image: Some(image) })
}

/// Stereo calibration from pairs of 8-bit grey `(H, W)` images of a `cols x rows` inner-corner
/// board with `square_m` squares (`uw_core::calib::folder::calibrate_stereo_images`, the code
/// behind `uw-recon calibrate`). Views whose board is not found whole are rejected with the
/// detector's reason instead of failing the calibration. Returns an `ImageCalibration` (view ids
/// are the indices as text).
#[pyfunction]
#[pyo3(signature = (left_images, right_images, cols, rows, square_m, *, refine_intrinsics=true, fix_k3=false, fix_tangential=false, drop_outliers=false))]
#[allow(clippy::too_many_arguments)]
fn calibrate_stereo_images<'py>(
    py: Python<'py>,
    left_images: Vec<PyReadonlyArray2<'py, u8>>,
    right_images: Vec<PyReadonlyArray2<'py, u8>>,
    cols: u32,
    rows: u32,
    square_m: f64,
    refine_intrinsics: bool,
    fix_k3: bool,
    fix_tangential: bool,
    drop_outliers: bool,
) -> PyResult<PyImageCalibration> {
    if left_images.len() != right_images.len() {
        return Err(MismatchError::new_err(format!(
            "{} left images but {} right images; pass pairs",
            left_images.len(),
            right_images.len()
        )));
    }
    let views = left_images
        .iter()
        .zip(&right_images)
        .enumerate()
        .map(|(i, (l, r))| {
            Ok(StereoViewImages {
                id: i.to_string(),
                left: grey_in(format!("left image {i}"), l)?,
                right: grey_in(format!("right image {i}"), r)?,
            })
        })
        .collect::<PyResult<Vec<_>>>()?;
    let board = Checkerboard::new(cols, rows, square_m);
    let opts = stereo_options(refine_intrinsics, fix_k3, fix_tangential, drop_outliers);
    let r = py.detach(|| images(&views, &board, &opts)).py()?;
    image_calibration_out(py, &r)
}

/// Stereo calibration from a folder of `left_<id>.png` / `right_<id>.png` pairs, exactly as
/// `uw-recon calibrate DIR` does it (`uw_core::calib::folder::calibrate_stereo_folder`); a view
/// missing one of its files is rejected, not fatal. Returns an `ImageCalibration`.
#[pyfunction]
#[pyo3(signature = (dir, cols, rows, square_m, *, refine_intrinsics=true, fix_k3=false, fix_tangential=false, drop_outliers=false))]
#[allow(clippy::too_many_arguments)]
fn calibrate_stereo_folder(
    py: Python<'_>,
    dir: PathBuf,
    cols: u32,
    rows: u32,
    square_m: f64,
    refine_intrinsics: bool,
    fix_k3: bool,
    fix_tangential: bool,
    drop_outliers: bool,
) -> PyResult<PyImageCalibration> {
    let board = Checkerboard::new(cols, rows, square_m);
    let opts = stereo_options(refine_intrinsics, fix_k3, fix_tangential, drop_outliers);
    let r = py.detach(|| folder(&dir, &board, &opts)).py()?;
    image_calibration_out(py, &r)
}

/// The port fit on a folder of under-water pairs (`uw-recon calibrate DIR --append
/// --fit-port`): calibrates the folder, then fits both ports with the cameras of `rig`'s in-air
/// calibration (`uw_core::calib::port::fit_ports_into_rig`); `rig` itself is not changed.
#[pyfunction]
#[pyo3(signature = (dir, rig, cols, rows, square_m, *, glass_thickness_m, n_glass, n_water, initial_lens_to_glass_m=0.01, fit_tilt=false))]
#[allow(clippy::too_many_arguments)]
fn fit_ports_folder(
    py: Python<'_>,
    dir: PathBuf,
    rig: &crate::camera::PyRig,
    cols: u32,
    rows: u32,
    square_m: f64,
    glass_thickness_m: f64,
    n_glass: f64,
    n_water: f64,
    initial_lens_to_glass_m: f64,
    fit_tilt: bool,
) -> PyResult<PyPortFit> {
    let board = Checkerboard::new(cols, rows, square_m);
    let opts = uw_core::calib::port::PortFitOptions {
        glass_thickness_m,
        n_glass,
        n_water,
        initial_lens_to_glass_m,
        fit_tilt,
        ..Default::default()
    };
    let mut out = rig.inner.clone();
    let fit = py
        .detach(|| -> uw_core::Result<_> {
            opts.validate()?;
            let water = folder(&dir, &board, &stereo_options(true, false, false, false))?;
            uw_core::calib::port::fit_ports_into_rig(&mut out, &water, &opts)
        })
        .py()?;
    let [l, r] = fit.ports;
    Ok(PyPortFit {
        rig: Py::new(py, crate::camera::PyRig { inner: out })?,
        lens_to_glass_m: (l.lens_to_glass_m.value, r.lens_to_glass_m.value),
        lens_to_glass_std_m: (l.lens_to_glass_m.std, r.lens_to_glass_m.std),
        tilt_rad: l
            .tilt_rad
            .zip(r.tilt_rad)
            .map(|(a, b)| ((a[0].value, a[1].value), (b[0].value, b[1].value))),
        rms_px: fit.rms_px,
        start_rms_px: fit.start_rms_px,
        largest_prior_shift_sigma: fit.largest_prior_shift_sigma,
        converged: fit.converged,
    })
}

/// Inner-corner positions `(cols*rows, 3)` of a board with `square_m` squares, metres, z = 0, in
/// the detector's row-major order (`uw_core::calib::Checkerboard::corners`).
#[pyfunction]
fn board_points(
    py: Python<'_>,
    cols: u32,
    rows: u32,
    square_m: f64,
) -> PyResult<Py<PyArray2<f64>>> {
    let board = Checkerboard::new(cols, rows, square_m);
    board.validate().py()?;
    Ok(crate::records::vectors(py, &board.corners()))
}

/// Adds this module's classes and functions to `m`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyOutlierView>()?;
    m.add_class::<PyMonoCalibration>()?;
    m.add_class::<PyStereoCalibrationResult>()?;
    m.add_class::<PyRejectedView>()?;
    m.add_class::<PyReportedOutlier>()?;
    m.add_class::<PyImageCalibration>()?;
    m.add_class::<PyPortFit>()?;
    m.add_function(wrap_pyfunction!(calibrate_camera, m)?)?;
    m.add_function(wrap_pyfunction!(calibrate_stereo, m)?)?;
    m.add_function(wrap_pyfunction!(calibrate_stereo_images, m)?)?;
    m.add_function(wrap_pyfunction!(calibrate_stereo_folder, m)?)?;
    m.add_function(wrap_pyfunction!(fit_ports_folder, m)?)?;
    m.add_function(wrap_pyfunction!(board_points, m)?)?;
    Ok(())
}

//! The reconstruction pipeline (`uw_pipeline`) for Python: a raw stereo pair of a rig in,
//! a dict of numpy arrays out; scene folders and scoring.

use crate::camera::PyRig;
use crate::errors::{IntoPy, InvalidParameterError, MismatchError};
use numpy::ndarray::{Array2, Array3};
use numpy::{IntoPyArray, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use uw_core::mesh::TriMesh;
use uw_core::pfm::FloatImage;
use uw_eval::{GroundTruth, Scores};
use uw_pipeline::{Pipeline, ReconstructOptions, StereoInput};

fn bad(msg: String) -> PyErr {
    InvalidParameterError::new_err(msg)
}

/// A `Rig` object, a rig JSON path or a built-in rig name.
fn rig_in(rig: &Bound<'_, PyAny>) -> PyResult<uw_core::Rig> {
    if let Ok(r) = rig.extract::<PyRig>() {
        return Ok(r.inner);
    }
    if let Ok(p) = rig.extract::<PathBuf>() {
        return uw_core::presets::rig_from_name_or_path(&p.to_string_lossy()).py();
    }
    Err(bad("rig: give a uwcore.Rig, a rig JSON path or a built-in rig name".into()))
}

/// `(H, W, 3)` uint8 RGB or `(H, W)` uint8 grey (replicated to RGB).
fn rgb_in(name: &str, a: &Bound<'_, PyAny>) -> PyResult<image::RgbImage> {
    if let Ok(a) = a.extract::<PyReadonlyArray3<'_, u8>>() {
        let v = a.as_array();
        let (h, w, c) = v.dim();
        if c != 3 {
            return Err(MismatchError::new_err(format!("{name}: expected (H, W, 3) uint8, got (H, W, {c})")));
        }
        return image::RgbImage::from_vec(w as u32, h as u32, v.iter().copied().collect())
            .ok_or_else(|| MismatchError::new_err(format!("{name}: cannot make a {w}x{h} image")));
    }
    if let Ok(a) = a.extract::<PyReadonlyArray2<'_, u8>>() {
        let v = a.as_array();
        let (h, w) = v.dim();
        return Ok(image::RgbImage::from_fn(w as u32, h as u32, |x, y| {
            let g = v[(y as usize, x as usize)];
            image::Rgb([g, g, g])
        }));
    }
    Err(bad(format!("{name}: expected a uint8 array of shape (H, W, 3) or (H, W)")))
}

/// `(H, W)` bool or uint8 (non-zero = target).
fn mask_in(name: &str, a: &Bound<'_, PyAny>) -> PyResult<image::GrayImage> {
    let (w, h, data): (usize, usize, Vec<u8>) = if let Ok(a) = a.extract::<PyReadonlyArray2<'_, bool>>() {
        let v = a.as_array();
        (v.ncols(), v.nrows(), v.iter().map(|&b| if b { 255 } else { 0 }).collect())
    } else if let Ok(a) = a.extract::<PyReadonlyArray2<'_, u8>>() {
        let v = a.as_array();
        (v.ncols(), v.nrows(), v.iter().map(|&b| if b != 0 { 255 } else { 0 }).collect())
    } else {
        return Err(bad(format!("{name}: expected a bool or uint8 array of shape (H, W)")));
    };
    image::GrayImage::from_vec(w as u32, h as u32, data).ok_or_else(|| MismatchError::new_err(format!("{name}: bad size")))
}

fn float_out(py: Python<'_>, img: &FloatImage) -> Py<PyAny> {
    let (w, h) = img.dimensions();
    Array2::from_shape_vec((h as usize, w as usize), img.as_raw().clone()).expect("shape").into_pyarray(py).into_any().unbind()
}

fn rgb_out(py: Python<'_>, img: &image::RgbImage) -> Py<PyAny> {
    let (w, h) = img.dimensions();
    Array3::from_shape_vec((h as usize, w as usize, 3), img.as_raw().clone()).expect("shape").into_pyarray(py).into_any().unbind()
}

fn mask_out(py: Python<'_>, m: &image::GrayImage) -> Py<PyAny> {
    let (w, h) = m.dimensions();
    Array2::from_shape_vec((h as usize, w as usize), m.as_raw().iter().map(|&v| v != 0).collect()).expect("shape").into_pyarray(py).into_any().unbind()
}

fn rows_out<T: Copy + numpy::Element, const N: usize>(py: Python<'_>, rows: &[[T; N]], zero: T) -> Py<PyAny> {
    let mut a = Array2::from_elem((rows.len(), N), zero);
    for (i, r) in rows.iter().enumerate() {
        for k in 0..N {
            a[(i, k)] = r[k];
        }
    }
    a.into_pyarray(py).into_any().unbind()
}

fn points_out(py: Python<'_>, pts: &[nalgebra::Vector3<f64>]) -> Py<PyAny> {
    rows_out(py, &pts.iter().map(|p| [p.x, p.y, p.z]).collect::<Vec<_>>(), 0.0)
}

fn points_in(name: &str, a: &PyReadonlyArray2<'_, f64>) -> PyResult<Vec<nalgebra::Vector3<f64>>> {
    let v = a.as_array();
    if v.ncols() != 3 {
        return Err(MismatchError::new_err(format!("{name}: expected shape (N, 3), got {:?}", a.shape())));
    }
    Ok(v.rows().into_iter().map(|r| nalgebra::Vector3::new(r[0], r[1], r[2])).collect())
}

/// A mesh as a dict: `vertices (N, 3)`, `triangles (M, 3)` uint32, `normals`, `colors`, `uvs`.
fn mesh_out<'py>(py: Python<'py>, m: &TriMesh) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("vertices", points_out(py, &m.positions))?;
    d.set_item("triangles", rows_out(py, &m.triangles, 0u32))?;
    d.set_item("normals", m.normals.as_ref().map(|n| points_out(py, n)))?;
    d.set_item("colors", m.colors.as_ref().map(|c| rows_out(py, c, 0u8)))?;
    d.set_item("uvs", m.uvs.as_ref().map(|u| rows_out(py, u, 0f32)))?;
    Ok(d)
}

fn mesh_in(d: &Bound<'_, PyAny>) -> PyResult<TriMesh> {
    let v: PyReadonlyArray2<'_, f64> = d.get_item("vertices")?.extract()?;
    let t: PyReadonlyArray2<'_, u32> = d.get_item("triangles")?.extract()?;
    let tv = t.as_array();
    if tv.ncols() != 3 {
        return Err(MismatchError::new_err("mesh triangles: expected shape (M, 3)"));
    }
    let m = TriMesh {
        positions: points_in("mesh vertices", &v)?,
        triangles: tv.rows().into_iter().map(|r| [r[0], r[1], r[2]]).collect(),
        ..Default::default()
    };
    m.validate().py()?;
    Ok(m)
}

fn scores_out<'py>(py: Python<'py>, s: &Scores) -> PyResult<Bound<'py, PyDict>> {
    let v = serde_json::to_value(s).map_err(|e| bad(e.to_string()))?;
    let d = PyDict::new(py);
    for (k, x) in v.as_object().expect("Scores is a struct") {
        match x {
            serde_json::Value::Number(n) if n.is_u64() => d.set_item(k, n.as_u64())?,
            serde_json::Value::Number(n) => d.set_item(k, n.as_f64())?,
            // NaN serialises as null: no ground truth for that metric.
            _ => d.set_item(k, py.None())?,
        }
    }
    Ok(d)
}

/// Reconstructs a raw stereo pair of `rig` (see `uw-recon reconstruct`): rectification for the
/// working depth, matching over the depth range's disparities, triangulation into the raw left
/// camera frame (exactly through the flat ports with `exact=True`), outlier removal, normals and
/// the 2.5-D mesh (plus screened Poisson with `poisson=True`).
///
/// Returns a dict: `disparity`, `confidence` (float32 (H, W), rectified left frame, inf where
/// invalid), `points` (N, 3) float64 metres, `colors` (N, 3) uint8, `normals` (N, 3), `pixels`
/// (N, 2) uint32 rectified left pixel of each point, `mesh` (dict: vertices, triangles, normals,
/// colors, uvs) or None, `poisson_mesh`, `approximate_points` (with `exact`), `rectified_left`,
/// `rectified_right` (uint8 (H, W, 3)), `rectified_mask` (bool or None), `timings` (stage ->
/// seconds), `seconds`, `summary_json` (str). With `out`, also writes every output file.
#[pyfunction]
#[pyo3(signature = (rig, left, right, left_mask=None, right_mask=None, matcher="sgm", *, depth_range_m=(0.3, 1.0), working_depth_m=None, exact=false, mesh=true, poisson=false, mask_ranges=true, out=None))]
#[allow(clippy::too_many_arguments)]
fn reconstruct<'py>(
    py: Python<'py>,
    rig: &Bound<'py, PyAny>,
    left: &Bound<'py, PyAny>,
    right: &Bound<'py, PyAny>,
    left_mask: Option<&Bound<'py, PyAny>>,
    right_mask: Option<&Bound<'py, PyAny>>,
    matcher: &str,
    depth_range_m: (f64, f64),
    working_depth_m: Option<f64>,
    exact: bool,
    mesh: bool,
    poisson: bool,
    mask_ranges: bool,
    out: Option<PathBuf>,
) -> PyResult<Bound<'py, PyDict>> {
    let rig = rig_in(rig)?;
    let input = StereoInput {
        left: rgb_in("left", left)?,
        right: rgb_in("right", right)?,
        left_mask: left_mask.map(|m| mask_in("left_mask", m)).transpose()?,
        right_mask: right_mask.map(|m| mask_in("right_mask", m)).transpose()?,
    };
    let estimator = uw_pipeline::estimate::by_name(matcher).py()?;
    let opts = ReconstructOptions {
        working_depth_m,
        min_depth_m: depth_range_m.0,
        max_depth_m: depth_range_m.1,
        mask_ranges,
        exact_triangulation: exact,
        mesh,
        poisson,
        ..Default::default()
    };
    let pipeline = Pipeline::new(opts).with_estimator(estimator);
    let r = py.detach(|| pipeline.reconstruct(&rig, &input, &mut |_, _| {})).py()?;
    let summary = uw_pipeline::summary_json(&r);
    if let Some(dir) = &out {
        py.detach(|| uw_pipeline::write_outputs(&r, dir, Some(&summary))).py()?;
    }
    let d = PyDict::new(py);
    d.set_item("disparity", float_out(py, &r.disparity.disparity))?;
    d.set_item("confidence", float_out(py, &r.disparity.confidence))?;
    d.set_item("points", points_out(py, &r.cloud.positions))?;
    d.set_item("colors", r.cloud.colors.as_ref().map(|c| rows_out(py, c, 0u8)))?;
    d.set_item("normals", r.cloud.normals.as_ref().map(|n| points_out(py, n)))?;
    d.set_item("pixels", rows_out(py, &r.pixels, 0u32))?;
    d.set_item("approximate_points", r.approximate_cloud.as_ref().map(|c| points_out(py, &c.positions)))?;
    d.set_item("mesh", r.mesh.as_ref().map(|m| mesh_out(py, m)).transpose()?)?;
    d.set_item("poisson_mesh", r.poisson_mesh.as_ref().map(|m| mesh_out(py, m)).transpose()?)?;
    d.set_item("rectified_left", rgb_out(py, &r.rectified_left))?;
    d.set_item("rectified_right", rgb_out(py, &r.rectified_right))?;
    d.set_item("rectified_mask", r.rectified_mask.as_ref().map(|m| mask_out(py, m)))?;
    let t = PyDict::new(py);
    for (k, v) in &r.timings {
        t.set_item(k, v)?;
    }
    d.set_item("timings", t)?;
    d.set_item("seconds", r.seconds)?;
    d.set_item("summary_json", serde_json::to_string_pretty(&summary).map_err(|e| bad(e.to_string()))?)?;
    Ok(d)
}

/// Reads a `uw-recon synth scene` folder. Returns a dict: `rig` (Rig), `left`, `right` (uint8
/// (H, W, 3)), `left_mask`, `right_mask` (bool or None), `disparity` (float32 ground truth,
/// rectified left frame, or None), `mesh` (dict with vertices, triangles, or None), `depth_m`.
#[pyfunction]
fn load_scene_dir<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let (rig, input, truth) = py.detach(|| uw_eval::load_scene_dir(&path)).py()?;
    let d = PyDict::new(py);
    d.set_item("rig", PyRig { inner: rig })?;
    d.set_item("left", rgb_out(py, &input.left))?;
    d.set_item("right", rgb_out(py, &input.right))?;
    d.set_item("left_mask", input.left_mask.as_ref().map(|m| mask_out(py, m)))?;
    d.set_item("right_mask", input.right_mask.as_ref().map(|m| mask_out(py, m)))?;
    d.set_item("disparity", truth.disparity.as_ref().map(|x| float_out(py, x)))?;
    d.set_item("mesh", truth.mesh.as_ref().map(|m| mesh_out(py, m)).transpose()?)?;
    d.set_item("depth_m", truth.depth_m)?;
    Ok(d)
}

/// Scores a `reconstruct` result against ground truth: disparity metrics (within the rectified
/// mask) against `truth_disparity`, shape RMSE (point-to-plane ICP) against `truth_mesh` (a dict
/// with `vertices`, `triangles`, as `load_scene_dir` returns). Returns a dict with
/// `bad_0_5_percent`, `bad_1_percent`, `bad_2_percent`, `bad_4_percent`, `bad_2_all_percent`,
/// `epe_px`, `density_percent`, `rmse_mm`, `rmse_before_icp_mm`, `rmse_approximate_mm`,
/// `rmse_approximate_before_icp_mm`, `points`, `seconds` (None where there is no truth).
#[pyfunction]
#[pyo3(signature = (result, truth_disparity=None, truth_mesh=None))]
fn score<'py>(
    py: Python<'py>,
    result: &Bound<'py, PyDict>,
    truth_disparity: Option<PyReadonlyArray2<'py, f32>>,
    truth_mesh: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let item = |k: &str| result.get_item(k)?.ok_or_else(|| bad(format!("result: no key {k:?}; pass what reconstruct returned")));
    let float_in = |a: PyReadonlyArray2<'_, f32>| -> PyResult<FloatImage> {
        let v = a.as_array();
        FloatImage::from_vec(v.ncols() as u32, v.nrows() as u32, v.iter().copied().collect()).ok_or_else(|| bad("bad disparity size".into()))
    };
    let disparity = float_in(item("disparity")?.extract()?)?;
    let mask = match result.get_item("rectified_mask")? {
        Some(m) if !m.is_none() => Some(mask_in("rectified_mask", &m)?),
        _ => None,
    };
    let cloud = points_in("points", &item("points")?.extract()?)?;
    let approx = match result.get_item("approximate_points")? {
        Some(a) if !a.is_none() => Some(points_in("approximate_points", &a.extract()?)?),
        _ => None,
    };
    let seconds: f64 = item("seconds")?.extract()?;
    let truth = GroundTruth {
        disparity: truth_disparity.map(float_in).transpose()?,
        mesh: truth_mesh.map(mesh_in).transpose()?,
        depth_m: None,
    };
    let s = py
        .detach(|| uw_eval::score_parts(&disparity, mask.as_ref(), &cloud, approx.as_deref(), seconds, &truth))
        .py()?;
    scores_out(py, &s)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(reconstruct, m)?)?;
    m.add_function(wrap_pyfunction!(load_scene_dir, m)?)?;
    m.add_function(wrap_pyfunction!(score, m)?)?;
    Ok(())
}

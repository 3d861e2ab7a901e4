//! The reconstruction pipeline (`uw_pipeline`) for Python: a raw stereo pair of a rig in, a
//! [`PyReconstruction`] record out; scene folders ([`PySceneDir`]) and scoring ([`PyScores`]).

use crate::camera::PyRig;
use crate::errors::{IntoPy, InvalidParameterError, MismatchError};
use crate::geometry3d::PyMesh;
use crate::records::{float_image, mask_image, record, rgb_image, rows, vectors};
use numpy::{
    PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods,
};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use uw_core::pfm::FloatImage;
use uw_eval::{GroundTruth, Scores};
use uw_pipeline::StereoInput;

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
            return Err(MismatchError::new_err(format!(
                "{name}: expected (H, W, 3) uint8, got (H, W, {c})"
            )));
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
pub(crate) fn mask_in(name: &str, a: &Bound<'_, PyAny>) -> PyResult<image::GrayImage> {
    let (w, h, data): (usize, usize, Vec<u8>) =
        if let Ok(a) = a.extract::<PyReadonlyArray2<'_, bool>>() {
            let v = a.as_array();
            (v.ncols(), v.nrows(), v.iter().map(|&b| if b { 255 } else { 0 }).collect())
        } else if let Ok(a) = a.extract::<PyReadonlyArray2<'_, u8>>() {
            let v = a.as_array();
            (v.ncols(), v.nrows(), v.iter().map(|&b| if b != 0 { 255 } else { 0 }).collect())
        } else {
            return Err(bad(format!("{name}: expected a bool or uint8 array of shape (H, W)")));
        };
    image::GrayImage::from_vec(w as u32, h as u32, data)
        .ok_or_else(|| MismatchError::new_err(format!("{name}: bad size")))
}

record! {
    /// What `reconstruct` returns: the fields of `uw_pipeline::Reconstruction` as numpy arrays.
    PyReconstruction => "Reconstruction" {
        /// Disparity, float32 (H, W), rectified left frame, `inf` where invalid.
        disparity: Py<PyArray2<f32>>,
        /// Matching confidence in [0, 1], float32 (H, W).
        confidence: Py<PyArray2<f32>>,
        /// The cleaned cloud, (N, 3) float64 metres, raw left camera frame.
        points: Py<PyArray2<f64>>,
        /// Colour of each point, (N, 3) uint8.
        colors: Option<Py<PyArray2<u8>>>,
        /// Unit normal of each point, (N, 3) float64.
        normals: Option<Py<PyArray2<f64>>>,
        /// Rectified left pixel (x, y) of each point, (N, 2) uint32.
        pixels: Py<PyArray2<u32>>,
        /// With `exact=True`: the approximate-model points of the same matches.
        approximate_points: Option<Py<PyArray2<f64>>>,
        /// The 2.5-D mesh (UVs index `texture`).
        mesh: Option<Py<PyMesh>>,
        /// The screened Poisson mesh (with `poisson=True`).
        poisson_mesh: Option<Py<PyMesh>>,
        /// Rectified left image, uint8 (H, W, 3).
        rectified_left: Py<PyArray3<u8>>,
        /// Rectified right image, uint8 (H, W, 3).
        rectified_right: Py<PyArray3<u8>>,
        /// Rectified left target mask, bool (H, W).
        rectified_mask: Option<Py<PyArray2<bool>>>,
        /// Rectified right target mask, bool (H, W).
        rectified_right_mask: Option<Py<PyArray2<bool>>>,
        /// The mesh texture and cloud colours (the rectified left image, restored when the
        /// pipeline has a texture stage), uint8 (H, W, 3).
        texture: Py<PyArray3<u8>>,
        /// The rectified left mask given with the input (the truth of `mask_iou` and `score`),
        /// bool (H, W).
        truth_mask: Option<Py<PyArray2<bool>>>,
        /// IoU of the left mask used with the masks given (rectified left frame; `None`
        /// without either).
        mask_iou: Option<f64>,
        /// `(min_disparity, num_disparities)` of the depth range.
        disparity_range: (i32, u32),
        /// `(min_disparity, num_disparities)` searched (narrowed by the masks).
        searched_range: (i32, u32),
        /// Depth tag of the calibration used (None: in air).
        calibration_depth_m: Option<f64>,
        /// Name of the disparity estimator.
        matcher: String,
        /// Seconds per stage, in pipeline order.
        timings: Py<PyDict>,
        /// Total seconds.
        seconds: f64,
        /// `summary.json` as text.
        summary_json: String,
    }
}

record! {
    /// What `load_scene_dir` returns: a `uw-recon synth scene` folder.
    PySceneDir => "SceneDir" {
        /// The rig (`rig.json`).
        rig: PyRig,
        /// Raw left image, uint8 (H, W, 3).
        left: Py<PyArray3<u8>>,
        /// Raw right image, uint8 (H, W, 3).
        right: Py<PyArray3<u8>>,
        /// Raw left target mask, bool (H, W) (`mask.png`).
        left_mask: Option<Py<PyArray2<bool>>>,
        /// Raw right target mask, bool (H, W) (`mask_right.png`).
        right_mask: Option<Py<PyArray2<bool>>>,
        /// Ground-truth disparity, float32 (H, W), rectified left frame, `inf` where invalid.
        disparity: Option<Py<PyArray2<f32>>>,
        /// The target surface, raw left camera frame (`mesh.ply`).
        mesh: Option<Py<PyMesh>>,
        /// The scene's target depth, metres (`scene.json`).
        depth_m: Option<f64>,
    }
}

record! {
    /// What `score` returns: `uw_eval::Scores` (None where there is no truth for a metric).
    PyScores => "Scores" {
        /// % of evaluated pixels off by more than 0.5 px.
        bad_0_5_percent: Option<f64>,
        /// % off by more than 1 px.
        bad_1_percent: Option<f64>,
        /// % off by more than 2 px.
        bad_2_percent: Option<f64>,
        /// % off by more than 4 px.
        bad_4_percent: Option<f64>,
        /// % of ground-truth pixels missing or off by more than 2 px.
        bad_2_all_percent: Option<f64>,
        /// Mean absolute disparity error, px.
        epe_px: Option<f64>,
        /// % of ground-truth pixels (inside the mask) with an estimate.
        density_percent: Option<f64>,
        /// Shape RMSE after point-to-plane ICP to the truth mesh, mm.
        rmse_mm: Option<f64>,
        /// The same before ICP, mm.
        rmse_before_icp_mm: Option<f64>,
        /// `rmse_mm` of the approximate-model cloud (exact reconstructions).
        rmse_approximate_mm: Option<f64>,
        /// `rmse_before_icp_mm` of the approximate-model cloud.
        rmse_approximate_before_icp_mm: Option<f64>,
        /// Points in the cloud (always set by `score`).
        points: Option<usize>,
        /// Reconstruction seconds (always set by `score`).
        seconds: Option<f64>,
    }
}

/// Reconstructs a raw stereo pair of `rig` (see `uw-recon reconstruct`): rectification for the
/// working depth, matching over the depth range's disparities, triangulation into the raw left
/// camera frame, outlier removal, normals and the 2.5-D mesh. Returns a `Reconstruction`; with
/// `out`, also writes every output file.
///
/// The stages come from one configuration, layered as the command line layers them: `preset`
/// ("fast", "balanced", "quality"), then `config` (a TOML file's path, or a dict in the
/// config's shape, e.g. `{"cloud": {"outlier_k": 8}}`), then the keyword settings: `matcher`
/// (sgm, sgm-5, sgm-3, semi-dense, mc-cnn-fast, ms-cnn-lin, ms-cnn-fcn), `model`, `head`,
/// `backend`, `aggregate`, `mask` ("auto", "unet", "given"/"truth", "none"), `mask_ranges`,
/// `texture` ("auto", "recovered", "raw"), `match_on` ("raw", "erased"), `net_backend`,
/// `unet_model`, `restore_model`, `depth_range_m`, `working_depth_m`, `exact` (or
/// `triangulation`), `mesh`, `poisson`; `uwcore.pipeline_config(...)` shows the result.
/// Masks given (`left_mask`, `right_mask`) are used unless `mask` says otherwise; they are also
/// the truth of `mask_iou` whatever `mask` is. Where the rig's central approximation exceeds
/// its bound (0.5 % of depth) over the depth range and the points are triangulated with it, a
/// `UserWarning` says so; the summary's `approximation` holds the check either way.
#[pyfunction]
#[pyo3(signature = (rig, left, right, left_mask=None, right_mask=None, matcher=None, *, preset=None, config=None, out=None, **settings))]
#[allow(clippy::too_many_arguments)] // the Python signature: pair, masks, matcher, the config's layers, out
fn reconstruct<'py>(
    py: Python<'py>,
    rig: &Bound<'py, PyAny>,
    left: &Bound<'py, PyAny>,
    right: &Bound<'py, PyAny>,
    left_mask: Option<&Bound<'py, PyAny>>,
    right_mask: Option<&Bound<'py, PyAny>>,
    matcher: Option<&str>,
    preset: Option<&str>,
    config: Option<&Bound<'py, PyAny>>,
    out: Option<PathBuf>,
    settings: Option<&Bound<'py, PyDict>>,
) -> PyResult<PyReconstruction> {
    let rig = rig_in(rig)?;
    let input = StereoInput {
        left: rgb_in("left", left)?,
        right: rgb_in("right", right)?,
        left_mask: left_mask.map(|m| mask_in("left_mask", m)).transpose()?,
        right_mask: right_mask.map(|m| mask_in("right_mask", m)).transpose()?,
    };
    let settings = match matcher {
        Some(m) => {
            let d = settings.map_or_else(|| PyDict::new(py), |s| s.copy().expect("a dict copies"));
            if d.contains("matcher")? {
                return Err(bad("matcher: given twice (positionally and as a keyword)".into()));
            }
            d.set_item("matcher", m)?;
            Some(d)
        }
        None => settings.cloned(),
    };
    let cfg = crate::config::config_from_py(preset, config, settings.as_ref())?;
    if cfg.masks.source == uw_pipeline::MaskSource::Given && input.left_mask.is_none() {
        return Err(bad(
            "mask=\"given\" (or \"truth\"): no masks were given; pass left_mask (and \
             right_mask), or use mask=\"auto\", \"unet\" or \"none\""
                .into(),
        ));
    }
    let pipeline = py.detach(|| cfg.build()).py()?;
    let r = py.detach(|| pipeline.reconstruct(&rig, &input, &mut |_, _| {})).py()?;
    // The rig's central approximation over the depth range, as the CLI reports it: in the
    // summary, and a Python `UserWarning` where the points carry its error.
    let notice = pipeline.approximation_notice(&rig).py()?;
    let mut summary = uw_pipeline::summary_json(&r);
    summary["approximation"] = serde_json::to_value(&notice).map_err(|e| bad(e.to_string()))?;
    if let Some(w) = notice.message().as_deref().and_then(|m| m.strip_prefix("warning: ")) {
        let msg = std::ffi::CString::new(format!("{w} (from Python: exact=True)"))
            .map_err(|e| bad(e.to_string()))?;
        let category = py.get_type::<pyo3::exceptions::PyUserWarning>();
        PyErr::warn(py, category.as_any(), &msg, 1)?;
    }
    if let Some(dir) = &out {
        py.detach(|| uw_pipeline::write_outputs(&r, dir, Some(&summary))).py()?;
    }
    let timings = PyDict::new(py);
    for (k, v) in &r.timings {
        timings.set_item(k, v)?;
    }
    let mesh_of = |m: &Option<uw_core::mesh::TriMesh>| {
        m.as_ref().map(|m| Py::new(py, PyMesh::from_mesh(py, m))).transpose()
    };
    Ok(PyReconstruction {
        disparity: float_image(py, &r.disparity.disparity),
        confidence: float_image(py, &r.disparity.confidence),
        points: vectors(py, &r.cloud.positions),
        colors: r.cloud.colors.as_ref().map(|c| rows(py, c)),
        normals: r.cloud.normals.as_ref().map(|n| vectors(py, n)),
        pixels: rows(py, &r.pixels),
        approximate_points: r.approximate_cloud.as_ref().map(|c| vectors(py, &c.positions)),
        mesh: mesh_of(&r.mesh)?,
        poisson_mesh: mesh_of(&r.poisson_mesh)?,
        rectified_left: rgb_image(py, &r.rectified_left),
        rectified_right: rgb_image(py, &r.rectified_right),
        rectified_mask: r.rectified_mask.as_ref().map(|m| mask_image(py, m)),
        rectified_right_mask: r.rectified_right_mask.as_ref().map(|m| mask_image(py, m)),
        texture: rgb_image(py, &r.texture),
        truth_mask: r.truth_mask.as_ref().map(|m| mask_image(py, m)),
        mask_iou: r.mask_iou,
        disparity_range: r.disparity_range,
        searched_range: r.searched_range,
        calibration_depth_m: r.calibration_depth_m,
        matcher: r.matcher.clone(),
        timings: timings.unbind(),
        seconds: r.seconds,
        summary_json: serde_json::to_string_pretty(&summary).map_err(|e| bad(e.to_string()))?,
    })
}

/// Reads a `uw-recon synth scene` folder into a `SceneDir`.
#[pyfunction]
fn load_scene_dir(py: Python<'_>, path: PathBuf) -> PyResult<PySceneDir> {
    let (rig, input, truth) = py.detach(|| uw_eval::load_scene_dir(&path)).py()?;
    Ok(PySceneDir {
        rig: PyRig { inner: rig },
        left: rgb_image(py, &input.left),
        right: rgb_image(py, &input.right),
        left_mask: input.left_mask.as_ref().map(|m| mask_image(py, m)),
        right_mask: input.right_mask.as_ref().map(|m| mask_image(py, m)),
        disparity: truth.disparity.as_ref().map(|x| float_image(py, x)),
        mesh: truth.mesh.as_ref().map(|m| Py::new(py, PyMesh::from_mesh(py, m))).transpose()?,
        depth_m: truth.depth_m,
    })
}

fn float_in(name: &str, a: &PyReadonlyArray2<'_, f32>) -> PyResult<FloatImage> {
    let v = a.as_array();
    FloatImage::from_vec(v.ncols() as u32, v.nrows() as u32, v.iter().copied().collect())
        .ok_or_else(|| bad(format!("{name}: bad size")))
}

fn points_in(name: &str, a: &Bound<'_, PyArray2<f64>>) -> PyResult<Vec<nalgebra::Vector3<f64>>> {
    let a: PyReadonlyArray2<'_, f64> = a.readonly();
    let v = a.as_array();
    if v.ncols() != 3 {
        return Err(MismatchError::new_err(format!(
            "{name}: expected shape (N, 3), got {:?}",
            a.shape()
        )));
    }
    Ok(v.rows().into_iter().map(|r| nalgebra::Vector3::new(r[0], r[1], r[2])).collect())
}

/// Scores a `Reconstruction` against ground truth: disparity metrics (within its `truth_mask`,
/// else its rectified mask)
/// against `truth_disparity`, shape RMSE (point-to-plane ICP) against `truth_mesh` (a `Mesh`, as
/// `load_scene_dir` returns). Returns `Scores`.
#[pyfunction]
#[pyo3(signature = (result, truth_disparity=None, truth_mesh=None))]
fn score<'py>(
    py: Python<'py>,
    result: &Bound<'py, PyReconstruction>,
    truth_disparity: Option<PyReadonlyArray2<'py, f32>>,
    truth_mesh: Option<&Bound<'py, PyMesh>>,
) -> PyResult<PyScores> {
    let r = result.get();
    let disparity = float_in("result.disparity", &r.disparity.bind(py).readonly())?;
    // Inside the true mask when the input had one (whatever mask the matching used).
    let mask = match (&r.truth_mask, &r.rectified_mask) {
        (Some(m), _) => Some(mask_in("result.truth_mask", m.bind(py).as_any())?),
        (None, Some(m)) => Some(mask_in("result.rectified_mask", m.bind(py).as_any())?),
        (None, None) => None,
    };
    let cloud = points_in("result.points", r.points.bind(py))?;
    let approx = r
        .approximate_points
        .as_ref()
        .map(|a| points_in("result.approximate_points", a.bind(py)))
        .transpose()?;
    let truth = GroundTruth {
        disparity: truth_disparity.map(|a| float_in("truth_disparity", &a)).transpose()?,
        mesh: truth_mesh.map(|m| m.get().to_mesh(py)).transpose()?,
        depth_m: None,
    };
    let seconds = r.seconds;
    let s = py
        .detach(|| {
            uw_eval::score_parts(
                &disparity,
                mask.as_ref(),
                &cloud,
                approx.as_deref(),
                seconds,
                &truth,
            )
        })
        .py()?;
    Ok(PyScores::from(s))
}

impl From<Scores> for PyScores {
    /// The Python record of the one metrics record, field for field.
    fn from(s: Scores) -> Self {
        PyScores {
            bad_0_5_percent: s.bad_0_5_percent,
            bad_1_percent: s.bad_1_percent,
            bad_2_percent: s.bad_2_percent,
            bad_4_percent: s.bad_4_percent,
            bad_2_all_percent: s.bad_2_all_percent,
            epe_px: s.epe_px,
            density_percent: s.density_percent,
            rmse_mm: s.rmse_mm,
            rmse_before_icp_mm: s.rmse_before_icp_mm,
            rmse_approximate_mm: s.rmse_approximate_mm,
            rmse_approximate_before_icp_mm: s.rmse_approximate_before_icp_mm,
            points: s.points,
            seconds: s.seconds,
        }
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyReconstruction>()?;
    m.add_class::<PySceneDir>()?;
    m.add_class::<PyScores>()?;
    m.add("SCORE_FIELDS", Scores::FIELDS.to_vec())?;
    m.add_function(wrap_pyfunction!(reconstruct, m)?)?;
    m.add_function(wrap_pyfunction!(load_scene_dir, m)?)?;
    m.add_function(wrap_pyfunction!(score, m)?)?;
    Ok(())
}

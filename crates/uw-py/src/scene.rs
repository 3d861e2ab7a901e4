//! Bindings of `uw_sim::scene`: render a scene to numpy arrays.

use crate::camera::PyRig;
use crate::errors::IntoPy;
use crate::geometry3d::PyMesh;
use crate::records::{float_image, mask_image, record, rgb_image};
use numpy::{PyArray2, PyArray3};
use pyo3::prelude::*;
use uw_sim::scene::{
    BubblePreset, PatternKind, SceneKind, SceneSpec, render_scene as render, write_scene,
};

record! {
    /// What `render_scene` returns: the fields of `uw_sim::scene::SceneRender` as numpy arrays.
    /// Names as in `SceneDir` (what `load_scene_dir` reads back from the written folder).
    PySceneRender => "SceneRender" {
        /// The rig (scaled cameras) with the central calibration fitted at the calibration depth.
        rig: PyRig,
        /// Raw left image, uint8 (H, W, 3).
        left: Py<PyArray3<u8>>,
        /// Raw right image, uint8 (H, W, 3).
        right: Py<PyArray3<u8>>,
        /// Left image without pattern and bubbles, uint8 (H, W, 3).
        clean_left: Py<PyArray3<u8>>,
        /// Right image without pattern and bubbles, uint8 (H, W, 3).
        clean_right: Py<PyArray3<u8>>,
        /// Rectified left image, uint8 (H, W, 3).
        rectified_left: Option<Py<PyArray3<u8>>>,
        /// Rectified right image, uint8 (H, W, 3).
        rectified_right: Option<Py<PyArray3<u8>>>,
        /// Ground-truth disparity, float32 (H, W), rectified left frame, `inf` where invalid.
        disparity: Option<Py<PyArray2<f32>>>,
        /// Residual vertical offset `y' - y` of true matches, float32, rectified left frame.
        vertical_offset: Option<Py<PyArray2<f32>>>,
        /// Depth along the left optical axis, float32 (H, W) metres, raw left frame (`inf` off
        /// the target).
        depth: Py<PyArray2<f32>>,
        /// Where a raw left pixel sees the target, bool (H, W).
        left_mask: Py<PyArray2<bool>>,
        /// Where a raw right pixel sees the target, bool (H, W), raw right frame.
        right_mask: Py<PyArray2<bool>>,
        /// The target surface, left camera frame, metres.
        mesh: Py<PyMesh>,
        /// The scene's target depth, metres (the `depth_m` argument).
        depth_m: f64,
        /// `scene.json` content as text (spec, seed, object pose, bubbles).
        scene_json: String,
        /// Seconds spent rendering the two views.
        render_secs: f64,
        /// Seconds spent on ground truth and rectification.
        truth_secs: f64,
    }
}

/// Renders a stereo scene through the rig's exact refractive model (see `uw-recon synth scene`).
/// Returns a `SceneRender`; with `out`, also writes the files (`uw-recon synth scene --out`).
#[pyfunction]
#[pyo3(signature = (scene="board", depth_m=0.6, pattern="wave", bubbles="none", seed=0, rig="housing", size=None, supersample=2, texture=None, calib_depth_m=None, out=None))]
#[allow(clippy::too_many_arguments)]
fn render_scene<'py>(
    py: Python<'py>,
    scene: &str,
    depth_m: f64,
    pattern: &str,
    bubbles: &str,
    seed: u64,
    rig: &str,
    size: Option<(u32, u32)>,
    supersample: u32,
    texture: Option<std::path::PathBuf>,
    calib_depth_m: Option<f64>,
    out: Option<std::path::PathBuf>,
) -> PyResult<PySceneRender> {
    let rig = uw_core::presets::rig_from_name_or_path(rig).py()?;
    let mut spec = SceneSpec::new(SceneKind::parse(scene).py()?, depth_m);
    spec.pattern = PatternKind::parse(pattern).py()?;
    spec.bubbles = BubblePreset::parse(bubbles).py()?;
    spec.seed = seed;
    spec.size = size;
    spec.supersample = supersample;
    spec.texture = texture;
    spec.calib_depth_m = calib_depth_m;
    let r = py.detach(|| render(&rig, &spec)).py()?;
    if let Some(dir) = &out {
        py.detach(|| write_scene(&r, dir)).py()?;
    }
    let (rectified_left, rectified_right) = match &r.rectified {
        Some((l, rr)) => (Some(rgb_image(py, l)), Some(rgb_image(py, rr))),
        None => (None, None),
    };
    Ok(PySceneRender {
        rig: PyRig { inner: r.rig.clone() },
        left: rgb_image(py, &r.left),
        right: rgb_image(py, &r.right),
        clean_left: rgb_image(py, &r.clean_left),
        clean_right: rgb_image(py, &r.clean_right),
        rectified_left,
        rectified_right,
        disparity: r.disparity.as_ref().map(|d| float_image(py, d)),
        vertical_offset: r.vertical_offset.as_ref().map(|v| float_image(py, v)),
        depth: float_image(py, &r.depth),
        left_mask: mask_image(py, &r.mask),
        right_mask: mask_image(py, &r.mask_right),
        mesh: Py::new(py, PyMesh::from_mesh(py, &r.mesh))?,
        depth_m,
        scene_json: r.scene_json.to_string(),
        render_secs: r.render_secs,
        truth_secs: r.truth_secs,
    })
}

/// Registers the scene functions.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySceneRender>()?;
    m.add_function(wrap_pyfunction!(render_scene, m)?)?;
    Ok(())
}

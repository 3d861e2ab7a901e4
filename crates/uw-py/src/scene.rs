//! Bindings of `uw_sim::scene`: render a scene to numpy arrays.

use crate::errors::IntoPy;
use numpy::IntoPyArray;
use numpy::ndarray::{Array2, Array3};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use uw_sim::scene::{BubblePreset, PatternKind, SceneKind, SceneSpec, render_scene as render, write_scene};

fn rgb(py: Python<'_>, img: &image::RgbImage) -> PyResult<Py<PyAny>> {
    let (w, h) = img.dimensions();
    let a = Array3::from_shape_vec((h as usize, w as usize, 3), img.as_raw().clone()).map_err(|e| pyo3::exceptions::PyValueError::new_err(e.to_string()))?;
    Ok(a.into_pyarray(py).into_any().unbind())
}

fn gray<T: Clone + numpy::Element>(py: Python<'_>, w: u32, h: u32, data: &[T]) -> PyResult<Py<PyAny>> {
    let a = Array2::from_shape_vec((h as usize, w as usize), data.to_vec()).map_err(|e| pyo3::exceptions::PyValueError::new_err(e.to_string()))?;
    Ok(a.into_pyarray(py).into_any().unbind())
}

/// Renders a stereo scene through the rig's exact refractive model (see `uw-recon synth scene`).
/// Returns a dict of numpy arrays: `left`, `right`, `clean_left`, `clean_right`, `left_rect`,
/// `right_rect` (uint8 (h, w, 3)); `disparity`, `vertical_offset` (float32, rectified left frame,
/// inf where invalid); `depth` (float32, raw left frame, metres); `mask` (bool); plus `rig_json`
/// and `scene_json` (str). With `out`, also writes the files.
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
) -> PyResult<Bound<'py, PyDict>> {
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
    let d = PyDict::new(py);
    d.set_item("left", rgb(py, &r.left)?)?;
    d.set_item("right", rgb(py, &r.right)?)?;
    d.set_item("clean_left", rgb(py, &r.clean_left)?)?;
    d.set_item("clean_right", rgb(py, &r.clean_right)?)?;
    if let Some((l, rr)) = &r.rectified {
        d.set_item("left_rect", rgb(py, l)?)?;
        d.set_item("right_rect", rgb(py, rr)?)?;
    }
    if let (Some(disp), Some(v)) = (&r.disparity, &r.vertical_offset) {
        d.set_item("disparity", gray(py, disp.width(), disp.height(), disp.as_raw())?)?;
        d.set_item("vertical_offset", gray(py, v.width(), v.height(), v.as_raw())?)?;
    }
    d.set_item("depth", gray(py, r.depth.width(), r.depth.height(), r.depth.as_raw())?)?;
    let mask: Vec<bool> = r.mask.as_raw().iter().map(|&m| m == 255).collect();
    d.set_item("mask", gray(py, r.mask.width(), r.mask.height(), &mask)?)?;
    let rig_json = serde_json::to_string_pretty(&r.rig).map_err(|e| pyo3::exceptions::PyValueError::new_err(e.to_string()))?;
    d.set_item("rig_json", rig_json)?;
    d.set_item("scene_json", r.scene_json.to_string())?;
    d.set_item("render_secs", r.render_secs)?;
    Ok(d)
}

/// Registers the scene functions.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(render_scene, m)?)?;
    Ok(())
}

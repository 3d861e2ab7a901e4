//! Synthetic calibration views (`uw_sim`) for Python.

use crate::camera::{PyRig, iso_to_numpy};
use crate::errors::{IntoPy, InvalidParameterError};
use numpy::{PyArray2, ToPyArray};
use pyo3::prelude::*;
use uw_sim::calib::render_single_view;
use uw_sim::{CalibSetSpec, Checkerboard, RenderEffects};

fn rig_of(rig: &Bound<'_, PyAny>) -> PyResult<uw_core::Rig> {
    if let Ok(name) = rig.extract::<String>() {
        uw_core::presets::rig_from_name_or_path(&name).py()
    } else if let Ok(r) = rig.extract::<PyRig>() {
        Ok(r.inner)
    } else {
        Err(InvalidParameterError::new_err("rig must be a Rig, a built-in rig name or a rig file path"))
    }
}

/// Renders view `index` of a synthetic calibration set for one camera, exactly as
/// `uw-recon synth calib` would (same seed, same bytes). Returns `(image, corners, cam_from_board)`:
/// the 8-bit grey image `(H, W)`, the true inner-corner pixels `(cols*rows, 2)` in row-major
/// order with NaN rows for corners outside the image, and the board pose as a 4x4 matrix.
/// `rig` defaults to the built-in `housing`.
#[pyfunction]
#[pyo3(signature = (rig=None, index=0, camera="left", board=(9, 6), square_mm=25.0, calib_depth_m=0.6, seed=0, in_air=false, clean=false, scale=0.25, supersample=4))]
#[allow(clippy::too_many_arguments)]
fn render_calib_view<'py>(
    py: Python<'py>,
    rig: Option<&Bound<'py, PyAny>>,
    index: usize,
    camera: &str,
    board: (u32, u32),
    square_mm: f64,
    calib_depth_m: f64,
    seed: u64,
    in_air: bool,
    clean: bool,
    scale: f64,
    supersample: u32,
) -> PyResult<(Bound<'py, PyArray2<u8>>, Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>)> {
    let rig = match rig {
        Some(r) => rig_of(r)?,
        None => uw_core::presets::builtin_rig("housing").py()?,
    };
    let right = match camera {
        "left" => false,
        "right" => true,
        _ => return Err(InvalidParameterError::new_err(format!("camera must be \"left\" or \"right\", got {camera:?}"))),
    };
    let mut spec = CalibSetSpec::new(Checkerboard::new(board.0, board.1, square_mm * 1e-3), in_air);
    spec.calib_depth_m = calib_depth_m;
    spec.seed = seed;
    spec.image_scale = scale;
    spec.supersample = supersample;
    if clean {
        spec.effects = RenderEffects::clean();
    }
    spec.views = index + 1;
    let (img, truth) = py.detach(|| render_single_view(&rig, &spec, index, right)).py()?;
    let (w, h) = img.dimensions();
    let image = numpy::ndarray::Array2::from_shape_vec((h as usize, w as usize), img.into_raw())
        .expect("image buffer is h*w")
        .to_pyarray(py);
    let corners: Vec<Vec<f64>> =
        truth.corners_px.iter().map(|c| c.map_or(vec![f64::NAN, f64::NAN], |p| p.to_vec())).collect();
    let corners = PyArray2::from_vec2(py, &corners).expect("rows of 2");
    Ok((image, corners, iso_to_numpy(py, &truth.cam_from_board)))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(render_calib_view, m)?)?;
    Ok(())
}

//! Synthetic calibration views (`uw_sim`) for Python.

use crate::camera::PyRig;
use crate::errors::{IntoPy, InvalidParameterError};
use crate::records::{grey_image, isometry, record};
use numpy::PyArray2;
use pyo3::prelude::*;
use uw_sim::calib::render_single_view;
use uw_sim::{CalibSetSpec, Checkerboard, RenderEffects};

fn rig_of(rig: &Bound<'_, PyAny>) -> PyResult<uw_core::Rig> {
    if let Ok(name) = rig.extract::<String>() {
        uw_core::presets::rig_from_name_or_path(&name).py()
    } else if let Ok(r) = rig.extract::<PyRig>() {
        Ok(r.inner)
    } else {
        Err(InvalidParameterError::new_err(
            "rig must be a Rig, a built-in rig name or a rig file path",
        ))
    }
}

record! {
    /// What `render_calib_view` returns: one camera's image of a calibration view and its truth.
    PyCalibView => "CalibView" {
        /// The 8-bit grey image, (H, W) uint8.
        image: Py<PyArray2<u8>>,
        /// True inner-corner pixels, (cols*rows, 2) float64 row-major, NaN rows for corners
        /// outside the image.
        corners_px: Py<PyArray2<f64>>,
        /// The board pose in this camera, 4x4 float64.
        cam_from_board: Py<PyArray2<f64>>,
    }
}

/// Renders view `index` of a synthetic calibration set for one camera, exactly as
/// `uw-recon synth calib` would (same seed, same bytes), as a `CalibView`. `rig` defaults to the
/// built-in `housing`; `square_m` is the board's square side in metres.
#[pyfunction]
#[pyo3(signature = (rig=None, index=0, camera="left", board=(9, 6), square_m=0.025, calib_depth_m=0.6, seed=0, in_air=false, clean=false, scale=0.25, supersample=4))]
#[allow(clippy::too_many_arguments)]
fn render_calib_view<'py>(
    py: Python<'py>,
    rig: Option<&Bound<'py, PyAny>>,
    index: usize,
    camera: &str,
    board: (u32, u32),
    square_m: f64,
    calib_depth_m: f64,
    seed: u64,
    in_air: bool,
    clean: bool,
    scale: f64,
    supersample: u32,
) -> PyResult<PyCalibView> {
    let rig = match rig {
        Some(r) => rig_of(r)?,
        None => uw_core::presets::builtin_rig("housing").py()?,
    };
    let right = match camera {
        "left" => false,
        "right" => true,
        _ => {
            return Err(InvalidParameterError::new_err(format!(
                "camera must be \"left\" or \"right\", got {camera:?}"
            )));
        }
    };
    let mut spec = CalibSetSpec::new(Checkerboard::new(board.0, board.1, square_m), in_air);
    spec.calib_depth_m = calib_depth_m;
    spec.seed = seed;
    spec.image_scale = scale;
    spec.supersample = supersample;
    if clean {
        spec.effects = RenderEffects::clean();
    }
    spec.views = index + 1;
    let (img, truth) = py.detach(|| render_single_view(&rig, &spec, index, right)).py()?;
    let corners: Vec<[f64; 2]> =
        truth.corners_px.iter().map(|c| c.map_or([f64::NAN, f64::NAN], |p| [p[0], p[1]])).collect();
    Ok(PyCalibView {
        image: grey_image(py, &img),
        corners_px: crate::records::rows(py, &corners),
        cam_from_board: isometry(py, &truth.cam_from_board),
    })
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyCalibView>()?;
    m.add_function(wrap_pyfunction!(render_calib_view, m)?)?;
    Ok(())
}

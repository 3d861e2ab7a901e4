//! Stereo matchers for Python; results are [`PyDisparityResult`] / [`PyDisparityBounds`] records.

use crate::errors::{IntoPy, MismatchError};
use crate::records::{float_image, record};
use numpy::{PyArray2, PyReadonlyArray2, ToPyArray};
use pyo3::prelude::*;
use uw_core::stereo::DisparityBounds;
use uw_core::stereo::sgm::{SgmParams, sgm_bounded};

pub(crate) fn gray_from_numpy(
    name: &str,
    a: &PyReadonlyArray2<'_, u8>,
) -> PyResult<image::GrayImage> {
    let v = a.as_array();
    let (h, w) = v.dim();
    image::GrayImage::from_vec(w as u32, h as u32, v.iter().copied().collect())
        .ok_or_else(|| MismatchError::new_err(format!("{name}: cannot make a {w}x{h} image")))
}

record! {
    /// What `sgm` and `semi_dense` return (`uw_core::stereo::DisparityResult`).
    PyDisparityResult => "DisparityResult" {
        /// Disparity x_left - x_right, float32 (H, W), `inf` where invalid.
        disparity: Py<PyArray2<f32>>,
        /// Confidence in [0, 1], float32 (H, W) (0 where invalid).
        confidence: Py<PyArray2<f32>>,
    }
}

impl PyDisparityResult {
    fn new(py: Python<'_>, r: &uw_core::stereo::DisparityResult) -> Self {
        PyDisparityResult {
            disparity: float_image(py, &r.disparity),
            confidence: float_image(py, &r.confidence),
        }
    }
}

record! {
    /// What `disparity_bounds_from_masks` returns (`uw_core::stereo::DisparityBounds`): each
    /// pixel's disparity interval `[lo, hi]` (`lo > hi`: no search), float32 (H, W).
    PyDisparityBounds => "DisparityBounds" {
        /// Lowest disparity of each pixel.
        lo: Py<PyArray2<f32>>,
        /// Highest disparity of each pixel.
        hi: Py<PyArray2<f32>>,
    }
}

fn float_from_numpy(a: &PyReadonlyArray2<'_, f32>) -> (u32, u32, Vec<f32>) {
    let v = a.as_array();
    let (h, w) = v.dim();
    (w as u32, h as u32, v.iter().copied().collect())
}

/// Census + semi-global matching on a rectified 8-bit grey pair. Returns a `DisparityResult`;
/// invalid disparities are `inf`. `bounds_lo`/`bounds_hi` (float32, image
/// size, both or neither) limit each pixel's disparity to `[lo, hi]` (`lo > hi`: no search).
/// `five_paths`: one downward sweep over 5 directions (OpenCV's MODE_SGBM set), overrides
/// `eight_paths`. `three_way`: one downward sweep over 3 directions (left-to-right,
/// right-to-left, top: OpenCV's MODE_SGBM_3WAY set), the fastest; overrides both.
#[pyfunction]
#[pyo3(signature = (left, right, num_disparities=128, min_disparity=0, p1=7, p2=100, eight_paths=true, uniqueness=0.03, lr_max_diff=1.0, speckle_size=100, mask=None, bounds_lo=None, bounds_hi=None, five_paths=false, three_way=false))]
#[allow(clippy::too_many_arguments)]
fn sgm<'py>(
    py: Python<'py>,
    left: PyReadonlyArray2<'py, u8>,
    right: PyReadonlyArray2<'py, u8>,
    num_disparities: u32,
    min_disparity: i32,
    p1: u16,
    p2: u16,
    eight_paths: bool,
    uniqueness: f32,
    lr_max_diff: f32,
    speckle_size: u32,
    mask: Option<PyReadonlyArray2<'py, u8>>,
    bounds_lo: Option<PyReadonlyArray2<'py, f32>>,
    bounds_hi: Option<PyReadonlyArray2<'py, f32>>,
    five_paths: bool,
    three_way: bool,
) -> PyResult<PyDisparityResult> {
    let l = gray_from_numpy("left", &left)?;
    let r = gray_from_numpy("right", &right)?;
    let m = mask.as_ref().map(|m| gray_from_numpy("mask", m)).transpose()?;
    let bounds = match (&bounds_lo, &bounds_hi) {
        (None, None) => None,
        (Some(lo), Some(hi)) => {
            let ((w, h, lo), (wh, hh, hi)) = (float_from_numpy(lo), float_from_numpy(hi));
            if (w, h) != (wh, hh) {
                return Err(MismatchError::new_err(format!(
                    "bounds_lo is {w}x{h} but bounds_hi is {wh}x{hh}; give both at the image size"
                )));
            }
            Some(DisparityBounds { width: w, height: h, lo, hi })
        }
        _ => {
            return Err(pyo3::exceptions::PyValueError::new_err(
                "give both bounds_lo and bounds_hi, or neither",
            ));
        }
    };
    let params = SgmParams {
        min_disparity,
        num_disparities,
        p1,
        p2,
        eight_paths,
        five_paths,
        three_way,
        uniqueness,
        lr_max_diff,
        speckle_size,
        ..Default::default()
    };
    let out = py.detach(|| sgm_bounded(&l, &r, &params, m.as_ref(), bounds.as_ref())).py()?;
    Ok(PyDisparityResult::new(py, &out))
}

/// Per-pixel disparity bounds (`DisparityBounds`) from the rectified target masks: a left
/// mask pixel at `x` gets `[x - xr_max - margin, x - xr_min + margin] ∩ [lo, hi]` from the right
/// mask's row extent (rows y-1..y+1); pixels outside the left mask get `lo > hi` (no search).
#[pyfunction]
#[pyo3(signature = (left_mask, right_mask=None, lo=0.0, hi=127.0, margin_px=2.0))]
fn disparity_bounds_from_masks<'py>(
    py: Python<'py>,
    left_mask: PyReadonlyArray2<'py, u8>,
    right_mask: Option<PyReadonlyArray2<'py, u8>>,
    lo: f32,
    hi: f32,
    margin_px: f32,
) -> PyResult<PyDisparityBounds> {
    let l = gray_from_numpy("left_mask", &left_mask)?;
    let r = right_mask.as_ref().map(|m| gray_from_numpy("right_mask", m)).transpose()?;
    let b = DisparityBounds::from_masks(&l, r.as_ref(), lo, hi, margin_px).py()?;
    let arr = |v: &Vec<f32>| {
        numpy::ndarray::Array2::from_shape_vec((b.height as usize, b.width as usize), v.clone())
            .expect("shape matches")
            .to_pyarray(py)
            .unbind()
    };
    Ok(PyDisparityBounds { lo: arr(&b.lo), hi: arr(&b.hi) })
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyDisparityResult>()?;
    m.add_class::<PyDisparityBounds>()?;
    m.add_function(wrap_pyfunction!(sgm, m)?)?;
    m.add_function(wrap_pyfunction!(disparity_bounds_from_masks, m)?)?;
    Ok(())
}

// --- semi-dense matching (h/semidense), kept apart from the SGM bindings above ----------------

/// ELAS-like semi-dense matching (support points, Delaunay plane prior, dense search near it)
/// on a rectified 8-bit grey pair. Returns a `DisparityResult`; invalid disparities are `inf`.
#[pyfunction]
#[pyo3(signature = (left, right, min_disparity=0, num_disparities=128, mask=None, support_step=5, support_ratio=0.85, min_texture=2.0, grid_size=20, plane_radius=2, prior_sigma=1.0, prior_gamma=3.0, prior_beta=0.04, lr_max_diff=1.0, uniqueness=0.0, speckle_size=100, speckle_range=1.0, gap_width=3))]
#[allow(clippy::too_many_arguments)]
fn semi_dense<'py>(
    py: Python<'py>,
    left: PyReadonlyArray2<'py, u8>,
    right: PyReadonlyArray2<'py, u8>,
    min_disparity: i32,
    num_disparities: u32,
    mask: Option<PyReadonlyArray2<'py, u8>>,
    support_step: u32,
    support_ratio: f32,
    min_texture: f32,
    grid_size: u32,
    plane_radius: u32,
    prior_sigma: f32,
    prior_gamma: f32,
    prior_beta: f32,
    lr_max_diff: f32,
    uniqueness: f32,
    speckle_size: u32,
    speckle_range: f32,
    gap_width: u32,
) -> PyResult<PyDisparityResult> {
    let l = gray_from_numpy("left", &left)?;
    let r = gray_from_numpy("right", &right)?;
    let m = mask.as_ref().map(|m| gray_from_numpy("mask", m)).transpose()?;
    let params = uw_core::stereo::semidense::SemiDenseParams {
        min_disparity,
        num_disparities,
        support_step,
        support_ratio,
        min_texture,
        grid_size,
        plane_radius,
        prior_sigma,
        prior_gamma,
        prior_beta,
        lr_max_diff,
        uniqueness,
        speckle_size,
        speckle_range,
        gap_width,
        ..Default::default()
    };
    let out =
        py.detach(|| uw_core::stereo::semidense::semi_dense(&l, &r, &params, m.as_ref())).py()?;
    Ok(PyDisparityResult::new(py, &out))
}

/// Registers [`semi_dense`].
pub fn register_semi_dense(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(semi_dense, m)?)?;
    Ok(())
}

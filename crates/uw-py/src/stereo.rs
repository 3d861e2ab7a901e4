//! Stereo matchers for Python.

use crate::errors::{IntoPy, MismatchError};
use numpy::{PyArray2, PyReadonlyArray2, ToPyArray};
use pyo3::prelude::*;
use uw_core::stereo::sgm::{SgmParams, sgm as run_sgm};

pub(crate) fn gray_from_numpy(name: &str, a: &PyReadonlyArray2<'_, u8>) -> PyResult<image::GrayImage> {
    let v = a.as_array();
    let (h, w) = v.dim();
    image::GrayImage::from_vec(w as u32, h as u32, v.iter().copied().collect())
        .ok_or_else(|| MismatchError::new_err(format!("{name}: cannot make a {w}x{h} image")))
}

pub(crate) fn float_to_numpy<'py>(py: Python<'py>, img: &uw_core::pfm::FloatImage) -> Bound<'py, PyArray2<f32>> {
    let (w, h) = img.dimensions();
    numpy::ndarray::Array2::from_shape_vec((h as usize, w as usize), img.as_raw().clone())
        .expect("shape matches")
        .to_pyarray(py)
}

/// Census + semi-global matching on a rectified 8-bit grey pair. Returns `(disparity, confidence)`
/// as float32 arrays; invalid disparities are `inf`.
#[pyfunction]
#[pyo3(signature = (left, right, num_disparities=128, min_disparity=0, p1=7, p2=100, eight_paths=true, uniqueness=0.03, lr_max_diff=1.0, speckle_size=100, mask=None))]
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
) -> PyResult<(Bound<'py, PyArray2<f32>>, Bound<'py, PyArray2<f32>>)> {
    let l = gray_from_numpy("left", &left)?;
    let r = gray_from_numpy("right", &right)?;
    let m = mask.as_ref().map(|m| gray_from_numpy("mask", m)).transpose()?;
    let params = SgmParams { min_disparity, num_disparities, p1, p2, eight_paths, uniqueness, lr_max_diff, speckle_size, ..Default::default() };
    let out = py.detach(|| run_sgm(&l, &r, &params, m.as_ref())).py()?;
    Ok((float_to_numpy(py, &out.disparity), float_to_numpy(py, &out.confidence)))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(sgm, m)?)?;
    Ok(())
}

// --- semi-dense matching (h/semidense), kept apart from the SGM bindings above ----------------

/// ELAS-like semi-dense matching (support points, Delaunay plane prior, dense search near it)
/// on a rectified 8-bit grey pair. Returns `(disparity, confidence)` as float32 arrays; invalid
/// disparities are `inf`.
#[pyfunction]
#[pyo3(signature = (left, right, min_disparity=0, num_disparities=128, mask=None, support_step=5, support_ratio=0.85, min_texture=2.0, grid_size=20, plane_radius=2, prior_sigma=1.0, prior_gamma=3.0, prior_beta=0.04, lr_max_diff=1.0, uniqueness=0.0, speckle_size=100, speckle_range=1.0, gap_width=3))]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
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
) -> PyResult<(Bound<'py, PyArray2<f32>>, Bound<'py, PyArray2<f32>>)> {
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
    let out = py.detach(|| uw_core::stereo::semidense::semi_dense(&l, &r, &params, m.as_ref())).py()?;
    Ok((float_to_numpy(py, &out.disparity), float_to_numpy(py, &out.confidence)))
}

/// Registers [`semi_dense`].
pub fn register_semi_dense(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(semi_dense, m)?)?;
    Ok(())
}

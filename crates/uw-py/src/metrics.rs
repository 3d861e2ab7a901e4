//! Disparity metrics and PFM files for Python.

use crate::errors::{IntoPy, MismatchError};
use crate::records::{float_image, record};
use crate::stereo::gray_from_numpy;
use numpy::{PyArray2, PyReadonlyArray2};
use pyo3::prelude::*;
use std::path::PathBuf;
use uw_core::pfm::FloatImage;

fn float_in(name: &str, a: &PyReadonlyArray2<'_, f32>) -> PyResult<FloatImage> {
    let v = a.as_array();
    let (h, w) = v.dim();
    FloatImage::from_vec(w as u32, h as u32, v.iter().copied().collect())
        .ok_or_else(|| MismatchError::new_err(format!("{name}: cannot make a {w}x{h} image")))
}

record! {
    /// What `disparity_metrics` returns (`uw_core::stereo::metrics::DisparityMetrics`); the
    /// field names are those of every uw JSON summary.
    PyDisparityMetrics => "DisparityMetrics" {
        /// % of evaluated pixels with error > 0.5 px.
        bad_0_5_percent: f64,
        /// % with error > 1 px.
        bad_1_percent: f64,
        /// % with error > 2 px.
        bad_2_percent: f64,
        /// % with error > 4 px.
        bad_4_percent: f64,
        /// % of ground-truth pixels missing or off by > 2 px.
        bad_2_all_percent: f64,
        /// Mean absolute error, px.
        epe_px: f64,
        /// % of ground-truth pixels with an estimate.
        density_percent: f64,
        /// Pixels with finite ground truth (inside the mask).
        gt_pixels: u64,
        /// Pixels where both maps are finite.
        evaluated_pixels: u64,
    }
}

/// Middlebury-style scores of `estimate` against `truth` (float32 disparity maps of one size,
/// invalid = non-finite), optionally only where `mask` (uint8) is non-zero: `DisparityMetrics`.
#[pyfunction]
#[pyo3(signature = (estimate, truth, mask=None))]
fn disparity_metrics<'py>(
    estimate: PyReadonlyArray2<'py, f32>,
    truth: PyReadonlyArray2<'py, f32>,
    mask: Option<PyReadonlyArray2<'py, u8>>,
) -> PyResult<PyDisparityMetrics> {
    let e = float_in("estimate", &estimate)?;
    let t = float_in("truth", &truth)?;
    let m = mask.as_ref().map(|m| gray_from_numpy("mask", m)).transpose()?;
    let r = uw_core::stereo::metrics::disparity_metrics(&e, &t, m.as_ref()).py()?;
    Ok(PyDisparityMetrics {
        bad_0_5_percent: r.bad_0_5_percent,
        bad_1_percent: r.bad_1_percent,
        bad_2_percent: r.bad_2_percent,
        bad_4_percent: r.bad_4_percent,
        bad_2_all_percent: r.bad_2_all_percent,
        epe_px: r.epe_px,
        density_percent: r.density_percent,
        gt_pixels: r.gt_pixels,
        evaluated_pixels: r.evaluated_pixels,
    })
}

/// Reads a PFM file (grey, either endianness; rows top-down in the result) as float32 (H, W).
#[pyfunction]
fn read_pfm(py: Python<'_>, path: PathBuf) -> PyResult<Py<PyArray2<f32>>> {
    let img = uw_core::pfm::read_pfm(&path).py()?;
    Ok(float_image(py, &img))
}

/// Writes a float32 (H, W) array as a grey little-endian PFM (`inf` stays `inf`).
#[pyfunction]
fn write_pfm(path: PathBuf, image: PyReadonlyArray2<'_, f32>) -> PyResult<()> {
    let img = float_in("image", &image)?;
    uw_core::pfm::write_pfm(&path, &img).py()
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyDisparityMetrics>()?;
    m.add_function(wrap_pyfunction!(disparity_metrics, m)?)?;
    m.add_function(wrap_pyfunction!(read_pfm, m)?)?;
    m.add_function(wrap_pyfunction!(write_pfm, m)?)?;
    Ok(())
}

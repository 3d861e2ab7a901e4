//! The learned (CNN) matchers for Python (`uw_pipeline::estimate::cnn`): features, cost
//! volumes, and matching with them.

use crate::errors::{IntoPy, MismatchError};
use crate::records::float_image;
use crate::stereo::gray_from_numpy;
use numpy::ndarray::Array3;
use numpy::{IntoPyArray, PyArray2, PyArray3, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::prelude::*;
use uw_pipeline::estimate::cnn::uw_gpu::{FeatureExtractor, Tensor};
use uw_pipeline::estimate::cnn::{
    cost_volume_of, feature_network, model_source, parse_backend, parse_kind, similarity_named,
};
use uw_pipeline::estimate::{DisparityEstimator, MatchPair};

/// A float image handed to Python (disparity, confidence).
type Array2F = Py<PyArray2<f32>>;

/// Features of a grey uint8 image (H, W) by the learned matcher's feature network: float32
/// (C, H, W). `model`: None for the shipped default, a shipped model's name, or a features
/// ONNX file; `backend`: auto, wgpu, ort or cpu. The network sees the image scaled to [0, 1].
#[pyfunction]
#[pyo3(signature = (image, matcher="ms-cnn-fcn", model=None, backend="auto"))]
fn cnn_features<'py>(
    py: Python<'py>,
    image: PyReadonlyArray2<'py, u8>,
    matcher: &str,
    model: Option<&str>,
    backend: &str,
) -> PyResult<Py<PyArray3<f32>>> {
    let img = gray_from_numpy("image", &image)?;
    let kind = parse_kind(matcher).py()?;
    let backend = parse_backend(backend).py()?;
    let (net, _) = feature_network(kind, &model_source(model, None)).py()?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let data: Vec<f32> = uw_core::stereo::Standardiser::of(&img).apply_all(img.as_raw());
    let t = py
        .detach(|| -> uw_pipeline::estimate::cnn::uw_gpu::Result<Tensor> {
            let x = Tensor::new([1, 1, h, w], data)?;
            FeatureExtractor::new(net, backend)?.extract(&x)
        })
        .map_err(|e| uw_pipeline::Error::from_gpu("image", kind.name(), backend, e))
        .py()?;
    let [_, c, fh, fw] = t.shape();
    Ok(Array3::from_shape_vec((c, fh, fw), t.into_data())
        .expect("shape matches")
        .into_pyarray(py)
        .unbind())
}

fn tensor_in(name: &str, a: &PyReadonlyArray3<'_, f32>) -> PyResult<Tensor> {
    let v = a.as_array();
    let (c, h, w) = v.dim();
    Tensor::new([1, c, h, w], v.iter().copied().collect())
        .map_err(|e| MismatchError::new_err(format!("{name}: {e}")))
}

/// The cost volume of two feature maps (float32 (C, H, W), same shape), left to right:
/// float32 (H, W, num_disparities), entry k of pixel (y, x) the cost of disparity
/// min_disparity + k (left x against right x - d); lower is better, inf where the right pixel
/// is outside the image. `head`: None (dot product, for mc-cnn-fast and ms-cnn-lin), a matcher
/// name (ms-cnn-fcn: its shipped head), a shipped model's name, or a head ONNX file.
#[pyfunction]
#[pyo3(signature = (left_features, right_features, min_disparity=0, num_disparities=128, head=None))]
fn cost_volume<'py>(
    py: Python<'py>,
    left_features: PyReadonlyArray3<'py, f32>,
    right_features: PyReadonlyArray3<'py, f32>,
    min_disparity: i32,
    num_disparities: u32,
    head: Option<&str>,
) -> PyResult<Py<PyArray3<f32>>> {
    let (l, r) = (
        tensor_in("left_features", &left_features)?,
        tensor_in("right_features", &right_features)?,
    );
    if l.shape() != r.shape() {
        return Err(MismatchError::new_err(format!(
            "left_features {:?} and right_features {:?} must have the same shape",
            &l.shape()[1..],
            &r.shape()[1..]
        )));
    }
    let sim = similarity_named(head).py()?;
    let v = py.detach(|| cost_volume_of(&sim, &l, &r, min_disparity, num_disparities)).py()?;
    Ok(Array3::from_shape_vec((v.height, v.width, v.num_disp), v.data)
        .expect("shape matches")
        .into_pyarray(py)
        .unbind())
}

/// Matches a rectified grey uint8 pair with a learned matcher over disparities
/// [min_disparity, min_disparity + num_disparities): returns (disparity, confidence), float32
/// (H, W), disparity left-to-right with inf where invalid. `model`/`head`: see `cnn_features`
/// and `cost_volume` (a head file goes with a features file); `aggregate`: "sgm" or "none"
/// (winner-take-all, left-right check); `mask` (uint8, non-zero = target) crops the work and
/// leaves the pixels outside without a disparity.
#[pyfunction]
#[pyo3(signature = (left, right, matcher="ms-cnn-fcn", min_disparity=0, num_disparities=128, model=None, head=None, backend="auto", aggregate="sgm", mask=None))]
#[allow(clippy::too_many_arguments)]
fn match_cnn<'py>(
    py: Python<'py>,
    left: PyReadonlyArray2<'py, u8>,
    right: PyReadonlyArray2<'py, u8>,
    matcher: &str,
    min_disparity: i32,
    num_disparities: u32,
    model: Option<&str>,
    head: Option<&str>,
    backend: &str,
    aggregate: &str,
    mask: Option<PyReadonlyArray2<'py, u8>>,
) -> PyResult<(Array2F, Array2F)> {
    let (l, r) = (gray_from_numpy("left", &left)?, gray_from_numpy("right", &right)?);
    let m = mask.as_ref().map(|m| gray_from_numpy("mask", m)).transpose()?;
    let e =
        uw_pipeline::estimate::cnn::estimator_named(matcher, model, head, backend, Some(aggregate))
            .py()?;
    let (lc, rc) = (image::RgbImage::new(1, 1), image::RgbImage::new(1, 1));
    let pair = MatchPair {
        left: &l,
        right: &r,
        left_rgb: &lc,
        right_rgb: &rc,
        range: (min_disparity, num_disparities),
        mask: m.as_ref(),
        bounds: None,
        geometry: None,
    };
    let out = py.detach(|| e.estimate(&pair)).py()?;
    Ok((float_image(py, &out.disparity), float_image(py, &out.confidence)))
}

/// `(H, W, 3)` uint8 as an RGB image.
fn rgb_from_numpy(name: &str, a: &PyReadonlyArray3<'_, u8>) -> PyResult<image::RgbImage> {
    let v = a.as_array();
    let (h, w, c) = v.dim();
    if c != 3 || h == 0 || w == 0 {
        return Err(MismatchError::new_err(format!(
            "{name}: expected a non-empty (H, W, 3) uint8 RGB array, got ({h}, {w}, {c})"
        )));
    }
    image::RgbImage::from_vec(w as u32, h as u32, v.iter().copied().collect())
        .ok_or_else(|| MismatchError::new_err(format!("{name}: cannot make a {w}x{h} image")))
}

/// The target of an RGB uint8 image (H, W, 3) by the segmentation U-Net
/// (`uw_pipeline::UnetSegmenter`): bool (H, W), or with `probabilities=True` P(target) float32
/// (H, W). `model`: None (the shipped models/unet/model.onnx) or an ONNX file; `backend`: auto,
/// wgpu, ort or cpu; `working_width`: the width the network runs at (None: the native size).
#[pyfunction]
#[pyo3(signature = (image, model=None, backend="auto", *, working_width=Some(uw_pipeline::segment::UNET_WORKING_WIDTH), probabilities=false))]
fn segment<'py>(
    py: Python<'py>,
    image: PyReadonlyArray3<'py, u8>,
    model: Option<std::path::PathBuf>,
    backend: &str,
    working_width: Option<u32>,
    probabilities: bool,
) -> PyResult<Py<PyAny>> {
    let img = rgb_from_numpy("image", &image)?;
    let backend = parse_backend(backend).py()?;
    let mut seg = uw_pipeline::UnetSegmenter::new(
        &uw_pipeline::image_net::ImageModel::from_path(model.as_deref()),
        backend,
    )
    .py()?;
    seg.working_width = working_width;
    let (w, h) = (img.width() as usize, img.height() as usize);
    if probabilities {
        let p = py.detach(|| seg.probabilities(&img)).py()?;
        let a = numpy::ndarray::Array2::from_shape_vec((h, w), p).expect("shape matches");
        return Ok(a.into_pyarray(py).into_any().unbind());
    }
    let m = py.detach(|| seg.mask(&img)).py()?;
    let a = numpy::ndarray::Array2::from_shape_vec(
        (h, w),
        m.as_raw().iter().map(|&v| v != 0).collect(),
    )
    .expect("shape matches");
    Ok(a.into_pyarray(py).into_any().unbind())
}

/// The clean texture of an RGB uint8 image (H, W, 3) by the restoration CNN
/// (`uw_pipeline::CnnRestorer`): uint8 (H, W, 3). With `mask` (bool or uint8 (H, W), non-zero
/// = target) only the mask's bounding box plus a 16 px margin is restored. `model`: None (the
/// shipped models/restore/model.onnx) or an ONNX file; `backend`: auto, wgpu, ort or cpu.
#[pyfunction]
#[pyo3(signature = (image, mask=None, model=None, backend="auto"))]
fn restore<'py>(
    py: Python<'py>,
    image: PyReadonlyArray3<'py, u8>,
    mask: Option<&Bound<'py, PyAny>>,
    model: Option<std::path::PathBuf>,
    backend: &str,
) -> PyResult<Py<PyArray3<u8>>> {
    use uw_pipeline::TextureRestorer;
    let img = rgb_from_numpy("image", &image)?;
    let mask = mask.map(|m| crate::pipeline::mask_in("mask", m)).transpose()?;
    if let Some(m) = &mask
        && m.dimensions() != img.dimensions()
    {
        return Err(MismatchError::new_err(format!(
            "mask: ({}, {}) but the image is ({}, {}); give the mask of this image",
            m.height(),
            m.width(),
            img.height(),
            img.width()
        )));
    }
    let backend = parse_backend(backend).py()?;
    let r = uw_pipeline::CnnRestorer::new(
        &uw_pipeline::image_net::ImageModel::from_path(model.as_deref()),
        backend,
    )
    .py()?;
    let out = py.detach(|| r.restore(&img, mask.as_ref())).py()?;
    let (w, h) = (out.width() as usize, out.height() as usize);
    Ok(Array3::from_shape_vec((h, w, 3), out.into_raw())
        .expect("shape matches")
        .into_pyarray(py)
        .unbind())
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(segment, m)?)?;
    m.add_function(wrap_pyfunction!(restore, m)?)?;
    m.add_function(wrap_pyfunction!(cnn_features, m)?)?;
    m.add_function(wrap_pyfunction!(cost_volume, m)?)?;
    m.add_function(wrap_pyfunction!(match_cnn, m)?)?;
    Ok(())
}

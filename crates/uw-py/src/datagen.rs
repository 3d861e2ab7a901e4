//! Training data generators (`uw_sim::datagen`, `uw_sim::random`) for Python: seed splits,
//! random scene configs, stereo sets with MC-CNN patch triplets, and image batches for
//! segmentation and restoration. Everything heavy runs in Rust with the GIL released; results
//! are typed objects whose numpy arrays are moved out of Rust without copies.

use crate::camera::PyRig;
use crate::errors::{IntoPy, InvalidParameterError, MismatchError};
use numpy::ndarray::{Array1, Array3, Array4};
use numpy::{IntoPyArray, PyArray1, PyArray3, PyArray4, PyUntypedArrayMethods};
use pyo3::prelude::*;
use uw_sim::datagen::{self, Augment, Frame, Normalize, Split, StereoSet, TripletOptions};
use uw_sim::random::{RandomSceneConfig, random_scene};

fn bad(msg: impl Into<String>) -> PyErr {
    InvalidParameterError::new_err(msg.into())
}

/// A `Rig`, a built-in rig name or a rig JSON path.
fn rig_arg(rig: &Bound<'_, PyAny>) -> PyResult<uw_core::Rig> {
    if let Ok(r) = rig.extract::<PyRig>() {
        return Ok(r.inner);
    }
    if let Ok(s) = rig.extract::<std::path::PathBuf>() {
        return uw_core::presets::rig_from_name_or_path(&s.to_string_lossy()).py();
    }
    Err(bad("rig: give a uwcore.Rig, a built-in rig name (housing, tank) or a rig JSON path"))
}

fn rig_or_default(rig: Option<&Bound<'_, PyAny>>) -> PyResult<uw_core::Rig> {
    match rig {
        Some(r) => rig_arg(r),
        None => uw_core::presets::builtin_rig("housing").py(),
    }
}

fn split_arg(split: &str) -> PyResult<Split> {
    Split::parse(split).py()
}

const KIND_NAMES: [&str; 7] = ["board", "fish", "head", "seabed", "blob", "terrain", "screen"];
const PRESET_NAMES: [&str; 5] = ["none", "little-near", "little-far", "much-near", "much-far"];

fn weights_arg<const N: usize>(
    what: &str,
    names: &[&str; N],
    given: Option<std::collections::HashMap<String, f64>>,
    default: [f64; N],
) -> PyResult<[f64; N]> {
    let Some(map) = given else { return Ok(default) };
    let mut w = [0.0; N];
    for (k, v) in map {
        let i = names
            .iter()
            .position(|n| *n == k)
            .ok_or_else(|| bad(format!("{what}: unknown key {k:?}; use {}", names.join(", "))))?;
        w[i] = v;
    }
    Ok(w)
}

/// Ranges and frequencies of random training scenes (`uw_sim::random::RandomSceneConfig`).
#[pyclass(name = "SceneConfig", module = "uwcore", frozen, from_py_object)]
#[derive(Clone, Debug)]
pub struct PySceneConfig {
    pub inner: RandomSceneConfig,
}

#[pymethods]
impl PySceneConfig {
    #[new]
    #[pyo3(signature = (size=(320, 240), supersample=2, depth_m=(0.35, 1.0), kind_weights=None, pattern_on=0.7, bubble_weights=None, bubble_amount=(0.5, 1.5), clutter=0.6, texture_images=Vec::new(), image_texture=0.3, turbidity=(0.5, 2.5), caustics=(0.0, 1.2)))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        size: (u32, u32),
        supersample: u32,
        depth_m: (f64, f64),
        kind_weights: Option<std::collections::HashMap<String, f64>>,
        pattern_on: f64,
        bubble_weights: Option<std::collections::HashMap<String, f64>>,
        bubble_amount: (f64, f64),
        clutter: f64,
        texture_images: Vec<std::path::PathBuf>,
        image_texture: f64,
        turbidity: (f64, f64),
        caustics: (f64, f64),
    ) -> PyResult<Self> {
        let d = RandomSceneConfig::default();
        let inner = RandomSceneConfig {
            size,
            supersample,
            depth_m,
            kind_weights: weights_arg("kind_weights", &KIND_NAMES, kind_weights, d.kind_weights)?,
            pattern_on,
            bubble_weights: weights_arg(
                "bubble_weights",
                &PRESET_NAMES,
                bubble_weights,
                d.bubble_weights,
            )?,
            bubble_amount,
            clutter,
            texture_images,
            image_texture,
            turbidity,
            caustics,
        };
        inner.validate().py()?;
        for p in &inner.texture_images {
            if !p.is_file() {
                return Err(bad(format!(
                    "texture_images: {} is not a file (give PNG images)",
                    p.display()
                )));
            }
        }
        Ok(PySceneConfig { inner })
    }

    /// For stereo training: every target kind, pattern on 70 %, every bubble preset.
    #[staticmethod]
    fn stereo() -> Self {
        PySceneConfig { inner: RandomSceneConfig::default() }
    }

    /// For segmentation: bodies (fish, head, blob, board, terrain) before clutter lit by the
    /// same pattern (90 % of scenes), every bubble preset.
    #[staticmethod]
    fn segmentation() -> Self {
        PySceneConfig { inner: RandomSceneConfig::segmentation() }
    }

    /// For texture restoration: pattern on 85 %, bubbles in 80 % of the scenes, screens and
    /// bodies.
    #[staticmethod]
    fn restoration() -> Self {
        PySceneConfig { inner: RandomSceneConfig::restoration() }
    }

    /// The config as JSON (stored in model cards).
    fn to_json(&self) -> String {
        serde_json::to_string(&self.inner).expect("config serialises")
    }

    /// A config from [`SceneConfig.to_json`] text.
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<Self> {
        let inner: RandomSceneConfig = serde_json::from_str(text)
            .map_err(|e| crate::errors::FormatError::new_err(format!("not a SceneConfig: {e}")))?;
        inner.validate().py()?;
        Ok(PySceneConfig { inner })
    }

    #[getter]
    fn size(&self) -> (u32, u32) {
        self.inner.size
    }

    fn __repr__(&self) -> String {
        format!("SceneConfig({})", self.to_json())
    }
}

fn config_or_default(c: Option<PySceneConfig>) -> RandomSceneConfig {
    c.map_or_else(RandomSceneConfig::default, |c| c.inner)
}

/// `(first, end)` of a split's seeds: `test` 0..100, `demo` 100..10 000, `evaluation`
/// 10 000..1 000 000, `train` 1 000 000..2 000 000, `validation` 2 000 000..3 000 000.
#[pyfunction]
fn split_range(split: &str) -> PyResult<(u64, u64)> {
    let r = split_arg(split)?.seeds();
    Ok((r.start, r.end))
}

/// `count` consecutive seeds of a split starting at its `start`-th.
#[pyfunction]
#[pyo3(signature = (split, start, count))]
fn split_seeds(split: &str, start: u64, count: u64) -> PyResult<Vec<u64>> {
    let s = split_arg(split)?;
    if count == 0 {
        return Ok(Vec::new());
    }
    s.seed(start.saturating_add(count - 1)).py()?;
    (start..start + count).map(|i| s.seed(i).py()).collect()
}

/// The split a seed belongs to (`None` beyond all of them).
#[pyfunction]
fn split_of_seed(seed: u64) -> Option<&'static str> {
    Split::of(seed).map(Split::name)
}

/// The random scene of `seed` (checked against `split`) as `SceneSpec` JSON: render it with
/// `uw-recon`-compatible tools or inspect what a seed holds.
#[pyfunction]
#[pyo3(signature = (split, seed, config=None, rig=None))]
fn random_scene_spec(
    split: &str,
    seed: u64,
    config: Option<PySceneConfig>,
    rig: Option<&Bound<'_, PyAny>>,
) -> PyResult<String> {
    split_arg(split)?.check(seed).py()?;
    let rig = rig_or_default(rig)?;
    let baseline =
        rig.physical.as_ref().map_or(0.1, |p| p.left_from_right.translation.vector.norm());
    let spec = random_scene(seed, &config_or_default(config), baseline).py()?;
    Ok(serde_json::to_string(&spec).expect("spec serialises"))
}

/// Patch augmentation of MC-CNN training (`uw_sim::datagen::Augment`).
#[pyclass(name = "Augment", module = "uwcore", frozen, from_py_object)]
#[derive(Clone, Debug)]
pub struct PyAugment {
    pub inner: Augment,
}

#[pymethods]
impl PyAugment {
    #[new]
    #[pyo3(signature = (rotate_deg=0.0, scale=(1.0, 1.0), hscale=(1.0, 1.0), hshear=0.0, brightness=0.0, contrast=1.0, d_rotate_deg=0.0, d_scale=1.0, d_hscale=1.0, d_hshear=0.0, d_vtrans=0.0, d_brightness=0.0, d_contrast=1.0))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        rotate_deg: f64,
        scale: (f64, f64),
        hscale: (f64, f64),
        hshear: f64,
        brightness: f64,
        contrast: f64,
        d_rotate_deg: f64,
        d_scale: f64,
        d_hscale: f64,
        d_hshear: f64,
        d_vtrans: f64,
        d_brightness: f64,
        d_contrast: f64,
    ) -> PyResult<Self> {
        let inner = Augment {
            rotate_deg,
            scale,
            hscale,
            hshear,
            brightness,
            contrast,
            d_rotate_deg,
            d_scale,
            d_hscale,
            d_hshear,
            d_vtrans,
            d_brightness,
            d_contrast,
        };
        inner.validate().py()?;
        Ok(PyAugment { inner })
    }

    /// MC-CNN-fast's Middlebury augmentation (Zbontar & LeCun 2016).
    #[staticmethod]
    fn mc_cnn_middlebury() -> Self {
        PyAugment { inner: Augment::mc_cnn_middlebury() }
    }

    fn to_json(&self) -> String {
        serde_json::to_string(&self.inner).expect("augment serialises")
    }

    fn __repr__(&self) -> String {
        format!("Augment({})", self.to_json())
    }
}

/// A batch of MC-CNN triplets.
#[pyclass(name = "TripletBatch", module = "uwcore", frozen)]
#[derive(Debug)]
pub struct PyTripletBatch {
    #[pyo3(get)]
    patch_size: usize,
    /// Reference patches `(B, 1, P, P)` float32.
    #[pyo3(get)]
    left: Py<PyArray4<f32>>,
    /// Positive patches `(B, 1, P, P)`.
    #[pyo3(get)]
    positive: Py<PyArray4<f32>>,
    /// Negative patches `(B·k, 1, P, P)`, `k` negatives per triplet (`negatives=`; 1 by
    /// default), triplet-major: triplet `i`'s are rows `i·k .. i·k + k`.
    #[pyo3(get)]
    negative: Py<PyArray4<f32>>,
    /// True disparity of each reference centre `(B,)`.
    #[pyo3(get)]
    disparity: Py<PyArray1<f32>>,
    /// Offset of each positive from the true match, pixels `(B,)`.
    #[pyo3(get)]
    pos_offset: Py<PyArray1<f32>>,
    /// Signed offset of each negative from the true match, pixels `(B·k,)`.
    #[pyo3(get)]
    neg_offset: Py<PyArray1<f32>>,
    /// Index of each triplet's scene in the set `(B,)`.
    #[pyo3(get)]
    scene: Py<PyArray1<u32>>,
    /// Reference centre column `(B,)`.
    #[pyo3(get)]
    x: Py<PyArray1<u32>>,
    /// Reference centre row `(B,)`.
    #[pyo3(get)]
    y: Py<PyArray1<u32>>,
}

#[pymethods]
impl PyTripletBatch {
    fn __len__(&self, py: Python<'_>) -> usize {
        self.disparity.bind(py).len()
    }

    fn __repr__(&self, py: Python<'_>) -> String {
        format!("TripletBatch(size={}, patch_size={})", self.__len__(py), self.patch_size)
    }
}

fn vec1<T: numpy::Element>(py: Python<'_>, v: Vec<T>) -> Py<PyArray1<T>> {
    Array1::from_vec(v).into_pyarray(py).unbind()
}

fn patches(py: Python<'_>, v: Vec<f32>, b: usize, p: usize) -> PyResult<Py<PyArray4<f32>>> {
    Ok(Array4::from_shape_vec((b, 1, p, p), v)
        .map_err(|e| MismatchError::new_err(e.to_string()))?
        .into_pyarray(py)
        .unbind())
}

fn rgb3(py: Python<'_>, img: &image::RgbImage) -> Py<PyArray3<u8>> {
    let (w, h) = img.dimensions();
    Array3::from_shape_vec((h as usize, w as usize, 3), img.as_raw().clone())
        .expect("h*w*3")
        .into_pyarray(py)
        .unbind()
}

fn plane<T: numpy::Element + Clone>(
    py: Python<'_>,
    w: usize,
    h: usize,
    v: Vec<T>,
) -> Py<numpy::PyArray2<T>> {
    numpy::ndarray::Array2::from_shape_vec((h, w), v).expect("h*w").into_pyarray(py).unbind()
}

/// One scene of a `StereoSet` in the rectified frame.
#[pyclass(name = "StereoPair", module = "uwcore", frozen)]
pub struct PyStereoPair {
    /// The scene's seed.
    #[pyo3(get)]
    seed: u64,
    /// The scene's `SceneSpec` as JSON.
    #[pyo3(get)]
    spec_json: String,
    /// Rectified left RGB `(H, W, 3)` uint8.
    #[pyo3(get)]
    left: Py<PyArray3<u8>>,
    /// Rectified right RGB `(H, W, 3)` uint8.
    #[pyo3(get)]
    right: Py<PyArray3<u8>>,
    /// Normalised grey left `(H, W)` float32 (as the triplets' patches).
    #[pyo3(get)]
    left_grey: Py<numpy::PyArray2<f32>>,
    /// Normalised grey right `(H, W)` float32.
    #[pyo3(get)]
    right_grey: Py<numpy::PyArray2<f32>>,
    /// Disparity `x − x'` `(H, W)` float32, inf without truth.
    #[pyo3(get)]
    disparity: Py<numpy::PyArray2<f32>>,
    /// Vertical offset `y' − y` of the true match `(H, W)` float32.
    #[pyo3(get)]
    vertical_offset: Py<numpy::PyArray2<f32>>,
    /// Target mask `(H, W)` bool.
    #[pyo3(get)]
    mask: Py<numpy::PyArray2<bool>>,
    /// Visible in the right view `(H, W)` bool.
    #[pyo3(get)]
    nonocc: Py<numpy::PyArray2<bool>>,
    /// Bubble coverage of the left view `(H, W)` float32 in 0..1 (the share of the pixel's
    /// samples that see a bubble instead of the scene).
    #[pyo3(get)]
    bubble_alpha: Py<numpy::PyArray2<f32>>,
}

/// Rendered random scenes for stereo training (`uw_sim::datagen::StereoSet`).
#[pyclass(name = "StereoSet", module = "uwcore", frozen)]
#[derive(Debug)]
pub struct PyStereoSet {
    inner: StereoSet,
    config: RandomSceneConfig,
    cache_stats: Option<datagen::CacheStats>,
}

#[pymethods]
impl PyStereoSet {
    /// Renders the random scenes of `seeds` (all in `split`; others are refused) with `config`
    /// (default `SceneConfig.stereo()`) through `rig` (default: the built-in `housing`).
    /// `normalize`: `image` (zero mean, unit variance per image, MC-CNN) or `unit` (0..1).
    /// `cache`: a folder that keeps the rendered scenes (`uw_sim::datagen::cache`): seeds
    /// already there are read back bit-identical, the others rendered and written; a folder of
    /// other settings is refused. `cache_stats` then says how many were loaded and rendered.
    #[new]
    #[pyo3(signature = (split, seeds, config=None, rig=None, normalize="image", cache=None))]
    fn new(
        py: Python<'_>,
        split: &str,
        seeds: Vec<u64>,
        config: Option<PySceneConfig>,
        rig: Option<&Bound<'_, PyAny>>,
        normalize: &str,
        cache: Option<std::path::PathBuf>,
    ) -> PyResult<Self> {
        let split = split_arg(split)?;
        let norm = Normalize::parse(normalize).py()?;
        let rig = rig_or_default(rig)?;
        let config = config_or_default(config);
        let (inner, cache_stats) = match cache {
            None => {
                (py.detach(|| StereoSet::render(&rig, split, &seeds, &config, norm)).py()?, None)
            }
            Some(dir) => {
                let (set, stats) = py
                    .detach(|| StereoSet::render_cached(&rig, split, &seeds, &config, norm, &dir))
                    .py()?;
                (set, Some(stats))
            }
        };
        Ok(PyStereoSet { inner, config, cache_stats })
    }

    /// With `cache=`: `{"loaded": n, "rendered": m}` of the constructor's call; else None.
    #[getter]
    fn cache_stats(&self) -> Option<std::collections::BTreeMap<&'static str, usize>> {
        self.cache_stats.map(|s| [("loaded", s.loaded), ("rendered", s.rendered)].into())
    }

    fn __len__(&self) -> usize {
        self.inner.scenes.len()
    }

    /// The split of the set's seeds.
    #[getter]
    fn split(&self) -> &'static str {
        self.inner.split.name()
    }

    /// The seeds of the scenes, in order.
    #[getter]
    fn seeds(&self) -> Vec<u64> {
        self.inner.scenes.iter().map(|s| s.seed).collect()
    }

    /// The config the scenes were made with.
    #[getter]
    fn config(&self) -> PySceneConfig {
        PySceneConfig { inner: self.config.clone() }
    }

    /// Scene `index` (negative counts from the end).
    fn pair(&self, py: Python<'_>, index: isize) -> PyResult<PyStereoPair> {
        let n = self.inner.scenes.len() as isize;
        let i = if index < 0 { index + n } else { index };
        if !(0..n).contains(&i) {
            return Err(pyo3::exceptions::PyIndexError::new_err(format!(
                "scene {index} of a set of {n}"
            )));
        }
        let s = &self.inner.scenes[i as usize];
        let (w, h) = (s.width, s.height);
        Ok(PyStereoPair {
            seed: s.seed,
            spec_json: serde_json::to_string(&s.spec).expect("spec serialises"),
            left: rgb3(py, &s.left_rgb),
            right: rgb3(py, &s.right_rgb),
            left_grey: plane(py, w, h, s.left.clone()),
            right_grey: plane(py, w, h, s.right.clone()),
            disparity: plane(py, w, h, s.disparity.clone()),
            vertical_offset: plane(py, w, h, s.vertical_offset.clone()),
            mask: plane(py, w, h, s.mask.iter().map(|&m| m == 255).collect()),
            nonocc: plane(py, w, h, s.nonocc.iter().map(|&m| m == 255).collect()),
            bubble_alpha: plane(
                py,
                w,
                h,
                s.bubble_alpha.iter().map(|&a| a as f32 / 255.0).collect(),
            ),
        })
    }

    /// `batch_size` MC-CNN triplets, deterministic for `seed` (see `uw_sim::datagen`): a
    /// reference patch at a left pixel with truth, a positive within `pos_max` px of the true
    /// match and a negative `neg_low..neg_high` px from it on either side, along the epipolar line
    /// (following the true vertical offset with `vertical_offset`). Patches of size `P` cover
    /// offsets `-(P-1)//2 ..= P//2`. `augment`: an `Augment`, `"mc-cnn"` for
    /// `Augment.mc_cnn_middlebury()`, or None. `negatives`: negatives per triplet (the first
    /// is the one a `negatives=1` batch has; the others, at further random offsets under the
    /// same warp, are for hard-negative mining).
    #[pyo3(signature = (batch_size, seed, patch_size=11, neg_low=1.5, neg_high=6.0, pos_max=0.5, subpixel=false, vertical_offset=true, target_only=false, augment=None, negatives=1))]
    #[allow(clippy::too_many_arguments)]
    fn sample_triplets(
        &self,
        py: Python<'_>,
        batch_size: usize,
        seed: u64,
        patch_size: usize,
        neg_low: f64,
        neg_high: f64,
        pos_max: f64,
        subpixel: bool,
        vertical_offset: bool,
        target_only: bool,
        augment: Option<&Bound<'_, PyAny>>,
        negatives: usize,
    ) -> PyResult<PyTripletBatch> {
        let augment = match augment {
            None => None,
            Some(a) if a.extract::<String>().is_ok_and(|s| s == "mc-cnn") => {
                Some(Augment::mc_cnn_middlebury())
            }
            Some(a) => Some(
                a.extract::<PyAugment>()
                    .map_err(|_| bad("augment: give a uwcore.Augment, \"mc-cnn\" or None"))?
                    .inner,
            ),
        };
        let opts = TripletOptions {
            patch_size,
            neg_low,
            neg_high,
            pos_max,
            subpixel,
            vertical_offset,
            target_only,
            augment,
            negatives,
        };
        let b = py.detach(|| self.inner.sample_triplets(&opts, batch_size, seed)).py()?;
        let (n, p) = (b.disparity.len(), b.patch_size);
        Ok(PyTripletBatch {
            patch_size: p,
            left: patches(py, b.left, n, p)?,
            positive: patches(py, b.positive, n, p)?,
            negative: patches(py, b.negative, n * negatives, p)?,
            disparity: vec1(py, b.disparity),
            pos_offset: vec1(py, b.pos_offset),
            neg_offset: vec1(py, b.neg_offset),
            scene: vec1(py, b.scene),
            x: vec1(py, b.x),
            y: vec1(py, b.y),
        })
    }

    fn __repr__(&self) -> String {
        let (w, h) = self.config.size;
        format!(
            "StereoSet(split={:?}, scenes={}, size={w}x{h})",
            self.inner.split.name(),
            self.inner.scenes.len()
        )
    }
}

/// Left views of random scenes for segmentation and restoration.
#[pyclass(name = "ImageBatch", module = "uwcore", frozen)]
#[derive(Debug)]
pub struct PyImageBatch {
    /// The seeds, in order.
    #[pyo3(get)]
    seeds: Vec<u64>,
    /// Each scene's `SceneSpec` as JSON.
    #[pyo3(get)]
    specs: Vec<String>,
    /// `rectified` or `raw`.
    #[pyo3(get)]
    frame: &'static str,
    /// Degraded images `(B, H, W, 3)` uint8 (pattern, bubbles, water, sensor).
    #[pyo3(get)]
    images: Py<PyArray4<u8>>,
    /// The degraded right views `(B, H, W, 3)` uint8, same frame (the second view of a stereo cue).
    #[pyo3(get)]
    right: Py<PyArray4<u8>>,
    /// Clean textures `(B, H, W, 3)` uint8: no pattern, no bubbles; same geometry, light, noise.
    #[pyo3(get)]
    clean: Py<PyArray4<u8>>,
    /// With the pattern but without bubbles `(B, H, W, 3)` uint8 (with `without_bubbles`), else None.
    #[pyo3(get)]
    no_bubbles: Option<Py<PyArray4<u8>>>,
    /// Target masks `(B, H, W)` bool.
    #[pyo3(get)]
    masks: Py<PyArray3<bool>>,
    /// Bubble coverage `(B, H, W)` float32 in 0..1 (fraction of each pixel's samples that see a
    /// bubble); threshold it (e.g. > 0.1) for an inpainting mask.
    #[pyo3(get)]
    bubble_alpha: Py<PyArray3<f32>>,
}

#[pymethods]
impl PyImageBatch {
    fn __len__(&self) -> usize {
        self.seeds.len()
    }

    fn __repr__(&self) -> String {
        format!("ImageBatch(size={}, frame={:?})", self.seeds.len(), self.frame)
    }
}

/// Renders the left views of the random scenes of `seeds` (all in `split`) with `config`
/// (default `SceneConfig.stereo()`), in the `rectified` (default) or `raw` frame. With
/// `without_bubbles`, also the images with the pattern but without bubbles.
#[pyfunction]
#[pyo3(signature = (split, seeds, config=None, rig=None, frame="rectified", without_bubbles=false))]
fn render_images(
    py: Python<'_>,
    split: &str,
    seeds: Vec<u64>,
    config: Option<PySceneConfig>,
    rig: Option<&Bound<'_, PyAny>>,
    frame: &str,
    without_bubbles: bool,
) -> PyResult<PyImageBatch> {
    let split = split_arg(split)?;
    let frame = Frame::parse(frame).py()?;
    let rig = rig_or_default(rig)?;
    let config = config_or_default(config);
    let samples = py
        .detach(|| datagen::render_images(&rig, split, &seeds, &config, frame, without_bubbles))
        .py()?;
    let (w, h) = samples[0].image.dimensions();
    if samples.iter().any(|s| s.image.dimensions() != (w, h)) {
        return Err(MismatchError::new_err(
            "the scenes' images differ in size; use one size per batch",
        ));
    }
    let (b, wu, hu) = (samples.len(), w as usize, h as usize);
    let stack = |f: &dyn Fn(&datagen::ImageSample) -> &[u8]| -> Vec<u8> {
        samples.iter().flat_map(|s| f(s).iter().copied()).collect()
    };
    let images =
        Array4::from_shape_vec((b, hu, wu, 3), stack(&|s| s.image.as_raw())).expect("b*h*w*3");
    let right =
        Array4::from_shape_vec((b, hu, wu, 3), stack(&|s| s.right.as_raw())).expect("b*h*w*3");
    let clean =
        Array4::from_shape_vec((b, hu, wu, 3), stack(&|s| s.clean.as_raw())).expect("b*h*w*3");
    let no_bubbles = if without_bubbles {
        let v: Vec<u8> = samples
            .iter()
            .flat_map(|s| {
                s.no_bubbles.as_ref().expect("rendered without bubbles").as_raw().iter().copied()
            })
            .collect();
        Some(Array4::from_shape_vec((b, hu, wu, 3), v).expect("b*h*w*3").into_pyarray(py).unbind())
    } else {
        None
    };
    let masks = Array3::from_shape_vec(
        (b, hu, wu),
        samples.iter().flat_map(|s| s.mask.iter().map(|&m| m == 255)).collect(),
    )
    .expect("b*h*w");
    let alpha = Array3::from_shape_vec(
        (b, hu, wu),
        samples.iter().flat_map(|s| s.bubble_alpha.iter().map(|&a| a as f32 / 255.0)).collect(),
    )
    .expect("b*h*w");
    Ok(PyImageBatch {
        seeds: samples.iter().map(|s| s.seed).collect(),
        specs: samples
            .iter()
            .map(|s| serde_json::to_string(&s.spec).expect("spec serialises"))
            .collect(),
        frame: match frame {
            Frame::Raw => "raw",
            Frame::Rectified => "rectified",
        },
        images: images.into_pyarray(py).unbind(),
        right: right.into_pyarray(py).unbind(),
        clean: clean.into_pyarray(py).unbind(),
        no_bubbles,
        masks: masks.into_pyarray(py).unbind(),
        bubble_alpha: alpha.into_pyarray(py).unbind(),
    })
}

/// Registers the data generators.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySceneConfig>()?;
    m.add_class::<PyAugment>()?;
    m.add_class::<PyStereoSet>()?;
    m.add_class::<PyStereoPair>()?;
    m.add_class::<PyTripletBatch>()?;
    m.add_class::<PyImageBatch>()?;
    m.add_function(wrap_pyfunction!(split_range, m)?)?;
    m.add_function(wrap_pyfunction!(split_seeds, m)?)?;
    m.add_function(wrap_pyfunction!(split_of_seed, m)?)?;
    m.add_function(wrap_pyfunction!(random_scene_spec, m)?)?;
    m.add_function(wrap_pyfunction!(render_images, m)?)?;
    Ok(())
}

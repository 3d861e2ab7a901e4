//! Triangulation, point-cloud filters, normals, the 2.5-D mesh and PLY/OBJ/GLB export for
//! Python. Arrays in, arrays out: points `(N, 3)` float64, colours `(N, 3)` uint8, triangles
//! `(M, 3)` uint32, images `(H, W)` / `(H, W, 3)`. Meshes are [`PyMesh`] records.

use crate::camera::{PyRig, PyStereoCalibration};
use crate::errors::{IntoPy, InvalidParameterError};
use crate::records::{record, rows, vectors};
use nalgebra::{Vector2, Vector3};
use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::prelude::*;
use std::path::PathBuf;
use uw_core::CameraModel;
use uw_core::cloud::PointCloud;
use uw_core::export::{GlbOptions, PlyFormat, PlyOptions};
use uw_core::mesh::{DisparityMeshOptions, TriMesh};
use uw_core::pfm::FloatImage;
use uw_core::rectify::{RectifyOptions, StereoRectification, stereo_rectify};
use uw_core::triangulate::{DisparityOptions, PointFrame};

fn bad(msg: String) -> PyErr {
    InvalidParameterError::new_err(msg)
}

fn points_in(name: &str, a: &PyReadonlyArray2<'_, f64>) -> PyResult<Vec<Vector3<f64>>> {
    let a = a.as_array();
    if a.ncols() != 3 {
        return Err(bad(format!("{name} must have shape (N, 3), got {:?}", a.shape())));
    }
    Ok(a.outer_iter().map(|r| Vector3::new(r[0], r[1], r[2])).collect())
}

fn pixels_in(name: &str, a: &PyReadonlyArray2<'_, f64>) -> PyResult<Vec<Vector2<f64>>> {
    let a = a.as_array();
    if a.ncols() != 2 {
        return Err(bad(format!("{name} must have shape (N, 2), got {:?}", a.shape())));
    }
    Ok(a.outer_iter().map(|r| Vector2::new(r[0], r[1])).collect())
}

fn colors_in(a: Option<PyReadonlyArray2<'_, u8>>) -> PyResult<Option<Vec<[u8; 3]>>> {
    let Some(a) = a else { return Ok(None) };
    let a = a.as_array();
    if a.ncols() != 3 {
        return Err(bad(format!("colors must have shape (N, 3) uint8, got {:?}", a.shape())));
    }
    Ok(Some(a.outer_iter().map(|r| [r[0], r[1], r[2]]).collect()))
}

fn triangles_in(a: Option<PyReadonlyArray2<'_, u32>>) -> PyResult<Vec<[u32; 3]>> {
    let Some(a) = a else { return Ok(Vec::new()) };
    let a = a.as_array();
    if a.ncols() != 3 {
        return Err(bad(format!("triangles must have shape (M, 3) uint32, got {:?}", a.shape())));
    }
    Ok(a.outer_iter().map(|r| [r[0], r[1], r[2]]).collect())
}

fn uvs_in(a: Option<PyReadonlyArray2<'_, f32>>) -> PyResult<Option<Vec<[f32; 2]>>> {
    let Some(a) = a else { return Ok(None) };
    let a = a.as_array();
    if a.ncols() != 2 {
        return Err(bad(format!("uvs must have shape (N, 2) float32, got {:?}", a.shape())));
    }
    Ok(Some(a.outer_iter().map(|r| [r[0], r[1]]).collect()))
}

fn float_image_in(name: &str, a: &PyReadonlyArray2<'_, f32>) -> PyResult<FloatImage> {
    let v = a.as_array();
    let (h, w) = (v.nrows() as u32, v.ncols() as u32);
    FloatImage::from_vec(w, h, v.iter().copied().collect())
        .ok_or_else(|| bad(format!("{name}: cannot make a {w}x{h} image")))
}

fn rgb_in(name: &str, a: Option<PyReadonlyArray3<'_, u8>>) -> PyResult<Option<image::RgbImage>> {
    let Some(a) = a else { return Ok(None) };
    let v = a.as_array();
    if v.shape()[2] != 3 {
        return Err(bad(format!("{name} must have shape (H, W, 3) uint8, got {:?}", v.shape())));
    }
    let (h, w) = (v.shape()[0] as u32, v.shape()[1] as u32);
    Ok(Some(
        image::RgbImage::from_vec(w, h, v.iter().copied().collect())
            .ok_or_else(|| bad(format!("{name}: bad size")))?,
    ))
}

fn indices_out<'py>(py: Python<'py>, idx: Vec<usize>) -> Bound<'py, PyArray1<i64>> {
    Array1::from_vec(idx.into_iter().map(|i| i as i64).collect()).into_pyarray(py)
}

record! {
    /// A triangle mesh (`uw_core::mesh::TriMesh`): `positions` (N, 3) float64 metres,
    /// `triangles` (M, 3) uint32 indices into them, optional per-vertex `normals` (N, 3),
    /// `colors` (N, 3) uint8 and `uvs` (N, 2) float32 (origin at the texture's top-left corner).
    PyMesh => "Mesh" {
        /// Vertex positions, (N, 3) float64.
        positions: Py<PyArray2<f64>>,
        /// Triangles, (M, 3) uint32.
        triangles: Py<PyArray2<u32>>,
        /// Vertex normals, (N, 3) float64.
        normals: Option<Py<PyArray2<f64>>>,
        /// Vertex colours, (N, 3) uint8.
        colors: Option<Py<PyArray2<u8>>>,
        /// Texture coordinates, (N, 2) float32.
        uvs: Option<Py<PyArray2<f32>>>,
    }

    /// A mesh from arrays; checks shapes and that every index is in range.
    #[new]
    #[pyo3(signature = (positions, triangles, normals=None, colors=None, uvs=None))]
    fn new(
        py: Python<'_>,
        positions: PyReadonlyArray2<'_, f64>,
        triangles: PyReadonlyArray2<'_, u32>,
        normals: Option<PyReadonlyArray2<'_, f64>>,
        colors: Option<PyReadonlyArray2<'_, u8>>,
        uvs: Option<PyReadonlyArray2<'_, f32>>,
    ) -> PyResult<Self> {
        let m = mesh_in(&positions, Some(triangles), normals, colors, uvs)?;
        m.validate().py()?;
        Ok(PyMesh::from_mesh(py, &m))
    }
}

impl PyMesh {
    /// The record of a Rust mesh.
    pub fn from_mesh(py: Python<'_>, m: &TriMesh) -> Self {
        PyMesh {
            positions: vectors(py, &m.positions),
            triangles: rows(py, &m.triangles),
            normals: m.normals.as_ref().map(|n| vectors(py, n)),
            colors: m.colors.as_ref().map(|c| rows(py, c)),
            uvs: m.uvs.as_ref().map(|u| rows(py, u)),
        }
    }

    /// The Rust mesh of this record (validated).
    pub fn to_mesh(&self, py: Python<'_>) -> PyResult<TriMesh> {
        let m = mesh_in(
            &self.positions.bind(py).readonly(),
            Some(self.triangles.bind(py).readonly()),
            self.normals.as_ref().map(|a| a.bind(py).readonly()),
            self.colors.as_ref().map(|a| a.bind(py).readonly()),
            self.uvs.as_ref().map(|a| a.bind(py).readonly()),
        )?;
        m.validate().py()?;
        Ok(m)
    }
}

record! {
    /// What `triangulate_disparity` returns (`uw_core::triangulate::DisparityCloud`).
    PyDisparityCloud => "DisparityCloud" {
        /// Points, (N, 3) float64 metres, in the requested frame.
        points: Py<PyArray2<f64>>,
        /// Rectified left pixel (x, y) of each point, (N, 2) uint32.
        pixels: Py<PyArray2<u32>>,
    }
}

record! {
    /// What `triangulate_refractive` returns: one row per match, NaN where it has no solution.
    PyRefractivePoints => "RefractivePoints" {
        /// Midpoints of the two rays in water, (N, 3) float64 metres, left camera frame.
        points: Py<PyArray2<f64>>,
        /// Closest distance between the two rays, (N,) float64 metres.
        gap_m: Py<PyArray1<f64>>,
    }
}

record! {
    /// What `project_refractive` returns: raw pixels in both cameras, NaN where a point does not
    /// image.
    PyStereoPixels => "StereoPixels" {
        /// Left raw pixels, (N, 2) float64.
        left_px: Py<PyArray2<f64>>,
        /// Right raw pixels, (N, 2) float64.
        right_px: Py<PyArray2<f64>>,
    }
}

record! {
    /// What `read_ply` returns (`uw_core::export::PlyData`).
    PyPlyData => "PlyData" {
        /// Vertex positions, (N, 3) float64.
        positions: Py<PyArray2<f64>>,
        /// Triangles, (M, 3) uint32 (empty for a point cloud).
        triangles: Py<PyArray2<u32>>,
        /// Vertex normals, (N, 3) float64, if the file has them.
        normals: Option<Py<PyArray2<f64>>>,
        /// Vertex colours, (N, 3) uint8, if the file has them.
        colors: Option<Py<PyArray2<u8>>>,
        /// Per-vertex confidence, (N,) float32, if the file has it.
        confidence: Option<Py<PyArray1<f32>>>,
    }
}

fn rectification(calibration: &PyStereoCalibration, alpha: f64) -> PyResult<StereoRectification> {
    stereo_rectify(&calibration.inner, &RectifyOptions { alpha, ..RectifyOptions::default() }).py()
}

fn frame_in(frame: &str) -> PyResult<PointFrame> {
    match frame {
        "raw_left" => Ok(PointFrame::RawLeft),
        "rectified_left" => Ok(PointFrame::RectifiedLeft),
        _ => Err(bad(format!("frame must be 'raw_left' or 'rectified_left', got {frame:?}"))),
    }
}

/// Triangulates a left-to-right disparity map of the pair rectified from `calibration` (Bouguet,
/// `alpha`): `Z = f·B / (d − (cx1 − cx2))`; points in the left raw camera frame (or the left
/// rectified one), one per valid pixel in row-major order. Returns a `DisparityCloud`.
#[pyfunction]
#[pyo3(signature = (disparity, calibration, *, alpha=0.0, confidence=None, min_confidence=0.0, min_depth_m=0.0, max_depth_m=f64::INFINITY, frame="raw_left"))]
#[allow(clippy::too_many_arguments)]
fn triangulate_disparity<'py>(
    py: Python<'py>,
    disparity: PyReadonlyArray2<'py, f32>,
    calibration: PyStereoCalibration,
    alpha: f64,
    confidence: Option<PyReadonlyArray2<'py, f32>>,
    min_confidence: f32,
    min_depth_m: f64,
    max_depth_m: f64,
    frame: &str,
) -> PyResult<PyDisparityCloud> {
    let rect = rectification(&calibration, alpha)?;
    let disp = float_image_in("disparity", &disparity)?;
    let conf = confidence.as_ref().map(|c| float_image_in("confidence", c)).transpose()?;
    let opts =
        DisparityOptions { frame: frame_in(frame)?, min_depth_m, max_depth_m, min_confidence };
    let r = uw_core::triangulate::triangulate_disparity(&disp, conf.as_ref(), None, &rect, &opts)
        .py()?;
    Ok(PyDisparityCloud { points: vectors(py, &r.cloud.positions), pixels: rows(py, &r.pixels) })
}

/// Exact refractive triangulation of raw pixel matches through the rig's housings (midpoint of
/// the two rays in water). Returns `RefractivePoints`, NaN rows where a match has no solution.
#[pyfunction]
fn triangulate_refractive<'py>(
    py: Python<'py>,
    rig: PyRig,
    left_px: PyReadonlyArray2<'py, f64>,
    right_px: PyReadonlyArray2<'py, f64>,
) -> PyResult<PyRefractivePoints> {
    let phys = physical(&rig)?;
    let l = pixels_in("left_px", &left_px)?;
    let r = pixels_in("right_px", &right_px)?;
    if l.len() != r.len() {
        return Err(crate::errors::MismatchError::new_err(format!(
            "{} left pixels but {} right pixels",
            l.len(),
            r.len()
        )));
    }
    let mut pts = Array2::<f64>::from_elem((l.len(), 3), f64::NAN);
    let mut gap = Array1::<f64>::from_elem(l.len(), f64::NAN);
    for (i, (a, b)) in l.iter().zip(&r).enumerate() {
        if let Some(x) = uw_core::triangulate::triangulate_refractive(phys, *a, *b) {
            for k in 0..3 {
                pts[(i, k)] = x.point[k];
            }
            gap[i] = x.gap_m;
        }
    }
    Ok(PyRefractivePoints {
        points: pts.into_pyarray(py).unbind(),
        gap_m: gap.into_pyarray(py).unbind(),
    })
}

fn physical(rig: &PyRig) -> PyResult<&uw_core::PhysicalRig> {
    rig.inner.physical.as_ref().ok_or_else(|| {
        bad(format!(
            "rig {:?} has no physical (refractive) description; exact triangulation needs one",
            rig.inner.name
        ))
    })
}

/// Exact projection of left-camera-frame points `(N, 3)` into both raw images through the rig's
/// housings. Returns `StereoPixels`, NaN where a point does not image.
#[pyfunction]
fn project_refractive<'py>(
    py: Python<'py>,
    rig: PyRig,
    points: PyReadonlyArray2<'py, f64>,
) -> PyResult<PyStereoPixels> {
    let phys = physical(&rig)?;
    let pts = points_in("points", &points)?;
    let right_from_left = phys.left_from_right.inverse();
    let mut l = Array2::<f64>::from_elem((pts.len(), 2), f64::NAN);
    let mut r = Array2::<f64>::from_elem((pts.len(), 2), f64::NAN);
    for (i, p) in pts.iter().enumerate() {
        if let Some(q) = phys.left.project(p) {
            l[(i, 0)] = q.x;
            l[(i, 1)] = q.y;
        }
        let pr = right_from_left.transform_point(&(*p).into()).coords;
        if let Some(q) = phys.right.project(&pr) {
            r[(i, 0)] = q.x;
            r[(i, 1)] = q.y;
        }
    }
    Ok(PyStereoPixels {
        left_px: l.into_pyarray(py).unbind(),
        right_px: r.into_pyarray(py).unbind(),
    })
}

/// Indices of the points kept by statistical outlier removal (mean distance to the `k` nearest
/// neighbours ≤ mean + `std_ratio`·std over the cloud).
#[pyfunction]
#[pyo3(signature = (points, k=8, std_ratio=1.0))]
fn statistical_outlier_indices<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    k: usize,
    std_ratio: f64,
) -> PyResult<Bound<'py, PyArray1<i64>>> {
    let pts = points_in("points", &points)?;
    Ok(indices_out(py, uw_core::cloud::statistical_outlier_indices(&pts, k, std_ratio).py()?))
}

/// Indices of the points with more than `min_neighbours` other points within `radius_m`.
#[pyfunction]
#[pyo3(signature = (points, radius_m, min_neighbours=4))]
fn radius_outlier_indices<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    radius_m: f64,
    min_neighbours: usize,
) -> PyResult<Bound<'py, PyArray1<i64>>> {
    let pts = points_in("points", &points)?;
    Ok(indices_out(
        py,
        uw_core::cloud::radius_outlier_indices(&pts, radius_m, min_neighbours).py()?,
    ))
}

/// Unit normals `(N, 3)` by PCA over the `k` nearest neighbours, oriented toward `viewpoint`.
#[pyfunction]
#[pyo3(signature = (points, k=12, viewpoint=(0.0, 0.0, 0.0)))]
fn estimate_normals(
    py: Python<'_>,
    points: PyReadonlyArray2<'_, f64>,
    k: usize,
    viewpoint: (f64, f64, f64),
) -> PyResult<Py<PyArray2<f64>>> {
    let pts = points_in("points", &points)?;
    let v = Vector3::new(viewpoint.0, viewpoint.1, viewpoint.2);
    Ok(vectors(py, &uw_core::cloud::estimate_normals(&pts, k, &v).py()?))
}

/// 2.5-D Delaunay mesh of a disparity map (see `triangulate_disparity` for the geometry).
/// Returns a `Mesh` with `uvs` indexing the left rectified image (origin at its top-left corner).
#[pyfunction]
#[pyo3(signature = (disparity, calibration, *, alpha=0.0, mask=None, max_edge_depth_ratio=0.05, max_edge_px=3.0))]
fn mesh_from_disparity<'py>(
    py: Python<'py>,
    disparity: PyReadonlyArray2<'py, f32>,
    calibration: PyStereoCalibration,
    alpha: f64,
    mask: Option<PyReadonlyArray2<'py, u8>>,
    max_edge_depth_ratio: f64,
    max_edge_px: f64,
) -> PyResult<PyMesh> {
    let rect = rectification(&calibration, alpha)?;
    let disp = float_image_in("disparity", &disparity)?;
    let mask = mask
        .map(|m| {
            let v = m.as_array();
            image::GrayImage::from_vec(
                v.ncols() as u32,
                v.nrows() as u32,
                v.iter().copied().collect(),
            )
            .ok_or_else(|| bad("mask: bad size".into()))
        })
        .transpose()?;
    let dc = uw_core::triangulate::triangulate_disparity(
        &disp,
        None,
        None,
        &rect,
        &DisparityOptions::default(),
    )
    .py()?;
    let opts = DisparityMeshOptions { max_edge_depth_ratio, max_edge_px };
    let m =
        uw_core::mesh::mesh_from_disparity(&dc, disp.dimensions(), mask.as_ref(), &opts).py()?;
    Ok(PyMesh::from_mesh(py, &m))
}

/// Screened Poisson reconstruction (Kazhdan & Hoppe 2013; compact regular-grid version) of
/// oriented points: normals point out of the surface (for a camera cloud: toward the camera).
/// Returns a `Mesh` with vertex normals.
#[pyfunction]
#[pyo3(signature = (points, normals, *, resolution=64, screening=4.0, trim_distance_cells=3.0))]
fn poisson_reconstruct<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    normals: PyReadonlyArray2<'py, f64>,
    resolution: usize,
    screening: f64,
    trim_distance_cells: f64,
) -> PyResult<PyMesh> {
    let p = points_in("points", &points)?;
    let n = points_in("normals", &normals)?;
    let opts = uw_core::mesh::poisson::PoissonOptions {
        resolution,
        screening,
        trim_distance_cells,
        ..Default::default()
    };
    let m = uw_core::mesh::poisson::screened_poisson(&p, &n, &opts).py()?;
    Ok(PyMesh::from_mesh(py, &m))
}

fn mesh_in(
    points: &PyReadonlyArray2<'_, f64>,
    triangles: Option<PyReadonlyArray2<'_, u32>>,
    normals: Option<PyReadonlyArray2<'_, f64>>,
    colors: Option<PyReadonlyArray2<'_, u8>>,
    uvs: Option<PyReadonlyArray2<'_, f32>>,
) -> PyResult<TriMesh> {
    Ok(TriMesh {
        positions: points_in("points", points)?,
        normals: normals.as_ref().map(|n| points_in("normals", n)).transpose()?,
        colors: colors_in(colors)?,
        uvs: uvs_in(uvs)?,
        triangles: triangles_in(triangles)?,
    })
}

/// Writes a PLY file: a point cloud, or a mesh when `triangles` is given. Binary little-endian
/// unless `binary=False`; positions as float32 unless `double=True`.
#[pyfunction]
#[pyo3(signature = (path, points, *, colors=None, normals=None, confidence=None, triangles=None, binary=true, double=false))]
#[allow(clippy::too_many_arguments)]
fn write_ply(
    path: PathBuf,
    points: PyReadonlyArray2<'_, f64>,
    colors: Option<PyReadonlyArray2<'_, u8>>,
    normals: Option<PyReadonlyArray2<'_, f64>>,
    confidence: Option<numpy::PyReadonlyArray1<'_, f32>>,
    triangles: Option<PyReadonlyArray2<'_, u32>>,
    binary: bool,
    double: bool,
) -> PyResult<()> {
    let opts = PlyOptions {
        format: if binary { PlyFormat::BinaryLittleEndian } else { PlyFormat::Ascii },
        double_positions: double,
    };
    if triangles.is_some() {
        if confidence.is_some() {
            return Err(bad(
                "confidence is written for point clouds only; drop it or the triangles".into(),
            ));
        }
        let mesh = mesh_in(&points, triangles, normals, colors, None)?;
        return uw_core::export::write_ply_mesh(path, &mesh, &opts).py();
    }
    let cloud = PointCloud {
        positions: points_in("points", &points)?,
        colors: colors_in(colors)?,
        normals: normals.as_ref().map(|n| points_in("normals", n)).transpose()?,
        confidence: confidence.map(|c| c.as_array().to_vec()),
    };
    uw_core::export::write_ply_cloud(path, &cloud, &opts).py()
}

/// Reads a PLY file (ASCII or binary) into a `PlyData`.
#[pyfunction]
fn read_ply(py: Python<'_>, path: PathBuf) -> PyResult<PyPlyData> {
    let d = uw_core::export::read_ply(path).py()?;
    Ok(PyPlyData {
        positions: vectors(py, &d.positions),
        triangles: rows(py, &d.triangles),
        normals: d.normals.as_ref().map(|n| vectors(py, n)),
        colors: d.colors.as_ref().map(|c| rows(py, c)),
        confidence: d.confidence.map(|c| Array1::from_vec(c).into_pyarray(py).unbind()),
    })
}

/// Writes a binary glTF (`.glb`): a mesh, or points when `triangles` is None. Coordinates are
/// rotated from the OpenCV camera frame to glTF's y-up frame unless `opencv_to_gltf=False`.
#[pyfunction]
#[pyo3(signature = (path, points, *, triangles=None, normals=None, colors=None, uvs=None, texture=None, opencv_to_gltf=true))]
#[allow(clippy::too_many_arguments)]
fn write_glb(
    path: PathBuf,
    points: PyReadonlyArray2<'_, f64>,
    triangles: Option<PyReadonlyArray2<'_, u32>>,
    normals: Option<PyReadonlyArray2<'_, f64>>,
    colors: Option<PyReadonlyArray2<'_, u8>>,
    uvs: Option<PyReadonlyArray2<'_, f32>>,
    texture: Option<PyReadonlyArray3<'_, u8>>,
    opencv_to_gltf: bool,
) -> PyResult<()> {
    let mesh = mesh_in(&points, triangles, normals, colors, uvs)?;
    let tex = rgb_in("texture", texture)?;
    uw_core::export::write_glb(
        path,
        &mesh,
        &GlbOptions { opencv_to_gltf, texture: tex.as_ref(), texture_png: None },
    )
    .py()
}

/// Writes a Wavefront OBJ mesh; with `texture` (H, W, 3) uint8 also `<stem>.mtl` and
/// `<stem>.png` beside it. Returns the written paths.
#[pyfunction]
#[pyo3(signature = (path, points, triangles, *, normals=None, colors=None, uvs=None, texture=None))]
#[allow(clippy::too_many_arguments)]
fn write_obj(
    path: PathBuf,
    points: PyReadonlyArray2<'_, f64>,
    triangles: PyReadonlyArray2<'_, u32>,
    normals: Option<PyReadonlyArray2<'_, f64>>,
    colors: Option<PyReadonlyArray2<'_, u8>>,
    uvs: Option<PyReadonlyArray2<'_, f32>>,
    texture: Option<PyReadonlyArray3<'_, u8>>,
) -> PyResult<Vec<PathBuf>> {
    let mesh = mesh_in(&points, Some(triangles), normals, colors, uvs)?;
    let tex = rgb_in("texture", texture)?;
    uw_core::export::write_obj(path, &mesh, tex.as_ref()).py()
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyMesh>()?;
    m.add_class::<PyDisparityCloud>()?;
    m.add_class::<PyRefractivePoints>()?;
    m.add_class::<PyStereoPixels>()?;
    m.add_class::<PyPlyData>()?;
    m.add_function(wrap_pyfunction!(triangulate_disparity, m)?)?;
    m.add_function(wrap_pyfunction!(triangulate_refractive, m)?)?;
    m.add_function(wrap_pyfunction!(project_refractive, m)?)?;
    m.add_function(wrap_pyfunction!(statistical_outlier_indices, m)?)?;
    m.add_function(wrap_pyfunction!(radius_outlier_indices, m)?)?;
    m.add_function(wrap_pyfunction!(estimate_normals, m)?)?;
    m.add_function(wrap_pyfunction!(mesh_from_disparity, m)?)?;
    m.add_function(wrap_pyfunction!(poisson_reconstruct, m)?)?;
    m.add_function(wrap_pyfunction!(write_ply, m)?)?;
    m.add_function(wrap_pyfunction!(read_ply, m)?)?;
    m.add_function(wrap_pyfunction!(write_glb, m)?)?;
    m.add_function(wrap_pyfunction!(write_obj, m)?)?;
    Ok(())
}

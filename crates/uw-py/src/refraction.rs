//! Flat-port refraction (`FlatPort`, `Housing`), the built-in rigs and the depth-dependent
//! calibration analysis for Python.

use crate::camera::{PyPinholeCamera, PyRig, PyStereoCalibration};
use crate::errors::{IntoPy, InvalidParameterError};
use crate::records::{isometry, record};
use numpy::{PyArray2, PyReadonlyArray2, ToPyArray};
use pyo3::prelude::*;
use uw_core::CameraModel;
use uw_core::analysis::{AnalysisOptions, CentralFit, CentreModel};

record! {
    /// Rays of `Housing.backproject`: one row per pixel, NaN rows for total internal reflection.
    PyRays => "Rays" {
        /// Start of each ray on the outer port surface, (N, 3) float64 metres, housing frame.
        origins: Py<PyArray2<f64>>,
        /// Unit direction of each ray in water, (N, 3) float64.
        directions: Py<PyArray2<f64>>,
    }
}

record! {
    /// What `rig_physical` returns (`uw_core::PhysicalRig`).
    PyPhysicalRig => "PhysicalRig" {
        /// Left camera behind its port.
        left: PyHousing,
        /// Right camera behind its port.
        right: PyHousing,
        /// Right housing pose in the left frame, 4x4 float64.
        left_from_right: Py<PyArray2<f64>>,
        /// The pattern projector behind its port, if the rig has one.
        projector: Option<PyHousing>,
        /// Projector pose in the left frame, 4x4 float64.
        left_from_projector: Option<Py<PyArray2<f64>>>,
    }
}

record! {
    /// The central (pinhole) camera fitted to one refractive camera at the calibration depth
    /// (`uw_core::analysis::CentralFit`).
    PyCentralFit => "CentralFit" {
        /// The fitted camera.
        camera: PyPinholeCamera,
        /// Offset of the fitted centre along the axis (fixed-centre model: 0), metres.
        centre_offset_m: f64,
        /// RMS reprojection error of the fit, px.
        rms_px: f64,
        /// Largest reprojection error of the fit, px.
        max_px: f64,
        /// Points used.
        num_points: usize,
    }
}

record! {
    /// One depth of the analysis (`uw_core::analysis::DepthRow`).
    PyDepthRow => "DepthRow" {
        /// Depth, metres.
        depth_m: f64,
        /// Largest relative depth error of the central approximation, %.
        depth_error_percent: f64,
        /// RMS relative depth error, %.
        depth_error_rms_percent: f64,
        /// Largest reprojection error, px.
        reprojection_px: f64,
        /// RMS reprojection error, px.
        reprojection_rms_px: f64,
        /// Largest 3-D point error, mm (a report figure).
        point_error_mm: f64,
        /// Points evaluated.
        num_points: usize,
    }
}

record! {
    /// What `analyze_refraction` returns (`uw_core::analysis::DepthAnalysis` and, with
    /// `recommend`, `uw_core::analysis::Recommendation`).
    PyRefractionAnalysis => "RefractionAnalysis" {
        /// Depth of the calibration analysed, metres.
        calib_depth_m: f64,
        /// "free" or "fixed" centre model.
        centre: String,
        /// Left camera fit.
        left: Py<PyCentralFit>,
        /// Right camera fit.
        right: Py<PyCentralFit>,
        /// One row per depth of the range.
        rows: Vec<Py<PyDepthRow>>,
        /// Largest depth error over the range, %.
        max_depth_error_percent: f64,
        /// Largest reprojection error over the range, px.
        max_reprojection_px: f64,
        /// The central stereo calibration at `calib_depth_m`.
        calibration: PyStereoCalibration,
        /// Calibration depth that minimises the largest depth error over the range, metres.
        recommended_calib_depth_m: Option<f64>,
        /// That smallest largest depth error, %.
        recommended_max_depth_error_percent: Option<f64>,
    }
}

/// A planar port: air gap, glass slab, water (lengths in metres, camera frame).
#[pyclass(name = "FlatPort", module = "uwcore", from_py_object)]
#[derive(Clone, Debug)]
pub struct PyFlatPort {
    pub inner: uw_core::FlatPort,
}

#[pymethods]
impl PyFlatPort {
    #[new]
    #[pyo3(signature = (lens_to_glass_m, glass_thickness_m, n_glass, n_water, n_air=uw_core::refraction::N_AIR, normal=[0.0, 0.0, 1.0]))]
    fn new(
        lens_to_glass_m: f64,
        glass_thickness_m: f64,
        n_glass: f64,
        n_water: f64,
        n_air: f64,
        normal: [f64; 3],
    ) -> PyResult<Self> {
        let inner = uw_core::FlatPort {
            lens_to_glass_m,
            glass_thickness_m,
            n_air,
            n_glass,
            n_water,
            normal,
        };
        inner.validate("port").py()?;
        Ok(PyFlatPort { inner })
    }
    #[getter]
    fn lens_to_glass_m(&self) -> f64 {
        self.inner.lens_to_glass_m
    }
    #[getter]
    fn glass_thickness_m(&self) -> f64 {
        self.inner.glass_thickness_m
    }
    #[getter]
    fn n_air(&self) -> f64 {
        self.inner.n_air
    }
    #[getter]
    fn n_glass(&self) -> f64 {
        self.inner.n_glass
    }
    #[getter]
    fn n_water(&self) -> f64 {
        self.inner.n_water
    }
    #[getter]
    fn normal(&self) -> [f64; 3] {
        self.inner.normal
    }
    fn __repr__(&self) -> String {
        let p = &self.inner;
        format!(
            "FlatPort(lens_to_glass_m={}, glass_thickness_m={}, n_glass={}, n_water={}, n_air={}, normal={:?})",
            p.lens_to_glass_m, p.glass_thickness_m, p.n_glass, p.n_water, p.n_air, p.normal
        )
    }
}

/// A camera (or projector) behind an optional flat port, with the exact refractive model.
#[pyclass(name = "Housing", module = "uwcore", from_py_object)]
#[derive(Clone, Debug)]
pub struct PyHousing {
    pub inner: uw_core::Housing,
}

fn check_cols(name: &str, a: &numpy::ndarray::ArrayView2<'_, f64>, cols: usize) -> PyResult<()> {
    if a.ncols() != cols {
        return Err(InvalidParameterError::new_err(format!(
            "{name} must have shape (N, {cols}), got {:?}",
            a.shape()
        )));
    }
    Ok(())
}

#[pymethods]
impl PyHousing {
    #[new]
    #[pyo3(signature = (camera, port=None))]
    fn new(camera: PyPinholeCamera, port: Option<PyFlatPort>) -> PyResult<Self> {
        let inner = uw_core::Housing { camera: camera.inner, port: port.map(|p| p.inner) };
        inner.validate("housing").py()?;
        Ok(PyHousing { inner })
    }
    #[getter]
    fn camera(&self) -> PyPinholeCamera {
        PyPinholeCamera { inner: self.inner.camera }
    }
    #[getter]
    fn port(&self) -> Option<PyFlatPort> {
        self.inner.port.map(|inner| PyFlatPort { inner })
    }

    /// Exact projection of `(N, 3)` water points (housing frame) to `(N, 2)` pixels; NaN rows
    /// where no light path exists.
    fn project<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let pts = points.as_array();
        check_cols("points", &pts, 3)?;
        let mut out = numpy::ndarray::Array2::<f64>::from_elem((pts.nrows(), 2), f64::NAN);
        for (i, row) in pts.outer_iter().enumerate() {
            if let Some(px) = self.inner.project(&nalgebra::Vector3::new(row[0], row[1], row[2])) {
                out[(i, 0)] = px.x;
                out[(i, 1)] = px.y;
            }
        }
        Ok(out.to_pyarray(py))
    }

    /// Exact back-projection of `(N, 2)` pixels into `Rays` in water, starting on the outer port
    /// surface; NaN rows for total internal reflection.
    fn backproject(&self, py: Python<'_>, pixels: PyReadonlyArray2<'_, f64>) -> PyResult<PyRays> {
        let px = pixels.as_array();
        check_cols("pixels", &px, 2)?;
        let mut o = numpy::ndarray::Array2::<f64>::from_elem((px.nrows(), 3), f64::NAN);
        let mut d = o.clone();
        for (i, row) in px.outer_iter().enumerate() {
            if let Some(ray) = self.inner.backproject(nalgebra::Vector2::new(row[0], row[1])) {
                for k in 0..3 {
                    o[(i, k)] = ray.origin[k];
                    d[(i, k)] = ray.dir[k];
                }
            }
        }
        Ok(PyRays { origins: o.to_pyarray(py).unbind(), directions: d.to_pyarray(py).unbind() })
    }

    fn __repr__(&self) -> String {
        format!(
            "Housing({}x{}, port={:?})",
            self.inner.camera.width,
            self.inner.camera.height,
            self.inner.port.is_some()
        )
    }
}

/// Refractive index of water (Quan & Fry 1995) from salinity (PSU), temperature (°C), wavelength (nm).
#[pyfunction]
fn water_index(salinity_psu: f64, temperature_c: f64, wavelength_nm: f64) -> PyResult<f64> {
    uw_core::water_index(salinity_psu, temperature_c, wavelength_nm).py()
}

/// A built-in rig: `"housing"` or `"tank"`.
#[pyfunction]
fn builtin_rig(name: &str) -> PyResult<PyRig> {
    Ok(PyRig { inner: uw_core::presets::builtin_rig(name).py()? })
}

fn physical_of(rig: &Bound<'_, PyAny>) -> PyResult<uw_core::PhysicalRig> {
    let r = if let Ok(name) = rig.extract::<String>() {
        uw_core::presets::rig_from_name_or_path(&name).py()?
    } else if let Ok(r) = rig.extract::<PyRig>() {
        r.inner
    } else {
        return Err(InvalidParameterError::new_err(
            "rig must be a Rig, a built-in rig name or a rig file path",
        ));
    };
    r.physical.ok_or_else(|| {
        InvalidParameterError::new_err("rig: it has no physical (exact refractive) description")
    })
}

/// The physical description of a rig as a `PhysicalRig`.
#[pyfunction]
fn rig_physical(py: Python<'_>, rig: &Bound<'_, PyAny>) -> PyResult<PyPhysicalRig> {
    let p = physical_of(rig)?;
    Ok(PyPhysicalRig {
        left: PyHousing { inner: p.left },
        right: PyHousing { inner: p.right },
        left_from_right: isometry(py, &p.left_from_right),
        projector: p.projector.as_ref().map(|pr| PyHousing { inner: pr.housing }),
        left_from_projector: p.projector.as_ref().map(|pr| isometry(py, &pr.left_from_projector)),
    })
}

fn central_fit(py: Python<'_>, f: &CentralFit) -> PyResult<Py<PyCentralFit>> {
    Py::new(
        py,
        PyCentralFit {
            camera: PyPinholeCamera { inner: f.camera },
            centre_offset_m: f.centre_offset_m,
            rms_px: f.rms_px,
            max_px: f.max_px,
            num_points: f.num_points,
        },
    )
}

/// Depth-dependent calibration analysis (see `uw_core::analysis`, `uw-recon refraction analyze`):
/// a `RefractionAnalysis`.
#[pyfunction]
#[pyo3(signature = (rig, calib_depth_m=0.6, range_m=(0.3, 1.3), depth_step_m=0.05, fixed_centre=false, recommend=true))]
fn analyze_refraction(
    py: Python<'_>,
    rig: &Bound<'_, PyAny>,
    calib_depth_m: f64,
    range_m: (f64, f64),
    depth_step_m: f64,
    fixed_centre: bool,
    recommend: bool,
) -> PyResult<PyRefractionAnalysis> {
    let phys = physical_of(rig)?;
    let centre = if fixed_centre { CentreModel::Fixed } else { CentreModel::Free };
    let opts = AnalysisOptions {
        calib_depth_m,
        range_m,
        depth_step_m,
        centre,
        ..AnalysisOptions::default()
    };
    let a = py.detach(|| uw_core::analysis::analyze(&phys, &opts)).py()?;
    let rec = if recommend {
        Some(py.detach(|| uw_core::analysis::recommend_calib_depth(&phys, &opts, &[])).py()?)
    } else {
        None
    };
    let rows = a
        .rows
        .iter()
        .map(|r| {
            Py::new(
                py,
                PyDepthRow {
                    depth_m: r.depth_m,
                    depth_error_percent: r.depth_error_percent,
                    depth_error_rms_percent: r.depth_error_rms_percent,
                    reprojection_px: r.reprojection_px,
                    reprojection_rms_px: r.reprojection_rms_px,
                    point_error_mm: r.point_error_mm,
                    num_points: r.num_points,
                },
            )
        })
        .collect::<PyResult<_>>()?;
    Ok(PyRefractionAnalysis {
        calib_depth_m: a.calib_depth_m,
        centre: match a.centre {
            CentreModel::Free => "free",
            CentreModel::Fixed => "fixed",
        }
        .into(),
        left: central_fit(py, &a.left)?,
        right: central_fit(py, &a.right)?,
        rows,
        max_depth_error_percent: a.max_depth_error_percent,
        max_reprojection_px: a.max_reprojection_px,
        calibration: PyStereoCalibration { inner: a.calibration.clone() },
        recommended_calib_depth_m: rec.as_ref().map(|r| r.calib_depth_m),
        recommended_max_depth_error_percent: rec.as_ref().map(|r| r.max_depth_error_percent),
    })
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyFlatPort>()?;
    m.add_class::<PyHousing>()?;
    m.add_class::<PyRays>()?;
    m.add_class::<PyPhysicalRig>()?;
    m.add_class::<PyCentralFit>()?;
    m.add_class::<PyDepthRow>()?;
    m.add_class::<PyRefractionAnalysis>()?;
    m.add_function(wrap_pyfunction!(water_index, m)?)?;
    m.add_function(wrap_pyfunction!(builtin_rig, m)?)?;
    m.add_function(wrap_pyfunction!(rig_physical, m)?)?;
    m.add_function(wrap_pyfunction!(analyze_refraction, m)?)?;
    Ok(())
}

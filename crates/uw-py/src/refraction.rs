//! Flat-port refraction (`FlatPort`, `Housing`), the built-in rigs and the depth-dependent
//! calibration analysis for Python.

use crate::camera::{PyPinholeCamera, PyRig, PyStereoCalibration, iso_to_numpy};
use crate::errors::{IntoPy, InvalidParameterError};
use numpy::{PyArray2, PyReadonlyArray2, ToPyArray};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use uw_core::CameraModel;
use uw_core::analysis::{AnalysisOptions, CentreModel};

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
    fn new(lens_to_glass_m: f64, glass_thickness_m: f64, n_glass: f64, n_water: f64, n_air: f64, normal: [f64; 3]) -> PyResult<Self> {
        let inner = uw_core::FlatPort { lens_to_glass_m, glass_thickness_m, n_air, n_glass, n_water, normal };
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
        return Err(InvalidParameterError::new_err(format!("{name} must have shape (N, {cols}), got {:?}", a.shape())));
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
    fn project<'py>(&self, py: Python<'py>, points: PyReadonlyArray2<'py, f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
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

    /// Exact back-projection of `(N, 2)` pixels: `(origins, directions)`, both `(N, 3)`, the rays
    /// in water starting on the outer port surface; NaN rows for total internal reflection.
    #[allow(clippy::type_complexity)]
    fn backproject<'py>(
        &self,
        py: Python<'py>,
        pixels: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>)> {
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
        Ok((o.to_pyarray(py), d.to_pyarray(py)))
    }

    fn __repr__(&self) -> String {
        format!("Housing({}x{}, port={:?})", self.inner.camera.width, self.inner.camera.height, self.inner.port.is_some())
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
        return Err(InvalidParameterError::new_err("rig must be a Rig, a built-in rig name or a rig file path"));
    };
    r.physical.ok_or_else(|| InvalidParameterError::new_err("rig: it has no physical (exact refractive) description"))
}

/// The physical description of a rig: `{"left": Housing, "right": Housing, "left_from_right": 4x4}`
/// (and `"projector"`, `"left_from_projector"` when it has one).
#[pyfunction]
fn rig_physical<'py>(py: Python<'py>, rig: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyDict>> {
    let p = physical_of(rig)?;
    let d = PyDict::new(py);
    d.set_item("left", PyHousing { inner: p.left })?;
    d.set_item("right", PyHousing { inner: p.right })?;
    d.set_item("left_from_right", iso_to_numpy(py, &p.left_from_right))?;
    if let Some(pr) = p.projector {
        d.set_item("projector", PyHousing { inner: pr.housing })?;
        d.set_item("left_from_projector", iso_to_numpy(py, &pr.left_from_projector))?;
    }
    Ok(d)
}

/// Depth-dependent calibration analysis (see `uw_core::analysis`). Returns the same fields as
/// `uw-recon refraction analyze --json` plus `"calibration"` (a `StereoCalibration`).
#[pyfunction]
#[pyo3(signature = (rig, calib_depth_m=0.6, range_m=(0.3, 1.3), depth_step_m=0.05, fixed_centre=false, recommend=true))]
fn analyze_refraction<'py>(
    py: Python<'py>,
    rig: &Bound<'py, PyAny>,
    calib_depth_m: f64,
    range_m: (f64, f64),
    depth_step_m: f64,
    fixed_centre: bool,
    recommend: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let phys = physical_of(rig)?;
    let centre = if fixed_centre { CentreModel::Fixed } else { CentreModel::Free };
    let opts = AnalysisOptions { calib_depth_m, range_m, depth_step_m, centre, ..AnalysisOptions::default() };
    let a = py.detach(|| uw_core::analysis::analyze(&phys, &opts)).py()?;
    let rec = if recommend {
        Some(py.detach(|| uw_core::analysis::recommend_calib_depth(&phys, &opts, &[])).py()?)
    } else {
        None
    };
    let mut v = serde_json::to_value(&a).expect("analysis serialises");
    if let Some(r) = rec {
        v["recommended_calib_depth_m"] = r.calib_depth_m.into();
        v["recommended_max_depth_error_percent"] = r.max_depth_error_percent.into();
    }
    let json = py.import("json")?;
    let d = json.call_method1("loads", (v.to_string(),))?;
    d.set_item("calibration", PyStereoCalibration { inner: a.calibration })?;
    Ok(d)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyFlatPort>()?;
    m.add_class::<PyHousing>()?;
    m.add_function(wrap_pyfunction!(water_index, m)?)?;
    m.add_function(wrap_pyfunction!(builtin_rig, m)?)?;
    m.add_function(wrap_pyfunction!(rig_physical, m)?)?;
    m.add_function(wrap_pyfunction!(analyze_refraction, m)?)?;
    Ok(())
}

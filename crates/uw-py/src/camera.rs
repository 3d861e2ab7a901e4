//! `PinholeCamera`, `StereoCalibration` and `Rig` for Python.

use crate::errors::{IntoPy, InvalidParameterError};
use numpy::{PyArray2, PyReadonlyArray2, ToPyArray};
use pyo3::prelude::*;
use uw_core::CameraModel;

/// A central camera: pinhole intrinsics plus OpenCV distortion (k1, k2, p1, p2, k3).
#[pyclass(name = "PinholeCamera", module = "uwcore", from_py_object)]
#[derive(Clone, Debug)]
pub struct PyPinholeCamera {
    pub inner: uw_core::PinholeCamera,
}

#[pymethods]
impl PyPinholeCamera {
    #[new]
    #[pyo3(signature = (width, height, fx, fy, cx, cy, distortion=None))]
    fn new(
        width: u32,
        height: u32,
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        distortion: Option<Vec<f64>>,
    ) -> PyResult<Self> {
        let distortion = match distortion {
            Some(d) => uw_core::Distortion::from_opencv(&d).py()?,
            None => uw_core::Distortion::default(),
        };
        let inner = uw_core::PinholeCamera { width, height, fx, fy, cx, cy, distortion };
        inner.validate("camera").py()?;
        Ok(PyPinholeCamera { inner })
    }

    #[getter]
    fn width(&self) -> u32 {
        self.inner.width
    }
    #[getter]
    fn height(&self) -> u32 {
        self.inner.height
    }
    #[getter]
    fn fx(&self) -> f64 {
        self.inner.fx
    }
    #[getter]
    fn fy(&self) -> f64 {
        self.inner.fy
    }
    #[getter]
    fn cx(&self) -> f64 {
        self.inner.cx
    }
    #[getter]
    fn cy(&self) -> f64 {
        self.inner.cy
    }
    /// OpenCV order `[k1, k2, p1, p2, k3]`.
    #[getter]
    fn distortion(&self) -> Vec<f64> {
        self.inner.distortion.to_opencv().to_vec()
    }

    /// The 3x3 intrinsic matrix.
    fn k_matrix<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let k = self.inner.k_matrix();
        let rows: Vec<Vec<f64>> = (0..3).map(|i| (0..3).map(|j| k[(i, j)]).collect()).collect();
        PyArray2::from_vec2(py, &rows).expect("3x3")
    }

    /// Projects `(N, 3)` camera-frame points to `(N, 2)` pixels; rows behind the camera are NaN.
    fn project<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let pts = points.as_array();
        if pts.ncols() != 3 {
            return Err(InvalidParameterError::new_err(format!(
                "points must have shape (N, 3), got {:?}",
                pts.shape()
            )));
        }
        let mut out = numpy::ndarray::Array2::<f64>::from_elem((pts.nrows(), 2), f64::NAN);
        for (i, row) in pts.outer_iter().enumerate() {
            if let Some(px) = self.inner.project(&nalgebra::Vector3::new(row[0], row[1], row[2])) {
                out[(i, 0)] = px.x;
                out[(i, 1)] = px.y;
            }
        }
        Ok(out.to_pyarray(py))
    }

    /// Unit ray directions `(N, 3)` for `(N, 2)` pixels; NaN where undistortion fails.
    fn backproject<'py>(
        &self,
        py: Python<'py>,
        pixels: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let px = pixels.as_array();
        if px.ncols() != 2 {
            return Err(InvalidParameterError::new_err(format!(
                "pixels must have shape (N, 2), got {:?}",
                px.shape()
            )));
        }
        let mut out = numpy::ndarray::Array2::<f64>::from_elem((px.nrows(), 3), f64::NAN);
        for (i, row) in px.outer_iter().enumerate() {
            if let Some(ray) = self.inner.backproject(nalgebra::Vector2::new(row[0], row[1])) {
                for k in 0..3 {
                    out[(i, k)] = ray.dir[k];
                }
            }
        }
        Ok(out.to_pyarray(py))
    }

    fn __repr__(&self) -> String {
        let c = &self.inner;
        format!(
            "PinholeCamera({}x{}, fx={:.3}, fy={:.3}, cx={:.3}, cy={:.3}, distortion={:?})",
            c.width,
            c.height,
            c.fx,
            c.fy,
            c.cx,
            c.cy,
            c.distortion.to_opencv()
        )
    }
}

/// A depth-tagged central stereo calibration.
#[pyclass(name = "StereoCalibration", module = "uwcore", from_py_object)]
#[derive(Clone, Debug)]
pub struct PyStereoCalibration {
    pub inner: uw_core::StereoCalibration,
}

#[pymethods]
impl PyStereoCalibration {
    /// Working depth in metres, or None for an in-air calibration.
    #[getter]
    fn depth_m(&self) -> Option<f64> {
        self.inner.depth_m
    }
    #[getter]
    fn left(&self) -> PyPinholeCamera {
        PyPinholeCamera { inner: self.inner.left }
    }
    #[getter]
    fn right(&self) -> PyPinholeCamera {
        PyPinholeCamera { inner: self.inner.right }
    }
    /// 4x4 homogeneous transform mapping right-camera points into the left camera frame.
    #[getter]
    fn left_from_right(&self, py: Python<'_>) -> Py<PyArray2<f64>> {
        crate::records::isometry(py, &self.inner.left_from_right)
    }
    #[getter]
    fn baseline_m(&self) -> f64 {
        self.inner.baseline_m()
    }
    #[getter]
    fn rms_px(&self) -> Option<f64> {
        self.inner.rms_px
    }
    fn __repr__(&self) -> String {
        format!(
            "StereoCalibration(depth_m={:?}, baseline_m={:.4})",
            self.inner.depth_m,
            self.inner.baseline_m()
        )
    }
}

/// A rig file: exact physical description and/or depth-tagged calibrations.
#[pyclass(name = "Rig", module = "uwcore", from_py_object)]
#[derive(Clone, Debug)]
pub struct PyRig {
    pub inner: uw_core::Rig,
}

#[pymethods]
impl PyRig {
    /// Reads and validates a rig JSON file.
    #[staticmethod]
    fn load(path: std::path::PathBuf) -> PyResult<Self> {
        Ok(PyRig { inner: uw_core::Rig::load(path).py()? })
    }

    /// Parses and validates rig JSON text.
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<Self> {
        let rig: uw_core::Rig = serde_json::from_str(text)
            .map_err(|e| crate::errors::FormatError::new_err(format!("not a valid uw rig: {e}")))?;
        rig.validate().py()?;
        Ok(PyRig { inner: rig })
    }

    /// The rig as pretty JSON text.
    fn to_json(&self) -> String {
        serde_json::to_string_pretty(&self.inner).expect("rig serialises")
    }

    /// Writes the rig file.
    fn save(&self, path: std::path::PathBuf) -> PyResult<()> {
        self.inner.save(path).py()
    }

    #[getter]
    fn name(&self) -> String {
        self.inner.name.clone()
    }

    /// Depth tags of the calibrations (None for in-air ones).
    #[getter]
    fn calibration_depths_m(&self) -> Vec<Option<f64>> {
        self.inner.calibrations.iter().map(|c| c.depth_m).collect()
    }

    /// True if the rig has an exact physical (refractive) description.
    #[getter]
    fn has_physical(&self) -> bool {
        self.inner.physical.is_some()
    }

    /// The calibration to use at a working depth (the nearest depth tag).
    fn calibration_for_depth(&self, depth_m: f64) -> PyResult<PyStereoCalibration> {
        Ok(PyStereoCalibration { inner: self.inner.calibration_for_depth(depth_m).py()?.clone() })
    }

    fn __repr__(&self) -> String {
        format!(
            "Rig(name={:?}, physical={}, calibrations={})",
            self.inner.name,
            self.inner.physical.is_some(),
            self.inner.calibrations.len()
        )
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyPinholeCamera>()?;
    m.add_class::<PyStereoCalibration>()?;
    m.add_class::<PyRig>()?;
    Ok(())
}

//! The pipeline's configuration (`uw_pipeline::Config`) from Python: a preset, a config (a TOML
//! file's path or a dict in the config's shape) and keyword settings, layered in that order as
//! the command line layers `--preset`, `--config` and its flags. Every Python entry point that
//! reconstructs (`reconstruct`, `process_recording_json`, `uwcore.batch`) takes these three and
//! nothing else about the stages.

use crate::errors::{IntoPy, InvalidParameterError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use serde_json::Value;
use uw_pipeline::Config;

/// A Python value (None, bool, int, float, str, os.PathLike, tuple, list, dict of those) as JSON.
pub fn py_to_json(name: &str, v: &Bound<'_, PyAny>) -> PyResult<Value> {
    if v.is_none() {
        return Ok(Value::Null);
    }
    if v.is_instance_of::<PyBool>() {
        return Ok(Value::Bool(v.extract()?));
    }
    if v.is_instance_of::<PyInt>() {
        return Ok(Value::from(v.extract::<i64>()?));
    }
    if v.is_instance_of::<PyFloat>() {
        let x: f64 = v.extract()?;
        return serde_json::Number::from_f64(x).map(Value::Number).ok_or_else(|| {
            InvalidParameterError::new_err(format!("{name}: {x} is not a finite number"))
        });
    }
    if v.is_instance_of::<PyString>() {
        return Ok(Value::String(v.extract()?));
    }
    if let Ok(p) = v.extract::<std::path::PathBuf>() {
        return Ok(Value::String(p.to_string_lossy().into_owned()));
    }
    if v.is_instance_of::<PyTuple>() || v.is_instance_of::<PyList>() {
        let mut out = Vec::new();
        for (i, x) in v.try_iter()?.enumerate() {
            out.push(py_to_json(&format!("{name}[{i}]"), &x?)?);
        }
        return Ok(Value::Array(out));
    }
    if let Ok(d) = v.cast::<PyDict>() {
        let mut out = serde_json::Map::new();
        for (k, x) in d.iter() {
            let k: String = k.extract().map_err(|_| {
                InvalidParameterError::new_err(format!("{name}: keys must be strings"))
            })?;
            let inner = py_to_json(&format!("{name}.{k}"), &x)?;
            out.insert(k, inner);
        }
        return Ok(Value::Object(out));
    }
    Err(InvalidParameterError::new_err(format!(
        "{name}: cannot use a {} here; give None, a bool, a number, a string, a path, a list or a \
         dict",
        v.get_type().name()?
    )))
}

/// The keyword settings as `Config::set` takes them; `exact=True/False` and
/// `match_on="raw"/"erased"` are the command line's `--exact` and `--match-on`.
fn settings(kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<Vec<(String, Value)>> {
    let mut out = Vec::new();
    let Some(kw) = kwargs else { return Ok(out) };
    for (k, v) in kw.iter() {
        let k: String = k.extract()?;
        if v.is_none() {
            // None means "not given" for a keyword setting (the layers below decide).
            continue;
        }
        let value = py_to_json(&k, &v)?;
        match k.as_str() {
            "exact" => {
                let exact = value.as_bool().ok_or_else(|| {
                    InvalidParameterError::new_err("exact: give True or False".to_string())
                })?;
                out.push((
                    "triangulation".into(),
                    Value::from(if exact { "exact" } else { "approximate" }),
                ));
            }
            "match_on" => {
                let erased = match value.as_str() {
                    Some("erased") => true,
                    Some("raw") => false,
                    _ => {
                        return Err(InvalidParameterError::new_err(format!(
                            "match_on: {value}: give \"raw\" or \"erased\""
                        )));
                    }
                };
                out.push(("erase.enabled".into(), Value::Bool(erased)));
            }
            _ => out.push((k, value)),
        }
    }
    Ok(out)
}

/// `preset`, then `config` (a TOML path, or a dict in the config's shape), then the keyword
/// settings.
pub fn config_from_py(
    preset: Option<&str>,
    config: Option<&Bound<'_, PyAny>>,
    kwargs: Option<&Bound<'_, PyDict>>,
) -> PyResult<Config> {
    let settings = settings(kwargs)?;
    let mut c = match config {
        None => Config::layered(preset, None, &[]).py()?,
        Some(d) if d.cast::<PyDict>().is_ok() => {
            let base = Config::layered(preset, None, &[]).py()?;
            base.merged(py_to_json("config", d)?).py()?
        }
        Some(p) => {
            let path: std::path::PathBuf = p.extract().map_err(|_| {
                InvalidParameterError::new_err(
                    "config: give a TOML file's path or a dict of settings".to_string(),
                )
            })?;
            Config::layered_file(preset, Some(&path), &[]).py()?
        }
    };
    for (k, v) in &settings {
        c.set(k, v).py()?;
    }
    c.validate().py()?;
    Ok(c)
}

/// The configuration a reconstruction with these arguments would run (`preset`, `config`: a
/// TOML path or a dict, keyword settings as `reconstruct` takes them), resolved as
/// `uw-recon reconstruct --print-config --json` prints it; a dict.
#[pyfunction]
#[pyo3(signature = (preset=None, config=None, **settings))]
fn pipeline_config<'py>(
    py: Python<'py>,
    preset: Option<&str>,
    config: Option<&Bound<'py, PyAny>>,
    settings: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyAny>> {
    let c = config_from_py(preset, config, settings)?.resolved();
    let text = serde_json::to_string(&c).expect("a Config serialises");
    py.import("json")?.call_method1("loads", (text,))
}

/// The named presets: `[(name, what it is for), ...]`.
#[pyfunction]
fn pipeline_presets() -> Vec<(&'static str, &'static str)> {
    uw_pipeline::PRESETS.to_vec()
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(pipeline_config, m)?)?;
    m.add_function(wrap_pyfunction!(pipeline_presets, m)?)?;
    Ok(())
}

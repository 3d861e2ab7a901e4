//! Recordings (`uw_capture`) for Python: process an MCAP recording, or a segment of its pairs,
//! through the same pipeline and processor as `uw-recon process` (used by `uwcore.batch`).

use crate::errors::FormatError;
use crate::records::record;
use pyo3::exceptions::PyOSError;
use pyo3::prelude::*;
use std::path::PathBuf;
use uw_capture::{CaptureError, ProcessOptions};

fn err(e: CaptureError) -> PyErr {
    match e {
        CaptureError::Core(c) => crate::errors::to_py(c),
        CaptureError::Pipeline(c) => crate::errors::to_py(c),
        CaptureError::Eval(c) => crate::errors::to_py(c),
        CaptureError::Io { .. } => PyOSError::new_err(e.to_string()),
        other => FormatError::new_err(other.to_string()),
    }
}

/// Processes pairs `first_pair .. first_pair + max_pairs` of the MCAP recording `input` (all
/// with `max_pairs=None`) and writes their results to the MCAP recording `output` (if given),
/// through the pipeline that `preset`, `config` and the keyword settings describe (as
/// `reconstruct` takes them; the same as `uw-recon process` with the same flags).
/// Returns the summary as a JSON string (`frames_read`, `pairs`, `processed`, `failed`,
/// `pairs_per_second`, `rmse_mm`, `config`, and `frames`: one record per pair with its index,
/// stamps, points, disparity digest and scores; `stopped` / `stopped_at` where a lost device
/// stopped the run).
#[pyfunction]
#[pyo3(signature = (input, output=None, *, first_pair=0, max_pairs=None, score=true, rig=None, preset=None, config=None, **settings))]
#[allow(clippy::too_many_arguments)] // the Python signature: the segment, scoring, rig, the config's layers
fn process_recording_json(
    py: Python<'_>,
    input: PathBuf,
    output: Option<PathBuf>,
    first_pair: u64,
    max_pairs: Option<u64>,
    score: bool,
    rig: Option<PathBuf>,
    preset: Option<&str>,
    config: Option<&Bound<'_, PyAny>>,
    settings: Option<&Bound<'_, pyo3::types::PyDict>>,
) -> PyResult<String> {
    let cfg = crate::config::config_from_py(preset, config, settings)?;
    let rig = rig.map(|p| uw_core::Rig::load(&p)).transpose().map_err(crate::errors::to_py)?;
    // Counting the pairs (max_pairs=0) needs no networks: the stages are built only for work.
    let pipeline = if max_pairs == Some(0) {
        uw_pipeline::Pipeline::new(cfg.options())
    } else {
        py.detach(|| cfg.build()).map_err(crate::errors::to_py)?
    };
    let opts = ProcessOptions { pipeline, rig, score, first_pair, max_pairs, ..Default::default() };
    let summary = py
        .detach(|| uw_capture::process_file(&input, output.as_deref(), &opts, &mut |_, _| {}))
        .map_err(err)?;
    let mut json = summary.to_json();
    json["input"] = serde_json::json!(input);
    json["config"] = serde_json::to_value(cfg.resolved()).expect("a Config serialises");
    Ok(json.to_string())
}

record! {
    /// What `synth_sequence` wrote (`uw_capture::record_sequence::SequenceSummary`).
    PySequenceSummary => "SequenceSummary" {
        /// The recording.
        path: String,
        /// Frames rendered.
        frames: usize,
        /// Frames the left camera dropped.
        dropped_left: usize,
        /// Frames the right camera dropped.
        dropped_right: usize,
        /// Messages written.
        messages: u64,
        /// Bytes of the recording.
        bytes: u64,
        /// Seconds spent rendering.
        render_seconds: f64,
        /// Seconds in all.
        seconds: f64,
    }
}

/// Renders a swimming fish (`uw-recon synth sequence`) into the MCAP recording `out`; returns
/// what it wrote.
#[pyfunction]
#[pyo3(signature = (out, frames, *, size=(640, 480), fps=30.0, seed=0, depth_m=0.6, jitter_ms=1.0, drop_probability=0.02, supersample=2, rig="housing"))]
#[allow(clippy::too_many_arguments)]
fn synth_sequence(
    py: Python<'_>,
    out: PathBuf,
    frames: usize,
    size: (u32, u32),
    fps: f64,
    seed: u64,
    depth_m: f64,
    jitter_ms: f64,
    drop_probability: f64,
    supersample: u32,
    rig: &str,
) -> PyResult<PySequenceSummary> {
    use uw_sim::scene::{SceneKind, SceneSpec};
    let rig = uw_core::presets::rig_from_name_or_path(rig).map_err(crate::errors::to_py)?;
    let mut scene = SceneSpec::new(SceneKind::Fish, depth_m);
    scene.size = Some(size);
    scene.seed = seed;
    scene.supersample = supersample;
    let mut spec = uw_sim::sequence::SequenceSpec::fish(scene, frames);
    spec.fps = fps;
    spec.jitter_s = jitter_ms * 1e-3;
    spec.drop_probability = drop_probability;
    let s = py
        .detach(|| uw_capture::record_sequence::write_sequence(&spec, &rig, &out, &mut |_| {}))
        .map_err(err)?;
    Ok(PySequenceSummary {
        path: s.path.display().to_string(),
        frames: s.frames,
        dropped_left: s.dropped_left,
        dropped_right: s.dropped_right,
        messages: s.messages,
        bytes: s.bytes,
        render_seconds: s.render_seconds,
        seconds: s.seconds,
    })
}

/// Registers the functions.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(process_recording_json, m)?)?;
    m.add_function(wrap_pyfunction!(synth_sequence, m)?)?;
    m.add_class::<PySequenceSummary>()?;
    Ok(())
}

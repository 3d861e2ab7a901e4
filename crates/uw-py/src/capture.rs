//! Recordings (`uw_capture`) for Python: process an MCAP recording, or a segment of its pairs,
//! through the same pipeline and processor as `uw-recon process` (used by `uwcore.batch`).

use crate::errors::{FormatError, InvalidParameterError};
use crate::records::record;
use pyo3::exceptions::PyOSError;
use pyo3::prelude::*;
use std::path::PathBuf;
use uw_capture::{CaptureError, ProcessOptions};
use uw_pipeline::{Pipeline, ReconstructOptions};

fn err(e: CaptureError) -> PyErr {
    match e {
        CaptureError::Core(c) => crate::errors::to_py(c),
        CaptureError::Io { .. } => PyOSError::new_err(e.to_string()),
        other => FormatError::new_err(other.to_string()),
    }
}

/// Processes pairs `first_pair .. first_pair + max_pairs` of the MCAP recording `input` (all
/// with `max_pairs=None`) and writes their results to the MCAP recording `output` (if given).
/// Returns the summary as a JSON string (`frames_read`, `pairs`, `processed`, `failed`,
/// `pairs_per_second`, `rmse_mm`, and `frames`: one record per pair with its index, stamps,
/// points, disparity digest and scores).
#[pyfunction]
#[pyo3(signature = (input, output=None, *, first_pair=0, max_pairs=None, matcher="sgm", depth_range_m=(0.3, 1.0), score=true, rig=None))]
#[allow(clippy::too_many_arguments)]
fn process_recording_json(
    py: Python<'_>,
    input: PathBuf,
    output: Option<PathBuf>,
    first_pair: u64,
    max_pairs: Option<u64>,
    matcher: &str,
    depth_range_m: (f64, f64),
    score: bool,
    rig: Option<PathBuf>,
) -> PyResult<String> {
    let estimator = uw_pipeline::estimate::by_name(matcher)
        .map_err(|e| InvalidParameterError::new_err(e.to_string()))?;
    let ropts = ReconstructOptions {
        min_depth_m: depth_range_m.0,
        max_depth_m: depth_range_m.1,
        ..Default::default()
    };
    ropts.validate().map_err(crate::errors::to_py)?;
    let rig = rig.map(|p| uw_core::Rig::load(&p)).transpose().map_err(crate::errors::to_py)?;
    let opts = ProcessOptions {
        pipeline: Pipeline::new(ropts).with_estimator(estimator),
        rig,
        score,
        first_pair,
        max_pairs,
        ..Default::default()
    };
    let summary = py
        .detach(|| uw_capture::process_file(&input, output.as_deref(), &opts, &mut |_, _| {}))
        .map_err(err)?;
    let mut json = summary.to_json();
    json["input"] = serde_json::json!(input);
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

//! pyo3 glue for `uwcore._uwcore`.
//!
//! # Room
//!
//! The top of the stack beside `uw-recon`: only conversions between numpy / Python objects and
//! the Rust types live here; all behaviour is in the crates below (`uw-core`, `uw-sim`,
//! `uw-pipeline`, `uw-eval`). Reconstruction goes through the same `uw_pipeline::Pipeline` as
//! the command line. One file per area; each registers its classes and functions from
//! [`_uwcore`]. Results with more than one value are typed record classes ([`records`]).

use pyo3::prelude::*;

mod calib;
mod camera;
mod capture;
mod checkerboard;
mod cnn;
mod config;
mod datagen;
mod errors;
mod eval;
mod geometry3d;
mod metrics;
mod pipeline;
mod records;
mod rectify;
mod refraction;
mod scene;
mod stereo;
mod synth;

/// The native module behind `import uwcore`.
#[pymodule]
fn _uwcore(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    checkerboard::register(m)?;
    calib::register(m)?;
    errors::register(m)?;
    camera::register(m)?;
    stereo::register(m)?;
    stereo::register_semi_dense(m)?;
    refraction::register(m)?;
    synth::register(m)?;
    rectify::register(m)?;
    geometry3d::register(m)?;
    scene::register(m)?;
    pipeline::register(m)?;
    config::register(m)?;
    eval::register(m)?;
    metrics::register(m)?;
    datagen::register(m)?;
    capture::register(m)?;
    cnn::register(m)?;
    Ok(())
}

//! Image synthesis through the exact (refractive) camera models, for tests, evaluation and
//! training data.
//!
//! - [`board`]: the checkerboard target.
//! - [`render`]: per-pixel rendering of a plane through any [`crate::CameraModel`], with water
//!   (attenuation, backscatter, spotlight) and sensor (vignetting, blur, noise, gamma) effects.
//! - [`calib`]: calibration sets (`uw-recon synth calib`): stereo checkerboard views plus a
//!   `truth.json` with the board poses and exact corner pixels; its module documentation fixes
//!   the on-disk layout.

pub mod board;
pub mod calib;
pub mod render;

pub use board::Checkerboard;
pub use calib::{CalibSetSpec, CalibTruth, render_calibration_set};
pub use render::{RayGrid, RenderEffects};

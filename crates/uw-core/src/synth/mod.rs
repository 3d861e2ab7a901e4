//! Image synthesis through the exact (refractive) camera models, for tests, evaluation and
//! training data.
//!
//! - [`board`]: the checkerboard target.
//! - [`render`]: per-pixel rendering of a plane through any [`crate::CameraModel`], with water
//!   (attenuation, backscatter, spotlight) and sensor (vignetting, blur, noise, gamma) effects.
//! - [`scene`]: the scene simulator (`uw-recon synth scene`): board, fish, head, seabed or any
//!   mesh ([`bvh`], [`mesh_io`]) with a pattern projector, bubbles and exact ground truth.
//! - [`calib`]: calibration sets (`uw-recon synth calib`): stereo checkerboard views plus a
//!   `truth.json` with the board poses and exact corner pixels; its module documentation fixes
//!   the on-disk layout.
//!
//! Renders are grey (one channel: a single attenuation coefficient stands for the band the
//! camera sees), deterministic for a seed (own RNG streams per row and per image, independent of
//! the thread count), and parallel over image rows with `std::thread::scope`.

pub mod board;
pub mod bvh;
pub mod calib;
pub mod mesh_io;
pub mod render;
pub mod scene;

pub use board::Checkerboard;
pub use calib::{CalibSetSpec, CalibTruth, render_calibration_set};
pub use render::{RayGrid, RenderEffects};
pub use scene::{BubblePreset, PatternKind, SceneKind, SceneRender, SceneSpec, render_scene, write_scene};

//! `uw-core`: underwater stereo geometry, calibration, classical matching and 3-D.
//!
//! # Room
//!
//! The foundation every other `uw-*` crate builds on; it depends on none of them. It owns the
//! camera and refraction models ([`camera`], [`refraction`], [`presets`], [`analysis`]),
//! calibration ([`calib`], with the board model and calibration from image folders, [`rig`],
//! [`rig_opencv`]), rectification and remapping ([`rectify`], [`remap`]), classical matching and cost aggregation ([`stereo`]),
//! triangulation ([`triangulate`]), point clouds ([`cloud`]), meshes ([`mesh`]), ray casting
//! ([`geometry`]), file formats ([`export`], [`pfm`], bounded PNG decoding in [`image_io`]), pictures (plots in [`plot`],
//! a CPU rasteriser of meshes and clouds in [`render`]) and the shared thread pool ([`par`]).
//! The simulator (`uw-sim`), evaluation (`uw-eval`), learned kernels (`uw-gpu`) and the
//! pipeline (`uw-pipeline`) live in their own crates above this one.
//!
//! # Conventions
//!
//! - Geometry is `f64`; images and tensors are `f32` (or 8/16-bit integers on disk).
//! - Metres in the API, millimetres in reports. Units are part of names (`depth_m`, `baseline_m`).
//! - Camera frame as OpenCV: x right, y down, z forward (along the optical axis).
//! - Pixel coordinates: the centre of the top-left pixel is `(0, 0)`; x grows to the right.
//! - Transforms are named `b_from_a` and map coordinates of frame `a` into frame `b`, so they read
//!   right to left: `world_from_cam * cam_from_board = world_from_board`. `left_from_right` maps
//!   points in the right camera frame into the left camera frame.
//! - Disparity is left-to-right and positive; invalid pixels are `inf` (Middlebury PFM on disk).
//! - Distortion coefficients follow OpenCV's model and order (`k1, k2, p1, p2, k3`).

pub mod analysis;
pub mod calib;
pub mod camera;
pub mod cloud;
pub mod digest;
pub mod error;
pub mod export;
pub mod geometry;
pub mod image_io;
pub mod mesh;
pub mod optim;
pub mod par;
pub mod pfm;
pub mod plot;
pub mod pose;
pub mod presets;
pub mod rectify;
pub mod refraction;
pub mod remap;
pub mod render;
pub mod rig;
pub mod rig_opencv;
pub mod rng;
pub mod stereo;
pub mod triangulate;

pub use camera::{CameraModel, Distortion, PinholeCamera, Ray};
pub use error::{Error, Result};
pub use refraction::{FlatPort, Housing, water_index};
pub use rig::{PhysicalRig, Rig, StereoCalibration};

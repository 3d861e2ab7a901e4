//! `uw-sim`: the simulator that stands in for a water tank. It renders images through the exact
//! (refractive) camera and projector models of `uw-core`, with ground truth, for tests,
//! evaluation and training data.
//!
//! # Room
//!
//! Depends on `uw-core` only; nothing in `uw-core` or the pipeline imports it (the evaluation
//! crate and the tools do).
//!
//! - [`render`]: per-pixel rendering of a plane through any [`uw_core::CameraModel`], with water
//!   (attenuation, backscatter, spotlight) and sensor (vignetting, blur, noise, gamma) effects.
//! - [`scene`]: the scene simulator (`uw-recon synth scene`): board, fish, head, seabed or any
//!   mesh ([`uw_core::geometry::bvh`], [`uw_core::export::mesh_io`]) with a pattern projector,
//!   bubbles and exact ground truth.
//! - [`bubbles`]: air-stone plumes, the optics of an air bubble in water, defocus, motion blur
//!   and the shadows bubbles cast.
//! - [`objects`]: random bodies, relief patches, screens and walls, poses and procedural textures.
//! - [`random`]: random training scenes, a whole [`SceneSpec`] from a seed.
//! - [`datagen`]: seed splits (train / validation / evaluation / test / demo), stereo sets with
//!   MC-CNN patch triplets, and image samples for segmentation and texture restoration.
//! - [`sequence`]: a fish swimming through the view (`uw-recon synth sequence`), frame by frame
//!   through [`scene::render_scene_with`], with per-camera timestamp jitter, dropped frames and
//!   per-frame ground truth.
//! - [`calib`]: calibration sets (`uw-recon synth calib`) of the checkerboard
//!   ([`uw_core::calib::board`]): stereo views plus a `truth.json` with the board poses and exact
//!   corner pixels; its module documentation fixes the on-disk layout.
//!
//! # Conventions
//!
//! As `uw-core` (metres, OpenCV camera frame, `b_from_a` transforms, disparity `inf` where
//! invalid). Renders are grey (one channel: a single attenuation coefficient stands for the
//! band the camera sees), deterministic for a seed (own RNG streams per row and per image,
//! independent of the thread count), and parallel over image rows on the shared pool
//! ([`uw_core::par`]).

pub mod bubbles;
pub mod calib;
pub mod datagen;
pub mod objects;
pub mod random;
pub mod render;
pub mod scene;
pub mod sequence;

pub use calib::{CalibSetSpec, CalibTruth, render_calibration_set};
pub use datagen::{Split, StereoSet, TripletOptions};
pub use objects::{ClutterObject, ObjectPose, TextureFamily, TextureSpec};
pub use random::{RandomSceneConfig, random_scene};
pub use render::{RayGrid, RenderEffects};
pub use scene::{
    Bubble, BubblePreset, ObjectOverride, PatternKind, SceneKind, SceneRender, SceneSpec,
    render_scene, render_scene_with, write_scene,
};
pub use sequence::{FrameStamps, SequenceFrame, SequenceSpec};
pub use uw_core::calib::board::Checkerboard;

//! `uw-pipeline`: the one reconstruction pipeline that the command line, the Python package and
//! the server all call.
//!
//! # Room
//!
//! Above `uw-core` (geometry, classical matching, 3-D); below `uw-eval`, `uw-capture`,
//! `uw-recon` and `uw-py`. It owns the order of the stages, their small traits, timing and
//! progress, decoding inputs and writing outputs; it holds no algorithm of its own. Scoring
//! against ground truth and scene folders belong to `uw-eval`.
//!
//! # Stages
//!
//! A [`Pipeline`] runs, in order ([`STAGES`]):
//!
//! 1. **load** ([`load`], timed by callers that read files): PNG pairs and masks, bounded decode.
//! 2. **rectify**: the calibration for the working depth ([`uw_core::rig::Rig::calibration_for_depth`];
//!    by default the middle of the depth range) is rectified with
//!    [`uw_core::rectify::RectifyOptions`] (default: `alpha = 0`, zero disparity, the same
//!    rectification the simulator makes its ground truth in); both images and both masks are
//!    remapped (masks bilinearly, then thresholded at 128).
//! 3. **segment** ([`Segmenter`], optional; [`UnetSegmenter`]: the U-Net): target masks of both
//!    rectified views; without a segmenter the masks given with the input are used. Masks given
//!    as truth ([`Pipeline::reconstruct_with_truth`]) are rectified too: the report compares the
//!    masks used with them ([`Reconstruction::mask_iou`]) and scoring counts pixels inside them.
//! 4. **match** ([`DisparityEstimator`]): disparity + confidence of the rectified pair. The search
//!    range comes from the depth range: a point at depth `z` has disparity
//!    `d = f·B / z + (cx1 − cx2)`, so `[min_depth_m, max_depth_m]` maps to
//!    `[d(max_depth_m), d(min_depth_m)]`, widened by [`ReconstructOptions::disparity_margin_px`];
//!    with masks, each pixel's window is narrowed to where the right mask lies on its row
//!    ([`uw_core::stereo::DisparityBounds`]).
//! 5. **triangulate**: approximate model (the paper's central camera,
//!    [`uw_core::triangulate::triangulate_disparity`]) into the raw left camera frame, or exactly
//!    ([`ReconstructOptions::triangulation`]: by default wherever the rig has its `physical` section): the rectified left pixel `(x, y)` and right
//!    pixel `(x − d, y)` are taken back to raw pixels and their rays through the flat ports are
//!    intersected ([`uw_core::triangulate::triangulate_refractive`]).
//! 6. **outliers** (statistical) and **normals** (PCA, facing the camera), over each point's
//!    image window in the disparity grid ([`NeighbourSearch::Organised`], the default) or its
//!    k nearest neighbours by k-d tree ([`NeighbourSearch::KdTree`]).
//! 7. **mesh**: the 2.5-D Delaunay mesh of the disparity map (UVs index the texture);
//!    **poisson** (optional): screened Poisson on the oriented cloud.
//! 8. **texture** ([`TextureRestorer`], optional; [`CnnRestorer`]: the restoration CNN): the
//!    clean texture the mesh and the point colours carry.
//! 9. **write** ([`write_outputs`]): PLY, OBJ + MTL + PNG, GLB, PFM, PNGs, `shape.png` (the shape
//!    from three sides, [`shape_picture`]), `summary.json`.
//!
//! Each stage reports `(stage, 0.0)` and `(stage, 1.0)` to the progress callback and is timed
//! ([`Reconstruction::timings`]). CPU work runs on the shared pool ([`uw_core::par`]).
//!
//! # Adding a stage implementation
//!
//! A matcher is a type implementing [`DisparityEstimator`] (`name`, `estimate`); plug it in with
//! [`Pipeline::with_estimator`]. A segmentation network implements [`Segmenter`], a texture
//! recovery network [`TextureRestorer`]. Nothing else changes.
//!
//! # Conventions
//!
//! As `uw-core`: metres, OpenCV camera frame, disparity left-to-right and `inf` where invalid.
//! Clouds are in the raw left camera frame.

pub mod approximation;
pub mod config;
pub mod error;
pub mod estimate;
pub mod image_net;
pub mod load;
pub mod options;
pub mod output;
pub mod reconstruct;
pub mod segment;
pub mod stage;
pub mod texture;

pub use approximation::ApproximationNotice;
pub use config::{Config, MaskSource, PRESETS};
pub use error::{Error, Result};
pub use estimate::{DisparityEstimator, MatchGeometry, MatchPair, SemiDense, Sgm, Sweep};
pub use options::{MeshMethod, NeighbourSearch, ReconstructOptions};
pub use output::{colorize_disparity, shape_picture, summary_json, write_outputs};
pub use reconstruct::{
    ExactStats, Pipeline, Reconstruction, RectifiedInput, StereoInput, disparity_range_for_depths,
    reconstruct,
};
pub use segment::{Segmenter, TargetMasks, UnetSegmenter};
pub use stage::{Progress, STAGES, StageTimer};
pub use texture::{CnnRestorer, TextureRestorer};

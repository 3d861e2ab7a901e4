//! `uw-eval`: evaluation of reconstructions against ground truth, as in the paper: the number of
//! reconstructed points and the RMSE to the true shape after ICP ([`icp`]), Middlebury-style
//! disparity metrics ([`metrics`]), image metrics of the segment and texture stages (mask IoU,
//! boundary F-score, PSNR, SSIM: [`image_metrics`]), scoring a reconstruction ([`score`]), pictures of
//! its signed error against the true surface (`error.png`: [`error_map`]), tuning the learned
//! matchers' decision on validation renders ([`tune`]), and the data sets we
//! evaluate on: simulator scene folders ([`scene_dir`]) and the Middlebury stereo format
//! ([`middlebury`]).
//!
//! # Room
//!
//! Above `uw-pipeline` (it scores what the pipeline makes) and `uw-sim` (it reads and writes
//! the simulator's scenes); nothing in `uw-core`, the simulator or the pipeline imports it.
//!
//! # Conventions
//!
//! Metres in the API, millimetres in reports (`rmse_mm`); disparity metrics count pixels where
//! the truth is finite and, with a mask, inside it.

pub mod error;
pub mod error_map;
pub mod icp;
pub mod image_metrics;
pub mod middlebury;
pub mod scene_dir;
pub mod score;
pub mod tune;

/// Disparity metrics (they live with the matchers in `uw-core`, whose tests use them).
pub mod metrics {
    pub use uw_core::stereo::metrics::*;
}

pub use error::{Error, Result};
pub use error_map::{
    ErrorMap, ErrorStats, error_map, reconstruction_error_map, write_error_png,
    write_error_png_into,
};
pub use icp::{IcpOptions, IcpResult, ShapeMetrics, icp_point_to_plane, shape_metrics};
pub use middlebury::{MiddleburyCalib, MiddleburyPair, load_middlebury, write_middlebury};
pub use scene_dir::load_scene_dir;
pub use score::{GroundTruth, Scores, score, score_parts, shape_rmse_mm};

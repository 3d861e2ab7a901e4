//! Evaluation of reconstructions against ground truth, as in the paper: the number of
//! reconstructed points and the RMSE to the ground-truth shape after ICP ([`icp`]), and input of
//! the Middlebury stereo format ([`middlebury`]) whose disparity metrics live in
//! [`crate::metrics`].

pub mod icp;
pub mod middlebury;

pub use icp::{IcpOptions, IcpResult, ShapeMetrics, icp_point_to_plane, shape_metrics};
pub use middlebury::{MiddleburyCalib, MiddleburyPair, load_middlebury, write_middlebury};

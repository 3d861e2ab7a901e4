//! Calibration: target detection and camera/rig calibration.

pub mod checkerboard;
pub mod stereo;
pub mod zhang;

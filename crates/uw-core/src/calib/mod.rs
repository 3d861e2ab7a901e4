//! Calibration: target detection and camera/rig calibration.

pub mod checkerboard;

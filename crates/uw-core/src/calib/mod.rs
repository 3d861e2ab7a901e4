//! Calibration: the checkerboard target ([`board`]), its detection and camera/rig calibration.

pub mod board;
pub mod checkerboard;
pub mod stereo;
pub mod zhang;

pub use board::Checkerboard;

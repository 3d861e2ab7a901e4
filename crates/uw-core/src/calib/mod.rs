//! Calibration: the checkerboard target ([`board`]), its detection, camera/rig calibration, and
//! calibration straight from image folders ([`folder`]).

pub mod board;
pub mod checkerboard;
pub mod folder;
pub mod port;
pub mod stereo;
pub mod zhang;

pub use board::Checkerboard;

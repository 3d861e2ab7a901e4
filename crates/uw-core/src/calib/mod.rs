//! Camera calibration from planar targets (checkerboards).

pub mod stereo;
pub mod zhang;

//! The segment stage: [`Segmenter`] finds the target in both rectified views.
//!
//! Its masks crop the matching work and bound each pixel's disparity search (the paper's use of
//! its U-Net). Without a segmenter the pipeline uses the masks given with the input (rectified
//! with the images), or none.

use image::{GrayImage, RgbImage};
use uw_core::error::Result;

/// Target masks of a rectified pair: 255 = target, 0 = background; `None` where unknown.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TargetMasks {
    /// Mask of the rectified left image.
    pub left: Option<GrayImage>,
    /// Mask of the rectified right image.
    pub right: Option<GrayImage>,
}

/// Finds the target (fish, diver, object on the turntable) in a rectified pair.
pub trait Segmenter: Send + Sync + std::fmt::Debug {
    /// The name in reports (`unet`, ...).
    fn name(&self) -> &str;
    /// Masks of both rectified views (same sizes as the images).
    fn segment(&self, left: &RgbImage, right: &RgbImage) -> Result<TargetMasks>;
}

//! Stereo matching on rectified pairs.
//!
//! All matchers take a rectified left/right pair and a disparity search range and return a
//! [`DisparityResult`]: left-to-right disparity (positive, `inf` where invalid) and a per-pixel
//! confidence in `[0, 1]`. [`metrics`] scores a disparity map against the truth (Middlebury's
//! bad-pixel rates, end-point error, density).

pub mod bounds;
pub mod census;
pub mod cost;
pub mod decide;
pub mod metrics;
pub mod refine;
pub mod semidense;
pub mod sgm;
pub(crate) mod simd;
pub mod standardise;
pub mod sweep;
pub mod texture;

pub use bounds::DisparityBounds;
pub use cost::CostVolume;
pub use refine::{RefineParams, RefineStats, refine_disparity};
pub use sgm::{sgm_bounded, sgm_volume};
pub use standardise::Standardiser;
pub use texture::TextureCheck;

use crate::error::{Error, Result};
use crate::pfm::FloatImage;
use image::GrayImage;

/// Output of a matcher.
#[derive(Debug, Clone)]
pub struct DisparityResult {
    /// Disparity of each left pixel (x_left − x_right), `inf` where invalid.
    pub disparity: FloatImage,
    /// Confidence in `[0, 1]` (0 where invalid).
    pub confidence: FloatImage,
    /// Where the matcher knows it: each match's row offset in the rectified right image
    /// (`y_right = y + vertical`), for matchers that follow the exact epipolar curves off the row
    /// ([`sweep`]); `None`: on the row, as rectification assumes. Exact triangulation uses it.
    pub vertical: Option<FloatImage>,
}

/// Checks that a rectified pair and a disparity range can be matched; errors say what to fix.
pub fn check_pair(
    left: &GrayImage,
    right: &GrayImage,
    min_disparity: i32,
    num_disparities: u32,
) -> Result<()> {
    if left.dimensions() != right.dimensions() {
        return Err(Error::Mismatch(format!(
            "left image is {}x{} but right is {}x{}; rectify both with the same rig",
            left.width(),
            left.height(),
            right.width(),
            right.height()
        )));
    }
    let (w, h) = left.dimensions();
    if w < 16 || h < 16 {
        return Err(Error::invalid(
            "image size",
            format!("{w}x{h} is too small to match (at least 16x16)"),
        ));
    }
    if num_disparities == 0 || num_disparities > 1024 {
        return Err(Error::invalid(
            "num_disparities",
            format!("{num_disparities} must be within 1..=1024"),
        ));
    }
    if min_disparity < 0 || (min_disparity as i64 + num_disparities as i64) > w as i64 {
        return Err(Error::invalid(
            "disparity range",
            format!(
                "[{min_disparity}, {}) does not fit an image {w} px wide; reduce num_disparities or the minimum",
                min_disparity as i64 + num_disparities as i64
            ),
        ));
    }
    Ok(())
}

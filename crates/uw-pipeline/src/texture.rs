//! The texture stage: [`TextureRestorer`] removes what the projector and the water put on the
//! target's colours (the projected pattern, bubbles) before they become the mesh texture and
//! the point colours. Without a restorer the texture is the rectified left image as captured.

use image::{GrayImage, RgbImage};
use uw_core::error::Result;

/// Recovers the clean texture of a rectified image.
pub trait TextureRestorer: Send + Sync + std::fmt::Debug {
    /// The name in reports.
    fn name(&self) -> &str;
    /// The restored image (same size); `mask` is the target mask when known (a restorer may
    /// work only inside it).
    fn restore(&self, image: &RgbImage, mask: Option<&GrayImage>) -> Result<RgbImage>;
}

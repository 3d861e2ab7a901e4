//! The texture stage: [`TextureRestorer`] removes what the projector and the water put on the
//! target's colours (the projected pattern, bubbles) before they become the mesh texture and
//! the point colours. Without a restorer the texture is the rectified left image as captured.
//!
//! # The restoration CNN ([`CnnRestorer`])
//! Model I/O contract ([`crate::image_net`]): input `[1, 3, H, W]` f32 = `RGB / 255 − 0.5`;
//! output `[1, 3, H, W]` in the same encoding (converted back as `round((v + 0.5) · 255)`
//! clamped to `0..=255`). `H` and `W` are multiples of `2^n`, `n` the stride-2 layers of the
//! network (shipped: 2 poolings → multiples of 4). It runs at the native resolution.
//!
//! Without a mask the whole image is restored: edge-padded at the right and bottom to the
//! multiple, run, cropped back. With a target mask only its bounding box grown by
//! [`CnnRestorer::margin_px`] (default 16 px, rounded up to the multiple; clipped to the image)
//! is restored: the network sees that box (widened to the multiple with the image's own pixels
//! where there are any, edge padding beyond the image), every pixel of the box is replaced by
//! the network's output, and the pixels outside the box keep their raw values. An empty mask
//! restores nothing.
//!
//! The shipped weights are `models/restore/model.onnx`, embedded at build time (`build.rs`, cfg
//! `uw_model_restore`); asking for them when they were absent is an error naming the file.

use crate::error::Result;
use crate::image_net::{ImageModel, ImageNet, NetSpec, rgb_tensor, round_up};
use image::{GrayImage, RgbImage};
use uw_core::error::Error as CoreError;
use uw_gpu::Backend;

/// Recovers the clean texture of a rectified image.
pub trait TextureRestorer: Send + Sync + std::fmt::Debug {
    /// The name in reports.
    fn name(&self) -> &str;
    /// The restored image (same size); `mask` is the target mask when known (a restorer may
    /// work only inside it).
    fn restore(&self, image: &RgbImage, mask: Option<&GrayImage>) -> Result<RgbImage>;
    /// What a report should say beyond the name (model, backend); `null` for none.
    fn details(&self) -> serde_json::Value {
        serde_json::Value::Null
    }
}

/// Whether the shipped restoration weights were embedded in this build.
pub const RESTORE_SHIPPED: bool = cfg!(uw_model_restore);

fn embedded_restore() -> Option<&'static [u8]> {
    #[cfg(uw_model_restore)]
    return Some(include_bytes!("../../../models/restore/model.onnx"));
    #[cfg(not(uw_model_restore))]
    None
}

/// The restoration CNN as a [`TextureRestorer`] (see the module documentation).
#[derive(Debug)]
pub struct CnnRestorer {
    net: ImageNet,
    /// Margin around the mask's bounding box, px (rounded up to the network's multiple).
    pub margin_px: usize,
}

impl CnnRestorer {
    /// Loads `model` (shipped or a file) on `backend`. Errors: missing shipped weights (naming
    /// `models/restore/model.onnx`), an unreadable file, a network without 3 input and 3 output
    /// channels, an unavailable backend.
    pub fn new(model: &ImageModel, backend: Backend) -> Result<Self> {
        let spec = NetSpec {
            what: "texture restorer",
            shipped: "restore",
            embedded: embedded_restore(),
            in_channels: &[3],
            in_meaning: "RGB images (3 channels, RGB / 255 - 0.5)",
            out_channels: 3,
            out_meaning: "RGB / 255 - 0.5",
        };
        Ok(CnnRestorer { net: ImageNet::load(&spec, model, backend)?, margin_px: 16 })
    }

    /// The network and its backend.
    pub fn net(&self) -> &ImageNet {
        &self.net
    }

    /// The box `[x0, y0, x1, y1)` restored for `mask` on a `w x h` image (`None`: nothing to
    /// restore, the mask is empty).
    pub fn work_box(&self, mask: Option<&GrayImage>, w: u32, h: u32) -> Option<[u32; 4]> {
        let Some(m) = mask else { return Some([0, 0, w, h]) };
        let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0, 0);
        for (x, y, p) in m.enumerate_pixels() {
            if p.0[0] != 0 {
                (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x + 1), y1.max(y + 1));
            }
        }
        if x1 == 0 {
            return None;
        }
        let [fy, fx] = self.net.factor();
        let margin = round_up(self.margin_px, fx.max(fy)) as u32;
        Some([
            x0.saturating_sub(margin),
            y0.saturating_sub(margin),
            (x1 + margin).min(w),
            (y1 + margin).min(h),
        ])
    }
}

impl TextureRestorer for CnnRestorer {
    fn name(&self) -> &str {
        "cnn"
    }

    fn restore(&self, image: &RgbImage, mask: Option<&GrayImage>) -> Result<RgbImage> {
        let (w, h) = image.dimensions();
        if w == 0 || h == 0 {
            return Err(
                CoreError::invalid("image", "is empty (0 pixels); give a real image").into()
            );
        }
        if let Some(m) = mask
            && m.dimensions() != (w, h)
        {
            return Err(CoreError::Mismatch(format!(
                "the mask is {}x{} but the image is {w}x{h}; give the target mask of this image",
                m.width(),
                m.height()
            ))
            .into());
        }
        let mut out = image.clone();
        let Some([x0, y0, x1, y1]) = self.work_box(mask, w, h) else { return Ok(out) };
        let [fy, fx] = self.net.factor();
        let (bw, bh) = ((x1 - x0) as usize, (y1 - y0) as usize);
        let (tw, th) = (round_up(bw, fx), round_up(bh, fy));
        // The window starts at the box, moved left/up so that it stays inside the image when it
        // can (its own pixels instead of edge padding).
        let tx0 = (x0 as i64).min(w as i64 - tw as i64).max(0);
        let ty0 = (y0 as i64).min(h as i64 - th as i64).max(0);
        let t = self.net.run(&rgb_tensor(image, tx0, ty0, tw, th))?;
        let to_u8 = |v: f32| ((v + 0.5) * 255.0).round().clamp(0.0, 255.0) as u8;
        for y in y0..y1 {
            let ty = (y as i64 - ty0) as usize;
            for x in x0..x1 {
                let tx = (x as i64 - tx0) as usize;
                out.put_pixel(
                    x,
                    y,
                    image::Rgb([
                        to_u8(t.at(0, ty, tx)),
                        to_u8(t.at(1, ty, tx)),
                        to_u8(t.at(2, ty, tx)),
                    ]),
                );
            }
        }
        Ok(out)
    }

    fn details(&self) -> serde_json::Value {
        let mut d = self.net.details();
        d["margin_px"] = serde_json::json!(self.margin_px);
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image_net::test_nets::pooled_identity;
    use image::Luma;

    fn restorer(head: impl Fn(usize, usize) -> f32, bias: Vec<f32>) -> CnnRestorer {
        CnnRestorer::new(
            &ImageModel::Network(Box::new(pooled_identity(2, 3, head, bias))),
            Backend::Cpu,
        )
        .unwrap()
    }

    fn noise(w: u32, h: u32) -> RgbImage {
        let mut rng = uw_core::rng::Rng::new(7);
        RgbImage::from_fn(w, h, |_, _| image::Rgb([0; 3].map(|_: u8| rng.range(0.0, 256.0) as u8)))
    }

    /// An identity network leaves an odd-sized image unchanged (the pad/crop round trip is
    /// exact), with or without a mask.
    #[test]
    fn identity_network_keeps_the_image() {
        let r = restorer(|o, i| (o == i) as u8 as f32, vec![0.0; 3]);
        assert_eq!(r.net().factor(), [4, 4]);
        let img = noise(333, 251);
        assert_eq!(r.restore(&img, None).unwrap(), img);
        let mask = GrayImage::from_fn(333, 251, |x, y| {
            Luma([if (300..333).contains(&x) && (3..9).contains(&y) { 255 } else { 0 }])
        });
        assert_eq!(r.restore(&img, Some(&mask)).unwrap(), img);
    }

    /// A network that inverts the image changes exactly the mask's box plus the margin
    /// (clipped), clamps to 0..255, and leaves the rest raw.
    #[test]
    fn mask_limits_the_work_to_its_box_and_margin() {
        let r = restorer(|o, i| if o == i { -1.0 } else { 0.0 }, vec![0.0; 3]);
        let img = noise(101, 67);
        let mask = GrayImage::from_fn(101, 67, |x, y| {
            Luma([if (40..50).contains(&x) && (5..10).contains(&y) { 255 } else { 0 }])
        });
        assert_eq!(r.work_box(Some(&mask), 101, 67), Some([24, 0, 66, 26]));
        let out = r.restore(&img, Some(&mask)).unwrap();
        for (x, y, p) in out.enumerate_pixels() {
            let raw = img.get_pixel(x, y).0;
            if (24..66).contains(&x) && y < 26 {
                assert_eq!(p.0, raw.map(|v| 255 - v), "({x}, {y})");
            } else {
                assert_eq!(p.0, raw, "({x}, {y})");
            }
        }
        assert_eq!(r.restore(&img, Some(&GrayImage::new(101, 67))).unwrap(), img);
        let bright = restorer(|o, i| (o == i) as u8 as f32, vec![2.0; 3]);
        assert!(bright.restore(&img, None).unwrap().pixels().all(|p| p.0 == [255; 3]));
    }

    /// A 2-channel network or a mask of another size is a clear error.
    #[test]
    fn bad_models_and_masks_are_clear_errors() {
        let net = pooled_identity(1, 2, |o, i| (o == i) as u8 as f32, vec![0.0; 2]);
        let e = CnnRestorer::new(&ImageModel::Network(Box::new(net)), Backend::Cpu)
            .unwrap_err()
            .to_string();
        assert!(e.contains("outputs 2 channels") && e.contains("outputs 3"), "{e}");
        let r = restorer(|o, i| (o == i) as u8 as f32, vec![0.0; 3]);
        let e = r.restore(&noise(20, 20), Some(&GrayImage::new(10, 20))).unwrap_err().to_string();
        assert!(e.contains("10x20") && e.contains("20x20"), "{e}");
        if !RESTORE_SHIPPED {
            let e = CnnRestorer::new(&ImageModel::Shipped, Backend::Cpu).unwrap_err().to_string();
            assert!(e.contains("models/restore/model.onnx"), "{e}");
        }
    }
}

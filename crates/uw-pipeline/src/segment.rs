//! The segment stage: [`Segmenter`] finds the target in both rectified views.
//!
//! Its masks crop the matching work and bound each pixel's disparity search (the paper's use of
//! its U-Net). Without a segmenter the pipeline uses the masks given with the input (rectified
//! with the images), or none.
//!
//! # The U-Net ([`UnetSegmenter`])
//! Model I/O contract ([`crate::image_net`]): input `[1, 3, H, W]` f32 = `RGB / 255 − 0.5`;
//! output `[1, 2, H, W]`, the softmax over the two channels, channel 1 = P(target). `H` and `W`
//! are multiples of `2^n`, `n` the stride-2 layers of the network (read from the loaded
//! network, [`crate::image_net::downsampling_factor`]; the shipped one has 4 poolings: 16).
//! An output that is not a distribution at some pixel (channels outside `[0, 1]` or not
//! summing to 1 within `1e-3`) is taken as logits and softmaxed on the host.
//!
//! Each view is segmented on its own:
//! 1. resized (the `image` crate's triangle filter: bilinear, widened to an area average when
//!    shrinking) to [`UnetSegmenter::working_width`] (default [`UNET_WORKING_WIDTH`] = 320 px, the
//!    training resolution) keeping the aspect ratio (`None`: the native size);
//! 2. edge-padded at the right and bottom to the multiple, run, cropped back;
//! 3. P(target) upsampled bilinearly (half-pixel centres) to the full size and thresholded:
//!    `P > 0.5` → 255, else 0;
//! 4. small parts dropped ([`UnetSegmenter::min_component_fraction`]): 8-connected components of
//!    the mask smaller than that fraction of the largest one are removed (default 5 %: specks
//!    of the pattern or bubbles taken for the target; a second target of comparable size stays).
//!
//! The shipped weights are `models/unet/model.onnx`, embedded at build time (`build.rs`, cfg
//! `uw_model_unet`); asking for them when they were absent is an error naming the file.

use crate::error::Result;
use crate::image_net::{ImageModel, ImageNet, NetSpec, rgb_tensor, round_up};
use image::{GrayImage, Luma, RgbImage};
use uw_core::error::Error as CoreError;
use uw_gpu::{Backend, Tensor};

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
    /// What a report should say beyond the name (model, backend); `null` for none.
    fn details(&self) -> serde_json::Value {
        serde_json::Value::Null
    }
}

/// The U-Net's working width, px: the width its training images had.
pub const UNET_WORKING_WIDTH: u32 = 320;

/// Whether the shipped U-Net weights were embedded in this build.
pub const UNET_SHIPPED: bool = cfg!(uw_model_unet);

fn embedded_unet() -> Option<&'static [u8]> {
    #[cfg(uw_model_unet)]
    return Some(include_bytes!("../../../models/unet/model.onnx"));
    #[cfg(not(uw_model_unet))]
    None
}

/// The segmentation U-Net as a [`Segmenter`] (see the module documentation).
#[derive(Debug)]
pub struct UnetSegmenter {
    net: ImageNet,
    /// Width the network runs at (the image is resized to it keeping the aspect ratio); `None`:
    /// the native size.
    pub working_width: Option<u32>,
    /// Components smaller than this fraction of the largest are dropped (0: keep all).
    pub min_component_fraction: f64,
}

impl UnetSegmenter {
    /// Loads `model` (shipped or a file) on `backend`. Errors: missing shipped weights (naming
    /// `models/unet/model.onnx`), an unreadable file, a network without 3 input or 2 output
    /// channels, an unavailable backend.
    pub fn new(model: &ImageModel, backend: Backend) -> Result<Self> {
        let spec = NetSpec {
            what: "segmentation U-Net",
            shipped: "unet",
            embedded: embedded_unet(),
            out_channels: 2,
            out_meaning: "softmax over background, target",
        };
        Ok(UnetSegmenter {
            net: ImageNet::load(&spec, model, backend)?,
            working_width: Some(UNET_WORKING_WIDTH),
            min_component_fraction: 0.05,
        })
    }

    /// The network and its backend.
    pub fn net(&self) -> &ImageNet {
        &self.net
    }

    /// P(target) of every pixel of `image` (its size), in `[0, 1]`.
    pub fn probabilities(&self, image: &RgbImage) -> Result<Vec<f32>> {
        let (w, h) = image.dimensions();
        if w == 0 || h == 0 {
            return Err(
                CoreError::invalid("image", "is empty (0 pixels); give a real image").into()
            );
        }
        let (ww, wh) = match self.working_width {
            Some(ww) if ww != w => {
                let wh = ((h as f64 * ww as f64 / w as f64).round() as u32).max(1);
                (ww, wh)
            }
            _ => (w, h),
        };
        let work = if (ww, wh) == (w, h) {
            std::borrow::Cow::Borrowed(image)
        } else {
            std::borrow::Cow::Owned(image::imageops::resize(
                image,
                ww,
                wh,
                image::imageops::FilterType::Triangle,
            ))
        };
        let [fy, fx] = self.net.factor();
        let (pw, ph) = (round_up(ww as usize, fx), round_up(wh as usize, fy));
        let out = self.net.run(&rgb_tensor(&work, 0, 0, pw, ph))?;
        let p = target_probability(&out, ww as usize, wh as usize);
        Ok(if (ww, wh) == (w, h) {
            p
        } else {
            resize_bilinear(&p, ww as usize, wh as usize, w as usize, h as usize)
        })
    }

    /// The 255/0 mask of one view (see the module documentation).
    pub fn mask(&self, image: &RgbImage) -> Result<GrayImage> {
        let p = self.probabilities(image)?;
        let (w, h) = image.dimensions();
        let mut m = GrayImage::from_fn(w, h, |x, y| {
            Luma([if p[(y * w + x) as usize] > 0.5 { 255 } else { 0 }])
        });
        if self.min_component_fraction > 0.0 {
            drop_small_components(&mut m, self.min_component_fraction);
        }
        Ok(m)
    }
}

impl Segmenter for UnetSegmenter {
    fn name(&self) -> &str {
        "unet"
    }

    fn segment(&self, left: &RgbImage, right: &RgbImage) -> Result<TargetMasks> {
        let (l, r) = uw_core::par::join(|| self.mask(left), || self.mask(right));
        Ok(TargetMasks { left: Some(l?), right: Some(r?) })
    }

    fn details(&self) -> serde_json::Value {
        let mut d = self.net.details();
        d["working_width"] = serde_json::json!(self.working_width);
        d["min_component_fraction"] = serde_json::json!(self.min_component_fraction);
        d
    }
}

/// Channel 1 of the `w x h` top-left window of a `[1, 2, H, W]` output as P(target); a pixel
/// whose two values are not a distribution is softmaxed.
fn target_probability(out: &Tensor, w: usize, h: usize) -> Vec<f32> {
    let mut p = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            let (a, b) = (out.at(0, y, x), out.at(1, y, x));
            let dist =
                (0.0..=1.0).contains(&a) && (0.0..=1.0).contains(&b) && (a + b - 1.0).abs() <= 1e-3;
            p.push(if dist {
                b
            } else {
                // softmax: e^b / (e^a + e^b) = 1 / (1 + e^(a - b)); NaN stays NaN (not target).
                1.0 / (1.0 + (a - b).exp())
            });
        }
    }
    p
}

/// Bilinear resampling of a `sw x sh` plane to `dw x dh`, half-pixel centres, clamped at the
/// border.
pub fn resize_bilinear(src: &[f32], sw: usize, sh: usize, dw: usize, dh: usize) -> Vec<f32> {
    let (kx, ky) = (sw as f64 / dw as f64, sh as f64 / dh as f64);
    let axis = |d: usize, k: f64, n: usize| -> (usize, usize, f32) {
        let s = ((d as f64 + 0.5) * k - 0.5).clamp(0.0, (n - 1) as f64);
        let i = s.floor() as usize;
        (i, (i + 1).min(n - 1), (s - i as f64) as f32)
    };
    let xs: Vec<_> = (0..dw).map(|x| axis(x, kx, sw)).collect();
    let mut out = Vec::with_capacity(dw * dh);
    for y in 0..dh {
        let (y0, y1, ty) = axis(y, ky, sh);
        for &(x0, x1, tx) in &xs {
            let top = src[y0 * sw + x0] * (1.0 - tx) + src[y0 * sw + x1] * tx;
            let bot = src[y1 * sw + x0] * (1.0 - tx) + src[y1 * sw + x1] * tx;
            out.push(top * (1.0 - ty) + bot * ty);
        }
    }
    out
}

/// Removes the 8-connected non-zero components of `mask` smaller than `fraction` of the
/// largest.
pub fn drop_small_components(mask: &mut GrayImage, fraction: f64) {
    let (w, h) = (mask.width() as usize, mask.height() as usize);
    let raw = mask.as_raw();
    let mut label = vec![0u32; w * h];
    let mut sizes = vec![0usize]; // label 0: background
    let mut stack = Vec::new();
    for start in 0..w * h {
        if raw[start] == 0 || label[start] != 0 {
            continue;
        }
        let id = sizes.len() as u32;
        let mut n = 0;
        label[start] = id;
        stack.push(start);
        while let Some(i) = stack.pop() {
            n += 1;
            let (x, y) = ((i % w) as i64, (i / w) as i64);
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let (nx, ny) = (x + dx, y + dy);
                    if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                        continue;
                    }
                    let j = ny as usize * w + nx as usize;
                    if raw[j] != 0 && label[j] == 0 {
                        label[j] = id;
                        stack.push(j);
                    }
                }
            }
        }
        sizes.push(n);
    }
    let largest = sizes.iter().copied().max().unwrap_or(0);
    let keep: Vec<bool> = sizes.iter().map(|&s| s as f64 >= fraction * largest as f64).collect();
    for (v, &l) in mask.iter_mut().zip(&label) {
        if l != 0 && !keep[l as usize] {
            *v = 0;
        }
    }
}

/// Intersection over union of two masks' non-zero pixels (1 when both are empty); errors when
/// the sizes differ.
pub fn mask_iou(a: &GrayImage, b: &GrayImage) -> Result<f64> {
    if a.dimensions() != b.dimensions() {
        return Err(CoreError::Mismatch(format!(
            "masks of {}x{} and {}x{} pixels; compare masks of the same image",
            a.width(),
            a.height(),
            b.width(),
            b.height()
        ))
        .into());
    }
    let (mut inter, mut union) = (0u64, 0u64);
    for (&p, &q) in a.as_raw().iter().zip(b.as_raw()) {
        inter += (p != 0 && q != 0) as u64;
        union += (p != 0 || q != 0) as u64;
    }
    Ok(if union == 0 { 1.0 } else { inter as f64 / union as f64 })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image_net::test_nets::pooled_identity;

    /// P(target) = R / 255 (channel 0 = 1 - R / 255): a softmax-shaped output.
    fn red_is_target(pools: usize) -> UnetSegmenter {
        let net = pooled_identity(
            pools,
            2,
            |o, i| if i == 0 { if o == 1 { 1.0 } else { -1.0 } } else { 0.0 },
            vec![0.5, 0.5],
        );
        UnetSegmenter::new(&ImageModel::Network(Box::new(net)), Backend::Cpu).unwrap()
    }

    fn scene(w: u32, h: u32) -> RgbImage {
        RgbImage::from_fn(w, h, |x, y| {
            image::Rgb([
                if (40..200).contains(&x) && (30..150).contains(&y) { 255 } else { 0 },
                90,
                30,
            ])
        })
    }

    /// At the native size on an odd 333x251 image with 16-multiples the mask is exactly the red
    /// rectangle (the pad/crop round trip is exact); at the 320 px working width it is the same
    /// size and nearly the same.
    #[test]
    fn masks_keep_odd_sizes_and_the_round_trip_is_exact() {
        let mut seg = red_is_target(4);
        assert_eq!(seg.net().factor(), [16, 16]);
        let img = scene(333, 251);
        let expect = GrayImage::from_fn(333, 251, |x, y| {
            Luma([if img.get_pixel(x, y).0[0] == 255 { 255 } else { 0 }])
        });
        seg.working_width = None;
        let m = seg.mask(&img).unwrap();
        assert_eq!(m, expect);
        seg.working_width = Some(UNET_WORKING_WIDTH);
        let masks = seg.segment(&img, &img).unwrap();
        let l = masks.left.unwrap();
        assert_eq!(l.dimensions(), (333, 251));
        assert!(mask_iou(&l, &expect).unwrap() > 0.97);
        assert_eq!(masks.right.unwrap(), l);
    }

    /// Logits (not a distribution) are softmaxed: the same mask.
    #[test]
    fn logits_are_softmaxed() {
        let net = pooled_identity(
            1,
            2,
            |o, i| if i == 0 { if o == 1 { 8.0 } else { -8.0 } } else { 0.0 },
            vec![0.0, 0.0],
        );
        let mut seg =
            UnetSegmenter::new(&ImageModel::Network(Box::new(net)), Backend::Cpu).unwrap();
        seg.working_width = None;
        let img = scene(101, 77);
        let m = seg.mask(&img).unwrap();
        assert_eq!(m.get_pixel(50, 50).0[0], 255);
        assert_eq!(m.get_pixel(10, 10).0[0], 0);
    }

    /// A network with 3 output channels, or a missing file, is a clear error.
    #[test]
    fn bad_models_are_clear_errors() {
        let net = pooled_identity(1, 3, |o, i| (o == i) as u8 as f32, vec![0.0; 3]);
        let e = UnetSegmenter::new(&ImageModel::Network(Box::new(net)), Backend::Cpu)
            .unwrap_err()
            .to_string();
        assert!(e.contains("outputs 3 channels") && e.contains("outputs 2"), "{e}");
        let e =
            UnetSegmenter::new(&ImageModel::File("/nonexistent/unet.onnx".into()), Backend::Cpu)
                .unwrap_err()
                .to_string();
        assert!(e.contains("/nonexistent/unet.onnx") && e.contains("cannot read"), "{e}");
        if !UNET_SHIPPED {
            let e = UnetSegmenter::new(&ImageModel::Shipped, Backend::Cpu).unwrap_err().to_string();
            assert!(e.contains("models/unet/model.onnx"), "{e}");
        }
    }

    /// Specks under 5 % of the largest component go; IoU counts non-zero pixels.
    #[test]
    fn small_components_are_dropped_and_iou_counts() {
        let mut m = GrayImage::from_fn(50, 50, |x, y| {
            Luma([if (x < 20 && y < 20) || (x == 40 && y == 40) { 255 } else { 0 }])
        });
        drop_small_components(&mut m, 0.05);
        assert_eq!(m.get_pixel(40, 40).0[0], 0);
        assert_eq!(m.get_pixel(5, 5).0[0], 255);
        let half = GrayImage::from_fn(50, 50, |x, y| Luma([if x < 10 && y < 20 { 1 } else { 0 }]));
        assert!((mask_iou(&m, &half).unwrap() - 0.5).abs() < 1e-12);
        assert!(mask_iou(&m, &GrayImage::new(5, 5)).is_err());
    }
}

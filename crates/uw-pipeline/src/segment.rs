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
//! # The stereo U-Net
//! A U-Net whose ONNX input declares 6 channels takes the rectified pair: `[1, 6, H, W]` =
//! left `RGB / 255 − 0.5`, then right (issue 21: depth separates the target from what stands
//! behind it). It was trained with the left view first, the right second (disparities left to
//! right positive), so the left mask comes from `[left, right]` and the right mask from the
//! mirrored pair `[flip(right), flip(left)]` (mirroring both and swapping them keeps the
//! disparities positive), flipped back. Which form a model has is read from its declared input
//! shape; 3 and 6 channels are the two accepted, anything else is an error naming the count.
//! [`UnetSegmenter::mask`] and [`UnetSegmenter::probabilities`] (one view) refuse a stereo
//! model with an error; [`Segmenter::segment`] takes both forms.
//!
//! Each view (or pair) is processed the same way:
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

use crate::error::{Error, Result};
use crate::image_net::{ImageModel, ImageNet, NetSpec, round_up, views_tensor};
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

/// Input channels of a U-Net that segments one view (RGB).
pub const UNET_MONO_CHANNELS: usize = 3;

/// Input channels of the stereo U-Net: the rectified left view's RGB, then the right view's.
pub const UNET_STEREO_CHANNELS: usize = 6;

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
    /// `models/unet/model.onnx`), an unreadable file, a network without 3 or 6 input channels
    /// or without 2 output channels, an unavailable backend.
    pub fn new(model: &ImageModel, backend: Backend) -> Result<Self> {
        let spec = NetSpec {
            what: "segmentation U-Net",
            shipped: "unet",
            embedded: embedded_unet(),
            in_channels: &[UNET_MONO_CHANNELS, UNET_STEREO_CHANNELS],
            in_meaning: "3 channels (one view's RGB / 255 - 0.5) or 6 (the rectified left view's \
                         RGB / 255 - 0.5, then the right view's: the stereo U-Net)",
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

    /// Whether the network takes the rectified pair (6 input channels) rather than one view.
    pub fn is_stereo(&self) -> bool {
        self.net.input_channels() == UNET_STEREO_CHANNELS
    }

    /// P(target) of every pixel of `image` (its size), in `[0, 1]`; a stereo model is an error
    /// (it needs both views: [`Self::pair_probabilities`]).
    pub fn probabilities(&self, image: &RgbImage) -> Result<Vec<f32>> {
        if self.is_stereo() {
            return Err(self.needs_pair());
        }
        self.run_views(&[image])
    }

    /// P(target) of every pixel of the rectified left and right views (their size): with a
    /// stereo model from the pair (left) and the mirrored pair (right, see the module
    /// documentation), with a one-view model from each view alone. A stereo model needs views
    /// of one size.
    pub fn pair_probabilities(
        &self,
        left: &RgbImage,
        right: &RgbImage,
    ) -> Result<(Vec<f32>, Vec<f32>)> {
        let stereo = self.is_stereo();
        if stereo && left.dimensions() != right.dimensions() {
            return Err(CoreError::Mismatch(format!(
                "rectified views of {}x{} and {}x{} pixels; the stereo U-Net segments a rectified pair of one size",
                left.width(),
                left.height(),
                right.width(),
                right.height()
            ))
            .into());
        }
        let (pl, pr) = if stereo {
            uw_core::par::join(
                || self.run_views(&[left, right]),
                || {
                    let (fr, fl) = (
                        image::imageops::flip_horizontal(right),
                        image::imageops::flip_horizontal(left),
                    );
                    let mut p = self.run_views(&[&fr, &fl])?;
                    for row in p.chunks_mut(right.width() as usize) {
                        row.reverse();
                    }
                    Ok(p)
                },
            )
        } else {
            uw_core::par::join(|| self.run_views(&[left]), || self.run_views(&[right]))
        };
        Ok((pl?, pr?))
    }

    fn needs_pair(&self) -> Error {
        CoreError::invalid(
            "model",
            format!(
                "{}: a stereo U-Net (6 input channels) segments a rectified pair, not one view; \
                 segment both views together (the pipeline's segment stage) or give a 3-channel model",
                self.net.label()
            ),
        )
        .into()
    }

    /// Runs the network on `views` (one size) stacked as channels; P(target) at their size.
    fn run_views(&self, views: &[&RgbImage]) -> Result<Vec<f32>> {
        let (w, h) = views[0].dimensions();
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
        let work: Vec<std::borrow::Cow<'_, RgbImage>> = views
            .iter()
            .map(|&image| {
                if (ww, wh) == (w, h) {
                    std::borrow::Cow::Borrowed(image)
                } else {
                    std::borrow::Cow::Owned(image::imageops::resize(
                        image,
                        ww,
                        wh,
                        image::imageops::FilterType::Triangle,
                    ))
                }
            })
            .collect();
        let refs: Vec<&RgbImage> = work.iter().map(|c| c.as_ref()).collect();
        let [fy, fx] = self.net.factor();
        let (pw, ph) = (round_up(ww as usize, fx), round_up(wh as usize, fy));
        let out = self.net.run(&views_tensor(&refs, 0, 0, pw, ph))?;
        let p = target_probability(&out, ww as usize, wh as usize);
        Ok(if (ww, wh) == (w, h) {
            p
        } else {
            resize_bilinear(&p, ww as usize, wh as usize, w as usize, h as usize)
        })
    }

    /// The 255/0 mask of probabilities `p` of a `w x h` view: threshold and small parts.
    fn threshold(&self, p: &[f32], w: u32, h: u32) -> GrayImage {
        let mut m = GrayImage::from_fn(w, h, |x, y| {
            Luma([if p[(y * w + x) as usize] > 0.5 { 255 } else { 0 }])
        });
        if self.min_component_fraction > 0.0 {
            drop_small_components(&mut m, self.min_component_fraction);
        }
        m
    }

    /// The 255/0 mask of one view (see the module documentation); a stereo model is an error.
    pub fn mask(&self, image: &RgbImage) -> Result<GrayImage> {
        let p = self.probabilities(image)?;
        let (w, h) = image.dimensions();
        Ok(self.threshold(&p, w, h))
    }
}

impl Segmenter for UnetSegmenter {
    fn name(&self) -> &str {
        "unet"
    }

    fn segment(&self, left: &RgbImage, right: &RgbImage) -> Result<TargetMasks> {
        let (pl, pr) = self.pair_probabilities(left, right)?;
        let ((lw, lh), (rw, rh)) = (left.dimensions(), right.dimensions());
        let (l, r) =
            uw_core::par::join(|| self.threshold(&pl, lw, lh), || self.threshold(&pr, rw, rh));
        Ok(TargetMasks { left: Some(l), right: Some(r) })
    }

    fn details(&self) -> serde_json::Value {
        let mut d = self.net.details();
        d["input_channels"] = serde_json::json!(self.net.input_channels());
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
    use crate::image_net::test_nets::{pooled_identity, pooled_identity_in};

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

    /// The head's weight from input channel `i` to logit `o` (0 background, 1 target): ±4 on
    /// the first view's red (channel 0), ∓4 on the second view's (channel 3).
    fn red_difference_logit(o: usize, i: usize) -> f32 {
        let s = if o == 1 { 4.0 } else { -4.0 };
        match i {
            0 => s,
            3 => -s,
            _ => 0.0,
        }
    }

    /// A stereo-form network (6 inputs): target = red in this view and not red at the same
    /// pixel of the other view (P = softmax of logits ±4·(R₀ − R₁)).
    fn red_here_not_there(pools: usize) -> uw_gpu::Network {
        pooled_identity_in(6, pools, 2, red_difference_logit, vec![0.0, 0.0])
    }

    /// Left: red over x 40..200; right: red over x 10..150 (a shift of 30 px, as a disparity).
    fn pair(w: u32, h: u32) -> (RgbImage, RgbImage) {
        let red = |x0: u32, x1: u32| {
            RgbImage::from_fn(w, h, move |x, y| {
                image::Rgb([
                    if (x0..x1).contains(&x) && (30..150).contains(&y) { 255 } else { 0 },
                    90,
                    30,
                ])
            })
        };
        (red(40, 200), red(10, 150))
    }

    /// A stereo network that looks sideways: target = red at this pixel of the first view and
    /// not red one pixel to the LEFT (x − 1) in the second view (a 3x3 convolution reads the
    /// second view's red at x − 1, then logits ±4·(R₀ − R₁(x − 1))).
    fn red_here_not_left_of_there() -> uw_gpu::Network {
        use uw_gpu::{Conv2d, Layer, Node};
        let shift = Layer::Conv(Conv2d::same(
            Tensor::from_fn([6, 6, 3, 3], |o, i, ky, kx| {
                let tap = if o == 3 { (ky, kx) == (1, 0) } else { (ky, kx) == (1, 1) };
                (o == i && tap) as u8 as f32
            }),
            vec![0.0; 6],
            1,
            false,
        ));
        let head = Layer::Conv(Conv2d::same(
            Tensor::from_fn([2, 6, 1, 1], |o, i, _, _| red_difference_logit(o, i)),
            vec![0.0, 0.0],
            1,
            false,
        ));
        uw_gpu::Network {
            name: "red-here-not-left-of-there".into(),
            input_channels: 6,
            nodes: vec![
                Node { layer: shift, inputs: vec![0] },
                Node { layer: head, inputs: vec![1] },
            ],
            output: 2,
            onnx: None,
        }
    }

    /// The stereo U-Net sees both views, the left one first: the left mask is red in the left
    /// view and not red at x − 1 in the right one; the right mask comes from the mirrored,
    /// swapped pair and is flipped back, so "x − 1 in the mirror" is x + 1: red in the right view
    /// and not red at x + 1 in the left one (without the mirroring it would be x − 1: two
    /// columns differ). Exact at the native size. The pixelwise variant (red here, not red at
    /// the same pixel there) with 3 poolings does the same on an odd size (edge padding to 8).
    /// A one-view call is refused with an error naming the fix; views of two sizes are refused.
    #[test]
    fn the_stereo_unet_takes_the_pair_and_mirrors_it_for_the_right_view() {
        let (w, h) = (251, 181);
        let (l, r) = pair(w, h);
        let red = |img: &RgbImage, x: i64, y: u32| {
            (0..w as i64).contains(&x) && img.get_pixel(x as u32, y).0[0] == 255
        };
        let want = |a: &RgbImage, b: &RgbImage, dx: i64| {
            GrayImage::from_fn(w, h, |x, y| {
                let here = red(a, x as i64, y) && !red(b, x as i64 + dx, y);
                Luma([if here { 255 } else { 0 }])
            })
        };
        let mut seg = UnetSegmenter::new(
            &ImageModel::Network(Box::new(red_here_not_left_of_there())),
            Backend::Cpu,
        )
        .unwrap();
        assert!(seg.is_stereo() && seg.net().factor() == [1, 1]);
        seg.working_width = None;
        let m = seg.segment(&l, &r).unwrap();
        assert_eq!(m.left.unwrap(), want(&l, &r, -1));
        let right = m.right.unwrap();
        assert_eq!(right, want(&r, &l, 1));
        assert_ne!(right, want(&r, &l, -1), "the test must tell mirrored from not");

        let mut seg =
            UnetSegmenter::new(&ImageModel::Network(Box::new(red_here_not_there(3))), Backend::Cpu)
                .unwrap();
        assert!(seg.is_stereo() && seg.net().factor() == [8, 8]);
        seg.working_width = None;
        let m = seg.segment(&l, &r).unwrap();
        assert_eq!(m.left.unwrap(), want(&l, &r, 0));
        assert_eq!(m.right.unwrap(), want(&r, &l, 0));
        let e = seg.mask(&l).unwrap_err().to_string();
        assert!(e.contains("stereo U-Net") && e.contains("3-channel"), "{e}");
        let small = RgbImage::new(w - 1, h);
        assert!(seg.segment(&l, &small).unwrap_err().to_string().contains("one size"));
    }

    /// The form is read from the ONNX file's declared input shape: a 3-channel and a 6-channel
    /// model written as ONNX load as the one-view and the stereo U-Net and give on ONNX Runtime
    /// (when it loads) the masks the CPU reference gives (the masks of the in-memory networks,
    /// exactly at the native size); a 4-channel model is an error naming the count and the two
    /// accepted forms.
    #[test]
    fn onnx_input_shape_decides_mono_or_stereo_on_every_backend() {
        let dir = std::env::temp_dir().join(format!("uw-seg-onnx-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let write = |name: &str, net: &uw_gpu::Network| {
            let p = dir.join(name);
            std::fs::write(&p, net.to_onnx().encode()).unwrap();
            p
        };
        let mono = pooled_identity(
            2,
            2,
            |o, i| if i == 0 { if o == 1 { 1.0 } else { -1.0 } } else { 0.0 },
            vec![0.5, 0.5],
        );
        let stereo = red_here_not_there(2);
        let (pm, ps) = (write("mono.onnx", &mono), write("stereo.onnx", &stereo));
        let (l, r) = pair(99, 170);
        let expect = |net: &uw_gpu::Network| {
            let mut s =
                UnetSegmenter::new(&ImageModel::Network(Box::new(net.clone())), Backend::Cpu)
                    .unwrap();
            s.working_width = None;
            s.segment(&l, &r).unwrap()
        };
        let (want_m, want_s) = (expect(&mono), expect(&stereo));
        assert_ne!(want_m, want_s, "the two forms must differ on this pair");
        let mut backends = vec![Backend::Cpu];
        #[cfg(feature = "ort")]
        if uw_gpu::ort::available() {
            backends.push(Backend::Ort);
        } else {
            eprintln!("ONNX Runtime does not load here (VIRTUAL_ENV / ORT_DYLIB_PATH): CPU only");
        }
        for b in backends {
            for (path, stereo, want) in [(&pm, false, &want_m), (&ps, true, &want_s)] {
                let mut seg = UnetSegmenter::new(&ImageModel::File(path.clone()), b).unwrap();
                assert_eq!(seg.net().backend(), b);
                assert_eq!(seg.is_stereo(), stereo, "{}", path.display());
                seg.working_width = None;
                assert_eq!(&seg.segment(&l, &r).unwrap(), want, "{} on {b}", path.display());
            }
        }
        let four = pooled_identity_in(4, 1, 2, |o, i| (o == i) as u8 as f32, vec![0.0; 2]);
        let p4 = write("four.onnx", &four);
        let e = UnetSegmenter::new(&ImageModel::File(p4), Backend::Cpu).unwrap_err().to_string();
        assert!(e.contains("takes 4 input channels") && e.contains("or 6"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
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

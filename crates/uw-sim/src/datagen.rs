//! Training data from the simulator: seed splits, stereo sets with MC-CNN patch triplets,
//! and image samples for segmentation and texture restoration.
//!
//! # Seed splits
//!
//! Every render is defined by its seed (and the [`RandomSceneConfig`]); the seed ranges of the
//! splits are disjoint, and the generators refuse a seed outside the split they are asked for:
//!
//! | split | seeds | used by |
//! |---|---|---|
//! | `test` | 0 - 99 | unit tests, tuning |
//! | `demo` | 100 - 9 999 | the demo, examples |
//! | `evaluation` | 10 000 - 999 999 | the suite (10 000 +), evaluation of trained networks |
//! | `train` | 1 000 000 - 1 999 999 | training |
//! | `validation` | 2 000 000 - 2 999 999 | validation during training, model selection |
//!
//! # Stereo
//!
//! A [`StereoSet`] renders random scenes ([`crate::random`]) once and keeps their rectified pairs
//! (grey, see [`Normalize`]), the ground-truth disparity and vertical offset, the target mask and
//! the non-occlusion mask. [`StereoSet::sample_triplets`] draws MC-CNN training triplets as
//! Zbontar & LeCun (JMLR 2016) do: a reference patch centred on a left pixel `p = (x, y)` with
//! known disparity `d` (and visible in the right view), a positive patch centred on the right
//! image at `(x − d + o_pos, y + v)` with `|o_pos| ≤ pos_max`, and a negative at
//! `(x − d + o_neg, y + v)` with `neg_low ≤ |o_neg| ≤ neg_high` on either side (`v`, the residual
//! vertical offset of the true correspondence, only with `vertical_offset`). A patch of size `P`
//! covers the offsets `−⌊(P−1)/2⌋ ..= ⌊P/2⌋` around its centre (for `P = 18`, `p − 8 ..= p + 9`,
//! as the multi-scale network in `python/uwcore/nets.py` expects). Positions are rounded to the
//! pixel unless `subpixel` (then bilinear). Optional augmentation ([`Augment`]) warps each patch by
//! a random rotation, scale, horizontal scale and shear, and changes brightness and contrast, with
//! a common part and a smaller extra part for the right patches, as MC-CNN's training does.
//! Triplet `i` of a batch with seed `s` depends only on `(s, i)`: batches are the same whatever
//! the number of threads.
//!
//! # Images
//!
//! [`render_images`] renders the left view of random scenes for segmentation (image + target
//! mask) and restoration (the degraded image, its clean texture: no pattern, no bubbles, same
//! geometry, light and noise; optionally the image with the pattern but without bubbles; the
//! bubble coverage for inpainting baselines), in the raw or the rectified frame.

use crate::random::{RandomSceneConfig, random_scene};
use crate::scene::{SceneRender, SceneSpec, render_scene};
use image::RgbImage;
use serde::{Deserialize, Serialize};
use uw_core::error::{Error, Result};
use uw_core::rig::Rig;
use uw_core::rng::Rng;

mod cache;
pub use cache::CacheStats;

/// A range of seeds with one purpose (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    /// Unit tests and tuning: 0..100.
    Test,
    /// Demo and examples: 100..10 000.
    Demo,
    /// Evaluation (the suite and trained networks): 10 000..1 000 000.
    Evaluation,
    /// Training: 1 000 000..2 000 000.
    Train,
    /// Validation: 2 000 000..3 000 000.
    Validation,
}

impl Split {
    /// Every split, in seed order.
    pub const ALL: [Split; 5] =
        [Split::Test, Split::Demo, Split::Evaluation, Split::Train, Split::Validation];

    /// Parses `test|demo|evaluation|train|validation` (`eval`, `val` also accepted).
    pub fn parse(s: &str) -> Result<Split> {
        Ok(match s {
            "test" => Split::Test,
            "demo" => Split::Demo,
            "evaluation" | "eval" => Split::Evaluation,
            "train" | "training" => Split::Train,
            "validation" | "val" => Split::Validation,
            _ => {
                return Err(Error::invalid(
                    "split",
                    format!("unknown split {s:?}; use train, validation, evaluation, test or demo"),
                ));
            }
        })
    }

    /// The name [`Split::parse`] accepts.
    pub fn name(self) -> &'static str {
        match self {
            Split::Test => "test",
            Split::Demo => "demo",
            Split::Evaluation => "evaluation",
            Split::Train => "train",
            Split::Validation => "validation",
        }
    }

    /// The seeds of the split.
    pub fn seeds(self) -> std::ops::Range<u64> {
        match self {
            Split::Test => 0..100,
            Split::Demo => 100..10_000,
            Split::Evaluation => 10_000..1_000_000,
            Split::Train => 1_000_000..2_000_000,
            Split::Validation => 2_000_000..3_000_000,
        }
    }

    /// The split a seed belongs to, if any.
    pub fn of(seed: u64) -> Option<Split> {
        Split::ALL.into_iter().find(|s| s.seeds().contains(&seed))
    }

    /// Errors unless `seed` is in this split; the message names both splits and the range.
    pub fn check(self, seed: u64) -> Result<()> {
        if self.seeds().contains(&seed) {
            return Ok(());
        }
        let r = self.seeds();
        let other =
            Split::of(seed).map_or("no split".to_string(), |s| format!("the {} split", s.name()));
        Err(Error::invalid(
            "seed",
            format!(
                "seed {seed} belongs to {other}, not to the {} split (seeds {}..{}); splits stay disjoint",
                self.name(),
                r.start,
                r.end
            ),
        ))
    }

    /// The `index`-th seed of the split.
    pub fn seed(self, index: u64) -> Result<u64> {
        let r = self.seeds();
        let s = r.start.checked_add(index).filter(|s| r.contains(s));
        s.ok_or_else(|| {
            Error::invalid(
                "index",
                format!("{index} is beyond the {} split's {} seeds", self.name(), r.end - r.start),
            )
        })
    }
}

/// The random scene of a seed of a split, rendered (rectified) with the rig.
pub fn render_random(
    rig: &Rig,
    split: Split,
    seed: u64,
    cfg: &RandomSceneConfig,
) -> Result<(SceneSpec, SceneRender)> {
    split.check(seed)?;
    let baseline =
        rig.physical.as_ref().map_or(0.1, |p| p.left_from_right.translation.vector.norm());
    let spec = random_scene(seed, cfg, baseline)?;
    let r = render_scene(rig, &spec)?;
    Ok((spec, r))
}

/// Renders many seeds in parallel (each render is itself parallel over rows).
fn render_many(
    rig: &Rig,
    split: Split,
    seeds: &[u64],
    cfg: &RandomSceneConfig,
    tweak: impl Fn(&mut SceneSpec) + Sync,
) -> Result<Vec<(SceneSpec, SceneRender)>> {
    cfg.validate()?;
    if seeds.is_empty() {
        return Err(Error::invalid("seeds", "no seeds given"));
    }
    if seeds.len() > 1_000_000 {
        return Err(Error::invalid(
            "seeds",
            format!("{} seeds in one call; at most 1000000", seeds.len()),
        ));
    }
    for &s in seeds {
        split.check(s)?;
    }
    let baseline =
        rig.physical.as_ref().map_or(0.1, |p| p.left_from_right.translation.vector.norm());
    let out = uw_core::par::par_map(seeds, |&seed| -> Result<(SceneSpec, SceneRender)> {
        let mut spec = random_scene(seed, cfg, baseline)?;
        tweak(&mut spec);
        let r = render_scene(rig, &spec)
            .map_err(|e| Error::invalid("seed", format!("rendering seed {seed}: {e}")))?;
        Ok((spec, r))
    });
    out.into_iter().collect()
}

/// How grey images are scaled for the networks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Normalize {
    /// `value / 255` (0..1).
    Unit,
    /// Zero mean and unit standard deviation over each image (MC-CNN).
    Image,
}

impl Normalize {
    /// Parses `unit|image`.
    pub fn parse(s: &str) -> Result<Normalize> {
        match s {
            "unit" => Ok(Normalize::Unit),
            "image" => Ok(Normalize::Image),
            _ => Err(Error::invalid(
                "normalize",
                format!(
                    "unknown normalisation {s:?}; use image (zero mean, unit variance) or unit (0..1)"
                ),
            )),
        }
    }

    /// The grey image (ITU-R BT.709 luma, as `image`'s `to_luma8`, which the pipeline uses)
    /// scaled.
    pub fn grey(self, rgb: &RgbImage) -> Vec<f32> {
        let g = image::imageops::grayscale(rgb);
        match self {
            Normalize::Unit => g.as_raw().iter().map(|&x| x as f32 / 255.0).collect(),
            // The same map as inference ([`uw_core::stereo::Standardiser`]).
            Normalize::Image => uw_core::stereo::Standardiser::of(&g).apply_all(g.as_raw()),
        }
    }
}

/// One rendered stereo scene in the rectified frame.
#[derive(Debug, Clone)]
pub struct StereoScene {
    /// The scene's seed.
    pub seed: u64,
    /// The scene (to re-render it or write its `scene.json`).
    pub spec: SceneSpec,
    /// Rectified width and height.
    pub width: usize,
    /// Rectified height.
    pub height: usize,
    /// Rectified RGB pair.
    pub left_rgb: RgbImage,
    /// Right rectified RGB.
    pub right_rgb: RgbImage,
    /// Normalised grey left, row-major.
    pub left: Vec<f32>,
    /// Normalised grey right.
    pub right: Vec<f32>,
    /// Disparity `x − x'` (`inf` without truth).
    pub disparity: Vec<f32>,
    /// Vertical offset `y' − y` of the true correspondence.
    pub vertical_offset: Vec<f32>,
    /// 255 on the target.
    pub mask: Vec<u8>,
    /// 255 where the left pixel's surface point is visible in the right view.
    pub nonocc: Vec<u8>,
    /// Bubble coverage of the rectified left view, 0..255 (the share of the pixel's samples
    /// that see a bubble instead of the scene behind it).
    pub bubble_alpha: Vec<u8>,
}

/// Augmentation of a triplet's patches (see the module documentation). Angles in degrees;
/// `scale`, `hscale` are ranges of factors; `hshear` a ± range; brightness a ± range added to
/// the normalised values; contrast `c` multiplies them by a factor within `1/c..c`. The `d_`
/// fields are the extra variation of the right patches.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Augment {
    /// ± rotation, degrees.
    pub rotate_deg: f64,
    /// Range of the uniform scale.
    pub scale: (f64, f64),
    /// Range of the extra horizontal scale.
    pub hscale: (f64, f64),
    /// ± horizontal shear.
    pub hshear: f64,
    /// ± brightness.
    pub brightness: f64,
    /// Contrast factor range `1/c..c` (`c ≥ 1`).
    pub contrast: f64,
    /// Extra ± rotation of the right patches.
    pub d_rotate_deg: f64,
    /// Extra scale range of the right patches: `1/f..f`... as a factor `≥ 1`.
    pub d_scale: f64,
    /// Extra horizontal scale of the right patches, factor `≥ 1`.
    pub d_hscale: f64,
    /// Extra ± shear of the right patches.
    pub d_hshear: f64,
    /// Extra ± vertical shift of the right patches, pixels.
    pub d_vtrans: f64,
    /// Extra ± brightness of the right patches.
    pub d_brightness: f64,
    /// Extra contrast factor of the right patches, `≥ 1`.
    pub d_contrast: f64,
}

impl Augment {
    /// The values of MC-CNN-fast's Middlebury training (Zbontar & LeCun 2016, table 8):
    /// rotate 28°, scale 0.8..1, hscale 0.8..1, hshear 0.1, brightness 1.3, contrast 1.1,
    /// d_rotate 3°, d_hscale 0.9 (here 1.1), d_hshear 0.3, d_vtrans 1 px, d_brightness 0.7,
    /// d_contrast 1.1. Brightness is in units of the normalised image (standard deviations).
    pub fn mc_cnn_middlebury() -> Self {
        Augment {
            rotate_deg: 28.0,
            scale: (0.8, 1.0),
            hscale: (0.8, 1.0),
            hshear: 0.1,
            brightness: 1.3,
            contrast: 1.1,
            d_rotate_deg: 3.0,
            d_scale: 1.0,
            d_hscale: 1.1,
            d_hshear: 0.3,
            d_vtrans: 1.0,
            d_brightness: 0.7,
            d_contrast: 1.1,
        }
    }

    /// Checks the fields; errors name them.
    pub fn validate(&self) -> Result<()> {
        let fields = [
            ("augment.rotate_deg", self.rotate_deg),
            ("augment.hshear", self.hshear),
            ("augment.brightness", self.brightness),
            ("augment.d_rotate_deg", self.d_rotate_deg),
            ("augment.d_hshear", self.d_hshear),
            ("augment.d_vtrans", self.d_vtrans),
            ("augment.d_brightness", self.d_brightness),
        ];
        for (name, v) in fields {
            if !(v.is_finite() && (0.0..=180.0).contains(&v)) {
                return Err(Error::invalid(name, format!("must be within 0..180, got {v}")));
            }
        }
        for (name, v) in [
            ("augment.contrast", self.contrast),
            ("augment.d_scale", self.d_scale),
            ("augment.d_hscale", self.d_hscale),
            ("augment.d_contrast", self.d_contrast),
        ] {
            if !(v.is_finite() && (1.0..=4.0).contains(&v)) {
                return Err(Error::invalid(name, format!("a factor within 1..4, got {v}")));
            }
        }
        for (name, (lo, hi)) in [("augment.scale", self.scale), ("augment.hscale", self.hscale)] {
            if !(lo.is_finite() && hi.is_finite() && 0.1 <= lo && lo <= hi && hi <= 4.0) {
                return Err(Error::invalid(
                    name,
                    format!("({lo}, {hi}) must be an ordered range within 0.1..4"),
                ));
            }
        }
        Ok(())
    }
}

/// How [`StereoSet::sample_triplets`] draws triplets (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TripletOptions {
    /// Patch side, pixels (e.g. 9 or 11 for MC-CNN-fast, 18 for the multi-scale network).
    pub patch_size: usize,
    /// Smallest |offset| of a negative from the true match, pixels.
    pub neg_low: f64,
    /// Largest |offset| of a negative, pixels.
    pub neg_high: f64,
    /// Largest |offset| of a positive, pixels.
    pub pos_max: f64,
    /// Bilinear sampling at the exact positions instead of rounding to the pixel.
    pub subpixel: bool,
    /// Follow the true vertical offset of the correspondence (refraction leaves up to ~2 px).
    pub vertical_offset: bool,
    /// Centres only on the target mask.
    pub target_only: bool,
    /// Patch augmentation.
    pub augment: Option<Augment>,
    /// Negatives per triplet, `k >= 1`: the first as with `k = 1`, the others at further random
    /// offsets of the same range under the same right-view warp (hard-negative mining scores
    /// them with the network and keeps the most confusable one).
    #[serde(default = "one")]
    pub negatives: usize,
}

fn one() -> usize {
    1
}

impl Default for TripletOptions {
    /// 11x11 patches, negatives 1.5..6 px and positives within 0.5 px (Zbontar & LeCun's
    /// Middlebury settings), rounded positions, vertical offset followed, whole image, no
    /// augmentation.
    fn default() -> Self {
        TripletOptions {
            patch_size: 11,
            neg_low: 1.5,
            neg_high: 6.0,
            pos_max: 0.5,
            subpixel: false,
            vertical_offset: true,
            target_only: false,
            augment: None,
            negatives: 1,
        }
    }
}

impl TripletOptions {
    /// Checks the fields; errors name them.
    pub fn validate(&self) -> Result<()> {
        if !(1..=129).contains(&self.patch_size) {
            return Err(Error::invalid(
                "patch_size",
                format!("must be within 1..=129, got {}", self.patch_size),
            ));
        }
        if !(self.neg_low.is_finite()
            && self.neg_high.is_finite()
            && 0.0 < self.neg_low
            && self.neg_low <= self.neg_high
            && self.neg_high <= 256.0)
        {
            return Err(Error::invalid(
                "neg_low/neg_high",
                format!(
                    "need 0 < neg_low <= neg_high <= 256, got {} and {}",
                    self.neg_low, self.neg_high
                ),
            ));
        }
        if !(self.pos_max.is_finite() && 0.0 <= self.pos_max && self.pos_max < self.neg_low) {
            return Err(Error::invalid(
                "pos_max",
                format!("need 0 <= pos_max < neg_low ({}), got {}", self.neg_low, self.pos_max),
            ));
        }
        if !(1..=64).contains(&self.negatives) {
            return Err(Error::invalid(
                "negatives",
                format!("must be within 1..=64 per triplet, got {}", self.negatives),
            ));
        }
        if let Some(a) = &self.augment {
            a.validate()?;
        }
        Ok(())
    }
}

/// A batch of triplets: `B` patches of `P × P` each, row-major, `(B, P, P)`.
#[derive(Debug, Clone, Default)]
pub struct TripletBatch {
    /// `P`.
    pub patch_size: usize,
    /// Reference patches (left image).
    pub left: Vec<f32>,
    /// Positive patches (right image at the true match).
    pub positive: Vec<f32>,
    /// Negative patches (right image, offset along the epipolar line): `(B, k, P, P)` with `k`
    /// = [`TripletOptions::negatives`], triplet-major.
    pub negative: Vec<f32>,
    /// True disparity at each reference centre.
    pub disparity: Vec<f32>,
    /// Offset of each positive from the true match, pixels.
    pub pos_offset: Vec<f32>,
    /// Offset of each negative from the true match, pixels (signed), `(B, k)` triplet-major.
    pub neg_offset: Vec<f32>,
    /// Index of each triplet's scene in the set.
    pub scene: Vec<u32>,
    /// Reference centre column.
    pub x: Vec<u32>,
    /// Reference centre row.
    pub y: Vec<u32>,
}

/// Rendered stereo scenes for patch sampling (see the module documentation).
#[derive(Debug, Clone)]
pub struct StereoSet {
    /// The split of every scene's seed.
    pub split: Split,
    /// How the grey images are scaled.
    pub normalize: Normalize,
    /// The scenes.
    pub scenes: Vec<StereoScene>,
}

fn gray_u8(img: &image::GrayImage) -> Vec<u8> {
    img.as_raw().clone()
}

/// Renders `seeds` (rectified) into [`StereoScene`]s, in the order of `seeds`.
fn render_stereo_scenes(
    rig: &Rig,
    split: Split,
    seeds: &[u64],
    cfg: &RandomSceneConfig,
    normalize: Normalize,
) -> Result<Vec<StereoScene>> {
    let renders = render_many(rig, split, seeds, cfg, |s| s.rectify = true)?;
    Ok(renders
        .into_iter()
        .map(|(spec, r)| {
            let (l, rr) = r.rectified.expect("rendered with rectify");
            let disp = r.disparity.expect("rendered with rectify");
            let (w, h) = disp.dimensions();
            StereoScene {
                seed: spec.seed,
                width: w as usize,
                height: h as usize,
                left: normalize.grey(&l),
                right: normalize.grey(&rr),
                left_rgb: l,
                right_rgb: rr,
                disparity: disp.into_raw(),
                vertical_offset: r.vertical_offset.expect("rendered with rectify").into_raw(),
                mask: gray_u8(r.mask_rect.as_ref().expect("rendered with rectify")),
                nonocc: gray_u8(r.nonocc_rect.as_ref().expect("rendered with rectify")),
                bubble_alpha: gray_u8(r.bubble_alpha_rect.as_ref().expect("rendered with rectify")),
                spec,
            }
        })
        .collect())
}

impl StereoSet {
    /// Renders the random scenes of `seeds` (all in `split`) with `cfg`.
    pub fn render(
        rig: &Rig,
        split: Split,
        seeds: &[u64],
        cfg: &RandomSceneConfig,
        normalize: Normalize,
    ) -> Result<StereoSet> {
        let scenes = render_stereo_scenes(rig, split, seeds, cfg, normalize)?;
        Ok(StereoSet { split, normalize, scenes })
    }

    /// Draws `batch` triplets deterministically for `seed` (see the module documentation).
    pub fn sample_triplets(
        &self,
        opts: &TripletOptions,
        batch: usize,
        seed: u64,
    ) -> Result<TripletBatch> {
        opts.validate()?;
        if !(1..=1_000_000).contains(&batch) {
            return Err(Error::invalid(
                "batch_size",
                format!("must be within 1..=1000000, got {batch}"),
            ));
        }
        if self.scenes.is_empty() {
            return Err(Error::invalid("scenes", "the set has no scenes"));
        }
        let p = opts.patch_size;
        let n = p * p;
        let idx: Vec<usize> = (0..batch).collect();
        let samples = uw_core::par::par_map(&idx, |&i| self.one_triplet(opts, seed, i as u64));
        let mut out = TripletBatch { patch_size: p, ..Default::default() };
        out.left.reserve(batch * n);
        out.positive.reserve(batch * n);
        out.negative.reserve(batch * n * opts.negatives.max(1));
        for s in samples {
            let s = s?;
            out.left.extend_from_slice(&s.patches[..n]);
            out.positive.extend_from_slice(&s.patches[n..2 * n]);
            out.negative.extend_from_slice(&s.patches[2 * n..]);
            out.disparity.push(s.disparity);
            out.pos_offset.push(s.pos_offset);
            out.neg_offset.extend_from_slice(&s.neg_offsets);
            out.scene.push(s.scene);
            out.x.push(s.x);
            out.y.push(s.y);
        }
        Ok(out)
    }

    fn one_triplet(&self, o: &TripletOptions, seed: u64, i: u64) -> Result<OneTriplet> {
        let mut rng = Rng::fork(seed ^ 0x7819_1E75, i);
        let p = o.patch_size;
        let lo = ((p - 1) / 2) as f64;
        let hi = (p / 2) as f64;
        // Room needed around a centre: the patch, grown by augmentation.
        let grow = o.augment.map_or(1.0, |a| {
            a.scale.1
                * a.hscale.1
                * a.d_scale
                * a.d_hscale
                * (1.0 + a.hshear + a.d_hshear)
                * std::f64::consts::SQRT_2
        });
        let margin = (hi.max(lo) * grow).ceil() + 2.0 + o.augment.map_or(0.0, |a| a.d_vtrans);
        for _attempt in 0..64 {
            let k = rng.below(self.scenes.len() as u64) as usize;
            let sc = &self.scenes[k];
            let (w, h) = (sc.width as f64, sc.height as f64);
            for _try in 0..64 {
                let x = rng.below(sc.width as u64) as usize;
                let y = rng.below(sc.height as u64) as usize;
                let j = y * sc.width + x;
                let d = sc.disparity[j];
                if !d.is_finite() || sc.nonocc[j] != 255 || (o.target_only && sc.mask[j] != 255) {
                    continue;
                }
                let v = if o.vertical_offset { sc.vertical_offset[j] as f64 } else { 0.0 };
                if !v.is_finite() {
                    continue;
                }
                let (xf, yf) = (x as f64, y as f64);
                let xr = xf - d as f64;
                let inside = |cx: f64, cy: f64| {
                    cx - margin >= 0.0
                        && cx + margin <= w - 1.0
                        && cy - margin >= 0.0
                        && cy + margin <= h - 1.0
                };
                if !inside(xf, yf)
                    || !inside(xr - o.neg_high, yf + v)
                    || !inside(xr + o.neg_high, yf + v)
                {
                    continue;
                }
                let pos = rng.range(-o.pos_max, o.pos_max);
                let neg =
                    rng.range(o.neg_low, o.neg_high) * if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
                let place = |c: f64| if o.subpixel { c } else { c.round() };
                let (py, ny) = (place(yf + v), place(yf + v));
                let (px, nx) = (place(xr + pos), place(xr + neg));
                let n_neg = o.negatives.max(1);
                let mut patches = vec![0f32; (2 + n_neg) * p * p];
                let (pl, rest) = patches.split_at_mut(p * p);
                let (pp, pn) = rest.split_at_mut(p * p);
                // The right view's warp: both right patches (and every extra negative) share it,
                // they differ only in their position along the line.
                let right = match &o.augment {
                    None => {
                        let id = Warp::identity();
                        sample_patch(&sc.left, sc.width, sc.height, xf, yf, &id, pl, p);
                        sample_patch(&sc.right, sc.width, sc.height, px, py, &id, pp, p);
                        sample_patch(
                            &sc.right,
                            sc.width,
                            sc.height,
                            nx,
                            ny,
                            &id,
                            &mut pn[..p * p],
                            p,
                        );
                        id
                    }
                    Some(a) => {
                        let common = Warp::random(&mut rng, a);
                        sample_patch(&sc.left, sc.width, sc.height, xf, yf, &common, pl, p);
                        let right = common.then_right(&mut rng, a);
                        let vy = right.vshift;
                        sample_patch(&sc.right, sc.width, sc.height, px, py + vy, &right, pp, p);
                        sample_patch(
                            &sc.right,
                            sc.width,
                            sc.height,
                            nx,
                            ny + vy,
                            &right,
                            &mut pn[..p * p],
                            p,
                        );
                        right
                    }
                };
                // Extra negatives (hard-negative mining picks among them) are drawn after
                // everything else, so the first triplet of every index is the same whatever `k`.
                let mut neg_offsets = vec![(nx - xr) as f32];
                for j in 1..n_neg {
                    let o_neg = rng.range(o.neg_low, o.neg_high)
                        * if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
                    let nxj = place(xr + o_neg);
                    let out = &mut pn[j * p * p..(j + 1) * p * p];
                    sample_patch(
                        &sc.right,
                        sc.width,
                        sc.height,
                        nxj,
                        ny + right.vshift,
                        &right,
                        out,
                        p,
                    );
                    neg_offsets.push((nxj - xr) as f32);
                }
                return Ok(OneTriplet {
                    patches,
                    disparity: d,
                    pos_offset: (px - xr) as f32,
                    neg_offsets,
                    scene: k as u32,
                    x: x as u32,
                    y: y as u32,
                });
            }
        }
        Err(Error::invalid(
            "scenes",
            format!(
                "no pixel with ground truth and room for {p}x{p} patches and negatives up to {} px in 4096 tries; use larger images, smaller patches or fewer constraints",
                o.neg_high
            ),
        ))
    }
}

struct OneTriplet {
    patches: Vec<f32>,
    disparity: f32,
    pos_offset: f32,
    neg_offsets: Vec<f32>,
    scene: u32,
    x: u32,
    y: u32,
}

/// A patch warp: image offset `A · (u, v)` of patch offset `(u, v)`, then `value · gain + bias`.
#[derive(Debug, Clone, Copy)]
struct Warp {
    a: [[f64; 2]; 2],
    gain: f64,
    bias: f64,
    vshift: f64,
}

impl Warp {
    fn identity() -> Self {
        Warp { a: [[1.0, 0.0], [0.0, 1.0]], gain: 1.0, bias: 0.0, vshift: 0.0 }
    }

    fn is_identity(&self) -> bool {
        self.a == [[1.0, 0.0], [0.0, 1.0]] && self.gain == 1.0 && self.bias == 0.0
    }

    /// `R(θ) · [[s·hs, s·sh], [0, s]]`.
    fn affine(theta: f64, s: f64, hs: f64, sh: f64) -> [[f64; 2]; 2] {
        let (c, si) = (theta.cos(), theta.sin());
        let m = [[s * hs, s * sh], [0.0, s]];
        [
            [c * m[0][0] - si * m[1][0], c * m[0][1] - si * m[1][1]],
            [si * m[0][0] + c * m[1][0], si * m[0][1] + c * m[1][1]],
        ]
    }

    fn random(rng: &mut Rng, a: &Augment) -> Self {
        let theta = rng.range(-a.rotate_deg, a.rotate_deg).to_radians();
        let s = rng.range(a.scale.0, a.scale.1);
        let hs = rng.range(a.hscale.0, a.hscale.1);
        let sh = rng.range(-a.hshear, a.hshear);
        let gain = (rng.range(-1.0, 1.0) * a.contrast.ln()).exp();
        let bias = rng.range(-a.brightness, a.brightness);
        Warp { a: Self::affine(theta, s, hs, sh), gain, bias, vshift: 0.0 }
    }

    /// This warp followed by the right view's extra variation.
    fn then_right(&self, rng: &mut Rng, a: &Augment) -> Self {
        let theta = rng.range(-a.d_rotate_deg, a.d_rotate_deg).to_radians();
        let s = (rng.range(-1.0, 1.0) * a.d_scale.ln()).exp();
        let hs = (rng.range(-1.0, 1.0) * a.d_hscale.ln()).exp();
        let sh = rng.range(-a.d_hshear, a.d_hshear);
        let d = Self::affine(theta, s, hs, sh);
        let m = &self.a;
        let prod = [
            [m[0][0] * d[0][0] + m[0][1] * d[1][0], m[0][0] * d[0][1] + m[0][1] * d[1][1]],
            [m[1][0] * d[0][0] + m[1][1] * d[1][0], m[1][0] * d[0][1] + m[1][1] * d[1][1]],
        ];
        let gain = self.gain * (rng.range(-1.0, 1.0) * a.d_contrast.ln()).exp();
        let bias = self.bias + rng.range(-a.d_brightness, a.d_brightness);
        Warp { a: prod, gain, bias, vshift: rng.range(-a.d_vtrans, a.d_vtrans) }
    }
}

/// Bilinear sample with clamp-to-edge.
#[inline]
fn bilinear(img: &[f32], w: usize, h: usize, x: f64, y: f64) -> f32 {
    let x = x.clamp(0.0, (w - 1) as f64);
    let y = y.clamp(0.0, (h - 1) as f64);
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
    let a = img[y0 * w + x0] * (1.0 - fx) + img[y0 * w + x1] * fx;
    let b = img[y1 * w + x0] * (1.0 - fx) + img[y1 * w + x1] * fx;
    a * (1.0 - fy) + b * fy
}

/// Fills `out` (`p × p`) with the patch centred at `(cx, cy)` under `warp`.
#[allow(clippy::too_many_arguments)]
fn sample_patch(
    img: &[f32],
    w: usize,
    h: usize,
    cx: f64,
    cy: f64,
    warp: &Warp,
    out: &mut [f32],
    p: usize,
) {
    let c0 = ((p - 1) / 2) as f64;
    let integral = cx.fract() == 0.0 && cy.fract() == 0.0 && warp.is_identity();
    for i in 0..p {
        let v = i as f64 - c0;
        for j in 0..p {
            let u = j as f64 - c0;
            out[i * p + j] = if integral {
                let (x, y) = ((cx + u) as usize, (cy + v) as usize);
                img[y.min(h - 1) * w + x.min(w - 1)]
            } else {
                let a = &warp.a;
                let x = cx + a[0][0] * u + a[0][1] * v;
                let y = cy + a[1][0] * u + a[1][1] * v;
                (bilinear(img, w, h, x, y) as f64 * warp.gain + warp.bias) as f32
            };
        }
    }
}

/// Which frame [`render_images`] returns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Frame {
    /// The raw left image, as the camera sees it.
    Raw,
    /// The rectified left image (what the pipeline's stages see).
    Rectified,
}

impl Frame {
    /// Parses `raw|rectified`.
    pub fn parse(s: &str) -> Result<Frame> {
        match s {
            "raw" => Ok(Frame::Raw),
            "rectified" | "rect" => Ok(Frame::Rectified),
            _ => Err(Error::invalid("frame", format!("unknown frame {s:?}; use rectified or raw"))),
        }
    }
}

/// The left view of one random scene (see the module documentation).
#[derive(Debug, Clone)]
pub struct ImageSample {
    /// The scene's seed.
    pub seed: u64,
    /// The scene.
    pub spec: SceneSpec,
    /// The degraded image (pattern, bubbles, water, sensor).
    pub image: RgbImage,
    /// The degraded right view in the same frame (the second view of the stereo cue).
    pub right: RgbImage,
    /// The clean texture: no pattern, no bubbles; same geometry, light and noise.
    pub clean: RgbImage,
    /// The image with the pattern but without bubbles (with `without_bubbles`).
    pub no_bubbles: Option<RgbImage>,
    /// 255 on the target.
    pub mask: Vec<u8>,
    /// Bubble coverage 0..255 (fraction of the pixel's samples that see a bubble).
    pub bubble_alpha: Vec<u8>,
}

/// Renders the left views of the random scenes of `seeds` (all in `split`).
pub fn render_images(
    rig: &Rig,
    split: Split,
    seeds: &[u64],
    cfg: &RandomSceneConfig,
    frame: Frame,
    without_bubbles: bool,
) -> Result<Vec<ImageSample>> {
    let renders = render_many(rig, split, seeds, cfg, |s| {
        s.rectify = frame == Frame::Rectified;
        s.also_without_bubbles = without_bubbles;
    })?;
    renders
        .into_iter()
        .map(|(spec, r)| {
            let s = match frame {
                Frame::Raw => ImageSample {
                    seed: spec.seed,
                    image: r.left,
                    right: r.right,
                    clean: r.clean_left,
                    no_bubbles: r.no_bubbles.map(|p| p.0),
                    mask: gray_u8(&r.mask),
                    bubble_alpha: gray_u8(&r.bubble_alpha),
                    spec,
                },
                Frame::Rectified => {
                    let rect = r.rectifier.as_ref().expect("rendered with rectify");
                    let no_bubbles = match &r.no_bubbles {
                        Some((l, _)) => Some(rect.rectify(
                            uw_core::rectify::Side::Left,
                            l,
                            "no-bubble image",
                        )?),
                        None => None,
                    };
                    let (image, right) = r.rectified.expect("rendered with rectify");
                    ImageSample {
                        seed: spec.seed,
                        image,
                        right,
                        clean: r.clean_rectified.expect("rendered with rectify").0,
                        no_bubbles,
                        mask: gray_u8(r.mask_rect.as_ref().expect("rendered with rectify")),
                        bubble_alpha: gray_u8(
                            r.bubble_alpha_rect.as_ref().expect("rendered with rectify"),
                        ),
                        spec,
                    }
                }
            };
            Ok(s)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splits_are_disjoint_and_refuse_foreign_seeds() {
        // Property: the five ranges do not overlap, cover 0..3 000 000 without gaps, and every
        // split refuses a seed of another split with a message naming both.
        let mut all: Vec<_> = Split::ALL.iter().map(|s| s.seeds()).collect();
        all.sort_by_key(|r| r.start);
        assert_eq!(all[0].start, 0);
        for w in all.windows(2) {
            assert_eq!(w[0].end, w[1].start);
        }
        assert!(Split::Train.check(1_000_000).is_ok() && Split::Train.check(1_999_999).is_ok());
        let e = Split::Train.check(2_000_000).unwrap_err().to_string();
        assert!(e.contains("validation") && e.contains("train"), "{e}");
        let e = Split::Validation.check(10_007).unwrap_err().to_string();
        assert!(e.contains("evaluation"), "{e}");
        assert!(Split::Evaluation.check(7).is_err());
        assert_eq!(Split::Train.seed(5).unwrap(), 1_000_005);
        assert!(Split::Test.seed(100).is_err());
        assert_eq!(Split::parse("val").unwrap(), Split::Validation);
        assert!(Split::parse("holdout").unwrap_err().to_string().contains("train, validation"));
    }

    #[test]
    fn extra_negatives_keep_the_first_triplet_and_their_range() {
        // Properties: with k = 3 negatives per triplet the reference, the positive and the first
        // negative (and the scene index, which names one of the set's 2 scenes) are
        // bit-identical to a k = 1 batch of the same seed (augmented or not); every
        // negative lies neg_low..neg_high px from the true match (rounded to the pixel), and
        // the extra negatives differ from the first somewhere in the batch.
        let rig = uw_core::presets::builtin_rig("housing").unwrap();
        let cfg =
            RandomSceneConfig { size: (96, 72), supersample: 1, ..RandomSceneConfig::default() };
        let set = StereoSet::render(&rig, Split::Test, &[3, 4], &cfg, Normalize::Image).unwrap();
        for augment in [None, Some(Augment::mc_cnn_middlebury())] {
            let base =
                TripletOptions { patch_size: 9, neg_high: 4.0, augment, ..Default::default() };
            let one = set.sample_triplets(&base, 16, 5).unwrap();
            let three =
                set.sample_triplets(&TripletOptions { negatives: 3, ..base }, 16, 5).unwrap();
            let n = 81;
            assert_eq!(one.left, three.left);
            assert_eq!(one.positive, three.positive);
            assert_eq!(one.scene, three.scene);
            assert!(three.scene.iter().all(|&s| s < 2) && three.scene.contains(&0));
            assert_eq!(three.negative.len(), 16 * 3 * n);
            assert_eq!(three.neg_offset.len(), 16 * 3);
            let mut differ = false;
            for i in 0..16 {
                assert_eq!(
                    one.negative[i * n..(i + 1) * n],
                    three.negative[3 * i * n..(3 * i + 1) * n]
                );
                assert_eq!(one.neg_offset[i], three.neg_offset[3 * i]);
                for j in 0..3 {
                    let o = three.neg_offset[3 * i + j].abs();
                    assert!((1.0..=4.5).contains(&o), "offset {o}");
                }
                differ |= three.negative[3 * i * n..(3 * i + 1) * n]
                    != three.negative[(3 * i + 1) * n..(3 * i + 2) * n];
            }
            assert!(differ);
        }
        let bad = TripletOptions { negatives: 0, ..Default::default() };
        assert!(set.sample_triplets(&bad, 4, 1).unwrap_err().to_string().contains("negatives"));
    }

    #[test]
    fn patches_follow_the_offset_convention() {
        // Property: an identity patch of size 18 centred at (20, 10) is image[10-8..=10+9][20-8..=20+9],
        // and a patch at x + 0.5 (bilinear) is the mean of the two neighbouring integral patches.
        let (w, h) = (40, 30);
        let img: Vec<f32> = (0..w * h).map(|i| ((i * 37) % 101) as f32).collect();
        let mut out = vec![0f32; 18 * 18];
        sample_patch(&img, w, h, 20.0, 10.0, &Warp::identity(), &mut out, 18);
        for i in 0..18 {
            for j in 0..18 {
                assert_eq!(out[i * 18 + j], img[(10 - 8 + i) * w + 20 - 8 + j]);
            }
        }
        let mut half = vec![0f32; 9 * 9];
        let (mut a, mut b) = (vec![0f32; 81], vec![0f32; 81]);
        sample_patch(&img, w, h, 20.5, 10.0, &Warp::identity(), &mut half, 9);
        sample_patch(&img, w, h, 20.0, 10.0, &Warp::identity(), &mut a, 9);
        sample_patch(&img, w, h, 21.0, 10.0, &Warp::identity(), &mut b, 9);
        for k in 0..81 {
            assert!((half[k] - 0.5 * (a[k] + b[k])).abs() < 1e-4);
        }
    }
}

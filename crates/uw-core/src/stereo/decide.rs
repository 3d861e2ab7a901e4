//! Decisions on a dense floating-point cost volume: winner-take-all with a left-right check,
//! quantisation onto SGM's census scale, and a per-pixel confidence from the cost curve that
//! drops unreliable pixels.
//!
//! The learned matchers (`uw_pipeline::estimate::cnn`) compute a [`CostBox`] (lower is better,
//! `+inf` where a pixel has no candidate) over the target mask's bounding box and decide it
//! here, by [`winner_take_all`] or by SGM after [`quantise`]. [`Cues`] then describe each
//! decided pixel's cost curve and neighbourhood, and a [`ConfidenceModel`] (a logistic model of
//! the cues, fitted on training renders against the simulator's truth of where a match is wrong
//! or the target is hidden behind a bubble, its threshold chosen on validation renders:
//! `uw_eval::tune`) turns them into a confidence and drops the pixels below its threshold.

use super::DisparityResult;
use super::cost::CostVolume;
use crate::error::{Error, Result};
use crate::pfm::FloatImage;
use image::{GrayImage, Luma};
use serde::{Deserialize, Serialize};

/// Dense costs of a box of the left image: `cost[(y · width + x) · num_disparities + k]` is the
/// cost of box pixel `(x, y)` (image pixel `(x0 + x, y0 + y)`) at disparity `min_disparity + k`;
/// lower is better, `+inf` where there is no candidate.
#[derive(Debug, Clone, PartialEq)]
pub struct CostBox {
    /// Left column of the box in the image.
    pub x0: usize,
    /// Top row of the box in the image.
    pub y0: usize,
    /// Box width.
    pub width: usize,
    /// Box height.
    pub height: usize,
    /// Disparity of entry 0.
    pub min_disparity: i32,
    /// Entries per pixel.
    pub num_disparities: usize,
    /// The costs, pixel-major.
    pub cost: Vec<f32>,
}

impl CostBox {
    /// Checks the length of `cost` against the sizes; the error names both.
    pub fn new(
        x0: usize,
        y0: usize,
        width: usize,
        height: usize,
        min_disparity: i32,
        num_disparities: usize,
        cost: Vec<f32>,
    ) -> Result<Self> {
        let want = width.checked_mul(height).and_then(|v| v.checked_mul(num_disparities));
        if want != Some(cost.len()) || num_disparities == 0 {
            return Err(Error::Mismatch(format!(
                "cost box {width}x{height}x{num_disparities} needs {want:?} costs, got {}",
                cost.len()
            )));
        }
        Ok(CostBox { x0, y0, width, height, min_disparity, num_disparities, cost })
    }

    /// The costs of box pixel `(x, y)`.
    pub fn pixel(&self, x: usize, y: usize) -> &[f32] {
        &self.cost[(y * self.width + x) * self.num_disparities..][..self.num_disparities]
    }

    fn check_image(&self, w: usize, h: usize) -> Result<()> {
        if self.x0 + self.width > w || self.y0 + self.height > h {
            return Err(Error::Mismatch(format!(
                "cost box at ({}, {}) of {}x{} does not fit a {w}x{h} image",
                self.x0, self.y0, self.width, self.height
            )));
        }
        Ok(())
    }
}

/// Winner-take-all over one pixel's costs `c`, with a parabola through the best and its two
/// neighbours: `delta = (c[k-1] - c[k+1]) / (2 (c[k-1] - 2 c[k] + c[k+1]))`, clamped to
/// `[-0.5, 0.5]`, used only when both neighbours are finite and the parabola is convex. Ties go
/// to the smaller disparity. Returns `(k + delta, c[k])`, or `(+inf, +inf)` when no entry is
/// finite.
pub fn wta_pixel(c: &[f32]) -> (f32, f32) {
    let mut best = f32::INFINITY;
    let mut k = usize::MAX;
    for (i, &v) in c.iter().enumerate() {
        if v < best {
            best = v;
            k = i;
        }
    }
    if k == usize::MAX {
        return (f32::INFINITY, f32::INFINITY);
    }
    let mut delta = 0.0;
    if k > 0 && k + 1 < c.len() {
        let (a, b) = (c[k - 1], c[k + 1]);
        let den = a - 2.0 * best + b;
        if a.is_finite() && b.is_finite() && den > 0.0 {
            delta = (0.5 * (a - b) / den).clamp(-0.5, 0.5);
        }
    }
    (k as f32 + delta, best)
}

/// The `lo`- and `hi`-quantiles (`0..=1`) of the finite values (a strided sample of at most
/// 2^20 of them, deterministic); `(0, 1)` if there are none.
pub fn quantiles(v: &[f32], lo: f64, hi: f64) -> (f32, f32) {
    let finite = v.iter().filter(|x| x.is_finite()).count();
    if finite == 0 {
        return (0.0, 1.0);
    }
    let step = finite.div_ceil(1 << 20);
    let mut s: Vec<f32> = v.iter().copied().filter(|x| x.is_finite()).step_by(step).collect();
    s.sort_unstable_by(f32::total_cmp);
    let at = |q: f64| s[((s.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize];
    (at(lo), at(hi))
}

/// How [`quantise`] maps float costs onto SGM's integer scale: the `low`-quantile of the box's
/// finite costs goes to 0, the `high`-quantile to `levels`, linearly, clamped; `+inf` goes to
/// `levels` (SGM's "no evidence").
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quantisation {
    /// Quantile mapped to cost 0.
    pub low: f64,
    /// Quantile mapped to `levels`.
    pub high: f64,
    /// The largest cost (census costs run `0..=62`, the scale SGM's default penalties are for).
    pub levels: u8,
}

impl Default for Quantisation {
    /// The 1st-99th percentile onto `0..=62`.
    fn default() -> Self {
        Quantisation { low: 0.01, high: 0.99, levels: super::census::MAX_COST }
    }
}

impl Quantisation {
    /// Checks the fields; errors name them.
    pub fn validate(&self) -> Result<()> {
        if !(0.0 <= self.low && self.low < self.high && self.high <= 1.0) {
            return Err(Error::invalid(
                "quantisation",
                format!("need 0 <= low < high <= 1, got {} and {}", self.low, self.high),
            ));
        }
        if self.levels < 2 {
            return Err(Error::invalid("quantisation.levels", "must be at least 2"));
        }
        Ok(())
    }
}

/// The box's costs on SGM's scale as an image-sized [`CostVolume`] (`w`x`h`; pixels outside the
/// box hold `levels`), see [`Quantisation`].
pub fn quantise(costs: &CostBox, w: usize, h: usize, q: &Quantisation) -> Result<CostVolume> {
    q.validate()?;
    costs.check_image(w, h)?;
    let (lo, hi) = quantiles(&costs.cost, q.low, q.high);
    let levels = f32::from(q.levels);
    let scale = levels / (hi - lo).max(1e-6);
    let mut vol = CostVolume::new(
        w as u32,
        h as u32,
        costs.min_disparity,
        costs.num_disparities as u32,
        q.levels,
    )?;
    for y in 0..costs.height {
        for x in 0..costs.width {
            let dst = vol.pixel_mut((costs.x0 + x) as u32, (costs.y0 + y) as u32);
            for (d, &c) in dst.iter_mut().zip(costs.pixel(x, y)) {
                if c.is_finite() {
                    *d = ((c - lo) * scale).round().clamp(0.0, levels) as u8;
                }
            }
        }
    }
    Ok(vol)
}

/// The right view's winner-take-all disparity over the same costs for row `y` of the box:
/// entry `j` is right pixel `x0 - (min_disparity + n - 1) + j`; `i64::MAX` where no left pixel
/// reaches it. Ties go to the smaller disparity.
fn right_wta_row(c: &CostBox, y: usize, best: &mut Vec<(f32, i64)>) {
    let n = c.num_disparities;
    best.clear();
    best.resize(c.width + n + 1, (f32::INFINITY, i64::MAX));
    let base = c.x0 as i64 - (i64::from(c.min_disparity) + n as i64 - 1);
    for x in 0..c.width {
        for (k, &v) in c.pixel(x, y).iter().enumerate() {
            if v.is_finite() {
                let d = i64::from(c.min_disparity) + k as i64;
                let j = ((c.x0 + x) as i64 - d - base) as usize;
                let e = &mut best[j];
                if v < e.0 || (v == e.0 && d < e.1) {
                    *e = (v, d);
                }
            }
        }
    }
}

fn on_mask(mask: Option<&GrayImage>, x: usize, y: usize, w: usize) -> bool {
    mask.is_none_or(|m| m.as_raw()[y * w + x] != 0)
}

/// Winner-take-all with the parabola ([`wta_pixel`]), a left-right check (the right image's
/// winner-take-all over the same costs must agree within `lr_max_diff` px) and a confidence from
/// the cost margin, `(c2 - c1) / spread` clamped to `[0, 1]` (`c1` the best cost, `c2` the best
/// more than one disparity away, `spread` the 1st-99th percentile range of the box's costs).
/// `w`x`h` image; pixels outside the box or the mask, or failing the check, are `inf`.
pub fn winner_take_all(
    costs: &CostBox,
    w: usize,
    h: usize,
    mask: Option<&GrayImage>,
    lr_max_diff: f32,
) -> Result<DisparityResult> {
    costs.check_image(w, h)?;
    let mut out = DisparityResult {
        disparity: FloatImage::from_pixel(w as u32, h as u32, Luma([f32::INFINITY])),
        confidence: FloatImage::new(w as u32, h as u32),
        vertical: None,
    };
    let (p1, p99) = quantiles(&costs.cost, 0.01, 0.99);
    let spread = (p99 - p1).max(1e-6);
    let n = costs.num_disparities;
    let base = costs.x0 as i64 - (i64::from(costs.min_disparity) + n as i64 - 1);
    let mut best_r = Vec::new();
    for y in 0..costs.height {
        right_wta_row(costs, y, &mut best_r);
        for x in 0..costs.width {
            let (gx, gy) = (costs.x0 + x, costs.y0 + y);
            if !on_mask(mask, gx, gy, w) {
                continue;
            }
            let cell = costs.pixel(x, y);
            let (sub, c1) = wta_pixel(cell);
            if !sub.is_finite() {
                continue;
            }
            let k = cell.iter().position(|&v| v == c1).expect("the minimum is an entry");
            let d = i64::from(costs.min_disparity) + k as i64;
            let j = (gx as i64 - d - base) as usize;
            if (best_r[j].1 - d).abs() as f32 > lr_max_diff {
                continue;
            }
            let c2 = second_best(cell, k);
            let conf = if c2.is_finite() { ((c2 - c1) / spread).clamp(0.0, 1.0) } else { 1.0 };
            out.disparity.put_pixel(gx as u32, gy as u32, Luma([costs.min_disparity as f32 + sub]));
            out.confidence.put_pixel(gx as u32, gy as u32, Luma([conf]));
        }
    }
    Ok(out)
}

/// The best finite cost more than one entry away from entry `k` (`+inf` if none).
fn second_best(cell: &[f32], k: usize) -> f32 {
    cell.iter()
        .enumerate()
        .filter(|&(i, v)| i.abs_diff(k) > 1 && v.is_finite())
        .map(|(_, &v)| v)
        .fold(f32::INFINITY, f32::min)
}

/// Number of cues per pixel ([`Cues::NAMES`]).
pub const NUM_CUES: usize = 6;

/// What a decided pixel's cost curve and neighbourhood say about it, one row of [`NUM_CUES`]
/// values per pixel of the box (row-major; `NaN` where the pixel has no disparity):
///
/// 0. `margin`: `(c2 - c(d)) / spread`, clamped to `[-1, 1]`, with `c(d)` the cost at the
///    decided disparity (rounded), `c2` the best cost more than one disparity away from it and
///    `spread` the box's 1st-99th percentile range (a decided disparity that is not the curve's
///    minimum, as SGM may give, has a negative margin);
/// 1. `peak_ratio`: `ln((c2' + 0.05) / (c(d)' + 0.05))` of the costs scaled to `0..1` by the
///    same percentiles (`'`), clamped to `[-3, 3]`;
/// 2. `lr_diff`: `|d - d_r|` with `d_r` the right view's winner-take-all at the matched pixel,
///    capped at 8 px (8 where the right view has no winner);
/// 3. `bump`: `d - median(d)` over the valid pixels of the 11x11 window around the pixel,
///    clamped to `[-8, 8]` px (a bubble in front of the target stands out as a positive bump);
/// 4. `texture`: standard deviation of the grey left image in the 5x5 window, over the image's
///    own standard deviation, capped at 4 (flat patches match ambiguously);
/// 5. `decision`: the decision's own confidence (SGM's or the winner-take-all margin).
#[derive(Debug, Clone, PartialEq)]
pub struct Cues {
    /// Box the cues describe (same as the costs').
    pub x0: usize,
    /// Top row of the box.
    pub y0: usize,
    /// Box width.
    pub width: usize,
    /// Box height.
    pub height: usize,
    /// `width · height` rows of [`NUM_CUES`] values.
    pub values: Vec<[f32; NUM_CUES]>,
}

impl Cues {
    /// The cues' names, in order.
    pub const NAMES: [&'static str; NUM_CUES] =
        ["margin", "peak_ratio", "lr_diff", "bump", "texture", "decision"];

    /// The cues of box pixel `(x, y)`.
    pub fn at(&self, x: usize, y: usize) -> &[f32; NUM_CUES] {
        &self.values[y * self.width + x]
    }
}

/// The [`Cues`] of every decided pixel of `result` inside the box of `costs` (`left` is the
/// grey left image the costs were computed on).
pub fn cues(costs: &CostBox, result: &DisparityResult, left: &GrayImage) -> Result<Cues> {
    let (w, h) = (left.width() as usize, left.height() as usize);
    costs.check_image(w, h)?;
    if result.disparity.dimensions() != left.dimensions() {
        return Err(Error::Mismatch(format!(
            "disparity is {}x{}, the image {w}x{h}",
            result.disparity.width(),
            result.disparity.height()
        )));
    }
    let (p1, p99) = quantiles(&costs.cost, 0.01, 0.99);
    let spread = (p99 - p1).max(1e-6);
    let n = costs.num_disparities;
    let base = costs.x0 as i64 - (i64::from(costs.min_disparity) + n as i64 - 1);
    let disp = result.disparity.as_raw();
    let texture = local_texture(left, costs, 2);
    let mut values = vec![[f32::NAN; NUM_CUES]; costs.width * costs.height];
    let mut best_r = Vec::new();
    let mut window = Vec::with_capacity(121);
    for y in 0..costs.height {
        right_wta_row(costs, y, &mut best_r);
        for x in 0..costs.width {
            let (gx, gy) = (costs.x0 + x, costs.y0 + y);
            let d = disp[gy * w + gx];
            if !d.is_finite() {
                continue;
            }
            let cell = costs.pixel(x, y);
            let k =
                (d.round() as i64 - i64::from(costs.min_disparity)).clamp(0, n as i64 - 1) as usize;
            let c1 = if cell[k].is_finite() { cell[k] } else { p99 };
            let c2 = second_best(cell, k);
            let c2 = if c2.is_finite() { c2 } else { p99 + spread };
            let margin = ((c2 - c1) / spread).clamp(-1.0, 1.0);
            let scaled = |c: f32| ((c - p1) / spread).max(0.0);
            let ratio = ((scaled(c2) + 0.05) / (scaled(c1) + 0.05)).ln().clamp(-3.0, 3.0);
            let di = i64::from(costs.min_disparity) + k as i64;
            let j = gx as i64 - di - base;
            let lr = if (0..best_r.len() as i64).contains(&j) && best_r[j as usize].1 != i64::MAX {
                ((best_r[j as usize].1 - di).abs() as f32).min(8.0)
            } else {
                8.0
            };
            window.clear();
            for yy in gy.saturating_sub(5)..(gy + 6).min(h) {
                for xx in gx.saturating_sub(5)..(gx + 6).min(w) {
                    let v = disp[yy * w + xx];
                    if v.is_finite() {
                        window.push(v);
                    }
                }
            }
            let mid = window.len() / 2;
            let median = *window.select_nth_unstable_by(mid, f32::total_cmp).1;
            let bump = (d - median).clamp(-8.0, 8.0);
            let decision = result.confidence.get_pixel(gx as u32, gy as u32).0[0];
            values[y * costs.width + x] =
                [margin, ratio, lr, bump, texture[y * costs.width + x], decision];
        }
    }
    Ok(Cues { x0: costs.x0, y0: costs.y0, width: costs.width, height: costs.height, values })
}

/// Standard deviation of `img` in the `(2r+1)^2` window around each box pixel, over the image's
/// own standard deviation, capped at 4.
fn local_texture(img: &GrayImage, b: &CostBox, r: usize) -> Vec<f32> {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let raw = img.as_raw();
    let n = raw.len().max(1) as f64;
    let mean = raw.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
    let var = raw.iter().map(|&v| (f64::from(v) - mean).powi(2)).sum::<f64>() / n;
    let global = var.sqrt().max(1e-6);
    let mut out = vec![0f32; b.width * b.height];
    for y in 0..b.height {
        for x in 0..b.width {
            let (gx, gy) = (b.x0 + x, b.y0 + y);
            let (mut s, mut s2, mut k) = (0f64, 0f64, 0f64);
            for yy in gy.saturating_sub(r)..(gy + r + 1).min(h) {
                for xx in gx.saturating_sub(r)..(gx + r + 1).min(w) {
                    let v = f64::from(raw[yy * w + xx]);
                    (s, s2, k) = (s + v, s2 + v * v, k + 1.0);
                }
            }
            let sd = (s2 / k - (s / k).powi(2)).max(0.0).sqrt();
            out[y * b.width + x] = (sd / global).min(4.0) as f32;
        }
    }
    out
}

/// A logistic model of the [`Cues`]: `p = 1 / (1 + exp(-(bias + Σ weights[i] · cue[i])))`, the
/// probability that a decided pixel is right (within 2 px of the truth, on the target and not
/// hidden behind a bubble). [`ConfidenceModel::apply`] keeps the pixels with
/// `p >= threshold`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ConfidenceModel {
    /// Intercept.
    pub bias: f32,
    /// One weight per cue, in [`Cues::NAMES`]' order.
    pub weights: [f32; NUM_CUES],
    /// Smallest kept probability.
    pub threshold: f32,
}

impl ConfidenceModel {
    /// Checks the fields; errors name them.
    pub fn validate(&self) -> Result<()> {
        if !(self.bias.is_finite() && self.weights.iter().all(|w| w.is_finite())) {
            return Err(Error::invalid("confidence.weights", "must be finite"));
        }
        if !(0.0..=1.0).contains(&self.threshold) {
            return Err(Error::invalid(
                "confidence.threshold",
                format!("a probability within 0..1, got {}", self.threshold),
            ));
        }
        Ok(())
    }

    /// The probability of one row of cues.
    pub fn probability(&self, cue: &[f32; NUM_CUES]) -> f32 {
        let z = self.bias + self.weights.iter().zip(cue).map(|(w, c)| w * c).sum::<f32>();
        1.0 / (1.0 + (-z).exp())
    }

    /// Replaces the confidence of every decided pixel inside the cues' box by its probability
    /// and drops (`inf`, confidence 0) those below the threshold; returns how many it dropped.
    pub fn apply(&self, cues: &Cues, result: &mut DisparityResult) -> usize {
        let mut dropped = 0;
        for y in 0..cues.height {
            for x in 0..cues.width {
                let c = cues.at(x, y);
                if c[0].is_nan() {
                    continue;
                }
                let (gx, gy) = ((cues.x0 + x) as u32, (cues.y0 + y) as u32);
                let p = self.probability(c);
                if p >= self.threshold {
                    result.confidence.put_pixel(gx, gy, Luma([p]));
                } else {
                    result.disparity.put_pixel(gx, gy, Luma([f32::INFINITY]));
                    result.confidence.put_pixel(gx, gy, Luma([0.0]));
                    dropped += 1;
                }
            }
        }
        dropped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A box whose pixel `(x, y)` has a sharp minimum at `truth(x, y)` (cost -1, others 0).
    fn sharp(w: usize, h: usize, n: usize, truth: impl Fn(usize, usize) -> usize) -> CostBox {
        let mut cost = vec![0.0f32; w * h * n];
        for y in 0..h {
            for x in 0..w {
                let k = truth(x, y);
                for (i, c) in cost[(y * w + x) * n..][..n].iter_mut().enumerate() {
                    // d <= x: a right pixel inside the image.
                    *c = if i > x {
                        f32::INFINITY
                    } else if i == k {
                        -1.0
                    } else {
                        1.0 + (i as f32 - k as f32).abs() * 0.01
                    };
                }
            }
        }
        CostBox::new(0, 0, w, h, 0, n, cost).unwrap()
    }

    #[test]
    fn wta_pixel_finds_the_minimum_with_a_parabola_and_ties_to_the_smaller() {
        // Properties: the parabola through (3, 1, 2) puts the minimum at 1 + 0.5 * (3 - 2) /
        // (3 - 2 + 2) = 1.1667 (1e-6); ties go to the first entry; no finite entry gives inf.
        let (d, c) = wta_pixel(&[3.0, 1.0, 2.0]);
        assert!((d - (1.0 + 1.0 / 6.0)).abs() < 1e-6 && c == 1.0, "{d}");
        assert_eq!(wta_pixel(&[0.0, 1.0, 0.0]).0, 0.0);
        assert_eq!(wta_pixel(&[f32::INFINITY, -1.0, -0.5]), (1.0, -1.0));
        assert_eq!(wta_pixel(&[f32::INFINITY; 2]), (f32::INFINITY, f32::INFINITY));
    }

    #[test]
    fn winner_take_all_recovers_a_plane_and_the_left_right_check_drops_a_liar() {
        // Properties: on a box whose costs have a sharp minimum at disparity 5 everywhere, the
        // decision is 5 (exactly: the parabola is symmetric) with a margin confidence above 0.9
        // wherever d <= x allows it; a pixel whose minimum sits at 9 while its right partner
        // prefers another left pixel (at 5) is dropped by the left-right check (1 px), and
        // pixels outside the mask stay inf.
        let (w, h, n) = (40, 6, 16);
        let mut b = sharp(w, h, n, |_, _| 5);
        let liar = (30, 2);
        b = {
            let mut c = b.cost.clone();
            c[(liar.1 * w + liar.0) * n + 9] = -2.0;
            // Right pixel 21 (= 30 - 9) prefers left pixel 26 at disparity 5.
            c[(liar.1 * w + 26) * n + 5] = -3.0;
            CostBox::new(0, 0, w, h, 0, n, c).unwrap()
        };
        let mut mask = GrayImage::from_pixel(w as u32, h as u32, Luma([255]));
        mask.put_pixel(20, 3, Luma([0]));
        let r = winner_take_all(&b, w, h, Some(&mask), 1.0).unwrap();
        for y in 0..h {
            for x in 6..w {
                let d = r.disparity.get_pixel(x as u32, y as u32).0[0];
                if (x, y) == liar || (x, y) == (20, 3) {
                    assert!(d.is_infinite(), "({x}, {y}) kept {d}");
                } else {
                    assert_eq!(d, 5.0, "({x}, {y})");
                    assert!(r.confidence.get_pixel(x as u32, y as u32).0[0] > 0.9);
                }
            }
        }
    }

    #[test]
    fn quantise_maps_the_percentiles_onto_the_census_scale() {
        // Properties: costs 0..=99 (one per entry) map the 1st percentile (1) to 0 and the 99th
        // (98) to 62, linearly and rounded; +inf and pixels outside the box hold 62.
        let n = 100;
        let mut cost: Vec<f32> = (0..n).map(|v| v as f32).collect();
        cost.extend(std::iter::repeat_n(f32::INFINITY, n));
        let b = CostBox::new(1, 0, 2, 1, 3, n, cost).unwrap();
        let v = quantise(&b, 4, 1, &Quantisation::default()).unwrap();
        let px = v.pixel(1, 0);
        assert_eq!((px[0], px[1], px[98], px[99]), (0, 0, 62, 62));
        assert_eq!(px[50], ((50.0 - 1.0) * 62.0f32 / 97.0).round() as u8);
        assert!(v.pixel(2, 0).iter().all(|&c| c == 62) && v.pixel(0, 0).iter().all(|&c| c == 62));
        assert!(quantise(&b, 2, 1, &Quantisation::default()).is_err());
        let bad = Quantisation { low: 0.5, high: 0.4, ..Default::default() };
        assert!(quantise(&b, 4, 1, &bad).unwrap_err().to_string().contains("low < high"));
    }

    #[test]
    fn cues_tell_a_sharp_match_from_a_flat_curve_and_a_bump_in_front() {
        // Properties: a sharp minimum has margin > 0.5 and a positive peak ratio, a flat curve
        // (all costs equal) margin 0 and ratio 0; a pixel decided 6 px in front of a plane at
        // 5 px has bump +6 while its neighbours have 0; lr_diff is 0 where both views agree.
        let (w, h, n) = (40, 12, 16);
        let mut b = sharp(w, h, n, |_, _| 5);
        for c in &mut b.cost[(3 * w + 25) * n..][..n] {
            if c.is_finite() {
                *c = 0.5;
            }
        }
        let r0 = winner_take_all(&b, w, h, None, 16.0).unwrap();
        let mut r = r0.clone();
        r.disparity.put_pixel(30, 8, Luma([11.0]));
        r.disparity.put_pixel(3, 3, Luma([f32::INFINITY]));
        let left =
            GrayImage::from_fn(w as u32, h as u32, |x, y| Luma([((x * 7 + y * 13) % 256) as u8]));
        let c = cues(&b, &r, &left).unwrap();
        let sharp_px = c.at(20, 5);
        assert!(
            sharp_px[0] > 0.5 && sharp_px[1] > 0.0 && sharp_px[2] == 0.0 && sharp_px[3] == 0.0,
            "{sharp_px:?}"
        );
        let flat = c.at(25, 3);
        assert!(flat[0].abs() < 1e-6 && flat[1].abs() < 1e-6, "{flat:?}");
        assert_eq!(c.at(30, 8)[3], 6.0);
        assert!(c.at(30, 8)[0] < 0.0, "not the curve's minimum: negative margin");
        assert_eq!(c.at(31, 8)[3], 0.0);
        assert!(c.at(3, 3).iter().all(|v| v.is_nan()), "no cues without a disparity");
    }

    #[test]
    fn a_confidence_model_drops_the_pixels_below_its_threshold() {
        // Properties: with a weight only on the bump (-2 per px) and bias 4, p = sigmoid(4 - 2 *
        // bump): the bump-6 pixel (p = 3e-4) is dropped at threshold 0.5, the plane's pixels (p =
        // 0.982) are kept with that probability as their confidence; an out-of-range threshold
        // is refused.
        let (w, h, n) = (40, 12, 16);
        let b = sharp(w, h, n, |_, _| 5);
        let mut r = winner_take_all(&b, w, h, None, 16.0).unwrap();
        r.disparity.put_pixel(30, 8, Luma([11.0]));
        let left = GrayImage::from_pixel(w as u32, h as u32, Luma([100]));
        let c = cues(&b, &r, &left).unwrap();
        let m =
            ConfidenceModel { bias: 4.0, weights: [0.0, 0.0, 0.0, -2.0, 0.0, 0.0], threshold: 0.5 };
        assert!(m.validate().is_ok());
        let before = r.disparity.as_raw().iter().filter(|d| d.is_finite()).count();
        assert_eq!(m.apply(&c, &mut r), 1);
        assert!(r.disparity.get_pixel(30, 8).0[0].is_infinite());
        assert_eq!(r.disparity.as_raw().iter().filter(|d| d.is_finite()).count(), before - 1);
        let p = r.confidence.get_pixel(20, 5).0[0];
        assert!((p - 1.0 / (1.0 + (-4.0f32).exp())).abs() < 1e-6, "{p}");
        let bad = ConfidenceModel { threshold: 1.5, ..m };
        assert!(bad.validate().unwrap_err().to_string().contains("threshold"));
    }
}

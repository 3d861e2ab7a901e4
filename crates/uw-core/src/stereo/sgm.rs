//! Census + semi-global matching (Hirschmüller 2008) with sub-pixel refinement, left-right
//! consistency, uniqueness, speckle filtering and a per-pixel confidence.
//!
//! # Method
//!
//! The cost `C(p, d)` is the Hamming distance of census strings ([`super::census`]). Along each of
//! 8 directions `r` the aggregated cost is
//!
//! ```text
//! L_r(p, d) = C(p, d) + min( L_r(p−r, d),
//!                            L_r(p−r, d±1) + P1,
//!                            min_k L_r(p−r, k) + P2(p, r) ) − min_k L_r(p−r, k)
//! ```
//!
//! with the large-jump penalty adapted to the image gradient along the path,
//! `P2(p, r) = max(P1 + 1, P2 · γ / (γ + |I(p) − I(p−r)|))`, so that depth edges, which usually
//! coincide with intensity edges, are cheap to cross while flat regions stay smooth. The costs of
//! all paths are summed into `S(p, d)`; the disparity is `argmin_d S`, refined by a parabola
//! through its neighbours. The four paths coming from above and the four from below are
//! aggregated in two passes that run in parallel.
//!
//! A mask (e.g. the target segmentation) restricts the work to its bounding box and invalidates
//! pixels outside it.

use super::census::{MAX_COST, census_transform};
use super::{DisparityResult, check_pair};
use crate::error::{Error, Result};
use crate::pfm::FloatImage;
use image::{GrayImage, Luma};

/// Parameters of [`sgm`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SgmParams {
    /// Smallest disparity searched (px, ≥ 0).
    pub min_disparity: i32,
    /// Number of disparities searched: `[min_disparity, min_disparity + num_disparities)`.
    pub num_disparities: u32,
    /// Penalty for disparity changes of ±1 between neighbours (census cost units, max cost 62).
    pub p1: u16,
    /// Penalty for larger changes, before gradient adaptation.
    pub p2: u16,
    /// Intensity difference (grey levels) at which `P2` is halved.
    pub p2_gamma: f32,
    /// Aggregate along 8 paths (`true`) or only the 4 axis-aligned ones (`false`, faster).
    pub eight_paths: bool,
    /// Required margin of the second-best cost over the best, as a fraction (0.05 = 5 %).
    pub uniqueness: f32,
    /// Largest left-right disagreement (px) kept; negative disables the check.
    pub lr_max_diff: f32,
    /// Connected regions of similar disparity smaller than this (px) are removed; 0 disables.
    pub speckle_size: u32,
    /// Disparity step (px) that separates speckle regions.
    pub speckle_range: f32,
}

impl Default for SgmParams {
    fn default() -> Self {
        SgmParams {
            min_disparity: 0,
            num_disparities: 128,
            p1: 7,
            p2: 100,
            p2_gamma: 12.0,
            eight_paths: true,
            uniqueness: 0.03,
            lr_max_diff: 1.0,
            speckle_size: 100,
            speckle_range: 1.0,
        }
    }
}

/// Axis-aligned box `[x0, x1) × [y0, y1)`.
#[derive(Debug, Clone, Copy)]
struct Roi {
    x0: usize,
    y0: usize,
    w: usize,
    h: usize,
}

/// Runs census + SGM on a rectified grey pair. With `mask`, only pixels where it is non-zero get a
/// disparity and the work is limited to the mask's bounding box.
pub fn sgm(left: &GrayImage, right: &GrayImage, params: &SgmParams, mask: Option<&GrayImage>) -> Result<DisparityResult> {
    check_pair(left, right, params.min_disparity, params.num_disparities)?;
    // p2 <= 1000 keeps the sum of 8 path costs (each <= max census cost + p2) inside u16.
    if params.p1 == 0 || params.p2 <= params.p1 || params.p2 > 1000 || params.p2_gamma.is_nan() || params.p2_gamma <= 0.0 {
        return Err(Error::invalid("p1/p2", format!("need 0 < p1 < p2 <= 1000 and p2_gamma > 0, got {params:?}")));
    }
    let (w, h) = (left.width() as usize, left.height() as usize);
    if let Some(m) = mask
        && m.dimensions() != left.dimensions()
    {
        return Err(Error::Mismatch(format!("mask is {}x{}, images are {w}x{h}", m.width(), m.height())));
    }
    let mut disparity = FloatImage::from_pixel(w as u32, h as u32, Luma([f32::INFINITY]));
    let mut confidence = FloatImage::new(w as u32, h as u32);
    let Some(roi) = mask_roi(mask, w, h) else {
        return Ok(DisparityResult { disparity, confidence });
    };
    let d_n = params.num_disparities as usize;
    let (cl, cr) = std::thread::scope(|sc| {
        let l = sc.spawn(|| census_transform(left));
        (l.join().expect("census thread"), census_transform(right))
    });
    let cost = cost_volume(&cl, &cr, w, roi, params.min_disparity, d_n);
    let img: Vec<u8> = (0..roi.h).flat_map(|y| left.as_raw()[(roi.y0 + y) * w + roi.x0..][..roi.w].iter().copied()).collect();

    let (s_down, s_up) = std::thread::scope(|s| {
        let down = s.spawn(|| aggregate(&cost, roi, d_n, params, &img, true));
        let up = aggregate(&cost, roi, d_n, params, &img, false);
        (down.join().expect("aggregation thread"), up)
    });

    // Decide per row, in parallel bands: winner-take-all, uniqueness, sub-pixel, left-right.
    let n = roi.w * roi.h;
    let mut sub = vec![f32::INFINITY; n];
    let mut conf = vec![0f32; n];
    let band_rows = roi.h.div_ceil(2).max(1);
    std::thread::scope(|sc| {
        for (band, (sub_b, conf_b)) in sub.chunks_mut(band_rows * roi.w).zip(conf.chunks_mut(band_rows * roi.w)).enumerate() {
            let (s_down, s_up) = (&s_down, &s_up);
            sc.spawn(move || {
                for (r, (sub_r, conf_r)) in sub_b.chunks_mut(roi.w).zip(conf_b.chunks_mut(roi.w)).enumerate() {
                    let y = band * band_rows + r;
                    let off = y * roi.w * d_n;
                    let len = roi.w * d_n;
                    decide_row(&s_down[off..off + len], &s_up[off..off + len], roi, d_n, params, sub_r, conf_r);
                }
            });
        }
    });
    for y in 0..roi.h {
        for x in 0..roi.w {
            let i = y * roi.w + x;
            let (gx, gy) = ((roi.x0 + x) as u32, (roi.y0 + y) as u32);
            let inside = mask.is_none_or(|m| m.get_pixel(gx, gy).0[0] != 0);
            if inside && sub[i].is_finite() {
                disparity.put_pixel(gx, gy, Luma([sub[i]]));
                confidence.put_pixel(gx, gy, Luma([conf[i]]));
            }
        }
    }
    if params.speckle_size > 0 {
        remove_speckles(&mut disparity, &mut confidence, params.speckle_size, params.speckle_range);
    }
    Ok(DisparityResult { disparity, confidence })
}

/// Bounding box of the mask's non-zero pixels (whole image without a mask); `None` if empty.
fn mask_roi(mask: Option<&GrayImage>, w: usize, h: usize) -> Option<Roi> {
    let Some(m) = mask else {
        return Some(Roi { x0: 0, y0: 0, w, h });
    };
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
    for (x, y, p) in m.enumerate_pixels() {
        if p.0[0] != 0 {
            let (x, y) = (x as usize, y as usize);
            x0 = x0.min(x);
            y0 = y0.min(y);
            x1 = x1.max(x + 1);
            y1 = y1.max(y + 1);
        }
    }
    (x1 > x0).then_some(Roi { x0, y0, w: x1 - x0, h: y1 - y0 })
}

/// Fills the rows `y0..` of the ROI that `cost` (a band of the volume) holds.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn cost_volume_generic(cl: &[u64], cr: &[u64], w: usize, roi: Roi, d_min: i32, d_n: usize, y0: usize, cost: &mut [u8]) {
    for (yb, band_row) in cost.chunks_mut(roi.w * d_n).enumerate() {
        let row = (roi.y0 + y0 + yb) * w;
        for x in 0..roi.w {
            let gx = roi.x0 + x;
            let l = cl[row + gx];
            let out = &mut band_row[x * d_n..][..d_n];
            // Valid disparities: gx - d_min - d >= 0.
            let n_valid = (gx as i64 - d_min as i64 + 1).clamp(0, d_n as i64) as usize;
            if n_valid == 0 {
                continue;
            }
            let right_end = row + gx + 1 - d_min as usize; // exclusive; cr[right_end - 1 - d] pairs with d
            let right = &cr[right_end - n_valid..right_end];
            for (c, &r) in out[..n_valid].iter_mut().zip(right.iter().rev()) {
                *c = (l ^ r).count_ones() as u8;
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "popcnt,avx2")]
#[allow(clippy::too_many_arguments)]
fn cost_volume_popcnt(cl: &[u64], cr: &[u64], w: usize, roi: Roi, d_min: i32, d_n: usize, y0: usize, cost: &mut [u8]) {
    cost_volume_generic(cl, cr, w, roi, d_min, d_n, y0, cost)
}

/// Census cost volume `C[(y·w + x)·D + d]` over the ROI, in two parallel row bands, with
/// hardware popcount where the CPU has it. Disparities whose right pixel is outside the image
/// keep the maximum cost.
#[allow(unsafe_code)]
fn cost_volume(cl: &[u64], cr: &[u64], w: usize, roi: Roi, d_min: i32, d_n: usize) -> Vec<u8> {
    let mut cost = vec![MAX_COST; roi.w * roi.h * d_n];
    let band_rows = roi.h.div_ceil(2).max(1);
    #[cfg(target_arch = "x86_64")]
    let fast = std::arch::is_x86_feature_detected!("popcnt") && std::arch::is_x86_feature_detected!("avx2");
    std::thread::scope(|sc| {
        for (b, band) in cost.chunks_mut(band_rows * roi.w * d_n).enumerate() {
            sc.spawn(move || {
                #[cfg(target_arch = "x86_64")]
                if fast {
                    // SAFETY: the CPU supports both features `cost_volume_popcnt` is compiled for.
                    return unsafe { cost_volume_popcnt(cl, cr, w, roi, d_min, d_n, b * band_rows, band) };
                }
                cost_volume_generic(cl, cr, w, roi, d_min, d_n, b * band_rows, band)
            });
        }
    });
    cost
}

/// Sentinel for the padded ends of a path-cost vector: large, but adding `P1` cannot overflow.
const BIG: u16 = 0x3FFF;

/// One path update on padded vectors (`prev`, `out`: `D + 2` entries, real costs at `1..=D`):
/// `out[d] = C[d] + min(prev[d], prev[d±1] + P1, min_prev + P2) − min_prev`. Returns
/// `min_d out[d]`. Branch-free so that it vectorises.
#[inline(always)]
fn path_step(cost: &[u8], prev: &[u16], min_prev: u16, p1: u16, p2: u16, out: &mut [u16]) -> u16 {
    let d_n = cost.len();
    let jump = min_prev + p2;
    let (lo, mid, hi) = (&prev[..d_n], &prev[1..d_n + 1], &prev[2..d_n + 2]);
    let o = &mut out[1..d_n + 1];
    let mut m = BIG;
    for d in 0..d_n {
        let v = mid[d].min(lo[d].min(hi[d]) + p1).min(jump);
        let v = cost[d] as u16 + v - min_prev;
        o[d] = v;
        m = m.min(v);
    }
    m
}

/// Starts a path at the image border: `out = C`.
#[inline(always)]
fn path_start(cost: &[u8], out: &mut [u16]) -> u16 {
    let o = &mut out[1..cost.len() + 1];
    let mut m = BIG;
    for (o, &c) in o.iter_mut().zip(cost) {
        *o = c as u16;
        m = m.min(*o);
    }
    m
}

/// Aggregates the four paths arriving from above (`down`: left-to-right, top-left, top,
/// top-right) or from below (the mirror images) into one sum volume `S[(y·w + x)·D + d]`.
/// Both passes scan the rows in their own order and each row in the order of its horizontal
/// path, so every predecessor is ready when a pixel is visited.
#[inline(always)]
fn aggregate_generic(cost: &[u8], roi: Roi, d_n: usize, params: &SgmParams, img: &[u8], down: bool) -> Vec<u16> {
    let (w, h) = (roi.w, roi.h);
    let stride = d_n + 2;
    let mut s = vec![0u16; w * h * d_n];
    // dx of the predecessor on the previous row, for the vertical and diagonal paths.
    let dirs: &[isize] = if params.eight_paths { &[0, 1, -1] } else { &[0] };
    let (p1, p2_base, gamma) = (params.p1, params.p2 as f32, params.p2_gamma);
    // P2 adapted to the grey-level step along the path, via a table over |ΔI|.
    let p2_table: Vec<u16> = (0..256).map(|g| ((p2_base * gamma / (gamma + g as f32)) as u16).max(p1 + 1)).collect();
    let p2_of = |a: u8, b: u8| p2_table[a.abs_diff(b) as usize];
    let fresh = || vec![BIG; w * stride];
    let mut prev_rows: Vec<Vec<u16>> = dirs.iter().map(|_| fresh()).collect();
    let mut cur_rows: Vec<Vec<u16>> = dirs.iter().map(|_| fresh()).collect();
    let mut prev_min: Vec<Vec<u16>> = vec![vec![0; w]; dirs.len()];
    let mut cur_min: Vec<Vec<u16>> = vec![vec![0; w]; dirs.len()];
    let mut horiz_prev = vec![BIG; stride];
    let mut horiz_cur = vec![BIG; stride];
    let mut acc = vec![0u16; d_n];
    for step in 0..h {
        let y = if down { step } else { h - 1 - step };
        let py = if down { y.wrapping_sub(1) } else { y + 1 };
        let mut horiz_min = 0u16;
        for i in 0..w {
            let x = if down { i } else { w - 1 - i };
            let c = &cost[(y * w + x) * d_n..][..d_n];
            let here = img[y * w + x];
            horiz_min = if i == 0 {
                path_start(c, &mut horiz_cur)
            } else {
                let px = if down { x - 1 } else { x + 1 };
                path_step(c, &horiz_prev, horiz_min, p1, p2_of(here, img[y * w + px]), &mut horiz_cur)
            };
            acc.copy_from_slice(&horiz_cur[1..d_n + 1]);
            std::mem::swap(&mut horiz_prev, &mut horiz_cur);
            for (k, &dx) in dirs.iter().enumerate() {
                let px = x as isize - dx;
                let out = &mut cur_rows[k][x * stride..][..stride];
                let m = if step == 0 || px < 0 || px >= w as isize {
                    path_start(c, out)
                } else {
                    let px = px as usize;
                    let p2 = p2_of(here, img[py * w + px]);
                    path_step(c, &prev_rows[k][px * stride..][..stride], prev_min[k][px], p1, p2, out)
                };
                cur_min[k][x] = m;
                for (a, &o) in acc.iter_mut().zip(&out[1..d_n + 1]) {
                    *a += o;
                }
            }
            s[(y * w + x) * d_n..][..d_n].copy_from_slice(&acc);
        }
        std::mem::swap(&mut prev_rows, &mut cur_rows);
        std::mem::swap(&mut prev_min, &mut cur_min);
    }
    s
}

/// The aggregation compiled for AVX2 (16 lanes of u16), picked at run time.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn aggregate_avx2(cost: &[u8], roi: Roi, d_n: usize, params: &SgmParams, img: &[u8], down: bool) -> Vec<u16> {
    aggregate_generic(cost, roi, d_n, params, img, down)
}

/// Aggregation with the widest vector unit the CPU has.
#[allow(unsafe_code)]
fn aggregate(cost: &[u8], roi: Roi, d_n: usize, params: &SgmParams, img: &[u8], down: bool) -> Vec<u16> {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2, the only requirement of `aggregate_avx2`.
        return unsafe { aggregate_avx2(cost, roi, d_n, params, img, down) };
    }
    aggregate_generic(cost, roi, d_n, params, img, down)
}

/// Decides one row: `S = S_down + S_up`, best and second-best (not adjacent) disparity, the
/// uniqueness margin as confidence, a parabola through the best and its neighbours, and the
/// left-right check. The right view's disparity at `xr` is `argmin_d S(xr + d, d)`, read from the
/// same volume, so the check costs no second matching.
fn decide_row(s_down: &[u16], s_up: &[u16], roi: Roi, d_n: usize, params: &SgmParams, sub: &mut [f32], conf: &mut [f32]) {
    let d_min = params.min_disparity as i64;
    // Right pixels seen from this row: xr = gx - d_min - d, indexed by x + (d_n - 1) - d.
    let mut right_best = vec![u16::MAX; roi.w + d_n];
    let mut right_d = vec![0u16; roi.w + d_n];
    let mut sum = vec![0u16; d_n];
    for x in 0..roi.w {
        let gx = (roi.x0 + x) as i64;
        let base = x * d_n;
        for ((s, &a), &b) in sum.iter_mut().zip(&s_down[base..base + d_n]).zip(&s_up[base..base + d_n]) {
            *s = a + b;
        }
        // Disparities whose right pixel falls outside the image are not candidates.
        let n_valid = (gx - d_min + 1).clamp(0, d_n as i64) as usize;
        if n_valid == 0 {
            continue;
        }
        let cand = &sum[..n_valid];
        let bv = *cand.iter().min().expect("non-empty");
        let b = cand.iter().position(|&v| v == bv).expect("min is present");
        let second_lo = cand[..b.saturating_sub(1)].iter().min().copied().unwrap_or(u16::MAX);
        let second_hi = cand.get(b + 2..).and_then(|t| t.iter().min().copied()).unwrap_or(u16::MAX);
        let second = second_lo.min(second_hi);
        let end = x + d_n;
        for (d, &v) in cand.iter().enumerate() {
            let k = end - 1 - d;
            if v < right_best[k] {
                right_best[k] = v;
                right_d[k] = d as u16;
            }
        }
        let margin = if second == u16::MAX { 1.0 } else { (second - bv) as f32 / second.max(1) as f32 };
        if margin < params.uniqueness {
            continue;
        }
        let mut d_sub = b as f32;
        if b > 0 && b + 1 < n_valid {
            let (a, c) = (cand[b - 1] as f32, cand[b + 1] as f32);
            let denom = a - 2.0 * bv as f32 + c;
            if denom > 0.0 {
                d_sub += 0.5 * (a - c) / denom;
            }
        }
        sub[x] = d_sub + params.min_disparity as f32;
        conf[x] = margin.min(1.0);
    }
    if params.lr_max_diff < 0.0 {
        return;
    }
    for x in 0..roi.w {
        let d = sub[x];
        if !d.is_finite() {
            continue;
        }
        // The right pixel this match lands on, as an index of `right_best`.
        let k = x as i64 + d_n as i64 - 1 - (d.round() as i64 - d_min);
        let ok = (0..(roi.w + d_n) as i64).contains(&k)
            && right_best[k as usize] != u16::MAX
            && (right_d[k as usize] as f32 + d_min as f32 - d).abs() <= params.lr_max_diff;
        if !ok {
            sub[x] = f32::INFINITY;
            conf[x] = 0.0;
        }
    }
}

/// Removes connected regions (4-neighbourhood, steps ≤ `range`) smaller than `max_size` pixels.
pub fn remove_speckles(disp: &mut FloatImage, conf: &mut FloatImage, max_size: u32, range: f32) {
    let (w, h) = (disp.width() as usize, disp.height() as usize);
    let data = disp.as_raw().clone();
    let mut label = vec![0u32; w * h];
    let mut stack = Vec::new();
    let mut region = Vec::new();
    let mut next = 1u32;
    for start in 0..w * h {
        if label[start] != 0 || !data[start].is_finite() {
            continue;
        }
        label[start] = next;
        stack.push(start);
        region.clear();
        while let Some(i) = stack.pop() {
            region.push(i);
            let (x, y) = (i % w, i / w);
            let mut visit = |j: usize| {
                if label[j] == 0 && data[j].is_finite() && (data[j] - data[i]).abs() <= range {
                    label[j] = next;
                    stack.push(j);
                }
            };
            if x > 0 {
                visit(i - 1);
            }
            if x + 1 < w {
                visit(i + 1);
            }
            if y > 0 {
                visit(i - w);
            }
            if y + 1 < h {
                visit(i + w);
            }
        }
        if region.len() < max_size as usize {
            for &i in &region {
                let (x, y) = ((i % w) as u32, (i / w) as u32);
                disp.put_pixel(x, y, Luma([f32::INFINITY]));
                conf.put_pixel(x, y, Luma([0.0]));
            }
        }
        next += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::disparity_metrics;
    use crate::rng::Rng;

    /// A random-dot pair (like a projected dot pattern) of a fronto-parallel plane in front of a
    /// background plane: the right image is the left shifted by the true disparity.
    fn pair(w: u32, h: u32, d_fg: u32, d_bg: u32) -> (GrayImage, GrayImage, FloatImage) {
        // Each surface has its own texture, indexed by the left-image column that sees it.
        let mut rng = Rng::new(11);
        let tex_w = w + 64;
        let mut texture = || -> Vec<u8> { (0..tex_w * h).map(|_| if rng.uniform() < 0.5 { 40 } else { 210 }).collect() };
        let (tex_fg, tex_bg) = (texture(), texture());
        let at = |tex: &[u8], x: i64, y: u32| tex[(y * tex_w + (x + 32).clamp(0, tex_w as i64 - 1) as u32) as usize];
        let fg = |x: u32, y: u32| (w / 3..2 * w / 3).contains(&x) && (h / 4..3 * h / 4).contains(&y);
        let truth = FloatImage::from_fn(w, h, |x, y| Luma([if fg(x, y) { d_fg as f32 } else { d_bg as f32 }]));
        let left = GrayImage::from_fn(w, h, |x, y| Luma([if fg(x, y) { at(&tex_fg, x as i64, y) } else { at(&tex_bg, x as i64, y) }]));
        // Right pixel xr sees the left pixel xr + d; the nearer surface (foreground) wins.
        let right = GrayImage::from_fn(w, h, |xr, y| {
            let xl_fg = xr + d_fg;
            if xl_fg < w && fg(xl_fg, y) {
                Luma([at(&tex_fg, xl_fg as i64, y)])
            } else {
                Luma([at(&tex_bg, xr as i64 + d_bg as i64, y)])
            }
        });
        (left, right, truth)
    }

    #[test]
    fn recovers_a_two_plane_scene_almost_everywhere() {
        // Property: on an ideal random-dot pair, > 95 % of the non-occluded pixels that get a
        // disparity are within 1 px, and the map covers > 80 % of them.
        let (l, r, truth) = pair(160, 96, 24, 10);
        let params = SgmParams { num_disparities: 40, ..Default::default() };
        let out = sgm(&l, &r, &params, None).unwrap();
        // Exclude the left border where the right view does not exist, and the background strip
        // that the foreground hides from the right camera.
        let fg = |x: u32, y: u32| (160 / 3..2 * 160 / 3).contains(&x) && (96 / 4..3 * 96 / 4).contains(&y);
        let eval_mask = GrayImage::from_fn(160, 96, |x, y| {
            let occluded = !fg(x, y) && x >= 10 && fg(x - 10 + 24, y);
            Luma([if x >= 40 && !occluded { 255 } else { 0 }])
        });
        let m = disparity_metrics(&out.disparity, &truth, Some(&eval_mask)).unwrap();
        assert!(m.bad_1_percent < 5.0, "{m:?}");
        assert!(m.density_percent > 80.0, "{m:?}");
        assert!(m.epe_px < 0.5, "{m:?}");
    }

    #[test]
    fn mask_limits_output_to_the_mask() {
        let (l, r, _) = pair(160, 96, 24, 10);
        let mask = GrayImage::from_fn(160, 96, |x, y| Luma([if (60..100).contains(&x) && (30..60).contains(&y) { 255 } else { 0 }]));
        let params = SgmParams { num_disparities: 40, ..Default::default() };
        let out = sgm(&l, &r, &params, Some(&mask)).unwrap();
        for (x, y, p) in out.disparity.enumerate_pixels() {
            if mask.get_pixel(x, y).0[0] == 0 {
                assert!(p.0[0].is_infinite(), "pixel ({x},{y}) outside the mask has {}", p.0[0]);
            }
        }
        let inside = out.disparity.enumerate_pixels().filter(|&(x, y, p)| mask.get_pixel(x, y).0[0] != 0 && (p.0[0] - 24.0).abs() < 1.0).count();
        assert!(inside as f64 > 0.8 * 40.0 * 30.0, "{inside}");
    }

    #[test]
    fn bad_input_is_refused_with_a_reason() {
        let a = GrayImage::new(64, 48);
        let b = GrayImage::new(60, 48);
        assert!(sgm(&a, &b, &SgmParams::default(), None).unwrap_err().to_string().contains("64x48"));
        let e = sgm(&a, &a, &SgmParams { num_disparities: 128, ..Default::default() }, None).unwrap_err();
        assert!(e.to_string().contains("does not fit"), "{e}");
        let e = sgm(&a, &a, &SgmParams { num_disparities: 16, p1: 10, p2: 5, ..Default::default() }, None).unwrap_err();
        assert!(e.to_string().contains("p1"), "{e}");
    }
}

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
    if params.p1 == 0 || params.p2 <= params.p1 || !(params.p2_gamma > 0.0) {
        return Err(Error::invalid("p1/p2", format!("need 0 < p1 < p2 and p2_gamma > 0, got {params:?}")));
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
    let cl = census_transform(left);
    let cr = census_transform(right);
    let cost = cost_volume(&cl, &cr, w, roi, params.min_disparity, d_n);
    let img = left.as_raw();
    let intensity = |x: usize, y: usize| img[(roi.y0 + y) * w + roi.x0 + x] as f32;

    let (s_down, s_up) = std::thread::scope(|s| {
        let down = s.spawn(|| aggregate(&cost, roi, d_n, params, &intensity, true));
        let up = aggregate(&cost, roi, d_n, params, &intensity, false);
        (down.join().expect("aggregation thread"), up)
    });

    // Winner-take-all over S = S_down + S_up, keeping what the checks need.
    let n = roi.w * roi.h;
    let mut best_d = vec![u16::MAX; n];
    let mut sub = vec![f32::INFINITY; n];
    let mut conf = vec![0f32; n];
    let mut sum = vec![0u32; d_n];
    for i in 0..n {
        let x = roi.x0 + i % roi.w;
        let base = i * d_n;
        for d in 0..d_n {
            sum[d] = s_down[base + d] as u32 + s_up[base + d] as u32;
        }
        // Disparities whose right pixel falls outside the image are not candidates.
        let d_valid = (x as i64 - params.min_disparity as i64 + 1).clamp(0, d_n as i64) as usize;
        if d_valid == 0 {
            continue;
        }
        let (mut b, mut bv) = (0usize, u32::MAX);
        for (d, &v) in sum[..d_valid].iter().enumerate() {
            if v < bv {
                bv = v;
                b = d;
            }
        }
        let second = sum[..d_valid]
            .iter()
            .enumerate()
            .filter(|&(d, _)| d + 1 < b || d > b + 1)
            .map(|(_, &v)| v)
            .min()
            .unwrap_or(u32::MAX);
        let margin = if second == u32::MAX { 1.0 } else { (second - bv) as f32 / second.max(1) as f32 };
        if margin < params.uniqueness {
            continue;
        }
        let mut d_sub = b as f32;
        if b > 0 && b + 1 < d_valid {
            let (a, c) = (sum[b - 1] as f32, sum[b + 1] as f32);
            let denom = a - 2.0 * bv as f32 + c;
            if denom > 0.0 {
                d_sub += 0.5 * (a - c) / denom;
            }
        }
        best_d[i] = b as u16;
        sub[i] = d_sub + params.min_disparity as f32;
        conf[i] = margin.min(1.0);
    }

    if params.lr_max_diff >= 0.0 {
        left_right_check(&s_down, &s_up, roi, w, d_n, params, &mut sub);
    }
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

/// `C[(y·w + x)·D + d]` over the ROI; disparities whose right pixel is outside get the max cost.
fn cost_volume(cl: &[u64], cr: &[u64], w: usize, roi: Roi, d_min: i32, d_n: usize) -> Vec<u8> {
    let mut cost = vec![MAX_COST; roi.w * roi.h * d_n];
    for y in 0..roi.h {
        let row = (roi.y0 + y) * w;
        for x in 0..roi.w {
            let gx = roi.x0 + x;
            let l = cl[row + gx];
            let out = &mut cost[(y * roi.w + x) * d_n..][..d_n];
            for (d, c) in out.iter_mut().enumerate() {
                let xr = gx as i64 - d_min as i64 - d as i64;
                if xr < 0 {
                    break;
                }
                *c = (l ^ cr[row + xr as usize]).count_ones() as u8;
            }
        }
    }
    cost
}

/// One path update: `out[d] = C[d] + min(prev[d], prev[d±1] + P1, min_prev + P2) − min_prev`.
/// Returns `min_d out[d]`.
#[inline]
fn path_step(cost: &[u8], prev: &[u16], min_prev: u16, p1: u16, p2: u16, out: &mut [u16]) -> u16 {
    let d_n = out.len();
    let jump = min_prev.saturating_add(p2);
    let mut m = u16::MAX;
    for d in 0..d_n {
        let lo = if d > 0 { prev[d - 1] } else { u16::MAX };
        let hi = if d + 1 < d_n { prev[d + 1] } else { u16::MAX };
        let v = prev[d].min(lo.saturating_add(p1)).min(hi.saturating_add(p1)).min(jump);
        let v = cost[d] as u16 + v - min_prev;
        out[d] = v;
        m = m.min(v);
    }
    m
}

/// Aggregates the four paths arriving from above (`down`) or from below into one sum volume.
fn aggregate(cost: &[u8], roi: Roi, d_n: usize, params: &SgmParams, intensity: &dyn Fn(usize, usize) -> f32, down: bool) -> Vec<u16> {
    let (w, h) = (roi.w, roi.h);
    let mut s = vec![0u16; w * h * d_n];
    // Directions as (dx, dy) of the step from the predecessor to the pixel. The horizontal path is
    // scanned along the row; the others come from the previous row.
    let sy: isize = if down { 1 } else { -1 };
    let mut dirs: Vec<isize> = vec![0]; // dx of paths from the previous row
    if params.eight_paths {
        dirs.extend([1, -1]);
    }
    let p2_of = |a: f32, b: f32| -> u16 {
        let g = params.p2_gamma;
        let p2 = params.p2 as f32 * g / (g + (a - b).abs());
        (p2 as u16).max(params.p1 + 1)
    };
    let mut prev_rows: Vec<Vec<u16>> = vec![vec![0; w * d_n]; dirs.len()];
    let mut cur_rows: Vec<Vec<u16>> = vec![vec![0; w * d_n]; dirs.len()];
    let mut prev_min: Vec<Vec<u16>> = vec![vec![0; w]; dirs.len()];
    let mut cur_min: Vec<Vec<u16>> = vec![vec![0; w]; dirs.len()];
    let mut horiz = vec![0u16; d_n];
    let mut horiz_next = vec![0u16; d_n];
    for step in 0..h {
        let y = if down { step } else { h - 1 - step };
        let py = y as isize - sy;
        // Vertical and diagonal paths.
        for (k, &dx) in dirs.iter().enumerate() {
            for x in 0..w {
                let c = &cost[(y * w + x) * d_n..][..d_n];
                let out = &mut cur_rows[k][x * d_n..][..d_n];
                let px = x as isize - dx;
                let m = if step == 0 || px < 0 || px >= w as isize {
                    for (o, &ci) in out.iter_mut().zip(c) {
                        *o = ci as u16;
                    }
                    out.iter().copied().min().unwrap_or(0)
                } else {
                    let px = px as usize;
                    let p2 = p2_of(intensity(x, y), intensity(px, py as usize));
                    path_step(c, &prev_rows[k][px * d_n..][..d_n], prev_min[k][px], params.p1, p2, out)
                };
                cur_min[k][x] = m;
                let acc = &mut s[(y * w + x) * d_n..][..d_n];
                for (a, &o) in acc.iter_mut().zip(out.iter()) {
                    *a = a.saturating_add(o);
                }
            }
        }
        // Horizontal path: left-to-right in the downward pass, right-to-left in the upward one.
        let mut min_prev = 0u16;
        for i in 0..w {
            let x = if down { i } else { w - 1 - i };
            let c = &cost[(y * w + x) * d_n..][..d_n];
            if i == 0 {
                for (o, &ci) in horiz_next.iter_mut().zip(c) {
                    *o = ci as u16;
                }
                min_prev = horiz_next.iter().copied().min().unwrap_or(0);
            } else {
                let px = if down { x - 1 } else { x + 1 };
                let p2 = p2_of(intensity(x, y), intensity(px, y));
                min_prev = path_step(c, &horiz, min_prev, params.p1, p2, &mut horiz_next);
            }
            std::mem::swap(&mut horiz, &mut horiz_next);
            let acc = &mut s[(y * w + x) * d_n..][..d_n];
            for (a, &o) in acc.iter_mut().zip(horiz.iter()) {
                *a = a.saturating_add(o);
            }
        }
        std::mem::swap(&mut prev_rows, &mut cur_rows);
        std::mem::swap(&mut prev_min, &mut cur_min);
    }
    s
}

/// Invalidates left disparities that the right view does not confirm. The right view's disparity
/// at `xr` is `argmin_d S(xr + d, d)`, read from the same aggregated volume.
fn left_right_check(s_down: &[u16], s_up: &[u16], roi: Roi, w: usize, d_n: usize, params: &SgmParams, sub: &mut [f32]) {
    let d_min = params.min_disparity as i64;
    let mut right_d = vec![-1i64; w];
    for y in 0..roi.h {
        right_d.fill(-1);
        let mut right_best = vec![u32::MAX; w];
        for x in 0..roi.w {
            let gx = (roi.x0 + x) as i64;
            let base = (y * roi.w + x) * d_n;
            for d in 0..d_n {
                let xr = gx - d_min - d as i64;
                if xr < 0 {
                    break;
                }
                let v = s_down[base + d] as u32 + s_up[base + d] as u32;
                if v < right_best[xr as usize] {
                    right_best[xr as usize] = v;
                    right_d[xr as usize] = d as i64 + d_min;
                }
            }
        }
        for x in 0..roi.w {
            let i = y * roi.w + x;
            let d = sub[i];
            if !d.is_finite() {
                continue;
            }
            let xr = (roi.x0 + x) as i64 - d.round() as i64;
            let ok = xr >= 0 && right_d[xr as usize] >= 0 && (right_d[xr as usize] as f32 - d).abs() <= params.lr_max_diff;
            if !ok {
                sub[i] = f32::INFINITY;
            }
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

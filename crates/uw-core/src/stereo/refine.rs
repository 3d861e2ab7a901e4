//! Sub-pixel refinement of a disparity map on the images themselves: a slanted-window
//! Lucas-Kanade fit that any matcher's output goes through.
//!
//! # Model
//!
//! Both images are first normalised locally (each pixel minus the mean of its window, divided by
//! the window's standard deviation plus one grey level), which takes the place of a gain and an
//! offset between the views. For a left pixel `p` with disparity `D_p`, the window `w(p)`
//! (`(2r+1)²` pixels) is then warped into the right image along the disparity surface through
//! `D_p` with the local slope `g_p` and curvature `H_p` of the disparity field (from the
//! matcher's disparities: the least-squares plane of the window, and second differences of the
//! window means one window apart):
//!
//! `R(q − D_p − g_p·u − ½ uᵀH_p u − δ) ≈ L(q)`,  `u = q − p`,  `q ∈ w(p)`,
//!
//! solved for `δ` by Gauss-Newton; `D_p ← D_p + δ`. The right image is sampled with Catmull-Rom
//! cubic interpolation (value and derivative). The slope and curvature keep the fit unbiased on
//! surfaces that are not fronto-parallel: a constant-disparity window is biased towards its
//! texture-weighted centroid on a slanted surface, and by `½·c·E[u²]` on a curved one.
//!
//! # Speed
//!
//! Every window sum is a box filter of a per-pixel product: each neighbour `q` is sampled at its
//! own current disparity `D_q`, and the difference to the window's surface, `Δ_pq = D_p + g_p·u +
//! ½ uᵀH_p u − D_q`, enters to first order (`R(q − D_p − …) ≈ W_q − Δ_pq·G_q` with `W_q`, `G_q`
//! the right image and its derivative at `q − D_q`). An iteration costs eight box filters and
//! one cubic sample per pixel, whatever the window size; the surface fit (ten box filters) is
//! made once.
//!
//! # Leaving pixels alone
//!
//! A pixel keeps the matcher's disparity when its window is not a surface (the plane fit's RMS
//! residual exceeds [`RefineParams::max_plane_residual_px`]: a depth edge, an outlier), has too
//! little contrast or too few valid neighbours, or when the refined value would move farther
//! than [`RefineParams::max_shift_px`] from the matcher's.

use crate::error::{Error, Result};
use crate::pfm::FloatImage;
use image::GrayImage;
use rayon::prelude::*;

/// Parameters of [`refine_disparity`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefineParams {
    /// Window half-size `r` (the window is `(2r+1)²`).
    pub radius: usize,
    /// Gauss-Newton iterations.
    pub iterations: usize,
    /// Largest total move from the matcher's disparity, px; a pixel that would move farther keeps
    /// the matcher's value.
    pub max_shift_px: f32,
    /// Largest RMS residual of the window's disparity plane, px; above it the window straddles a
    /// depth edge or holds outliers and the pixel is left alone.
    pub max_plane_residual_px: f32,
    /// Smallest share of the window's pixels with a valid disparity.
    pub min_valid_fraction: f32,
    /// Smallest standard deviation of the left window, grey levels: below it the window has too
    /// little texture to fit.
    pub min_contrast: f32,
    /// Warp the window along the curvature of the disparity field as well as its slope.
    pub curvature: bool,
}

impl Default for RefineParams {
    fn default() -> Self {
        RefineParams {
            radius: 6,
            iterations: 2,
            max_shift_px: 1.0,
            max_plane_residual_px: 0.5,
            min_valid_fraction: 0.5,
            min_contrast: 2.0,
            curvature: true,
        }
    }
}

impl RefineParams {
    /// Checks the parameters; errors name the field.
    pub fn validate(&self) -> Result<()> {
        if !(1..=15).contains(&self.radius) {
            return Err(Error::invalid(
                "refine.radius",
                format!("must be 1..15 (6: a 13x13 window), got {}", self.radius),
            ));
        }
        if !(1..=50).contains(&self.iterations) {
            return Err(Error::invalid(
                "refine.iterations",
                format!("must be 1..50, got {}", self.iterations),
            ));
        }
        for (name, v) in [
            ("refine.max_shift_px", self.max_shift_px),
            ("refine.max_plane_residual_px", self.max_plane_residual_px),
            ("refine.min_contrast", self.min_contrast),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::invalid(name, format!("must be finite and >= 0, got {v}")));
            }
        }
        if !(self.min_valid_fraction.is_finite() && (0.0..=1.0).contains(&self.min_valid_fraction))
        {
            return Err(Error::invalid(
                "refine.min_valid_fraction",
                format!("must be in [0, 1], got {}", self.min_valid_fraction),
            ));
        }
        Ok(())
    }
}

/// What [`refine_disparity`] did.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct RefineStats {
    /// Pixels with a disparity on input.
    pub pixels: usize,
    /// Pixels whose disparity was refined.
    pub refined: usize,
    /// Left alone: the window is not a surface (plane residual too large).
    pub edge: usize,
    /// Left alone: too little texture or too few valid neighbours.
    pub weak: usize,
    /// Left alone: the refined value moved farther than the limit.
    pub moved_too_far: usize,
    /// Mean absolute change of the refined pixels, px.
    pub mean_abs_change_px: f64,
}

/// Catmull-Rom value and derivative of `row` at `x` (needs `1 <= floor(x) <= len - 3`).
#[inline]
fn cubic(row: &[f32], x: f32) -> (f32, f32) {
    let x0 = x.floor();
    let t = x - x0;
    let i = x0 as usize;
    let (p0, p1, p2, p3) = (row[i - 1], row[i], row[i + 1], row[i + 2]);
    let (t2, t3) = (t * t, t * t * t);
    let w0 = -0.5 * t3 + t2 - 0.5 * t;
    let w1 = 1.5 * t3 - 2.5 * t2 + 1.0;
    let w2 = -1.5 * t3 + 2.0 * t2 + 0.5 * t;
    let w3 = 0.5 * t3 - 0.5 * t2;
    let d0 = -1.5 * t2 + 2.0 * t - 0.5;
    let d1 = 4.5 * t2 - 5.0 * t;
    let d2 = -4.5 * t2 + 4.0 * t + 0.5;
    let d3 = 1.5 * t2 - t;
    (w0 * p0 + w1 * p1 + w2 * p2 + w3 * p3, d0 * p0 + d1 * p1 + d2 * p2 + d3 * p3)
}

/// The window sums (radius `r`, zero outside) of `value(i)` over a `w x h` grid, into `out`.
pub(crate) fn box_sums(
    w: usize,
    h: usize,
    r: usize,
    value: impl Fn(usize) -> f64,
    out: &mut [f64],
) {
    // Horizontal running sums of each row into a scratch grid, then vertical running sums of
    // whole rows into `out`.
    let mut hs = vec![0.0f64; w * h];
    let mut row = vec![0.0f64; w];
    for y in 0..h {
        for (x, v) in row.iter_mut().enumerate() {
            *v = value(y * w + x);
        }
        let mut acc: f64 = row[..r.min(w)].iter().sum();
        let hrow = &mut hs[y * w..(y + 1) * w];
        for x in 0..w {
            if x + r < w {
                acc += row[x + r];
            }
            hrow[x] = acc;
            if x >= r {
                acc -= row[x - r];
            }
        }
    }
    let mut acc = vec![0.0f64; w];
    for y in 0..r.min(h) {
        for (a, v) in acc.iter_mut().zip(&hs[y * w..(y + 1) * w]) {
            *a += v;
        }
    }
    for y in 0..h {
        if y + r < h {
            for (a, v) in acc.iter_mut().zip(&hs[(y + r) * w..(y + r + 1) * w]) {
                *a += v;
            }
        }
        out[y * w..(y + 1) * w].copy_from_slice(&acc);
        if y >= r {
            for (a, v) in acc.iter_mut().zip(&hs[(y - r) * w..(y - r + 1) * w]) {
                *a -= v;
            }
        }
    }
}

/// The window sums of several per-pixel products at once (one box filter per product, on the
/// pool); `product(c, i)` is product `c` at pixel `i`.
fn box_sums_of(
    w: usize,
    h: usize,
    r: usize,
    channels: usize,
    product: impl Fn(usize, usize) -> f64 + Sync,
) -> Vec<Vec<f64>> {
    (0..channels)
        .into_par_iter()
        .map(|c| {
            let mut out = vec![0.0; w * h];
            box_sums(w, h, r, |i| product(c, i), &mut out);
            out
        })
        .collect()
}

/// `image` normalised locally over windows of radius `r`: `(v − μ) / (σ + 1)` per pixel, and the
/// window standard deviations `σ`; `w x h` grid.
fn normalise(image: &[f32], w: usize, h: usize, r: usize) -> (Vec<f32>, Vec<f32>) {
    let s = box_sums_of(w, h, r, 3, |c, i| {
        let v = image[i] as f64;
        match c {
            0 => 1.0,
            1 => v,
            _ => v * v,
        }
    });
    let mut out = vec![0.0f32; w * h];
    let mut sd = vec![0.0f32; w * h];
    for i in 0..w * h {
        let n = s[0][i].max(1.0);
        let mean = s[1][i] / n;
        let var = (s[2][i] / n - mean * mean).max(0.0);
        sd[i] = var.sqrt() as f32;
        out[i] = ((image[i] as f64 - mean) / (var.sqrt() + 1.0)) as f32;
    }
    (out, sd)
}

/// The bounding box `[x0, y0, x1, y1)` of the finite disparities, grown by `margin`.
fn finite_box(d: &FloatImage, margin: usize) -> Option<[usize; 4]> {
    let (w, h) = (d.width() as usize, d.height() as usize);
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
    for (i, v) in d.as_raw().iter().enumerate() {
        if v.is_finite() {
            let (x, y) = (i % w, i / w);
            x0 = x0.min(x);
            y0 = y0.min(y);
            x1 = x1.max(x + 1);
            y1 = y1.max(y + 1);
        }
    }
    (x0 < x1).then(|| {
        [
            x0.saturating_sub(margin),
            y0.saturating_sub(margin),
            (x1 + margin).min(w),
            (y1 + margin).min(h),
        ]
    })
}

/// The disparity surface of each window: slope, curvature and whether it is a surface at all.
struct Surface {
    gx: Vec<f64>,
    gy: Vec<f64>,
    hxx: Vec<f64>,
    hyy: Vec<f64>,
    hxy: Vec<f64>,
    /// 0: usable, 1: not a surface (edge), 2: too few valid neighbours.
    state: Vec<u8>,
}

/// Fits each window's disparity plane (and, with `curvature`, the field's curvature) to `d`.
fn fit_surface(d: &[f32], bw: usize, bh: usize, params: &RefineParams) -> Surface {
    let r = params.radius;
    let area = ((2 * r + 1) * (2 * r + 1)) as f64;
    let min_n = (params.min_valid_fraction as f64 * area).max(6.0);
    // Coordinates relative to the box keep the moments small.
    let s = box_sums_of(bw, bh, r, 10, |c, i| {
        let dv = d[i];
        if !dv.is_finite() {
            return 0.0;
        }
        let (dv, x, y) = (dv as f64, (i % bw) as f64, (i / bw) as f64);
        match c {
            0 => 1.0,
            1 => dv,
            2 => x,
            3 => y,
            4 => x * x,
            5 => y * y,
            6 => x * y,
            7 => x * dv,
            8 => y * dv,
            _ => dv * dv,
        }
    });
    let n_all = bw * bh;
    let mut out = Surface {
        gx: vec![0.0; n_all],
        gy: vec![0.0; n_all],
        hxx: vec![0.0; n_all],
        hyy: vec![0.0; n_all],
        hxy: vec![0.0; n_all],
        state: vec![2; n_all],
    };
    let h = (2 * r + 1) as isize;
    let mean = |x: isize, y: isize| -> Option<f64> {
        if x < 0 || y < 0 || x >= bw as isize || y >= bh as isize {
            return None;
        }
        let j = y as usize * bw + x as usize;
        (s[0][j] >= min_n).then(|| s[1][j] / s[0][j])
    };
    for i in 0..n_all {
        let n = s[0][i];
        if !d[i].is_finite() || n < min_n {
            continue;
        }
        let (mx, my, md) = (s[2][i] / n, s[3][i] / n, s[1][i] / n);
        let sxx = s[4][i] - n * mx * mx;
        let syy = s[5][i] - n * my * my;
        let sxy = s[6][i] - n * mx * my;
        let sxd = s[7][i] - mx * s[1][i];
        let syd = s[8][i] - my * s[1][i];
        let det = sxx * syy - sxy * sxy;
        let (gx, gy) = if det > 1e-9 {
            ((syy * sxd - sxy * syd) / det, (sxx * syd - sxy * sxd) / det)
        } else {
            (0.0, 0.0)
        };
        let sdd = s[9][i] - n * md * md;
        let res = ((sdd - gx * sxd - gy * syd) / n).max(0.0);
        out.gx[i] = gx;
        out.gy[i] = gy;
        if res.sqrt() > params.max_plane_residual_px as f64 {
            out.state[i] = 1;
            continue;
        }
        out.state[i] = 0;
        if params.curvature {
            let (x, y) = ((i % bw) as isize, (i / bw) as isize);
            let h2 = (h * h) as f64;
            if let (Some(c), Some(xp), Some(xm), Some(yp), Some(ym)) =
                (mean(x, y), mean(x + h, y), mean(x - h, y), mean(x, y + h), mean(x, y - h))
            {
                out.hxx[i] = (xp - 2.0 * c + xm) / h2;
                out.hyy[i] = (yp - 2.0 * c + ym) / h2;
                if let (Some(a), Some(b), Some(cc), Some(dd)) =
                    (mean(x + h, y + h), mean(x + h, y - h), mean(x - h, y + h), mean(x - h, y - h))
                {
                    out.hxy[i] = (a - b - cc + dd) / (4.0 * h2);
                }
            }
        }
    }
    out
}

/// Refines `disparity` (left-to-right, `inf` where invalid, rectified left frame of `left`) in
/// place by the slanted-window fit of the module documentation; pixels without a disparity stay
/// without one. Deterministic whatever the number of threads.
pub fn refine_disparity(
    left: &GrayImage,
    right: &GrayImage,
    disparity: &mut FloatImage,
    params: &RefineParams,
) -> Result<RefineStats> {
    params.validate()?;
    let (wi, hi) = left.dimensions();
    if right.dimensions() != (wi, hi) || disparity.dimensions() != (wi, hi) {
        return Err(Error::Mismatch(format!(
            "refinement: left {}x{}, right {}x{} and disparity {}x{} must have one size",
            wi,
            hi,
            right.width(),
            right.height(),
            disparity.width(),
            disparity.height()
        )));
    }
    let r = params.radius;
    let Some([bx0, by0, bx1, by1]) = finite_box(disparity, r) else {
        return Ok(RefineStats::default());
    };
    let (bw, bh) = (bx1 - bx0, by1 - by0);
    let full_w = wi as usize;
    let in_box = |img: &[f32]| -> Vec<f32> {
        (by0..by1).flat_map(|y| img[y * full_w + bx0..y * full_w + bx1].iter().copied()).collect()
    };
    let left_f: Vec<f32> = left.as_raw().iter().map(|&v| v as f32).collect();
    let (ln, lsd) = normalise(&in_box(&left_f), bw, bh, r);
    // The right image over the box's rows, whole width (the matches lie left of the box).
    let right_band: Vec<f32> =
        right.as_raw()[by0 * full_w..by1 * full_w].iter().map(|&v| v as f32).collect();
    let (rn, _) = normalise(&right_band, full_w, bh, r);
    let d0 = in_box(disparity.as_raw());
    let mut d = d0.clone();
    let surface = fit_surface(&d0, bw, bh, params);
    // Per pixel: 0 refined, 1 edge, 2 weak.
    let mut state: Vec<u8> = (0..bw * bh)
        .map(|i| match surface.state[i] {
            0 if lsd[i] < params.min_contrast => 2,
            s => s,
        })
        .collect();
    for _ in 0..params.iterations {
        // The right image and its derivative at each pixel's own current disparity.
        let samples: Vec<Option<(f32, f32)>> = (0..bw * bh)
            .into_par_iter()
            .map(|i| {
                let dv = d[i];
                let xr = (bx0 + i % bw) as f32 - dv;
                if !(dv.is_finite() && xr >= 1.0 && xr < full_w as f32 - 3.0) {
                    return None;
                }
                let y = i / bw;
                Some(cubic(&rn[y * full_w..(y + 1) * full_w], xr))
            })
            .collect();
        let s = box_sums_of(bw, bh, r, 8, |c, i| {
            let Some((wv, gv)) = samples[i] else { return 0.0 };
            let (g, x, y) = (gv as f64, (i % bw) as f64, (i / bw) as f64);
            let gg = g * g;
            match c {
                0 => g * (wv as f64 - ln[i] as f64),
                1 => gg,
                2 => gg * x,
                3 => gg * y,
                4 => gg * d[i] as f64,
                5 => gg * x * x,
                6 => gg * y * y,
                _ => gg * x * y,
            }
        });
        let updates: Vec<Option<f32>> = (0..bw * bh)
            .into_par_iter()
            .map(|i| {
                if state[i] != 0 || samples[i].is_none() {
                    return None;
                }
                let (sgg, sx, sy) = (s[1][i], s[2][i], s[3][i]);
                if sgg.is_nan() || sgg <= 1e-6 {
                    return None;
                }
                let (px, py, dp) = ((i % bw) as f64, (i / bw) as f64, d[i] as f64);
                let (gx, gy) = (surface.gx[i], surface.gy[i]);
                let (hxx, hyy, hxy) = (surface.hxx[i], surface.hyy[i], surface.hxy[i]);
                // Σ Δ·G² with Δ_q = D_p + g·u + ½ uᵀHu − D_q, u = q − p.
                let ux = sx - px * sgg;
                let uy = sy - py * sgg;
                let uxx = s[5][i] - 2.0 * px * sx + px * px * sgg;
                let uyy = s[6][i] - 2.0 * py * sy + py * py * sgg;
                let uxy = s[7][i] - px * sy - py * sx + px * py * sgg;
                let dgg = dp * sgg + gx * ux + gy * uy + 0.5 * (hxx * uxx + hyy * uyy) + hxy * uxy
                    - s[4][i];
                let delta = (s[0][i] - dgg) / sgg;
                delta.is_finite().then(|| delta.clamp(-0.5, 0.5) as f32)
            })
            .collect();
        for (i, u) in updates.into_iter().enumerate() {
            match u {
                Some(delta) => d[i] += delta,
                None if state[i] == 0 && d[i].is_finite() => state[i] = 2,
                None => {}
            }
        }
    }
    let mut stats = RefineStats::default();
    let mut change = 0.0f64;
    let raw: &mut [f32] = disparity;
    for i in 0..bw * bh {
        if !d0[i].is_finite() {
            continue;
        }
        stats.pixels += 1;
        let out = &mut raw[(by0 + i / bw) * full_w + bx0 + i % bw];
        match state[i] {
            1 => stats.edge += 1,
            2 => stats.weak += 1,
            _ if (d[i] - d0[i]).abs() > params.max_shift_px => stats.moved_too_far += 1,
            _ => {
                stats.refined += 1;
                change += (d[i] - d0[i]).abs() as f64;
                *out = d[i];
            }
        }
    }
    stats.mean_abs_change_px = if stats.refined > 0 { change / stats.refined as f64 } else { 0.0 };
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A band-limited texture: a sum of sinusoids (exact at any sub-pixel position), grey levels.
    fn texture(x: f64, y: f64, seed: u64) -> f64 {
        let mut v = 128.0;
        let mut s = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        for _ in 0..24 {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            let fx = ((s >> 33) % 1000) as f64 / 1000.0 * 0.9 + 0.05;
            let fy = ((s >> 13) % 1000) as f64 / 1000.0 * 0.9 - 0.45;
            let ph = ((s >> 43) % 1000) as f64 / 1000.0 * std::f64::consts::TAU;
            v += 9.0 * (fx * x + fy * y + ph).sin();
        }
        v.clamp(0.0, 255.0)
    }

    /// The pair seen with disparity `d(x, y)` (left-to-right): right(x − d, y) = left(x, y).
    fn pair(w: u32, h: u32, d: impl Fn(f64, f64) -> f64) -> (GrayImage, GrayImage, FloatImage) {
        let left = GrayImage::from_fn(w, h, |x, y| {
            image::Luma([texture(x as f64, y as f64, 1).round() as u8])
        });
        // right(u) = left(x) where u = x − d(x): for a slowly varying d, x ≈ u + d(u + d(u)).
        let right = GrayImage::from_fn(w, h, |u, y| {
            let (u, y) = (u as f64, y as f64);
            let mut x = u + d(u, y);
            for _ in 0..5 {
                x = u + d(x, y);
            }
            image::Luma([texture(x, y, 1).round() as u8])
        });
        let truth = FloatImage::from_fn(w, h, |x, y| image::Luma([d(x as f64, y as f64) as f32]));
        (left, right, truth)
    }

    fn errors(est: &FloatImage, truth: &FloatImage, margin: u32) -> Vec<f64> {
        let (w, h) = est.dimensions();
        let mut e = Vec::new();
        for y in margin..h - margin {
            for x in margin..w - margin {
                let (a, b) = (est.get_pixel(x, y).0[0], truth.get_pixel(x, y).0[0]);
                if a.is_finite() && b.is_finite() {
                    e.push((a - b) as f64);
                }
            }
        }
        e
    }

    /// Property: a texture shifted by a known sub-pixel amount comes back within 0.02 px (mean
    /// absolute error) from whole-pixel starts, for shifts across a pixel.
    #[test]
    fn known_subpixel_shifts_come_back_within_0_02_px() {
        for shift in [10.0, 10.13, 10.25, 10.5, 10.71, 10.9] {
            let (l, r, t) = pair(96, 64, |_, _| shift);
            let mut d = FloatImage::from_fn(96, 64, |x, _| {
                image::Luma([if x > 20 { (shift as f32).round() } else { f32::INFINITY }])
            });
            let stats = refine_disparity(&l, &r, &mut d, &RefineParams::default()).unwrap();
            let e = errors(&d, &t, 8);
            let mae = e.iter().map(|v| v.abs()).sum::<f64>() / e.len() as f64;
            assert!(mae < 0.02, "shift {shift}: mean |error| {mae:.4} px ({stats:?})");
            assert!(stats.refined > stats.pixels / 2, "{stats:?}");
        }
    }

    /// Property: on a slanted plane (disparity 20 + 0.05 x + 0.02 y) started from the truth
    /// rounded to whole pixels (the worst peak-locking), the refined disparities' fractional parts
    /// are flat: every one of 10 bins holds 10 % ± 3 % of the pixels, and the mean |error| is
    /// below 0.05 px (the start's is 0.25 px; what is left is the 8-bit images' quantisation,
    /// measured 0.035 px).
    #[test]
    fn fractional_parts_on_a_slanted_plane_come_out_flat() {
        let plane = |x: f64, y: f64| 20.0 + 0.05 * x + 0.02 * y;
        let (l, r, t) = pair(200, 120, plane);
        let mut d = FloatImage::from_fn(200, 120, |x, y| {
            image::Luma([if x > 40 {
                (plane(x as f64, y as f64) as f32).round()
            } else {
                f32::INFINITY
            }])
        });
        refine_disparity(&l, &r, &mut d, &RefineParams::default()).unwrap();
        let (w, h) = d.dimensions();
        let mut bins = [0usize; 10];
        let mut n = 0;
        for y in 8..h - 8 {
            for x in 48..w - 8 {
                let v = d.get_pixel(x, y).0[0];
                bins[((v - v.floor()) * 10.0).clamp(0.0, 9.0) as usize] += 1;
                n += 1;
            }
        }
        for (k, b) in bins.iter().enumerate() {
            let share = *b as f64 / n as f64;
            assert!((share - 0.1).abs() < 0.03, "bin {k}: {share:.3} of the pixels ({bins:?})");
        }
        let e = errors(&d, &t, 8);
        let mae = e.iter().map(|v| v.abs()).sum::<f64>() / e.len() as f64;
        assert!(mae < 0.05, "mean |error| {mae:.4} px");
    }

    /// Property: no pixel moves by more than `max_shift_px`, pixels without a disparity stay
    /// without one, and a start farther than the limit from any fit is left alone.
    #[test]
    fn refinement_never_moves_a_pixel_beyond_its_limit() {
        let (l, r, _) = pair(96, 64, |_, _| 12.4);
        let start = FloatImage::from_fn(96, 64, |x, y| {
            image::Luma([match (x + 3 * y) % 7 {
                0 => f32::INFINITY,
                k => 12.0 + 0.3 * k as f32,
            }])
        });
        for limit in [0.1f32, 0.5, 1.0] {
            let mut d = start.clone();
            refine_disparity(
                &l,
                &r,
                &mut d,
                &RefineParams { max_shift_px: limit, ..Default::default() },
            )
            .unwrap();
            for (a, b) in d.as_raw().iter().zip(start.as_raw()) {
                assert_eq!(a.is_finite(), b.is_finite());
                if a.is_finite() {
                    assert!((a - b).abs() <= limit + 1e-6, "moved {} > {limit}", (a - b).abs());
                }
            }
        }
    }

    /// A depth edge (two planes 6 px apart) leaves the pixels whose window straddles it alone,
    /// and bad parameters and sizes are errors naming them.
    #[test]
    fn depth_edges_are_left_alone_and_bad_input_is_refused() {
        let step = |x: f64, _y: f64| if x < 48.0 { 10.3 } else { 16.6 };
        let (l, r, _) = pair(96, 64, step);
        let start = FloatImage::from_fn(96, 64, |x, y| {
            image::Luma([step(x as f64, y as f64).round() as f32])
        });
        let mut d = start.clone();
        let stats = refine_disparity(&l, &r, &mut d, &RefineParams::default()).unwrap();
        assert!(stats.edge > 0, "{stats:?}");
        for y in 10..54 {
            for x in 46..50 {
                assert_eq!(
                    d.get_pixel(x, y).0[0],
                    start.get_pixel(x, y).0[0],
                    "edge pixel ({x}, {y}) moved"
                );
            }
        }
        let e = refine_disparity(&l, &r, &mut d, &RefineParams { radius: 0, ..Default::default() })
            .unwrap_err()
            .to_string();
        assert!(e.contains("refine.radius"), "{e}");
        let mut small = FloatImage::new(8, 8);
        assert!(refine_disparity(&l, &r, &mut small, &RefineParams::default()).is_err());
    }

    /// The result does not depend on the number of threads.
    #[test]
    fn deterministic_across_thread_counts() {
        let (l, r, _) = pair(80, 48, |x, _| 9.0 + 0.03 * x);
        let start =
            FloatImage::from_fn(80, 48, |x, _| image::Luma([(9.0 + 0.03 * x as f32).round()]));
        let run = |threads| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| {
                let mut d = start.clone();
                refine_disparity(&l, &r, &mut d, &RefineParams::default()).unwrap();
                d
            })
        };
        assert_eq!(run(1).as_raw(), run(3).as_raw());
    }
}

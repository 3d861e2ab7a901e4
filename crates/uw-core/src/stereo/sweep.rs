//! The exact-refraction plane sweep (`--matcher sweep`): the refractive multi-view stereo of
//! `aquamvs` and its kind (NCC over depth hypotheses along the refracted rays, both views, a
//! consistency check) inside uw, so that it and the rectified matchers meet on the same scenes.
//!
//! For every pixel `p` of the reference view (the rectified left image; the right one for the
//! consistency check) and every hypothesis, a plane `z = z_k` in the reference camera's frame:
//!
//! 1. the pixel's ray: `p` back to the raw image ([`StereoRectification::unrectify_point`]), then
//!    through the housing's port into the water ([`Housing::backproject`], exact);
//! 2. its point on the plane, into the other camera's frame and through that camera's port
//!    ([`Housing::project`], the exact refracted path) to a raw pixel, then to the other view's
//!    rectified pixel `s_k(p)`, which may leave the row (the rectification's vertical offset);
//! 3. the zero-mean normalised cross-correlation of the `(2r+1)²` window around `p` with the
//!    other view sampled (bilinear) at `s_k` of each window pixel.
//!
//! The best hypothesis, refined by a parabola through its neighbours' scores, gives the match
//! `s(p)`: a disparity `p.x − s.x` and the vertical offset `s.y − p.y`
//! ([`DisparityResult::vertical`]), so exact triangulation intersects exactly the rays the
//! sweep compared. Pixels whose best score is below [`SweepParams::min_score`], whose window is
//! too flat, whose best hypothesis is an end of the range, or whose match in the other view does
//! not match back within [`SweepParams::consistency_px`] are left empty.
//!
//! Working in the rectified grids instead of the raw images changes only the resampling: the
//! correspondences come from the exact model, not from the rectification's central
//! approximation, so a rig whose rectification is poor (strong refraction away from the
//! calibration depth, wide fields of view) is matched as well as one whose is good.
//!
//! The exact projection is a 1-D root solve per point, too slow for every pixel and hypothesis;
//! it is evaluated on a grid of nodes every [`SweepParams::grid_step_px`] pixels at
//! [`SweepParams::control_depths`] depths, interpolated by a cubic in inverse depth (the
//! positions are nearly linear in it) and bilinearly between nodes (tested below: within
//! 0.01 px of the exact positions on the strongly refracting `tank` rig). Hypotheses are spaced
//! [`SweepParams::step_px`] apart in the rectified disparity (uniformly in inverse depth). Bands
//! of rows run on the shared pool; every output depends on its own pixel only, so the result does
//! not depend on the number of threads.

use super::DisparityResult;
use crate::camera::CameraModel;
use crate::error::{Error, Result};
use crate::pfm::FloatImage;
use crate::rectify::{Side, StereoRectification};
use crate::rig::PhysicalRig;
use image::GrayImage;
use nalgebra::{Isometry3, Vector2};

/// Parameters of [`plane_sweep`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SweepParams {
    /// Window half-size `r` (the window is `(2r+1)²`; 5: aquamvs' 11x11).
    pub window_radius: usize,
    /// Spacing of the depth hypotheses in rectified disparity, px.
    pub step_px: f32,
    /// Smallest normalised cross-correlation of a kept match.
    pub min_score: f32,
    /// Smallest standard deviation of the reference window, grey levels.
    pub min_texture: f32,
    /// Largest distance, px, between a pixel and where its match's own match lands back in the
    /// reference view; `0` turns the consistency check (and the second sweep) off.
    pub consistency_px: f32,
    /// Spacing of the nodes at which the exact projection is evaluated, px.
    pub grid_step_px: usize,
    /// Depths at which the exact projection is evaluated per node (the rest is interpolated).
    pub control_depths: usize,
}

impl Default for SweepParams {
    fn default() -> Self {
        SweepParams {
            window_radius: 5,
            step_px: 1.0,
            min_score: 0.8,
            min_texture: 2.0,
            consistency_px: 1.0,
            grid_step_px: 8,
            control_depths: 9,
        }
    }
}

impl SweepParams {
    /// Checks the parameters; errors name the field.
    pub fn validate(&self) -> Result<()> {
        if !(1..=15).contains(&self.window_radius) {
            return Err(Error::invalid(
                "sweep.window_radius",
                format!("must be 1..15 (5: an 11x11 window), got {}", self.window_radius),
            ));
        }
        if !(self.step_px.is_finite() && self.step_px >= 0.05 && self.step_px <= 4.0) {
            return Err(Error::invalid(
                "sweep.step_px",
                format!("must be in [0.05, 4] px, got {}", self.step_px),
            ));
        }
        if !(self.min_score.is_finite() && (-1.0..=1.0).contains(&self.min_score)) {
            return Err(Error::invalid(
                "sweep.min_score",
                format!("must be in [-1, 1], got {}", self.min_score),
            ));
        }
        for (name, v) in
            [("sweep.min_texture", self.min_texture), ("sweep.consistency_px", self.consistency_px)]
        {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::invalid(name, format!("must be finite and >= 0, got {v}")));
            }
        }
        if !(1..=64).contains(&self.grid_step_px) {
            return Err(Error::invalid(
                "sweep.grid_step_px",
                format!("must be 1..64, got {}", self.grid_step_px),
            ));
        }
        if !(4..=64).contains(&self.control_depths) {
            return Err(Error::invalid(
                "sweep.control_depths",
                format!("must be 4..64, got {}", self.control_depths),
            ));
        }
        Ok(())
    }
}

/// The hypotheses: rectified disparities `d0 + k·step`, `k < count`, and their depths.
#[derive(Debug, Clone, Copy)]
struct Hypotheses {
    d0: f64,
    step: f64,
    count: usize,
}

/// Where each pixel of one rectified view (the reference) finds its match in the other, per
/// hypothesis: the other view's rectified position at nodes every `step` px.
struct Table {
    step: usize,
    nx: usize,
    k: usize,
    /// `[(iy·nx + ix)·k + hypothesis]`; NaN where the ray or the projection fails.
    xy: Vec<[f32; 2]>,
}

impl Table {
    fn build(
        phys: &PhysicalRig,
        rect: &StereoRectification,
        reference: Side,
        hyps: &Hypotheses,
        params: &SweepParams,
    ) -> Table {
        let (w, h) = (rect.left.width as usize, rect.left.height as usize);
        let step = params.grid_step_px;
        let (nx, ny) = ((w - 1).div_ceil(step) + 1, (h - 1).div_ceil(step) + 1);
        let (housing, other_housing, other_side, other_from_ref): (_, _, _, Isometry3<f64>) =
            match reference {
                Side::Left => {
                    (&phys.left, &phys.right, Side::Right, phys.left_from_right.inverse())
                }
                Side::Right => (&phys.right, &phys.left, Side::Left, phys.left_from_right),
            };
        let j = params.control_depths;
        // Control hypotheses (fractional indices), evenly spread over the range.
        let last = (hyps.count - 1) as f64;
        let control: Vec<f64> = (0..j).map(|i| last * i as f64 / (j - 1) as f64).collect();
        let depth = |k: f64| rect.depth_from_disparity(hyps.d0 + hyps.step * k);
        let nodes: Vec<(usize, usize)> =
            (0..ny).flat_map(|iy| (0..nx).map(move |ix| (ix, iy))).collect();
        let k = hyps.count;
        let per_node = crate::par::par_map(&nodes, |&(ix, iy)| {
            let mut out = vec![[f32::NAN; 2]; k];
            let p = Vector2::new((ix * step) as f64, (iy * step) as f64);
            let Some(ray) =
                rect.unrectify_point(reference, p).and_then(|raw| housing.backproject(raw))
            else {
                return out;
            };
            let at = |z: f64| -> Option<Vector2<f64>> {
                if ray.dir.z <= 0.0 {
                    return None;
                }
                let t = (z - ray.origin.z) / ray.dir.z;
                if t <= 0.0 {
                    return None;
                }
                let x = other_from_ref.transform_point(&ray.at(t).into()).coords;
                let raw = other_housing.project(&x)?;
                rect.rectify_point(other_side, raw)
            };
            let ctrl: Vec<Option<Vector2<f64>>> = control.iter().map(|&c| at(depth(c))).collect();
            for (kk, o) in out.iter_mut().enumerate() {
                // Cubic (Lagrange) through the four control points around the hypothesis.
                let u = kk as f64 / last * (j - 1) as f64;
                let i0 = (u.floor() as isize - 1).clamp(0, j as isize - 4) as usize;
                let mut acc = Vector2::zeros();
                let mut ok = true;
                for a in 0..4 {
                    let mut wa = 1.0;
                    for b in 0..4 {
                        if a != b {
                            wa *= (u - (i0 + b) as f64) / (a as f64 - b as f64);
                        }
                    }
                    match ctrl[i0 + a] {
                        Some(c) => acc += c * wa,
                        None => ok = false,
                    }
                }
                if ok {
                    *o = [acc.x as f32, acc.y as f32];
                }
            }
            out
        });
        debug_assert_eq!(per_node.len(), nx * ny);
        Table { step, nx, k, xy: per_node.into_iter().flatten().collect() }
    }

    #[inline]
    fn node(&self, ix: usize, iy: usize, kk: usize) -> [f32; 2] {
        self.xy[(iy * self.nx + ix) * self.k + kk]
    }

    /// The other view's position for reference pixel `(x, y)` at fractional hypothesis `kf`.
    fn at(&self, x: usize, y: usize, kf: f32) -> [f32; 2] {
        let s = self.step;
        let (ix, fx) = (x / s, (x % s) as f32 / s as f32);
        let (iy, fy) = (y / s, (y % s) as f32 / s as f32);
        let k0 = (kf.floor().max(0.0) as usize).min(self.k - 2);
        let fk = kf - k0 as f32;
        let mut out = [0.0f32; 2];
        for (dk, wk) in [(0, 1.0 - fk), (1, fk)] {
            for (dy, wy) in [(0, 1.0 - fy), (1, fy)] {
                for (dx, wx) in [(0, 1.0 - fx), (1, fx)] {
                    let wgt = wk * wy * wx;
                    if wgt == 0.0 {
                        continue;
                    }
                    let n = self.node(ix + dx, iy + dy, k0 + dk);
                    out[0] += wgt * n[0];
                    out[1] += wgt * n[1];
                }
            }
        }
        out
    }
}

/// A box `[x0, x1) x [y0, y1)` of a grid.
#[derive(Debug, Clone, Copy)]
struct Area {
    x0: usize,
    x1: usize,
    y0: usize,
    y1: usize,
}

/// One view's sweep: per pixel of the grid the fractional best hypothesis (NaN: none) and its
/// score.
struct ViewSweep {
    k: Vec<f32>,
    score: Vec<f32>,
}

/// Window sums (radius `r`, the image's zero outside) of `value` over a `w x h` grid: the
/// refine stage's box filter.
fn window_sums(w: usize, h: usize, r: usize, value: impl Fn(usize) -> f64) -> Vec<f64> {
    let mut out = vec![0.0f64; w * h];
    super::refine::box_sums(w, h, r, value, &mut out);
    out
}

/// Bilinear sample of `img` (`w x h`) at `(u, v)`, clamped to the image; 0 for a NaN position.
#[inline]
fn sample(img: &[f32], w: usize, h: usize, u: f32, v: f32) -> f32 {
    if !(u.is_finite() && v.is_finite()) {
        return 0.0;
    }
    let u = u.clamp(0.0, (w - 1) as f32 - 1e-3);
    let v = v.clamp(0.0, (h - 1) as f32 - 1e-3);
    let (x0, y0) = (u as usize, v as usize);
    let (fx, fy) = (u - x0 as f32, v - y0 as f32);
    let i = y0 * w + x0;
    let top = img[i] + fx * (img[i + 1] - img[i]);
    let bot = img[i + w] + fx * (img[i + w + 1] - img[i + w]);
    top + fy * (bot - top)
}

/// The sweep of one reference view over `area` (pixels outside `mask`, when given, get none).
#[allow(clippy::too_many_arguments)]
fn sweep_view(
    reference: &[f32],
    other: &[f32],
    (w, h): (usize, usize),
    table: &Table,
    area: Area,
    mask: Option<&[u8]>,
    params: &SweepParams,
) -> ViewSweep {
    let r = params.window_radius;
    let kn = table.k;
    // The reference's window moments (sums over the window inside the image).
    let sl = window_sums(w, h, r, |i| reference[i] as f64);
    let sll = window_sums(w, h, r, |i| (reference[i] as f64).powi(2));
    let count = |x: usize, y: usize| {
        let cx = (x + r).min(w - 1) - x.saturating_sub(r) + 1;
        let cy = (y + r).min(h - 1) - y.saturating_sub(r) + 1;
        (cx * cy) as f64
    };
    // Columns whose products the windows need.
    let (ex0, ex1) = (area.x0.saturating_sub(r), (area.x1 + r).min(w));
    let ew = ex1 - ex0;
    let step = table.step;
    let col_node: Vec<(usize, f32)> =
        (ex0..ex1).map(|x| (x / step, (x % step) as f32 / step as f32)).collect();
    let (nx0, nx1) = (ex0 / step, ((ex1 - 1) / step + 1).min(table.nx - 1));

    const BAND: usize = 32;
    let bands: Vec<(usize, usize)> =
        (area.y0..area.y1).step_by(BAND).map(|y0| (y0, (y0 + BAND).min(area.y1))).collect();
    let results = crate::par::par_map(&bands, |&(y0, y1)| {
        let (ey0, ey1) = (y0.saturating_sub(r), (y1 + r).min(h));
        let eh = ey1 - ey0;
        let bw = area.x1 - area.x0;
        let n = (y1 - y0) * bw;
        let mut best = vec![f32::NEG_INFINITY; n];
        let mut best_k = vec![usize::MAX; n];
        let mut prev = vec![f32::NAN; n];
        let mut next = vec![f32::NAN; n];
        let mut last = vec![f32::NAN; n];
        let mut hsum = vec![[0.0f32; 3]; eh * ew];
        let mut vals = vec![[0.0f32; 3]; ew];
        let mut nodes = vec![[0.0f32; 2]; table.nx];
        let mut acc = vec![[0.0f64; 3]; ew];
        let active: Vec<bool> = (y0..y1)
            .flat_map(|y| (area.x0..area.x1).map(move |x| mask.is_none_or(|m| m[y * w + x] != 0)))
            .collect();
        for kk in 0..kn {
            for (j, yy) in (ey0..ey1).enumerate() {
                let (iy, fy) = (yy / step, (yy % step) as f32 / step as f32);
                for (ix, node) in nodes.iter_mut().enumerate().take(nx1 + 1).skip(nx0) {
                    let a = table.node(ix, iy, kk);
                    let b = if fy > 0.0 { table.node(ix, iy + 1, kk) } else { a };
                    *node = [a[0] + fy * (b[0] - a[0]), a[1] + fy * (b[1] - a[1])];
                }
                let row = &reference[yy * w..(yy + 1) * w];
                for (c, v) in vals.iter_mut().enumerate() {
                    let (ix, fx) = col_node[c];
                    let a = nodes[ix];
                    let s = if fx > 0.0 {
                        let b = nodes[ix + 1];
                        [a[0] + fx * (b[0] - a[0]), a[1] + fx * (b[1] - a[1])]
                    } else {
                        a
                    };
                    let o = sample(other, w, h, s[0], s[1]);
                    *v = [o, o * o, o * row[ex0 + c]];
                }
                // Horizontal window sums of the three products along the row: column c's
                // window is [c − r, c + r] of `vals`, cut to its ends (the image's edges, or
                // columns no area pixel's window reaches).
                let hrow = &mut hsum[j * ew..(j + 1) * ew];
                let mut a = [0.0f64; 3];
                let mut hi = r.min(ew - 1);
                for v in &vals[..=hi] {
                    for ch in 0..3 {
                        a[ch] += v[ch] as f64;
                    }
                }
                for (c, out) in hrow.iter_mut().enumerate() {
                    if c + r < ew && c + r > hi {
                        hi = c + r;
                        for ch in 0..3 {
                            a[ch] += vals[hi][ch] as f64;
                        }
                    }
                    if c > r {
                        for ch in 0..3 {
                            a[ch] -= vals[c - r - 1][ch] as f64;
                        }
                    }
                    *out = [a[0] as f32, a[1] as f32, a[2] as f32];
                }
            }
            // Vertical window sums for the band's rows, and the scores.
            acc.iter_mut().for_each(|a| *a = [0.0; 3]);
            let first = y0.saturating_sub(r) - ey0;
            let first_end = (y0 + r).min(h - 1) - ey0;
            for j in first..=first_end {
                for (a, v) in acc.iter_mut().zip(&hsum[j * ew..(j + 1) * ew]) {
                    for ch in 0..3 {
                        a[ch] += v[ch] as f64;
                    }
                }
            }
            let (mut lo, mut hi) = (first, first_end);
            for y in y0..y1 {
                let (s, e) = (y.saturating_sub(r) - ey0, (y + r).min(h - 1) - ey0);
                while hi < e {
                    hi += 1;
                    for (a, v) in acc.iter_mut().zip(&hsum[hi * ew..(hi + 1) * ew]) {
                        for ch in 0..3 {
                            a[ch] += v[ch] as f64;
                        }
                    }
                }
                while lo < s {
                    for (a, v) in acc.iter_mut().zip(&hsum[lo * ew..(lo + 1) * ew]) {
                        for ch in 0..3 {
                            a[ch] -= v[ch] as f64;
                        }
                    }
                    lo += 1;
                }
                let base = (y - y0) * bw;
                for x in area.x0..area.x1 {
                    let i = base + x - area.x0;
                    if !active[i] {
                        continue;
                    }
                    let g = y * w + x;
                    let nn = count(x, y);
                    let [sr, srr, slr] = acc[x - ex0];
                    let var_l = sll[g] - sl[g] * sl[g] / nn;
                    let var_r = srr - sr * sr / nn;
                    let den = var_l * var_r;
                    let score = if den > 1e-9 {
                        ((slr - sl[g] * sr / nn) / den.sqrt()) as f32
                    } else {
                        -1.0
                    };
                    if score > best[i] {
                        best[i] = score;
                        best_k[i] = kk;
                        prev[i] = last[i];
                        next[i] = f32::NAN;
                    } else if best_k[i].wrapping_add(1) == kk {
                        next[i] = score;
                    }
                    last[i] = score;
                }
            }
        }
        // The fractional best hypothesis: a parabola through the best and its neighbours.
        let kf: Vec<f32> = (0..n)
            .map(|i| {
                let (p, b, q) = (prev[i], best[i], next[i]);
                if !active[i] || best_k[i] == 0 || best_k[i] + 1 >= kn || !p.is_finite() {
                    return f32::NAN;
                }
                let curv = p - 2.0 * b + q;
                let off = if curv < 0.0 { (0.5 * (p - q) / curv).clamp(-0.5, 0.5) } else { 0.0 };
                best_k[i] as f32 + off
            })
            .collect();
        (kf, best)
    });
    let mut out = ViewSweep { k: vec![f32::NAN; w * h], score: vec![f32::NEG_INFINITY; w * h] };
    for (&(y0, y1), (kf, best)) in bands.iter().zip(results) {
        let bw = area.x1 - area.x0;
        for y in y0..y1 {
            let src = (y - y0) * bw;
            let dst = y * w + area.x0;
            out.k[dst..dst + bw].copy_from_slice(&kf[src..src + bw]);
            out.score[dst..dst + bw].copy_from_slice(&best[src..src + bw]);
        }
    }
    // Flat windows give no match.
    let min_var = (params.min_texture as f64).powi(2);
    for y in area.y0..area.y1 {
        for x in area.x0..area.x1 {
            let g = y * w + x;
            let nn = count(x, y);
            if (sll[g] / nn - (sl[g] / nn).powi(2)) < min_var {
                out.k[g] = f32::NAN;
            }
        }
    }
    out
}

/// The exact-refraction plane sweep of a rectified pair of `phys` (see the module
/// documentation): disparities `range = (min, count)` as the other matchers take them, the
/// left `mask` (non-zero = match) when known. The result's [`DisparityResult::vertical`] holds
/// each match's vertical offset; the confidence is the normalised cross-correlation clamped to
/// `[0, 1]`.
pub fn plane_sweep(
    left: &GrayImage,
    right: &GrayImage,
    phys: &PhysicalRig,
    rect: &StereoRectification,
    range: (i32, u32),
    mask: Option<&GrayImage>,
    params: &SweepParams,
) -> Result<DisparityResult> {
    params.validate()?;
    super::check_pair(left, right, range.0, range.1)?;
    let (w, h) = (left.width() as usize, left.height() as usize);
    if (rect.left.width as usize, rect.left.height as usize) != (w, h) {
        return Err(Error::Mismatch(format!(
            "the sweep's images are {w}x{h} but the rectification is {}x{}; rectify with the rig for this resolution",
            rect.left.width, rect.left.height
        )));
    }
    let r = params.window_radius;
    if w < 2 * r + 2 || h < 2 * r + 2 {
        return Err(Error::invalid(
            "images",
            format!("{w}x{h} is smaller than the sweep's {0}x{0} window", 2 * r + 1),
        ));
    }
    if let Some(m) = mask
        && m.dimensions() != left.dimensions()
    {
        return Err(Error::Mismatch(format!(
            "the sweep's mask is {}x{} but the images are {w}x{h}",
            m.width(),
            m.height()
        )));
    }
    // Hypotheses in front of the cameras only (positive depth).
    let d_inf = rect.left.cx - rect.right.cx;
    let d_lo = (range.0 as f64).max(d_inf + 0.5);
    let d_hi = (range.0 + range.1 as i32 - 1) as f64;
    if d_hi <= d_lo + params.step_px as f64 {
        return Err(Error::invalid(
            "disparity range",
            format!(
                "[{}, {d_hi}] holds no depths in front of the cameras; widen the depth range",
                range.0
            ),
        ));
    }
    let step = params.step_px as f64;
    let hyps = Hypotheses { d0: d_lo, step, count: ((d_hi - d_lo) / step).floor() as usize + 1 };
    let to_f32 =
        |img: &GrayImage| -> Vec<f32> { img.as_raw().iter().map(|&v| v as f32 - 128.0).collect() };
    let (lf, rf) = (to_f32(left), to_f32(right));

    // The left view's area: the mask's box, else the whole image.
    let area = match mask {
        Some(m) => {
            let (mut x0, mut y0, mut x1, mut y1) = (w, h, 0, 0);
            for (i, &v) in m.as_raw().iter().enumerate() {
                if v != 0 {
                    let (x, y) = (i % w, i / w);
                    (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x + 1), y1.max(y + 1));
                }
            }
            if x1 == 0 {
                let inf = FloatImage::from_pixel(w as u32, h as u32, image::Luma([f32::INFINITY]));
                return Ok(DisparityResult {
                    disparity: inf,
                    confidence: FloatImage::new(w as u32, h as u32),
                    vertical: None,
                });
            }
            Area { x0, x1, y0, y1 }
        }
        None => Area { x0: 0, x1: w, y0: 0, y1: h },
    };
    let left_table = Table::build(phys, rect, Side::Left, &hyps, params);
    let left_sweep = sweep_view(
        &lf,
        &rf,
        (w, h),
        &left_table,
        area,
        mask.map(|m| m.as_raw().as_slice()),
        params,
    );
    let left_pos = |x: usize, y: usize| -> Option<[f32; 2]> {
        let k = left_sweep.k[y * w + x];
        if !k.is_finite() || left_sweep.score[y * w + x] < params.min_score {
            return None;
        }
        let s = left_table.at(x, y, k);
        s[0].is_finite().then_some(s)
    };

    // The right view's sweep over where the left matches can land, for the consistency check.
    let right = if params.consistency_px > 0.0 {
        let m = r + 2;
        let rarea = Area {
            x0: (area.x0 as f64 - d_hi - m as f64).max(0.0) as usize,
            x1: ((area.x1 as f64 - d_lo + m as f64).ceil().max(1.0) as usize).min(w),
            y0: area.y0.saturating_sub(m),
            y1: (area.y1 + m).min(h),
        };
        if rarea.x1 > rarea.x0 {
            let table = Table::build(phys, rect, Side::Right, &hyps, params);
            let sweep = sweep_view(&rf, &lf, (w, h), &table, rarea, None, params);
            Some((table, sweep))
        } else {
            None
        }
    } else {
        None
    };

    let mut disparity = FloatImage::from_pixel(w as u32, h as u32, image::Luma([f32::INFINITY]));
    let mut confidence = FloatImage::new(w as u32, h as u32);
    let mut vertical = FloatImage::new(w as u32, h as u32);
    for y in area.y0..area.y1 {
        for x in area.x0..area.x1 {
            let Some(s) = left_pos(x, y) else { continue };
            if let Some((table, sweep)) = &right {
                let (qx, qy) = (s[0].round(), s[1].round());
                if !(qx >= 0.0 && qy >= 0.0 && (qx as usize) < w && (qy as usize) < h) {
                    continue;
                }
                let (qx, qy) = (qx as usize, qy as usize);
                let kq = sweep.k[qy * w + qx];
                if !kq.is_finite() || sweep.score[qy * w + qx] < params.min_score {
                    continue;
                }
                let t = table.at(qx, qy, kq);
                // Where q's match lands, carried to s (q is s rounded): back at p within the
                // tolerance.
                let back = [t[0] + (s[0] - qx as f32), t[1] + (s[1] - qy as f32)];
                let e = ((back[0] - x as f32).powi(2) + (back[1] - y as f32).powi(2)).sqrt();
                // A NaN distance (a failed position) fails the check too.
                if e.is_nan() || e > params.consistency_px {
                    continue;
                }
            }
            let (xu, yu) = (x as u32, y as u32);
            disparity.put_pixel(xu, yu, image::Luma([x as f32 - s[0]]));
            vertical.put_pixel(xu, yu, image::Luma([s[1] - y as f32]));
            let c = left_sweep.score[y * w + x].clamp(0.0, 1.0);
            confidence.put_pixel(xu, yu, image::Luma([c]));
        }
    }
    Ok(DisparityResult { disparity, confidence, vertical: Some(vertical) })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::{AnalysisOptions, analyze};
    use crate::rectify::{RectifyOptions, stereo_rectify};
    use crate::rng::Rng;
    use nalgebra::Vector3;

    /// A built-in rig with its cameras scaled by `scale`, rectified with its central
    /// approximation fitted at 0.6 m.
    fn rig(name: &str, scale: f64) -> (PhysicalRig, StereoRectification) {
        let mut phys = crate::presets::builtin_rig(name).unwrap().physical.unwrap();
        phys.projector = None;
        phys.left.camera = phys.left.camera.scaled(scale);
        phys.right.camera = phys.right.camera.scaled(scale);
        let a = analyze(&phys, &AnalysisOptions::default()).unwrap();
        (phys, stereo_rectify(&a.calibration, &RectifyOptions::default()).unwrap())
    }

    /// The exact rectified position in the other view of the point `x` (left camera frame).
    fn other_view(
        phys: &PhysicalRig,
        rect: &StereoRectification,
        reference: Side,
        x_left: &Vector3<f64>,
    ) -> Option<Vector2<f64>> {
        let (housing, side, x) = match reference {
            Side::Left => (
                &phys.right,
                Side::Right,
                phys.left_from_right.inverse_transform_point(&(*x_left).into()),
            ),
            Side::Right => (&phys.left, Side::Left, (*x_left).into()),
        };
        rect.rectify_point(side, housing.project(&x.coords)?)
    }

    /// The reference pixel's ray in the left camera frame.
    fn ray_in_left(
        phys: &PhysicalRig,
        rect: &StereoRectification,
        side: Side,
        p: Vector2<f64>,
    ) -> Option<crate::camera::Ray> {
        let raw = rect.unrectify_point(side, p)?;
        match side {
            Side::Left => phys.left.backproject(raw),
            Side::Right => {
                let r = phys.right.backproject(raw)?;
                Some(crate::camera::Ray {
                    origin: phys.left_from_right.transform_point(&r.origin.into()).coords,
                    dir: phys.left_from_right.rotation * r.dir,
                })
            }
        }
    }

    /// A slanted plane `n·X = c` (left frame) with a band-limited random texture (wavelengths
    /// `lambda_m`), imaged exactly through both ports into both rectified views.
    struct Plane {
        n: Vector3<f64>,
        c: f64,
        waves: Vec<(f64, f64, f64, f64)>,
    }

    impl Plane {
        fn new(depth_m: f64, seed: u64, lambda_m: (f64, f64)) -> Plane {
            let n = Vector3::new(0.25, -0.1, 1.0).normalize();
            let mut rng = Rng::new(seed);
            let waves = (0..40)
                .map(|_| {
                    let k = std::f64::consts::TAU / rng.range(lambda_m.0, lambda_m.1);
                    let a = rng.range(0.0, std::f64::consts::TAU);
                    (
                        k * a.cos(),
                        k * a.sin(),
                        rng.range(0.0, std::f64::consts::TAU),
                        rng.range(4.0, 12.0),
                    )
                })
                .collect();
            Plane { n, c: n.dot(&Vector3::new(0.0, 0.0, depth_m)), waves }
        }

        fn hit(&self, ray: &crate::camera::Ray) -> Option<Vector3<f64>> {
            let t = (self.c - self.n.dot(&ray.origin)) / self.n.dot(&ray.dir);
            (t > 0.0).then(|| ray.at(t))
        }

        fn texture(&self, x: &Vector3<f64>) -> f64 {
            128.0
                + self
                    .waves
                    .iter()
                    .map(|&(kx, ky, ph, a)| a * (kx * x.x + ky * x.y + ph).sin())
                    .sum::<f64>()
        }

        fn image(&self, phys: &PhysicalRig, rect: &StereoRectification, side: Side) -> GrayImage {
            GrayImage::from_fn(rect.left.width, rect.left.height, |x, y| {
                let p = Vector2::new(x as f64, y as f64);
                let v = ray_in_left(phys, rect, side, p)
                    .and_then(|r| self.hit(&r))
                    .map_or(0.0, |x| self.texture(&x));
                image::Luma([v.round().clamp(0.0, 255.0) as u8])
            })
        }

        /// The exact match of a left pixel in the right view.
        fn truth(
            &self,
            phys: &PhysicalRig,
            rect: &StereoRectification,
            x: u32,
            y: u32,
        ) -> Option<Vector2<f64>> {
            let r = ray_in_left(phys, rect, Side::Left, Vector2::new(x as f64, y as f64))?;
            other_view(phys, rect, Side::Left, &self.hit(&r)?)
        }
    }

    /// The disparity range of depths `z` (m) of the rectification, with 2 px to spare.
    fn range_for(rect: &StereoRectification, near: f64, far: f64) -> (i32, u32) {
        let d = |z: f64| rect.focal_px() * rect.baseline_m / z + (rect.left.cx - rect.right.cx);
        let lo = d(far).floor() as i32 - 2;
        (lo, (d(near).ceil() as i32 + 2 - lo) as u32)
    }

    /// The tables (nodes every 8 px, 9 control depths, interpolated in between) give the exact
    /// model's positions within 0.01 px on the strongly refracting `tank` rig (50 mm of air
    /// behind the glass), for random pixels of both views and random fractional hypotheses over
    /// 0.3-1.0 m.
    #[test]
    fn the_tables_give_the_exact_positions_within_a_hundredth_of_a_pixel() {
        let (phys, rect) = rig("tank", 0.5);
        let (lo, n) = range_for(&rect, 0.3, 1.0);
        let hyps = Hypotheses { d0: lo as f64, step: 1.0, count: n as usize };
        let params = SweepParams::default();
        let mut rng = Rng::new(5);
        let (w, h) = (rect.left.width, rect.left.height);
        for side in [Side::Left, Side::Right] {
            let table = Table::build(&phys, &rect, side, &hyps, &params);
            let mut worst = 0.0f64;
            for _ in 0..400 {
                let (x, y) = (rng.below(w as u64) as usize, rng.below(h as u64) as usize);
                let kf = rng.range(0.0, (n - 1) as f64);
                let z = rect.depth_from_disparity(hyps.d0 + kf);
                let Some(ray) = rect
                    .unrectify_point(side, Vector2::new(x as f64, y as f64))
                    .and_then(|raw| match side {
                        Side::Left => phys.left.backproject(raw),
                        Side::Right => phys.right.backproject(raw),
                    })
                else {
                    continue;
                };
                let pt = ray.at((z - ray.origin.z) / ray.dir.z);
                let pt_left = match side {
                    Side::Left => pt,
                    Side::Right => phys.left_from_right.transform_point(&pt.into()).coords,
                };
                let exact = other_view(&phys, &rect, side, &pt_left).unwrap();
                let t = table.at(x, y, kf as f32);
                worst = worst.max(
                    ((t[0] as f64 - exact.x).powi(2) + (t[1] as f64 - exact.y).powi(2)).sqrt(),
                );
            }
            assert!(worst < 0.01, "{side:?}: {worst} px");
        }
    }

    /// On the `tank` rig at 0.32 m, far from its 0.6 m calibration depth, the rectification
    /// leaves the true matches up to about a pixel off their rows. The sweep of a slanted,
    /// textured plane imaged exactly through the ports finds each match within 0.1 px mean
    /// (disparity and vertical offset both) on at least 90 % of the interior pixels, and its
    /// vertical offsets follow the truth's.
    #[test]
    fn a_plane_seen_through_strong_refraction_comes_back_with_its_vertical_offsets() {
        let (phys, rect) = rig("tank", 0.4);
        let plane = Plane::new(0.32, 11, (0.003, 0.012));
        let (l, r) =
            (plane.image(&phys, &rect, Side::Left), plane.image(&phys, &rect, Side::Right));
        let range = range_for(&rect, 0.28, 0.38);
        let out = plane_sweep(&l, &r, &phys, &rect, range, None, &SweepParams::default()).unwrap();
        let vertical = out.vertical.as_ref().unwrap();
        let (w, h) = l.dimensions();
        let (mut n, mut found, mut ed, mut ev, mut vmax) = (0usize, 0usize, 0.0f64, 0.0f64, 0.0f64);
        for y in 20..h - 20 {
            for x in 20..w - 20 {
                let Some(t) = plane.truth(&phys, &rect, x, y) else { continue };
                if t.x < 10.0 {
                    continue;
                }
                n += 1;
                vmax = vmax.max((t.y - y as f64).abs());
                let d = out.disparity.get_pixel(x, y).0[0];
                if !d.is_finite() {
                    continue;
                }
                found += 1;
                ed += ((x as f64 - d as f64) - t.x).abs();
                ev += ((y as f64 + vertical.get_pixel(x, y).0[0] as f64) - t.y).abs();
            }
        }
        let (ed, ev) = (ed / found as f64, ev / found as f64);
        eprintln!(
            "density {:.3}, disparity error {ed:.4} px, vertical {ev:.4} px, largest true offset {vmax:.2} px",
            found as f64 / n as f64
        );
        assert!(vmax > 0.5, "the case must leave the rows: {vmax} px");
        assert!(found as f64 >= 0.9 * n as f64, "{found} of {n}");
        assert!(ed < 0.1 && ev < 0.1, "{ed} / {ev} px");
    }

    /// Where the right view shows something else (a strip of it replaced by another texture),
    /// the left pixels whose true match lies in the strip are left empty (at least 95 % of them),
    /// while those matched elsewhere are kept.
    #[test]
    fn pixels_whose_match_is_hidden_are_left_empty() {
        let (phys, rect) = rig("housing", 0.25);
        let plane = Plane::new(0.5, 3, (0.006, 0.02));
        let other = Plane::new(0.5, 4, (0.006, 0.02));
        let l = plane.image(&phys, &rect, Side::Left);
        let mut r = plane.image(&phys, &rect, Side::Right);
        let r_other = other.image(&phys, &rect, Side::Right);
        let (a, b) = (120u32, 180u32);
        for y in 0..r.height() {
            for x in a..b {
                r.put_pixel(x, y, *r_other.get_pixel(x, y));
            }
        }
        let range = range_for(&rect, 0.4, 0.65);
        let out = plane_sweep(&l, &r, &phys, &rect, range, None, &SweepParams::default()).unwrap();
        let (mut hidden, mut hidden_kept, mut seen, mut seen_kept) = (0, 0, 0, 0);
        let (w, h) = l.dimensions();
        for y in 12..h - 12 {
            for x in 12..w - 12 {
                let Some(t) = plane.truth(&phys, &rect, x, y) else { continue };
                let kept = out.disparity.get_pixel(x, y).0[0].is_finite();
                if t.x > (a + 6) as f64 && t.x < (b - 6) as f64 {
                    hidden += 1;
                    hidden_kept += kept as usize;
                } else if t.x > 12.0 && (t.x < (a - 6) as f64 || t.x > (b + 6) as f64) {
                    seen += 1;
                    seen_kept += kept as usize;
                }
            }
        }
        eprintln!("hidden kept {hidden_kept}/{hidden}, seen kept {seen_kept}/{seen}");
        assert!(hidden > 1000 && (hidden_kept as f64) < 0.05 * hidden as f64);
        assert!(seen_kept as f64 > 0.9 * seen as f64);
    }

    /// Bad parameters name their field; mismatched images, a mask of another size and a range
    /// with no depth in front of the cameras are clear errors.
    #[test]
    fn bad_parameters_and_inputs_are_refused() {
        for (p, field) in [
            (SweepParams { window_radius: 0, ..Default::default() }, "sweep.window_radius"),
            (SweepParams { step_px: f32::NAN, ..Default::default() }, "sweep.step_px"),
            (SweepParams { min_score: 2.0, ..Default::default() }, "sweep.min_score"),
            (SweepParams { consistency_px: -1.0, ..Default::default() }, "sweep.consistency_px"),
            (SweepParams { control_depths: 2, ..Default::default() }, "sweep.control_depths"),
        ] {
            let e = p.validate().unwrap_err().to_string();
            assert!(e.contains(field), "{e}");
        }
        let (phys, rect) = rig("housing", 0.25);
        let (w, h) = (rect.left.width, rect.left.height);
        let img = GrayImage::new(w, h);
        let p = SweepParams::default();
        let e = plane_sweep(&img, &GrayImage::new(w, h - 1), &phys, &rect, (10, 50), None, &p);
        assert!(e.is_err());
        let e = plane_sweep(
            &GrayImage::new(w / 2, h / 2),
            &GrayImage::new(w / 2, h / 2),
            &phys,
            &rect,
            (10, 50),
            None,
            &p,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("rectification"), "{e}");
        let m = GrayImage::new(w, h / 2);
        let e =
            plane_sweep(&img, &img, &phys, &rect, (10, 50), Some(&m), &p).unwrap_err().to_string();
        assert!(e.contains("mask"), "{e}");
        let e = plane_sweep(&img, &img, &phys, &rect, (0, 1), None, &p).unwrap_err().to_string();
        assert!(e.contains("depth range"), "{e}");
    }

    /// The result does not depend on the number of threads.
    #[test]
    fn the_same_bytes_on_1_and_3_threads() {
        let (phys, rect) = rig("housing", 0.25);
        let plane = Plane::new(0.5, 8, (0.006, 0.02));
        let (l, r) =
            (plane.image(&phys, &rect, Side::Left), plane.image(&phys, &rect, Side::Right));
        let range = range_for(&rect, 0.4, 0.65);
        let run = |threads| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| {
                plane_sweep(&l, &r, &phys, &rect, range, None, &SweepParams::default()).unwrap()
            })
        };
        let (a, b) = (run(1), run(3));
        assert_eq!(a.disparity.as_raw(), b.disparity.as_raw());
        assert_eq!(a.vertical.unwrap().as_raw(), b.vertical.unwrap().as_raw());
    }
}

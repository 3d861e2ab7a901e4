//! ELAS-like semi-dense matching (Geiger, Roser and Urtasun 2010, "Efficient Large-Scale Stereo
//! Matching"): robust support points, a piecewise-planar disparity prior from their Delaunay
//! triangulation, and a dense search restricted to disparities near that prior.
//!
//! # Method
//!
//! **Descriptor.** Each pixel's descriptor is its census string over a 9×7 window
//! ([`super::census`]); the matching cost of two pixels is the Hamming distance `H` (0..=62).
//! ELAS uses 16 Sobel responses from a 5×5 neighbourhood compared by SAD; census is used here
//! instead because it is invariant to monotonic brightness changes (the two views of an
//! underwater scene see different attenuation, backscatter and vignetting), costs one XOR and one
//! popcount per comparison, and is the descriptor [`super::sgm`] already uses, so both matchers
//! score the same evidence.
//!
//! **Support points.** On a regular grid (every `support_step` px) of textured pixels, the
//! support cost `Σ_k H(p + o_k, d)` sums the Hamming costs at the pixel and at its four diagonal
//! neighbours at ±2 px (ELAS's sparse pattern, which makes a grid match far more distinctive than
//! one descriptor). A disparity is kept when it is unique (`E₁ < support_ratio · E₂`, with `E₂` the
//! best cost more than 1 px from the winner), survives a left-right check (the right pixel's own
//! best match lands within `support_lr_max_diff` px), and agrees with its neighbourhood: at least
//! `incon_min_support` other support points within `incon_window` grid cells lie within
//! `incon_threshold` px. Points on the border of the work area (its corners and every
//! `4 · support_step` px along its edges) take the disparity of the nearest support point, so that
//! the triangulation covers every pixel.
//!
//! **Prior.** The Delaunay triangulation (spade) of the support points gives each pixel the plane
//! `μ(x, y) = a·x + b·y + c` through its triangle's three support points.
//!
//! **Dense matching.** Each pixel searches the disparities `round(μ) ± plane_radius` plus those of
//! the support points in its `grid_size`² cell and the 8 cells around it (each ±1 px), minimising
//!
//! ```text
//! E(d) = H(d) + (ln(γ + 1) − ln(γ + exp(−(d − μ)² / (2σ²)))) / β
//! ```
//!
//! the ELAS energy (a data term plus the negative log of a Gaussian-plus-uniform prior around the
//! plane, shifted to be 0 at `d = μ` and at most `ln((γ + 1)/γ)/β` far from it). Both views are
//! matched, the right one with the prior of the support points moved to the right image; a left
//! disparity is kept when the right view's (integer) disparity at `x − d` agrees within
//! `lr_max_diff`. The
//! winner is refined by a parabola through the data costs at `d−1, d, d+1` summed over the 3×3
//! pixels around it (one census cost alone locks to integers); small connected
//! regions are removed ([`super::sgm::remove_speckles`]); short horizontal and vertical gaps are
//! filled as ELAS does (linear interpolation when both ends agree, the smaller, i.e. farther,
//! disparity across a discontinuity).
//!
//! **Confidence** is the energy margin `(E₂ − E₁) / E₂` between the winner and the best candidate
//! more than 1 px from it, in `[0, 1]`; filled gap pixels get half the smaller confidence of the
//! gap's two ends.
//!
//! A mask (e.g. the target segmentation) restricts the work to its bounding box and invalidates
//! pixels outside it, as in [`super::sgm::sgm`].

use super::census::{MAX_COST, census_transform_at};
use super::sgm::remove_speckles;
use super::simd::SimdLevel;
use super::{DisparityResult, check_pair};
use crate::error::{Error, Result};
use crate::pfm::FloatImage;
use image::{GrayImage, Luma};
use spade::{DelaunayTriangulation, HasPosition, Point2, Triangulation};
use std::collections::HashSet;

/// Parameters of [`semi_dense`]. Defaults follow ELAS's, rescaled to census costs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SemiDenseParams {
    /// Smallest disparity searched (px, ≥ 0).
    pub min_disparity: i32,
    /// Number of disparities searched: `[min_disparity, min_disparity + num_disparities)`.
    pub num_disparities: u32,
    /// Spacing (px) of the support-point candidate grid.
    pub support_step: u32,
    /// A support match is unique when its cost is below this fraction of the best cost more than
    /// 1 px away (in `(0, 1]`; smaller = stricter).
    pub support_ratio: f32,
    /// Largest left-right disagreement (px, integer disparities) of a support point.
    pub support_lr_max_diff: u32,
    /// Half size (grid cells) of the window in which a support point needs agreeing neighbours.
    pub incon_window: u32,
    /// Largest disparity difference (px) of an agreeing neighbour.
    pub incon_threshold: f32,
    /// Agreeing neighbours a support point needs to be kept.
    pub incon_min_support: u32,
    /// Before triangulation, a support point is dropped when its nearest remaining neighbours to
    /// the left, right, top and bottom (within `redundant_max_dist` grid cells) all lie within
    /// this many px of its disparity (ELAS's redundancy removal: fewer, larger triangles on
    /// smooth surfaces); negative keeps every point. The candidate grid keeps all points.
    pub redundant_threshold: f32,
    /// Search distance (grid cells) of the redundancy test.
    pub redundant_max_dist: u32,
    /// Pixels whose mean absolute horizontal grey-level gradient over 5×5 is below this are not
    /// matched (grey levels; 0 disables the texture test).
    pub min_texture: f32,
    /// Cell size (px) of the grid of support disparities searched besides the plane's.
    pub grid_size: u32,
    /// Disparities `round(μ) ± plane_radius` around the prior plane are searched (px).
    pub plane_radius: u32,
    /// Width σ (px) of the prior's Gaussian around the plane.
    pub prior_sigma: f32,
    /// Weight γ of the prior's uniform part (outliers); larger = weaker prior.
    pub prior_gamma: f32,
    /// Scale β of the data term relative to the prior (per Hamming bit); the largest prior
    /// penalty is `ln((γ + 1)/γ)/β` Hamming units.
    pub prior_beta: f32,
    /// Largest left-right disagreement (px) of a dense disparity; negative disables the check.
    pub lr_max_diff: f32,
    /// Required energy margin of the winner (fraction, 0 disables).
    pub uniqueness: f32,
    /// Connected regions of similar disparity smaller than this (px) are removed; 0 disables.
    pub speckle_size: u32,
    /// Disparity step (px) that separates speckle regions.
    pub speckle_range: f32,
    /// Horizontal and vertical gaps up to this many pixels are interpolated; 0 disables.
    pub gap_width: u32,
    /// Disparity difference (px) of a gap's ends above which the gap is filled with the smaller
    /// (background) disparity instead of a linear interpolation.
    pub gap_discontinuity: f32,
}

impl Default for SemiDenseParams {
    fn default() -> Self {
        SemiDenseParams {
            min_disparity: 0,
            num_disparities: 128,
            support_step: 5,
            support_ratio: 0.85,
            support_lr_max_diff: 1,
            incon_window: 5,
            incon_threshold: 5.0,
            incon_min_support: 5,
            redundant_threshold: 1.0,
            redundant_max_dist: 5,
            min_texture: 2.0,
            grid_size: 20,
            plane_radius: 2,
            prior_sigma: 1.0,
            prior_gamma: 3.0,
            prior_beta: 0.04,
            lr_max_diff: 1.0,
            uniqueness: 0.0,
            speckle_size: 100,
            speckle_range: 1.0,
            gap_width: 3,
            gap_discontinuity: 3.0,
        }
    }
}

impl SemiDenseParams {
    /// Checks the parameters (not the image size); errors name the field and the valid range.
    pub fn validate(&self) -> Result<()> {
        let bad = |name: &str, reason: String| Err(Error::invalid(name, reason));
        if self.support_step == 0 || self.support_step > 64 {
            return bad("support_step", format!("{} must be within 1..=64 px", self.support_step));
        }
        if !(self.support_ratio > 0.0 && self.support_ratio <= 1.0) {
            return bad("support_ratio", format!("{} must be within (0, 1]", self.support_ratio));
        }
        if self.incon_threshold.is_nan() || self.incon_threshold < 0.0 {
            return bad("incon_threshold", format!("{} must be >= 0 px", self.incon_threshold));
        }
        if self.redundant_threshold.is_nan() || self.redundant_max_dist == 0 {
            return bad(
                "redundant_threshold",
                format!(
                    "{} must be a number and redundant_max_dist ({}) >= 1",
                    self.redundant_threshold, self.redundant_max_dist
                ),
            );
        }
        if !(self.min_texture >= 0.0 && self.min_texture <= 255.0) {
            return bad(
                "min_texture",
                format!("{} must be within [0, 255] grey levels", self.min_texture),
            );
        }
        if self.grid_size == 0 || self.grid_size > 1024 {
            return bad("grid_size", format!("{} must be within 1..=1024 px", self.grid_size));
        }
        if self.plane_radius > 64 {
            return bad("plane_radius", format!("{} must be <= 64 px", self.plane_radius));
        }
        for (name, v) in [
            ("prior_sigma", self.prior_sigma),
            ("prior_gamma", self.prior_gamma),
            ("prior_beta", self.prior_beta),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return bad(name, format!("{v} must be a finite number > 0"));
            }
        }
        if self.lr_max_diff.is_nan() {
            return bad("lr_max_diff", "must be a number (negative disables the check)".into());
        }
        if !(0.0..1.0).contains(&self.uniqueness) {
            return bad("uniqueness", format!("{} must be within [0, 1)", self.uniqueness));
        }
        if self.speckle_range.is_nan() || self.speckle_range < 0.0 {
            return bad("speckle_range", format!("{} must be >= 0 px", self.speckle_range));
        }
        if self.gap_discontinuity.is_nan() || self.gap_discontinuity < 0.0 {
            return bad("gap_discontinuity", format!("{} must be >= 0 px", self.gap_discontinuity));
        }
        Ok(())
    }
}

/// A support point: a robust integer disparity at a pixel of the left image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SupportPoint {
    /// Column (px).
    pub x: u32,
    /// Row (px).
    pub y: u32,
    /// Disparity (px).
    pub disparity: f32,
}

/// Axis-aligned box `[x0, x1) × [y0, y1)`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Region {
    x0: usize,
    x1: usize,
    y0: usize,
    y1: usize,
}

impl Region {
    fn w(&self) -> usize {
        self.x1 - self.x0
    }
    fn h(&self) -> usize {
        self.y1 - self.y0
    }
}

/// Census strings and texture sums of both images over the rows the work area needs.
struct Strip {
    /// First image row held.
    y0: usize,
    /// One past the last image row held.
    y1: usize,
    /// Image width.
    w: usize,
    cl: Vec<u64>,
    cr: Vec<u64>,
    /// Sum over 5×5 of `|I(x+1) − I(x−1)|`, per pixel.
    tl: Vec<u16>,
    tr: Vec<u16>,
}

impl Strip {
    fn new(left: &GrayImage, right: &GrayImage, y0: usize, y1: usize, level: SimdLevel) -> Strip {
        let w = left.width() as usize;
        // Census needs ±HALF_H rows of context; a crop with that margin gives the same strings
        // as the whole image on the rows used.
        let (c0, c1) = (y0.saturating_sub(8), (y1 + 8).min(left.height() as usize));
        let crop = |img: &GrayImage| {
            GrayImage::from_raw(w as u32, (c1 - c0) as u32, img.as_raw()[c0 * w..c1 * w].to_vec())
                .expect("crop size")
        };
        let (cl, cr) = crate::par::join(
            || census_transform_at(&crop(left), level),
            || census_transform_at(&crop(right), level),
        );
        let (tl, tr) = (texture(left, c0, c1), texture(right, c0, c1));
        Strip { y0: c0, y1: c1, w, cl, cr, tl, tr }
    }

    #[inline(always)]
    fn idx(&self, x: usize, y: usize) -> usize {
        (y - self.y0) * self.w + x
    }
}

/// 5×5 box sums of the absolute central horizontal difference, over image rows `y0..y1`
/// (clamped at the image border), via a summed-area table.
fn texture(img: &GrayImage, y0: usize, y1: usize) -> Vec<u16> {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let px = img.as_raw();
    let g = |x: usize, y: usize| -> u32 {
        let row = &px[y * w..(y + 1) * w];
        row[(x + 1).min(w - 1)].abs_diff(row[x.saturating_sub(1)]) as u32
    };
    // Summed-area table over rows ya..yb (the strip plus 2 rows of context each side).
    let (ya, yb) = (y0.saturating_sub(2), (y1 + 2).min(h));
    let sw = w + 1;
    let mut sat = vec![0u32; sw * (yb - ya + 1)];
    for y in ya..yb {
        let r = y - ya + 1;
        let mut run = 0u32;
        for x in 0..w {
            run += g(x, y);
            sat[r * sw + x + 1] = sat[(r - 1) * sw + x + 1] + run;
        }
    }
    let mut out = vec![0u16; w * (y1 - y0)];
    for y in y0..y1 {
        let (ra, rb) = (y.saturating_sub(2).max(ya) - ya, (y + 3).min(yb) - ya);
        for x in 0..w {
            let (xa, xb) = (x.saturating_sub(2), (x + 3).min(w));
            let s = sat[rb * sw + xb] + sat[ra * sw + xa] - sat[ra * sw + xb] - sat[rb * sw + xa];
            // Border windows are smaller: scale to a full 25-pixel window.
            let n = ((rb - ra) * (xb - xa)) as u32;
            out[(y - y0) * w + x] = (s * 25 / n.max(1)).min(u16::MAX as u32) as u16;
        }
    }
    out
}

/// Runs the ELAS-like matcher on a rectified grey pair. With `mask`, only pixels where it is
/// non-zero get a disparity and the work is limited to the mask's bounding box.
pub fn semi_dense(
    left: &GrayImage,
    right: &GrayImage,
    params: &SemiDenseParams,
    mask: Option<&GrayImage>,
) -> Result<DisparityResult> {
    semi_dense_at(left, right, params, mask, SimdLevel::default())
}

/// [`semi_dense`] with vector code up to `level`.
fn semi_dense_at(
    left: &GrayImage,
    right: &GrayImage,
    params: &SemiDenseParams,
    mask: Option<&GrayImage>,
    level: SimdLevel,
) -> Result<DisparityResult> {
    check_pair(left, right, params.min_disparity, params.num_disparities)?;
    params.validate()?;
    let (w, h) = (left.width() as usize, left.height() as usize);
    check_mask(mask, w, h)?;
    let mut disparity = FloatImage::from_pixel(w as u32, h as u32, Luma([f32::INFINITY]));
    let mut confidence = FloatImage::new(w as u32, h as u32);
    let Some(roi) = mask_roi(mask, w, h) else {
        return Ok(DisparityResult { disparity, confidence, vertical: None });
    };
    let strip = Strip::new(left, right, roi.y0, roi.y1, level);
    let support = robust_support(&strip, h, roi, params, level);
    if support.is_empty() {
        return Ok(DisparityResult { disparity, confidence, vertical: None });
    }
    let d_min = params.min_disparity as usize;
    let d_max = d_min + params.num_disparities as usize - 1;
    // The right pixels that left pixels of the ROI can land on.
    let rroi =
        Region { x0: roi.x0.saturating_sub(d_max), x1: roi.x1.saturating_sub(d_min).max(1), ..roi };
    let sparse = thin_redundant(&support, roi, params);
    let right_sparse: Vec<SupportPoint> =
        sparse.iter().map(|p| SupportPoint { x: p.x - p.disparity as u32, ..*p }).collect();
    let right_support: Vec<SupportPoint> = support
        .iter()
        .map(|p| SupportPoint { x: p.x - p.disparity as u32, ..*p })
        .filter(|p| (p.x as usize) >= rroi.x0)
        .collect();
    let pen = PriorTable::new(params);
    let (left_job, right_job) = crate::par::join(
        || -> Result<_> {
            Ok((
                prior_map(&with_border(&sparse, roi, params.support_step), roi)?,
                CandidateGrid::new(&support, roi, params),
            ))
        },
        || -> Result<_> {
            Ok((
                prior_map(&with_border(&right_sparse, rroi, params.support_step), rroi)?,
                CandidateGrid::new(&right_support, rroi, params),
            ))
        },
    );
    let ((prior_l, grid_l), (prior_r, grid_r)) = (left_job?, right_job?);
    // Both views in two bands of rows, one per thread (the left view costs more: it alone gets
    // the sub-pixel fit, so one thread per view would leave one idle).
    let (mut dl, mut cl) = (vec![f32::INFINITY; roi.w() * roi.h()], vec![0f32; roi.w() * roi.h()]);
    let (mut dr, mut cr) =
        (vec![f32::INFINITY; rroi.w() * roi.h()], vec![0f32; rroi.w() * roi.h()]);
    let mid = roi.y0 + roi.h() / 2;
    {
        let (dl_a, dl_b) = dl.split_at_mut((mid - roi.y0) * roi.w());
        let (cl_a, cl_b) = cl.split_at_mut((mid - roi.y0) * roi.w());
        let (dr_a, dr_b) = dr.split_at_mut((mid - roi.y0) * rroi.w());
        let (cr_a, cr_b) = cr.split_at_mut((mid - roi.y0) * rroi.w());
        let (strip, pen) = (&strip, &pen);
        let (prior_l, grid_l, prior_r, grid_r) = (&prior_l, &grid_l, &prior_r, &grid_r);
        crate::par::join(
            move || {
                dense_view(
                    strip,
                    View::Left,
                    roi,
                    (roi.y0, mid),
                    prior_l,
                    grid_l,
                    pen,
                    params,
                    dl_a,
                    cl_a,
                    level,
                );
                dense_view(
                    strip,
                    View::Right,
                    rroi,
                    (roi.y0, mid),
                    prior_r,
                    grid_r,
                    pen,
                    params,
                    dr_a,
                    cr_a,
                    level,
                );
            },
            move || {
                dense_view(
                    strip,
                    View::Left,
                    roi,
                    (mid, roi.y1),
                    prior_l,
                    grid_l,
                    pen,
                    params,
                    dl_b,
                    cl_b,
                    level,
                );
                dense_view(
                    strip,
                    View::Right,
                    rroi,
                    (mid, roi.y1),
                    prior_r,
                    grid_r,
                    pen,
                    params,
                    dr_b,
                    cr_b,
                    level,
                );
            },
        );
    }
    for y in roi.y0..roi.y1 {
        for x in roi.x0..roi.x1 {
            let i = (y - roi.y0) * roi.w() + x - roi.x0;
            let d = dl[i];
            if !d.is_finite() || mask.is_some_and(|m| m.get_pixel(x as u32, y as u32).0[0] == 0) {
                continue;
            }
            if params.lr_max_diff >= 0.0 {
                let xr = (x as f32 - d).round() as i64;
                let agrees = (rroi.x0 as i64..rroi.x1 as i64).contains(&xr)
                    && (dr[(y - roi.y0) * rroi.w() + xr as usize - rroi.x0] - d).abs()
                        <= params.lr_max_diff;
                if !agrees {
                    continue;
                }
            }
            disparity.put_pixel(x as u32, y as u32, Luma([d]));
            confidence.put_pixel(x as u32, y as u32, Luma([cl[i]]));
        }
    }
    if params.speckle_size > 0 {
        remove_speckles(&mut disparity, &mut confidence, params.speckle_size, params.speckle_range);
    }
    if params.gap_width > 0 {
        fill_gaps(&mut disparity, &mut confidence, roi, mask, params);
    }
    Ok(DisparityResult { disparity, confidence, vertical: None })
}

/// The robust support points of a rectified pair (before the border points are added): grid
/// matches that are unique, left-right consistent and agree with their neighbours.
pub fn support_points(
    left: &GrayImage,
    right: &GrayImage,
    params: &SemiDenseParams,
    mask: Option<&GrayImage>,
) -> Result<Vec<SupportPoint>> {
    check_pair(left, right, params.min_disparity, params.num_disparities)?;
    params.validate()?;
    let (w, h) = (left.width() as usize, left.height() as usize);
    check_mask(mask, w, h)?;
    let Some(roi) = mask_roi(mask, w, h) else {
        return Ok(Vec::new());
    };
    let strip = Strip::new(left, right, roi.y0, roi.y1, SimdLevel::default());
    Ok(robust_support(&strip, h, roi, params, SimdLevel::default()))
}

/// The piecewise-planar prior of a set of support points: each pixel of a `width`×`height` image
/// inside their convex hull gets the disparity of the plane through the three vertices of its
/// Delaunay triangle; pixels outside are `inf`.
pub fn disparity_prior(points: &[SupportPoint], width: u32, height: u32) -> Result<FloatImage> {
    if width == 0 || height == 0 {
        return Err(Error::invalid("image size", format!("{width}x{height} is empty")));
    }
    if let Some(p) =
        points.iter().find(|p| p.x >= width || p.y >= height || !p.disparity.is_finite())
    {
        return Err(Error::invalid(
            "support points",
            format!("{p:?} is outside the {width}x{height} image or not finite"),
        ));
    }
    let region = Region { x0: 0, x1: width as usize, y0: 0, y1: height as usize };
    let prior = prior_map(points, region)?;
    Ok(FloatImage::from_raw(
        width,
        height,
        prior.into_iter().map(|v| if v.is_nan() { f32::INFINITY } else { v }).collect(),
    )
    .expect("size"))
}

fn check_mask(mask: Option<&GrayImage>, w: usize, h: usize) -> Result<()> {
    match mask {
        Some(m) if m.dimensions() != (w as u32, h as u32) => Err(Error::Mismatch(format!(
            "mask is {}x{}, images are {w}x{h}; pass a mask of the rectified left image",
            m.width(),
            m.height()
        ))),
        _ => Ok(()),
    }
}

/// Bounding box of the mask's non-zero pixels (whole image without a mask); `None` if empty.
fn mask_roi(mask: Option<&GrayImage>, w: usize, h: usize) -> Option<Region> {
    let Some(m) = mask else {
        return Some(Region { x0: 0, x1: w, y0: 0, y1: h });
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
    (x1 > x0).then_some(Region { x0, x1, y0, y1 })
}

/// Offsets of ELAS's sparse support pattern: the pixel and its diagonal neighbours at ±2 px.
const PATTERN: [(isize, isize); 5] = [(0, 0), (-2, -2), (2, -2), (-2, 2), (2, 2)];

/// Best and second-best (more than 1 px away) costs of a cost curve starting at disparity `d0`.
#[inline(always)]
fn best_two(costs: &[u32], d0: usize) -> Option<(usize, u32, u32)> {
    let (b, &e1) = costs.iter().enumerate().min_by_key(|&(_, c)| *c)?;
    let e2 = costs
        .iter()
        .enumerate()
        .filter(|&(d, _)| d.abs_diff(b) > 1)
        .map(|(_, &c)| c)
        .min()
        .unwrap_or(u32::MAX);
    Some((b + d0, e1, e2))
}

/// Support cost curve of left pixel `(x, y)` (`left_view`) or right pixel (otherwise) over the
/// disparities whose pattern stays inside the image; returns the first disparity.
#[inline(always)]
fn support_curve(
    s: &Strip,
    x: usize,
    y: usize,
    left_view: bool,
    d_min: usize,
    d_max: usize,
    out: &mut Vec<u32>,
) -> usize {
    out.clear();
    let w = s.w;
    // The other pixel is x ∓ d; its pattern (±2 px) must stay inside the image.
    let d_hi = if left_view { x.saturating_sub(2) } else { (w - 3).saturating_sub(x) }.min(d_max);
    let (own, other) = if left_view { (&s.cl, &s.cr) } else { (&s.cr, &s.cl) };
    let rows = PATTERN.map(|(ox, oy)| (s.idx(0, (y as isize + oy) as usize) as isize, ox));
    let own_bits = rows.map(|(r, ox)| own[(r + x as isize + ox) as usize]);
    for d in d_min..=d_hi {
        let xo = if left_view { x as isize - d as isize } else { (x + d) as isize };
        let mut c = 0u32;
        for k in 0..PATTERN.len() {
            let (r, ox) = rows[k];
            c += (own_bits[k] ^ other[(r + xo + ox) as usize]).count_ones();
        }
        out.push(c);
    }
    d_min
}

/// Grid search, uniqueness and left-right check of the support candidates on the grid rows
/// `gy0..` that `can` (a band of the `gw`-wide candidate grid; −1 = none) holds.
#[inline(always)]
fn support_rows_generic(
    s: &Strip,
    h: usize,
    roi: Region,
    params: &SemiDenseParams,
    gy0: usize,
    can: &mut [i32],
) {
    let step = params.support_step as usize;
    let d_min = params.min_disparity as usize;
    let d_max = d_min + params.num_disparities as usize - 1;
    let tex_min = (params.min_texture * 25.0).ceil() as u16;
    let gw = roi.w().div_ceil(step);
    let mut curve = Vec::with_capacity(d_max + 1);
    let mut back = Vec::with_capacity(d_max + 1);
    for (gyb, can_row) in can.chunks_mut(gw).enumerate() {
        let y = roi.y0 + (gy0 + gyb) * step;
        if y < 2 || y + 2 >= h {
            continue;
        }
        for (gx, c) in can_row.iter_mut().enumerate() {
            let x = roi.x0 + gx * step;
            if x < 2 || x + 2 >= s.w || s.tl[s.idx(x, y)] < tex_min {
                continue;
            }
            let d0 = support_curve(s, x, y, true, d_min, d_max, &mut curve);
            let Some((d, e1, e2)) = best_two(&curve, d0) else { continue };
            if e2 == u32::MAX || e1 as f32 >= params.support_ratio * e2 as f32 {
                continue;
            }
            let xr = x - d;
            if s.tr[s.idx(xr, y)] < tex_min {
                continue;
            }
            let r0 = support_curve(s, xr, y, false, d_min, d_max, &mut back);
            let Some((dr, _, _)) = best_two(&back, r0) else { continue };
            if dr.abs_diff(d) <= params.support_lr_max_diff as usize {
                *c = d as i32;
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "popcnt")]
fn support_rows_popcnt(
    s: &Strip,
    h: usize,
    roi: Region,
    params: &SemiDenseParams,
    gy0: usize,
    can: &mut [i32],
) {
    support_rows_generic(s, h, roi, params, gy0, can)
}

/// [`support_rows_generic`] with hardware popcount where the CPU has it and `level` allows it.
#[allow(unsafe_code)]
fn support_rows(
    s: &Strip,
    h: usize,
    roi: Region,
    params: &SemiDenseParams,
    gy0: usize,
    can: &mut [i32],
    level: SimdLevel,
) {
    // Popcount alone belongs to the AVX2 level but is older: a CPU without AVX2 may still run it.
    #[cfg(target_arch = "x86_64")]
    if level >= SimdLevel::Avx2 && std::arch::is_x86_feature_detected!("popcnt") {
        // SAFETY: the CPU supports popcnt, the only feature `support_rows_popcnt` needs.
        return unsafe { support_rows_popcnt(s, h, roi, params, gy0, can) };
    }
    let _ = level;
    support_rows_generic(s, h, roi, params, gy0, can)
}

/// The support candidates (searched in two parallel bands of grid rows), less those their
/// neighbourhood does not confirm.
fn robust_support(
    s: &Strip,
    h: usize,
    roi: Region,
    params: &SemiDenseParams,
    level: SimdLevel,
) -> Vec<SupportPoint> {
    let step = params.support_step as usize;
    let (gw, gh) = (roi.w().div_ceil(step), roi.h().div_ceil(step));
    let mut can = vec![-1i32; gw * gh];
    let band = gh.div_ceil(2).max(1);
    crate::par::par_rows(&mut can, band * gw, |b, chunk| {
        support_rows(s, h, roi, params, b * band, chunk, level)
    });
    let win = params.incon_window as isize;
    let mut out = Vec::new();
    for gy in 0..gh {
        for gx in 0..gw {
            let d = can[gy * gw + gx];
            if d < 0 {
                continue;
            }
            let mut agree = 0u32;
            for ny in (gy as isize - win).max(0)..(gy as isize + win + 1).min(gh as isize) {
                for nx in (gx as isize - win).max(0)..(gx as isize + win + 1).min(gw as isize) {
                    let dn = can[ny as usize * gw + nx as usize];
                    if dn >= 0
                        && (ny as usize, nx as usize) != (gy, gx)
                        && ((dn - d).abs() as f32) <= params.incon_threshold
                    {
                        agree += 1;
                    }
                }
            }
            if agree >= params.incon_min_support {
                out.push(SupportPoint {
                    x: (roi.x0 + gx * step) as u32,
                    y: (roi.y0 + gy * step) as u32,
                    disparity: d as f32,
                });
            }
        }
    }
    out
}

/// ELAS's redundancy removal (see [`SemiDenseParams::redundant_threshold`]), in place in grid
/// order, so that a smooth surface keeps a lattice of points at most `redundant_max_dist` cells
/// apart rather than losing its whole interior.
fn thin_redundant(
    points: &[SupportPoint],
    roi: Region,
    params: &SemiDenseParams,
) -> Vec<SupportPoint> {
    if params.redundant_threshold < 0.0 {
        return points.to_vec();
    }
    let step = params.support_step as usize;
    let (gw, gh) = (roi.w().div_ceil(step), roi.h().div_ceil(step));
    let cell = |p: &SupportPoint| ((p.y as usize - roi.y0) / step, (p.x as usize - roi.x0) / step);
    let mut can = vec![f32::NAN; gw * gh];
    for p in points {
        let (gy, gx) = cell(p);
        can[gy * gw + gx] = p.disparity;
    }
    let reach = params.redundant_max_dist as isize;
    let mut out = Vec::with_capacity(points.len());
    for p in points {
        let (gy, gx) = cell(p);
        let redundant = [(-1isize, 0isize), (1, 0), (0, -1), (0, 1)].iter().all(|&(dx, dy)| {
            (1..=reach)
                .map(|j| (gx as isize + dx * j, gy as isize + dy * j))
                .take_while(|&(x, y)| x >= 0 && y >= 0 && (x as usize) < gw && (y as usize) < gh)
                .map(|(x, y)| can[y as usize * gw + x as usize])
                .find(|d| !d.is_nan())
                .is_some_and(|d| (d - p.disparity).abs() <= params.redundant_threshold)
        });
        if redundant {
            can[gy * gw + gx] = f32::NAN;
        } else {
            out.push(*p);
        }
    }
    out
}

/// The support points plus points on the border of `region` (its corners and every
/// `4 · step` px along its edges), each with the disparity of the nearest support point, so that
/// the triangulation covers the whole region.
fn with_border(points: &[SupportPoint], region: Region, step: u32) -> Vec<SupportPoint> {
    let mut out = points.to_vec();
    if points.is_empty() {
        return out;
    }
    let taken: HashSet<(u32, u32)> = points.iter().map(|p| (p.x, p.y)).collect();
    let (x_last, y_last) = ((region.x1 - 1) as u32, (region.y1 - 1) as u32);
    let spacing = (4 * step) as usize;
    let mut border = Vec::new();
    let xs: Vec<u32> =
        (region.x0..region.x1).step_by(spacing).map(|x| x as u32).chain([x_last]).collect();
    let ys: Vec<u32> =
        (region.y0..region.y1).step_by(spacing).map(|y| y as u32).chain([y_last]).collect();
    for &x in &xs {
        border.push((x, region.y0 as u32));
        border.push((x, y_last));
    }
    for &y in &ys {
        border.push((region.x0 as u32, y));
        border.push((x_last, y));
    }
    let mut seen = HashSet::new();
    for (x, y) in border {
        if taken.contains(&(x, y)) || !seen.insert((x, y)) {
            continue;
        }
        let nearest = points
            .iter()
            .min_by_key(|p| {
                let (dx, dy) = (p.x as i64 - x as i64, p.y as i64 - y as i64);
                dx * dx + dy * dy
            })
            .expect("non-empty");
        out.push(SupportPoint { x, y, disparity: nearest.disparity });
    }
    out
}

/// A triangulation vertex: a support point's position and disparity.
#[derive(Debug, Clone, Copy)]
struct SupportVertex {
    pos: Point2<f64>,
    d: f64,
}

impl HasPosition for SupportVertex {
    type Scalar = f64;
    fn position(&self) -> Point2<f64> {
        self.pos
    }
}

/// Rasterises the planes of the Delaunay triangles of `points` over `region` (row-major,
/// region-sized; NaN outside the convex hull).
fn prior_map(points: &[SupportPoint], region: Region) -> Result<Vec<f32>> {
    let mut prior = vec![f32::NAN; region.w() * region.h()];
    if points.len() < 3 {
        return Ok(prior);
    }
    let verts: Vec<SupportVertex> = points
        .iter()
        .map(|p| SupportVertex { pos: Point2::new(p.x as f64, p.y as f64), d: p.disparity as f64 })
        .collect();
    let dt = DelaunayTriangulation::<SupportVertex>::bulk_load(verts).map_err(|e| {
        Error::Numerical(format!("Delaunay triangulation of the support points failed: {e:?}"))
    })?;
    for face in dt.inner_faces() {
        let [v0, v1, v2] = face.vertices().map(|v| *v.data());
        let (e1x, e1y) = (v1.pos.x - v0.pos.x, v1.pos.y - v0.pos.y);
        let (e2x, e2y) = (v2.pos.x - v0.pos.x, v2.pos.y - v0.pos.y);
        let det = e1x * e2y - e1y * e2x;
        if det.abs() < 1e-9 {
            continue;
        }
        // d(p) = d0 + l1 (d1 − d0) + l2 (d2 − d0) with p − p0 = l1 e1 + l2 e2, i.e. the plane
        // d = d0 + a (x − x0) + b (y − y0).
        let (dd1, dd2) = (v1.d - v0.d, v2.d - v0.d);
        let a = (e2y * dd1 - e1y * dd2) / det;
        let b = (e1x * dd2 - e2x * dd1) / det;
        let vs = [v0.pos, v1.pos, v2.pos];
        let y_lo = vs.iter().map(|p| p.y).fold(f64::INFINITY, f64::min).ceil().max(region.y0 as f64)
            as usize;
        let y_hi = vs
            .iter()
            .map(|p| p.y)
            .fold(f64::NEG_INFINITY, f64::max)
            .floor()
            .min(region.y1 as f64 - 1.0);
        if y_hi < y_lo as f64 {
            continue;
        }
        const EPS: f64 = 1e-9;
        for y in y_lo..=y_hi as usize {
            // The triangle's span on this row: where the row crosses its edges.
            let yf = y as f64;
            let (mut xl, mut xr) = (f64::INFINITY, f64::NEG_INFINITY);
            for k in 0..3 {
                let (p, q) = (vs[k], vs[(k + 1) % 3]);
                if (p.y - yf) * (q.y - yf) > 0.0 {
                    continue;
                }
                let xs = if p.y == q.y {
                    [p.x, q.x]
                } else {
                    [p.x + (yf - p.y) / (q.y - p.y) * (q.x - p.x); 2]
                };
                for x in xs {
                    xl = xl.min(x);
                    xr = xr.max(x);
                }
            }
            let x_lo = (xl - EPS).ceil().max(region.x0 as f64);
            let x_hi = (xr + EPS).floor().min(region.x1 as f64 - 1.0);
            if x_hi < x_lo {
                continue;
            }
            let row = (y - region.y0) * region.w();
            let base = v0.d + b * (yf - v0.pos.y);
            for x in x_lo as usize..=x_hi as usize {
                prior[row + x - region.x0] = (base + a * (x as f64 - v0.pos.x)) as f32;
            }
        }
    }
    Ok(prior)
}

/// Per cell of a `grid_size` grid over a region: a bit set of the disparities (relative to
/// `min_disparity`) of the support points in that cell and its 8 neighbours, each ±1 px.
struct CandidateGrid {
    cell: usize,
    gw: usize,
    words: usize,
    bits: Vec<u64>,
}

impl CandidateGrid {
    fn new(points: &[SupportPoint], region: Region, params: &SemiDenseParams) -> CandidateGrid {
        let cell = params.grid_size as usize;
        let (gw, gh) = (region.w().div_ceil(cell), region.h().div_ceil(cell));
        let n = params.num_disparities as usize;
        let words = n.div_ceil(64);
        let mut own = vec![0u64; gw * gh * words];
        for p in points {
            let (x, y) = (p.x as usize, p.y as usize);
            if !(region.x0..region.x1).contains(&x) || !(region.y0..region.y1).contains(&y) {
                continue;
            }
            let c = ((y - region.y0) / cell * gw + (x - region.x0) / cell) * words;
            let d = p.disparity as i64 - params.min_disparity as i64;
            for k in (d - 1).max(0)..(d + 2).min(n as i64) {
                own[c + k as usize / 64] |= 1u64 << (k % 64);
            }
        }
        let mut bits = vec![0u64; gw * gh * words];
        for cy in 0..gh {
            for cx in 0..gw {
                let out = (cy * gw + cx) * words;
                for ny in cy.saturating_sub(1)..(cy + 2).min(gh) {
                    for nx in cx.saturating_sub(1)..(cx + 2).min(gw) {
                        let src = (ny * gw + nx) * words;
                        for k in 0..words {
                            bits[out + k] |= own[src + k];
                        }
                    }
                }
            }
        }
        CandidateGrid { cell, gw, words, bits }
    }

    /// The bit set of the cell holding region pixel `(rx, ry)`.
    #[inline(always)]
    fn at(&self, rx: usize, ry: usize) -> &[u64] {
        let c = (ry / self.cell * self.gw + rx / self.cell) * self.words;
        &self.bits[c..c + self.words]
    }
}

/// The prior penalty `(ln(γ + 1) − ln(γ + exp(−δ²/(2σ²)))) / β` tabulated in steps of 1/16 px.
struct PriorTable {
    pen: Vec<f32>,
}

impl PriorTable {
    const STEPS_PER_PX: f32 = 16.0;

    fn new(params: &SemiDenseParams) -> PriorTable {
        let (g, s2, b) = (
            params.prior_gamma as f64,
            2.0 * (params.prior_sigma as f64).powi(2),
            params.prior_beta as f64,
        );
        let n = ((params.num_disparities + 2 * params.plane_radius + 4) as f32 * Self::STEPS_PER_PX)
            as usize;
        let pen = (0..n)
            .map(|i| {
                let delta = i as f64 / Self::STEPS_PER_PX as f64;
                (((g + 1.0).ln() - (g + (-delta * delta / s2).exp()).ln()) / b) as f32
            })
            .collect();
        PriorTable { pen }
    }

    #[inline(always)]
    fn at(&self, delta: f32) -> f32 {
        let i = (delta.abs() * Self::STEPS_PER_PX + 0.5) as usize;
        self.pen[i.min(self.pen.len() - 1)]
    }
}

/// Which image a dense pass labels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum View {
    /// Left pixels `x` match right pixels `x − d`.
    Left,
    /// Right pixels `x` match left pixels `x + d`.
    Right,
}

/// Dense matching of one view over the image rows `rows` of `region` (whose `prior` and `grid`
/// are given): writes the band's disparity (left untouched where nothing was decided) and
/// confidence into `disp` and `conf`, row-major over the band.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn dense_view_generic(
    s: &Strip,
    view: View,
    region: Region,
    rows: (usize, usize),
    prior: &[f32],
    grid: &CandidateGrid,
    pen: &PriorTable,
    params: &SemiDenseParams,
    disp: &mut [f32],
    conf: &mut [f32],
) {
    let (own, other, tex) = match view {
        View::Left => (&s.cl, &s.cr, &s.tl),
        View::Right => (&s.cr, &s.cl, &s.tr),
    };
    let tex_min = (params.min_texture * 25.0).ceil() as u16;
    let d_min = params.min_disparity as i64;
    let d_max = d_min + params.num_disparities as i64 - 1;
    let radius = params.plane_radius as i64;
    let max_energy = MAX_COST as f32 + pen.at(1e6);
    let sign: i64 = match view {
        View::Left => -1,
        View::Right => 1,
    };
    let mut cands: Vec<(i64, f32)> = Vec::with_capacity(64);
    for y in rows.0..rows.1 {
        let row = s.idx(0, y);
        let ry = y - region.y0;
        for x in region.x0..region.x1 {
            let j = (y - rows.0) * region.w() + x - region.x0;
            let mu = prior[ry * region.w() + x - region.x0];
            if mu.is_nan() || tex[row + x] < tex_min {
                continue;
            }
            let d_hi = match view {
                View::Left => x as i64,
                View::Right => (s.w - 1 - x) as i64,
            }
            .min(d_max);
            if d_hi < d_min {
                continue;
            }
            let bits = own[row + x];
            // The other view's pixel for disparity d is x + sign·d (inside the image for
            // d_min..=d_hi).
            let base = (row + x) as i64;
            let m = mu.round() as i64;
            let (lo, hi) = ((m - radius).max(d_min), (m + radius).min(d_hi));
            cands.clear();
            let (mut e1, mut d1) = (f32::INFINITY, -1i64);
            macro_rules! eval {
                ($d:expr) => {{
                    let d: i64 = $d;
                    let e = (bits ^ other[(base + sign * d) as usize]).count_ones() as f32
                        + pen.at(d as f32 - mu);
                    cands.push((d, e));
                    if e < e1 {
                        (e1, d1) = (e, d);
                    }
                }};
            }
            for d in lo..=hi {
                eval!(d);
            }
            for (k, &word) in grid.at(x - region.x0, ry).iter().enumerate() {
                let mut word = word;
                while word != 0 {
                    let d = d_min + (k * 64) as i64 + word.trailing_zeros() as i64;
                    word &= word - 1;
                    if d > d_hi {
                        break;
                    }
                    if d < lo || d > hi {
                        eval!(d);
                    }
                }
            }
            if d1 < 0 {
                continue;
            }
            let e2 = cands
                .iter()
                .filter(|c| (c.0 - d1).abs() > 1)
                .map(|c| c.1)
                .fold(max_energy, f32::min);
            let margin = if e2 > 0.0 { ((e2 - e1) / e2).clamp(0.0, 1.0) } else { 0.0 };
            if margin < params.uniqueness {
                continue;
            }
            let mut d_sub = d1 as f32;
            // The right view only serves the left-right check, which integers decide as well.
            if view == View::Left && d1 > d_min && d1 < d_hi {
                // The winner is picked on single census costs, but their parabola is noisy
                // (pixel locking); the 3×3 sum of census costs around the pixel fits far better
                // (bad-0.5 6.6 % -> 0.3 % on the random-dot bench) for 27 popcounts a pixel.
                let [a, b, c] = box_costs(own, other, s, x, y, x as i64 + sign * d1, sign);
                let (a, b, c) = (a as f32, b as f32, c as f32);
                let denom = a - 2.0 * b + c;
                if denom > 0.0 {
                    d_sub += (0.5 * (a - c) / denom).clamp(-0.5, 0.5);
                }
            }
            disp[j] = d_sub;
            conf[j] = margin;
        }
    }
}

/// Census costs summed over the 3×3 pixels around `(x, y)` for the other view's pixels
/// `xo − step, xo, xo + step` (the disparities `d − 1, d, d + 1` when `xo = x + step·d`), columns
/// clamped to the image.
#[inline(always)]
fn box_costs(
    own: &[u64],
    other: &[u64],
    s: &Strip,
    x: usize,
    y: usize,
    xo: i64,
    step: i64,
) -> [u32; 3] {
    let last = s.w as i64 - 1;
    let mut c = [0u32; 3];
    if x >= 1
        && (x as i64) < last
        && xo - step.abs() >= 1
        && xo + step.abs() < last
        && y > s.y0
        && y + 1 < s.y1
    {
        // Interior: no clamping.
        for yy in y - 1..=y + 1 {
            let r = s.idx(0, yy);
            let a = &own[r + x - 1..r + x + 2];
            let base = (r as i64 + xo - 1) as usize;
            let b = &other[base - 1..base + 4];
            for (dx, &av) in a.iter().enumerate() {
                // Columns xo + dx − 1 + (k − 1)·step, k = 0, 1, 2.
                for (k, ck) in c.iter_mut().enumerate() {
                    let off = (dx as i64 + 1 + (k as i64 - 1) * step) as usize;
                    *ck += (av ^ b[off]).count_ones();
                }
            }
        }
        return c;
    }
    for yy in y.saturating_sub(1).max(s.y0)..(y + 2).min(s.y1) {
        let r = s.idx(0, yy);
        for dx in -1i64..=1 {
            let a = own[r + (x as i64 + dx).clamp(0, last) as usize];
            for (k, ck) in c.iter_mut().enumerate() {
                let xb = (xo + dx + (k as i64 - 1) * step).clamp(0, last) as usize;
                *ck += (a ^ other[r + xb]).count_ones();
            }
        }
    }
    c
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "popcnt,avx2")]
#[allow(clippy::too_many_arguments)]
fn dense_view_avx2(
    s: &Strip,
    view: View,
    region: Region,
    rows: (usize, usize),
    prior: &[f32],
    grid: &CandidateGrid,
    pen: &PriorTable,
    params: &SemiDenseParams,
    disp: &mut [f32],
    conf: &mut [f32],
) {
    dense_view_generic(s, view, region, rows, prior, grid, pen, params, disp, conf)
}

/// [`dense_view_generic`] with hardware popcount and rounding where the CPU has them and `level`
/// allows them.
#[allow(unsafe_code, clippy::too_many_arguments)]
fn dense_view(
    s: &Strip,
    view: View,
    region: Region,
    rows: (usize, usize),
    prior: &[f32],
    grid: &CandidateGrid,
    pen: &PriorTable,
    params: &SemiDenseParams,
    disp: &mut [f32],
    conf: &mut [f32],
    level: SimdLevel,
) {
    #[cfg(target_arch = "x86_64")]
    if level.allows(SimdLevel::Avx2) {
        // SAFETY: the CPU supports both features `dense_view_avx2` is compiled for.
        return unsafe {
            dense_view_avx2(s, view, region, rows, prior, grid, pen, params, disp, conf)
        };
    }
    let _ = level;
    dense_view_generic(s, view, region, rows, prior, grid, pen, params, disp, conf)
}

/// ELAS's gap interpolation: along rows, then columns, runs of at most `gap_width` invalid pixels
/// (inside the ROI and the mask) between two valid ones are filled linearly when the ends differ
/// by at most `gap_discontinuity`, else with the smaller (farther) disparity.
fn fill_gaps(
    disp: &mut FloatImage,
    conf: &mut FloatImage,
    roi: Region,
    mask: Option<&GrayImage>,
    params: &SemiDenseParams,
) {
    let max_gap = params.gap_width as usize;
    let inside =
        |x: usize, y: usize| mask.is_none_or(|m| m.get_pixel(x as u32, y as u32).0[0] != 0);
    // One pass over lines: `len` pixels, `at(k)` the image position of the k-th.
    let pass = |disp: &mut FloatImage,
                conf: &mut FloatImage,
                lines: usize,
                len: usize,
                at: &dyn Fn(usize, usize) -> (u32, u32)| {
        for line in 0..lines {
            let mut last: Option<usize> = None;
            for k in 0..len {
                let (x, y) = at(line, k);
                if !disp.get_pixel(x, y).0[0].is_finite() {
                    continue;
                }
                if let Some(a) = last
                    && k - a > 1
                    && k - a - 1 <= max_gap
                {
                    let (ax, ay) = at(line, a);
                    let (da, db) = (disp.get_pixel(ax, ay).0[0], disp.get_pixel(x, y).0[0]);
                    let c = 0.5 * conf.get_pixel(ax, ay).0[0].min(conf.get_pixel(x, y).0[0]);
                    for g in a + 1..k {
                        let (gx, gy) = at(line, g);
                        if !inside(gx as usize, gy as usize) {
                            continue;
                        }
                        let t = (g - a) as f32 / (k - a) as f32;
                        let v = if (da - db).abs() <= params.gap_discontinuity {
                            da + t * (db - da)
                        } else {
                            da.min(db)
                        };
                        disp.put_pixel(gx, gy, Luma([v]));
                        conf.put_pixel(gx, gy, Luma([c]));
                    }
                }
                last = Some(k);
            }
        }
    };
    pass(disp, conf, roi.h(), roi.w(), &|line, k| ((roi.x0 + k) as u32, (roi.y0 + line) as u32));
    pass(disp, conf, roi.w(), roi.h(), &|line, k| ((roi.x0 + line) as u32, (roi.y0 + k) as u32));
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use crate::stereo::metrics::disparity_metrics;

    /// Random-dot texture (two grey levels, as a projected dot pattern), smoothed with
    /// `[1 2 1]/4` along both axes, sampled with linear interpolation at any real column.
    struct Texture {
        w: usize,
        v: Vec<f32>,
    }

    impl Texture {
        fn new(seed: u64, w: usize, h: usize, lo: f32, hi: f32) -> Texture {
            let mut rng = Rng::new(seed);
            let raw: Vec<f32> =
                (0..w * h).map(|_| if rng.uniform() < 0.5 { lo } else { hi }).collect();
            let at = |x: isize, y: isize| {
                raw[y.clamp(0, h as isize - 1) as usize * w + x.clamp(0, w as isize - 1) as usize]
            };
            let mut v = vec![0f32; w * h];
            for y in 0..h as isize {
                for x in 0..w as isize {
                    let mut s = 0.0;
                    for (dy, wy) in [(-1, 1.0), (0, 2.0), (1, 1.0)] {
                        for (dx, wx) in [(-1, 1.0), (0, 2.0), (1, 1.0)] {
                            s += wy * wx * at(x + dx, y + dy);
                        }
                    }
                    v[y as usize * w + x as usize] = s / 16.0;
                }
            }
            Texture { w, v }
        }

        fn at(&self, x: f64, y: u32) -> f32 {
            let x = x.clamp(0.0, (self.w - 2) as f64);
            let (i, t) = (x.floor() as usize, (x - x.floor()) as f32);
            let row = &self.v[y as usize * self.w..];
            row[i] * (1.0 - t) + row[i + 1] * t
        }
    }

    /// An ideal rectified pair: a background plane whose disparity is `d0 + slope · x_left`, and a
    /// fronto-parallel box (disparity `d_box`) over the middle third of the columns and the middle
    /// half of the rows, each with its own texture. Returns (left, right, truth, occluded), where
    /// `occluded` marks the left pixels the right camera does not see.
    fn scene(
        w: u32,
        h: u32,
        d0: f64,
        slope: f64,
        d_box: f64,
    ) -> (GrayImage, GrayImage, FloatImage, GrayImage) {
        let tw = 2 * w as usize + 256;
        let bg = Texture::new(3, tw, h as usize, 40.0, 210.0);
        let fg = Texture::new(4, tw, h as usize, 30.0, 220.0);
        let in_box = |x: f64, y: u32| {
            (w as f64 / 3.0..2.0 * w as f64 / 3.0).contains(&x) && (h / 4..3 * h / 4).contains(&y)
        };
        let truth = FloatImage::from_fn(w, h, |x, y| {
            Luma([if in_box(x as f64, y) { d_box } else { d0 + slope * x as f64 } as f32])
        });
        let left = GrayImage::from_fn(w, h, |x, y| {
            let v = if in_box(x as f64, y) { fg.at(x as f64, y) } else { bg.at(x as f64, y) };
            Luma([v.round() as u8])
        });
        let right = GrayImage::from_fn(w, h, |xr, y| {
            let xr = xr as f64;
            let v = if in_box(xr + d_box, y) {
                fg.at(xr + d_box, y)
            } else {
                bg.at((xr + d0) / (1.0 - slope), y)
            };
            Luma([v.round() as u8])
        });
        let occluded = GrayImage::from_fn(w, h, |x, y| {
            let hidden =
                !in_box(x as f64, y) && in_box(x as f64 - (d0 + slope * x as f64) + d_box, y);
            Luma([if hidden { 255 } else { 0 }])
        });
        (left, right, truth, occluded)
    }

    /// Pixels to score: right correspondence exists for every searched disparity, not occluded.
    fn eval_mask(occluded: &GrayImage, x_min: u32) -> GrayImage {
        GrayImage::from_fn(occluded.width(), occluded.height(), |x, y| {
            Luma([if x >= x_min && occluded.get_pixel(x, y).0[0] == 0 { 255 } else { 0 }])
        })
    }

    #[test]
    fn slanted_plane_and_box_within_one_pixel_almost_everywhere() {
        // Property: on an ideal random-dot pair (slanted plane, disparity 12..32, plus a box at
        // 44), < 0.6 % of the claimed non-occluded pixels are off by > 1 px and < 1.1 % by > 0.5 px
        // (the sub-pixel fit; one census cost alone gives ~7 %), the mean error is < 0.25 px and
        // > 99 % of them get a disparity (measured: 0.28 %, 0.55 %, 0.14 px, 99.9 %).
        let (l, r, truth, occ) = scene(256, 192, 12.0, 0.08, 44.0);
        let params = SemiDenseParams { num_disparities: 64, ..Default::default() };
        let out = semi_dense(&l, &r, &params, None).unwrap();
        let m = disparity_metrics(&out.disparity, &truth, Some(&eval_mask(&occ, 64))).unwrap();
        assert!(m.bad_1_percent < 0.6, "{m:?}");
        assert!(m.bad_0_5_percent < 1.1, "{m:?}");
        assert!(m.epe_px < 0.25, "{m:?}");
        assert!(m.density_percent > 99.0, "{m:?}");
        for (d, c) in out.disparity.as_raw().iter().zip(out.confidence.as_raw()) {
            assert!((0.0..=1.0).contains(c), "confidence {c}");
            assert!(d.is_finite() || *c == 0.0, "invalid pixel with confidence {c}");
        }
    }

    #[test]
    fn survives_a_gain_offset_and_noise_between_the_views() {
        // Property: with the right view darkened (gain 0.7, offset +25 grey levels, as different
        // attenuation and backscatter give) and Gaussian noise of σ = 4 grey levels on both, the
        // slanted scene stays within 1 px on > 99 % of the claimed non-occluded pixels, > 99 % of
        // which get a disparity (measured: 0.5 % bad-1, 99.9 % dense).
        let (mut l, mut r, truth, occ) = scene(256, 192, 12.0, 0.08, 44.0);
        let mut rng = Rng::new(21);
        for p in l.pixels_mut() {
            p.0[0] = (p.0[0] as f64 + 4.0 * rng.normal()).round().clamp(0.0, 255.0) as u8;
        }
        for p in r.pixels_mut() {
            p.0[0] =
                (0.7 * p.0[0] as f64 + 25.0 + 4.0 * rng.normal()).round().clamp(0.0, 255.0) as u8;
        }
        let params = SemiDenseParams { num_disparities: 64, ..Default::default() };
        let out = semi_dense(&l, &r, &params, None).unwrap();
        let m = disparity_metrics(&out.disparity, &truth, Some(&eval_mask(&occ, 64))).unwrap();
        assert!(m.bad_1_percent < 1.0, "{m:?}");
        assert!(m.density_percent > 99.0, "{m:?}");
    }

    #[test]
    fn support_points_are_right_and_cover_the_grid() {
        // Property: every kept support point farther than the matching window (census 9x7 plus
        // the ±2 px pattern) from a depth edge is within 1 px of the true disparity (integer
        // disparities of a slanted plane), > 99 % of all are, and at least 80 % of the grid nodes
        // with a full disparity range keep one (measured 99.5 %, 90 %).
        let (l, r, truth, _) = scene(256, 192, 12.0, 0.08, 44.0);
        let params = SemiDenseParams { num_disparities: 64, ..Default::default() };
        let pts = support_points(&l, &r, &params, None).unwrap();
        let near_edge = |x: u32, y: u32| {
            let t = truth.get_pixel(x, y).0[0];
            (x.saturating_sub(6)..(x + 7).min(256)).any(|u| {
                (y.saturating_sub(5)..(y + 6).min(192))
                    .any(|v| (truth.get_pixel(u, v).0[0] - t).abs() > 1.0)
            })
        };
        let mut wrong = 0;
        for p in &pts {
            let t = truth.get_pixel(p.x, p.y).0[0];
            if (p.disparity - t).abs() > 1.0 {
                wrong += 1;
                assert!(near_edge(p.x, p.y), "{p:?} vs truth {t}");
            }
        }
        assert!((wrong as f64) < 0.01 * pts.len() as f64, "{wrong} of {}", pts.len());
        let nodes = (64..254).step_by(5).count() * (2..190).step_by(5).count();
        let kept = pts.iter().filter(|p| p.x >= 64).count();
        assert!(kept as f64 > 0.8 * nodes as f64, "{kept} of {nodes}");
    }

    #[test]
    fn prior_of_support_points_on_a_plane_is_that_plane() {
        // Property: support points sampled from a plane d = 10 + 0.05 x − 0.03 y (an irregular
        // set, corners included) give that plane at every pixel, to 1e-4 px; without the corners,
        // pixels outside the convex hull have no prior (inf).
        let plane = |x: u32, y: u32| 10.0 + 0.05 * x as f64 - 0.03 * y as f64;
        let mut rng = Rng::new(9);
        let mut pts: Vec<SupportPoint> = (0..60)
            .map(|_| {
                let (x, y) = (10 + rng.below(80) as u32, 10 + rng.below(60) as u32);
                SupportPoint { x, y, disparity: plane(x, y) as f32 }
            })
            .collect();
        pts.sort_by_key(|p| (p.x, p.y));
        pts.dedup_by_key(|p| (p.x, p.y));
        let inner = disparity_prior(&pts, 100, 80).unwrap();
        assert!(
            inner.get_pixel(0, 0).0[0].is_infinite() && inner.get_pixel(99, 79).0[0].is_infinite()
        );
        for (x, y) in [(0, 0), (99, 0), (0, 79), (99, 79)] {
            pts.push(SupportPoint { x, y, disparity: plane(x, y) as f32 });
        }
        let prior = disparity_prior(&pts, 100, 80).unwrap();
        for (x, y, p) in prior.enumerate_pixels() {
            assert!(
                (p.0[0] as f64 - plane(x, y)).abs() < 1e-4,
                "({x},{y}): {} vs {}",
                p.0[0],
                plane(x, y)
            );
        }
        assert!(
            disparity_prior(&[SupportPoint { x: 100, y: 0, disparity: 1.0 }], 100, 80).is_err()
        );
    }

    #[test]
    fn left_right_check_removes_the_occluded_strip() {
        // Property: the 14 px background strip beside the box that the right camera cannot see
        // keeps < 15 % of its pixels with the left-right check, while without the check (and
        // without speckle removal and gap filling, which also thin it) > 90 % get a (wrong)
        // disparity; so the check, not chance, empties it (measured: 6 % and 100 %).
        let (l, r, _, occ) = scene(240, 160, 10.0, 0.0, 24.0);
        let params = SemiDenseParams { num_disparities: 40, ..Default::default() };
        let frac = |p: &SemiDenseParams| {
            let out = semi_dense(&l, &r, p, None).unwrap();
            let (mut n, mut valid) = (0, 0);
            for (x, y, o) in occ.enumerate_pixels() {
                if o.0[0] != 0 {
                    n += 1;
                    valid += usize::from(out.disparity.get_pixel(x, y).0[0].is_finite());
                }
            }
            assert!(n > 500, "{n}");
            valid as f64 / n as f64
        };
        let with = frac(&params);
        let without =
            frac(&SemiDenseParams { lr_max_diff: -1.0, speckle_size: 0, gap_width: 0, ..params });
        assert!(with < 0.15, "with the check {with}");
        assert!(without > 0.9, "without the check {without}");
    }

    #[test]
    fn mask_limits_output_to_the_mask() {
        // Property: nothing outside the mask gets a disparity; > 97 % of the mask is within 1 px
        // (measured 99.1 %).
        let (l, r, truth, _) = scene(240, 160, 10.0, 0.05, 30.0);
        let mask = GrayImage::from_fn(240, 160, |x, y| {
            Luma([if (90..170).contains(&x) && (30..120).contains(&y) { 255 } else { 0 }])
        });
        let params = SemiDenseParams { num_disparities: 40, ..Default::default() };
        let out = semi_dense(&l, &r, &params, Some(&mask)).unwrap();
        let mut good = 0;
        for (x, y, p) in out.disparity.enumerate_pixels() {
            if mask.get_pixel(x, y).0[0] == 0 {
                assert!(p.0[0].is_infinite(), "pixel ({x},{y}) outside the mask has {}", p.0[0]);
            } else {
                good += usize::from((p.0[0] - truth.get_pixel(x, y).0[0]).abs() <= 1.0);
            }
        }
        assert!(good as f64 > 0.97 * 80.0 * 90.0, "{good}");
        let empty = semi_dense(&l, &r, &params, Some(&GrayImage::new(240, 160))).unwrap();
        assert!(empty.disparity.as_raw().iter().all(|d| d.is_infinite()));
    }

    #[test]
    fn textureless_pixels_get_no_disparity() {
        // Property: a flat grey band (no texture for the census to match) stays invalid instead
        // of being filled by the prior, except for the gap filling at most gap_width px into it.
        let (mut l, mut r, _, _) = scene(200, 120, 10.0, 0.0, 10.0);
        for y in 50..80 {
            for x in 0..200 {
                l.put_pixel(x, y, Luma([128]));
                r.put_pixel(x, y, Luma([128]));
            }
        }
        let out = semi_dense(
            &l,
            &r,
            &SemiDenseParams { num_disparities: 32, ..Default::default() },
            None,
        )
        .unwrap();
        for y in 57..73 {
            for x in 0..200 {
                assert!(out.disparity.get_pixel(x, y).0[0].is_infinite(), "({x},{y})");
            }
        }
    }

    #[test]
    fn bad_input_is_refused_with_a_reason() {
        let a = GrayImage::new(64, 48);
        let b = GrayImage::new(60, 48);
        let p = SemiDenseParams { num_disparities: 16, ..Default::default() };
        assert!(semi_dense(&a, &b, &p, None).unwrap_err().to_string().contains("64x48"));
        let e = semi_dense(&a, &a, &SemiDenseParams::default(), None).unwrap_err();
        assert!(e.to_string().contains("does not fit"), "{e}");
        for (bad, field) in [
            (SemiDenseParams { support_step: 0, ..p }, "support_step"),
            (SemiDenseParams { support_ratio: 1.5, ..p }, "support_ratio"),
            (SemiDenseParams { prior_sigma: 0.0, ..p }, "prior_sigma"),
            (SemiDenseParams { prior_beta: f32::NAN, ..p }, "prior_beta"),
            (SemiDenseParams { grid_size: 0, ..p }, "grid_size"),
            (SemiDenseParams { uniqueness: 1.0, ..p }, "uniqueness"),
        ] {
            let e = semi_dense(&a, &a, &bad, None).unwrap_err().to_string();
            assert!(e.contains(field), "{field}: {e}");
        }
        let e = semi_dense(&a, &a, &p, Some(&GrayImage::new(10, 10))).unwrap_err();
        assert!(e.to_string().contains("mask"), "{e}");
    }

    #[test]
    fn every_simd_level_gives_the_portable_disparities() {
        // Property: at every vector level the CPU has, the census, the support search and the
        // dense matching compute exactly the portable numbers: identical support points and
        // bit-identical disparity and confidence, on a noisy pair with a gain change between the
        // views, with and without a mask.
        let levels = crate::stereo::simd::levels_to_test("semi-dense");
        let (mut l, mut r, _, _) = scene(256, 160, 12.0, 0.08, 44.0);
        let mut rng = Rng::new(5);
        for p in l.pixels_mut() {
            p.0[0] = (p.0[0] as f64 + 3.0 * rng.normal()).round().clamp(0.0, 255.0) as u8;
        }
        for p in r.pixels_mut() {
            p.0[0] =
                (0.8 * p.0[0] as f64 + 20.0 + 3.0 * rng.normal()).round().clamp(0.0, 255.0) as u8;
        }
        let mask = GrayImage::from_fn(256, 160, |x, y| {
            Luma([if (70..230).contains(&x) && (20..150).contains(&y) { 255 } else { 0 }])
        });
        let params = SemiDenseParams { num_disparities: 64, ..Default::default() };
        let same = |a: &FloatImage, b: &FloatImage| {
            a.as_raw().iter().zip(b.as_raw()).all(|(x, y)| x.to_bits() == y.to_bits())
        };
        let roi = Region { x0: 0, x1: 256, y0: 0, y1: 160 };
        let support =
            |level| robust_support(&Strip::new(&l, &r, 0, 160, level), 160, roi, &params, level);
        let support_slow = support(SimdLevel::Portable);
        assert!(support_slow.len() > 500, "{}", support_slow.len());
        for m in [None, Some(&mask)] {
            let slow = semi_dense_at(&l, &r, &params, m, SimdLevel::Portable).unwrap();
            assert!(
                slow.disparity.as_raw().iter().filter(|d| d.is_finite()).count() > 256 * 160 / 3
            );
            for &level in &levels {
                let fast = semi_dense_at(&l, &r, &params, m, level).unwrap();
                assert!(
                    same(&fast.disparity, &slow.disparity)
                        && same(&fast.confidence, &slow.confidence),
                    "{level:?}, mask {}",
                    m.is_some()
                );
            }
        }
        for &level in &levels {
            assert_eq!(support(level), support_slow, "{level:?}");
        }
    }

    #[test]
    fn pools_of_one_and_three_threads_give_the_same_bits() {
        // Property: the bands and views run through joins on the shared pool; the result does
        // not depend on the pool size (bit-identical disparity and confidence).
        let (l, r, _, _) = scene(256, 192, 12.0, 0.08, 44.0);
        let params = SemiDenseParams { num_disparities: 64, ..Default::default() };
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| semi_dense(&l, &r, &params, None).unwrap())
        };
        let (a, b) = (run(1), run(3));
        assert!(
            a.disparity
                .as_raw()
                .iter()
                .zip(b.disparity.as_raw())
                .all(|(x, y)| x.to_bits() == y.to_bits())
        );
        assert!(
            a.confidence
                .as_raw()
                .iter()
                .zip(b.confidence.as_raw())
                .all(|(x, y)| x.to_bits() == y.to_bits())
        );
    }
}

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
//!
//! # Layout
//!
//! This module holds the parameters, the entry points and what one match sets up (the mask's box,
//! each pixel's disparity window, the `Pass` every stage reads). The stages are submodules:
//! `row_costs` (the costs of one row), `path_update` (one path step, portable and AVX2),
//! `passes` (the 8- and 4-path aggregation in two passes), `sweep` (the 5- and 3-direction single
//! sweep), `decider` (winner, uniqueness, sub-pixel, left-right check) and `speckle` (speckle
//! filtering).

use super::bounds::DisparityBounds;
use super::census::census_transform_at;
use super::cost::CostVolume;
use super::simd::SimdLevel;
use super::{DisparityResult, check_pair};
use crate::error::{Error, Result};
use crate::pfm::FloatImage;
use image::{GrayImage, Luma};

mod decider;
mod passes;
mod path_update;
mod row_costs;
mod speckle;
mod sweep;

use passes::aggregate_and_decide;
pub use speckle::remove_speckles;
pub use sweep::FIVE_PATH_WARMUP;
use sweep::{five_path_decide, three_way_decide};

/// Parameters of [`sgm`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SgmParams {
    /// Smallest disparity searched (px, ≥ 0).
    pub min_disparity: i32,
    /// Number of disparities searched: `[min_disparity, min_disparity + num_disparities)`.
    pub num_disparities: u32,
    /// Penalty for disparity changes of ±1 between neighbours (census cost units, max cost 62).
    pub p1: u16,
    /// Penalty for larger changes, before gradient adaptation (at most [`MAX_P2`]).
    pub p2: u16,
    /// Intensity difference (grey levels) at which `P2` is halved.
    pub p2_gamma: f32,
    /// Aggregate along 8 paths (`true`) or only the 4 axis-aligned ones (`false`, faster).
    pub eight_paths: bool,
    /// Aggregate 5 directions in one downward sweep instead (left-to-right, right-to-left,
    /// top-left, top, top-right: OpenCV's `MODE_SGBM` set): no `S` volume, costs computed once;
    /// overrides `eight_paths`. The two image halves run on two threads, the lower one starting
    /// its paths [`FIVE_PATH_WARMUP`] rows above its first row, so the result is close to but
    /// not exactly that of one sweep over the whole image.
    pub five_paths: bool,
    /// Aggregate 3 directions in one downward sweep instead (left-to-right, right-to-left, top:
    /// the set of OpenCV's `MODE_SGBM_3WAY`), the fastest mode; overrides `five_paths` and
    /// `eight_paths`. Split over two threads as `five_paths` is.
    pub three_way: bool,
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
            five_paths: false,
            three_way: false,
            uniqueness: 0.03,
            lr_max_diff: 1.0,
            speckle_size: 100,
            speckle_range: 1.0,
        }
    }
}

/// Axis-aligned box `[x0, x0 + w) × [y0, y0 + h)`.
#[derive(Debug, Clone, Copy)]
struct Roi {
    x0: usize,
    y0: usize,
    w: usize,
    h: usize,
}

/// Runs census + SGM on a rectified grey pair. With `mask`, only pixels where it is non-zero get a
/// disparity and the work is limited to the mask's bounding box. Same as
/// [`sgm_bounded`] without bounds.
pub fn sgm(
    left: &GrayImage,
    right: &GrayImage,
    params: &SgmParams,
    mask: Option<&GrayImage>,
) -> Result<DisparityResult> {
    sgm_bounded(left, right, params, mask, None)
}

/// Census + SGM with per-pixel disparity bounds.
///
/// The search covers `params`' range narrowed to [`DisparityBounds::global_range`] inside the
/// mask (fewer disparities: less work). Each pixel's costs outside its own integer window
/// `floor(lo) ..= ceil(hi)` are set to the maximal census cost, so the paths through it carry no
/// evidence there, and its winner, uniqueness margin and sub-pixel parabola are taken inside the
/// window only, so it never picks a disparity outside it (sub-pixel refinement may move the result
/// by less than half a pixel past the window). Pixels with an empty window get no disparity.
pub fn sgm_bounded(
    left: &GrayImage,
    right: &GrayImage,
    params: &SgmParams,
    mask: Option<&GrayImage>,
    bounds: Option<&DisparityBounds>,
) -> Result<DisparityResult> {
    check_pair(left, right, params.min_disparity, params.num_disparities)?;
    run(left, Source::Census(right), params, mask, bounds, SimdLevel::default())
}

/// SGM aggregation, decision and post-processing (as [`sgm_bounded`]) over a cost volume from
/// any source (a CNN's similarities quantised by [`CostVolume::from_similarity`], a volume of
/// another cost), instead of census costs. `guide` is the rectified left grey image: it gives
/// the size and adapts `P2` to its gradient. `params`' disparity range must equal the volume's;
/// `P1`/`P2` are in the volume's cost units.
pub fn sgm_volume(
    volume: &CostVolume,
    guide: &GrayImage,
    params: &SgmParams,
    mask: Option<&GrayImage>,
    bounds: Option<&DisparityBounds>,
) -> Result<DisparityResult> {
    volume.validate()?;
    if (volume.width, volume.height) != guide.dimensions() {
        return Err(Error::Mismatch(format!(
            "cost volume is {}x{} but the guide image is {}x{}; build the volume from this pair",
            volume.width,
            volume.height,
            guide.width(),
            guide.height()
        )));
    }
    if (volume.min_disparity, volume.num_disparities)
        != (params.min_disparity, params.num_disparities)
    {
        return Err(Error::Mismatch(format!(
            "cost volume covers disparities {}..{} but the parameters ask for {}..{}; give the volume's range",
            volume.min_disparity,
            volume.min_disparity as i64 + volume.num_disparities as i64,
            params.min_disparity,
            params.min_disparity as i64 + params.num_disparities as i64
        )));
    }
    check_pair(guide, guide, params.min_disparity, params.num_disparities)?;
    run(guide, Source::Volume(volume), params, mask, bounds, SimdLevel::default())
}

/// Where the matching costs come from.
#[derive(Clone, Copy)]
enum Source<'a> {
    /// Census of the left image against this right image.
    Census(&'a GrayImage),
    /// A precomputed volume.
    Volume(&'a CostVolume),
}

/// The match behind [`sgm_bounded`] and [`sgm_volume`], with vector code up to `level`.
fn run(
    left: &GrayImage,
    source: Source<'_>,
    params: &SgmParams,
    mask: Option<&GrayImage>,
    bounds: Option<&DisparityBounds>,
    level: SimdLevel,
) -> Result<DisparityResult> {
    // A path cost is at most max cost 255 + p2 (the update subtracts the previous minimum, and
    // min(.., min_prev + p2) − min_prev <= p2), so the sum of 8 paths stays inside u16 without
    // saturating while 8 (255 + p2) <= 65 535, i.e. p2 <= 7 936; MAX_P2 keeps a margin. (The
    // learned matchers' tuning asked for more than the earlier cap of 1000.)
    if params.p1 == 0
        || params.p2 <= params.p1
        || params.p2 > MAX_P2
        || params.p2_gamma.is_nan()
        || params.p2_gamma <= 0.0
    {
        return Err(Error::invalid(
            "p1/p2",
            format!("need 0 < p1 < p2 <= {MAX_P2} and p2_gamma > 0, got {params:?}"),
        ));
    }
    let (w, h) = (left.width() as usize, left.height() as usize);
    if let Some(m) = mask
        && m.dimensions() != left.dimensions()
    {
        return Err(Error::Mismatch(format!(
            "mask is {}x{}, images are {w}x{h}",
            m.width(),
            m.height()
        )));
    }
    if let Some(b) = bounds {
        b.check(w as u32, h as u32)?;
    }
    let mut disparity = FloatImage::from_pixel(w as u32, h as u32, Luma([f32::INFINITY]));
    let mut confidence = FloatImage::new(w as u32, h as u32);
    let Some(roi) = mask_roi(mask, w, h) else {
        return Ok(DisparityResult { disparity, confidence, vertical: None });
    };
    let (mut d_min, mut d_end) =
        (params.min_disparity as i64, params.min_disparity as i64 + params.num_disparities as i64);
    if let Some(b) = bounds {
        let Some((lo, n)) = b.global_range(mask) else {
            return Ok(DisparityResult { disparity, confidence, vertical: None });
        };
        d_min = d_min.max(lo as i64);
        d_end = d_end.min(lo as i64 + n as i64);
    }
    if d_end <= d_min {
        return Ok(DisparityResult { disparity, confidence, vertical: None });
    }
    let d_n = (d_end - d_min) as usize;
    let census = match source {
        Source::Census(right) => Some(crate::par::join(
            || census_transform_at(left, level),
            || census_transform_at(right, level),
        )),
        Source::Volume(_) => None,
    };
    let costs = match (&census, &source) {
        (Some((cl, cr)), _) => Costs::Census { cl, cr },
        (None, Source::Volume(v)) => Costs::Volume {
            data: &v.data,
            n: v.num_disparities as usize,
            offset: (d_min - v.min_disparity as i64) as usize,
            max: v.max_cost,
        },
        (None, Source::Census(_)) => unreachable!("census computed above"),
    };
    let mut img: Vec<u8> = Vec::with_capacity(roi.w * roi.h);
    for y in 0..roi.h {
        img.extend_from_slice(&left.as_raw()[(roi.y0 + y) * w + roi.x0..][..roi.w]);
    }
    let win = windows(roi, d_min, d_n, bounds);
    let (p1, p2_base, gamma) = (params.p1, params.p2 as f32, params.p2_gamma);
    // P2 adapted to the grey-level step along the path, via a table over |ΔI|.
    let p2_table: [u16; 256] =
        std::array::from_fn(|g| ((p2_base * gamma / (gamma + g as f32)) as u16).max(p1 + 1));
    let pass = Pass {
        costs,
        img_w: w,
        roi,
        d_min,
        d_n,
        dp: d_n.div_ceil(LANES) * LANES,
        img: &img,
        win: &win,
        p1,
        p2_table,
        eight: params.eight_paths,
    };
    let (sub, conf) = if params.three_way {
        three_way_decide(&pass, params, level)
    } else if params.five_paths {
        five_path_decide(&pass, params, level)
    } else {
        aggregate_and_decide(&pass, params, level)
    };
    let (dst_d, dst_c): (&mut [f32], &mut [f32]) = (&mut disparity, &mut confidence);
    for y in 0..roi.h {
        let g = (roi.y0 + y) * w + roi.x0;
        let (sd, sc) = (&sub[y * roi.w..][..roi.w], &conf[y * roi.w..][..roi.w]);
        let (dd, dc) = (&mut dst_d[g..][..roi.w], &mut dst_c[g..][..roi.w]);
        let m = mask.map(|m| &m.as_raw()[g..][..roi.w]);
        for x in 0..roi.w {
            if m.is_none_or(|m| m[x] != 0) && sd[x].is_finite() {
                (dd[x], dc[x]) = (sd[x], sc[x]);
            }
        }
    }
    if params.speckle_size > 0 {
        remove_speckles(&mut disparity, &mut confidence, params.speckle_size, params.speckle_range);
    }
    Ok(DisparityResult { disparity, confidence, vertical: None })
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

/// Per ROI pixel, the candidate disparities `[a, b]` (relative to `d_min`; `a > b`: none): those
/// whose right pixel `gx − d_min − d` is inside the image, within the pixel's bounds.
fn windows(roi: Roi, d_min: i64, d_n: usize, bounds: Option<&DisparityBounds>) -> Vec<(i16, i16)> {
    let mut win = Vec::with_capacity(roi.w * roi.h);
    for y in 0..roi.h {
        for x in 0..roi.w {
            let gx = (roi.x0 + x) as i64;
            let (mut a, mut b) = (0i64, (gx - d_min).min(d_n as i64 - 1));
            if let Some(bd) = bounds {
                let gi = (roi.y0 + y) * bd.width as usize + roi.x0 + x;
                let (lo, hi) = (bd.lo[gi], bd.hi[gi]);
                if lo <= hi {
                    a = a.max((lo.floor() as i64).saturating_sub(d_min));
                    b = b.min((hi.ceil() as i64).saturating_sub(d_min));
                } else {
                    b = -1;
                }
            }
            if a > b {
                (a, b) = (1, 0);
            }
            win.push((a as i16, b as i16));
        }
    }
    win
}

/// Width of the vector unit in u16 lanes; path vectors are padded to a multiple of it.
const LANES: usize = 16;

/// Value of padded and missing path entries: adding `P1` saturates, so it never wins a minimum.
const BIG: u16 = u16::MAX;

/// The largest P2 ([`SgmParams::p2`]) the u16 path sums hold without saturating (see `run`).
pub const MAX_P2: u16 = 4000;

/// The costs a pass reads.
#[derive(Clone, Copy)]
enum Costs<'a> {
    /// Census strings of both images (Hamming distance per disparity).
    Census { cl: &'a [u64], cr: &'a [u64] },
    /// A [`CostVolume`]'s data; `offset` = searched `d_min` − the volume's `min_disparity`.
    Volume { data: &'a [u8], n: usize, offset: usize, max: u8 },
}

/// Everything one aggregation pass reads.
struct Pass<'a> {
    costs: Costs<'a>,
    img_w: usize,
    roi: Roi,
    d_min: i64,
    /// Disparities searched.
    d_n: usize,
    /// `d_n` rounded up to a multiple of [`LANES`].
    dp: usize,
    /// Left grey levels of the ROI (for the adaptive P2).
    img: &'a [u8],
    win: &'a [(i16, i16)],
    p1: u16,
    p2_table: [u16; 256],
    eight: bool,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use crate::stereo::metrics::disparity_metrics;

    /// A random-dot pair (like a projected dot pattern) of a fronto-parallel plane in front of a
    /// background plane: the right image is the left shifted by the true disparity.
    pub(super) fn pair(w: u32, h: u32, d_fg: u32, d_bg: u32) -> (GrayImage, GrayImage, FloatImage) {
        // Each surface has its own texture, indexed by the left-image column that sees it.
        let mut rng = Rng::new(11);
        let tex_w = w + 64;
        let mut texture = || -> Vec<u8> {
            (0..tex_w * h).map(|_| if rng.uniform() < 0.5 { 40 } else { 210 }).collect()
        };
        let (tex_fg, tex_bg) = (texture(), texture());
        let at = |tex: &[u8], x: i64, y: u32| {
            tex[(y * tex_w + (x + 32).clamp(0, tex_w as i64 - 1) as u32) as usize]
        };
        let fg =
            |x: u32, y: u32| (w / 3..2 * w / 3).contains(&x) && (h / 4..3 * h / 4).contains(&y);
        let truth = FloatImage::from_fn(w, h, |x, y| {
            Luma([if fg(x, y) { d_fg as f32 } else { d_bg as f32 }])
        });
        let left = GrayImage::from_fn(w, h, |x, y| {
            Luma([if fg(x, y) { at(&tex_fg, x as i64, y) } else { at(&tex_bg, x as i64, y) }])
        });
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
        // Property: on an ideal random-dot pair, > 99.5 % of the non-occluded pixels that get a
        // disparity are within 1 px, and the map covers > 97 % of them (measured 99.85 %, 99.4 %).
        let (l, r, truth) = pair(160, 96, 24, 10);
        let params = SgmParams { num_disparities: 40, ..Default::default() };
        let out = sgm(&l, &r, &params, None).unwrap();
        // Exclude the left border where the right view does not exist, and the background strip
        // that the foreground hides from the right camera.
        let fg = |x: u32, y: u32| {
            (160 / 3..2 * 160 / 3).contains(&x) && (96 / 4..3 * 96 / 4).contains(&y)
        };
        let eval_mask = GrayImage::from_fn(160, 96, |x, y| {
            let occluded = !fg(x, y) && x >= 10 && fg(x - 10 + 24, y);
            Luma([if x >= 40 && !occluded { 255 } else { 0 }])
        });
        let m = disparity_metrics(&out.disparity, &truth, Some(&eval_mask)).unwrap();
        assert!(m.bad_1_percent < 0.5, "{m:?}");
        assert!(m.density_percent > 97.0, "{m:?}");
        assert!(m.epe_px < 0.25, "{m:?}");
    }

    #[test]
    fn mask_limits_output_to_the_mask() {
        let (l, r, _) = pair(160, 96, 24, 10);
        let mask = GrayImage::from_fn(160, 96, |x, y| {
            Luma([if (60..100).contains(&x) && (30..60).contains(&y) { 255 } else { 0 }])
        });
        let params = SgmParams { num_disparities: 40, ..Default::default() };
        let out = sgm(&l, &r, &params, Some(&mask)).unwrap();
        for (x, y, p) in out.disparity.enumerate_pixels() {
            if mask.get_pixel(x, y).0[0] == 0 {
                assert!(p.0[0].is_infinite(), "pixel ({x},{y}) outside the mask has {}", p.0[0]);
            }
        }
        let inside = out
            .disparity
            .enumerate_pixels()
            .filter(|&(x, y, p)| mask.get_pixel(x, y).0[0] != 0 && (p.0[0] - 24.0).abs() < 1.0)
            .count();
        assert!(inside as f64 > 0.97 * 40.0 * 30.0, "{inside}");
    }

    #[test]
    fn bad_input_is_refused_with_a_reason() {
        let a = GrayImage::new(64, 48);
        let b = GrayImage::new(60, 48);
        assert!(
            sgm(&a, &b, &SgmParams::default(), None).unwrap_err().to_string().contains("64x48")
        );
        let e = sgm(&a, &a, &SgmParams { num_disparities: 128, ..Default::default() }, None)
            .unwrap_err();
        assert!(e.to_string().contains("does not fit"), "{e}");
        let e = sgm(
            &a,
            &a,
            &SgmParams { num_disparities: 16, p1: 10, p2: 5, ..Default::default() },
            None,
        )
        .unwrap_err();
        assert!(e.to_string().contains("p1"), "{e}");
    }

    pub(super) fn same_bits(a: &[f32], b: &[f32]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
    }

    /// The largest P2 the path sums hold: at `MAX_P2` every SIMD level still gives the portable
    /// disparities bit for bit, on a pair where the penalties matter (the result differs from
    /// the default P2's); one more is refused, naming the bound.
    #[test]
    fn the_largest_p2_is_accepted_and_exact_and_more_is_refused() {
        let (l, r, _) = pair(120, 64, 20, 7);
        let params = SgmParams {
            min_disparity: 3,
            num_disparities: 37,
            p1: 30,
            p2: MAX_P2,
            ..Default::default()
        };
        let slow = run(&l, Source::Census(&r), &params, None, None, SimdLevel::Portable).unwrap();
        let default = run(
            &l,
            Source::Census(&r),
            &SgmParams { p1: 30, p2: 300, ..params },
            None,
            None,
            SimdLevel::Portable,
        )
        .unwrap();
        assert!(!same_bits(slow.disparity.as_raw(), default.disparity.as_raw()));
        for level in crate::stereo::simd::levels_to_test("sgm") {
            let fast = run(&l, Source::Census(&r), &params, None, None, level).unwrap();
            assert!(same_bits(fast.disparity.as_raw(), slow.disparity.as_raw()), "{level:?}");
        }
        let e = run(
            &l,
            Source::Census(&r),
            &SgmParams { p2: MAX_P2 + 1, ..params },
            None,
            None,
            SimdLevel::Portable,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains(&format!("p2 <= {MAX_P2}")), "{e}");
    }

    #[test]
    fn every_simd_level_gives_the_portable_disparities() {
        // Property: at every vector level the CPU has (AVX2, AVX-512), the path updates, the
        // decision and the census compute exactly the portable numbers: bit-identical raw
        // disparity and confidence of the aggregation (disparity count 37, not a multiple of 16),
        // and of whole matches for 8 paths, 4 paths, 5 and 3 directions, census and volume costs,
        // with and without a mask and per-pixel bounds.
        let levels = crate::stereo::simd::levels_to_test("sgm");
        let (l, r, _) = pair(120, 64, 20, 7);
        let (cl, cr) = (
            census_transform_at(&l, SimdLevel::Portable),
            census_transform_at(&r, SimdLevel::Portable),
        );
        for eight in [true, false] {
            let params = SgmParams {
                num_disparities: 37,
                min_disparity: 3,
                eight_paths: eight,
                ..Default::default()
            };
            let roi = Roi { x0: 0, y0: 0, w: 120, h: 64 };
            let p2_table: [u16; 256] =
                std::array::from_fn(|g| ((100.0 * 12.0 / (12.0 + g as f32)) as u16).max(8));
            let win = windows(roi, 3, 37, None);
            let pass = Pass {
                costs: Costs::Census { cl: &cl, cr: &cr },
                img_w: 120,
                roi,
                d_min: 3,
                d_n: 37,
                dp: 48,
                img: l.as_raw(),
                win: &win,
                p1: 7,
                p2_table,
                eight,
            };
            let slow = aggregate_and_decide(&pass, &params, SimdLevel::Portable);
            assert!(slow.0.iter().filter(|d| d.is_finite()).count() > 120 * 64 / 2);
            for &level in &levels {
                let fast = aggregate_and_decide(&pass, &params, level);
                assert!(
                    same_bits(&fast.0, &slow.0) && same_bits(&fast.1, &slow.1),
                    "{level:?}, eight_paths = {eight}"
                );
            }
        }
        let (l, r, _) = pair(160, 200, 24, 10);
        let vol = CostVolume::census(&l, &r, 2, 43).unwrap();
        let mask = GrayImage::from_fn(160, 200, |x, y| {
            Luma([if (30..140).contains(&x) && (10..190).contains(&y) { 255 } else { 0 }])
        });
        let mut b = DisparityBounds::uniform(160, 200, 4.0, 30.0);
        for i in (0..160 * 200).step_by(5) {
            (b.lo[i], b.hi[i]) = (20.0, 27.0);
        }
        for (eight, five, three) in
            [(true, false, false), (false, false, false), (true, true, false), (false, false, true)]
        {
            let params = SgmParams {
                min_disparity: 2,
                num_disparities: 43,
                eight_paths: eight,
                five_paths: five,
                three_way: three,
                ..Default::default()
            };
            for (m, bd) in [(None, None), (Some(&mask), Some(&b))] {
                for (k, src) in [Source::Census(&r), Source::Volume(&vol)].into_iter().enumerate() {
                    let slow = run(&l, src, &params, m, bd, SimdLevel::Portable).unwrap();
                    // Not vacuous: without a mask most pixels get a disparity (measured 89 %); with
                    // the mask (110x180 px) and the bounds (every fifth pixel held to 20..27 px)
                    // about a third of the mask does (measured 32 %).
                    let valid = slow.disparity.as_raw().iter().filter(|d| d.is_finite()).count();
                    let need = if m.is_some() { 110 * 180 / 4 } else { 160 * 200 * 3 / 4 };
                    assert!(
                        valid > need,
                        "{valid} valid: eight {eight} five {five} three {three} source {k} mask {}",
                        m.is_some()
                    );
                    for &level in &levels {
                        let fast = run(&l, src, &params, m, bd, level).unwrap();
                        assert!(
                            same_bits(fast.disparity.as_raw(), slow.disparity.as_raw())
                                && same_bits(fast.confidence.as_raw(), slow.confidence.as_raw()),
                            "{level:?}: eight {eight} five {five} three {three} source {k} mask {}",
                            m.is_some()
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn full_range_bounds_change_nothing_and_narrow_bounds_are_respected() {
        // Property: bounds equal to the search range give bit-identical output; per-pixel bounds
        // are never left by more than the 0.5 px sub-pixel step past floor(lo)..=ceil(hi).
        let (l, r, _) = pair(160, 96, 24, 10);
        let params = SgmParams { num_disparities: 40, ..Default::default() };
        let plain = sgm(&l, &r, &params, None).unwrap();
        let full =
            sgm_bounded(&l, &r, &params, None, Some(&DisparityBounds::uniform(160, 96, 0.0, 39.0)))
                .unwrap();
        assert_eq!(plain.disparity.as_raw(), full.disparity.as_raw());
        let mut b = DisparityBounds::uniform(160, 96, 5.0, 15.5);
        for i in 0..160 * 96 {
            if i % 3 == 0 {
                (b.lo[i], b.hi[i]) = (20.2, 27.0);
            }
        }
        let out =
            sgm_bounded(&l, &r, &SgmParams { speckle_size: 0, ..params }, None, Some(&b)).unwrap();
        let mut n = 0;
        for (i, d) in out.disparity.as_raw().iter().enumerate() {
            if d.is_finite() {
                n += 1;
                assert!(
                    *d >= b.lo[i].floor() - 0.5 && *d <= b.hi[i].ceil() + 0.5,
                    "pixel {i}: {d} outside [{}, {}]",
                    b.lo[i],
                    b.hi[i]
                );
            }
        }
        assert!(n > 6000, "{n}");
        let none =
            sgm_bounded(&l, &r, &params, None, Some(&DisparityBounds::uniform(160, 96, 3.0, 2.0)))
                .unwrap();
        assert!(none.disparity.as_raw().iter().all(|d| d.is_infinite()));
        let e =
            sgm_bounded(&l, &r, &params, None, Some(&DisparityBounds::uniform(16, 96, 0.0, 9.0)))
                .unwrap_err();
        assert!(e.to_string().contains("16x96"), "{e}");
    }

    #[test]
    fn mask_bounds_reject_a_repeated_texture_distractor() {
        // A target (left x 80..104, rows 16..48, true disparity 34) whose texture appears twice in
        // the right image: a noisy view at the true place (right x 46..70) and an exact copy
        // outside the right target mask (right x 72..96, disparity 8), as a second object with the
        // same texture would give. Property: plain SGM picks the distractor on > 90 % of the
        // target; with bounds from the two masks > 99 % are within 1 px of the truth, at
        // > 95 % density (measured 98.4 %; 99.9 % and 99.3 %).
        let (w, h) = (160u32, 64u32);
        let mut rng = Rng::new(3);
        let bg: Vec<u8> = (0..(w + 64) * h).map(|_| (rng.uniform() * 255.0) as u8).collect();
        let tgt: Vec<u8> = (0..(w + 64) * h).map(|_| (rng.uniform() * 255.0) as u8).collect();
        let noise: Vec<f64> = (0..w * h).map(|_| rng.uniform() * 60.0 - 30.0).collect();
        let t = |x: u32, y: u32| tgt[(y * (w + 64) + x) as usize];
        let on_target = |x: u32, y: u32| (80..104).contains(&x) && (16..48).contains(&y);
        let left = GrayImage::from_fn(w, h, |x, y| {
            Luma([if on_target(x, y) { t(x, y) } else { bg[(y * (w + 64) + x) as usize] }])
        });
        let right = GrayImage::from_fn(w, h, |x, y| {
            let v = if (16..48).contains(&y) && (46..70).contains(&x) {
                (t(x + 34, y) as f64 + noise[(y * w + x) as usize]).clamp(0.0, 255.0) as u8
            } else if (16..48).contains(&y) && (72..96).contains(&x) {
                t(x + 8, y)
            } else {
                bg[(y * (w + 64) + x + 10) as usize]
            };
            Luma([v])
        });
        let left_mask =
            GrayImage::from_fn(w, h, |x, y| Luma([if on_target(x, y) { 255 } else { 0 }]));
        let right_mask = GrayImage::from_fn(w, h, |x, y| {
            Luma([if (46..70).contains(&x) && (16..48).contains(&y) { 255 } else { 0 }])
        });
        let params = SgmParams { num_disparities: 48, speckle_size: 20, ..Default::default() };
        let truth = FloatImage::from_pixel(w, h, Luma([34.0]));
        let plain = sgm(&left, &right, &params, Some(&left_mask)).unwrap();
        let m_plain = disparity_metrics(&plain.disparity, &truth, Some(&left_mask)).unwrap();
        let b = DisparityBounds::from_masks(&left_mask, Some(&right_mask), 0.0, 47.0, 2.0).unwrap();
        let bounded = sgm_bounded(&left, &right, &params, Some(&left_mask), Some(&b)).unwrap();
        let m_b = disparity_metrics(&bounded.disparity, &truth, Some(&left_mask)).unwrap();
        let near_8 = plain.disparity.pixels().filter(|p| (p.0[0] - 8.0).abs() <= 1.0).count();
        assert!(
            near_8 as f64 > 0.9 * 24.0 * 32.0,
            "plain SGM picked the distractor at only {near_8} px: {m_plain:?}"
        );
        assert!(m_b.bad_1_percent < 1.0 && m_b.density_percent > 95.0, "{m_b:?}");
    }

    #[test]
    fn aggregating_a_census_volume_equals_census_sgm_bit_for_bit() {
        // Property: SGM over a cost volume (any cost source) runs the same aggregation as the
        // built-in census costs: with the census volume of the pair it gives bit-identical
        // disparity and confidence for 8 paths, 4 paths, 5 and 3 directions, with and without a
        // mask and per-pixel bounds.
        let (l, r, _) = pair(160, 96, 24, 10);
        let vol = CostVolume::census(&l, &r, 2, 40).unwrap();
        let mask = GrayImage::from_fn(160, 96, |x, y| {
            Luma([if (30..140).contains(&x) && (10..90).contains(&y) { 255 } else { 0 }])
        });
        let mut b = DisparityBounds::uniform(160, 96, 4.0, 30.0);
        for i in (0..160 * 96).step_by(5) {
            (b.lo[i], b.hi[i]) = (20.0, 27.0);
        }
        for (eight, five, three) in
            [(true, false, false), (false, false, false), (true, true, false), (false, false, true)]
        {
            let params = SgmParams {
                min_disparity: 2,
                num_disparities: 40,
                eight_paths: eight,
                five_paths: five,
                three_way: three,
                ..Default::default()
            };
            for (m, bd) in [(None, None), (Some(&mask), None), (Some(&mask), Some(&b))] {
                let a = sgm_bounded(&l, &r, &params, m, bd).unwrap();
                let v = sgm_volume(&vol, &l, &params, m, bd).unwrap();
                let same = |x: &FloatImage, y: &FloatImage| {
                    x.as_raw().iter().zip(y.as_raw()).all(|(p, q)| p.to_bits() == q.to_bits())
                };
                assert!(
                    same(&a.disparity, &v.disparity) && same(&a.confidence, &v.confidence),
                    "eight {eight} five {five} three {three} mask {} bounds {}",
                    m.is_some(),
                    bd.is_some()
                );
            }
        }
        let e = sgm_volume(
            &vol,
            &l,
            &SgmParams { num_disparities: 39, ..Default::default() },
            None,
            None,
        )
        .unwrap_err();
        assert!(e.to_string().contains("covers disparities"), "{e}");
    }

    #[test]
    fn a_volume_with_one_clear_minimum_per_pixel_is_decided_there() {
        // Property: a synthetic volume whose costs are |d - d*(x)| scaled (d* a ramp 8..24 px) is
        // decided at d* within 0.5 px on > 99 % of the pixels that have a partner (measured 100 %).
        let (w, h) = (96u32, 48u32);
        let truth = |x: u32| 8.0 + 16.0 * x as f32 / w as f32;
        let mut vol = CostVolume::new(w, h, 0, 32, 62).unwrap();
        for y in 0..h {
            for x in 0..w {
                let t = truth(x);
                for (k, c) in vol.pixel_mut(x, y).iter_mut().enumerate() {
                    if (x as i64 - k as i64) >= 0 {
                        *c = ((k as f32 - t).abs() * 6.0).min(62.0) as u8;
                    }
                }
            }
        }
        let guide = GrayImage::from_pixel(w, h, Luma([128]));
        let out = sgm_volume(
            &vol,
            &guide,
            &SgmParams { num_disparities: 32, speckle_size: 0, ..Default::default() },
            None,
            None,
        )
        .unwrap();
        let (mut good, mut n) = (0, 0);
        for y in 0..h {
            for x in 32..w {
                n += 1;
                let d = out.disparity.get_pixel(x, y).0[0];
                if (d - truth(x)).abs() <= 0.5 {
                    good += 1;
                }
            }
        }
        assert!(good * 100 > n * 99, "{good} of {n}");
    }

    #[test]
    fn pools_of_one_and_three_threads_give_the_same_bits() {
        // Property: the result does not depend on the pool size (the two passes meet through
        // joins, never by blocking, so one thread runs them in turn): 8 paths, 4 paths, 5 and 3
        // directions are bit-identical in pools of 1 and 3 threads.
        let (l, r, _) = pair(160, 240, 24, 10);
        for (eight, five, three) in
            [(true, false, false), (false, false, false), (true, true, false), (false, false, true)]
        {
            let params = SgmParams {
                num_disparities: 40,
                eight_paths: eight,
                five_paths: five,
                three_way: three,
                ..Default::default()
            };
            let run = |threads: usize| {
                let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
                pool.install(|| sgm(&l, &r, &params, None).unwrap())
            };
            let (a, b) = (run(1), run(3));
            assert!(
                a.disparity
                    .as_raw()
                    .iter()
                    .zip(b.disparity.as_raw())
                    .all(|(x, y)| x.to_bits() == y.to_bits()),
                "eight {eight} five {five} three {three}"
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
}

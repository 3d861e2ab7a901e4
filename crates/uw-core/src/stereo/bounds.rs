//! Per-pixel disparity search intervals.
//!
//! The target mask limits the output disparity of stereo matching (the paper: it "can drastically
//! decrease calculation time as well as improve accuracy"). [`DisparityBounds`] holds one inclusive
//! interval `[lo, hi]` per rectified left pixel; [`super::sgm::sgm_bounded`] searches only the union
//! of the intervals and never picks a disparity outside a pixel's own interval.

use crate::error::{Error, Result};
use crate::rectify::StereoRectification;
use image::GrayImage;

/// Per-pixel disparity search interval `[lo, hi]` (inclusive, px) in the rectified left frame.
/// `lo > hi` (or a NaN) means "no search": the pixel gets no disparity.
#[derive(Debug, Clone, PartialEq)]
pub struct DisparityBounds {
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Smallest allowed disparity per pixel, row-major.
    pub lo: Vec<f32>,
    /// Largest allowed disparity per pixel, row-major.
    pub hi: Vec<f32>,
}

fn check_range(lo: f32, hi: f32) -> Result<()> {
    if !lo.is_finite() || !hi.is_finite() || lo > hi {
        return Err(Error::invalid(
            "disparity range",
            format!("[{lo}, {hi}] must be finite with lo <= hi"),
        ));
    }
    Ok(())
}

impl DisparityBounds {
    /// The same interval `[lo, hi]` for every pixel.
    pub fn uniform(width: u32, height: u32, lo: f32, hi: f32) -> Self {
        let n = width as usize * height as usize;
        DisparityBounds { width, height, lo: vec![lo; n], hi: vec![hi; n] }
    }

    /// Bounds from the rectified target masks of both images.
    ///
    /// A left pixel `(x, y)` inside `left_mask` can only match a right pixel `x'` inside the right
    /// mask's extent on that row, `[x_r,min(y), x_r,max(y)]`, so its disparity `x − x'` lies in
    /// `[x − x_r,max − margin, x − x_r,min + margin]`, intersected with the global `[lo, hi]`. The
    /// right extent is taken over rows `y − 1 ..= y + 1`, which absorbs a residual vertical offset
    /// of up to one pixel. Pixels outside the left mask, and rows where the right mask is empty,
    /// get no search. Without `right_mask` every left-mask pixel gets `[lo, hi]`.
    pub fn from_masks(
        left_mask: &GrayImage,
        right_mask: Option<&GrayImage>,
        lo: f32,
        hi: f32,
        margin_px: f32,
    ) -> Result<Self> {
        check_range(lo, hi)?;
        if !(margin_px >= 0.0 && margin_px.is_finite()) {
            return Err(Error::invalid(
                "margin_px",
                format!("{margin_px} must be finite and >= 0"),
            ));
        }
        let (w, h) = left_mask.dimensions();
        if let Some(r) = right_mask
            && r.dimensions() != (w, h)
        {
            return Err(Error::Mismatch(format!(
                "right mask is {}x{} but the left mask is {w}x{h}; rectify both masks with the same rig",
                r.width(),
                r.height()
            )));
        }
        // Right-mask extent per row, (min, max) x; None for an empty row.
        let extent: Vec<Option<(f32, f32)>> = match right_mask {
            None => vec![None; h as usize],
            Some(r) => (0..h)
                .map(|y| {
                    let row = &r.as_raw()[(y * w) as usize..][..w as usize];
                    let first = row.iter().position(|&v| v != 0)?;
                    let last = row.iter().rposition(|&v| v != 0)?;
                    Some((first as f32, last as f32))
                })
                .collect(),
        };
        let mut b = DisparityBounds::uniform(w, h, 1.0, 0.0);
        for y in 0..h as usize {
            let near = extent[y.saturating_sub(1)..(y + 2).min(h as usize)].iter().flatten();
            let ext = near.fold(None, |acc: Option<(f32, f32)>, &(a, z)| {
                Some(acc.map_or((a, z), |(p, q)| (p.min(a), q.max(z))))
            });
            if right_mask.is_some() && ext.is_none() {
                continue;
            }
            for x in 0..w as usize {
                if left_mask.as_raw()[y * w as usize + x] == 0 {
                    continue;
                }
                let i = y * w as usize + x;
                let (l, r) = match ext {
                    Some((xr_min, xr_max)) => (
                        lo.max(x as f32 - xr_max - margin_px),
                        hi.min(x as f32 - xr_min + margin_px),
                    ),
                    None => (lo, hi),
                };
                b.lo[i] = l;
                b.hi[i] = r;
            }
        }
        Ok(b)
    }

    /// Bounds from a depth interval along the rectified optical axis: with the rectification's
    /// `z = f·B / (d − (c_x,left − c_x,right))` ([`StereoRectification::depth_from_disparity`]),
    /// `d(z) = f·B / z + c_x,left − c_x,right`, so `[d(max_depth), d(min_depth)]` for every pixel.
    /// `max_depth_m` may be infinite. `width × height` must be the rectified image size.
    pub fn from_depth_range(
        rect: &StereoRectification,
        width: u32,
        height: u32,
        min_depth_m: f64,
        max_depth_m: f64,
    ) -> Result<Self> {
        if !(min_depth_m > 0.0 && min_depth_m.is_finite() && max_depth_m > min_depth_m) {
            return Err(Error::invalid(
                "depth range",
                format!(
                    "[{min_depth_m}, {max_depth_m}] m needs 0 < min_depth_m < max_depth_m (max may be infinite)"
                ),
            ));
        }
        if (width, height) != (rect.left.width, rect.left.height) {
            return Err(Error::Mismatch(format!(
                "bounds of {width}x{height} asked for a rectification of {}x{}; use the rectified image size",
                rect.left.width, rect.left.height
            )));
        }
        let d = |z: f64| rect.focal_px() * rect.baseline_m / z + (rect.left.cx - rect.right.cx);
        let (lo, hi) = (d(max_depth_m) as f32, d(min_depth_m) as f32);
        Ok(DisparityBounds::uniform(width, height, lo.min(hi), lo.max(hi)))
    }

    /// Per-pixel intersection with other bounds of the same size (e.g. mask bounds and a depth
    /// range): `[max(lo), min(hi)]`.
    pub fn intersect(&self, other: &DisparityBounds) -> Result<Self> {
        other.check(self.width, self.height)?;
        let lo = self.lo.iter().zip(&other.lo).map(|(a, b)| a.max(*b)).collect();
        let hi = self.hi.iter().zip(&other.hi).map(|(a, b)| a.min(*b)).collect();
        Ok(DisparityBounds { width: self.width, height: self.height, lo, hi })
    }

    /// The integer disparity range `(min_disparity, num_disparities)` that covers every searched
    /// interval (`floor(lo) ..= ceil(hi)`) of the pixels inside `mask` (all pixels without one);
    /// `None` if no pixel has a search.
    pub fn global_range(&self, mask: Option<&GrayImage>) -> Option<(i32, u32)> {
        let (mut a, mut b) = (f32::INFINITY, f32::NEG_INFINITY);
        for (i, (&lo, &hi)) in self.lo.iter().zip(&self.hi).enumerate() {
            if lo <= hi && mask.is_none_or(|m| m.as_raw().get(i).is_some_and(|&v| v != 0)) {
                a = a.min(lo);
                b = b.max(hi);
            }
        }
        if a > b || !a.is_finite() || !b.is_finite() {
            return None;
        }
        let (lo, hi) = (a.floor() as i64, b.ceil() as i64);
        Some((
            lo.clamp(i32::MIN as i64, i32::MAX as i64) as i32,
            (hi - lo + 1).min(u32::MAX as i64) as u32,
        ))
    }

    /// Checks the bounds against an image size.
    pub(crate) fn check(&self, width: u32, height: u32) -> Result<()> {
        let n = width as usize * height as usize;
        if (self.width, self.height) != (width, height) || self.lo.len() != n || self.hi.len() != n
        {
            return Err(Error::Mismatch(format!(
                "disparity bounds are {}x{} ({} lo, {} hi values) but the images are {width}x{height}; make the bounds for the rectified images",
                self.width,
                self.height,
                self.lo.len(),
                self.hi.len()
            )));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Luma;

    fn rect_mask(w: u32, h: u32, x0: u32, x1: u32, y0: u32, y1: u32) -> GrayImage {
        GrayImage::from_fn(w, h, |x, y| {
            Luma([if (x0..x1).contains(&x) && (y0..y1).contains(&y) { 255 } else { 0 }])
        })
    }

    #[test]
    fn mask_bounds_follow_the_right_extent_and_the_global_range() {
        // Property: a left pixel x on a row whose right mask spans [20, 39] gets exactly
        // [max(lo, x - 39 - m), min(hi, x - 20 + m)]; pixels outside the left mask get none, and
        // global_range is floor/ceil of the union inside the mask.
        let left = rect_mask(64, 20, 30, 50, 3, 15);
        let right = rect_mask(64, 20, 20, 40, 5, 15);
        let b = DisparityBounds::from_masks(&left, Some(&right), 0.0, 25.0, 2.0).unwrap();
        let at = |x: usize, y: usize| (b.lo[y * 64 + x], b.hi[y * 64 + x]);
        assert_eq!(at(30, 8), (0.0, 12.0));
        assert_eq!(at(49, 8), (8.0, 25.0));
        assert!(at(10, 8).0 > at(10, 8).1, "outside the left mask: no search");
        assert!(at(35, 3).0 > at(35, 3).1, "rows without right mask within 1 row: no search");
        assert_eq!(at(35, 4), (0.0, 17.0));
        assert_eq!(b.global_range(None), Some((0, 26)));
        assert_eq!(b.global_range(Some(&rect_mask(64, 20, 30, 31, 5, 15))), Some((0, 13)));
        let none = DisparityBounds::from_masks(&left, None, 3.5, 9.25, 0.0).unwrap();
        assert_eq!(none.global_range(None), Some((3, 8)));
        assert_eq!(DisparityBounds::uniform(4, 4, 2.0, 1.0).global_range(None), None);
        let both = b.intersect(&DisparityBounds::uniform(64, 20, 10.0, 14.0)).unwrap();
        assert_eq!((both.lo[8 * 64 + 30], both.hi[8 * 64 + 30]), (10.0, 12.0));
        assert_eq!(both.global_range(None), Some((10, 5)));
    }

    #[test]
    fn depth_bounds_invert_depth_from_disparity() {
        // Property: depth_from_disparity(lo) = max depth and (hi) = min depth within 1e-4 relative.
        let rig = crate::presets::builtin_rig("housing").unwrap();
        let opts = crate::analysis::AnalysisOptions { calib_depth_m: 1.0, ..Default::default() };
        let calib =
            crate::analysis::analyze(rig.physical.as_ref().unwrap(), &opts).unwrap().calibration;
        let rect = crate::rectify::StereoRectifier::new(&calib, &Default::default()).unwrap().rect;
        let (w, h) = (rect.left.width, rect.left.height);
        let b = DisparityBounds::from_depth_range(&rect, w, h, 0.5, 2.0).unwrap();
        let (zl, zh) =
            (rect.depth_from_disparity(b.lo[0] as f64), rect.depth_from_disparity(b.hi[0] as f64));
        assert!((zl - 2.0).abs() < 2e-4 && (zh - 0.5).abs() < 1e-4, "{zl} {zh}");
        assert!(DisparityBounds::from_depth_range(&rect, w, h, 2.0, 1.0).is_err());
        assert!(
            DisparityBounds::from_depth_range(&rect, w + 1, h, 0.5, 2.0)
                .unwrap_err()
                .to_string()
                .contains("rectified image size")
        );
    }

    #[test]
    fn bad_inputs_are_refused_with_a_reason() {
        let m = GrayImage::new(8, 8);
        assert!(
            DisparityBounds::from_masks(&m, Some(&GrayImage::new(9, 8)), 0.0, 4.0, 1.0)
                .unwrap_err()
                .to_string()
                .contains("9x8")
        );
        assert!(DisparityBounds::from_masks(&m, None, 5.0, 4.0, 1.0).is_err());
        assert!(DisparityBounds::from_masks(&m, None, 0.0, 4.0, -1.0).is_err());
        assert!(DisparityBounds::uniform(8, 8, 0.0, 1.0).check(8, 9).is_err());
    }
}

//! Disparity accuracy metrics in the style of the Middlebury stereo evaluation.
//!
//! Pixels count when the ground truth is finite (and, if a mask is given, inside it). Of those,
//! `density_percent` is the share with a finite estimate. Error statistics (`bad_*_percent`,
//! `epe_px`) are over pixels where both are finite, so a semi-dense matcher is judged on what it
//! claims, and its density says how much it claims; `bad_2_all_percent` counts missing estimates
//! as bad, for comparison with dense methods.

use crate::error::{Error, Result};
use crate::pfm::FloatImage;
use image::GrayImage;
use serde::{Deserialize, Serialize};

/// Scores of one disparity map against ground truth. Field names are part of the JSON output that
/// scripts rely on.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DisparityMetrics {
    /// % of evaluated pixels with error > 0.5 px.
    pub bad_0_5_percent: f64,
    /// % with error > 1 px.
    pub bad_1_percent: f64,
    /// % with error > 2 px.
    pub bad_2_percent: f64,
    /// % with error > 4 px.
    pub bad_4_percent: f64,
    /// % of ground-truth pixels that are missing or off by > 2 px.
    pub bad_2_all_percent: f64,
    /// Mean absolute error (end-point error) in pixels.
    pub epe_px: f64,
    /// % of ground-truth pixels with an estimate.
    pub density_percent: f64,
    /// Number of pixels with finite ground truth (inside the mask).
    pub gt_pixels: u64,
    /// Number of pixels where both are finite.
    pub evaluated_pixels: u64,
}

/// Compares `estimate` with `truth` (same size; invalid = non-finite), optionally only where
/// `mask` is non-zero.
pub fn disparity_metrics(
    estimate: &FloatImage,
    truth: &FloatImage,
    mask: Option<&GrayImage>,
) -> Result<DisparityMetrics> {
    if estimate.dimensions() != truth.dimensions() {
        return Err(Error::Mismatch(format!(
            "disparity is {}x{} but the ground truth is {}x{}",
            estimate.width(),
            estimate.height(),
            truth.width(),
            truth.height()
        )));
    }
    if let Some(m) = mask
        && m.dimensions() != truth.dimensions()
    {
        return Err(Error::Mismatch(format!(
            "mask is {}x{} but the ground truth is {}x{}",
            m.width(),
            m.height(),
            truth.width(),
            truth.height()
        )));
    }
    let (mut gt_n, mut n) = (0u64, 0u64);
    let mut bad = [0u64; 4];
    let mut sum_abs = 0.0f64;
    for (i, (e, t)) in estimate.as_raw().iter().zip(truth.as_raw()).enumerate() {
        if !t.is_finite() || mask.is_some_and(|m| m.as_raw()[i] == 0) {
            continue;
        }
        gt_n += 1;
        if !e.is_finite() {
            continue;
        }
        n += 1;
        let err = (e - t).abs() as f64;
        sum_abs += err;
        for (b, thr) in bad.iter_mut().zip([0.5, 1.0, 2.0, 4.0]) {
            if err > thr {
                *b += 1;
            }
        }
    }
    let pct = |a: u64, b: u64| if b == 0 { f64::NAN } else { 100.0 * a as f64 / b as f64 };
    Ok(DisparityMetrics {
        bad_0_5_percent: pct(bad[0], n),
        bad_1_percent: pct(bad[1], n),
        bad_2_percent: pct(bad[2], n),
        bad_4_percent: pct(bad[3], n),
        bad_2_all_percent: pct(bad[2] + (gt_n - n), gt_n),
        epe_px: if n == 0 { f64::NAN } else { sum_abs / n as f64 },
        density_percent: pct(n, gt_n),
        gt_pixels: gt_n,
        evaluated_pixels: n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Luma;

    #[test]
    fn counts_follow_the_definitions() {
        // 10 GT pixels: errors 0, 0.6, 1.5, 3, 5 on five, five estimates missing, one GT invalid.
        let mut truth = FloatImage::from_pixel(11, 1, Luma([10.0]));
        truth.put_pixel(10, 0, Luma([f32::INFINITY]));
        let mut est = FloatImage::from_pixel(11, 1, Luma([f32::INFINITY]));
        for (x, e) in [0.0f32, 0.6, 1.5, 3.0, 5.0].iter().enumerate() {
            est.put_pixel(x as u32, 0, Luma([10.0 + e]));
        }
        est.put_pixel(10, 0, Luma([1.0])); // estimate where GT is invalid: ignored
        let m = disparity_metrics(&est, &truth, None).unwrap();
        assert_eq!((m.gt_pixels, m.evaluated_pixels), (10, 5));
        assert!((m.density_percent - 50.0).abs() < 1e-12);
        assert!((m.bad_0_5_percent - 80.0).abs() < 1e-12);
        assert!((m.bad_1_percent - 60.0).abs() < 1e-12);
        assert!((m.bad_2_percent - 40.0).abs() < 1e-12);
        assert!((m.bad_4_percent - 20.0).abs() < 1e-12);
        assert!((m.bad_2_all_percent - 70.0).abs() < 1e-12);
        assert!((m.epe_px - (0.6 + 1.5 + 3.0 + 5.0) / 5.0).abs() < 1e-6);
    }

    #[test]
    fn mask_limits_the_evaluation_and_sizes_must_match() {
        let truth = FloatImage::from_pixel(4, 1, Luma([5.0]));
        let est = FloatImage::from_fn(4, 1, |x, _| Luma([if x < 2 { 5.0 } else { 9.0 }]));
        let mask = GrayImage::from_fn(4, 1, |x, _| Luma([if x < 2 { 255 } else { 0 }]));
        let m = disparity_metrics(&est, &truth, Some(&mask)).unwrap();
        assert_eq!(m.gt_pixels, 2);
        assert_eq!(m.bad_0_5_percent, 0.0);
        assert!(disparity_metrics(&FloatImage::new(3, 1), &truth, None).is_err());
        assert!(disparity_metrics(&est, &truth, Some(&GrayImage::new(1, 1))).is_err());
    }
}

//! Matching costs from any source, for SGM aggregation ([`super::sgm::sgm_volume`]).
//!
//! # Convention
//!
//! A [`CostVolume`] holds one `u8` cost per left pixel and disparity, **lower is better**:
//! the cost of left pixel `(x, y)` at disparity `min_disparity + k` (matching right pixel
//! `x − min_disparity − k`) is `data[(y · width + x) · num_disparities + k]`. Entries without a
//! partner (right pixel outside the image) or without evidence hold [`CostVolume::max_cost`].
//! SGM's penalties `P1`/`P2` are in the same units: census costs run `0..=62`
//! ([`super::census::MAX_COST`]), so a volume quantised to that scale works with SGM's default
//! penalties. [`CostVolume::from_similarity`] maps a learned similarity (higher is better, as a
//! CNN cost volume gives it) onto that scale.

use super::census::{MAX_COST, census_transform};
use crate::error::{Error, Result};
use image::GrayImage;

/// Largest volume accepted: 1 GiB of costs (e.g. 2048 x 2048 x 256).
pub const MAX_VOLUME_BYTES: usize = 1 << 30;

/// Per-pixel, per-disparity matching costs (see the module documentation for the layout).
#[derive(Debug, Clone, PartialEq)]
pub struct CostVolume {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Disparity of index 0.
    pub min_disparity: i32,
    /// Disparities per pixel.
    pub num_disparities: u32,
    /// Cost of entries without a partner or evidence (the largest cost in the volume).
    pub max_cost: u8,
    /// `width · height · num_disparities` costs, pixel-major.
    pub data: Vec<u8>,
}

impl CostVolume {
    /// A volume filled with `max_cost`; errors name the bad dimension.
    pub fn new(
        width: u32,
        height: u32,
        min_disparity: i32,
        num_disparities: u32,
        max_cost: u8,
    ) -> Result<Self> {
        let n = volume_len(width, height, min_disparity, num_disparities)?;
        Ok(CostVolume {
            width,
            height,
            min_disparity,
            num_disparities,
            max_cost,
            data: vec![max_cost; n],
        })
    }

    /// The costs of left pixel `(x, y)`, one per disparity.
    pub fn pixel(&self, x: u32, y: u32) -> &[u8] {
        let n = self.num_disparities as usize;
        &self.data[(y as usize * self.width as usize + x as usize) * n..][..n]
    }

    /// Mutable [`Self::pixel`].
    pub fn pixel_mut(&mut self, x: u32, y: u32) -> &mut [u8] {
        let n = self.num_disparities as usize;
        &mut self.data[(y as usize * self.width as usize + x as usize) * n..][..n]
    }

    /// Census (9x7) Hamming costs of a rectified pair: the costs SGM computes itself, as a
    /// volume (for other aggregators, and to check that aggregating a volume equals SGM).
    pub fn census(
        left: &GrayImage,
        right: &GrayImage,
        min_disparity: i32,
        num_disparities: u32,
    ) -> Result<Self> {
        super::check_pair(left, right, min_disparity, num_disparities)?;
        let (w, h) = left.dimensions();
        let mut v = CostVolume::new(w, h, min_disparity, num_disparities, MAX_COST)?;
        let (cl, cr) = crate::par::join(|| census_transform(left), || census_transform(right));
        let n = num_disparities as usize;
        crate::par::par_rows(&mut v.data, w as usize * n, |y, row| {
            for (x, px) in row.chunks_exact_mut(n).enumerate() {
                let l = cl[y * w as usize + x];
                for (k, c) in px.iter_mut().enumerate() {
                    let xr = x as i64 - min_disparity as i64 - k as i64;
                    if xr >= 0 {
                        *c = (l ^ cr[y * w as usize + xr as usize]).count_ones() as u8;
                    }
                }
            }
        });
        Ok(v)
    }

    /// Quantises similarities (higher is better; layout as [`CostVolume::data`], non-finite =
    /// no partner) to costs on the census scale: `round((hi − s) / (hi − lo) · 62)`, clamped to
    /// `0..=62`; non-finite entries become 62. `lo`/`hi` are the similarity of a certain
    /// mismatch and a certain match (e.g. -1 and 1 for a dot product of unit features).
    pub fn from_similarity(
        similarity: &[f32],
        width: u32,
        height: u32,
        min_disparity: i32,
        num_disparities: u32,
        lo: f32,
        hi: f32,
    ) -> Result<Self> {
        let n = volume_len(width, height, min_disparity, num_disparities)?;
        if similarity.len() != n {
            return Err(Error::Mismatch(format!(
                "similarity volume has {} entries but {width}x{height} pixels x {num_disparities} disparities need {n}",
                similarity.len()
            )));
        }
        if !(lo.is_finite() && hi.is_finite() && hi > lo) {
            return Err(Error::invalid(
                "similarity range",
                format!("need finite lo < hi, got [{lo}, {hi}]"),
            ));
        }
        let scale = MAX_COST as f32 / (hi - lo);
        let data = similarity
            .iter()
            .map(|&s| {
                if s.is_finite() {
                    ((hi - s) * scale).round().clamp(0.0, MAX_COST as f32) as u8
                } else {
                    MAX_COST
                }
            })
            .collect();
        Ok(CostVolume { width, height, min_disparity, num_disparities, max_cost: MAX_COST, data })
    }

    /// Checks that the data length matches the dimensions.
    pub fn validate(&self) -> Result<()> {
        let n = volume_len(self.width, self.height, self.min_disparity, self.num_disparities)?;
        if self.data.len() != n {
            return Err(Error::Mismatch(format!(
                "cost volume has {} entries but {}x{} pixels x {} disparities need {n}",
                self.data.len(),
                self.width,
                self.height,
                self.num_disparities
            )));
        }
        Ok(())
    }
}

fn volume_len(width: u32, height: u32, min_disparity: i32, num_disparities: u32) -> Result<usize> {
    if width == 0 || height == 0 || num_disparities == 0 {
        return Err(Error::invalid(
            "cost volume",
            format!("{width}x{height} x {num_disparities} disparities is empty"),
        ));
    }
    if min_disparity < 0 {
        return Err(Error::invalid("min_disparity", format!("must be >= 0, got {min_disparity}")));
    }
    let n = (width as u64) * (height as u64) * (num_disparities as u64);
    if n > MAX_VOLUME_BYTES as u64 {
        return Err(Error::invalid(
            "cost volume",
            format!(
                "{width}x{height} x {num_disparities} disparities is {n} costs, above the limit of {MAX_VOLUME_BYTES}; crop or narrow the range"
            ),
        ));
    }
    Ok(n as usize)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Quantisation maps hi -> 0, lo -> 62, the middle to 31 and non-finite to 62; wrong sizes and
    /// ranges are refused.
    #[test]
    fn similarity_quantisation_and_checks() {
        let v = CostVolume::from_similarity(
            &[1.0, -1.0, 0.0, f32::NEG_INFINITY, 2.0, -3.0],
            1,
            1,
            0,
            6,
            -1.0,
            1.0,
        )
        .unwrap();
        assert_eq!(v.data, vec![0, 62, 31, 62, 0, 62]);
        assert!(
            CostVolume::from_similarity(&[0.0; 5], 1, 1, 0, 6, -1.0, 1.0)
                .unwrap_err()
                .to_string()
                .contains("5 entries")
        );
        assert!(CostVolume::from_similarity(&[0.0; 6], 1, 1, 0, 6, 1.0, 1.0).is_err());
        assert!(
            CostVolume::new(100_000, 100_000, 0, 256, 62)
                .unwrap_err()
                .to_string()
                .contains("limit")
        );
    }
}

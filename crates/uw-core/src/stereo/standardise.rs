//! The input of the learned matchers: a grey image's values `v / 255`, shifted to zero mean
//! and scaled to unit standard deviation over the whole image (MC-CNN's normalisation). The
//! training data (`uw_sim::datagen`, `normalize="image"`) and inference (`uw_pipeline`'s CNN
//! estimator, `uwcore.cnn_features`) both go through [`Standardiser`], so a network sees at
//! run time exactly the numbers it was trained on. Crops of an image are scaled with the
//! statistics of the whole image.

use image::GrayImage;

/// Mean and standard deviation of `v / 255` over one grey image, and the map to network input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Standardiser {
    /// Mean of `v / 255`.
    pub mean: f64,
    /// Population standard deviation of `v / 255` (at least 1e-6: a flat image maps to 0).
    pub sd: f64,
}

impl Standardiser {
    /// The statistics of `img` (accumulated in `f64`).
    pub fn of(img: &GrayImage) -> Self {
        Self::of_values(img.as_raw())
    }

    /// The statistics of grey values.
    pub fn of_values(values: &[u8]) -> Self {
        let n = values.len().max(1) as f64;
        let mut hist = [0u64; 256];
        values.iter().for_each(|&v| hist[v as usize] += 1);
        let unit = |v: usize| (v as f32 / 255.0) as f64;
        let mean = hist.iter().enumerate().map(|(v, &c)| c as f64 * unit(v)).sum::<f64>() / n;
        let var =
            hist.iter().enumerate().map(|(v, &c)| c as f64 * (unit(v) - mean).powi(2)).sum::<f64>()
                / n;
        Standardiser { mean, sd: var.sqrt().max(1e-6) }
    }

    /// The network input of grey value `v`.
    #[inline]
    pub fn apply(&self, v: u8) -> f32 {
        (((v as f32 / 255.0) as f64 - self.mean) / self.sd) as f32
    }

    /// [`Self::apply`] of every grey value, indexed by the value.
    pub fn lut(&self) -> [f32; 256] {
        std::array::from_fn(|v| self.apply(v as u8))
    }

    /// The network input of every value of `values`.
    pub fn apply_all(&self, values: &[u8]) -> Vec<f32> {
        let lut = self.lut();
        values.iter().map(|&v| lut[v as usize]).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Property: the mapped values have mean 0 (1e-6) and standard deviation 1 (1e-5); a flat
    /// image maps to zeros; `apply_all` equals `apply` per value.
    #[test]
    fn maps_to_zero_mean_unit_variance() {
        let vals: Vec<u8> = (0..10_000u32).map(|i| ((i * 7919) % 251) as u8).collect();
        let s = Standardiser::of_values(&vals);
        let out = s.apply_all(&vals);
        let n = out.len() as f64;
        let m = out.iter().map(|&x| x as f64).sum::<f64>() / n;
        let sd = (out.iter().map(|&x| (x as f64 - m).powi(2)).sum::<f64>() / n).sqrt();
        assert!(m.abs() < 1e-6 && (sd - 1.0).abs() < 1e-5, "{m} {sd}");
        assert!(vals.iter().zip(&out).all(|(&v, &o)| o == s.apply(v)));
        let flat = Standardiser::of_values(&[77; 100]);
        assert!(flat.apply_all(&[77; 100]).iter().all(|&x| x == 0.0));
    }
}

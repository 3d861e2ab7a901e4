//! The texture check: left pixels whose neighbourhood has too little horizontal contrast to be
//! matched are left empty (`inf`) instead of guessed.
//!
//! Census and SGM cannot tell disparities apart where the image is flat: every candidate costs
//! the same, and aggregation fills the region with whatever its borders suggest, consistently
//! in both directions, so the left-right check keeps it. A dark, noise-free background (a black
//! tank wall, a night scene without backscatter) then turns into thousands of confident, wrong
//! points. OpenCV's block matcher guards against this with its `textureThreshold` (the sum of
//! the prefiltered x-derivative over the matching window); this is the same idea applied to a
//! finished [`DisparityResult`], so any matcher can use it.
//!
//! # Measure
//!
//! `T(x, y)` is the mean of `|I(x+1, y) − I(x−1, y)| / 2` (the horizontal central difference,
//! grey levels per pixel; one-sided at the image border) over the `(2r+1)²` window around
//! `(x, y)`. Only horizontal contrast is measured because rectified matching searches along
//! rows: a region with horizontal stripes only is as ambiguous as a flat one. A pixel with
//! `T < min_gradient` is invalidated (disparity `inf`, confidence 0).
//!
//! The measure is taken twice: over the matching-sized window (`half_window`) and over a small
//! window at the pixel itself (`centre_half_window`), and a pixel must pass both. The large
//! window alone passes a flat pixel within `half_window` of a contrasty edge, and those are
//! exactly the pixels that window matching gives the edge's disparity (foreground fattening):
//! on a fish before a black, noise-free background they are a halo 3-5 px wide around the
//! silhouette, which held 98 % of the points more than 5 mm off the surface (measured in
//! `docs/results/2026-12-24-calibration.md`).
//!
//! The small window does not remove the whole halo: the lens blur lights its pixels faintly
//! (1-20 grey levels beside a fish at 140), with a gradient of their own. So the pixels within
//! `flat_margin` (default 4, the large window's half side) of a pixel whose large window fails
//! lose their match too: where a textured surface ends against a flat region, its outermost
//! band is the band a window matcher fattens. Inside textured regions no large window fails
//! (sensor noise alone passes it), so the margin removes nothing there.

use super::DisparityResult;
use crate::error::{Error, Result};
use crate::pfm::FloatImage;
use image::GrayImage;

/// Parameters of the texture check (see the module documentation). Settings written before
/// `centre_half_window` and `flat_margin` existed load with their defaults (1 and 4), so they get
/// today's check, not the large window alone; set both to the values that reproduce the old
/// one (`centre_half_window = half_window`, `flat_margin = 0`) to keep it.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TextureCheck {
    /// Half the side of the square window, pixels (`r`: the window is `2r + 1` wide).
    pub half_window: u32,
    /// Half the side of the small window at the pixel itself that must pass the same threshold
    /// (0: the pixel's own central difference alone; see the module documentation).
    #[serde(default = "default_centre_half_window")]
    pub centre_half_window: u32,
    /// Margin around flat regions, pixels: a pixel within this distance (Chebyshev) of a pixel
    /// whose large window fails the threshold loses its match too. Window matching gives the
    /// pixels beside a contrasty edge the edge's disparity, and the blur of the edge lights them
    /// faintly enough to pass the small window; where the far side is flat, they are points
    /// beside the surface (see the module documentation). 0 disables the margin.
    #[serde(default = "default_flat_margin")]
    pub flat_margin: u32,
    /// Smallest mean horizontal gradient in the window, grey levels per pixel (8-bit scale);
    /// 0 disables the check.
    pub min_gradient: f32,
}

impl Default for TextureCheck {
    /// A 9×9 window and 0.5 grey levels per pixel: on the suite-like renders (sensor noise
    /// alone gives about 1-2) it removes nothing, and on a dark noise-free background it removes
    /// the flat regions that SGM otherwise fills (measured in
    /// `docs/results/2026-12-24-calibration.md`).
    fn default() -> Self {
        TextureCheck {
            half_window: 4,
            centre_half_window: default_centre_half_window(),
            flat_margin: default_flat_margin(),
            min_gradient: 0.5,
        }
    }
}

fn default_centre_half_window() -> u32 {
    1
}

fn default_flat_margin() -> u32 {
    4
}

impl TextureCheck {
    /// The check switched off.
    pub fn off() -> Self {
        TextureCheck { min_gradient: 0.0, ..Self::default() }
    }

    /// Checks every field; errors name it.
    pub fn validate(&self) -> Result<()> {
        if !(self.min_gradient.is_finite() && self.min_gradient >= 0.0) {
            return Err(Error::invalid(
                "texture.min_gradient",
                format!("must be a number >= 0 (grey levels per pixel), got {}", self.min_gradient),
            ));
        }
        for (name, v) in [
            ("texture.half_window", self.half_window),
            ("texture.centre_half_window", self.centre_half_window),
            ("texture.flat_margin", self.flat_margin),
        ] {
            if v > 64 {
                return Err(Error::invalid(name, format!("must be within 0..=64 pixels, got {v}")));
            }
        }
        Ok(())
    }

    /// Invalidates the pixels of `result` (disparity of the left image `left`) with too little
    /// texture; returns how many valid pixels it removed. Does nothing when disabled.
    pub fn apply(&self, result: &mut DisparityResult, left: &GrayImage) -> Result<usize> {
        self.validate()?;
        if self.min_gradient <= 0.0 {
            return Ok(0);
        }
        if result.disparity.dimensions() != left.dimensions()
            || result.confidence.dimensions() != left.dimensions()
        {
            return Err(Error::Mismatch(format!(
                "the disparity is {}x{} but the left image is {}x{}; check the texture of the image that was matched",
                result.disparity.width(),
                result.disparity.height(),
                left.width(),
                left.height()
            )));
        }
        let t = texture_measure(left, self.half_window);
        let centre = if self.centre_half_window == self.half_window {
            t.clone()
        } else {
            texture_measure(left, self.centre_half_window)
        };
        let near_flat = near_flat(&t, self.min_gradient, self.flat_margin);
        let mut removed = 0;
        for ((((d, c), &v), &vc), &nf) in result
            .disparity
            .iter_mut()
            .zip(result.confidence.iter_mut())
            .zip(t.as_raw().iter())
            .zip(centre.as_raw().iter())
            .zip(near_flat.iter())
        {
            if (v.min(vc) < self.min_gradient || nf) && d.is_finite() {
                *d = f32::INFINITY;
                *c = 0.0;
                removed += 1;
            }
        }
        Ok(removed)
    }
}

/// Per pixel of `t` (row-major): whether a pixel within `margin` (Chebyshev distance) has
/// `t < threshold` (all `false` for a zero margin).
fn near_flat(t: &FloatImage, threshold: f32, margin: u32) -> Vec<bool> {
    let (w, h) = (t.width() as usize, t.height() as usize);
    if margin == 0 {
        return vec![false; w * h];
    }
    // Summed-area table of the flat pixels.
    let mut sat = vec![0u32; (w + 1) * (h + 1)];
    for y in 0..h {
        let mut acc = 0;
        for x in 0..w {
            acc += u32::from(t.as_raw()[y * w + x] < threshold);
            sat[(y + 1) * (w + 1) + x + 1] = sat[y * (w + 1) + x + 1] + acc;
        }
    }
    let r = margin as usize;
    let mut out = vec![false; w * h];
    for y in 0..h {
        let (y0, y1) = (y.saturating_sub(r), (y + r + 1).min(h));
        for x in 0..w {
            let (x0, x1) = (x.saturating_sub(r), (x + r + 1).min(w));
            let n = sat[y1 * (w + 1) + x1] + sat[y0 * (w + 1) + x0]
                - sat[y0 * (w + 1) + x1]
                - sat[y1 * (w + 1) + x0];
            out[y * w + x] = n > 0;
        }
    }
    out
}

/// `T(x, y)` of the module documentation for every pixel of `img`.
pub fn texture_measure(img: &GrayImage, half_window: u32) -> FloatImage {
    let (w, h) = (img.width() as usize, img.height() as usize);
    if w == 0 || h == 0 {
        return FloatImage::new(img.width(), img.height());
    }
    let v = img.as_raw();
    // Horizontal gradient magnitude, then a box mean via a summed-area table (f64: exact for
    // any image this size).
    let mut sat = vec![0f64; (w + 1) * (h + 1)];
    for y in 0..h {
        let row = &v[y * w..(y + 1) * w];
        let mut acc = 0.0;
        for x in 0..w {
            let (a, b) = (row[x.saturating_sub(1)], row[(x + 1).min(w - 1)]);
            let span = ((x + 1).min(w - 1) - x.saturating_sub(1)).max(1) as f64;
            acc += (a as f64 - b as f64).abs() / span;
            sat[(y + 1) * (w + 1) + x + 1] = sat[y * (w + 1) + x + 1] + acc;
        }
    }
    let r = half_window as usize;
    let mut out = vec![0f32; w * h];
    crate::par::par_rows(&mut out, w, |y, row| {
        let (y0, y1) = (y.saturating_sub(r), (y + r + 1).min(h));
        for (x, o) in row.iter_mut().enumerate() {
            let (x0, x1) = (x.saturating_sub(r), (x + r + 1).min(w));
            let s = sat[y1 * (w + 1) + x1] - sat[y0 * (w + 1) + x1] - sat[y1 * (w + 1) + x0]
                + sat[y0 * (w + 1) + x0];
            *o = (s / ((y1 - y0) * (x1 - x0)) as f64) as f32;
        }
    });
    FloatImage::from_raw(img.width(), img.height(), out).expect("buffer has w*h values")
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Luma;

    #[test]
    fn measure_is_the_window_mean_of_the_horizontal_gradient() {
        // Property: on a horizontal ramp of slope 3 grey levels per pixel T is 3 everywhere
        // (the one-sided border differences included); on vertical stripes (constant along
        // rows) T is 0; brute force over a random image agrees to 1e-4.
        let ramp = GrayImage::from_fn(20, 10, |x, _| Luma([(3 * x) as u8]));
        assert!(texture_measure(&ramp, 2).iter().all(|&v| (v - 3.0).abs() < 1e-5));
        let rows = GrayImage::from_fn(20, 10, |_, y| Luma([(40 * (y % 2)) as u8]));
        assert!(texture_measure(&rows, 2).iter().all(|&v| v == 0.0));
        let mut rng = crate::rng::Rng::new(4);
        let img = GrayImage::from_fn(17, 13, |_, _| Luma([rng.below(256) as u8]));
        let t = texture_measure(&img, 3);
        let g = |x: i64, y: i64| {
            let p = |x: i64| img.get_pixel(x.clamp(0, 16) as u32, y as u32)[0] as f64;
            let (a, b) = ((x - 1).max(0), (x + 1).min(16));
            (p(a) - p(b)).abs() / (b - a) as f64
        };
        for y in 0..13i64 {
            for x in 0..17i64 {
                let (mut s, mut n) = (0.0, 0.0);
                for yy in (y - 3).max(0)..=(y + 3).min(12) {
                    for xx in (x - 3).max(0)..=(x + 3).min(16) {
                        s += g(xx, yy);
                        n += 1.0;
                    }
                }
                let got = t.get_pixel(x as u32, y as u32)[0] as f64;
                assert!((got - s / n).abs() < 1e-4, "({x},{y}) {got} vs {}", s / n);
            }
        }
    }

    #[test]
    fn the_blurred_band_beside_a_flat_region_loses_its_match() {
        // Property: texture (x < 30), the blur of its edge (x 30-33: 40, 14, 4, 1 grey levels),
        // then black (x >= 34). The large window fails from x = 37 on (the flat core); with the
        // default margin of 4 every pixel from x = 33 on is invalidated, among them the faint
        // halo pixel x = 33, which passes both windows on its own (so margin 0 keeps it);
        // textured pixels (x < 29) keep their match either way.
        let mut rng = crate::rng::Rng::new(5);
        let halo = [40u8, 14, 4, 1];
        let img = GrayImage::from_fn(60, 20, |x, _| {
            Luma([match x {
                0..30 => 60 + rng.below(140) as u8,
                30..34 => halo[x as usize - 30],
                _ => 0,
            }])
        });
        let fresh = || DisparityResult {
            disparity: FloatImage::from_pixel(60, 20, Luma([5.0])),
            confidence: FloatImage::from_pixel(60, 20, Luma([0.9])),
            vertical: None,
        };
        let row = |c: TextureCheck| {
            let mut r = fresh();
            c.apply(&mut r, &img).unwrap();
            (0..60).map(|x| r.disparity.get_pixel(x, 10)[0].is_finite()).collect::<Vec<bool>>()
        };
        let d = TextureCheck::default();
        assert_eq!(d.flat_margin, 4);
        let kept = row(d);
        assert!(kept[..29].iter().all(|&k| k), "{kept:?}");
        assert!(kept[33..].iter().all(|&k| !k), "{kept:?}");
        let without = row(TextureCheck { flat_margin: 0, ..d });
        assert!(without[33] && without[..29].iter().all(|&k| k), "{without:?}");
        assert!(without[37..].iter().all(|&k| !k), "{without:?}");
    }

    #[test]
    fn flat_regions_lose_their_disparity_and_textured_ones_keep_it() {
        // Property: left half flat (one grey level), right half noise: every valid pixel more
        // than the window away from the boundary on the flat side is invalidated (disparity inf,
        // confidence 0), none on the textured side; disabled, nothing changes.
        let mut rng = crate::rng::Rng::new(9);
        let img = GrayImage::from_fn(40, 20, |x, _| {
            Luma([if x < 20 { 30 } else { rng.below(256) as u8 }])
        });
        let fresh = || DisparityResult {
            disparity: FloatImage::from_pixel(40, 20, Luma([5.0])),
            confidence: FloatImage::from_pixel(40, 20, Luma([0.9])),
            vertical: None,
        };
        let mut r = fresh();
        let removed = TextureCheck::default().apply(&mut r, &img).unwrap();
        for (x, y, p) in r.disparity.enumerate_pixels() {
            if x < 15 {
                assert!(p[0].is_infinite() && r.confidence.get_pixel(x, y)[0] == 0.0, "({x},{y})");
            }
            if x >= 20 {
                assert_eq!(p[0], 5.0, "({x},{y})");
            }
        }
        assert!((15 * 20..=20 * 20).contains(&removed), "{removed}");
        let mut r = fresh();
        assert_eq!(TextureCheck::off().apply(&mut r, &img).unwrap(), 0);
        assert!(r.disparity.iter().all(|&d| d == 5.0));
        let bad = TextureCheck { min_gradient: f32::NAN, ..TextureCheck::default() };
        assert!(bad.apply(&mut fresh(), &img).unwrap_err().to_string().contains("min_gradient"));
        let small = GrayImage::new(10, 10);
        assert!(TextureCheck::default().apply(&mut fresh(), &small).is_err());
    }
}

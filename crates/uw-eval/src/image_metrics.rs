//! Image metrics of the segment and texture stages: mask IoU and boundary F-score, PSNR and
//! SSIM inside a mask.
//!
//! * **PSNR** (8-bit, peak 255): `10 · log10(255² / MSE)`, the MSE over the R, G and B values
//!   of the pixels inside the mask; `+inf` for identical images.
//! * **SSIM** (Wang et al. 2004): Gaussian 11x11 window, σ = 1.5, `K1 = 0.01`, `K2 = 0.03`,
//!   `L = 255`, computed **per RGB channel** and averaged over the three channels at each
//!   pixel. The map is computed on the whole image (at the border the window is cut off by the
//!   image and renormalised) and averaged over the mask's pixels. 1 for identical images.
//! * **Mask IoU**: [`uw_pipeline::segment::mask_iou`]. **Boundary F-score**: the boundary
//!   pixels of a mask are its target pixels with a 4-neighbour outside it (or on the image
//!   edge); precision is the fraction of the predicted boundary within `tolerance_px`
//!   (Chebyshev distance) of the true boundary, recall the converse, F their harmonic mean.
//!
//! Masks: non-zero = target; [`check_binary_mask`] refuses masks with values other than 0 and
//! 255 (or 0 and 1).

use image::{GrayImage, RgbImage};
use std::path::Path;
use uw_core::error::{Error, Result};

pub use uw_pipeline::segment::mask_iou;

/// Checks that `mask` (read from `path`) is binary (only 0 and 255, or only 0 and 1) and of
/// `size`; errors name the file and the fix.
pub fn check_binary_mask(mask: &GrayImage, path: &Path, size: (u32, u32)) -> Result<()> {
    if mask.dimensions() != size {
        return Err(Error::Format {
            path: path.into(),
            reason: format!(
                "the mask is {}x{} but the image is {}x{}; give the mask of this image",
                mask.width(),
                mask.height(),
                size.0,
                size.1
            ),
        });
    }
    let mut seen = [false; 256];
    for &v in mask.as_raw() {
        seen[v as usize] = true;
    }
    let values: Vec<usize> = (0..256).filter(|&v| seen[v]).collect();
    if values.iter().any(|&v| v != 0 && v != 255) && values.iter().any(|&v| v != 0 && v != 1) {
        return Err(Error::Format {
            path: path.into(),
            reason: format!(
                "not a binary mask: it holds {} distinct values ({}{}); give a mask with 0 = background and 255 = target",
                values.len(),
                values.iter().take(6).map(|v| v.to_string()).collect::<Vec<_>>().join(", "),
                if values.len() > 6 { ", ..." } else { "" }
            ),
        });
    }
    Ok(())
}

fn check_pair(a: &RgbImage, b: &RgbImage, mask: Option<&GrayImage>) -> Result<usize> {
    if a.dimensions() != b.dimensions() {
        return Err(Error::Mismatch(format!(
            "images of {}x{} and {}x{} pixels; compare two images of the same size",
            a.width(),
            a.height(),
            b.width(),
            b.height()
        )));
    }
    match mask {
        Some(m) if m.dimensions() != a.dimensions() => Err(Error::Mismatch(format!(
            "the mask is {}x{} but the images are {}x{}; give the mask of these images",
            m.width(),
            m.height(),
            a.width(),
            a.height()
        ))),
        Some(m) => {
            let n = m.as_raw().iter().filter(|&&v| v != 0).count();
            if n == 0 {
                return Err(Error::invalid(
                    "mask",
                    "has no target pixels; give a mask with the target non-zero",
                ));
            }
            Ok(n)
        }
        None => Ok((a.width() * a.height()) as usize),
    }
}

/// PSNR (dB, peak 255) of `b` against `a` over the pixels inside `mask` (all without one).
pub fn psnr_db(a: &RgbImage, b: &RgbImage, mask: Option<&GrayImage>) -> Result<f64> {
    let n = check_pair(a, b, mask)?;
    let mut sse = 0.0f64;
    for (i, (p, q)) in a.pixels().zip(b.pixels()).enumerate() {
        if mask.is_some_and(|m| m.as_raw()[i] == 0) {
            continue;
        }
        for c in 0..3 {
            let d = p.0[c] as f64 - q.0[c] as f64;
            sse += d * d;
        }
    }
    let mse = sse / (3 * n) as f64;
    Ok(if mse == 0.0 { f64::INFINITY } else { 10.0 * (255.0f64 * 255.0 / mse).log10() })
}

/// The 11-tap Gaussian (σ = 1.5), normalised.
fn gaussian() -> [f64; 11] {
    let mut g = [0.0; 11];
    for (i, v) in g.iter_mut().enumerate() {
        let x = i as f64 - 5.0;
        *v = (-x * x / (2.0 * 1.5 * 1.5)).exp();
    }
    let s: f64 = g.iter().sum();
    g.map(|v| v / s)
}

/// Separable Gaussian filter of a `w x h` plane; at the border the window is cut off and
/// renormalised.
fn blur(src: &[f64], w: usize, h: usize, g: &[f64; 11]) -> Vec<f64> {
    let pass = |src: &[f64], horizontal: bool| -> Vec<f64> {
        let mut out = vec![0.0; w * h];
        for y in 0..h {
            for x in 0..w {
                let (mut s, mut ws) = (0.0, 0.0);
                for (k, &gk) in g.iter().enumerate() {
                    let o = k as i64 - 5;
                    let (sx, sy) = if horizontal {
                        (x as i64 + o, y as i64)
                    } else {
                        (x as i64, y as i64 + o)
                    };
                    if sx < 0 || sy < 0 || sx >= w as i64 || sy >= h as i64 {
                        continue;
                    }
                    s += gk * src[sy as usize * w + sx as usize];
                    ws += gk;
                }
                out[y * w + x] = s / ws;
            }
        }
        out
    };
    pass(&pass(src, true), false)
}

/// The SSIM map (mean over R, G, B at each pixel) of `b` against `a`.
pub fn ssim_map(a: &RgbImage, b: &RgbImage) -> Result<Vec<f64>> {
    check_pair(a, b, None)?;
    let (w, h) = (a.width() as usize, a.height() as usize);
    let g = gaussian();
    let (c1, c2) = ((0.01f64 * 255.0).powi(2), (0.03f64 * 255.0).powi(2));
    let channels: Vec<Vec<f64>> = uw_core::par::par_map(&[0usize, 1, 2], |&c| {
        let x: Vec<f64> = a.pixels().map(|p| p.0[c] as f64).collect();
        let y: Vec<f64> = b.pixels().map(|p| p.0[c] as f64).collect();
        let prod = |u: &[f64], v: &[f64]| u.iter().zip(v).map(|(p, q)| p * q).collect::<Vec<_>>();
        let (mx, my) = (blur(&x, w, h, &g), blur(&y, w, h, &g));
        let (sxx, syy, sxy) = (
            blur(&prod(&x, &x), w, h, &g),
            blur(&prod(&y, &y), w, h, &g),
            blur(&prod(&x, &y), w, h, &g),
        );
        (0..w * h)
            .map(|i| {
                let (vx, vy, cxy) =
                    (sxx[i] - mx[i] * mx[i], syy[i] - my[i] * my[i], sxy[i] - mx[i] * my[i]);
                ((2.0 * mx[i] * my[i] + c1) * (2.0 * cxy + c2))
                    / ((mx[i] * mx[i] + my[i] * my[i] + c1) * (vx + vy + c2))
            })
            .collect()
    });
    Ok((0..w * h).map(|i| (channels[0][i] + channels[1][i] + channels[2][i]) / 3.0).collect())
}

/// Mean SSIM of `b` against `a` over the pixels inside `mask` (all without one).
pub fn ssim(a: &RgbImage, b: &RgbImage, mask: Option<&GrayImage>) -> Result<f64> {
    let n = check_pair(a, b, mask)?;
    let map = ssim_map(a, b)?;
    let sum: f64 = match mask {
        Some(m) => map.iter().zip(m.as_raw()).filter(|(_, v)| **v != 0).map(|(s, _)| s).sum(),
        None => map.iter().sum(),
    };
    Ok(sum / n as f64)
}

/// Boundary pixels of a mask (see the module documentation): non-zero pixels with a zero or
/// out-of-image 4-neighbour.
pub fn boundary(m: &GrayImage) -> Vec<(u32, u32)> {
    let (w, h) = m.dimensions();
    let on = |x: i64, y: i64| {
        x >= 0
            && y >= 0
            && x < w as i64
            && y < h as i64
            && m.get_pixel(x as u32, y as u32).0[0] != 0
    };
    m.enumerate_pixels()
        .filter(|(x, y, p)| {
            let (x, y) = (*x as i64, *y as i64);
            p.0[0] != 0 && !(on(x - 1, y) && on(x + 1, y) && on(x, y - 1) && on(x, y + 1))
        })
        .map(|(x, y, _)| (x, y))
        .collect()
}

/// Boundary F-score of `predicted` against `truth` with a tolerance of `tolerance_px` (1 when
/// both masks are empty, 0 when one is).
pub fn boundary_f_score(
    predicted: &GrayImage,
    truth: &GrayImage,
    tolerance_px: u32,
) -> Result<f64> {
    if predicted.dimensions() != truth.dimensions() {
        return Err(Error::Mismatch(format!(
            "masks of {}x{} and {}x{} pixels; compare masks of the same image",
            predicted.width(),
            predicted.height(),
            truth.width(),
            truth.height()
        )));
    }
    let (bp, bt) = (boundary(predicted), boundary(truth));
    if bp.is_empty() && bt.is_empty() {
        return Ok(1.0);
    }
    if bp.is_empty() || bt.is_empty() {
        return Ok(0.0);
    }
    let (w, h) = predicted.dimensions();
    let near = |pts: &[(u32, u32)]| {
        let mut d = vec![false; (w * h) as usize];
        let t = tolerance_px as i64;
        for &(x, y) in pts {
            for yy in (y as i64 - t).max(0)..=(y as i64 + t).min(h as i64 - 1) {
                for xx in (x as i64 - t).max(0)..=(x as i64 + t).min(w as i64 - 1) {
                    d[(yy as u32 * w + xx as u32) as usize] = true;
                }
            }
        }
        d
    };
    let (near_t, near_p) = (near(&bt), near(&bp));
    let precision =
        bp.iter().filter(|&&(x, y)| near_t[(y * w + x) as usize]).count() as f64 / bp.len() as f64;
    let recall =
        bt.iter().filter(|&&(x, y)| near_p[(y * w + x) as usize]).count() as f64 / bt.len() as f64;
    Ok(if precision + recall == 0.0 {
        0.0
    } else {
        2.0 * precision * recall / (precision + recall)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{Luma, Rgb};

    fn textured(w: u32, h: u32) -> RgbImage {
        RgbImage::from_fn(w, h, |x, y| {
            Rgb([((x * 37 + y * 11) % 200) as u8, ((x * 5 + y * 3) % 200) as u8, 60])
        })
    }

    /// Identical images: PSNR inf, SSIM 1 (with and without a mask).
    #[test]
    fn identical_images_are_perfect() {
        let a = textured(30, 20);
        assert_eq!(psnr_db(&a, &a, None).unwrap(), f64::INFINITY);
        assert!((ssim(&a, &a, None).unwrap() - 1.0).abs() < 1e-12);
        let m = GrayImage::from_fn(30, 20, |x, _| Luma([if x < 10 { 255 } else { 0 }]));
        assert!((ssim(&a, &a, Some(&m)).unwrap() - 1.0).abs() < 1e-12);
    }

    /// A constant offset of 10 grey levels: MSE 100, PSNR 10·log10(255²/100) = 28.1308 dB; on
    /// flat images SSIM is the luminance term alone, (2·100·110 + C1) / (100² + 110² + C1) with
    /// C1 = 2.55² = 6.5025: 0.995477.
    #[test]
    fn known_offset_gives_the_formula_values() {
        let a = RgbImage::from_pixel(16, 16, Rgb([100; 3]));
        let b = RgbImage::from_pixel(16, 16, Rgb([110; 3]));
        let psnr = psnr_db(&a, &b, None).unwrap();
        assert!(
            (psnr - 10.0 * (65025.0f64 / 100.0).log10()).abs() < 1e-9
                && (psnr - 28.1308).abs() < 1e-4,
            "{psnr}"
        );
        let expect = (2.0 * 100.0 * 110.0 + 6.5025) / (100.0f64 * 100.0 + 110.0 * 110.0 + 6.5025);
        let s = ssim(&a, &b, None).unwrap();
        assert!((s - expect).abs() < 1e-9 && (s - 0.995477).abs() < 1e-6, "{s}");
        // On a textured image the same shift keeps the structure: SSIM below 1 but close.
        let t = textured(40, 40);
        let shifted = RgbImage::from_fn(40, 40, |x, y| Rgb(t.get_pixel(x, y).0.map(|v| v + 10)));
        let s = ssim(&t, &shifted, None).unwrap();
        assert!(s < 1.0 && s > 0.95, "{s}");
        // Only the masked pixels count.
        let mut c = a.clone();
        c.put_pixel(0, 0, Rgb([0; 3]));
        let m = GrayImage::from_fn(16, 16, |x, y| Luma([if (x, y) == (0, 0) { 0 } else { 255 }]));
        assert_eq!(psnr_db(&a, &c, Some(&m)).unwrap(), f64::INFINITY);
    }

    /// Size mismatches, empty and non-binary masks are errors that say what to give.
    #[test]
    fn bad_inputs_are_clear_errors() {
        let a = textured(10, 10);
        let e = psnr_db(&a, &textured(9, 10), None).unwrap_err().to_string();
        assert!(e.contains("10x10") && e.contains("9x10"), "{e}");
        let e = ssim(&a, &a, Some(&GrayImage::new(10, 10))).unwrap_err().to_string();
        assert!(e.contains("no target pixels"), "{e}");
        let grey = GrayImage::from_fn(10, 10, |x, _| Luma([x as u8 * 20]));
        let e = check_binary_mask(&grey, Path::new("m.png"), (10, 10)).unwrap_err().to_string();
        assert!(e.contains("m.png") && e.contains("not a binary mask"), "{e}");
        assert!(check_binary_mask(&GrayImage::new(10, 10), Path::new("m.png"), (10, 10)).is_ok());
        let e = check_binary_mask(&GrayImage::new(5, 10), Path::new("m.png"), (10, 10))
            .unwrap_err()
            .to_string();
        assert!(e.contains("5x10"), "{e}");
    }

    /// The same mask scores F = 1; a mask shifted by 1 px is within a 2 px tolerance but not
    /// within 0.
    #[test]
    fn boundary_f_score_tolerates_small_shifts() {
        let sq = |o: u32| {
            GrayImage::from_fn(30, 30, |x, y| {
                Luma([if (5 + o..20 + o).contains(&x) && (5..20).contains(&y) { 255 } else { 0 }])
            })
        };
        assert_eq!(boundary_f_score(&sq(0), &sq(0), 0).unwrap(), 1.0);
        assert_eq!(boundary_f_score(&sq(1), &sq(0), 2).unwrap(), 1.0);
        assert!(boundary_f_score(&sq(1), &sq(0), 0).unwrap() < 1.0);
        assert_eq!(boundary_f_score(&GrayImage::new(30, 30), &sq(0), 2).unwrap(), 0.0);
    }
}

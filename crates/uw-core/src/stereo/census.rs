//! Census transform (Zabih and Woodfill 1994) and Hamming matching cost.
//!
//! Each pixel gets a bit string: one bit per neighbour in a 9×7 window (62 neighbours), set where
//! the neighbour is darker than the centre. The matching cost of two pixels is the Hamming distance
//! of their strings. Census is invariant to monotonic brightness changes, which suits underwater
//! images whose two views see different attenuation, backscatter and vignetting.

use super::simd::SimdLevel;
use image::GrayImage;

/// Half window width (9 columns).
pub const HALF_W: i32 = 4;
/// Half window height (7 rows).
pub const HALF_H: i32 = 3;
/// Largest possible Hamming cost (number of compared neighbours).
pub const MAX_COST: u8 = ((2 * HALF_W + 1) * (2 * HALF_H + 1) - 1) as u8;

/// Census bit strings, row-major. Border pixels compare against the clamped image.
pub fn census_transform(img: &GrayImage) -> Vec<u64> {
    census_transform_at(img, SimdLevel::default())
}

/// [`census_transform`] with vector code up to `level`.
#[allow(unsafe_code)]
pub(crate) fn census_transform_at(img: &GrayImage, level: SimdLevel) -> Vec<u64> {
    #[cfg(target_arch = "x86_64")]
    if level.allows(SimdLevel::Avx2) {
        // SAFETY: the CPU supports AVX2, the only feature `census_avx2` is compiled for.
        return unsafe { census_avx2(img) };
    }
    let _ = level;
    census_generic(img)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn census_avx2(img: &GrayImage) -> Vec<u64> {
    census_generic(img)
}

#[inline(always)]
fn census_generic(img: &GrayImage) -> Vec<u64> {
    let (w, h) = (img.width() as i32, img.height() as i32);
    let px = img.as_raw();
    let mut out = vec![0u64; (w * h) as usize];
    let (x0, x1) = (HALF_W, (w - HALF_W).max(HALF_W));
    for y in 0..h {
        let row = &mut out[(y * w) as usize..][..w as usize];
        if y >= HALF_H && y < h - HALF_H && x1 > x0 {
            // Interior of the row, one neighbour offset at a time over all pixels, so the
            // compare-shift-or runs over contiguous lanes (vectorises).
            let n = (x1 - x0) as usize;
            let centre = &px[(y * w + x0) as usize..][..n];
            let bits = &mut row[x0 as usize..x1 as usize];
            for dy in -HALF_H..=HALF_H {
                for dx in -HALF_W..=HALF_W {
                    if dx == 0 && dy == 0 {
                        continue;
                    }
                    let nb = &px[((y + dy) * w + x0 + dx) as usize..][..n];
                    for ((b, &v), &c) in bits.iter_mut().zip(nb).zip(centre) {
                        *b = (*b << 1) | u64::from(v < c);
                    }
                }
            }
        }
        for x in 0..w {
            if y >= HALF_H && y < h - HALF_H && (x0..x1).contains(&x) {
                continue;
            }
            let at = |x: i32, y: i32| px[(y.clamp(0, h - 1) * w + x.clamp(0, w - 1)) as usize];
            let c = at(x, y);
            let mut bits = 0u64;
            for dy in -HALF_H..=HALF_H {
                for dx in -HALF_W..=HALF_W {
                    if dx == 0 && dy == 0 {
                        continue;
                    }
                    bits = (bits << 1) | u64::from(at(x + dx, y + dy) < c);
                }
            }
            row[x as usize] = bits;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Luma;

    #[test]
    fn census_is_invariant_to_monotonic_brightness_changes() {
        // Property: a strictly increasing grey-level map leaves every bit string equal. The map's
        // slope is >= 1.02 everywhere, so rounding cannot merge two levels.
        let img = GrayImage::from_fn(32, 20, |x, y| Luma([((x * 37 + y * 91) % 200) as u8]));
        let brighter = GrayImage::from_fn(32, 20, |x, y| {
            let v = img.get_pixel(x, y).0[0] as f64;
            Luma([(255.0 * (v / 200.0).powf(0.8)).round().min(255.0) as u8])
        });
        assert_eq!(census_transform(&img), census_transform(&brighter));
    }

    #[test]
    fn interior_fast_path_agrees_with_the_clamped_definition() {
        let img = GrayImage::from_fn(23, 17, |x, y| Luma([((x * 53 + y * 29 + x * y) % 251) as u8]));
        let fast = census_transform(&img);
        assert_eq!(fast, census_generic(&img), "runtime-dispatched and portable versions");
        // Every vector level the CPU has gives the portable strings, also on an image whose
        // interior rows are many vectors long.
        let wide = GrayImage::from_fn(101, 19, |x, y| Luma([((x * 53 + y * 29 + x * y) % 251) as u8]));
        for level in crate::stereo::simd::levels_to_test("census") {
            assert_eq!(census_transform_at(&img, level), fast, "{level:?}");
            assert_eq!(census_transform_at(&wide, level), census_transform_at(&wide, SimdLevel::Portable), "{level:?}");
        }
        let (w, h) = (23i32, 17i32);
        let at = |x: i32, y: i32| img.get_pixel(x.clamp(0, w - 1) as u32, y.clamp(0, h - 1) as u32).0[0];
        for y in 0..h {
            for x in 0..w {
                let mut bits = 0u64;
                for dy in -HALF_H..=HALF_H {
                    for dx in -HALF_W..=HALF_W {
                        if dx != 0 || dy != 0 {
                            bits = (bits << 1) | u64::from(at(x + dx, y + dy) < at(x, y));
                        }
                    }
                }
                assert_eq!(fast[(y * w + x) as usize], bits, "pixel ({x}, {y})");
            }
        }
    }

    #[test]
    fn a_flat_image_has_zero_strings_and_a_peak_sets_every_bit() {
        let mut img = GrayImage::from_pixel(20, 20, Luma([100]));
        assert!(census_transform(&img).iter().all(|&b| b == 0));
        img.put_pixel(10, 10, Luma([200]));
        let c = census_transform(&img);
        assert_eq!(c[10 * 20 + 10].count_ones(), MAX_COST as u32);
    }
}

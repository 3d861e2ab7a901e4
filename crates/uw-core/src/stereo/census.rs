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

/// [`census_generic`]'s strings, 32 pixels per instruction in the interior: each of the 8 bytes
/// of the strings is built in u8 lanes (one compare, mask and OR per neighbour), then the 8 byte
/// vectors are transposed into 32 strings; the last chunk of a row overlaps the one before.
/// Other pixels (the border, rows narrower than 32 interior pixels) take the clamped definition.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(unsafe_code)]
fn census_avx2(img: &GrayImage) -> Vec<u64> {
    use std::arch::x86_64::*;
    let (w, h) = (img.width() as i32, img.height() as i32);
    let px = img.as_raw();
    // Grey levels with the top bit flipped: the signed compare of flipped values is the unsigned
    // compare of the originals.
    let flipped: Vec<u8> = px.iter().map(|&v| v ^ 0x80).collect();
    let mut out = vec![0u64; (w * h) as usize];
    let (x0, x1) = (HALF_W, (w - HALF_W).max(HALF_W));
    // Neighbour i (row-major, centre skipped) lands on bit 61 − i: byte (61 − i) / 8.
    let mut offsets = Vec::with_capacity(MAX_COST as usize);
    for dy in -HALF_H..=HALF_H {
        for dx in -HALF_W..=HALF_W {
            if dx != 0 || dy != 0 {
                offsets.push((dy, dx));
            }
        }
    }
    for y in 0..h {
        let row = &mut out[(y * w) as usize..][..w as usize];
        let mut x = 0;
        if y >= HALF_H && y < h - HALF_H {
            // Clamped pixels left of the interior, then 32-pixel chunks.
            while x < x0.min(w) {
                row[x as usize] = census_at(px, w, h, x, y);
                x += 1;
            }
            while x < x1 && x1 - x0 >= 32 {
                // The last chunk ends at x1, overlapping the one before (same strings again).
                x = x.min(x1 - 32);
                let fp = flipped.as_ptr();
                // SAFETY: the interior rows y ± HALF_H and columns x − HALF_W .. x + 31 + HALF_W
                // are inside the image (x >= HALF_W, x + 32 <= w − HALF_W).
                unsafe {
                    let c = _mm256_loadu_si256(fp.add((y * w + x) as usize) as *const __m256i);
                    let mut acc = [_mm256_setzero_si256(); 8];
                    for (i, &(dy, dx)) in offsets.iter().enumerate() {
                        let bit = 61 - i;
                        let nb = _mm256_loadu_si256(
                            fp.add(((y + dy) * w + x + dx) as usize) as *const __m256i
                        );
                        let lt = _mm256_cmpgt_epi8(c, nb);
                        acc[bit / 8] = _mm256_or_si256(
                            acc[bit / 8],
                            _mm256_and_si256(lt, _mm256_set1_epi8((1u8 << (bit % 8)) as i8)),
                        );
                    }
                    // Transpose 8 byte vectors (byte j of 32 strings) into 32 strings.
                    let b01 = [
                        _mm256_unpacklo_epi8(acc[0], acc[1]),
                        _mm256_unpackhi_epi8(acc[0], acc[1]),
                    ];
                    let b23 = [
                        _mm256_unpacklo_epi8(acc[2], acc[3]),
                        _mm256_unpackhi_epi8(acc[2], acc[3]),
                    ];
                    let b45 = [
                        _mm256_unpacklo_epi8(acc[4], acc[5]),
                        _mm256_unpackhi_epi8(acc[4], acc[5]),
                    ];
                    let b67 = [
                        _mm256_unpacklo_epi8(acc[6], acc[7]),
                        _mm256_unpackhi_epi8(acc[6], acc[7]),
                    ];
                    let op = row.as_mut_ptr().add(x as usize);
                    for half in 0..2 {
                        // half 0: pixels 0-7 (lane 0) and 16-23 (lane 1); half 1: 8-15 and 24-31.
                        let q0 = [
                            _mm256_unpacklo_epi16(b01[half], b23[half]),
                            _mm256_unpackhi_epi16(b01[half], b23[half]),
                        ];
                        let q1 = [
                            _mm256_unpacklo_epi16(b45[half], b67[half]),
                            _mm256_unpackhi_epi16(b45[half], b67[half]),
                        ];
                        for quad in 0..2 {
                            let lo = _mm256_unpacklo_epi32(q0[quad], q1[quad]);
                            let hi = _mm256_unpackhi_epi32(q0[quad], q1[quad]);
                            let first = half * 8 + quad * 4;
                            _mm256_storeu_si256(
                                op.add(first) as *mut __m256i,
                                _mm256_permute2x128_si256::<0x20>(lo, hi),
                            );
                            _mm256_storeu_si256(
                                op.add(first + 16) as *mut __m256i,
                                _mm256_permute2x128_si256::<0x31>(lo, hi),
                            );
                        }
                    }
                }
                x += 32;
            }
        }
        while x < w {
            row[x as usize] = census_at(px, w, h, x, y);
            x += 1;
        }
    }
    out
}

/// The string of one pixel by the clamped definition (the border pixels of every path).
#[inline(always)]
fn census_at(px: &[u8], w: i32, h: i32, x: i32, y: i32) -> u64 {
    let at = |x: i32, y: i32| px[(y.clamp(0, h - 1) * w + x.clamp(0, w - 1)) as usize];
    let c = at(x, y);
    let mut bits = 0u64;
    for dy in -HALF_H..=HALF_H {
        for dx in -HALF_W..=HALF_W {
            if dx != 0 || dy != 0 {
                bits = (bits << 1) | u64::from(at(x + dx, y + dy) < c);
            }
        }
    }
    bits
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
            row[x as usize] = census_at(px, w, h, x, y);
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
        let img =
            GrayImage::from_fn(23, 17, |x, y| Luma([((x * 53 + y * 29 + x * y) % 251) as u8]));
        let fast = census_transform(&img);
        assert_eq!(fast, census_generic(&img), "runtime-dispatched and portable versions");
        // Every vector level the CPU has gives the portable strings, also on an image whose
        // interior rows are many vectors long.
        let wide =
            GrayImage::from_fn(101, 19, |x, y| Luma([((x * 53 + y * 29 + x * y) % 251) as u8]));
        // Full range of grey levels (both sides of 128, equal neighbours) over several 32-pixel
        // chunks and a remainder.
        let mut rng = crate::rng::Rng::new(3);
        let noisy = GrayImage::from_fn(203, 23, |_, _| {
            Luma([if rng.uniform() < 0.1 { 128 } else { (rng.uniform() * 256.0).min(255.0) as u8 }])
        });
        for level in crate::stereo::simd::levels_to_test("census") {
            assert_eq!(census_transform_at(&img, level), fast, "{level:?}");
            assert_eq!(
                census_transform_at(&wide, level),
                census_transform_at(&wide, SimdLevel::Portable),
                "{level:?}"
            );
            assert_eq!(
                census_transform_at(&noisy, level),
                census_transform_at(&noisy, SimdLevel::Portable),
                "{level:?}"
            );
        }
        let (w, h) = (23i32, 17i32);
        let at =
            |x: i32, y: i32| img.get_pixel(x.clamp(0, w - 1) as u32, y.clamp(0, h - 1) as u32).0[0];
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

//! The matching costs of one ROI row, computed when a pass reaches the row (no cost volume is
//! held): census Hamming distances, portable or by AVX2 (the same numbers), or the row of a
//! given cost volume.

use super::{Costs, Pass};
use crate::stereo::census::MAX_COST;

/// The matching costs of ROI row `y` into `out[x·dp + d]`; costs outside a pixel's window keep
/// the maximum.
#[inline(always)]
fn cost_row(p: &Pass, y: usize, out: &mut [u8]) {
    let row = (p.roi.y0 + y) * p.img_w;
    match p.costs {
        Costs::Census { cl, cr } => {
            for (x, o) in out.chunks_exact_mut(p.dp).enumerate() {
                o.fill(MAX_COST);
                let (a, b) = p.win[y * p.roi.w + x];
                if a > b {
                    continue;
                }
                let (a, b) = (a as usize, b as usize);
                let gx = p.roi.x0 + x;
                let l = cl[row + gx];
                // Disparity d pairs with the right pixel gx - d_min - d (>= 0 for d <= b).
                let base = row + gx - p.d_min as usize;
                for (c, &r) in o[a..=b].iter_mut().zip(cr[base - b..=base - a].iter().rev()) {
                    *c = (l ^ r).count_ones() as u8;
                }
            }
        }
        Costs::Volume { data, n, offset, max } => {
            for (x, o) in out.chunks_exact_mut(p.dp).enumerate() {
                o.fill(max);
                let (a, b) = p.win[y * p.roi.w + x];
                if a > b {
                    continue;
                }
                let (a, b) = (a as usize, b as usize);
                let src = &data[(row + p.roi.x0 + x) * n + offset..];
                o[a..=b].copy_from_slice(&src[a..=b]);
            }
        }
    }
}

/// [`cost_row`] with the census costs by AVX2 where `SIMD` ([`avx2::census_row`], the same
/// numbers); `planes` is its scratch buffer.
#[inline(always)]
#[allow(unsafe_code)]
pub(super) fn cost_row_at<const SIMD: bool>(
    p: &Pass,
    y: usize,
    out: &mut [u8],
    planes: &mut Vec<u8>,
) {
    #[cfg(target_arch = "x86_64")]
    if SIMD && let Costs::Census { cl, cr } = p.costs {
        let row = (p.roi.y0 + y) * p.img_w;
        let (l, r) = (&cl[row..][..p.img_w], &cr[row..][..p.img_w]);
        // SAFETY: SIMD is only true inside functions compiled for AVX2, entered after detecting it.
        return unsafe {
            avx2::census_row(
                l,
                r,
                p.roi.x0,
                p.d_min as usize,
                &p.win[y * p.roi.w..][..p.roi.w],
                p.dp,
                planes,
                out,
            )
        };
    }
    let _ = planes;
    cost_row(p, y, out)
}

/// AVX2 census costs.
#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
pub(super) mod avx2 {
    use super::super::LANES;
    use crate::stereo::census::MAX_COST;
    use std::arch::x86_64::*;

    /// The census costs of one row as [`super::cost_row`] computes them, 32 disparities at a
    /// time: the right row's strings become 8 byte planes in reversed column order (`planes`
    /// is resized to hold them), so that the right pixels of consecutive disparities are
    /// consecutive bytes; per plane an XOR with the left pixel's byte and a popcount by nibble
    /// table. `left`/`right` are whole image rows, `win` the ROI row's windows (from `x0`),
    /// `out[x·dp + d]` the costs, [`MAX_COST`] outside the window. Not inlined: one call per
    /// row, and profiles show the costs apart from the aggregation.
    #[inline(never)]
    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments)]
    pub fn census_row(
        left: &[u64],
        right: &[u64],
        x0: usize,
        d_min: usize,
        win: &[(i16, i16)],
        dp: usize,
        planes: &mut Vec<u8>,
        out: &mut [u8],
    ) {
        let w = right.len();
        assert!(
            left.len() == w
                && x0 + win.len() <= w
                && out.len() == win.len() * dp
                && dp.is_multiple_of(LANES)
        );
        // Plane index k = w − 1 − xr; disparity d of pixel gx reads k = w − 1 − gx + d_min + d,
        // at most w − 1 + d_min + dp − 1 + 31 with the last vector's overhang.
        let ps = w + d_min + dp + 32;
        planes.clear();
        planes.resize(8 * ps, 0);
        for (k, &r) in right.iter().rev().enumerate() {
            for (j, b) in r.to_le_bytes().into_iter().enumerate() {
                planes[j * ps + k] = b;
            }
        }
        let lut = _mm256_setr_epi8(
            0, 1, 1, 2, 1, 2, 2, 3, 1, 2, 2, 3, 2, 3, 3, 4, 0, 1, 1, 2, 1, 2, 2, 3, 1, 2, 2, 3, 2,
            3, 3, 4,
        );
        let low = _mm256_set1_epi8(0x0f);
        let max = _mm256_set1_epi8(MAX_COST as i8);
        let idx = _mm256_setr_epi8(
            0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23,
            24, 25, 26, 27, 28, 29, 30, 31,
        );
        let pp = planes.as_ptr();
        for (x, (o, &(a, b))) in out.chunks_exact_mut(dp).zip(win).enumerate() {
            if a > b {
                o.fill(MAX_COST);
                continue;
            }
            let (a, b) = (a as usize, b as usize);
            let gx = x0 + x;
            let lb = left[gx].to_le_bytes();
            let lv: [__m256i; 8] = std::array::from_fn(|j| _mm256_set1_epi8(lb[j] as i8));
            let k0 = w - 1 - gx + d_min;
            let mut d0 = 0;
            while d0 < dp {
                // Lanes [lo, hi) of this vector lie inside the window.
                let (lo, hi) = (a.saturating_sub(d0).min(32), (b + 1).saturating_sub(d0).min(32));
                let v = if lo >= hi {
                    max
                } else {
                    let mut acc = _mm256_setzero_si256();
                    for (j, l) in lv.iter().enumerate() {
                        // SAFETY: k0 + d0 + 32 <= w − 1 + d_min + dp + 32 <= ps (see above).
                        let r = unsafe {
                            _mm256_loadu_si256(pp.add(j * ps + k0 + d0) as *const __m256i)
                        };
                        let v = _mm256_xor_si256(r, *l);
                        let n_lo = _mm256_shuffle_epi8(lut, _mm256_and_si256(v, low));
                        let n_hi = _mm256_shuffle_epi8(
                            lut,
                            _mm256_and_si256(_mm256_srli_epi16::<4>(v), low),
                        );
                        acc = _mm256_add_epi8(acc, _mm256_add_epi8(n_lo, n_hi));
                    }
                    if lo > 0 || hi < 32 {
                        let inside = _mm256_and_si256(
                            _mm256_cmpgt_epi8(idx, _mm256_set1_epi8(lo as i8 - 1)),
                            _mm256_cmpgt_epi8(_mm256_set1_epi8(hi as i8), idx),
                        );
                        acc = _mm256_blendv_epi8(max, acc, inside);
                    }
                    acc
                };
                // SAFETY: d0 + 16 <= dp; the upper half only where d0 + 32 <= dp.
                unsafe {
                    if d0 + 32 <= dp {
                        _mm256_storeu_si256(o.as_mut_ptr().add(d0) as *mut __m256i, v);
                    } else {
                        _mm_storeu_si128(
                            o.as_mut_ptr().add(d0) as *mut __m128i,
                            _mm256_castsi256_si128(v),
                        );
                    }
                }
                d0 += 32;
            }
        }
    }
}

// The only test compares the AVX2 costs with the portable ones.
#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::super::tests::pair;
    use super::super::{LANES, Roi, windows};
    use super::*;
    use crate::stereo::bounds::DisparityBounds;
    use crate::stereo::census::census_transform_at;
    use crate::stereo::simd::SimdLevel;

    #[cfg(target_arch = "x86_64")]
    #[test]
    #[allow(unsafe_code)]
    fn vector_census_costs_equal_the_portable_ones() {
        // Property: the AVX2 census costs of a row are exactly `cost_row`'s, including the
        // maximal cost outside each pixel's window, for windows cut by the image border, by
        // per-pixel bounds (empty, one disparity, a range starting mid-vector), with a minimum
        // disparity, an ROI that starts inside the image and disparity counts that leave a
        // half vector (48) or none (64).
        if !SimdLevel::Avx2.supported() {
            eprintln!("vector census costs: NOT COVERED: no AVX2");
            return;
        }
        let (l, r, _) = pair(150, 12, 20, 7);
        let (cl, cr) = (
            census_transform_at(&l, SimdLevel::Portable),
            census_transform_at(&r, SimdLevel::Portable),
        );
        let mut b = DisparityBounds::uniform(150, 12, 0.0, 80.0);
        for i in 0..150 * 12 {
            (b.lo[i], b.hi[i]) = match i % 4 {
                0 => (9.0, 8.0),
                1 => (17.0, 17.0),
                2 => (21.5, 60.0),
                _ => (0.0, 80.0),
            };
        }
        for (d_min, d_n, x0, bd) in [
            (0i64, 40usize, 0usize, None),
            (5, 64, 13, None),
            (3, 37, 30, Some(&b)),
            (0, 64, 0, Some(&b)),
        ] {
            let roi = Roi { x0, y0: 2, w: 150 - x0 - 7, h: 9 };
            let win = windows(roi, d_min, d_n, bd);
            let dp = d_n.div_ceil(LANES) * LANES;
            let pass = Pass {
                costs: Costs::Census { cl: &cl, cr: &cr },
                img_w: 150,
                roi,
                d_min,
                d_n,
                dp,
                img: l.as_raw(),
                win: &win,
                p1: 7,
                p2_table: [8; 256],
                eight: true,
            };
            let (mut slow, mut fast, mut planes) =
                (vec![0u8; roi.w * dp], vec![0u8; roi.w * dp], Vec::new());
            for y in 0..roi.h {
                cost_row(&pass, y, &mut slow);
                // SAFETY: the CPU has AVX2 (checked above).
                unsafe { cost_row_at_avx2(&pass, y, &mut fast, &mut planes) };
                assert_eq!(
                    fast,
                    slow,
                    "row {y}, d_min {d_min}, {d_n} disparities, x0 {x0}, bounds {}",
                    bd.is_some()
                );
                assert!(slow.iter().any(|&c| c < MAX_COST) && slow.contains(&MAX_COST));
            }
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn cost_row_at_avx2(p: &Pass, y: usize, out: &mut [u8], planes: &mut Vec<u8>) {
        cost_row_at::<true>(p, y, out, planes)
    }
}

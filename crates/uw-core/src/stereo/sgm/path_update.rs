//! One SGM path update, `L_r(p, d) = C(p, d) + min(L_r(p−r, d), L_r(p−r, d±1) + P1,
//! min_k L_r(p−r, k) + P2) − min_k L_r(p−r, k)`, on padded disparity vectors: the portable
//! code and the AVX2 code (the same numbers), chosen at compile time by the `SIMD` parameter
//! of the passes.

/// Portable path updates; the AVX2 ones in [`avx2`] compute the same numbers.
mod scalar {
    use super::super::BIG;

    /// One path update on padded vectors (`prev`, `out`: `dp + 2` entries, real costs at
    /// `1..=d_n`): `out[d] = C[d] + min(prev[d], prev[d±1] + P1, min_prev + P2) − min_prev`,
    /// added to (or stored into) `acc`. Padding lanes become [`BIG`]. Returns `min_d out[d]`.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        cost: &[u8],
        prev: &[u16],
        min_prev: u16,
        p1: u16,
        p2: u16,
        out: &mut [u16],
        acc: &mut [u16],
        store: bool,
        d_n: usize,
    ) -> u16 {
        let dp = cost.len();
        let jump = min_prev + p2;
        let (lo, mid, hi) = (&prev[..dp], &prev[1..dp + 1], &prev[2..dp + 2]);
        let o = &mut out[1..dp + 1];
        let acc = &mut acc[..dp];
        let mut m = BIG;
        for d in 0..dp {
            let v = if d < d_n {
                mid[d].min(lo[d].min(hi[d]).saturating_add(p1)).min(jump) + cost[d] as u16
                    - min_prev
            } else {
                BIG
            };
            o[d] = v;
            m = m.min(v);
            acc[d] = if store { v } else { acc[d].saturating_add(v) };
        }
        m
    }

    /// Starts a path at the border: `out = C`.
    #[inline(always)]
    pub fn start(cost: &[u8], out: &mut [u16], acc: &mut [u16], store: bool, d_n: usize) -> u16 {
        let dp = cost.len();
        let o = &mut out[1..dp + 1];
        let mut m = BIG;
        for d in 0..dp {
            let v = if d < d_n { cost[d] as u16 } else { BIG };
            o[d] = v;
            m = m.min(v);
            acc[d] = if store { v } else { acc[d].saturating_add(v) };
        }
        m
    }
}

/// AVX2 path updates: 16 disparities per instruction, the minimum by `minpos`.
#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod avx2 {
    use super::super::LANES;
    use std::arch::x86_64::*;

    #[inline]
    #[target_feature(enable = "avx2")]
    fn hmin(v: __m256i) -> u16 {
        let m = _mm_min_epu16(_mm256_castsi256_si128(v), _mm256_extracti128_si256::<1>(v));
        _mm_extract_epi16::<0>(_mm_minpos_epu16(m)) as u16
    }

    /// All-ones in the lanes of the last vector at or beyond `d_n`.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn pad_mask(dp: usize, d_n: usize) -> __m256i {
        let first_pad = (d_n + LANES - dp) as i16; // lanes >= this are padding
        let idx = _mm256_setr_epi16(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
        _mm256_cmpgt_epi16(idx, _mm256_set1_epi16(first_pad - 1))
    }

    fn check(cost: &[u8], prev_len: usize, out: &[u16], acc: &[u16], d_n: usize) -> usize {
        let dp = cost.len();
        assert!(
            dp.is_multiple_of(LANES)
                && dp > 0
                && prev_len >= dp + 2
                && out.len() >= dp + 2
                && acc.len() >= dp
        );
        assert!(d_n <= dp && dp - d_n < LANES);
        dp
    }

    /// [`super::scalar::step`], 16 lanes at a time.
    #[inline]
    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        cost: &[u8],
        prev: &[u16],
        min_prev: u16,
        p1: u16,
        p2: u16,
        out: &mut [u16],
        acc: &mut [u16],
        store: bool,
        d_n: usize,
    ) -> u16 {
        let dp = check(cost, prev.len(), out, acc, d_n);
        let vp1 = _mm256_set1_epi16(p1 as i16);
        let vmin = _mm256_set1_epi16(min_prev as i16);
        let vjump = _mm256_set1_epi16((min_prev + p2) as i16);
        let pad = pad_mask(dp, d_n);
        let mut m = _mm256_set1_epi16(-1);
        let (cp, pp, op, ap) = (cost.as_ptr(), prev.as_ptr(), out.as_mut_ptr(), acc.as_mut_ptr());
        let mut d = 0;
        while d < dp {
            // SAFETY: `check` guarantees d + 16 <= dp, prev/out hold dp + 2 and acc dp entries.
            unsafe {
                let lo = _mm256_loadu_si256(pp.add(d) as *const __m256i);
                let mid = _mm256_loadu_si256(pp.add(d + 1) as *const __m256i);
                let hi = _mm256_loadu_si256(pp.add(d + 2) as *const __m256i);
                let c = _mm256_cvtepu8_epi16(_mm_loadu_si128(cp.add(d) as *const __m128i));
                let t = _mm256_adds_epu16(_mm256_min_epu16(lo, hi), vp1);
                let v = _mm256_min_epu16(_mm256_min_epu16(mid, t), vjump);
                let mut v = _mm256_sub_epi16(_mm256_add_epi16(v, c), vmin);
                if d + LANES == dp {
                    v = _mm256_or_si256(v, pad);
                }
                _mm256_storeu_si256(op.add(d + 1) as *mut __m256i, v);
                m = _mm256_min_epu16(m, v);
                let a = if store {
                    v
                } else {
                    _mm256_adds_epu16(_mm256_loadu_si256(ap.add(d) as *const __m256i), v)
                };
                _mm256_storeu_si256(ap.add(d) as *mut __m256i, a);
            }
            d += LANES;
        }
        hmin(m)
    }

    /// `N` path updates of one pixel in one sweep over the disparities: the cost vector is loaded
    /// once and the sum stays in a register ([`super::fused`] has the contract).
    ///
    /// # Safety
    /// As [`super::fused`].
    #[inline]
    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments)]
    pub unsafe fn fused<const N: usize>(
        cost: &[u8],
        preds: [*const u16; N],
        mins: [u16; N],
        p1: u16,
        p2s: [u16; N],
        outs: [*mut u16; N],
        acc: &mut [u16],
        store: bool,
        d_n: usize,
    ) -> [u16; N] {
        let dp = cost.len();
        assert!(
            dp.is_multiple_of(LANES) && dp > 0 && acc.len() >= dp && d_n <= dp && dp - d_n < LANES
        );
        let vp1 = _mm256_set1_epi16(p1 as i16);
        let vmin: [__m256i; N] = std::array::from_fn(|k| _mm256_set1_epi16(mins[k] as i16));
        let vjump: [__m256i; N] =
            std::array::from_fn(|k| _mm256_set1_epi16((mins[k] + p2s[k]) as i16));
        let pad = pad_mask(dp, d_n);
        let mut m = [_mm256_set1_epi16(-1); N];
        let (cp, ap) = (cost.as_ptr(), acc.as_mut_ptr());
        let mut d = 0;
        while d < dp {
            // SAFETY: d + 16 <= dp; the caller guarantees dp + 2 entries behind every pointer.
            unsafe {
                let c = _mm256_cvtepu8_epi16(_mm_loadu_si128(cp.add(d) as *const __m128i));
                let mut a = if store {
                    _mm256_setzero_si256()
                } else {
                    _mm256_loadu_si256(ap.add(d) as *const __m256i)
                };
                for k in 0..N {
                    let pp = preds[k];
                    let lo = _mm256_loadu_si256(pp.add(d) as *const __m256i);
                    let mid = _mm256_loadu_si256(pp.add(d + 1) as *const __m256i);
                    let hi = _mm256_loadu_si256(pp.add(d + 2) as *const __m256i);
                    let t = _mm256_adds_epu16(_mm256_min_epu16(lo, hi), vp1);
                    let v = _mm256_min_epu16(_mm256_min_epu16(mid, t), vjump[k]);
                    let mut v = _mm256_sub_epi16(_mm256_add_epi16(v, c), vmin[k]);
                    if d + LANES == dp {
                        v = _mm256_or_si256(v, pad);
                    }
                    _mm256_storeu_si256(outs[k].add(d + 1) as *mut __m256i, v);
                    m[k] = _mm256_min_epu16(m[k], v);
                    a = _mm256_adds_epu16(a, v);
                }
                _mm256_storeu_si256(ap.add(d) as *mut __m256i, a);
            }
            d += LANES;
        }
        std::array::from_fn(|k| hmin(m[k]))
    }

    /// [`super::scalar::start`], 16 lanes at a time.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub fn start(cost: &[u8], out: &mut [u16], acc: &mut [u16], store: bool, d_n: usize) -> u16 {
        let dp = check(cost, out.len(), out, acc, d_n);
        let pad = pad_mask(dp, d_n);
        let mut m = _mm256_set1_epi16(-1);
        let (cp, op, ap) = (cost.as_ptr(), out.as_mut_ptr(), acc.as_mut_ptr());
        let mut d = 0;
        while d < dp {
            // SAFETY: as in `step`.
            unsafe {
                let mut v = _mm256_cvtepu8_epi16(_mm_loadu_si128(cp.add(d) as *const __m128i));
                if d + LANES == dp {
                    v = _mm256_or_si256(v, pad);
                }
                _mm256_storeu_si256(op.add(d + 1) as *mut __m256i, v);
                m = _mm256_min_epu16(m, v);
                let a = if store {
                    v
                } else {
                    _mm256_adds_epu16(_mm256_loadu_si256(ap.add(d) as *const __m256i), v)
                };
                _mm256_storeu_si256(ap.add(d) as *mut __m256i, a);
            }
            d += LANES;
        }
        hmin(m)
    }
}

#[inline(always)]
#[allow(clippy::too_many_arguments, unsafe_code)]
pub(super) fn step<const SIMD: bool>(
    cost: &[u8],
    prev: &[u16],
    min_prev: u16,
    p1: u16,
    p2: u16,
    out: &mut [u16],
    acc: &mut [u16],
    store: bool,
    d_n: usize,
) -> u16 {
    #[cfg(target_arch = "x86_64")]
    if SIMD {
        // SAFETY: SIMD is only true inside `run_pass_avx2`, entered after detecting AVX2.
        return unsafe { avx2::step(cost, prev, min_prev, p1, p2, out, acc, store, d_n) };
    }
    scalar::step(cost, prev, min_prev, p1, p2, out, acc, store, d_n)
}

#[inline(always)]
#[allow(unsafe_code)]
pub(super) fn start<const SIMD: bool>(
    cost: &[u8],
    out: &mut [u16],
    acc: &mut [u16],
    store: bool,
    d_n: usize,
) -> u16 {
    #[cfg(target_arch = "x86_64")]
    if SIMD {
        // SAFETY: as in `step`.
        return unsafe { avx2::start(cost, out, acc, store, d_n) };
    }
    scalar::start(cost, out, acc, store, d_n)
}

/// `N` path updates of one pixel, summed into `acc` (stored with `store`, else added): path `k`
/// reads `preds[k]` and writes `outs[k]` as [`scalar::step`] does. A path start is the update
/// from an all-[`BIG`](super::BIG) predecessor with `mins[k] = 0` and `p2s[k] = 0`, which gives
/// `out = C` exactly.
///
/// # Safety
/// Every `preds[k]` must be readable and every `outs[k]` writable for `cost.len() + 2` entries,
/// and no `outs[k]` may overlap another one, a predecessor, `cost` or `acc`.
#[inline(always)]
#[allow(clippy::too_many_arguments, unsafe_code)]
pub(super) unsafe fn fused<const SIMD: bool, const N: usize>(
    cost: &[u8],
    preds: [*const u16; N],
    mins: [u16; N],
    p1: u16,
    p2s: [u16; N],
    outs: [*mut u16; N],
    acc: &mut [u16],
    store: bool,
    d_n: usize,
) -> [u16; N] {
    #[cfg(target_arch = "x86_64")]
    if SIMD {
        // SAFETY: SIMD is only true inside functions compiled for AVX2, entered after detecting
        // it; the pointer contract is the caller's.
        return unsafe { avx2::fused::<N>(cost, preds, mins, p1, p2s, outs, acc, store, d_n) };
    }
    let stride = cost.len() + 2;
    std::array::from_fn(|k| {
        // SAFETY: the caller's contract.
        let (prev, out) = unsafe {
            (
                std::slice::from_raw_parts(preds[k], stride),
                std::slice::from_raw_parts_mut(outs[k], stride),
            )
        };
        scalar::step(cost, prev, mins[k], p1, p2s[k], out, acc, store && k == 0, d_n)
    })
}

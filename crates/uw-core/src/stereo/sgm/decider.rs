//! The decision of each row of an SGM match from its summed path costs `S`: winner-take-all
//! inside each pixel's window, the uniqueness margin as confidence, a sub-pixel parabola and
//! the left-right check, portable and with AVX2 (the same numbers).

use super::{LANES, SgmParams};
use crate::stereo::simd::SimdLevel;

/// Per-row decision state: winner-take-all, uniqueness, sub-pixel and left-right check.
pub(super) struct Decider {
    sum: Vec<u16>,
    /// Best `S` per right pixel `k = x + d_n − 1 − d`, stored at `k + LANES`.
    right_best: Vec<u16>,
    right_d: Vec<u16>,
    d_n: usize,
    /// Run [`Decider::row_avx2`] (the CPU has AVX2 and the caller's level allows it).
    avx2: bool,
}

impl Decider {
    pub(super) fn new(w: usize, d_n: usize, level: SimdLevel) -> Self {
        let avx2 = cfg!(target_arch = "x86_64") && level.allows(SimdLevel::Avx2);
        let dp = d_n.div_ceil(LANES) * LANES;
        Decider {
            sum: vec![0; dp],
            right_best: vec![0; w + d_n + 2 * LANES],
            right_d: vec![0; w + d_n + 2 * LANES],
            d_n,
            avx2,
        }
    }

    /// Decides one row from `S = S_a + S_b` (`S = S_a` where `s_b` is empty): best and second-best (not adjacent) disparity inside
    /// each pixel's window, the uniqueness margin as confidence, a parabola through the best and
    /// its neighbours, and the left-right check. The right view's disparity at `xr` is
    /// `argmin_d S(xr + d, d)`, read from the same sums, so the check costs no second matching.
    #[allow(clippy::too_many_arguments, unsafe_code)]
    pub(super) fn row(
        &mut self,
        s_a: &[u16],
        s_b: &[u16],
        win: &[(i16, i16)],
        dp: usize,
        d_min: i64,
        params: &SgmParams,
        sub: &mut [f32],
        conf: &mut [f32],
    ) {
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: `avx2` is only set where the CPU has AVX2.
            return unsafe {
                if s_b.is_empty() {
                    self.row_avx2::<false>(s_a, s_a, win, dp, d_min, params, sub, conf)
                } else {
                    self.row_avx2::<true>(s_a, s_b, win, dp, d_min, params, sub, conf)
                }
            };
        }
        self.row_impl(s_a, s_b, win, dp, d_min, params, sub, conf)
    }

    /// [`Decider::row`] with AVX2: window masking, sums, minimum, its position, the second
    /// minimum and the right-view update 16 disparities at a time; `S = S_a` without `TWO`.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments, unsafe_code)]
    fn row_avx2<const TWO: bool>(
        &mut self,
        s_a: &[u16],
        s_b: &[u16],
        win: &[(i16, i16)],
        dp: usize,
        d_min: i64,
        params: &SgmParams,
        sub: &mut [f32],
        conf: &mut [f32],
    ) {
        use std::arch::x86_64::*;
        let (w, d_n) = (win.len(), self.d_n);
        assert!(dp.is_multiple_of(LANES) && self.sum.len() == dp && d_n <= dp && dp - d_n < LANES);
        assert!(
            s_a.len() >= w * dp
                && s_b.len() >= w * dp
                && self.right_best.len() >= w + d_n + 2 * LANES
                && self.right_d.len() == self.right_best.len()
        );
        assert!(sub.len() >= w && conf.len() >= w);
        self.right_best.fill(u16::MAX);
        self.right_d.fill(0);
        let idx = _mm256_setr_epi16(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
        let rev_bytes = _mm256_setr_epi8(
            14, 15, 12, 13, 10, 11, 8, 9, 6, 7, 4, 5, 2, 3, 0, 1, 14, 15, 12, 13, 10, 11, 8, 9, 6,
            7, 4, 5, 2, 3, 0, 1,
        );
        let hmin = |v: __m256i| -> u16 {
            let m = _mm_min_epu16(_mm256_castsi256_si128(v), _mm256_extracti128_si256::<1>(v));
            _mm_extract_epi16::<0>(_mm_minpos_epu16(m)) as u16
        };
        let sp = self.sum.as_mut_ptr();
        for x in 0..w {
            sub[x] = f32::INFINITY;
            conf[x] = 0.0;
            let (a, b) = win[x];
            if a > b {
                continue;
            }
            let (a, b) = (a as usize, b as usize);
            let (pa, pb) = (s_a[x * dp..].as_ptr(), s_b[x * dp..].as_ptr());
            let (va, vb) = (_mm256_set1_epi16(a as i16 - 1), _mm256_set1_epi16(b as i16 + 1));
            let mut vmin = _mm256_set1_epi16(-1);
            // Without bounds most windows are the whole range, whose padding lanes are BIG already.
            let full = a == 0 && b + 1 == d_n;
            let (bp, dptr) = (self.right_best.as_mut_ptr(), self.right_d.as_mut_ptr());
            let mut d0 = 0;
            while d0 < dp {
                // SAFETY: d0 + 16 <= dp and the asserts above bound every slice; for the right
                // view, k >= x + 1 and k + 16 <= x + d_n + 2 * LANES <= right_best.len().
                unsafe {
                    let mut v = _mm256_loadu_si256(pa.add(d0) as *const __m256i);
                    if TWO {
                        v = _mm256_adds_epu16(v, _mm256_loadu_si256(pb.add(d0) as *const __m256i));
                    }
                    if !full {
                        // Lanes outside [a, b] become BIG, so nothing below can pick them.
                        let i = _mm256_add_epi16(idx, _mm256_set1_epi16(d0 as i16));
                        let inside =
                            _mm256_and_si256(_mm256_cmpgt_epi16(i, va), _mm256_cmpgt_epi16(vb, i));
                        v = _mm256_or_si256(v, _mm256_andnot_si256(inside, _mm256_set1_epi16(-1)));
                    }
                    _mm256_storeu_si256(sp.add(d0) as *mut __m256i, v);
                    vmin = _mm256_min_epu16(vmin, v);
                    // Right view: lane i of the reversed chunk is d = dp - 1 - (i0 + i), at
                    // k = x + d_n - 1 - d (stored at k + LANES).
                    let r = _mm256_shuffle_epi8(_mm256_permute4x64_epi64::<0x4E>(v), rev_bytes);
                    let i0 = dp - LANES - d0;
                    let k = x + i0 + LANES - (dp - d_n);
                    let old = _mm256_loadu_si256(bp.add(k) as *const __m256i);
                    let new = _mm256_min_epu16(r, old);
                    let better =
                        _mm256_andnot_si256(_mm256_cmpeq_epi16(new, old), _mm256_set1_epi16(-1));
                    let dv = _mm256_sub_epi16(_mm256_set1_epi16((dp - 1 - i0) as i16), idx);
                    let od = _mm256_loadu_si256(dptr.add(k) as *const __m256i);
                    _mm256_storeu_si256(bp.add(k) as *mut __m256i, new);
                    _mm256_storeu_si256(
                        dptr.add(k) as *mut __m256i,
                        _mm256_blendv_epi8(od, dv, better),
                    );
                }
                d0 += LANES;
            }
            let bv = hmin(vmin);
            let mut best = a;
            let mut d0 = 0;
            while d0 < dp {
                // SAFETY: as above.
                let eq = unsafe {
                    _mm256_cmpeq_epi16(
                        _mm256_loadu_si256(sp.add(d0) as *const __m256i),
                        _mm256_set1_epi16(bv as i16),
                    )
                };
                let m = _mm256_movemask_epi8(eq) as u32;
                if m != 0 {
                    best = d0 + (m.trailing_zeros() / 2) as usize;
                    break;
                }
                d0 += LANES;
            }
            let (l, r) = (
                if best > 0 { self.sum[best - 1] } else { u16::MAX },
                self.sum[best + 1..].first().copied().unwrap_or(u16::MAX),
            );
            for d in best.saturating_sub(1)..(best + 2).min(dp) {
                self.sum[d] = u16::MAX;
            }
            let mut vmin = _mm256_set1_epi16(-1);
            let mut d0 = 0;
            while d0 < dp {
                // SAFETY: as above.
                vmin = unsafe {
                    _mm256_min_epu16(vmin, _mm256_loadu_si256(sp.add(d0) as *const __m256i))
                };
                d0 += LANES;
            }
            let second = hmin(vmin);
            let margin =
                if second == u16::MAX { 1.0 } else { (second - bv) as f32 / second.max(1) as f32 };
            if margin < params.uniqueness {
                continue;
            }
            let mut d_sub = best as f32;
            if best > a && best < b {
                let denom = l as f32 - 2.0 * bv as f32 + r as f32;
                if denom > 0.0 {
                    d_sub += 0.5 * (l as f32 - r as f32) / denom;
                }
            }
            sub[x] = d_sub + d_min as f32;
            conf[x] = margin.min(1.0);
        }
        self.lr_check(w, d_min, params, sub, conf);
    }

    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn row_impl(
        &mut self,
        s_a: &[u16],
        s_b: &[u16],
        win: &[(i16, i16)],
        dp: usize,
        d_min: i64,
        params: &SgmParams,
        sub: &mut [f32],
        conf: &mut [f32],
    ) {
        let (w, d_n) = (win.len(), self.d_n);
        // Right pixels seen from this row: xr = gx - d_min - d, indexed by x + (d_n - 1) - d.
        self.right_best.fill(u16::MAX);
        self.right_d.fill(0);
        let min_of = |v: &[u16]| v.iter().fold(u16::MAX, |m, &x| m.min(x));
        for x in 0..w {
            sub[x] = f32::INFINITY;
            conf[x] = 0.0;
            let (a, b) = win[x];
            if a > b {
                continue;
            }
            let (a, b) = (a as usize, b as usize);
            let sum = &mut self.sum[..d_n];
            if s_b.is_empty() {
                sum.copy_from_slice(&s_a[x * dp..][..d_n]);
            } else {
                for ((s, &u), &v) in
                    sum.iter_mut().zip(&s_a[x * dp..][..d_n]).zip(&s_b[x * dp..][..d_n])
                {
                    *s = u.saturating_add(v);
                }
            }
            let sum = &self.sum[..d_n];
            let bv = min_of(&sum[a..=b]);
            let best = a + sum[a..=b].iter().position(|&v| v == bv).expect("min is present");
            let second_lo = if best >= a + 2 { min_of(&sum[a..best - 1]) } else { u16::MAX };
            let second_hi = if best + 2 <= b { min_of(&sum[best + 2..=b]) } else { u16::MAX };
            let second = second_lo.min(second_hi);
            // right_best[k] for k = x + d_n - 1 - d, d = b down to a: a contiguous run, branch-free.
            let k0 = x + d_n - 1 - b + LANES;
            let rb = &mut self.right_best[k0..=k0 + b - a];
            let rd = &mut self.right_d[k0..=k0 + b - a];
            for (j, ((r, rdv), &v)) in
                rb.iter_mut().zip(rd.iter_mut()).zip(sum[a..=b].iter().rev()).enumerate()
            {
                let better = v < *r;
                *r = if better { v } else { *r };
                *rdv = if better { (b - j) as u16 } else { *rdv };
            }
            let margin =
                if second == u16::MAX { 1.0 } else { (second - bv) as f32 / second.max(1) as f32 };
            if margin < params.uniqueness {
                continue;
            }
            let mut d_sub = best as f32;
            if best > a && best < b {
                let (l, r) = (sum[best - 1] as f32, sum[best + 1] as f32);
                let denom = l - 2.0 * bv as f32 + r;
                if denom > 0.0 {
                    d_sub += 0.5 * (l - r) / denom;
                }
            }
            sub[x] = d_sub + d_min as f32;
            conf[x] = margin.min(1.0);
        }
        self.lr_check(w, d_min, params, sub, conf);
    }

    /// Left-right check: a match survives if the right pixel it lands on picks the same disparity.
    fn lr_check(
        &self,
        w: usize,
        d_min: i64,
        params: &SgmParams,
        sub: &mut [f32],
        conf: &mut [f32],
    ) {
        let d_n = self.d_n;
        if params.lr_max_diff < 0.0 {
            return;
        }
        for x in 0..w {
            let d = sub[x];
            if !d.is_finite() {
                continue;
            }
            // The right pixel this match lands on, as an index of `right_best`.
            let k = x as i64 + d_n as i64 - 1 - (d.round() as i64 - d_min);
            let ok = (0..(w + d_n) as i64).contains(&k)
                && self.right_best[k as usize + LANES] != u16::MAX
                && (self.right_d[k as usize + LANES] as f32 + d_min as f32 - d).abs()
                    <= params.lr_max_diff;
            if !ok {
                sub[x] = f32::INFINITY;
                conf[x] = 0.0;
            }
        }
    }
}

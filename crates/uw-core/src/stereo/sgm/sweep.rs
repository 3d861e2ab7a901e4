//! The single downward sweep of the 5- and 3-direction modes ([`SgmParams::five_paths`],
//! [`SgmParams::three_way`]): per row the costs, the paths from the row above and the
//! horizontal ones, and the decision, with no `S` volume; two row halves on two threads, the
//! lower one warmed up above its first row; the sweep compiled for each vector level, and the
//! 3-direction sweep on u8 paths where they fit.

#[cfg(target_arch = "x86_64")]
use super::LANES;
use super::decider::Decider;
use super::path_update::{fused, start, step};
use super::row_costs::cost_row_at;
use super::{BIG, Costs, Pass, SgmParams};
use crate::stereo::census::MAX_COST;
use crate::stereo::simd::SimdLevel;

/// Rows the lower half of a [`SgmParams::five_paths`] or [`SgmParams::three_way`] match
/// aggregates above its first decided row, so that its downward paths arrive there with (nearly)
/// their full history. Those rows only carry the paths from above (the horizontal ones end in
/// their own row and are not needed before the first decided row).
pub const FIVE_PATH_WARMUP: usize = 48;

/// A single downward sweep in two row halves on two threads: 5 directions with `N = 4` paths
/// coming through the left-to-right walk ([`SgmParams::five_paths`]), 3 with `N = 2`
/// ([`SgmParams::three_way`]). `M = N − 1` is the number of paths from the row above.
fn sweep_decide<const N: usize, const M: usize>(
    p: &Pass,
    params: &SgmParams,
    level: SimdLevel,
) -> (Vec<f32>, Vec<f32>) {
    let (w, h) = (p.roi.w, p.roi.h);
    let mut sub = vec![f32::INFINITY; w * h];
    let mut conf = vec![0f32; w * h];
    // The lower half's warm-up rows cost about a third of a decided row with 3 directions (the
    // costs and one path), so its half starts that much lower; with 5 the halves are equal.
    let mid = if h < 4 * FIVE_PATH_WARMUP {
        h
    } else if N == 2 {
        (h + FIVE_PATH_WARMUP / 3) / 2
    } else {
        h / 2
    };
    let (sub_top, sub_bot) = sub.split_at_mut(mid * w);
    let (conf_top, conf_bot) = conf.split_at_mut(mid * w);
    crate::par::join(
        || sweep_dispatch::<N, M>(p, params, level, 0, 0, mid, sub_top, conf_top),
        || {
            if mid < h {
                sweep_dispatch::<N, M>(
                    p,
                    params,
                    level,
                    mid - FIVE_PATH_WARMUP,
                    mid,
                    h,
                    sub_bot,
                    conf_bot,
                );
            }
        },
    );
    (sub, conf)
}

/// The 5-direction single sweep of [`SgmParams::five_paths`].
pub(super) fn five_path_decide(
    p: &Pass,
    params: &SgmParams,
    level: SimdLevel,
) -> (Vec<f32>, Vec<f32>) {
    sweep_decide::<4, 3>(p, params, level)
}

/// The 3-direction single sweep of [`SgmParams::three_way`].
pub(super) fn three_way_decide(
    p: &Pass,
    params: &SgmParams,
    level: SimdLevel,
) -> (Vec<f32>, Vec<f32>) {
    sweep_decide::<2, 1>(p, params, level)
}

#[allow(unsafe_code, clippy::too_many_arguments)]
fn sweep_dispatch<const N: usize, const M: usize>(
    p: &Pass,
    params: &SgmParams,
    level: SimdLevel,
    y_start: usize,
    y_decide: usize,
    y_end: usize,
    sub: &mut [f32],
    conf: &mut [f32],
) {
    #[cfg(target_arch = "x86_64")]
    if N == 2 && level.allows(SimdLevel::Avx2) && fits_u8(p) {
        // SAFETY: the CPU supports the features `sweep3_u8` is compiled for.
        return unsafe { sweep3_u8(p, params, y_start, y_decide, y_end, sub, conf) };
    }
    #[cfg(target_arch = "x86_64")]
    if level.allows(SimdLevel::Avx512) {
        // SAFETY: the CPU supports the features `sweep_avx512` is compiled for.
        return unsafe { sweep_avx512::<N, M>(p, params, y_start, y_decide, y_end, sub, conf) };
    }
    #[cfg(target_arch = "x86_64")]
    if level.allows(SimdLevel::Avx2) {
        // SAFETY: the CPU supports the features `sweep_avx2` is compiled for.
        return unsafe { sweep_avx2::<N, M>(p, params, y_start, y_decide, y_end, sub, conf) };
    }
    sweep::<false, N, M>(p, params, level, y_start, y_decide, y_end, sub, conf)
}

/// Whether the paths of a pass fit in u8 lanes ([`sweep3_u8`]): census costs (at most
/// [`MAX_COST`]) and `MAX_COST + P2 <= 254`, so every path value (at most the largest cost plus
/// `P2`) stays below the padding value 255.
fn fits_u8(p: &Pass) -> bool {
    matches!(p.costs, Costs::Census { .. }) && MAX_COST as u16 + p.p2_table[0] <= 254
}

/// [`sweep`] for 3 directions with AVX2 and u8 path costs (32 disparities per instruction)
/// where [`fits_u8`]: the same numbers as the u16 paths, since no u8 value saturates (path
/// values stay at most `MAX_COST + P2 <= 254`, the minima at most `MAX_COST`, padding 255 loses
/// every minimum as `BIG` does), and the sums (u16, at most 3 · 254) are those of the u16 paths,
/// padding lanes set to `BIG`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,popcnt")]
#[allow(clippy::too_many_arguments, unsafe_code)]
fn sweep3_u8(
    p: &Pass,
    params: &SgmParams,
    y_start: usize,
    y_decide: usize,
    y_end: usize,
    sub: &mut [f32],
    conf: &mut [f32],
) {
    use std::arch::x86_64::*;
    let (w, dp, d_n) = (p.roi.w, p.dp, p.d_n);
    let Costs::Census { cl, cr } = p.costs else { unreachable!("fits_u8 checks census costs") };
    assert!(fits_u8(p) && dp.is_multiple_of(LANES) && d_n <= dp && dp - d_n < LANES && d_n > 0);
    assert!(
        sub.len() >= (y_end - y_decide.min(y_end)) * w
            && conf.len() == sub.len()
            && p.img.len() >= p.roi.h * w
            && y_end <= p.roi.h
    );
    // u8 vectors of 32: the costs and paths are padded to dq, the sums keep dp.
    let dq = dp.div_ceil(32) * 32;
    let stride = dq + 2;
    let mut prev = vec![u8::MAX; w * stride];
    let mut cur = vec![u8::MAX; w * stride];
    let mut prev_min = vec![0u8; w];
    let mut cur_min = vec![0u8; w];
    let mut h_prev = vec![u8::MAX; stride];
    let mut h_cur = vec![u8::MAX; stride];
    let big = vec![u8::MAX; stride];
    let mut cost = vec![0u8; w * dq];
    let mut srow = vec![0u16; w * dp];
    let mut planes = Vec::new();
    let mut dec = Decider::new(w, d_n, SimdLevel::Avx2);
    let p2_of = |a: u8, b: u8| p.p2_table[a.abs_diff(b) as usize] as u8;
    let vp1 = _mm256_set1_epi8(p.p1 as i8);
    let idx8 = _mm256_setr_epi8(
        0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24,
        25, 26, 27, 28, 29, 30, 31,
    );
    // Lanes of the last u8 vector at or beyond d_n, and of the last u16 sum vector.
    let pad8 = _mm256_cmpgt_epi8(idx8, _mm256_set1_epi8((d_n + 32 - dq) as i8 - 1));
    let idx16 = _mm256_setr_epi16(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
    let pad16 = _mm256_cmpgt_epi16(idx16, _mm256_set1_epi16((d_n + LANES - dp) as i16 - 1));
    let hmin8 = |v: __m256i| -> u8 {
        let m = _mm_min_epu8(_mm256_castsi256_si128(v), _mm256_extracti128_si256::<1>(v));
        let m = _mm_min_epu8(m, _mm_srli_epi16::<8>(m));
        _mm_extract_epi16::<0>(_mm_minpos_epu16(_mm_and_si128(m, _mm_set1_epi16(0xff)))) as u8
    };
    // One path update of 32 lanes: min(prev[d], prev[d ± 1] + P1, min_prev + P2) − min_prev + C.
    let update = |pp: *const u8,
                  d: usize,
                  c: __m256i,
                  vmin: __m256i,
                  vjump: __m256i,
                  last: bool|
     -> __m256i {
        // SAFETY: the callers' pointers hold `stride` = dq + 2 entries and d + 32 <= dq.
        unsafe {
            let lo = _mm256_loadu_si256(pp.add(d) as *const __m256i);
            let mid = _mm256_loadu_si256(pp.add(d + 1) as *const __m256i);
            let hi = _mm256_loadu_si256(pp.add(d + 2) as *const __m256i);
            let t = _mm256_adds_epu8(_mm256_min_epu8(lo, hi), vp1);
            let v = _mm256_min_epu8(_mm256_min_epu8(mid, t), vjump);
            let v = _mm256_add_epi8(_mm256_sub_epi8(v, vmin), c);
            if last { _mm256_or_si256(v, pad8) } else { v }
        }
    };
    let widen = |v: __m256i| {
        (
            _mm256_cvtepu8_epi16(_mm256_castsi256_si128(v)),
            _mm256_cvtepu8_epi16(_mm256_extracti128_si256::<1>(v)),
        )
    };
    for y in y_start..y_end {
        let row = (p.roi.y0 + y) * p.img_w;
        super::row_costs::avx2::census_row(
            &cl[row..][..p.img_w],
            &cr[row..][..p.img_w],
            p.roi.x0,
            p.d_min as usize,
            &p.win[y * w..][..w],
            dq,
            &mut planes,
            &mut cost,
        );
        let decide = y >= y_decide;
        let mut h_min = 0u8;
        for x in 0..w {
            let here = p.img[y * w + x];
            let (tp, tmin, tp2) = if y > y_start {
                (
                    prev[x * stride..][..stride].as_ptr(),
                    prev_min[x],
                    p2_of(here, p.img[(y - 1) * w + x]),
                )
            } else {
                (big.as_ptr(), 0, 0)
            };
            let (hp, hmin_prev, hp2) = if x > 0 {
                (h_prev.as_ptr(), h_min, p2_of(here, p.img[y * w + x - 1]))
            } else {
                (big.as_ptr(), 0, 0)
            };
            let (tmin_v, tjump) =
                (_mm256_set1_epi8(tmin as i8), _mm256_set1_epi8(tmin.wrapping_add(tp2) as i8));
            let (hmin_v, hjump) = (
                _mm256_set1_epi8(hmin_prev as i8),
                _mm256_set1_epi8(hmin_prev.wrapping_add(hp2) as i8),
            );
            let (cp, op, hop, sp) = (
                cost[x * dq..][..dq].as_ptr(),
                cur[x * stride..][..stride].as_mut_ptr(),
                h_cur.as_mut_ptr(),
                srow[x * dp..][..dp].as_mut_ptr(),
            );
            let (mut mt, mut mh) = (_mm256_set1_epi8(-1), _mm256_set1_epi8(-1));
            let mut d = 0;
            while d < dq {
                let last = d + 32 == dq;
                // SAFETY: d + 32 <= dq: the cost row of x has dq entries, `cur`/`h_cur` stride;
                // the sums have dp entries, the upper half is stored only where d + 32 <= dp.
                unsafe {
                    let c = _mm256_loadu_si256(cp.add(d) as *const __m256i);
                    let vt = update(tp, d, c, tmin_v, tjump, last);
                    _mm256_storeu_si256(op.add(d + 1) as *mut __m256i, vt);
                    mt = _mm256_min_epu8(mt, vt);
                    if decide {
                        let vh = update(hp, d, c, hmin_v, hjump, last);
                        _mm256_storeu_si256(hop.add(d + 1) as *mut __m256i, vh);
                        mh = _mm256_min_epu8(mh, vh);
                        let ((t0, t1), (h0, h1)) = (widen(vt), widen(vh));
                        _mm256_storeu_si256(sp.add(d) as *mut __m256i, _mm256_add_epi16(t0, h0));
                        if d + 32 <= dp {
                            _mm256_storeu_si256(
                                sp.add(d + 16) as *mut __m256i,
                                _mm256_add_epi16(t1, h1),
                            );
                        }
                    }
                }
                d += 32;
            }
            cur_min[x] = hmin8(mt);
            if decide {
                h_min = hmin8(mh);
                std::mem::swap(&mut h_prev, &mut h_cur);
            }
        }
        if decide {
            for x in (0..w).rev() {
                let (hp, hmin_prev, hp2) = if x + 1 < w {
                    (h_prev.as_ptr(), h_min, p2_of(p.img[y * w + x], p.img[y * w + x + 1]))
                } else {
                    (big.as_ptr(), 0, 0)
                };
                let (hmin_v, hjump) = (
                    _mm256_set1_epi8(hmin_prev as i8),
                    _mm256_set1_epi8(hmin_prev.wrapping_add(hp2) as i8),
                );
                let (cp, hop, sp) = (
                    cost[x * dq..][..dq].as_ptr(),
                    h_cur.as_mut_ptr(),
                    srow[x * dp..][..dp].as_mut_ptr(),
                );
                let mut mh = _mm256_set1_epi8(-1);
                let mut d = 0;
                while d < dq {
                    let last = d + 32 == dq;
                    // SAFETY: as above.
                    unsafe {
                        let c = _mm256_loadu_si256(cp.add(d) as *const __m256i);
                        let vh = update(hp, d, c, hmin_v, hjump, last);
                        _mm256_storeu_si256(hop.add(d + 1) as *mut __m256i, vh);
                        mh = _mm256_min_epu8(mh, vh);
                        let (h0, h1) = widen(vh);
                        let s0 =
                            _mm256_add_epi16(_mm256_loadu_si256(sp.add(d) as *const __m256i), h0);
                        if d + 32 <= dp {
                            let s1 = _mm256_add_epi16(
                                _mm256_loadu_si256(sp.add(d + 16) as *const __m256i),
                                h1,
                            );
                            _mm256_storeu_si256(sp.add(d) as *mut __m256i, s0);
                            _mm256_storeu_si256(
                                sp.add(d + 16) as *mut __m256i,
                                if d + 32 == dp { _mm256_or_si256(s1, pad16) } else { s1 },
                            );
                        } else {
                            _mm256_storeu_si256(
                                sp.add(d) as *mut __m256i,
                                _mm256_or_si256(s0, pad16),
                            );
                        }
                    }
                    d += 32;
                }
                h_min = hmin8(mh);
                std::mem::swap(&mut h_prev, &mut h_cur);
            }
            let o = (y - y_decide) * w;
            dec.row(
                &srow,
                &[],
                &p.win[y * w..][..w],
                dp,
                p.d_min,
                params,
                &mut sub[o..o + w],
                &mut conf[o..o + w],
            );
        }
        std::mem::swap(&mut prev, &mut cur);
        std::mem::swap(&mut prev_min, &mut cur_min);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,popcnt,avx512f,avx512vl,avx512bw,avx512vpopcntdq")]
fn sweep_avx512<const N: usize, const M: usize>(
    p: &Pass,
    params: &SgmParams,
    y_start: usize,
    y_decide: usize,
    y_end: usize,
    sub: &mut [f32],
    conf: &mut [f32],
) {
    sweep::<true, N, M>(p, params, SimdLevel::Avx512, y_start, y_decide, y_end, sub, conf)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,popcnt")]
fn sweep_avx2<const N: usize, const M: usize>(
    p: &Pass,
    params: &SgmParams,
    y_start: usize,
    y_decide: usize,
    y_end: usize,
    sub: &mut [f32],
    conf: &mut [f32],
) {
    sweep::<true, N, M>(p, params, SimdLevel::Avx2, y_start, y_decide, y_end, sub, conf)
}

/// Rows `y_start..y_end` in one downward sweep: per row the costs, then left-to-right with the
/// `M = N − 1` paths from above (vertical, then the diagonals from the upper left and upper
/// right), then right-to-left; rows from `y_decide` on are decided into `sub`/`conf` (indexed
/// from `y_decide`). Rows before `y_decide` only update the paths from above.
#[inline(always)]
#[allow(clippy::too_many_arguments, unsafe_code)]
fn sweep<const SIMD: bool, const N: usize, const M: usize>(
    p: &Pass,
    params: &SgmParams,
    level: SimdLevel,
    y_start: usize,
    y_decide: usize,
    y_end: usize,
    sub: &mut [f32],
    conf: &mut [f32],
) {
    assert!(M + 1 == N && M <= 3);
    let (w, dp, d_n, p1) = (p.roi.w, p.dp, p.d_n, p.p1);
    let stride = dp + 2;
    const DX: [isize; 3] = [0, 1, -1];
    let mut prev = vec![BIG; M * w * stride];
    let mut cur = vec![BIG; M * w * stride];
    let mut prev_min = vec![0u16; M * w];
    let mut cur_min = vec![0u16; M * w];
    let mut h_prev = vec![BIG; stride];
    let mut h_cur = vec![BIG; stride];
    let mut cost = vec![0u8; w * dp];
    let mut srow = vec![0u16; w * dp];
    let big = vec![BIG; stride];
    let mut dec = Decider::new(w, d_n, level);
    let mut planes = Vec::new();
    let p2_of = |a: u8, b: u8| p.p2_table[a.abs_diff(b) as usize];
    for y in y_start..y_end {
        cost_row_at::<SIMD>(p, y, &mut cost, &mut planes);
        let decide = y >= y_decide;
        let mut h_min = 0u16;
        for x in 0..w {
            let c = &cost[x * dp..][..dp];
            let acc = &mut srow[x * dp..][..dp];
            let here = p.img[y * w + x];
            let mut preds = [big.as_ptr(); M];
            let mut mins = [0u16; M];
            let mut p2s = [0u16; M];
            let mut outs = [h_cur.as_mut_ptr(); M];
            for k in 0..M {
                let px = x as isize - DX[k];
                outs[k] = cur[(k * w + x) * stride..][..stride].as_mut_ptr();
                if y > y_start && px >= 0 && px < w as isize {
                    let px = px as usize;
                    preds[k] = prev[(k * w + px) * stride..][..stride].as_ptr();
                    mins[k] = prev_min[k * w + px];
                    p2s[k] = p2_of(here, p.img[(y - 1) * w + px]);
                }
            }
            let ms: [u16; M] = if decide {
                let (mut hp, mut hm, mut hp2) = (big.as_ptr(), 0u16, 0u16);
                if x > 0 {
                    (hp, hm, hp2) = (h_prev.as_ptr(), h_min, p2_of(here, p.img[y * w + x - 1]));
                }
                let preds_n: [*const u16; N] =
                    std::array::from_fn(|k| if k == 0 { hp } else { preds[k - 1] });
                let mins_n: [u16; N] =
                    std::array::from_fn(|k| if k == 0 { hm } else { mins[k - 1] });
                let p2s_n: [u16; N] =
                    std::array::from_fn(|k| if k == 0 { hp2 } else { p2s[k - 1] });
                let outs_n: [*mut u16; N] =
                    std::array::from_fn(|k| if k == 0 { h_cur.as_mut_ptr() } else { outs[k - 1] });
                // SAFETY: as in `run_pass_n`: checked slices of `stride` entries, disjoint outputs.
                let ms = unsafe {
                    fused::<SIMD, N>(c, preds_n, mins_n, p1, p2s_n, outs_n, acc, true, d_n)
                };
                h_min = ms[0];
                std::mem::swap(&mut h_prev, &mut h_cur);
                std::array::from_fn(|k| ms[k + 1])
            } else {
                // SAFETY: as above; the sums are not used before the first decided row.
                unsafe { fused::<SIMD, M>(c, preds, mins, p1, p2s, outs, acc, true, d_n) }
            };
            for k in 0..M {
                cur_min[k * w + x] = ms[k];
            }
        }
        if decide {
            for x in (0..w).rev() {
                let c = &cost[x * dp..][..dp];
                let acc = &mut srow[x * dp..][..dp];
                h_min = if x == w - 1 {
                    start::<SIMD>(c, &mut h_cur, acc, false, d_n)
                } else {
                    step::<SIMD>(
                        c,
                        &h_prev,
                        h_min,
                        p1,
                        p2_of(p.img[y * w + x], p.img[y * w + x + 1]),
                        &mut h_cur,
                        acc,
                        false,
                        d_n,
                    )
                };
                std::mem::swap(&mut h_prev, &mut h_cur);
            }
            let o = (y - y_decide) * w;
            dec.row(
                &srow,
                &[],
                &p.win[y * w..][..w],
                dp,
                p.d_min,
                params,
                &mut sub[o..o + w],
                &mut conf[o..o + w],
            );
        }
        std::mem::swap(&mut prev, &mut cur);
        std::mem::swap(&mut prev_min, &mut cur_min);
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::{pair, same_bits};
    use super::super::{Roi, sgm, windows};
    use super::*;
    use crate::stereo::census::census_transform_at;
    use crate::stereo::metrics::disparity_metrics;
    use image::{GrayImage, Luma};

    #[test]
    fn five_path_sweep_is_accurate_and_its_split_matches_one_sweep() {
        // Properties: on the two-plane pair the 5-direction sweep meets the same bounds as the
        // 8-path test (bad-1 < 0.5 %, density > 97 %); the two-thread split with warm-up rows gives
        // the disparity of one sweep over the whole image (within 0.01 px) on > 99 % of pixels;
        // every vector level the CPU has agrees with the portable code bit for bit.
        check_sweep(false, 0.5, 97.0);
    }

    #[test]
    fn three_way_sweep_is_accurate_and_its_split_matches_one_sweep() {
        // Properties: as the 5-direction sweep's, with bounds from what the 3 directions measure
        // on the two-plane pair (bad-1 0.08 %, density 99.7 %; the split equals one sweep on
        // 100 % of pixels): bad-1 < 0.3 %, density > 99 %. The AVX2 level runs the u8 paths, so
        // the bit-for-bit check also holds them to the portable u16 paths.
        check_sweep(true, 0.3, 99.0);
    }

    /// The checks of the single-sweep tests: 3 directions (`three`) or 5.
    fn check_sweep(three: bool, max_bad_1: f64, min_density: f64) {
        let (l, r, truth) = pair(160, 240, 24, 10);
        let params = SgmParams {
            num_disparities: 40,
            five_paths: !three,
            three_way: three,
            ..Default::default()
        };
        let out = sgm(&l, &r, &params, None).unwrap();
        let fg = |x: u32, y: u32| {
            (160 / 3..2 * 160 / 3).contains(&x) && (240 / 4..3 * 240 / 4).contains(&y)
        };
        let eval_mask = GrayImage::from_fn(160, 240, |x, y| {
            let occluded = !fg(x, y) && x >= 10 && fg(x - 10 + 24, y);
            Luma([if x >= 40 && !occluded { 255 } else { 0 }])
        });
        let m = disparity_metrics(&out.disparity, &truth, Some(&eval_mask)).unwrap();
        assert!(
            m.bad_1_percent < max_bad_1 && m.density_percent > min_density,
            "three {three}: {m:?}"
        );
        let (cl, cr) = (
            census_transform_at(&l, SimdLevel::Portable),
            census_transform_at(&r, SimdLevel::Portable),
        );
        let roi = Roi { x0: 0, y0: 0, w: 160, h: 240 };
        let p2_table: [u16; 256] =
            std::array::from_fn(|g| ((100.0 * 12.0 / (12.0 + g as f32)) as u16).max(8));
        let win = windows(roi, 0, 40, None);
        let pass = Pass {
            costs: Costs::Census { cl: &cl, cr: &cr },
            img_w: 160,
            roi,
            d_min: 0,
            d_n: 40,
            dp: 48,
            img: l.as_raw(),
            win: &win,
            p1: 7,
            p2_table,
            eight: true,
        };
        let decide = |level| {
            if three {
                three_way_decide(&pass, &params, level)
            } else {
                five_path_decide(&pass, &params, level)
            }
        };
        let split = decide(SimdLevel::default());
        let mut one = (vec![f32::INFINITY; 160 * 240], vec![0f32; 160 * 240]);
        if three {
            sweep_dispatch::<2, 1>(
                &pass,
                &params,
                SimdLevel::default(),
                0,
                0,
                240,
                &mut one.0,
                &mut one.1,
            );
        } else {
            sweep_dispatch::<4, 3>(
                &pass,
                &params,
                SimdLevel::default(),
                0,
                0,
                240,
                &mut one.0,
                &mut one.1,
            );
        }
        let same =
            split.0.iter().zip(&one.0).filter(|(a, b)| a == b || (**a - **b).abs() < 0.01).count();
        assert!(same as f64 > 0.99 * (160.0 * 240.0), "three {three}: {same}");
        let portable = decide(SimdLevel::Portable);
        for level in crate::stereo::simd::levels_to_test(if three {
            "sgm three-way"
        } else {
            "sgm five paths"
        }) {
            let fast = decide(level);
            assert!(
                same_bits(&fast.0, &portable.0) && same_bits(&fast.1, &portable.1),
                "three {three}: {level:?}"
            );
        }
    }
}

//! Bilinear image remapping with a constant zero border, as OpenCV's `remap` with
//! `INTER_LINEAR` and `BORDER_CONSTANT` (value 0), for 8/16-bit and `f32` images of any channel
//! count (grey, RGB, ...).
//!
//! # Model
//!
//! Output pixel `(x, y)` samples the source at `(u, v) = (map_x, map_y)` of that pixel. With
//! `u0 = ⌊u⌋`, `a = u − u0` (and `v0`, `b` likewise)
//!
//! ```text
//! out = (1−a)(1−b)·I(u0, v0) + a(1−b)·I(u0+1, v0) + (1−a)b·I(u0, v0+1) + ab·I(u0+1, v0+1)
//! ```
//!
//! where a tap outside the source reads 0. Positions are quantised to 1/256 pixel (OpenCV uses
//! 1/32) and integer results rounded to nearest, so an 8-bit result is within 0.5 grey level plus
//! `|∇I|/512` of the exact bilinear value.
//!
//! # Layout and speed
//!
//! Each output pixel is first reduced to a *tap*: the offset of its top-left source pixel when
//! all four taps are inside (or a marker for the border and outside cases) and its two 8-bit
//! fractions, 6 bytes in all. [`RemapTable`] holds the taps of a whole map, computed once per rig
//! and size (rectification); [`remap`] computes them one row at a time from float maps. The
//! blend of inside pixels is branch-free integer arithmetic: with AVX2, 8-bit images blend 8
//! pixels per step (masked gathers of each pixel's tap pairs, 4 bytes for grey and 2 channels, 8
//! for 3-4; two `madd` for the horizontal and vertical blends); without it 8-bit grey stages its
//! taps in short blocks and 2 to 4 channels blend one pixel per SSE4.1 register; other types
//! blend per channel. Float maps are turned into taps 8 at a time with AVX2.
//! Every path computes the same integers, so results are bit-identical across paths and CPUs.
//! Both entry points split the output rows into bands of 16 rows on the shared pool
//! ([`crate::par`]).

use crate::error::{Error, Result};
pub use crate::rectify::RemapMaps;
use image::{ImageBuffer, Pixel};

/// Fractional bits of the quantised source position.
const FRAC_BITS: u32 = 8;
const ONE: u32 = 1 << FRAC_BITS;

/// Tap marker: not all four taps inside. The low 31 bits hold `(y0 + 1)·(sw + 1) + (x0 + 1)`.
const BORDER: u32 = 1 << 31;
/// Tap marker: all four taps outside (the output is 0).
const OUTSIDE: u32 = u32::MAX;

/// A channel type that can be bilinearly interpolated with fixed-point weights.
pub trait RemapSample: Copy + Send + Sync + 'static {
    /// The border value (0).
    const ZERO: Self;
    /// Bilinear blend of `p00` (top left), `p01` (top right), `p10`, `p11` with weights
    /// `wx / 256` and `wy / 256` towards the right and bottom taps.
    fn blend(p00: Self, p01: Self, p10: Self, p11: Self, wx: u32, wy: u32) -> Self;

    /// Remaps one output row of `C` channels from its taps (see the module docs); `vector: false`
    /// forces the portable per-channel path (the parity tests compare the two).
    #[doc(hidden)]
    fn remap_row<const C: usize>(row: Row<'_, Self>, vector: bool) {
        let _ = vector;
        portable_row::<Self, C>(row);
    }
}

impl RemapSample for u8 {
    const ZERO: Self = 0;
    #[inline(always)]
    fn blend(p00: u8, p01: u8, p10: u8, p11: u8, wx: u32, wy: u32) -> u8 {
        let top = p00 as u32 * (ONE - wx) + p01 as u32 * wx;
        let bot = p10 as u32 * (ONE - wx) + p11 as u32 * wx;
        ((top * (ONE - wy) + bot * wy + (1 << (2 * FRAC_BITS - 1))) >> (2 * FRAC_BITS)) as u8
    }

    #[allow(unsafe_code)]
    fn remap_row<const C: usize>(row: Row<'_, u8>, vector: bool) {
        #[cfg(target_arch = "x86_64")]
        if vector {
            if C == 1 && std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU has AVX2 (checked above).
                unsafe { x86::grey_row_avx2(row) };
                return;
            }
            if (2..=4).contains(&C) && std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU has AVX2 (checked above); C is 2 to 4.
                unsafe { x86::pixel_row_avx2::<C>(row) };
                return;
            }
            if (2..=4).contains(&C) && std::arch::is_x86_feature_detected!("sse4.1") {
                // SAFETY: the CPU has SSE4.1 (checked above); C is 2 to 4.
                unsafe { x86::pixel_row_sse41::<C>(row) };
                return;
            }
        }
        if C == 1 && vector {
            grey_row(row);
        } else {
            portable_row::<u8, C>(row);
        }
    }
}

impl RemapSample for u16 {
    const ZERO: Self = 0;
    #[inline(always)]
    fn blend(p00: u16, p01: u16, p10: u16, p11: u16, wx: u32, wy: u32) -> u16 {
        // 65535·256·256 + 2¹⁵ < 2³², so u32 cannot overflow.
        let top = p00 as u32 * (ONE - wx) + p01 as u32 * wx;
        let bot = p10 as u32 * (ONE - wx) + p11 as u32 * wx;
        ((top * (ONE - wy) + bot * wy + (1 << (2 * FRAC_BITS - 1))) >> (2 * FRAC_BITS)) as u16
    }
}

impl RemapSample for f32 {
    const ZERO: Self = 0.0;
    #[inline(always)]
    fn blend(p00: f32, p01: f32, p10: f32, p11: f32, wx: u32, wy: u32) -> f32 {
        let (a, b) = (wx as f32 / ONE as f32, wy as f32 / ONE as f32);
        let top = p00 + (p01 - p00) * a;
        let bot = p10 + (p11 - p10) * a;
        top + (bot - top) * b
    }
}

/// One output row to remap: the source (`sw × sh` pixels, interleaved channels), the row's taps
/// and fractions (`wx | wy << 8`), and where the result goes (`taps.len()` pixels).
#[doc(hidden)]
#[derive(Debug)]
pub struct Row<'a, T> {
    src: &'a [T],
    sw: usize,
    sh: usize,
    taps: &'a [u32],
    fracs: &'a [u16],
    dst: &'a mut [T],
}

/// Quantises a source coordinate to 1/256 px, rounding to nearest. Clamping to `[-2, lim]`
/// first keeps the value positive after the bias (so truncation is floor, without `f32::round`,
/// a libm call on baseline x86-64) and sends NaN to -2, where every tap is outside. The loop over
/// a row of these vectorises.
#[inline(always)]
fn quantize(x: f32, lim: f32) -> i32 {
    const BIAS: f32 = 2.0 * ONE as f32 + 0.5;
    (x.max(-2.0).min(lim) * ONE as f32 + BIAS) as i32 - 2 * ONE as i32
}

/// The tap and fractions of the quantised source position `(xs, ys)` (1/256 px) in a
/// `sw × sh` source; [`check_src_size`] has made sure that the border code fits in 31 bits (so
/// the wrapping arithmetic below never wraps where its result is used). Branch-free, so that the
/// loop over a row vectorises.
#[inline(always)]
fn tap(xs: i32, ys: i32, sw: u32, sh: u32) -> (u32, u16) {
    let (x0, y0) = (xs >> FRAC_BITS, ys >> FRAC_BITS);
    let frac = ((xs & (ONE as i32 - 1)) | ((ys & (ONE as i32 - 1)) << 8)) as u16;
    // Negative values wrap to huge unsigned ones, so one comparison per axis tests both ends:
    // inside is 0 <= x0 < sw - 1, a border tap -1 <= x0 < sw.
    let inside = ((x0 as u32) < sw.saturating_sub(1)) & ((y0 as u32) < sh.saturating_sub(1));
    let border = ((x0.wrapping_add(1) as u32) <= sw) & ((y0.wrapping_add(1) as u32) <= sh);
    let ofs = (y0 as u32).wrapping_mul(sw).wrapping_add(x0 as u32);
    let code = BORDER
        | (y0.wrapping_add(1) as u32).wrapping_mul(sw + 1).wrapping_add(x0.wrapping_add(1) as u32);
    let t = if inside {
        ofs
    } else if border {
        code
    } else {
        OUTSIDE
    };
    (t, frac)
}

/// The taps and fractions of a row of float map values.
#[inline(always)]
fn taps_of_row_body(
    mx: &[f32],
    my: &[f32],
    sw: usize,
    sh: usize,
    taps: &mut [u32],
    fracs: &mut [u16],
) {
    let (lx, ly) = (sw as f32 + 1.0, sh as f32 + 1.0);
    let (sw, sh) = (sw as u32, sh as u32);
    for (((&x, &y), t), f) in mx.iter().zip(my).zip(taps.iter_mut()).zip(fracs.iter_mut()) {
        (*t, *f) = tap(quantize(x, lx), quantize(y, ly), sw, sh);
    }
}

/// The taps and fractions of a row of float map values, with the widest vectors the CPU has
/// (the same integers on every path).
#[allow(unsafe_code)]
fn taps_of_row(mx: &[f32], my: &[f32], sw: usize, sh: usize, taps: &mut [u32], fracs: &mut [u16]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked above).
        unsafe { x86::taps_of_row_avx2(mx, my, sw, sh, taps, fracs) };
        return;
    }
    taps_of_row_body(mx, my, sw, sh, taps, fracs);
}

/// Sources whose border codes would not fit in 31 bits are refused (2³¹ pixels, e.g. 46000²).
fn check_src_size(sw: u32, sh: u32) -> Result<()> {
    if (sw as u64 + 1) * (sh as u64 + 1) >= (BORDER - 1) as u64 {
        return Err(Error::invalid(
            "src size",
            format!(
                "{sw}x{sh} is too large to remap (at most about 2³¹ pixels); split the image into tiles"
            ),
        ));
    }
    Ok(())
}

/// The blend of a pixel whose taps are not all inside (a [`BORDER`] or [`OUTSIDE`] tap); taps
/// outside the source read 0.
#[inline(never)]
fn border_pixel<T: RemapSample>(
    src: &[T],
    sw: usize,
    sh: usize,
    c_count: usize,
    t: u32,
    frac: u16,
    px: &mut [T],
) {
    if t == OUTSIDE {
        px.fill(T::ZERO);
        return;
    }
    let code = (t & !BORDER) as usize;
    let (x0, y0) = ((code % (sw + 1)) as i64 - 1, (code / (sw + 1)) as i64 - 1);
    let (wx, wy) = ((frac & 0xff) as u32, (frac >> 8) as u32);
    let at = |x: i64, y: i64, c: usize| {
        if x >= 0 && y >= 0 && (x as usize) < sw && (y as usize) < sh {
            src[(y as usize * sw + x as usize) * c_count + c]
        } else {
            T::ZERO
        }
    };
    for (c, out) in px.iter_mut().enumerate() {
        *out = T::blend(
            at(x0, y0, c),
            at(x0 + 1, y0, c),
            at(x0, y0 + 1, c),
            at(x0 + 1, y0 + 1, c),
            wx,
            wy,
        );
    }
}

/// The per-channel blend of a row, for every type and channel count.
fn portable_row<T: RemapSample, const C: usize>(row: Row<'_, T>) {
    let Row { src, sw, sh, taps, fracs, dst } = row;
    let stride = sw * C;
    for ((px, &t), &f) in dst.chunks_exact_mut(C).zip(taps).zip(fracs) {
        if t & BORDER != 0 {
            border_pixel(src, sw, sh, C, t, f, px);
            continue;
        }
        let o = t as usize * C;
        let (r0, r1) = (&src[o..o + 2 * C], &src[o + stride..o + stride + 2 * C]);
        let (wx, wy) = ((f & 0xff) as u32, (f >> 8) as u32);
        for c in 0..C {
            px[c] = T::blend(r0[c], r0[C + c], r1[c], r1[C + c], wx, wy);
        }
    }
}

/// 8-bit grey in blocks: gather each pixel's two tap pairs into short arrays (zeros for the
/// border and outside), blend the block with one vectorisable loop, then redo the border pixels.
#[inline(always)]
fn grey_row(row: Row<'_, u8>) {
    const BLOCK: usize = 64;
    let Row { src, sw, sh, taps, fracs, dst } = row;
    let (mut top, mut bot) = ([0u16; BLOCK], [0u16; BLOCK]);
    for ((d, t), f) in dst.chunks_mut(BLOCK).zip(taps.chunks(BLOCK)).zip(fracs.chunks(BLOCK)) {
        let n = d.len();
        let mut border = false;
        for ((&t, a), b) in t.iter().zip(&mut top[..n]).zip(&mut bot[..n]) {
            if t & BORDER == 0 {
                let o = t as usize;
                let (r0, r1) = (&src[o..o + 2], &src[o + sw..o + sw + 2]);
                *a = u16::from_le_bytes([r0[0], r0[1]]);
                *b = u16::from_le_bytes([r1[0], r1[1]]);
            } else {
                (*a, *b) = (0, 0);
                border |= t != OUTSIDE;
            }
        }
        for (((o, &f), &a), &b) in d.iter_mut().zip(f).zip(&top[..n]).zip(&bot[..n]) {
            let (wx, wy) = ((f & 0xff) as u32, (f >> 8) as u32);
            let (a, b) = (a as u32, b as u32);
            let hi = (a & 0xff) * (ONE - wx) + (a >> 8) * wx;
            let lo = (b & 0xff) * (ONE - wx) + (b >> 8) * wx;
            *o =
                ((hi * (ONE - wy) + lo * wy + (1 << (2 * FRAC_BITS - 1))) >> (2 * FRAC_BITS)) as u8;
        }
        if border {
            for ((o, &t), &f) in d.iter_mut().zip(t).zip(f) {
                if t & BORDER != 0 {
                    border_pixel(src, sw, sh, 1, t, f, std::slice::from_mut(o));
                }
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod x86 {
    use super::{BORDER, FRAC_BITS, ONE, OUTSIDE, Row, border_pixel, quantize, tap};
    use std::arch::x86_64::*;

    /// [`super::taps_of_row`] 8 pixels per step: the same clamp, scale, bias and truncation as
    /// [`quantize`] (`max` sends NaN to −2 as `f32::max` does; no FMA, so the same roundings) and
    /// the same comparisons and wrapping products as [`tap`] (signed compares suffice: after the
    /// clamp −3 <= x0 <= sw + 1 and sizes are below 2³¹), so the same integers.
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn taps_of_row_avx2(
        mx: &[f32],
        my: &[f32],
        sw: usize,
        sh: usize,
        taps: &mut [u32],
        fracs: &mut [u16],
    ) {
        let n = mx.len().min(my.len()).min(taps.len()).min(fracs.len());
        let (lx, ly) = (sw as f32 + 1.0, sh as f32 + 1.0);
        let (lo, limx, limy) = (_mm256_set1_ps(-2.0), _mm256_set1_ps(lx), _mm256_set1_ps(ly));
        let (scale, bias) = (_mm256_set1_ps(ONE as f32), _mm256_set1_ps(2.0 * ONE as f32 + 0.5));
        let off = _mm256_set1_epi32(2 * ONE as i32);
        let (swv, shv) = (_mm256_set1_epi32(sw as i32), _mm256_set1_epi32(sh as i32));
        let (sw1, sh1) = (_mm256_set1_epi32(sw as i32 - 1), _mm256_set1_epi32(sh as i32 - 1));
        let (m1, m2, swp1) =
            (_mm256_set1_epi32(-1), _mm256_set1_epi32(-2), _mm256_set1_epi32(sw as i32 + 1));
        let (border, low) = (_mm256_set1_epi32(BORDER as i32), _mm256_set1_epi32(ONE as i32 - 1));
        let q = |v: __m256, lim: __m256| {
            let v =
                _mm256_add_ps(_mm256_mul_ps(_mm256_min_ps(_mm256_max_ps(v, lo), lim), scale), bias);
            _mm256_sub_epi32(_mm256_cvttps_epi32(v), off)
        };
        let mut i = 0;
        while i + 8 <= n {
            // SAFETY: i + 8 <= n, the length of every slice.
            let (x, y) = unsafe {
                (_mm256_loadu_ps(mx.as_ptr().add(i)), _mm256_loadu_ps(my.as_ptr().add(i)))
            };
            let (xs, ys) = (q(x, limx), q(y, limy));
            let (x0, y0) = (
                _mm256_srai_epi32::<{ FRAC_BITS as i32 }>(xs),
                _mm256_srai_epi32::<{ FRAC_BITS as i32 }>(ys),
            );
            let frac = _mm256_or_si256(
                _mm256_and_si256(xs, low),
                _mm256_slli_epi32::<8>(_mm256_and_si256(ys, low)),
            );
            let inside = _mm256_and_si256(
                _mm256_and_si256(_mm256_cmpgt_epi32(x0, m1), _mm256_cmpgt_epi32(sw1, x0)),
                _mm256_and_si256(_mm256_cmpgt_epi32(y0, m1), _mm256_cmpgt_epi32(sh1, y0)),
            );
            let near = _mm256_and_si256(
                _mm256_and_si256(_mm256_cmpgt_epi32(x0, m2), _mm256_cmpgt_epi32(swv, x0)),
                _mm256_and_si256(_mm256_cmpgt_epi32(y0, m2), _mm256_cmpgt_epi32(shv, y0)),
            );
            let ofs = _mm256_add_epi32(_mm256_mullo_epi32(y0, swv), x0);
            let code = _mm256_sub_epi32(
                _mm256_mullo_epi32(_mm256_sub_epi32(y0, m1), swp1),
                _mm256_sub_epi32(m1, x0),
            );
            let code = _mm256_or_si256(border, code);
            let t = _mm256_blendv_epi8(_mm256_blendv_epi8(m1, code, near), ofs, inside);
            // fracs fit 16 bits: pack, then bring the two lanes' halves together.
            let f = _mm256_permute4x64_epi64::<0b1000>(_mm256_packus_epi32(frac, frac));
            // SAFETY: i + 8 <= n (8 u32 and 8 u16 stores).
            unsafe {
                _mm256_storeu_si256(taps.as_mut_ptr().add(i).cast(), t);
                _mm_storeu_si128(fracs.as_mut_ptr().add(i).cast(), _mm256_castsi256_si128(f));
            }
            i += 8;
        }
        for k in i..n {
            (taps[k], fracs[k]) =
                tap(quantize(mx[k], lx), quantize(my[k], ly), sw as u32, sh as u32);
        }
    }

    /// The bilinear blend of 8 grey pixels from their taps `t` and fractions `f` (32-bit
    /// lanes): two masked gathers fetch the tap pairs of both rows (0 for border and outside
    /// taps), one `madd` the horizontal blends `p0·(256 − wx) + p1·wx` (exact, at most 65280),
    /// and, with the pairs shifted by −2¹⁵ into signed range, one more the vertical
    /// `top·(256 − wy) + bot·wy − 2²³`; adding 2²³ + 2¹⁵ and shifting by 16 gives the rounded
    /// result of [`super::RemapSample::blend`], in the low byte of each lane.
    ///
    /// # Safety
    /// AVX2; `sw >= 2`; every tap without the [`BORDER`] bit is an inside offset of `src`
    /// (`sw × sh` bytes), so that the 4-byte reads at `src + t` and `src + t + sw − 2` are in it.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn grey8(src: &[u8], sw: usize, t: __m256i, f: __m256i) -> __m256i {
        let mask = _mm256_xor_si256(t, _mm256_set1_epi32(-1));
        let zero = _mm256_setzero_si256();
        // SAFETY: see the function's contract; masked-off lanes are not read.
        let (g0, g1) = unsafe {
            let p = src.as_ptr();
            (
                _mm256_mask_i32gather_epi32::<1>(zero, p.cast(), t, mask),
                _mm256_mask_i32gather_epi32::<1>(zero, p.add(sw - 2).cast(), t, mask),
            )
        };
        // Each lane: p00, p01 (top row), p10, p11 (bottom row).
        let px = _mm256_blend_epi16::<0b1010_1010>(g0, g1);
        let (wxp, wyp) = weights(f);
        // unpacklo/hi split pixels (0, 1 | 4, 5) and (2, 3 | 6, 7); the weights follow them.
        let h_lo =
            _mm256_madd_epi16(_mm256_unpacklo_epi8(px, zero), _mm256_unpacklo_epi32(wxp, wxp));
        let h_hi =
            _mm256_madd_epi16(_mm256_unpackhi_epi8(px, zero), _mm256_unpackhi_epi32(wxp, wxp));
        // (top, bot) pairs of pixels 0..8 in order, shifted to signed.
        let tb = _mm256_xor_si256(_mm256_packus_epi32(h_lo, h_hi), _mm256_set1_epi16(-0x8000));
        let s =
            _mm256_add_epi32(_mm256_madd_epi16(tb, wyp), _mm256_set1_epi32((1 << 23) + (1 << 15)));
        _mm256_srli_epi32::<16>(s)
    }

    /// 8-bit grey rows, 16 pixels per step with [`grey8`]; the border taps are redone one by one
    /// and the row's last few pixels blended singly, the same integers throughout.
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn grey_row_avx2(row: Row<'_, u8>) {
        let Row { src, sw, sh, taps, fracs, dst } = row;
        let n = dst.len().min(taps.len()).min(fracs.len());
        let mut i = 0;
        // With sw < 2 or sh < 2 no tap is inside, so everything goes the scalar way.
        if sw >= 2 && sh >= 2 {
            let order = _mm256_setr_epi32(0, 4, 1, 5, 0, 0, 0, 0);
            while i + 16 <= n {
                // SAFETY: i + 16 <= n for the loads and the store; the taps come from `tap`, so
                // those without the BORDER bit are inside offsets (grey8's contract).
                let (t0, t1) = unsafe {
                    let (tp, fp) = (taps.as_ptr().add(i), fracs.as_ptr().add(i));
                    let (t0, t1) =
                        (_mm256_loadu_si256(tp.cast()), _mm256_loadu_si256(tp.add(8).cast()));
                    let (f0, f1) = (_mm_loadu_si128(fp.cast()), _mm_loadu_si128(fp.add(8).cast()));
                    let a = grey8(src, sw, t0, _mm256_cvtepu16_epi32(f0));
                    let b = grey8(src, sw, t1, _mm256_cvtepu16_epi32(f1));
                    // Bytes a0..3 b0..3 | a4..7 b4..7 in dwords 0, 1 | 4, 5: reorder to a, b.
                    let v = _mm256_packus_epi16(_mm256_packus_epi32(a, b), _mm256_setzero_si256());
                    let v = _mm256_permutevar8x32_epi32(v, order);
                    _mm_storeu_si128(dst.as_mut_ptr().add(i).cast(), _mm256_castsi256_si128(v));
                    (t0, t1)
                };
                // Border taps (BORDER bit set, not OUTSIDE, which the gathers' zeros got right).
                let out = _mm256_set1_epi32(OUTSIDE as i32);
                let bits = |t: __m256i| {
                    (_mm256_movemask_ps(_mm256_castsi256_ps(t))
                        & !_mm256_movemask_ps(_mm256_castsi256_ps(_mm256_cmpeq_epi32(t, out))))
                        as u32
                };
                let mut m = bits(t0) | bits(t1) << 8;
                while m != 0 {
                    let k = i + m.trailing_zeros() as usize;
                    border_pixel(src, sw, sh, 1, taps[k], fracs[k], &mut dst[k..k + 1]);
                    m &= m - 1;
                }
                i += 16;
            }
        }
        super::portable_row::<u8, 1>(Row {
            src,
            sw,
            sh,
            taps: &taps[i..n],
            fracs: &fracs[i..n],
            dst: &mut dst[i..n],
        });
    }

    /// The horizontal weights `256 − wx | wx << 16` and vertical `256 − wy | wy << 16` of 8
    /// pixels' fractions `f` (32-bit lanes), the `madd` operands of [`grey8`] and [`pixels8`].
    #[inline]
    #[target_feature(enable = "avx2")]
    fn weights(f: __m256i) -> (__m256i, __m256i) {
        let c256 = _mm256_set1_epi32(256);
        let wx = _mm256_and_si256(f, _mm256_set1_epi32(0xff));
        let wy = _mm256_srli_epi32::<8>(f);
        (
            _mm256_or_si256(_mm256_sub_epi32(c256, wx), _mm256_slli_epi32::<16>(wx)),
            _mm256_or_si256(_mm256_sub_epi32(c256, wy), _mm256_slli_epi32::<16>(wy)),
        )
    }

    /// 8 pixels of `C` = 2 to 4 channels whose lanes in `mask` (high bit) are inside taps (the
    /// others give 0): per row the pixel pairs' bytes are gathered (`C` = 2: 4 bytes per pixel;
    /// 3 and 4: 8 bytes, in two 64-bit gathers of 4 pixels, 0, 1, 4, 5 and 2, 3, 6, 7, so that
    /// the pairs come out in order), per channel a shuffle makes (left, right) 16-bit pairs, one
    /// `madd` the exact horizontal blend and, as in [`grey8`], one more the vertical; returns
    /// the pixels' channels packed in the low `C` bytes of each 32-bit lane.
    ///
    /// # Safety
    /// AVX2; for every lane in `mask`, `t` is an inside pixel offset of `src` (rows of `stride`
    /// bytes) with `C·t + stride + 8 <= src.len()`, and `C·t` fits in an `i32`.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn pixels8<const C: usize>(
        src: &[u8],
        stride: usize,
        t: __m256i,
        mask: __m256i,
        f: __m256i,
        sh: &[__m256i; C],
    ) -> __m256i {
        let zero = _mm256_setzero_si256();
        let o = _mm256_mullo_epi32(t, _mm256_set1_epi32(C as i32));
        let (wxp, wyp) = weights(f);
        let split = _mm256_setr_epi32(0, 1, 4, 5, 2, 3, 6, 7);
        let (o2, m2) =
            (_mm256_permutevar8x32_epi32(o, split), _mm256_permutevar8x32_epi32(mask, split));
        let (o_lo, o_hi) = (_mm256_castsi256_si128(o2), _mm256_extracti128_si256::<1>(o2));
        let (m_lo, m_hi) = (
            _mm256_cvtepi32_epi64(_mm256_castsi256_si128(m2)),
            _mm256_cvtepi32_epi64(_mm256_extracti128_si256::<1>(m2)),
        );
        let mut hor = [zero; 8];
        for (r, h) in hor.chunks_exact_mut(4).enumerate() {
            let p = src.as_ptr().wrapping_add(r * stride);
            if C == 2 {
                // SAFETY: the contract; masked-off lanes are not read.
                let a = unsafe { _mm256_mask_i32gather_epi32::<1>(zero, p.cast(), o, mask) };
                for c in 0..C {
                    h[c] = _mm256_madd_epi16(_mm256_shuffle_epi8(a, sh[c]), wxp);
                }
            } else {
                // SAFETY: the contract (8 bytes from C·t, also in the row below); masked-off
                // lanes are not read.
                let (a, b) = unsafe {
                    (
                        _mm256_mask_i32gather_epi64::<1>(zero, p.cast(), o_lo, m_lo),
                        _mm256_mask_i32gather_epi64::<1>(zero, p.cast(), o_hi, m_hi),
                    )
                };
                for c in 0..C {
                    h[c] = _mm256_madd_epi16(
                        _mm256_unpacklo_epi64(
                            _mm256_shuffle_epi8(a, sh[c]),
                            _mm256_shuffle_epi8(b, sh[c]),
                        ),
                        wxp,
                    );
                }
            }
        }
        let (flip, round) =
            (_mm256_set1_epi32(0x8000_8000u32 as i32), _mm256_set1_epi32((1 << 23) + (1 << 15)));
        let mut v = zero;
        for c in 0..C {
            let tb = _mm256_xor_si256(
                _mm256_or_si256(hor[c], _mm256_slli_epi32::<16>(hor[4 + c])),
                flip,
            );
            let out = _mm256_srli_epi32::<16>(_mm256_add_epi32(_mm256_madd_epi16(tb, wyp), round));
            v = _mm256_or_si256(
                v,
                _mm256_sllv_epi32(out, _mm256_set1_epi64x((8 * c) as i64 * 0x1_0000_0001)),
            );
        }
        v
    }

    /// The shuffle that makes the (left, right pixel) 16-bit pairs of channel `c`: `C` = 2, in
    /// each 32-bit lane from the lane's 4 bytes; 3 and 4, in the two low 32-bit lanes of each
    /// 128-bit lane from its two 8-byte pixel pairs.
    fn pair_shuffle<const C: usize>(c: usize) -> __m256i {
        let mut m = [-1i8; 32];
        for k in 0..8 {
            let (at, from) = if C == 2 {
                (k * 4, k * 4)
            } else if k % 4 < 2 {
                ((k / 4) * 16 + (k % 4) * 4, (k / 4) * 16 + (k % 4) * 8)
            } else {
                continue;
            };
            m[at] = (from % 16 + c) as i8;
            m[at + 2] = (from % 16 + C + c) as i8;
        }
        // SAFETY: 32 bytes.
        unsafe { _mm256_loadu_si256(m.as_ptr().cast()) }
    }

    /// 8-bit images of `C` = 2 to 4 channels, 8 pixels per step with [`pixels8`]; border taps are
    /// redone one by one and the row ends go to [`pixel_row_sse41`] (the same integers).
    ///
    /// # Safety
    /// The CPU must have AVX2, and `C` must be 2 to 4.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn pixel_row_avx2<const C: usize>(row: Row<'_, u8>) {
        let Row { src, sw, sh, taps, fracs, dst } = row;
        let n = (dst.len() / C).min(taps.len()).min(fracs.len());
        let stride = sw * C;
        let sh_: [__m256i; C] = std::array::from_fn(pair_shuffle::<C>);
        // Taps beyond this byte offset would read past the source's end (8 bytes at C·t
        // and a row below): they are blended singly, as the border taps.
        let last = _mm256_set1_epi32(
            (src.len() as i64 - stride as i64 - 8).clamp(-1, i32::MAX as i64) as i32,
        );
        let c_v = _mm256_set1_epi32(C as i32);
        // Packs each lane's C bytes together (4C bytes per 128-bit lane).
        let mut pk = [-1i8; 32];
        for lane in 0..2 {
            for k in 0..4 * C {
                pk[lane * 16 + k] = ((k / C) * 4 + k % C) as i8;
            }
        }
        // SAFETY: 32 bytes.
        let pk = unsafe { _mm256_loadu_si256(pk.as_ptr().cast()) };
        let out = _mm256_set1_epi32(OUTSIDE as i32);
        let mut i = 0;
        // Each step stores 16 bytes at pixel i and 16 at pixel i + 4; C·t must fit an i32.
        if src.len() < i32::MAX as usize {
            while i + 8 <= n && C * (i + 4) + 16 <= C * n {
                // SAFETY: i + 8 <= n for the loads; both 16-byte stores end by C·n (checked); the
                // taps come from `tap` (inside offsets unless BORDER is set), C·t < src.len().
                let (t, end) = unsafe {
                    let t = _mm256_loadu_si256(taps.as_ptr().add(i).cast());
                    let f = _mm256_cvtepu16_epi32(_mm_loadu_si128(fracs.as_ptr().add(i).cast()));
                    let inside = _mm256_xor_si256(t, _mm256_set1_epi32(-1));
                    let end = _mm256_and_si256(
                        inside,
                        _mm256_cmpgt_epi32(_mm256_mullo_epi32(t, c_v), last),
                    );
                    let v = _mm256_shuffle_epi8(
                        pixels8::<C>(src, stride, t, _mm256_andnot_si256(end, inside), f, &sh_),
                        pk,
                    );
                    let d = dst.as_mut_ptr().add(C * i);
                    _mm_storeu_si128(d.cast(), _mm256_castsi256_si128(v));
                    _mm_storeu_si128(d.add(4 * C).cast(), _mm256_extracti128_si256::<1>(v));
                    (t, end)
                };
                let mut m = (_mm256_movemask_ps(_mm256_castsi256_ps(t))
                    & !_mm256_movemask_ps(_mm256_castsi256_ps(_mm256_cmpeq_epi32(t, out))))
                    as u32;
                m |= _mm256_movemask_ps(_mm256_castsi256_ps(end)) as u32;
                while m != 0 {
                    let k = i + m.trailing_zeros() as usize;
                    super::portable_row::<u8, C>(Row {
                        src,
                        sw,
                        sh,
                        taps: &taps[k..k + 1],
                        fracs: &fracs[k..k + 1],
                        dst: &mut dst[C * k..C * k + C],
                    });
                    m &= m - 1;
                }
                i += 8;
            }
        }
        // SAFETY: SSE4.1 is part of AVX2; C is 2 to 4.
        unsafe {
            pixel_row_sse41::<C>(Row {
                src,
                sw,
                sh,
                taps: &taps[i..n],
                fracs: &fracs[i..n],
                dst: &mut dst[C * i..C * n],
            })
        };
    }

    /// 8-bit images of `C` = 2 to 4 channels, one pixel per register: the two source rows' 8
    /// bytes at the tap (both pixels of the pair, all channels) widened to 16-bit lanes, the
    /// horizontal blend exact in 16 bits (255·256 < 2¹⁶), the vertical one in 32 bits; the same
    /// integers as [`super::RemapSample::blend`].
    ///
    /// # Safety
    /// The CPU must have SSE4.1, and `C` must be 2 to 4.
    #[target_feature(enable = "sse4.1")]
    pub(super) unsafe fn pixel_row_sse41<const C: usize>(row: Row<'_, u8>) {
        let Row { src, sw, sh, taps, fracs, dst } = row;
        let stride = sw * C;
        // Lanes 0..C weigh the left pixel by 256 − wx = (wx ^ 0xffff) + 257 (mod 2¹⁶), lanes
        // C..2C the right one by wx.
        let (mut flip, mut add) = ([0i16; 8], [0i16; 8]);
        flip[..C].fill(-1);
        add[..C].fill(257);
        // Moves the right pixel's lanes (C..2C) down onto the left one's.
        let mut down = [-1i8; 16];
        for (i, d) in down[..2 * C].iter_mut().enumerate() {
            *d = (2 * C + i) as i8;
        }
        // SAFETY: each array is 16 bytes.
        let (flip, add, down) = unsafe {
            (
                _mm_loadu_si128(flip.as_ptr().cast()),
                _mm_loadu_si128(add.as_ptr().cast()),
                _mm_loadu_si128(down.as_ptr().cast()),
            )
        };
        let bytes = _mm_setr_epi8(0, 4, 8, 12, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1);
        let half = _mm_set1_epi32(1 << 15);
        // The 8-byte loads at the tap and one row below stay inside `src` up to here.
        let last = src.len() as isize - (stride + 8) as isize;
        for ((px, &t), &f) in dst.chunks_exact_mut(C).zip(taps).zip(fracs) {
            if t & BORDER != 0 {
                border_pixel(src, sw, sh, C, t, f, px);
                continue;
            }
            let o = t as usize * C;
            if o as isize > last {
                // Near the end of the buffer: the per-channel blend reads only the 2C bytes.
                let (r0, r1) = (&src[o..o + 2 * C], &src[o + stride..o + stride + 2 * C]);
                let (wx, wy) = ((f & 0xff) as u32, (f >> 8) as u32);
                for c in 0..C {
                    px[c] = <u8 as super::RemapSample>::blend(
                        r0[c],
                        r0[C + c],
                        r1[c],
                        r1[C + c],
                        wx,
                        wy,
                    );
                }
                continue;
            }
            // SAFETY: o + stride + 8 <= src.len() (o <= last), so both 8-byte loads are inside.
            let (r0, r1) = unsafe {
                let p = src.as_ptr().add(o);
                (_mm_loadl_epi64(p.cast()), _mm_loadl_epi64(p.add(stride).cast()))
            };
            let wx = _mm_add_epi16(_mm_xor_si128(_mm_set1_epi16((f & 0xff) as i16), flip), add);
            let a = _mm_mullo_epi16(_mm_cvtepu8_epi16(r0), wx);
            let b = _mm_mullo_epi16(_mm_cvtepu8_epi16(r1), wx);
            let top = _mm_cvtepu16_epi32(_mm_add_epi16(a, _mm_shuffle_epi8(a, down)));
            let bot = _mm_cvtepu16_epi32(_mm_add_epi16(b, _mm_shuffle_epi8(b, down)));
            // top·(256 − wy) + bot·wy = top·256 + (bot − top)·wy, rounded, / 2¹⁶.
            let wy = _mm_set1_epi32((f >> 8) as i32);
            let s =
                _mm_add_epi32(_mm_slli_epi32(top, 8), _mm_mullo_epi32(_mm_sub_epi32(bot, top), wy));
            let s = _mm_srli_epi32(_mm_add_epi32(s, half), 16);
            let v = _mm_cvtsi128_si32(_mm_shuffle_epi8(s, bytes)) as u32;
            px.copy_from_slice(&v.to_le_bytes()[..C]);
        }
    }
}

/// Where the taps of each output row come from.
trait TapRows: Sync {
    /// The taps and fractions of output row `y` (`width` pixels), computed into the scratch
    /// buffers or borrowed.
    fn row<'a>(
        &'a self,
        y: usize,
        width: usize,
        taps: &'a mut [u32],
        fracs: &'a mut [u16],
    ) -> (&'a [u32], &'a [u16]);
}

/// Taps computed from float maps, row by row.
struct FloatMaps<'m> {
    map_x: &'m [f32],
    map_y: &'m [f32],
    sw: usize,
    sh: usize,
}

impl TapRows for FloatMaps<'_> {
    fn row<'a>(
        &'a self,
        y: usize,
        width: usize,
        taps: &'a mut [u32],
        fracs: &'a mut [u16],
    ) -> (&'a [u32], &'a [u16]) {
        let r = y * width..(y + 1) * width;
        taps_of_row(&self.map_x[r.clone()], &self.map_y[r], self.sw, self.sh, taps, fracs);
        (taps, fracs)
    }
}

impl TapRows for RemapTable {
    fn row<'a>(
        &'a self,
        y: usize,
        width: usize,
        _: &'a mut [u32],
        _: &'a mut [u16],
    ) -> (&'a [u32], &'a [u16]) {
        let r = y * width..(y + 1) * width;
        (&self.taps[r.clone()], &self.fracs[r])
    }
}

/// Remaps into `out` (`C` channels, rows of `width` pixels) over row bands in parallel.
fn run<T: RemapSample, const C: usize>(
    src: &[T],
    sw: usize,
    sh: usize,
    out: &mut [T],
    width: usize,
    rows: &impl TapRows,
    vector: bool,
) {
    let n_rows = out.len() / (width * C).max(1);
    if n_rows == 0 || width == 0 {
        return;
    }
    let band = |first_row: usize, dst: &mut [T]| {
        let (mut taps, mut fracs) = (vec![0u32; width], vec![0u16; width]);
        for (r, dst_row) in dst.chunks_exact_mut(width * C).enumerate() {
            let (taps, fracs) = rows.row(first_row + r, width, &mut taps, &mut fracs);
            T::remap_row::<C>(Row { src, sw, sh, taps, fracs, dst: dst_row }, vector);
        }
    };
    if crate::par::threads() == 1 || n_rows < 32 {
        band(0, out);
        return;
    }
    // Small bands handed out on demand (work stealing) rather than one per thread: on a loaded
    // machine a descheduled thread would otherwise hold up the whole remap.
    const BAND_ROWS: usize = 16;
    crate::par::par_rows(out, BAND_ROWS * width * C, |b, dst| band(b * BAND_ROWS, dst));
}

#[allow(clippy::too_many_arguments)]
fn dispatch<T: RemapSample>(
    src: &[T],
    sw: usize,
    sh: usize,
    channels: usize,
    out: &mut [T],
    width: usize,
    rows: &impl TapRows,
    vector: bool,
) -> Result<()> {
    match channels {
        1 => run::<T, 1>(src, sw, sh, out, width, rows, vector),
        2 => run::<T, 2>(src, sw, sh, out, width, rows, vector),
        3 => run::<T, 3>(src, sw, sh, out, width, rows, vector),
        4 => run::<T, 4>(src, sw, sh, out, width, rows, vector),
        n => {
            return Err(Error::invalid(
                "channels",
                format!("remap supports 1 to 4 channels, got {n}"),
            ));
        }
    }
    Ok(())
}

fn check_maps(maps: &RemapMaps) -> Result<usize> {
    let n = maps.width as usize * maps.height as usize;
    if maps.map_x.len() != n || maps.map_y.len() != n {
        return Err(Error::Mismatch(format!(
            "remap maps hold {} x and {} y values but their size {}x{} needs {n} each",
            maps.map_x.len(),
            maps.map_y.len(),
            maps.width,
            maps.height
        )));
    }
    Ok(n)
}

fn check_src<T>(src: &[T], sw: usize, sh: usize, channels: usize) -> Result<()> {
    if src.len() != sw * sh * channels {
        return Err(Error::Mismatch(format!(
            "source buffer holds {} values but {sw}x{sh} with {channels} channel(s) needs {}",
            src.len(),
            sw * sh * channels
        )));
    }
    Ok(())
}

/// Remaps an interleaved buffer (`sw × sh` pixels of `channels` samples, row-major) with float
/// maps; returns the `maps.width × maps.height` result. The source may have any size: the maps
/// are plain coordinates.
pub fn remap_slice<T: RemapSample>(
    src: &[T],
    sw: u32,
    sh: u32,
    channels: usize,
    maps: &RemapMaps,
) -> Result<Vec<T>> {
    check_maps(maps)?;
    remap_raw(src, sw, sh, channels, &maps.map_x, &maps.map_y, maps.width)
}

/// As [`remap_slice`], with the maps as borrowed row-major slices of an output `width` pixels
/// wide (the height is their length divided by `width`).
pub fn remap_raw<T: RemapSample>(
    src: &[T],
    sw: u32,
    sh: u32,
    channels: usize,
    map_x: &[f32],
    map_y: &[f32],
    width: u32,
) -> Result<Vec<T>> {
    remap_raw_with(src, sw, sh, channels, map_x, map_y, width, true)
}

/// [`remap_raw`]; `vector: false` forces the portable blend (for the parity tests).
#[allow(clippy::too_many_arguments)]
fn remap_raw_with<T: RemapSample>(
    src: &[T],
    sw: u32,
    sh: u32,
    channels: usize,
    map_x: &[f32],
    map_y: &[f32],
    width: u32,
    vector: bool,
) -> Result<Vec<T>> {
    let n = map_x.len();
    if map_y.len() != n || width == 0 || !n.is_multiple_of(width as usize) {
        return Err(Error::Mismatch(format!(
            "remap maps hold {n} x and {} y values, which is not a whole number of rows of {width} pixels each",
            map_y.len()
        )));
    }
    check_src_size(sw, sh)?;
    let (sw, sh) = (sw as usize, sh as usize);
    check_src(src, sw, sh, channels)?;
    let mut out = vec![T::ZERO; n * channels];
    let rows = FloatMaps { map_x, map_y, sw, sh };
    dispatch(src, sw, sh, channels, &mut out, width as usize, &rows, vector)?;
    Ok(out)
}

/// Remaps an image with float maps (see the module docs).
pub fn remap<P>(
    src: &ImageBuffer<P, Vec<P::Subpixel>>,
    maps: &RemapMaps,
) -> Result<ImageBuffer<P, Vec<P::Subpixel>>>
where
    P: Pixel,
    P::Subpixel: RemapSample,
{
    let out =
        remap_slice(src.as_raw(), src.width(), src.height(), P::CHANNEL_COUNT as usize, maps)?;
    Ok(ImageBuffer::from_raw(maps.width, maps.height, out)
        .expect("remap output has the maps' size"))
}

/// Remap maps precomputed for one source size: per output pixel the offset of its top-left
/// source tap (or a border/outside marker) and its two 8-bit fractions, 6 bytes (see the module
/// docs). Build once per rig and size, apply to every frame; the results equal [`remap`]'s
/// with the same maps bit for bit.
#[derive(Debug, Clone)]
pub struct RemapTable {
    width: u32,
    height: u32,
    src_width: u32,
    src_height: u32,
    taps: Vec<u32>,
    fracs: Vec<u16>,
}

impl RemapTable {
    /// Precomputes `maps` for sources of `src_width × src_height` pixels.
    pub fn new(maps: &RemapMaps, src_width: u32, src_height: u32) -> Result<Self> {
        let n = check_maps(maps)?;
        check_src_size(src_width, src_height)?;
        let (sw, sh) = (src_width as usize, src_height as usize);
        let (mut taps, mut fracs) = (vec![0; n], vec![0; n]);
        taps_of_row(&maps.map_x, &maps.map_y, sw, sh, &mut taps, &mut fracs);
        Ok(RemapTable {
            width: maps.width,
            height: maps.height,
            src_width,
            src_height,
            taps,
            fracs,
        })
    }

    /// Output size `(width, height)`.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// Source size `(width, height)` the table was built for.
    pub fn src_size(&self) -> (u32, u32) {
        (self.src_width, self.src_height)
    }

    /// Remaps an interleaved buffer of the table's source size.
    pub fn apply_slice<T: RemapSample>(&self, src: &[T], channels: usize) -> Result<Vec<T>> {
        self.apply_slice_with(src, channels, true)
    }

    /// [`Self::apply_slice`]; `vector: false` forces the portable blend (for the parity tests).
    fn apply_slice_with<T: RemapSample>(
        &self,
        src: &[T],
        channels: usize,
        vector: bool,
    ) -> Result<Vec<T>> {
        let (sw, sh) = (self.src_width as usize, self.src_height as usize);
        check_src(src, sw, sh, channels)?;
        let mut out = vec![T::ZERO; self.taps.len() * channels];
        dispatch(src, sw, sh, channels, &mut out, self.width as usize, self, vector)?;
        Ok(out)
    }

    /// Remaps an image; fails naming both sizes if it is not the table's source size.
    pub fn apply<P>(
        &self,
        src: &ImageBuffer<P, Vec<P::Subpixel>>,
    ) -> Result<ImageBuffer<P, Vec<P::Subpixel>>>
    where
        P: Pixel,
        P::Subpixel: RemapSample,
    {
        if src.dimensions() != (self.src_width, self.src_height) {
            return Err(Error::Mismatch(format!(
                "image is {}x{} but the remap table was built for {}x{} sources",
                src.width(),
                src.height(),
                self.src_width,
                self.src_height
            )));
        }
        let out = self.apply_slice(src.as_raw(), P::CHANNEL_COUNT as usize)?;
        Ok(ImageBuffer::from_raw(self.width, self.height, out)
            .expect("remap output has the table's size"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{GrayImage, Luma, Rgb, RgbImage};

    fn smooth(x: f64, y: f64) -> f64 {
        128.0 + 90.0 * (0.11 * x + 0.05 * y).sin() * (0.07 * y).cos()
    }

    /// The affine map x = 0.8u + 0.1v + 5.3, y = −0.05u + 0.9v + 8.0 (stays inside 160x120).
    fn affine_maps(w: u32, h: u32) -> RemapMaps {
        let (mut mx, mut my) = (Vec::new(), Vec::new());
        for v in 0..h {
            for u in 0..w {
                let (u, v) = (u as f64, v as f64);
                mx.push((0.8 * u + 0.1 * v + 5.3) as f32);
                my.push((-0.05 * u + 0.9 * v + 8.0) as f32);
            }
        }
        RemapMaps { width: w, height: h, src_width: 160, src_height: 120, map_x: mx, map_y: my }
    }

    /// Property (c): remapping a smooth image by a known affine map matches the analytic
    /// function at the mapped points: 8-bit within 1.5 levels max / 0.6 RMS (two roundings plus
    /// bilinear error h²/8·|I''| ≈ 0.3), f32 within 0.35 max.
    #[test]
    fn affine_remap_of_smooth_image_matches_analytic() {
        let src8 =
            GrayImage::from_fn(160, 120, |x, y| Luma([smooth(x as f64, y as f64).round() as u8]));
        let srcf = ImageBuffer::<Luma<f32>, Vec<f32>>::from_fn(160, 120, |x, y| {
            Luma([smooth(x as f64, y as f64) as f32])
        });
        let maps = affine_maps(120, 100);
        let out8 = remap(&src8, &maps).unwrap();
        let outf = remap(&srcf, &maps).unwrap();
        let (mut max8, mut sum2, mut maxf) = (0.0f64, 0.0, 0.0f64);
        for (i, (p8, pf)) in out8.pixels().zip(outf.pixels()).enumerate() {
            let want = smooth(maps.map_x[i] as f64, maps.map_y[i] as f64);
            let e = p8[0] as f64 - want;
            max8 = max8.max(e.abs());
            sum2 += e * e;
            maxf = maxf.max((pf[0] as f64 - want).abs());
        }
        let rms = (sum2 / (120.0 * 100.0)).sqrt();
        assert!(max8 < 1.5 && rms < 0.6 && maxf < 0.35, "u8 max {max8} rms {rms}, f32 max {maxf}");
    }

    /// Integer shifts copy pixels exactly; taps outside read 0; a half-pixel step off the left
    /// edge blends with the zero border (OpenCV's BORDER_CONSTANT).
    #[test]
    fn integer_shift_is_exact_and_border_is_zero() {
        let src = GrayImage::from_fn(40, 30, |x, y| Luma([((x * 5 + y * 3) % 250) as u8 + 1]));
        let (w, h) = (40u32, 30u32);
        let mut maps = RemapMaps {
            width: w,
            height: h,
            src_width: w,
            src_height: h,
            map_x: vec![],
            map_y: vec![],
        };
        for y in 0..h {
            for x in 0..w {
                maps.map_x.push(x as f32 + 3.0);
                maps.map_y.push(y as f32 - 2.0);
            }
        }
        let out = remap(&src, &maps).unwrap();
        for (x, y, p) in out.enumerate_pixels() {
            let want = if x + 3 < w && y >= 2 { src.get_pixel(x + 3, y - 2)[0] } else { 0 };
            assert_eq!(p[0], want, "({x}, {y})");
        }
        maps.map_x.iter_mut().for_each(|v| *v = -0.5);
        maps.map_y.iter_mut().for_each(|v| *v = 10.0);
        let out = remap(&src, &maps).unwrap();
        let half = (src.get_pixel(0, 10)[0] as f64 / 2.0).round() as u8;
        assert!(out.pixels().all(|p| p[0].abs_diff(half) <= 1));
        maps.map_x.iter_mut().for_each(|v| *v = f32::NAN);
        assert!(remap(&src, &maps).unwrap().pixels().all(|p| p[0] == 0));
    }

    /// Property (d): 16-bit and RGB remaps agree with the 8-bit grey one channel-wise: RGB
    /// exactly, 16-bit of `g·257` divided by 257 within 1 level; the precomputed table gives
    /// exactly the float-map result.
    #[test]
    fn u16_and_rgb_agree_with_grey_channelwise() {
        let g = |k: u32| {
            GrayImage::from_fn(160, 120, |x, y| {
                Luma([((x * (3 + k) + y * (7 - k) + x * y / 9) % 251) as u8])
            })
        };
        let (g0, g1, g2) = (g(0), g(1), g(2));
        let rgb = RgbImage::from_fn(160, 120, |x, y| {
            Rgb([g0.get_pixel(x, y)[0], g1.get_pixel(x, y)[0], g2.get_pixel(x, y)[0]])
        });
        let g16 = ImageBuffer::<Luma<u16>, Vec<u16>>::from_fn(160, 120, |x, y| {
            Luma([g0.get_pixel(x, y)[0] as u16 * 257])
        });
        let mut maps = affine_maps(150, 110);
        // Push part of the output over the border so both code paths are compared.
        maps.map_x.iter_mut().for_each(|v| *v = *v * 1.3 - 12.0);
        let (o0, o1, o2) =
            (remap(&g0, &maps).unwrap(), remap(&g1, &maps).unwrap(), remap(&g2, &maps).unwrap());
        let orgb = remap(&rgb, &maps).unwrap();
        let o16 = remap(&g16, &maps).unwrap();
        for (x, y, p) in orgb.enumerate_pixels() {
            assert_eq!(
                p.0,
                [o0.get_pixel(x, y)[0], o1.get_pixel(x, y)[0], o2.get_pixel(x, y)[0]],
                "({x}, {y})"
            );
            let q = (o16.get_pixel(x, y)[0] as f64 / 257.0).round() as i32;
            assert!((q - o0.get_pixel(x, y)[0] as i32).abs() <= 1, "({x}, {y})");
        }
        assert!(o0.pixels().any(|p| p[0] == 0) && o0.pixels().filter(|p| p[0] != 0).count() > 5000);
        let table = RemapTable::new(&maps, 160, 120).unwrap();
        assert_eq!(table.apply(&rgb).unwrap(), orgb);
        assert_eq!(table.apply(&g16).unwrap(), o16);
        let e = table.apply(&GrayImage::new(100, 100)).unwrap_err().to_string();
        assert!(e.contains("100x100") && e.contains("160x120"), "{e}");
    }

    /// Random maps over `[-3, sw + 3]²` (every case: inside, border, outside), with a few NaN
    /// and far-away values, for an output of `w × h`.
    fn random_maps(w: u32, h: u32, sw: u32, sh: u32, seed: u64) -> RemapMaps {
        let mut rng = crate::rng::Rng::new(seed);
        let n = (w * h) as usize;
        let mut coord = |lim: u32| {
            let r = rng.uniform();
            if r < 0.01 {
                f32::NAN
            } else if r < 0.02 {
                (rng.range(-1e6, 1e6)) as f32
            } else {
                rng.range(-3.0, lim as f64 + 3.0) as f32
            }
        };
        let map_x = (0..n).map(|_| coord(sw)).collect();
        let map_y = (0..n).map(|_| coord(sh)).collect();
        RemapMaps { width: w, height: h, src_width: sw, src_height: sh, map_x, map_y }
    }

    fn random_bytes(n: usize, seed: u64) -> Vec<u8> {
        let mut rng = crate::rng::Rng::new(seed);
        (0..n).map(|_| rng.below(256) as u8).collect()
    }

    /// The exact bilinear value (f64) at `(u, v)` of channel `c`, zero outside.
    fn exact(src: &[u8], sw: usize, sh: usize, ch: usize, c: usize, u: f32, v: f32) -> f64 {
        if !(u.is_finite() && v.is_finite()) {
            return 0.0;
        }
        let (u, v) = (u as f64, v as f64);
        let (x0, y0) = (u.floor(), v.floor());
        let (a, b) = (u - x0, v - y0);
        let at = |x: f64, y: f64| {
            if x >= 0.0 && y >= 0.0 && x < sw as f64 && y < sh as f64 {
                src[(y as usize * sw + x as usize) * ch + c] as f64
            } else {
                0.0
            }
        };
        (1.0 - a) * (1.0 - b) * at(x0, y0)
            + a * (1.0 - b) * at(x0 + 1.0, y0)
            + (1.0 - a) * b * at(x0, y0 + 1.0)
            + a * b * at(x0 + 1.0, y0 + 1.0)
    }

    /// The vector blends (AVX2 grey, SSE4.1 for 2-4 channels, whatever this CPU has) give the
    /// portable per-channel result bit for bit, through float maps and through the table, on
    /// random maps over sources of odd sizes (including 1-pixel-wide and 1-pixel-high ones, where
    /// no pixel is inside, and sizes whose last tap ends within 8 bytes of the buffer).
    #[test]
    fn vector_paths_equal_portable_bit_for_bit() {
        #[cfg(target_arch = "x86_64")]
        eprintln!(
            "remap parity: avx2 {}, sse4.1 {}",
            std::arch::is_x86_feature_detected!("avx2"),
            std::arch::is_x86_feature_detected!("sse4.1")
        );
        let sizes = [(1, 1), (1, 7), (9, 1), (2, 2), (3, 5), (37, 23), (160, 97)];
        for (k, &(sw, sh)) in sizes.iter().enumerate() {
            let maps = random_maps(53, 41, sw, sh, 100 + k as u64);
            let table = RemapTable::new(&maps, sw, sh).unwrap();
            for ch in 1..=4 {
                let src = random_bytes((sw * sh) as usize * ch, 7 + k as u64);
                let want =
                    remap_raw_with(&src, sw, sh, ch, &maps.map_x, &maps.map_y, 53, false).unwrap();
                let got =
                    remap_raw_with(&src, sw, sh, ch, &maps.map_x, &maps.map_y, 53, true).unwrap();
                assert!(want == got, "float maps, {sw}x{sh} source, {ch} channel(s)");
                assert!(
                    table.apply_slice_with(&src, ch, true).unwrap() == want,
                    "table, {sw}x{sh}, {ch} channel(s)"
                );
                assert!(
                    table.apply_slice_with(&src, ch, false).unwrap() == want,
                    "portable table, {sw}x{sh}, {ch} channel(s)"
                );
            }
        }
    }

    /// The AVX2 tap computation gives the portable taps and fractions exactly (every case:
    /// inside, border, outside, NaN, far away; exact quarter and half steps near the edges, where
    /// rounding decides the case), over sources of odd sizes and rows whose length is not a
    /// multiple of 8.
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn avx2_taps_equal_portable_taps() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            eprintln!("no AVX2: nothing to compare");
            return;
        }
        for (k, &(sw, sh)) in [(1u32, 1u32), (2, 2), (9, 1), (37, 23), (160, 97)].iter().enumerate()
        {
            let mut maps = random_maps(61, 13, sw, sh, 300 + k as u64);
            // Positions on 1/512 px steps around both edges of each axis.
            for (i, (x, y)) in
                maps.map_x.iter_mut().zip(maps.map_y.iter_mut()).enumerate().step_by(3)
            {
                let s = (i % 64) as f32 / 512.0 - 1.0 / 16.0;
                (*x, *y) = if i % 2 == 0 {
                    (s - 1.0, sh as f32 - 1.0 + s)
                } else {
                    (sw as f32 - 1.0 + s, s)
                };
            }
            let n = maps.map_x.len();
            let (mut t0, mut f0, mut t1, mut f1) = (vec![0; n], vec![0; n], vec![1; n], vec![1; n]);
            taps_of_row_body(&maps.map_x, &maps.map_y, sw as usize, sh as usize, &mut t0, &mut f0);
            // SAFETY: the CPU has AVX2 (checked above).
            #[allow(unsafe_code)]
            unsafe {
                x86::taps_of_row_avx2(
                    &maps.map_x,
                    &maps.map_y,
                    sw as usize,
                    sh as usize,
                    &mut t1,
                    &mut f1,
                )
            };
            assert!(t0 == t1 && f0 == f1, "{sw}x{sh} source");
        }
    }

    /// Accuracy on random maps (border and outside included) against the exact f64 bilinear of
    /// the float position: 8-bit within 0.5 (rounding) + 2·255/512 (each coordinate quantised to
    /// 1/256 px moves it by at most 1/512 px) = 1.5 levels, every pixel, 1 to 4 channels; with the
    /// image's gradients below 64 levels/px, within 0.5 + 2·64/512 = 0.75 where all four taps are
    /// inside (the zero border is a steep edge), i.e. the exact value rounded, give or take a level.
    #[test]
    fn random_maps_match_exact_bilinear() {
        let (sw, sh) = (61u32, 47u32);
        let maps = random_maps(70, 50, sw, sh, 5);
        for ch in 1..=4 {
            let rough = random_bytes((sw * sh) as usize * ch, 11);
            let smooth: Vec<u8> = (0..(sw * sh) as usize * ch)
                .map(|i| {
                    let (p, c) = (i / ch, i % ch);
                    let (x, y) = ((p % sw as usize) as f64, (p / sw as usize) as f64);
                    (128.0 + 120.0 * (0.4 * x + 0.3 * y + c as f64).sin()) as u8
                })
                .collect();
            for (src, tol) in [(&rough, 1.5), (&smooth, 0.75)] {
                let out = remap_raw(src, sw, sh, ch, &maps.map_x, &maps.map_y, 70).unwrap();
                for (i, &o) in out.iter().enumerate() {
                    let (p, c) = (i / ch, i % ch);
                    let (u, v) = (maps.map_x[p], maps.map_y[p]);
                    let e = exact(src, sw as usize, sh as usize, ch, c, u, v);
                    // Next to the border the zero taps make the gradient steep: the general bound.
                    let inside =
                        u >= 0.01 && v >= 0.01 && u < sw as f32 - 1.01 && v < sh as f32 - 1.01;
                    let tol = if inside { tol } else { 1.5 };
                    assert!(
                        (o as f64 - e).abs() <= tol + 1e-9,
                        "pixel {p} channel {c} of {ch}: {o} vs exact {e:.3} (tolerance {tol})"
                    );
                }
            }
        }
    }

    /// On a real rectification map (the 320x240 distorted, converging pair of the rectify
    /// tests), the vector paths equal the portable one for 8-bit grey and RGB, and 8-bit and
    /// 16-bit (portable only) agree with the exact bilinear within 1.5 levels (16-bit: 1.5·257).
    #[test]
    fn rectification_map_vector_equals_portable_and_exact() {
        let rect = crate::rectify::stereo_rectify(
            &crate::rectify::tests::calib(),
            &crate::rectify::RectifyOptions { alpha: 1.0, ..Default::default() },
        )
        .unwrap();
        let maps = rect.maps(crate::rectify::Side::Right);
        let (sw, sh) = (maps.src_width, maps.src_height);
        let table = RemapTable::new(&maps, sw, sh).unwrap();
        for ch in [1, 3] {
            let src = random_bytes((sw * sh) as usize * ch, 21);
            let want =
                remap_raw_with(&src, sw, sh, ch, &maps.map_x, &maps.map_y, maps.width, false)
                    .unwrap();
            assert!(table.apply_slice(&src, ch).unwrap() == want, "{ch} channel(s)");
            let src16: Vec<u16> = src.iter().map(|&v| v as u16 * 257).collect();
            let out16 = table.apply_slice(&src16, ch).unwrap();
            let mut border = 0;
            for (i, (&o, &o16)) in want.iter().zip(&out16).enumerate() {
                let (p, c) = (i / ch, i % ch);
                let e = exact(&src, sw as usize, sh as usize, ch, c, maps.map_x[p], maps.map_y[p]);
                assert!((o as f64 - e).abs() <= 1.5, "pixel {p}: {o} vs {e:.3}");
                assert!(
                    (o16 as f64 / 257.0 - e).abs() <= 1.5,
                    "16-bit pixel {p}: {o16} vs {:.1}",
                    e * 257.0
                );
                border += usize::from(o == 0 && e == 0.0);
            }
            // The map sends the corners outside the raw image, so the border cases are exercised.
            assert!(border > 0 && border < want.len() / 4, "{border} zero samples");
        }
    }

    /// A source too large for the 31-bit border codes is refused with an error naming the size.
    #[test]
    fn oversized_source_is_refused() {
        let maps = random_maps(4, 4, 10, 10, 1);
        let e = RemapTable::new(&maps, 50_000, 50_000).unwrap_err().to_string();
        assert!(e.contains("50000x50000") && e.contains("tiles"), "{e}");
        let e = remap_raw(&[0u8; 4], 50_000, 50_000, 1, &maps.map_x, &maps.map_y, 4)
            .unwrap_err()
            .to_string();
        assert!(e.contains("50000x50000"), "{e}");
    }
}

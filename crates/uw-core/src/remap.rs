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
//! [`RemapTable`] precomputes the integer offsets and fixed-point weights once, for remapping
//! many frames with the same maps (rectification); [`remap`] converts on the fly. Both split
//! the output rows into bands of 16 rows on the shared pool ([`crate::par`]).

use crate::error::{Error, Result};
pub use crate::rectify::RemapMaps;
use image::{ImageBuffer, Pixel};

/// Fractional bits of the quantised source position.
const FRAC_BITS: u32 = 8;
const ONE: u32 = 1 << FRAC_BITS;

/// A channel type that can be bilinearly interpolated with fixed-point weights.
pub trait RemapSample: Copy + Send + Sync + 'static {
    /// The border value (0).
    const ZERO: Self;
    /// Bilinear blend of `p00` (top left), `p01` (top right), `p10`, `p11` with weights
    /// `wx / 256` and `wy / 256` towards the right and bottom taps.
    fn blend(p00: Self, p01: Self, p10: Self, p11: Self, wx: u32, wy: u32) -> Self;
}

impl RemapSample for u8 {
    const ZERO: Self = 0;
    #[inline(always)]
    fn blend(p00: u8, p01: u8, p10: u8, p11: u8, wx: u32, wy: u32) -> u8 {
        let top = p00 as u32 * (ONE - wx) + p01 as u32 * wx;
        let bot = p10 as u32 * (ONE - wx) + p11 as u32 * wx;
        ((top * (ONE - wy) + bot * wy + (1 << (2 * FRAC_BITS - 1))) >> (2 * FRAC_BITS)) as u8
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

/// Where one output pixel reads from.
#[derive(Debug, Clone, Copy)]
enum Src {
    /// All four taps inside: offset (in pixels) of the top-left tap.
    Inside { ofs: usize, wx: u32, wy: u32 },
    /// Some taps outside (they read 0).
    Border { x0: i32, y0: i32, wx: u32, wy: u32 },
    /// All taps outside.
    Outside,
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

/// Quantises a row of map values into `q`.
#[inline(always)]
fn quantize_row(m: &[f32], lim: f32, q: &mut [i32]) {
    for (q, &m) in q.iter_mut().zip(m) {
        *q = quantize(m, lim);
    }
}

/// Which case a quantised source position `(xs, ys)` (1/256 px) falls in.
#[inline(always)]
fn classify(xs: i32, ys: i32, sw: usize, sh: usize) -> Src {
    let (x0, y0) = (xs >> FRAC_BITS, ys >> FRAC_BITS);
    let (wx, wy) = (
        (xs & (ONE as i32 - 1)) as u32,
        (ys & (ONE as i32 - 1)) as u32,
    );
    // Negative values wrap to huge unsigned ones, so one comparison per axis tests both ends.
    if (x0 as u32 as usize) + 1 < sw && (y0 as u32 as usize) + 1 < sh {
        Src::Inside {
            ofs: y0 as usize * sw + x0 as usize,
            wx,
            wy,
        }
    } else if x0 >= -1 && y0 >= -1 && (x0 as i64) < sw as i64 && (y0 as i64) < sh as i64 {
        Src::Border { x0, y0, wx, wy }
    } else {
        Src::Outside
    }
}


/// Remaps into `out` (`C` channels) over row bands in parallel; `fill_row(i, xs, ys)` writes the
/// quantised source positions of the output pixels `i..i + width` (one row).
fn run<T: RemapSample, const C: usize>(
    src: &[T],
    sw: usize,
    sh: usize,
    out: &mut [T],
    width: usize,
    fill_row: &(impl Fn(usize, &mut [i32], &mut [i32]) + Sync),
) {
    let rows = out.len() / (width * C).max(1);
    if rows == 0 || width == 0 {
        return;
    }
    let bands = crate::par::threads().min(rows / 16).max(1);
    let stride = sw * C;
    let band = |first_row: usize, dst: &mut [T]| {
        let (mut xs, mut ys) = (vec![0i32; width], vec![0i32; width]);
        for (r, dst_row) in dst.chunks_exact_mut(width * C).enumerate() {
            fill_row((first_row + r) * width, &mut xs, &mut ys);
            for ((px, &qx), &qy) in dst_row.chunks_exact_mut(C).zip(&xs).zip(&ys) {
                match classify(qx, qy, sw, sh) {
                    Src::Inside { ofs, wx, wy } => {
                        let o = ofs * C;
                        let (r0, r1) = (&src[o..o + 2 * C], &src[o + stride..o + stride + 2 * C]);
                        for c in 0..C {
                            px[c] = T::blend(r0[c], r0[C + c], r1[c], r1[C + c], wx, wy);
                        }
                    }
                    Src::Border { x0, y0, wx, wy } => {
                        let tap = |x: i32, y: i32, c: usize| {
                            if x >= 0 && y >= 0 && (x as usize) < sw && (y as usize) < sh {
                                src[(y as usize * sw + x as usize) * C + c]
                            } else {
                                T::ZERO
                            }
                        };
                        for (c, out) in px.iter_mut().enumerate() {
                            *out = T::blend(
                                tap(x0, y0, c),
                                tap(x0 + 1, y0, c),
                                tap(x0, y0 + 1, c),
                                tap(x0 + 1, y0 + 1, c),
                                wx,
                                wy,
                            );
                        }
                    }
                    Src::Outside => px.fill(T::ZERO),
                }
            }
        }
    };
    if bands == 1 {
        band(0, out);
        return;
    }
    // Small bands handed out on demand (work stealing) rather than one per thread: on a loaded
    // machine a descheduled thread would otherwise hold up the whole remap.
    const BAND_ROWS: usize = 16;
    crate::par::par_rows(out, BAND_ROWS * width * C, |b, dst| band(b * BAND_ROWS, dst));
}

fn dispatch<T: RemapSample>(
    src: &[T],
    sw: usize,
    sh: usize,
    channels: usize,
    out: &mut [T],
    width: usize,
    fill_row: &(impl Fn(usize, &mut [i32], &mut [i32]) + Sync),
) -> Result<()> {
    match channels {
        1 => run::<T, 1>(src, sw, sh, out, width, fill_row),
        2 => run::<T, 2>(src, sw, sh, out, width, fill_row),
        3 => run::<T, 3>(src, sw, sh, out, width, fill_row),
        4 => run::<T, 4>(src, sw, sh, out, width, fill_row),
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
    let n = map_x.len();
    if map_y.len() != n || width == 0 || !n.is_multiple_of(width as usize) {
        return Err(Error::Mismatch(format!(
            "remap maps hold {n} x and {} y values, which is not a whole number of rows of {width} pixels each",
            map_y.len()
        )));
    }
    let (sw, sh) = (sw as usize, sh as usize);
    check_src(src, sw, sh, channels)?;
    let mut out = vec![T::ZERO; n * channels];
    let (w, lx, ly) = (width as usize, sw as f32 + 1.0, sh as f32 + 1.0);
    dispatch(src, sw, sh, channels, &mut out, w, &|i, xs, ys| {
        quantize_row(&map_x[i..i + w], lx, xs);
        quantize_row(&map_y[i..i + w], ly, ys);
    })?;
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
    let out = remap_slice(
        src.as_raw(),
        src.width(),
        src.height(),
        P::CHANNEL_COUNT as usize,
        maps,
    )?;
    Ok(ImageBuffer::from_raw(maps.width, maps.height, out)
        .expect("remap output has the maps' size"))
}

/// Remap maps precomputed for one source size: source positions quantised to 1/256 px, 8 bytes
/// per output pixel. Build once per rig and size, apply to every frame.
#[derive(Debug, Clone)]
pub struct RemapTable {
    width: u32,
    height: u32,
    src_width: u32,
    src_height: u32,
    xs: Vec<i32>,
    ys: Vec<i32>,
}

impl RemapTable {
    /// Precomputes `maps` for sources of `src_width × src_height` pixels.
    pub fn new(maps: &RemapMaps, src_width: u32, src_height: u32) -> Result<Self> {
        let n = check_maps(maps)?;
        if src_width as u64 * src_height as u64 > u32::MAX as u64 {
            return Err(Error::invalid(
                "src size",
                format!("{src_width}x{src_height} has more than 2³² pixels"),
            ));
        }
        let (lx, ly) = (src_width as f32 + 1.0, src_height as f32 + 1.0);
        let mut xs = vec![0; n];
        let mut ys = vec![0; n];
        quantize_row(&maps.map_x, lx, &mut xs);
        quantize_row(&maps.map_y, ly, &mut ys);
        Ok(RemapTable {
            width: maps.width,
            height: maps.height,
            src_width,
            src_height,
            xs,
            ys,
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
        let (sw, sh) = (self.src_width as usize, self.src_height as usize);
        check_src(src, sw, sh, channels)?;
        let mut out = vec![T::ZERO; self.xs.len() * channels];
        let (w, txs, tys) = (self.width as usize, &self.xs, &self.ys);
        dispatch(src, sw, sh, channels, &mut out, w, &|i, xs, ys| {
            xs.copy_from_slice(&txs[i..i + w]);
            ys.copy_from_slice(&tys[i..i + w]);
        })?;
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
        RemapMaps {
            width: w,
            height: h,
            src_width: 160,
            src_height: 120,
            map_x: mx,
            map_y: my,
        }
    }

    /// Property (c): remapping a smooth image by a known affine map matches the analytic
    /// function at the mapped points: 8-bit within 1.5 levels max / 0.6 RMS (two roundings plus
    /// bilinear error h²/8·|I''| ≈ 0.3), f32 within 0.35 max.
    #[test]
    fn affine_remap_of_smooth_image_matches_analytic() {
        let src8 = GrayImage::from_fn(160, 120, |x, y| {
            Luma([smooth(x as f64, y as f64).round() as u8])
        });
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
        assert!(
            max8 < 1.5 && rms < 0.6 && maxf < 0.35,
            "u8 max {max8} rms {rms}, f32 max {maxf}"
        );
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
            let want = if x + 3 < w && y >= 2 {
                src.get_pixel(x + 3, y - 2)[0]
            } else {
                0
            };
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
            Rgb([
                g0.get_pixel(x, y)[0],
                g1.get_pixel(x, y)[0],
                g2.get_pixel(x, y)[0],
            ])
        });
        let g16 = ImageBuffer::<Luma<u16>, Vec<u16>>::from_fn(160, 120, |x, y| {
            Luma([g0.get_pixel(x, y)[0] as u16 * 257])
        });
        let mut maps = affine_maps(150, 110);
        // Push part of the output over the border so both code paths are compared.
        maps.map_x.iter_mut().for_each(|v| *v = *v * 1.3 - 12.0);
        let (o0, o1, o2) = (
            remap(&g0, &maps).unwrap(),
            remap(&g1, &maps).unwrap(),
            remap(&g2, &maps).unwrap(),
        );
        let orgb = remap(&rgb, &maps).unwrap();
        let o16 = remap(&g16, &maps).unwrap();
        for (x, y, p) in orgb.enumerate_pixels() {
            assert_eq!(
                p.0,
                [
                    o0.get_pixel(x, y)[0],
                    o1.get_pixel(x, y)[0],
                    o2.get_pixel(x, y)[0]
                ],
                "({x}, {y})"
            );
            let q = (o16.get_pixel(x, y)[0] as f64 / 257.0).round() as i32;
            assert!((q - o0.get_pixel(x, y)[0] as i32).abs() <= 1, "({x}, {y})");
        }
        assert!(o0.pixels().any(|p| p[0] == 0) && o0.pixels().filter(|p| p[0] != 0).count() > 5000);
        let table = RemapTable::new(&maps, 160, 120).unwrap();
        assert_eq!(table.apply(&rgb).unwrap(), orgb);
        assert_eq!(table.apply(&g16).unwrap(), o16);
        let e = table
            .apply(&GrayImage::new(100, 100))
            .unwrap_err()
            .to_string();
        assert!(e.contains("100x100") && e.contains("160x120"), "{e}");
    }
}

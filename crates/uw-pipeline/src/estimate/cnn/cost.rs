//! A learned matcher's cost: the network's features on crops around the target mask's box and
//! the dense cost volume of the box ([`CnnEstimator::costs`]), each pixel over its own window.

use crate::error::Result;
use image::GrayImage;
use uw_core::error::Error as CoreError;
use uw_core::stereo::Standardiser;
use uw_core::stereo::decide::CostBox;
use uw_gpu::{Backend, CostVolumeSpec, Direction, DisparityRange, Similarity, Tensor};

use super::CnnEstimator;
use crate::estimate::MatchPair;

/// Cost volume of two feature maps with `similarity` over a global range (CPU reference).
pub fn cost_volume_of(
    similarity: &Similarity,
    left: &Tensor,
    right: &Tensor,
    min_disparity: i32,
    num_disparities: u32,
) -> Result<uw_gpu::CostVolume> {
    if num_disparities == 0 {
        return Err(CoreError::invalid("num_disparities", "must be at least 1").into());
    }
    let max = i64::from(min_disparity) + i64::from(num_disparities) - 1;
    let max = i32::try_from(max).map_err(|_| {
        CoreError::invalid(
            "num_disparities",
            format!("{num_disparities} from {min_disparity} overflows"),
        )
    })?;
    let spec = CostVolumeSpec {
        similarity: similarity.clone(),
        range: DisparityRange::Global { min: min_disparity, max },
        direction: Direction::LeftToRight,
    };
    uw_gpu::cpu::cost_volume(left, right, &spec)
        .map_err(|e| crate::Error::invalid("features", e.to_string()))
}

/// Columns `[x0, x0 + w)`, rows `[y0, y0 + h)` of `img` as a `[1, 1, h, w]` tensor, mapped
/// by `norm` (the statistics of the whole image).
pub(super) fn crop_tensor(
    img: &GrayImage,
    norm: &Standardiser,
    x0: usize,
    y0: usize,
    w: usize,
    h: usize,
) -> Tensor {
    let iw = img.width() as usize;
    let raw = img.as_raw();
    let lut = norm.lut();
    let mut data = Vec::with_capacity(w * h);
    for y in 0..h {
        data.extend(raw[(y0 + y) * iw + x0..][..w].iter().map(|&v| lut[v as usize]));
    }
    Tensor::new([1, 1, h, w], data).expect("h*w values")
}

/// Rows `[a, b)` of a `[1, C, H, W]` map.
fn rows(t: &Tensor, a: usize, b: usize) -> Tensor {
    let [_, c, h, w] = t.shape();
    if (a, b) == (0, h) {
        return t.clone();
    }
    let mut data = Vec::with_capacity(c * (b - a) * w);
    for ch in 0..c {
        data.extend_from_slice(&t.data()[(ch * h + a) * w..(ch * h + b) * w]);
    }
    Tensor::new([1, c, b - a, w], data).expect("c*(b-a)*w values")
}

/// Copies `src` (`[1, C, h, sw]`) into columns `[x0, x0 + sw)` of a zero `[1, C, h, w]` map.
fn embed(src: &Tensor, w: usize, x0: usize) -> Tensor {
    let [_, c, h, sw] = src.shape();
    if (sw, x0) == (w, 0) {
        return src.clone();
    }
    let mut out = Tensor::zeros([1, c, h, w]);
    let (s, d) = (src.data(), out.data_mut());
    for ch in 0..c {
        for y in 0..h {
            d[(ch * h + y) * w + x0..][..sw].copy_from_slice(&s[(ch * h + y) * sw..][..sw]);
        }
    }
    out
}

/// Bounding box `[x0, x1) x [y0, y1)` of the mask (the image without one); `None` if empty.
fn mask_box(mask: Option<&GrayImage>, w: usize, h: usize) -> Option<[usize; 4]> {
    let Some(m) = mask else {
        return Some([0, w, 0, h]);
    };
    let (mut x0, mut x1, mut y0, mut y1) = (usize::MAX, 0, usize::MAX, 0);
    for (x, y, p) in m.enumerate_pixels() {
        if p.0[0] != 0 {
            let (x, y) = (x as usize, y as usize);
            (x0, x1, y0, y1) = (x0.min(x), x1.max(x + 1), y0.min(y), y1.max(y + 1));
        }
    }
    (x1 > x0).then_some([x0, x1, y0, y1])
}

impl CnnEstimator {
    /// The network's features on the crops (see the module documentation of `estimate::cnn`)
    /// and the dense costs of the mask's box (lower is better, `+inf` outside each pixel's
    /// window); `None` when nothing is searched. Errors name mismatched inputs.
    pub fn costs(&self, pair: &MatchPair<'_>) -> Result<Option<CostBox>> {
        let (w, h) = (pair.left.width() as usize, pair.left.height() as usize);
        if pair.right.dimensions() != pair.left.dimensions() {
            return Err(CoreError::Mismatch(format!(
                "left image is {}x{} but right is {}x{}; rectify both with the same rig",
                w,
                h,
                pair.right.width(),
                pair.right.height()
            ))
            .into());
        }
        if let Some(m) = pair.mask
            && m.dimensions() != pair.left.dimensions()
        {
            return Err(CoreError::Mismatch(format!(
                "mask is {}x{}, images are {w}x{h}",
                m.width(),
                m.height()
            ))
            .into());
        }
        if let Some(b) = pair.bounds
            && ((b.width as usize, b.height as usize) != (w, h)
                || b.lo.len() != w * h
                || b.hi.len() != w * h)
        {
            return Err(CoreError::Mismatch(format!(
                "disparity bounds are {}x{} but the images are {w}x{h}; make the bounds for the rectified images",
                b.width, b.height
            )).into());
        }
        let (lo, n) = pair.searched_range();
        if n == 0 || w == 0 || h == 0 {
            return Ok(None);
        }
        if n as usize > uw_gpu::cost::MAX_DISPARITIES {
            return Err(CoreError::invalid(
                "num_disparities",
                format!("{n} is above {}; narrow the depth range", uw_gpu::cost::MAX_DISPARITIES),
            )
            .into());
        }
        let Some([x0, x1, y0, y1]) = mask_box(pair.mask, w, h) else {
            return Ok(None);
        };
        let (bw, bh) = (x1 - x0, y1 - y0);
        let hi = i64::from(lo) + i64::from(n) - 1;
        // Each box pixel's window, absolute disparities.
        let mut win = Vec::with_capacity(bw * bh);
        let (mut used_lo, mut used_hi) = (i64::MAX, i64::MIN);
        for y in y0..y1 {
            for x in x0..x1 {
                let (mut a, mut b) = (i64::from(lo), hi.min(x as i64));
                if let Some(bd) = pair.bounds {
                    let (l, u) = (bd.lo[y * w + x], bd.hi[y * w + x]);
                    if l <= u {
                        a = a.max(l.floor() as i64);
                        b = b.min(u.ceil() as i64);
                    } else {
                        b = a - 1;
                    }
                }
                if a <= b {
                    used_lo = used_lo.min(a);
                    used_hi = used_hi.max(b);
                }
                win.push((a, b));
            }
        }
        if used_lo > used_hi {
            return Ok(None);
        }
        // Crops: left box + radius; right box shifted by the disparities used, + radius.
        let r = match (self.crop, self.radius) {
            (true, Some(r)) => r as i64,
            _ => i64::MAX / 4,
        };
        let clip = |v: i64, max: usize| v.clamp(0, max as i64) as usize;
        let (cy0, cy1) = (clip(y0 as i64 - r, h), clip(y1 as i64 + r, h));
        let (lx0, lx1) = (clip(x0 as i64 - r, w), clip(x1 as i64 + r, w));
        // d <= x keeps x0 - used_hi >= 0 below x1 - used_lo: the right crop is never empty.
        let (rx0, rx1) = (clip(x0 as i64 - used_hi - r, w), clip(x1 as i64 - used_lo + r, w));
        let (ux0, ux1) = (lx0.min(rx0), lx1.max(rx1));
        let (uw, ch) = (ux1 - ux0, cy1 - cy0);
        let lt = crop_tensor(pair.left, &Standardiser::of(pair.left), lx0, cy0, lx1 - lx0, ch);
        let rt = crop_tensor(pair.right, &Standardiser::of(pair.right), rx0, cy0, rx1 - rx0, ch);
        let (fl, fr) = self.with_extractor(|x| Ok((x.extract(&lt)?, x.extract(&rt)?)))?;
        let (fl, fr) = (embed(&fl, uw, lx0 - ux0), embed(&fr, uw, rx0 - ux0));
        // The cost of row y reads row y of both feature maps only, so the box's rows split into
        // bands that run on the shared pool (the CPU reference is one thread per call; each
        // entry is computed alone, so the bands give the same bits as one call). On wgpu the
        // device takes the whole box at once.
        let n = n as usize;
        let bands: Vec<(usize, usize)> = if self.backend == Backend::Wgpu {
            vec![(0, bh)]
        } else {
            let step = bh.div_ceil(4 * uw_core::par::threads().max(1)).max(1);
            (0..bh).step_by(step).map(|a| (a, (a + step).min(bh))).collect()
        };
        let band_cost = |&(ya, yb): &(usize, usize)| -> Result<Vec<f32>> {
            let bandh = yb - ya;
            // Per-pixel ranges over the band of the union crop: the box pixels' windows, none
            // elsewhere.
            let (mut dmin, mut dmax) = (vec![0i32; uw * bandh], vec![-1i32; uw * bandh]);
            for y in 0..bandh {
                for x in x0..x1 {
                    let (a, b) = win[(ya + y) * bw + x - x0];
                    if a <= b {
                        (dmin[y * uw + x - ux0], dmax[y * uw + x - ux0]) = (a as i32, b as i32);
                    }
                }
            }
            let spec = CostVolumeSpec {
                similarity: self.net.similarity.clone(),
                range: DisparityRange::PerPixel { min: dmin, max: dmax },
                direction: Direction::LeftToRight,
            };
            let r0 = y0 - cy0 + ya;
            let (bl, br) = (rows(&fl, r0, r0 + bandh), rows(&fr, r0, r0 + bandh));
            let vol = if self.backend == Backend::Wgpu {
                self.with_extractor(|x| x.cost_volume(&bl, &br, &spec))?
            } else {
                uw_gpu::cpu::cost_volume(&bl, &br, &spec).map_err(|e| {
                    crate::Error::from_gpu("features", "cost volume", Backend::Cpu, e)
                })?
            };
            let mut cost = vec![f32::INFINITY; bandh * bw * n];
            for y in 0..bandh {
                for x in 0..bw {
                    let (a, b) = win[(ya + y) * bw + x];
                    if a > b {
                        continue;
                    }
                    let src = vol.pixel(x0 + x - ux0, y);
                    let dst = &mut cost[(y * bw + x) * n..][..n];
                    let k0 = (a - i64::from(lo)) as usize;
                    let len = (b - a + 1) as usize;
                    dst[k0..k0 + len].copy_from_slice(&src[..len]);
                }
            }
            Ok(cost)
        };
        let parts = uw_core::par::par_map(&bands, band_cost);
        let mut cost = Vec::with_capacity(bw * bh * n);
        for p in parts {
            cost.extend(p?);
        }
        Ok(Some(CostBox::new(x0, y0, bw, bh, lo, n, cost)?))
    }
}

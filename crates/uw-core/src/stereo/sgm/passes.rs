//! The 8- and 4-path aggregation: a downward and an upward pass over the rows (the four paths
//! arriving from above, and their mirror images), run in parallel, that meet half way and
//! decide each row from their summed path costs; the pass compiled for each vector level, and
//! the `S` volume kept between calls.

use super::decider::Decider;
use super::path_update::fused;
use super::row_costs::cost_row_at;
use super::{BIG, Pass, SgmParams};
use crate::stereo::simd::SimdLevel;
use std::ops::Range;

/// One aggregation pass: the four paths arriving from above (`down`: left-to-right, top-left,
/// top, top-right; only the first and third with 4 paths) or their mirror images from below.
/// Rows are visited in the pass's order, each row in the order of its horizontal path, so every
/// predecessor is ready; the costs of a row are computed when it is reached (no cost volume).
/// `sink(y, S_row)` receives each row's summed path costs `S_row[x·dp + d]`.
#[inline(always)]
fn run_pass<const SIMD: bool>(
    p: &Pass,
    down: bool,
    st: &mut PassState,
    steps: Range<usize>,
    sink: &mut dyn FnMut(usize, &[u16]),
) {
    if p.eight {
        run_pass_n::<SIMD, 4>(p, down, st, steps, sink)
    } else {
        run_pass_n::<SIMD, 2>(p, down, st, steps, sink)
    }
}

/// The path state a pass carries from row to row, so that a pass can stop after some rows and
/// resume where it stopped (the two passes of [`aggregate_and_decide`] meet half way).
struct PassState {
    prev: Vec<u16>,
    cur: Vec<u16>,
    prev_min: Vec<u16>,
    cur_min: Vec<u16>,
    h_prev: Vec<u16>,
    h_cur: Vec<u16>,
    big: Vec<u16>,
    cost: Vec<u8>,
    srow: Vec<u16>,
    planes: Vec<u8>,
}

impl PassState {
    fn new(p: &Pass) -> Self {
        let (w, dp) = (p.roi.w, p.dp);
        let stride = dp + 2;
        // Paths from the previous row: vertical and two diagonals with 8 paths, vertical with 4.
        let nd = if p.eight { 3 } else { 1 };
        PassState {
            prev: vec![BIG; nd * w * stride],
            cur: vec![BIG; nd * w * stride],
            prev_min: vec![0u16; nd * w],
            cur_min: vec![0u16; nd * w],
            h_prev: vec![BIG; stride],
            h_cur: vec![BIG; stride],
            big: vec![BIG; stride],
            cost: vec![0u8; w * dp],
            srow: vec![0u16; w * dp],
            planes: Vec::new(),
        }
    }
}

/// [`run_pass`] with `N − 1` paths from the previous row (dx = 0, 1, −1) and the horizontal one.
#[inline(always)]
#[allow(unsafe_code)]
fn run_pass_n<const SIMD: bool, const N: usize>(
    p: &Pass,
    down: bool,
    st: &mut PassState,
    steps: Range<usize>,
    sink: &mut dyn FnMut(usize, &[u16]),
) {
    let (w, h, dp, d_n, p1) = (p.roi.w, p.roi.h, p.dp, p.d_n, p.p1);
    let stride = dp + 2;
    // dx of the predecessor on the previous row, for the vertical and diagonal paths.
    const DX: [isize; 3] = [0, 1, -1];
    let nd = N - 1;
    let PassState { prev, cur, prev_min, cur_min, h_prev, h_cur, big, cost, srow, planes } = st;
    let p2_of = |a: u8, b: u8| p.p2_table[a.abs_diff(b) as usize];
    for step_i in steps.start.min(h)..steps.end.min(h) {
        let y = if down { step_i } else { h - 1 - step_i };
        let py = if down { y.wrapping_sub(1) } else { y + 1 };
        cost_row_at::<SIMD>(p, y, cost, planes);
        let mut h_min = 0u16;
        for i in 0..w {
            let x = if down { i } else { w - 1 - i };
            let c = &cost[x * dp..][..dp];
            let acc = &mut srow[x * dp..][..dp];
            let here = p.img[y * w + x];
            let mut preds = [big.as_ptr(); N];
            let mut mins = [0u16; N];
            let mut p2s = [0u16; N];
            let mut outs = [h_cur.as_mut_ptr(); N];
            if i > 0 {
                let px = if down { x - 1 } else { x + 1 };
                (preds[0], mins[0], p2s[0]) =
                    (h_prev.as_ptr(), h_min, p2_of(here, p.img[y * w + px]));
            }
            for k in 0..nd {
                let px = x as isize - DX[k];
                outs[k + 1] = cur[(k * w + x) * stride..][..stride].as_mut_ptr();
                if step_i > 0 && px >= 0 && px < w as isize {
                    let px = px as usize;
                    preds[k + 1] = prev[(k * w + px) * stride..][..stride].as_ptr();
                    mins[k + 1] = prev_min[k * w + px];
                    p2s[k + 1] = p2_of(here, p.img[py * w + px]);
                }
            }
            // SAFETY: every pointer comes from a bounds-checked slice of `stride` entries; the
            // outputs (h_cur and row x of each direction in `cur`) are disjoint from each other
            // and from the inputs (`h_prev`, `prev`, `big`).
            let ms = unsafe { fused::<SIMD, N>(c, preds, mins, p1, p2s, outs, acc, true, d_n) };
            h_min = ms[0];
            for k in 0..nd {
                cur_min[k * w + x] = ms[k + 1];
            }
            std::mem::swap(h_prev, h_cur);
        }
        sink(y, srow);
        std::mem::swap(prev, cur);
        std::mem::swap(prev_min, cur_min);
    }
}

/// [`run_pass`] compiled for AVX2 (and hardware popcount for the costs).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,popcnt")]
fn run_pass_avx2(
    p: &Pass,
    down: bool,
    st: &mut PassState,
    steps: Range<usize>,
    sink: &mut dyn FnMut(usize, &[u16]),
) {
    run_pass::<true>(p, down, st, steps, sink)
}

/// [`run_pass`] with the AVX2 path updates and the costs' popcounts by AVX-512 `vpopcntq`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,popcnt,avx512f,avx512vl,avx512bw,avx512vpopcntdq")]
fn run_pass_avx512(
    p: &Pass,
    down: bool,
    st: &mut PassState,
    steps: Range<usize>,
    sink: &mut dyn FnMut(usize, &[u16]),
) {
    run_pass::<true>(p, down, st, steps, sink)
}

/// A pass with the widest vector unit the CPU has and `level` allows.
#[allow(unsafe_code)]
fn pass_dispatch(
    p: &Pass,
    down: bool,
    level: SimdLevel,
    st: &mut PassState,
    steps: Range<usize>,
    sink: &mut dyn FnMut(usize, &[u16]),
) {
    #[cfg(target_arch = "x86_64")]
    if level.allows(SimdLevel::Avx512) {
        // SAFETY: the CPU supports the features `run_pass_avx512` is compiled for.
        return unsafe { run_pass_avx512(p, down, st, steps, sink) };
    }
    #[cfg(target_arch = "x86_64")]
    if level.allows(SimdLevel::Avx2) {
        // SAFETY: the CPU supports the features `run_pass_avx2` is compiled for.
        return unsafe { run_pass_avx2(p, down, st, steps, sink) };
    }
    let _ = level;
    run_pass::<false>(p, down, st, steps, sink)
}

/// Runs the downward and the upward pass in parallel with one shared `S` volume: in a first
/// phase each pass stores the row sums of its first half of the rows (the downward pass the top
/// half, the upward pass the bottom half); in a second phase each resumes where it stopped and
/// decides the rows of its second half from its own sums plus the other pass's stored ones. So
/// only one `S` volume is ever held and no separate decision sweep is needed. The phases are
/// two `join`s on the shared pool, which never block each other (a pool of one thread runs them
/// one after the other with the same result). Returns the sub-pixel disparity and confidence of
/// every ROI pixel.
pub(super) fn aggregate_and_decide(
    p: &Pass,
    params: &SgmParams,
    level: SimdLevel,
) -> (Vec<f32>, Vec<f32>) {
    let (w, h) = (p.roi.w, p.roi.h);
    let mid = h / 2;
    let row_len = w * p.dp;
    let mut s_buf = take_volume(h * row_len);
    let s = &mut s_buf[..h * row_len];
    let mut sub = vec![f32::INFINITY; w * h];
    let mut conf = vec![0f32; w * h];
    let (s_top, s_bot) = s.split_at_mut(mid * row_len);
    let (sub_top, sub_bot) = sub.split_at_mut(mid * w);
    let (conf_top, conf_bot) = conf.split_at_mut(mid * w);
    let (mut down, mut up) = (PassState::new(p), PassState::new(p));
    crate::par::join(
        || {
            pass_dispatch(p, true, level, &mut down, 0..mid, &mut |y, srow| {
                s_top[y * row_len..][..row_len].copy_from_slice(srow)
            })
        },
        || {
            pass_dispatch(p, false, level, &mut up, 0..h - mid, &mut |y, srow| {
                s_bot[(y - mid) * row_len..][..row_len].copy_from_slice(srow)
            })
        },
    );
    let (s_top, s_bot) = (&*s_top, &*s_bot);
    crate::par::join(
        || {
            let mut dec = Decider::new(w, p.d_n, level);
            pass_dispatch(p, true, level, &mut down, mid..h, &mut |y, srow| {
                let oy = y - mid;
                let o = &s_bot[oy * row_len..][..row_len];
                dec.row(
                    srow,
                    o,
                    &p.win[y * w..][..w],
                    p.dp,
                    p.d_min,
                    params,
                    &mut sub_bot[oy * w..][..w],
                    &mut conf_bot[oy * w..][..w],
                );
            })
        },
        || {
            let mut dec = Decider::new(w, p.d_n, level);
            pass_dispatch(p, false, level, &mut up, h - mid..h, &mut |y, srow| {
                let o = &s_top[y * row_len..][..row_len];
                dec.row(
                    srow,
                    o,
                    &p.win[y * w..][..w],
                    p.dp,
                    p.d_min,
                    params,
                    &mut sub_top[y * w..][..w],
                    &mut conf_top[y * w..][..w],
                );
            })
        },
    );
    give_volume(s_buf);
    (sub, conf)
}

/// Largest `S` volume kept between calls (entries of u16: 256 MiB).
const KEEP_VOLUME: usize = 128 << 20;

/// The `S` volume of the last call, kept for the next one (as OpenCV's `StereoSGBM` keeps its
/// buffer): a fresh 78 MB volume (640x480x128) costs ~20 k page faults, a sizeable share of a
/// whole match.
static VOLUME: std::sync::Mutex<Vec<u16>> = std::sync::Mutex::new(Vec::new());

/// A volume of at least `n` entries. Its content is stale: every row is written before it is read.
fn take_volume(n: usize) -> Vec<u16> {
    let mut v = std::mem::take(&mut *VOLUME.lock().unwrap_or_else(|e| e.into_inner()));
    if v.len() < n {
        v = vec![0; n];
    }
    v
}

fn give_volume(v: Vec<u16>) {
    if v.len() <= KEEP_VOLUME {
        *VOLUME.lock().unwrap_or_else(|e| e.into_inner()) = v;
    }
}

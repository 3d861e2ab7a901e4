//! Checkerboard (chessboard) inner-corner detection with sub-pixel refinement, built to survive
//! underwater images: blur (Gaussian σ up to ~2 px), sensor noise, uneven light (vignetting,
//! backscatter gradients) and partly visible boards, which are rejected with a reason.
//!
//! # Method
//!
//! 1. **Saddle response** at several scales σ: with `L = G_σ * I`, the scale-normalised negative
//!    Hessian determinant `R = σ⁴ (L_xy² − L_xx L_yy)` is large and positive at X-junctions
//!    (for an ideal junction of contrast `C` blurred to total scale `t`, `R(0) = σ⁴ C² / (π² t⁴)`)
//!    and negative at blobs. The per-pixel maximum over scales is non-max suppressed.
//! 2. **Circle test** (contrast-normalised, so insensitive to uneven light): on a circle around each
//!    candidate the intensity must cross its mean exactly four times, the crossings must form two
//!    straight lines through the candidate (opposite crossings π apart) and the bright/dark arcs
//!    must differ by more than [`DetectOptions::min_contrast`]. The two lines are the board's edge
//!    directions at that corner.
//! 3. **Grid growing** from seeds (strongest candidates first): a seed's neighbours are the nearest
//!    candidates along its edge lines whose own lines agree, connected by a real black/white edge
//!    (intensity differs across the segment joining them). The grid then grows by linear and
//!    parallelogram prediction, accepting the nearest unused candidate within 30% of the local
//!    grid step. The largest grid over all seeds wins.
//! 4. **Consistency**: the grid must be a full rectangle of exactly `cols × rows` corners (either
//!    way round); smaller grids are reported as an incomplete board, larger ones as a wrong
//!    pattern size.
//! 5. **Sub-pixel refinement** (the gradient-orthogonality condition of OpenCV's `cornerSubPix`):
//!    every image gradient `g(q)` near a corner `c` is orthogonal to `q − c` (it lies on an edge
//!    through `c` or in a flat region), so `c = (Σ w g gᵀ)⁻¹ Σ w g gᵀ q`, iterated with a Gaussian
//!    window `w` re-centred on `c`. Symmetric blur does not bias this estimate.
//!
//! # Ordering
//!
//! Corners are returned row-major over the `cols × rows` inner-corner grid (`cols` per row). The
//! grid axes are chosen so that the board is seen non-mirrored: going from the first to the last
//! corner of a row and then down the columns turns clockwise in the image (x right, y down), as
//! reading order does on an upright board. That leaves a 180° ambiguity, resolved as follows:
//!
//! - If `cols + rows` is odd (e.g. 9×6), a 180° turn swaps the colours of the squares, so the
//!   ordering is tied to the physical board: the first corner is the one whose grid cell (the square
//!   between corners `(0,0)`, `(1,0)`, `(0,1)`, `(1,1)`) is **dark**. On an upright board printed
//!   like OpenCV's pattern (top-left square black) this is the top-left inner corner, and it is the
//!   same physical corner in every view, left and right alike, whatever the board's rotation.
//! - If `cols + rows` is even, the board is symmetric under a 180° turn (and under 90° turns when
//!   square), so the first corner is, among the candidates consistent with the rule above, the one
//!   nearest the image's top-left pixel. This is consistent between the two images of a stereo
//!   pair unless the board is turned by about ±45° or 135° in the image.

use image::{GrayImage, ImageBuffer, Luma};
use nalgebra::{Matrix2, Vector2};
use std::collections::HashMap;

/// A single-channel float image (intensities in grey levels of the 8-bit input, 0..=255).
type GrayF32 = ImageBuffer<Luma<f32>, Vec<f32>>;

/// Tuning of [`detect_checkerboard`]. The defaults suit 8-bit images from 320×240 up to a few
/// megapixels with squares at least ~10 px wide.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectOptions {
    /// Gaussian scales σ (pixels) of the saddle response. Larger scales help with blur and noise,
    /// smaller ones with small squares.
    pub scales: Vec<f64>,
    /// Smallest difference (grey levels) between the bright and the dark arcs around a corner, and
    /// half of it across a board edge. Below it a candidate corner is not trusted.
    pub min_contrast: f32,
    /// How many of the strongest saddle-response maxima are examined (bounds the run time on
    /// cluttered or noisy images).
    pub max_candidates: usize,
    /// Half-size of the sub-pixel refinement window in pixels; `None` picks half the local grid
    /// step (so the window holds no other corner), clamped to 3..=20.
    pub refine_half_window: Option<usize>,
    /// How many seed corners are tried before giving up.
    pub max_seeds: usize,
}

impl Default for DetectOptions {
    fn default() -> Self {
        DetectOptions {
            scales: vec![1.0, 2.0, 3.5],
            min_contrast: 12.0,
            max_candidates: 3000,
            refine_half_window: None,
            max_seeds: 40,
        }
    }
}

/// Detected inner corners of a `cols × rows` checkerboard.
#[derive(Debug, Clone, PartialEq)]
pub struct Corners {
    /// Inner corners per row and per column: `(cols, rows)`.
    pub pattern: (usize, usize),
    /// Sub-pixel corner positions (pixel-centre convention: `(0, 0)` is the centre of the top-left
    /// pixel), row-major: index `row * cols + col`. See the module docs for the ordering rule.
    pub points: Vec<Vector2<f64>>,
}

impl Corners {
    /// The corner at grid column `col` (`0..cols`) and row `row` (`0..rows`).
    pub fn at(&self, col: usize, row: usize) -> Vector2<f64> {
        self.points[row * self.pattern.0 + col]
    }
}

/// Why no checkerboard was returned; each message says what to change.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DetectFailure {
    /// The arguments cannot describe a detectable board.
    #[error("invalid input: {0}")]
    InvalidInput(String),
    /// The image has almost no intensity range.
    #[error(
        "image too dark / low contrast (grey levels {low}..{high} between the 1st and 99th \
         percentile): increase exposure or light, or check the lens is uncovered"
    )]
    LowContrast {
        /// 1st percentile grey level.
        low: u8,
        /// 99th percentile grey level.
        high: u8,
    },
    /// Nothing resembling a checkerboard grid was found.
    #[error(
        "no checkerboard structure found ({candidates} corner-like points, no grid of 2x2 or \
         more): is a board in view and in focus?"
    )]
    NoStructure {
        /// Number of points that passed the corner test.
        candidates: usize,
    },
    /// A grid was found but it has fewer corners than the pattern.
    #[error(
        "found {found} of {expected} corners (a {grid_cols}x{grid_rows} grid): is the board \
         fully visible, in focus and evenly lit?"
    )]
    Incomplete {
        /// Corners in the largest grid found.
        found: usize,
        /// `cols * rows`.
        expected: usize,
        /// Extent of the grid found (it may have holes).
        grid_cols: usize,
        /// Extent of the grid found.
        grid_rows: usize,
    },
    /// A complete grid of the pattern's size was found but its outer corners are collinear, so
    /// it has no orientation: it is not the image of a board.
    #[error(
        "the {grid_cols}x{grid_rows} corner grid found has collinear outer corners (no \
         orientation): it is not a board; is the board seen edge-on, or the image synthetic?"
    )]
    DegenerateGrid {
        /// Extent of the grid found.
        grid_cols: usize,
        /// Extent of the grid found.
        grid_rows: usize,
    },
    /// A grid larger than the pattern was found, with holes: points that are not inner
    /// corners joined it, or the pattern size is wrong.
    #[error(
        "found {found} corner-like points in a {grid_cols}x{grid_rows} grid, larger than the \
         {cols}x{rows} pattern and with holes: check the pattern size (inner corners, squares \
         minus one) and that nothing checker-like (a shadow edge, a second pattern) touches the \
         board"
    )]
    Inconsistent {
        /// Points in the grid.
        found: usize,
        /// Extent of the grid found.
        grid_cols: usize,
        /// Extent of the grid found.
        grid_rows: usize,
        /// Requested pattern.
        cols: usize,
        /// Requested pattern.
        rows: usize,
    },
    /// A complete grid of a different size was found.
    #[error(
        "found a {grid_cols}x{grid_rows} corner grid but the pattern is {cols}x{rows}: give the \
         number of inner corners (squares minus one) per row and column"
    )]
    WrongSize {
        /// Extent of the grid found.
        grid_cols: usize,
        /// Extent of the grid found.
        grid_rows: usize,
        /// Requested pattern.
        cols: usize,
        /// Requested pattern.
        rows: usize,
    },
}

/// Finds the `pattern = (cols, rows)` inner corners of a checkerboard in `img` (e.g. `(9, 6)` for a
/// board of 10×7 squares) and refines them to sub-pixel accuracy.
///
/// Returns all `cols * rows` corners in the order described in the module docs, or the reason why
/// not. Deterministic: the same image and options give the same result.
pub fn detect_checkerboard(
    img: &GrayImage,
    pattern: (usize, usize),
    opts: &DetectOptions,
) -> Result<Corners, DetectFailure> {
    let (cols, rows) = pattern;
    if cols < 2 || rows < 2 {
        return Err(DetectFailure::InvalidInput(format!(
            "pattern {cols}x{rows}: need at least 2x2 inner corners"
        )));
    }
    let (w, h) = img.dimensions();
    if w < 16 || h < 16 {
        return Err(DetectFailure::InvalidInput(format!(
            "image is {w}x{h} pixels; need at least 16x16"
        )));
    }
    // Corners closer than 4 px are never linked (see `neighbour_along`), so a row or column of
    // more than (w + h) / 4 corners cannot be in the image; this also keeps `cols * rows` from
    // overflowing.
    let max_side = (w as usize + h as usize) / 4;
    if cols > max_side || rows > max_side {
        return Err(DetectFailure::InvalidInput(format!(
            "pattern {cols}x{rows} cannot fit a {w}x{h} image (at most {max_side} corners per row or \
             column); give the number of inner corners (squares minus one)"
        )));
    }
    // A σ above half the smaller side only flattens the image, and would make the blur kernel
    // (6σ + 1 taps) as large as the caller asked.
    let max_scale = 0.5 * w.min(h) as f64;
    if opts.scales.is_empty()
        || opts.scales.iter().any(|s| !(s.is_finite() && *s > 0.0 && *s <= max_scale))
    {
        return Err(DetectFailure::InvalidInput(format!(
            "DetectOptions::scales must be positive numbers up to {max_scale} (half the image's smaller \
             side), got {:?}",
            opts.scales
        )));
    }
    // A window beyond half the smaller side cannot hold one corner only (and `half` feeds i64
    // pixel arithmetic in `refine_corner`).
    if let Some(hw) = opts.refine_half_window.filter(|&hw| hw == 0 || hw as f64 > max_scale) {
        return Err(DetectFailure::InvalidInput(format!(
            "DetectOptions::refine_half_window must be within 1..={max_scale} (half the image's smaller side), got {hw}"
        )));
    }
    if !(opts.min_contrast.is_finite() && opts.min_contrast >= 0.0) {
        return Err(DetectFailure::InvalidInput(format!(
            "DetectOptions::min_contrast must be a number >= 0 (grey levels), got {}",
            opts.min_contrast
        )));
    }
    let (low, high) = percentiles(img);
    let range = high as f32 - low as f32;
    if range < opts.min_contrast {
        return Err(DetectFailure::LowContrast { low, high });
    }

    let f = to_f32(img);
    let smooth = gaussian_blur(&f, 1.0);
    let response = saddle_response(&f, &opts.scales);
    let maxima = local_maxima(&response, 3, opts.max_candidates);
    let mut cands: Vec<Candidate> =
        maxima.iter().filter_map(|&(x, y)| circle_test(&smooth, x, y, opts.min_contrast)).collect();

    let best = best_grid(&smooth, &cands, cols * rows, opts);
    let Some(mut grid) = best.filter(|g| g.cells.len() >= 4) else {
        // With little contrast a missing board is most likely under- or overexposure.
        if range < 3.0 * opts.min_contrast {
            return Err(DetectFailure::LowContrast { low, high });
        }
        return Err(DetectFailure::NoStructure { candidates: cands.len() });
    };

    if grid.cells.len() < cols * rows {
        join_parts(&smooth, &cands, &mut grid, (cols, rows), opts);
    }
    if let Some(window) = pattern_window(&smooth, &grid, &mut cands, (cols, rows), opts) {
        grid = window;
    }
    let (gi0, gj0, gi1, gj1) = grid.bbox();
    let (nx, ny) = ((gi1 - gi0 + 1) as usize, (gj1 - gj0 + 1) as usize);
    let fits = (nx == cols && ny == rows) || (nx == rows && ny == cols);
    if fits && grid.cells.len() < nx * ny {
        fill_holes(&smooth, &mut grid, &mut cands, opts);
    }
    let complete = grid.cells.len() == nx * ny;
    if !(complete && fits) {
        let too_big = (nx.max(ny) > cols.max(rows)) || (nx.min(ny) > cols.min(rows));
        if complete && too_big {
            return Err(DetectFailure::WrongSize { grid_cols: nx, grid_rows: ny, cols, rows });
        }
        if too_big {
            return Err(DetectFailure::Inconsistent {
                found: grid.cells.len(),
                grid_cols: nx,
                grid_rows: ny,
                cols,
                rows,
            });
        }
        return Err(DetectFailure::Incomplete {
            found: grid.cells.len(),
            expected: cols * rows,
            grid_cols: nx,
            grid_rows: ny,
        });
    }

    // Dense grid of integer-accurate positions, indexed [j][i] from the bbox corner.
    let cand = |i: usize, j: usize| &cands[grid.cells[&(gi0 + i as i32, gj0 + j as i32)]];
    let pos = |i: usize, j: usize| cand(i, j).p;
    let order = choose_order(&smooth, (nx, ny), (cols, rows), &pos)
        .ok_or(DetectFailure::DegenerateGrid { grid_cols: nx, grid_rows: ny })?;
    // Refine every corner in grid order, then make the grid consistent.
    let mut refined = vec![Vector2::zeros(); nx * ny];
    let mut steps = vec![0.0; nx * ny];
    for j in 0..ny {
        for i in 0..nx {
            let p = pos(i, j);
            let step = local_step(&pos, (nx, ny), i, j);
            let half = opts
                .refine_half_window
                .unwrap_or_else(|| (0.5 * step).round().clamp(3.0, 20.0) as usize);
            // Refined with every gradient of the window, unless something crossing the corner
            // pulls that estimate: then the estimate from the gradients across the board's
            // edges alone differs from it, and is taken (always for a filled hole).
            let c = cand(i, j);
            let gated = refine_corner_gated(&smooth, p, half, Some(c.lines));
            let q = if c.filled {
                gated
            } else {
                match (refine_corner(&smooth, p, half), gated) {
                    (Some(a), Some(b)) if (a - b).norm() > GATED_SWITCH_PX => Some(b),
                    (a, b) => a.or(b),
                }
            };
            refined[j * nx + i] = q.unwrap_or(p);
            steps[j * nx + i] = step;
        }
    }
    let lines: Vec<[Vector2<f64>; 2]> = (0..nx * ny).map(|k| cand(k % nx, k / nx).lines).collect();
    let filled: Vec<bool> = (0..nx * ny).map(|k| cand(k % nx, k / nx).filled).collect();
    let unconfirmed = make_consistent(&smooth, &mut refined, &steps, &lines, &filled, (nx, ny));
    if unconfirmed > 0 {
        // Corners found only where the grid predicted them, and not where their neighbours
        // put them: something hides them (a bar over the corner).
        return Err(DetectFailure::Incomplete {
            found: nx * ny - unconfirmed,
            expected: cols * rows,
            grid_cols: nx,
            grid_rows: ny,
        });
    }
    let mut points = Vec::with_capacity(cols * rows);
    for r in 0..rows {
        for c in 0..cols {
            let (i, j) = order.map(c, r);
            points.push(refined[j * nx + i]);
        }
    }
    Ok(Corners { pattern, points })
}

/// Most grid points outside the pattern's window for [`pattern_window`] to take the window, as
/// a fraction of the pattern's shorter side: a stray junction or two (a wire crossing the
/// board's outline makes X-like points there) is left out; a row or column of a larger board
/// is not (its corners are found too).
const STRAY_POINTS_FRACTION: usize = 2;

/// A grid larger than the pattern and with holes, reduced to the pattern: each placement of the
/// pattern (both orientations) inside the grid's extent is filled ([`fill_holes`]), and if
/// exactly one becomes complete with fewer than `min(cols, rows) / 2` grid points left outside,
/// that placement is the board and the points outside are strays. `None` if the grid is not
/// larger than the pattern, has no holes, or no single placement qualifies (then the caller
/// reports the grid as it is; two complete placements mean the pattern size is wrong).
fn pattern_window(
    img: &GrayF32,
    grid: &Grid,
    cands: &mut Vec<Candidate>,
    (cols, rows): (usize, usize),
    opts: &DetectOptions,
) -> Option<Grid> {
    let (gi0, gj0, gi1, gj1) = grid.bbox();
    let (nx, ny) = ((gi1 - gi0 + 1) as usize, (gj1 - gj0 + 1) as usize);
    let too_big = nx.max(ny) > cols.max(rows) || nx.min(ny) > cols.min(rows);
    if !too_big || grid.cells.len() >= nx * ny {
        return None;
    }
    let max_stray = cols.min(rows) / STRAY_POINTS_FRACTION;
    let mut shapes = vec![(cols, rows)];
    if cols != rows {
        shapes.push((rows, cols));
    }
    let mut found: Option<Grid> = None;
    for (wc, wr) in shapes {
        if wc > nx || wr > ny {
            continue;
        }
        for oj in 0..=(ny - wr) as i32 {
            for oi in 0..=(nx - wc) as i32 {
                let (i0, j0) = (gi0 + oi, gj0 + oj);
                let inside = |&(i, j): &(i32, i32)| {
                    (i0..i0 + wc as i32).contains(&i) && (j0..j0 + wr as i32).contains(&j)
                };
                let cells: HashMap<(i32, i32), usize> =
                    grid.cells.iter().filter(|(k, _)| inside(k)).map(|(&k, &v)| (k, v)).collect();
                if grid.cells.len() - cells.len() >= max_stray.max(1) {
                    continue;
                }
                let mut window = Grid { cells };
                // The window's own extent must be the pattern's before its holes are filled.
                let (a0, b0, a1, b1) = window.bbox();
                if ((a1 - a0 + 1) as usize, (b1 - b0 + 1) as usize) != (wc, wr) {
                    continue;
                }
                if window.cells.len() < wc * wr {
                    fill_holes(img, &mut window, cands, opts);
                }
                if window.cells.len() == wc * wr {
                    if found.is_some() {
                        return None; // two placements: ambiguous
                    }
                    found = Some(window);
                }
            }
        }
    }
    found
}

/// Largest distance (pixels, at least; or this fraction of the grid step, or four times the
/// corners' own scatter about their predictions, if larger) between a refined corner and the
/// position its neighbours predict before the corner counts as pulled away by something
/// crossing it. A homography over a 5×5 patch of corners predicts an undisturbed corner to
/// about 0.1-0.3 px on sharp images (lens distortion and noise).
const CONSISTENCY_PX: f64 = 0.75;
const CONSISTENCY_STEP_FRACTION: f64 = 0.04;

/// Checks every refined corner against its neighbours; returns how many filled holes
/// ([`fill_holes`]) the corners found by the circle test do not confirm (then nothing else is
/// done: the board is incomplete). A filled hole is confirmed when the homography of the found
/// corners around it predicts it within twice the tolerance below.
///
/// Then a homography fitted (normalised DLT)
/// from grid indices to the refined positions of the corners within two steps (those not
/// already found inconsistent; at least 6) predicts where it should be. A corner farther than
/// [`CONSISTENCY_PX`] from its prediction (a shadow's edge or a wire running near it pulled the
/// refinement) is refined again from the prediction with a window of a third of the step and
/// only the gradients across the board's edges; if that is still inconsistent, it takes the
/// prediction (inside the grid; on its border, where the prediction extrapolates, the
/// tolerance is doubled and the corner keeps its own estimate). Repeated for up to a sixth of the corners, the worst one first each time (so a
/// pulled corner does not spoil its neighbours' predictions).
fn make_consistent(
    img: &GrayF32,
    pts: &mut [Vector2<f64>],
    steps: &[f64],
    lines: &[[Vector2<f64>; 2]],
    filled: &[bool],
    (nx, ny): (usize, usize),
) -> usize {
    if nx < 3 || ny < 3 {
        return 0;
    }
    let predict = |pts: &[Vector2<f64>], bad: &[bool], i: usize, j: usize| {
        let (mut src, mut dst) = (Vec::new(), Vec::new());
        for jj in j.saturating_sub(2)..(j + 3).min(ny) {
            for ii in i.saturating_sub(2)..(i + 3).min(nx) {
                let k = jj * nx + ii;
                if (ii, jj) != (i, j) && !bad[k] {
                    src.push(Vector2::new(ii as f64, jj as f64));
                    dst.push(pts[k]);
                }
            }
        }
        if src.len() < 6 {
            return None;
        }
        let h = crate::calib::zhang::homography_dlt(&src, &dst).ok()?;
        let q = h * nalgebra::Vector3::new(i as f64, j as f64, 1.0);
        (q.z.abs() > 1e-12).then(|| q.xy() / q.z)
    };
    // On the grid's border the prediction extrapolates: twice the tolerance, and a corner that
    // stays inconsistent keeps its own estimate.
    let border = |k: usize| {
        let (i, j) = (k % nx, k / nx);
        i == 0 || j == 0 || i == nx - 1 || j == ny - 1
    };
    // The corners' own scatter about their predictions (blur and noise), robustly: 1.48 x the
    // median residual estimates its standard deviation; four of them are not a pull.
    let mut res: Vec<f64> = (0..nx * ny)
        .filter(|&k| !border(k) && !filled[k])
        .filter_map(|k| predict(pts, filled, k % nx, k / nx).map(|q| (pts[k] - q).norm()))
        .collect();
    res.sort_by(f64::total_cmp);
    let scatter = if res.is_empty() { 0.0 } else { 4.0 * 1.48 * res[res.len() / 2] };
    // Filled holes first, each against the corners the circle test found: one that the
    // others do not predict is not confirmed (its refinement latched onto something else).
    let mut unconfirmed = 0;
    for k in (0..nx * ny).filter(|&k| filled[k]) {
        let Some(q) = predict(pts, filled, k % nx, k / nx) else { continue };
        let tol = 2.0 * CONSISTENCY_PX.max(CONSISTENCY_STEP_FRACTION * steps[k]).max(scatter);
        if (pts[k] - q).norm() > tol {
            unconfirmed += 1;
        }
    }
    if unconfirmed > 0 {
        return unconfirmed;
    }
    let mut bad = vec![false; nx * ny];
    let tol = |k: usize| {
        CONSISTENCY_PX.max(CONSISTENCY_STEP_FRACTION * steps[k]).max(scatter)
            * if border(k) { 2.0 } else { 1.0 }
    };
    for _ in 0..(nx * ny / 6).max(3) {
        let mut worst: Option<(f64, usize, Vector2<f64>)> = None;
        for k in 0..nx * ny {
            if bad[k] {
                continue;
            }
            let Some(q) = predict(pts, &bad, k % nx, k / nx) else { continue };
            let e = (pts[k] - q).norm() / tol(k);
            if e > 1.0 && worst.is_none_or(|w| e > w.0) {
                worst = Some((e, k, q));
            }
        }
        let Some((_, k, q)) = worst else { break };
        bad[k] = true;
        let half = (steps[k] / 3.0).round().clamp(2.0, 20.0) as usize;
        match refine_corner_gated(img, q, half, Some(lines[k])) {
            Some(c) if (c - q).norm() <= tol(k) => pts[k] = c,
            _ if !border(k) => pts[k] = q,
            _ => {}
        }
    }
    0
}

/// 1st and 99th percentile grey levels.
fn percentiles(img: &GrayImage) -> (u8, u8) {
    let mut hist = [0usize; 256];
    for &v in img.as_raw() {
        hist[v as usize] += 1;
    }
    let n = img.as_raw().len();
    let find = |q: f64| {
        let target = (q * n as f64).ceil() as usize;
        let mut acc = 0;
        for (v, &c) in hist.iter().enumerate() {
            acc += c;
            if acc >= target.max(1) {
                return v as u8;
            }
        }
        255
    };
    (find(0.01), find(0.99))
}

fn to_f32(img: &GrayImage) -> GrayF32 {
    let (w, h) = img.dimensions();
    GrayF32::from_raw(w, h, img.as_raw().iter().map(|&v| v as f32).collect())
        .expect("buffer size matches dimensions")
}

/// Separable Gaussian blur with clamped borders.
fn gaussian_blur(img: &GrayF32, sigma: f64) -> GrayF32 {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let radius = (3.0 * sigma).ceil().max(1.0) as isize;
    let mut k: Vec<f32> = (-radius..=radius)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp() as f32)
        .collect();
    let sum: f32 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= sum);
    let src = img.as_raw();
    let mut tmp = vec![0f32; w * h];
    for y in 0..h {
        let row = &src[y * w..(y + 1) * w];
        for x in 0..w {
            let mut acc = 0.0;
            for (t, &kv) in k.iter().enumerate() {
                let xx = (x as isize + t as isize - radius).clamp(0, w as isize - 1) as usize;
                acc += kv * row[xx];
            }
            tmp[y * w + x] = acc;
        }
    }
    let mut out = vec![0f32; w * h];
    for y in 0..h {
        for (t, &kv) in k.iter().enumerate() {
            let yy = (y as isize + t as isize - radius).clamp(0, h as isize - 1) as usize;
            let src_row = &tmp[yy * w..(yy + 1) * w];
            let dst_row = &mut out[y * w..(y + 1) * w];
            for x in 0..w {
                dst_row[x] += kv * src_row[x];
            }
        }
    }
    GrayF32::from_raw(w as u32, h as u32, out).expect("buffer size matches dimensions")
}

/// Per-pixel maximum over `scales` of `σ⁴ (L_xy² − L_xx L_yy)`, zero at the border.
fn saddle_response(img: &GrayF32, scales: &[f64]) -> GrayF32 {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let mut out = vec![0f32; w * h];
    for &s in scales {
        let l = gaussian_blur(img, s);
        let l = l.as_raw();
        let norm = (s * s * s * s) as f32;
        for y in 1..h - 1 {
            for x in 1..w - 1 {
                let c = y * w + x;
                let lxx = l[c + 1] - 2.0 * l[c] + l[c - 1];
                let lyy = l[c + w] - 2.0 * l[c] + l[c - w];
                let lxy = 0.25 * (l[c + w + 1] - l[c + w - 1] - l[c - w + 1] + l[c - w - 1]);
                let r = norm * (lxy * lxy - lxx * lyy);
                if r > out[c] {
                    out[c] = r;
                }
            }
        }
    }
    GrayF32::from_raw(w as u32, h as u32, out).expect("buffer size matches dimensions")
}

/// Strict local maxima (ties broken by raster order) within a `(2r+1)²` window, strongest
/// `max_count` of them, in decreasing response order.
fn local_maxima(resp: &GrayF32, r: usize, max_count: usize) -> Vec<(usize, usize)> {
    let (w, h) = (resp.width() as usize, resp.height() as usize);
    let v = resp.as_raw();
    let peak = v.iter().copied().fold(0f32, f32::max);
    if peak <= 0.0 {
        return Vec::new();
    }
    // Noise floor: far below any real corner (whose response is ~0.1 C² for contrast C).
    let floor = (peak * 1e-4).max(0.5);
    let mut found = Vec::new();
    for y in r..h - r {
        for x in r..w - r {
            let c = v[y * w + x];
            if c <= floor {
                continue;
            }
            let mut is_max = true;
            'win: for yy in y - r..=y + r {
                for xx in x - r..=x + r {
                    let o = v[yy * w + xx];
                    let before = (yy, xx) < (y, x);
                    if o > c || (o == c && before) {
                        is_max = false;
                        break 'win;
                    }
                }
            }
            if is_max {
                found.push((c, x, y));
            }
        }
    }
    found.sort_by(|a, b| b.0.total_cmp(&a.0).then((a.2, a.1).cmp(&(b.2, b.1))));
    found.truncate(max_count);
    found.into_iter().map(|(_, x, y)| (x, y)).collect()
}

/// Bilinear sample with clamped borders.
fn sample(img: &GrayF32, x: f64, y: f64) -> f32 {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let x = x.clamp(0.0, (w - 1) as f64);
    let y = y.clamp(0.0, (h - 1) as f64);
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
    let v = img.as_raw();
    let a = v[y0 * w + x0] * (1.0 - fx) + v[y0 * w + x1] * fx;
    let b = v[y1 * w + x0] * (1.0 - fx) + v[y1 * w + x1] * fx;
    a * (1.0 - fy) + b * fy
}

/// A point that passed the circle test.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    /// Position (integer pixel of the response maximum).
    p: Vector2<f64>,
    /// Unit directions of the two board edges through the point (undirected).
    lines: [Vector2<f64>; 2],
    /// Bright minus dark arc mean on the circle.
    contrast: f32,
    /// Found by [`fill_holes`] rather than the circle test: something crosses it, so its
    /// refinement uses only gradients across the board's edges.
    filled: bool,
}

const CIRCLE_SAMPLES: usize = 48;
const CIRCLE_RADII: [f64; 5] = [3.0, 5.0, 7.0, 10.0, 14.0];
/// How many of the smallest radii may fail before the first pass: an X-junction is an
/// X-junction close to its centre, so the pattern must appear within the first two radii.
const CIRCLE_FIRST_PASS: usize = 2;
/// Largest difference between the two dark (or the two bright) arcs of a junction, as a
/// fraction of its contrast: an X-junction is point-symmetric, so opposite arcs are alike.
const ARC_SYMMETRY_TOL: f32 = 0.5;

/// The circle test of the module docs.
///
/// The test is run at radii from the smallest up. A candidate is an X-junction if the test
/// passes at one of the first [`CIRCLE_FIRST_PASS`] radii; its edge directions come from the
/// largest radius of the unbroken run of passes that follows (a larger circle measures them
/// better, but once it reaches past the neighbouring corners it no longer sees this junction).
/// Passing only at a large radius is not enough: a circle that reaches beyond the square
/// around an L- or T-corner of the board's outline (the corner of a border square against
/// the white margin) also meets the darker wall behind the board and can show four
/// alternating arcs there; that made a row of the outline look like a row of inner corners.
fn circle_test(img: &GrayF32, x: usize, y: usize, min_contrast: f32) -> Option<Candidate> {
    let mut best: Option<Candidate> = None;
    for (k, &r) in CIRCLE_RADII.iter().enumerate() {
        match junction_at(img, x, y, r, min_contrast) {
            Some(c) => best = Some(c),
            None if best.is_some() || k + 1 >= CIRCLE_FIRST_PASS => break,
            None => {}
        }
    }
    best
}

/// One radius of the circle test: four mean crossings on the circle, opposite crossings
/// π apart (two straight edges through the centre), enough contrast, two dark and two bright
/// arcs that are alike (point symmetry), and edges that are not nearly parallel. `None` if the
/// circle leaves the image or any condition fails.
fn junction_at(img: &GrayF32, x: usize, y: usize, r: f64, min_contrast: f32) -> Option<Candidate> {
    let (w, h) = (img.width() as f64, img.height() as f64);
    let (xf, yf) = (x as f64, y as f64);
    if xf - r < 0.0 || yf - r < 0.0 || xf + r > w - 1.0 || yf + r > h - 1.0 {
        return None;
    }
    let vals: Vec<f32> = (0..CIRCLE_SAMPLES)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / CIRCLE_SAMPLES as f64;
            sample(img, xf + r * a.cos(), yf + r * a.sin())
        })
        .collect();
    let mean = vals.iter().sum::<f32>() / CIRCLE_SAMPLES as f32;
    // Crossing angles, and the sample index after each crossing (an arc runs from one such
    // index up to the next).
    let mut crossings = Vec::new();
    let mut arc_starts = Vec::new();
    for k in 0..CIRCLE_SAMPLES {
        let (a, b) = (vals[k] - mean, vals[(k + 1) % CIRCLE_SAMPLES] - mean);
        if (a > 0.0) != (b > 0.0) {
            let t = a / (a - b);
            crossings.push(std::f64::consts::TAU * (k as f64 + t as f64) / CIRCLE_SAMPLES as f64);
            arc_starts.push((k + 1) % CIRCLE_SAMPLES);
        }
    }
    if crossings.len() != 4 {
        return None;
    }
    let (mut hi, mut nhi, mut lo, mut nlo) = (0f32, 0, 0f32, 0);
    for &v in &vals {
        if v > mean {
            hi += v;
            nhi += 1;
        } else {
            lo += v;
            nlo += 1;
        }
    }
    let contrast = hi / nhi.max(1) as f32 - lo / nlo.max(1) as f32;
    if contrast < min_contrast {
        return None;
    }
    let arc_mean = |a: usize| {
        let (from, to) = (arc_starts[a], arc_starts[(a + 1) % 4]);
        let n = (to + CIRCLE_SAMPLES - from) % CIRCLE_SAMPLES;
        (0..n).map(|i| vals[(from + i) % CIRCLE_SAMPLES]).sum::<f32>() / n.max(1) as f32
    };
    let arcs = [arc_mean(0), arc_mean(1), arc_mean(2), arc_mean(3)];
    let tol = ARC_SYMMETRY_TOL * contrast;
    if (arcs[0] - arcs[2]).abs() > tol || (arcs[1] - arcs[3]).abs() > tol {
        return None;
    }
    let pi = std::f64::consts::PI;
    let gap_a = crossings[2] - crossings[0];
    let gap_b = crossings[3] - crossings[1];
    if (gap_a - pi).abs() > 0.45 || (gap_b - pi).abs() > 0.45 {
        return None;
    }
    let ang_a = 0.5 * (crossings[0] + crossings[2] - pi);
    let ang_b = 0.5 * (crossings[1] + crossings[3] - pi);
    let la = Vector2::new(ang_a.cos(), ang_a.sin());
    let lb = Vector2::new(ang_b.cos(), ang_b.sin());
    // Edges meeting at less than ~15° cannot be told apart reliably.
    if la.dot(&lb).abs() > 0.97 {
        return None;
    }
    Some(Candidate { p: Vector2::new(xf, yf), lines: [la, lb], contrast, filled: false })
}

/// A grid under construction: grid index -> candidate index.
#[derive(Debug, Default)]
struct Grid {
    cells: HashMap<(i32, i32), usize>,
}

impl Grid {
    fn bbox(&self) -> (i32, i32, i32, i32) {
        let mut b = (i32::MAX, i32::MAX, i32::MIN, i32::MIN);
        for &(i, j) in self.cells.keys() {
            b = (b.0.min(i), b.1.min(j), b.2.max(i), b.3.max(j));
        }
        b
    }
}

/// Whether the segment `p`–`q` runs along a black/white edge: the intensity on its two sides
/// differs, with one sign, by at least `min_diff` at three points along it.
fn is_edge(img: &GrayF32, p: Vector2<f64>, q: Vector2<f64>, min_diff: f32) -> bool {
    let d = q - p;
    let len = d.norm();
    if len < 1.0 {
        return false;
    }
    let n = Vector2::new(-d.y, d.x) / len;
    let off = (0.2 * len).clamp(1.5, 6.0);
    let mut sign = 0.0f32;
    for t in [0.3, 0.5, 0.7] {
        let m = p + d * t;
        let a = sample(img, m.x + n.x * off, m.y + n.y * off);
        let b = sample(img, m.x - n.x * off, m.y - n.y * off);
        let diff = a - b;
        if diff.abs() < min_diff || (sign != 0.0 && diff.signum() != sign) {
            return false;
        }
        sign = diff.signum();
    }
    true
}

/// Nearest candidate from `from` along direction `dir` (within ~20°) whose own edge lines contain
/// that direction and which is joined to `from` by a board edge.
fn neighbour_along(
    img: &GrayF32,
    cands: &[Candidate],
    from: usize,
    dir: Vector2<f64>,
    min_contrast: f32,
) -> Option<usize> {
    let p = cands[from].p;
    let cos_tol = 0.94; // cos 20°
    let mut best: Option<(f64, usize)> = None;
    for (k, c) in cands.iter().enumerate() {
        if k == from {
            continue;
        }
        let v = c.p - p;
        let len = v.norm();
        if len < 4.0 {
            continue;
        }
        let u = v / len;
        if u.dot(&dir) < cos_tol {
            continue;
        }
        if !c.lines.iter().any(|l| l.dot(&u).abs() > cos_tol) {
            continue;
        }
        if best.is_none_or(|(d, _)| len < d) {
            best = Some((len, k));
        }
    }
    let (_, k) = best?;
    let min_diff = 0.3 * cands[from].contrast.min(cands[k].contrast).max(min_contrast);
    is_edge(img, p, cands[k].p, min_diff).then_some(k)
}

/// Grows a grid from `seed`; `None` if the seed has no two neighbours along its edge lines.
fn grow_grid(
    img: &GrayF32,
    cands: &[Candidate],
    seed: usize,
    opts: &DetectOptions,
) -> Option<Grid> {
    let s = &cands[seed];
    let find = |l: Vector2<f64>| {
        neighbour_along(img, cands, seed, l, opts.min_contrast)
            .map(|k| (k, 1))
            .or_else(|| neighbour_along(img, cands, seed, -l, opts.min_contrast).map(|k| (k, -1)))
    };
    let (a, sa) = find(s.lines[0])?;
    let (b, sb) = find(s.lines[1])?;
    if a == b {
        return None;
    }
    let mut grid = Grid::default();
    let mut used = vec![false; cands.len()];
    grid.cells.insert((0, 0), seed);
    grid.cells.insert((sa, 0), a);
    grid.cells.insert((0, sb), b);
    used[seed] = true;
    used[a] = true;
    used[b] = true;

    let p = |g: &Grid, i: i32, j: i32| g.cells.get(&(i, j)).map(|&k| cands[k].p);
    loop {
        let mut added = false;
        let (i0, j0, i1, j1) = grid.bbox();
        for j in j0 - 1..=j1 + 1 {
            for i in i0 - 1..=i1 + 1 {
                if grid.cells.contains_key(&(i, j)) {
                    continue;
                }
                let mut preds: Vec<(Vector2<f64>, f64)> = Vec::new();
                for (di, dj) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
                    if let (Some(a), Some(b)) =
                        (p(&grid, i - di, j - dj), p(&grid, i - 2 * di, j - 2 * dj))
                    {
                        preds.push((a * 2.0 - b, (a - b).norm()));
                    }
                }
                if preds.is_empty() {
                    for (di, dj) in [(1, 1), (1, -1), (-1, 1), (-1, -1)] {
                        if let (Some(a), Some(b), Some(c)) =
                            (p(&grid, i - di, j), p(&grid, i, j - dj), p(&grid, i - di, j - dj))
                        {
                            preds.push((a + b - c, (a - c).norm().min((b - c).norm())));
                        }
                    }
                }
                if preds.is_empty() {
                    continue;
                }
                let n = preds.len() as f64;
                let pred = preds.iter().map(|x| x.0).sum::<Vector2<f64>>() / n;
                let step = preds.iter().map(|x| x.1).fold(f64::INFINITY, f64::min);
                let tol = 0.3 * step;
                let mut best: Option<(f64, usize)> = None;
                for (k, c) in cands.iter().enumerate() {
                    if used[k] {
                        continue;
                    }
                    let d = (c.p - pred).norm();
                    if d < tol && best.is_none_or(|(bd, _)| d < bd) {
                        best = Some((d, k));
                    }
                }
                let Some((_, k)) = best else { continue };
                // The new corner must be joined to an existing 4-neighbour by a board edge.
                let nb = [(1, 0), (-1, 0), (0, 1), (0, -1)]
                    .iter()
                    .find_map(|&(di, dj)| grid.cells.get(&(i + di, j + dj)).copied());
                let Some(nb) = nb else { continue };
                // Its edges must continue the grid's: each of its two lines close to one of the
                // neighbour's (a junction of a board edge with something else, e.g. a wire
                // across the board or a shadow's edge, has one line that is not the board's).
                if !lines_agree(&cands[k], &cands[nb]) {
                    continue;
                }
                let min_diff =
                    0.3 * cands[nb].contrast.min(cands[k].contrast).max(opts.min_contrast);
                if !is_edge(img, cands[nb].p, cands[k].p, min_diff) {
                    continue;
                }
                grid.cells.insert((i, j), k);
                used[k] = true;
                added = true;
            }
        }
        if !added && !bridge_gaps(img, cands, &mut grid, &mut used) {
            break;
        }
    }
    Some(grid)
}

/// The checker sign at `at` with grid half-axes `ex`, `ey` (half the vectors to the next corners):
/// (top-left + bottom-right) − (top-right + bottom-left) square centres in grid axes, each the
/// mean of five samples within 0.15 of the smaller half-axis. Neighbours along an axis have
/// opposite signs, corners two steps apart the same.
fn checker_sign(img: &GrayF32, at: Vector2<f64>, ex: Vector2<f64>, ey: Vector2<f64>) -> f32 {
    let cell = |sx: f64, sy: f64| {
        let c = at + ex * sx + ey * sy;
        let r = 0.15 * ex.norm().min(ey.norm());
        let mut acc = 0.0;
        for (dx, dy) in [(0.0, 0.0), (r, 0.0), (-r, 0.0), (0.0, r), (0.0, -r)] {
            acc += sample(img, c.x + dx, c.y + dy);
        }
        acc / 5.0
    };
    (cell(-1.0, -1.0) + cell(1.0, 1.0)) - (cell(1.0, -1.0) + cell(-1.0, 1.0))
}

/// Grows `grid` across a gap: where a row or column of the grid ends and no corner is found
/// one step on, a corner two steps on (a thin bar across the board hides the squares between,
/// so the corner next to it fails the circle test) is taken if its edge lines continue the
/// grid's, it lies within 0.3 steps of the prediction and its checker sign is the one two
/// steps apart must have (the same as the last corner's). The skipped corner is left for
/// [`fill_holes`]. Returns whether anything was added.
fn bridge_gaps(img: &GrayF32, cands: &[Candidate], grid: &mut Grid, used: &mut [bool]) -> bool {
    let p = |g: &Grid, i: i32, j: i32| g.cells.get(&(i, j)).map(|&k| cands[k].p);
    let mut added = false;
    let (i0, j0, i1, j1) = grid.bbox();
    for j in j0 - 1..=j1 + 1 {
        for i in i0 - 1..=i1 + 1 {
            if grid.cells.contains_key(&(i, j)) {
                continue;
            }
            for (di, dj) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
                let (ti, tj) = (i + di, j + dj);
                let (Some(&ka), Some(b)) =
                    (grid.cells.get(&(i - di, j - dj)), p(grid, i - 2 * di, j - 2 * dj))
                else {
                    continue;
                };
                if grid.cells.contains_key(&(ti, tj)) {
                    continue;
                }
                let a = cands[ka].p;
                let along = a - b;
                let pred = a + along * 2.0;
                let step = along.norm();
                let Some((_, k)) = cands
                    .iter()
                    .enumerate()
                    .filter(|(k, c)| !used[*k] && (c.p - pred).norm() < 0.3 * step)
                    .map(|(k, c)| ((c.p - pred).norm(), k))
                    .min_by(|x, y| x.0.total_cmp(&y.0))
                else {
                    continue;
                };
                if !lines_agree(&cands[k], &cands[ka]) {
                    continue;
                }
                // The other axis at `a`: towards a perpendicular neighbour, or along `a`'s
                // edge line that is not `along`, scaled to the step.
                let (pi, pj) = (dj, di);
                let across = p(grid, i - di + pi, j - dj + pj)
                    .map(|q| q - a)
                    .or_else(|| p(grid, i - di - pi, j - dj - pj).map(|q| a - q))
                    .unwrap_or_else(|| {
                        let u = along / step;
                        let l = cands[ka]
                            .lines
                            .iter()
                            .copied()
                            .min_by(|x, y| x.dot(&u).abs().total_cmp(&y.dot(&u).abs()));
                        l.unwrap_or(u) * step
                    });
                let (ex, ey) = if di != 0 { (along, across) } else { (across, along) };
                let (qa, qk) = (
                    checker_sign(img, a, ex * 0.5, ey * 0.5),
                    checker_sign(img, cands[k].p, ex * 0.5, ey * 0.5),
                );
                if qa * qk <= 0.0 || qk.abs() < qa.abs() / 3.0 {
                    continue;
                }
                grid.cells.insert((ti, tj), k);
                used[k] = true;
                added = true;
            }
        }
    }
    added
}

/// Whether each edge line of `a` is within ~25° of a different edge line of `b` (the lines of
/// neighbouring corners of one board differ only by the perspective change between them).
fn lines_agree(a: &Candidate, b: &Candidate) -> bool {
    let cos_tol = 0.9; // cos 25.8°
    let m = |x: Vector2<f64>, y: Vector2<f64>| x.dot(&y).abs() > cos_tol;
    (m(a.lines[0], b.lines[0]) && m(a.lines[1], b.lines[1]))
        || (m(a.lines[0], b.lines[1]) && m(a.lines[1], b.lines[0]))
}

/// Corners missing inside a grid whose extent is the pattern's, found where the grid predicts
/// them: a corner the circle test missed because something crosses it (a wire, a shadow's edge
/// through the corner, glare) is still a corner of the board if the four squares around the
/// predicted point show the board's checker.
///
/// For each hole (repeated while holes get filled, so chains of holes fill from their ends)
/// the position is predicted from the neighbours as in grid growing, refined by the
/// gradient-orthogonality step ([`refine_corner_gated`]) and accepted if it moved less than a
/// quarter of the grid step and the checker test passes: the four square centres around it
/// (half a step along the grid's axes) must alternate dark/bright with the parity the grid
/// gives this corner and with at least a third of the contrast a neighbouring corner shows
/// the same way, and so must four points a quarter step from it (so that the corner itself is
/// seen, not only the squares around it). Occluded corners fail that test (the squares or the
/// junction behind a bar do not alternate).
fn fill_holes(img: &GrayF32, grid: &mut Grid, cands: &mut Vec<Candidate>, opts: &DetectOptions) {
    let (i0, j0, i1, j1) = grid.bbox();
    let p = |g: &Grid, c: &[Candidate], i: i32, j: i32| g.cells.get(&(i, j)).map(|&k| c[k].p);
    // Grid axes at (i, j): half the vector to the next corner along i and along j, from
    // whichever neighbours exist.
    let axes = |g: &Grid, c: &[Candidate], i: i32, j: i32, at: Vector2<f64>| {
        let along = |di: i32, dj: i32| {
            p(g, c, i + di, j + dj)
                .map(|q| q - at)
                .or_else(|| p(g, c, i - di, j - dj).map(|q| at - q))
        };
        Some((along(1, 0)? * 0.5, along(0, 1)? * 0.5))
    };
    let checker = |at, ex, ey| checker_sign(img, at, ex, ey);
    loop {
        let mut filled = false;
        for j in j0..=j1 {
            for i in i0..=i1 {
                if grid.cells.contains_key(&(i, j)) {
                    continue;
                }
                let mut preds: Vec<(Vector2<f64>, f64)> = Vec::new();
                for (di, dj) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
                    if let (Some(a), Some(b)) =
                        (p(grid, cands, i - di, j - dj), p(grid, cands, i - 2 * di, j - 2 * dj))
                    {
                        preds.push((a * 2.0 - b, (a - b).norm()));
                    }
                }
                for (di, dj) in [(1, 1), (1, -1), (-1, 1), (-1, -1)] {
                    if let (Some(a), Some(b), Some(c)) = (
                        p(grid, cands, i - di, j),
                        p(grid, cands, i, j - dj),
                        p(grid, cands, i - di, j - dj),
                    ) {
                        preds.push((a + b - c, (a - c).norm().min((b - c).norm())));
                    }
                }
                if preds.is_empty() {
                    continue;
                }
                let pred = preds.iter().map(|x| x.0).sum::<Vector2<f64>>() / preds.len() as f64;
                let step = preds.iter().map(|x| x.1).fold(f64::INFINITY, f64::min);
                let half = opts
                    .refine_half_window
                    .unwrap_or_else(|| (0.5 * step).round().clamp(3.0, 20.0) as usize);
                // A 4-neighbour in the grid with neighbours of its own along both axes gives
                // the edge directions, the expected checker sign and the contrast.
                let Some((ni, nj, nex, ney)) = [(1, 0), (-1, 0), (0, 1), (0, -1)]
                    .iter()
                    .map(|&(di, dj)| (i + di, j + dj))
                    .filter(|k| grid.cells.contains_key(k))
                    .find_map(|(ni, nj)| {
                        let nb = cands[grid.cells[&(ni, nj)]].p;
                        axes(grid, cands, ni, nj, nb).map(|(ex, ey)| (ni, nj, ex, ey))
                    })
                else {
                    continue;
                };
                let edges = cands[grid.cells[&(ni, nj)]].lines;
                let Some(c) = refine_corner_gated(img, pred, half, Some(edges)) else { continue };
                // Farther than a quarter step is another corner's place; whether the neighbours
                // confirm the position is checked once all corners are refined
                // ([`make_consistent`]).
                let tol = 0.25 * step;
                if (c - pred).norm() > tol {
                    continue;
                }
                let nb = cands[grid.cells[&(ni, nj)]].p;
                let Some((ex, ey)) = axes(grid, cands, i, j, c) else { continue };
                let (q, qn) = (checker(c, ex, ey), checker(nb, nex, ney));
                // Neighbours along a grid axis have opposite checker signs; and close to the
                // corner (a quarter step) the checker must show too, or the corner itself is
                // hidden (a bar over it) and only the squares around it are seen.
                let q_near = checker(c, ex * 0.5, ey * 0.5);
                if !(q * qn < 0.0 && q.abs() >= qn.abs() / 3.0 && q.abs() >= opts.min_contrast)
                    || q_near * q <= 0.0
                    || q_near.abs() < q.abs() / 3.0
                {
                    continue;
                }
                let contrast = cands[grid.cells[&(ni, nj)]].contrast;
                let lines = cands[grid.cells[&(ni, nj)]].lines;
                cands.push(Candidate {
                    p: Vector2::new(c.x.round(), c.y.round()),
                    lines,
                    contrast,
                    filled: true,
                });
                grid.cells.insert((i, j), cands.len() - 1);
                filled = true;
            }
        }
        if !filled {
            break;
        }
    }
}

/// Smallest part [`join_parts`] joins: fewer corners grown together could be a few stray
/// junctions that happen to line up.
const MIN_PART: usize = 4;

/// Joins to `grid` the other parts of the same board: where something crossing the board (a
/// bar, a cable, a diagonal shadow band) separates its corners into parts that no edge joins,
/// grid growing stops at the gap and each part is a grid of its own. Grids are grown from the
/// unused candidates (strongest first, up to `max_seeds` seeds); a part of at least
/// [`MIN_PART`] corners is joined if the homography from `grid`'s indices to the image puts
/// every one of its corners within a quarter step of a free grid node (distinct nodes) and the
/// joined grid stays within the pattern's extent (`cols x rows`, either way round). The corners
/// between the parts are left to [`fill_holes`], and the joined grid is checked like any other
/// ([`make_consistent`]).
fn join_parts(
    img: &GrayF32,
    cands: &[Candidate],
    grid: &mut Grid,
    (cols, rows): (usize, usize),
    opts: &DetectOptions,
) {
    let mut in_grid = vec![false; cands.len()];
    for &k in grid.cells.values() {
        in_grid[k] = true;
    }
    let mut order: Vec<usize> = (0..cands.len()).filter(|&k| !in_grid[k]).collect();
    order.sort_by(|&a, &b| cands[b].contrast.total_cmp(&cands[a].contrast).then(a.cmp(&b)));
    let mut tried = vec![false; cands.len()];
    for &s in order.iter().take(opts.max_seeds) {
        if tried[s] || in_grid[s] {
            continue;
        }
        let Some(part) = grow_grid(img, cands, s, opts) else { continue };
        for &k in part.cells.values() {
            tried[k] = true;
        }
        if part.cells.len() < MIN_PART {
            continue;
        }
        let Some(nodes) = nodes_of(cands, grid, &part) else { continue };
        // A part that would make the grid larger than the pattern is not of this board (a
        // second board on the same plane with the same pitch).
        let mut joined = Grid { cells: grid.cells.clone() };
        joined.cells.extend(nodes.iter().copied());
        let (i0, j0, i1, j1) = joined.bbox();
        let (nx, ny) = ((i1 - i0 + 1) as usize, (j1 - j0 + 1) as usize);
        if !((nx <= cols && ny <= rows) || (nx <= rows && ny <= cols)) {
            continue;
        }
        for (node, k) in nodes {
            grid.cells.insert(node, k);
            in_grid[k] = true;
        }
    }
}

/// The grid nodes of `grid` (through the homography fitted to its corners) that the corners of
/// `part` fall on, each within a quarter step and on a distinct free node (a corner already in
/// `grid` must fall on its own node, and is not returned); `None` otherwise.
fn nodes_of(cands: &[Candidate], grid: &Grid, part: &Grid) -> Option<Vec<((i32, i32), usize)>> {
    if grid.cells.len() < 6 {
        return None;
    }
    let (src, dst): (Vec<Vector2<f64>>, Vec<Vector2<f64>>) = grid
        .cells
        .iter()
        .map(|(&(i, j), &k)| (Vector2::new(i as f64, j as f64), cands[k].p))
        .unzip();
    let h = crate::calib::zhang::homography_dlt(&src, &dst).ok()?.try_inverse()?;
    let node_of: HashMap<usize, (i32, i32)> = grid.cells.iter().map(|(&n, &k)| (k, n)).collect();
    let mut nodes = Vec::with_capacity(part.cells.len());
    let mut taken = std::collections::HashSet::new();
    for &k in part.cells.values() {
        let q = h * nalgebra::Vector3::new(cands[k].p.x, cands[k].p.y, 1.0);
        if q.z.abs() < 1e-12 {
            return None;
        }
        let g = q.xy() / q.z;
        let r = g.map(f64::round);
        if (g - r).norm() > 0.25 || !r.iter().all(|v| v.abs() < 1e4) {
            return None;
        }
        let node = (r.x as i32, r.y as i32);
        // A corner already joined (e.g. across a gap by `bridge_gaps`) must fall on its node.
        match (node_of.get(&k), grid.cells.get(&node)) {
            (Some(&own), _) if own == node => continue,
            (Some(_), _) | (None, Some(_)) => return None,
            (None, None) if !taken.insert(node) => return None,
            (None, None) => nodes.push((node, k)),
        }
    }
    Some(nodes)
}

/// The largest grid over up to `max_seeds` seeds (strongest contrast first); stops at the first
/// grid with at least `expected` corners, since other seeds would only find it again.
fn best_grid(
    img: &GrayF32,
    cands: &[Candidate],
    expected: usize,
    opts: &DetectOptions,
) -> Option<Grid> {
    let mut order: Vec<usize> = (0..cands.len()).collect();
    order.sort_by(|&a, &b| cands[b].contrast.total_cmp(&cands[a].contrast).then(a.cmp(&b)));
    let mut tried_in_grid = vec![false; cands.len()];
    let mut best: Option<Grid> = None;
    let mut seeds = 0;
    for &s in &order {
        if seeds >= opts.max_seeds {
            break;
        }
        if tried_in_grid[s] {
            continue;
        }
        seeds += 1;
        let Some(g) = grow_grid(img, cands, s, opts) else {
            continue;
        };
        // Seeds inside a large grid would only find it again.
        if g.cells.len() >= 9 {
            for &k in g.cells.values() {
                tried_in_grid[k] = true;
            }
        }
        let done = g.cells.len() >= expected;
        if best.as_ref().is_none_or(|b| g.cells.len() > b.cells.len()) {
            best = Some(g);
        }
        if done {
            break;
        }
    }
    best
}

/// When the refinements with all gradients and with the edge-gated ones differ by more than
/// this (pixels), something crosses the corner and the gated one is used. On undisturbed
/// corners they agree to about 0.05 px (noise); measured on the stress set, 0.1-0.3 px give the
/// same accuracy on clean views and remove most of the pull of shadow edges.
const GATED_SWITCH_PX: f64 = 0.2;

/// Mapping from output `(col, row)` to bbox-relative grid indices `(i, j)`.
#[derive(Debug, Clone, Copy)]
struct Order {
    swap: bool,
    flip_c: bool,
    flip_r: bool,
    cols: usize,
    rows: usize,
}

impl Order {
    fn map(&self, c: usize, r: usize) -> (usize, usize) {
        let c = if self.flip_c { self.cols - 1 - c } else { c };
        let r = if self.flip_r { self.rows - 1 - r } else { r };
        if self.swap { (r, c) } else { (c, r) }
    }
}

/// Picks the ordering of the module docs among the grid's symmetries; `None` if none is
/// right-handed.
///
/// With `A, B, C, D` the grid's corners `(0,0), (cols-1,0), (0,rows-1), (cols-1,rows-1)`, the
/// four flips' handedness tests are the signed areas `ABC, BAD, CDA, DCB`, whose sum is zero
/// (the alternating sum of the four triangles of any four points vanishes). So one of them is
/// positive unless all are zero, i.e. unless the four corners are collinear: `None` happens
/// exactly for such a degenerate grid, which grid growing does not rule out. (The positions are
/// integer pixels, so the areas are exact and "zero" means zero.)
fn choose_order(
    img: &GrayF32,
    (nx, ny): (usize, usize),
    (cols, rows): (usize, usize),
    pos: &dyn Fn(usize, usize) -> Vector2<f64>,
) -> Option<Order> {
    let mut options = Vec::new();
    for swap in [false, true] {
        let dims_ok = if swap { nx == rows && ny == cols } else { nx == cols && ny == rows };
        if !dims_ok {
            continue;
        }
        for flip_c in [false, true] {
            for flip_r in [false, true] {
                let o = Order { swap, flip_c, flip_r, cols, rows };
                let at = |c, r| {
                    let (i, j) = o.map(c, r);
                    pos(i, j)
                };
                let ex = at(cols - 1, 0) - at(0, 0);
                let ey = at(0, rows - 1) - at(0, 0);
                if ex.x * ey.y - ex.y * ey.x > 0.0 {
                    options.push(o);
                }
            }
        }
    }
    let first = |o: &Order| {
        let (i, j) = o.map(0, 0);
        pos(i, j)
    };
    let nearest_top_left = |opts: &[Order]| {
        opts.iter()
            .min_by(|a, b| first(a).norm_squared().total_cmp(&first(b).norm_squared()))
            .copied()
    };
    if (cols + rows) % 2 == 1 {
        for o in &options {
            // Σ (−1)^(c+r) I(cell centre) < 0 <=> even cells, the first among them, are dark.
            let mut s = 0.0f64;
            for r in 0..rows - 1 {
                for c in 0..cols - 1 {
                    let centre = {
                        let q = |c, r| {
                            let (i, j) = o.map(c, r);
                            pos(i, j)
                        };
                        (q(c, r) + q(c + 1, r) + q(c, r + 1) + q(c + 1, r + 1)) / 4.0
                    };
                    let v = sample(img, centre.x, centre.y) as f64;
                    s += if (c + r) % 2 == 0 { v } else { -v };
                }
            }
            if s < 0.0 {
                return Some(*o);
            }
        }
    }
    nearest_top_left(&options)
}

/// Smallest distance from grid corner `(i, j)` to its 4-neighbours.
fn local_step(
    pos: &dyn Fn(usize, usize) -> Vector2<f64>,
    (nx, ny): (usize, usize),
    i: usize,
    j: usize,
) -> f64 {
    let p = pos(i, j);
    let mut step = f64::INFINITY;
    let mut consider = |q: Vector2<f64>| step = step.min((q - p).norm());
    if i > 0 {
        consider(pos(i - 1, j));
    }
    if i + 1 < nx {
        consider(pos(i + 1, j));
    }
    if j > 0 {
        consider(pos(i, j - 1));
    }
    if j + 1 < ny {
        consider(pos(i, j + 1));
    }
    step
}

/// Gradient-orthogonality sub-pixel refinement (see the module docs) in a `(2·half+1)²` window
/// with Gaussian weights of σ = 0.7·half. `None` if the system is singular or the estimate
/// leaves the window.
fn refine_corner(img: &GrayF32, start: Vector2<f64>, half: usize) -> Option<Vector2<f64>> {
    refine_corner_gated(img, start, half, None)
}

/// Scale of the robust weight of [`refine_corner_gated`], pixels.
const ROBUST_SCALE_PX: f64 = 0.75;

/// [`refine_corner`] that, with `edges`, uses only the gradients perpendicular (within ~20°)
/// to one of the two board-edge directions: gradients of something crossing the corner (a
/// wire, a shadow's edge) then do not pull the estimate, and each gradient is down-weighted by
/// its distance from the current estimate along itself (Cauchy weight, scale
/// [`ROBUST_SCALE_PX`]: an edge parallel to the board's but beside the corner loses its pull).
/// Gate and weight are point-symmetric, so on an undisturbed corner the estimate stays
/// unbiased.
fn refine_corner_gated(
    img: &GrayF32,
    start: Vector2<f64>,
    half: usize,
    edges: Option<[Vector2<f64>; 2]>,
) -> Option<Vector2<f64>> {
    let cos_gate = 0.94; // cos 20°
    let (w, h) = (img.width() as i64, img.height() as i64);
    let v = img.as_raw();
    let half = half as i64;
    let sigma = half as f64 * 0.7;
    let inv2s2 = 1.0 / (2.0 * sigma * sigma);
    let mut c = start;
    for _ in 0..40 {
        let (cx, cy) = (c.x.round() as i64, c.y.round() as i64);
        let mut a = Matrix2::<f64>::zeros();
        let mut b = Vector2::<f64>::zeros();
        for y in (cy - half).max(1)..=(cy + half).min(h - 2) {
            for x in (cx - half).max(1)..=(cx + half).min(w - 2) {
                let k = (y * w + x) as usize;
                let gx = 0.5 * (v[k + 1] - v[k - 1]) as f64;
                let gy = 0.5 * (v[k + w as usize] - v[k - w as usize]) as f64;
                if let Some(lines) = &edges {
                    // The gradient across an edge is perpendicular to the edge's line.
                    let g = (gx * gx + gy * gy).sqrt();
                    if g > 0.0 && !lines.iter().any(|l| (l.x * gy - l.y * gx).abs() > cos_gate * g)
                    {
                        continue;
                    }
                }
                let (dx, dy) = (x as f64 - c.x, y as f64 - c.y);
                let mut wt = (-(dx * dx + dy * dy) * inv2s2).exp();
                if edges.is_some() {
                    // Robust (Cauchy) weight on the pixel's distance from the current corner
                    // along its gradient: an edge that does not pass through the corner (a
                    // shadow's edge parallel to the board's) loses its pull.
                    let g2 = gx * gx + gy * gy;
                    if g2 > 0.0 {
                        let r2 = (gx * dx + gy * dy).powi(2) / g2;
                        wt /= 1.0 + r2 / (ROBUST_SCALE_PX * ROBUST_SCALE_PX);
                    }
                }
                let (gxx, gxy, gyy) = (wt * gx * gx, wt * gx * gy, wt * gy * gy);
                a += Matrix2::new(gxx, gxy, gxy, gyy);
                b += Vector2::new(gxx * x as f64 + gxy * y as f64, gxy * x as f64 + gyy * y as f64);
            }
        }
        // A corner has strong gradients in two directions; otherwise the system is ill-posed.
        let det = a.determinant();
        if det.is_nan() || det <= 1e-9 * a.trace() * a.trace() {
            return None;
        }
        let next = a.try_inverse()? * b;
        let moved = (next - c).norm();
        c = next;
        if (c - start).norm() > half as f64 {
            return None;
        }
        if moved < 1e-4 {
            break;
        }
    }
    Some(c)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{CameraModel, PinholeCamera};
    use crate::rng::Rng;
    use nalgebra::{Matrix3, Rotation3, Vector3};

    /// A board of `(cols+1) x (rows+1)` squares of `square_m` with a one-square white margin,
    /// square (0,0) black, seen by `cam` at `cam_from_board` (board plane z = 0, x right, y down).
    struct Scene {
        cam: PinholeCamera,
        rot: Rotation3<f64>,
        t: Vector3<f64>,
        pattern: (usize, usize),
        square_m: f64,
    }

    const DARK: f64 = 30.0;
    const BRIGHT: f64 = 220.0;
    const BACKGROUND: f64 = 90.0;

    impl Scene {
        fn new(
            cam: PinholeCamera,
            pattern: (usize, usize),
            axis_angle: [f64; 3],
            t: [f64; 3],
        ) -> Self {
            Scene {
                cam,
                rot: Rotation3::from_scaled_axis(Vector3::from(axis_angle)),
                t: Vector3::from(t),
                pattern,
                square_m: 0.03,
            }
        }

        /// True inner corners, row-major with corner (0,0) at board point (s, s).
        fn truth(&self) -> Vec<Vector2<f64>> {
            let (cols, rows) = self.pattern;
            let mut out = Vec::new();
            for r in 0..rows {
                for c in 0..cols {
                    let pb = Vector3::new((c + 1) as f64, (r + 1) as f64, 0.0) * self.square_m;
                    out.push(self.cam.project(&(self.rot * pb + self.t)).unwrap());
                }
            }
            out
        }

        /// Anti-aliased (8x8 supersampled; 4x4 leaves ~0.1 px of edge aliasing) render in grey levels.
        fn render(&self) -> GrayF32 {
            let (w, h) = (self.cam.width, self.cam.height);
            let r = self.rot.matrix();
            let hm = self.cam.k_matrix()
                * Matrix3::from_columns(&[
                    r.column(0).into_owned(),
                    r.column(1).into_owned(),
                    self.t,
                ]);
            let inv = hm.try_inverse().unwrap();
            let (cols, rows) = self.pattern;
            let (nx, ny) = ((cols + 1) as f64, (rows + 1) as f64);
            let n = 8;
            let mut out = GrayF32::new(w, h);
            for y in 0..h {
                for x in 0..w {
                    let mut acc = 0.0;
                    for sy in 0..n {
                        for sx in 0..n {
                            let u = x as f64 - 0.5 + (sx as f64 + 0.5) / n as f64;
                            let v = y as f64 - 0.5 + (sy as f64 + 0.5) / n as f64;
                            let b = inv * Vector3::new(u, v, 1.0);
                            let (bx, by) = (b.x / b.z / self.square_m, b.y / b.z / self.square_m);
                            acc += if bx >= 0.0 && by >= 0.0 && bx < nx && by < ny {
                                if (bx.floor() as i64 + by.floor() as i64) % 2 == 0 {
                                    DARK
                                } else {
                                    BRIGHT
                                }
                            } else if bx >= -1.0 && by >= -1.0 && bx < nx + 1.0 && by < ny + 1.0 {
                                BRIGHT
                            } else {
                                BACKGROUND
                            };
                        }
                    }
                    out.put_pixel(x, y, Luma([(acc / (n * n) as f64) as f32]));
                }
            }
            out
        }
    }

    /// Blur, then multiply by a light falloff `1 - uneven * (distance from the top-left)`, then add
    /// Gaussian noise, then quantise.
    fn degrade(img: &GrayF32, blur: f64, uneven: f64, noise: f64, seed: u64) -> GrayImage {
        let img = if blur > 0.0 { gaussian_blur(img, blur) } else { img.clone() };
        let (w, h) = img.dimensions();
        let mut rng = Rng::new(seed);
        let diag = ((w * w + h * h) as f64).sqrt();
        GrayImage::from_fn(w, h, |x, y| {
            let gain = 1.0 - uneven * ((x * x + y * y) as f64).sqrt() / diag;
            let v = img.get_pixel(x, y)[0] as f64 * gain + noise * rng.normal();
            Luma([v.round().clamp(0.0, 255.0) as u8])
        })
    }

    fn cam() -> PinholeCamera {
        PinholeCamera::ideal(640, 480, 600.0)
    }

    /// A 9x6 board tilted 25° about a skewed axis, 0.6 m away, filling ~half the image.
    fn tilted_scene() -> Scene {
        Scene::new(cam(), (9, 6), [0.3, -0.25, 0.08], [-0.15, -0.1, 0.6])
    }

    fn rms(found: &Corners, truth: &[Vector2<f64>]) -> f64 {
        let s: f64 = found.points.iter().zip(truth).map(|(a, b)| (a - b).norm_squared()).sum();
        (s / truth.len() as f64).sqrt()
    }

    #[test]
    fn clean_tilted_render_is_found_in_truth_order_with_rms_below_0_05_px() {
        let scene = tilted_scene();
        let img = degrade(&scene.render(), 0.0, 0.0, 0.0, 0);
        let c = detect_checkerboard(&img, (9, 6), &DetectOptions::default()).unwrap();
        let e = rms(&c, &scene.truth());
        assert!(e < 0.025, "rms {e}");
        // Deterministic: the same input gives bit-identical output.
        assert_eq!(c, detect_checkerboard(&img, (9, 6), &DetectOptions::default()).unwrap());
    }

    #[test]
    fn ordering_follows_the_board_when_it_is_upside_down_or_transposed_in_the_image() {
        // Rotated 180° and 90° in the image plane: the first corner must stay physical corner
        // (0,0) (cols+rows odd), so the truth order matches; max error 0.1 px.
        for spin in [std::f64::consts::PI, std::f64::consts::FRAC_PI_2] {
            let rot = Rotation3::from_scaled_axis(Vector3::new(0.0, 0.0, spin))
                * Rotation3::from_scaled_axis(Vector3::new(0.15, 0.2, 0.0));
            let centre = rot * Vector3::new(0.15, 0.105, 0.0);
            let t = Vector3::new(0.0, 0.0, 0.65) - centre;
            let scene = Scene { rot, t, ..tilted_scene() };
            let img = degrade(&scene.render(), 0.0, 0.0, 0.0, 0);
            let c = detect_checkerboard(&img, (9, 6), &DetectOptions::default()).unwrap();
            let truth = scene.truth();
            let worst =
                c.points.iter().zip(&truth).map(|(a, b)| (a - b).norm()).fold(0.0, f64::max);
            assert!(worst < 0.1, "spin {spin}: worst error {worst}");
        }
    }

    #[test]
    fn left_and_right_views_of_one_board_give_the_same_corner_order() {
        // Property: corner k is the same physical corner in both images (each within 0.06 px of
        // its own truth; measured 0.03 px), for a 10 cm baseline stereo pair.
        let left = tilted_scene();
        let right = Scene { t: left.t - Vector3::new(0.1, 0.0, 0.0), ..tilted_scene() };
        for scene in [left, right] {
            let img = degrade(&scene.render(), 0.0, 0.0, 0.0, 0);
            let c = detect_checkerboard(&img, (9, 6), &DetectOptions::default()).unwrap();
            let worst = c
                .points
                .iter()
                .zip(&scene.truth())
                .map(|(a, b)| (a - b).norm())
                .fold(0.0, f64::max);
            assert!(worst < 0.06, "worst error {worst}");
        }
    }

    #[test]
    fn blurred_noisy_unevenly_lit_board_is_found_with_rms_below_0_2_px() {
        // Underwater-like: blur σ = 2 px, noise σ = 6 grey levels, light falling to 40% across.
        let scene = tilted_scene();
        let img = degrade(&scene.render(), 2.0, 0.6, 6.0, 7);
        let c = detect_checkerboard(&img, (9, 6), &DetectOptions::default()).unwrap();
        let e = rms(&c, &scene.truth());
        assert!(e < 0.2, "rms {e}");
    }

    #[test]
    fn partly_out_of_view_board_fails_with_the_number_of_corners_found() {
        // Shift the board so that its right part leaves the image: must fail, not return corners.
        let scene = Scene { t: Vector3::new(0.12, -0.1, 0.6), ..tilted_scene() };
        let img = degrade(&scene.render(), 0.0, 0.0, 0.0, 0);
        let err = detect_checkerboard(&img, (9, 6), &DetectOptions::default()).unwrap_err();
        match &err {
            DetectFailure::Incomplete { found, expected, .. } => {
                assert_eq!(*expected, 54);
                assert!(*found < 54 && *found >= 40, "found {found}");
            }
            other => panic!("expected Incomplete, got {other:?}"),
        }
        assert!(err.to_string().contains("of 54 corners"), "{err}");
    }

    #[test]
    fn blank_image_fails_as_low_contrast_and_noise_image_as_no_structure() {
        let blank = GrayImage::from_pixel(320, 240, Luma([40]));
        assert!(matches!(
            detect_checkerboard(&blank, (9, 6), &DetectOptions::default()),
            Err(DetectFailure::LowContrast { .. })
        ));
        let mut rng = Rng::new(3);
        let noise = GrayImage::from_fn(320, 240, |_, _| Luma([(rng.uniform() * 256.0) as u8]));
        let err = detect_checkerboard(&noise, (9, 6), &DetectOptions::default()).unwrap_err();
        assert!(matches!(err, DetectFailure::NoStructure { .. }), "{err:?}");
    }

    /// A grid whose four outer corners are collinear has no right-handed ordering, so
    /// `choose_order` gives `None` (it used to panic in an `expect`); moving one corner off the
    /// line gives an ordering.
    #[test]
    fn collinear_grid_has_no_order_and_a_bent_one_has() {
        let img = GrayF32::new(64, 64);
        for pattern in [(3, 2), (3, 3)] {
            let line = |i: usize, j: usize| Vector2::new((i + 3 * j) as f64, (i + 3 * j) as f64);
            assert!(choose_order(&img, pattern, pattern, &line).is_none());
            let bent = |i: usize, j: usize| {
                if (i, j) == (0, 0) { Vector2::new(1.0, 0.0) } else { line(i, j) }
            };
            assert!(choose_order(&img, pattern, pattern, &bent).is_some());
        }
    }

    #[test]
    fn wrong_pattern_size_is_reported_not_returned() {
        // A 9x6 board asked for as 8x5 must fail naming the size found.
        let scene = tilted_scene();
        let img = degrade(&scene.render(), 0.0, 0.0, 0.0, 0);
        let err = detect_checkerboard(&img, (8, 5), &DetectOptions::default()).unwrap_err();
        assert_eq!(
            err,
            DetectFailure::WrongSize {
                grid_cols: err_cols(&err),
                grid_rows: err_rows(&err),
                cols: 8,
                rows: 5
            }
        );
        let mut dims = [err_cols(&err), err_rows(&err)];
        dims.sort();
        assert_eq!(dims, [6, 9]);
    }

    fn err_cols(e: &DetectFailure) -> usize {
        if let DetectFailure::WrongSize { grid_cols, .. } = e { *grid_cols } else { 0 }
    }
    fn err_rows(e: &DetectFailure) -> usize {
        if let DetectFailure::WrongSize { grid_rows, .. } = e { *grid_rows } else { 0 }
    }

    #[test]
    fn symmetric_pattern_starts_at_the_corner_nearest_the_image_top_left() {
        // 8x6 (cols+rows even) upright: corner 0 is the top-left one; 0.1 px max error.
        let scene = Scene { pattern: (8, 6), ..tilted_scene() };
        let img = degrade(&scene.render(), 0.0, 0.0, 0.0, 0);
        let c = detect_checkerboard(&img, (8, 6), &DetectOptions::default()).unwrap();
        let worst =
            c.points.iter().zip(&scene.truth()).map(|(a, b)| (a - b).norm()).fold(0.0, f64::max);
        assert!(worst < 0.06, "worst {worst}");
    }
}

//! Organised clouds: points that came from an image grid (a disparity map), so that the image
//! neighbours of a point are its candidate 3-D neighbours and no k-d tree is needed.
//!
//! [`OrganisedCloud`] is the view: a `width x height` grid whose cells hold the index of the point
//! seen through that pixel, or nothing. On it:
//!
//! - [`OrganisedCloud::statistical_outlier_indices`]: statistical outlier removal with the
//!   `(2r+1)²` image window in place of the `k` nearest neighbours;
//! - [`OrganisedCloud::normals`]: PCA normals over the window, without the neighbours across a
//!   depth discontinuity.
//!
//! Both visit each window directly (`(2r+1)²` grid lookups per point, in parallel on
//! [`crate::par`]), which is O(n·r²) with no tree to build. The k-d tree functions of
//! [`crate::cloud`] stay the choice for unorganised input.
//!
//! # Window and k
//!
//! A full window of radius `r` holds `(2r+1)² − 1` neighbours: 8 for `r = 1`, 24 for `r = 2`,
//! 48 for `r = 3`. [`window_radius_for_k`] gives the smallest `r` whose full window holds at least
//! `k` neighbours (k = 16 or 24 → r = 2), which is how the pipeline maps its `k` options.

use crate::error::{Error, Result};
use nalgebra::{Matrix3, SymmetricEigen, Vector3};

/// Grid cell without a point.
const EMPTY: u32 = u32::MAX;

/// Largest grid accepted (cells): 2²⁸, e.g. 16384 x 16384, far beyond any camera here; it bounds
/// the allocation a corrupt size could ask for.
const MAX_CELLS: usize = 1 << 28;

/// Default depth-discontinuity bound of [`OrganisedCloud::normals`]: a neighbour is used when its
/// range from the viewpoint differs from the centre's by at most 2 % of the centre's range (the
/// value of PCL's `max_depth_change_factor` default, 0.02, used here as a relative bound).
pub const DEFAULT_MAX_DEPTH_CHANGE: f64 = 0.02;

/// The smallest window radius `r` whose full `(2r+1)²` window holds at least `k` neighbours
/// (itself excluded): 1 for k ≤ 8, 2 for k ≤ 24, 3 for k ≤ 48. At least 1; a `k` beyond the
/// largest accepted window gives [`MAX_RADIUS_PX`]` + 1`, which the window functions refuse
/// with a clear error (no overflow for any `k`).
pub fn window_radius_for_k(k: usize) -> usize {
    let mut r = 1;
    while r <= MAX_RADIUS_PX && (2 * r + 1) * (2 * r + 1) - 1 < k {
        r += 1;
    }
    r
}

/// The largest window radius accepted, px.
pub const MAX_RADIUS_PX: usize = 64;

/// An organised view of a cloud: which point each pixel of a `width x height` grid sees.
#[derive(Debug, Clone)]
pub struct OrganisedCloud<'a> {
    positions: &'a [Vector3<f64>],
    pixels: &'a [[u32; 2]],
    width: usize,
    height: usize,
    grid: Vec<u32>,
}

impl<'a> OrganisedCloud<'a> {
    /// The view of `positions`, point `i` seen through pixel `pixels[i] = [x, y]` of a
    /// `(width, height)` grid (for a [`crate::triangulate::DisparityCloud`]: its `pixels` and the
    /// rectified left image's size).
    ///
    /// Errors when the lengths differ, a pixel lies outside the grid, two points share a pixel,
    /// a position is not finite, or the grid is empty or absurdly large.
    pub fn new(
        positions: &'a [Vector3<f64>],
        pixels: &'a [[u32; 2]],
        (width, height): (u32, u32),
    ) -> Result<Self> {
        if positions.len() != pixels.len() {
            return Err(Error::Mismatch(format!(
                "organised cloud: {} positions but {} pixels; give one pixel per point (DisparityCloud::pixels)",
                positions.len(),
                pixels.len()
            )));
        }
        let (w, h) = (width as usize, height as usize);
        let cells = w.checked_mul(h).filter(|&c| c > 0 && c <= MAX_CELLS).ok_or_else(|| {
            Error::invalid("grid size", format!("{width}x{height} is not a usable image size; give the size of the image the pixels index"))
        })?;
        if positions.len() >= EMPTY as usize {
            return Err(Error::invalid(
                "positions",
                format!("{} points do not fit a 32-bit index", positions.len()),
            ));
        }
        let mut grid = vec![EMPTY; cells];
        for (i, &[x, y]) in pixels.iter().enumerate() {
            if x >= width || y >= height {
                return Err(Error::invalid(
                    "pixels",
                    format!("point {i} has pixel ({x}, {y}), outside the {width}x{height} grid"),
                ));
            }
            let cell = &mut grid[y as usize * w + x as usize];
            if *cell != EMPTY {
                return Err(Error::invalid(
                    "pixels",
                    format!(
                        "points {} and {i} share pixel ({x}, {y}); an organised cloud has one point per pixel",
                        *cell
                    ),
                ));
            }
            *cell = i as u32;
        }
        if let Some(i) = positions.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
            return Err(Error::invalid(
                "positions",
                format!("point {i} is not finite ({:?})", positions[i]),
            ));
        }
        Ok(OrganisedCloud { positions, pixels, width: w, height: h, grid })
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// Whether the view has no points.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// The points' positions.
    pub fn positions(&self) -> &[Vector3<f64>] {
        self.positions
    }

    /// The pixel of each point.
    pub fn pixels(&self) -> &[[u32; 2]] {
        self.pixels
    }

    /// Grid size `(width, height)`.
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// The point seen through pixel `(x, y)`, if any (`None` also outside the grid).
    pub fn point_at(&self, x: usize, y: usize) -> Option<usize> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let c = self.grid[y * self.width + x];
        (c != EMPTY).then_some(c as usize)
    }

    /// Calls `f(j)` for every point `j ≠ i` in the `(2r+1)²` window around point `i`'s pixel.
    #[inline]
    fn for_window(&self, i: usize, r: usize, mut f: impl FnMut(usize)) {
        let [x, y] = self.pixels[i];
        let (x, y) = (x as usize, y as usize);
        let (x0, x1) = (x.saturating_sub(r), (x + r).min(self.width - 1));
        let (y0, y1) = (y.saturating_sub(r), (y + r).min(self.height - 1));
        for yy in y0..=y1 {
            let row = &self.grid[yy * self.width + x0..=yy * self.width + x1];
            for &c in row {
                if c != EMPTY && c as usize != i {
                    f(c as usize);
                }
            }
        }
    }

    /// Statistical outlier removal on the grid: for each point the mean distance `m_i` to the
    /// points in its `(2·radius_px+1)²` image window (itself excluded); with `μ`, `σ` the mean
    /// and standard deviation of the `m_i`, a point is kept when `m_i ≤ μ + std_ratio·σ` (the rule
    /// of [`super::statistical_outlier_indices`]). Returns the kept indices, ascending.
    ///
    /// What differs from the k-d tree version: the window neighbours are the image neighbours,
    /// not exactly the `k` nearest in 3-D (across a depth edge they include the far side, so
    /// points along depth edges score higher); their number varies with the valid pixels around
    /// (`m_i` is the mean over those present); and a point with no valid window neighbour is an
    /// outlier (removed, and left out of `μ` and `σ`).
    pub fn statistical_outlier_indices(
        &self,
        radius_px: usize,
        std_ratio: f64,
    ) -> Result<Vec<usize>> {
        check_radius(radius_px)?;
        if !std_ratio.is_finite() {
            return Err(Error::invalid("std_ratio", format!("must be finite, got {std_ratio}")));
        }
        let idx: Vec<usize> = (0..self.len()).collect();
        let mean_dist: Vec<f64> = crate::par::par_map(&idx, |&i| {
            let p = self.positions[i];
            let (mut sum, mut n) = (0.0, 0usize);
            self.for_window(i, radius_px, |j| {
                sum += (self.positions[j] - p).norm();
                n += 1;
            });
            if n == 0 { f64::INFINITY } else { sum / n as f64 }
        });
        Ok(super::keep_within_mean_plus_std(&mean_dist, std_ratio))
    }

    /// Normals by PCA over the image window: for each point, the covariance of itself and the
    /// points of its `(2·radius_px+1)²` window whose range from `viewpoint` is within
    /// `max_depth_change` (relative: `|‖q − v‖ − ‖p − v‖| ≤ max_depth_change·‖p − v‖`) of the
    /// centre's; the normal is the eigenvector of the smallest eigenvalue, flipped toward
    /// `viewpoint` (`n·(v − p) ≥ 0`), as [`super::estimate_normals`] does.
    ///
    /// This is the covariance method of PCL's organised normal estimation
    /// (`IntegralImageNormalEstimation` with `COVARIANCE_MATRIX`), but with the depth check made per
    /// neighbour against the centre instead of through PCL's depth-change map and adaptive window;
    /// that check is why the window is visited directly rather than summed from integral images
    /// (a summed-area table cannot leave out the neighbours beyond a depth edge).
    ///
    /// Fallback: a point with fewer than 3 usable neighbours, or whose usable neighbours are
    /// collinear with it (second-smallest eigenvalue about ≤ 1e-12 of the largest), gets the unit view
    /// direction `(v − p)/‖v − p‖` (`(0, 0, −1)` if `p = v`). Never NaN.
    pub fn normals(
        &self,
        radius_px: usize,
        max_depth_change: f64,
        viewpoint: &Vector3<f64>,
    ) -> Result<Vec<Vector3<f64>>> {
        check_radius(radius_px)?;
        if !(max_depth_change.is_finite() && max_depth_change > 0.0) {
            return Err(Error::invalid(
                "max_depth_change",
                format!("must be a finite fraction > 0 (e.g. 0.02), got {max_depth_change}"),
            ));
        }
        if !viewpoint.iter().all(|v| v.is_finite()) {
            return Err(Error::invalid("viewpoint", format!("must be finite, got {viewpoint:?}")));
        }
        let idx: Vec<usize> = (0..self.len()).collect();
        // Each point's range from the viewpoint, once (every point is a neighbour ~(2r+1)² times).
        let ranges: Vec<f64> =
            crate::par::par_map(&idx, |&i| (viewpoint - self.positions[i]).norm());
        Ok(crate::par::par_map(&idx, |&i| {
            let p = self.positions[i];
            let view = viewpoint - p;
            let range = ranges[i];
            let bound = max_depth_change * range;
            // Moments about the centre point: the offsets are millimetres, so the covariance
            // E[dd^T] - E[d]E[d]^T loses nothing to cancellation. The six distinct entries of
            // the symmetric sum only.
            let (mut s1, mut n) = (Vector3::zeros(), 1usize);
            let [mut xx, mut xy, mut xz, mut yy, mut yz, mut zz] = [0.0f64; 6];
            self.for_window(i, radius_px, |j| {
                if (ranges[j] - range).abs() <= bound {
                    let d = self.positions[j] - p;
                    s1 += d;
                    xx += d.x * d.x;
                    xy += d.x * d.y;
                    xz += d.x * d.z;
                    yy += d.y * d.y;
                    yz += d.y * d.z;
                    zz += d.z * d.z;
                    n += 1;
                }
            });
            let s2 = Matrix3::new(xx, xy, xz, xy, yy, yz, xz, yz, zz);
            let fallback = || if range > 0.0 { view / range } else { -Vector3::z() };
            if n < 4 {
                return fallback();
            }
            let mean = s1 / n as f64;
            let cov = s2 / n as f64 - mean * mean.transpose();
            let Some(mut nrm) = plane_normal(&cov) else { return fallback() };
            if nrm.dot(&view) < 0.0 {
                nrm = -nrm;
            }
            nrm
        }))
    }
}

/// The grid of an [`OrganisedCloud`] without the arrays it indexes: what
/// [`OrganisedCloud::retain`] gives, for [`OrganisedCloud::with_grid`] over the selected arrays.
#[derive(Debug, Clone)]
pub struct PixelGrid {
    width: usize,
    height: usize,
    cells: Vec<u32>,
}

impl<'a> OrganisedCloud<'a> {
    /// The grid restricted to the points `keep` (ascending indices into this view's points):
    /// point `keep[j]` becomes point `j`, the cells of the others are emptied. One pass over the
    /// grid, reusing its allocation; pair it with the selected arrays by [`Self::with_grid`].
    ///
    /// Errors when `keep` is not ascending or indexes past the points.
    pub fn retain(self, keep: &[usize]) -> Result<PixelGrid> {
        if keep.windows(2).any(|w| w[0] >= w[1]) || keep.last().is_some_and(|&i| i >= self.len()) {
            return Err(Error::invalid(
                "keep",
                format!("must be ascending indices below {}", self.len()),
            ));
        }
        let mut new_index = vec![EMPTY; self.len()];
        for (j, &i) in keep.iter().enumerate() {
            new_index[i] = j as u32;
        }
        let mut cells = self.grid;
        for c in &mut cells {
            if *c != EMPTY {
                *c = new_index[*c as usize];
            }
        }
        Ok(PixelGrid { width: self.width, height: self.height, cells })
    }

    /// The view of `positions` / `pixels` over a grid made by [`Self::retain`] (those arrays
    /// selected by the same `keep`, as [`crate::cloud::PointCloud::select`] gives them). Checks
    /// that every point's pixel holds that point and that the positions are finite (O(points));
    /// errors name what does not match.
    pub fn with_grid(
        positions: &'a [Vector3<f64>],
        pixels: &'a [[u32; 2]],
        grid: PixelGrid,
    ) -> Result<Self> {
        let PixelGrid { width, height, cells } = grid;
        let filled = cells.iter().filter(|&&c| c != EMPTY).count();
        if positions.len() != pixels.len() || positions.len() != filled {
            return Err(Error::Mismatch(format!(
                "organised grid holds {filled} points but given {} positions and {} pixels; give the arrays selected by the same indices",
                positions.len(),
                pixels.len()
            )));
        }
        for (i, &[x, y]) in pixels.iter().enumerate() {
            let (x, y) = (x as usize, y as usize);
            if x >= width || y >= height || cells[y * width + x] != i as u32 {
                return Err(Error::Mismatch(format!(
                    "point {i}'s pixel ({x}, {y}) does not hold it in the organised grid; give the arrays selected by the same indices"
                )));
            }
        }
        if let Some(i) = positions.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
            return Err(Error::invalid(
                "positions",
                format!("point {i} is not finite ({:?})", positions[i]),
            ));
        }
        Ok(OrganisedCloud { positions, pixels, width, height, grid: cells })
    }

    /// Triangles straight from the grid, as PCL's `OrganizedFastMesh` makes them: each 2x2 quad
    /// of neighbouring pixels gives up to two triangles. With all four corners present it is
    /// split along the diagonal that keeps more triangles (ties: the shorter diagonal in 3-D);
    /// with three, the one triangle of those. A triangle is kept when each of its edges is at
    /// most `max_edge_depth_ratio` times the nearer endpoint's distance from the origin (the
    /// camera), the depth-discontinuity test of [`crate::mesh::DisparityMeshOptions`], and,
    /// with a `mask` (non-zero = inside, the grid's size), when its three pixels are inside.
    ///
    /// Triangles are listed by quad in row-major order, each counter-clockwise as the camera sees
    /// it (image winding: top-left, bottom-left, top-right turn the face toward a camera at the
    /// origin looking along +z with y down). Edges span 1 or √2 pixels, so no triangle bridges
    /// a hole, and neighbouring triangles share their edges (no T-junctions).
    pub fn grid_triangles(
        &self,
        max_edge_depth_ratio: f64,
        mask: Option<&image::GrayImage>,
    ) -> Result<Vec<[u32; 3]>> {
        crate::error::ensure_positive("max_edge_depth_ratio", max_edge_depth_ratio)?;
        if let Some(m) = mask
            && (m.width() as usize, m.height() as usize) != (self.width, self.height)
        {
            return Err(Error::Mismatch(format!(
                "mask is {}x{} but the organised cloud's grid is {}x{}; give the mask of the rectified left image",
                m.width(),
                m.height(),
                self.width,
                self.height
            )));
        }
        let (w, h) = (self.width, self.height);
        if w < 2 || h < 2 {
            return Ok(Vec::new());
        }
        let range: Vec<f64> = crate::par::par_map(self.positions, |p| p.norm());
        let inside = |cell: usize| mask.is_none_or(|m| m.as_raw()[cell] != 0);
        let ratio2 = max_edge_depth_ratio * max_edge_depth_ratio;
        // Squared 3-D length of an edge and whether it passes the discontinuity test.
        let edge = |a: u32, b: u32| -> (f64, bool) {
            let d2 = (self.positions[a as usize] - self.positions[b as usize]).norm_squared();
            let near = range[a as usize].min(range[b as usize]);
            (d2, d2 <= ratio2 * near * near)
        };
        let ok = |a: u32, b: u32| edge(a, b).1;
        let rows: Vec<usize> = (0..h - 1).collect();
        let per_row = crate::par::par_map(&rows, |&y| {
            let mut out = Vec::new();
            let at = |x: usize, yy: usize| {
                let cell = yy * w + x;
                let c = self.grid[cell];
                (c != EMPTY && inside(cell)).then_some(c)
            };
            let tri =
                |t: [u32; 3]| (ok(t[0], t[1]) && ok(t[1], t[2]) && ok(t[2], t[0])).then_some(t);
            for x in 0..w - 1 {
                match (at(x, y), at(x + 1, y), at(x, y + 1), at(x + 1, y + 1)) {
                    (Some(a), Some(b), Some(c), Some(d)) => {
                        let (ab, ac, bd, cd) = (ok(a, b), ok(a, c), ok(b, d), ok(c, d));
                        let ((l_ad, ad), (l_bc, bc)) = (edge(a, d), edge(b, c));
                        // Diagonal a–d: (a, c, d), (a, d, b); diagonal b–c: (a, c, b), (b, c, d).
                        let on_ad = [
                            (ac && cd && ad).then_some([a, c, d]),
                            (ad && bd && ab).then_some([a, d, b]),
                        ];
                        let on_bc = [
                            (ac && bc && ab).then_some([a, c, b]),
                            (bc && cd && bd).then_some([b, c, d]),
                        ];
                        let count = |ts: &[Option<[u32; 3]>; 2]| ts.iter().flatten().count();
                        let (n_ad, n_bc) = (count(&on_ad), count(&on_bc));
                        let pick = if n_ad > n_bc || (n_ad == n_bc && l_ad <= l_bc) {
                            on_ad
                        } else {
                            on_bc
                        };
                        out.extend(pick.into_iter().flatten());
                    }
                    (None, Some(b), Some(c), Some(d)) => out.extend(tri([b, c, d])),
                    (Some(a), None, Some(c), Some(d)) => out.extend(tri([a, c, d])),
                    (Some(a), Some(b), None, Some(d)) => out.extend(tri([a, d, b])),
                    (Some(a), Some(b), Some(c), None) => out.extend(tri([a, c, b])),
                    _ => {}
                }
            }
            out
        });
        Ok(per_row.concat())
    }
}

/// The unit eigenvector of the smallest eigenvalue of the symmetric covariance `cov` (sign
/// arbitrary), or `None` when the points do not span a plane (collinear: the second invariant
/// λ_max·λ_mid + … ≤ 1e-12·trace², about λ_mid ≤ 1e-12·λ_max; or no finite result).
///
/// Eigenvalues in closed form (the trigonometric solution of the characteristic cubic, as PCL's
/// `eigen33` does), then the eigenvector as the longest cross product of two rows of
/// `cov − λ_min·I`; when those are all tiny (λ_min nearly repeated, or a badly conditioned
/// cubic) nalgebra's iterative `SymmetricEigen` decides. Several times faster than calling
/// `SymmetricEigen` for every point.
fn plane_normal(cov: &Matrix3<f64>) -> Option<Vector3<f64>> {
    let (a00, a01, a02, a11, a12, a22) =
        (cov[(0, 0)], cov[(0, 1)], cov[(0, 2)], cov[(1, 1)], cov[(1, 2)], cov[(2, 2)]);
    let q = (a00 + a11 + a22) / 3.0;
    let p1 = a01 * a01 + a02 * a02 + a12 * a12;
    let p2 = (a00 - q).powi(2) + (a11 - q).powi(2) + (a22 - q).powi(2) + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    if !(p.is_finite() && p > 0.0) {
        return None; // isotropic or a single point: no plane
    }
    let b = (cov - Matrix3::identity() * q) / p;
    let phi = (0.5 * b.determinant()).clamp(-1.0, 1.0).acos() / 3.0;
    let l_max = q + 2.0 * p * phi.cos();
    let l_min = q + 2.0 * p * (phi + 2.0 * std::f64::consts::FRAC_PI_3).cos();
    // Collinear points: λ_mid ≈ 0. The cubic cannot tell (near a double root acos loses half
    // the digits), but the sum of the principal 2x2 minors, λ_max·λ_mid + λ_max·λ_min +
    // λ_mid·λ_min, computed from the entries, can.
    let minors = a00 * a11 - a01 * a01 + a00 * a22 - a02 * a02 + a11 * a22 - a12 * a12;
    let trace = 3.0 * q;
    if l_max <= 0.0 || minors <= 1e-12 * trace * trace {
        return None;
    }
    let m = cov - Matrix3::identity() * l_min;
    let (r0, r1, r2) = (m.row(0).transpose(), m.row(1).transpose(), m.row(2).transpose());
    let c = [r0.cross(&r1), r0.cross(&r2), r1.cross(&r2)];
    let best = c.iter().max_by(|a, b| a.norm_squared().total_cmp(&b.norm_squared()))?;
    // The longest cross product is at least (λ_max − λ_min)(λ_mid − λ_min)/√3 (the adjugate of
    // the shifted matrix); far below λ_max·λ_mid, λ_min's eigenspace is not one-dimensional to
    // working precision.
    if best.norm() > 1e-6 * minors {
        let n = best.normalize();
        return n.iter().all(|v| v.is_finite()).then_some(n);
    }
    let eig = SymmetricEigen::new(*cov);
    let n: Vector3<f64> = eig.eigenvectors.column(eig.eigenvalues.imin()).normalize();
    n.iter().all(|v| v.is_finite()).then_some(n)
}

fn check_radius(radius_px: usize) -> Result<()> {
    if radius_px == 0 {
        return Err(Error::invalid(
            "radius_px",
            "the window radius must be at least 1 pixel (a 3x3 window)",
        ));
    }
    if radius_px > MAX_RADIUS_PX {
        return Err(Error::invalid(
            "radius_px",
            format!(
                "{radius_px} px is an absurd window radius; give 1 to {MAX_RADIUS_PX} (k = 24 is r = 2)"
            ),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    /// A `w x h` grid seeing the plane `n·p = 0.6 m` (n = (0.1, −0.05, 1) normalised) through a
    /// pinhole with f = 500 px at the origin: every pixel has a point. Returns points, pixels, n.
    fn plane_grid(w: u32, h: u32) -> (Vec<Vector3<f64>>, Vec<[u32; 2]>, Vector3<f64>) {
        let n = Vector3::new(0.1, -0.05, 1.0).normalize();
        let d = 0.6; // n·p = d
        let (mut pts, mut px) = (Vec::new(), Vec::new());
        for y in 0..h {
            for x in 0..w {
                let ray = Vector3::new(
                    (x as f64 - w as f64 / 2.0) / 500.0,
                    (y as f64 - h as f64 / 2.0) / 500.0,
                    1.0,
                );
                pts.push(ray * (d / n.dot(&ray)));
                px.push([x, y]);
            }
        }
        (pts, px, n)
    }

    /// Property: the closed-form plane normal equals nalgebra's `SymmetricEigen` smallest
    /// eigenvector (up to sign) to 1e-7 on 2000 random covariances of flattened point sets
    /// (eigenvalue ratios from 1e-6 to 0.5), and declines collinear and isotropic ones.
    #[test]
    fn closed_form_normal_matches_symmetric_eigen() {
        let mut rng = Rng::new(5);
        for _ in 0..2000 {
            // A random rotation times diag(1, s, t) with t < s ≤ 1.
            let axis = Vector3::new(rng.normal(), rng.normal(), rng.normal()).normalize();
            let rot = nalgebra::Rotation3::from_axis_angle(
                &nalgebra::Unit::new_normalize(axis),
                rng.range(0.0, 3.1),
            );
            let s = rng.range(0.05, 1.0);
            let t = s * 10f64.powf(rng.range(-6.0, -0.3));
            let cov = rot.matrix()
                * Matrix3::from_diagonal(&Vector3::new(1.0, s, t))
                * rot.matrix().transpose()
                * 1e-6;
            let n = plane_normal(&cov).expect("a plane");
            let e = SymmetricEigen::new(cov);
            let m: Vector3<f64> = e.eigenvectors.column(e.eigenvalues.imin()).into_owned();
            assert!(n.dot(&m).abs() > 1.0 - 1e-7, "{n:?} vs {m:?} (s {s}, t {t})");
        }
        let d = Vector3::new(1.0, 2.0, 3.0);
        assert!(plane_normal(&(d * d.transpose())).is_none(), "collinear");
        assert!(plane_normal(&Matrix3::identity()).is_none(), "isotropic");
        assert!(plane_normal(&Matrix3::zeros()).is_none(), "one point");
    }

    /// `retain` + `with_grid` give the view `new` builds from the selected arrays (same point at
    /// every cell); an unsorted or out-of-range selection, or arrays that are not the selection,
    /// are errors.
    #[test]
    fn retain_equals_a_fresh_view_of_the_selection() {
        let (pts, px, _) = plane_grid(23, 17);
        let keep: Vec<usize> = (0..pts.len()).filter(|i| i % 3 != 1 && i % 7 != 2).collect();
        let (kp, kx): (Vec<_>, Vec<_>) = keep.iter().map(|&i| (pts[i], px[i])).unzip();
        let fresh = OrganisedCloud::new(&kp, &kx, (23, 17)).unwrap();
        let grid = OrganisedCloud::new(&pts, &px, (23, 17)).unwrap().retain(&keep).unwrap();
        let kept = OrganisedCloud::with_grid(&kp, &kx, grid.clone()).unwrap();
        assert_eq!(kept.grid, fresh.grid);
        assert_eq!(kept.len(), keep.len());
        let org = OrganisedCloud::new(&pts, &px, (23, 17)).unwrap();
        assert!(org.clone().retain(&[2, 1]).is_err());
        assert!(org.retain(&[pts.len()]).is_err());
        assert!(OrganisedCloud::with_grid(&kp[..3], &kx[..3], grid.clone()).is_err());
        let mut swapped = kx.clone();
        swapped.swap(0, 1);
        assert!(OrganisedCloud::with_grid(&kp, &swapped, grid).is_err());
    }

    #[test]
    fn window_radius_matches_k() {
        assert_eq!([1, 8, 9, 16, 24, 25, 48].map(window_radius_for_k), [1, 1, 2, 2, 2, 3, 3]);
        // Property: any k terminates without overflow, and one too large for the largest window
        // maps to a radius the window functions refuse.
        assert_eq!(window_radius_for_k(usize::MAX), MAX_RADIUS_PX + 1);
        assert!(check_radius(window_radius_for_k(usize::MAX)).is_err());
        assert!(check_radius(window_radius_for_k((2 * MAX_RADIUS_PX + 1).pow(2) - 1)).is_ok());
    }

    /// Property: on an exact plane every normal equals the plane's normal, facing the origin, to
    /// 1e-9 (also at the grid border and next to holes in the grid), for r = 1, 2, 3.
    #[test]
    fn normals_of_an_exact_plane_are_exact() {
        let (pts, px, n) = plane_grid(40, 30);
        // Holes: drop every 7th point two pixels or more inside the border (so that even a corner
        // keeps its 3 neighbours at r = 1).
        let inside = |[x, y]: [u32; 2]| (2..38).contains(&x) && (2..28).contains(&y);
        let keep: Vec<usize> = (0..pts.len()).filter(|&i| !(inside(px[i]) && i % 7 == 3)).collect();
        let pts: Vec<_> = keep.iter().map(|&i| pts[i]).collect();
        let px: Vec<_> = keep.iter().map(|&i| px[i]).collect();
        let org = OrganisedCloud::new(&pts, &px, (40, 30)).unwrap();
        for r in [1, 2, 3] {
            let normals = org.normals(r, DEFAULT_MAX_DEPTH_CHANGE, &Vector3::zeros()).unwrap();
            for (i, m) in normals.iter().enumerate() {
                // n points away from the origin (n·p = d > 0); the normal faces the origin.
                assert!((m + n).norm() < 1e-9, "r {r} point {i}: {m:?} vs {:?}", -n);
            }
        }
    }

    /// Property: a step in depth (two planes, 0.5 m and 0.7 m) does not bend the normals next
    /// to the step: with the depth bound every normal is the plane's (within 1e-9); without it
    /// (bound 1.0 lets everything in) the points along the step tilt by more than 10°.
    #[test]
    fn depth_bound_keeps_normals_sharp_at_a_step() {
        let (w, h) = (30u32, 20u32);
        let (mut pts, mut px) = (Vec::new(), Vec::new());
        for y in 0..h {
            for x in 0..w {
                let z = if x < w / 2 { 0.5 } else { 0.7 };
                pts.push(Vector3::new(
                    (x as f64 - 15.0) / 500.0 * z,
                    (y as f64 - 10.0) / 500.0 * z,
                    z,
                ));
                px.push([x, y]);
            }
        }
        let org = OrganisedCloud::new(&pts, &px, (w, h)).unwrap();
        let sharp = org.normals(2, DEFAULT_MAX_DEPTH_CHANGE, &Vector3::zeros()).unwrap();
        assert!(sharp.iter().all(|m| (m - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-9));
        let blurred = org.normals(2, 1.0, &Vector3::zeros()).unwrap();
        let tilted = blurred.iter().filter(|m| m.z > -10f64.to_radians().cos()).count();
        assert!(tilted >= 2 * h as usize, "only {tilted} normals tilted at the step");
    }

    /// Property: isolated points (no window neighbour) and points with too few or collinear
    /// neighbours get the unit view direction, never NaN; an isolated point is an outlier.
    #[test]
    fn sparse_points_fall_back_to_the_view_direction() {
        // A lone point, and a row of five (collinear; the ends have 2 neighbours in the window).
        let mut pts = vec![Vector3::new(0.1, 0.0, 1.0)];
        let mut px = vec![[0, 0]];
        for k in 0..5 {
            pts.push(Vector3::new(0.002 * k as f64, 0.0, 1.0));
            px.push([10 + k, 10]);
        }
        let org = OrganisedCloud::new(&pts, &px, (20, 20)).unwrap();
        let normals = org.normals(2, DEFAULT_MAX_DEPTH_CHANGE, &Vector3::zeros()).unwrap();
        for (p, m) in pts.iter().zip(&normals) {
            assert!((m + p.normalize()).norm() < 1e-12, "{m:?}");
        }
        let kept = org.statistical_outlier_indices(2, 1.0).unwrap();
        assert_eq!(kept, vec![1, 2, 3, 4, 5], "the isolated point must be the only outlier");
    }

    /// Property: far outliers injected into a noisy organised plane (each replacing the point of
    /// its pixel, 5–30 cm off the surface) are all removed with r = 2, α = 1, and at least 99 % of
    /// the clean points are kept (measured 2936 of 2940, 99.86 %).
    #[test]
    fn organised_removal_drops_injected_outliers() {
        let (mut pts, px, n) = plane_grid(60, 50);
        let mut rng = Rng::new(11);
        for p in &mut pts {
            *p += n * (0.0005 * rng.normal());
        }
        let mut bad = Vec::new();
        while bad.len() < 60 {
            let i = (rng.uniform() * pts.len() as f64) as usize % pts.len();
            if !bad.contains(&i) {
                bad.push(i);
                let off = rng.range(0.05, 0.3) * if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
                let range = pts[i].norm();
                pts[i] *= 1.0 + off / range;
            }
        }
        let org = OrganisedCloud::new(&pts, &px, (60, 50)).unwrap();
        let kept = org.statistical_outlier_indices(2, 1.0).unwrap();
        assert!(kept.iter().all(|i| !bad.contains(i)), "an outlier survived");
        let clean = pts.len() - bad.len();
        eprintln!("kept {} of {clean} clean points", kept.len());
        assert!(kept.len() as f64 >= 0.99 * clean as f64, "kept only {} of {clean}", kept.len());
    }

    /// Bad input gets an error naming it, never a panic.
    #[test]
    fn bad_input_is_an_error() {
        let pts = vec![Vector3::new(0.0, 0.0, 1.0), Vector3::new(0.01, 0.0, 1.0)];
        let msg = |r: Result<OrganisedCloud<'_>>| r.unwrap_err().to_string();
        assert!(msg(OrganisedCloud::new(&pts, &[[0, 0]], (4, 4))).contains("1 pixels"));
        assert!(
            msg(OrganisedCloud::new(&pts, &[[0, 0], [4, 0]], (4, 4)))
                .contains("outside the 4x4 grid")
        );
        assert!(msg(OrganisedCloud::new(&pts, &[[0, 0], [0, 4]], (4, 4))).contains("outside"));
        assert!(
            msg(OrganisedCloud::new(&pts, &[[1, 1], [1, 1]], (4, 4)))
                .contains("share pixel (1, 1)")
        );
        assert!(msg(OrganisedCloud::new(&pts, &[[0, 0], [1, 0]], (0, 4))).contains("grid size"));
        assert!(
            msg(OrganisedCloud::new(&pts, &[[0, 0], [1, 0]], (u32::MAX, u32::MAX)))
                .contains("grid size")
        );
        let nan = vec![Vector3::new(0.0, 0.0, 1.0), Vector3::new(f64::NAN, 0.0, 1.0)];
        assert!(
            msg(OrganisedCloud::new(&nan, &[[0, 0], [1, 0]], (4, 4)))
                .contains("point 1 is not finite")
        );
        let org = OrganisedCloud::new(&pts, &[[0, 0], [1, 0]], (4, 4)).unwrap();
        assert!(
            org.statistical_outlier_indices(0, 1.0).unwrap_err().to_string().contains("radius_px")
        );
        assert!(
            org.statistical_outlier_indices(2, f64::NAN)
                .unwrap_err()
                .to_string()
                .contains("std_ratio")
        );
        assert!(org.statistical_outlier_indices(2, f64::INFINITY).is_err());
        assert!(org.normals(0, 0.02, &Vector3::zeros()).is_err());
        assert!(org.normals(1000, 0.02, &Vector3::zeros()).is_err());
        assert!(org.normals(1, f64::NAN, &Vector3::zeros()).is_err());
        assert!(org.normals(1, 0.0, &Vector3::zeros()).is_err());
        assert!(org.normals(1, 0.02, &Vector3::new(f64::NAN, 0.0, 0.0)).is_err());
        // An empty view is fine and yields nothing.
        let empty = OrganisedCloud::new(&[], &[], (4, 4)).unwrap();
        assert!(empty.statistical_outlier_indices(1, 1.0).unwrap().is_empty());
        assert!(empty.normals(1, 0.02, &Vector3::zeros()).unwrap().is_empty());
    }
}

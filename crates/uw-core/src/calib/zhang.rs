//! Mono calibration of a central camera from views of a planar board (Zhang 2000), refined by
//! Levenberg-Marquardt over all intrinsics and per-view poses.
//!
//! # Method
//!
//! 1. Per view, the homography `H` with `s·(u, v, 1)ᵀ = H·(X, Y, 1)ᵀ` from board coordinates
//!    (metres, `Z = 0`) to pixels, by the normalised DLT (Hartley): both point sets are moved to
//!    zero mean and mean distance √2 before the SVD.
//! 2. `H = λ K [r1 r2 t]`, so with `B = K⁻ᵀ K⁻¹` every view gives `h1ᵀ B h2 = 0` and
//!    `h1ᵀ B h1 = h2ᵀ B h2`: two rows of the linear system `V b = 0` (`b` the entries of the
//!    symmetric `B`). We assume zero skew (`B12 = 0`), so `b = (B11, B22, B13, B23, B33)` and two
//!    views already determine it. `K` follows in closed form:
//!    `cx = -B13/B11`, `cy = -B23/B22`, `s = B33 - B13²/B11 - B23²/B22`, `fx = √(s/B11)`,
//!    `fy = √(s/B22)`. If the views are degenerate for that (all boards nearly parallel), the
//!    principal point is fixed at the image centre and only `fx, fy` are solved (as OpenCV does).
//! 3. Per view `[r1 r2 t] = K⁻¹H / ‖K⁻¹h1‖`, `r3 = r1 × r2`, projected onto SO(3) by SVD.
//! 4. LM minimises `Σ ‖π(K, dist, R_i X_j + t_i) − x_ij‖²` over `fx, fy, cx, cy, k1, k2, p1, p2,
//!    k3` (any of them may be held fixed) and the poses `(rvec_i, t_i)` (Rodrigues vector and
//!    translation of `cam_from_board`), with an analytic Jacobian.
//!
//! The model is [`crate::camera`]'s (OpenCV's), so the result can be compared 1:1 with OpenCV's
//! `calibrateCamera`.

use crate::camera::{Distortion, PinholeCamera};
use crate::error::{Error, Result};
use crate::optim::{LeastSquares, LmOptions, levenberg_marquardt};
use nalgebra::{
    DMatrix, DVector, Isometry3, Matrix2x3, Matrix3, Rotation3, SMatrix, Translation3,
    UnitQuaternion, Vector2, Vector3,
};

/// Number of intrinsic parameters in the order used throughout: `fx, fy, cx, cy, k1, k2, p1, p2, k3`.
pub const NUM_INTRINSICS: usize = 9;
/// Names of the intrinsic parameters, in parameter order.
pub const INTRINSIC_NAMES: [&str; NUM_INTRINSICS] =
    ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"];

/// The corners of a planar board found in one image of one camera.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewObservations {
    /// The caller's index of the view (e.g. the image number); results refer to views by it.
    pub view: usize,
    /// Board points in the board frame, metres, all with `z = 0`.
    pub object_points: Vec<Vector3<f64>>,
    /// Their pixel positions in the image, in the same order.
    pub image_points: Vec<Vector2<f64>>,
}

/// Which parameters the refinement estimates, and how outlier views are treated.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationOptions {
    /// Hold `k3` at zero (advisable with few views or a narrow field of view).
    pub fix_k3: bool,
    /// Hold `p1, p2` at zero.
    pub fix_tangential: bool,
    /// Hold all distortion coefficients at zero.
    pub fix_distortion: bool,
    /// A view is an outlier when its RMS reprojection error exceeds this multiple of the median
    /// view RMS (and [`CalibrationOptions::outlier_min_rms_px`]).
    pub outlier_factor: f64,
    /// Views with an RMS below this (pixels) are never outliers, however small the median is.
    pub outlier_min_rms_px: f64,
    /// Drop the outlier views and fit again (once).
    pub drop_outliers: bool,
    /// Iteration limit of each Levenberg-Marquardt run.
    pub max_iterations: usize,
    /// Choose `k3` and the tangential terms on evidence ([`select_distortion_model`]): each is
    /// fitted only when it lowers the reprojection error of views held out of the fit
    /// significantly. `fix_k3` / `fix_tangential` take a term out of the choice; `false` fits
    /// every term not held fixed.
    pub select_model: bool,
}

impl Default for CalibrationOptions {
    fn default() -> Self {
        CalibrationOptions {
            fix_k3: false,
            fix_tangential: false,
            fix_distortion: false,
            outlier_factor: 3.0,
            outlier_min_rms_px: 0.5,
            drop_outliers: false,
            max_iterations: 200,
            select_model: true,
        }
    }
}

impl CalibrationOptions {
    /// The options with the model's terms free and every other term fixed, without selection.
    pub fn with_model(&self, model: DistortionModel) -> Self {
        CalibrationOptions {
            fix_k3: !model.k3,
            fix_tangential: !model.tangential,
            select_model: false,
            ..self.clone()
        }
    }

    /// The distortion models the options allow, simplest first (`k1 k2` first; `k3` and the
    /// tangential pair only where not fixed).
    pub fn allowed_models(&self) -> Vec<DistortionModel> {
        let mut out = Vec::new();
        for tangential in [false, true] {
            for k3 in [false, true] {
                if (k3 && self.fix_k3) || (tangential && self.fix_tangential) {
                    continue;
                }
                out.push(DistortionModel { k3, tangential });
            }
        }
        out.sort_by_key(|m| m.num_terms());
        out
    }

    /// Indices (into the intrinsic order) of the estimated intrinsics.
    pub fn free_intrinsics(&self) -> Vec<usize> {
        (0..NUM_INTRINSICS)
            .filter(|&i| match i {
                0..=3 => true,
                4 | 5 => !self.fix_distortion,
                6 | 7 => !(self.fix_distortion || self.fix_tangential),
                _ => !(self.fix_distortion || self.fix_k3),
            })
            .collect()
    }
}

/// Result for one view of a mono or stereo fit.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewFit {
    /// The caller's view index.
    pub view: usize,
    /// Pose of the board in the camera frame.
    pub cam_from_board: Isometry3<f64>,
    /// RMS reprojection error over this view's points, pixels.
    pub rms_px: f64,
    /// Largest reprojection error in this view, pixels.
    pub max_px: f64,
}

/// A view whose fit is much worse than the others'.
#[derive(Debug, Clone, PartialEq)]
pub struct OutlierView {
    /// The caller's view index.
    pub view: usize,
    /// Its RMS reprojection error, pixels.
    pub rms_px: f64,
    /// Why it was flagged, in words.
    pub reason: String,
}

/// The result of [`calibrate_camera`].
#[derive(Debug, Clone, PartialEq)]
pub struct MonoCalibration {
    /// The fitted camera.
    pub camera: PinholeCamera,
    /// The views used in the final fit, in input order.
    pub views: Vec<ViewFit>,
    /// RMS reprojection error over all points of the final fit, pixels.
    pub rms_px: f64,
    /// Views flagged as outliers (by the first fit when they were dropped).
    pub outliers: Vec<OutlierView>,
    /// Views left out of the final fit (the outliers, if `drop_outliers`).
    pub dropped_views: Vec<usize>,
    /// Levenberg-Marquardt iterations of the final fit.
    pub iterations: usize,
    /// Whether the final fit met its convergence test.
    pub converged: bool,
    /// One standard deviation of every intrinsic from the final fit's covariance, in
    /// [`INTRINSIC_NAMES`] order; `None` for a parameter held fixed (or if the fit has no
    /// redundancy).
    pub intrinsics_std: [Option<f64>; NUM_INTRINSICS],
    /// How the distortion model was chosen, if it was ([`CalibrationOptions::select_model`]).
    pub model_selection: Option<ModelSelection>,
}

/// Which distortion terms beyond `k1 k2` a fit estimates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
pub struct DistortionModel {
    /// The sixth-order radial term `k3`.
    pub k3: bool,
    /// The tangential (decentring) terms `p1, p2`.
    pub tangential: bool,
}

impl DistortionModel {
    /// The fitted terms, e.g. `k1 k2 k3 p1 p2`.
    pub fn name(&self) -> &'static str {
        match (self.k3, self.tangential) {
            (false, false) => "k1 k2",
            (true, false) => "k1 k2 k3",
            (false, true) => "k1 k2 p1 p2",
            (true, true) => "k1 k2 k3 p1 p2",
        }
    }

    /// Number of distortion coefficients fitted.
    pub fn num_terms(&self) -> usize {
        2 + self.k3 as usize + 2 * self.tangential as usize
    }

    /// Whether every term of `other` is also in `self`.
    pub fn contains(&self, other: &DistortionModel) -> bool {
        (self.k3 || !other.k3) && (self.tangential || !other.tangential)
    }
}

/// How one distortion model did in [`select_distortion_model`].
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ModelScore {
    /// The model.
    pub model: DistortionModel,
    /// Its terms, as [`DistortionModel::name`].
    pub name: &'static str,
    /// RMS reprojection error over all held-out views (each view's pose fitted to its own
    /// corners with the intrinsics of the fit without it), pixels.
    pub held_out_rms_px: f64,
    /// RMS reprojection error of the fit to all views, pixels.
    pub fit_rms_px: f64,
    /// Bayesian information criterion of the fit to all views, `N ln(RSS/N) + p ln N` (`N`
    /// residuals, `p` parameters, poses included); lower is better. Reported, not used.
    pub bic: f64,
}

/// The outcome of [`select_distortion_model`].
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ModelSelection {
    /// The model chosen.
    pub chosen: DistortionModel,
    /// Every model tried, simplest first.
    pub scores: Vec<ModelScore>,
    /// Number of cross-validation folds (views are dealt into them in turn); 0 if there were
    /// too few views to hold any out.
    pub folds: usize,
    /// Why this model, in words: which terms the data asked for, by how much they lowered the
    /// held-out error, and which were left out as not significant.
    pub explanation: String,
}

// ---------------------------------------------------------------------------------------------
// Parameter packing and the projection with its derivatives.

/// The intrinsics of `cam` as a vector in [`INTRINSIC_NAMES`] order.
pub fn intrinsics_vector(cam: &PinholeCamera) -> [f64; NUM_INTRINSICS] {
    let d = cam.distortion;
    [cam.fx, cam.fy, cam.cx, cam.cy, d.k1, d.k2, d.p1, d.p2, d.k3]
}

/// A camera of size `width x height` from a vector in [`INTRINSIC_NAMES`] order.
pub fn camera_from_intrinsics(width: u32, height: u32, v: &[f64; NUM_INTRINSICS]) -> PinholeCamera {
    PinholeCamera {
        width,
        height,
        fx: v[0],
        fy: v[1],
        cx: v[2],
        cy: v[3],
        distortion: Distortion { k1: v[4], k2: v[5], p1: v[6], p2: v[7], k3: v[8] },
    }
}

/// Pixel of the camera-frame point `p` under intrinsics `k`, with its derivatives with respect to
/// the intrinsics (2x9) and to `p` (2x3).
pub(crate) fn project_with_jacobian(
    k: &[f64; NUM_INTRINSICS],
    p: &Vector3<f64>,
) -> (Vector2<f64>, SMatrix<f64, 2, NUM_INTRINSICS>, Matrix2x3<f64>) {
    let [fx, fy, cx, cy, k1, k2, p1, p2, k3] = *k;
    // Points behind or on the camera plane have no image; keep the maths finite so LM can back off.
    let z = if p.z.abs() < 1e-12 { 1e-12f64.copysign(p.z + 0.0) } else { p.z };
    let (a, b) = (p.x / z, p.y / z);
    let dist = Distortion { k1, k2, p1, p2, k3 };
    let n = Vector2::new(a, b);
    let d = dist.distort(n);
    let uv = Vector2::new(fx * d.x + cx, fy * d.y + cy);
    let r2 = a * a + b * b;
    let r4 = r2 * r2;
    let r6 = r4 * r2;
    let mut jk = SMatrix::<f64, 2, NUM_INTRINSICS>::zeros();
    jk[(0, 0)] = d.x;
    jk[(1, 1)] = d.y;
    jk[(0, 2)] = 1.0;
    jk[(1, 3)] = 1.0;
    jk[(0, 4)] = fx * a * r2;
    jk[(1, 4)] = fy * b * r2;
    jk[(0, 5)] = fx * a * r4;
    jk[(1, 5)] = fy * b * r4;
    jk[(0, 6)] = fx * 2.0 * a * b;
    jk[(1, 6)] = fy * (r2 + 2.0 * b * b);
    jk[(0, 7)] = fx * (r2 + 2.0 * a * a);
    jk[(1, 7)] = fy * 2.0 * a * b;
    jk[(0, 8)] = fx * a * r6;
    jk[(1, 8)] = fy * b * r6;
    let jd = dist.distort_jacobian(n);
    let jn = Matrix2x3::new(1.0 / z, 0.0, -a / z, 0.0, 1.0 / z, -b / z);
    let mut jp = jd * jn;
    jp.row_mut(0).scale_mut(fx);
    jp.row_mut(1).scale_mut(fy);
    (uv, jk, jp)
}

/// The rotation of a Rodrigues vector.
pub(crate) fn rotation(rvec: &Vector3<f64>) -> Rotation3<f64> {
    Rotation3::new(*rvec)
}

/// `R(ω)·p` and its derivative with respect to the Rodrigues vector `ω`:
/// `∂(R p)/∂ω = −R [p]ₓ J_r(ω)` with the right Jacobian of SO(3)
/// `J_r(ω) = I − (1 − cos θ)/θ² [ω]ₓ + (θ − sin θ)/θ³ [ω]ₓ²`, `θ = ‖ω‖`.
pub(crate) fn rotate_with_jacobian(
    rot: &Rotation3<f64>,
    rvec: &Vector3<f64>,
    p: &Vector3<f64>,
) -> (Vector3<f64>, Matrix3<f64>) {
    let theta2 = rvec.norm_squared();
    let w = rvec.cross_matrix();
    let (c1, c2) = if theta2 < 1e-8 {
        (0.5 - theta2 / 24.0, 1.0 / 6.0 - theta2 / 120.0)
    } else {
        let t = theta2.sqrt();
        ((1.0 - t.cos()) / theta2, (t - t.sin()) / (theta2 * t))
    };
    let jr = Matrix3::identity() - w * c1 + w * w * c2;
    let rp = rot * p;
    (rp, -(rot.matrix() * p.cross_matrix() * jr))
}

/// `(rvec, t)` of an isometry.
pub(crate) fn isometry_to_params(iso: &Isometry3<f64>) -> [f64; 6] {
    let r = iso.rotation.scaled_axis();
    let t = iso.translation.vector;
    [r.x, r.y, r.z, t.x, t.y, t.z]
}

/// The isometry of `(rvec, t)`.
pub(crate) fn isometry_from_params(p: &[f64]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(p[3], p[4], p[5]),
        UnitQuaternion::from_scaled_axis(Vector3::new(p[0], p[1], p[2])),
    )
}

// ---------------------------------------------------------------------------------------------
// Closed form.

/// Similarity moving `pts` to zero mean and mean distance √2 from the origin (Hartley).
fn hartley_normalisation(pts: &[Vector2<f64>]) -> Matrix3<f64> {
    let n = pts.len() as f64;
    let mean = pts.iter().fold(Vector2::zeros(), |a, p| a + p) / n;
    let mean_dist = pts.iter().map(|p| (p - mean).norm()).sum::<f64>() / n;
    let s = if mean_dist > 0.0 { std::f64::consts::SQRT_2 / mean_dist } else { 1.0 };
    Matrix3::new(s, 0.0, -s * mean.x, 0.0, s, -s * mean.y, 0.0, 0.0, 1.0)
}

/// Unit right null vector of `a` (the right singular vector of the smallest singular value) and
/// the second smallest singular value relative to the largest: near zero when the null space has
/// more than one dimension, i.e. the data do not determine the solution.
fn null_vector(a: DMatrix<f64>) -> Result<(DVector<f64>, f64)> {
    let n = a.ncols();
    // Pad to at least square so the SVD returns the full right basis.
    let a = if a.nrows() < n {
        let mut p = DMatrix::zeros(n, n);
        p.view_mut((0, 0), (a.nrows(), n)).copy_from(&a);
        p
    } else {
        a
    };
    let svd = a.svd(false, true);
    let vt = svd.v_t.ok_or_else(|| Error::Numerical("SVD did not converge".into()))?;
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&i, &j| svd.singular_values[i].total_cmp(&svd.singular_values[j]));
    let s1 = svd.singular_values[order[1]];
    let smax = svd.singular_values[order[n - 1]];
    let ratio = if smax > 0.0 { s1 / smax } else { 0.0 };
    Ok((vt.row(order[0]).transpose().into_owned(), ratio))
}

/// The homography `H` with `dst ~ H·src` (homogeneous), by the normalised DLT. Needs at least 4
/// correspondences in general position; fails when they do not determine `H` (collinear points).
pub fn homography_dlt(src: &[Vector2<f64>], dst: &[Vector2<f64>]) -> Result<Matrix3<f64>> {
    if src.len() != dst.len() {
        return Err(Error::Mismatch(format!(
            "{} source points but {} destination points",
            src.len(),
            dst.len()
        )));
    }
    if src.len() < 4 {
        return Err(Error::invalid(
            "points",
            format!("a homography needs at least 4 points, got {}", src.len()),
        ));
    }
    let ts = hartley_normalisation(src);
    let td = hartley_normalisation(dst);
    let mut a = DMatrix::zeros(2 * src.len(), 9);
    for (i, (s, d)) in src.iter().zip(dst).enumerate() {
        let s = ts * Vector3::new(s.x, s.y, 1.0);
        let d = td * Vector3::new(d.x, d.y, 1.0);
        let (x, y, u, v) = (s.x / s.z, s.y / s.z, d.x / d.z, d.y / d.z);
        let r0 = [x, y, 1.0, 0.0, 0.0, 0.0, -u * x, -u * y, -u];
        let r1 = [0.0, 0.0, 0.0, x, y, 1.0, -v * x, -v * y, -v];
        for j in 0..9 {
            a[(2 * i, j)] = r0[j];
            a[(2 * i + 1, j)] = r1[j];
        }
    }
    let (h, ratio) = null_vector(a)?;
    if ratio < 1e-9 || !h.iter().all(|v| v.is_finite()) {
        return Err(Error::Numerical(
            "the points do not determine a homography (collinear or repeated points)".into(),
        ));
    }
    let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
    let td_inv =
        td.try_inverse().ok_or_else(|| Error::Numerical("degenerate image points".into()))?;
    let hm = td_inv * hn * ts;
    Ok(hm / hm[(2, 2)])
}

/// Zhang's closed-form intrinsics (zero skew, no distortion) from board-to-image homographies.
/// Falls back to a principal point at the image centre when the views do not determine it.
pub fn intrinsics_from_homographies(
    homographies: &[Matrix3<f64>],
    width: u32,
    height: u32,
) -> Result<PinholeCamera> {
    if homographies.is_empty() {
        return Err(Error::invalid("views", "calibration needs at least one view"));
    }
    // Condition: pixel coordinates around 0 with unit scale, so B's entries are commensurate.
    let s = 0.5 * (width as f64 + height as f64);
    let (c0x, c0y) = ((width as f64 - 1.0) / 2.0, (height as f64 - 1.0) / 2.0);
    let nmat = Matrix3::new(1.0 / s, 0.0, -c0x / s, 0.0, 1.0 / s, -c0y / s, 0.0, 0.0, 1.0);
    let hs: Vec<Matrix3<f64>> = homographies
        .iter()
        .map(|h| {
            let hn = nmat * h;
            hn / hn.norm()
        })
        .collect();
    let denorm = |fx: f64, fy: f64, u0: f64, v0: f64| {
        let mut cam = PinholeCamera::ideal(width, height, 1.0);
        cam.fx = fx * s;
        cam.fy = fy * s;
        cam.cx = u0 * s + c0x;
        cam.cy = v0 * s + c0y;
        cam
    };
    // v_ij restricted to b = (B11, B22, B13, B23, B33).
    let vij = |h: &Matrix3<f64>, i: usize, j: usize| {
        [
            h[(0, i)] * h[(0, j)],
            h[(1, i)] * h[(1, j)],
            h[(2, i)] * h[(0, j)] + h[(0, i)] * h[(2, j)],
            h[(2, i)] * h[(1, j)] + h[(1, i)] * h[(2, j)],
            h[(2, i)] * h[(2, j)],
        ]
    };
    if hs.len() >= 2 {
        let mut v = DMatrix::zeros(2 * hs.len(), 5);
        for (k, h) in hs.iter().enumerate() {
            let v12 = vij(h, 0, 1);
            let v11 = vij(h, 0, 0);
            let v22 = vij(h, 1, 1);
            for j in 0..5 {
                v[(2 * k, j)] = v12[j];
                v[(2 * k + 1, j)] = v11[j] - v22[j];
            }
        }
        if let Ok((b, ratio)) = null_vector(v) {
            let b = if b[0] < 0.0 { -b } else { b };
            let (b11, b22, b13, b23, b33) = (b[0], b[1], b[2], b[3], b[4]);
            if ratio > 1e-9 && b11 > 0.0 && b22 > 0.0 {
                let u0 = -b13 / b11;
                let v0 = -b23 / b22;
                let lam = b33 - b13 * b13 / b11 - b23 * b23 / b22;
                if lam > 0.0 {
                    let fx = (lam / b11).sqrt();
                    let fy = (lam / b22).sqrt();
                    // Accept only a principal point inside the image and sane focal lengths.
                    if u0.abs() < 0.5
                        && v0.abs() < 0.5
                        && fx.is_finite()
                        && fy.is_finite()
                        && (fx / fy) < 3.0
                        && (fy / fx) < 3.0
                    {
                        return Ok(denorm(fx, fy, u0, v0));
                    }
                }
            }
        }
    }
    // Principal point at the centre: h1ᵀBh2 = 0 and h1ᵀBh1 = h2ᵀBh2 with B = diag(1/fx², 1/fy², 1)
    // are linear in (1/fx², 1/fy²).
    let mut a = DMatrix::zeros(2 * hs.len(), 2);
    let mut rhs = DVector::zeros(2 * hs.len());
    for (k, h) in hs.iter().enumerate() {
        a[(2 * k, 0)] = h[(0, 0)] * h[(0, 1)];
        a[(2 * k, 1)] = h[(1, 0)] * h[(1, 1)];
        rhs[2 * k] = -h[(2, 0)] * h[(2, 1)];
        a[(2 * k + 1, 0)] = h[(0, 0)] * h[(0, 0)] - h[(0, 1)] * h[(0, 1)];
        a[(2 * k + 1, 1)] = h[(1, 0)] * h[(1, 0)] - h[(1, 1)] * h[(1, 1)];
        rhs[2 * k + 1] = -(h[(2, 0)] * h[(2, 0)] - h[(2, 1)] * h[(2, 1)]);
    }
    let sol = a
        .clone()
        .svd(true, true)
        .solve(&rhs, 1e-12)
        .map_err(|e| Error::Numerical(format!("focal length system: {e}")))?;
    if sol[0] > 0.0 && sol[1] > 0.0 {
        return Ok(denorm(1.0 / sol[0].sqrt(), 1.0 / sol[1].sqrt(), 0.0, 0.0));
    }
    Err(Error::Numerical(
        "the views do not determine the focal length: every board is (nearly) parallel to the image \
         plane; add views with the board tilted by 20-45 degrees"
            .into(),
    ))
}

/// The pose `cam_from_board` of a view from its homography and `K` (Zhang step 3).
pub fn pose_from_homography(k: &Matrix3<f64>, h: &Matrix3<f64>) -> Result<Isometry3<f64>> {
    let kinv = k.try_inverse().ok_or_else(|| Error::Numerical("singular camera matrix".into()))?;
    let m = kinv * h;
    let (c1, c2, c3) =
        (m.column(0).into_owned(), m.column(1).into_owned(), m.column(2).into_owned());
    let mut lam = 2.0 / (c1.norm() + c2.norm());
    // The board is in front of the camera.
    if c3.z * lam < 0.0 {
        lam = -lam;
    }
    let r1 = c1 * lam;
    let r2 = c2 * lam;
    let r3 = r1.cross(&r2);
    let r = Matrix3::from_columns(&[r1, r2, r3]);
    let svd = r.svd(true, true);
    let (u, vt) = (svd.u.unwrap(), svd.v_t.unwrap());
    let mut rr = u * vt;
    if rr.determinant() < 0.0 {
        let mut u2 = u;
        u2.column_mut(2).neg_mut();
        rr = u2 * vt;
    }
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(rr));
    Ok(Isometry3::from_parts(Translation3::from(c3 * lam), rot))
}

/// Checks one view's observations; `what` names it in errors.
pub(crate) fn check_view(v: &ViewObservations, what: &str) -> Result<()> {
    if v.object_points.len() != v.image_points.len() {
        return Err(Error::Mismatch(format!(
            "{what}: {} board points but {} image points",
            v.object_points.len(),
            v.image_points.len()
        )));
    }
    if v.object_points.len() < 4 {
        return Err(Error::invalid(
            what,
            format!("needs at least 4 corners, got {}", v.object_points.len()),
        ));
    }
    for (i, (o, p)) in v.object_points.iter().zip(&v.image_points).enumerate() {
        if !(o.iter().chain(p.iter()).all(|x| x.is_finite())) {
            return Err(Error::invalid(
                format!("{what}.points[{i}]"),
                "coordinates must be finite",
            ));
        }
        if o.z.abs() > 1e-9 {
            return Err(Error::invalid(
                format!("{what}.object_points[{i}]"),
                format!("board points must lie in the plane z = 0, got z = {}", o.z),
            ));
        }
    }
    Ok(())
}

/// Closed-form initial camera and poses for `views` (no distortion).
pub fn initial_calibration(
    views: &[ViewObservations],
    width: u32,
    height: u32,
) -> Result<(PinholeCamera, Vec<Isometry3<f64>>)> {
    let mut hs = Vec::with_capacity(views.len());
    for v in views {
        check_view(v, &format!("view {}", v.view))?;
        let src: Vec<Vector2<f64>> = v.object_points.iter().map(|p| p.xy()).collect();
        let h = homography_dlt(&src, &v.image_points).map_err(|e| match e {
            Error::Numerical(m) => Error::Numerical(format!("view {}: {m}", v.view)),
            e => e,
        })?;
        hs.push(h);
    }
    let cam = intrinsics_from_homographies(&hs, width, height)?;
    let k = cam.k_matrix();
    let poses = hs.iter().map(|h| pose_from_homography(&k, h)).collect::<Result<Vec<_>>>()?;
    Ok((cam, poses))
}

// ---------------------------------------------------------------------------------------------
// Refinement.

/// Reprojection least squares of one camera: parameters are the free intrinsics followed by
/// `(rvec, t)` of `cam_from_board` per view; residuals are `projected − observed` (u, v) per point.
#[derive(Debug)]
struct MonoProblem<'a> {
    views: &'a [ViewObservations],
    free: Vec<usize>,
    fixed: [f64; NUM_INTRINSICS],
    num_residuals: usize,
}

impl MonoProblem<'_> {
    fn intrinsics(&self, x: &DVector<f64>) -> [f64; NUM_INTRINSICS] {
        let mut k = self.fixed;
        for (slot, &i) in self.free.iter().enumerate() {
            k[i] = x[slot];
        }
        k
    }

    fn pose_offset(&self, view: usize) -> usize {
        self.free.len() + 6 * view
    }
}

impl LeastSquares for MonoProblem<'_> {
    fn num_params(&self) -> usize {
        self.free.len() + 6 * self.views.len()
    }

    fn num_residuals(&self) -> usize {
        self.num_residuals
    }

    fn residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>) {
        let k = self.intrinsics(x);
        let mut row = 0;
        for (vi, v) in self.views.iter().enumerate() {
            let o = self.pose_offset(vi);
            let rvec = Vector3::new(x[o], x[o + 1], x[o + 2]);
            let t = Vector3::new(x[o + 3], x[o + 4], x[o + 5]);
            let rot = rotation(&rvec);
            for (obj, img) in v.object_points.iter().zip(&v.image_points) {
                let (uv, _, _) = project_with_jacobian(&k, &(rot * obj + t));
                r[row] = uv.x - img.x;
                r[row + 1] = uv.y - img.y;
                row += 2;
            }
        }
    }

    fn jacobian(&self, x: &DVector<f64>, j: &mut DMatrix<f64>) {
        j.fill(0.0);
        let k = self.intrinsics(x);
        let mut row = 0;
        for (vi, v) in self.views.iter().enumerate() {
            let o = self.pose_offset(vi);
            let rvec = Vector3::new(x[o], x[o + 1], x[o + 2]);
            let t = Vector3::new(x[o + 3], x[o + 4], x[o + 5]);
            let rot = rotation(&rvec);
            for obj in &v.object_points {
                let (rp, jr) = rotate_with_jacobian(&rot, &rvec, obj);
                let (_, jk, jp) = project_with_jacobian(&k, &(rp + t));
                for (slot, &i) in self.free.iter().enumerate() {
                    j[(row, slot)] = jk[(0, i)];
                    j[(row + 1, slot)] = jk[(1, i)];
                }
                let jw = jp * jr;
                for c in 0..3 {
                    j[(row, o + c)] = jw[(0, c)];
                    j[(row + 1, o + c)] = jw[(1, c)];
                    j[(row, o + 3 + c)] = jp[(0, c)];
                    j[(row + 1, o + 3 + c)] = jp[(1, c)];
                }
                row += 2;
            }
        }
    }
}

/// Per-view RMS and max error of residual vector `r` laid out view after view with `counts[i]`
/// points each.
pub(crate) fn per_view_errors(r: &DVector<f64>, counts: &[usize]) -> Vec<(f64, f64)> {
    let mut row = 0;
    counts
        .iter()
        .map(|&n| {
            let (mut ss, mut mx) = (0.0f64, 0.0f64);
            for _ in 0..n {
                let e2 = r[row] * r[row] + r[row + 1] * r[row + 1];
                ss += e2;
                mx = mx.max(e2.sqrt());
                row += 2;
            }
            ((ss / n.max(1) as f64).sqrt(), mx)
        })
        .collect()
}

/// RMS over all points (per-point Euclidean error) of a residual vector.
pub(crate) fn rms_of(r: &DVector<f64>) -> f64 {
    let n = (r.len() / 2).max(1);
    (r.norm_squared() / n as f64).sqrt()
}

/// Views whose RMS exceeds `factor` x the median view RMS (and `min_px`).
pub fn find_outliers(view_rms: &[(usize, f64)], factor: f64, min_px: f64) -> Vec<OutlierView> {
    if view_rms.len() < 3 {
        return Vec::new();
    }
    let mut sorted: Vec<f64> = view_rms.iter().map(|v| v.1).collect();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    let limit = (factor * median).max(min_px);
    view_rms
        .iter()
        .filter(|&&(_, rms)| rms > limit)
        .map(|&(view, rms)| OutlierView {
            view,
            rms_px: rms,
            reason: format!(
                "view RMS {rms:.3} px > {factor} x median {median:.3} px (threshold {limit:.3} px): \
                 wrong corner order, motion blur or a bent board?"
            ),
        })
        .collect()
}

pub(crate) fn lm_options(max_iterations: usize) -> LmOptions {
    LmOptions { max_iterations, ..LmOptions::default() }
}

/// One mono fit: the camera, per-view fits, RMS, iterations, convergence and the intrinsics'
/// standard deviations.
type MonoFit = (PinholeCamera, Vec<ViewFit>, f64, usize, bool, [Option<f64>; NUM_INTRINSICS]);

fn fit_mono(
    views: &[ViewObservations],
    width: u32,
    height: u32,
    opts: &CalibrationOptions,
) -> Result<MonoFit> {
    let (cam0, poses0) = initial_calibration(views, width, height)?;
    let free = opts.free_intrinsics();
    let fixed = intrinsics_vector(&cam0);
    let problem = MonoProblem {
        views,
        free: free.clone(),
        fixed,
        num_residuals: 2 * views.iter().map(|v| v.object_points.len()).sum::<usize>(),
    };
    let mut x0 = DVector::zeros(problem.num_params());
    for (slot, &i) in free.iter().enumerate() {
        x0[slot] = fixed[i];
    }
    for (vi, p) in poses0.iter().enumerate() {
        let o = problem.pose_offset(vi);
        x0.rows_mut(o, 6).copy_from_slice(&isometry_to_params(p));
    }
    let report = levenberg_marquardt(&problem, x0, &lm_options(opts.max_iterations));
    let x = report.x;
    let k = problem.intrinsics(&x);
    let camera = camera_from_intrinsics(width, height, &k);
    if camera.validate("").is_err() || camera.fx <= 0.0 {
        return Err(Error::Numerical(format!(
            "calibration diverged (stopped: {:?})",
            report.termination
        )));
    }
    let mut r = DVector::zeros(problem.num_residuals);
    problem.residuals(&x, &mut r);
    let counts: Vec<usize> = views.iter().map(|v| v.object_points.len()).collect();
    let errs = per_view_errors(&r, &counts);
    let fits = views
        .iter()
        .enumerate()
        .map(|(vi, v)| {
            let o = problem.pose_offset(vi);
            ViewFit {
                view: v.view,
                cam_from_board: isometry_from_params(&x.as_slice()[o..o + 6]),
                rms_px: errs[vi].0,
                max_px: errs[vi].1,
            }
        })
        .collect();
    let mut std = [None; NUM_INTRINSICS];
    if let Some(sd) = crate::optim::parameter_std(&problem, &x) {
        for (slot, &i) in free.iter().enumerate() {
            std[i] = Some(sd[slot]);
        }
    }
    Ok((camera, fits, rms_of(&r), report.iterations, report.converged, std))
}

/// The pose of one view's board with the intrinsics `k` held fixed (closed form from the
/// homography, then Levenberg-Marquardt), and the sum of its squared reprojection errors.
fn fit_pose(
    k: &[f64; NUM_INTRINSICS],
    view: &ViewObservations,
    width: u32,
    height: u32,
) -> Result<f64> {
    let cam = camera_from_intrinsics(width, height, k);
    let src: Vec<Vector2<f64>> = view.object_points.iter().map(|p| p.xy()).collect();
    let h = homography_dlt(&src, &view.image_points)?;
    let pose0 = pose_from_homography(&cam.k_matrix(), &h)?;
    let views = std::slice::from_ref(view);
    let problem = MonoProblem {
        views,
        free: Vec::new(),
        fixed: *k,
        num_residuals: 2 * view.object_points.len(),
    };
    let x0 = DVector::from_row_slice(&isometry_to_params(&pose0));
    let report = levenberg_marquardt(&problem, x0, &lm_options(100));
    Ok(2.0 * report.cost)
}

/// RMS reprojection error (pixels) of one view's corners through `camera` with its intrinsics
/// held fixed and only the board pose fitted: what the intrinsics cannot explain in that view
/// (the measure [`select_distortion_model`] uses on held-out views).
pub fn fit_pose_rms(camera: &PinholeCamera, view: &ViewObservations) -> Result<f64> {
    check_view(view, &format!("view {}", view.view))?;
    let sse = fit_pose(&intrinsics_vector(camera), view, camera.width, camera.height)?;
    Ok((sse / view.object_points.len() as f64).sqrt())
}

/// Smallest t statistic of the mean log ratio of held-out squared errors (simpler over richer
/// model, per view) for a distortion term to be fitted: about a 2.5 % one-sided chance of
/// fitting a term that does not help.
pub const MODEL_SELECTION_T: f64 = 2.0;

/// Chooses the distortion model of a calibration on evidence from held-out views.
///
/// `cameras` holds each camera's views and image size (one camera, or both of a stereo pair:
/// the model is chosen for all together). The views of each camera are dealt into `k =
/// min(5, n)` folds; for every allowed model ([`CalibrationOptions::allowed_models`]) and
/// fold, the camera is calibrated without the fold's views, and each held-out view's board
/// pose is fitted to its corners with those intrinsics fixed. A view's held-out squared error
/// is what the intrinsics fail to explain in a view they were not fitted to. Starting from
/// `k1 k2`, a model with more terms replaces the current one when it contains it and the mean
/// over all held-out views (of all cameras) of the log ratio of their squared errors is at
/// least [`MODEL_SELECTION_T`] standard errors above zero (a paired test, scale-free across
/// views, so a few views with large errors do not decide alone). Models are
/// tried simplest first. With fewer than 4 views per camera nothing can be held out and
/// `k1 k2` is chosen. The BIC of every fit to all views is reported alongside.
pub fn select_distortion_model(
    cameras: &[(&[ViewObservations], u32, u32)],
    opts: &CalibrationOptions,
) -> Result<ModelSelection> {
    let models = opts.allowed_models();
    let min_views = cameras.iter().map(|c| c.0.len()).min().unwrap_or(0);
    let folds = if min_views >= 4 { min_views.min(5) } else { 0 };
    // Per model: its score and the held-out squared error of every view (all cameras' views
    // in turn, in the same order for every model).
    let evaluate = |model: DistortionModel| -> Result<(ModelScore, Vec<f64>)> {
        let mopts = opts.with_model(model);
        let (mut sse_fit, mut n_res, mut n_par) = (0.0, 0usize, 0usize);
        let mut per_view = Vec::new();
        let (mut held_sse, mut held_pts) = (0.0, 0usize);
        for &(views, w, h) in cameras {
            let (_, fits, rms, _, _, _) = fit_mono(views, w, h, &mopts)?;
            let pts: usize = views.iter().map(|v| v.object_points.len()).sum();
            sse_fit += rms * rms * pts as f64;
            n_res += 2 * pts;
            n_par += 4 + model.num_terms() + 6 * fits.len();
            for f in 0..folds {
                let train: Vec<ViewObservations> = views
                    .iter()
                    .enumerate()
                    .filter(|(i, _)| i % folds != f)
                    .map(|(_, v)| v.clone())
                    .collect();
                let (cam, ..) = fit_mono(&train, w, h, &mopts)?;
                let k = intrinsics_vector(&cam);
                for v in views.iter().skip(f).step_by(folds) {
                    let sse = fit_pose(&k, v, w, h)?;
                    per_view.push(sse);
                    held_sse += sse;
                    held_pts += v.object_points.len();
                }
            }
        }
        let n = n_res as f64;
        let score = ModelScore {
            model,
            name: model.name(),
            held_out_rms_px: if held_pts > 0 {
                (held_sse / held_pts as f64).sqrt()
            } else {
                f64::NAN
            },
            fit_rms_px: (sse_fit / (n_res / 2).max(1) as f64).sqrt(),
            bic: n * (sse_fit / n).max(f64::MIN_POSITIVE).ln() + n_par as f64 * n.ln(),
        };
        Ok((score, per_view))
    };
    let mut scores = Vec::new();
    let mut held: Vec<Vec<f64>> = Vec::new();
    let mut usable = Vec::new();
    let mut notes = Vec::new();
    for (mi, &model) in models.iter().enumerate() {
        match evaluate(model) {
            Ok((score, per_view)) => {
                scores.push(score);
                held.push(per_view);
                usable.push(true);
            }
            // The simplest model must fit; a richer one that does not is left out.
            Err(e) if mi == 0 => return Err(e),
            Err(e) => {
                notes.push(format!("{} not tried: {e}", model.name()));
                scores.push(ModelScore {
                    model,
                    name: model.name(),
                    held_out_rms_px: f64::NAN,
                    fit_rms_px: f64::NAN,
                    bic: f64::NAN,
                });
                held.push(Vec::new());
                usable.push(false);
            }
        }
    }
    let mut current = 0;
    if folds == 0 {
        notes.push(format!(
            "only {min_views} views: too few to hold any out, so only k1 k2 are fitted (4 or more views let the data choose k3 and p1 p2)"
        ));
    } else {
        for cand in 1..models.len() {
            if !usable[cand] || !models[cand].contains(&models[current]) {
                continue;
            }
            // Per held-out view, the log of the ratio of the squared errors: scale-free, so a
            // few views with large errors do not decide alone.
            let d: Vec<f64> = held[current]
                .iter()
                .zip(&held[cand])
                .map(|(a, b)| ((a + 1e-30) / (b + 1e-30)).ln())
                .collect();
            let n = d.len() as f64;
            let mean = d.iter().sum::<f64>() / n;
            let sd =
                (d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt();
            let t = if sd > 0.0 {
                mean / (sd / n.sqrt())
            } else if mean > 0.0 {
                f64::INFINITY
            } else {
                0.0
            };
            let (a, b) = (scores[current].held_out_rms_px, scores[cand].held_out_rms_px);
            let added = added_terms(&models[current], &models[cand]);
            if t >= MODEL_SELECTION_T {
                notes.push(format!(
                    "the data ask for {added}: held-out RMS {a:.4} -> {b:.4} px (t = {t:.1})"
                ));
                current = cand;
            } else {
                notes.push(format!(
                    "{added} not fitted: held-out RMS {a:.4} -> {b:.4} px is not a significant gain \
                     (t = {t:.1} < {MODEL_SELECTION_T})"
                ));
            }
        }
    }
    let chosen = models[current];
    Ok(ModelSelection {
        chosen,
        scores,
        folds,
        explanation: format!("distortion model {}: {}", chosen.name(), notes.join("; ")),
    })
}

/// The terms `big` fits and `small` does not, in words.
fn added_terms(small: &DistortionModel, big: &DistortionModel) -> &'static str {
    match (big.k3 && !small.k3, big.tangential && !small.tangential) {
        (true, true) => "k3 and tangential distortion (p1 p2)",
        (true, false) => "k3",
        (false, true) => "tangential distortion (p1 p2)",
        (false, false) => "nothing",
    }
}

/// Calibrates one camera of image size `width x height` from views of a planar board: Zhang's
/// closed form, then Levenberg-Marquardt over the free intrinsics and every view's pose. Flags
/// views whose RMS is far above the median and, with `opts.drop_outliers`, fits again without them.
pub fn calibrate_camera(
    views: &[ViewObservations],
    width: u32,
    height: u32,
    opts: &CalibrationOptions,
) -> Result<MonoCalibration> {
    if views.is_empty() {
        return Err(Error::invalid(
            "views",
            "calibration needs at least one view with a detected board (3 or more advised)",
        ));
    }
    if width == 0 || height == 0 {
        return Err(Error::invalid("image_size", format!("{width}x{height} is empty")));
    }
    let model_selection = if opts.select_model && !opts.fix_distortion {
        Some(select_distortion_model(&[(views, width, height)], opts)?)
    } else {
        None
    };
    let opts = &match &model_selection {
        Some(sel) => opts.with_model(sel.chosen),
        None => opts.clone(),
    };
    let (mut camera, mut fits, mut rms, mut iterations, mut converged, mut intrinsics_std) =
        fit_mono(views, width, height, opts)?;
    let outliers = find_outliers(
        &fits.iter().map(|f| (f.view, f.rms_px)).collect::<Vec<_>>(),
        opts.outlier_factor,
        opts.outlier_min_rms_px,
    );
    let mut dropped_views = Vec::new();
    if opts.drop_outliers && !outliers.is_empty() {
        let kept: Vec<ViewObservations> =
            views.iter().filter(|v| !outliers.iter().any(|o| o.view == v.view)).cloned().collect();
        if !kept.is_empty() {
            dropped_views = outliers.iter().map(|o| o.view).collect();
            (camera, fits, rms, iterations, converged, intrinsics_std) =
                fit_mono(&kept, width, height, opts)?;
        }
    }
    Ok(MonoCalibration {
        camera,
        views: fits,
        rms_px: rms,
        outliers,
        dropped_views,
        iterations,
        converged,
        intrinsics_std,
        model_selection,
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::rng::Rng;

    /// Inner corners of a `cols x rows` board with square `sq` metres, row-major, z = 0.
    pub(crate) fn board(cols: usize, rows: usize, sq: f64) -> Vec<Vector3<f64>> {
        (0..rows)
            .flat_map(|r| (0..cols).map(move |c| Vector3::new(c as f64 * sq, r as f64 * sq, 0.0)))
            .collect()
    }

    pub(crate) fn true_camera() -> PinholeCamera {
        PinholeCamera {
            width: 640,
            height: 480,
            fx: 520.0,
            fy: 523.0,
            cx: 322.5,
            cy: 236.0,
            distortion: Distortion { k1: -0.18, k2: 0.06, p1: 0.0008, p2: -0.0005, k3: -0.01 },
        }
    }

    /// `n` varied board poses (tilted up to ~40 degrees, 0.3-0.7 m away, spread over the field of
    /// view) that keep a 9x6, 25 mm board at least 8 px inside the image of every camera in `cams`
    /// (each with its pose `cam_from_ref` relative to the frame the poses are given in).
    pub(crate) fn poses_seen_by(
        n: usize,
        seed: u64,
        cams: &[(PinholeCamera, Isometry3<f64>)],
    ) -> Vec<Isometry3<f64>> {
        use crate::camera::CameraModel;
        let mut rng = Rng::new(seed);
        let obj = board(9, 6, 0.025);
        let centre = Vector3::new(4.0 * 0.025, 2.5 * 0.025, 0.0);
        let mut out = Vec::new();
        while out.len() < n {
            let rvec =
                Vector3::new(rng.range(-0.8, 0.8), rng.range(-0.8, 0.8), rng.range(-0.5, 0.5));
            let rot = UnitQuaternion::from_scaled_axis(rvec);
            let z = rng.range(0.22, 0.45);
            let pos = Vector3::new(rng.range(-0.6, 0.6) * z, rng.range(-0.45, 0.45) * z, z);
            let pose = Isometry3::from_parts(Translation3::from(pos - rot * centre), rot);
            let inside = cams.iter().all(|(cam, cam_from_ref)| {
                obj.iter().all(|p| {
                    cam.project(&(cam_from_ref * pose * nalgebra::Point3::from(*p)).coords)
                        .is_some_and(|px| {
                            px.x > 8.0
                                && px.y > 8.0
                                && px.x < cam.width as f64 - 9.0
                                && px.y < cam.height as f64 - 9.0
                        })
                })
            });
            if inside {
                out.push(pose);
            }
        }
        out
    }

    /// [`poses_seen_by`] for [`true_camera`] alone.
    pub(crate) fn poses(n: usize, seed: u64) -> Vec<Isometry3<f64>> {
        poses_seen_by(n, seed, &[(true_camera(), Isometry3::identity())])
    }

    pub(crate) fn observe(
        cam: &PinholeCamera,
        pose: &Isometry3<f64>,
        obj: &[Vector3<f64>],
        noise: f64,
        rng: &mut Rng,
    ) -> Vec<Vector2<f64>> {
        use crate::camera::CameraModel;
        obj.iter()
            .map(|p| {
                cam.project(&(pose * nalgebra::Point3::from(*p)).coords).unwrap()
                    + Vector2::new(rng.normal(), rng.normal()) * noise
            })
            .collect()
    }

    pub(crate) fn views(
        cam: &PinholeCamera,
        poses: &[Isometry3<f64>],
        noise: f64,
        seed: u64,
    ) -> Vec<ViewObservations> {
        let obj = board(9, 6, 0.025);
        let mut rng = Rng::new(seed);
        poses
            .iter()
            .enumerate()
            .map(|(i, p)| ViewObservations {
                view: i,
                object_points: obj.clone(),
                image_points: observe(cam, p, &obj, noise, &mut rng),
            })
            .collect()
    }

    /// Largest difference, in pixels, between the true and estimated distortion
    /// (`f·|d_true(n) − d_est(n)|` at the same normalised point `n`) over the grid of every 20th
    /// pixel, limited to grid points where at least 5 views have a corner within 30 px: distortion
    /// is only determined where the boards were seen (a polynomial extrapolates freely beyond).
    pub(crate) fn max_distortion_difference_px(
        truth: &PinholeCamera,
        est: &PinholeCamera,
        seen: &[ViewObservations],
    ) -> f64 {
        let mut worst = 0.0f64;

        for gy in 0..=(truth.height / 20) {
            for gx in 0..=(truth.width / 20) {
                let px = Vector2::new(
                    (gx * 20).min(truth.width - 1) as f64,
                    (gy * 20).min(truth.height - 1) as f64,
                );
                let views_near = seen
                    .iter()
                    .filter(|v| v.image_points.iter().any(|p| (p - px).norm() < 30.0))
                    .count();
                if views_near < 5 {
                    continue;
                }
                let n = truth.pixel_to_normalized(px).unwrap();
                let diff = truth.distortion.distort(n) - est.distortion.distort(n);
                worst = worst.max(diff.component_mul(&Vector2::new(truth.fx, truth.fy)).norm());
            }
        }
        worst
    }

    #[test]
    fn homography_dlt_is_exact_on_noise_free_points() {
        // Property: points mapped by a known H are mapped back by the estimate within 1e-9 px.
        let h = Matrix3::new(1.2, 0.1, 30.0, -0.05, 0.9, 12.0, 1e-4, -2e-4, 1.0);
        let src: Vec<Vector2<f64>> =
            (0..20).map(|i| Vector2::new((i % 5) as f64 * 17.0, (i / 5) as f64 * 13.0)).collect();
        let dst: Vec<Vector2<f64>> = src
            .iter()
            .map(|s| (h * Vector3::new(s.x, s.y, 1.0)).xy() / (h * Vector3::new(s.x, s.y, 1.0)).z)
            .collect();
        let est = homography_dlt(&src, &dst).unwrap();
        for (s, d) in src.iter().zip(&dst) {
            let p = est * Vector3::new(s.x, s.y, 1.0);
            assert!((p.xy() / p.z - d).norm() < 1e-9);
        }
        let collinear: Vec<Vector2<f64>> =
            (0..6).map(|i| Vector2::new(i as f64, 2.0 * i as f64)).collect();
        assert!(homography_dlt(&collinear, &collinear).is_err());
    }

    #[test]
    fn closed_form_recovers_distortion_free_intrinsics_to_1e9() {
        // Property: with exact, distortion-free corners Zhang's closed form is exact: fx, fy, cx,
        // cy within 1e-9 relative, poses within 1e-9.
        let mut cam = true_camera();
        cam.distortion = Distortion::default();
        let ps = poses(6, 1);
        let vs = views(&cam, &ps, 0.0, 2);
        let (est, est_poses) = initial_calibration(&vs, 640, 480).unwrap();
        for (a, b) in intrinsics_vector(&est).iter().zip(intrinsics_vector(&cam)).take(4) {
            assert!((a - b).abs() / b.abs() < 1e-9, "{a} vs {b}");
        }
        for (e, t) in est_poses.iter().zip(&ps) {
            assert!((e.to_homogeneous() - t.to_homogeneous()).abs().max() < 1e-9);
        }
    }

    #[test]
    fn closed_form_falls_back_to_centred_principal_point_for_one_view() {
        // Property: one tilted view still gives focal lengths within 3 % (principal point assumed
        // at the centre; the true one is (3, 3.5) px off it): good enough to start LM.
        let mut cam = true_camera();
        cam.distortion = Distortion::default();
        let vs = views(&cam, &poses(1, 3), 0.0, 4);
        let (est, _) = initial_calibration(&vs, 640, 480).unwrap();
        assert!(
            (est.fx / cam.fx - 1.0).abs() < 0.03 && (est.fy / cam.fy - 1.0).abs() < 0.03,
            "{est:?}"
        );
    }

    #[test]
    fn analytic_jacobian_matches_central_differences() {
        // Property: every entry of the analytic Jacobian agrees with central differences within
        // 1e-5 relative to the column scale.
        let cam = true_camera();
        let vs = views(&cam, &poses(2, 5), 0.0, 6);
        let problem = MonoProblem {
            views: &vs,
            free: (0..9).collect(),
            fixed: intrinsics_vector(&cam),
            num_residuals: 2 * 54 * 2,
        };
        let mut x = DVector::zeros(problem.num_params());
        x.rows_mut(0, 9).copy_from_slice(&intrinsics_vector(&cam));
        for (vi, p) in poses(2, 5).iter().enumerate() {
            x.rows_mut(problem.pose_offset(vi), 6).copy_from_slice(&isometry_to_params(p));
        }
        let mut ja = DMatrix::zeros(problem.num_residuals, problem.num_params());
        problem.jacobian(&x, &mut ja);
        let (mut rp, mut rm) =
            (DVector::zeros(problem.num_residuals), DVector::zeros(problem.num_residuals));
        for c in 0..problem.num_params() {
            let h = 1e-6 * x[c].abs().max(1.0);
            let (mut xp, mut xm) = (x.clone(), x.clone());
            xp[c] += h;
            xm[c] -= h;
            problem.residuals(&xp, &mut rp);
            problem.residuals(&xm, &mut rm);
            let fd = (&rp - &rm) / (2.0 * h);
            let scale = fd.amax().max(1e-3);
            let err = (ja.column(c) - &fd).amax();
            assert!(err / scale < 1e-5, "column {c}: {err} vs scale {scale}");
        }
    }

    #[test]
    fn noise_free_corners_recover_all_intrinsics_to_1e6() {
        // Property: exact corners of 10 views -> fx, fy, cx, cy and the distortion's effect recovered
        // to 1e-6 relative (focal/centre) and 1e-4 px (distortion over the image); RMS < 1e-6 px.
        let cam = true_camera();
        let vs = views(&cam, &poses(10, 7), 0.0, 8);
        let res = calibrate_camera(&vs, 640, 480, &CalibrationOptions::default()).unwrap();
        let e = res.camera;
        for (a, b) in intrinsics_vector(&e).iter().zip(intrinsics_vector(&cam)).take(4) {
            assert!((a - b).abs() / b.abs() < 1e-6, "{a} vs {b}");
        }
        for (a, b) in intrinsics_vector(&e).iter().zip(intrinsics_vector(&cam)).skip(4) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
        assert!(max_distortion_difference_px(&cam, &e, &vs) < 1e-4);
        assert!(res.rms_px < 1e-6, "rms {}", res.rms_px);
        assert!(res.outliers.is_empty());
    }

    #[test]
    fn noisy_corners_recover_intrinsics_within_half_percent() {
        // Property: 0.1 px Gaussian noise (per axis) over 15 views -> fx, fy, cx, cy within 0.25 %
        // (measured 0.11 %), the distortion's effect within 0.1 px where 5+ views saw the board,
        // RMS near the per-point noise √2·0.1 px.
        let cam = true_camera();
        let vs = views(&cam, &poses(15, 9), 0.1, 10);
        let res = calibrate_camera(&vs, 640, 480, &CalibrationOptions::default()).unwrap();
        let e = res.camera;
        for (a, b) in intrinsics_vector(&e).iter().zip(intrinsics_vector(&cam)).take(4) {
            assert!((a - b).abs() / b.abs() < 0.0025, "{a} vs {b}");
        }
        let d = max_distortion_difference_px(&cam, &e, &vs);
        assert!(d < 0.1, "distortion difference {d} px");
        assert!(res.rms_px > 0.12 && res.rms_px < 0.16, "rms {}", res.rms_px);
    }

    #[test]
    fn model_selection_fits_the_terms_the_data_need_and_no_others() {
        // Property: with 0.07 px noise over 16 views, a camera without tangential distortion
        // or k3 gets `k1 k2` (the richer fits do not lower the held-out error significantly),
        // and the true camera of these tests (p1 0.0008, p2 -0.0005: up to ~0.7 px at the
        // corners) gets its tangential terms; each explanation says which terms were asked for.
        let mut plain = true_camera();
        plain.distortion.p1 = 0.0;
        plain.distortion.p2 = 0.0;
        plain.distortion.k3 = 0.0;
        let ps = poses_seen_by(16, 21, &[(plain, Isometry3::identity())]);
        let res = calibrate_camera(
            &views(&plain, &ps, 0.07, 22),
            640,
            480,
            &CalibrationOptions::default(),
        )
        .unwrap();
        let sel = res.model_selection.unwrap();
        assert_eq!(
            sel.chosen,
            DistortionModel { k3: false, tangential: false },
            "{}",
            sel.explanation
        );
        assert_eq!(sel.folds, 5);
        assert!(res.intrinsics_std[6].is_none() && res.intrinsics_std[8].is_none());
        let res = calibrate_camera(
            &views(&true_camera(), &poses(16, 23), 0.07, 24),
            640,
            480,
            &CalibrationOptions::default(),
        )
        .unwrap();
        let sel = res.model_selection.unwrap();
        assert!(sel.chosen.tangential, "{}", sel.explanation);
        assert!(sel.explanation.contains("the data ask for tangential"), "{}", sel.explanation);
        // With fix_tangential the choice never includes it.
        let o = CalibrationOptions { fix_tangential: true, ..Default::default() };
        assert!(o.allowed_models().iter().all(|m| !m.tangential));
    }

    #[test]
    fn reported_standard_deviations_cover_the_truth() {
        // Property: over 12 noisy sets (0.1 px, 10 views, all terms fitted) each intrinsic's
        // error is within 2 reported standard deviations 95 % of the time (accepted: >= 85 %
        // of the 108 cases), and the deviations shrink with more views (40 vs 10: about half).
        let cam = true_camera();
        let opts = CalibrationOptions { select_model: false, ..Default::default() };
        let (mut inside, mut total) = (0, 0);
        let mut sd10 = 0.0;
        for seed in 0..12 {
            let res = calibrate_camera(
                &views(&cam, &poses(10, 100 + seed), 0.1, 200 + seed),
                640,
                480,
                &opts,
            )
            .unwrap();
            for ((e, t), s) in intrinsics_vector(&res.camera)
                .iter()
                .zip(intrinsics_vector(&cam))
                .zip(res.intrinsics_std)
            {
                let s = s.expect("every term is fitted");
                total += 1;
                inside += ((e - t).abs() <= 2.0 * s) as usize;
            }
            sd10 += res.intrinsics_std[2].unwrap() / 12.0;
        }
        assert!(inside * 100 >= 85 * total, "{inside} of {total} within 2 sigma");
        let res =
            calibrate_camera(&views(&cam, &poses(40, 300), 0.1, 301), 640, 480, &opts).unwrap();
        let sd40 = res.intrinsics_std[2].unwrap();
        assert!(
            sd40 < 0.65 * sd10 && sd40 > 0.35 * sd10,
            "cx std {sd40} (40 views) vs {sd10} (10)"
        );
    }

    #[test]
    fn a_corrupted_view_is_reported_and_can_be_dropped() {
        // Property: a view whose corners are shuffled is flagged (RMS > 3x median) and with
        // drop_outliers the refit has RMS near the noise level (√2·0.1 px per point) again.
        let cam = true_camera();
        let mut vs = views(&cam, &poses(8, 11), 0.1, 12);
        vs[3].image_points.swap(0, 53);
        vs[3].image_points.swap(10, 40);
        let res = calibrate_camera(&vs, 640, 480, &CalibrationOptions::default()).unwrap();
        assert_eq!(
            res.outliers.iter().map(|o| o.view).collect::<Vec<_>>(),
            vec![3],
            "{:?}",
            res.outliers
        );
        assert!(res.outliers[0].reason.contains("median"));
        let opts = CalibrationOptions { drop_outliers: true, ..Default::default() };
        let res = calibrate_camera(&vs, 640, 480, &opts).unwrap();
        assert_eq!(res.dropped_views, vec![3]);
        assert_eq!(res.views.len(), 7);
        assert!(res.rms_px < 0.16, "rms {}", res.rms_px);
    }

    #[test]
    fn bad_input_gives_errors_not_panics() {
        // Property: empty input, mismatched counts and non-planar boards are named errors.
        let o = CalibrationOptions::default();
        assert!(calibrate_camera(&[], 640, 480, &o).is_err());
        let cam = true_camera();
        let mut vs = views(&cam, &poses(3, 13), 0.0, 14);
        vs[1].image_points.pop();
        assert!(calibrate_camera(&vs, 640, 480, &o).unwrap_err().to_string().contains("view 1"));
        let mut vs = views(&cam, &poses(3, 13), 0.0, 14);
        vs[2].object_points[5].z = 0.01;
        assert!(calibrate_camera(&vs, 640, 480, &o).unwrap_err().to_string().contains("z = 0"));
    }
}

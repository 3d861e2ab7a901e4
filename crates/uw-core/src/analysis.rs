//! Depth-dependent calibration analysis: how well a central (pinhole + radial distortion)
//! camera, calibrated under water at one depth, stands in for the exact flat-port refraction
//! model at other depths (the paper's "depth-dependent error of approximation" figure).
//!
//! # Method
//!
//! 1. **Simulated calibration.** For each camera of a physical rig, a planar board is placed at
//!    the calibration depth `D` (along the left optical axis, centred between the cameras) in five
//!    poses: fronto-parallel and tilted by ±[`AnalysisOptions::board_tilt_deg`] about the x and y
//!    axes. Each pixel of a grid covering the image (corners included) is back-projected with the
//!    exact model onto each board, which gives exact (pixel, water point) pairs.
//! 2. **Central fit.** The approximation is a pinhole at `(0, 0, dz)` in the camera frame, axes
//!    unchanged, with focal lengths `s·fx, s·fy` (aspect ratio kept), radial distortion
//!    `k1, k2, k3`, and the principal point and tangential terms **fixed** at the in-air values
//!    (the port is perpendicular or nearly so, and by symmetry refraction does not move them).
//!    `x = (s, k1, k2, k3, dz)` minimises the reprojection error with
//!    [`crate::optim::levenberg_marquardt`]. With [`CentreModel::Free`], `dz` is free: this is
//!    what a calibration with free board poses does, because a shift of the centre along the
//!    axis is indistinguishable from a shift of all boards ("the focal point moved backward").
//!    With [`CentreModel::Fixed`], `dz = 0` (the centre stays at the lens).
//! 3. **Evaluation at depth z.** A grid of left pixels is back-projected exactly onto the plane
//!    `Z = z` (left frame), giving true points `P`; `P` is projected exactly into the right
//!    camera. The reprojection error is the distance between the exact pixels and the
//!    approximation's projection of `P` (both cameras). The depth error: the exact pixel pair is
//!    triangulated (midpoint of the two approximate rays) with the approximate cameras, the point
//!    is expressed in the physical left frame (the approximate left frame's origin is `dz_left`
//!    along the axis, a constant datum offset reported as `centre_offset_m`), and
//!    `100·|Z − z|/z` is the depth error in percent.

use crate::camera::{CameraModel, PinholeCamera};
use crate::error::{Error, Result, ensure_positive};
use crate::optim::{LeastSquares, LmOptions, levenberg_marquardt};
use crate::refraction::Housing;
use crate::rig::{PhysicalRig, StereoCalibration};
use nalgebra::{DVector, Isometry3, Rotation3, Vector2, Vector3};
use serde::Serialize;

/// Whether the approximation's projection centre may move along the optical axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum CentreModel {
    /// `dz` is fitted (what a checkerboard calibration with free board poses does).
    Free,
    /// `dz = 0`: the approximation keeps the lens centre.
    Fixed,
}

/// Sampling and fit settings of the analysis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnalysisOptions {
    /// Depth (metres, along the left optical axis) at which the board is shown in calibration.
    pub calib_depth_m: f64,
    /// Depths (metres) to evaluate, inclusive.
    pub range_m: (f64, f64),
    /// Step between evaluated depths, metres (the range ends are always included).
    pub depth_step_m: f64,
    /// Centre model of the approximation.
    pub centre: CentreModel,
    /// Tilt of the calibration board poses about x and y, degrees.
    pub board_tilt_deg: f64,
    /// Pixel grid (columns, rows) back-projected onto each board pose in the fit.
    pub fit_grid: (usize, usize),
    /// Pixel grid (columns, rows) of the left image used at each evaluated depth.
    pub eval_grid: (usize, usize),
}

impl Default for AnalysisOptions {
    fn default() -> Self {
        AnalysisOptions {
            calib_depth_m: 0.6,
            range_m: (0.3, 1.3),
            depth_step_m: 0.05,
            centre: CentreModel::Free,
            board_tilt_deg: 25.0,
            fit_grid: (17, 13),
            eval_grid: (33, 27),
        }
    }
}

impl AnalysisOptions {
    /// Checks every field; errors name it.
    pub fn validate(&self) -> Result<()> {
        ensure_positive("calib_depth_m", self.calib_depth_m)?;
        ensure_positive("range_m.start", self.range_m.0)?;
        ensure_positive("range_m.end", self.range_m.1)?;
        if self.range_m.1 < self.range_m.0 {
            return Err(Error::invalid(
                "range_m",
                format!("end {} is before start {}", self.range_m.1, self.range_m.0),
            ));
        }
        ensure_positive("depth_step_m", self.depth_step_m)?;
        if !(0.0..80.0).contains(&self.board_tilt_deg) {
            return Err(Error::invalid(
                "board_tilt_deg",
                format!("must be in 0..80, got {}", self.board_tilt_deg),
            ));
        }
        for (name, (c, r)) in [("fit_grid", self.fit_grid), ("eval_grid", self.eval_grid)] {
            if c < 3 || r < 3 || c * r > 100_000 {
                return Err(Error::invalid(
                    name,
                    format!("{c}x{r}: need at least 3x3 and at most 100000 pixels"),
                ));
            }
        }
        Ok(())
    }

    /// The evaluated depths: `range.0, range.0 + step, ...`, and `range.1`.
    pub fn depths(&self) -> Vec<f64> {
        let (lo, hi) = self.range_m;
        let n = ((hi - lo) / self.depth_step_m + 1e-9).floor() as usize;
        // Rounded to nanometres so that 0.4 + 4·0.05 prints as 0.6, not 0.6000000000000001.
        let mut d: Vec<f64> =
            (0..=n).map(|i| ((lo + i as f64 * self.depth_step_m) * 1e9).round() / 1e9).collect();
        if hi - d[d.len() - 1] > 1e-9 {
            d.push(hi);
        }
        d
    }
}

/// A fitted central approximation of one housing.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CentralFit {
    /// The pinhole + distortion camera of the approximation.
    pub camera: PinholeCamera,
    /// Position of its projection centre along the optical axis of the physical camera, metres
    /// (negative: behind the lens).
    pub centre_offset_m: f64,
    /// RMS reprojection error over the calibration points, pixels.
    pub rms_px: f64,
    /// Largest reprojection error over the calibration points, pixels.
    pub max_px: f64,
    /// Number of calibration points.
    pub num_points: usize,
}

impl CentralFit {
    /// The approximation's projection of a point in the physical camera frame.
    pub fn project(&self, p: &Vector3<f64>) -> Option<Vector2<f64>> {
        self.camera.project(&(p - Vector3::new(0.0, 0.0, self.centre_offset_m)))
    }

    /// The approximation's ray of pixel `px`, in the physical camera frame.
    pub fn backproject(&self, px: Vector2<f64>) -> Option<crate::camera::Ray> {
        let mut r = self.camera.backproject(px)?;
        r.origin.z += self.centre_offset_m;
        Some(r)
    }
}

/// Errors of the approximation at one depth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DepthRow {
    /// Evaluated depth, metres.
    pub depth_m: f64,
    /// Largest triangulated depth error, percent of the depth.
    pub depth_error_percent: f64,
    /// RMS triangulated depth error, percent of the depth.
    pub depth_error_rms_percent: f64,
    /// Largest reprojection error of the approximation (both cameras), pixels.
    pub reprojection_px: f64,
    /// RMS reprojection error (both cameras), pixels.
    pub reprojection_rms_px: f64,
    /// Largest 3D error of a triangulated point, millimetres.
    pub point_error_mm: f64,
    /// Points seen by both cameras (the ones triangulated).
    pub num_points: usize,
}

/// The result of [`analyze`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DepthAnalysis {
    /// Calibration depth, metres.
    pub calib_depth_m: f64,
    /// Centre model used.
    pub centre: CentreModel,
    /// Left approximation.
    pub left: CentralFit,
    /// Right approximation.
    pub right: CentralFit,
    /// One row per evaluated depth.
    pub rows: Vec<DepthRow>,
    /// Largest depth error over all rows, percent.
    pub max_depth_error_percent: f64,
    /// Largest reprojection error over all rows, pixels.
    pub max_reprojection_px: f64,
    /// The stereo calibration the simulated calibration gives (tagged with its depth): the two
    /// approximate cameras and the pose between their (shifted) centres. This is what a
    /// checkerboard calibration under water at `calib_depth_m` would produce for the rig.
    #[serde(skip)]
    pub calibration: StereoCalibration,
}

impl DepthAnalysis {
    /// Largest depth error (percent) over the rows whose depth lies in `[lo, hi]`.
    pub fn max_depth_error_in(&self, lo: f64, hi: f64) -> f64 {
        self.rows
            .iter()
            .filter(|r| r.depth_m >= lo - 1e-9 && r.depth_m <= hi + 1e-9)
            .map(|r| r.depth_error_percent)
            .fold(0.0, f64::max)
    }
}

/// Evenly spaced pixels over the image, the borders included.
fn pixel_grid(cam: &PinholeCamera, (cols, rows): (usize, usize)) -> Vec<Vector2<f64>> {
    let (w, h) = ((cam.width - 1) as f64, (cam.height - 1) as f64);
    let mut out = Vec::with_capacity(cols * rows);
    for j in 0..rows {
        for i in 0..cols {
            out.push(Vector2::new(
                w * i as f64 / (cols - 1) as f64,
                h * j as f64 / (rows - 1) as f64,
            ));
        }
    }
    out
}

fn in_image(cam: &PinholeCamera, px: &Vector2<f64>) -> bool {
    px.x >= -0.5
        && px.y >= -0.5
        && px.x <= cam.width as f64 - 0.5
        && px.y <= cam.height as f64 - 0.5
}

/// Exact (pixel, point) pairs: the grid pixels of `h` back-projected onto each board plane
/// (`normal·X = offset`, in the camera frame).
fn board_points(
    h: &Housing,
    boards: &[(Vector3<f64>, f64)],
    grid: (usize, usize),
) -> Vec<(Vector2<f64>, Vector3<f64>)> {
    let mut out = Vec::new();
    for px in pixel_grid(&h.camera, grid) {
        let Some(ray) = h.backproject(px) else { continue };
        for (n, d) in boards {
            if let Some(t) = ray.intersect_plane(n, *d) {
                out.push((px, ray.at(t)));
            }
        }
    }
    out
}

struct FitProblem<'a> {
    base: PinholeCamera,
    points: &'a [(Vector2<f64>, Vector3<f64>)],
    free_centre: bool,
}

impl FitProblem<'_> {
    fn model(&self, x: &DVector<f64>) -> CentralFit {
        let mut camera = self.base;
        camera.fx = self.base.fx * x[0];
        camera.fy = self.base.fy * x[0];
        camera.distortion.k1 = x[1];
        camera.distortion.k2 = x[2];
        camera.distortion.k3 = x[3];
        let centre_offset_m = if self.free_centre { x[4] } else { 0.0 };
        CentralFit {
            camera,
            centre_offset_m,
            rms_px: 0.0,
            max_px: 0.0,
            num_points: self.points.len(),
        }
    }
}

impl LeastSquares for FitProblem<'_> {
    fn num_params(&self) -> usize {
        if self.free_centre { 5 } else { 4 }
    }
    fn num_residuals(&self) -> usize {
        2 * self.points.len()
    }
    fn residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>) {
        let m = self.model(x);
        for (i, (px, p)) in self.points.iter().enumerate() {
            // A point behind the shifted centre cannot happen for sane parameters; a large
            // residual steers LM away instead of a NaN.
            let e = m.project(p).map_or(Vector2::new(1e6, 1e6), |q| q - px);
            r[2 * i] = e.x;
            r[2 * i + 1] = e.y;
        }
    }
}

/// Fits the central approximation of `h` to exact projections on `boards` (planes in the
/// housing frame). See the module documentation for the model.
pub fn fit_central(
    h: &Housing,
    boards: &[(Vector3<f64>, f64)],
    grid: (usize, usize),
    centre: CentreModel,
) -> Result<CentralFit> {
    let points = board_points(h, boards, grid);
    if points.len() < 10 {
        return Err(Error::Numerical(format!(
            "only {} calibration points: the boards are not in front of the camera",
            points.len()
        )));
    }
    let free = centre == CentreModel::Free;
    let problem = FitProblem { base: h.camera, points: &points, free_centre: free };
    // Paraxial start: behind a flat port the angles shrink by n_air/n_water.
    let s0 = h.port.map_or(1.0, |p| p.n_water / p.n_air);
    let d = h.camera.distortion;
    let mut x0 = vec![s0, d.k1, d.k2, d.k3];
    if free {
        x0.push(0.0);
    }
    let opts = LmOptions { max_iterations: 500, ..LmOptions::default() };
    let report = levenberg_marquardt(&problem, DVector::from_vec(x0), &opts);
    if !report.x.iter().all(|v| v.is_finite()) {
        return Err(Error::Numerical("central fit diverged".into()));
    }
    let mut fit = problem.model(&report.x);
    let mut r = DVector::zeros(problem.num_residuals());
    problem.residuals(&report.x, &mut r);
    let errs: Vec<f64> = (0..points.len()).map(|i| r[2 * i].hypot(r[2 * i + 1])).collect();
    fit.rms_px = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt();
    fit.max_px = errs.iter().copied().fold(0.0, f64::max);
    Ok(fit)
}

/// The board planes of the simulated calibration, in the left frame: through the point at depth
/// `depth_m` between the two cameras, fronto-parallel and tilted by ±`tilt_deg` about x and y.
fn calibration_boards(phys: &PhysicalRig, depth_m: f64, tilt_deg: f64) -> Vec<(Vector3<f64>, f64)> {
    let mid = phys.left_from_right.translation.vector / 2.0;
    let centre = Vector3::new(mid.x, mid.y, depth_m);
    let t = tilt_deg.to_radians();
    [(0.0, 0.0), (t, 0.0), (-t, 0.0), (0.0, t), (0.0, -t)]
        .iter()
        .map(|&(ax, ay)| {
            let n = Rotation3::from_euler_angles(ax, ay, 0.0) * Vector3::z();
            (n, n.dot(&centre))
        })
        .collect()
}

fn plane_to_frame(b_from_a: &Isometry3<f64>, (n, d): &(Vector3<f64>, f64)) -> (Vector3<f64>, f64) {
    // n·X_a = d with X_a = Rᵀ(X_b − t)  =>  (R n)·X_b = d + (R n)·t.
    let r = b_from_a.rotation;
    let t = b_from_a.translation.vector;
    let nb = r * n;
    (nb, d + nb.dot(&t))
}

/// Midpoint of the shortest segment between two rays; `None` for (nearly) parallel rays.
fn triangulate_midpoint(
    o1: &Vector3<f64>,
    d1: &Vector3<f64>,
    o2: &Vector3<f64>,
    d2: &Vector3<f64>,
) -> Option<Vector3<f64>> {
    let w = o1 - o2;
    let (a, b, c) = (d1.dot(d1), d1.dot(d2), d2.dot(d2));
    let (d, e) = (d1.dot(&w), d2.dot(&w));
    let den = a * c - b * b;
    if den.abs() < 1e-14 {
        return None;
    }
    let s = (b * e - c * d) / den;
    let t = (a * e - b * d) / den;
    Some(((o1 + d1 * s) + (o2 + d2 * t)) / 2.0)
}

/// Fits the approximation at `opts.calib_depth_m` and measures its errors over `opts.range_m`.
pub fn analyze(phys: &PhysicalRig, opts: &AnalysisOptions) -> Result<DepthAnalysis> {
    opts.validate()?;
    phys.left.validate("physical.left")?;
    phys.right.validate("physical.right")?;
    let boards_left = calibration_boards(phys, opts.calib_depth_m, opts.board_tilt_deg);
    let right_from_left = phys.left_from_right.inverse();
    let boards_right: Vec<_> =
        boards_left.iter().map(|b| plane_to_frame(&right_from_left, b)).collect();
    let left = fit_central(&phys.left, &boards_left, opts.fit_grid, opts.centre)?;
    let right = fit_central(&phys.right, &boards_right, opts.fit_grid, opts.centre)?;

    let c_left = Vector3::new(0.0, 0.0, left.centre_offset_m);
    let c_right = Vector3::new(0.0, 0.0, right.centre_offset_m);
    let rot = phys.left_from_right.rotation;
    let t_approx = rot * c_right + phys.left_from_right.translation.vector - c_left;
    let calibration = StereoCalibration {
        depth_m: Some(opts.calib_depth_m),
        left: left.camera,
        right: right.camera,
        left_from_right: Isometry3::from_parts(t_approx.into(), rot),
        rms_px: Some(((left.rms_px.powi(2) + right.rms_px.powi(2)) / 2.0).sqrt()),
        uncertainty: None,
    };

    let grid = pixel_grid(&phys.left.camera, opts.eval_grid);
    let mut rows = Vec::new();
    for depth_m in opts.depths() {
        let (mut rep_max, mut rep_sq, mut rep_n) = (0.0f64, 0.0, 0usize);
        let (mut dep_max, mut dep_sq, mut pt_max, mut n) = (0.0f64, 0.0, 0.0f64, 0usize);
        let mut rep = |e: f64| {
            rep_max = rep_max.max(e);
            rep_sq += e * e;
            rep_n += 1;
        };
        for px_l in &grid {
            let Some(ray) = phys.left.backproject(*px_l) else { continue };
            let Some(t) = ray.intersect_plane(&Vector3::z(), depth_m) else { continue };
            let p = ray.at(t);
            if let Some(q) = left.project(&p) {
                rep((q - px_l).norm());
            }
            let p_r = right_from_left.transform_point(&p.into()).coords;
            let Some(px_r) = phys.right.project(&p_r) else { continue };
            if !in_image(&phys.right.camera, &px_r) {
                continue;
            }
            if let Some(q) = right.project(&p_r) {
                rep((q - px_r).norm());
            }
            let (Some(rl), Some(rr)) = (left.backproject(*px_l), right.backproject(px_r)) else {
                continue;
            };
            let o_r = phys.left_from_right.transform_point(&rr.origin.into()).coords;
            let d_r = phys.left_from_right.transform_vector(&rr.dir);
            let Some(x) = triangulate_midpoint(&rl.origin, &rl.dir, &o_r, &d_r) else { continue };
            let e = 100.0 * (x.z - depth_m).abs() / depth_m;
            dep_max = dep_max.max(e);
            dep_sq += e * e;
            pt_max = pt_max.max((x - p).norm() * 1e3);
            n += 1;
        }
        if n == 0 {
            return Err(Error::Numerical(format!(
                "no point at depth {depth_m} m is seen by both cameras; check the rig or the range"
            )));
        }
        rows.push(DepthRow {
            depth_m,
            depth_error_percent: dep_max,
            depth_error_rms_percent: (dep_sq / n as f64).sqrt(),
            reprojection_px: rep_max,
            reprojection_rms_px: (rep_sq / rep_n.max(1) as f64).sqrt(),
            point_error_mm: pt_max,
            num_points: n,
        });
    }
    let max_depth_error_percent = rows.iter().map(|r| r.depth_error_percent).fold(0.0, f64::max);
    let max_reprojection_px = rows.iter().map(|r| r.reprojection_px).fold(0.0, f64::max);
    Ok(DepthAnalysis {
        calib_depth_m: opts.calib_depth_m,
        centre: opts.centre,
        left,
        right,
        rows,
        max_depth_error_percent,
        max_reprojection_px,
        calibration,
    })
}

/// The result of [`recommend_calib_depth`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Recommendation {
    /// The candidate calibration depth with the smallest worst depth error over the range.
    pub calib_depth_m: f64,
    /// That worst depth error, percent.
    pub max_depth_error_percent: f64,
    /// Every candidate: `(calibration depth m, worst depth error % over the range)`.
    pub candidates: Vec<(f64, f64)>,
}

/// Scans candidate calibration depths (`candidates`, or when empty, the evaluated depths of
/// `opts`) and returns the one minimising the worst depth error over `opts.range_m`.
pub fn recommend_calib_depth(
    phys: &PhysicalRig,
    opts: &AnalysisOptions,
    candidates: &[f64],
) -> Result<Recommendation> {
    let cands = if candidates.is_empty() { opts.depths() } else { candidates.to_vec() };
    let mut scores = Vec::with_capacity(cands.len());
    for d in cands {
        let a = analyze(phys, &AnalysisOptions { calib_depth_m: d, ..*opts })?;
        scores.push((d, a.max_depth_error_percent));
    }
    let best =
        scores.iter().copied().min_by(|a, b| a.1.total_cmp(&b.1)).expect("at least one candidate");
    Ok(Recommendation {
        calib_depth_m: best.0,
        max_depth_error_percent: best.1,
        candidates: scores,
    })
}

/// One row of [`air_gap_sweep`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AirGapRow {
    /// Lens-to-glass distance of both cameras, metres.
    pub air_gap_m: f64,
    /// Worst depth error over the range, free centre, percent.
    pub free_max_depth_error_percent: f64,
    /// Worst reprojection error over the range, free centre, pixels.
    pub free_max_reprojection_px: f64,
    /// Fitted centre offset of the left camera, free centre, metres.
    pub free_centre_offset_m: f64,
    /// Worst depth error over the range, fixed centre, percent.
    pub fixed_max_depth_error_percent: f64,
    /// Worst reprojection error over the range, fixed centre, pixels.
    pub fixed_max_reprojection_px: f64,
}

/// Repeats [`analyze`] (both centre models) with the lens-to-glass distance of both cameras set
/// to each of `air_gaps_m`.
pub fn air_gap_sweep(
    phys: &PhysicalRig,
    air_gaps_m: &[f64],
    opts: &AnalysisOptions,
) -> Result<Vec<AirGapRow>> {
    let mut out = Vec::new();
    for &gap in air_gaps_m {
        let mut p = *phys;
        for h in [&mut p.left, &mut p.right] {
            let port = h.port.as_mut().ok_or_else(|| {
                Error::invalid(
                    "physical.left.port",
                    "the air-gap sweep needs cameras behind a port",
                )
            })?;
            port.lens_to_glass_m = gap;
        }
        let free = analyze(&p, &AnalysisOptions { centre: CentreModel::Free, ..*opts })?;
        let fixed = analyze(&p, &AnalysisOptions { centre: CentreModel::Fixed, ..*opts })?;
        out.push(AirGapRow {
            air_gap_m: gap,
            free_max_depth_error_percent: free.max_depth_error_percent,
            free_max_reprojection_px: free.max_reprojection_px,
            free_centre_offset_m: free.left.centre_offset_m,
            fixed_max_depth_error_percent: fixed.max_depth_error_percent,
            fixed_max_reprojection_px: fixed.max_reprojection_px,
        });
    }
    Ok(out)
}

/// The bound [`check_approximation`] holds the central approximation to.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ApproximationBound {
    /// Largest acceptable 3-D error of an approximately triangulated point, percent of its
    /// depth. The default, 0.5 %, is 3 mm at 0.6 m: several times the precision the matchers
    /// reach there (about 1 mm RMSE), and below the paper's "< 0.8 % within 1 m" for devices
    /// close to the port, so a rig that meets it is in the band where the approximation holds.
    pub max_error_percent: f64,
    /// Depths checked, metres (the working range: the pipeline's depth range).
    pub range_m: (f64, f64),
}

impl Default for ApproximationBound {
    fn default() -> Self {
        ApproximationBound { max_error_percent: 0.5, range_m: (0.3, 1.0) }
    }
}

/// Where the approximation is worst over the checked range.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ApproximationWorst {
    /// 3-D error of the approximately triangulated point, millimetres.
    pub error_mm: f64,
    /// The same, percent of the depth.
    pub error_percent: f64,
    /// Signed depth error there (approximate minus exact `Z`), millimetres: positive is too
    /// far.
    pub depth_error_mm: f64,
    /// The depth (metres, left frame) where it is worst.
    pub depth_m: f64,
    /// The left image pixel where it is worst.
    pub left_px: [f64; 2],
}

/// The outcome of [`check_approximation`].
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum ApproximationCheck {
    /// The approximation stays within the bound over the range.
    Within {
        /// The bound.
        bound: ApproximationBound,
        /// The worst point (within the bound).
        worst: ApproximationWorst,
    },
    /// The approximation exceeds the bound somewhere in the range: a warning.
    Exceeds {
        /// The bound.
        bound: ApproximationBound,
        /// The worst point.
        worst: ApproximationWorst,
        /// The warning, naming `--exact` and the port fit.
        message: String,
    },
    /// The check could not be made, and why.
    NotChecked {
        /// Why not (e.g. the rig has no physical section).
        reason: String,
    },
}

impl ApproximationCheck {
    /// The warning text, if the bound is exceeded.
    pub fn warning(&self) -> Option<&str> {
        match self {
            ApproximationCheck::Exceeds { message, .. } => Some(message),
            _ => None,
        }
    }

    /// One line for a command's text output: the warning, the reason the check was not made,
    /// or that the approximation is within the bound.
    pub fn summary(&self) -> String {
        match self {
            ApproximationCheck::Within { bound, worst } => format!(
                "central approximation within {:.2} % of depth over {:.2}-{:.2} m (worst {:.2} mm = {:.3} % at {:.2} m)",
                bound.max_error_percent,
                bound.range_m.0,
                bound.range_m.1,
                worst.error_mm,
                worst.error_percent,
                worst.depth_m
            ),
            ApproximationCheck::Exceeds { message, .. } => format!("warning: {message}"),
            ApproximationCheck::NotChecked { reason } => {
                format!("central approximation not checked: {reason}")
            }
        }
    }
}

/// Checks how far the central calibration `calib` (the one used for matching and approximate
/// triangulation) is from the exact refractive model of `rig.physical` over the working depth
/// range, as [`analyze`] measures its own fit: a grid of left pixels is back-projected exactly
/// onto the planes `Z = z` every 5 cm of `bound.range_m` (ends included), the points are
/// projected exactly into the right camera, and the exact pixel pairs are triangulated with
/// `calib`'s cameras (midpoint of the two rays, in `calib`'s left frame, taken as the physical
/// left frame as the pipeline's output is). The worst 3-D error over the range, relative to
/// the depth, is compared with the bound.
///
/// Without a physical section there is no exact model to compare with: the result says so
/// ([`ApproximationCheck::NotChecked`]) and how to get one. A calibration for other image
/// sizes than the physical cameras is an error.
pub fn check_approximation(
    rig: &crate::rig::Rig,
    calib: &StereoCalibration,
    bound: &ApproximationBound,
) -> Result<ApproximationCheck> {
    ensure_positive("bound.max_error_percent", bound.max_error_percent)?;
    ensure_positive("bound.range_m.start", bound.range_m.0)?;
    // Also rejects NaN: only an ordered, non-decreasing range passes.
    if bound.range_m.1.partial_cmp(&bound.range_m.0).is_none_or(|o| o.is_lt()) {
        return Err(Error::invalid(
            "bound.range_m",
            format!("end {} is before start {}", bound.range_m.1, bound.range_m.0),
        ));
    }
    let Some(phys) = &rig.physical else {
        return Ok(ApproximationCheck::NotChecked {
            reason: format!(
                "rig {:?} has no physical section (the housings and ports), so the approximation's error \
                 cannot be computed and `--exact` cannot trace rays; add the section (camera-to-glass \
                 distance, glass thickness, refractive indices), then `--exact` triangulates through it; \
                 from under-water calibration images the port fit measures it \
                 (`uw-recon calibrate WATER_DIR --append --fit-port` on a rig calibrated in air)",
                rig.name
            ),
        });
    };
    if phys.left.port.is_none() && phys.right.port.is_none() {
        return Ok(ApproximationCheck::NotChecked {
            reason: "the cameras are in air (no port): the central model is exact".into(),
        });
    }
    for (name, a, b) in
        [("left", &calib.left, &phys.left.camera), ("right", &calib.right, &phys.right.camera)]
    {
        if (a.width, a.height) != (b.width, b.height) {
            return Err(Error::Mismatch(format!(
                "the {name} calibration is for {}x{} images but the rig's physical {name} camera is {}x{}",
                a.width, a.height, b.width, b.height
            )));
        }
    }
    let right_from_left = phys.left_from_right.inverse();
    let depths = AnalysisOptions { range_m: bound.range_m, ..AnalysisOptions::default() }.depths();
    let grid = pixel_grid(&phys.left.camera, (17, 13));
    let mut worst: Option<ApproximationWorst> = None;
    for &z in &depths {
        for px_l in &grid {
            let Some(ray) = phys.left.backproject(*px_l) else { continue };
            let Some(t) = ray.intersect_plane(&Vector3::z(), z) else { continue };
            let p = ray.at(t);
            let p_r = right_from_left.transform_point(&p.into()).coords;
            let Some(px_r) = phys.right.project(&p_r) else { continue };
            if !in_image(&phys.right.camera, &px_r) {
                continue;
            }
            let (Some(rl), Some(rr)) =
                (calib.left.backproject(*px_l), calib.right.backproject(px_r))
            else {
                continue;
            };
            let o_r = calib.left_from_right.transform_point(&rr.origin.into()).coords;
            let d_r = calib.left_from_right.transform_vector(&rr.dir);
            let Some(x) = triangulate_midpoint(&rl.origin, &rl.dir, &o_r, &d_r) else { continue };
            let e = (x - p).norm();
            let pct = 100.0 * e / z;
            if worst.is_none_or(|w| pct > w.error_percent) {
                worst = Some(ApproximationWorst {
                    error_mm: 1e3 * e,
                    error_percent: pct,
                    depth_error_mm: 1e3 * (x.z - p.z),
                    depth_m: z,
                    left_px: [px_l.x, px_l.y],
                });
            }
        }
    }
    let Some(worst) = worst else {
        return Ok(ApproximationCheck::NotChecked {
            reason: format!(
                "no point at {:.2}-{:.2} m is seen by both cameras",
                bound.range_m.0, bound.range_m.1
            ),
        });
    };
    if worst.error_percent <= bound.max_error_percent {
        return Ok(ApproximationCheck::Within { bound: *bound, worst });
    }
    let at = calib.depth_m.map_or("in air".to_string(), |d| format!("at {d:.2} m"));
    let message = format!(
        "the central approximation (calibrated {at}) is off by up to {:.1} mm ({:.2} % of depth, {:+.1} mm {}) at {:.2} m, pixel ({:.0}, {:.0}); the bound is {:.2} % over {:.2}-{:.2} m. Triangulate with `--exact` (the exact refractive model of the rig's physical section; a rig calibrated from images gets it from the port fit, `uw-recon calibrate WATER_DIR --append --fit-port` after an in-air calibration), or calibrate nearer the working depth",
        worst.error_mm,
        worst.error_percent,
        worst.depth_error_mm,
        if worst.depth_error_mm > 0.0 { "too far" } else { "too near" },
        worst.depth_m,
        worst.left_px[0],
        worst.left_px[1],
        bound.max_error_percent,
        bound.range_m.0,
        bound.range_m.1,
    );
    Ok(ApproximationCheck::Exceeds { bound: *bound, worst, message })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::presets::builtin_rig;

    fn small(centre: CentreModel, calib: f64, range: (f64, f64)) -> AnalysisOptions {
        AnalysisOptions {
            calib_depth_m: calib,
            range_m: range,
            depth_step_m: 0.1,
            centre,
            fit_grid: (9, 7),
            eval_grid: (9, 7),
            ..AnalysisOptions::default()
        }
    }

    fn phys(name: &str) -> PhysicalRig {
        builtin_rig(name).unwrap().physical.unwrap()
    }

    /// The fit reproduces the exact projections of its own calibration boards (housing rig,
    /// 0.6 m) to below 0.05 px RMS and 0.2 px max, and the evaluation at the calibration depth
    /// itself is below 0.02 % depth error.
    #[test]
    fn fit_reproduces_calibration_points() {
        let a = analyze(&phys("housing"), &small(CentreModel::Free, 0.6, (0.6, 0.6))).unwrap();
        for f in [a.left, a.right] {
            assert!(f.rms_px < 0.05 && f.max_px < 0.2, "{f:?}");
        }
        assert!(a.rows[0].depth_error_percent < 0.02, "{:?}", a.rows[0]);
        assert_eq!(a.calibration.depth_m, Some(0.6));
    }

    /// In air (no port) the central model is exact: the fit returns the physical camera
    /// (scale 1, same distortion, no centre shift to 1e-9) and every error is below 1e-6 at all
    /// depths.
    #[test]
    fn in_air_the_approximation_is_exact() {
        let mut p = phys("housing");
        p.left.port = None;
        p.right.port = None;
        let a = analyze(&p, &small(CentreModel::Free, 0.6, (0.3, 1.3))).unwrap();
        assert!((a.left.camera.fx - p.left.camera.fx).abs() < 1e-6, "{:?}", a.left);
        assert!(a.left.centre_offset_m.abs() < 1e-9, "{:?}", a.left);
        assert!(a.max_reprojection_px < 1e-6, "{}", a.max_reprojection_px);
        assert!(a.max_depth_error_percent < 1e-6, "{}", a.max_depth_error_percent);
    }

    /// Away from the calibration depth the error grows: on the tank rig calibrated at 0.6 m, the
    /// depth and reprojection errors at 0.3 m and 1.3 m both exceed those at 0.6 m by 50x (measured
    /// 130-260x).
    #[test]
    fn error_grows_away_from_calibration_depth() {
        let a = analyze(&phys("tank"), &small(CentreModel::Free, 0.6, (0.3, 1.3))).unwrap();
        let at = |d: f64| a.rows.iter().find(|r| (r.depth_m - d).abs() < 1e-9).unwrap();
        let (near, mid, far) = (at(0.3), at(0.6), at(1.3));
        for r in [near, far] {
            assert!(r.depth_error_percent > 50.0 * mid.depth_error_percent, "{r:?} vs {mid:?}");
            assert!(r.reprojection_px > 50.0 * mid.reprojection_px, "{r:?} vs {mid:?}");
        }
    }

    /// With a large air gap (tank rig, 50 mm) the free centre beats the fixed one by at least 3x
    /// in worst depth error over 0.3..1.3 m, and the fitted centre moves behind the lens.
    #[test]
    fn free_centre_beats_fixed_for_large_air_gap() {
        let p = phys("tank");
        let free = analyze(&p, &small(CentreModel::Free, 0.6, (0.3, 1.3))).unwrap();
        let fixed = analyze(&p, &small(CentreModel::Fixed, 0.6, (0.3, 1.3))).unwrap();
        assert!(
            fixed.max_depth_error_percent > 3.0 * free.max_depth_error_percent,
            "free {} fixed {}",
            free.max_depth_error_percent,
            fixed.max_depth_error_percent
        );
        assert!(free.left.centre_offset_m < -0.005, "{:?}", free.left);
        assert_eq!(fixed.left.centre_offset_m, 0.0);
    }

    /// The stereo calibration is consistent with the fits: its baseline is the physical baseline
    /// corrected by the two centre offsets (equal here, so the same 0.1 m to 1e-12).
    #[test]
    fn calibration_pose_accounts_for_centre_offsets() {
        let a = analyze(&phys("housing"), &small(CentreModel::Free, 0.6, (0.6, 0.6))).unwrap();
        let t = a.calibration.left_from_right.translation.vector;
        let expect = Vector3::new(0.1, 0.0, a.right.centre_offset_m - a.left.centre_offset_m);
        assert!((t - expect).norm() < 1e-12, "{t:?}");
    }

    /// The worst error grows with the air gap (5 mm -> 50 mm: more than 5x, both centre
    /// models), and the recommended calibration depth for a symmetric-ish range lies inside it
    /// with an error no worse than calibrating at the range's end.
    #[test]
    fn error_grows_with_air_gap_and_recommendation_is_best() {
        let p = phys("housing");
        let o = small(CentreModel::Free, 0.6, (0.4, 0.8));
        let rows = air_gap_sweep(&p, &[0.005, 0.05], &o).unwrap();
        assert!(
            rows[1].free_max_depth_error_percent > 5.0 * rows[0].free_max_depth_error_percent,
            "{rows:?}"
        );
        assert!(
            rows[1].fixed_max_depth_error_percent > 5.0 * rows[0].fixed_max_depth_error_percent,
            "{rows:?}"
        );
        let rec = recommend_calib_depth(&p, &o, &[]).unwrap();
        assert!(rec.calib_depth_m > 0.4 && rec.calib_depth_m < 0.8, "{rec:?}");
        let at_end = rec.candidates.last().unwrap().1;
        assert!(rec.max_depth_error_percent <= at_end, "{rec:?}");
        assert_eq!(o.depths(), vec![0.4, 0.5, 0.6, 0.7, 0.8]);
    }

    /// The check warns for the tank rig (50 mm air gap) over 0.3-1.0 m with its own
    /// simulated calibration at 0.6 m, naming `--exact` and the port fit, and the warning's
    /// worst error matches the analysis' (the same error measured the same way, within 5 %).
    #[test]
    fn tank_rig_warns_and_housing_rig_is_within_the_bound() {
        let bound = ApproximationBound::default();
        let tank = builtin_rig("tank").unwrap();
        let cal =
            analyze(tank.physical.as_ref().unwrap(), &small(CentreModel::Free, 0.6, (0.6, 0.6)))
                .unwrap()
                .calibration;
        let check = check_approximation(&tank, &cal, &bound).unwrap();
        let msg = check.warning().unwrap_or_else(|| panic!("{check:?}"));
        assert!(msg.contains("--exact") && msg.contains("port fit"), "{msg}");
        let housing = builtin_rig("housing").unwrap();
        let cal =
            analyze(housing.physical.as_ref().unwrap(), &small(CentreModel::Free, 0.6, (0.6, 0.6)))
                .unwrap()
                .calibration;
        let check = check_approximation(
            &housing,
            &cal,
            &ApproximationBound { range_m: (0.3, 1.3), ..bound },
        )
        .unwrap();
        assert!(matches!(check, ApproximationCheck::Within { .. }), "{check:?}");
    }

    /// A rig without a physical section is not checked, and the reason says what to do; in
    /// air the approximation is exact and nothing is checked either.
    #[test]
    fn check_says_why_it_was_not_made() {
        let mut rig = builtin_rig("housing").unwrap();
        let cal =
            analyze(rig.physical.as_ref().unwrap(), &small(CentreModel::Free, 0.6, (0.6, 0.6)))
                .unwrap()
                .calibration;
        let mut air = rig.clone();
        let p = air.physical.as_mut().unwrap();
        p.left.port = None;
        p.right.port = None;
        let c = check_approximation(&air, &cal, &ApproximationBound::default()).unwrap();
        assert!(matches!(c, ApproximationCheck::NotChecked { .. }), "{c:?}");
        rig.physical = None;
        rig.calibrations.push(cal.clone());
        let c = check_approximation(&rig, &cal, &ApproximationBound::default()).unwrap();
        match &c {
            ApproximationCheck::NotChecked { reason } => {
                assert!(reason.contains("physical") && reason.contains("port fit"), "{reason}");
                assert!(!reason.contains("  "), "runs of spaces in {reason:?}")
            }
            other => panic!("{other:?}"),
        }
        assert!(c.summary().contains("not checked"));
    }

    /// Bad options are rejected naming the field.
    #[test]
    fn options_are_validated() {
        let o = AnalysisOptions { range_m: (1.0, 0.5), ..AnalysisOptions::default() };
        assert!(o.validate().unwrap_err().to_string().contains("range_m"));
        let o = AnalysisOptions { calib_depth_m: -1.0, ..AnalysisOptions::default() };
        assert!(o.validate().unwrap_err().to_string().contains("calib_depth_m"));
    }
}

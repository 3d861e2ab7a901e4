//! Stereo calibration: each camera by [`calibrate_camera`], then the pose of the right camera in
//! the left one, first as a robust average of the per-view estimates
//! `right_from_left_i = right_from_board_i · left_from_board_i⁻¹`, then by Levenberg-Marquardt
//! over `right_from_left` and the board pose in the left camera per view (optionally with both
//! cameras' intrinsics too), minimising the reprojection error in both images.
//!
//! The result is a [`StereoCalibration`] tagged with its working depth: the median over the views
//! of the board centre's distance along the left optical axis.

use super::zhang::{
    CalibrationOptions, DistortionModel, ModelSelection, MonoCalibration, NUM_INTRINSICS,
    OutlierView, ViewObservations, calibrate_camera, camera_from_intrinsics, find_outliers,
    intrinsics_vector, isometry_from_params, isometry_to_params, lm_options, per_view_errors,
    project_with_jacobian, rms_of, rotate_with_jacobian, rotation, select_distortion_model,
};
use crate::camera::PinholeCamera;
use crate::error::{Error, Result};
use crate::optim::{LeastSquares, levenberg_marquardt};
use crate::rig::{CalibrationUncertainty, IntrinsicsStd, StereoCalibration};
use nalgebra::{DMatrix, DVector, Isometry3, Matrix3, Point3, Quaternion, UnitQuaternion, Vector3};

/// Options of [`calibrate_stereo`].
#[derive(Debug, Clone, PartialEq)]
pub struct StereoOptions {
    /// Options of the two mono calibrations (also the outlier rule of the stereo fit).
    pub mono: CalibrationOptions,
    /// Refine both cameras' intrinsics in the joint fit (default `true`: the stereo views
    /// constrain them further); `false` keeps the mono intrinsics and fits only poses.
    pub refine_intrinsics: bool,
}

impl Default for StereoOptions {
    fn default() -> Self {
        StereoOptions { mono: CalibrationOptions::default(), refine_intrinsics: true }
    }
}

/// Errors of one view in the stereo fit.
#[derive(Debug, Clone, PartialEq)]
pub struct StereoViewFit {
    /// The caller's view index.
    pub view: usize,
    /// Pose of the board in the left camera.
    pub left_from_board: Isometry3<f64>,
    /// RMS over the left image's points, pixels.
    pub left_rms_px: f64,
    /// RMS over the right image's points, pixels.
    pub right_rms_px: f64,
    /// RMS over both images' points, pixels.
    pub rms_px: f64,
}

/// The result of [`calibrate_stereo`].
#[derive(Debug, Clone, PartialEq)]
pub struct StereoResult {
    /// The calibration to store in a rig file (depth-tagged, with the stereo RMS).
    pub calibration: StereoCalibration,
    /// The left camera's mono calibration (all views where the left camera saw the board).
    pub left: MonoCalibration,
    /// The right camera's mono calibration.
    pub right: MonoCalibration,
    /// Views seen by both cameras and used in the final joint fit.
    pub views: Vec<StereoViewFit>,
    /// RMS over all points of both images in the joint fit, pixels.
    pub rms_px: f64,
    /// Joint-fit outliers (by view RMS over both images).
    pub outliers: Vec<OutlierView>,
    /// Views left out of the final joint fit.
    pub dropped_views: Vec<usize>,
    /// Whether the joint fit met its convergence test.
    pub converged: bool,
    /// How the distortion model (of both cameras) was chosen, if it was.
    pub model_selection: Option<ModelSelection>,
}

/// A view seen by both cameras.
#[derive(Debug, Clone)]
struct PairView<'a> {
    left: &'a ViewObservations,
    right: &'a ViewObservations,
}

/// Joint reprojection problem. Parameters: `[left intrinsics (free)] [right intrinsics (free)]
/// right_from_left (rvec, t) [left_from_board (rvec, t)] per view`.
#[derive(Debug)]
struct StereoProblem<'a> {
    views: Vec<PairView<'a>>,
    free: Vec<usize>,
    left_fixed: [f64; NUM_INTRINSICS],
    right_fixed: [f64; NUM_INTRINSICS],
    num_residuals: usize,
}

impl StereoProblem<'_> {
    fn intrinsics(&self, x: &DVector<f64>) -> ([f64; NUM_INTRINSICS], [f64; NUM_INTRINSICS]) {
        let (mut l, mut r) = (self.left_fixed, self.right_fixed);
        let n = self.free.len();
        for (slot, &i) in self.free.iter().enumerate() {
            l[i] = x[slot];
            r[i] = x[n + slot];
        }
        (l, r)
    }
    fn rl_offset(&self) -> usize {
        2 * self.free.len()
    }
    fn view_offset(&self, v: usize) -> usize {
        2 * self.free.len() + 6 + 6 * v
    }
    fn counts(&self) -> Vec<usize> {
        self.views
            .iter()
            .flat_map(|v| [v.left.object_points.len(), v.right.object_points.len()])
            .collect()
    }

    /// Residuals and (if `jac`) the Jacobian, in one pass so both stay in step.
    fn eval(&self, x: &DVector<f64>, r: &mut DVector<f64>, mut jac: Option<&mut DMatrix<f64>>) {
        let (kl, kr) = self.intrinsics(x);
        let nf = self.free.len();
        let o = self.rl_offset();
        let w_rl = Vector3::new(x[o], x[o + 1], x[o + 2]);
        let t_rl = Vector3::new(x[o + 3], x[o + 4], x[o + 5]);
        let rot_rl = rotation(&w_rl);
        if let Some(j) = jac.as_deref_mut() {
            j.fill(0.0);
        }
        let mut row = 0;
        for (vi, v) in self.views.iter().enumerate() {
            let vo = self.view_offset(vi);
            let w = Vector3::new(x[vo], x[vo + 1], x[vo + 2]);
            let t = Vector3::new(x[vo + 3], x[vo + 4], x[vo + 5]);
            let rot = rotation(&w);
            for (cam, obs) in [(0usize, v.left), (1, v.right)] {
                let k = if cam == 0 { &kl } else { &kr };
                for (obj, img) in obs.object_points.iter().zip(&obs.image_points) {
                    let (rp, jw) = rotate_with_jacobian(&rot, &w, obj);
                    let pl = rp + t;
                    let (uv, jk, jp, dp_dw, dp_dt, dp_drl) = if cam == 0 {
                        let (uv, jk, jp) = project_with_jacobian(k, &pl);
                        (uv, jk, jp, jw, Matrix3::identity(), None)
                    } else {
                        let (pr0, jrl) = rotate_with_jacobian(&rot_rl, &w_rl, &pl);
                        let (uv, jk, jp) = project_with_jacobian(k, &(pr0 + t_rl));
                        let rm = *rot_rl.matrix();
                        (uv, jk, jp, rm * jw, rm, Some(jrl))
                    };
                    r[row] = uv.x - img.x;
                    r[row + 1] = uv.y - img.y;
                    if let Some(j) = jac.as_deref_mut() {
                        let ko = if cam == 0 { 0 } else { nf };
                        for (slot, &i) in self.free.iter().enumerate() {
                            j[(row, ko + slot)] = jk[(0, i)];
                            j[(row + 1, ko + slot)] = jk[(1, i)];
                        }
                        let a = jp * dp_dw;
                        let b = jp * dp_dt;
                        for c in 0..3 {
                            for q in 0..2 {
                                j[(row + q, vo + c)] = a[(q, c)];
                                j[(row + q, vo + 3 + c)] = b[(q, c)];
                            }
                        }
                        if let Some(jrl) = dp_drl {
                            let a = jp * jrl;
                            for c in 0..3 {
                                for q in 0..2 {
                                    j[(row + q, o + c)] = a[(q, c)];
                                    j[(row + q, o + 3 + c)] = jp[(q, c)];
                                }
                            }
                        }
                    }
                    row += 2;
                }
            }
        }
    }
}

impl LeastSquares for StereoProblem<'_> {
    fn num_params(&self) -> usize {
        2 * self.free.len() + 6 + 6 * self.views.len()
    }
    fn num_residuals(&self) -> usize {
        self.num_residuals
    }
    fn residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>) {
        self.eval(x, r, None);
    }
    fn jacobian(&self, x: &DVector<f64>, j: &mut DMatrix<f64>) {
        let mut r = DVector::zeros(self.num_residuals);
        self.eval(x, &mut r, Some(j));
    }
}

/// Robust mean of rigid transforms: the medoid (least summed rotation angle + translation
/// distance relative to the median translation spread), then the average of the transforms close
/// to it (rotation within 3x the median angle to the medoid, translation within 3x the median
/// distance). Rotations are averaged as sign-aligned quaternions (chordal L2 mean).
pub fn robust_mean_isometry(isos: &[Isometry3<f64>]) -> Option<Isometry3<f64>> {
    if isos.is_empty() {
        return None;
    }
    let n = isos.len();
    let tscale = {
        let mut d: Vec<f64> = isos.iter().map(|i| i.translation.vector.norm()).collect();
        d.sort_by(f64::total_cmp);
        d[n / 2].max(1e-9)
    };
    let dist = |a: &Isometry3<f64>, b: &Isometry3<f64>| {
        a.rotation.angle_to(&b.rotation)
            + (a.translation.vector - b.translation.vector).norm() / tscale
    };
    let medoid = (0..n)
        .min_by(|&i, &j| {
            let si: f64 = isos.iter().map(|b| dist(&isos[i], b)).sum();
            let sj: f64 = isos.iter().map(|b| dist(&isos[j], b)).sum();
            si.total_cmp(&sj)
        })
        .unwrap();
    let m = isos[medoid];
    let ang: Vec<f64> = isos.iter().map(|b| m.rotation.angle_to(&b.rotation)).collect();
    let tr: Vec<f64> =
        isos.iter().map(|b| (m.translation.vector - b.translation.vector).norm()).collect();
    let median = |v: &[f64]| {
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        s[s.len() / 2]
    };
    let (ma, mt) = (median(&ang).max(1e-6), median(&tr).max(1e-6 * tscale));
    let mut q = Quaternion::new(0.0, 0.0, 0.0, 0.0);
    let mut t = Vector3::zeros();
    let mut count = 0.0;
    let qm = m.rotation.into_inner();
    for (i, b) in isos.iter().enumerate() {
        if ang[i] <= 3.0 * ma && tr[i] <= 3.0 * mt {
            let qb = b.rotation.into_inner();
            q += if qb.dot(&qm) < 0.0 { -qb } else { qb };
            t += b.translation.vector;
            count += 1.0;
        }
    }
    Some(Isometry3::from_parts((t / count).into(), UnitQuaternion::from_quaternion(q)))
}

/// A view seen by both cameras: `(view, left, right)`.
type Pair<'a> = (usize, &'a ViewObservations, &'a ViewObservations);

fn pose_of(m: &MonoCalibration, v: usize) -> Option<Isometry3<f64>> {
    m.views.iter().find(|f| f.view == v).map(|f| f.cam_from_board)
}

/// One joint LM run over `pairs`, started from the mono fits and `right_from_left0`.
fn run_joint_fit<'a>(
    pairs: &[Pair<'a>],
    lm: &MonoCalibration,
    rm: &MonoCalibration,
    right_from_left0: &Isometry3<f64>,
    opts: &StereoOptions,
) -> Result<(DVector<f64>, StereoProblem<'a>, bool)> {
    let free = if opts.refine_intrinsics { opts.mono.free_intrinsics() } else { Vec::new() };
    let problem = StereoProblem {
        views: pairs.iter().map(|(_, l, r)| PairView { left: l, right: r }).collect(),
        free: free.clone(),
        left_fixed: intrinsics_vector(&lm.camera),
        right_fixed: intrinsics_vector(&rm.camera),
        num_residuals: 2 * pairs
            .iter()
            .map(|(_, l, r)| l.object_points.len() + r.object_points.len())
            .sum::<usize>(),
    };
    let mut x0 = DVector::zeros(problem.num_params());
    for (slot, &i) in free.iter().enumerate() {
        x0[slot] = problem.left_fixed[i];
        x0[free.len() + slot] = problem.right_fixed[i];
    }
    x0.rows_mut(problem.rl_offset(), 6).copy_from_slice(&isometry_to_params(right_from_left0));
    for (vi, (v, _, _)) in pairs.iter().enumerate() {
        let p =
            pose_of(lm, *v).ok_or_else(|| Error::Numerical(format!("view {v}: no left pose")))?;
        x0.rows_mut(problem.view_offset(vi), 6).copy_from_slice(&isometry_to_params(&p));
    }
    let report = levenberg_marquardt(&problem, x0, &lm_options(opts.mono.max_iterations));
    Ok((report.x, problem, report.converged))
}

/// Calibrates a stereo pair. `left` and `right` hold each camera's detections; views are matched
/// by [`ViewObservations::view`]. Each camera is calibrated from all of its views; the stereo fit
/// uses the views seen by both. `left_size` and `right_size` are `(width, height)`.
pub fn calibrate_stereo(
    left: &[ViewObservations],
    right: &[ViewObservations],
    left_size: (u32, u32),
    right_size: (u32, u32),
    opts: &StereoOptions,
) -> Result<StereoResult> {
    // One distortion model for both cameras, chosen on both cameras' held-out views.
    let model_selection = if opts.mono.select_model && !opts.mono.fix_distortion {
        if left.is_empty() || right.is_empty() {
            let side = if left.is_empty() { "left" } else { "right" };
            return Err(Error::invalid(
                "views",
                format!("the {side} camera has no view with a detected board (3 or more advised)"),
            ));
        }
        Some(select_distortion_model(
            &[(left, left_size.0, left_size.1), (right, right_size.0, right_size.1)],
            &opts.mono,
        )?)
    } else {
        None
    };
    let opts = &StereoOptions {
        mono: match &model_selection {
            Some(sel) => opts.mono.with_model(sel.chosen),
            None => opts.mono.clone(),
        },
        ..opts.clone()
    };
    let lm = calibrate_camera(left, left_size.0, left_size.1, &opts.mono)
        .map_err(|e| Error::Numerical(format!("left camera: {e}")))?;
    let rm = calibrate_camera(right, right_size.0, right_size.1, &opts.mono)
        .map_err(|e| Error::Numerical(format!("right camera: {e}")))?;
    // Views both cameras saw, in left order, that neither mono fit dropped.
    let pairs: Vec<Pair<'_>> = left
        .iter()
        .filter_map(|l| right.iter().find(|r| r.view == l.view).map(|r| (l.view, l, r)))
        .filter(|(v, _, _)| !lm.dropped_views.contains(v) && !rm.dropped_views.contains(v))
        .collect();
    if pairs.is_empty() {
        return Err(Error::invalid(
            "views",
            "no view has the board detected in both cameras; the stereo pose needs at least one (5 or more advised)",
        ));
    }
    let rl: Vec<Isometry3<f64>> = pairs
        .iter()
        .filter_map(|(v, _, _)| Some(pose_of(&rm, *v)? * pose_of(&lm, *v)?.inverse()))
        .collect();
    let right_from_left0 = robust_mean_isometry(&rl).expect("at least one pair");

    let summarise = |x: &DVector<f64>, problem: &StereoProblem<'_>, pairs: &[Pair<'_>]| {
        let mut r = DVector::zeros(problem.num_residuals);
        problem.residuals(x, &mut r);
        let errs = per_view_errors(&r, &problem.counts());
        let views: Vec<StereoViewFit> = pairs
            .iter()
            .enumerate()
            .map(|(vi, (v, l, rr))| {
                let (le, re) = (errs[2 * vi].0, errs[2 * vi + 1].0);
                let (nl, nr) = (l.object_points.len() as f64, rr.object_points.len() as f64);
                let o = problem.view_offset(vi);
                StereoViewFit {
                    view: *v,
                    left_from_board: isometry_from_params(&x.as_slice()[o..o + 6]),
                    left_rms_px: le,
                    right_rms_px: re,
                    rms_px: ((le * le * nl + re * re * nr) / (nl + nr)).sqrt(),
                }
            })
            .collect();
        (views, rms_of(&r))
    };

    let (mut x, mut problem, mut converged) =
        run_joint_fit(&pairs, &lm, &rm, &right_from_left0, opts)?;
    let (mut views, mut rms) = summarise(&x, &problem, &pairs);
    let outliers = find_outliers(
        &views.iter().map(|v| (v.view, v.rms_px)).collect::<Vec<_>>(),
        opts.mono.outlier_factor,
        opts.mono.outlier_min_rms_px,
    );
    let mut dropped_views = Vec::new();
    let kept: Vec<_> =
        pairs.iter().filter(|(v, _, _)| !outliers.iter().any(|o| o.view == *v)).cloned().collect();
    if opts.mono.drop_outliers && !outliers.is_empty() && !kept.is_empty() {
        dropped_views = outliers.iter().map(|o| o.view).collect();
        (x, problem, converged) = run_joint_fit(&kept, &lm, &rm, &right_from_left0, opts)?;
        (views, rms) = summarise(&x, &problem, &kept);
    }
    let (kl, kr) = problem.intrinsics(&x);
    let left_cam: PinholeCamera = camera_from_intrinsics(left_size.0, left_size.1, &kl);
    let right_cam: PinholeCamera = camera_from_intrinsics(right_size.0, right_size.1, &kr);
    left_cam.validate("left").map_err(|e| Error::Numerical(format!("stereo fit diverged: {e}")))?;
    right_cam
        .validate("right")
        .map_err(|e| Error::Numerical(format!("stereo fit diverged: {e}")))?;
    let o = problem.rl_offset();
    let right_from_left = isometry_from_params(&x.as_slice()[o..o + 6]);
    let depth_m = median_board_depth(&views, &problem);
    let model = DistortionModel { k3: !opts.mono.fix_k3, tangential: !opts.mono.fix_tangential };
    let uncertainty = joint_uncertainty(&problem, &x, &lm, &rm, &opts.mono, model);
    Ok(StereoResult {
        calibration: StereoCalibration {
            depth_m: Some(depth_m),
            left: left_cam,
            right: right_cam,
            left_from_right: right_from_left.inverse(),
            rms_px: Some(rms),
            uncertainty,
        },
        left: lm,
        right: rm,
        views,
        rms_px: rms,
        outliers,
        dropped_views,
        converged,
        model_selection,
    })
}

/// Standard deviations of the joint fit's parameters from its covariance: the intrinsics (from
/// the joint fit when it refines them, else from the mono fits), the stereo pose and the
/// baseline (`√(uᵀ Σ_t u)`, `u` the unit baseline direction). `None` if the covariance does
/// not exist (no redundancy, or a parameter the residuals do not see).
fn joint_uncertainty(
    problem: &StereoProblem<'_>,
    x: &DVector<f64>,
    lm: &MonoCalibration,
    rm: &MonoCalibration,
    mono: &CalibrationOptions,
    model: DistortionModel,
) -> Option<CalibrationUncertainty> {
    let cov = crate::optim::parameter_covariance(problem, x)?;
    let sd = |i: usize| cov[(i, i)].max(0.0).sqrt();
    let nf = problem.free.len();
    let (mut left, mut right) = (lm.intrinsics_std, rm.intrinsics_std);
    if nf > 0 {
        (left, right) = ([None; NUM_INTRINSICS], [None; NUM_INTRINSICS]);
        for (slot, &i) in problem.free.iter().enumerate() {
            left[i] = Some(sd(slot));
            right[i] = Some(sd(nf + slot));
        }
    }
    let o = problem.rl_offset();
    let t = Vector3::new(x[o + 3], x[o + 4], x[o + 5]);
    let u = t / t.norm();
    let cov_t = cov.view((o + 3, o + 3), (3, 3));
    let baseline_var = (u.transpose() * cov_t * u)[(0, 0)];
    let model_name = if mono.fix_distortion { "none" } else { model.name() };
    Some(CalibrationUncertainty {
        left: IntrinsicsStd::from_array(left),
        right: IntrinsicsStd::from_array(right),
        rotation_deg: [sd(o).to_degrees(), sd(o + 1).to_degrees(), sd(o + 2).to_degrees()],
        translation_m: [sd(o + 3), sd(o + 4), sd(o + 5)],
        baseline_m: baseline_var.max(0.0).sqrt(),
        distortion_model: model_name.into(),
    })
}

/// Median over views of the board centre's `z` in the left camera frame.
fn median_board_depth(views: &[StereoViewFit], problem: &StereoProblem<'_>) -> f64 {
    let mut zs: Vec<f64> = views
        .iter()
        .zip(&problem.views)
        .map(|(f, pv)| {
            let n = pv.left.object_points.len() as f64;
            let c = pv.left.object_points.iter().fold(Vector3::zeros(), |a, p| a + p) / n;
            (f.left_from_board * Point3::from(c)).z
        })
        .collect();
    zs.sort_by(f64::total_cmp);
    let n = zs.len();
    if n % 2 == 1 { zs[n / 2] } else { 0.5 * (zs[n / 2 - 1] + zs[n / 2]) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calib::zhang::tests::{board, observe, poses_seen_by, true_camera};
    use crate::camera::Distortion;
    use crate::rng::Rng;
    use nalgebra::Translation3;

    fn right_camera() -> PinholeCamera {
        PinholeCamera {
            width: 640,
            height: 480,
            fx: 515.0,
            fy: 517.5,
            cx: 318.0,
            cy: 241.5,
            distortion: Distortion { k1: -0.15, k2: 0.04, p1: -0.0006, p2: 0.0003, k3: 0.0 },
        }
    }

    fn left_from_right() -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(0.12, 0.002, -0.003),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.01, -0.05, 0.004)),
        )
    }

    /// Stereo observations: `n` board poses in the left camera, seen by both cameras.
    fn stereo_views(
        n: usize,
        noise: f64,
        seed: u64,
    ) -> (Vec<ViewObservations>, Vec<ViewObservations>, Vec<Isometry3<f64>>) {
        let obj = board(9, 6, 0.025);
        let right_from_left = left_from_right().inverse();
        let ps = poses_seen_by(
            n,
            seed,
            &[(true_camera(), Isometry3::identity()), (right_camera(), right_from_left)],
        );
        let mut rng = Rng::new(seed + 1);
        let (mut l, mut r) = (Vec::new(), Vec::new());
        for (i, p) in ps.iter().enumerate() {
            l.push(ViewObservations {
                view: i,
                object_points: obj.clone(),
                image_points: observe(&true_camera(), p, &obj, noise, &mut rng),
            });
            r.push(ViewObservations {
                view: i,
                object_points: obj.clone(),
                image_points: observe(
                    &right_camera(),
                    &(right_from_left * p),
                    &obj,
                    noise,
                    &mut rng,
                ),
            });
        }
        (l, r, ps)
    }

    #[test]
    fn noisy_stereo_recovers_baseline_within_half_percent() {
        // Property: 0.1 px noise, 15 views -> baseline within 0.15 %, rotation within 0.1 degree,
        // right fx within 0.15 % (measured 0.06 %, 0.06°, 0.07 %) (distortion accuracy is the mono
        // tests' business), RMS near √2·0.1 px, depth = median board z within 0.4 mm (measured 0.13
        // mm).
        let (l, r, ps) = stereo_views(15, 0.1, 21);
        for refine in [true, false] {
            let opts = StereoOptions { refine_intrinsics: refine, ..Default::default() };
            let res = calibrate_stereo(&l, &r, (640, 480), (640, 480), &opts).unwrap();
            let c = &res.calibration;
            let truth = left_from_right();
            let b = c.baseline_m();
            let mut zs: Vec<f64> =
                ps.iter().map(|p| (p * Point3::new(0.1, 0.0625, 0.0)).z).collect();
            zs.sort_by(f64::total_cmp);
            assert!((b / truth.translation.vector.norm() - 1.0).abs() < 0.0015, "baseline {b}");
            assert!(c.left_from_right.rotation.angle_to(&truth.rotation).to_degrees() < 0.1);
            assert!((c.right.fx / right_camera().fx - 1.0).abs() < 0.0015);
            assert!(res.rms_px > 0.12 && res.rms_px < 0.16, "rms {}", res.rms_px);
            assert!((c.depth_m.unwrap() - zs[7]).abs() < 0.0004, "{:?} vs {}", c.depth_m, zs[7]);
        }
    }

    #[test]
    fn noise_free_stereo_is_exact_and_uses_only_shared_views() {
        // Property: exact corners -> left_from_right within 1e-7 m / 1e-7 rad; a view missing in the
        // right camera is used by the left mono fit but not by the stereo fit.
        let (l, mut r, _) = stereo_views(8, 0.0, 31);
        r.remove(2);
        let res =
            calibrate_stereo(&l, &r, (640, 480), (640, 480), &StereoOptions::default()).unwrap();
        let c = &res.calibration;
        let truth = left_from_right();
        assert!((c.left_from_right.translation.vector - truth.translation.vector).norm() < 1e-7);
        assert!(c.left_from_right.rotation.angle_to(&truth.rotation) < 1e-7);
        assert_eq!(res.left.views.len(), 8);
        assert_eq!(res.right.views.len(), 7);
        assert!(res.views.iter().all(|v| v.view != 2) && res.views.len() == 7);
        assert!(res.rms_px < 1e-6);
    }

    #[test]
    fn robust_mean_ignores_a_wild_estimate() {
        // Property: 5 close transforms plus one 30-degree-off one average to within 1e-3 rad /
        // 1 mm of the truth.
        let truth = left_from_right();
        let mut v: Vec<Isometry3<f64>> = (0..5)
            .map(|i| {
                let d = 1e-4 * (i as f64 - 2.0);
                Isometry3::from_parts(
                    Translation3::from(truth.translation.vector + Vector3::new(d, -d, d)),
                    UnitQuaternion::from_scaled_axis(Vector3::new(d, d, -d)) * truth.rotation,
                )
            })
            .collect();
        v.push(Isometry3::from_parts(
            Translation3::new(0.5, 0.0, 0.0),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.5, 0.0, 0.0)),
        ));
        let m = robust_mean_isometry(&v).unwrap();
        assert!(m.rotation.angle_to(&truth.rotation) < 1e-3);
        assert!((m.translation.vector - truth.translation.vector).norm() < 1e-3);
    }

    #[test]
    fn stereo_without_shared_views_is_an_error() {
        // Property: disjoint view sets -> an error naming the cause, not a panic.
        let (l, r, _) = stereo_views(6, 0.0, 41);
        let err =
            calibrate_stereo(&l[..3], &r[3..], (640, 480), (640, 480), &StereoOptions::default())
                .unwrap_err();
        assert!(err.to_string().contains("both cameras"), "{err}");
    }
}

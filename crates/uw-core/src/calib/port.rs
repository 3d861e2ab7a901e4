//! Fitting the flat ports from under-water checkerboard views, so that a rig calibrated from
//! images gets its physical section and exact triangulation.
//!
//! The cameras are calibrated in air first (intrinsics and the pose of the right camera in the
//! left one: [`crate::calib::stereo::calibrate_stereo`] on an in-air set). Under water the same
//! cameras look through flat ports of known glass thickness and refractive indices; what is not
//! known is where each port sits: the distance from the lens centre to the inner glass surface
//! (and, optionally, the port's tilt). [`fit_ports`] finds them by bundle adjustment of the exact
//! refractive model ([`crate::refraction::Housing::project`]: the exact light path through air,
//! glass and water) over the corners of every under-water view, together with each board's pose
//! and (optionally) the right camera's pose. aquacal fits its single interface the same way.
//!
//! # What the data can tell
//! To first order (paraxial rays) a change of the lens-to-glass distance `d` moves every corner
//! as a change of the board's distance does, so `d` is determined only by the rays away from the
//! axis, where the paraxial approximation fails. The fit reports each parameter's standard
//! deviation from its covariance (the residual variance times `(JᵀJ)⁻¹`); expect `d` to be known
//! to a fraction of a millimetre with 30-40 well spread, tilted views that reach the image
//! corners, and far worse from boards that stay near the centre. Off the axis the effect of `d`
//! also resembles radial distortion, so refining the in-air intrinsics (against their priors)
//! widens its uncertainty, honestly. An error in `d` is not harmless: on the `housing` rig it
//! moves a fish at 0.6 m by 0.3-0.4 mm per millimetre (docs/results/2026-12-25-port-fit.md).
//! Glass thickness is degenerate with `d` in the same way and is held at the given value.
//!
//! Start values: the poses of the boards in the left camera from the central under-water fit
//! (its [`StereoViewFit::left_from_board`]), the port distance from the options. The fit first
//! adjusts the poses alone with the start distance, then everything together (Levenberg-Marquardt,
//! [`crate::optim`]); the Jacobian is by central differences, view by view.

use crate::calib::folder::ImageCalibration;
use crate::calib::stereo::{StereoResult, StereoViewFit};
use crate::calib::zhang::{
    ViewObservations, camera_from_intrinsics, intrinsics_vector, isometry_from_params,
    isometry_to_params,
};
use crate::camera::CameraModel;
use crate::camera::PinholeCamera;
use crate::error::{Error, Result, ensure_finite};
use crate::optim::{LeastSquares, LmOptions, levenberg_marquardt, parameter_std};
use crate::refraction::{FlatPort, Housing, N_AIR};
use crate::rig::{PhysicalRig, Rig, StereoCalibration};
use nalgebra::{DMatrix, DVector, Isometry3, Vector2};
use serde::Serialize;

/// What is known about the ports, and what the fit estimates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PortFitOptions {
    /// Glass (port) thickness, metres; held fixed.
    pub glass_thickness_m: f64,
    /// Refractive index of the port material (acrylic 1.493, soda-lime glass 1.518).
    pub n_glass: f64,
    /// Refractive index of the water (see [`crate::refraction::water_index`]).
    pub n_water: f64,
    /// Refractive index inside the housings.
    pub n_air: f64,
    /// Start value of both lens-to-glass distances, metres.
    pub initial_lens_to_glass_m: f64,
    /// Also fit each port's tilt (two angles per camera); off by default: a port mounted square
    /// to the lens is the common case, and a tilt trades off against the board poses.
    pub fit_tilt: bool,
    /// Refine the pose of the right camera in the left one (start: the in-air calibration's,
    /// held near it by its in-air standard deviations where the calibration has them).
    pub refine_extrinsics: bool,
    /// Refine the in-air intrinsics the in-air fit estimated, each held near its in-air value by
    /// its standard deviation (a prior): the under-water corners see the intrinsics too, and a
    /// principal point a few tenths of a pixel off would otherwise bend the port distance. Needs
    /// the in-air calibration's uncertainty; without it the intrinsics stay fixed.
    pub refine_intrinsics: bool,
    /// Iteration limit of the joint fit.
    pub max_iterations: usize,
}

impl Default for PortFitOptions {
    fn default() -> Self {
        PortFitOptions {
            glass_thickness_m: 0.010,
            n_glass: crate::refraction::N_ACRYLIC,
            n_water: 1.333,
            n_air: N_AIR,
            initial_lens_to_glass_m: 0.010,
            fit_tilt: false,
            refine_extrinsics: true,
            refine_intrinsics: true,
            max_iterations: 100,
        }
    }
}

impl PortFitOptions {
    /// Checks every field; errors name it.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("glass_thickness_m", self.glass_thickness_m),
            ("initial_lens_to_glass_m", self.initial_lens_to_glass_m),
        ] {
            ensure_finite(name, v)?;
            if !(0.0..=1.0).contains(&v) {
                return Err(Error::invalid(name, format!("must be 0..1 metres, got {v}")));
            }
        }
        // The port's own validation checks the indices.
        FlatPort {
            lens_to_glass_m: self.initial_lens_to_glass_m,
            glass_thickness_m: self.glass_thickness_m,
            n_air: self.n_air,
            n_glass: self.n_glass,
            n_water: self.n_water,
            normal: [0.0, 0.0, 1.0],
        }
        .validate("")?;
        if self.max_iterations == 0 {
            return Err(Error::invalid("max_iterations", "must be at least 1"));
        }
        Ok(())
    }
}

/// One fitted parameter with its standard deviation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Estimate {
    /// The fitted value.
    pub value: f64,
    /// One standard deviation from the fit's covariance; `None` where it could not be computed.
    pub std: Option<f64>,
}

/// One camera's fitted port.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PortEstimate {
    /// Lens centre to inner glass surface, metres.
    pub lens_to_glass_m: Estimate,
    /// Tilt about the camera x then y axis, radians (see [`FlatPort::tilted`]); `None` when not
    /// fitted.
    pub tilt_rad: Option<[Estimate; 2]>,
}

/// The result of [`fit_ports`].
#[derive(Debug, Clone)]
pub struct PortFit {
    /// The in-air cameras behind their fitted ports, and the right camera's pose: the rig file's
    /// `physical` section.
    pub physical: PhysicalRig,
    /// Left and right port.
    pub ports: [PortEstimate; 2],
    /// RMS reprojection error over both images of all views with the start distance (poses
    /// adjusted), pixels.
    pub start_rms_px: f64,
    /// RMS after the joint fit, pixels.
    pub rms_px: f64,
    /// Per view: the caller's index, the board pose, left / right / both RMS.
    pub views: Vec<StereoViewFit>,
    /// The largest change of a refined in-air parameter (intrinsic or extrinsic), in units of
    /// its in-air standard deviation; 0 when none was refined against a prior. Above ~3 the
    /// in-air and under-water sets disagree (the cameras moved, a wrong index or thickness).
    pub largest_prior_shift_sigma: f64,
    /// Iterations of the joint fit.
    pub iterations: usize,
    /// Whether the joint fit met its convergence test.
    pub converged: bool,
}

/// A pixel offset for a point the model cannot image (behind the port, outside the housing's
/// field of view): large enough that the fit moves away, finite so that it can.
const UNPROJECTABLE_PX: f64 = 1e3;

/// The joint problem. Parameters: `[d_left, d_right] [tilt_left (2), tilt_right (2)]`
/// `[right_from_left (rvec, t)] [free intrinsics, left then right] [left_from_board (rvec, t)]`
/// per view, the bracketed groups present as the options ask. Residuals: the corners (view by
/// view, left then right, `(du, dv)` each), then one row per prior: each refined in-air
/// intrinsic and extrinsic pulled to its in-air value with the weight of its in-air standard
/// deviation (`prior_px · (x − x_air) / σ_air`, where `prior_px` is the corners' RMS, so that
/// both kinds of rows are in the same units).
struct PortProblem<'a> {
    air: &'a StereoCalibration,
    opts: PortFitOptions,
    views: Vec<(&'a ViewObservations, &'a ViewObservations)>,
    /// First residual row of each view; the priors start at `point_rows`.
    rows: Vec<usize>,
    point_rows: usize,
    /// Fit the port parameters and intrinsics (false: poses only, at their start values).
    free_ports: bool,
    start: [f64; 2],
    /// Per camera: the intrinsics (in `intrinsics_vector` order) refined, with their in-air
    /// standard deviations.
    free_intrinsics: [Vec<(usize, f64)>; 2],
    /// In-air standard deviations of `right_from_left` (rvec in radians, t in metres), when
    /// the extrinsics are refined and the in-air fit has them.
    extrinsic_std: Option<[f64; 6]>,
    /// Weight of the priors: the corners' RMS, pixels.
    prior_px: f64,
}

impl PortProblem<'_> {
    fn n_port(&self) -> usize {
        2 + if self.opts.fit_tilt { 4 } else { 0 }
    }
    fn n_extrinsic(&self) -> usize {
        if self.opts.refine_extrinsics { 6 } else { 0 }
    }
    fn intrinsics_offset(&self) -> usize {
        self.n_port() + self.n_extrinsic()
    }
    fn n_global(&self) -> usize {
        self.intrinsics_offset() + self.free_intrinsics[0].len() + self.free_intrinsics[1].len()
    }
    fn view_offset(&self, v: usize) -> usize {
        self.n_global() + 6 * v
    }
    fn n_priors(&self) -> usize {
        self.free_intrinsics[0].len()
            + self.free_intrinsics[1].len()
            + self.extrinsic_std.map_or(0, |_| 6)
    }
    fn air_extrinsics(&self) -> [f64; 6] {
        isometry_to_params(&self.air.left_from_right.inverse())
    }
    /// The first global column that moves in this stage.
    fn first_free_global(&self) -> usize {
        if self.free_ports { 0 } else { self.n_port() }
    }

    /// The cameras: the in-air ones with the refined intrinsics of `x`.
    fn cameras(&self, x: &DVector<f64>) -> [PinholeCamera; 2] {
        let mut o = self.intrinsics_offset();
        let mut out = [self.air.left, self.air.right];
        for (c, cam) in out.iter_mut().enumerate() {
            let mut v = intrinsics_vector(cam);
            for &(i, _) in &self.free_intrinsics[c] {
                v[i] = x[o];
                o += 1;
            }
            *cam = camera_from_intrinsics(cam.width, cam.height, &v);
        }
        out
    }

    fn housings(&self, x: &DVector<f64>) -> [Housing; 2] {
        let o = &self.opts;
        let cameras = self.cameras(x);
        [0, 1].map(|c| {
            let d = if self.free_ports { x[c] } else { self.start[c] };
            let mut port = FlatPort::perpendicular(d, o.glass_thickness_m, o.n_glass, o.n_water);
            port.n_air = o.n_air;
            if o.fit_tilt && self.free_ports {
                port = port.tilted(x[2 + 2 * c], x[3 + 2 * c]);
            }
            Housing { camera: cameras[c], port: Some(port) }
        })
    }

    fn right_from_left(&self, x: &DVector<f64>) -> Isometry3<f64> {
        if self.opts.refine_extrinsics {
            let o = self.n_port();
            isometry_from_params(&x.as_slice()[o..o + 6])
        } else {
            self.air.left_from_right.inverse()
        }
    }

    fn view_end(&self, v: usize) -> usize {
        self.rows.get(v + 1).copied().unwrap_or(self.point_rows)
    }

    /// Residuals of view `v` (left points, then right points, `(du, dv)` each) into `out`.
    fn view_residuals(
        &self,
        x: &DVector<f64>,
        v: usize,
        housings: &[Housing; 2],
        right_from_left: &Isometry3<f64>,
        out: &mut [f64],
    ) {
        let vo = self.view_offset(v);
        let left_from_board = isometry_from_params(&x.as_slice()[vo..vo + 6]);
        let (left, right) = self.views[v];
        let mut k = 0;
        for (cam, obs) in [(0usize, left), (1, right)] {
            for (obj, img) in obs.object_points.iter().zip(&obs.image_points) {
                let p_left = left_from_board.transform_point(&(*obj).into());
                let p = if cam == 0 { p_left } else { right_from_left.transform_point(&p_left) };
                let d = match housings[cam].project(&p.coords) {
                    Some(uv) if uv.iter().all(|c| c.is_finite()) => uv - img,
                    _ => Vector2::new(UNPROJECTABLE_PX, UNPROJECTABLE_PX),
                };
                out[k] = d.x;
                out[k + 1] = d.y;
                k += 2;
            }
        }
    }

    fn eval(&self, x: &DVector<f64>, r: &mut DVector<f64>) {
        let housings = self.housings(x);
        let rl = self.right_from_left(x);
        for v in 0..self.views.len() {
            let out = &mut r.as_mut_slice()[self.rows[v]..self.view_end(v)];
            self.view_residuals(x, v, &housings, &rl, out);
        }
        let mut row = self.point_rows;
        let mut o = self.intrinsics_offset();
        for (c, cam) in [self.air.left, self.air.right].iter().enumerate() {
            let air = intrinsics_vector(cam);
            for &(i, std) in &self.free_intrinsics[c] {
                r[row] = self.prior_px * (x[o] - air[i]) / std;
                row += 1;
                o += 1;
            }
        }
        if let Some(std) = self.extrinsic_std {
            let air = self.air_extrinsics();
            let e = self.n_port();
            for k in 0..6 {
                r[row] = self.prior_px * (x[e + k] - air[k]) / std[k];
                row += 1;
            }
        }
    }
}

impl LeastSquares for PortProblem<'_> {
    fn num_params(&self) -> usize {
        self.n_global() + 6 * self.views.len()
    }
    fn num_residuals(&self) -> usize {
        self.point_rows + self.n_priors()
    }
    fn residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>) {
        self.eval(x, r);
    }
    /// Central differences; a view's pose moves only that view's rows, so each of its six
    /// columns costs one view's residuals, and only the global parameters (ports, extrinsics,
    /// intrinsics) cost all of them. Columns of parameters held in this stage stay zero.
    fn jacobian(&self, x: &DVector<f64>, j: &mut DMatrix<f64>) {
        j.fill(0.0);
        let m = self.num_residuals();
        let step = |v: f64| 1e-6 * v.abs().max(1e-2);
        let mut xp = x.clone();
        let (mut rp, mut rm) = (DVector::zeros(m), DVector::zeros(m));
        let globals = if self.free_ports {
            self.first_free_global()..self.n_global()
        } else {
            self.first_free_global()..self.intrinsics_offset()
        };
        for k in globals {
            let h = step(x[k]);
            xp[k] = x[k] + h;
            self.eval(&xp, &mut rp);
            xp[k] = x[k] - h;
            self.eval(&xp, &mut rm);
            xp[k] = x[k];
            j.column_mut(k).copy_from(&((&rp - &rm) / (2.0 * h)));
        }
        let housings = self.housings(x);
        let rl = self.right_from_left(x);
        for v in 0..self.views.len() {
            let (start, end) = (self.rows[v], self.view_end(v));
            let (mut a, mut b) = (vec![0.0; end - start], vec![0.0; end - start]);
            for c in 0..6 {
                let k = self.view_offset(v) + c;
                let h = step(x[k]);
                xp[k] = x[k] + h;
                self.view_residuals(&xp, v, &housings, &rl, &mut a);
                xp[k] = x[k] - h;
                self.view_residuals(&xp, v, &housings, &rl, &mut b);
                xp[k] = x[k];
                for (row, (pa, pb)) in a.iter().zip(&b).enumerate() {
                    j[(start + row, k)] = (pa - pb) / (2.0 * h);
                }
            }
        }
    }
}

/// One under-water view seen by both cameras: the corners and the start pose of the board.
#[derive(Debug, Clone, Copy)]
pub struct PortView<'a> {
    /// The caller's index of the view.
    pub view: usize,
    /// The left camera's corners.
    pub left: &'a ViewObservations,
    /// The right camera's corners.
    pub right: &'a ViewObservations,
    /// Start value of the board's pose in the left camera.
    pub left_from_board: Isometry3<f64>,
}

/// [`fit_ports`] on the views of a central under-water stereo fit: its board poses start the
/// fit, and only the views it kept are used, with their corners from `observations` (left,
/// right: the detections `water` was fitted from,
/// [`crate::calib::folder::ImageCalibration::observations`]).
///
/// Errors: those of [`fit_ports`], and in-air cameras of another image size than the
/// under-water images.
pub fn fit_ports_from_water(
    air: &StereoCalibration,
    water: &StereoResult,
    observations: &[Vec<ViewObservations>; 2],
    opts: &PortFitOptions,
) -> Result<PortFit> {
    let wc = &water.calibration;
    for (name, a, w) in [("left", &air.left, &wc.left), ("right", &air.right, &wc.right)] {
        if (a.width, a.height) != (w.width, w.height) {
            return Err(Error::Mismatch(format!(
                "the in-air {name} camera is {}x{} but the under-water {name} images are {}x{}; calibrate both sets at the same image size",
                a.width, a.height, w.width, w.height
            )));
        }
    }
    let find = |cam: usize, view: usize| observations[cam].iter().find(|o| o.view == view);
    let views: Vec<PortView<'_>> = water
        .views
        .iter()
        .filter_map(|fit| {
            Some(PortView {
                view: fit.view,
                left: find(0, fit.view)?,
                right: find(1, fit.view)?,
                left_from_board: fit.left_from_board,
            })
        })
        .collect();
    fit_ports(air, &views, opts)
}

/// Fits the ports of `rig` from an under-water image calibration and stores the result: the
/// cameras are those of the rig's in-air calibration (the one without a depth tag), the fitted
/// housings (the refined in-air cameras behind their ports) and right-camera pose become
/// `rig.physical` (keeping a projector already there), and the under-water calibration takes
/// the in-air one's place in `rig.calibrations`. Its cameras live on in the physical section,
/// and a rig left with only under-water calibrations says plainly what it is (an in-air one kept
/// beside them would never be used: [`Rig::calibration_for_depth`] prefers depth-tagged ones).
///
/// Errors: a rig without an in-air calibration (naming the command that makes one), and those
/// of [`fit_ports_from_water`]. The rig is unchanged on error.
pub fn fit_ports_into_rig(
    rig: &mut Rig,
    water: &ImageCalibration,
    opts: &PortFitOptions,
) -> Result<PortFit> {
    let at = rig.calibrations.iter().position(|c| c.depth_m.is_none()).ok_or_else(|| {
        Error::invalid(
            "rig",
            format!(
                "rig {:?} has no in-air calibration (one without a depth tag) for the port fit; calibrate the cameras in air first (`uw-recon calibrate AIR_DIR --in-air --out RIG`; an earlier port fit moved it into the physical section, so start again from the in-air rig to fit anew)",
                rig.name
            ),
        )
    })?;
    let fit =
        fit_ports_from_water(&rig.calibrations[at], &water.result, &water.observations, opts)?;
    let mut physical = fit.physical;
    physical.projector = rig.physical.and_then(|p| p.projector);
    rig.physical = Some(physical);
    rig.calibrations[at] = water.result.calibration.clone();
    Ok(fit)
}

/// Fits both cameras' ports (module docs) to the corners of `views`, with the cameras and
/// the right camera's pose of the in-air calibration `air`.
///
/// Errors: invalid options; an `air` calibration with a depth tag (not in air); fewer than 3
/// views; a fit that ends without a finite error.
pub fn fit_ports(
    air: &StereoCalibration,
    views: &[PortView<'_>],
    opts: &PortFitOptions,
) -> Result<PortFit> {
    opts.validate()?;
    air.validate("air calibration")?;
    if let Some(d) = air.depth_m {
        return Err(Error::invalid(
            "air calibration",
            format!(
                "is tagged with a working depth ({d} m), so it is an under-water calibration; the port fit needs the cameras calibrated in air (`uw-recon calibrate AIR_DIR --in-air`)"
            ),
        ));
    }
    if views.len() < 3 {
        return Err(Error::invalid(
            "views",
            format!(
                "only {} view(s) with the board found in both cameras; the port fit needs at least 3 (30-40 advised, tilted and reaching the image corners)",
                views.len()
            ),
        ));
    }
    let mut rows = Vec::with_capacity(views.len());
    let mut point_rows = 0;
    for v in views {
        rows.push(point_rows);
        point_rows += 2 * (v.left.image_points.len() + v.right.image_points.len());
    }
    let unc = air.uncertainty.as_ref();
    let free_intrinsics = [unc.map(|u| u.left), unc.map(|u| u.right)].map(|std| match std {
        Some(std) if opts.refine_intrinsics => std
            .to_array()
            .iter()
            .enumerate()
            .filter_map(|(i, s)| s.filter(|s| s.is_finite() && *s > 0.0).map(|s| (i, s)))
            .collect(),
        _ => Vec::new(),
    });
    let extrinsic_std = unc.filter(|_| opts.refine_extrinsics).and_then(|u| {
        let r = u.rotation_deg.map(f64::to_radians);
        let t = u.translation_m;
        let all = [r[0], r[1], r[2], t[0], t[1], t[2]];
        all.iter().all(|s| s.is_finite() && *s > 0.0).then_some(all)
    });
    let d0 = opts.initial_lens_to_glass_m;
    let mut problem = PortProblem {
        air,
        opts: *opts,
        views: views.iter().map(|v| (v.left, v.right)).collect(),
        rows,
        point_rows,
        free_ports: false,
        start: [d0, d0],
        free_intrinsics,
        extrinsic_std,
        prior_px: 0.05,
    };
    let mut x = DVector::zeros(problem.num_params());
    x[0] = d0;
    x[1] = d0;
    if opts.refine_extrinsics {
        let o = problem.n_port();
        x.as_mut_slice()[o..o + 6].copy_from_slice(&problem.air_extrinsics());
    }
    let mut o = problem.intrinsics_offset();
    for (c, cam) in [air.left, air.right].iter().enumerate() {
        let v = intrinsics_vector(cam);
        for &(i, _) in &problem.free_intrinsics[c] {
            x[o] = v[i];
            o += 1;
        }
    }
    for (v, pv) in views.iter().enumerate() {
        let o = problem.view_offset(v);
        x.as_mut_slice()[o..o + 6].copy_from_slice(&isometry_to_params(&pv.left_from_board));
    }
    // `levenberg_marquardt` starts its damping at `initial_lambda · max diag(JᵀJ)` on top of
    // Marquardt's scaling, so here (board translations in metres against a port distance the
    // corners barely see) the first steps of a stage are damped by ~1e7 and short: the default
    // step-size stop would end the stage there, at the start distance. With no step-size stop
    // the damping shrinks step by step until the distance moves; the cost and gradient tests
    // still end the fit.
    let lm = LmOptions { max_iterations: opts.max_iterations, xtol: 0.0, ..LmOptions::default() };
    let point_rms = |p: &PortProblem<'_>, x: &DVector<f64>| {
        let mut r = DVector::zeros(p.num_residuals());
        p.eval(x, &mut r);
        let pts = &r.as_slice()[..p.point_rows];
        (pts.iter().map(|v| v * v).sum::<f64>() / pts.len().max(1) as f64).sqrt()
    };
    // Stage 1: the poses (and the extrinsics) with the start distance and the in-air cameras;
    // its corner RMS weighs the priors of stage 2; stage 3 repeats with the final RMS.
    let first = levenberg_marquardt(&problem, x, &lm);
    let start_rms = point_rms(&problem, &first.x);
    problem.free_ports = true;
    problem.prior_px = start_rms.max(1e-3);
    let second = levenberg_marquardt(&problem, first.x, &lm);
    problem.prior_px = point_rms(&problem, &second.x).max(1e-3);
    let report = levenberg_marquardt(&problem, second.x, &lm);
    if !report.rms.is_finite() {
        return Err(Error::invalid(
            "views",
            "the port fit did not reach a finite error; check the board size and the indices",
        ));
    }
    let x = report.x;
    let std = parameter_std(&problem, &x);
    let sd = |k: usize| std.as_ref().map(|s| s[k]);
    let housings = problem.housings(&x);
    let ports = [0, 1].map(|c| PortEstimate {
        lens_to_glass_m: Estimate { value: x[c], std: sd(c) },
        tilt_rad: opts
            .fit_tilt
            .then(|| [0, 1].map(|a| Estimate { value: x[2 + 2 * c + a], std: sd(2 + 2 * c + a) })),
    });
    let rl = problem.right_from_left(&x);
    let mut r = DVector::zeros(problem.num_residuals());
    problem.eval(&x, &mut r);
    let largest_prior_shift_sigma = r.as_slice()[problem.point_rows..]
        .iter()
        .fold(0.0f64, |m, v| m.max(v.abs() / problem.prior_px));
    let rms = |s: &[f64]| (s.iter().map(|v| v * v).sum::<f64>() / s.len().max(1) as f64).sqrt();
    let fits = views
        .iter()
        .enumerate()
        .map(|(v, pv)| {
            let start = problem.rows[v];
            let nl = 2 * pv.left.image_points.len();
            let end = problem.view_end(v);
            let o = problem.view_offset(v);
            StereoViewFit {
                view: pv.view,
                left_from_board: isometry_from_params(&x.as_slice()[o..o + 6]),
                left_rms_px: rms(&r.as_slice()[start..start + nl]),
                right_rms_px: rms(&r.as_slice()[start + nl..end]),
                rms_px: rms(&r.as_slice()[start..end]),
            }
        })
        .collect();
    Ok(PortFit {
        physical: PhysicalRig {
            left: housings[0],
            right: housings[1],
            left_from_right: rl.inverse(),
            projector: None,
        },
        ports,
        start_rms_px: start_rms,
        rms_px: rms(&r.as_slice()[..problem.point_rows]),
        views: fits,
        largest_prior_shift_sigma,
        iterations: second.iterations + report.iterations,
        converged: report.converged,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::presets::builtin_rig;
    use crate::rng::Rng;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    fn board() -> Vec<Vector3<f64>> {
        crate::calib::Checkerboard::new(9, 6, 0.025).corners()
    }

    /// The `housing` rig (1280x1024), and its in-air calibration (the true cameras).
    fn rig() -> (PhysicalRig, StereoCalibration) {
        let p = builtin_rig("housing").unwrap().physical.unwrap();
        let air = StereoCalibration {
            depth_m: None,
            left: p.left.camera,
            right: p.right.camera,
            left_from_right: p.left_from_right,
            rms_px: None,
            uncertainty: None,
        };
        (p, air)
    }

    /// `n` views of a 9x6 board at 0.45-0.9 m, tilted up to ~45 degrees, wholly inside both
    /// images, observed through the true ports with Gaussian noise of `noise` px.
    fn observations(
        phys: &PhysicalRig,
        n: usize,
        noise: f64,
        seed: u64,
    ) -> (Vec<[ViewObservations; 2]>, Vec<Isometry3<f64>>) {
        let mut rng = Rng::new(seed);
        let obj = board();
        let centre = Vector3::new(4.0 * 0.025, 2.5 * 0.025, 0.0);
        let right_from_left = phys.left_from_right.inverse();
        let (mut obs, mut poses) = (Vec::new(), Vec::new());
        while obs.len() < n {
            let rvec =
                Vector3::new(rng.range(-0.8, 0.8), rng.range(-0.8, 0.8), rng.range(-0.5, 0.5));
            let rot = UnitQuaternion::from_scaled_axis(rvec);
            let z = rng.range(0.45, 0.9);
            let pos = Vector3::new(rng.range(-0.5, 0.5) * z, rng.range(-0.4, 0.4) * z, z);
            let pose = Isometry3::from_parts(Translation3::from(pos - rot * centre), rot);
            let mut pair = Vec::new();
            for (h, from_left) in
                [(&phys.left, Isometry3::identity()), (&phys.right, right_from_left)]
            {
                let (w, hh) = h.image_size();
                let px: Option<Vec<Vector2<f64>>> = obj
                    .iter()
                    .map(|p| {
                        let q = (from_left * pose).transform_point(&(*p).into());
                        h.project(&q.coords).filter(|u| {
                            u.x > 5.0 && u.y > 5.0 && u.x < w as f64 - 6.0 && u.y < hh as f64 - 6.0
                        })
                    })
                    .collect();
                pair.push(px);
            }
            let (Some(l), Some(r)) = (pair[0].take(), pair[1].take()) else { continue };
            let mk = |pts: Vec<Vector2<f64>>, rng: &mut Rng| ViewObservations {
                view: obs.len(),
                object_points: obj.clone(),
                image_points: pts
                    .into_iter()
                    .map(|u| u + Vector2::new(rng.normal(), rng.normal()) * noise)
                    .collect(),
            };
            let l = mk(l, &mut rng);
            let r = mk(r, &mut rng);
            obs.push([l, r]);
            poses.push(pose);
        }
        (obs, poses)
    }

    /// Start poses 5 mm and ~1 degree off the truth, as a central fit gives them.
    fn port_views<'a>(
        obs: &'a [[ViewObservations; 2]],
        poses: &[Isometry3<f64>],
    ) -> Vec<PortView<'a>> {
        obs.iter()
            .zip(poses)
            .enumerate()
            .map(|(i, ([l, r], pose))| PortView {
                view: i,
                left: l,
                right: r,
                left_from_board: Isometry3::translation(0.005, -0.003, 0.004)
                    * UnitQuaternion::from_scaled_axis(Vector3::new(0.01, -0.015, 0.01))
                    * pose,
            })
            .collect()
    }

    fn options() -> PortFitOptions {
        let true_port = builtin_rig("housing").unwrap().physical.unwrap().left.port.unwrap();
        PortFitOptions {
            glass_thickness_m: true_port.glass_thickness_m,
            n_glass: true_port.n_glass,
            n_water: true_port.n_water,
            initial_lens_to_glass_m: 0.015,
            ..Default::default()
        }
    }

    /// From 18 views with 0.05 px corner noise and a start 10 mm off, both fitted
    /// lens-to-glass distances land within 0.5 mm of the true 5 mm (issue 19's goal) and
    /// within 4 of their own standard deviations of it, the reported standard deviation is
    /// below 0.4 mm (the tolerances were set from seeds 7-37 before this seed was fixed), the fit leaves
    /// the noise (RMS within 20 % of 0.05 px) and the start with the wrong distance is
    /// measurably worse.
    #[test]
    fn the_port_distance_comes_back_from_noisy_corners() {
        let (phys, air) = rig();
        let (obs, poses) = observations(&phys, 18, 0.05, 7);
        let fit = fit_ports(&air, &port_views(&obs, &poses), &options()).unwrap();
        assert!(fit.converged);
        let truth = phys.left.port.unwrap().lens_to_glass_m;
        for p in &fit.ports {
            let e = p.lens_to_glass_m;
            let std = e.std.unwrap();
            let err = e.value - truth;
            assert!(err.abs() < 5e-4, "fitted {} m vs true {truth} m", e.value);
            assert!(std < 4e-4 && err.abs() < 4.0 * std, "error {err} m, std {std} m");
        }
        assert!((fit.rms_px - 0.05).abs() < 0.01, "rms {}", fit.rms_px);
        assert!(fit.start_rms_px > 1.5 * fit.rms_px, "start rms {}", fit.start_rms_px);
        let b = fit.physical.left_from_right.translation.vector;
        assert!((b - phys.left_from_right.translation.vector).norm() < 2e-4, "baseline {b}");
    }

    /// In-air intrinsics as a calibration reports them: `cx` of the left camera 0.4 px off (2 of
    /// its stated standard deviations) and `k1` of the right 2 standard deviations off. Held
    /// fixed they bend the fitted distances; refined against their in-air priors the distances
    /// stay within 0.5 mm of the truth, closer than the fixed fit's, and the reported largest
    /// shift of a prior is below 4 standard deviations.
    #[test]
    fn in_air_intrinsics_errors_are_absorbed_by_their_priors() {
        use crate::rig::{CalibrationUncertainty, IntrinsicsStd};
        let (phys, mut air) = rig();
        let std = IntrinsicsStd::from_array([
            Some(0.3),
            Some(0.3),
            Some(0.2),
            Some(0.2),
            Some(4e-4),
            Some(8e-4),
            None,
            None,
            None,
        ]);
        air.uncertainty = Some(CalibrationUncertainty {
            left: std,
            right: std,
            rotation_deg: [0.005; 3],
            translation_m: [2e-5; 3],
            baseline_m: 2e-5,
            distortion_model: "k1 k2".into(),
        });
        air.left.cx += 0.4;
        air.right.distortion.k1 += 8e-4;
        let (obs, poses) = observations(&phys, 20, 0.05, 11);
        let views = port_views(&obs, &poses);
        let truth = phys.left.port.unwrap().lens_to_glass_m;
        let worst = |fit: &PortFit| {
            fit.ports.iter().map(|p| (p.lens_to_glass_m.value - truth).abs()).fold(0.0, f64::max)
        };
        let fixed =
            fit_ports(&air, &views, &PortFitOptions { refine_intrinsics: false, ..options() })
                .unwrap();
        let prior = fit_ports(&air, &views, &options()).unwrap();
        assert!(worst(&prior) < 5e-4, "{:?}", prior.ports);
        assert!(worst(&prior) < worst(&fixed), "prior {} fixed {}", worst(&prior), worst(&fixed));
        assert!(prior.largest_prior_shift_sigma < 4.0, "{}", prior.largest_prior_shift_sigma);
    }

    /// A tilted port's two angles come back (within 0.1 degree) when the tilt is fitted.
    #[test]
    fn a_tilted_port_is_found_when_the_tilt_is_fitted() {
        let (mut phys, air) = rig();
        let tilt = (0.02, -0.015);
        phys.left.port = Some(phys.left.port.unwrap().tilted(tilt.0, tilt.1));
        let (obs, poses) = observations(&phys, 18, 0.05, 8);
        let opts = PortFitOptions { fit_tilt: true, ..options() };
        let fit = fit_ports(&air, &port_views(&obs, &poses), &opts).unwrap();
        let t = fit.ports[0].tilt_rad.unwrap();
        for (got, want) in t.iter().zip([tilt.0, tilt.1]) {
            assert!((got.value - want).abs() < 0.1f64.to_radians(), "tilt {} vs {want}", got.value);
        }
        let n = fit.physical.left.port.unwrap().normal_vec();
        assert!((n - phys.left.port.unwrap().normal_vec()).norm() < 0.002, "normal {n}");
    }

    /// An under-water calibration in place of the in-air one, too few views and a NaN index
    /// are errors naming what to fix.
    #[test]
    fn wrong_inputs_are_clear_errors() {
        let (phys, mut air) = rig();
        let (obs, poses) = observations(&phys, 3, 0.05, 9);
        let views = port_views(&obs, &poses);
        let e = fit_ports(&air, &views[..2], &options()).unwrap_err().to_string();
        assert!(e.contains("at least 3"), "{e}");
        let nan = PortFitOptions { n_water: f64::NAN, ..options() };
        let e = fit_ports(&air, &views, &nan).unwrap_err().to_string();
        assert!(e.contains("n_water"), "{e}");
        air.depth_m = Some(0.6);
        let e = fit_ports(&air, &views, &options()).unwrap_err().to_string();
        assert!(e.contains("--in-air"), "{e}");
    }
}

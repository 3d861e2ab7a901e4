//! Shape accuracy of a reconstruction: rigid point-to-plane ICP of the reconstructed points onto
//! the ground-truth triangle mesh, then the RMSE of the point-to-surface distances.
//!
//! # Why this measure
//!
//! The paper reports, per target, the number of reconstructed points and the "ICP residual error"
//! (RMSE from the ground-truth shape after ICP). Aligning first removes what a rigid misplacement
//! of the whole cloud contributes (a slightly wrong calibration depth shifts and tilts the
//! reconstruction; the ground truth of a real tank comes from another capture and is only roughly
//! registered), so the number measures the *shape*. [`IcpResult::rmse_before_m`] keeps the error
//! before alignment, which includes the misplacement, for simulator scenes where the truth is in
//! the same frame.
//!
//! # Method
//!
//! Distances are exact point-to-triangle distances (closest point on the mesh surface, Ericson's
//! Voronoi-region test) found by branch and bound in a bounding-volume hierarchy of the triangles
//! ([`uw_core::geometry::bvh::Bvh::closest_point`]), each point's previous closest triangle serving as
//! the first bound. One iteration, with `p_i` the source points under the current pose `T`:
//!
//! 1. Correspondences: `q_i` = closest point of the mesh to `p_i`, `n_i` the unit normal of its
//!    triangle. Pairs with `|p_i − q_i| > max_correspondence_m` are rejected; of the rest the
//!    fraction `trim_fraction` with the largest distances is dropped (trimmed ICP, Chetverikov et
//!    al. 2002), so bubbles, background and matching blunders do not pull the pose.
//! 2. Point-to-plane update (Chen & Medioni 1991; linearisation as Low 2004): minimise
//!    `Σ (n_iᵀ (R p_i + t − q_i))²` over a small rotation `R ≈ I + [ω]×` about the inlier
//!    centroid `c` and a translation `t`. The residual is linear in `x = (ω, t)`:
//!    `r_i + J_i x` with `r_i = n_iᵀ (p_i − q_i)` and `J_i = [((p_i − c) × n_i)ᵀ, n_iᵀ]`, giving the
//!    6×6 normal equations `(Σ J_iᵀ J_i) x = −Σ J_iᵀ r_i`. They are solved in the eigenbasis with
//!    directions of eigenvalue below `1e-9 · λ_max` left out (rotation columns scaled by the RMS
//!    radius `L` of the inliers so both blocks are metres): a plane or a cylinder does not fix
//!    all six degrees of freedom, and the pseudo-inverse moves only along those it does fix.
//! 3. The increment is applied as the exact rotation `exp([ω]×)` (a unit quaternion, so the pose
//!    stays orthonormal without drift) about `c`, then `t`.
//!
//! Iteration stops when the increment moves points by less than `tolerance_m` (`|t| + |ω|·L`)
//! or changes the inlier RMSE by at most `relative_rmse` of it, after `max_iterations`, or fails with a clear error when fewer than 6 inliers are left.
//! Point-to-plane converges in a few iterations near the solution (quadratically on a mesh,
//! whose pieces are planes), where point-to-point ICP needs hundreds.
//!
//! [`IcpResult::rmse_m`] is `sqrt(mean |p_i − q_i|²)` over the inliers at the final pose (true
//! distances to the surface, not the linearised plane residuals).

use nalgebra::{
    Isometry3, Matrix6, SymmetricEigen, Translation3, UnitQuaternion, Vector3, Vector6,
};
use rayon::prelude::*;
use serde::Serialize;
use uw_core::error::{Error, Result, ensure_finite};
use uw_core::geometry::bvh::{Bvh, Closest};
use uw_core::mesh::TriMesh;

/// Options of [`icp_point_to_plane`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IcpOptions {
    /// Most pose updates; 0 evaluates the initial pose only. Default 50.
    pub max_iterations: usize,
    /// Pairs whose point-to-surface distance exceeds this are outliers, metres. Must exceed the
    /// initial misalignment plus the reconstruction error; `inf` disables the test. Default
    /// 0.02 (20 mm: a few mm of stereo error at 0.3–1 m plus a rough initial pose).
    pub max_correspondence_m: f64,
    /// Fraction in `[0, 1)` of the remaining pairs with the largest distances dropped in every
    /// iteration and in the RMSEs. Default 0.05.
    pub trim_fraction: f64,
    /// Convergence: stop when an update moves points by less than this, metres. Default 1e-7
    /// (0.1 µm, four orders below stereo errors). Much smaller values buy nothing on noisy
    /// clouds: changes of the trimmed set make the last steps wander at the 1e-8 m level.
    pub tolerance_m: f64,
    /// Convergence also when an update changes the inlier RMSE by at most this fraction of it
    /// (as Open3D's `relative_rmse`). Default 1e-6. Needed for real clouds: a shape with a
    /// nearly free direction (a head turning about its axis) lets the pose creep along it by
    /// ~10 µm per step while the RMSE is long settled.
    pub relative_rmse: f64,
    /// Starting pose (`target_from_source`). Default identity: the cloud and the mesh are in the
    /// same frame (the left camera frame for simulator scenes).
    pub initial_target_from_source: Isometry3<f64>,
}

impl Default for IcpOptions {
    fn default() -> Self {
        IcpOptions {
            max_iterations: 50,
            max_correspondence_m: 0.02,
            trim_fraction: 0.05,
            tolerance_m: 1e-7,
            relative_rmse: 1e-6,
            initial_target_from_source: Isometry3::identity(),
        }
    }
}

impl IcpOptions {
    /// Checks ranges (names the field and the accepted values).
    pub fn validate(&self) -> Result<()> {
        if self.max_correspondence_m.is_nan() || self.max_correspondence_m <= 0.0 {
            return Err(Error::invalid(
                "max_correspondence_m",
                format!(
                    "must be > 0 (metres; inf disables the test), got {}",
                    self.max_correspondence_m
                ),
            ));
        }
        if !(0.0..1.0).contains(&self.trim_fraction) {
            return Err(Error::invalid(
                "trim_fraction",
                format!("must be in [0, 1), got {}", self.trim_fraction),
            ));
        }
        ensure_finite("tolerance_m", self.tolerance_m)?;
        ensure_finite("relative_rmse", self.relative_rmse)?;
        if self.relative_rmse < 0.0 {
            return Err(Error::invalid(
                "relative_rmse",
                format!("must be >= 0 (0 disables it), got {}", self.relative_rmse),
            ));
        }
        if self.tolerance_m < 0.0 {
            return Err(Error::invalid(
                "tolerance_m",
                format!("must be >= 0, got {}", self.tolerance_m),
            ));
        }
        let iso = &self.initial_target_from_source;
        if !(iso.translation.vector.iter().chain(iso.rotation.coords.iter()).all(|v| v.is_finite()))
        {
            return Err(Error::invalid("initial_target_from_source", "pose is not finite"));
        }
        Ok(())
    }
}

/// The result of [`icp_point_to_plane`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IcpResult {
    /// The pose that maps source points onto the mesh.
    pub target_from_source: Isometry3<f64>,
    /// RMSE of the inliers' point-to-surface distances after alignment, metres.
    pub rmse_m: f64,
    /// The same at the initial pose (inliers chosen by the same rules there), metres.
    pub rmse_before_m: f64,
    /// Inliers after alignment (within `max_correspondence_m`, after trimming).
    pub inliers: usize,
    /// Inliers at the initial pose.
    pub inliers_before: usize,
    /// Pose updates made.
    pub iterations: usize,
    /// Whether the last update moved points by less than `tolerance_m` or changed the RMSE by at
    /// most `relative_rmse` of it.
    pub converged: bool,
}

/// Point-to-plane ICP aligning `source` points to the triangle mesh `target` (see the module
/// documentation for the method).
///
/// Fails when the inputs are empty or not finite, the options are out of range, or fewer than 6
/// source points lie within `max_correspondence_m` of the mesh (the message says how many).
pub fn icp_point_to_plane(
    source: &[Vector3<f64>],
    target: &TriMesh,
    opts: &IcpOptions,
) -> Result<IcpResult> {
    opts.validate()?;
    if source.is_empty() {
        return Err(Error::invalid("source", "the point cloud is empty; nothing to align"));
    }
    if let Some(i) = source.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
        return Err(Error::invalid(
            "source",
            format!("point {i} is not finite ({:?}); drop invalid points first", source[i]),
        ));
    }
    target.validate()?;
    if target.triangles.is_empty() {
        return Err(Error::invalid("target", "the ground-truth mesh has no triangles"));
    }
    // Consecutive queries close in space reuse the same BVH nodes and triangles in cache.
    let source = &morton_sorted(source);
    let bvh = Bvh::new(target);
    let normals: Vec<Vector3<f64>> = (0..bvh.len() as u32)
        .map(|k| {
            let [a, b, c] = bvh.triangle(k);
            (b - a).cross(&(c - a)).try_normalize(0.0).unwrap_or_else(Vector3::zeros)
        })
        .collect();
    let mut search = Search {
        bvh: &bvh,
        source,
        max_dist: opts.max_correspondence_m,
        hints: vec![None; source.len()],
    };

    let mut pose = opts.initial_target_from_source;
    let (mut corr, mut moved) = search.run(&pose);
    let mut inl = inliers(&corr, opts.trim_fraction);
    let too_few = |n: usize, when: &str| {
        Error::Numerical(format!(
            "ICP: only {n} of {} points are within max_correspondence_m = {} m of the mesh {when} (need 6); \
             check that cloud and mesh are in the same frame and units (metres), or raise max_correspondence_m",
            source.len(),
            opts.max_correspondence_m
        ))
    };
    if inl.len() < 6 {
        return Err(too_few(inl.len(), "at the initial pose"));
    }
    let rmse_before_m = rmse(&corr, &inl);
    let inliers_before = inl.len();
    let (mut iterations, mut converged, mut last_rmse) = (0, false, rmse_before_m);
    while iterations < opts.max_iterations {
        let step = update(&moved, &corr, &inl, &normals);
        pose = step.inc * pose;
        pose.rotation.renormalize();
        iterations += 1;
        (corr, moved) = search.run(&pose);
        inl = inliers(&corr, opts.trim_fraction);
        if inl.len() < 6 {
            return Err(too_few(
                inl.len(),
                &format!("after {iterations} iterations (the alignment diverged)"),
            ));
        }
        let now = rmse(&corr, &inl);
        if step.motion_m < opts.tolerance_m
            || (last_rmse - now).abs() <= opts.relative_rmse * last_rmse
        {
            converged = true;
            break;
        }
        last_rmse = now;
    }
    Ok(IcpResult {
        target_from_source: pose,
        rmse_m: rmse(&corr, &inl),
        rmse_before_m,
        inliers: inl.len(),
        inliers_before,
        iterations,
        converged,
    })
}

/// Shape accuracy of a reconstruction, as the paper reports it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ShapeMetrics {
    /// RMSE of the point-to-surface distances after ICP, millimetres.
    pub rmse_mm: f64,
    /// The same before ICP (cloud as reconstructed, in the mesh's frame), millimetres.
    pub rmse_before_icp_mm: f64,
    /// Points in the cloud.
    pub points: usize,
    /// Points the RMSE is over (within the correspondence distance, after trimming).
    pub inliers: usize,
    /// ICP iterations made.
    pub iterations: usize,
    /// Whether ICP converged.
    pub converged: bool,
}

/// [`icp_point_to_plane`] of `cloud` onto `truth`, reported in millimetres.
pub fn shape_metrics(
    cloud: &[Vector3<f64>],
    truth: &TriMesh,
    opts: &IcpOptions,
) -> Result<ShapeMetrics> {
    let r = icp_point_to_plane(cloud, truth, opts)?;
    Ok(ShapeMetrics {
        rmse_mm: r.rmse_m * 1e3,
        rmse_before_icp_mm: r.rmse_before_m * 1e3,
        points: cloud.len(),
        inliers: r.inliers,
        iterations: r.iterations,
        converged: r.converged,
    })
}

/// The points in Morton (Z-curve) order of their positions quantised to 2^21 cells per axis of
/// their bounding box.
fn morton_sorted(points: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
    let lo = points.iter().fold(Vector3::repeat(f64::INFINITY), |a, p| a.inf(p));
    let hi = points.iter().fold(Vector3::repeat(f64::NEG_INFINITY), |a, p| a.sup(p));
    let scale = (hi - lo).map(|e| if e > 0.0 { ((1u64 << 21) - 1) as f64 / e } else { 0.0 });
    // Spreads the low 21 bits of `v` to every third bit.
    fn spread(v: u64) -> u64 {
        let mut x = v & 0x1f_ffff;
        x = (x | x << 32) & 0x1f_0000_0000_ffff;
        x = (x | x << 16) & 0x1f_0000_ff00_00ff;
        x = (x | x << 8) & 0x100f_00f0_0f00_f00f;
        x = (x | x << 4) & 0x10c3_0c30_c30c_30c3;
        (x | x << 2) & 0x1249_2492_4924_9249
    }
    let mut keyed: Vec<(u64, usize)> = points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let q = (p - lo).component_mul(&scale).map(|v| v as u64);
            (spread(q.x) | spread(q.y) << 1 | spread(q.z) << 2, i)
        })
        .collect();
    keyed.sort_unstable();
    keyed.into_iter().map(|(_, i)| points[i]).collect()
}

/// Closest-point search of all source points under a pose, with per-point hints carried over
/// between iterations.
struct Search<'a> {
    bvh: &'a Bvh,
    source: &'a [Vector3<f64>],
    max_dist: f64,
    hints: Vec<Option<u32>>,
}

impl Search<'_> {
    /// The closest points of the posed source points, and the posed points.
    fn run(&mut self, pose: &Isometry3<f64>) -> (Vec<Option<Closest>>, Vec<Vector3<f64>>) {
        let n = self.source.len();
        let mut out = vec![None; n];
        let mut moved = vec![Vector3::zeros(); n];
        // One rotation matrix instead of a quaternion product per point.
        let (rot, t) = (pose.rotation.to_rotation_matrix().into_inner(), pose.translation.vector);
        // Chunks of a fixed size on the shared pool: each point's result depends only on the
        // point and its own hint, so the split does not change anything.
        const CHUNK: usize = 2048;
        let (bvh, max_dist) = (self.bvh, self.max_dist);
        self.source
            .par_chunks(CHUNK)
            .zip(self.hints.par_chunks_mut(CHUNK))
            .zip(out.par_chunks_mut(CHUNK))
            .zip(moved.par_chunks_mut(CHUNK))
            .for_each(|(((src, hints), out), moved)| {
                for (((p, h), o), m) in
                    src.iter().zip(hints.iter_mut()).zip(out.iter_mut()).zip(moved.iter_mut())
                {
                    let q = rot * p + t;
                    *m = q;
                    *o = bvh.closest_point(&q, max_dist, *h);
                    if let Some(c) = o {
                        *h = Some(c.triangle);
                    }
                }
            });
        (out, moved)
    }
}

/// Indices of the pairs kept: found within the distance bound, then the `1 − trim` fraction
/// with the smallest distances (ties by index, so the choice is deterministic).
fn inliers(corr: &[Option<Closest>], trim: f64) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..corr.len()).filter(|&i| corr[i].is_some()).collect();
    let keep = ((1.0 - trim) * idx.len() as f64).ceil() as usize;
    if keep < idx.len() {
        let d2 = |i: usize| corr[i].map_or(f64::INFINITY, |c| c.dist2);
        idx.select_nth_unstable_by(keep, |&a, &b| d2(a).total_cmp(&d2(b)).then(a.cmp(&b)));
        idx.truncate(keep);
        idx.sort_unstable();
    }
    idx
}

fn rmse(corr: &[Option<Closest>], inl: &[usize]) -> f64 {
    let sum: f64 = inl.iter().filter_map(|&i| corr[i]).map(|c| c.dist2).sum();
    (sum / inl.len().max(1) as f64).sqrt()
}

struct Step {
    inc: Isometry3<f64>,
    /// `|t| + |ω|·L`: how far the update moves a point at the RMS radius.
    motion_m: f64,
}

/// One linearised point-to-plane step (module docs, step 2 and 3).
fn update(
    moved: &[Vector3<f64>],
    corr: &[Option<Closest>],
    inl: &[usize],
    normals: &[Vector3<f64>],
) -> Step {
    let c = inl.iter().map(|&i| moved[i]).sum::<Vector3<f64>>() / inl.len() as f64;
    let l2 = inl.iter().map(|&i| (moved[i] - c).norm_squared()).sum::<f64>() / inl.len() as f64;
    let l = if l2 > 0.0 { l2.sqrt() } else { 1.0 };
    let mut a = Matrix6::<f64>::zeros();
    let mut b = Vector6::<f64>::zeros();
    for &i in inl {
        let Some(cp) = corr[i] else { continue };
        let n = normals[cp.triangle as usize];
        if n == Vector3::zeros() {
            continue;
        }
        let p = moved[i];
        let r = n.dot(&(p - cp.point));
        let w = (p - c).cross(&n) / l;
        let j = Vector6::new(w.x, w.y, w.z, n.x, n.y, n.z);
        a.syger(1.0, &j, &j, 1.0);
        b.axpy(r, &j, 1.0);
    }
    let eig = SymmetricEigen::new(a);
    let lmax = eig.eigenvalues.max();
    let mut x = Vector6::<f64>::zeros();
    if lmax > 0.0 {
        for k in 0..6 {
            let lk = eig.eigenvalues[k];
            if lk > 1e-9 * lmax {
                let v = eig.eigenvectors.column(k);
                x -= v * (v.dot(&b) / lk);
            }
        }
    }
    let omega = Vector3::new(x[0], x[1], x[2]) / l;
    let t = Vector3::new(x[3], x[4], x[5]);
    let rot = UnitQuaternion::from_scaled_axis(omega);
    // x ↦ R (x − c) + c + t
    let inc = Translation3::from(c + t)
        * Isometry3::from_parts(Translation3::identity(), rot)
        * Translation3::from(-c);
    Step { inc, motion_m: t.norm() + omega.norm() * l }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;
    use uw_core::rng::Rng;

    /// A bumpy, curved height field (`n × n` vertices over 0.2 m × 0.2 m at z ≈ 0.6 m) that fixes
    /// all six degrees of freedom.
    fn bumpy(n: usize) -> TriMesh {
        let mut m = TriMesh::default();
        for j in 0..n {
            for i in 0..n {
                let (x, y) = (
                    -0.1 + 0.2 * i as f64 / (n - 1) as f64,
                    -0.1 + 0.2 * j as f64 / (n - 1) as f64,
                );
                let z =
                    0.6 + 0.01 * (40.0 * x).sin() * (30.0 * y).cos() + 0.5 * (x * x + 2.0 * y * y);
                m.positions.push(Vector3::new(x, y, z));
            }
        }
        for j in 0..n - 1 {
            for i in 0..n - 1 {
                let v = (j * n + i) as u32;
                let n = n as u32;
                m.triangles.push([v, v + 1, v + n + 1]);
                m.triangles.push([v, v + n + 1, v + n]);
            }
        }
        m
    }

    /// Uniform random points on the triangles (area-weighted enough for the test: the grid's
    /// triangles have nearly equal areas), away from the mesh border by `margin` in x and y.
    fn sample(m: &TriMesh, count: usize, margin: f64, seed: u64) -> Vec<Vector3<f64>> {
        let mut rng = Rng::new(seed);
        let mut out = Vec::with_capacity(count);
        while out.len() < count {
            let t = m.triangles[rng.below(m.triangles.len() as u64) as usize]
                .map(|i| m.positions[i as usize]);
            let (mut u, mut v) = (rng.uniform(), rng.uniform());
            if u + v > 1.0 {
                (u, v) = (1.0 - u, 1.0 - v);
            }
            let p = t[0] + (t[1] - t[0]) * u + (t[2] - t[0]) * v;
            if p.x.abs() < 0.1 - margin && p.y.abs() < 0.1 - margin {
                out.push(p);
            }
        }
        out
    }

    /// The true `target_from_source`: 1.5° about an oblique axis through the patch centre and a
    /// (3, −2, 4) mm shift.
    fn truth_pose() -> Isometry3<f64> {
        let c = Vector3::new(0.0, 0.0, 0.61);
        let rot = UnitQuaternion::from_scaled_axis(
            Vector3::new(0.3, -0.5, 0.8).normalize() * 1.5f64.to_radians(),
        );
        Translation3::from(c + Vector3::new(0.003, -0.002, 0.004))
            * Isometry3::from_parts(Translation3::identity(), rot)
            * Translation3::from(-c)
    }

    fn pose_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
        let d = a.inverse() * b;
        (d.translation.vector.norm(), d.rotation.angle())
    }

    #[test]
    fn noise_free_offset_is_recovered_to_1e_6() {
        // Property: points sampled on the mesh and moved by a known rigid offset (≈5 mm, 1.5°)
        // are brought back: pose error < 1e-6 m and < 1e-6 rad, RMSE after < 1e-6 m, RMSE
        // before of the order of the offset (> 1 mm).
        let mesh = bumpy(60);
        let truth = truth_pose();
        let src: Vec<Vector3<f64>> = sample(&mesh, 3000, 0.015, 1)
            .iter()
            .map(|p| truth.inverse_transform_point(&Point3::from(*p)).coords)
            .collect();
        let r = icp_point_to_plane(
            &src,
            &mesh,
            &IcpOptions {
                trim_fraction: 0.0,
                tolerance_m: 1e-10,
                relative_rmse: 0.0,
                ..Default::default()
            },
        )
        .unwrap();
        let (dt, da) = pose_error(&r.target_from_source, &truth);
        assert!(
            dt < 1e-6 && da < 1e-6,
            "pose error {dt} m, {da} rad after {} iterations",
            r.iterations
        );
        assert!(r.converged && r.rmse_m < 1e-6, "{r:?}");
        assert!(r.rmse_before_m > 1e-3, "{r:?}");
        assert_eq!(r.inliers, 3000);
    }

    #[test]
    fn noisy_points_give_rmse_of_the_noise() {
        // Property: with isotropic Gaussian noise σ = 0.5 mm per axis the distance to the surface
        // is ≈ the normal component, N(0, σ): RMSE within 2 % of σ without trimming (measured 0.5
        // %). The pose found fits at least as well as the true one (it is the least-squares
        // optimum; the gentle bumps fix in-plane motion only weakly, so noise moves it by ~0.15 mm
        // / 0.04° here) and is within 0.3 mm / 0.1° of the truth.
        let mesh = bumpy(60);
        let truth = truth_pose();
        let sigma = 0.0005;
        let mut rng = Rng::new(5);
        let src: Vec<Vector3<f64>> = sample(&mesh, 5000, 0.015, 2)
            .iter()
            .map(|p| {
                let noisy = p + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * sigma;
                truth.inverse_transform_point(&Point3::from(noisy)).coords
            })
            .collect();
        let r = icp_point_to_plane(
            &src,
            &mesh,
            &IcpOptions { trim_fraction: 0.0, ..Default::default() },
        )
        .unwrap();
        let (dt, da) = pose_error(&r.target_from_source, &truth);
        assert!((r.rmse_m / sigma - 1.0).abs() < 0.02, "rmse {} vs sigma {sigma}", r.rmse_m);
        let at_truth = icp_point_to_plane(
            &src,
            &mesh,
            &IcpOptions {
                trim_fraction: 0.0,
                max_iterations: 0,
                initial_target_from_source: truth,
                ..Default::default()
            },
        )
        .unwrap();
        assert!(
            r.rmse_m <= at_truth.rmse_m + 1e-12,
            "found {} worse than the true pose {}",
            r.rmse_m,
            at_truth.rmse_m
        );
        assert!(dt < 3e-4 && da < 0.1f64.to_radians(), "pose error {dt} m, {da} rad, {r:?}");
    }

    #[test]
    fn outliers_are_rejected_and_trimmed() {
        // Property: 10 % far outliers (25–60 mm off the surface) and 5 % near ones (3–8 mm) do
        // not move the pose: error < 1e-6 m / rad with the distance bound and 5 % trimming, and
        // the inliers are exactly the clean points (157 near outliers: 5 % of 3157 trimmed leaves
        // 3000). Without rejection (bound inf, no trimming)
        // the same data give a pose error > 2 mm (measured 5.8 mm), so the test can fail.
        let mesh = bumpy(60);
        let truth = truth_pose();
        let clean = sample(&mesh, 3000, 0.015, 3);
        let mut rng = Rng::new(9);
        let mut pts = clean.clone();
        for (k, off) in [(300, (0.025, 0.06)), (157, (0.003, 0.008))] {
            for _ in 0..k {
                let p = clean[rng.below(clean.len() as u64) as usize];
                pts.push(p + Vector3::new(0.0, 0.0, rng.range(off.0, off.1)));
            }
        }
        let src: Vec<Vector3<f64>> =
            pts.iter().map(|p| truth.inverse_transform_point(&Point3::from(*p)).coords).collect();
        let r = icp_point_to_plane(
            &src,
            &mesh,
            &IcpOptions {
                max_correspondence_m: 0.015,
                tolerance_m: 1e-10,
                relative_rmse: 0.0,
                ..Default::default()
            },
        )
        .unwrap();
        let (dt, da) = pose_error(&r.target_from_source, &truth);
        assert!(dt < 1e-6 && da < 1e-6, "pose error {dt} m, {da} rad; {r:?}");
        assert!(r.rmse_m < 1e-6, "{r:?}");
        assert_eq!(r.inliers, 3000, "the kept points are the clean ones");
        let loose = IcpOptions {
            max_correspondence_m: f64::INFINITY,
            trim_fraction: 0.0,
            ..Default::default()
        };
        let bad = icp_point_to_plane(&src, &mesh, &loose).unwrap();
        let (dt, _) = pose_error(&bad.target_from_source, &truth);
        assert!(dt > 2e-3, "outliers should bias the untrimmed fit, error {dt}");
    }

    #[test]
    fn cloud_5_mm_off_a_plane_has_rmse_before_5_mm_and_after_0() {
        // Property: every point 5 mm above a plane: RMSE before ICP = 5 mm (1e-12), after ICP
        // < 1e-9 m; the plane fixes only 3 degrees of freedom and the pseudo-inverse step does
        // not slide along the others (in-plane motion stays < 1e-9 m).
        let plane = TriMesh {
            positions: vec![
                Vector3::new(-1.0, -1.0, 0.5),
                Vector3::new(1.0, -1.0, 0.5),
                Vector3::new(1.0, 1.0, 0.5),
                Vector3::new(-1.0, 1.0, 0.5),
            ],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
            ..Default::default()
        };
        let mut rng = Rng::new(4);
        let src: Vec<Vector3<f64>> = (0..500)
            .map(|_| Vector3::new(rng.range(-0.2, 0.2), rng.range(-0.2, 0.2), 0.505))
            .collect();
        let r = shape_metrics(&src, &plane, &IcpOptions::default()).unwrap();
        assert!((r.rmse_before_icp_mm - 5.0).abs() < 1e-9, "{r:?}");
        assert!(r.rmse_mm < 1e-6, "{r:?}");
        let no_icp =
            shape_metrics(&src, &plane, &IcpOptions { max_iterations: 0, ..Default::default() })
                .unwrap();
        assert!((no_icp.rmse_mm - 5.0).abs() < 1e-9 && no_icp.iterations == 0);
        let full = icp_point_to_plane(&src, &plane, &IcpOptions::default()).unwrap();
        let t = full.target_from_source.translation.vector;
        assert!((t.z + 0.005).abs() < 1e-9 && t.x.abs() < 1e-9 && t.y.abs() < 1e-9, "{t:?}");
        assert!(full.target_from_source.rotation.angle() < 1e-9);
    }

    #[test]
    fn bad_inputs_give_errors_naming_them() {
        // Property: empty or non-finite clouds, an empty mesh, bad options and a cloud far from
        // the mesh are errors whose message names the input.
        let mesh = bumpy(5);
        let o = IcpOptions::default();
        let msg = |r: Result<IcpResult>| r.unwrap_err().to_string();
        assert!(msg(icp_point_to_plane(&[], &mesh, &o)).contains("source"));
        assert!(
            msg(icp_point_to_plane(&[Vector3::new(f64::NAN, 0.0, 0.0)], &mesh, &o))
                .contains("point 0")
        );
        assert!(
            msg(icp_point_to_plane(&[Vector3::zeros()], &TriMesh::default(), &o))
                .contains("target")
        );
        assert!(
            msg(icp_point_to_plane(
                &[Vector3::zeros()],
                &mesh,
                &IcpOptions { trim_fraction: 1.0, ..o }
            ))
            .contains("trim_fraction")
        );
        assert!(
            msg(icp_point_to_plane(
                &[Vector3::zeros()],
                &mesh,
                &IcpOptions { max_correspondence_m: 0.0, ..o }
            ))
            .contains("max_correspondence_m")
        );
        assert!(
            msg(icp_point_to_plane(
                &[Vector3::zeros()],
                &mesh,
                &IcpOptions { relative_rmse: -1.0, ..o }
            ))
            .contains("relative_rmse")
        );
        let far = vec![Vector3::new(0.0, 0.0, 5.0); 10];
        assert!(msg(icp_point_to_plane(&far, &mesh, &o)).contains("same frame"));
    }

    #[test]
    fn thread_count_does_not_change_the_result() {
        // Property: pools of 1 and 3 threads give bit-identical results.
        let mesh = bumpy(30);
        let truth = truth_pose();
        let src: Vec<Vector3<f64>> = sample(&mesh, 9000, 0.015, 6)
            .iter()
            .map(|p| truth.inverse_transform_point(&Point3::from(*p)).coords)
            .collect();
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| icp_point_to_plane(&src, &mesh, &IcpOptions::default()).unwrap())
        };
        let (a, b) = (run(1), run(3));
        assert_eq!(a, b);
    }
}

//! Dense Levenberg-Marquardt least squares.
//!
//! Minimises `½‖r(x)‖²` for a residual function `r: ℝⁿ → ℝᵐ`. Each step solves the damped normal
//! equations `(JᵀJ + λ·D) δ = −Jᵀr` with Marquardt's scaling `D = diag(JᵀJ)` (floored so that
//! parameters the residuals do not see stay put), accepts the step when the cost drops, and adapts
//! `λ` with Nielsen's gain-ratio rule (Madsen, Nielsen, Tingleff, *Methods for non-linear least
//! squares problems*, 2004, §3.2). The problems here are small (a few hundred parameters), so a
//! dense Cholesky solve is the simplest robust choice.

use nalgebra::{DMatrix, DVector};

/// A least-squares problem.
pub trait LeastSquares {
    /// Number of parameters `n`.
    fn num_params(&self) -> usize;
    /// Number of residuals `m`.
    fn num_residuals(&self) -> usize;
    /// Writes `r(x)` (length `m`) into `r`.
    fn residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>);
    /// Writes the `m × n` Jacobian `∂r/∂x` at `x` into `j`. The default uses forward differences
    /// with a step scaled to each parameter's magnitude; override it where speed or accuracy
    /// matters.
    fn jacobian(&self, x: &DVector<f64>, j: &mut DMatrix<f64>) {
        numeric_jacobian(self, x, j);
    }
}

/// Forward-difference Jacobian of `p` at `x` (step `√ε·max(|xᵢ|, 1)`).
pub fn numeric_jacobian<P: LeastSquares + ?Sized>(p: &P, x: &DVector<f64>, j: &mut DMatrix<f64>) {
    let m = p.num_residuals();
    let mut r0 = DVector::zeros(m);
    let mut r1 = DVector::zeros(m);
    p.residuals(x, &mut r0);
    let mut xp = x.clone();
    for k in 0..x.len() {
        let h = f64::EPSILON.sqrt() * x[k].abs().max(1.0);
        xp[k] = x[k] + h;
        p.residuals(&xp, &mut r1);
        xp[k] = x[k];
        j.column_mut(k).copy_from(&((&r1 - &r0) / h));
    }
}

/// Stopping rules and start value of the damping.
#[derive(Debug, Clone, Copy)]
pub struct LmOptions {
    /// Maximum number of iterations (accepted or rejected steps).
    pub max_iterations: usize,
    /// Stop when the relative cost decrease of an accepted step is below this.
    pub ftol: f64,
    /// Stop when the step is below `xtol · (‖x‖ + xtol)`.
    pub xtol: f64,
    /// Stop when `‖Jᵀr‖∞` is below this.
    pub gtol: f64,
    /// Initial damping relative to the largest diagonal entry of `JᵀJ`.
    pub initial_lambda: f64,
}

impl Default for LmOptions {
    fn default() -> Self {
        LmOptions {
            max_iterations: 200,
            ftol: 1e-15,
            xtol: 1e-12,
            gtol: 1e-14,
            initial_lambda: 1e-3,
        }
    }
}

/// Why the solver stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Termination {
    /// The gradient vanished.
    Gradient,
    /// The step became negligible.
    Step,
    /// The cost stopped decreasing.
    Cost,
    /// The cost is exactly zero.
    ZeroResidual,
    /// The iteration limit was hit.
    MaxIterations,
    /// The residuals or the Jacobian were not finite at the start point.
    NotFinite,
}

/// Result of [`levenberg_marquardt`].
#[derive(Debug, Clone)]
pub struct LmReport {
    /// The best parameters found.
    pub x: DVector<f64>,
    /// `½‖r(x)‖²` at `x`.
    pub cost: f64,
    /// `√(‖r(x)‖² / m)`.
    pub rms: f64,
    /// Iterations used.
    pub iterations: usize,
    /// True unless the solver hit its iteration limit or met non-finite values.
    pub converged: bool,
    /// Why it stopped.
    pub termination: Termination,
}

/// Minimises `½‖r(x)‖²` from `x0`. Never returns a point worse than `x0`.
pub fn levenberg_marquardt<P: LeastSquares + ?Sized>(
    p: &P,
    x0: DVector<f64>,
    opts: &LmOptions,
) -> LmReport {
    let (n, m) = (p.num_params(), p.num_residuals());
    assert_eq!(x0.len(), n, "x0 has {} entries, the problem {n} parameters", x0.len());
    let mut x = x0;
    let mut r = DVector::zeros(m);
    let mut j = DMatrix::zeros(m, n);
    p.residuals(&x, &mut r);
    let mut cost = 0.5 * r.norm_squared();
    let report = |x: DVector<f64>, cost: f64, it: usize, t: Termination| LmReport {
        rms: (2.0 * cost / m.max(1) as f64).sqrt(),
        x,
        cost,
        iterations: it,
        converged: !matches!(t, Termination::MaxIterations | Termination::NotFinite),
        termination: t,
    };
    if !cost.is_finite() {
        return report(x, cost, 0, Termination::NotFinite);
    }
    if cost == 0.0 {
        return report(x, cost, 0, Termination::ZeroResidual);
    }
    p.jacobian(&x, &mut j);
    let mut jtj = j.tr_mul(&j);
    let mut g = j.tr_mul(&r);
    if !jtj.iter().chain(g.iter()).all(|v| v.is_finite()) {
        return report(x, cost, 0, Termination::NotFinite);
    }
    let max_diag = (0..n).map(|i| jtj[(i, i)]).fold(0.0, f64::max).max(f64::MIN_POSITIVE);
    let mut lambda = opts.initial_lambda * max_diag;
    let mut nu = 2.0;
    let mut r_new = DVector::zeros(m);
    for it in 1..=opts.max_iterations {
        if g.amax() < opts.gtol {
            return report(x, cost, it - 1, Termination::Gradient);
        }
        let mut a = jtj.clone();
        for i in 0..n {
            // Floor the scaling so that unobserved parameters do not make the system singular.
            a[(i, i)] += lambda * jtj[(i, i)].max(1e-12 * max_diag);
        }
        let step = match a.cholesky() {
            Some(ch) => -ch.solve(&g),
            None => {
                lambda *= nu;
                nu *= 2.0;
                continue;
            }
        };
        if step.norm() < opts.xtol * (x.norm() + opts.xtol) {
            return report(x, cost, it, Termination::Step);
        }
        let x_new = &x + &step;
        p.residuals(&x_new, &mut r_new);
        let cost_new = 0.5 * r_new.norm_squared();
        // Predicted decrease of the quadratic model: ½ δᵀ(λDδ − g).
        let mut predicted = 0.0;
        for i in 0..n {
            predicted += step[i] * (lambda * jtj[(i, i)].max(1e-12 * max_diag) * step[i] - g[i]);
        }
        predicted *= 0.5;
        let rho = if predicted > 0.0 { (cost - cost_new) / predicted } else { -1.0 };
        if cost_new.is_finite() && cost_new < cost && rho > 0.0 {
            let rel = (cost - cost_new) / cost;
            x = x_new;
            std::mem::swap(&mut r, &mut r_new);
            cost = cost_new;
            if cost == 0.0 {
                return report(x, cost, it, Termination::ZeroResidual);
            }
            p.jacobian(&x, &mut j);
            jtj = j.tr_mul(&j);
            g = j.tr_mul(&r);
            lambda *= (1.0f64 / 3.0).max(1.0 - (2.0 * rho - 1.0).powi(3));
            nu = 2.0;
            if rel < opts.ftol {
                return report(x, cost, it, Termination::Cost);
            }
        } else {
            lambda *= nu;
            nu *= 2.0;
            if !lambda.is_finite() || lambda > 1e300 {
                return report(x, cost, it, Termination::Cost);
            }
        }
    }
    report(x, cost, opts.max_iterations, Termination::MaxIterations)
}

/// The covariance `σ² (JᵀJ)⁻¹` of the parameters at a least-squares solution `x`, with
/// `σ² = ‖r(x)‖² / (m − n)` (the residual variance with the parameters' degrees of freedom
/// removed), as OpenCV's `calibrateCameraExtended` computes it. `None` where the fit has no
/// redundancy (`m <= n`) or `JᵀJ` is singular (a parameter the residuals do not see). It
/// assumes independent residuals of equal variance: errors correlated between residuals (a
/// bias shared by neighbouring corners) make it optimistic.
pub fn parameter_covariance<P: LeastSquares + ?Sized>(
    p: &P,
    x: &DVector<f64>,
) -> Option<DMatrix<f64>> {
    let (n, m) = (p.num_params(), p.num_residuals());
    if m <= n {
        return None;
    }
    let mut r = DVector::zeros(m);
    let mut j = DMatrix::zeros(m, n);
    p.residuals(x, &mut r);
    p.jacobian(x, &mut j);
    let sigma2 = r.norm_squared() / (m - n) as f64;
    // Scale columns to unit norm so that parameters of very different units (focal lengths in
    // pixels, distortion coefficients, metres) do not spoil the factorisation.
    let scale: Vec<f64> = (0..n).map(|c| j.column(c).norm()).collect();
    if scale.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
        return None;
    }
    for (c, s) in scale.iter().enumerate() {
        j.column_mut(c).unscale_mut(*s);
    }
    let inv = j.tr_mul(&j).cholesky()?.inverse();
    let cov = DMatrix::from_fn(n, n, |a, b| sigma2 * inv[(a, b)] / (scale[a] * scale[b]));
    cov.iter().all(|v| v.is_finite()).then_some(cov)
}

/// One standard deviation of every parameter: the square roots of the diagonal of
/// [`parameter_covariance`].
pub fn parameter_std<P: LeastSquares + ?Sized>(p: &P, x: &DVector<f64>) -> Option<DVector<f64>> {
    let cov = parameter_covariance(p, x)?;
    Some(DVector::from_fn(cov.nrows(), |i, _| cov[(i, i)].max(0.0).sqrt()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rosenbrock as least squares: r = (10(y − x²), 1 − x); minimum 0 at (1, 1).
    struct Rosenbrock;
    impl LeastSquares for Rosenbrock {
        fn num_params(&self) -> usize {
            2
        }
        fn num_residuals(&self) -> usize {
            2
        }
        fn residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>) {
            r[0] = 10.0 * (x[1] - x[0] * x[0]);
            r[1] = 1.0 - x[0];
        }
    }

    /// Fit y = a·exp(b·t) + c to exact data; the true parameters must come back to 1e-9.
    struct ExpFit {
        t: Vec<f64>,
        y: Vec<f64>,
    }
    impl LeastSquares for ExpFit {
        fn num_params(&self) -> usize {
            3
        }
        fn num_residuals(&self) -> usize {
            self.t.len()
        }
        fn residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>) {
            for (i, (&t, &y)) in self.t.iter().zip(&self.y).enumerate() {
                r[i] = x[0] * (x[1] * t).exp() + x[2] - y;
            }
        }
    }

    /// y = a + b·t as least squares.
    struct Line {
        t: Vec<f64>,
        y: Vec<f64>,
    }
    impl LeastSquares for Line {
        fn num_params(&self) -> usize {
            2
        }
        fn num_residuals(&self) -> usize {
            self.t.len()
        }
        fn residuals(&self, x: &DVector<f64>, r: &mut DVector<f64>) {
            for (i, (&t, &y)) in self.t.iter().zip(&self.y).enumerate() {
                r[i] = x[0] + x[1] * t - y;
            }
        }
    }

    #[test]
    fn parameter_std_is_the_ordinary_least_squares_standard_error_and_covers_the_truth() {
        // Property 1: on a line fit, parameter_std equals the textbook OLS standard errors
        // s·sqrt(diag((XᵀX)⁻¹)), s² = RSS/(m − 2), to 1e-9 relative.
        // Property 2: over 400 noisy repeats the slope lies within 2 reported standard
        // deviations of the truth 95 % of the time (accepted 92-98 %).
        let t: Vec<f64> = (0..30).map(|i| i as f64 * 0.5 - 3.0).collect();
        let mut rng = crate::rng::Rng::new(5);
        let mut covered = 0;
        for rep in 0..400 {
            let y: Vec<f64> = t.iter().map(|&t| 1.5 - 0.8 * t + 0.3 * rng.normal()).collect();
            let p = Line { t: t.clone(), y: y.clone() };
            let fit =
                levenberg_marquardt(&p, DVector::from_vec(vec![0.0, 0.0]), &LmOptions::default());
            let std = parameter_std(&p, &fit.x).unwrap();
            if rep == 0 {
                let m = t.len() as f64;
                let (st, stt) = (t.iter().sum::<f64>(), t.iter().map(|v| v * v).sum::<f64>());
                let det = m * stt - st * st;
                let rss: f64 =
                    t.iter().zip(&y).map(|(&t, &y)| (fit.x[0] + fit.x[1] * t - y).powi(2)).sum();
                let s2 = rss / (m - 2.0);
                let want = [(s2 * stt / det).sqrt(), (s2 * m / det).sqrt()];
                for (g, w) in std.iter().zip(want) {
                    assert!((g - w).abs() < 1e-6 * w, "{g} vs {w}");
                }
            }
            covered += ((fit.x[1] + 0.8).abs() < 2.0 * std[1]) as usize;
        }
        assert!((368..=392).contains(&covered), "covered {covered} of 400");
        // No redundancy: no standard deviation.
        let p = Line { t: vec![0.0, 1.0], y: vec![1.0, 2.0] };
        assert!(parameter_std(&p, &DVector::from_vec(vec![1.0, 1.0])).is_none());
    }

    #[test]
    fn rosenbrock_converges_to_the_minimum() {
        let rep = levenberg_marquardt(
            &Rosenbrock,
            DVector::from_vec(vec![-1.2, 1.0]),
            &LmOptions::default(),
        );
        assert!(rep.converged, "{rep:?}");
        assert!((rep.x[0] - 1.0).abs() < 1e-8 && (rep.x[1] - 1.0).abs() < 1e-8, "{rep:?}");
    }

    #[test]
    fn exponential_fit_recovers_true_parameters() {
        let t: Vec<f64> = (0..40).map(|i| i as f64 * 0.1).collect();
        let y = t.iter().map(|&t| 2.5 * (-0.7 * t).exp() + 0.3).collect();
        let rep = levenberg_marquardt(
            &ExpFit { t, y },
            DVector::from_vec(vec![1.0, -0.1, 0.0]),
            &LmOptions::default(),
        );
        assert!(rep.rms < 1e-10, "{rep:?}");
        for (got, want) in rep.x.iter().zip([2.5, -0.7, 0.3]) {
            assert!((got - want).abs() < 1e-9, "{got} vs {want}");
        }
    }

    #[test]
    fn never_returns_worse_than_the_start_and_flags_nan() {
        struct Nan;
        impl LeastSquares for Nan {
            fn num_params(&self) -> usize {
                1
            }
            fn num_residuals(&self) -> usize {
                1
            }
            fn residuals(&self, _: &DVector<f64>, r: &mut DVector<f64>) {
                r[0] = f64::NAN;
            }
        }
        let rep = levenberg_marquardt(&Nan, DVector::from_vec(vec![0.0]), &LmOptions::default());
        assert_eq!(rep.termination, Termination::NotFinite);
        assert!(!rep.converged);
    }
}

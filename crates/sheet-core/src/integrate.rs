//! Time integrators. They see only a right-hand side dy/dt = f(t, y) on a flat state
//! vector, never the physics, so they are tested on ODEs with known solutions.

use crate::error::RhsError;

/// A right-hand side dy/dt = f(t, y).
pub trait Rhs {
    /// Length of the state vector.
    fn dim(&self) -> usize;
    /// Writes f(t, y) into `dydt`.
    fn eval(&mut self, t: f64, y: &[f64], dydt: &mut [f64]) -> Result<(), RhsError>;

    /// Writes an approximation of the Jacobian df/dy at (t, y) into `jac` (column-major,
    /// dim x dim), for the linearly implicit integrator, which keeps its order with any
    /// approximation and needs only the stiff part to be right. The default: forward
    /// differences, one evaluation per column (for small systems and tests).
    fn jacobian(&mut self, t: f64, y: &[f64], jac: &mut [f64]) -> Result<(), RhsError> {
        let n = y.len();
        let mut f0 = vec![0.0; n];
        self.eval(t, y, &mut f0)?;
        let mut yp = y.to_vec();
        let mut f1 = vec![0.0; n];
        for j in 0..n {
            let d = f64::EPSILON.sqrt() * y[j].abs().max(1.0);
            yp[j] = y[j] + d;
            self.eval(t, &yp, &mut f1)?;
            yp[j] = y[j];
            for i in 0..n {
                jac[j * n + i] = (f1[i] - f0[i]) / d;
            }
        }
        Ok(())
    }

    /// A sparse approximation of the Jacobian's stiff part at (t, y), as (row, column,
    /// value) triplets in `out` (cleared first), for the linearly implicit integrator's
    /// sparse preconditioner; false when the right-hand side has none (the default).
    fn jacobian_sparse(
        &mut self,
        _t: f64,
        _y: &[f64],
        _out: &mut Vec<(usize, usize, f64)>,
    ) -> Result<bool, RhsError> {
        Ok(false)
    }
}

/// The time integrator of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Forward Euler (first order), the paper's method; fixed step.
    Euler,
    /// Classical fourth-order Runge-Kutta; fixed step.
    Rk4,
    /// Adaptive second-order Runge-Kutta-Chebyshev, for the stiff membrane.
    Rkc,
    /// Adaptive Bogacki-Shampine 3(2), non-stiff.
    Bs23,
    /// Adaptive linearly implicit Rosenbrock-W ROS34PW2 (order 3, L-stable): steps over
    /// the stiff elastic modes, limited by accuracy, not stability.
    Rosw,
}

/// The fixed-step methods.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FixedMethod {
    /// Forward Euler.
    Euler,
    /// Classical RK4.
    Rk4,
}

impl Method {
    /// Stable name.
    pub fn name(&self) -> &'static str {
        match self {
            Method::Euler => "euler",
            Method::Rk4 => "rk4",
            Method::Rkc => "rkc",
            Method::Bs23 => "bs23",
            Method::Rosw => "rosw",
        }
    }

    /// The fixed-step method, if this is one.
    pub fn fixed(&self) -> Option<FixedMethod> {
        match self {
            Method::Euler => Some(FixedMethod::Euler),
            Method::Rk4 => Some(FixedMethod::Rk4),
            Method::Rkc | Method::Bs23 | Method::Rosw => None,
        }
    }

    /// The adaptive method, if this is one.
    pub fn adaptive(&self) -> Option<AdaptiveMethod> {
        match self {
            Method::Rkc => Some(AdaptiveMethod::Rkc),
            Method::Bs23 => Some(AdaptiveMethod::Bs23),
            Method::Euler | Method::Rk4 | Method::Rosw => None,
        }
    }

    /// Extent of the stability region along the negative real axis: a step is stable for
    /// a real negative eigenvalue lambda when dt |lambda| is below this (BS23: 2.51; RKC
    /// chooses its stages to stay stable, so its bound is unlimited).
    pub fn real_stability_bound(&self) -> f64 {
        match self {
            Method::Euler => 2.0,
            Method::Rk4 => 2.785_293_563_405_282,
            Method::Bs23 => 2.512_745_326_618_14,
            Method::Rkc | Method::Rosw => f64::INFINITY,
        }
    }
}

/// A one-step method with fixed step size. Holds only scratch memory: the state of a run is
/// (t, y) alone, so a run resumed from (t, y) continues bit-identically.
#[derive(Debug, Clone)]
pub struct FixedStep {
    method: FixedMethod,
    k: [Vec<f64>; 4],
    tmp: Vec<f64>,
    evals: u64,
}

impl FixedStep {
    /// Scratch for a state of length `dim`.
    pub fn new(method: FixedMethod, dim: usize) -> FixedStep {
        let v = || vec![0.0; dim];
        FixedStep { method, k: [v(), v(), v(), v()], tmp: v(), evals: 0 }
    }

    /// The method.
    pub fn method(&self) -> FixedMethod {
        self.method
    }

    /// Right-hand-side evaluations so far.
    pub fn evals(&self) -> u64 {
        self.evals
    }

    /// Advances `y` from `t` to `t + dt` in place.
    pub fn step(&mut self, rhs: &mut dyn Rhs, t: f64, y: &mut [f64], dt: f64) -> Result<(), RhsError> {
        match self.method {
            FixedMethod::Euler => {
                rhs.eval(t, y, &mut self.k[0])?;
                self.evals += 1;
                for (yi, ki) in y.iter_mut().zip(&self.k[0]) {
                    *yi += dt * ki;
                }
            }
            FixedMethod::Rk4 => {
                let [k1, k2, k3, k4] = &mut self.k;
                let tmp = &mut self.tmp;
                rhs.eval(t, y, k1)?;
                for i in 0..y.len() {
                    tmp[i] = y[i] + 0.5 * dt * k1[i];
                }
                rhs.eval(t + 0.5 * dt, tmp, k2)?;
                for i in 0..y.len() {
                    tmp[i] = y[i] + 0.5 * dt * k2[i];
                }
                rhs.eval(t + 0.5 * dt, tmp, k3)?;
                for i in 0..y.len() {
                    tmp[i] = y[i] + dt * k3[i];
                }
                rhs.eval(t + dt, tmp, k4)?;
                self.evals += 4;
                for i in 0..y.len() {
                    y[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
                }
            }
        }
        Ok(())
    }
}

/// Estimates the spectral radius of the Jacobian of `rhs` at (t, y) by a nonlinear power
/// iteration on finite differences of f, as in RKC (Sommeijer, Shampine & Verwer 1997):
/// at most `iters` evaluations, stopping when successive estimates agree to 1 %. `f0` must
/// be f(t, y); `v` is the start direction (reused and updated: the last eigenvector
/// estimate makes the next estimate cheap; an empty `v` starts from f0). Returns the
/// estimate (not yet multiplied by a safety factor) and the evaluations used.
pub fn power_iteration(
    rhs: &mut dyn Rhs,
    t: f64,
    y: &[f64],
    f0: &[f64],
    v: &mut Vec<f64>,
    iters: usize,
) -> Result<(f64, u64), RhsError> {
    let n = y.len();
    let norm = |a: &[f64]| a.iter().map(|x| x * x).sum::<f64>().sqrt();
    let sqrt_eps = f64::EPSILON.sqrt();
    if v.len() != n || norm(v) == 0.0 {
        v.clear();
        v.extend_from_slice(f0);
        if norm(v) == 0.0 {
            // deterministic, non-degenerate fallback direction
            for (i, x) in v.iter_mut().enumerate() {
                *x = ((i as f64 + 1.0) * 0.618_033_988_75).fract() - 0.5;
            }
        }
    }
    let ynorm = norm(y);
    let dynrm = if ynorm > 0.0 { ynorm * sqrt_eps } else { sqrt_eps };
    let vnorm = norm(v);
    let mut z: Vec<f64> = y.iter().zip(v.iter()).map(|(a, b)| a + b * (dynrm / vnorm)).collect();
    let mut fz = vec![0.0; n];
    let mut sigma = 0.0;
    let mut evals = 0;
    for it in 0..iters.max(2) {
        rhs.eval(t, &z, &mut fz)?;
        evals += 1;
        let df: f64 = fz.iter().zip(f0).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt();
        let previous = sigma;
        sigma = df / dynrm;
        if df == 0.0 {
            break;
        }
        for i in 0..n {
            z[i] = y[i] + (fz[i] - f0[i]) * (dynrm / df);
        }
        if it >= 1 && (sigma - previous).abs() <= 0.01 * sigma {
            break;
        }
    }
    for i in 0..n {
        v[i] = z[i] - y[i];
    }
    Ok((sigma, evals))
}

/// Estimates the spectral radius of the Jacobian of `rhs` at (t, y) with `iters` power
/// iterations from a fixed start. Returns the estimate and the evaluations used.
pub fn spectral_radius(rhs: &mut dyn Rhs, t: f64, y: &[f64], iters: usize) -> Result<(f64, u64), RhsError> {
    let mut f0 = vec![0.0; y.len()];
    rhs.eval(t, y, &mut f0)?;
    let mut v = Vec::new();
    let (rho, evals) = power_iteration(rhs, t, y, &f0, &mut v, iters)?;
    Ok((rho, evals + 1))
}

/// Why an adaptive integration could not continue.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IntegrationError {
    /// The step size fell below its floor while steps kept failing.
    #[error("step size fell to {h:e} at t = {t}: {why}")]
    StepTooSmall {
        /// The step size.
        h: f64,
        /// The time.
        t: f64,
        /// The reason of the last rejection.
        why: String,
    },
    /// The right-hand side failed at an accepted state (not a trial stage).
    #[error(transparent)]
    Rhs(#[from] RhsError),
}

/// Counters of an adaptive integration, part of its checkpointed state.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AdaptiveStats {
    /// Accepted steps.
    pub steps: u64,
    /// Steps rejected because the error estimate exceeded the tolerance.
    pub rejected_error: u64,
    /// Steps rejected because a stage evaluation failed (non-finite state, a node through
    /// the wall, an inverted triangle, a blow-up): retried with a quarter of the step.
    pub rejected_failure: u64,
    /// The reason of the last failure-rejection.
    pub last_failure: Option<String>,
    /// Right-hand-side evaluations, the power iterations included.
    pub evals: u64,
    /// Spectral-radius estimates made (RKC).
    pub radius_estimates: u64,
    /// Largest number of stages used in a step (RKC).
    pub max_stages: u64,
    /// Largest accepted step.
    pub max_step: f64,
}

/// The state an adaptive integrator carries from step to step (serialisable for
/// checkpoints; scratch memory is not part of it).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AdaptiveState {
    /// Proposed next step (0 before the first).
    pub h: f64,
    /// Previous accepted step and its error, for the controller.
    pub h_old: f64,
    /// Error of the previous accepted step.
    pub err_old: f64,
    /// Spectral radius in use, with RKC's 1.2 safety factor (RKC only).
    pub rho: f64,
    /// Accepted steps since the radius was estimated (RKC only).
    pub rho_age: u32,
    /// Eigenvector estimate that warm-starts the next power iteration (RKC only).
    pub eigvec: Vec<f64>,
    /// Counters.
    pub stats: AdaptiveStats,
}

/// Which adaptive method.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AdaptiveMethod {
    /// Second-order Runge-Kutta-Chebyshev (Sommeijer, Shampine & Verwer 1997): explicit,
    /// stabilised along the negative real axis with s stages (stability ~ 0.65 s^2).
    Rkc,
    /// Bogacki-Shampine 3(2), a non-stiff explicit pair (FSAL).
    Bs23,
}

/// RMS over components of est / tol.
fn error_norm(tol: f64, est: impl Iterator<Item = f64>, n: usize) -> f64 {
    let sum: f64 = est.map(|e| (e / tol).powi(2)).sum();
    (sum / n as f64).sqrt()
}

/// An adaptive integrator: error per unit step measured as the RMS over components of the
/// local error estimate divided by `tol` (an absolute tolerance, in the state's units).
pub struct Adaptive {
    method: AdaptiveMethod,
    tol: f64,
    /// Largest step allowed.
    h_max: f64,
    state: AdaptiveState,
    f0: Vec<f64>,
    f0_valid: bool,
    k: [Vec<f64>; 5],
    ynew: Vec<f64>,
}

const MAX_STAGES: usize = 250;
const RADIUS_EVERY: u32 = 25;

impl Adaptive {
    /// A fresh integrator for states of length `dim`.
    pub fn new(method: AdaptiveMethod, tol: f64, h_max: f64, dim: usize) -> Adaptive {
        let v = || vec![0.0; dim];
        Adaptive {
            method,
            tol,
            h_max,
            state: AdaptiveState::default(),
            f0: v(),
            f0_valid: false,
            k: [v(), v(), v(), v(), v()],
            ynew: v(),
        }
    }

    /// The carried state (for checkpoints).
    pub fn state(&self) -> &AdaptiveState {
        &self.state
    }

    /// Restores a carried state; the cached f(t, y) is recomputed (same bits).
    pub fn restore(&mut self, state: AdaptiveState) {
        self.state = state;
        self.f0_valid = false;
    }

    /// Counters.
    pub fn stats(&self) -> &AdaptiveStats {
        &self.state.stats
    }

    /// Advances (t, y) to exactly `t_target`.
    pub fn advance(
        &mut self,
        rhs: &mut dyn Rhs,
        t: &mut f64,
        y: &mut [f64],
        t_target: f64,
    ) -> Result<(), IntegrationError> {
        while *t < t_target {
            if !self.f0_valid {
                rhs.eval(*t, y, &mut self.f0)?;
                self.state.stats.evals += 1;
                self.f0_valid = true;
            }
            if self.method == AdaptiveMethod::Rkc
                && (self.state.rho == 0.0 || self.state.rho_age >= RADIUS_EVERY)
            {
                let (rho, evals) = power_iteration(rhs, *t, y, &self.f0, &mut self.state.eigvec, 50)?;
                self.state.rho = 1.2 * rho;
                self.state.rho_age = 0;
                self.state.stats.evals += evals;
                self.state.stats.radius_estimates += 1;
            }
            if self.state.h == 0.0 {
                self.state.h = self.initial_step(y);
            }
            let remaining = t_target - *t;
            let mut h = self.state.h.min(self.h_max);
            let truncated = h >= remaining * (1.0 - 1e-9);
            if truncated {
                h = remaining;
            }
            if self.method == AdaptiveMethod::Rkc {
                let stages_for = |h: f64| 1 + (1.0 + 1.54 * h * self.state.rho).sqrt() as usize;
                if stages_for(h) > MAX_STAGES {
                    h = ((MAX_STAGES * MAX_STAGES - 1) as f64 / (1.54 * self.state.rho)) * 0.99;
                }
            }
            let attempt = match self.method {
                AdaptiveMethod::Rkc => self.rkc_step(rhs, *t, y, h),
                AdaptiveMethod::Bs23 => self.bs23_step(rhs, *t, y, h),
            };
            let err = match attempt {
                Ok(err) => err,
                Err(e) => {
                    self.state.stats.rejected_failure += 1;
                    self.state.stats.last_failure = Some(e.to_string());
                    self.state.h = h / 4.0;
                    if self.state.h < 1e-13 * (1.0 + t.abs()) {
                        return Err(IntegrationError::StepTooSmall {
                            h: self.state.h,
                            t: *t,
                            why: e.to_string(),
                        });
                    }
                    continue;
                }
            };
            let order_root = |x: f64| x.powf(1.0 / 3.0);
            if !(err <= 1.0) {
                self.state.stats.rejected_error += 1;
                let fac = if err.is_finite() { (0.8 / order_root(err)).max(0.1) } else { 0.1 };
                self.state.h = h * fac;
                if self.state.h < 1e-13 * (1.0 + t.abs()) {
                    return Err(IntegrationError::StepTooSmall {
                        h: self.state.h,
                        t: *t,
                        why: format!("error estimate {err:e} above tolerance"),
                    });
                }
                continue;
            }
            // accept
            y.copy_from_slice(&self.ynew);
            std::mem::swap(&mut self.f0, &mut self.k[4]);
            *t = if truncated { t_target } else { *t + h };
            let st = &mut self.state;
            st.stats.steps += 1;
            st.stats.max_step = st.stats.max_step.max(h);
            st.rho_age += 1;
            let mut fac = if err > 0.0 { 0.8 / order_root(err) } else { 10.0 };
            if st.h_old > 0.0 && err > 0.0 && st.err_old > 0.0 {
                fac = fac.min(0.8 * (h / st.h_old) * order_root(st.err_old) / order_root(err * err));
            }
            let fac = fac.clamp(0.1, 10.0);
            let proposal = h * fac;
            st.h = if truncated && fac >= 1.0 { proposal.max(st.h) } else { proposal };
            st.h_old = h;
            st.err_old = err;
        }
        Ok(())
    }

    fn initial_step(&self, _y: &[f64]) -> f64 {
        let fnorm = (self.f0.iter().map(|v| v * v).sum::<f64>() / self.f0.len() as f64).sqrt();
        // a step that moves the state by about the tolerance, not beyond RKC's one-stage
        // stability (or the explicit limit for BS23)
        let mut h = if fnorm > 0.0 { 10.0 * self.tol / fnorm } else { self.h_max };
        if self.state.rho > 0.0 {
            h = h.min(1.0 / self.state.rho);
        }
        h.min(self.h_max)
    }

    /// One RKC step of size h from (t, y): the new state in `ynew`, f(t+h, ynew) in k[4];
    /// returns the scaled error.
    fn rkc_step(&mut self, rhs: &mut dyn Rhs, t: f64, y: &[f64], h: f64) -> Result<f64, RhsError> {
        let n = y.len();
        let s = (1 + (1.0 + 1.54 * h * self.state.rho).sqrt() as usize).clamp(2, MAX_STAGES);
        self.state.stats.max_stages = self.state.stats.max_stages.max(s as u64);
        let w0 = 1.0 + 2.0 / (13.0 * (s * s) as f64);
        // Chebyshev T_j(w0) and its first two derivatives, j = 0..=s
        let mut tj = vec![0.0; s + 1];
        let mut dj = vec![0.0; s + 1];
        let mut ddj = vec![0.0; s + 1];
        tj[0] = 1.0;
        tj[1] = w0;
        dj[1] = 1.0;
        for j in 2..=s {
            tj[j] = 2.0 * w0 * tj[j - 1] - tj[j - 2];
            dj[j] = 2.0 * tj[j - 1] + 2.0 * w0 * dj[j - 1] - dj[j - 2];
            ddj[j] = 4.0 * dj[j - 1] + 2.0 * w0 * ddj[j - 1] - ddj[j - 2];
        }
        let w1 = dj[s] / ddj[s];
        let b = |j: usize| -> f64 {
            let j = j.max(2);
            ddj[j] / (dj[j] * dj[j])
        };
        let [ym2, ym1, yj, fj, _] = &mut self.k;
        // Y0 = y, Y1 = y + mu~1 h F0
        let mu1 = b(1) * w1;
        ym2.copy_from_slice(y);
        for i in 0..n {
            ym1[i] = y[i] + mu1 * h * self.f0[i];
        }
        let mut c_prev = mu1; // c_1 (stage time fraction)
        let mut c_prev2 = 0.0;
        for j in 2..=s {
            let mu = 2.0 * b(j) * w0 / b(j - 1);
            let nu = -b(j) / b(j - 2);
            let mut_ = 2.0 * b(j) * w1 / b(j - 1);
            let gam = -(1.0 - b(j - 1) * tj[j - 1]) * mut_;
            rhs.eval(t + c_prev * h, ym1, fj)?;
            for i in 0..n {
                yj[i] = (1.0 - mu - nu) * y[i]
                    + mu * ym1[i]
                    + nu * ym2[i]
                    + mut_ * h * fj[i]
                    + gam * h * self.f0[i];
            }
            let c_j = mu * c_prev + nu * c_prev2 + mut_ + gam;
            c_prev2 = c_prev;
            c_prev = c_j;
            std::mem::swap(ym2, ym1);
            std::mem::swap(ym1, yj);
        }
        self.state.stats.evals += (s - 1) as u64;
        self.ynew.copy_from_slice(ym1);
        let fnew = &mut self.k[4];
        rhs.eval(t + h, &self.ynew, fnew)?;
        self.state.stats.evals += 1;
        let est = (0..n).map(|i| (12.0 * (y[i] - self.ynew[i]) + 6.0 * h * (self.f0[i] + fnew[i])) / 15.0);
        Ok(error_norm(self.tol, est, n))
    }

    /// One Bogacki-Shampine 3(2) step (FSAL: f at the new state lands in k[4]).
    fn bs23_step(&mut self, rhs: &mut dyn Rhs, t: f64, y: &[f64], h: f64) -> Result<f64, RhsError> {
        let n = y.len();
        let [k2, k3, tmp, _, k4] = &mut self.k;
        let k1 = &self.f0;
        for i in 0..n {
            tmp[i] = y[i] + 0.5 * h * k1[i];
        }
        rhs.eval(t + 0.5 * h, tmp, k2)?;
        for i in 0..n {
            tmp[i] = y[i] + 0.75 * h * k2[i];
        }
        rhs.eval(t + 0.75 * h, tmp, k3)?;
        for i in 0..n {
            self.ynew[i] = y[i] + h * (2.0 / 9.0 * k1[i] + 1.0 / 3.0 * k2[i] + 4.0 / 9.0 * k3[i]);
        }
        rhs.eval(t + h, &self.ynew, k4)?;
        self.state.stats.evals += 3;
        let est = (0..n).map(|i| {
            h * ((2.0 / 9.0 - 7.0 / 24.0) * k1[i]
                + (1.0 / 3.0 - 0.25) * k2[i]
                + (4.0 / 9.0 - 1.0 / 3.0) * k3[i]
                - 0.125 * k4[i])
        });
        Ok(error_norm(self.tol, est, n))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// y' = -y + sin(t) style test: y' = lambda (y - cos t) - sin t, solution y = cos t.
    struct Prothero {
        lambda: f64,
    }
    impl Rhs for Prothero {
        fn dim(&self) -> usize {
            1
        }
        fn eval(&mut self, t: f64, y: &[f64], d: &mut [f64]) -> Result<(), RhsError> {
            d[0] = self.lambda * (y[0] - t.cos()) - t.sin();
            Ok(())
        }
    }

    fn error_at(method: FixedMethod, steps: usize) -> f64 {
        let mut rhs = Prothero { lambda: -1.0 };
        let mut it = FixedStep::new(method, 1);
        let mut y = [1.0];
        let dt = 2.0 / steps as f64;
        for k in 0..steps {
            it.step(&mut rhs, k as f64 * dt, &mut y, dt).unwrap();
        }
        (y[0] - 2.0f64.cos()).abs()
    }

    /// The order observed from `steps` to `2 steps` is within `tol` of `order`.
    fn assert_order(err: impl Fn(usize) -> f64, steps: usize, order: f64, tol: f64) {
        let (e1, e2) = (err(steps), err(2 * steps));
        let observed = (e1 / e2).log2();
        assert!((observed - order).abs() < tol, "observed order {observed} ({e1:e}, {e2:e})");
    }

    #[test]
    fn euler_is_first_order() {
        assert_order(|s| error_at(FixedMethod::Euler, s), 200, 1.0, 0.05);
    }

    #[test]
    fn rk4_is_fourth_order() {
        assert_order(|s| error_at(FixedMethod::Rk4, s), 80, 4.0, 0.1);
    }

    struct Linear(Vec<f64>);
    impl Rhs for Linear {
        fn dim(&self) -> usize {
            self.0.len()
        }
        fn eval(&mut self, _t: f64, y: &[f64], d: &mut [f64]) -> Result<(), RhsError> {
            for i in 0..y.len() {
                d[i] = self.0[i] * y[i];
            }
            Ok(())
        }
    }

    #[test]
    fn power_iteration_finds_the_stiff_eigenvalue() {
        let mut rhs = Linear(vec![-1.0, -30.0, -1000.0, -5.0]);
        let (rho, _) = spectral_radius(&mut rhs, 0.0, &[1.0, 1.0, 1.0, 1.0], 60).unwrap();
        assert!((rho - 1000.0).abs() < 1.0, "{rho}");
    }

    #[test]
    fn euler_stability_bound_is_sharp() {
        for (dt, stable) in [(1.9e-3, true), (2.1e-3, false)] {
            let mut rhs = Linear(vec![-1000.0]);
            let mut it = FixedStep::new(FixedMethod::Euler, 1);
            let mut y = [1.0];
            for _ in 0..2000 {
                it.step(&mut rhs, 0.0, &mut y, dt).unwrap();
            }
            assert_eq!(y[0].abs() < 1.0, stable, "dt {dt}: y = {}", y[0]);
        }
    }

    fn adaptive_error(method: AdaptiveMethod, steps: usize) -> f64 {
        // huge tolerance and h_max = h: fixed steps of exactly h
        let h = 2.0 / steps as f64;
        let mut rhs = Prothero { lambda: -1.0 };
        let mut it = Adaptive::new(method, 1e10, h, 1);
        let (mut t, mut y) = (0.0, [1.0]);
        it.advance(&mut rhs, &mut t, &mut y, 2.0).unwrap();
        assert_eq!(it.stats().steps as usize, steps);
        assert_eq!(t, 2.0);
        (y[0] - 2.0f64.cos()).abs()
    }

    #[test]
    fn rkc_is_second_order() {
        assert_order(|s| adaptive_error(AdaptiveMethod::Rkc, s), 40, 2.0, 0.1);
    }

    #[test]
    fn bs23_is_third_order() {
        assert_order(|s| adaptive_error(AdaptiveMethod::Bs23, s), 40, 3.0, 0.1);
    }

    /// A stiff linear system y_i' = -lambda_i (y_i - cos t) - sin t, solution cos t + transients.
    struct StiffSpectrum(Vec<f64>);
    impl Rhs for StiffSpectrum {
        fn dim(&self) -> usize {
            self.0.len()
        }
        fn eval(&mut self, t: f64, y: &[f64], d: &mut [f64]) -> Result<(), RhsError> {
            for i in 0..y.len() {
                d[i] = -self.0[i] * (y[i] - t.cos()) - t.sin();
            }
            Ok(())
        }
    }

    #[test]
    fn rkc_handles_a_stiff_spectrum_with_few_evaluations() {
        let lambdas: Vec<f64> = (0..50).map(|i| 10f64.powf(4.0 * i as f64 / 49.0)).collect();
        let mut rhs = StiffSpectrum(lambdas);
        let mut it = Adaptive::new(AdaptiveMethod::Rkc, 1e-4, 1.0, 50);
        let (mut t, mut y) = (0.0, vec![2.0; 50]);
        it.advance(&mut rhs, &mut t, &mut y, 10.0).unwrap();
        let err = y.iter().map(|v| (v - 10f64.cos()).abs()).fold(0.0, f64::max);
        assert!(err < 1e-3, "error {err:e}");
        // forward Euler would need 10 * 1e4 / 2 = 50 000 evaluations just to stay stable
        let evals = it.stats().evals;
        assert!(evals < 10_000, "{evals} evaluations");
        assert!(it.stats().max_stages > 10);
        assert!(it.stats().radius_estimates >= 1);
        let rho = it.state().rho / 1.2;
        assert!((rho - 1e4).abs() < 0.02 * 1e4, "radius {rho}");
    }

    /// y' = 1.5 - y, which fails (like a node through the wall) whenever a trial state
    /// overshoots the asymptote 1.5, as steps much longer than 1 do.
    struct Fragile;
    impl Rhs for Fragile {
        fn dim(&self) -> usize {
            1
        }
        fn eval(&mut self, _t: f64, y: &[f64], d: &mut [f64]) -> Result<(), RhsError> {
            if y[0] > 1.51 {
                return Err(RhsError::WallPenetration { node: 0, y: y[0] });
            }
            d[0] = 1.0 - y[0] + 0.5;
            Ok(())
        }
    }

    #[test]
    fn failed_stages_are_rejections_with_reasons() {
        // (RKC's damped stages do not overshoot here; its failures go through the same code)
        let method = AdaptiveMethod::Bs23;
        let mut it = Adaptive::new(method, 1e-2, 100.0, 1);
        it.state.h = 50.0; // a reckless first step
        let (mut t, mut y) = (0.0, [1.0]);
        it.advance(&mut Fragile, &mut t, &mut y, 3.0).unwrap();
        assert!(it.stats().rejected_failure > 0, "{method:?}");
        assert!(it.stats().last_failure.as_deref().unwrap().contains("wall"));
        assert!((y[0] - (1.5 - 0.5 * (-3.0f64).exp())).abs() < 0.05, "{method:?}: {}", y[0]);
    }

    #[test]
    fn resumed_integration_is_bit_identical() {
        for method in [AdaptiveMethod::Rkc, AdaptiveMethod::Bs23] {
            let lambdas: Vec<f64> = (0..20).map(|i| 10f64.powf(3.0 * i as f64 / 19.0)).collect();
            let mut whole = Adaptive::new(method, 1e-5, 1.0, 20);
            let (mut t, mut y) = (0.0, vec![2.0; 20]);
            let mut rhs = StiffSpectrum(lambdas.clone());
            for k in 1..=4 {
                whole.advance(&mut rhs, &mut t, &mut y, k as f64 * 0.5).unwrap();
            }
            let mut first = Adaptive::new(method, 1e-5, 1.0, 20);
            let (mut t2, mut y2) = (0.0, vec![2.0; 20]);
            for k in 1..=2 {
                first.advance(&mut rhs, &mut t2, &mut y2, k as f64 * 0.5).unwrap();
            }
            let saved = first.state().clone();
            let mut resumed = Adaptive::new(method, 1e-5, 1.0, 20);
            resumed.restore(saved);
            for k in 3..=4 {
                resumed.advance(&mut rhs, &mut t2, &mut y2, k as f64 * 0.5).unwrap();
            }
            assert_eq!(y, y2, "{method:?}");
            assert_eq!(whole.stats().steps, resumed.stats().steps);
        }
    }
}

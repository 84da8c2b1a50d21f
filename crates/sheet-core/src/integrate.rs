//! Time integrators. They see only a right-hand side dy/dt = f(t, y) on a flat state
//! vector, never the physics, so they are tested on ODEs with known solutions.

use crate::error::RhsError;

/// A right-hand side dy/dt = f(t, y).
pub trait Rhs {
    /// Length of the state vector.
    fn dim(&self) -> usize;
    /// Writes f(t, y) into `dydt`.
    fn eval(&mut self, t: f64, y: &[f64], dydt: &mut [f64]) -> Result<(), RhsError>;
}

/// Which fixed-step method to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Forward Euler (first order), the paper's method.
    Euler,
    /// Classical fourth-order Runge-Kutta.
    Rk4,
}

impl Method {
    /// Stable name.
    pub fn name(&self) -> &'static str {
        match self {
            Method::Euler => "euler",
            Method::Rk4 => "rk4",
        }
    }

    /// Extent of the stability region along the negative real axis: a step is stable for
    /// a real negative eigenvalue lambda when dt |lambda| is below this.
    pub fn real_stability_bound(&self) -> f64 {
        match self {
            Method::Euler => 2.0,
            Method::Rk4 => 2.785_293_563_405_282,
        }
    }
}

/// A one-step method with fixed step size. Holds only scratch memory: the state of a run is
/// (t, y) alone, so a run resumed from (t, y) continues bit-identically.
#[derive(Debug, Clone)]
pub struct FixedStep {
    method: Method,
    k: [Vec<f64>; 4],
    tmp: Vec<f64>,
    evals: u64,
}

impl FixedStep {
    /// Scratch for a state of length `dim`.
    pub fn new(method: Method, dim: usize) -> FixedStep {
        let v = || vec![0.0; dim];
        FixedStep { method, k: [v(), v(), v(), v()], tmp: v(), evals: 0 }
    }

    /// The method.
    pub fn method(&self) -> Method {
        self.method
    }

    /// Right-hand-side evaluations so far.
    pub fn evals(&self) -> u64 {
        self.evals
    }

    /// Advances `y` from `t` to `t + dt` in place.
    pub fn step(&mut self, rhs: &mut dyn Rhs, t: f64, y: &mut [f64], dt: f64) -> Result<(), RhsError> {
        match self.method {
            Method::Euler => {
                rhs.eval(t, y, &mut self.k[0])?;
                self.evals += 1;
                for (yi, ki) in y.iter_mut().zip(&self.k[0]) {
                    *yi += dt * ki;
                }
            }
            Method::Rk4 => {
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
/// iteration on finite differences of f (as in RKC codes): `iters` iterations, perturbation
/// relative size `rel`. Returns the estimate and the evaluations it used.
pub fn spectral_radius(rhs: &mut dyn Rhs, t: f64, y: &[f64], iters: usize) -> Result<(f64, u64), RhsError> {
    let n = y.len();
    let mut f0 = vec![0.0; n];
    let mut f1 = vec![0.0; n];
    let mut z = vec![0.0; n];
    rhs.eval(t, y, &mut f0)?;
    let mut evals = 1;
    let ynorm = y.iter().map(|v| v * v).sum::<f64>().sqrt();
    let eps = 1e-7 * ynorm.max(1.0);
    // deterministic, non-degenerate start direction
    let mut v: Vec<f64> = (0..n).map(|i| ((i as f64 + 1.0) * 0.618_033_988_75).fract() - 0.5).collect();
    let mut est = 0.0;
    for _ in 0..iters {
        let vn = v.iter().map(|a| a * a).sum::<f64>().sqrt();
        if vn == 0.0 {
            break;
        }
        for i in 0..n {
            z[i] = y[i] + eps * v[i] / vn;
        }
        rhs.eval(t, &z, &mut f1)?;
        evals += 1;
        for i in 0..n {
            v[i] = (f1[i] - f0[i]) / eps;
        }
        est = v.iter().map(|a| a * a).sum::<f64>().sqrt();
    }
    Ok((est, evals))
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

    fn error_at(method: Method, steps: usize) -> f64 {
        let mut rhs = Prothero { lambda: -1.0 };
        let mut it = FixedStep::new(method, 1);
        let mut y = [1.0];
        let dt = 2.0 / steps as f64;
        for k in 0..steps {
            it.step(&mut rhs, k as f64 * dt, &mut y, dt).unwrap();
        }
        (y[0] - 2.0f64.cos()).abs()
    }

    #[test]
    fn euler_is_first_order() {
        let (e1, e2) = (error_at(Method::Euler, 200), error_at(Method::Euler, 400));
        let order = (e1 / e2).log2();
        assert!((order - 1.0).abs() < 0.05, "observed order {order}");
    }

    #[test]
    fn rk4_is_fourth_order() {
        let (e1, e2) = (error_at(Method::Rk4, 80), error_at(Method::Rk4, 160));
        let order = (e1 / e2).log2();
        assert!((order - 4.0).abs() < 0.1, "observed order {order} ({e1:e}, {e2:e})");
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
            let mut it = FixedStep::new(Method::Euler, 1);
            let mut y = [1.0];
            for _ in 0..2000 {
                it.step(&mut rhs, 0.0, &mut y, dt).unwrap();
            }
            assert_eq!(y[0].abs() < 1.0, stable, "dt {dt}: y = {}", y[0]);
        }
    }
}

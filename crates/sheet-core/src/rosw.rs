//! A linearly implicit integrator for the stiff elastic modes: the Rosenbrock method
//! ROS34PW2 (Rang & Angermann, BIT 45 (2005) 761; 4 stages, order 3 with an embedded
//! order-2 solution, L-stable, stiffly accurate; a W-method, so it keeps its order with an
//! approximate Jacobian too). Steps are limited by accuracy, not by the stiff modes'
//! stability.
//!
//! Each stage solves (I - h gamma J) x = r with J at the step's start, applied without
//! forming it: J v by a forward difference of f (one evaluation), to a residual of a
//! twentieth of the tolerance, starting from the directions the step's earlier stage
//! solves found. The solver is GMRES, right-preconditioned by an LU factorisation of
//! I - h_p gamma W, where W approximates J at an earlier state and h_p is an earlier step.
//! W is the right-hand side's sparse one where it has one and the run asks for it
//! (a scene's D H: each node's own mobility block times the derivative of the local
//! forces, [`crate::jacobian::local_jacobian`]; a sparse LU) and else its dense one (a
//! scene's M H, [`crate::jacobian::jacobian`]; a single-precision dense LU). W is made
//! anew when GMRES slows down, its factorisation alone when the step moves far from h_p;
//! both factorisations are sequential, so the bits do not depend on the thread count.
//!
//! Steps are not tied to the sample times: the integrator keeps its own (t, y) at or
//! ahead of the sample asked for, and answers a sample time inside its last step by the
//! quadratic through its last three step ends (states only: a cubic Hermite interpolant's
//! h f terms carry the stiff modes' error, amplified by h lambda, into the samples); the
//! velocity there is the quadratic's derivative. Its whole
//! carried state, including the state W was computed at and the step its factorisation is
//! for, is [`RoswState`]: a restored integrator rebuilds W and its factors from it with
//! the same bits and goes on exactly as an uninterrupted one.

use crate::lu::{DenseLu, SparseLu, SparseSymbolic};
use serde::{Deserialize, Serialize};

use crate::error::RhsError;
use crate::integrate::{AdaptiveStats, IntegrationError, Rhs};

/// ROS34PW2 in the transformed form of Hairer & Wanner (IV.7.25), computed from the
/// method's tableau (A, Gamma, b, b^) by [`Tableau::new`].
#[derive(Debug, Clone)]
struct Tableau {
    gamma: f64,
    /// Stage arguments: Y_i = y + sum_j a[i][j] U_j.
    a: [[f64; 4]; 4],
    /// Stage right-hand sides: f(Y_i) + sum_j c[i][j] / h U_j.
    c: [[f64; 4]; 4],
    /// y_new = y + sum m_i U_i.
    m: [f64; 4],
    /// The error estimate: sum e_i U_i (the order-3 minus the order-2 solution).
    e: [f64; 4],
    /// Stage times: c_i = sum_j alpha_ij.
    times: [f64; 4],
}

impl Tableau {
    fn new() -> Tableau {
        let g = 4.358_665_215_084_59e-1;
        let alpha = [
            [0.0; 4],
            [8.717_330_430_169_18e-1, 0.0, 0.0, 0.0],
            [8.445_706_001_536_942e-1, -1.129_906_423_648_418_5e-1, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
        ];
        let gam = [
            [g, 0.0, 0.0, 0.0],
            [-8.717_330_430_169_18e-1, g, 0.0, 0.0],
            [-9.033_805_701_304_408e-1, 5.418_067_238_809_533e-2, g, 0.0],
            [2.421_238_070_609_534_6e-1, -1.223_250_583_904_514_7, 5.452_602_553_351_021e-1, g],
        ];
        let b = [2.421_238_070_609_534_6e-1, -1.223_250_583_904_514_7, 1.545_260_255_335_102, g];
        let bh = [3.781_090_314_581_937e-1, -9.604_229_221_242_318e-2, 0.5, 2.179_332_607_542_295e-1];
        // the inverse of the lower-triangular Gamma, by forward substitution
        let mut inv = [[0.0; 4]; 4];
        for col in 0..4 {
            for i in col..4 {
                let mut s = if i == col { 1.0 } else { 0.0 };
                for k in col..i {
                    s -= gam[i][k] * inv[k][col];
                }
                inv[i][col] = s / gam[i][i];
            }
        }
        let mut a = [[0.0; 4]; 4];
        let mut c = [[0.0; 4]; 4];
        for i in 0..4 {
            for j in 0..i {
                a[i][j] = (0..4).map(|k| alpha[i][k] * inv[k][j]).sum();
                c[i][j] = -inv[i][j];
            }
        }
        let m: [f64; 4] = std::array::from_fn(|j| (0..4).map(|k| b[k] * inv[k][j]).sum());
        let mh: [f64; 4] = std::array::from_fn(|j| (0..4).map(|k| bh[k] * inv[k][j]).sum());
        let times = std::array::from_fn(|i| alpha[i].iter().sum());
        Tableau { gamma: g, a, c, m, e: std::array::from_fn(|j| m[j] - mh[j]), times }
    }
}

/// The most GMRES iterations of one stage solve.
const KRYLOV_MAX: usize = 40;
/// The same for the augmented solver (`run.krylov = "gcro"`): on fine meshes its stages
/// need more than KRYLOV_MAX (n = 97: 14 steps of 43 rejected for it), and a solve that
/// goes on costs less than a step done again.
const KRYLOV_MAX_AUGMENTED: usize = 100;
/// GMRES stops at this residual relative to the right-hand side, or at KRYLOV_ETA times
/// the integrator's tolerance (RMS), whichever is larger, but never above a tenth of the
/// right-hand side. A residual r of a stage system gives its solution an error of at most
/// about |r|, since |1 - h gamma lambda| >= 1 for every decaying mode, so the linear-solve
/// error stays a twentieth of the local error allowed. (A tenth moved the sampled
/// velocities of a short wall run by 2.5e-3 against RKC's, failing the agreement test.)
const KRYLOV_TOL: f64 = 1e-5;
/// See KRYLOV_TOL.
const KRYLOV_ETA: f64 = 0.05;
/// A stage solve that needed more iterations than this makes a new preconditioner.
const KRYLOV_SLOW: usize = 10;

/// The state a ROS34PW2 integration carries (serialisable for checkpoints).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RoswState {
    /// The integrator's own time: the end of its last accepted step.
    pub t: f64,
    /// The state at `t`.
    pub y: Vec<f64>,
    /// f(t, y).
    pub f: Vec<f64>,
    /// The start of the last accepted step (equal to `t` before the first).
    pub t_prev: f64,
    /// The state there.
    pub y_prev: Vec<f64>,
    /// f there.
    pub f_prev: Vec<f64>,
    /// The start of the step before (empty state: none yet), for the interpolant.
    #[serde(default)]
    pub t_prev2: f64,
    /// The state there.
    #[serde(default)]
    pub y_prev2: Vec<f64>,
    /// The step to try next.
    pub h: f64,
    /// The last accepted step and its error (for the controller).
    pub h_old: f64,
    /// Error of the last accepted step.
    pub err_old: f64,
    /// The state W was computed at (empty: none yet).
    pub w_y: Vec<f64>,
    /// Its time.
    pub w_t: f64,
    /// The step the factorisation of I - h gamma W is for (0: none).
    pub h_factored: f64,
    /// Accepted steps since W was computed.
    pub w_age: u32,
    /// Whether the sparse preconditioner could not be factorised once, so that the dense
    /// one is used from then on.
    #[serde(default)]
    pub dense_fallback: bool,
    /// Whether the last step's GMRES was slow (more than KRYLOV_SLOW iterations in a
    /// stage) or failed: the next step makes a new preconditioner.
    pub slow: bool,
    /// Counters.
    pub stats: AdaptiveStats,
    /// W computations.
    pub jacobians: u64,
    /// LU factorisations.
    pub factorisations: u64,
    /// GMRES iterations.
    pub krylov_iterations: u64,
    /// Evaluations made for Jacobian-vector products (part of `stats.evals`).
    pub krylov_evals: u64,
}

/// The factorisations' and solves' parallelism: sequential, so that their bits do not
/// depend on the thread count (passed to faer explicitly; its global setting is not read).
const LU_PAR: faer::Par = faer::Par::Seq;

/// A direction a stage solve found: (q, s) with (I - hg J) P^-1 s = q.
type Direction = (Vec<f64>, Vec<f64>);

/// ROS34PW2 with error control (an absolute tolerance on the RMS of the local error, as
/// for the explicit methods) and dense output.
pub struct Rosw {
    tol: f64,
    /// Whether to ask the right-hand side for a sparse W (`Rhs::jacobian_sparse`).
    sparse: bool,
    /// Whether GMRES is augmented with the directions the step's earlier stage solves
    /// found (GCRO, `run.krylov = "gcro"`) rather than only started outside their span.
    augmented: bool,
    h_max: f64,
    tab: Tableau,
    state: RoswState,
    /// W, column-major n x n.
    w: Vec<f64>,
    /// Whether `w` holds W at `state.w_y` (false after a restore until rebuilt).
    w_valid: bool,
    /// The preconditioner's factors, in single precision: it only needs to be close, and
    /// its solves, which read the whole matrix, take half the memory traffic.
    lu: Option<DenseLu<f32>>,
    /// The sparse preconditioner: W's triplets (empty: dense), the symbolic and the
    /// numeric factorisation.
    sw: Vec<(usize, usize, f64)>,
    ssym: Option<SparseSymbolic>,
    slu: Option<SparseLu<f32>>,
    u: [Vec<f64>; 4],
    stage: Vec<f64>,
    fs: Vec<f64>,
    ynew: Vec<f64>,
    fnew: Vec<f64>,
    rhs_col: faer::Mat<f32>,
    /// The most GMRES iterations of a stage in this step (usize::MAX: one failed).
    last_iterations: usize,
    /// |y| at the step's start, for the difference step of J v.
    y_norm: f64,
    /// GMRES scratch: the Krylov basis (kept between solves) and two vectors.
    basis: Vec<Vec<f64>>,
    /// The directions this step's earlier stage solves found: the first `n_found` pairs
    /// (q, s) with (I - hg J) P^-1 s = q and the q orthonormal, so that a later stage's
    /// right-hand side starts from its part outside their span (none at a step's start;
    /// the vectors are kept for the next step).
    found: Vec<Direction>,
    n_found: usize,
    z: Vec<f64>,
    w_v: Vec<f64>,
    /// GMRES scratch: the right-hand side less its part in the found directions, and that
    /// part's preconditioned solution.
    rest: Vec<f64>,
    zsum: Vec<f64>,
}

impl Rosw {
    /// A fresh integrator for states of length `dim` (the start is the first `advance`'s);
    /// `sparse`: precondition with the right-hand side's sparse W where it has one.
    pub fn new(tol: f64, h_max: f64, dim: usize, sparse: bool) -> Rosw {
        let v = || vec![0.0; dim];
        Rosw {
            tol,
            sparse,
            augmented: false,
            h_max,
            tab: Tableau::new(),
            state: RoswState::default(),
            w: Vec::new(),
            w_valid: false,
            lu: None,
            sw: Vec::new(),
            ssym: None,
            slu: None,
            u: [v(), v(), v(), v()],
            stage: v(),
            fs: v(),
            ynew: v(),
            fnew: v(),
            rhs_col: faer::Mat::zeros(dim, 1),
            last_iterations: 0,
            y_norm: 0.0,
            basis: Vec::new(),
            found: Vec::new(),
            n_found: 0,
            z: v(),
            w_v: v(),
            rest: v(),
            zsum: v(),
        }
    }

    /// With `on`, each stage's GMRES is augmented with the directions the step's earlier
    /// stage solves found (GCRO: the Krylov space built outside their span, the residual
    /// minimised over both); without, it only starts outside their span (the default,
    /// `run.krylov = "gmres"`). No state is carried between steps either way.
    pub fn augmented(mut self, on: bool) -> Rosw {
        self.augmented = on;
        self
    }

    /// The most GMRES iterations of one stage solve.
    fn krylov_max(&self) -> usize {
        if self.augmented {
            KRYLOV_MAX_AUGMENTED
        } else {
            KRYLOV_MAX
        }
    }

    /// The carried state (for checkpoints).
    pub fn state(&self) -> &RoswState {
        &self.state
    }

    /// Restores a carried state: W and its factorisation are rebuilt from it when next
    /// needed, with the same bits.
    pub fn restore(&mut self, state: RoswState) {
        self.state = state;
        self.w_valid = false;
        self.lu = None;
        self.slu = None;
    }

    /// Counters.
    pub fn stats(&self) -> &AdaptiveStats {
        &self.state.stats
    }

    fn start(&mut self, rhs: &mut dyn Rhs, t: f64, y: &[f64]) -> Result<(), RhsError> {
        let n = y.len();
        let st = &mut self.state;
        st.t = t;
        st.t_prev = t;
        st.y = y.to_vec();
        st.y_prev = y.to_vec();
        st.f = vec![0.0; n];
        rhs.eval(t, y, &mut st.f)?;
        st.stats.evals += 1;
        st.f_prev = st.f.clone();
        let fnorm = (st.f.iter().map(|v| v * v).sum::<f64>() / n as f64).sqrt();
        st.h = if fnorm > 0.0 { (10.0 * self.tol / fnorm).min(self.h_max) } else { self.h_max };
        Ok(())
    }

    /// W at the state it was computed at (once per W; again after a restore).
    fn ensure_w(&mut self, rhs: &mut dyn Rhs) -> Result<(), RhsError> {
        if self.w_valid {
            return Ok(());
        }
        let n = self.state.y.len();
        let (t, y) = (self.state.w_t, self.state.w_y.clone());
        if !(self.sparse && !self.state.dense_fallback && rhs.jacobian_sparse(t, &y, &mut self.sw)?) {
            self.sw.clear();
            self.w.resize(n * n, 0.0);
            rhs.jacobian(t, &y, &mut self.w)?;
        }
        self.w_valid = true;
        self.lu = None;
        self.slu = None;
        Ok(())
    }

    /// Computes a new W at the current state.
    fn new_w(&mut self, rhs: &mut dyn Rhs) -> Result<(), RhsError> {
        self.state.w_y = self.state.y.clone();
        self.state.w_t = self.state.t;
        self.state.w_age = 0;
        self.state.h_factored = 0.0;
        self.state.jacobians += 1;
        self.w_valid = false;
        self.ensure_w(rhs)
    }

    /// The factorisation of I - h gamma W for step `h`.
    fn factor(&mut self, h: f64) {
        let n = self.state.y.len();
        let hg = h * self.tab.gamma;
        if !self.sw.is_empty() {
            match self.factor_sparse(hg) {
                Some(lu) => {
                    self.slu = Some(lu);
                    self.lu = None;
                    self.state.h_factored = h;
                    self.state.factorisations += 1;
                    return;
                }
                None => {
                    // singular (or not factorisable): the dense preconditioner from here on,
                    // recorded in the state so that a restored run does the same
                    self.state.dense_fallback = true;
                    self.sw.clear();
                    self.w_valid = false;
                    return;
                }
            }
        }
        let w = &self.w;
        let mut a = faer::Mat::<f32>::zeros(n, n);
        for j in 0..n {
            for (i, v) in a.col_as_slice_mut(j).iter_mut().enumerate() {
                *v = (if i == j { 1.0 } else { 0.0 } - hg * w[j * n + i]) as f32;
            }
        }
        // sequential: a parallel factorisation's bits depend on the thread count (and on
        // two threads here it was slower, 4.8 s against 4.1 for the reference case)
        self.lu = Some(DenseLu::new(a, LU_PAR));
        self.state.h_factored = h;
        self.state.factorisations += 1;
    }

    /// The sparse LU (single precision, like the dense one) of I - hg W from W's triplets;
    /// None when the matrix cannot be factorised.
    fn factor_sparse(&mut self, hg: f64) -> Option<SparseLu<f32>> {
        use faer::sparse::{SparseColMat, Triplet};
        let n = self.state.y.len();
        let entries: Vec<Triplet<usize, usize, f32>> = self
            .sw
            .iter()
            .map(|&(r, c, v)| Triplet::new(r, c, (if r == c { 1.0 } else { 0.0 } - hg * v) as f32))
            .collect();
        let a = SparseColMat::<usize, f32>::try_new_from_triplets(n, n, &entries).ok()?;
        if self.ssym.is_none() {
            self.ssym = Some(SparseSymbolic::new(a.symbolic())?);
        }
        let lu = SparseLu::new(self.ssym.as_ref()?, a.as_ref(), LU_PAR)?;
        // a factorisation that overflowed in single precision is no preconditioner
        let mut probe = faer::Mat::<f32>::from_fn(n, 1, |_, _| 1.0);
        lu.solve_in_place(probe.as_mut(), LU_PAR);
        (0..n).all(|i| probe[(i, 0)].is_finite()).then_some(lu)
    }

    /// Applies the preconditioner, the factorisation of I - h_p gamma W_p, in place.
    fn precondition(&mut self, v: &mut [f64]) {
        /// v = P^-1 v through single precision.
        fn solve_f32(solve: impl Fn(faer::MatMut<'_, f32>), col: &mut faer::Mat<f32>, v: &mut [f64]) {
            for (i, x) in v.iter().enumerate() {
                col[(i, 0)] = *x as f32;
            }
            solve(col.as_mut());
            for (i, x) in v.iter_mut().enumerate() {
                *x = f64::from(col[(i, 0)]);
            }
        }
        match (&self.slu, &self.lu) {
            (Some(slu), _) => solve_f32(|c| slu.solve_in_place(c, LU_PAR), &mut self.rhs_col, v),
            (None, Some(lu)) => solve_f32(|c| lu.solve_in_place(c, LU_PAR), &mut self.rhs_col, v),
            (None, None) => panic!("factored before solving"),
        }
    }

    /// (I - hg J) v, with J v by a forward difference of f at the step's start.
    fn apply(
        &mut self,
        rhs: &mut dyn Rhs,
        t: f64,
        hg: f64,
        v: &[f64],
        out: &mut [f64],
    ) -> Result<(), RhsError> {
        let n = v.len();
        let vn = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        if vn == 0.0 {
            out.fill(0.0);
            return Ok(());
        }
        let eps = f64::EPSILON.sqrt() * (1.0 + self.y_norm) / vn;
        for k in 0..n {
            self.stage[k] = self.state.y[k] + eps * v[k];
        }
        rhs.eval(t, &self.stage, &mut self.fnew)?;
        self.state.stats.evals += 1;
        self.state.krylov_evals += 1;
        for k in 0..n {
            out[k] = v[k] - hg * (self.fnew[k] - self.state.f[k]) / eps;
        }
        Ok(())
    }

    /// Solves (I - hg J) x = hg r by GMRES, right-preconditioned with the kept
    /// factorisation, J at the step's start (so the method is a Rosenbrock method in
    /// exact arithmetic, whatever the preconditioner's age). The part of hg r in the span
    /// of the directions this step's earlier solves found is solved for at once (their
    /// images are known), and GMRES starts from the rest. Returns the iterations, or None
    /// when GMRES did not converge.
    fn solve(
        &mut self,
        rhs: &mut dyn Rhs,
        t: f64,
        hg: f64,
        r: &mut [f64],
    ) -> Result<Option<usize>, RhsError> {
        let n = r.len();
        let b_norm = r.iter().map(|x| (hg * x) * (hg * x)).sum::<f64>().sqrt();
        if b_norm == 0.0 {
            r.fill(0.0);
            return Ok(Some(0));
        }
        let stop = (KRYLOV_TOL * b_norm).max((KRYLOV_ETA * self.tol * (n as f64).sqrt()).min(0.1 * b_norm));
        // the start: b = hg r less its projection on the found directions, whose
        // preconditioned solutions add up in `zsum`
        let mut basis = std::mem::take(&mut self.basis);
        let (mut z, mut w) = (std::mem::take(&mut self.z), std::mem::take(&mut self.w_v));
        if basis.is_empty() {
            basis.push(vec![0.0; n]);
        }
        let (mut rest, mut zsum) = (std::mem::take(&mut self.rest), std::mem::take(&mut self.zsum));
        rest.clear();
        rest.extend(r.iter().map(|x| hg * x));
        zsum.clear();
        zsum.resize(n, 0.0);
        project_out(&self.found[..self.n_found], &mut rest, &mut zsum);
        let bn = rest.iter().map(|x| x * x).sum::<f64>().sqrt();
        let mut hess: Vec<Vec<f64>> = Vec::new();
        let mut arnoldi: Vec<Vec<f64>> = Vec::new();
        let mut coupling: Vec<Vec<f64>> = Vec::new();
        let mut g = vec![bn];
        let mut done = if bn <= stop { Some(0) } else { None };
        let mut result = Ok(());
        if done.is_none() {
            // basis of the Krylov space of A P^-1, started at the rest
            for (q, v) in basis[0].iter_mut().zip(&rest) {
                *q = v / bn;
            }
            let (mut cs, mut sn): (Vec<f64>, Vec<f64>) = (Vec::new(), Vec::new());
            for k in 0..self.krylov_max() {
                z.copy_from_slice(&basis[k]);
                self.precondition(&mut z);
                if let Err(e) = self.apply(rhs, t, hg, &z, &mut w) {
                    result = Err(e);
                    break;
                }
                // augmented (GCRO): the image's part in the found directions' span is
                // theirs (their preimages are known), so the Krylov space is built outside
                // it and the solution minimises over both
                let mut bcol = vec![0.0; if self.augmented { self.n_found } else { 0 }];
                orthogonalise(&mut w, self.found[..self.n_found].iter().map(|p| &p.0), &mut bcol);
                coupling.push(bcol);
                let mut col = vec![0.0; k + 2];
                orthogonalise(&mut w, basis[..=k].iter(), &mut col[..=k]);
                let wn = w.iter().map(|x| x * x).sum::<f64>().sqrt();
                col[k + 1] = wn;
                arnoldi.push(col.clone());
                rotate(&mut col, (&mut cs, &mut sn), &mut g, k);
                hess.push(col);
                if basis.len() == k + 1 {
                    basis.push(vec![0.0; n]);
                }
                if wn > 0.0 {
                    for (q, v) in basis[k + 1].iter_mut().zip(&w) {
                        *q = v / wn;
                    }
                } else {
                    basis[k + 1].fill(0.0);
                }
                if g[k + 1].abs() <= stop || wn == 0.0 {
                    done = Some(k + 1);
                    break;
                }
            }
        }
        self.z = z;
        self.w_v = w;
        if let Err(e) = result {
            self.basis = basis;
            (self.rest, self.zsum) = (rest, zsum);
            return Err(e);
        }
        let m = hess.len();
        // x = P^-1 (zsum + V y - S B y), y = H^-1 g (upper triangular), B the images'
        // parts in the found directions
        let found = if self.augmented { &self.found[..self.n_found] } else { &[] };
        combine(&hess, &g, (&basis, &coupling), (found, &zsum), r);
        if done.is_some() {
            self.keep_directions(&arnoldi, &coupling, &basis);
        }
        self.basis = basis;
        (self.rest, self.zsum) = (rest, zsum);
        self.precondition(r);
        self.state.krylov_iterations += m as u64;
        Ok(done)
    }

    /// Keeps the directions a converged solve found for the step's later stages: A P^-1
    /// v_k = sum_j B_jk q_j + sum_j H_jk v_j (the Arnoldi relation outside the found
    /// directions q_j = A P^-1 s_j), so A P^-1 (v_k - sum_j B_jk s_j) = sum_j H_jk v_j,
    /// orthonormalised against the found ones.
    fn keep_directions(&mut self, arnoldi: &[Vec<f64>], coupling: &[Vec<f64>], basis: &[Vec<f64>]) {
        let n = self.state.y.len();
        let n0 = self.n_found;
        let dot = |a: &[f64], c: &[f64]| a.iter().zip(c).map(|(x, y)| x * y).sum::<f64>();
        for (k, col) in arnoldi.iter().enumerate() {
            if self.n_found == self.found.len() {
                self.found.push((vec![0.0; n], vec![0.0; n]));
            }
            let (done_pairs, free) = self.found.split_at_mut(self.n_found);
            let (c, sv) = &mut free[0];
            c.fill(0.0);
            for (j, h) in col.iter().enumerate().filter(|(j, _)| *j < basis.len()) {
                for (x, v) in c.iter_mut().zip(&basis[j]) {
                    *x += h * v;
                }
            }
            sv.copy_from_slice(&basis[k]);
            for ((_, sq), b) in done_pairs[..n0].iter().zip(&coupling[k]) {
                for (y, sk) in sv.iter_mut().zip(sq) {
                    *y -= b * sk;
                }
            }
            for (q, sq) in done_pairs.iter() {
                let a = dot(q, c);
                for ((x, qk), (y, sk)) in c.iter_mut().zip(q).zip(sv.iter_mut().zip(sq)) {
                    *x -= a * qk;
                    *y -= a * sk;
                }
            }
            let cn = c.iter().map(|x| x * x).sum::<f64>().sqrt();
            if cn > 1e-8 {
                c.iter_mut().for_each(|x| *x /= cn);
                sv.iter_mut().for_each(|x| *x /= cn);
                self.n_found += 1;
            }
        }
    }

    /// One step of size h from the carried (t, y): the new state in `ynew`, f there in
    /// `fnew`; returns the scaled error.
    fn step(&mut self, rhs: &mut dyn Rhs, h: f64) -> Result<f64, RhsError> {
        let n = self.state.y.len();
        self.n_found = 0;
        let hg = h * self.tab.gamma;
        let t = self.state.t;
        let c = self.tab.times;
        self.y_norm = self.state.y.iter().map(|x| x * x).sum::<f64>().sqrt();
        for i in 0..4 {
            // stage argument and its right-hand side
            if i == 0 {
                self.fs.copy_from_slice(&self.state.f);
            } else {
                for k in 0..n {
                    let mut s = self.state.y[k];
                    for j in 0..i {
                        s += self.tab.a[i][j] * self.u[j][k];
                    }
                    self.stage[k] = s;
                }
                rhs.eval(t + c[i] * h, &self.stage, &mut self.fs)?;
                self.state.stats.evals += 1;
            }
            let mut r = std::mem::take(&mut self.u[i]);
            for k in 0..n {
                let mut s = self.fs[k];
                for j in 0..i {
                    s += self.tab.c[i][j] / h * self.u[j][k];
                }
                r[k] = s;
            }
            let iterations = self.solve(rhs, t, hg, &mut r)?;
            self.u[i] = r;
            match iterations {
                Some(k) => self.last_iterations = self.last_iterations.max(k),
                None => {
                    self.last_iterations = usize::MAX;
                    return Ok(f64::INFINITY);
                }
            }
        }
        for k in 0..n {
            let mut s = self.state.y[k];
            for j in 0..4 {
                s += self.tab.m[j] * self.u[j][k];
            }
            self.ynew[k] = s;
        }
        rhs.eval(t + h, &self.ynew, &mut self.fnew)?;
        self.state.stats.evals += 1;
        let sum: f64 = (0..n)
            .map(|k| {
                let e: f64 = (0..4).map(|j| self.tab.e[j] * self.u[j][k]).sum();
                (e / self.tol).powi(2)
            })
            .sum();
        Ok((sum / n as f64).sqrt())
    }

    /// Advances to `t_target` (never stepping past `t_stop`) and writes the state there
    /// into `y`: (t, y) on the first call is the start.
    pub fn advance(
        &mut self,
        rhs: &mut dyn Rhs,
        t: f64,
        y: &mut [f64],
        t_target: f64,
        t_stop: f64,
    ) -> Result<(), IntegrationError> {
        if self.state.y.is_empty() {
            self.start(rhs, t, y)?;
        }
        while self.state.t < t_target {
            let now = self.state.t;
            let remaining = t_stop - now;
            let mut h = self.state.h.min(self.h_max);
            let last = h >= remaining * (1.0 - 1e-9);
            if last {
                h = remaining;
            }
            // the preconditioner: W made anew when GMRES slowed down (the sheet moved
            // on), its factorisation alone when the step moved far from the one it was
            // factorised for
            let hf = self.state.h_factored;
            if self.state.w_y.is_empty() || self.state.slow {
                self.new_w(rhs)?;
            } else if hf <= 0.0 || !(0.5 * hf..=2.0 * hf).contains(&h) {
                self.state.h_factored = 0.0;
                self.lu = None;
                self.slu = None;
            }
            self.ensure_w(rhs)?;
            if self.lu.is_none() && self.slu.is_none() {
                // after new_w at this step; after a restore at the kept step, same bits
                let hf = if self.state.h_factored > 0.0 { self.state.h_factored } else { h };
                self.factor(hf);
                if self.lu.is_none() && self.slu.is_none() {
                    // the sparse factorisation failed: the dense W at the same state
                    self.ensure_w(rhs)?;
                    self.factor(hf);
                }
            }
            self.last_iterations = 0;
            let result = self.step(rhs, h);
            self.state.slow = self.last_iterations > KRYLOV_SLOW;
            let err = match result {
                Ok(err) => err,
                Err(e) => {
                    self.state.stats.rejected_failure += 1;
                    self.state.stats.last_failure = Some(e.to_string());
                    self.reject(h / 4.0, &e.to_string())?;
                    continue;
                }
            };
            if err.is_infinite() && self.last_iterations == usize::MAX {
                // GMRES did not converge: with a fresh preconditioner the same step again,
                // with a fresh one already, a shorter step
                self.state.stats.rejected_failure += 1;
                let why = format!("GMRES did not converge in {} iterations", self.krylov_max());
                self.state.stats.last_failure = Some(why.clone());
                if self.state.w_age == 0 && self.state.h_factored == h {
                    self.reject(h / 2.0, &why)?;
                }
                continue;
            }
            if !(err <= 1.0) {
                self.state.stats.rejected_error += 1;
                let fac = if err.is_finite() { (0.8 / err.powf(1.0 / 3.0)).max(0.1) } else { 0.1 };
                self.reject(h * fac, &format!("error estimate {err:e} above tolerance"))?;
                continue;
            }
            // accept
            let st = &mut self.state;
            std::mem::swap(&mut st.y_prev2, &mut st.y_prev);
            std::mem::swap(&mut st.y_prev, &mut st.y);
            std::mem::swap(&mut st.f_prev, &mut st.f);
            st.y.clear();
            st.y.extend_from_slice(&self.ynew);
            st.f.copy_from_slice(&self.fnew);
            st.t_prev2 = st.t_prev;
            st.t_prev = now;
            st.t = if last { t_stop } else { now + h };
            st.stats.steps += 1;
            st.stats.max_step = st.stats.max_step.max(h);
            st.w_age += 1;
            let root = |x: f64| x.powf(1.0 / 3.0);
            let mut fac = if err > 0.0 { 0.8 / root(err) } else { 4.0 };
            if st.h_old > 0.0 && err > 0.0 && st.err_old > 0.0 {
                fac = fac.min(0.8 * (h / st.h_old) * root(st.err_old) / root(err * err));
            }
            st.h = h * fac.clamp(0.2, 4.0);
            st.h_old = h;
            st.err_old = err;
        }
        self.interpolate(t_target, y);
        Ok(())
    }

    /// After a rejected step: the smaller step `h`.
    fn reject(&mut self, h: f64, why: &str) -> Result<(), IntegrationError> {
        let t = self.state.t;
        if h < 1e-13 * (1.0 + t.abs()) {
            return Err(IntegrationError::StepTooSmall { h, t, why: why.to_string() });
        }
        self.state.h = h;
        Ok(())
    }

    /// The weights of the quadratic through the last three step ends at `t`, for the state
    /// and for its derivative; None in the first step.
    fn quadratic(&self, t: f64) -> Option<([f64; 3], [f64; 3])> {
        let st = &self.state;
        let (a, b, c) = (st.t_prev2, st.t_prev, st.t);
        if st.y_prev2.len() != st.y.len() || !(a < b) {
            return None;
        }
        let (da, db, dc) = ((a - b) * (a - c), (b - a) * (b - c), (c - a) * (c - b));
        Some((
            [(t - b) * (t - c) / da, (t - a) * (t - c) / db, (t - a) * (t - b) / dc],
            [((t - b) + (t - c)) / da, ((t - a) + (t - c)) / db, ((t - a) + (t - b)) / dc],
        ))
    }

    /// `out` = the last three step ends' states weighted by `w` (oldest first).
    fn through_ends(&self, [la, lb, lc]: [f64; 3], out: &mut [f64]) {
        let st = &self.state;
        for k in 0..out.len() {
            out[k] = la * st.y_prev2[k] + lb * st.y_prev[k] + lc * st.y[k];
        }
    }

    /// The derivative of the interpolant at `t`: f itself at a step's end, inside a step
    /// the derivative of the interpolating quadratic (see `interpolate`).
    pub fn derivative(&self, t: f64, out: &mut [f64]) {
        let st = &self.state;
        if t == st.t || st.t == st.t_prev {
            out.copy_from_slice(&st.f);
            return;
        }
        if let Some((_, w)) = self.quadratic(t) {
            self.through_ends(w, out);
        } else {
            // the first step: the quadratic through its two ends with the slope f at its
            // start (the initial state, whose f is the physics itself)
            let h = st.t - st.t_prev;
            let s = (t - st.t_prev) / h;
            for k in 0..out.len() {
                out[k] = st.f_prev[k] + 2.0 * s * (st.y[k] - st.y_prev[k] - h * st.f_prev[k]) / h;
            }
        }
    }

    /// The state at `t` in [t_prev, t] of the last step: the quadratic through the last
    /// three step ends (in the first step, through its two ends with the initial slope),
    /// exact at both ends. Not the cubic Hermite interpolant: its terms h f carry f's stiff
    /// components, h lambda times a state's stiff error, into the samples (a flexible
    /// sheet's wrinkling B, sampled inside steps of 10, scattered by 15 % and more).
    fn interpolate(&self, t: f64, y: &mut [f64]) {
        let st = &self.state;
        if t == st.t || st.t == st.t_prev {
            y.copy_from_slice(&st.y);
            return;
        }
        if let Some((w, _)) = self.quadratic(t) {
            self.through_ends(w, y);
        } else {
            let h = st.t - st.t_prev;
            let s = (t - st.t_prev) / h;
            for k in 0..y.len() {
                y[k] =
                    st.y_prev[k] + h * s * st.f_prev[k] + s * s * (st.y[k] - st.y_prev[k] - h * st.f_prev[k]);
            }
        }
    }
}

/// `rest` less its projections on the found directions' q (one after another), their
/// coefficients times the directions' s added to `zsum`.
fn project_out(found: &[Direction], rest: &mut [f64], zsum: &mut [f64]) {
    for (q, sv) in found {
        let a: f64 = q.iter().zip(rest.iter()).map(|(x, y)| x * y).sum();
        for ((x, qk), (zk, sk)) in rest.iter_mut().zip(q).zip(zsum.iter_mut().zip(sv)) {
            *x -= a * qk;
            *zk += a * sk;
        }
    }
}

/// Modified Gram-Schmidt: `w` less its part along each of `against` in turn, the
/// coefficients into `coefs` (as many as it holds: the rest of `against` is not used).
fn orthogonalise<'a>(w: &mut [f64], against: impl Iterator<Item = &'a Vec<f64>>, coefs: &mut [f64]) {
    for (q, c) in against.zip(coefs.iter_mut()) {
        *c = w.iter().zip(q).map(|(x, y)| x * y).sum();
        for (wk, qk) in w.iter_mut().zip(q) {
            *wk -= *c * qk;
        }
    }
}

/// GMRES's Givens rotations on column `k` of the Hessenberg matrix: the earlier rotations
/// applied, a new one (kept in `cs`, `sn`) that zeroes its subdiagonal entry, and the same
/// rotation applied to the residual vector `g`.
fn rotate(col: &mut [f64], (cs, sn): (&mut Vec<f64>, &mut Vec<f64>), g: &mut Vec<f64>, k: usize) {
    for i in 0..k {
        let (a, c) = (col[i], col[i + 1]);
        col[i] = cs[i] * a + sn[i] * c;
        col[i + 1] = -sn[i] * a + cs[i] * c;
    }
    let rr = (col[k] * col[k] + col[k + 1] * col[k + 1]).sqrt();
    let (c, s) = if rr == 0.0 { (1.0, 0.0) } else { (col[k] / rr, col[k + 1] / rr) };
    cs.push(c);
    sn.push(s);
    col[k] = rr;
    col[k + 1] = 0.0;
    g.push(-s * g[k]);
    g[k] *= c;
}

/// `r = zsum + V y - S B y` with `y = H^-1 g`, H upper triangular (stored by columns, as
/// GMRES made it), V the Krylov basis, S the found directions' preimages and B the Krylov
/// images' parts in their span (by columns).
fn combine(
    hess: &[Vec<f64>],
    g: &[f64],
    (basis, coupling): (&[Vec<f64>], &[Vec<f64>]),
    (found, zsum): (&[Direction], &[f64]),
    r: &mut [f64],
) {
    let m = hess.len();
    let mut yk = vec![0.0; m];
    for i in (0..m).rev() {
        let mut s = g[i];
        for j in i + 1..m {
            s -= hess[j][i] * yk[j];
        }
        yk[i] = s / hess[i][i];
    }
    r.copy_from_slice(zsum);
    for (q, c) in basis.iter().zip(&yk) {
        for (x, v) in r.iter_mut().zip(q) {
            *x += c * v;
        }
    }
    for (j, (_, sv)) in found.iter().enumerate() {
        let a: f64 = coupling.iter().zip(&yk).map(|(b, y)| b[j] * y).sum();
        for (x, v) in r.iter_mut().zip(sv) {
            *x -= a * v;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// y' = lambda (y - cos t) - sin t (solution cos t) with the Jacobian scaled by
    /// `w_scale`: W only preconditions the exact solves, so the order does not depend on it.
    struct Prothero {
        lambda: f64,
        w_scale: f64,
    }
    impl Rhs for Prothero {
        fn dim(&self) -> usize {
            1
        }
        fn eval(&mut self, t: f64, y: &[f64], d: &mut [f64]) -> Result<(), RhsError> {
            d[0] = self.lambda * (y[0] - t.cos()) - t.sin();
            Ok(())
        }
        fn jacobian(&mut self, _t: f64, _y: &[f64], jac: &mut [f64]) -> Result<(), RhsError> {
            jac[0] = self.w_scale * self.lambda;
            Ok(())
        }
    }

    /// The error at t = 2 with `steps` equal steps (a huge tolerance and h_max = h).
    fn error(steps: usize, lambda: f64, w_scale: f64) -> f64 {
        let h = 2.0 / steps as f64;
        let mut r = Rosw::new(1e10, h, 1, false);
        r.state.h = h;
        let mut y = [1.0];
        r.advance(&mut Prothero { lambda, w_scale }, 0.0, &mut y, 2.0, 2.0).unwrap();
        assert_eq!(r.stats().steps as usize, steps);
        (y[0] - 2.0f64.cos()).abs()
    }

    #[test]
    fn ros34pw2_is_third_order_whatever_the_preconditioner() {
        for w_scale in [1.0, 0.5, 0.0, 2.0] {
            let (e1, e2) = (error(40, -1.0, w_scale), error(80, -1.0, w_scale));
            let order = (e1 / e2).log2();
            assert!((order - 3.0).abs() < 0.15, "W = {w_scale} J: observed order {order} ({e1:e}, {e2:e})");
        }
    }

    #[test]
    fn a_stiff_problem_takes_steps_far_beyond_the_explicit_limit() {
        // lambda = -1e6: explicit Euler needs h < 2e-6; L-stable steps of 0.05 are fine
        let e = error(40, -1e6, 1.0);
        assert!(e < 1e-6, "{e:e}");
    }

    #[test]
    fn dense_output_is_exact_at_the_step_ends_and_third_order_between() {
        // samples every 0.1 inside steps of h: the interpolant's error shrinks like h^3
        let sampled = |h: f64| {
            let mut r = Rosw::new(1e10, h, 1, false);
            r.state.h = h;
            let mut y = [1.0];
            let mut worst: f64 = 0.0;
            let mut rhs = Prothero { lambda: -1.0, w_scale: 1.0 };
            for k in 1..=20 {
                let t = k as f64 * 0.1;
                r.advance(&mut rhs, 0.0, &mut y, t, 2.0).unwrap();
                worst = worst.max((y[0] - t.cos()).abs());
            }
            worst
        };
        let (e1, e2) = (sampled(0.4), sampled(0.2));
        assert!(e1 / e2 > 6.0, "{e1:e} {e2:e}");
    }

    /// A stiff linear system with a spread of eigenvalues.
    struct Spectrum(Vec<f64>);
    impl Rhs for Spectrum {
        fn dim(&self) -> usize {
            self.0.len()
        }
        fn eval(&mut self, t: f64, y: &[f64], d: &mut [f64]) -> Result<(), RhsError> {
            for i in 0..y.len() {
                d[i] = -self.0[i] * (y[i] - t.cos()) - t.sin() + 0.1 * y[(i + 1) % y.len()].powi(2);
            }
            Ok(())
        }
    }

    /// `Spectrum` with a sparse W: its diagonal times `scale`, or NaN (a W that cannot be
    /// factorised).
    struct Sparse {
        inner: Spectrum,
        broken: bool,
        scale: f64,
    }
    impl Rhs for Sparse {
        fn dim(&self) -> usize {
            self.inner.dim()
        }
        fn eval(&mut self, t: f64, y: &[f64], d: &mut [f64]) -> Result<(), RhsError> {
            self.inner.eval(t, y, d)
        }
        fn jacobian_sparse(
            &mut self,
            _t: f64,
            _y: &[f64],
            out: &mut Vec<(usize, usize, f64)>,
        ) -> Result<bool, RhsError> {
            out.clear();
            out.extend(
                self.inner
                    .0
                    .iter()
                    .enumerate()
                    .map(|(i, l)| (i, i, if self.broken { f64::NAN } else { -l * self.scale })),
            );
            Ok(true)
        }
    }

    #[test]
    fn a_sparse_w_that_cannot_be_factorised_falls_back_to_the_dense_one() {
        let lambdas: Vec<f64> = (0..30).map(|i| 10f64.powf(5.0 * i as f64 / 29.0)).collect();
        let run = |broken: bool, sparse: bool, stop_at: Option<usize>| {
            let mut r = Rosw::new(1e-6, 10.0, 30, sparse);
            let mut rhs = Sparse { inner: Spectrum(lambdas.clone()), broken, scale: 1.0 };
            let mut y = vec![2.0; 30];
            for k in 1..=12 {
                if stop_at == Some(k) {
                    let saved = serde_json::to_string(r.state()).unwrap();
                    r = Rosw::new(1e-6, 10.0, 30, sparse);
                    r.restore(serde_json::from_str(&saved).unwrap());
                }
                r.advance(&mut rhs, 0.0, &mut y, k as f64 * 0.25, 3.0).unwrap();
            }
            (y, r.state().dense_fallback, r.state().stats.steps)
        };
        let dense = run(false, false, None);
        let sparse = run(false, true, None);
        let broken = run(true, true, None);
        assert!(!dense.1 && !sparse.1 && broken.1);
        // the diagonal W is exact but for the coupling: the same answer to the tolerance
        let diff = sparse.0.iter().zip(&dense.0).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(diff < 1e-4, "sparse against dense: {diff:e}");
        // after the fallback exactly the dense run's steps, and a restore keeps to them
        assert_eq!(broken.0, dense.0);
        assert_eq!(run(true, true, Some(5)), broken);
    }

    #[test]
    fn augmented_gmres_meets_the_stage_tolerance_in_fewer_iterations() {
        // four right-hand sides against one operator, as a step's stages: a preconditioner
        // far from J (a fifth of its diagonal), so that GMRES needs many iterations; each
        // solution's true residual (one more product) within the stop, and the augmented
        // solves reuse what the earlier ones found
        let lambdas: Vec<f64> = (0..30).map(|i| 10f64.powf(5.0 * i as f64 / 29.0)).collect();
        let solve_all = |augmented: bool| {
            let mut r = Rosw::new(1e-6, 10.0, 30, true).augmented(augmented);
            let mut rhs = Sparse { inner: Spectrum(lambdas.clone()), broken: false, scale: 0.2 };
            let y: Vec<f64> = (0..30).map(|i| 2.0 + 0.1 * i as f64).collect();
            r.start(&mut rhs, 0.0, &y).unwrap();
            r.y_norm = y.iter().map(|x| x * x).sum::<f64>().sqrt();
            let h = 0.05;
            let hg = h * r.tab.gamma;
            r.new_w(&mut rhs).unwrap();
            r.factor(h);
            r.n_found = 0;
            let mut iterations = 0;
            let mut solutions = Vec::new();
            for stage in 0..4 {
                let b: Vec<f64> = (0..30).map(|i| (0.7 * (i * (stage + 1)) as f64).sin() + 0.2).collect();
                let mut x = b.clone();
                iterations += r.solve(&mut rhs, 0.0, hg, &mut x).unwrap().expect("converged");
                let b_norm = b.iter().map(|v| (hg * v).powi(2)).sum::<f64>().sqrt();
                let stop = (KRYLOV_TOL * b_norm).max((KRYLOV_ETA * 1e-6 * 30f64.sqrt()).min(0.1 * b_norm));
                let mut ax = vec![0.0; 30];
                r.apply(&mut rhs, 0.0, hg, &x, &mut ax).unwrap();
                let residual = ax.iter().zip(&b).map(|(a, v)| (a - hg * v).powi(2)).sum::<f64>().sqrt();
                solutions.push((x, residual / stop));
            }
            (iterations, solutions)
        };
        let (plain, augmented) = (solve_all(false), solve_all(true));
        // measured: 30 against 34 iterations; true residuals 0.42, 0.25, 0.58, 0.17 of the
        // stop augmented, 0.42, 0.67, 0.95, 1.59 plain (whose last stage took no iteration:
        // its start from the found directions alone looked converged)
        assert!(augmented.0 < plain.0, "GMRES iterations: {} augmented, {} plain", augmented.0, plain.0);
        assert_eq!(plain.1[0], augmented.1[0], "the first stage has nothing to reuse");
        for (stage, (_, ratio)) in augmented.1.iter().enumerate() {
            assert!(*ratio <= 1.0, "stage {stage}: the true residual is {ratio} times the stop");
        }
        let worst = |v: &[(Vec<f64>, f64)]| v.iter().map(|p| p.1).fold(0.0, f64::max);
        assert!(worst(&augmented.1) < worst(&plain.1));
    }

    #[test]
    fn restored_state_continues_bit_identically() {
        let lambdas: Vec<f64> = (0..30).map(|i| 10f64.powf(5.0 * i as f64 / 29.0)).collect();
        let run = |stop_at: Option<usize>| {
            let mut r = Rosw::new(1e-6, 10.0, 30, false);
            let mut rhs = Spectrum(lambdas.clone());
            let mut y = vec![2.0; 30];
            let mut out = Vec::new();
            for k in 1..=12 {
                if stop_at == Some(k) {
                    let saved = serde_json::to_string(r.state()).unwrap();
                    r = Rosw::new(1e-6, 10.0, 30, false);
                    r.restore(serde_json::from_str(&saved).unwrap());
                }
                r.advance(&mut rhs, 0.0, &mut y, k as f64 * 0.25, 3.0).unwrap();
                out.push(y.clone());
            }
            let st = r.state();
            ((out, st.stats.steps, st.jacobians), st.factorisations)
        };
        // W made once, at the start, and factorised again as the steps grow: a restore
        // rebuilds W at a state long past and its factors at a step long past (one
        // factorisation more than the uninterrupted run: the rebuilt one)
        let (whole, factorisations) = run(None);
        assert!(
            whole.1 > 10 && whole.2 >= 1 && factorisations > 2,
            "{} steps, {} Jacobians, {factorisations} factorisations",
            whole.1,
            whole.2
        );
        for k in [2, 5, 9] {
            assert_eq!(run(Some(k)).0, whole, "restored before sample {k}");
        }
    }
}

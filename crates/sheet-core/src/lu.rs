//! The LU factorisations of the implicit integrator, with their parallelism an argument.
//!
//! faer's solver types (`PartialPivLu`, sparse `Lu`) read the library's global parallelism
//! setting, and a parallel factorisation's bits depend on the thread count. The dense LU
//! here calls faer's lower-level factorisation and solves with the `Par` it is given
//! (`rosw` passes `Par::Seq`), the same algorithm `PartialPivLu` runs; nothing global is
//! read or set. The sparse one: see [`SparseLu`].

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::lu::partial_pivoting::{factor, solve};
use faer::linalg::solvers::SolveCore;
use faer::perm::PermRef;
use faer::sparse::linalg::solvers::{Lu, SymbolicLu};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, Mat, MatMut, Par};

/// A dense LU with partial pivoting: P A = L U, L unit lower triangular.
#[derive(Debug, Clone)]
pub struct DenseLu<T> {
    l: Mat<T>,
    u: Mat<T>,
    fwd: Vec<usize>,
    bwd: Vec<usize>,
}

impl<T: faer::traits::ComplexField> DenseLu<T> {
    /// Factorises the square matrix `a` (consumed: the factors are computed in its place).
    pub fn new(mut a: Mat<T>, par: Par) -> DenseLu<T> {
        let n = a.nrows();
        assert_eq!(n, a.ncols(), "a square matrix");
        let (mut fwd, mut bwd) = (vec![0usize; n], vec![0usize; n]);
        let mut buf = MemBuffer::new(factor::lu_in_place_scratch::<usize, T>(n, n, par, Default::default()));
        factor::lu_in_place(a.as_mut(), &mut fwd, &mut bwd, par, MemStack::new(&mut buf), Default::default());
        // split as faer's PartialPivLu does: L below the diagonal with ones on it, U above
        let mut u = Mat::<T>::zeros(n, n);
        u.copy_from_triangular_upper(a.as_ref());
        let mut l = a;
        for j in 0..n {
            for i in 0..j {
                l[(i, j)] = T::zero_impl();
            }
            l[(j, j)] = T::one_impl();
        }
        DenseLu { l, u, fwd, bwd }
    }

    /// Overwrites `rhs` (any number of columns) with A^-1 rhs.
    pub fn solve_in_place(&self, rhs: MatMut<'_, T>, par: Par) {
        let n = self.l.nrows();
        let perm = PermRef::new_checked(&self.fwd, &self.bwd, n);
        let mut buf = MemBuffer::new(solve::solve_in_place_scratch::<usize, T>(n, rhs.ncols(), par));
        solve::solve_in_place_with_conj(
            self.l.as_ref(),
            self.u.as_ref(),
            perm,
            Conj::No,
            rhs,
            par,
            MemStack::new(&mut buf),
        );
    }
}

/// The symbolic analysis of a sparse LU (the fill-reducing ordering), shared by every
/// numeric factorisation of matrices with the same pattern.
#[derive(Debug, Clone)]
pub struct SparseSymbolic(SymbolicLu<usize>);

impl SparseSymbolic {
    /// Analyses the pattern; None when faer refuses it (out of memory).
    pub fn new(pattern: SymbolicSparseColMatRef<'_, usize>) -> Option<SparseSymbolic> {
        SymbolicLu::try_new(pattern).ok().map(SparseSymbolic)
    }
}

/// A sparse LU of a matrix with the pattern its symbolic analysis was made for.
///
/// faer's safe sparse interface (`Lu`) takes no `Par`: it reads the global setting, and
/// its lower-level one that does needs `unsafe` (`LuRef::new_unchecked`), which this
/// workspace forbids. The global cannot carry a thread count here all the same: faer is
/// built without its `rayon` feature, so `Par` has the one variant `Seq`, and the
/// irrefutable `let Par::Seq = par` below stops compiling the day a dependency turns the
/// feature on (the build then says to pass the parallelism another way).
#[derive(Debug)]
pub struct SparseLu<T>(Lu<usize, T>);

impl<T: faer::traits::ComplexField> SparseLu<T> {
    /// Factorises `a`; None when it is singular (or memory runs out).
    pub fn new(symbolic: &SparseSymbolic, a: SparseColMatRef<'_, usize, T>, par: Par) -> Option<SparseLu<T>> {
        let Par::Seq = par;
        Lu::try_new_with_symbolic(symbolic.0.clone(), a).ok().map(SparseLu)
    }

    /// Overwrites `rhs` with A^-1 rhs.
    pub fn solve_in_place(&self, rhs: MatMut<'_, T>, par: Par) {
        let Par::Seq = par;
        self.0.solve_in_place_with_conj(Conj::No, rhs);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::linalg::solvers::Solve;
    use faer::sparse::{SparseColMat, Triplet};

    fn matrix(n: usize) -> Mat<f64> {
        // diagonally dominant but not symmetric, with a row swap's worth of pivoting
        Mat::from_fn(n, n, |i, j| {
            let x = ((i * 7 + j * 13) % 11) as f64 / 11.0 - 0.5;
            if i == j {
                x + if i == 1 { 0.01 } else { 4.0 }
            } else {
                x
            }
        })
    }

    #[test]
    fn the_dense_lu_gives_faers_solver_bits_and_solves() {
        let n = 40;
        let a = matrix(n);
        let b = Mat::<f64>::from_fn(n, 3, |i, j| (i as f64 * 0.37 + j as f64).sin());
        let mut x = b.clone();
        DenseLu::new(a.clone(), Par::Seq).solve_in_place(x.as_mut(), Par::Seq);
        faer::set_global_parallelism(Par::Seq);
        let reference = a.partial_piv_lu().solve(&b);
        for j in 0..3 {
            for i in 0..n {
                assert_eq!(x[(i, j)].to_bits(), reference[(i, j)].to_bits(), "({i}, {j})");
            }
        }
        let r = &a * &x - &b;
        let worst = (0..n)
            .flat_map(|i| (0..3).map(move |j| (i, j)))
            .map(|(i, j)| r[(i, j)].abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-12, "residual {worst}");
    }

    #[test]
    fn the_sparse_lu_gives_faers_solver_bits_and_solves() {
        let n = 60;
        let mut t = Vec::new();
        for i in 0..n {
            t.push(Triplet::new(i, i, 4.0 + (i % 5) as f64 * 0.1));
            if i + 1 < n {
                t.push(Triplet::new(i, i + 1, -1.0 + (i % 3) as f64 * 0.2));
                t.push(Triplet::new(i + 1, i, -0.7));
            }
            if i + 7 < n {
                t.push(Triplet::new(i + 7, i, 0.3));
            }
        }
        let a = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &t).unwrap();
        let b = Mat::<f64>::from_fn(n, 1, |i, _| (i as f64 * 0.21).cos());
        let sym = SparseSymbolic::new(a.symbolic()).unwrap();
        let lu = SparseLu::new(&sym, a.as_ref(), Par::Seq).unwrap();
        let mut x = b.clone();
        lu.solve_in_place(x.as_mut(), Par::Seq);
        faer::set_global_parallelism(Par::Seq);
        let fsym = faer::sparse::linalg::solvers::SymbolicLu::try_new(a.symbolic()).unwrap();
        let flu = faer::sparse::linalg::solvers::Lu::try_new_with_symbolic(fsym, a.as_ref()).unwrap();
        let mut reference = b.clone();
        flu.solve_in_place(reference.as_mut());
        for i in 0..n {
            assert_eq!(x[(i, 0)].to_bits(), reference[(i, 0)].to_bits(), "{i}");
        }
        let r = a.as_ref() * &x - &b;
        assert!((0..n).all(|i| r[(i, 0)].abs() < 1e-12));
        // a second matrix of the same pattern reuses the analysis
        let twice: Vec<_> = t.iter().map(|e| Triplet::new(e.row, e.col, 2.0 * e.val)).collect();
        let a2 = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &twice).unwrap();
        let mut y = b.clone();
        SparseLu::new(&sym, a2.as_ref(), Par::Seq).unwrap().solve_in_place(y.as_mut(), Par::Seq);
        assert!((0..n).all(|i| (2.0 * y[(i, 0)] - x[(i, 0)]).abs() < 1e-13));
    }
}

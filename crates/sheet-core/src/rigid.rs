//! Rigid-body hydrodynamics with the same kernels: the 6x6 resistance matrix of a set of
//! regularized point forces moving rigidly, and the rigid settling velocity of a sheet.
//! An independent check of the flexible solver (a stiff sheet must settle like this) and of
//! the kernels (a rigid disk's Stokes drag). Dense LU, so meant for N up to a few thousand.

use nalgebra::{DMatrix, DVector, Matrix6, Vector6};
use thiserror::Error;

use crate::kernels::Kernel;
use crate::vec3::{cross, sub, V3};

/// The mobility matrix could not be solved.
#[derive(Debug, Clone, Error, PartialEq)]
#[error("rigid-body solve failed: {0}")]
pub struct RigidError(pub String);

/// Dense 3N x 3N mobility matrix M with u = M F.
pub fn mobility_matrix(kernel: &Kernel, x: &[V3]) -> DMatrix<f64> {
    let n = x.len();
    let mut m = DMatrix::zeros(3 * n, 3 * n);
    for (a, xa) in x.iter().enumerate() {
        for (b, xb) in x.iter().enumerate() {
            let t = kernel.tensor(*xa, *xb);
            for i in 0..3 {
                for j in 0..3 {
                    m[(3 * a + i, 3 * b + j)] = t[i][j];
                }
            }
        }
    }
    m
}

/// Resistance matrix R with [F; T] = R [U; Omega] for rigid motion about `centre`, F the
/// total force and T the total torque the points exert on the fluid.
pub fn resistance(kernel: &Kernel, x: &[V3], centre: V3) -> Result<Matrix6<f64>, RigidError> {
    resistance_of(mobility_matrix(kernel, x), x, centre)
}

/// The resistance matrix (as [`resistance`]) of the points at `x` with the mobility `m`
/// (u = M F, 3N x 3N), such as a finer quadrature's (`Quadrature::mobility_matrix`).
pub fn resistance_of(m: DMatrix<f64>, x: &[V3], centre: V3) -> Result<Matrix6<f64>, RigidError> {
    let n = x.len();
    assert_eq!(m.nrows(), 3 * n, "a 3N x 3N mobility");
    let lu = m.lu();
    let mut r = Matrix6::zeros();
    for k in 0..6 {
        let mut u = DVector::zeros(3 * n);
        for (a, p) in x.iter().enumerate() {
            let v = if k < 3 {
                let mut e = [0.0; 3];
                e[k] = 1.0;
                e
            } else {
                let mut w = [0.0; 3];
                w[k - 3] = 1.0;
                cross(w, sub(*p, centre))
            };
            for i in 0..3 {
                u[3 * a + i] = v[i];
            }
        }
        let f = lu.solve(&u).ok_or_else(|| RigidError("singular mobility matrix".into()))?;
        let mut ft = [0.0; 6];
        for (a, p) in x.iter().enumerate() {
            let fa = [f[3 * a], f[3 * a + 1], f[3 * a + 2]];
            let ta = cross(sub(*p, centre), fa);
            for i in 0..3 {
                ft[i] += fa[i];
                ft[3 + i] += ta[i];
            }
        }
        for i in 0..6 {
            r[(i, k)] = ft[i];
        }
    }
    Ok(r)
}

/// Rigid settling: translational velocity U and angular velocity Omega of the points
/// moving rigidly under nodal forces `f` (about `centre`).
pub fn rigid_motion(kernel: &Kernel, x: &[V3], f: &[V3], centre: V3) -> Result<(V3, V3), RigidError> {
    rigid_motion_of(mobility_matrix(kernel, x), x, f, centre)
}

/// Rigid settling (as [`rigid_motion`]) with the mobility `m` of the points at `x`.
pub fn rigid_motion_of(m: DMatrix<f64>, x: &[V3], f: &[V3], centre: V3) -> Result<(V3, V3), RigidError> {
    let r = resistance_of(m, x, centre)?;
    let mut ft = Vector6::zeros();
    for (p, fa) in x.iter().zip(f) {
        let ta = cross(sub(*p, centre), *fa);
        for i in 0..3 {
            ft[i] += fa[i];
            ft[3 + i] += ta[i];
        }
    }
    let sol = r.lu().solve(&ft).ok_or_else(|| RigidError("singular resistance matrix".into()))?;
    Ok(([sol[0], sol[1], sol[2]], [sol[3], sol[4], sol[5]]))
}

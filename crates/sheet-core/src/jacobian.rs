//! The approximate Jacobian of a scene's velocity, the linearly implicit integrator's
//! preconditioner:
//! J = M(x) H(x), where M is the mobility (the fluid kernel's 3 x 3 blocks, dense) and
//! H = dF/dx the derivative of the local forces (membrane, bending, wall repulsion),
//! sparse. Left out, as a W-method allows: the change of M with x, and self-repulsion
//! (non-local, and soft). The stiff eigenvalues are those of M H.
//!
//! H comes from forward differences of the local forces, several columns at once: nodes
//! whose supports (the nodes their position moves the force of) are disjoint share a
//! colour and are moved together, so a 25 x 25 sheet needs 3 x 18 force evaluations instead
//! of 3 x 625 (18 colours, tested). M is assembled from the kernel's blocks once per unordered pair
//! (reciprocity: the block of (j, i) is the transpose of that of (i, j), for the Stokeslet
//! and the Blakelet alike). Every entry is computed in an order fixed by the mesh alone,
//! so the bits do not depend on the thread count.

use std::collections::BTreeSet;

use rayon::prelude::*;

use crate::error::RhsError;
use crate::forces::ForceTerm;
use crate::forces::Terms;
use crate::mesh::Mesh;
use crate::vec3::V3;
use crate::Kernel;

/// The colouring of a mesh for the finite differences of H, and the scratch of the
/// assembly (kept: a 3n x 3n matrix is not worth allocating and zeroing each time).
#[derive(Debug, Clone)]
pub struct Plan {
    /// support[i]: the nodes whose local force depends on node i (i included), ascending.
    support: Vec<Vec<usize>>,
    /// Groups of nodes with pairwise disjoint supports.
    colours: Vec<Vec<usize>>,
    /// M, column-major.
    m: Vec<f64>,
    /// The kernel's blocks (i, j >= i), row after row.
    upper: Vec<[[f64; 3]; 3]>,
}

impl Plan {
    /// The supports (from the triangles and the bending hinges) and a greedy colouring.
    pub fn new(mesh: &Mesh) -> Plan {
        let n = mesh.nodes();
        let mut sets: Vec<BTreeSet<usize>> = vec![BTreeSet::new(); n];
        let mut join = |nodes: &[usize]| {
            for &a in nodes {
                for &b in nodes {
                    sets[a].insert(b);
                }
            }
        };
        for t in &mesh.triangles {
            join(t);
        }
        for h in &mesh.hinges {
            let mut nodes: Vec<usize> =
                mesh.triangles[h.t1].iter().chain(&mesh.triangles[h.t2]).copied().collect();
            nodes.sort_unstable();
            nodes.dedup();
            join(&nodes);
        }
        for (i, s) in sets.iter_mut().enumerate() {
            s.insert(i);
        }
        let support: Vec<Vec<usize>> = sets.into_iter().map(|s| s.into_iter().collect()).collect();
        // i and j may share a colour unless some node's force depends on both
        let mut colour = vec![usize::MAX; n];
        let mut colours: Vec<Vec<usize>> = Vec::new();
        for i in 0..n {
            let mut used = BTreeSet::new();
            for &k in &support[i] {
                for &j in &support[k] {
                    if colour[j] != usize::MAX {
                        used.insert(colour[j]);
                    }
                }
            }
            let c = (0..).find(|c| !used.contains(c)).expect("a free colour");
            if c == colours.len() {
                colours.push(Vec::new());
            }
            colours[c].push(i);
            colour[i] = c;
        }
        Plan { support, colours, m: Vec::new(), upper: Vec::new() }
    }

    /// Number of colours (force evaluations per direction).
    pub fn colours(&self) -> usize {
        self.colours.len()
    }
}

/// The forces that enter H: membrane, bending and wall repulsion.
fn local_forces(terms: &mut Terms, x: &[V3], out: &mut [V3]) -> Result<(), RhsError> {
    for f in out.iter_mut() {
        *f = [0.0; 3];
    }
    terms.membrane.add_forces(x, out)?;
    terms.bending.add_forces(x, out)?;
    // (a repulsion of the centre of mass couples every node: not local, left out of H; the
    // W-method stays consistent with any approximate Jacobian)
    if let Some(w) = terms.wall_repulsion.as_mut().filter(|w| !w.on_the_centre()) {
        w.add_forces(x, out)?;
    }
    Ok(())
}

/// H as columns: for column (node i, direction d), the 3-vectors dF_k/dx_{i,d} for the
/// nodes k of i's support, in the support's order.
fn local_hessian(plan: &Plan, terms: &mut Terms, x: &[V3]) -> Result<Vec<Vec<V3>>, RhsError> {
    let n = x.len();
    let mut f0 = vec![[0.0; 3]; n];
    local_forces(terms, x, &mut f0)?;
    let mut f1 = vec![[0.0; 3]; n];
    let mut xp = x.to_vec();
    let mut cols: Vec<Vec<V3>> = vec![Vec::new(); 3 * n];
    for group in &plan.colours {
        for d in 0..3 {
            for &i in group {
                xp[i][d] = x[i][d] + step(x[i][d]);
            }
            local_forces(terms, &xp, &mut f1)?;
            for &i in group {
                let h = xp[i][d] - x[i][d];
                cols[3 * i + d] = plan.support[i]
                    .iter()
                    .map(|&k| std::array::from_fn(|c| (f1[k][c] - f0[k][c]) / h))
                    .collect();
                xp[i][d] = x[i][d];
            }
        }
    }
    Ok(cols)
}

/// The forward-difference step for a coordinate of size `v`.
fn step(v: f64) -> f64 {
    let h = f64::EPSILON.sqrt() * v.abs().max(1.0);
    // a step that is exactly representable as the difference it makes
    (v + h) - v
}

/// out += a * x (the compiler keeps the same operations on every vector width: one
/// multiply and one add per element, never fused).
#[multiversion::multiversion(targets("x86_64+avx512f", "x86_64+avx2+fma", "aarch64+neon"))]
fn axpy(a: f64, x: &[f64], out: &mut [f64]) {
    for (o, v) in out.iter_mut().zip(x) {
        *o += a * v;
    }
}

/// Writes J = M H (column-major, 3n x 3n) into `jac`.
pub fn jacobian(
    plan: &mut Plan,
    kernel: &Kernel,
    terms: &mut Terms,
    x: &[V3],
    jac: &mut [f64],
) -> Result<(), RhsError> {
    let n = x.len();
    let dim = 3 * n;
    assert_eq!(jac.len(), dim * dim);
    let cols = local_hessian(plan, terms, x)?;
    // M's blocks, column-major dim x dim: block (i, j) is the velocity at x_i per unit
    // force at x_j; the upper triangle by the kernel, the lower by reciprocity
    plan.upper.resize(n * (n + 1) / 2, [[0.0; 3]; 3]);
    let mut rows: Vec<(usize, &mut [[[f64; 3]; 3]])> = Vec::with_capacity(n);
    let mut rest = plan.upper.as_mut_slice();
    for i in 0..n {
        let (row, tail) = rest.split_at_mut(n - i);
        rows.push((i, row));
        rest = tail;
    }
    rows.into_par_iter().for_each(|(i, row)| {
        for (o, b) in row.iter_mut().enumerate() {
            *b = kernel.tensor(x[i], x[i + o]);
        }
    });
    plan.m.resize(dim * dim, 0.0);
    let m = &mut plan.m;
    let mut k = 0;
    for i in 0..n {
        for j in i..n {
            let b = &plan.upper[k];
            k += 1;
            for r in 0..3 {
                for c in 0..3 {
                    m[(3 * j + c) * dim + 3 * i + r] = b[r][c];
                    m[(3 * i + c) * dim + 3 * j + r] = b[c][r];
                }
            }
        }
    }
    let m = &plan.m;
    // J's column (i, d) = sum over the support's nodes k of M's columns of k times H
    jac.par_chunks_mut(dim).enumerate().for_each(|(col, out)| {
        out.fill(0.0);
        let i = col / 3;
        for (&k, h) in plan.support[i].iter().zip(&cols[col]) {
            for (c, &hk) in h.iter().enumerate() {
                if hk != 0.0 {
                    axpy(hk, &m[(3 * k + c) * dim..(3 * k + c + 1) * dim], out);
                }
            }
        }
    });
    Ok(())
}

/// A sparse approximation of J: D H, where D holds each node's own 3 x 3 mobility block
/// (the kernel at r = 0: the regularized self-mobility, with the wall's image beside the
/// wall) and H is as in [`jacobian`]; as (row, column, value) triplets, column by column.
pub fn local_jacobian(
    plan: &mut Plan,
    kernel: &Kernel,
    terms: &mut Terms,
    x: &[V3],
    out: &mut Vec<(usize, usize, f64)>,
) -> Result<(), RhsError> {
    let cols = local_hessian(plan, terms, x)?;
    let own: Vec<[[f64; 3]; 3]> = x.iter().map(|p| kernel.tensor(*p, *p)).collect();
    out.clear();
    for (col, h_col) in cols.iter().enumerate() {
        let i = col / 3;
        for (&k, h) in plan.support[i].iter().zip(h_col) {
            for r in 0..3 {
                let v: f64 = (0..3).map(|c| own[k][r][c] * h[c]).sum();
                out.push((3 * k + r, col, v));
            }
        }
    }
    Ok(())
}

//! Dihedral bending (docs/MODEL-CHOICES.md section 4): E_b = k_b sum over interior edges of
//! (1 - n1 . n2), k_b = ratio * K_B with K_B = 1/E_G (the paper's ratio is 1.03).
//! B = sum (1 - n1 . n2) is the wrinkling parameter, so E_b = k_b B.

use std::ops::Range;

use multiversion::multiversion;

use super::{Edges, ForceTerm};
use crate::error::RhsError;
use crate::mesh::{Hinge, Mesh};
use crate::vec3::{add_to, cross, dot, norm, scale, sub, V3};

/// Dihedral bending energy over the interior edges of the mesh.
#[derive(Debug, Clone)]
pub struct Bending {
    k_b: f64,
    triangles: Vec<[usize; 3]>,
    hinges: Vec<Hinge>,
    /// The edges and scratch of `add_forces`.
    scratch: (Edges, BendingScratch),
}

impl Bending {
    /// Bending with dihedral constant `k_b`.
    pub fn new(mesh: &Mesh, k_b: f64) -> Bending {
        Bending {
            k_b,
            triangles: mesh.triangles.clone(),
            hinges: mesh.hinges.clone(),
            scratch: Default::default(),
        }
    }

    /// The dihedral constant k_b.
    pub fn k_b(&self) -> f64 {
        self.k_b
    }

    /// The energy given to each triangle (in the mesh's triangle order): each hinge's
    /// k_b (1 - n1 . n2) split equally between its two triangles; they sum to the energy.
    pub fn triangle_energies(&self, x: &[V3]) -> Vec<f64> {
        let mut out = vec![0.0; self.triangles.len()];
        for h in &self.hinges {
            let (n1, l1) = normal(self.triangles[h.t1], x);
            let (n2, l2) = normal(self.triangles[h.t2], x);
            let e = 0.5 * self.k_b * (1.0 - dot(n1, n2) / (l1 * l2));
            out[h.t1] += e;
            out[h.t2] += e;
        }
        out
    }
}

#[inline(always)]
fn normal(t: [usize; 3], x: &[V3]) -> (V3, f64) {
    let nn = cross(sub(x[t[1]], x[t[0]]), sub(x[t[2]], x[t[0]]));
    (nn, norm(nn))
}

/// The wrinkling parameter B = sum over interior edges of (1 - cos theta).
pub fn wrinkling(mesh: &Mesh, x: &[V3]) -> f64 {
    mesh.hinges
        .iter()
        .map(|h| {
            let (n1, l1) = normal(mesh.triangles[h.t1], x);
            let (n2, l2) = normal(mesh.triangles[h.t2], x);
            1.0 - dot(n1, n2) / (l1 * l2)
        })
        .sum()
}

impl ForceTerm for Bending {
    fn name(&self) -> &'static str {
        "bending"
    }

    fn energy(&self, x: &[V3]) -> f64 {
        self.k_b
            * self
                .hinges
                .iter()
                .map(|h| {
                    let (n1, l1) = normal(self.triangles[h.t1], x);
                    let (n2, l2) = normal(self.triangles[h.t2], x);
                    1.0 - dot(n1, n2) / (l1 * l2)
                })
                .sum::<f64>()
    }

    fn add_forces(&mut self, x: &[V3], f: &mut [V3]) -> Result<(), RhsError> {
        let all = 0..self.triangles.len();
        let (mut edges, mut scratch) = std::mem::take(&mut self.scratch);
        edges.gather(&self.triangles, x, all.clone());
        self.add_forces_of(x, &edges, all.clone(), 0..self.hinges.len(), all, &mut scratch, f);
        self.scratch = (edges, scratch);
        Ok(())
    }
}

/// Bending's per-triangle scratch: the unit normals (an array per component) with k_b over
/// the unnormalised normal's length, and the gradients with respect to the unnormalised
/// normals.
#[derive(Debug, Clone, Default)]
pub(crate) struct BendingScratch {
    normals: [Vec<f64>; 3],
    kb_over_l: Vec<f64>,
    grads: Vec<V3>,
}

impl Bending {
    /// Adds the forces of the triangles `tris` to their nodes, from the gradients of the
    /// hinges `hinges`, from the normals of the triangles `near`, from their `edges`.
    /// `hinges` must hold every hinge of a triangle in `tris`, and `near` both triangles of
    /// every hinge in `hinges`. That is the whole bending force on every node all of whose
    /// triangles are in `tris`: `add_forces` takes all, `LocalForces` a share's.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn add_forces_of(
        &self,
        x: &[V3],
        edges: &Edges,
        near: Range<usize>,
        hinges: Range<usize>,
        tris: Range<usize>,
        scratch: &mut BendingScratch,
        f: &mut [V3],
    ) {
        let BendingScratch { normals, kb_over_l, grads } = scratch;
        for v in normals.iter_mut().chain([&mut *kb_over_l]) {
            v.resize(self.triangles.len(), 0.0);
        }
        grads.resize(self.triangles.len(), [0.0; 3]);
        let r = near.clone();
        let [nx, ny, nz] = normals;
        unit_normals(
            self.k_b,
            [&edges.e1[0][r.clone()], &edges.e1[1][r.clone()], &edges.e1[2][r.clone()]],
            [&edges.e2[0][r.clone()], &edges.e2[1][r.clone()], &edges.e2[2][r.clone()]],
            [&mut nx[r.clone()], &mut ny[r.clone()], &mut nz[r.clone()]],
            &mut kb_over_l[r.clone()],
        );
        // a triangle's force is linear in the gradient with respect to its normal: the
        // hinges' gradients are summed per triangle first (in hinge order), so that each
        // triangle's three cross products are taken once, not once per hinge
        grads[r].fill([0.0; 3]);
        for h in &self.hinges[hinges] {
            let (n1, n2) = ([nx[h.t1], ny[h.t1], nz[h.t1]], [nx[h.t2], ny[h.t2], nz[h.t2]]);
            let c = dot(n1, n2);
            add_to(&mut grads[h.t1], scale(kb_over_l[h.t1], sub(n2, scale(c, n1))));
            add_to(&mut grads[h.t2], scale(kb_over_l[h.t2], sub(n1, scale(c, n2))));
        }
        for k in tris {
            let (t, g) = (self.triangles[k], grads[k]);
            let (a, b, cc) = (x[t[0]], x[t[1]], x[t[2]]);
            add_to(&mut f[t[0]], cross(sub(b, cc), g));
            add_to(&mut f[t[1]], cross(sub(cc, a), g));
            add_to(&mut f[t[2]], cross(sub(a, b), g));
        }
    }

    /// The triangles (in mesh order).
    pub(crate) fn triangles(&self) -> &[[usize; 3]] {
        &self.triangles
    }

    /// The hinges (in mesh order).
    pub(crate) fn hinges(&self) -> &[Hinge] {
        &self.hinges
    }
}

/// Each triangle's unit normal and k_b over its unnormalised normal's length (the
/// arithmetic of `normal`, lane by lane).
#[multiversion(targets("x86_64+avx512f+avx512dq", "x86_64+avx2+fma", "aarch64+neon"))]
fn unit_normals(k_b: f64, e1: [&[f64]; 3], e2: [&[f64]; 3], n: [&mut [f64]; 3], kb_over_l: &mut [f64]) {
    let len = kb_over_l.len();
    let ([ax, ay, az], [bx, by, bz]) = (e1.map(|v| &v[..len]), e2.map(|v| &v[..len]));
    let [nx, ny, nz] = n;
    let (nx, ny, nz) = (&mut nx[..len], &mut ny[..len], &mut nz[..len]);
    for k in 0..len {
        let nn = cross([ax[k], ay[k], az[k]], [bx[k], by[k], bz[k]]);
        let l = norm(nn);
        let s = 1.0 / l;
        nx[k] = s * nn[0];
        ny[k] = s * nn[1];
        nz[k] = s * nn[2];
        kb_over_l[k] = k_b / l;
    }
}

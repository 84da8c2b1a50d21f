//! Dihedral bending (MODEL-NOTES section 4): E_b = k_b sum over interior edges of
//! (1 - n1 . n2), k_b = ratio * K_B with K_B = 1/E_G (the paper's ratio is 1.03).
//! B = sum (1 - n1 . n2) is the wrinkling parameter, so E_b = k_b B.

use super::ForceTerm;
use crate::error::RhsError;
use crate::mesh::{Hinge, Mesh};
use crate::vec3::{add_to, cross, dot, norm, scale, sub, V3};

/// Dihedral bending energy over the interior edges of the mesh.
#[derive(Debug, Clone)]
pub struct Bending {
    k_b: f64,
    triangles: Vec<[usize; 3]>,
    hinges: Vec<Hinge>,
    /// Scratch: unit normals and the lengths of the unnormalised ones, per triangle.
    normals: Vec<(V3, f64)>,
    /// Scratch: per triangle, the sum over its hinges of dE/dn (the unnormalised normal).
    grads: Vec<V3>,
}

impl Bending {
    /// Bending with dihedral constant `k_b`.
    pub fn new(mesh: &Mesh, k_b: f64) -> Bending {
        Bending {
            k_b,
            triangles: mesh.triangles.clone(),
            hinges: mesh.hinges.clone(),
            normals: vec![([0.0; 3], 0.0); mesh.triangles.len()],
            grads: vec![[0.0; 3]; mesh.triangles.len()],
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
        let (mut normals, mut grads) = (std::mem::take(&mut self.normals), std::mem::take(&mut self.grads));
        self.add_forces_of(x, all.clone(), 0..self.hinges.len(), all, &mut normals, &mut grads, f);
        (self.normals, self.grads) = (normals, grads);
        Ok(())
    }
}

impl Bending {
    /// Adds the forces of the triangles `tris` to their nodes, from the gradients of the
    /// hinges `hinges`, from the normals of the triangles `near` (all ascending; `near`
    /// holds `tris` and both triangles of every listed hinge, and the hinges every hinge
    /// of a listed triangle). That is the whole bending force on every node all of whose
    /// triangles are listed: `add_forces` lists all, `LocalForces` a share's.
    /// `normals` and `grads` are scratch, one entry per triangle.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn add_forces_of(
        &self,
        x: &[V3],
        near: impl Iterator<Item = usize> + Clone,
        hinges: impl Iterator<Item = usize>,
        tris: impl Iterator<Item = usize>,
        normals: &mut [(V3, f64)],
        grads: &mut [V3],
        f: &mut [V3],
    ) {
        for k in near.clone() {
            let (nn, l) = normal(self.triangles[k], x);
            normals[k] = (scale(1.0 / l, nn), l);
        }
        // a triangle's force is linear in the gradient with respect to its normal: the
        // hinges' gradients are summed per triangle first (in hinge order), so that each
        // triangle's three cross products are taken once, not once per hinge
        for k in near {
            grads[k] = [0.0; 3];
        }
        for h in hinges.map(|k| &self.hinges[k]) {
            let (n1, l1) = normals[h.t1];
            let (n2, l2) = normals[h.t2];
            let c = dot(n1, n2);
            add_to(&mut grads[h.t1], scale(self.k_b / l1, sub(n2, scale(c, n1))));
            add_to(&mut grads[h.t2], scale(self.k_b / l2, sub(n1, scale(c, n2))));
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

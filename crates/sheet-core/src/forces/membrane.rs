//! Neo-Hookean constant-strain-triangle membrane (MODEL-NOTES section 3):
//! W = (G/2)(tr C + 1/det C - 3) per unit rest area, G = 1/Ca in units of Delta_rho g h0 a.

use super::ForceTerm;
use crate::error::RhsError;
use crate::mesh::Mesh;
use crate::vec3::{add_to, dot, scale, sub, sub_from, V3};

/// Per-triangle rest data of the membrane.
#[derive(Debug, Clone)]
pub struct Membrane {
    shear_modulus: f64,
    triangles: Vec<[usize; 3]>,
    /// D0^-1 (2x2, row-major) of each triangle's reference edge matrix.
    dinv: Vec<[[f64; 2]; 2]>,
    /// Reference area of each triangle.
    area0: Vec<f64>,
}

/// The deformation of one triangle: F = d D0^-1 as two 3-vectors (its columns), and C = F^T F.
struct Strain {
    f0: V3,
    f1: V3,
    c00: f64,
    c01: f64,
    c11: f64,
    det: f64,
}

impl Membrane {
    /// Builds the membrane of `mesh` with 2-D shear modulus `shear_modulus` (= 1/Ca).
    pub fn new(mesh: &Mesh, shear_modulus: f64) -> Membrane {
        let mut dinv = Vec::with_capacity(mesh.triangles.len());
        let mut area0 = Vec::with_capacity(mesh.triangles.len());
        for t in &mesh.triangles {
            let (p1, p2, p3) = (mesh.rest[t[0]], mesh.rest[t[1]], mesh.rest[t[2]]);
            let d = [[p2[0] - p1[0], p3[0] - p1[0]], [p2[1] - p1[1], p3[1] - p1[1]]];
            let det = d[0][0] * d[1][1] - d[0][1] * d[1][0];
            dinv.push([[d[1][1] / det, -d[0][1] / det], [-d[1][0] / det, d[0][0] / det]]);
            area0.push(det.abs() / 2.0);
        }
        Membrane { shear_modulus, triangles: mesh.triangles.clone(), dinv, area0 }
    }

    #[inline(always)]
    fn strain(&self, k: usize, x: &[V3]) -> Strain {
        let t = self.triangles[k];
        let e1 = sub(x[t[1]], x[t[0]]);
        let e2 = sub(x[t[2]], x[t[0]]);
        let di = self.dinv[k];
        let f0 = [
            e1[0] * di[0][0] + e2[0] * di[1][0],
            e1[1] * di[0][0] + e2[1] * di[1][0],
            e1[2] * di[0][0] + e2[2] * di[1][0],
        ];
        let f1 = [
            e1[0] * di[0][1] + e2[0] * di[1][1],
            e1[1] * di[0][1] + e2[1] * di[1][1],
            e1[2] * di[0][1] + e2[2] * di[1][1],
        ];
        let (c00, c01, c11) = (dot(f0, f0), dot(f0, f1), dot(f1, f1));
        Strain { f0, f1, c00, c01, c11, det: c00 * c11 - c01 * c01 }
    }

    /// The rest area of each triangle (in the mesh's triangle order).
    pub fn rest_areas(&self) -> &[f64] {
        &self.area0
    }

    /// The energy of each triangle (in the mesh's triangle order); they sum to the energy.
    pub fn triangle_energies(&self, x: &[V3]) -> Vec<f64> {
        (0..self.triangles.len())
            .map(|k| {
                let s = self.strain(k, x);
                self.area0[k] * 0.5 * self.shear_modulus * (s.c00 + s.c11 + 1.0 / s.det - 3.0)
            })
            .collect()
    }

    /// Largest principal in-plane strain |lambda - 1| over all triangles.
    pub fn max_strain(&self, x: &[V3]) -> f64 {
        (0..self.triangles.len())
            .map(|k| {
                let s = self.strain(k, x);
                let tr = s.c00 + s.c11;
                let disc = ((s.c00 - s.c11).powi(2) + 4.0 * s.c01 * s.c01).sqrt();
                let l1 = ((tr + disc) / 2.0).sqrt();
                let l2 = ((tr - disc) / 2.0).max(0.0).sqrt();
                (l1 - 1.0).abs().max((l2 - 1.0).abs())
            })
            .fold(0.0, f64::max)
    }
}

impl ForceTerm for Membrane {
    fn name(&self) -> &'static str {
        "membrane"
    }

    fn energy(&self, x: &[V3]) -> f64 {
        self.triangle_energies(x).iter().sum()
    }

    fn add_forces(&mut self, x: &[V3], f: &mut [V3]) -> Result<(), RhsError> {
        self.add_forces_of(x, 0..self.triangles.len(), f)
    }
}

impl Membrane {
    /// Adds the forces of the triangles `tris` (ascending) to their nodes: the whole
    /// membrane's forces on every node all of whose triangles are listed (`add_forces`
    /// lists all; `LocalForces` a share's). The first degenerate triangle listed is the
    /// error.
    pub(crate) fn add_forces_of(
        &self,
        x: &[V3],
        tris: impl Iterator<Item = usize>,
        f: &mut [V3],
    ) -> Result<(), RhsError> {
        let g = self.shear_modulus;
        for k in tris {
            let s = self.strain(k, x);
            if !(s.det > 0.0) {
                return Err(RhsError::DegenerateTriangle { triangle: k, det_c: s.det });
            }
            // P = G (F - F C^-1 / det C), C^-1 = [[c11, -c01], [-c01, c00]] / det C
            let inv_det2 = 1.0 / (s.det * s.det);
            let m00 = s.c11 * inv_det2;
            let m01 = -s.c01 * inv_det2;
            let m11 = s.c00 * inv_det2;
            let p0 = scale(
                g,
                sub(
                    s.f0,
                    [
                        s.f0[0] * m00 + s.f1[0] * m01,
                        s.f0[1] * m00 + s.f1[1] * m01,
                        s.f0[2] * m00 + s.f1[2] * m01,
                    ],
                ),
            );
            let p1 = scale(
                g,
                sub(
                    s.f1,
                    [
                        s.f0[0] * m01 + s.f1[0] * m11,
                        s.f0[1] * m01 + s.f1[1] * m11,
                        s.f0[2] * m01 + s.f1[2] * m11,
                    ],
                ),
            );
            // [f2, f3] = -A0 P D0^-T
            let a0 = self.area0[k];
            let di = self.dinv[k];
            let f2 = scale(
                -a0,
                [
                    p0[0] * di[0][0] + p1[0] * di[0][1],
                    p0[1] * di[0][0] + p1[1] * di[0][1],
                    p0[2] * di[0][0] + p1[2] * di[0][1],
                ],
            );
            let f3 = scale(
                -a0,
                [
                    p0[0] * di[1][0] + p1[0] * di[1][1],
                    p0[1] * di[1][0] + p1[1] * di[1][1],
                    p0[2] * di[1][0] + p1[2] * di[1][1],
                ],
            );
            let t = self.triangles[k];
            sub_from(&mut f[t[0]], f2);
            sub_from(&mut f[t[0]], f3);
            add_to(&mut f[t[1]], f2);
            add_to(&mut f[t[2]], f3);
        }
        Ok(())
    }
}

//! Neo-Hookean constant-strain-triangle membrane (docs/MODEL-CHOICES.md section 3):
//! W = (G/2)(tr C + 1/det C - 3) per unit rest area, G = 1/Ca in units of Delta_rho g h0 a.

use std::ops::Range;

use multiversion::multiversion;

use super::{Edges, ForceTerm};
use crate::error::RhsError;
use crate::mesh::Mesh;
use crate::vec3::{add_to, dot, scale, sub, sub_from, V3};

/// Per-triangle rest data of the membrane.
#[derive(Debug, Clone)]
pub struct Membrane {
    shear_modulus: f64,
    triangles: Vec<[usize; 3]>,
    /// D0^-1 (2x2) of each triangle's reference edge matrix, an array per entry:
    /// (0,0), (0,1), (1,0), (1,1).
    dinv: [Vec<f64>; 4],
    /// Reference area of each triangle.
    area0: Vec<f64>,
    /// The edges and scratch of `add_forces`.
    scratch: (Edges, MembraneScratch),
}

/// The deformation of one triangle: C = F^T F with F = d D0^-1.
struct Strain {
    c00: f64,
    c01: f64,
    c11: f64,
    det: f64,
}

impl Membrane {
    /// Builds the membrane of `mesh` with 2-D shear modulus `shear_modulus` (= 1/Ca).
    pub fn new(mesh: &Mesh, shear_modulus: f64) -> Membrane {
        let mut dinv: [Vec<f64>; 4] = Default::default();
        let mut area0 = Vec::with_capacity(mesh.triangles.len());
        for t in &mesh.triangles {
            let (p1, p2, p3) = (mesh.rest[t[0]], mesh.rest[t[1]], mesh.rest[t[2]]);
            let d = [[p2[0] - p1[0], p3[0] - p1[0]], [p2[1] - p1[1], p3[1] - p1[1]]];
            let det = d[0][0] * d[1][1] - d[0][1] * d[1][0];
            for (v, e) in dinv.iter_mut().zip([d[1][1] / det, -d[0][1] / det, -d[1][0] / det, d[0][0] / det])
            {
                v.push(e);
            }
            area0.push(det.abs() / 2.0);
        }
        Membrane {
            shear_modulus,
            triangles: mesh.triangles.clone(),
            dinv,
            area0,
            scratch: Default::default(),
        }
    }

    #[inline(always)]
    fn strain(&self, k: usize, x: &[V3]) -> Strain {
        let t = self.triangles[k];
        let e1 = sub(x[t[1]], x[t[0]]);
        let e2 = sub(x[t[2]], x[t[0]]);
        let di = [[self.dinv[0][k], self.dinv[1][k]], [self.dinv[2][k], self.dinv[3][k]]];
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
        Strain { c00, c01, c11, det: c00 * c11 - c01 * c01 }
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
        let all = 0..self.triangles.len();
        let (mut edges, mut scratch) = std::mem::take(&mut self.scratch);
        edges.gather(&self.triangles, x, all.clone());
        let r = self.add_forces_of(&edges, all, &mut scratch, f);
        self.scratch = (edges, scratch);
        r
    }
}

/// The membrane's per-triangle scratch: each triangle's forces on its second and third
/// nodes (its first gets minus their sum) and det C.
#[derive(Debug, Clone, Default)]
pub(crate) struct MembraneScratch {
    f2: [Vec<f64>; 3],
    f3: [Vec<f64>; 3],
    det: Vec<f64>,
}

impl Membrane {
    /// Adds the forces of the triangles `tris` to their nodes, from their `edges`: the whole
    /// membrane's forces on every node all of whose triangles are in `tris` (`add_forces`
    /// takes all; `LocalForces` a share's). The first degenerate triangle is the error.
    pub(crate) fn add_forces_of(
        &self,
        edges: &Edges,
        tris: Range<usize>,
        scratch: &mut MembraneScratch,
        f: &mut [V3],
    ) -> Result<(), RhsError> {
        let MembraneScratch { f2, f3, det } = scratch;
        for v in f2.iter_mut().chain(f3.iter_mut()).chain([&mut *det]) {
            v.resize(self.triangles.len(), 0.0);
        }
        let r = tris.clone();
        let [d00, d01, d10, d11] = &self.dinv;
        let [f2x, f2y, f2z] = f2;
        let [f3x, f3y, f3z] = f3;
        triangle_forces(
            self.shear_modulus,
            [&d00[r.clone()], &d01[r.clone()], &d10[r.clone()], &d11[r.clone()]],
            &self.area0[r.clone()],
            [&edges.e1[0][r.clone()], &edges.e1[1][r.clone()], &edges.e1[2][r.clone()]],
            [&edges.e2[0][r.clone()], &edges.e2[1][r.clone()], &edges.e2[2][r.clone()]],
            [&mut f2x[r.clone()], &mut f2y[r.clone()], &mut f2z[r.clone()]],
            [&mut f3x[r.clone()], &mut f3y[r.clone()], &mut f3z[r.clone()]],
            &mut det[r.clone()],
        );
        for k in tris {
            if !(det[k] > 0.0) {
                return Err(RhsError::DegenerateTriangle { triangle: k, det_c: det[k] });
            }
            let t = self.triangles[k];
            let (a, b) = ([f2x[k], f2y[k], f2z[k]], [f3x[k], f3y[k], f3z[k]]);
            sub_from(&mut f[t[0]], a);
            sub_from(&mut f[t[0]], b);
            add_to(&mut f[t[1]], a);
            add_to(&mut f[t[2]], b);
        }
        Ok(())
    }

    /// The triangles (in mesh order).
    pub(crate) fn triangles(&self) -> &[[usize; 3]] {
        &self.triangles
    }
}

/// Each triangle's forces on its second and third nodes, [f2, f3] = -A0 P D0^-T with
/// P = G (F - F C^-1 / det C), and det C (the arithmetic of `strain`, lane by lane).
#[allow(clippy::too_many_arguments)]
#[multiversion(targets("x86_64+avx512f+avx512dq", "x86_64+avx2+fma", "aarch64+neon"))]
fn triangle_forces(
    g: f64,
    di: [&[f64]; 4],
    a0: &[f64],
    e1: [&[f64]; 3],
    e2: [&[f64]; 3],
    f2: [&mut [f64]; 3],
    f3: [&mut [f64]; 3],
    det: &mut [f64],
) {
    let n = det.len();
    let [d00, d01, d10, d11] = di.map(|v| &v[..n]);
    let (a0, [e1x, e1y, e1z], [e2x, e2y, e2z]) = (&a0[..n], e1.map(|v| &v[..n]), e2.map(|v| &v[..n]));
    let [f2x, f2y, f2z] = f2;
    let [f3x, f3y, f3z] = f3;
    let (f2x, f2y, f2z, f3x, f3y, f3z) =
        (&mut f2x[..n], &mut f2y[..n], &mut f2z[..n], &mut f3x[..n], &mut f3y[..n], &mut f3z[..n]);
    for k in 0..n {
        let f0 = [
            e1x[k] * d00[k] + e2x[k] * d10[k],
            e1y[k] * d00[k] + e2y[k] * d10[k],
            e1z[k] * d00[k] + e2z[k] * d10[k],
        ];
        let f1 = [
            e1x[k] * d01[k] + e2x[k] * d11[k],
            e1y[k] * d01[k] + e2y[k] * d11[k],
            e1z[k] * d01[k] + e2z[k] * d11[k],
        ];
        let (c00, c01, c11) = (dot(f0, f0), dot(f0, f1), dot(f1, f1));
        let dt = c00 * c11 - c01 * c01;
        // P = G (F - F C^-1 / det C), C^-1 = [[c11, -c01], [-c01, c00]] / det C
        let inv_det2 = 1.0 / (dt * dt);
        let m00 = c11 * inv_det2;
        let m01 = -c01 * inv_det2;
        let m11 = c00 * inv_det2;
        let p0 = scale(
            g,
            sub(f0, [f0[0] * m00 + f1[0] * m01, f0[1] * m00 + f1[1] * m01, f0[2] * m00 + f1[2] * m01]),
        );
        let p1 = scale(
            g,
            sub(f1, [f0[0] * m01 + f1[0] * m11, f0[1] * m01 + f1[1] * m11, f0[2] * m01 + f1[2] * m11]),
        );
        // [f2, f3] = -A0 P D0^-T
        let a = -a0[k];
        f2x[k] = a * (p0[0] * d00[k] + p1[0] * d01[k]);
        f2y[k] = a * (p0[1] * d00[k] + p1[1] * d01[k]);
        f2z[k] = a * (p0[2] * d00[k] + p1[2] * d01[k]);
        f3x[k] = a * (p0[0] * d10[k] + p1[0] * d11[k]);
        f3y[k] = a * (p0[1] * d10[k] + p1[1] * d11[k]);
        f3z[k] = a * (p0[2] * d10[k] + p1[2] * d11[k]);
        det[k] = dt;
    }
}

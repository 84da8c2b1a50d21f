//! Body force: F_i = A_i g_hat with A_i the Voronoi area of node i at rest (weight per unit
//! area is 1 in these units, so the total weight is 4). Energy U = -sum A_i g_hat . x_i.

use super::ForceTerm;
use crate::error::RhsError;
use crate::mesh::Mesh;
use crate::vec3::{add_to, dot, scale, V3};

/// Uniform gravity (or centrifugal force) along a unit direction.
#[derive(Debug, Clone)]
pub struct Gravity {
    g_hat: V3,
    areas: Vec<f64>,
}

impl Gravity {
    /// Gravity along the unit vector `g_hat`.
    pub fn new(mesh: &Mesh, g_hat: V3) -> Gravity {
        Gravity { g_hat, areas: mesh.areas.clone() }
    }
}

impl ForceTerm for Gravity {
    fn name(&self) -> &'static str {
        "gravity"
    }

    fn energy(&self, x: &[V3]) -> f64 {
        -self.areas.iter().zip(x).map(|(a, p)| a * dot(self.g_hat, *p)).sum::<f64>()
    }

    fn add_forces(&mut self, _x: &[V3], f: &mut [V3]) -> Result<(), RhsError> {
        self.add_forces_of(0..self.areas.len(), f);
        Ok(())
    }
}

impl Gravity {
    /// Adds the forces on the nodes `nodes` to `f`.
    pub(crate) fn add_forces_of(&self, nodes: std::ops::Range<usize>, f: &mut [V3]) {
        for (fi, a) in f[nodes.clone()].iter_mut().zip(&self.areas[nodes]) {
            add_to(fi, scale(*a, self.g_hat));
        }
    }
}

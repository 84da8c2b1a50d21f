//! `Terms`: the force terms a scene includes, summed in one fixed order.

use crate::error::RhsError;
use crate::forces::{Bending, ForceTerm, Gravity, Membrane, SelfRepulsion, WallRepulsion};
use crate::vec3::V3;

/// The terms a scene includes; `None` where the scene does not call for it.
pub struct Terms {
    /// In-plane elasticity.
    pub membrane: Membrane,
    /// Bending.
    pub bending: Bending,
    /// Body force.
    pub gravity: Gravity,
    /// Self-repulsion, if enabled.
    pub self_repulsion: Option<SelfRepulsion>,
    /// Wall repulsion, wall scenes only.
    pub wall_repulsion: Option<WallRepulsion>,
}

impl Terms {
    /// Adds the forces of every included term, in a fixed order (no allocation: this runs
    /// at every velocity evaluation).
    pub fn add_forces(&mut self, x: &[V3], out: &mut [V3]) -> Result<(), RhsError> {
        self.membrane.add_forces(x, out)?;
        self.bending.add_forces(x, out)?;
        self.gravity.add_forces(x, out)?;
        self.add_repulsions(x, out)
    }

    /// Adds the repulsions' forces, the terms after the local ones (`LocalForces` computes
    /// the others, in the same order).
    pub fn add_repulsions(&mut self, x: &[V3], out: &mut [V3]) -> Result<(), RhsError> {
        if let Some(t) = &mut self.self_repulsion {
            t.add_forces(x, out)?;
        }
        if let Some(t) = &mut self.wall_repulsion {
            t.add_forces(x, out)?;
        }
        Ok(())
    }

    /// Energy of each included term, by name.
    pub fn energies(&self, x: &[V3]) -> Vec<(&'static str, f64)> {
        let mut v = vec![
            (self.membrane.name(), self.membrane.energy(x)),
            (self.bending.name(), self.bending.energy(x)),
            (self.gravity.name(), self.gravity.energy(x)),
        ];
        if let Some(t) = &self.self_repulsion {
            v.push((t.name(), t.energy(x)));
        }
        if let Some(t) = &self.wall_repulsion {
            v.push((t.name(), t.energy(x)));
        }
        v
    }

    /// Each triangle's membrane and bending energy per unit rest area at `x`, in the mesh's
    /// triangle order (what `settle render --colour bending` and `settle export vtk` show).
    pub fn energy_densities(&self, x: &[V3]) -> (Vec<f64>, Vec<f64>) {
        let areas = self.membrane.rest_areas();
        let per_area = |e: Vec<f64>| e.iter().zip(areas).map(|(e, a)| e / a).collect::<Vec<f64>>();
        (per_area(self.membrane.triangle_energies(x)), per_area(self.bending.triangle_energies(x)))
    }
}

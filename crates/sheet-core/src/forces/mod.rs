//! Force terms. Each has an energy and its analytic nodal forces (minus the energy gradient);
//! a scene holds only the terms it calls for. Units: lengths in a, forces in
//! Delta_rho g h0 a^2, energies in Delta_rho g h0 a^3 (see the crate docs).

mod bending;
mod gravity;
mod local;
mod membrane;
mod repulsion;
mod terms;

pub use bending::wrinkling;
pub use bending::Bending;
pub use gravity::Gravity;
pub use local::LocalForces;
pub use membrane::Membrane;
pub use repulsion::{min_self_gap, SelfRepulsion, WallRepulsion};
pub use terms::Terms;

use crate::error::RhsError;
use crate::vec3::{sub, V3};

/// Each triangle's edge vectors from its first node, x[t1] - x[t0] and x[t2] - x[t0], one
/// array per component (so that the membrane's and bending's per-triangle arithmetic
/// vectorizes; each lane does the scalar operations, so the bits are the scalar ones).
#[derive(Debug, Clone, Default)]
pub(crate) struct Edges {
    pub e1: [Vec<f64>; 3],
    pub e2: [Vec<f64>; 3],
}

impl Edges {
    /// Edges of `triangles` (entries outside `range` are left as they are).
    pub(crate) fn gather(&mut self, triangles: &[[usize; 3]], x: &[V3], range: std::ops::Range<usize>) {
        for v in self.e1.iter_mut().chain(self.e2.iter_mut()) {
            v.resize(triangles.len(), 0.0);
        }
        for k in range {
            let t = triangles[k];
            let (a, b) = (sub(x[t[1]], x[t[0]]), sub(x[t[2]], x[t[0]]));
            for c in 0..3 {
                self.e1[c][k] = a[c];
                self.e2[c][k] = b[c];
            }
        }
    }
}

/// One conservative force term on the sheet's nodes.
pub trait ForceTerm: Send {
    /// Short stable name, used in output (e.g. `membrane`).
    fn name(&self) -> &'static str;
    /// Energy of the configuration `x`.
    fn energy(&self, x: &[V3]) -> f64;
    /// Adds this term's nodal forces (minus the gradient of `energy`) to `f`.
    /// Takes `&mut self` so terms may keep scratch state (e.g. neighbour lists) that never
    /// changes the result.
    fn add_forces(&mut self, x: &[V3], f: &mut [V3]) -> Result<(), RhsError>;
}

//! Force terms. Each has an energy and its analytic nodal forces (minus the energy gradient);
//! a scene holds only the terms it calls for. Units: lengths in a, forces in
//! Delta_rho g h0 a^2, energies in Delta_rho g h0 a^3 (see the crate docs).

mod bending;
mod gravity;
mod local;
mod membrane;
mod repulsion;

pub use bending::wrinkling;
pub use bending::Bending;
pub use gravity::Gravity;
pub use local::LocalForces;
pub use membrane::Membrane;
pub use repulsion::{min_self_gap, SelfRepulsion, WallRepulsion};

use crate::error::RhsError;
use crate::vec3::V3;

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

//! sheet-core: the physics of a thin elastic sheet sedimenting in Stokes flow
//! (Yu & Graham), in free space or beside a no-slip wall.
//!
//! # Units (used everywhere in this crate)
//!
//! Length a (half the sheet's edge, so the rest sheet is [-1, 1]^2), viscosity eta = 1,
//! body force per unit area Delta_rho g h0 = 1 (total weight 4). Then G = 1/Ca,
//! K_B = 1/E_G, time is in eta / (Delta_rho g h0) and velocity in Delta_rho g h0 a / eta.
//! Units appear as strings only at the edges (scene files, docs).
//!
//! # Map
//!
//! - [`mesh`]: the rest mesh (nodes, triangles, Voronoi areas, hinges, 3-rings)
//! - [`forces`]: energies and analytic forces of every term
//! - [`kernels`]: regularized Stokeslet and Blakelet, direct-summation velocities
//! - [`integrate`]: right-hand-side interface, Euler and RK4, spectral-radius estimate
//! - [`scene`]: validated scene specs built into exactly the terms they call for
//! - [`observe`]: observables of a configuration
//! - [`sim`]: a run from t = 0 to t_end, with outcomes
//! - [`rigid`]: rigid-body resistance and settling with the same kernels
//!
//! This crate knows nothing of files, databases, async, clocks or global random state.

pub mod error;
pub mod forces;
pub mod integrate;
pub mod kernels;
pub mod mesh;
pub mod observe;
pub mod rigid;
pub mod rng;
pub mod scene;
pub mod sim;
pub mod vec3;

pub use error::{RhsError, SceneError};
pub use forces::wrinkling;
pub use integrate::{FixedStep, Method, Rhs};
pub use kernels::Kernel;
pub use mesh::Mesh;
pub use observe::Sample;
pub use scene::{Scene, SceneSpec, MODEL_VERSION};
pub use sim::{Outcome, Simulation, Stability};

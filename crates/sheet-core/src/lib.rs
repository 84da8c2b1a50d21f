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
//! - [`forces`]: energies and analytic forces of every term (membrane, bending, gravity,
//!   self- and wall repulsion)
//! - [`kernels`]: the reference regularized Stokeslet and Blakelet, and the fast engine
//!   (`fast` passes, `vmath` branch-free functions, a persistent worker pool)
//! - [`integrate`]: the right-hand-side interface, Euler and RK4, the spectral-radius
//!   estimate, adaptive RKC and BS23 with checkpointable state
//! - [`jacobian`]: the approximate Jacobian J = M H of a scene (dense mobility, coloured
//!   finite differences of the local forces) for
//! - [`rosw`]: the linearly implicit Rosenbrock-W integrator (ROS34PW2) with a kept
//!   approximate Jacobian, dense output and checkpointable state
//! - [`spec`]: the scene vocabulary (`SceneSpec`, `SCENE_KEYS`), defaults and validation;
//!   `MODEL_VERSION`
//! - [`scene`]: a validated spec built into exactly the terms it calls for (`Scene`)
//! - [`observe`]: observables of a configuration (one [`Sample`])
//! - [`sim`]: a run from t = 0 to t_end, with outcomes, checkpoints and resume
//! - [`rigid`]: rigid-body resistance and settling with the same kernels
//! - [`rng`]: the SplitMix64 stream of the initial perturbation
//! - [`vec3`]: 3-vectors as arrays; [`error`]: scene and right-hand-side errors
//!
//! This crate knows nothing of files, databases, async or global random state, and no
//! clock enters a result. It reads `Instant` in three places, none of which a result
//! depends on: the kernel pool (how long an idle worker, and the caller waiting for the
//! workers, spin before they park), and `Scene::timing` (the wall time of the forces,
//! the kernel sums and whole evaluations, a statistic for `eval_split`). Its threads are a
//! parameter (`Exec`), never a global pool's size.

// A library never prints: the binary does (ENGINEERING: only the binary prints).
#![deny(clippy::print_stdout, clippy::print_stderr, clippy::dbg_macro)]
#![warn(unreachable_pub)]

pub mod error;
pub mod forces;
pub mod integrate;
pub mod jacobian;
pub mod kernels;
pub mod lu;
pub mod mesh;
pub mod observe;
pub mod quadrature;
pub mod rigid;
pub mod rng;
pub mod rosw;
pub mod scene;
pub mod sim;
pub mod spec;
pub mod vec3;

pub use error::{RhsError, SceneError};
pub use forces::wrinkling;
pub use integrate::{FixedStep, Method, Rhs};
pub use kernels::Kernel;
pub use mesh::Mesh;
pub use observe::Sample;
pub use scene::{Exec, Scene, SceneSpec, MODEL_VERSION};
pub use sim::{FailureKind, Outcome, Simulation, Stability};

/// The instruction set the kernels' `multiversion` clones run with on this CPU: the first of
/// their targets (`x86_64+avx512f+avx512dq`, `x86_64+avx2+fma`, `aarch64+neon`) that it
/// supports, else `generic`. The same list, in the same order, as every
/// `#[multiversion(targets(...))]` of the crate; results may differ in their last bits
/// between targets (fused multiply-adds), so an attempt records it.
pub fn kernel_target() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") && std::arch::is_x86_feature_detected!("avx512dq") {
            return "x86_64+avx512f+avx512dq";
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            return "x86_64+avx2+fma";
        }
    }
    #[cfg(target_arch = "aarch64")]
    {
        if std::arch::is_aarch64_feature_detected!("neon") {
            return "aarch64+neon";
        }
    }
    "generic"
}

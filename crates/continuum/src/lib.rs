//! continuum: an exact continuum reference for settle's discrete sheet.
//!
//! A rigid, zero-thickness flat plate (a square of side 2, settle's unit of length) moving
//! in Stokes flow (viscosity 1), in free space or beside the plane no-slip wall y = 0. The
//! boundary-element method of the first kind: the plate's velocity is the single-layer
//! potential of its traction jump, u(x) = (1/8 pi) int G(x, y) f(y) dA(y), with G the
//! Oseen tensor in free space and Blake's (1971) Green's function beside the wall (the
//! Oseen tensor plus its image system, which makes u vanish on the wall). The traction is
//! piecewise constant on panels graded toward the edges (where it has an inverse
//! square-root singularity), collocated at the panels' centres; the free-space part is
//! integrated analytically over each flat panel (`panel`), the image part by Gauss
//! quadrature refined where the image is near (`green`). The dense system is solved by a
//! sequential LU (faer). `resistance` gives the 6 x 6 matrix that maps the plate's
//! velocity and rotation to the force and torque it exerts on the fluid; `glide` the
//! plate's settling motion under gravity tilted toward the wall and its glide states.
//!
//! Physics only: no files, no printing, no clock.

// A library never prints: the binary does.
#![deny(clippy::print_stdout, clippy::print_stderr, clippy::dbg_macro)]
#![warn(unreachable_pub)]

pub mod glide;
pub mod green;
pub mod panel;
mod plate;
pub mod trajectory;

pub use plate::{resistance, ContinuumError, Fluid, Plate, Resistance};

/// 3-vectors as arrays.
pub type V3 = [f64; 3];

pub(crate) fn cross(a: V3, b: V3) -> V3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

//! A campaign as its readers see it, and the studies built on it.
//!
//! - [`CampaignView`]: one load of a campaign's jobs, results (decoded once) and labels;
//!   samples on demand. Tables, figures, the atlas, the report and the studies read a
//!   view, never the store row by row, so one `settle run` reads each result and each
//!   label once.
//! - [`GridKey`] and [`Grid`]: the one rounding rule that makes a parameter value a grid
//!   coordinate, and the grid of labels it gives (rows, columns, cells, the boundaries
//!   along an axis).
//! - [`accuracy`]: what accuracy costs in time (meshes x integrators against converged
//!   references, the forward-Euler limit by bisection).
//! - [`rigid_limit`]: the discrete sheet as a rigid body beside a tilted wall, and its
//!   glide states, to compare with the continuum plate's (`continuum::glide`).
//! - [`table`]: the phase-diagram tables as text.
//! - [`map`]: the phase boundaries of two axes by adaptive triangulation, in batches
//!   of jobs through the store ([`rounds`], the loop it shares with [`refine`]).
//! - [`refine`] and [`sensitivity`]: the bisection of label boundaries along an axis and
//!   the comparison of a campaign with variants of one choice, as pure functions of
//!   labels (the binary works the campaigns they ask for).
//!
//! It knows no terminals or files: it returns data and text, the binary prints.

// A library never prints: the binary does (ENGINEERING: only the binary prints).
#![deny(clippy::print_stdout, clippy::print_stderr, clippy::dbg_macro)]
#![warn(unreachable_pub)]

pub mod accuracy;
pub mod certify;
pub mod cost;
mod error;
pub mod grid;
pub mod labels;
pub mod map;
pub mod refine;
pub mod rigid_limit;
pub mod rounds;
pub mod sensitivity;
pub mod table;
pub mod view;

pub use error::StudyError;
pub use grid::{Grid, GridKey};
pub use labels::{by_params, fmt, Labelled, Metrics};
pub use view::{CampaignView, Finished, LabelPages};

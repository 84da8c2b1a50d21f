//! runner: runs settle's jobs and keeps their results in one schema.
//!
//! - [`worker`]: the worker loop, in small parts: [`resume`] (where a claimed job starts),
//!   [`heartbeat`] (lease renewal and the lost flag), [`attempt`] (the simulation thread
//!   with periodic checkpoints), [`record`] (how an attempt ends: result, release, nothing).
//! - [`records`]: the results schema (sample, result, cost, `simulate`'s summary), used by
//!   every writer and reader.
//! - [`label`]: labels of finished jobs from their stored series; [`decide`]: early ends
//!   once a wall run's label is decided (`run.stop_when = "decided"`); [`confirm`]: a label
//!   in doubt run again at a tighter tolerance (`run.confirm`).
//! - [`submit`]: a parsed campaign into the store.
//! - [`clock`]: the injected clock; [`events`]: what workers report (the runner never
//!   prints); [`provenance`]: host, CPU time, the attempt's provenance.
//!
//! This crate owns the records and the runner. It knows the store, the physics and the
//! classifier, but nothing of command lines, terminals, tables or figures.

// A library never prints: the binary does (ENGINEERING: only the binary prints).
#![deny(clippy::print_stdout, clippy::print_stderr, clippy::dbg_macro)]
#![warn(unreachable_pub)]

pub mod attempt;
pub mod clock;
pub mod confirm;
pub mod decide;
mod error;
pub mod events;
pub mod extend;
pub mod heartbeat;
pub mod label;
pub mod provenance;
pub mod reclaim;
pub mod record;
pub mod records;
pub mod resume;
pub mod submit;
pub mod worker;

pub use clock::{Clock, ManualClock, SharedClock, SystemClock};
pub use error::RunnerError;
pub use events::{Event, Events, SharedEvents, Silent};
pub use provenance::CodeIdentity;
pub use records::{Cost, ResultRecord, SampleRecord, SimulateSummary, StoredResult};
pub use worker::{work, Context, WorkReport, WorkerConfig};

//! queue: the SQLite job store of settle campaigns.
//!
//! Jobs, leases with per-attempt fencing tokens, attempts (never deleted), checkpoints,
//! samples, results and labels, behind typed operations. The promise: at-least-once
//! execution, exactly-once recording. Every write a worker makes after claiming checks its
//! token and must affect exactly one job row; zero rows means the lease was lost.
//!
//! SQLite done right: WAL set once at creation, `synchronous = FULL`, a busy timeout, one
//! writer connection per process beside a read-only pool, `BEGIN IMMEDIATE` for every
//! multi-statement write, migrations embedded and append-only, a database from a newer
//! binary refused, network filesystems refused. Times come from the caller (an injectable
//! clock), never from SQL. Job specs are opaque text: this crate knows no physics.

mod store;

pub use store::*;

//! queue: the job store of settle campaigns, on SQLite (one file, one host) or
//! PostgreSQL (one server, many hosts), with one semantics.
//!
//! Jobs, leases with per-attempt fencing tokens, attempts (never deleted), checkpoints,
//! samples, results and labels, behind typed operations. The promise: at-least-once
//! execution, exactly-once recording. Every write a worker makes after claiming goes
//! through one fence (`lease.rs`): it checks the attempt's token and must affect exactly
//! one job row; zero rows means the lease was lost.
//!
//! SQLite: WAL journal mode (requested on every writer connection; persistent in the file
//! once set), `synchronous = FULL`, a 30 s busy timeout, one writer connection per process
//! beside a read-only pool, `BEGIN IMMEDIATE` for every write transaction, migrations
//! embedded and append-only, a database from a newer binary refused, network filesystems
//! refused. Times come from the caller (an injectable clock), never from SQL.
//!
//! PostgreSQL (`postgres://` URL): migrations of its own (migrations/postgres/, same
//! rules), READ COMMITTED transactions, the claim one `UPDATE ... WHERE id = (SELECT ...
//! FOR UPDATE SKIP LOCKED)`, the bookkeeping of expired leases by one claimer at a time (a
//! try-advisory lock), times from the server's clock (`now()`) unless a test asks for the
//! caller's, `settle query` in a READ ONLY transaction, and operations tried again while
//! the server cannot be reached (`retry`). Statements are written once for both, through
//! sqlx's `Any` driver. Job specs and result summaries are opaque text and a sample's
//! observables are whatever REAL columns the migrations gave `samples` (`typed`): this
//! crate knows no physics.
//!
//! Files: `open` (opening, migrations, pools, the clock), `retry` (the public operations a
//! worker uses, tried again on PostgreSQL), `submit`, `lease` (claims and the fence),
//! `record` (what a lease holder writes), `manage` (select, retry, cancel), `read` (typed
//! reads, status, explain, `settle query`), `typed` (typed sample columns, result and label
//! values, and the upgrade of rows stored before them), `shard` (shards out, merge back), `frames` (frames in
//! content-addressed NumPy files beside the store, moved there and back), `integrity` (checksums of samples and
//! results, and the check of a job's or a shard's rows), `types`,
//! `error`.

// A library never prints: the binary does (ENGINEERING: only the binary prints).
#![deny(clippy::print_stdout, clippy::print_stderr, clippy::dbg_macro)]
#![warn(unreachable_pub)]

/// The SQL that gives a job queued again as many attempts as it had at submission (its
/// `attempts_allowed`, or for a store from before that column its `max_attempts`), beyond
/// those it used: `retry`, `extend` and the confirming requeue. A literal, for `concat!`.
macro_rules! attempts_anew {
    () => {
        "max_attempts = attempts + COALESCE(attempts_allowed, CASE WHEN max_attempts > 1 THEN max_attempts ELSE 1 END)"
    };
}

mod dash;
mod error;
mod frames;
mod integrity;
mod lease;
mod manage;
mod open;
mod read;
mod record;
mod retry;
mod shard;
mod sql;
mod submit;
mod tally;
mod typed;
mod types;

pub use dash::{CampaignProgress, CampaignRecord, Cell, JobDetail, JobLine, JobOrder, LabelStamp};
pub use error::QueueError;
pub use frames::{frame_path, FramesCollected, FramesHome, FramesMoved, GC_AGE_S};
pub use integrity::RowCheck;
pub use open::{
    checksum, checksum_of_reader, create_database, is_postgres, redacted, split_password, Backend, Store,
};
pub use shard::Merged;
pub use sql::QueryEnd;
pub use submit::SUBMIT_PROGRESS_EVERY;
pub use tally::LabelGroup;
pub use types::*;

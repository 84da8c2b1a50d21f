//! The runner's typed errors.

use thiserror::Error;

/// What can stop the runner (a job's own trouble is recorded in the store instead).
#[derive(Debug, Error)]
pub enum RunnerError {
    /// The store failed (disk full, read-only file, ...).
    #[error(transparent)]
    Store(#[from] queue::QueueError),
    /// A stored record cannot be decoded.
    #[error("{what} cannot be read: {cause}")]
    Record {
        /// Which record.
        what: String,
        /// Why.
        cause: String,
    },
    /// A scene cannot be built.
    #[error(transparent)]
    Scene(#[from] sheet_core::SceneError),
    /// The database cannot be written; the job went back to the queue, or keeps its lease
    /// until it expires.
    #[error("cannot write to the database: {cause}; job {job} {}", if *released { "is back in the queue" } else { "keeps its lease until it expires; then a worker resumes it from its last checkpoint" })]
    Unwritable {
        /// The job.
        job: i64,
        /// Whether the job could be given back.
        released: bool,
        /// The store's error.
        cause: queue::QueueError,
    },
    /// A campaign of this name exists with another definition whose jobs are not all in
    /// the new one.
    #[error("campaign `{name}` is already defined differently ({dropped} of its jobs are not in the new definition); changed: {}. Submit it under a new name, or pass --force to redefine it (its dropped jobs stay in the database, out of the campaign)", changes.join("; "))]
    Redefined {
        /// The campaign.
        name: String,
        /// Jobs of the stored definition not in the new one.
        dropped: usize,
        /// What changed, one entry per key.
        changes: Vec<String>,
    },
    /// The simulation thread panicked or could not start.
    #[error("job {job}: the simulation thread failed: {why}")]
    Thread {
        /// The job.
        job: i64,
        /// Why.
        why: String,
    },
}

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
    /// The database cannot be written; the job went back to the queue.
    #[error("cannot write to the database: {cause}; job {job} is back in the queue")]
    Unwritable {
        /// The job.
        job: i64,
        /// The store's error.
        cause: queue::QueueError,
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

//! The store's typed errors; callers branch on the kind.

use thiserror::Error;

/// Errors of the store.
#[derive(Debug, Error)]
pub enum QueueError {
    /// The database file is on a network filesystem.
    #[error("{path}: the database is on a {fs} filesystem; SQLite's WAL needs a local disk (use a local path, or PostgreSQL for many hosts)")]
    NetworkFilesystem {
        /// The path.
        path: String,
        /// The filesystem type.
        fs: String,
    },
    /// The schema is newer than this binary.
    #[error("{path}: the database was written by a newer settle (schema version {found}, this binary knows up to {known}); upgrade settle")]
    NewerSchema {
        /// The path.
        path: String,
        /// Newest migration applied in the file.
        found: i64,
        /// Newest migration this binary has.
        known: i64,
    },
    /// The lease of a claimed job was lost (expired and re-claimed, cancelled, or fenced).
    #[error("lease on job {job} lost (token {token} no longer current)")]
    LeaseLost {
        /// The job.
        job: i64,
        /// The stale token.
        token: i64,
    },
    /// A checkpoint's checksum does not match its data.
    #[error("checkpoint {id} of job {job} is corrupted (checksum mismatch)")]
    CorruptCheckpoint {
        /// Checkpoint id.
        id: i64,
        /// Job id.
        job: i64,
    },
    /// A frame's checksum does not match its data, or its data is not 3 f64 per node.
    #[error("frame {idx} of job {job} is corrupted ({why})")]
    CorruptFrame {
        /// Sample index of the frame.
        idx: i64,
        /// Job id.
        job: i64,
        /// What is wrong.
        why: String,
    },
    /// A frame's file (in the store's frames folder) could not be written or read.
    #[error("frame file {path}: {why}")]
    FrameFile {
        /// The file or folder.
        path: String,
        /// What failed.
        why: String,
    },
    /// No such job or campaign.
    #[error("no {what} matches `{selector}`")]
    NotFound {
        /// What was looked for.
        what: &'static str,
        /// The selector given.
        selector: String,
    },
    /// A request the store refused or could not answer, in the words of the operation.
    #[error("{0}")]
    Query(String),
    /// `settle query`'s SQL was refused (not one read-only statement that returns rows)
    /// or failed.
    #[error("settle query: {0}")]
    Sql(String),
    /// A stored value is not one this binary knows (a state, status or outcome).
    #[error("database {path}: unknown {what} `{value}` in the store")]
    Corrupt {
        /// The path.
        path: String,
        /// What kind of value.
        what: &'static str,
        /// The value found.
        value: String,
    },
    /// A database error (SQLite: disk full, read-only file, ...; PostgreSQL: refused,
    /// wrong password, no such database, ...).
    #[error("database {path}: {cause}")]
    Db {
        /// The path.
        path: String,
        /// The cause (in the message, not chained, so it is printed once).
        cause: sqlx::Error,
    },
    /// The database server could not be reached for the whole retry budget.
    #[error("database {path}: the server could not be reached for {seconds:.0} s ({cause}); giving up (SETTLE_PG_RETRY_S sets how long to wait)")]
    Unreachable {
        /// The server's URL, without its password.
        path: String,
        /// How long it was tried.
        seconds: f64,
        /// The last error.
        cause: String,
    },
    /// Migration error.
    #[error("database {path}: {cause}")]
    Migrate {
        /// The path.
        path: String,
        /// The cause.
        cause: sqlx::migrate::MigrateError,
    },
    /// The database file does not exist (for commands that only read).
    #[error("{path}: no such database (run a campaign first: settle run CAMPAIGN.toml --db {path})")]
    Missing {
        /// The path.
        path: String,
    },
}

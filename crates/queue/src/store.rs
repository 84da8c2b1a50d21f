//! The store and its operations.

use std::path::Path;
use std::str::FromStr;
use std::time::Duration;

use serde::Serialize;
use sha2::{Digest, Sha256};
use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous,
};
use sqlx::{Row, Sqlite, Transaction};
use thiserror::Error;

static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("../../migrations");

/// Errors of the store; callers branch on the kind.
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
    /// No such job or campaign.
    #[error("no {what} matches `{selector}`")]
    NotFound {
        /// What was looked for.
        what: &'static str,
        /// The selector given.
        selector: String,
    },
    /// A read-only query was not read-only, or failed.
    #[error("query refused or failed: {0}")]
    Query(String),
    /// SQLite or I/O error (disk full, read-only file, ...).
    #[error("database {path}: {cause}")]
    Db {
        /// The path.
        path: String,
        /// The cause (in the message, not chained, so it is printed once).
        cause: sqlx::Error,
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

/// The store: one writer connection, a small read-only pool.
#[derive(Clone)]
pub struct Store {
    path: String,
    writer: SqlitePool,
    reader: SqlitePool,
}

/// A job to submit.
#[derive(Debug, Clone)]
pub struct NewJob {
    /// Content hash (identity).
    pub hash: String,
    /// Canonical spec (opaque).
    pub spec: String,
    /// Swept parameters.
    pub params: Vec<(String, f64)>,
    /// Simulated end time (for progress).
    pub t_end: f64,
}

/// What a submission did.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Submitted {
    /// Jobs new to the database.
    pub added: usize,
    /// Jobs already there (untouched).
    pub existing: usize,
}

/// A claimed job.
#[derive(Debug, Clone, PartialEq)]
pub struct Claim {
    /// Job id.
    pub job: i64,
    /// Fencing token of this attempt.
    pub token: i64,
    /// Attempt id.
    pub attempt: i64,
    /// Attempt number (1-based, counted at claim).
    pub attempt_no: i64,
    /// The opaque spec.
    pub spec: String,
    /// Checkpoint interval of the job's campaign, seconds.
    pub checkpoint_interval_s: f64,
}

/// A stored checkpoint, verified.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredCheckpoint {
    /// Id.
    pub id: i64,
    /// Simulated time.
    pub t: f64,
    /// Samples stored up to it.
    pub samples: i64,
    /// The data.
    pub data: Vec<u8>,
}

/// A sample row.
#[derive(Debug, Clone, PartialEq)]
pub struct SampleRow {
    /// Index in the series.
    pub idx: i64,
    /// Time.
    pub t: f64,
    /// Observables (JSON object).
    pub data: String,
}

/// How an attempt ended.
#[derive(Debug, Clone, PartialEq)]
pub struct AttemptEnd {
    /// Provenance JSON (code version, host, threads, integrator settings).
    pub provenance: String,
    /// Wall seconds.
    pub wall_s: f64,
    /// CPU seconds.
    pub cpu_s: f64,
    /// Steps taken.
    pub steps: i64,
    /// Steps rejected.
    pub rejected: i64,
}

/// The accepted result of a job.
#[derive(Debug, Clone, PartialEq)]
pub struct JobResult {
    /// `completed` or `numerical`.
    pub status: String,
    /// Kind of numerical outcome.
    pub kind: Option<String>,
    /// Reason.
    pub reason: Option<String>,
    /// Time reached.
    pub t_reached: f64,
    /// Summary JSON.
    pub summary: String,
}

/// Counts by state and the lost leases, for `settle status`.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Status {
    /// (state, count).
    pub states: Vec<(String, i64)>,
    /// Running jobs: (job, campaign seq label, progress_t, t_end, lease_expires, owner).
    pub running: Vec<RunningJob>,
    /// Attempts whose lease was lost.
    pub lost: i64,
    /// Failures by cause: (cause, count).
    pub failures: Vec<(String, i64)>,
}

/// A running job.
#[derive(Debug, Clone, Serialize)]
pub struct RunningJob {
    /// Job id.
    pub job: i64,
    /// Simulated time reached.
    pub progress_t: f64,
    /// End time.
    pub t_end: f64,
    /// Lease expiry.
    pub lease_expires: f64,
    /// Worker holding it.
    pub owner: String,
    /// When the current attempt started.
    pub started_at: f64,
    /// Simulated time it resumed from (0 for a fresh start).
    pub resumed_from_t: f64,
}

fn network_fs(path: &Path) -> Option<String> {
    let abs =
        std::fs::canonicalize(path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new(".")))
            .ok()?;
    let mounts = std::fs::read_to_string("/proc/mounts").ok()?;
    let mut best: Option<(usize, String)> = None;
    for line in mounts.lines() {
        let mut it = line.split_whitespace();
        let (_, mnt, fs) = (it.next()?, it.next()?, it.next()?);
        if abs.starts_with(mnt) && best.as_ref().is_none_or(|b| mnt.len() > b.0) {
            best = Some((mnt.len(), fs.to_string()));
        }
    }
    let fs = best?.1;
    let network =
        ["nfs", "nfs4", "cifs", "smb3", "smbfs", "lustre", "gpfs", "fuse.sshfs", "ceph", "glusterfs", "9p"];
    network.iter().any(|n| fs == *n).then_some(fs)
}

/// Digest of checkpoint data.
pub fn checksum(data: &[u8]) -> String {
    Sha256::digest(data).iter().map(|b| format!("{b:02x}")).collect()
}

impl Store {
    fn db(&self) -> impl Fn(sqlx::Error) -> QueueError + '_ {
        move |source| QueueError::Db { path: self.path.clone(), cause: source }
    }

    /// Opens an existing database (for commands that only read or manage jobs).
    pub async fn open_existing(path: &Path) -> Result<Store, QueueError> {
        if !path.exists() {
            return Err(QueueError::Missing { path: path.display().to_string() });
        }
        Self::open(path).await
    }

    /// Opens (creating if needed) the database at `path` and applies migrations.
    pub async fn open(path: &Path) -> Result<Store, QueueError> {
        let shown = path.display().to_string();
        if let Some(fs) = network_fs(path) {
            return Err(QueueError::NetworkFilesystem { path: shown, fs });
        }
        let db = |source| QueueError::Db { path: shown.clone(), cause: source };
        let base = SqliteConnectOptions::from_str("sqlite://")
            .map_err(db)?
            .filename(path)
            .busy_timeout(Duration::from_secs(30))
            .synchronous(SqliteSynchronous::Full)
            .foreign_keys(true);
        let exists = path.exists();
        let writer_opts = base.clone().create_if_missing(true).journal_mode(SqliteJournalMode::Wal);
        let writer = SqlitePoolOptions::new()
            .max_connections(1)
            .acquire_timeout(Duration::from_secs(60))
            .connect_with(writer_opts)
            .await
            .map_err(db)?;
        // refuse a schema this binary does not know before touching anything
        if exists {
            let newest: Option<i64> =
                sqlx::query_scalar("SELECT MAX(version) FROM _sqlx_migrations WHERE success = 1")
                    .fetch_optional(&writer)
                    .await
                    .ok()
                    .flatten()
                    .flatten();
            let known = MIGRATOR.iter().map(|m| m.version).max().unwrap_or(0);
            if let Some(found) = newest {
                if found > known {
                    return Err(QueueError::NewerSchema { path: shown, found, known });
                }
            }
        }
        MIGRATOR
            .run(&writer)
            .await
            .map_err(|source| QueueError::Migrate { path: shown.clone(), cause: source })?;
        let reader = SqlitePoolOptions::new()
            .max_connections(4)
            .connect_with(base.read_only(true))
            .await
            .map_err(db)?;
        Ok(Store { path: shown, writer, reader })
    }

    /// The file path.
    pub fn path(&self) -> &str {
        &self.path
    }

    async fn begin(&self) -> Result<Transaction<'static, Sqlite>, QueueError> {
        self.writer.begin_with("BEGIN IMMEDIATE").await.map_err(self.db())
    }

    /// Submits a campaign and its jobs: an existing job (same hash) is left untouched and
    /// only joined to the campaign; nothing is ever deleted.
    #[allow(clippy::too_many_arguments)]
    pub async fn submit(
        &self,
        name: &str,
        file: &str,
        definition: &str,
        checkpoint_interval_s: f64,
        priority: i64,
        max_attempts: i64,
        jobs: &[NewJob],
        now: f64,
    ) -> Result<Submitted, QueueError> {
        let mut tx = self.begin().await?;
        let db = self.db();
        sqlx::query(
            "INSERT INTO campaigns (name, file, definition, checkpoint_interval_s, created_at, updated_at)
             VALUES (?1, ?2, ?3, ?4, ?5, ?5)
             ON CONFLICT (name) DO UPDATE SET file = ?2, definition = ?3, checkpoint_interval_s = ?4, updated_at = ?5",
        )
        .bind(name)
        .bind(file)
        .bind(definition)
        .bind(checkpoint_interval_s)
        .bind(now)
        .execute(&mut *tx)
        .await
        .map_err(&db)?;
        let campaign: i64 = sqlx::query_scalar("SELECT id FROM campaigns WHERE name = ?1")
            .bind(name)
            .fetch_one(&mut *tx)
            .await
            .map_err(&db)?;
        let mut added = 0;
        for (seq, job) in jobs.iter().enumerate() {
            let inserted = sqlx::query(
                "INSERT INTO jobs (hash, spec, state, priority, max_attempts, t_end, created_at, updated_at)
                 VALUES (?1, ?2, 'queued', ?3, ?4, ?5, ?6, ?6) ON CONFLICT (hash) DO NOTHING",
            )
            .bind(&job.hash)
            .bind(&job.spec)
            .bind(priority)
            .bind(max_attempts)
            .bind(job.t_end)
            .bind(now)
            .execute(&mut *tx)
            .await
            .map_err(&db)?
            .rows_affected();
            let id: i64 = sqlx::query_scalar("SELECT id FROM jobs WHERE hash = ?1")
                .bind(&job.hash)
                .fetch_one(&mut *tx)
                .await
                .map_err(&db)?;
            if inserted == 1 {
                added += 1;
                for (k, v) in &job.params {
                    sqlx::query("INSERT INTO params (job_id, name, value) VALUES (?1, ?2, ?3)")
                        .bind(id)
                        .bind(k)
                        .bind(v)
                        .execute(&mut *tx)
                        .await
                        .map_err(&db)?;
                }
            }
            sqlx::query(
                "INSERT INTO memberships (campaign_id, job_id, seq) VALUES (?1, ?2, ?3)
                 ON CONFLICT (campaign_id, job_id) DO UPDATE SET seq = ?3",
            )
            .bind(campaign)
            .bind(id)
            .bind(seq as i64)
            .execute(&mut *tx)
            .await
            .map_err(&db)?;
        }
        tx.commit().await.map_err(&db)?;
        Ok(Submitted { added, existing: jobs.len() - added })
    }

    /// Claims the next job in one statement: queued jobs, and running jobs whose lease has
    /// expired; the attempt is counted and recorded here. Jobs whose lease expired with no
    /// attempts left are failed first. `campaign` restricts the claim to one campaign.
    pub async fn claim(
        &self,
        worker: &str,
        host: &str,
        pid: u32,
        campaign: Option<&str>,
        now: f64,
        lease_s: f64,
    ) -> Result<Option<Claim>, QueueError> {
        let db = self.db();
        let mut tx = self.begin().await?;
        // expired leases: the attempt is lost; out of attempts: the job fails
        sqlx::query(
            "UPDATE attempts SET outcome = 'lost', ended_at = ?1, error = 'lease expired'
             WHERE outcome = 'running' AND job_id IN
               (SELECT id FROM jobs WHERE state = 'running' AND lease_expires < ?1)
               AND token = (SELECT lease_token FROM jobs WHERE jobs.id = attempts.job_id)",
        )
        .bind(now)
        .execute(&mut *tx)
        .await
        .map_err(&db)?;
        sqlx::query(
            "UPDATE jobs SET state = 'failed', last_error = 'lease expired with no attempts left', updated_at = ?1,
                 lease_owner = NULL
             WHERE state = 'running' AND lease_expires < ?1 AND attempts >= max_attempts",
        )
        .bind(now)
        .execute(&mut *tx)
        .await
        .map_err(&db)?;
        let row = sqlx::query(
            "UPDATE jobs SET state = 'running', attempts = attempts + 1, lease_token = lease_token + 1,
                 lease_owner = ?1, lease_expires = ?2 + ?3, updated_at = ?2
             WHERE id = (
                 SELECT j.id FROM jobs j
                 WHERE (j.state = 'queued' OR (j.state = 'running' AND j.lease_expires < ?2))
                   AND j.attempts < j.max_attempts
                   AND (?4 IS NULL OR EXISTS (SELECT 1 FROM memberships m JOIN campaigns c ON c.id = m.campaign_id
                                               WHERE m.job_id = j.id AND c.name = ?4))
                 ORDER BY j.priority DESC, j.id LIMIT 1)
             RETURNING id, lease_token, attempts, spec",
        )
        .bind(worker)
        .bind(now)
        .bind(lease_s)
        .bind(campaign)
        .fetch_optional(&mut *tx)
        .await
        .map_err(&db)?;
        let Some(row) = row else {
            tx.commit().await.map_err(&db)?;
            return Ok(None);
        };
        let (job, token, attempt_no, spec): (i64, i64, i64, String) =
            (row.get(0), row.get(1), row.get(2), row.get(3));
        let attempt: i64 = sqlx::query_scalar(
            "INSERT INTO attempts (job_id, token, worker, host, pid, started_at, heartbeat_at)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?6) RETURNING id",
        )
        .bind(job)
        .bind(token)
        .bind(worker)
        .bind(host)
        .bind(pid as i64)
        .bind(now)
        .fetch_one(&mut *tx)
        .await
        .map_err(&db)?;
        let interval: f64 = sqlx::query_scalar(
            "SELECT COALESCE(MIN(c.checkpoint_interval_s), 60.0) FROM memberships m JOIN campaigns c ON c.id = m.campaign_id
             WHERE m.job_id = ?1",
        )
        .bind(job)
        .fetch_one(&mut *tx)
        .await
        .map_err(&db)?;
        tx.commit().await.map_err(&db)?;
        Ok(Some(Claim { job, token, attempt, attempt_no, spec, checkpoint_interval_s: interval }))
    }

    /// Fenced update of the job row: exactly one row or the lease is lost.
    async fn fence(
        tx: &mut Transaction<'static, Sqlite>,
        claim: &Claim,
        set: &str,
        now: f64,
        extra: Option<f64>,
    ) -> Result<(), sqlx::Error> {
        // ?4 is always bound (NULL when `set` does not use it)
        let sql = format!(
            "UPDATE jobs SET {set}, updated_at = ?3 WHERE id = ?1 AND lease_token = ?2 AND state = 'running' AND (?4 IS NULL OR 1)"
        );
        let n = sqlx::query(&sql)
            .bind(claim.job)
            .bind(claim.token)
            .bind(now)
            .bind(extra)
            .execute(&mut **tx)
            .await?
            .rows_affected();
        if n == 1 {
            Ok(())
        } else {
            Err(sqlx::Error::RowNotFound)
        }
    }

    fn lost(&self, claim: &Claim) -> impl Fn(sqlx::Error) -> QueueError + '_ {
        let (job, token) = (claim.job, claim.token);
        move |e| match e {
            sqlx::Error::RowNotFound => QueueError::LeaseLost { job, token },
            source => QueueError::Db { path: self.path.clone(), cause: source },
        }
    }

    /// Renews the lease and records progress.
    pub async fn heartbeat(
        &self,
        claim: &Claim,
        now: f64,
        lease_s: f64,
        progress_t: f64,
    ) -> Result<(), QueueError> {
        let mut tx = self.begin().await?;
        let lost = self.lost(claim);
        Self::fence(&mut tx, claim, "lease_expires = ?3 + ?4", now, Some(lease_s)).await.map_err(&lost)?;
        sqlx::query("UPDATE jobs SET progress_t = MAX(progress_t, ?2) WHERE id = ?1")
            .bind(claim.job)
            .bind(progress_t)
            .execute(&mut *tx)
            .await
            .map_err(&lost)?;
        sqlx::query("UPDATE attempts SET heartbeat_at = ?2 WHERE id = ?1")
            .bind(claim.attempt)
            .bind(now)
            .execute(&mut *tx)
            .await
            .map_err(&lost)?;
        tx.commit().await.map_err(&lost)
    }

    async fn put_samples(
        tx: &mut Transaction<'static, Sqlite>,
        job: i64,
        samples: &[SampleRow],
    ) -> Result<(), sqlx::Error> {
        for s in samples {
            sqlx::query("INSERT OR REPLACE INTO samples (job_id, idx, t, data) VALUES (?1, ?2, ?3, ?4)")
                .bind(job)
                .bind(s.idx)
                .bind(s.t)
                .bind(&s.data)
                .execute(&mut **tx)
                .await?;
        }
        Ok(())
    }

    /// Stores the samples since the last checkpoint and a new checkpoint, atomically and
    /// fenced.
    pub async fn checkpoint(
        &self,
        claim: &Claim,
        samples: &[SampleRow],
        t: f64,
        samples_total: i64,
        data: &[u8],
        now: f64,
    ) -> Result<(), QueueError> {
        let mut tx = self.begin().await?;
        let lost = self.lost(claim);
        Self::fence(&mut tx, claim, "progress_t = ?4", now, Some(t)).await.map_err(&lost)?;
        Self::put_samples(&mut tx, claim.job, samples).await.map_err(&lost)?;
        sqlx::query(
            "INSERT INTO checkpoints (job_id, attempt_id, t, samples, created_at, checksum, data) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
        )
        .bind(claim.job)
        .bind(claim.attempt)
        .bind(t)
        .bind(samples_total)
        .bind(now)
        .bind(checksum(data))
        .bind(data)
        .execute(&mut *tx)
        .await
        .map_err(&lost)?;
        // keep the newest three checkpoints of the job (older ones are superseded state)
        sqlx::query(
            "DELETE FROM checkpoints WHERE job_id = ?1 AND id NOT IN
               (SELECT id FROM checkpoints WHERE job_id = ?1 ORDER BY id DESC LIMIT 3)",
        )
        .bind(claim.job)
        .execute(&mut *tx)
        .await
        .map_err(&lost)?;
        tx.commit().await.map_err(&lost)
    }

    /// The newest checkpoint of a job whose checksum verifies, with the corrupted ones met
    /// on the way (newest first).
    pub async fn latest_checkpoint(
        &self,
        job: i64,
    ) -> Result<(Option<StoredCheckpoint>, Vec<QueueError>), QueueError> {
        let rows = sqlx::query(
            "SELECT id, t, samples, checksum, data FROM checkpoints WHERE job_id = ?1 ORDER BY id DESC",
        )
        .bind(job)
        .fetch_all(&self.writer)
        .await
        .map_err(self.db())?;
        let mut corrupt = Vec::new();
        for r in rows {
            let (id, t, samples, sum, data): (i64, f64, i64, String, Vec<u8>) =
                (r.get(0), r.get(1), r.get(2), r.get(3), r.get(4));
            if checksum(&data) == sum {
                return Ok((Some(StoredCheckpoint { id, t, samples, data }), corrupt));
            }
            corrupt.push(QueueError::CorruptCheckpoint { id, job });
        }
        Ok((None, corrupt))
    }

    /// Discards samples at or after index `from` (a resumed attempt recomputes them).
    pub async fn truncate_samples(
        &self,
        claim: &Claim,
        from: i64,
        resumed_from_t: Option<f64>,
        now: f64,
    ) -> Result<(), QueueError> {
        let mut tx = self.begin().await?;
        let lost = self.lost(claim);
        Self::fence(&mut tx, claim, "progress_t = progress_t", now, None).await.map_err(&lost)?;
        sqlx::query("DELETE FROM samples WHERE job_id = ?1 AND idx >= ?2")
            .bind(claim.job)
            .bind(from)
            .execute(&mut *tx)
            .await
            .map_err(&lost)?;
        sqlx::query("UPDATE attempts SET resumed_from_t = ?2 WHERE id = ?1")
            .bind(claim.attempt)
            .bind(resumed_from_t)
            .execute(&mut *tx)
            .await
            .map_err(&lost)?;
        tx.commit().await.map_err(&lost)
    }

    /// Completes the job: remaining samples, the one accepted result and the state change in
    /// one fenced transaction.
    pub async fn complete(
        &self,
        claim: &Claim,
        samples: &[SampleRow],
        result: &JobResult,
        end: &AttemptEnd,
        now: f64,
    ) -> Result<(), QueueError> {
        let mut tx = self.begin().await?;
        let lost = self.lost(claim);
        Self::fence(
            &mut tx,
            claim,
            "state = 'done', lease_owner = NULL, progress_t = ?4",
            now,
            Some(result.t_reached),
        )
        .await
        .map_err(&lost)?;
        Self::put_samples(&mut tx, claim.job, samples).await.map_err(&lost)?;
        sqlx::query(
            "INSERT INTO results (job_id, attempt_id, status, kind, reason, t_reached, summary, created_at)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)",
        )
        .bind(claim.job)
        .bind(claim.attempt)
        .bind(&result.status)
        .bind(&result.kind)
        .bind(&result.reason)
        .bind(result.t_reached)
        .bind(&result.summary)
        .bind(now)
        .execute(&mut *tx)
        .await
        .map_err(&lost)?;
        Self::end_attempt(&mut tx, claim, "done", None, end, now).await.map_err(&lost)?;
        tx.commit().await.map_err(&lost)
    }

    async fn end_attempt(
        tx: &mut Transaction<'static, Sqlite>,
        claim: &Claim,
        outcome: &str,
        error: Option<&str>,
        end: &AttemptEnd,
        now: f64,
    ) -> Result<(), sqlx::Error> {
        sqlx::query(
            "UPDATE attempts SET outcome = ?2, error = ?3, ended_at = ?4, provenance = ?5, wall_s = ?6, cpu_s = ?7,
                 steps = ?8, rejected = ?9 WHERE id = ?1",
        )
        .bind(claim.attempt)
        .bind(outcome)
        .bind(error)
        .bind(now)
        .bind(&end.provenance)
        .bind(end.wall_s)
        .bind(end.cpu_s)
        .bind(end.steps)
        .bind(end.rejected)
        .execute(&mut **tx)
        .await?;
        Ok(())
    }

    /// Gives the job back after a graceful stop: queued again, and the attempt does not
    /// count against max_attempts.
    pub async fn release(&self, claim: &Claim, end: &AttemptEnd, now: f64) -> Result<(), QueueError> {
        let mut tx = self.begin().await?;
        let lost = self.lost(claim);
        Self::fence(
            &mut tx,
            claim,
            "state = 'queued', lease_owner = NULL, lease_expires = NULL, attempts = attempts - 1",
            now,
            None,
        )
        .await
        .map_err(&lost)?;
        Self::end_attempt(&mut tx, claim, "released", None, end, now).await.map_err(&lost)?;
        tx.commit().await.map_err(&lost)
    }

    /// Records a failed attempt (an error of the worker, not a numerical outcome): the job
    /// is queued again while attempts remain, else failed.
    pub async fn fail(
        &self,
        claim: &Claim,
        error: &str,
        end: &AttemptEnd,
        now: f64,
    ) -> Result<(), QueueError> {
        let mut tx = self.begin().await?;
        let lost = self.lost(claim);
        sqlx::query("UPDATE jobs SET last_error = ?4 WHERE id = ?1 AND lease_token = ?2 AND state = 'running' AND ?3 = ?3")
            .bind(claim.job)
            .bind(claim.token)
            .bind(now)
            .bind(error)
            .execute(&mut *tx)
            .await
            .map_err(&lost)?;
        Self::fence(
            &mut tx,
            claim,
            "state = CASE WHEN attempts >= max_attempts THEN 'failed' ELSE 'queued' END, lease_owner = NULL, lease_expires = NULL",
            now,
            None,
        )
        .await
        .map_err(&lost)?;
        Self::end_attempt(&mut tx, claim, "failed", Some(error), end, now).await.map_err(&lost)?;
        tx.commit().await.map_err(&lost)
    }

    /// Queues failed or cancelled jobs again (`selector`: a job id, a hash prefix, or a
    /// campaign name), with fresh attempts. Returns the number of jobs.
    pub async fn retry(&self, selector: &str, now: f64) -> Result<u64, QueueError> {
        self.update_selected(
            selector,
            "UPDATE jobs SET state = 'queued', max_attempts = attempts + MAX(1, max_attempts - attempts), updated_at = ?2,
                 last_error = NULL WHERE id = ?1 AND state IN ('failed', 'cancelled')",
            now,
        )
        .await
    }

    /// Cancels queued or running jobs (a running job's worker loses its lease).
    pub async fn cancel(&self, selector: &str, now: f64) -> Result<u64, QueueError> {
        self.update_selected(
            selector,
            "UPDATE jobs SET state = 'cancelled', lease_owner = NULL, lease_token = lease_token + 1, updated_at = ?2
             WHERE id = ?1 AND state IN ('queued', 'running')",
            now,
        )
        .await
    }

    /// Runs `sql` (?1 = job id, ?2 = now) for every job `selector` names, in one
    /// transaction; returns the number of rows changed.
    async fn update_selected(&self, selector: &str, sql: &str, now: f64) -> Result<u64, QueueError> {
        let ids = self.select(selector).await?;
        let mut tx = self.begin().await?;
        let mut n = 0;
        for id in ids {
            n += sqlx::query(sql)
                .bind(id)
                .bind(now)
                .execute(&mut *tx)
                .await
                .map_err(self.db())?
                .rows_affected();
        }
        tx.commit().await.map_err(self.db())?;
        Ok(n)
    }

    /// Job ids matching a selector: an id, a hash prefix (>= 6 characters) or a campaign.
    pub async fn select(&self, selector: &str) -> Result<Vec<i64>, QueueError> {
        let db = self.db();
        let mut ids: Vec<i64> = Vec::new();
        if let Ok(id) = selector.parse::<i64>() {
            ids = sqlx::query_scalar("SELECT id FROM jobs WHERE id = ?1")
                .bind(id)
                .fetch_all(&self.reader)
                .await
                .map_err(&db)?;
        }
        if ids.is_empty() && selector.len() >= 6 && selector.chars().all(|c| c.is_ascii_hexdigit()) {
            ids = sqlx::query_scalar("SELECT id FROM jobs WHERE hash LIKE ?1 || '%'")
                .bind(selector)
                .fetch_all(&self.reader)
                .await
                .map_err(&db)?;
        }
        if ids.is_empty() {
            ids = sqlx::query_scalar(
                "SELECT m.job_id FROM memberships m JOIN campaigns c ON c.id = m.campaign_id WHERE c.name = ?1 ORDER BY m.seq",
            )
            .bind(selector)
            .fetch_all(&self.reader)
            .await
            .map_err(&db)?;
        }
        if ids.is_empty() {
            return Err(QueueError::NotFound { what: "job or campaign", selector: selector.into() });
        }
        Ok(ids)
    }

    /// State counts, running jobs, lost leases and failures by cause.
    pub async fn status(&self, campaign: Option<&str>) -> Result<Status, QueueError> {
        let filter =
            "(?1 IS NULL OR EXISTS (SELECT 1 FROM memberships m JOIN campaigns c ON c.id = m.campaign_id
                       WHERE m.job_id = jobs.id AND c.name = ?1))";
        let db = self.db();
        let states = sqlx::query(&format!(
            "SELECT state, COUNT(*) FROM jobs WHERE {filter} GROUP BY state ORDER BY state"
        ))
        .bind(campaign)
        .fetch_all(&self.reader)
        .await
        .map_err(&db)?
        .iter()
        .map(|r| (r.get::<String, _>(0), r.get::<i64, _>(1)))
        .collect();
        let running = sqlx::query(&format!(
            "SELECT id, progress_t, t_end, COALESCE(lease_expires, 0.0), COALESCE(lease_owner, ''),
                    COALESCE((SELECT started_at FROM attempts a WHERE a.job_id = jobs.id AND a.token = jobs.lease_token), 0.0),
                    COALESCE((SELECT resumed_from_t FROM attempts a WHERE a.job_id = jobs.id AND a.token = jobs.lease_token), 0.0)
             FROM jobs WHERE state = 'running' AND {filter} ORDER BY id"
        ))
        .bind(campaign)
        .fetch_all(&self.reader)
        .await
        .map_err(&db)?
        .iter()
        .map(|r| RunningJob {
            job: r.get(0),
            progress_t: r.get(1),
            t_end: r.get(2),
            lease_expires: r.get(3),
            owner: r.get(4),
            started_at: r.get(5),
            resumed_from_t: r.get(6),
        })
        .collect();
        let lost = sqlx::query_scalar(&format!(
            "SELECT COUNT(*) FROM attempts WHERE outcome = 'lost' AND job_id IN (SELECT id FROM jobs WHERE {filter})"
        ))
        .bind(campaign)
        .fetch_one(&self.reader)
        .await
        .map_err(&db)?;
        let failures = sqlx::query(&format!(
            "SELECT cause, COUNT(*) FROM (
                 SELECT 'numerical: ' || COALESCE(kind, '?') AS cause FROM results WHERE status = 'numerical'
                   AND job_id IN (SELECT id FROM jobs WHERE {filter})
                 UNION ALL
                 SELECT 'attempt: ' || COALESCE(error, '?') FROM attempts WHERE outcome IN ('failed', 'lost')
                   AND job_id IN (SELECT id FROM jobs WHERE {filter}))
             GROUP BY cause ORDER BY COUNT(*) DESC"
        ))
        .bind(campaign)
        .fetch_all(&self.reader)
        .await
        .map_err(&db)?
        .iter()
        .map(|r| (r.get::<String, _>(0), r.get::<i64, _>(1)))
        .collect();
        Ok(Status { states, running, lost, failures })
    }

    /// Runs a read-only query; returns column names and rows of JSON values.
    pub async fn query(&self, sql: &str) -> Result<(Vec<String>, Vec<Vec<serde_json::Value>>), QueueError> {
        use sqlx::{Column, TypeInfo, ValueRef};
        let rows =
            sqlx::query(sql).fetch_all(&self.reader).await.map_err(|e| QueueError::Query(e.to_string()))?;
        let mut names = Vec::new();
        if rows.is_empty() {
            use sqlx::Executor;
            let d = (&self.reader).describe(sql).await.map_err(|e| QueueError::Query(e.to_string()))?;
            names = d.columns().iter().map(|c| c.name().to_string()).collect();
        }
        let mut out = Vec::new();
        for (k, r) in rows.iter().enumerate() {
            if k == 0 {
                names = r.columns().iter().map(|c| c.name().to_string()).collect();
            }
            let mut vals = Vec::new();
            for i in 0..r.columns().len() {
                let raw = r.try_get_raw(i).map_err(|e| QueueError::Query(e.to_string()))?;
                let v = if raw.is_null() {
                    serde_json::Value::Null
                } else {
                    match raw.type_info().name() {
                        "INTEGER" => serde_json::json!(r.get::<i64, _>(i)),
                        "REAL" => serde_json::json!(r.get::<f64, _>(i)),
                        "BLOB" => serde_json::json!(format!("<{} bytes>", r.get::<Vec<u8>, _>(i).len())),
                        _ => serde_json::json!(r.get::<String, _>(i)),
                    }
                };
                vals.push(v);
            }
            out.push(vals);
        }
        Ok((names, out))
    }

    /// Everything about one job, as JSON: spec, hash, params, attempts, checkpoints, result.
    pub async fn explain(&self, selector: &str) -> Result<Vec<serde_json::Value>, QueueError> {
        let mut out = Vec::new();
        for id in self.select(selector).await? {
            let job = self.query(&(format!(
                "SELECT id, hash, state, attempts, max_attempts, lease_token, lease_owner, lease_expires, progress_t, t_end,
                        last_error, spec FROM jobs WHERE id = {id}"
            )))
            .await?;
            let params = self
                .query(&format!("SELECT name, value FROM params WHERE job_id = {id} ORDER BY name"))
                .await?;
            let attempts = self
                .query(&format!(
                    "SELECT id, token, worker, host, pid, started_at, heartbeat_at, ended_at, outcome, error, resumed_from_t,
                            wall_s, cpu_s, steps, rejected, provenance FROM attempts WHERE job_id = {id} ORDER BY id"
                ))
                .await?;
            let checkpoints = self
                .query(&format!(
                    "SELECT id, attempt_id, t, samples, created_at, checksum, length(data) AS bytes FROM checkpoints
                     WHERE job_id = {id} ORDER BY id"
                ))
                .await?;
            let result = self
                .query(&format!("SELECT status, kind, reason, t_reached FROM results WHERE job_id = {id}"))
                .await?;
            let campaigns = self
                .query(&format!(
                    "SELECT c.name, m.seq FROM memberships m JOIN campaigns c ON c.id = m.campaign_id WHERE m.job_id = {id}"
                ))
                .await?;
            let table = |(names, rows): (Vec<String>, Vec<Vec<serde_json::Value>>)| -> serde_json::Value {
                rows.into_iter()
                    .map(|r| names.iter().cloned().zip(r).collect::<serde_json::Map<_, _>>().into())
                    .collect::<Vec<serde_json::Value>>()
                    .into()
            };
            out.push(serde_json::json!({
                "job": table(job).get(0).cloned(),
                "campaigns": table(campaigns),
                "params": table(params),
                "attempts": table(attempts),
                "checkpoints": table(checkpoints),
                "result": table(result).get(0).cloned(),
            }));
        }
        Ok(out)
    }

    /// Stores labels (job, classifier version, label, metrics JSON), replacing a job's
    /// label of the same version.
    pub async fn put_labels(
        &self,
        labels: &[(i64, i64, String, String)],
        now: f64,
    ) -> Result<(), QueueError> {
        let mut tx = self.begin().await?;
        for (job, version, label, metrics) in labels {
            sqlx::query(
                "INSERT OR REPLACE INTO labels (job_id, classifier_version, label, metrics, created_at) VALUES (?1, ?2, ?3, ?4, ?5)",
            )
            .bind(job)
            .bind(version)
            .bind(label)
            .bind(metrics)
            .bind(now)
            .execute(&mut *tx)
            .await
            .map_err(self.db())?;
        }
        tx.commit().await.map_err(self.db())
    }

    /// Closes the pools.
    pub async fn close(&self) {
        self.writer.close().await;
        self.reader.close().await;
    }
}

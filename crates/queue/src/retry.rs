//! Riding out a database server that goes away, and deadlocks. On PostgreSQL, an operation that fails
//! because the server cannot be reached (stopped, restarting, a broken connection, no
//! free connection) is tried again with back-off (0.2 s doubling to 5 s) for up to
//! `SETTLE_PG_RETRY_S` seconds (default 300); then the error is returned, naming the
//! server. A transaction that failed so rolled back and changed nothing, so trying again
//! is safe; the one case where it did change something (the server committed, then the
//! connection broke before the answer came) is caught for the writes that are not
//! idempotent: a claim looks first for the claim this worker already holds, and a
//! completion, release or failure whose fence then refuses checks whether its own attempt
//! already ended so. SQLite has no server: its errors are returned at once.

use std::future::Future;
use std::time::{Duration, Instant};

use sqlx::Row;

use crate::error::QueueError;
use crate::lease::job_settings;
use crate::open::{transient, Backend, Store, MAX_BACKOFF_S};
use crate::types::{
    AttemptEnd, Claim, Claimant, JobResult, NewCampaign, NewCheckpoint, NewJob, NewLabel, SampleRow, Status,
    StoredCheckpoint, Submitted,
};

fn retry_budget() -> Duration {
    let s = std::env::var("SETTLE_PG_RETRY_S").ok().and_then(|s| s.parse::<f64>().ok()).unwrap_or(300.0);
    Duration::from_secs_f64(s.clamp(0.0, 86_400.0))
}

impl Store {
    /// Runs `op`, and on PostgreSQL runs it again while it fails for want of the server.
    /// `op` gets the number of the try (0 first).
    async fn retrying<T, F, Fut>(&self, mut op: F) -> Result<T, QueueError>
    where
        F: FnMut(u32) -> Fut,
        Fut: Future<Output = Result<T, QueueError>>,
    {
        if self.backend == Backend::Sqlite {
            return op(0).await;
        }
        let start = Instant::now();
        let budget = retry_budget();
        let mut wait = 0.2;
        let (mut k, mut deadlocks) = (0, 0);
        loop {
            match op(k).await {
                // PostgreSQL may end a transaction that met another's locks in a deadlock (a
                // claim's bookkeeping against a live worker writing to a job whose lease just
                // expired); it rolled back and changed nothing: tried again at once
                Err(QueueError::Db { cause: sqlx::Error::Database(d), .. })
                    if deadlocks < 5 && d.code().is_some_and(|c| c == "40P01" || c == "40001") =>
                {
                    deadlocks += 1;
                    k += 1;
                }
                Err(QueueError::Db { path, cause }) if transient(&cause) => {
                    self.note_unreachable();
                    if start.elapsed() + Duration::from_secs_f64(wait) > budget {
                        return Err(QueueError::Unreachable {
                            path,
                            seconds: start.elapsed().as_secs_f64(),
                            cause: cause.to_string(),
                        });
                    }
                    tokio::time::sleep(Duration::from_secs_f64(wait)).await;
                    wait = (wait * 2.0).min(MAX_BACKOFF_S);
                    k += 1;
                }
                other => return other,
            }
        }
    }

    /// The claim `worker` holds now (its attempt running, its token current), if any.
    async fn held_by(&self, worker: &str) -> Result<Option<Claim>, QueueError> {
        let row = sqlx::query(
            "SELECT j.id, j.lease_token, j.attempts, j.spec, a.id FROM attempts a JOIN jobs j ON j.id = a.job_id
             WHERE a.worker = $1 AND a.outcome = 'running' AND j.state = 'running' AND j.lease_token = a.token
             ORDER BY a.id DESC LIMIT 1",
        )
        .bind(worker)
        .fetch_optional(&self.writer)
        .await
        .map_err(self.db())?;
        let Some(r) = row else { return Ok(None) };
        let job: i64 = r.get(0);
        let mut conn = self.writer.acquire().await.map_err(self.db())?;
        let settings = job_settings(&mut conn, job).await.map_err(self.db())?;
        Ok(Some(Claim {
            job,
            token: r.get(1),
            attempt: r.get(4),
            attempt_no: r.get(2),
            spec: r.get(3),
            checkpoint_interval_s: settings.interval,
            snapshot_dt: settings.snapshot_dt,
            stop_when_decided: settings.stop_when_decided,
            checkpointed: settings.checkpointed,
            claim_s: 0.0,
        }))
    }

    /// After a refused retry of an attempt's end: whether the attempt already ended with
    /// `outcome` (the first try committed; its answer was lost).
    async fn ended_as(&self, claim: &Claim, outcome: &str) -> Result<bool, QueueError> {
        let n: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM attempts WHERE id = $1 AND outcome = $2")
            .bind(claim.attempt)
            .bind(outcome)
            .fetch_one(&self.writer)
            .await
            .map_err(self.db())?;
        Ok(n == 1)
    }

    /// Claims the next job in one statement: queued jobs, and running jobs whose lease has
    /// expired; the attempt is counted and recorded here. Jobs whose lease expired with no
    /// attempts left are failed first. `campaign` restricts the claim to one campaign.
    pub async fn claim(
        &self,
        who: &Claimant<'_>,
        campaign: Option<&str>,
        now: f64,
        lease_s: f64,
    ) -> Result<Option<Claim>, QueueError> {
        let asked = Instant::now();
        let claim = self
            .retrying(|k| async move {
                if k > 0 {
                    // an earlier try may have claimed (committed, answer lost): take that one
                    if let Some(held) = self.held_by(who.worker).await? {
                        return Ok(Some(held));
                    }
                }
                self.claim_once(who, campaign, now, lease_s).await
            })
            .await?;
        Ok(claim.map(|c| Claim { claim_s: asked.elapsed().as_secs_f64(), ..c }))
    }

    /// Renews the lease and records progress.
    pub async fn heartbeat(
        &self,
        claim: &Claim,
        now: f64,
        lease_s: f64,
        progress_t: f64,
    ) -> Result<(), QueueError> {
        self.retrying(|_| self.heartbeat_once(claim, now, lease_s, progress_t)).await
    }

    /// The live attempts (current token, job running) of workers on `host`: (job, token,
    /// pid, started_at), for a worker on the same host to check whether their processes
    /// still exist.
    pub async fn running_on_host(&self, host: &str) -> Result<Vec<(i64, i64, i64, f64)>, QueueError> {
        self.retrying(|_| self.running_on_host_once(host)).await
    }

    /// Ends the lease of `job` now, if its token is still `token`: for a worker on the
    /// lease holder's host that found the holder's process gone. The next claim takes the
    /// job as it takes any expired lease (the attempt lost; not counted if it made
    /// progress). Returns whether the lease was ended.
    pub async fn expire_lease(&self, job: i64, token: i64, now: f64) -> Result<bool, QueueError> {
        self.retrying(|_| self.expire_lease_once(job, token, now)).await
    }

    /// Stores labels, replacing a job's label of the same version.
    pub async fn put_labels(&self, labels: &[NewLabel], now: f64) -> Result<(), QueueError> {
        self.retrying(|_| self.put_labels_once(labels, now)).await
    }

    /// State counts, running jobs, lost leases and failures by cause.
    pub async fn status(&self, campaign: Option<&str>) -> Result<Status, QueueError> {
        self.retrying(|_| self.status_once(campaign)).await
    }

    /// Stores the samples since the last checkpoint and a new checkpoint, atomically and
    /// fenced; keeps the newest few checkpoints of the job.
    pub async fn checkpoint(
        &self,
        claim: &Claim,
        samples: &[SampleRow],
        ck: &NewCheckpoint<'_>,
        now: f64,
    ) -> Result<(), QueueError> {
        self.retrying(|_| self.checkpoint_once(claim, samples, ck, now)).await
    }

    /// The newest checkpoint of a job whose checksum verifies, with the corrupted ones met
    /// on the way (newest first).
    pub async fn latest_checkpoint(
        &self,
        job: i64,
    ) -> Result<(Option<StoredCheckpoint>, Vec<QueueError>), QueueError> {
        self.retrying(|_| self.latest_checkpoint_once(job)).await
    }

    /// Discards samples at or after index `from` (a resumed attempt recomputes them) and
    /// records where the attempt resumed from.
    pub async fn truncate_samples(
        &self,
        claim: &Claim,
        from: i64,
        resumed_from_t: Option<f64>,
        now: f64,
    ) -> Result<(), QueueError> {
        self.retrying(|_| self.truncate_samples_once(claim, from, resumed_from_t, now)).await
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
        self.retrying(|k| async move {
            match self.complete_once(claim, samples, result, end, now).await {
                Err(QueueError::LeaseLost { .. }) if k > 0 && self.ended_as(claim, "done").await? => Ok(()),
                other => other,
            }
        })
        .await
    }

    /// Ends the attempt of a job whose label is in doubt (`run.confirm`) and queues the job
    /// again from t = 0 with `spec` (its confirming scene), in one transaction: its
    /// samples, frames and checkpoints go (the first pass's attempt row, its cost and
    /// provenance stay), its attempts are allowed anew. The attempt's outcome is `done`.
    pub async fn requeue_confirming(
        &self,
        claim: &Claim,
        spec: &str,
        end: &AttemptEnd,
        now: f64,
    ) -> Result<(), QueueError> {
        self.retrying(|k| async move {
            match self.requeue_confirming_once(claim, spec, end, now).await {
                Err(QueueError::LeaseLost { .. }) if k > 0 && self.ended_as(claim, "done").await? => Ok(()),
                other => other,
            }
        })
        .await
    }

    /// `release` once more after a write failed (a full disk): on SQLite the write-ahead
    /// log is first moved into the database file as far as it goes, so that the release's
    /// few pages can reuse the log's space instead of growing it.
    pub async fn release_after_error(
        &self,
        claim: &Claim,
        end: &AttemptEnd,
        now: f64,
    ) -> Result<(), QueueError> {
        if self.backend == Backend::Sqlite {
            let _ = sqlx::query("PRAGMA wal_checkpoint(PASSIVE)").execute(&self.writer).await;
        }
        self.release(claim, end, now).await
    }

    /// Gives the job back after a graceful stop: queued again, and the attempt does not
    /// count against max_attempts.
    pub async fn release(&self, claim: &Claim, end: &AttemptEnd, now: f64) -> Result<(), QueueError> {
        self.retrying(|k| async move {
            match self.release_once(claim, end, now).await {
                Err(QueueError::LeaseLost { .. }) if k > 0 && self.ended_as(claim, "released").await? => {
                    Ok(())
                }
                other => other,
            }
        })
        .await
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
        self.retrying(|k| async move {
            match self.fail_once(claim, error, end, now).await {
                Err(QueueError::LeaseLost { .. }) if k > 0 && self.ended_as(claim, "failed").await? => Ok(()),
                other => other,
            }
        })
        .await
    }

    /// After a lost lease: if the job was cancelled while this attempt ran (its attempt
    /// already ended as cancelled), adds the attempt's cost to that row and says so;
    /// otherwise (another worker claimed the job) changes nothing and returns false.
    pub async fn cancelled_attempt(&self, claim: &Claim, end: &AttemptEnd) -> Result<bool, QueueError> {
        self.retrying(|_| self.cancelled_attempt_once(claim, end)).await
    }

    /// Submits a campaign and its jobs: an existing job (same hash) is left untouched and
    /// only joined to the campaign. (Trying again is safe: jobs are matched by hash.)
    pub async fn submit(
        &self,
        c: &NewCampaign<'_>,
        jobs: &[NewJob],
        now: f64,
    ) -> Result<Submitted, QueueError> {
        self.submit_reporting(c, jobs, now, &|_| {}).await
    }

    /// `submit`, calling `progress` with the number of jobs written so far every
    /// `SUBMIT_PROGRESS_EVERY` jobs and at the end (before the one commit: nothing is
    /// visible until every job is written). A retried submission starts its count again.
    pub async fn submit_reporting(
        &self,
        c: &NewCampaign<'_>,
        jobs: &[NewJob],
        now: f64,
        progress: &(dyn Fn(usize) + Send + Sync),
    ) -> Result<Submitted, QueueError> {
        self.retrying(|_| self.submit_once(c, jobs, now, progress)).await
    }
}

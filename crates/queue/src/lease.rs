//! Claims, leases and the fence. A claim is one `UPDATE ... WHERE id = (SELECT ...)
//! RETURNING` that counts the attempt and bumps the job's fencing token; every later write
//! of the holder goes through [`Store::fenced`], which changes the job row only while the
//! holder's token is current and the job is running, and must change exactly one row.

use sqlx::{Any, Row, Transaction};

use crate::error::QueueError;
use crate::open::{Backend, Store};
use crate::types::{Claim, Claimant};

/// What a claim hands its worker besides the job.
pub(crate) struct JobSettings {
    /// The checkpoint interval of its campaigns (the smallest; 60 s by default).
    pub interval: f64,
    /// Their smallest positive snapshot_dt (0: none).
    pub snapshot_dt: f64,
    /// Whether every campaign of the job asks to stop once decided, and the job was not
    /// extended.
    pub stop_when_decided: bool,
    /// Whether it has any checkpoint to resume from.
    pub checkpointed: bool,
}

/// The settings of job `job` (see `JobSettings`).
pub(crate) async fn job_settings(
    conn: &mut sqlx::AnyConnection,
    job: i64,
) -> Result<JobSettings, sqlx::Error> {
    let (interval, snapshot_dt, decided, checkpointed): (f64, f64, i64, i64) = sqlx::query_as(
        "SELECT COALESCE(MIN(c.checkpoint_interval_s), 60.0), COALESCE(MIN(NULLIF(c.snapshot_dt, 0)), 0.0),
                CASE WHEN MIN(CASE WHEN c.stop_when = 'decided' THEN 1 ELSE 0 END) = 1
                      AND NOT EXISTS (SELECT 1 FROM jobs j WHERE j.id = $1 AND j.extended_from IS NOT NULL)
                     THEN 1 ELSE 0 END,
                CASE WHEN EXISTS (SELECT 1 FROM checkpoints k WHERE k.job_id = $1) THEN 1 ELSE 0 END
         FROM memberships m JOIN campaigns c ON c.id = m.campaign_id WHERE m.job_id = $1",
    )
    .bind(job)
    .fetch_one(conn)
    .await?;
    Ok(JobSettings {
        interval,
        snapshot_dt,
        stop_when_decided: decided != 0,
        checkpointed: checkpointed != 0,
    })
}

/// A change to a claimed job's row, made only by the holder of its current token.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum JobChange<'a> {
    /// No change but `updated_at` (a write that only needs the fence).
    Touch,
    /// Progress reached: simulated time `t`.
    Progress(f64),
    /// Lease renewed for `lease_s` from now; progress reached at least `progress_t`.
    Renew {
        /// Lease length, seconds.
        lease_s: f64,
        /// Simulated time reached.
        progress_t: f64,
    },
    /// Done at simulated time `t_reached`.
    Done(f64),
    /// Given back: queued, and the attempt does not count.
    Release,
    /// Failed with `error`: queued again while attempts remain, else failed.
    Fail(&'a str),
    /// Queued again from t = 0 with this spec, its attempts allowed anew (`run.confirm`:
    /// a label in doubt runs again at a tighter tolerance).
    Requeue(&'a str),
}

impl Store {
    /// Begins a write transaction and applies `change` to the claimed job's row, fenced by
    /// the claim's token; `LeaseLost` unless exactly one row changed. Returns the
    /// transaction and the store's "now" (the caller's, or the server's on PostgreSQL);
    /// the caller adds its own statements and commits.
    pub(crate) async fn fenced(
        &self,
        claim: &Claim,
        change: JobChange<'_>,
        now: f64,
    ) -> Result<(Transaction<'static, Any>, f64), QueueError> {
        let mut tx = self.begin().await?;
        let now = self.now_in(&mut tx, now).await?;
        let set = match change {
            JobChange::Touch => "updated_at = $3",
            JobChange::Progress(_) => "updated_at = $3, progress_t = $4",
            JobChange::Renew { .. } => "updated_at = $3, lease_expires = $3 + $4, progress_t = CASE WHEN progress_t > $5 THEN progress_t ELSE $5 END",
            JobChange::Done(_) => "updated_at = $3, state = 'done', lease_owner = NULL, progress_t = $4",
            JobChange::Release => {
                "updated_at = $3, state = 'queued', lease_owner = NULL, lease_expires = NULL, attempts = attempts - 1"
            }
            JobChange::Fail(_) => {
                "updated_at = $3, state = CASE WHEN attempts >= max_attempts THEN 'failed' ELSE 'queued' END,
                 lease_owner = NULL, lease_expires = NULL, last_error = $4"
            }
            JobChange::Requeue(_) => concat!(
                "updated_at = $3, state = 'queued', lease_owner = NULL, lease_expires = NULL, progress_t = 0, spec = $4,
                 last_error = NULL, ",
                attempts_anew!()
            ),
        };
        let sql = format!("UPDATE jobs SET {set} WHERE id = $1 AND lease_token = $2 AND state = 'running'");
        let q = sqlx::query(&sql).bind(claim.job).bind(claim.token).bind(now);
        let q = match change {
            JobChange::Touch | JobChange::Release => q,
            JobChange::Progress(t) | JobChange::Done(t) => q.bind(t),
            JobChange::Renew { lease_s, progress_t } => q.bind(lease_s).bind(progress_t),
            JobChange::Fail(text) | JobChange::Requeue(text) => q.bind(text),
        };
        let n = q.execute(&mut *tx).await.map_err(self.db())?.rows_affected();
        if n == 1 {
            Ok((tx, now))
        } else {
            Err(QueueError::LeaseLost { job: claim.job, token: claim.token })
        }
    }

    /// One try of `claim` (documented with the public operation, in `retry`).
    pub(crate) async fn claim_once(
        &self,
        who: &Claimant<'_>,
        campaign: Option<&str>,
        now: f64,
        lease_s: f64,
    ) -> Result<Option<Claim>, QueueError> {
        let db = self.db();
        let mut tx = self.begin().await?;
        // The bookkeeping of expired leases runs in one transaction at a time: on SQLite
        // every write transaction is alone; on PostgreSQL the claimer that gets the
        // advisory lock does it, and the others meanwhile claim only queued jobs (so an
        // expired job is never taken before its lost attempt is recorded), skipping the
        // rows other claims hold (`FOR UPDATE SKIP LOCKED`). On PostgreSQL one round trip
        // gets the lock, the server's clock and whether any lease has expired at all (if
        // none has, the bookkeeping is skipped, and so are expired jobs by this claim).
        let (now, housekeeping) = self.claim_clock(&mut tx, now).await?;
        if housekeeping {
            // a holder retrying through the outage tries again within MAX_BACKOFF_S of
            // the server's return: the grace covers that twice over, beside the lease
            let grace = self.came_back(lease_s).then_some(lease_s + 2.0 * crate::open::MAX_BACKOFF_S);
            self.record_expired(&mut tx, now, grace).await?;
        }
        let skip_locked = match self.backend {
            Backend::Sqlite => "",
            Backend::Postgres => " FOR UPDATE SKIP LOCKED",
        };
        let in_campaign = if campaign.is_some() {
            "\n                   AND EXISTS (SELECT 1 FROM memberships m JOIN campaigns c ON c.id = m.campaign_id
                               WHERE m.job_id = j.id AND c.name = $5)"
        } else {
            ""
        };
        let sql = format!(
            "UPDATE jobs SET state = 'running', attempts = attempts + 1, lease_token = lease_token + 1,
                 lease_owner = $1, lease_expires = $2 + $3, updated_at = $2
             WHERE id = (
                 SELECT j.id FROM jobs j
                 WHERE j.state IN ('queued', 'running')
                   AND (j.state = 'queued' OR ($4 AND j.state = 'running' AND j.lease_expires < $2))
                   AND j.attempts < j.max_attempts{in_campaign}
                 ORDER BY j.priority DESC, j.id LIMIT 1{skip_locked})
             RETURNING id, lease_token, attempts, spec"
        );
        let row = sqlx::query(&sql).bind(who.worker).bind(now).bind(lease_s).bind(housekeeping);
        // the campaign's clause only when there is one: inside an OR (`$n IS NULL OR
        // EXISTS ...`) PostgreSQL turns the EXISTS into a hash of every member of the
        // campaign, built at each claim
        let row = match campaign {
            Some(c) => row.bind(c),
            None => row,
        }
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
             VALUES ($1, $2, $3, $4, $5, $6, $6) RETURNING id",
        )
        .bind(job)
        .bind(token)
        .bind(who.worker)
        .bind(who.host)
        .bind(who.pid as i64)
        .bind(now)
        .fetch_one(&mut *tx)
        .await
        .map_err(&db)?;
        let settings = job_settings(&mut tx, job).await.map_err(&db)?;
        tx.commit().await.map_err(&db)?;
        Ok(Some(Claim {
            job,
            token,
            attempt,
            attempt_no,
            spec,
            checkpoint_interval_s: settings.interval,
            snapshot_dt: settings.snapshot_dt,
            stop_when_decided: settings.stop_when_decided,
            checkpointed: settings.checkpointed,
            claim_s: 0.0,
        }))
    }

    /// The claim's "now" and whether it does the bookkeeping of expired leases: on SQLite
    /// the caller's clock and always; on PostgreSQL one round trip gets the advisory lock,
    /// the server's clock and whether any lease has expired at all.
    async fn claim_clock(
        &self,
        tx: &mut Transaction<'static, Any>,
        now: f64,
    ) -> Result<(f64, bool), QueueError> {
        let db = self.db();
        Ok(match self.backend {
            Backend::Sqlite => (now, true),
            Backend::Postgres => {
                let clock = if self.server_clock {
                    "CAST(EXTRACT(EPOCH FROM now()) AS DOUBLE PRECISION)"
                } else {
                    "CAST($1 AS DOUBLE PRECISION)"
                };
                let sql = format!(
                    "WITH t AS (SELECT {clock} AS now)
                     SELECT pg_try_advisory_xact_lock(7353001), t.now,
                            EXISTS (SELECT 1 FROM jobs WHERE state = 'running' AND lease_expires < t.now)
                     FROM t"
                );
                let mut q = sqlx::query_as::<_, (bool, f64, bool)>(&sql);
                if !self.server_clock {
                    q = q.bind(now);
                }
                let (locked, now, expired) = q.fetch_one(&mut **tx).await.map_err(&db)?;
                (now, locked && expired)
            }
        })
    }

    /// Records that the server could not be reached just now (`retry` calls it).
    pub(crate) fn note_unreachable(&self) {
        self.unreachable_at.store(crate::open::wall_now().to_bits(), std::sync::atomic::Ordering::Relaxed);
    }

    /// Whether this store found the server unreachable within the last two leases (and
    /// 10 s): a claim now is one of the first after an outage, when every holder that
    /// computed on through it is still reconnecting.
    fn came_back(&self, lease_s: f64) -> bool {
        let at = f64::from_bits(self.unreachable_at.load(std::sync::atomic::Ordering::Relaxed));
        at > 0.0 && crate::open::wall_now() - at <= 2.0 * lease_s + 10.0
    }

    /// Expired leases. After an outage (`grace`: the claimer has just found the server
    /// unreachable, and gives this many seconds: its lease and twice the longest wait
    /// between two tries of a holder retrying through the outage) each lease that expired meanwhile and has
    /// had no grace yet is extended once, by `grace` from now, and kept: its holder
    /// computed on while it could not renew, and renews when it is back (the fence by
    /// token makes that safe), whichever worker reached the server first. Otherwise the
    /// attempt is lost, and a job out of attempts fails.
    async fn record_expired(
        &self,
        tx: &mut Transaction<'static, Any>,
        now: f64,
        grace: Option<f64>,
    ) -> Result<(), QueueError> {
        let db = self.db();
        if let Some(grace_s) = grace {
            let graced: Vec<(i64, i64)> = sqlx::query_as(
                "SELECT j.id, a.id FROM jobs j JOIN attempts a ON a.job_id = j.id AND a.token = j.lease_token
                 WHERE j.state = 'running' AND j.lease_expires < $1 AND a.outcome = 'running' AND a.grace_at IS NULL",
            )
            .bind(now)
            .fetch_all(&mut **tx)
            .await
            .map_err(&db)?;
            for (job, attempt) in graced {
                sqlx::query("UPDATE jobs SET lease_expires = $2 + $3 WHERE id = $1")
                    .bind(job)
                    .bind(now)
                    .bind(grace_s)
                    .execute(&mut **tx)
                    .await
                    .map_err(&db)?;
                sqlx::query("UPDATE attempts SET grace_at = $2 WHERE id = $1")
                    .bind(attempt)
                    .bind(now)
                    .execute(&mut **tx)
                    .await
                    .map_err(&db)?;
            }
        }
        // expired leases: the attempt is lost. One that made progress (stored a checkpoint)
        // died of its host (a kill, an out-of-memory kill, a lost node), not of its job:
        // it does not count against max_attempts; nor does one lost after an outage's
        // grace (the store's outage cost it). One that died without progress counts, so a
        // job that crashes its worker is caught.
        sqlx::query(
            "UPDATE jobs SET attempts = attempts - 1
             WHERE state = 'running' AND lease_expires < $1 AND (EXISTS
               (SELECT 1 FROM checkpoints c JOIN attempts a ON a.id = c.attempt_id
                WHERE c.job_id = jobs.id AND a.token = jobs.lease_token AND a.outcome = 'running')
               OR EXISTS (SELECT 1 FROM attempts a WHERE a.job_id = jobs.id AND a.token = jobs.lease_token
                          AND a.outcome = 'running' AND a.grace_at IS NOT NULL))",
        )
        .bind(now)
        .execute(&mut **tx)
        .await
        .map_err(&db)?;
        sqlx::query(
            "UPDATE attempts SET outcome = 'lost', ended_at = $1,
                 error = CASE WHEN grace_at IS NOT NULL
                              THEN 'lease expired after the store''s outage and a grace of one lease (not counted against max_attempts)'
                              WHEN EXISTS (SELECT 1 FROM checkpoints c WHERE c.attempt_id = attempts.id)
                              THEN 'lease expired after progress (not counted against max_attempts)'
                              ELSE 'lease expired' END
             WHERE outcome = 'running' AND job_id IN
               (SELECT id FROM jobs WHERE state = 'running' AND lease_expires < $1)
               AND token = (SELECT lease_token FROM jobs WHERE jobs.id = attempts.job_id)",
        )
        .bind(now)
        .execute(&mut **tx)
        .await
        .map_err(&db)?;
        sqlx::query(
            "UPDATE jobs SET state = 'failed', last_error = 'lease expired with no attempts left', updated_at = $1,
                 lease_owner = NULL
             WHERE state = 'running' AND lease_expires < $1 AND attempts >= max_attempts",
        )
        .bind(now)
        .execute(&mut **tx)
        .await
        .map_err(&db)?;
        Ok(())
    }

    /// One try of `heartbeat` (documented with the public operation, in `retry`).
    pub(crate) async fn heartbeat_once(
        &self,
        claim: &Claim,
        now: f64,
        lease_s: f64,
        progress_t: f64,
    ) -> Result<(), QueueError> {
        let (mut tx, now) = self.fenced(claim, JobChange::Renew { lease_s, progress_t }, now).await?;
        sqlx::query("UPDATE attempts SET heartbeat_at = $2 WHERE id = $1")
            .bind(claim.attempt)
            .bind(now)
            .execute(&mut *tx)
            .await
            .map_err(self.db())?;
        tx.commit().await.map_err(self.db())
    }

    /// One try of `running_on_host` (documented with the public operation, in `retry`).
    pub(crate) async fn running_on_host_once(
        &self,
        host: &str,
    ) -> Result<Vec<(i64, i64, i64, f64)>, QueueError> {
        sqlx::query_as(
            "SELECT a.job_id, a.token, a.pid, a.started_at FROM attempts a JOIN jobs j ON j.id = a.job_id
             WHERE a.host = $1 AND a.outcome = 'running' AND j.state = 'running' AND j.lease_token = a.token",
        )
        .bind(host)
        .fetch_all(&self.reader)
        .await
        .map_err(self.db())
    }

    /// One try of `expire_lease` (documented with the public operation, in `retry`).
    pub(crate) async fn expire_lease_once(&self, job: i64, token: i64, now: f64) -> Result<bool, QueueError> {
        let now = self.clock(now).await?;
        let n = sqlx::query(
            "UPDATE jobs SET lease_expires = $3 - 0.001 WHERE id = $1 AND lease_token = $2 AND state = 'running'
                 AND lease_expires >= $3",
        )
        .bind(job)
        .bind(token)
        .bind(now)
        .execute(&self.writer)
        .await
        .map_err(self.db())?
        .rows_affected();
        Ok(n == 1)
    }
}

#[cfg(test)]
mod tests {
    use crate::types::{Claimant, NewCampaign, NewJob};
    use crate::Store;

    /// Issue 22, item 7: after the store was unreachable, a claim gives each lease that
    /// expired meanwhile one grace instead of taking the job; its holder renews through the
    /// fence; a lease that expires again after its grace is lost without charging an
    /// attempt, even before any checkpoint. (The outage is what `retry` notes on
    /// PostgreSQL; here it is noted by hand, on SQLite, with the caller's clock.)
    #[test]
    fn an_outage_gives_expired_leases_one_grace_and_charges_no_attempt() {
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
        rt.block_on(async {
            let dir = tempfile::tempdir().unwrap();
            let s = Store::open(&dir.path().join("q.db")).await.unwrap();
            let c = NewCampaign {
                name: "c",
                file: "c.toml",
                definition: "text",
                checkpoint_interval_s: 60.0,
                snapshot_dt: 0.0,
                stop_when_decided: false,
                priority: 0,
                max_attempts: 1,
                replace: false,
            };
            let job = NewJob { hash: "aa00".into(), spec: "{}".into(), params: vec![], t_end: 10.0 };
            s.submit(&c, &[job], 0.0).await.unwrap();
            let who = |w| Claimant { worker: w, host: "h", pid: 1 };
            let a = s.claim(&who("A"), None, 0.0, 10.0).await.unwrap().unwrap();
            // the lease ran out at t = 10 while nobody could reach the store
            s.note_unreachable();
            assert!(
                s.claim(&who("B"), None, 11.0, 10.0).await.unwrap().is_none(),
                "taken despite the outage"
            );
            // its holder is back: the fence lets it renew (to 22), and nobody took it
            s.heartbeat(&a, 12.0, 10.0, 1.0).await.unwrap();
            assert!(s.claim(&who("B"), None, 21.0, 10.0).await.unwrap().is_none());
            // gone for good: its grace was given once, so it is lost at the next expiry;
            // with max_attempts = 1 and no checkpoint, the job would have failed
            let b = s.claim(&who("B"), None, 23.0, 10.0).await.unwrap().expect("the job, after its grace");
            assert_eq!((b.job, b.attempt_no), (a.job, 1), "the attempt lost to the outage was charged");
            let rows = s.attempts(a.job).await.unwrap();
            assert_eq!(rows[0].outcome.as_str(), "lost");
            assert!(rows[0].error.as_deref().unwrap_or("").contains("outage"), "{:?}", rows[0].error);
            // without an outage noted (another process's store), an expired lease is lost
            // at once, as before, and an attempt without progress is charged: the job has
            // used its one attempt and fails
            let fresh = Store::open(&dir.path().join("q.db")).await.unwrap();
            assert!(fresh.claim(&who("C"), None, 40.0, 10.0).await.unwrap().is_none());
            let (_, state) = fresh.query("SELECT state FROM jobs").await.unwrap();
            assert_eq!(state, [[serde_json::json!("failed")]]);
        });
    }
}

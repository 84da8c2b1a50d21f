//! What a user does to jobs: select them (by id, hash prefix or campaign), queue failed or
//! cancelled ones again, cancel queued or running ones.

use sqlx::Row;

use crate::error::QueueError;
use crate::open::Store;
use crate::types::CompletedJob;

impl Store {
    /// Queues failed or cancelled jobs again (`selector`: a job id, a hash prefix, or a
    /// campaign name), with as many fresh attempts as they had at submission. Returns the
    /// number of jobs.
    pub async fn retry(&self, selector: &str, now: f64) -> Result<u64, QueueError> {
        self.update_selected(
            selector,
            &[concat!(
                "UPDATE jobs SET state = 'queued', ",
                attempts_anew!(),
                ", updated_at = $2, last_error = NULL WHERE id = $1 AND state IN ('failed', 'cancelled')"
            )],
            now,
        )
        .await
    }

    /// Cancels queued or running jobs: a running job's worker loses its lease, and its
    /// attempt ends now as cancelled (the worker adds its cost when it notices).
    pub async fn cancel(&self, selector: &str, now: f64) -> Result<u64, QueueError> {
        self.update_selected(
            selector,
            &[
                "UPDATE jobs SET state = 'cancelled', lease_owner = NULL, lease_token = lease_token + 1, updated_at = $2
                 WHERE id = $1 AND state IN ('queued', 'running')",
                "UPDATE attempts SET outcome = 'cancelled', ended_at = $2, error = 'the job was cancelled'
                 WHERE job_id = $1 AND outcome = 'running'",
            ],
            now,
        )
        .await
    }

    /// Runs the statements ($1 = job id, $2 = now) for every job `selector` names, in one
    /// transaction; the later statements run only for a job the first one changed. Returns
    /// the number of jobs changed.
    async fn update_selected(&self, selector: &str, sql: &[&str], now: f64) -> Result<u64, QueueError> {
        let ids = self.select(selector).await?;
        let mut tx = self.begin().await?;
        let now = self.now_in(&mut tx, now).await?;
        let mut n = 0;
        for id in ids {
            for (k, sql) in sql.iter().enumerate() {
                let changed = sqlx::query(sql)
                    .bind(id)
                    .bind(now)
                    .execute(&mut *tx)
                    .await
                    .map_err(self.db())?
                    .rows_affected();
                if k == 0 {
                    if changed == 0 {
                        // the job was not in a state the change applies to
                        break;
                    }
                    n += changed;
                }
            }
        }
        tx.commit().await.map_err(self.db())?;
        Ok(n)
    }

    /// Job ids matching a selector: an id, a hash prefix (>= 6 characters) or a campaign.
    pub async fn select(&self, selector: &str) -> Result<Vec<i64>, QueueError> {
        let db = self.db();
        let mut ids: Vec<i64> = Vec::new();
        if let Ok(id) = selector.parse::<i64>() {
            ids = sqlx::query_scalar("SELECT id FROM jobs WHERE id = $1")
                .bind(id)
                .fetch_all(&self.reader)
                .await
                .map_err(&db)?;
        }
        if ids.is_empty() && selector.len() >= 6 && selector.chars().all(|c| c.is_ascii_hexdigit()) {
            ids = sqlx::query_scalar("SELECT id FROM jobs WHERE hash LIKE $1 || '%'")
                .bind(selector)
                .fetch_all(&self.reader)
                .await
                .map_err(&db)?;
        }
        if ids.is_empty() {
            ids = sqlx::query_scalar(
                "SELECT m.job_id FROM memberships m JOIN campaigns c ON c.id = m.campaign_id WHERE c.name = $1 ORDER BY m.seq",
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

    /// The finished jobs of a campaign that ended completed (not on a numerical outcome),
    /// with their spec and t_end: what `extend` may run on.
    pub async fn completed_jobs(&self, campaign: &str) -> Result<Vec<CompletedJob>, QueueError> {
        let rows = sqlx::query(
            "SELECT j.id, j.spec, j.t_end, CASE WHEN r.kind = 'decided' THEN 1 ELSE 0 END
             FROM jobs j JOIN results r ON r.job_id = j.id
             JOIN memberships m ON m.job_id = j.id JOIN campaigns c ON c.id = m.campaign_id
             WHERE c.name = $1 AND j.state = 'done' AND r.status = 'completed' ORDER BY j.id",
        )
        .bind(campaign)
        .fetch_all(&self.reader)
        .await
        .map_err(self.db())?;
        Ok(rows
            .into_iter()
            .map(|r| CompletedJob {
                job: r.get(0),
                spec: r.get(1),
                t_end: r.get(2),
                decided: r.get::<i64, _>(3) != 0,
            })
            .collect())
    }

    /// Extends a finished job to the later `t_end`, whose spec is `spec`: queued again
    /// with a full set of attempts, its result and labels removed (its samples and
    /// checkpoints stay; the next attempt resumes from the newest checkpoint and recomputes
    /// the samples after it bit for bit). Its hash, the identity it was submitted with, is
    /// kept; `extended_from` keeps the t_end it was submitted with. Returns false when the
    /// job is not done or already reaches `t_end`.
    pub async fn extend(&self, job: i64, spec: &str, t_end: f64, now: f64) -> Result<bool, QueueError> {
        let db = self.db();
        let mut tx = self.begin().await?;
        let now = self.now_in(&mut tx, now).await?;
        let n = sqlx::query(concat!(
            "UPDATE jobs SET spec = $2, t_end = $3, extended_from = COALESCE(extended_from, t_end), state = 'queued', ",
            attempts_anew!(),
            ", last_error = NULL, updated_at = $4
             WHERE id = $1 AND state = 'done'
               AND (t_end < $3 OR EXISTS (SELECT 1 FROM results r WHERE r.job_id = $1 AND r.kind = 'decided'))",
        ))
        .bind(job)
        .bind(spec)
        .bind(t_end)
        .bind(now)
        .execute(&mut *tx)
        .await
        .map_err(&db)?
        .rows_affected();
        if n == 1 {
            for sql in [
                "DELETE FROM result_values WHERE job_id = $1",
                "DELETE FROM results WHERE job_id = $1",
                "DELETE FROM label_values WHERE job_id = $1",
                "DELETE FROM labels WHERE job_id = $1",
            ] {
                sqlx::query(sql).bind(job).execute(&mut *tx).await.map_err(&db)?;
            }
        }
        tx.commit().await.map_err(&db)?;
        Ok(n == 1)
    }

    /// A job's spec (opaque), or `NotFound`.
    pub async fn job_spec(&self, job: i64) -> Result<String, QueueError> {
        sqlx::query_scalar("SELECT spec FROM jobs WHERE id = $1")
            .bind(job)
            .fetch_optional(&self.reader)
            .await
            .map_err(self.db())?
            .ok_or(QueueError::NotFound { what: "job", selector: job.to_string() })
    }
}

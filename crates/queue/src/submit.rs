//! Submitting a campaign: jobs are identified by their content hash, so submitting twice
//! changes nothing and new grid points add only themselves; nothing is ever deleted.

use crate::error::QueueError;
use crate::open::Store;
use crate::types::{NewCampaign, NewJob, StoredCampaign, Submitted};

/// A submission reports its progress every this many jobs (`Store::submit_reporting`).
pub const SUBMIT_PROGRESS_EVERY: usize = 10_000;

impl Store {
    /// The stored definition of campaign `name`, if there is one.
    pub async fn campaign(&self, name: &str) -> Result<Option<StoredCampaign>, QueueError> {
        let row: Option<(String, String)> =
            sqlx::query_as("SELECT file, definition FROM campaigns WHERE name = $1")
                .bind(name)
                .fetch_optional(&self.reader)
                .await
                .map_err(self.db())?;
        Ok(row.map(|(file, definition)| StoredCampaign { file, definition }))
    }

    /// One try of `submit` (documented with the public operation, in `retry`).
    pub(crate) async fn submit_once(
        &self,
        c: &NewCampaign<'_>,
        jobs: &[NewJob],
        now: f64,
        progress: &(dyn Fn(usize) + Send + Sync),
    ) -> Result<Submitted, QueueError> {
        let mut tx = self.begin().await?;
        let db = self.db();
        let now = self.now_in(&mut tx, now).await?;
        sqlx::query(
            "INSERT INTO campaigns (name, file, definition, checkpoint_interval_s, created_at, updated_at, snapshot_dt,
                 stop_when)
             VALUES ($1, $2, $3, $4, $5, $5, $6, $7)
             ON CONFLICT (name) DO UPDATE SET file = $2, definition = $3, checkpoint_interval_s = $4, updated_at = $5,
                 snapshot_dt = $6, stop_when = $7",
        )
        .bind(c.name)
        .bind(c.file)
        .bind(c.definition)
        .bind(c.checkpoint_interval_s)
        .bind(now)
        .bind(c.snapshot_dt)
        .bind(if c.stop_when_decided { "decided" } else { "end" })
        .execute(&mut *tx)
        .await
        .map_err(&db)?;
        let campaign: i64 = sqlx::query_scalar("SELECT id FROM campaigns WHERE name = $1")
            .bind(c.name)
            .fetch_one(&mut *tx)
            .await
            .map_err(&db)?;
        let mut added = 0;
        for (seq, job) in jobs.iter().enumerate() {
            if seq > 0 && seq % SUBMIT_PROGRESS_EVERY == 0 {
                progress(seq);
            }
            // three statements a new job (its row with its id back, its parameters in one,
            // its membership): round trips are what a submission costs on PostgreSQL
            let new_id: Option<i64> = sqlx::query_scalar(
                "INSERT INTO jobs (hash, spec, state, priority, max_attempts, attempts_allowed, t_end, created_at, updated_at)
                 VALUES ($1, $2, 'queued', $3, $4, $4, $5, $6, $6) ON CONFLICT (hash) DO NOTHING RETURNING id",
            )
            .bind(&job.hash)
            .bind(&job.spec)
            .bind(c.priority)
            .bind(c.max_attempts)
            .bind(job.t_end)
            .bind(now)
            .fetch_optional(&mut *tx)
            .await
            .map_err(&db)?;
            let id: i64 = match new_id {
                Some(id) => id,
                None => sqlx::query_scalar("SELECT id FROM jobs WHERE hash = $1")
                    .bind(&job.hash)
                    .fetch_one(&mut *tx)
                    .await
                    .map_err(&db)?,
            };
            if new_id.is_some() {
                added += 1;
                if !job.params.is_empty() {
                    let rows: Vec<String> = (0..job.params.len())
                        .map(|k| format!("($1, ${}, ${})", 2 * k + 2, 2 * k + 3))
                        .collect();
                    let sql = format!("INSERT INTO params (job_id, name, value) VALUES {}", rows.join(", "));
                    let mut q = sqlx::query(&sql).bind(id);
                    for (k, v) in &job.params {
                        q = q.bind(k).bind(v);
                    }
                    q.execute(&mut *tx).await.map_err(&db)?;
                }
            }
            sqlx::query(
                "INSERT INTO memberships (campaign_id, job_id, seq) VALUES ($1, $2, $3)
                 ON CONFLICT (campaign_id, job_id) DO UPDATE SET seq = $3",
            )
            .bind(campaign)
            .bind(id)
            .bind(seq as i64)
            .execute(&mut *tx)
            .await
            .map_err(&db)?;
        }
        let dropped = if c.replace { self.drop_others(&mut tx, campaign, jobs, now).await? } else { 0 };
        progress(jobs.len());
        tx.commit().await.map_err(&db)?;
        if added > 0 {
            self.refresh_stats().await?;
        }
        Ok(Submitted { added, existing: jobs.len() - added, dropped })
    }

    /// A redefinition's jobs that left the campaign: their memberships removed, and a queued
    /// one that no campaign holds any more cancelled; returns how many left.
    async fn drop_others(
        &self,
        tx: &mut sqlx::Transaction<'static, sqlx::Any>,
        campaign: i64,
        jobs: &[NewJob],
        now: f64,
    ) -> Result<usize, QueueError> {
        let db = self.db();
        let keep: std::collections::HashSet<&str> = jobs.iter().map(|j| j.hash.as_str()).collect();
        let members: Vec<(i64, String)> = sqlx::query_as(
            "SELECT m.job_id, j.hash FROM memberships m JOIN jobs j ON j.id = m.job_id WHERE m.campaign_id = $1",
        )
        .bind(campaign)
        .fetch_all(&mut **tx)
        .await
        .map_err(&db)?;
        let gone: Vec<i64> =
            members.into_iter().filter(|(_, h)| !keep.contains(h.as_str())).map(|(id, _)| id).collect();
        let dropped = gone.len();
        for id in gone {
            sqlx::query("DELETE FROM memberships WHERE campaign_id = $1 AND job_id = $2")
                .bind(campaign)
                .bind(id)
                .execute(&mut **tx)
                .await
                .map_err(&db)?;
            // a queued job that no campaign holds any more would still be run by
            // `settle work`: cancel it (`settle retry` brings it back)
            sqlx::query(
                "UPDATE jobs SET state = 'cancelled', updated_at = $2,
                     last_error = 'dropped from its campaign by a redefinition'
                 WHERE id = $1 AND state = 'queued' AND NOT EXISTS (SELECT 1 FROM memberships WHERE job_id = $1)",
            )
            .bind(id)
            .bind(now)
            .execute(&mut **tx)
            .await
            .map_err(&db)?;
        }
        Ok(dropped)
    }
}

//! Submitting a campaign: jobs are identified by their content hash, so submitting twice
//! changes nothing and new grid points add only themselves; nothing is ever deleted.

use crate::error::QueueError;
use crate::open::Store;
use crate::types::{NewCampaign, NewJob, Submitted};

impl Store {
    /// Submits a campaign and its jobs: an existing job (same hash) is left untouched and
    /// only joined to the campaign.
    pub async fn submit(
        &self,
        c: &NewCampaign<'_>,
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
        .bind(c.name)
        .bind(c.file)
        .bind(c.definition)
        .bind(c.checkpoint_interval_s)
        .bind(now)
        .execute(&mut *tx)
        .await
        .map_err(&db)?;
        let campaign: i64 = sqlx::query_scalar("SELECT id FROM campaigns WHERE name = ?1")
            .bind(c.name)
            .fetch_one(&mut *tx)
            .await
            .map_err(&db)?;
        let mut added = 0;
        for (seq, job) in jobs.iter().enumerate() {
            let inserted = sqlx::query(
                "INSERT INTO jobs (hash, spec, state, priority, max_attempts, attempts_allowed, t_end, created_at, updated_at)
                 VALUES (?1, ?2, 'queued', ?3, ?4, ?4, ?5, ?6, ?6) ON CONFLICT (hash) DO NOTHING",
            )
            .bind(&job.hash)
            .bind(&job.spec)
            .bind(c.priority)
            .bind(c.max_attempts)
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
}

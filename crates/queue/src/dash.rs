//! Reads for a live view of the store (`settle serve`): each a few short statements whose
//! cost grows with a page, not with the campaign (a page of jobs by the campaign's order
//! over `memberships_by_seq`), except the phase diagram's cells and the throughput, which
//! read two numbers and a label per job. Every value a caller gives is bound, never
//! written into the SQL.

use std::collections::BTreeMap;

use sqlx::Row;

use crate::error::QueueError;
use crate::open::Store;
use crate::types::{JobState, Params};

/// A campaign's progress.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CampaignProgress {
    /// Campaign name.
    pub name: String,
    /// Its id.
    pub id: i64,
    /// (state, jobs), for the states that have jobs.
    pub states: Vec<(JobState, i64)>,
    /// CPU seconds of every attempt of its jobs.
    pub cpu_s: f64,
    /// CPU seconds of the attempts of its finished jobs.
    pub done_cpu_s: f64,
    /// Attempts whose lease was lost.
    pub lost: i64,
    /// Failed jobs by error: (error, jobs).
    pub failures: Vec<(String, i64)>,
    /// Labelled jobs (any classifier version).
    pub labelled: i64,
}

impl CampaignProgress {
    /// Jobs in `state`.
    pub fn count(&self, state: JobState) -> i64 {
        self.states.iter().filter(|s| s.0 == state).map(|s| s.1).sum()
    }

    /// All its jobs.
    pub fn total(&self) -> i64 {
        self.states.iter().map(|s| s.1).sum()
    }
}

/// One job of a page.
#[derive(Debug, Clone, PartialEq)]
pub struct JobLine {
    /// Job id.
    pub id: i64,
    /// Position in the campaign.
    pub seq: i64,
    /// State.
    pub state: JobState,
    /// Simulated time reached, and the end.
    pub progress_t: f64,
    /// End time.
    pub t_end: f64,
    /// Attempts used.
    pub attempts: i64,
    /// The newest label and its classifier version.
    pub label: Option<(String, i64)>,
    /// CPU seconds of its attempts.
    pub cpu_s: f64,
    /// Its last error.
    pub last_error: Option<String>,
    /// Swept parameters.
    pub params: Params,
}

/// The order of a page of jobs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JobOrder {
    /// The campaign's order.
    Seq,
    /// Most CPU time first.
    Slowest,
    /// Failed jobs, then numerical outcomes and undetermined labels, most CPU first.
    Worst,
}

/// A job's label cell: parameters and newest label (None: not labelled yet).
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    /// Job id.
    pub job: i64,
    /// Swept parameters.
    pub params: Params,
    /// Its newest label.
    pub label: Option<String>,
}

impl Store {
    /// Every campaign's progress, by name.
    pub async fn progress(&self) -> Result<Vec<CampaignProgress>, QueueError> {
        let db = self.db();
        let mut out: BTreeMap<i64, CampaignProgress> = BTreeMap::new();
        for r in sqlx::query("SELECT id, name FROM campaigns ORDER BY name")
            .fetch_all(&self.reader)
            .await
            .map_err(&db)?
        {
            let id: i64 = r.get(0);
            out.insert(id, CampaignProgress { id, name: r.get(1), ..Default::default() });
        }
        for r in sqlx::query(
            "SELECT m.campaign_id, j.state, COUNT(*) FROM memberships m JOIN jobs j ON j.id = m.job_id
             GROUP BY m.campaign_id, j.state ORDER BY m.campaign_id, j.state",
        )
        .fetch_all(&self.reader)
        .await
        .map_err(&db)?
        {
            if let Some(c) = out.get_mut(&r.get::<i64, _>(0)) {
                c.states.push((self.parse::<JobState>("job state", r.get(1))?, r.get(2)));
            }
        }
        for r in sqlx::query(
            "SELECT m.campaign_id, SUM(COALESCE(a.cpu_s, 0)),
                    SUM(CASE WHEN j.state = 'done' THEN COALESCE(a.cpu_s, 0) ELSE 0 END),
                    SUM(CASE WHEN a.outcome = 'lost' THEN 1 ELSE 0 END)
             FROM memberships m JOIN jobs j ON j.id = m.job_id JOIN attempts a ON a.job_id = m.job_id
             GROUP BY m.campaign_id",
        )
        .fetch_all(&self.reader)
        .await
        .map_err(&db)?
        {
            if let Some(c) = out.get_mut(&r.get::<i64, _>(0)) {
                c.cpu_s = r.try_get::<Option<f64>, _>(1).map_err(&db)?.unwrap_or(0.0);
                c.done_cpu_s = r.try_get::<Option<f64>, _>(2).map_err(&db)?.unwrap_or(0.0);
                c.lost = r.try_get::<Option<i64>, _>(3).map_err(&db)?.unwrap_or(0);
            }
        }
        for r in sqlx::query(
            "SELECT m.campaign_id, COALESCE(j.last_error, '(no error recorded)'), COUNT(*) FROM memberships m
             JOIN jobs j ON j.id = m.job_id WHERE j.state = 'failed' GROUP BY m.campaign_id, j.last_error
             ORDER BY COUNT(*) DESC",
        )
        .fetch_all(&self.reader)
        .await
        .map_err(&db)?
        {
            if let Some(c) = out.get_mut(&r.get::<i64, _>(0)) {
                c.failures.push((r.get(1), r.get(2)));
            }
        }
        for r in sqlx::query(
            "SELECT m.campaign_id, COUNT(DISTINCT l.job_id) FROM memberships m JOIN labels l ON l.job_id = m.job_id
             GROUP BY m.campaign_id",
        )
        .fetch_all(&self.reader)
        .await
        .map_err(&db)?
        {
            if let Some(c) = out.get_mut(&r.get::<i64, _>(0)) {
                c.labelled = r.get(1);
            }
        }
        Ok(out.into_values().collect())
    }

    /// A page of a campaign's jobs (`offset`, at most `limit`), in `order`.
    pub async fn job_page(
        &self,
        campaign: i64,
        order: JobOrder,
        offset: i64,
        limit: i64,
    ) -> Result<Vec<JobLine>, QueueError> {
        let db = self.db();
        let (filter, order_by) = match order {
            JobOrder::Seq => ("", "m.seq"),
            JobOrder::Slowest => ("", "cpu DESC, m.seq"),
            JobOrder::Worst => (
                "AND (j.state = 'failed' OR EXISTS (SELECT 1 FROM results r WHERE r.job_id = j.id AND r.status <> 'completed')
                      OR EXISTS (SELECT 1 FROM labels l WHERE l.job_id = j.id AND l.label = 'undetermined'
                                 AND l.classifier_version = (SELECT MAX(classifier_version) FROM labels x WHERE x.job_id = j.id)))",
                "CASE WHEN j.state = 'failed' THEN 0 ELSE 1 END, cpu DESC, m.seq",
            ),
        };
        let sql = format!(
            "SELECT j.id, m.seq, j.state, j.progress_t, j.t_end, j.attempts, j.last_error,
                    (SELECT l.label FROM labels l WHERE l.job_id = j.id ORDER BY l.classifier_version DESC LIMIT 1),
                    (SELECT MAX(l.classifier_version) FROM labels l WHERE l.job_id = j.id),
                    COALESCE((SELECT SUM(a.cpu_s) FROM attempts a WHERE a.job_id = j.id), 0) AS cpu
             FROM memberships m JOIN jobs j ON j.id = m.job_id
             WHERE m.campaign_id = $1 {filter}
             ORDER BY {order_by} LIMIT $2 OFFSET $3"
        );
        let rows = sqlx::query(&sql)
            .bind(campaign)
            .bind(limit)
            .bind(offset)
            .fetch_all(&self.reader)
            .await
            .map_err(&db)?;
        let mut out = Vec::with_capacity(rows.len());
        for r in &rows {
            let label: Option<String> = r.try_get(7).map_err(&db)?;
            let version: Option<i64> = r.try_get(8).map_err(&db)?;
            out.push(JobLine {
                id: r.get(0),
                seq: r.get(1),
                state: self.parse::<JobState>("job state", r.get(2))?,
                progress_t: r.get(3),
                t_end: r.get(4),
                attempts: r.get(5),
                last_error: r.try_get(6).map_err(&db)?,
                label: label.zip(version),
                cpu_s: r
                    .try_get::<f64, _>(9)
                    .or_else(|_| r.try_get::<i64, _>(9).map(|v| v as f64))
                    .map_err(&db)?,
                params: Params::new(),
            });
        }
        let ids: Vec<i64> = out.iter().map(|j| j.id).collect();
        let mut params = self.params_of(&ids).await?;
        for j in &mut out {
            j.params = params.remove(&j.id).unwrap_or_default();
        }
        Ok(out)
    }

    /// The parameters of the jobs `ids`.
    async fn params_of(&self, ids: &[i64]) -> Result<BTreeMap<i64, Params>, QueueError> {
        let mut out: BTreeMap<i64, Params> = BTreeMap::new();
        for chunk in ids.chunks(200) {
            let marks: Vec<String> = (1..=chunk.len()).map(|i| format!("${i}")).collect();
            let sql =
                format!("SELECT job_id, name, value FROM params WHERE job_id IN ({})", marks.join(", "));
            let mut q = sqlx::query(&sql);
            for id in chunk {
                q = q.bind(id);
            }
            for r in q.fetch_all(&self.reader).await.map_err(self.db())? {
                out.entry(r.get(0)).or_default().insert(r.get(1), r.get(2));
            }
        }
        Ok(out)
    }

    /// Every job of a campaign as a cell of its phase diagram: parameters and newest label.
    pub async fn cells(&self, campaign: i64) -> Result<Vec<Cell>, QueueError> {
        let db = self.db();
        let rows = sqlx::query(
            "SELECT m.job_id,
                    (SELECT l.label FROM labels l WHERE l.job_id = m.job_id ORDER BY l.classifier_version DESC LIMIT 1)
             FROM memberships m WHERE m.campaign_id = $1 ORDER BY m.seq",
        )
        .bind(campaign)
        .fetch_all(&self.reader)
        .await
        .map_err(&db)?;
        let mut params: BTreeMap<i64, Params> = BTreeMap::new();
        for r in sqlx::query(
            "SELECT p.job_id, p.name, p.value FROM params p JOIN memberships m ON m.job_id = p.job_id WHERE m.campaign_id = $1",
        )
        .bind(campaign)
        .fetch_all(&self.reader)
        .await
        .map_err(&db)?
        {
            params.entry(r.get(0)).or_default().insert(r.get(1), r.get(2));
        }
        rows.iter()
            .map(|r| {
                let job: i64 = r.get(0);
                Ok(Cell {
                    job,
                    params: params.remove(&job).unwrap_or_default(),
                    label: r.try_get(1).map_err(&db)?,
                })
            })
            .collect()
    }

    /// When each of a campaign's results was stored (seconds since the epoch), in order.
    pub async fn finish_times(&self, campaign: i64) -> Result<Vec<f64>, QueueError> {
        sqlx::query_scalar(
            "SELECT r.created_at FROM results r JOIN memberships m ON m.job_id = r.job_id
             WHERE m.campaign_id = $1 ORDER BY r.created_at",
        )
        .bind(campaign)
        .fetch_all(&self.reader)
        .await
        .map_err(self.db())
    }

    /// A number that changes whenever a job changes state or progress, a result or a label
    /// is stored (what a live page polls): the newest job update and the counts of results
    /// and labels.
    pub async fn change_stamp(&self) -> Result<String, QueueError> {
        let db = self.db();
        let r = sqlx::query(
            "SELECT (SELECT MAX(updated_at) FROM jobs), (SELECT COUNT(*) FROM results), (SELECT COUNT(*) FROM labels)",
        )
        .fetch_one(&self.reader)
        .await
        .map_err(&db)?;
        let t: Option<f64> = r.try_get(0).map_err(&db)?;
        let (n, l): (i64, i64) = (r.get(1), r.get(2));
        Ok(format!("{}-{n}-{l}", t.unwrap_or(0.0)))
    }

    /// One job: (its brief, its spec, its result's status, kind and reason if finished).
    pub async fn job_detail(&self, job: i64) -> Result<Option<JobDetail>, QueueError> {
        let db = self.db();
        let Some(r) = sqlx::query(
            "SELECT j.hash, j.spec, j.state, j.progress_t, j.t_end, j.attempts, j.last_error, r.status, r.kind, r.reason
             FROM jobs j LEFT JOIN results r ON r.job_id = j.id WHERE j.id = $1",
        )
        .bind(job)
        .fetch_optional(&self.reader)
        .await
        .map_err(&db)?
        else {
            return Ok(None);
        };
        let label = sqlx::query(
            "SELECT label, metrics, classifier_version FROM labels WHERE job_id = $1 ORDER BY classifier_version DESC LIMIT 1",
        )
        .bind(job)
        .fetch_optional(&self.reader)
        .await
        .map_err(&db)?
        .map(|l| (l.get::<String, _>(0), l.get::<String, _>(1), l.get::<i64, _>(2)));
        let campaigns: Vec<String> = sqlx::query_scalar(
            "SELECT c.name FROM campaigns c JOIN memberships m ON m.campaign_id = c.id WHERE m.job_id = $1 ORDER BY c.name",
        )
        .bind(job)
        .fetch_all(&self.reader)
        .await
        .map_err(&db)?;
        Ok(Some(JobDetail {
            id: job,
            hash: r.get(0),
            spec: r.get(1),
            state: self.parse::<JobState>("job state", r.get(2))?,
            progress_t: r.get(3),
            t_end: r.get(4),
            attempts: r.get(5),
            last_error: r.try_get(6).map_err(&db)?,
            result: r
                .try_get::<Option<String>, _>(7)
                .map_err(&db)?
                .map(|s| (s, r.get::<Option<String>, _>(8), r.get::<Option<String>, _>(9))),
            label,
            campaigns,
            params: self.params_of(&[job]).await?.remove(&job).unwrap_or_default(),
        }))
    }
}

/// One job, for its page.
#[derive(Debug, Clone, PartialEq)]
pub struct JobDetail {
    /// Job id.
    pub id: i64,
    /// Identity.
    pub hash: String,
    /// Canonical JSON spec.
    pub spec: String,
    /// State.
    pub state: JobState,
    /// Simulated time reached.
    pub progress_t: f64,
    /// End time.
    pub t_end: f64,
    /// Attempts used.
    pub attempts: i64,
    /// Last error.
    pub last_error: Option<String>,
    /// The result: status, kind, reason.
    pub result: Option<(String, Option<String>, Option<String>)>,
    /// The newest label: label, metrics JSON, classifier version.
    pub label: Option<(String, String, i64)>,
    /// The campaigns it belongs to.
    pub campaigns: Vec<String>,
    /// Swept parameters.
    pub params: Params,
}

//! Reads for a live view of the store (`settle serve`): each a few short statements whose
//! cost grows with a page, not with the campaign (a page of jobs by the campaign's order
//! over `memberships_by_seq`), except the phase diagram's cells and the throughput, which
//! read two numbers and a label per job. Every value a caller gives is bound, never
//! written into the SQL.

use std::collections::BTreeMap;

use sqlx::Row;

use crate::error::QueueError;
use crate::open::{Backend, Store};
use crate::types::{JobState, Params};

/// Ids bound in one statement of `job_page` (SQLite allows 32,766 parameters).
const LINE_CHUNK: usize = 1000;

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
    /// Its identity.
    pub hash: String,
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

/// A job's label cell: the values of the parameters asked for (None: the job has no such
/// parameter) and its newest label (None: not labelled yet).
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    /// Job id.
    pub job: i64,
    /// The parameters' values, in the order asked for.
    pub values: Vec<Option<f64>>,
    /// Its newest label.
    pub label: Option<String>,
}

/// A stored label as a live reader keeps it ([`Store::labels_of`]).
#[derive(Debug, Clone, PartialEq)]
pub struct LabelStamp {
    /// Job id.
    pub job: i64,
    /// The label.
    pub label: String,
    /// Its classifier version.
    pub version: i64,
    /// When it was stored (seconds since the epoch, the writer's clock or the server's).
    pub stored_at: f64,
}

/// A campaign as it was submitted.
#[derive(Debug, Clone, PartialEq)]
pub struct CampaignRecord {
    /// Its id.
    pub id: i64,
    /// The campaign file's path at its last submission.
    pub file: String,
    /// The file's text.
    pub definition: String,
    /// First and last submission (seconds since the epoch).
    pub created_at: f64,
    /// Last change.
    pub updated_at: f64,
}

impl Store {
    /// The campaign `name`, if the store has it.
    pub async fn campaign_record(&self, name: &str) -> Result<Option<CampaignRecord>, QueueError> {
        let r =
            sqlx::query("SELECT id, file, definition, created_at, updated_at FROM campaigns WHERE name = $1")
                .bind(name)
                .fetch_optional(&self.reader)
                .await
                .map_err(self.db())?;
        Ok(r.map(|r| CampaignRecord {
            id: r.get(0),
            file: r.get(1),
            definition: r.get(2),
            created_at: r.get(3),
            updated_at: r.get(4),
        }))
    }

    /// The progress of every campaign (`campaign` None) or of one, by name: its five
    /// aggregates asked for together, each on a connection of its own.
    pub async fn progress(&self, campaign: Option<i64>) -> Result<Vec<CampaignProgress>, QueueError> {
        let db = self.db();
        let run = |sql: &'static str| sqlx::query(sql).bind(campaign).fetch_all(&self.reader);
        let (names, states, cpu, failures, labelled) = futures_util::future::try_join5(
            run("SELECT id, name FROM campaigns WHERE ($1 IS NULL OR id = $1) ORDER BY name"),
            run("SELECT m.campaign_id, j.state, COUNT(*) FROM memberships m JOIN jobs j ON j.id = m.job_id
                 WHERE ($1 IS NULL OR m.campaign_id = $1) GROUP BY m.campaign_id, j.state ORDER BY m.campaign_id, j.state"),
            run("SELECT m.campaign_id, SUM(COALESCE(a.cpu_s, 0)),
                        SUM(CASE WHEN j.state = 'done' THEN COALESCE(a.cpu_s, 0) ELSE 0 END),
                        SUM(CASE WHEN a.outcome = 'lost' THEN 1 ELSE 0 END)
                 FROM memberships m JOIN jobs j ON j.id = m.job_id JOIN attempts a ON a.job_id = m.job_id
                 WHERE ($1 IS NULL OR m.campaign_id = $1) GROUP BY m.campaign_id"),
            run("SELECT m.campaign_id, COALESCE(j.last_error, '(no error recorded)'), COUNT(*) FROM memberships m
                 JOIN jobs j ON j.id = m.job_id WHERE j.state = 'failed' AND ($1 IS NULL OR m.campaign_id = $1)
                 GROUP BY m.campaign_id, j.last_error ORDER BY COUNT(*) DESC"),
            run("SELECT m.campaign_id, COUNT(DISTINCT l.job_id) FROM memberships m JOIN labels l ON l.job_id = m.job_id
                 WHERE ($1 IS NULL OR m.campaign_id = $1) GROUP BY m.campaign_id"),
        )
        .await
        .map_err(&db)?;
        let mut out: BTreeMap<i64, CampaignProgress> = BTreeMap::new();
        for r in names {
            let id: i64 = r.get(0);
            out.insert(id, CampaignProgress { id, name: r.get(1), ..Default::default() });
        }
        for r in states {
            if let Some(c) = out.get_mut(&r.get::<i64, _>(0)) {
                c.states.push((self.parse::<JobState>("job state", r.get(1))?, r.get(2)));
            }
        }
        for r in cpu {
            if let Some(c) = out.get_mut(&r.get::<i64, _>(0)) {
                c.cpu_s = r.try_get::<Option<f64>, _>(1).map_err(&db)?.unwrap_or(0.0);
                c.done_cpu_s = r.try_get::<Option<f64>, _>(2).map_err(&db)?.unwrap_or(0.0);
                c.lost = r.try_get::<Option<i64>, _>(3).map_err(&db)?.unwrap_or(0);
            }
        }
        for r in failures {
            if let Some(c) = out.get_mut(&r.get::<i64, _>(0)) {
                c.failures.push((r.get(1), r.get(2)));
            }
        }
        for r in labelled {
            if let Some(c) = out.get_mut(&r.get::<i64, _>(0)) {
                c.labelled = r.get(1);
            }
        }
        // sorted by name, as the campaigns' query
        let mut v: Vec<CampaignProgress> = out.into_values().collect();
        v.sort_by(|a, b| a.name.cmp(&b.name));
        Ok(v)
    }

    /// A page of a campaign's jobs (`offset`, at most `limit`, which may be all of them), in
    /// `order`.
    pub async fn job_page(
        &self,
        campaign: i64,
        order: JobOrder,
        offset: i64,
        limit: i64,
    ) -> Result<Vec<JobLine>, QueueError> {
        let db = self.db();
        // the page's jobs first, by an order the database computes over the campaign's
        // attempts (or its membership order), then each one's line; the worst jobs are
        // found from the partial indexes of unfinished results and undetermined labels
        // (migration 15: each condition as the index writes it, the campaign tested per
        // row), so a cold file is not read row by row for the few bad jobs; one rank a job
        // (a job in two of the sets would have its attempts' CPU time counted twice)
        let pick = match order {
            JobOrder::Seq => "SELECT m.job_id FROM memberships m WHERE m.campaign_id = $1 ORDER BY m.seq LIMIT $2 OFFSET $3",
            JobOrder::Slowest => {
                "SELECT a.job_id FROM attempts a JOIN memberships m ON m.job_id = a.job_id AND m.campaign_id = $1
                 GROUP BY a.job_id ORDER BY SUM(COALESCE(a.cpu_s, 0)) DESC, a.job_id LIMIT $2 OFFSET $3"
            }
            JobOrder::Worst => {
                "SELECT w.job_id FROM (SELECT u.job_id, MIN(u.rank) AS rank FROM (
                     SELECT j.id AS job_id, 0 AS rank FROM jobs j JOIN memberships m ON m.job_id = j.id
                         WHERE m.campaign_id = $1 AND j.state = 'failed'
                     UNION SELECT r.job_id, 1 FROM results r WHERE r.status <> 'completed'
                         AND EXISTS (SELECT 1 FROM memberships m WHERE m.campaign_id = $1 AND m.job_id = r.job_id)
                     UNION SELECT l.job_id, 1 FROM labels l WHERE l.label = 'undetermined'
                         AND EXISTS (SELECT 1 FROM memberships m WHERE m.campaign_id = $1 AND m.job_id = l.job_id)
                         AND l.classifier_version = (SELECT MAX(x.classifier_version) FROM labels x WHERE x.job_id = l.job_id)
                 ) u GROUP BY u.job_id) w LEFT JOIN attempts a ON a.job_id = w.job_id
                 GROUP BY w.job_id ORDER BY MIN(w.rank), SUM(COALESCE(a.cpu_s, 0)) DESC, w.job_id LIMIT $2 OFFSET $3"
            }
        };
        let ids: Vec<i64> = sqlx::query_scalar(pick)
            .bind(campaign)
            .bind(limit)
            .bind(offset)
            .fetch_all(&self.reader)
            .await
            .map_err(&db)?;
        self.job_lines(campaign, &ids).await
    }

    /// The lines of the jobs `ids` of a campaign, in the order of `ids` (ids not in the
    /// campaign are left out): what a paged reader asks for, a cell or a page at a time.
    pub async fn job_lines(&self, campaign: i64, ids: &[i64]) -> Result<Vec<JobLine>, QueueError> {
        let db = self.db();
        if ids.is_empty() {
            return Ok(Vec::new());
        }
        // the lines in chunks of bound ids (SQLite allows 32,766 parameters a statement: a
        // report of a 10^5-job campaign asks for every line)
        let mut rows = self
            .rows_by_ids(ids, LINE_CHUNK, Some(campaign), |marks| {
                format!(
                    "SELECT j.id, m.seq, j.state, j.progress_t, j.t_end, j.attempts, j.last_error,
                            (SELECT l.label FROM labels l WHERE l.job_id = j.id ORDER BY l.classifier_version DESC LIMIT 1),
                            (SELECT MAX(l.classifier_version) FROM labels l WHERE l.job_id = j.id),
                            COALESCE((SELECT SUM(a.cpu_s) FROM attempts a WHERE a.job_id = j.id), 0) AS cpu,
                            j.hash
                     FROM memberships m JOIN jobs j ON j.id = m.job_id
                     WHERE m.campaign_id = $1 AND j.id IN ({marks})"
                )
            })
            .await?;
        let rank: BTreeMap<i64, usize> = ids.iter().enumerate().map(|(k, id)| (*id, k)).collect();
        rows.sort_by_key(|r| rank.get(&r.get::<i64, _>(0)).copied().unwrap_or(usize::MAX));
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
                hash: r.get(10),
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
    pub(crate) async fn params_of(&self, ids: &[i64]) -> Result<BTreeMap<i64, Params>, QueueError> {
        let mut out: BTreeMap<i64, Params> = BTreeMap::new();
        let rows = self
            .rows_by_ids(ids, 200, None, |marks| {
                format!("SELECT job_id, name, value FROM params WHERE job_id IN ({marks})")
            })
            .await?;
        for r in rows {
            out.entry(r.get(0)).or_default().insert(r.get(1), r.get(2));
        }
        Ok(out)
    }

    /// Every job of a campaign as a cell of its phase diagram, in campaign order: the
    /// values of the parameters `names` (bound, never written into the SQL), the label left
    /// None (the parameters do not change; the labels come from `labels_of`).
    pub async fn cells(&self, campaign: i64, names: &[&str]) -> Result<Vec<Cell>, QueueError> {
        self.cells_where(campaign, names, None).await
    }

    /// A page of a campaign's cells (as [`Store::cells`]): at most `limit` of the jobs after
    /// job `after`, in job order, a range of the memberships' primary key; a reader goes on
    /// from the last job of the page it has, so it holds a page at a time.
    pub async fn cells_after(
        &self,
        campaign: i64,
        names: &[&str],
        after: i64,
        limit: i64,
    ) -> Result<Vec<Cell>, QueueError> {
        self.cells_where(campaign, names, Some((after, limit))).await
    }

    async fn cells_where(
        &self,
        campaign: i64,
        names: &[&str],
        page: Option<(i64, i64)>,
    ) -> Result<Vec<Cell>, QueueError> {
        let db = self.db();
        let cols: String = (0..names.len()).map(|k| format!(", p{k}.value")).collect();
        let joins: String = (0..names.len())
            .map(|k| format!(" LEFT JOIN params p{k} ON p{k}.job_id = m.job_id AND p{k}.name = ${}", k + 2))
            .collect();
        let tail = match page {
            Some(_) => {
                let at = names.len() + 2;
                format!("AND m.job_id > ${at} ORDER BY m.job_id LIMIT ${}", at + 1)
            }
            None => "ORDER BY m.seq".to_string(),
        };
        let sql = format!("SELECT m.job_id{cols} FROM memberships m{joins} WHERE m.campaign_id = $1 {tail}");
        let mut q = sqlx::query(&sql).bind(campaign);
        for n in names {
            q = q.bind(*n);
        }
        if let Some((after, limit)) = page {
            q = q.bind(after).bind(limit);
        }
        let rows = q.fetch_all(&self.reader).await.map_err(&db)?;
        rows.iter()
            .map(|r| {
                Ok(Cell {
                    job: r.try_get(0)?,
                    label: None,
                    values: (0..names.len()).map(|k| r.try_get(1 + k)).collect::<Result<_, _>>()?,
                })
            })
            .collect::<Result<Vec<_>, sqlx::Error>>()
            .map_err(db)
    }

    /// How many jobs a campaign has.
    pub async fn member_count(&self, campaign: i64) -> Result<i64, QueueError> {
        sqlx::query_scalar("SELECT COUNT(*) FROM memberships WHERE campaign_id = $1")
            .bind(campaign)
            .fetch_one(&self.reader)
            .await
            .map_err(self.db())
    }

    /// A campaign's labels (every classifier version's, in job and version order), those
    /// stored at or after `since` when it is given, and how many of its jobs have a label:
    /// both read in one transaction (one snapshot), so that a reader that keeps the labels
    /// it read and adds those stored since can tell by the count whether it holds them all.
    pub async fn labels_of(
        &self,
        campaign: i64,
        since: Option<f64>,
    ) -> Result<(Vec<LabelStamp>, i64), QueueError> {
        let db = self.db();
        let mut tx = self.snapshot().await?;
        // those stored since a time found by the time (SQLite told to: it has no statistics
        // to choose it by), never reading the labels' rows with their metrics
        let by_time = match self.backend {
            Backend::Sqlite => " INDEXED BY labels_by_time",
            Backend::Postgres => "",
        };
        let select = "SELECT l.job_id, l.label, l.classifier_version, l.created_at FROM labels l";
        let member = "JOIN memberships m ON m.job_id = l.job_id WHERE m.campaign_id = $1";
        let order = "ORDER BY l.job_id, l.classifier_version";
        let rows = match since {
            Some(t) => {
                sqlx::query(&format!("{select}{by_time} {member} AND l.created_at >= $2 {order}"))
                    .bind(campaign)
                    .bind(t)
                    .fetch_all(&mut *tx)
                    .await
            }
            None => {
                sqlx::query(&format!("{select} {member} {order}")).bind(campaign).fetch_all(&mut *tx).await
            }
        }
        .map_err(&db)?;
        let labelled: i64 = sqlx::query_scalar(
            "SELECT COUNT(DISTINCT l.job_id) FROM labels l JOIN memberships m ON m.job_id = l.job_id WHERE m.campaign_id = $1",
        )
        .bind(campaign)
        .fetch_one(&mut *tx)
        .await
        .map_err(&db)?;
        tx.commit().await.map_err(&db)?;
        let stamps = rows
            .iter()
            .map(|r| LabelStamp { job: r.get(0), label: r.get(1), version: r.get(2), stored_at: r.get(3) })
            .collect();
        Ok((stamps, labelled))
    }

    /// A campaign's results over time: the first and the newest time one was stored
    /// (seconds since the epoch) and how many were stored in each of `bars` equal intervals
    /// between them (counted by the database).
    pub async fn throughput(
        &self,
        campaign: i64,
        bars: i64,
    ) -> Result<Option<(f64, f64, Vec<i64>)>, QueueError> {
        let db = self.db();
        // SQLite looks a result up by its rowid, reading the row and its summary's overflow
        // pages (every final position) to reach created_at: 1 s a query at 10^5 jobs; the
        // covering index answers in 45 ms. PostgreSQL keeps summaries out of line (TOAST).
        let by_time = match self.backend {
            Backend::Sqlite => " INDEXED BY results_by_time",
            Backend::Postgres => "",
        };
        let r = sqlx::query(&format!(
            "SELECT MIN(r.created_at), MAX(r.created_at) FROM results r{by_time} JOIN memberships m ON m.job_id = r.job_id
             WHERE m.campaign_id = $1"
        ))
        .bind(campaign)
        .fetch_one(&self.reader)
        .await
        .map_err(&db)?;
        let (Some(t0), Some(t1)) =
            (r.try_get::<Option<f64>, _>(0).map_err(&db)?, r.try_get::<Option<f64>, _>(1).map_err(&db)?)
        else {
            return Ok(None);
        };
        let width = ((t1 - t0) / bars as f64).max(1e-9);
        let mut counts = vec![0i64; bars.max(1) as usize];
        for r in sqlx::query(&format!(
            "SELECT CAST((r.created_at - $2) / $3 AS BIGINT) AS k, COUNT(*) FROM results r{by_time}
             JOIN memberships m ON m.job_id = r.job_id WHERE m.campaign_id = $1 GROUP BY k"
        ))
        .bind(campaign)
        .bind(t0)
        .bind(width)
        .fetch_all(&self.reader)
        .await
        .map_err(&db)?
        {
            let k: i64 = r.get(0);
            let last = counts.len() - 1;
            counts[(k.max(0) as usize).min(last)] += r.get::<i64, _>(1);
        }
        Ok(Some((t0, t1, counts)))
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

//! Reads: typed rows for what the commands need (results, samples, labels, attempts,
//! failed jobs, status), `explain`'s dump of one job, labels written back (`settle
//! query` is `sql`).

use std::collections::HashMap;

use sqlx::any::AnyRow;
use sqlx::Row;

use crate::error::QueueError;
use crate::open::{checksum, Backend, Store};
use crate::types::{
    AttemptOutcome, AttemptRow, FailedJob, FrameRow, JobBrief, JobResult, JobState, LabelRow, NewLabel,
    Params, ReadCounts, ResultRow, ResultStatus, RunningJob, SampleRow, Status,
};

/// `($1 IS NULL OR <the job `col` belongs to campaign $1>)`.
fn in_campaign(col: &str) -> String {
    format!(
        "($1 IS NULL OR EXISTS (SELECT 1 FROM memberships m JOIN campaigns c ON c.id = m.campaign_id
                                 WHERE m.job_id = {col} AND c.name = $1))"
    )
}

/// A label row of `SELECT l.job_id, l.label, l.metrics`, with its job's parameters.
pub(crate) fn label_row(r: &AnyRow, params: Params) -> LabelRow {
    LabelRow { job: r.get(0), params, label: r.get(1), metrics: r.get(2) }
}

impl Store {
    /// How many times results and labels were read through this store and its clones, and
    /// how many rows each read returned in all: what a test of "read once" counts.
    pub fn read_counts(&self) -> ReadCounts {
        use std::sync::atomic::Ordering::Relaxed;
        ReadCounts {
            results: self.reads.results.load(Relaxed),
            result_rows: self.reads.result_rows.load(Relaxed),
            labels: self.reads.labels.load(Relaxed),
            label_rows: self.reads.label_rows.load(Relaxed),
        }
    }

    pub(crate) fn count_reads(
        &self,
        calls: &std::sync::atomic::AtomicU64,
        rows: &std::sync::atomic::AtomicU64,
        n: usize,
    ) {
        use std::sync::atomic::Ordering::Relaxed;
        calls.fetch_add(1, Relaxed);
        rows.fetch_add(n as u64, Relaxed);
    }

    pub(crate) fn parse<T: std::str::FromStr>(
        &self,
        what: &'static str,
        value: String,
    ) -> Result<T, QueueError> {
        value.parse().map_err(|_| QueueError::Corrupt { path: self.path.clone(), what, value })
    }

    /// Swept parameters of the jobs of a campaign (all jobs when `None`).
    async fn params(&self, campaign: Option<&str>) -> Result<HashMap<i64, Params>, QueueError> {
        let sql = format!("SELECT p.job_id, p.name, p.value FROM params p WHERE {}", in_campaign("p.job_id"));
        let mut out: HashMap<i64, Params> = HashMap::new();
        for r in sqlx::query(&sql).bind(campaign).fetch_all(&self.reader).await.map_err(self.db())? {
            out.entry(r.get(0)).or_default().insert(r.get(1), r.get(2));
        }
        Ok(out)
    }

    /// Recorded results (of a campaign), in job order; with `unlabelled_by = Some(v)`, only
    /// those with no label of classifier version v.
    pub async fn results(
        &self,
        campaign: Option<&str>,
        unlabelled_by: Option<i64>,
    ) -> Result<Vec<ResultRow>, QueueError> {
        let sql = format!(
            "SELECT r.job_id, j.spec, r.status, r.kind, r.reason, r.t_reached, r.summary
             FROM results r JOIN jobs j ON j.id = r.job_id
             WHERE {} AND ($2 IS NULL OR NOT EXISTS
                 (SELECT 1 FROM labels l WHERE l.job_id = r.job_id AND l.classifier_version = $2))
             ORDER BY r.job_id",
            in_campaign("r.job_id")
        );
        let rows = sqlx::query(&sql)
            .bind(campaign)
            .bind(unlabelled_by)
            .fetch_all(&self.reader)
            .await
            .map_err(self.db())?;
        let mut params = self.params(campaign).await?;
        self.count_reads(&self.reads.results, &self.reads.result_rows, rows.len());
        rows.into_iter()
            .map(|r| {
                let job: i64 = r.get(0);
                self.result_of(&r, params.remove(&job).unwrap_or_default())
            })
            .collect()
    }

    /// The rows of the statement `sql(marks)` for the ids `ids`, `chunk` ids a statement
    /// (SQLite allows 32,766 bound parameters: a reader of a 10^5-job campaign asks for
    /// every job): `marks` are the ids' placeholders, after `$1` when `first` is given (bound
    /// there). The rows in the chunks' order; each statement orders its own.
    pub(crate) async fn rows_by_ids(
        &self,
        ids: &[i64],
        chunk: usize,
        first: Option<i64>,
        sql: impl Fn(&str) -> String,
    ) -> Result<Vec<AnyRow>, QueueError> {
        let from = 1 + usize::from(first.is_some());
        let mut rows = Vec::new();
        for part in ids.chunks(chunk.max(1)) {
            let marks: Vec<String> = (0..part.len()).map(|i| format!("${}", i + from)).collect();
            let text = sql(&marks.join(", "));
            let mut q = sqlx::query(&text);
            if let Some(v) = first {
                q = q.bind(v);
            }
            for id in part {
                q = q.bind(id);
            }
            rows.extend(q.fetch_all(&self.reader).await.map_err(self.db())?);
        }
        Ok(rows)
    }

    /// The results of the jobs `ids` (those that have one), in job order, read in chunks of
    /// bound ids: a streaming reader's results, a chunk of a large campaign at a time.
    pub async fn results_of_jobs(&self, ids: &[i64]) -> Result<Vec<ResultRow>, QueueError> {
        let rows = self
            .rows_by_ids(ids, 500, None, |marks| {
                format!(
                    "SELECT r.job_id, j.spec, r.status, r.kind, r.reason, r.t_reached, r.summary
                     FROM results r JOIN jobs j ON j.id = r.job_id WHERE r.job_id IN ({marks})"
                )
            })
            .await?;
        let ids: Vec<i64> = rows.iter().map(|r| r.get(0)).collect();
        let mut params = self.params_of(&ids).await?;
        self.count_reads(&self.reads.results, &self.reads.result_rows, rows.len());
        let mut out = rows
            .iter()
            .map(|r| {
                let job: i64 = r.get(0);
                self.result_of(r, params.remove(&job).unwrap_or_default())
            })
            .collect::<Result<Vec<_>, _>>()?;
        out.sort_by_key(|r| r.job);
        Ok(out)
    }

    /// The names of the swept parameters of a campaign's jobs, sorted.
    pub async fn param_names(&self, campaign: i64) -> Result<Vec<String>, QueueError> {
        sqlx::query_scalar(
            "SELECT DISTINCT p.name FROM params p JOIN memberships m ON m.job_id = p.job_id
             WHERE m.campaign_id = $1 ORDER BY p.name",
        )
        .bind(campaign)
        .fetch_all(&self.reader)
        .await
        .map_err(self.db())
    }

    /// A result row of `SELECT r.job_id, j.spec, r.status, r.kind, r.reason, r.t_reached,
    /// r.summary`, with its job's parameters.
    fn result_of(&self, r: &AnyRow, params: Params) -> Result<ResultRow, QueueError> {
        Ok(ResultRow {
            job: r.get(0),
            spec: r.get(1),
            params,
            result: JobResult {
                status: self.parse::<ResultStatus>("result status", r.get(2))?,
                kind: r.get(3),
                reason: r.get(4),
                t_reached: r.get(5),
                summary: r.get(6),
            },
        })
    }

    /// The result of one job, if it has one.
    pub async fn result_row(&self, job: i64) -> Result<Option<ResultRow>, QueueError> {
        let Some(r) = sqlx::query(
            "SELECT r.job_id, j.spec, r.status, r.kind, r.reason, r.t_reached, r.summary
             FROM results r JOIN jobs j ON j.id = r.job_id WHERE r.job_id = $1",
        )
        .bind(job)
        .fetch_optional(&self.reader)
        .await
        .map_err(self.db())?
        else {
            return Ok(None);
        };
        let params = self.params_of(&[job]).await?.remove(&job).unwrap_or_default();
        Ok(Some(self.result_of(&r, params)?))
    }

    /// Every job of a campaign in its order (seq), with state, progress and swept
    /// parameters: what a report lists, finished or not.
    pub async fn campaign_jobs(&self, campaign: &str) -> Result<Vec<JobBrief>, QueueError> {
        let rows = sqlx::query(
            "SELECT j.id, j.hash, j.state, j.progress_t, j.t_end, j.attempts
             FROM memberships m JOIN campaigns c ON c.id = m.campaign_id JOIN jobs j ON j.id = m.job_id
             WHERE c.name = $1 ORDER BY m.seq",
        )
        .bind(campaign)
        .fetch_all(&self.reader)
        .await
        .map_err(self.db())?;
        let mut params = self.params(Some(campaign)).await?;
        rows.into_iter()
            .map(|r| {
                let id: i64 = r.get(0);
                Ok(JobBrief {
                    id,
                    hash: r.get(1),
                    state: self.parse::<JobState>("job state", r.get(2))?,
                    progress_t: r.get(3),
                    t_end: r.get(4),
                    attempts: r.get(5),
                    params: params.remove(&id).unwrap_or_default(),
                })
            })
            .collect()
    }

    /// The campaigns' names, in order of creation.
    pub async fn campaigns(&self) -> Result<Vec<String>, QueueError> {
        sqlx::query_scalar("SELECT name FROM campaigns ORDER BY id")
            .fetch_all(&self.reader)
            .await
            .map_err(self.db())
    }

    /// The simulated time of a job's newest checkpoint (`None`: it has none, a resumed
    /// attempt starts from t = 0). The checksum is checked when the checkpoint is read.
    pub async fn newest_checkpoint_t(&self, job: i64) -> Result<Option<f64>, QueueError> {
        sqlx::query_scalar("SELECT t FROM checkpoints WHERE job_id = $1 ORDER BY id DESC LIMIT 1")
            .bind(job)
            .fetch_optional(&self.reader)
            .await
            .map_err(self.db())
    }

    /// The stored samples of a job, in order.
    pub async fn samples(&self, job: i64) -> Result<Vec<SampleRow>, QueueError> {
        self.read_samples(job).await
    }

    /// A job's frames in time order, each checked against its checksum (a corrupted one is
    /// an error naming it, never a wrong picture).
    pub async fn frames(&self, job: i64) -> Result<Vec<FrameRow>, QueueError> {
        let rows = sqlx::query(
            "SELECT idx, t, nodes, checksum, data, in_file FROM frames WHERE job_id = $1 ORDER BY idx",
        )
        .bind(job)
        .fetch_all(&self.reader)
        .await
        .map_err(self.db())?;
        let dir = if rows.iter().any(|r| r.get::<i64, _>(5) != 0) { self.frames_dir().await? } else { None };
        let mut out = Vec::with_capacity(rows.len());
        for r in rows {
            let (idx, t, nodes, sum, mut data): (i64, f64, i64, String, Vec<u8>) =
                (r.get(0), r.get(1), r.get(2), r.get(3), r.get(4));
            let bad = |why: &str| QueueError::CorruptFrame { idx, job, why: why.into() };
            if r.get::<i64, _>(5) != 0 {
                let Some(dir) = &dir else {
                    return Err(bad("its numbers are in a file, and the store names no frames folder"));
                };
                // checked against the checksum as it is read
                data = crate::frames::read(dir, &sum).map_err(|why| bad(&why))?;
            } else if checksum(&data) != sum {
                return Err(bad("checksum mismatch"));
            }
            if data.len() != 24 * nodes as usize {
                return Err(bad("its length is not 3 numbers per node"));
            }
            let positions = data
                .chunks_exact(24)
                .map(|c| {
                    std::array::from_fn(|k| {
                        f64::from_le_bytes(c[8 * k..8 * k + 8].try_into().expect("8 bytes"))
                    })
                })
                .collect();
            out.push(FrameRow { idx, t, positions });
        }
        Ok(out)
    }

    /// Labels of classifier version `version` (of a campaign), in job order.
    pub async fn labels(&self, campaign: Option<&str>, version: i64) -> Result<Vec<LabelRow>, QueueError> {
        let sql = format!(
            "SELECT l.job_id, l.label, l.metrics FROM labels l WHERE {} AND l.classifier_version = $2 ORDER BY l.job_id",
            in_campaign("l.job_id")
        );
        let rows = sqlx::query(&sql)
            .bind(campaign)
            .bind(version)
            .fetch_all(&self.reader)
            .await
            .map_err(self.db())?;
        let mut params = self.params(campaign).await?;
        self.count_reads(&self.reads.labels, &self.reads.label_rows, rows.len());
        Ok(rows
            .into_iter()
            .map(|r| {
                let job: i64 = r.get(0);
                label_row(&r, params.remove(&job).unwrap_or_default())
            })
            .collect())
    }

    /// A page of the labels of classifier version `version` (of campaign `campaign`, or of
    /// the whole store): at most `limit` of them, of the jobs after job `after`, in job
    /// order, with their jobs' parameters. Two statements a page, both ranges of a primary
    /// key (no list of bound ids); a reader goes on from the last job of the page it has, so
    /// it holds a page at a time however many labels there are.
    pub async fn labels_after(
        &self,
        (campaign, version): (Option<i64>, i64),
        after: i64,
        limit: i64,
    ) -> Result<Vec<LabelRow>, QueueError> {
        let q = match campaign {
            Some(c) => sqlx::query(
                "SELECT l.job_id, l.label, l.metrics FROM memberships m
                 JOIN labels l ON l.job_id = m.job_id AND l.classifier_version = $2
                 WHERE m.campaign_id = $1 AND m.job_id > $3 ORDER BY m.job_id LIMIT $4",
            )
            .bind(c),
            None => sqlx::query(
                "SELECT l.job_id, l.label, l.metrics FROM labels l
                 WHERE l.classifier_version = $1 AND l.job_id > $2 ORDER BY l.job_id LIMIT $3",
            ),
        };
        let rows =
            q.bind(version).bind(after).bind(limit).fetch_all(&self.reader).await.map_err(self.db())?;
        self.count_reads(&self.reads.labels, &self.reads.label_rows, rows.len());
        let (Some(first), Some(last)) = (rows.first(), rows.last()) else { return Ok(Vec::new()) };
        let range: (i64, i64) = (first.get(0), last.get(0));
        let mut params = self.labelled_params_in_range((campaign, version), range).await?;
        Ok(rows
            .into_iter()
            .map(|r| {
                let job: i64 = r.get(0);
                label_row(&r, params.remove(&job).unwrap_or_default())
            })
            .collect())
    }

    /// The parameters of the jobs with ids in `lo..=hi` that have a label of classifier
    /// version `version` (of campaign `campaign`, or of any): a page's, however many jobs
    /// without a label lie between.
    async fn labelled_params_in_range(
        &self,
        (campaign, version): (Option<i64>, i64),
        (lo, hi): (i64, i64),
    ) -> Result<HashMap<i64, Params>, QueueError> {
        let q = match campaign {
            Some(c) => sqlx::query(
                "SELECT p.job_id, p.name, p.value FROM memberships m
                 JOIN labels l ON l.job_id = m.job_id AND l.classifier_version = $2
                 JOIN params p ON p.job_id = m.job_id
                 WHERE m.campaign_id = $1 AND m.job_id >= $3 AND m.job_id <= $4",
            )
            .bind(c),
            None => sqlx::query(
                "SELECT p.job_id, p.name, p.value FROM labels l JOIN params p ON p.job_id = l.job_id
                 WHERE l.classifier_version = $1 AND l.job_id >= $2 AND l.job_id <= $3",
            ),
        };
        let q = q.bind(version);
        let mut params: HashMap<i64, Params> = HashMap::new();
        for r in q.bind(lo).bind(hi).fetch_all(&self.reader).await.map_err(self.db())? {
            params.entry(r.get(0)).or_default().insert(r.get(1), r.get(2));
        }
        Ok(params)
    }

    /// Labels of classifier version `version` of the jobs `ids` (those that have one), in
    /// job order, read in chunks of bound ids: a paged reader's labels, a cell at a time.
    pub async fn labels_of_jobs(&self, ids: &[i64], version: i64) -> Result<Vec<LabelRow>, QueueError> {
        let rows = self
            .rows_by_ids(ids, 500, Some(version), |marks| {
                format!("SELECT l.job_id, l.label, l.metrics FROM labels l WHERE l.classifier_version = $1 AND l.job_id IN ({marks})")
            })
            .await?;
        let ids: Vec<i64> = rows.iter().map(|r| r.get(0)).collect();
        let mut params = self.params_of(&ids).await?;
        self.count_reads(&self.reads.labels, &self.reads.label_rows, rows.len());
        let mut out: Vec<LabelRow> = rows
            .into_iter()
            .map(|r| {
                let job: i64 = r.get(0);
                label_row(&r, params.remove(&job).unwrap_or_default())
            })
            .collect();
        out.sort_by_key(|l| l.job);
        Ok(out)
    }

    /// One try of `put_labels` (documented with the public operation, in `retry`).
    pub(crate) async fn put_labels_once(&self, labels: &[NewLabel], now: f64) -> Result<(), QueueError> {
        let mut tx = self.begin().await?;
        let now = self.now_in(&mut tx, now).await?;
        for l in labels {
            sqlx::query(
                "INSERT INTO labels (job_id, classifier_version, label, metrics, created_at) VALUES ($1, $2, $3, $4, $5)
                 ON CONFLICT (job_id, classifier_version) DO UPDATE SET label = excluded.label,
                     metrics = excluded.metrics, created_at = excluded.created_at",
            )
            .bind(l.job)
            .bind(l.version)
            .bind(&l.label)
            .bind(&l.metrics)
            .bind(now)
            .execute(&mut *tx)
            .await
            .map_err(self.db())?;
            crate::typed::put_label_values(&mut tx, l.job, l.version, &l.metrics).await.map_err(self.db())?;
        }
        tx.commit().await.map_err(self.db())
    }

    fn attempt_row(&self, r: &AnyRow) -> Result<AttemptRow, QueueError> {
        Ok(AttemptRow {
            id: r.get(0),
            token: r.get(1),
            worker: r.get(2),
            host: r.get(3),
            pid: r.get(4),
            started_at: r.get(5),
            heartbeat_at: r.get(6),
            ended_at: r.get(7),
            outcome: self.parse::<AttemptOutcome>("attempt outcome", r.get(8))?,
            error: r.get(9),
            resumed_from_t: r.get(10),
            wall_s: r.get(11),
            cpu_s: r.get(12),
            steps: r.get(13),
            rejected: r.get(14),
            evals: r.get(15),
            provenance: r.get(16),
        })
    }

    /// Every attempt of a job, oldest first.
    pub async fn attempts(&self, job: i64) -> Result<Vec<AttemptRow>, QueueError> {
        sqlx::query(
            "SELECT id, token, worker, host, pid, started_at, heartbeat_at, ended_at, outcome, error, resumed_from_t,
                    wall_s, cpu_s, steps, rejected, evals, provenance FROM attempts WHERE job_id = $1 ORDER BY id",
        )
        .bind(job)
        .fetch_all(&self.reader)
        .await
        .map_err(self.db())?
        .iter()
        .map(|r| self.attempt_row(r))
        .collect()
    }

    /// Failed jobs (of a campaign) with their last error.
    pub async fn failed_jobs(&self, campaign: Option<&str>) -> Result<Vec<FailedJob>, QueueError> {
        let sql = format!(
            "SELECT id, attempts, COALESCE(last_error, 'unknown') FROM jobs WHERE state = 'failed' AND {} ORDER BY id",
            in_campaign("jobs.id")
        );
        let rows = sqlx::query(&sql).bind(campaign).fetch_all(&self.reader).await.map_err(self.db())?;
        let mut params = self.params(campaign).await?;
        Ok(rows
            .into_iter()
            .map(|r| {
                let job: i64 = r.get(0);
                FailedJob {
                    job,
                    params: params.remove(&job).unwrap_or_default(),
                    attempts: r.get(1),
                    error: r.get(2),
                }
            })
            .collect())
    }

    /// One try of `status` (documented with the public operation, in `retry`).
    pub(crate) async fn status_once(&self, campaign: Option<&str>) -> Result<Status, QueueError> {
        let filter = in_campaign("jobs.id");
        let db = self.db();
        let states = sqlx::query(&format!(
            "SELECT state, COUNT(*) FROM jobs WHERE {filter} GROUP BY state ORDER BY state"
        ))
        .bind(campaign)
        .fetch_all(&self.reader)
        .await
        .map_err(&db)?
        .into_iter()
        .map(|r| Ok((self.parse::<JobState>("job state", r.get(0))?, r.get::<i64, _>(1))))
        .collect::<Result<Vec<_>, QueueError>>()?;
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
                   AND job_id IN (SELECT id FROM jobs WHERE {filter})) AS f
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

    /// Rows of `sql` (with `$1` bound to `id` when given) as JSON values by column, in one
    /// transaction that cannot write (`BEGIN TRANSACTION READ ONLY` on PostgreSQL; on SQLite
    /// the connection itself is read-only).
    async fn json_rows(
        &self,
        sql: &str,
        id: Option<i64>,
    ) -> Result<(Vec<String>, Vec<Vec<serde_json::Value>>), sqlx::Error> {
        use sqlx::{Column, Executor, TypeInfo, ValueRef};
        let mut tx = match self.backend {
            Backend::Sqlite => self.reader.begin().await?,
            Backend::Postgres => self.reader.begin_with("BEGIN TRANSACTION READ ONLY").await?,
        };
        let mut q = sqlx::query(sql);
        if let Some(id) = id {
            q = q.bind(id);
        }
        let rows = q.fetch_all(&mut *tx).await?;
        let mut names = Vec::new();
        if rows.is_empty() {
            let d = (&mut *tx).describe(sql).await?;
            names = d.columns().iter().map(|c| c.name().to_string()).collect();
        }
        tx.rollback().await?;
        let mut out = Vec::new();
        for (k, r) in rows.iter().enumerate() {
            if k == 0 {
                names = r.columns().iter().map(|c| c.name().to_string()).collect();
            }
            let mut vals = Vec::new();
            for i in 0..r.columns().len() {
                let raw = r.try_get_raw(i)?;
                let v = if raw.is_null() {
                    serde_json::Value::Null
                } else {
                    match raw.type_info().name() {
                        "BIGINT" | "INTEGER" | "SMALLINT" => serde_json::json!(r.get::<i64, _>(i)),
                        "DOUBLE" | "REAL" => serde_json::json!(r.get::<f64, _>(i)),
                        "BOOLEAN" => serde_json::json!(r.get::<bool, _>(i)),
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
            let table = |sql: &'static str| async move {
                let (names, rows) = self.json_rows(sql, Some(id)).await.map_err(self.db())?;
                Ok::<_, QueueError>(serde_json::Value::from(
                    rows.into_iter()
                        .map(|r| names.iter().cloned().zip(r).collect::<serde_json::Map<_, _>>().into())
                        .collect::<Vec<serde_json::Value>>(),
                ))
            };
            let job = table(
                "SELECT id, hash, state, attempts, max_attempts, lease_token, lease_owner, lease_expires, progress_t, t_end, extended_from,
                        last_error, spec FROM jobs WHERE id = $1",
            )
            .await?;
            let params = table("SELECT name, value FROM params WHERE job_id = $1 ORDER BY name").await?;
            let attempts = table(
                "SELECT id, token, worker, host, pid, started_at, heartbeat_at, ended_at, outcome, error, resumed_from_t,
                        wall_s, cpu_s, steps, rejected, evals, provenance FROM attempts WHERE job_id = $1 ORDER BY id",
            )
            .await?;
            let checkpoints = table(
                "SELECT id, attempt_id, t, samples, created_at, checksum, length(data) AS bytes FROM checkpoints
                 WHERE job_id = $1 ORDER BY id",
            )
            .await?;
            let result =
                table("SELECT status, kind, reason, t_reached FROM results WHERE job_id = $1").await?;
            let campaigns = table(
                "SELECT c.name, m.seq FROM memberships m JOIN campaigns c ON c.id = m.campaign_id WHERE m.job_id = $1",
            )
            .await?;
            out.push(serde_json::json!({
                "job": job.get(0).cloned(),
                "campaigns": campaigns,
                "params": params,
                "attempts": attempts,
                "checkpoints": checkpoints,
                "result": result.get(0).cloned(),
            }));
        }
        Ok(out)
    }
}

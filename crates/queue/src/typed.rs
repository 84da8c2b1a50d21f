//! Typed values: a sample's observables in REAL columns of `samples`, a result's and a
//! label's numbers in `result_values` and `label_values` (migration 0009 on SQLite, 0003 on
//! PostgreSQL). This crate still knows no physics: the sample columns are whatever REAL
//! columns the migrations gave `samples` (read from the schema at open), and a result's
//! or label's numbers are every number of its JSON, by dotted path, whatever the keys.
//!
//! The rows stored before the migration are moved here by [`Store::upgrade_typed`]: a
//! sample's JSON keys that name a column go to it, the rest stay in `data`; the JSON is
//! parsed by serde_json with exact rounding (the workspace's `float_roundtrip`), so the
//! shortest round-trip text it once wrote reads back to the bits it was written from.

use sqlx::Row;

use crate::error::QueueError;
use crate::open::{Backend, Store};
use crate::types::{SampleColumns, SampleRow};

/// The name under which `store_upgrades` records that the rows stored before typed values
/// were moved.
const UPGRADE: &str = "typed_values";

/// Every number of a JSON object by dotted path (`final.d`), nested objects followed,
/// arrays (a result's final positions) and text left out; `null` is `None` (a NaN, or a
/// value the record does not have). Text that is not a JSON object gives nothing.
pub(crate) fn numbers(json: &str) -> Vec<(String, Option<f64>)> {
    fn walk(prefix: &str, v: &serde_json::Value, out: &mut Vec<(String, Option<f64>)>) {
        match v {
            serde_json::Value::Object(map) => {
                for (k, v) in map {
                    let path = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
                    walk(&path, v, out);
                }
            }
            serde_json::Value::Number(n) if !prefix.is_empty() => out.push((prefix.to_string(), n.as_f64())),
            serde_json::Value::Null if !prefix.is_empty() => out.push((prefix.to_string(), None)),
            _ => {}
        }
    }
    let mut out = Vec::new();
    if let Ok(v @ serde_json::Value::Object(_)) = serde_json::from_str::<serde_json::Value>(json) {
        walk("", &v, &mut out);
    }
    out
}

/// A value as the store keeps it: NaN as NULL on both backends (SQLite cannot store a NaN,
/// and a NaN read back from PostgreSQL would then differ from SQLite's).
pub(crate) fn stored(v: f64) -> Option<f64> {
    (!v.is_nan()).then_some(v)
}

/// Writes the numbers of a result's JSON for `job`, replacing any it had.
pub(crate) async fn put_result_values(
    tx: &mut sqlx::Transaction<'static, sqlx::Any>,
    job: i64,
    summary: &str,
) -> Result<(), sqlx::Error> {
    sqlx::query("DELETE FROM result_values WHERE job_id = $1").bind(job).execute(&mut **tx).await?;
    for (name, value) in numbers(summary) {
        sqlx::query("INSERT INTO result_values (job_id, name, value) VALUES ($1, $2, $3)")
            .bind(job)
            .bind(name)
            .bind(value.and_then(stored))
            .execute(&mut **tx)
            .await?;
    }
    Ok(())
}

impl Store {
    /// The observable columns of `samples`, in the order a [`SampleRow`]'s `values` holds
    /// them.
    pub fn sample_columns(&self) -> &[String] {
        &self.columns.names
    }

    /// Reads the observable columns from the schema (after migrations).
    pub(crate) async fn load_columns(&mut self) -> Result<(), QueueError> {
        let sql = match self.backend {
            Backend::Sqlite => {
                "SELECT name FROM pragma_table_info('samples') WHERE type = 'REAL' AND name <> 't' ORDER BY cid"
            }
            Backend::Postgres => {
                "SELECT CAST(column_name AS TEXT) FROM information_schema.columns
                 WHERE table_schema = current_schema() AND table_name = 'samples'
                   AND data_type = 'double precision' AND column_name <> 't' ORDER BY ordinal_position"
            }
        };
        let names: Vec<String> = sqlx::query_scalar(sql).fetch_all(&self.reader).await.map_err(self.db())?;
        self.columns = std::sync::Arc::new(SampleColumns::new(names));
        Ok(())
    }

    /// Whether the rows stored before typed values have been moved (always, for a
    /// database this version created).
    pub(crate) async fn typed_done(&self) -> Result<bool, QueueError> {
        let n: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM store_upgrades WHERE name = $1")
            .bind(UPGRADE)
            .fetch_one(&self.reader)
            .await
            .map_err(self.db())?;
        Ok(n > 0)
    }

    /// Moves the rows stored before typed values into their columns and tables, one job a
    /// transaction (an interrupted upgrade goes on where it stopped: every step is
    /// idempotent), then records that it is done. A database that has it done costs one
    /// read.
    pub(crate) async fn upgrade_typed(&self) -> Result<(), QueueError> {
        if self.typed_done().await? {
            return Ok(());
        }
        let db = self.db();
        let jobs: Vec<i64> =
            sqlx::query_scalar("SELECT DISTINCT job_id FROM samples WHERE data <> '{}' ORDER BY job_id")
                .fetch_all(&self.writer)
                .await
                .map_err(&db)?;
        let names = &self.columns.names;
        let update = format!(
            "UPDATE samples SET data = $1{} WHERE job_id = ${} AND idx = ${}",
            names.iter().enumerate().map(|(i, c)| format!(", {c} = ${}", i + 2)).collect::<String>(),
            names.len() + 2,
            names.len() + 3
        );
        for job in jobs {
            let mut tx = self.begin().await?;
            let rows = sqlx::query("SELECT idx, data FROM samples WHERE job_id = $1 AND data <> '{}'")
                .bind(job)
                .fetch_all(&mut *tx)
                .await
                .map_err(&db)?;
            for r in rows {
                let idx: i64 = r.get(0);
                let data: String = r.get(1);
                let (values, extra) = split_sample(names, &data);
                let mut q = sqlx::query(&update).bind(extra);
                for v in values {
                    q = q.bind(v);
                }
                q.bind(job).bind(idx).execute(&mut *tx).await.map_err(&db)?;
            }
            tx.commit().await.map_err(&db)?;
        }
        let results = sqlx::query(
            "SELECT job_id, summary FROM results r
             WHERE NOT EXISTS (SELECT 1 FROM result_values v WHERE v.job_id = r.job_id) ORDER BY job_id",
        )
        .fetch_all(&self.writer)
        .await
        .map_err(&db)?;
        for chunk in results.chunks(200) {
            let mut tx = self.begin().await?;
            for r in chunk {
                put_result_values(&mut tx, r.get(0), &r.get::<String, _>(1)).await.map_err(&db)?;
            }
            tx.commit().await.map_err(&db)?;
        }
        let labels = sqlx::query(
            "SELECT job_id, classifier_version, metrics FROM labels l WHERE NOT EXISTS
             (SELECT 1 FROM label_values v WHERE v.job_id = l.job_id AND v.classifier_version = l.classifier_version)
             ORDER BY job_id",
        )
        .fetch_all(&self.writer)
        .await
        .map_err(&db)?;
        for chunk in labels.chunks(200) {
            let mut tx = self.begin().await?;
            for r in chunk {
                put_label_values(&mut tx, r.get(0), r.get(1), &r.get::<String, _>(2)).await.map_err(&db)?;
            }
            tx.commit().await.map_err(&db)?;
        }
        let now = crate::open::wall_now();
        sqlx::query(
            "INSERT INTO store_upgrades (name, done_at) VALUES ($1, $2) ON CONFLICT (name) DO NOTHING",
        )
        .bind(UPGRADE)
        .bind(now)
        .execute(&self.writer)
        .await
        .map_err(&db)?;
        Ok(())
    }

    /// For benchmarks of reads at scale: gives every job of the store that has no samples
    /// `per_job` synthetic ones (t = 0, dt, 2 dt, ...; every observable column a smooth
    /// non-integer function of job and index, so each is stored as a full REAL), written
    /// by the database itself, `jobs_per_statement` jobs a statement. Returns the rows
    /// written. Never called by a command that works a campaign.
    pub async fn synthetic_series(
        &self,
        per_job: i64,
        dt: f64,
        jobs_per_statement: i64,
    ) -> Result<u64, QueueError> {
        let db = self.db();
        let names = &self.columns.names;
        let exprs: String = names
            .iter()
            .enumerate()
            .map(|(c, _)| {
                format!(
                    ", CAST(j.id AS DOUBLE PRECISION) * 0.000137 + CAST(k.i AS DOUBLE PRECISION) * 0.00071 + {}",
                    0.0123 + 0.1 * c as f64
                )
            })
            .collect();
        let sql = format!(
            "WITH RECURSIVE k(i) AS (SELECT 0 UNION ALL SELECT i + 1 FROM k WHERE i < $1)
             INSERT INTO samples (job_id, idx, t, data{})
             SELECT j.id, k.i, CAST(k.i AS DOUBLE PRECISION) * $2, '{{}}'{exprs} FROM jobs j CROSS JOIN k
             WHERE j.id >= $3 AND j.id < $4 AND NOT EXISTS (SELECT 1 FROM samples s WHERE s.job_id = j.id)",
            names.iter().map(|c| format!(", {c}")).collect::<String>()
        );
        let (lo, hi): (Option<i64>, Option<i64>) = {
            let r = sqlx::query("SELECT MIN(id), MAX(id) FROM jobs")
                .fetch_one(&self.writer)
                .await
                .map_err(&db)?;
            (r.try_get(0).map_err(&db)?, r.try_get(1).map_err(&db)?)
        };
        let (Some(lo), Some(hi)) = (lo, hi) else { return Ok(0) };
        let mut written = 0;
        let mut from = lo;
        while from <= hi {
            let mut tx = self.begin().await?;
            written += sqlx::query(&sql)
                .bind(per_job - 1)
                .bind(dt)
                .bind(from)
                .bind(from + jobs_per_statement)
                .execute(&mut *tx)
                .await
                .map_err(&db)?
                .rows_affected();
            tx.commit().await.map_err(&db)?;
            from += jobs_per_statement;
        }
        self.refresh_stats().await?;
        if self.backend == Backend::Postgres {
            // what autovacuum does after a bulk insert (its threshold: a tenth of the table)
            sqlx::query("ANALYZE samples").execute(&self.writer).await.map_err(&db)?;
        }
        Ok(written)
    }

    /// For benchmarks of a live view at scale: the first `n` queued jobs (by id) become
    /// finished as a worker would leave them, written by the database itself: one attempt
    /// each (done, CPU seconds varying by job), a completed result, a label of classifier
    /// version `version` (cycling through `labels` by job id) and its value `d_s`. Returns
    /// the jobs changed. Never called by a command that works a campaign.
    pub async fn synthetic_finished(&self, n: i64, version: i64, labels: &[&str]) -> Result<u64, QueueError> {
        let db = self.db();
        let mut tx = self.begin().await?;
        sqlx::query(&format!(
            "CREATE TEMP TABLE synth AS SELECT id FROM jobs WHERE state = 'queued' ORDER BY id LIMIT {n}"
        ))
        .execute(&mut *tx)
        .await
        .map_err(&db)?;
        let cases: String = labels
            .iter()
            .enumerate()
            .map(|(k, l)| format!(" WHEN {k} THEN '{}'", l.replace('\'', "")))
            .collect();
        let k = labels.len().max(1);
        for sql in [
            "INSERT INTO attempts (job_id, token, worker, host, pid, started_at, heartbeat_at, ended_at, outcome, provenance, wall_s, cpu_s, steps, rejected, evals)
             SELECT id, 1, 'synthetic', 'bench', 1, 1.7e9 + id, 1.7e9 + id + 10, 1.7e9 + id + 10, 'done', '{}', 10, 5 + (id % 97) * 0.5, 100, 0, 200 FROM synth".to_string(),
            "INSERT INTO results (job_id, attempt_id, status, t_reached, summary, created_at)
             SELECT s.id, a.id, 'completed', 300, '{\"final\":{\"d\":0.5}}', 1.7e9 + s.id + 10 FROM synth s JOIN attempts a ON a.job_id = s.id".to_string(),
            "INSERT INTO result_values (job_id, name, value) SELECT id, 'final.d', 0.5 FROM synth".to_string(),
            format!("INSERT INTO labels (job_id, classifier_version, label, metrics, created_at)
             SELECT id, {version}, CASE id % {k}{cases} END, '{{\"d_s\":0.5}}', 1.7e9 + id + 10 FROM synth"),
            format!("INSERT INTO label_values (job_id, classifier_version, name, value) SELECT id, {version}, 'd_s', 0.5 FROM synth"),
            "UPDATE jobs SET state = 'done', attempts = 1, progress_t = t_end, lease_token = 1, updated_at = 1.7e9 + id + 10
             WHERE id IN (SELECT id FROM synth)".to_string(),
        ] {
            sqlx::query(&sql).execute(&mut *tx).await.map_err(&db)?;
        }
        let changed: i64 =
            sqlx::query_scalar("SELECT COUNT(*) FROM synth").fetch_one(&mut *tx).await.map_err(&db)?;
        sqlx::query("DROP TABLE synth").execute(&mut *tx).await.map_err(&db)?;
        tx.commit().await.map_err(&db)?;
        self.refresh_stats().await?;
        Ok(changed as u64)
    }

    /// Refreshes the planner's statistics where they are stale, so that a query of the
    /// series view by several parameters starts from the most selective one (without them
    /// SQLite joined by E_G and filtered by alpha afterwards: 467 ms instead of a few ms
    /// at 10^7 samples). SQLite: `PRAGMA optimize` over every table (0x10002), its
    /// ANALYZE sampling at most 1000 rows an index (milliseconds at any size);
    /// PostgreSQL: ANALYZE of the small tables the view joins (autovacuum keeps them
    /// later). Run after a submission that added jobs.
    pub(crate) async fn refresh_stats(&self) -> Result<(), QueueError> {
        let db = self.db();
        match self.backend {
            Backend::Sqlite => {
                let mut conn = self.writer.acquire().await.map_err(&db)?;
                sqlx::query("PRAGMA analysis_limit = 1000").execute(&mut *conn).await.map_err(&db)?;
                sqlx::query("PRAGMA optimize = 0x10002").execute(&mut *conn).await.map_err(&db)?;
            }
            Backend::Postgres => {
                sqlx::query("ANALYZE params, jobs, memberships").execute(&self.writer).await.map_err(&db)?;
            }
        }
        Ok(())
    }

    /// A job's samples as stored: `values` in [`Store::sample_columns`] order.
    pub(crate) async fn read_samples(&self, job: i64) -> Result<Vec<SampleRow>, QueueError> {
        let n = self.columns.names.len();
        let rows =
            sqlx::query(&self.columns.select).bind(job).fetch_all(&self.reader).await.map_err(self.db())?;
        rows.iter()
            .map(|r| {
                let values =
                    (0..n).map(|i| r.try_get::<Option<f64>, _>(3 + i)).collect::<Result<Vec<_>, _>>()?;
                Ok(SampleRow {
                    idx: r.try_get(0)?,
                    t: r.try_get(1)?,
                    values,
                    extra: r.try_get(2)?,
                    frame: None,
                })
            })
            .collect::<Result<Vec<_>, sqlx::Error>>()
            .map_err(self.db())
    }
}

/// Writes the numbers of a label's metrics, replacing any the label had.
pub(crate) async fn put_label_values(
    tx: &mut sqlx::Transaction<'static, sqlx::Any>,
    job: i64,
    version: i64,
    metrics: &str,
) -> Result<(), sqlx::Error> {
    sqlx::query("DELETE FROM label_values WHERE job_id = $1 AND classifier_version = $2")
        .bind(job)
        .bind(version)
        .execute(&mut **tx)
        .await?;
    for (name, value) in numbers(metrics) {
        sqlx::query(
            "INSERT INTO label_values (job_id, classifier_version, name, value) VALUES ($1, $2, $3, $4)",
        )
        .bind(job)
        .bind(version)
        .bind(name)
        .bind(value.and_then(stored))
        .execute(&mut **tx)
        .await?;
    }
    Ok(())
}

/// A sample's JSON split into the values of `names` (absent or null: `None`) and the JSON
/// of the keys no column holds (`{}` when none).
fn split_sample(names: &[String], data: &str) -> (Vec<Option<f64>>, String) {
    let mut map = match serde_json::from_str::<serde_json::Value>(data) {
        Ok(serde_json::Value::Object(map)) => map,
        _ => return (vec![None; names.len()], data.to_string()),
    };
    let mut values = Vec::with_capacity(names.len());
    for c in names {
        match map.get(c) {
            Some(serde_json::Value::Number(n)) => {
                values.push(n.as_f64().and_then(stored));
                map.remove(c);
            }
            Some(serde_json::Value::Null) => {
                values.push(None);
                map.remove(c);
            }
            _ => values.push(None),
        }
    }
    // `t` has its own column since the first version
    map.remove("t");
    (values, serde_json::Value::Object(map).to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_follow_objects_and_leave_arrays_and_text() {
        let got = numbers(r#"{"final":{"d":0.1,"b":null},"final_positions":[[1.0]],"effects":["x"],"n":3}"#);
        assert_eq!(
            got,
            vec![("final.b".into(), None), ("final.d".into(), Some(0.1)), ("n".into(), Some(3.0))]
        );
        assert!(numbers("[1, 2]").is_empty() && numbers("not json").is_empty());
    }

    #[test]
    fn a_sample_splits_into_columns_and_the_rest() {
        let names = vec!["d".to_string(), "b".to_string(), "e_x".to_string()];
        let (v, rest) = split_sample(&names, r#"{"t":1.5,"d":0.30000000000000004,"b":null,"odd":[1]}"#);
        assert_eq!(v, vec![Some(0.30000000000000004), None, None]);
        assert_eq!(rest, r#"{"odd":[1]}"#);
    }
}

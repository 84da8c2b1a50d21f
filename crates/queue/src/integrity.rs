//! Checksums of what a run stored: every sample row and every result carries the SHA-256 of
//! its content (migration 0010 on SQLite, 0004 on PostgreSQL), as frames and checkpoints
//! have since they were introduced. They are written with the rows and checked where rows
//! come from elsewhere or are judged: `merge` refuses a shard any of whose rows of the
//! jobs it brings does not match its checksum, and `settle verify` checks a job's rows
//! before it reruns it ([`Store::check_rows`]). A row stored before checksums has none
//! (NULL) and is counted as unchecked, never as damaged.
//!
//! A sample's checksum is over its index, its time, its `extra` text and each observable
//! in column order (NULL distinct from every number); a result's over its status, kind,
//! reason, time reached and summary. Zero is hashed without its sign: SQLite stores a REAL
//! with no fractional part as an integer, so a -0.0 reads back as 0.0.

use std::path::Path;

use futures_util::TryStreamExt;
use sha2::{Digest, Sha256};
use sqlx::Row;

use crate::error::QueueError;
use crate::open::Store;

/// Hex of a SHA-256 state.
fn hex(h: Sha256) -> String {
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

fn put_f64(h: &mut Sha256, v: f64) {
    // -0.0 == 0.0: one encoding for both (see the module doc)
    let v = if v == 0.0 { 0.0 } else { v };
    h.update(v.to_bits().to_le_bytes());
}

fn put_text(h: &mut Sha256, s: Option<&str>) {
    match s {
        None => h.update([0u8]),
        Some(s) => {
            h.update([1u8]);
            h.update((s.len() as u64).to_le_bytes());
            h.update(s.as_bytes());
        }
    }
}

/// The checksum of a sample row as stored (its values NULL where the store holds NULL).
pub(crate) fn sample_checksum(idx: i64, t: f64, extra: &str, values: &[Option<f64>]) -> String {
    let mut h = Sha256::new();
    h.update(b"settle sample\0");
    h.update(idx.to_le_bytes());
    put_f64(&mut h, t);
    put_text(&mut h, Some(extra));
    for v in values {
        match v {
            None => h.update([0u8]),
            Some(v) => {
                h.update([1u8]);
                put_f64(&mut h, *v);
            }
        }
    }
    hex(h)
}

/// The checksum of a result row.
pub(crate) fn result_checksum(
    status: &str,
    kind: Option<&str>,
    reason: Option<&str>,
    t_reached: f64,
    summary: &str,
) -> String {
    let mut h = Sha256::new();
    h.update(b"settle result\0");
    put_text(&mut h, Some(status));
    put_text(&mut h, kind);
    put_text(&mut h, reason);
    put_f64(&mut h, t_reached);
    put_text(&mut h, Some(summary));
    hex(h)
}

/// What a check of stored rows against their checksums found.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RowCheck {
    /// Rows whose checksum matched (samples, results, checkpoints, frames).
    pub checked: u64,
    /// Rows stored before checksums (none to check).
    pub unchecked: u64,
    /// Each row that does not match, named: `job 3 sample 41`, `job 3 result`, ...
    pub damaged: Vec<String>,
}

impl RowCheck {
    fn see(&mut self, what: impl FnOnce() -> String, stored: Option<String>, computed: &str) {
        match stored {
            None => self.unchecked += 1,
            Some(s) if s == computed => self.checked += 1,
            Some(_) => self.damaged.push(what()),
        }
    }
}

/// Checks the rows of the jobs `jobs` (an SQL expression of job ids: a subquery, or a
/// literal list) in the tables of `schema` (`""` or `"shard."`), on `conn`. `columns` are
/// the sample columns; `name(job)` says how a job is named in the findings; a frame in a
/// file is read from `frames_dir` (queue::frames).
pub(crate) async fn check_rows(
    conn: &mut sqlx::AnyConnection,
    schema: &str,
    jobs: &str,
    columns: &[String],
    name: &(dyn Fn(i64) -> String + Sync),
    frames_dir: Option<&Path>,
) -> Result<RowCheck, sqlx::Error> {
    let mut c = RowCheck::default();
    let list: String = columns.iter().map(|c| format!(", {c}")).collect();
    let sql = format!(
        "SELECT job_id, idx, t, data, checksum{list} FROM {schema}samples WHERE job_id IN ({jobs}) ORDER BY job_id, idx"
    );
    let mut rows = sqlx::query(&sql).fetch(&mut *conn);
    while let Some(r) = rows.try_next().await? {
        let (job, idx): (i64, i64) = (r.get(0), r.get(1));
        let values: Vec<Option<f64>> = (0..columns.len()).map(|i| r.get(5 + i)).collect();
        let sum = sample_checksum(idx, r.get(2), &r.get::<String, _>(3), &values);
        c.see(|| format!("{} sample {idx}", name(job)), r.get(4), &sum);
    }
    drop(rows);
    let sql = format!(
        "SELECT job_id, status, kind, reason, t_reached, summary, checksum FROM {schema}results WHERE job_id IN ({jobs}) ORDER BY job_id"
    );
    let mut rows = sqlx::query(&sql).fetch(&mut *conn);
    while let Some(r) = rows.try_next().await? {
        let job: i64 = r.get(0);
        let (kind, reason): (Option<String>, Option<String>) = (r.get(2), r.get(3));
        let sum = result_checksum(
            &r.get::<String, _>(1),
            kind.as_deref(),
            reason.as_deref(),
            r.get(4),
            &r.get::<String, _>(5),
        );
        c.see(|| format!("{} result", name(job)), r.get(6), &sum);
    }
    drop(rows);
    for (table, key, in_file) in [("checkpoints", "id", "0"), ("frames", "idx", "in_file")] {
        let sql = format!(
            "SELECT job_id, {key}, checksum, data, {in_file} FROM {schema}{table} WHERE job_id IN ({jobs}) ORDER BY job_id, {key}"
        );
        let mut rows = sqlx::query(&sql).fetch(&mut *conn);
        let what = if table == "frames" { "frame" } else { "checkpoint" };
        while let Some(r) = rows.try_next().await? {
            let (job, key, stored): (i64, i64, Option<String>) = (r.get(0), r.get(1), r.get(2));
            let sum = if r.get::<i64, _>(4) == 0 {
                crate::open::checksum(&r.get::<Vec<u8>, _>(3))
            } else {
                // a frame in a file of the frames folder: the file's numbers checked
                let read = |dir: &Path| crate::frames::read(dir, stored.as_deref().unwrap_or_default());
                match frames_dir.map(read) {
                    Some(Ok(_)) => stored.clone().unwrap_or_default(),
                    Some(Err(why)) => {
                        c.damaged.push(format!("{} {what} {key} ({why})", name(job)));
                        continue;
                    }
                    None => {
                        c.damaged.push(format!(
                            "{} {what} {key} (in a file, and no frames folder named)",
                            name(job)
                        ));
                        continue;
                    }
                }
            };
            c.see(|| format!("{} {what} {key}", name(job)), stored, &sum);
        }
    }
    Ok(c)
}

impl Store {
    /// Checks a job's stored samples, result, checkpoints and frames against their
    /// checksums (what `settle verify` does before it reruns the job).
    pub async fn check_rows(&self, job: i64) -> Result<RowCheck, QueueError> {
        let db = self.db();
        let dir = self.frames_dir().await?;
        let mut conn = self.reader.acquire().await.map_err(&db)?;
        check_rows(
            &mut conn,
            "",
            &job.to_string(),
            &self.columns.names,
            &|j| format!("job {j}"),
            dir.as_deref(),
        )
        .await
        .map_err(&db)
    }
}

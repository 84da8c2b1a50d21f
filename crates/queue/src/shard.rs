//! Campaigns without a server: shards and merge. A shard is a self-contained SQLite file
//! (a consistent copy of the database, `VACUUM INTO`, less every job not given to it)
//! holding a disjoint part of a campaign's queued jobs, to be worked anywhere
//! (`settle work --db shard-03.db`). Merging brings a shard's finished jobs back, matched
//! by identity (hash): their attempts, checkpoints, samples, frames, results and labels,
//! and the job's spec and attempts allowed (a job confirmed in the shard, `run.confirm`,
//! ran with another spec than it was exported with), in one transaction. A shard whose jobs the database does not hold (another database,
//! or another model version, whose identities differ), a job finished here with other
//! bits, a damaged or truncated file, a row of the jobs it brings that does not match its
//! checksum (`integrity`): refused with the reason, the database untouched.
//! Merging a shard twice changes nothing. A shard keeps its frames in its file (queue::frames:
//! those of a store that keeps them in files are brought in at export, and a merge into
//! such a store moves them out again).

use std::path::{Path, PathBuf};

use sqlx::Row;

use crate::error::QueueError;
use crate::open::{Backend, Store};

/// What a merge did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Merged {
    /// Jobs whose results came in.
    pub merged: u64,
    /// Finished jobs of the shard whose identical result was here already.
    pub already: u64,
    /// Jobs of the shard not finished there (left as they are here).
    pub unfinished: u64,
}

/// A shard's refusal.
fn refuse(shard: &Path, why: impl std::fmt::Display) -> QueueError {
    QueueError::Query(format!("shard {}: {why}; nothing was merged", shard.display()))
}

impl Store {
    /// Shards are for campaigns without a server: refused on PostgreSQL, where every
    /// worker reaches the store itself.
    fn sqlite_only(&self, what: &str) -> Result<(), QueueError> {
        match self.backend {
            Backend::Sqlite => Ok(()),
            Backend::Postgres => Err(QueueError::Query(format!(
                "{}: {what} works on SQLite files; a campaign on PostgreSQL needs no shards (run `settle work --db URL` on every host)",
                self.path
            ))),
        }
    }

    /// Writes `shards` files `DIR/NAME-shard-KK.db`, each with every K-th queued job of
    /// `campaign` (in the campaign's order) and nothing of the other jobs. Returns each
    /// file and its number of jobs. Refuses files that exist already.
    pub async fn export_shards(
        &self,
        campaign: &str,
        dir: &Path,
        shards: usize,
    ) -> Result<Vec<(PathBuf, u64)>, QueueError> {
        self.sqlite_only("export-shards")?;
        if shards == 0 {
            return Err(QueueError::Query("--shards must be at least 1".into()));
        }
        let queued: Vec<i64> = sqlx::query_scalar(
            "SELECT j.id FROM memberships m JOIN campaigns c ON c.id = m.campaign_id JOIN jobs j ON j.id = m.job_id
             WHERE c.name = $1 AND j.state = 'queued' ORDER BY m.seq",
        )
        .bind(campaign)
        .fetch_all(&self.reader)
        .await
        .map_err(self.db())?;
        if queued.is_empty() {
            return Err(QueueError::Query(format!(
                "campaign {campaign} has no queued jobs to put in shards"
            )));
        }
        if shards > queued.len() {
            return Err(QueueError::Query(format!(
                "--shards {shards}: campaign {campaign} has only {} queued jobs (a shard would be empty)",
                queued.len()
            )));
        }
        std::fs::create_dir_all(dir)
            .map_err(|e| QueueError::Query(format!("cannot create {}: {e}", dir.display())))?;
        let paths: Vec<PathBuf> =
            (0..shards).map(|k| dir.join(format!("{campaign}-shard-{k:02}.db"))).collect();
        if let Some(p) = paths.iter().find(|p| p.exists()) {
            return Err(QueueError::Query(format!("{} exists already; choose another folder", p.display())));
        }
        let mut out = Vec::new();
        for (k, path) in paths.iter().enumerate() {
            let mine: Vec<i64> = queued.iter().skip(k).step_by(shards).copied().collect();
            let tmp = path.with_extension("db.tmp");
            let _ = std::fs::remove_file(&tmp);
            self.backup(&tmp).await?;
            let shard = Store::open(&tmp).await?;
            let mut tx = shard.begin().await?;
            let db = shard.db();
            sqlx::query("CREATE TEMP TABLE keep (id INTEGER PRIMARY KEY)")
                .execute(&mut *tx)
                .await
                .map_err(&db)?;
            for id in &mine {
                sqlx::query("INSERT INTO keep (id) VALUES ($1)")
                    .bind(id)
                    .execute(&mut *tx)
                    .await
                    .map_err(&db)?;
            }
            for table in [
                "label_values",
                "labels",
                "result_values",
                "results",
                "frames",
                "samples",
                "checkpoints",
                "attempts",
                "params",
                "memberships",
            ] {
                sqlx::query(&format!("DELETE FROM {table} WHERE job_id NOT IN (SELECT id FROM keep)"))
                    .execute(&mut *tx)
                    .await
                    .map_err(&db)?;
            }
            sqlx::query("DELETE FROM jobs WHERE id NOT IN (SELECT id FROM keep)")
                .execute(&mut *tx)
                .await
                .map_err(&db)?;
            sqlx::query("DELETE FROM campaigns WHERE id NOT IN (SELECT campaign_id FROM memberships)")
                .execute(&mut *tx)
                .await
                .map_err(&db)?;
            sqlx::query("DROP TABLE keep").execute(&mut *tx).await.map_err(&db)?;
            tx.commit().await.map_err(&db)?;
            frames_into_the_shard(&shard, path).await?;
            sqlx::query("VACUUM").execute(&shard.writer).await.map_err(&db)?;
            shard.close().await;
            std::fs::rename(&tmp, path)
                .map_err(|e| QueueError::Query(format!("cannot rename {}: {e}", tmp.display())))?;
            out.push((path.clone(), mine.len() as u64));
        }
        Ok(out)
    }

    /// Merges the finished jobs of the shard at `shard` into this database (see the module
    /// doc). All or nothing.
    pub async fn merge(&self, shard: &Path, now: f64) -> Result<Merged, QueueError> {
        self.sqlite_only("merge")?;
        if !shard.exists() {
            return Err(refuse(shard, "no such file"));
        }
        // the same file (by another name, or a link): attaching it to itself would wait
        // on its own lock
        let same = match (std::fs::canonicalize(shard), std::fs::canonicalize(&self.path)) {
            (Ok(a), Ok(b)) => a == b,
            _ => false,
        };
        if same {
            return Err(refuse(shard, format!("it is the database being merged into ({})", self.path)));
        }
        // the shard as a settle database of this schema version, whole
        let s = Store::open_read_only(shard).await.map_err(|e| refuse(shard, e))?;
        let check: String = sqlx::query_scalar("PRAGMA quick_check")
            .fetch_one(&s.reader)
            .await
            .map_err(|e| refuse(shard, e))?;
        let in_files: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM frames WHERE in_file = 1")
            .fetch_one(&s.reader)
            .await
            .map_err(|e| refuse(shard, e))?;
        let frames = s.frames_dir().await.map_err(|e| refuse(shard, e))?;
        s.close().await;
        if check != "ok" {
            return Err(refuse(shard, format!("the file is damaged ({check})")));
        }
        if in_files > 0 {
            let dir = frames.map_or("no folder named".into(), |d| d.display().to_string());
            return Err(refuse(
                shard,
                format!(
                    "{in_files} of its frames are in files ({dir}), not in the shard's file: `settle frames --db {} --to database` brings them in",
                    shard.display()
                ),
            ));
        }
        let name = shard.to_str().ok_or_else(|| refuse(shard, "not a UTF-8 path"))?;
        let db = self.db();
        let mut conn = self.writer.acquire().await.map_err(&db)?;
        sqlx::query("ATTACH DATABASE $1 AS shard").bind(name).execute(&mut *conn).await.map_err(&db)?;
        let result = merge_attached(&mut conn, &self.columns.names, now).await;
        if result.is_err() {
            let _ = sqlx::query("ROLLBACK").execute(&mut *conn).await;
        }
        let _ = sqlx::query("DROP TABLE IF EXISTS temp.m").execute(&mut *conn).await;
        let _ = sqlx::query("DROP TABLE IF EXISTS temp.am").execute(&mut *conn).await;
        sqlx::query("DETACH DATABASE shard").execute(&mut *conn).await.map_err(&db)?;
        drop(conn);
        let merged = result.map_err(|e| match e {
            MergeError::Refused(why) => refuse(shard, why),
            MergeError::Db(e) => QueueError::Db { path: self.path.clone(), cause: e },
        })?;
        // a store that keeps its frames in files keeps the merged ones there too
        if let Some(frames) = self.frames_dir().await? {
            let moved = self.move_frames_to_files(&frames).await.map_err(|e| {
                QueueError::Query(format!(
                    "shard {}: {} jobs merged, but their frames stay in the database ({e}); `settle frames --to files` moves them",
                    shard.display(),
                    merged.merged
                ))
            })?;
            if let Some(first) = moved.damaged.first() {
                return Err(QueueError::Query(format!(
                    "shard {}: {} jobs merged; {} frames of this store stay in the database, damaged, the first: {first}",
                    shard.display(),
                    merged.merged,
                    moved.damaged.len()
                )));
            }
        }
        Ok(merged)
    }
}

/// A shard is worked where its store's frames folder may not be: its jobs' frames in
/// files come into the shard's own file, and the shard names no folder.
async fn frames_into_the_shard(shard: &Store, path: &Path) -> Result<(), QueueError> {
    let Some(frames) = shard.frames_dir().await? else { return Ok(()) };
    let moved = shard.move_frames_to_database(&frames).await?;
    if let Some(first) = moved.damaged.first() {
        return Err(QueueError::Query(format!(
            "{}: {} frames of its jobs could not be read from {}, the first: {first}",
            path.display(),
            moved.damaged.len(),
            frames.display()
        )));
    }
    shard.set_frames_dir(None).await
}

enum MergeError {
    Refused(String),
    Db(sqlx::Error),
}

impl From<sqlx::Error> for MergeError {
    fn from(e: sqlx::Error) -> Self {
        MergeError::Db(e)
    }
}

async fn merge_attached(
    conn: &mut sqlx::AnyConnection,
    columns: &[String],
    now: f64,
) -> Result<Merged, MergeError> {
    sqlx::query("BEGIN IMMEDIATE").execute(&mut *conn).await?;
    let missing: i64 = sqlx::query_scalar(
        "SELECT COUNT(*) FROM shard.jobs s WHERE NOT EXISTS (SELECT 1 FROM main.jobs t WHERE t.hash = s.hash)",
    )
    .fetch_one(&mut *conn)
    .await?;
    if missing > 0 {
        return Err(MergeError::Refused(format!(
            "{missing} of its jobs are not in this database (a shard of another database, or of another model version: the identities differ)"
        )));
    }
    sqlx::query(
        "CREATE TEMP TABLE m AS SELECT s.id AS sid, t.id AS tid, s.state, s.attempts, s.progress_t, s.last_error,
                s.spec, s.max_attempts
         FROM shard.jobs s JOIN main.jobs t ON t.hash = s.hash WHERE s.state IN ('done', 'failed')",
    )
    .execute(&mut *conn)
    .await?;
    let unfinished: i64 =
        sqlx::query_scalar("SELECT COUNT(*) FROM shard.jobs WHERE state NOT IN ('done', 'failed')")
            .fetch_one(&mut *conn)
            .await?;
    // every row it brings checked against its checksum: a changed digit in a sample or a
    // result passes SQLite's own integrity check
    let ids: std::collections::HashMap<i64, i64> = sqlx::query("SELECT sid, tid FROM m")
        .fetch_all(&mut *conn)
        .await?
        .iter()
        .map(|r| (r.get(0), r.get(1)))
        .collect();
    let name = |sid: i64| format!("job {} (job {sid} in the shard)", ids.get(&sid).copied().unwrap_or(sid));
    let check =
        crate::integrity::check_rows(&mut *conn, "shard.", "SELECT sid FROM m", columns, &name, None).await?;
    if let Some(first) = check.damaged.first() {
        return Err(MergeError::Refused(format!(
            "{} of its rows do not match their checksums (changed after they were written), the first: {first}",
            check.damaged.len()
        )));
    }
    // a result here that differs from the shard's: refused, naming the job
    let conflict = sqlx::query(
        "SELECT m.tid FROM m JOIN main.results tr ON tr.job_id = m.tid JOIN shard.results sr ON sr.job_id = m.sid
         WHERE tr.status IS NOT sr.status OR tr.kind IS NOT sr.kind OR tr.t_reached IS NOT sr.t_reached
            OR tr.summary IS NOT sr.summary LIMIT 1",
    )
    .fetch_optional(&mut *conn)
    .await?;
    if let Some(r) = conflict {
        let job: i64 = r.get(0);
        return Err(MergeError::Refused(format!(
            "job {job} finished here and in the shard with different results"
        )));
    }
    // finished here already, with the same result (or failed here and failed there)
    let already = sqlx::query(
        "DELETE FROM m WHERE EXISTS (SELECT 1 FROM main.results r WHERE r.job_id = m.tid)
            OR (m.state = 'failed' AND EXISTS (SELECT 1 FROM main.jobs j WHERE j.id = m.tid AND j.state = 'failed'))",
    )
    .execute(&mut *conn)
    .await?
    .rows_affected();
    copy_rows(conn, columns).await?;
    let merged = sqlx::query(
        "UPDATE main.jobs SET state = m.state, attempts = m.attempts, progress_t = m.progress_t, last_error = m.last_error,
                spec = m.spec, max_attempts = m.max_attempts, lease_owner = NULL, lease_expires = NULL, updated_at = $1
         FROM m WHERE main.jobs.id = m.tid",
    )
    .bind(now)
    .execute(&mut *conn)
    .await?
    .rows_affected();
    sqlx::query("COMMIT").execute(&mut *conn).await?;
    Ok(Merged { merged, already, unfinished: unfinished as u64 })
}

/// Copies the rows of the jobs in `m` (the shard's finished jobs to merge) from the shard:
/// their attempts (mapped to new ids in `am`), checkpoints, samples, frames, results and
/// labels, replacing what this database held for those jobs' series.
async fn copy_rows(conn: &mut sqlx::AnyConnection, columns: &[String]) -> Result<(), MergeError> {
    let cols = "token, worker, host, pid, started_at, heartbeat_at, ended_at, outcome, error, resumed_from_t, provenance, wall_s, cpu_s, steps, rejected, evals";
    let a_cols = cols.split(", ").map(|c| format!("a.{c}")).collect::<Vec<_>>().join(", ");
    sqlx::query(&format!(
        "INSERT INTO main.attempts (job_id, {cols}) SELECT m.tid, {a_cols} FROM shard.attempts a JOIN m ON m.sid = a.job_id
         WHERE NOT EXISTS (SELECT 1 FROM main.attempts b WHERE b.job_id = m.tid AND b.token = a.token AND b.started_at = a.started_at)
         ORDER BY a.id"
    ))
    .execute(&mut *conn)
    .await?;
    sqlx::query(
        "CREATE TEMP TABLE am AS SELECT a.id AS said, b.id AS taid FROM shard.attempts a JOIN m ON m.sid = a.job_id
         JOIN main.attempts b ON b.job_id = m.tid AND b.token = a.token AND b.started_at = a.started_at",
    )
    .execute(&mut *conn)
    .await?;
    for table in ["checkpoints", "samples", "frames"] {
        sqlx::query(&format!("DELETE FROM main.{table} WHERE job_id IN (SELECT tid FROM m)"))
            .execute(&mut *conn)
            .await?;
    }
    sqlx::query(
        "INSERT INTO main.checkpoints (job_id, attempt_id, t, samples, created_at, checksum, data)
         SELECT m.tid, am.taid, c.t, c.samples, c.created_at, c.checksum, c.data
         FROM shard.checkpoints c JOIN m ON m.sid = c.job_id JOIN am ON am.said = c.attempt_id ORDER BY c.id",
    )
    .execute(&mut *conn)
    .await?;
    let list: String = columns.iter().map(|c| format!(", {c}")).collect();
    let x_list: String = columns.iter().map(|c| format!(", x.{c}")).collect();
    sqlx::query(&format!(
        "INSERT INTO main.samples (job_id, idx, t, data, checksum{list}) SELECT m.tid, x.idx, x.t, x.data, x.checksum{x_list}
         FROM shard.samples x JOIN m ON m.sid = x.job_id"
    ))
    .execute(&mut *conn)
    .await?;
    sqlx::query(
        "INSERT INTO main.frames (job_id, idx, t, nodes, checksum, data)
         SELECT m.tid, x.idx, x.t, x.nodes, x.checksum, x.data FROM shard.frames x JOIN m ON m.sid = x.job_id",
    )
    .execute(&mut *conn)
    .await?;
    sqlx::query(
        "INSERT INTO main.results (job_id, attempt_id, status, kind, reason, t_reached, summary, created_at, checksum)
         SELECT m.tid, am.taid, r.status, r.kind, r.reason, r.t_reached, r.summary, r.created_at, r.checksum
         FROM shard.results r JOIN m ON m.sid = r.job_id JOIN am ON am.said = r.attempt_id",
    )
    .execute(&mut *conn)
    .await?;
    sqlx::query(
        "INSERT INTO main.result_values (job_id, name, value)
         SELECT m.tid, v.name, v.value FROM shard.result_values v JOIN m ON m.sid = v.job_id",
    )
    .execute(&mut *conn)
    .await?;
    sqlx::query(
        "INSERT OR REPLACE INTO main.labels (job_id, classifier_version, label, metrics, created_at)
         SELECT m.tid, l.classifier_version, l.label, l.metrics, l.created_at FROM shard.labels l JOIN m ON m.sid = l.job_id",
    )
    .execute(&mut *conn)
    .await?;
    sqlx::query(
        "DELETE FROM main.label_values WHERE EXISTS (SELECT 1 FROM shard.label_values v JOIN m ON m.sid = v.job_id
         WHERE m.tid = main.label_values.job_id AND v.classifier_version = main.label_values.classifier_version)",
    )
    .execute(&mut *conn)
    .await?;
    sqlx::query(
        "INSERT INTO main.label_values (job_id, classifier_version, name, value)
         SELECT m.tid, v.classifier_version, v.name, v.value FROM shard.label_values v JOIN m ON m.sid = v.job_id",
    )
    .execute(&mut *conn)
    .await?;
    Ok(())
}

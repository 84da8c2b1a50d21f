//! What a lease holder writes: samples with checkpoints, the one result, and the end of
//! its attempt. Every write is one fenced transaction (see [`Store::fenced`]), so a worker
//! whose lease was lost can write nothing, and a result is inserted in the same
//! transaction that marks the job done.

use sqlx::{Any, Row, Transaction};

use crate::error::QueueError;
use crate::integrity::{result_checksum, sample_checksum};
use crate::lease::JobChange;
use crate::open::{checksum, Store};
use crate::typed::{put_result_values, stored};
use crate::types::{
    AttemptEnd, AttemptOutcome, Claim, JobResult, NewCheckpoint, SampleColumns, SampleRow, StoredCheckpoint,
};

/// Checkpoints kept per job (older ones are superseded state).
const KEEP_CHECKPOINTS: i64 = 3;

/// Inserts `samples` and their frames; with `in_files` a frame's numbers are in its file
/// (written by `Store::write_frame_files` before this transaction) and its row has none.
async fn put_samples(
    tx: &mut Transaction<'static, Any>,
    columns: &SampleColumns,
    job: i64,
    samples: &[SampleRow],
    in_files: bool,
) -> Result<(), sqlx::Error> {
    for s in samples {
        if s.values.len() != columns.names.len() {
            return Err(sqlx::Error::Protocol(format!(
                "sample {} of job {job} has {} values for the store's {} sample columns",
                s.idx,
                s.values.len(),
                columns.names.len()
            )));
        }
        let values: Vec<Option<f64>> = s.values.iter().map(|v| v.and_then(stored)).collect();
        let sum = sample_checksum(s.idx, s.t, &s.extra, &values);
        let mut q = sqlx::query(&columns.insert).bind(job).bind(s.idx).bind(s.t).bind(&s.extra).bind(sum);
        for v in values {
            q = q.bind(v);
        }
        q.execute(&mut **tx).await?;
        if let Some(frame) = &s.frame {
            let (data, in_file) = if in_files { (&[][..], 1i64) } else { (&frame[..], 0) };
            sqlx::query(
                "INSERT INTO frames (job_id, idx, t, nodes, checksum, data, in_file) VALUES ($1, $2, $3, $4, $5, $6, $7)
                 ON CONFLICT (job_id, idx) DO UPDATE SET t = excluded.t, nodes = excluded.nodes,
                     checksum = excluded.checksum, data = excluded.data, in_file = excluded.in_file",
            )
            .bind(job)
            .bind(s.idx)
            .bind(s.t)
            .bind((frame.len() / 24) as i64)
            .bind(checksum(frame))
            .bind(data)
            .bind(in_file)
            .execute(&mut **tx)
            .await?;
        }
    }
    Ok(())
}

/// Binds an attempt's provenance and cost, in the order the statements list them:
/// provenance, wall_s, cpu_s, steps, rejected, evals.
fn with_cost<'q>(
    q: sqlx::query::Query<'q, Any, sqlx::any::AnyArguments<'q>>,
    end: &'q AttemptEnd,
) -> sqlx::query::Query<'q, Any, sqlx::any::AnyArguments<'q>> {
    q.bind(&end.provenance)
        .bind(end.wall_s)
        .bind(end.cpu_s)
        .bind(end.steps)
        .bind(end.rejected)
        .bind(end.evals)
}

async fn end_attempt(
    tx: &mut Transaction<'static, Any>,
    claim: &Claim,
    outcome: AttemptOutcome,
    error: Option<&str>,
    end: &AttemptEnd,
    now: f64,
) -> Result<(), sqlx::Error> {
    let q = sqlx::query(
        "UPDATE attempts SET outcome = $2, error = $3, ended_at = $4, provenance = $5, wall_s = $6, cpu_s = $7,
             steps = $8, rejected = $9, evals = $10 WHERE id = $1",
    )
    .bind(claim.attempt)
    .bind(outcome.as_str())
    .bind(error)
    .bind(now);
    with_cost(q, end).execute(&mut **tx).await?;
    Ok(())
}

impl Store {
    /// Whether the frames folder the files were `written` to is still the one the store
    /// names, read in the write transaction (else the rows keep their numbers).
    async fn still_named(
        &self,
        tx: &mut Transaction<'static, Any>,
        written: Option<std::path::PathBuf>,
    ) -> Result<bool, QueueError> {
        let Some(dir) = written else { return Ok(false) };
        let now = crate::frames::frames_dir_in(tx, self.backend).await.map_err(self.db())?;
        Ok(now.as_deref() == Some(dir.as_path()))
    }

    /// One try of `checkpoint` (documented with the public operation, in `retry`).
    pub(crate) async fn checkpoint_once(
        &self,
        claim: &Claim,
        samples: &[SampleRow],
        ck: &NewCheckpoint<'_>,
        now: f64,
    ) -> Result<(), QueueError> {
        let written = self.write_frame_files(samples).await?;
        self.checkpoint_written(claim, samples, ck, now, written).await
    }

    /// The transaction of `checkpoint_once`, after its frames were `written` to files of
    /// that folder (None: none were): the rows keep their numbers unless the store still
    /// names the folder.
    async fn checkpoint_written(
        &self,
        claim: &Claim,
        samples: &[SampleRow],
        ck: &NewCheckpoint<'_>,
        now: f64,
        written: Option<std::path::PathBuf>,
    ) -> Result<(), QueueError> {
        let db = self.db();
        let (mut tx, now) = self.fenced(claim, JobChange::Progress(ck.t), now).await?;
        let in_files = self.still_named(&mut tx, written).await?;
        put_samples(&mut tx, &self.columns, claim.job, samples, in_files).await.map_err(&db)?;
        sqlx::query(
            "INSERT INTO checkpoints (job_id, attempt_id, t, samples, created_at, checksum, data) VALUES ($1, $2, $3, $4, $5, $6, $7)",
        )
        .bind(claim.job)
        .bind(claim.attempt)
        .bind(ck.t)
        .bind(ck.samples_total)
        .bind(now)
        .bind(checksum(ck.data))
        .bind(ck.data)
        .execute(&mut *tx)
        .await
        .map_err(&db)?;
        sqlx::query(
            "DELETE FROM checkpoints WHERE job_id = $1 AND id NOT IN
               (SELECT id FROM checkpoints WHERE job_id = $1 ORDER BY id DESC LIMIT $2)",
        )
        .bind(claim.job)
        .bind(KEEP_CHECKPOINTS)
        .execute(&mut *tx)
        .await
        .map_err(&db)?;
        tx.commit().await.map_err(&db)
    }

    /// One try of `latest_checkpoint` (documented with the public operation, in `retry`).
    pub(crate) async fn latest_checkpoint_once(
        &self,
        job: i64,
    ) -> Result<(Option<StoredCheckpoint>, Vec<QueueError>), QueueError> {
        let rows = sqlx::query(
            "SELECT id, t, samples, checksum, data FROM checkpoints WHERE job_id = $1 ORDER BY id DESC",
        )
        .bind(job)
        .fetch_all(&self.writer)
        .await
        .map_err(self.db())?;
        let mut corrupt = Vec::new();
        for r in rows {
            let (id, t, samples, sum, data): (i64, f64, i64, String, Vec<u8>) =
                (r.get(0), r.get(1), r.get(2), r.get(3), r.get(4));
            if checksum(&data) == sum {
                return Ok((Some(StoredCheckpoint { id, t, samples, data }), corrupt));
            }
            corrupt.push(QueueError::CorruptCheckpoint { id, job });
        }
        Ok((None, corrupt))
    }

    /// One try of `truncate_samples` (documented with the public operation, in `retry`).
    pub(crate) async fn truncate_samples_once(
        &self,
        claim: &Claim,
        from: i64,
        resumed_from_t: Option<f64>,
        now: f64,
    ) -> Result<(), QueueError> {
        let db = self.db();
        let (mut tx, _) = self.fenced(claim, JobChange::Touch, now).await?;
        for sql in [
            "DELETE FROM samples WHERE job_id = $1 AND idx >= $2",
            "DELETE FROM frames WHERE job_id = $1 AND idx >= $2",
        ] {
            sqlx::query(sql).bind(claim.job).bind(from).execute(&mut *tx).await.map_err(&db)?;
        }
        // a NULL real is bound as a flag and a number: sqlx's Any driver sends a NULL f64
        // to PostgreSQL as a float4, and the statement, cached with that type, then
        // refuses the f64 of the next attempt that resumes
        sqlx::query("UPDATE attempts SET resumed_from_t = CASE WHEN $3 THEN $2 ELSE NULL END WHERE id = $1")
            .bind(claim.attempt)
            .bind(resumed_from_t.unwrap_or(0.0))
            .bind(resumed_from_t.is_some())
            .execute(&mut *tx)
            .await
            .map_err(&db)?;
        tx.commit().await.map_err(&db)
    }

    /// One try of `complete` (documented with the public operation, in `retry`).
    pub(crate) async fn complete_once(
        &self,
        claim: &Claim,
        samples: &[SampleRow],
        result: &JobResult,
        end: &AttemptEnd,
        now: f64,
    ) -> Result<(), QueueError> {
        let written = self.write_frame_files(samples).await?;
        self.complete_written(claim, samples, result, (end, now), written).await
    }

    /// The transaction of `complete_once`, after its frames were `written` (as
    /// `checkpoint_written`).
    async fn complete_written(
        &self,
        claim: &Claim,
        samples: &[SampleRow],
        result: &JobResult,
        (end, now): (&AttemptEnd, f64),
        written: Option<std::path::PathBuf>,
    ) -> Result<(), QueueError> {
        let db = self.db();
        let (mut tx, now) = self.fenced(claim, JobChange::Done(result.t_reached), now).await?;
        let in_files = self.still_named(&mut tx, written).await?;
        put_samples(&mut tx, &self.columns, claim.job, samples, in_files).await.map_err(&db)?;
        sqlx::query(
            "INSERT INTO results (job_id, attempt_id, status, kind, reason, t_reached, summary, created_at, checksum)
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9)",
        )
        .bind(claim.job)
        .bind(claim.attempt)
        .bind(result.status.as_str())
        .bind(&result.kind)
        .bind(&result.reason)
        .bind(result.t_reached)
        .bind(&result.summary)
        .bind(now)
        .bind(result_checksum(
            result.status.as_str(),
            result.kind.as_deref(),
            result.reason.as_deref(),
            result.t_reached,
            &result.summary,
        ))
        .execute(&mut *tx)
        .await
        .map_err(&db)?;
        put_result_values(&mut tx, claim.job, &result.summary).await.map_err(&db)?;
        end_attempt(&mut tx, claim, AttemptOutcome::Done, None, end, now).await.map_err(&db)?;
        tx.commit().await.map_err(&db)
    }

    /// One try of `release` (documented with the public operation, in `retry`).
    pub(crate) async fn release_once(
        &self,
        claim: &Claim,
        end: &AttemptEnd,
        now: f64,
    ) -> Result<(), QueueError> {
        let db = self.db();
        let (mut tx, now) = self.fenced(claim, JobChange::Release, now).await?;
        end_attempt(&mut tx, claim, AttemptOutcome::Released, None, end, now).await.map_err(&db)?;
        tx.commit().await.map_err(&db)
    }

    /// One try of `requeue_confirming` (documented with the public operation, in `retry`).
    pub(crate) async fn requeue_confirming_once(
        &self,
        claim: &Claim,
        spec: &str,
        end: &AttemptEnd,
        now: f64,
    ) -> Result<(), QueueError> {
        let db = self.db();
        let (mut tx, now) = self.fenced(claim, JobChange::Requeue(spec), now).await?;
        for sql in [
            "DELETE FROM samples WHERE job_id = $1",
            "DELETE FROM frames WHERE job_id = $1",
            "DELETE FROM checkpoints WHERE job_id = $1",
        ] {
            sqlx::query(sql).bind(claim.job).execute(&mut *tx).await.map_err(&db)?;
        }
        end_attempt(&mut tx, claim, AttemptOutcome::Done, None, end, now).await.map_err(&db)?;
        tx.commit().await.map_err(&db)
    }

    /// One try of `fail` (documented with the public operation, in `retry`).
    pub(crate) async fn fail_once(
        &self,
        claim: &Claim,
        error: &str,
        end: &AttemptEnd,
        now: f64,
    ) -> Result<(), QueueError> {
        let db = self.db();
        let (mut tx, now) = self.fenced(claim, JobChange::Fail(error), now).await?;
        end_attempt(&mut tx, claim, AttemptOutcome::Failed, Some(error), end, now).await.map_err(&db)?;
        tx.commit().await.map_err(&db)
    }

    /// One try of `cancelled_attempt` (documented with the public operation, in `retry`).
    pub(crate) async fn cancelled_attempt_once(
        &self,
        claim: &Claim,
        end: &AttemptEnd,
    ) -> Result<bool, QueueError> {
        let q = sqlx::query(
            "UPDATE attempts SET provenance = $2, wall_s = $3, cpu_s = $4, steps = $5, rejected = $6, evals = $7
             WHERE id = $1 AND outcome = 'cancelled'",
        )
        .bind(claim.attempt);
        let n = with_cost(q, end).execute(&self.writer).await.map_err(self.db())?.rows_affected();
        Ok(n == 1)
    }
}

#[cfg(test)]
mod tests {
    use crate::types::{Claimant, NewCampaign, NewJob, ResultStatus};
    use crate::*;

    fn frame(k: u64) -> Vec<u8> {
        [k as f64 + 0.1, -0.0, 1.0 / 3.0].iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    /// The NumPy files under `dir`, at any depth.
    fn npy_files(dir: &std::path::Path) -> usize {
        std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .map(|p| {
                if p.is_dir() {
                    npy_files(&p)
                } else {
                    usize::from(p.extension().is_some_and(|x| x == "npy"))
                }
            })
            .sum()
    }

    async fn count(s: &Store, sql: &str) -> i64 {
        let (_, rows) = s.query(sql).await.unwrap();
        rows[0][0].as_i64().unwrap()
    }

    /// The race of a frames folder changed between a worker's file writes and its
    /// transaction (`settle frames --dir` while workers run): the rows of that
    /// transaction keep their numbers in the database, so nothing names a file in a
    /// folder the store no longer names; with the folder unchanged they are in files.
    #[test]
    fn rows_written_while_the_frames_folder_changes_keep_their_numbers() {
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
        rt.block_on(async {
            let dir = tempfile::tempdir().unwrap();
            let s = Store::open(&dir.path().join("q.db")).await.unwrap().with_caller_clock();
            let campaign = NewCampaign {
                name: "c",
                file: "c.toml",
                definition: "text",
                checkpoint_interval_s: 60.0,
                snapshot_dt: 1.0,
                stop_when_decided: false,
                priority: 0,
                max_attempts: 1,
                replace: false,
            };
            let jobs: Vec<NewJob> = (0..2)
                .map(|i| NewJob {
                    hash: format!("race{i}aaaaaaaa"),
                    spec: "{}".into(),
                    params: vec![("e_g".into(), i as f64)],
                    t_end: 10.0,
                })
                .collect();
            s.submit(&campaign, &jobs, 0.0).await.unwrap();
            let rows = |from: u64| -> Vec<SampleRow> {
                (from..from + 3)
                    .map(|k| SampleRow {
                        idx: k as i64,
                        t: k as f64,
                        values: vec![None; s.sample_columns().len()],
                        extra: "{}".into(),
                        frame: Some(frame(k)),
                    })
                    .collect()
            };
            let who = Claimant { worker: "A", host: "h", pid: 1 };
            let end = AttemptEnd {
                provenance: "{}".into(),
                wall_s: 1.0,
                cpu_s: 1.0,
                steps: 1,
                rejected: 0,
                evals: 1,
            };
            let result = JobResult {
                status: ResultStatus::Completed,
                kind: None,
                reason: None,
                t_reached: 10.0,
                summary: "{}".into(),
            };
            let (a_dir, b_dir, c_dir) = (dir.path().join("a"), dir.path().join("b"), dir.path().join("c"));
            let a = s.claim(&who, None, 1.0, 100.0).await.unwrap().unwrap();
            // a checkpoint's files written to a, the store told to keep frames in the
            // database before its transaction
            s.set_frames_dir(Some(&a_dir)).await.unwrap();
            let samples = rows(0);
            let written = s.write_frame_files(&samples[..2]).await.unwrap();
            assert_eq!(written.as_deref(), Some(a_dir.as_path()));
            s.set_frames_dir(None).await.unwrap();
            let ck = NewCheckpoint { t: 1.0, samples_total: 2, data: b"state" };
            s.checkpoint_written(&a, &samples[..2], &ck, 2.0, written).await.unwrap();
            // the completion's files written to b, the store moved on to c before it
            s.set_frames_dir(Some(&b_dir)).await.unwrap();
            let written = s.write_frame_files(&samples[2..]).await.unwrap();
            assert_eq!(written.as_deref(), Some(b_dir.as_path()));
            s.set_frames_dir(Some(&c_dir)).await.unwrap();
            s.complete_written(&a, &samples[2..], &result, (&end, 3.0), written).await.unwrap();
            assert_eq!(
                count(&s, "SELECT COUNT(*) FROM frames WHERE in_file = 0 AND LENGTH(data) = 24").await,
                3
            );
            assert_eq!(count(&s, "SELECT COUNT(*) FROM frames WHERE in_file = 1").await, 0);
            // each frame read back as written, from the database (a, b and c hold no
            // file any row names; c none at all)
            let back: Vec<Vec<u8>> = s
                .frames(a.job)
                .await
                .unwrap()
                .iter()
                .map(|f| f.positions.iter().flatten().flat_map(|v| v.to_le_bytes()).collect())
                .collect();
            assert_eq!(back, (0..3).map(frame).collect::<Vec<_>>());
            assert_eq!(npy_files(&c_dir), 0);
            assert_eq!(
                (npy_files(&a_dir), npy_files(&b_dir)),
                (2, 1),
                "the files written before each change"
            );
            // the folder unchanged between the two: the rows name their files in c
            let b = s.claim(&who, None, 4.0, 100.0).await.unwrap().unwrap();
            let samples = rows(10);
            let written = s.write_frame_files(&samples).await.unwrap();
            s.complete_written(&b, &samples, &result, (&end, 5.0), written).await.unwrap();
            assert_eq!(
                count(&s, "SELECT COUNT(*) FROM frames WHERE in_file = 1 AND LENGTH(data) = 0").await,
                3
            );
            assert_eq!(s.frames(b.job).await.unwrap().len(), 3);
        });
    }
}

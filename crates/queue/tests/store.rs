//! The store's promises with an injected clock: identity-based submission, claims with
//! leases and fencing tokens, attempts counted at claim, graceful release, checkpoints
//! verified by checksum, a newer schema refused, and a property test of the job state
//! machine under random interleavings of workers and time.

mod pg;

use std::path::PathBuf;

use proptest::prelude::*;
use queue::{
    AttemptEnd, Backend, Claim, Claimant, JobResult, JobState, NewCampaign, NewCheckpoint, NewJob,
    QueueError, ResultStatus, SampleRow, Store,
};

fn jobs(n: usize, tag: &str) -> Vec<NewJob> {
    (0..n)
        .map(|i| NewJob {
            hash: format!("{tag}{i:04}aaaaaa"),
            spec: format!("{{\"job\": {i}}}"),
            params: vec![("e_g".into(), i as f64)],
            t_end: 10.0,
        })
        .collect()
}

fn end() -> AttemptEnd {
    AttemptEnd { provenance: "{}".into(), wall_s: 1.0, cpu_s: 1.0, steps: 10, rejected: 0, evals: 20 }
}

fn result() -> JobResult {
    JobResult {
        status: ResultStatus::Completed,
        kind: None,
        reason: None,
        t_reached: 10.0,
        summary: "{}".into(),
    }
}

/// A fresh store on one backend, with what a test needs to reach it behind its back.
struct Fixture {
    s: Store,
    /// The SQLite file's path, or the PostgreSQL database's URL.
    target: PathBuf,
    backend: Backend,
    _dir: tempfile::TempDir,
}

impl Fixture {
    /// A new SQLite file, or a new database on the PostgreSQL server `SETTLE_TEST_PG`
    /// names (None, saying so, where there is none and CI does not require one).
    async fn new(backend: Backend) -> Option<Fixture> {
        let dir = tempfile::tempdir().unwrap();
        let target = match backend {
            Backend::Sqlite => dir.path().join("q.db"),
            Backend::Postgres => PathBuf::from(pg::fresh_database().await?),
        };
        let s = Store::open(&target).await.unwrap().with_caller_clock();
        Some(Fixture { s, target, backend, _dir: dir })
    }

    /// A raw connection pool to the same database.
    async fn raw(&self) -> sqlx::AnyPool {
        sqlx::any::install_default_drivers();
        let url = match self.backend {
            Backend::Sqlite => format!("sqlite://{}", self.target.display()),
            Backend::Postgres => self.target.display().to_string(),
        };
        sqlx::AnyPool::connect(&url).await.unwrap()
    }
}

/// Each test of the store runs against both backends, unchanged: `both! { fn name(f) { .. } }`
/// makes `name::sqlite` and `name::postgres`.
macro_rules! both {
    ($(#[$m:meta])* fn $name:ident($f:ident) $body:block) => {
        $(#[$m])*
        mod $name {
            use super::*;
            async fn case($f: Fixture) $body
            #[test]
            fn sqlite() {
                rt().block_on(async { case(Fixture::new(Backend::Sqlite).await.unwrap()).await })
            }
            #[test]
            fn postgres() {
                rt().block_on(async {
                    if let Some(f) = Fixture::new(Backend::Postgres).await {
                        case(f).await
                    }
                })
            }
        }
    };
}

async fn submit(s: &Store, name: &str, js: &[NewJob], max_attempts: i64) -> queue::Submitted {
    let c = NewCampaign {
        name,
        file: "c.toml",
        definition: "text",
        checkpoint_interval_s: 60.0,
        snapshot_dt: 0.0,
        stop_when_decided: false,
        priority: 0,
        max_attempts,
        replace: false,
    };
    s.submit(&c, js, 0.0).await.unwrap()
}

async fn count(s: &Store, sql: &str) -> i64 {
    let (_, rows) = s.query(sql).await.unwrap();
    rows[0][0].as_i64().unwrap()
}

fn who(worker: &str, pid: u32) -> Claimant<'_> {
    Claimant { worker, host: "h", pid }
}

fn ck(t: f64, samples_total: i64, data: &[u8]) -> NewCheckpoint<'_> {
    NewCheckpoint { t, samples_total, data }
}

fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap()
}

both! {
    fn submitting_twice_is_a_no_op_and_new_points_add_only_themselves(f) {
        let s = &f.s;
        let a = submit(s, "c", &jobs(3, "a"), 3).await;
        assert_eq!((a.added, a.existing), (3, 0));
        let b = submit(s, "c", &jobs(3, "a"), 3).await;
        assert_eq!((b.added, b.existing), (0, 3));
        let mut more = jobs(3, "a");
        more.extend(jobs(2, "b"));
        let c = submit(s, "c", &more, 3).await;
        assert_eq!((c.added, c.existing), (2, 3));
        // removing points deletes nothing
        let d = submit(s, "c", &jobs(1, "a"), 3).await;
        assert_eq!((d.added, d.existing), (0, 1));
        assert_eq!(count(s, "SELECT COUNT(*) FROM jobs").await, 5);
        assert_eq!(count(s, "SELECT COUNT(*) FROM job_params WHERE e_g = 1").await, 2);
    }
}

both! {
    fn leases_expire_and_stale_workers_are_fenced(f) {
        let s = &f.s;
        submit(s, "c", &jobs(1, "a"), 3).await;
        let a = s.claim(&who("A", 1), None, 0.0, 10.0).await.unwrap().unwrap();
        assert_eq!(a.attempt_no, 1);
        assert!(s.claim(&who("B", 2), None, 5.0, 10.0).await.unwrap().is_none(), "live lease");
        s.heartbeat(&a, 8.0, 10.0, 3.0).await.unwrap(); // renewed to 18
        assert!(s.claim(&who("B", 2), None, 15.0, 10.0).await.unwrap().is_none(), "renewed lease");
        let b = s.claim(&who("B", 2), None, 18.5, 10.0).await.unwrap().unwrap();
        assert_eq!((b.job, b.attempt_no), (a.job, 2));
        // the stale worker can write nothing
        assert!(matches!(s.heartbeat(&a, 19.0, 10.0, 4.0).await, Err(QueueError::LeaseLost { .. })));
        let row = SampleRow {
            idx: 0,
            t: 0.0,
            values: vec![None; s.sample_columns().len()],
            extra: "{}".into(),
            frame: None,
        };
        assert!(matches!(
            s.checkpoint(&a, std::slice::from_ref(&row), &ck(1.0, 1, b"x"), 19.0).await,
            Err(QueueError::LeaseLost { .. })
        ));
        assert!(matches!(
            s.complete(&a, &[], &result(), &end(), 19.0).await,
            Err(QueueError::LeaseLost { .. })
        ));
        for lost in [
            s.release(&a, &end(), 19.0).await,
            s.fail(&a, "stale", &end(), 19.0).await,
            s.truncate_samples(&a, 0, None, 19.0).await,
        ] {
            assert!(matches!(lost, Err(QueueError::LeaseLost { .. })), "{lost:?}");
        }
        s.complete(&b, &[row], &result(), &end(), 20.0).await.unwrap();
        assert_eq!(count(s, "SELECT COUNT(*) FROM results").await, 1);
        assert_eq!(count(s, "SELECT COUNT(*) FROM samples").await, 1);
        assert_eq!(count(s, "SELECT COUNT(*) FROM attempts WHERE outcome = 'lost'").await, 1);
        assert_eq!(count(s, "SELECT COUNT(*) FROM attempts").await, 2, "attempts are kept");
    }
}

both! {
    fn attempts_are_counted_at_claim_and_exhausted_jobs_fail(f) {
        let s = &f.s;
        submit(s, "c", &jobs(1, "a"), 2).await;
        let mut t = 0.0;
        for _ in 0..2 {
            // a worker that dies right after claiming
            assert!(s.claim(&who("W", 1), None, t, 1.0).await.unwrap().is_some());
            t += 2.0;
        }
        assert!(s.claim(&who("W", 1), None, t, 1.0).await.unwrap().is_none());
        assert_eq!(count(s, "SELECT COUNT(*) FROM jobs WHERE state = 'failed'").await, 1);
        assert_eq!(s.retry("c", t).await.unwrap(), 1);
        assert!(s.claim(&who("W", 1), None, t, 1.0).await.unwrap().is_some());
    }
}

both! {
    fn a_crash_after_progress_costs_no_attempt_and_retry_gives_a_full_set(f) {
        let s = &f.s;
        submit(s, "c", &jobs(1, "a"), 2).await;
        let mut t = 0.0;
        // five workers in a row checkpoint and are then killed: none of it counts
        for k in 0..5 {
            let c = s.claim(&who("W", 1), None, t, 1.0).await.unwrap().expect("claimable");
            assert_eq!(c.attempt_no, 1, "kill {k} after progress cost an attempt");
            s.checkpoint(&c, &[], &ck(k as f64, 0, b"state"), t + 0.1).await.unwrap();
            t += 2.0;
        }
        let lost = s.attempts(1).await.unwrap();
        assert!(
            lost[..4].iter().all(|a| a.error.as_deref().unwrap_or("").contains("not counted")),
            "{lost:?}"
        );
        // workers that die without progress do count: the job fails after its 2 attempts
        for _ in 0..2 {
            assert!(s.claim(&who("W", 1), None, t, 1.0).await.unwrap().is_some());
            t += 2.0;
        }
        assert!(s.claim(&who("W", 1), None, t, 1.0).await.unwrap().is_none());
        assert_eq!(count(s, "SELECT COUNT(*) FROM jobs WHERE state = 'failed'").await, 1);
        // retry gives the job its 2 attempts again, not one
        assert_eq!(s.retry("c", t).await.unwrap(), 1);
        for _ in 0..2 {
            assert!(
                s.claim(&who("W", 1), None, t, 1.0).await.unwrap().is_some(),
                "retry gave fewer than 2 attempts"
            );
            t += 2.0;
        }
        assert!(s.claim(&who("W", 1), None, t, 1.0).await.unwrap().is_none());
    }
}

both! {
    /// `run.confirm`'s requeue: a first pass in doubt goes back to queued with its
    /// confirming spec, in one transaction: its samples, frames and checkpoints gone, its
    /// attempt ended as done (cost kept), the old holder fenced, the attempts allowed anew,
    /// and the next claim gets the new spec from t = 0.
    fn a_confirming_requeue_starts_the_job_again_with_its_new_spec(f) {
        let s = &f.s;
        submit(s, "c", &jobs(1, "a"), 2).await;
        let c = s.claim(&who("W", 1), None, 0.0, 10.0).await.unwrap().expect("claimable");
        assert_eq!(c.spec, "{\"job\": 0}");
        work_with_frames_partly(s, &c, &frames_of(1), 1.0).await;
        for table in ["samples", "frames"] {
            assert_eq!(count(s, &format!("SELECT COUNT(*) FROM {table}")).await, 2, "{table}");
        }
        assert_eq!(count(s, "SELECT COUNT(*) FROM checkpoints").await, 1);
        let spec = "{\"confirmed\": {\"tol\": 0.0001}, \"job\": 0}";
        s.requeue_confirming(&c, spec, &end(), 2.0).await.unwrap();
        for (sql, want) in [
            ("SELECT COUNT(*) FROM samples", 0),
            ("SELECT COUNT(*) FROM frames", 0),
            ("SELECT COUNT(*) FROM checkpoints", 0),
            ("SELECT COUNT(*) FROM results", 0),
            ("SELECT COUNT(*) FROM jobs WHERE state = 'queued' AND progress_t = 0 AND lease_owner IS NULL", 1),
            ("SELECT COUNT(*) FROM attempts WHERE outcome = 'done' AND evals = 20", 1),
            ("SELECT attempts FROM jobs", 1),
            ("SELECT max_attempts FROM jobs", 3),
        ] {
            assert_eq!(count(s, sql).await, want, "{sql}");
        }
        // the first pass's holder can write nothing more
        let late = s.checkpoint(&c, &[], &ck(3.0, 0, b"late"), 2.5).await;
        assert!(matches!(late, Err(QueueError::LeaseLost { .. })), "{late:?}");
        // two more attempts, as many as the job had, each a worker that dies at once
        let mut t = 3.0;
        for k in 0..2 {
            let again = s.claim(&who("W", 2), None, t, 1.0).await.unwrap().expect("attempts allowed anew");
            assert_eq!((again.spec.as_str(), again.attempt_no), (spec, 2 + k));
            t += 2.0;
        }
        assert!(s.claim(&who("W", 2), None, t, 1.0).await.unwrap().is_none());
        assert_eq!(count(s, "SELECT COUNT(*) FROM jobs WHERE state = 'failed'").await, 1);
    }
}

/// A job confirmed inside a shard (its spec replaced there, `run.confirm`) comes back
/// with the spec its results were computed from, and its attempts allowed.
#[test]
fn a_job_confirmed_in_a_shard_merges_with_its_confirming_spec() {
    rt().block_on(async {
        let f = Fixture::new(Backend::Sqlite).await.unwrap();
        let s = &f.s;
        submit(s, "c", &jobs(2, "a"), 2).await;
        let out = f._dir.path().join("shards");
        let files = s.export_shards("c", &out, 1).await.unwrap();
        let shard = Store::open(&files[0].0).await.unwrap().with_caller_clock();
        let c = shard.claim(&who("W", 1), None, 0.0, 10.0).await.unwrap().expect("claimable");
        work_with_frames_partly(&shard, &c, &frames_of(1), 1.0).await;
        let spec = "{\"confirmed\": {\"tol\": 0.0001}, \"job\": 0}";
        shard.requeue_confirming(&c, spec, &end(), 2.0).await.unwrap();
        let mut t = 3.0;
        while let Some(c) = shard.claim(&who("W", 1), None, t, 10.0).await.unwrap() {
            work_with_frames(&shard, &c, &frames_of(c.job as u64), t).await;
            t += 3.0;
        }
        shard.close().await;
        let merged = s.merge(&files[0].0, t).await.unwrap();
        assert_eq!(merged.merged, 2);
        let (_, rows) =
            s.query("SELECT spec, max_attempts, attempts, state FROM jobs ORDER BY id").await.unwrap();
        let row = |k: usize| rows[k].iter().map(|v| v.to_string()).collect::<Vec<_>>().join(" ");
        assert_eq!(row(0), format!("{} 3 2 \"done\"", serde_json::json!(spec)), "{rows:?}");
        assert_eq!(row(1), "\"{\\\"job\\\": 1}\" 2 1 \"done\"", "{rows:?}");
        assert_eq!(count(s, "SELECT COUNT(*) FROM results").await, 2);
    })
}

both! {
    fn a_graceful_release_does_not_use_an_attempt(f) {
        let s = &f.s;
        submit(s, "c", &jobs(1, "a"), 1).await;
        for k in 0..3 {
            let c =
                s.claim(&who("W", 1), None, k as f64, 10.0).await.unwrap().expect("claimable after release");
            s.release(&c, &end(), k as f64 + 0.5).await.unwrap();
        }
        assert_eq!(count(s, "SELECT attempts FROM jobs").await, 0);
        assert_eq!(count(s, "SELECT COUNT(*) FROM attempts WHERE outcome = 'released'").await, 3);
    }
}

both! {
    fn corrupted_checkpoints_are_detected_and_skipped(f) {
        let s = &f.s;
        submit(s, "c", &jobs(1, "a"), 3).await;
        let c = s.claim(&who("W", 1), None, 0.0, 10.0).await.unwrap().unwrap();
        s.checkpoint(&c, &[], &ck(1.0, 1, b"first"), 1.0).await.unwrap();
        s.checkpoint(&c, &[], &ck(2.0, 2, b"second"), 2.0).await.unwrap();
        // flip the newest checkpoint's bytes behind the store's back
        let raw = f.raw().await;
        sqlx::query("UPDATE checkpoints SET data = $1 WHERE t = 2.0")
            .bind(b"seconE".to_vec())
            .execute(&raw)
            .await
            .unwrap();
        raw.close().await;
        let (ck, corrupt) = s.latest_checkpoint(c.job).await.unwrap();
        assert_eq!(ck.unwrap().data, b"first");
        assert_eq!(corrupt.len(), 1);
        assert!(corrupt[0].to_string().contains("corrupted"));
    }
}

both! {
    fn a_database_from_a_newer_settle_is_refused(f) {
        f.s.close().await;
        let raw = f.raw().await;
        sqlx::query(
            "INSERT INTO _sqlx_migrations (version, description, installed_on, success, checksum, execution_time)
             VALUES (9999, 'from the future', CURRENT_TIMESTAMP, $1, $2, 0)",
        )
        .bind(true)
        .bind(vec![0u8])
        .execute(&raw)
        .await
        .unwrap();
        raw.close().await;
        let err = Store::open(&f.target).await.err().unwrap();
        assert!(matches!(err, QueueError::NewerSchema { found: 9999, .. }), "{err}");
        assert!(err.to_string().contains("newer settle"));
        let err = Store::open_read_only(&f.target).await.err().unwrap();
        assert!(matches!(err, QueueError::NewerSchema { found: 9999, .. }), "{err}");
    }
}

/// A database of the previous schema (version 3): cancelling left the attempt 'running'
/// forever. Opening it migrates: the CHECK constraint takes 'cancelled', the stale rows
/// are repaired, every foreign key still holds, and a new cancel ends its attempt.
#[test]
fn a_version_3_database_migrates_and_its_stale_running_attempts_end() {
    rt().block_on(async {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("q.db");
        let s = Store::open(&path).await.unwrap();
        submit(&s, "c", &jobs(3, "m"), 3).await;
        let a = s.claim(&who("A", 1), None, 1.0, 30.0).await.unwrap().unwrap();
        s.checkpoint(&a, &[], &ck(1.0, 0, b"state"), 2.0).await.unwrap();
        let b = s.claim(&who("B", 2), None, 1.0, 30.0).await.unwrap().unwrap();
        s.close().await;
        // back to version 3: migrations 4 and later undone (a later migration adds its
        // undo here), and what the old cancel left behind (job a cancelled, job b fenced
        // by a newer token with its attempt still 'running')
        // one connection: writable_schema is a setting of the connection
        use sqlx::Connection;
        let mut raw = sqlx::SqliteConnection::connect(&format!("sqlite://{}", path.display())).await.unwrap();
        // migration 15 (worst jobs): its two indexes; migration 14 (frame files): its table (its
        // column and index go with frames, below); migration 13 (live reads): its two indexes;
        // migration 12 (results by time): its index; migration 11 (outage grace): its column;
        // migration 10 (row checksums): its two columns; migration 9 (typed values): its tables,
        // indexes and columns, and the views it replaced (stand-ins: the migration drops them)
        let mut undo: Vec<String> = [
            "DROP INDEX results_unfinished",
            "DROP INDEX labels_undetermined",
            "DROP TABLE store_settings",
            "DROP INDEX labels_by_time",
            "DROP INDEX attempts_cpu",
            "DROP INDEX results_by_time",
            "ALTER TABLE attempts DROP COLUMN grace_at",
            "ALTER TABLE samples DROP COLUMN checksum",
            "ALTER TABLE results DROP COLUMN checksum",
            "DROP VIEW finished",
            "DROP VIEW series",
            "DROP TABLE result_values",
            "DROP TABLE label_values",
            "DROP TABLE store_upgrades",
            "DROP INDEX params_by_value",
            "DROP INDEX samples_by_time",
            "DROP INDEX memberships_by_seq",
        ]
        .map(String::from)
        .to_vec();
        for c in s.sample_columns() {
            undo.push(format!("ALTER TABLE samples DROP COLUMN {c}"));
        }
        undo.push("CREATE VIEW series AS SELECT 1 AS x".into());
        undo.push("CREATE VIEW finished AS SELECT 1 AS x".into());
        for sql in &undo {
            sqlx::query(sql).execute(&mut raw).await.unwrap();
        }
        for sql in [
            "PRAGMA writable_schema = ON",
            "UPDATE sqlite_schema SET sql = replace(sql, ', ''cancelled''))', '))') WHERE name = 'attempts'",
            "PRAGMA writable_schema = RESET",
            "ALTER TABLE jobs DROP COLUMN extended_from",
            "DROP TABLE frames",
            "ALTER TABLE campaigns DROP COLUMN snapshot_dt",
            "ALTER TABLE campaigns DROP COLUMN stop_when",
            "DROP INDEX jobs_claimable",
            "DROP INDEX memberships_by_job",
            "DELETE FROM _sqlx_migrations WHERE version >= 4",
        ] {
            sqlx::query(sql).execute(&mut raw).await.unwrap();
        }
        sqlx::query("UPDATE jobs SET state = 'cancelled', lease_token = lease_token + 1, updated_at = 5.0 WHERE id = ?1")
            .bind(a.job)
            .execute(&mut raw)
            .await
            .unwrap();
        sqlx::query("UPDATE jobs SET state = 'queued', lease_token = lease_token + 1 WHERE id = ?1")
            .bind(b.job)
            .execute(&mut raw)
            .await
            .unwrap();
        let refused = sqlx::query("UPDATE attempts SET outcome = 'cancelled' WHERE job_id = ?1")
            .bind(a.job)
            .execute(&mut raw)
            .await;
        assert!(refused.is_err(), "the version 3 schema must refuse 'cancelled'");
        raw.close().await.unwrap();

        let s = Store::open(&path).await.unwrap();
        let outcome = |job: i64| {
            let s = s.clone();
            async move { s.attempts(job).await.unwrap().iter().map(|r| r.outcome.as_str()).collect::<Vec<_>>() }
        };
        assert_eq!(outcome(a.job).await, ["cancelled"]);
        assert_eq!(s.attempts(a.job).await.unwrap()[0].ended_at, Some(5.0));
        assert_eq!(outcome(b.job).await, ["lost"]);
        assert_eq!(count(&s, "SELECT COUNT(*) FROM checkpoints").await, 1, "the checkpoint survived");
        assert_eq!(count(&s, "SELECT COUNT(*) FROM pragma_foreign_key_check()").await, 0);
        let (_, ok) = s.query("SELECT integrity_check FROM pragma_integrity_check()").await.unwrap();
        assert_eq!(ok, [[serde_json::json!("ok")]]);
        // and the new cancel of a running job ends its attempt
        let c = s.claim(&who("C", 3), None, 10.0, 30.0).await.unwrap().unwrap();
        assert_eq!(s.cancel(&c.job.to_string(), 11.0).await.unwrap(), 1);
        assert_eq!(outcome(c.job).await.last(), Some(&"cancelled"));
        assert!(s.cancelled_attempt(&c, &end()).await.unwrap());
    });
}

both! {
    fn read_only_queries_cannot_write(f) {
        let s = &f.s;
        submit(s, "c", &jobs(2, "a"), 3).await;
        let memberships = count(s, "SELECT COUNT(*) FROM memberships").await;
        let copy = f._dir.path().join("copy.db");
        let spilled = f._dir.path().join("spilled.txt");
        // Every write attempt, with every quoting form that hides a `;` or a quote from a
        // text filter. The engine parses the text: none may change anything.
        let mut attempts = vec![
            "DELETE FROM jobs".to_string(),
            "UPDATE jobs SET state = 'failed'".to_string(),
            "CREATE TABLE t(x int)".to_string(),
            "DROP TABLE memberships".to_string(),
            "INSERT INTO campaigns(name) VALUES ('x')".to_string(),
            format!("VACUUM INTO '{}'", copy.display()),
            format!("ATTACH '{}' AS other", copy.display()),
            format!("SELECT 1; VACUUM INTO '{}'", copy.display()),
            "WITH x AS (SELECT 1) DELETE FROM jobs".to_string(),
            "SELECT 'a'; DELETE FROM memberships".to_string(),
            "SELECT 'it''s'; DELETE FROM memberships".to_string(),
            "SELECT \"x;\" FROM (SELECT 1 AS \"x;\") q; DELETE FROM memberships".to_string(),
            "SELECT 1 -- a comment\n; DELETE FROM memberships".to_string(),
            "/* ; */ DELETE FROM memberships".to_string(),
            "SELECT 1 /* ' */; DELETE FROM memberships".to_string(),
            "SELECT 1 /* \" */; UPDATE jobs SET state = 'failed'".to_string(),
        ];
        if f.backend == Backend::Postgres {
            attempts.extend([
                // the issue's two: quoting forms a `'`-and-`"` filter does not know
                "SELECT E'\\''; COMMIT; CREATE TABLE t(x int); DELETE FROM memberships; --".to_string(),
                "SELECT $$'$$; COMMIT; UPDATE jobs SET state = 'failed'".to_string(),
                "SELECT $tag$ ' $$ ; $tag$; COMMIT; DELETE FROM memberships".to_string(),
                "SELECT U&'\\0027'; COMMIT; DELETE FROM memberships".to_string(),
                "SELECT E'\\\\'; COMMIT; DROP TABLE memberships".to_string(),
                "SELECT 1 /* nested /* ' */ ; */; COMMIT; DELETE FROM memberships".to_string(),
                // one statement that writes although it reads like a query
                "SELECT * INTO stolen FROM jobs".to_string(),
                "SELECT nextval('jobs_id_seq')".to_string(),
                "SELECT setval('jobs_id_seq', 1000)".to_string(),
                "WITH d AS (DELETE FROM memberships RETURNING 1) SELECT * FROM d".to_string(),
                "EXPLAIN ANALYZE DELETE FROM memberships".to_string(),
                "CREATE TABLE t AS SELECT 1 AS x".to_string(),
                "SELECT lo_from_bytea(0, 'x')".to_string(),
                // statements that would leave the read-only transaction or the session
                "COMMIT".to_string(),
                "SET TRANSACTION READ WRITE".to_string(),
                "SET default_transaction_read_only = off".to_string(),
                "SELECT set_config('transaction_read_only', 'off', false)".to_string(),
                "DO $$ BEGIN CREATE TABLE t(x int); END $$".to_string(),
                format!("COPY (SELECT 1) TO '{}'", spilled.display()),
                "COPY memberships FROM STDIN".to_string(),
            ]);
        } else {
            attempts.extend([
                "PRAGMA user_version = 9".to_string(),
                "PRAGMA journal_mode = DELETE".to_string(),
                "SELECT * FROM pragma_user_version(9)".to_string(),
                "PRAGMA wal_checkpoint(TRUNCATE)".to_string(),
                "PRAGMA optimize".to_string(),
                "CREATE TEMP TABLE q(x int)".to_string(),
                "SELECT load_extension('x')".to_string(),
                "REINDEX".to_string(),
                "ANALYZE".to_string(),
            ]);
        }
        let mut answers = Vec::new();
        for sql in &attempts {
            match s.query(sql).await {
                // PostgreSQL lets a read-only transaction create a large object (and
                // may accept the set_config); the rollback undoes it: checked below
                Ok(r) if sql.starts_with("SELECT set_config") || sql.starts_with("SELECT lo_from_bytea") => {
                    answers.push(format!("{sql}: accepted, rolled back: {r:?}"))
                }
                Ok(r) => panic!("{sql}: accepted ({r:?})"),
                Err(e) => {
                    let e = e.to_string();
                    assert!(e.starts_with("settle query: "), "{sql}: {e}");
                    answers.push(format!("{sql}: {e}"));
                }
            }
        }
        // a second statement is found by the engine's parser, whatever hid its `;`
        for (sql, answer) in attempts.iter().zip(&answers) {
            if ["; DELETE", "; COMMIT", "; UPDATE"].iter().any(|w| sql.contains(w)) {
                assert!(answer.contains("one statement at a time"), "{answer}");
            }
        }
        assert!(!copy.exists(), "a query wrote a file");
        assert!(!spilled.exists(), "a query wrote a file on the server");
        assert_eq!(count(s, "SELECT COUNT(*) FROM jobs WHERE state = 'queued'").await, 2, "{answers:#?}");
        assert_eq!(count(s, "SELECT COUNT(*) FROM memberships").await, memberships, "{answers:#?}");
        assert_eq!(count(s, "SELECT COUNT(*) FROM campaigns").await, 1, "{answers:#?}");
        let tables = if f.backend == Backend::Postgres {
            "SELECT COUNT(*) FROM information_schema.tables WHERE table_name IN ('t', 'stolen')"
        } else {
            "SELECT COUNT(*) FROM sqlite_master WHERE name IN ('t', 'stolen', 'q')"
        };
        assert_eq!(count(s, tables).await, 0, "{answers:#?}");
        if f.backend == Backend::Postgres {
            assert_eq!(count(s, "SELECT COUNT(*) FROM pg_largeobject_metadata").await, 0, "{answers:#?}");
        }
        // the store still writes as before: the next job id follows the last
        let next = s.submit(
            &NewCampaign { name: "d", file: "d.toml", definition: "t", checkpoint_interval_s: 60.0,
                snapshot_dt: 0.0, stop_when_decided: false, priority: 0, max_attempts: 3, replace: false },
            &jobs(1, "z"), 0.0).await.unwrap();
        assert_eq!(next.added, 1);
        assert_eq!(count(s, "SELECT MAX(id) FROM jobs").await, 3, "a sequence moved");
        // and quoted or commented `;` and quotes are text, not statements
        let mut reads = vec![
            ("SELECT 'a; VACUUM' AS t", "a; VACUUM"),
            ("SELECT 'it''s; x' AS t", "it's; x"),
            ("SELECT 1 AS t -- a comment; with a semicolon", "1"),
            ("/* ; DELETE FROM jobs; */ SELECT 2 AS t", "2"),
            ("SELECT \"x;\" AS t FROM (SELECT 3 AS \"x;\") q", "3"),
        ];
        if f.backend == Backend::Sqlite {
            // introspection pragmas read
            reads.extend([
                ("SELECT name AS t FROM pragma_table_info('jobs') WHERE cid = 0", "id"),
                ("SELECT integrity_check AS t FROM pragma_integrity_check()", "ok"),
            ]);
        }
        if f.backend == Backend::Postgres {
            reads.extend([
                ("SELECT $$;'$$ AS t", ";'"),
                ("SELECT $tag$ $$ ; $tag$ AS t", " $$ ; "),
                ("SELECT E'\\'; x' AS t", "'; x"),
                ("SELECT U&'\\0027;' AS t", "';"),
                ("SHOW transaction_read_only", "on"),
            ]);
        }
        for (sql, want) in reads {
            let (_, rows) = s.query(sql).await.unwrap_or_else(|e| panic!("{sql}: {e}"));
            let got = match &rows[0][0] {
                serde_json::Value::String(t) => t.clone(),
                v => v.to_string(),
            };
            assert_eq!(got, want, "{sql}");
        }
    }
}

both! {
    fn query_rows_stream_and_stop_at_the_limit(f) {
        let s = &f.s;
        submit(s, "c", &jobs(5, "a"), 3).await;
        let mut names = Vec::new();
        let mut seen = Vec::new();
        let end = s
            .query_each("SELECT id FROM jobs ORDER BY id", Some(3), |n| names = n.to_vec(), |r| seen.push(r))
            .await
            .unwrap();
        assert_eq!(names, ["id"]);
        assert_eq!(seen, [[serde_json::json!(1)], [serde_json::json!(2)], [serde_json::json!(3)]]);
        assert_eq!(end, queue::QueryEnd { rows: 3, truncated: true });
        let end = s.query_each("SELECT id FROM jobs", Some(5), |_| {}, |_| {}).await.unwrap();
        assert_eq!(end, queue::QueryEnd { rows: 5, truncated: false });
        // a large result is read row by row: a million rows without holding them
        let big = if f.backend == Backend::Postgres {
            "SELECT g AS n FROM generate_series(1, 1000000) g"
        } else {
            "WITH RECURSIVE g(n) AS (SELECT 1 UNION ALL SELECT n + 1 FROM g WHERE n < 1000000) SELECT n FROM g"
        };
        let mut last = 0;
        let end = s.query_each(big, None, |_| {}, |r| last = r[0].as_i64().unwrap()).await.unwrap();
        assert_eq!((end.rows, last), (1_000_000, 1_000_000));
        let end = s.query_each(big, Some(10), |_| {}, |_| {}).await.unwrap();
        assert_eq!(end, queue::QueryEnd { rows: 10, truncated: true });
        // and the store is usable at once after a query cut short
        assert_eq!(count(s, "SELECT COUNT(*) FROM jobs").await, 5);
    }
}

#[derive(Debug, Clone)]
enum Op {
    Claim(usize),
    Heartbeat(usize),
    Checkpoint(usize),
    Complete(usize),
    Release(usize),
    Advance(u8),
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        (0..3usize).prop_map(Op::Claim),
        (0..3usize).prop_map(Op::Heartbeat),
        (0..3usize).prop_map(Op::Checkpoint),
        (0..3usize).prop_map(Op::Complete),
        (0..3usize).prop_map(Op::Release),
        (1..12u8).prop_map(Op::Advance),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// Random interleavings of three workers and the clock: no job is ever done twice or
    /// lost, of two workers that both believe they hold a job at most one can write to it, and draining the queue
    /// afterwards finishes every job exactly once.
    #[test]
    fn the_job_state_machine_loses_nothing(ops in prop::collection::vec(op(), 1..60)) {
        state_machine(Backend::Sqlite, &ops);
    }

    /// The same on PostgreSQL.
    #[test]
    fn the_job_state_machine_loses_nothing_on_postgres(ops in prop::collection::vec(op(), 1..60)) {
        state_machine(Backend::Postgres, &ops);
    }
}

fn state_machine(backend: Backend, ops: &[Op]) {
    rt().block_on(async {
        let Some(f) = Fixture::new(backend).await else { return };
        let s = &f.s;
        submit(s, "c", &jobs(4, "a"), 100).await;
        let mut now = 0.0;
        let lease = 10.0;
        let mut held: Vec<Option<Claim>> = vec![None, None, None];
        let mut completed = std::collections::HashSet::new();
        for o in ops {
            match o {
                Op::Advance(dt) => now += *dt as f64,
                Op::Claim(w) => {
                    if held[*w].is_none() {
                        held[*w] = s.claim(&who(&format!("w{w}"), 1), None, now, lease).await.unwrap();
                    }
                }
                Op::Heartbeat(w) => {
                    if let Some(c) = &held[*w] {
                        if s.heartbeat(c, now, lease, 1.0).await.is_err() {
                            held[*w] = None;
                        }
                    }
                }
                Op::Checkpoint(w) => {
                    if let Some(c) = &held[*w] {
                        if s.checkpoint(c, &[], &ck(1.0, 0, b"ck"), now).await.is_err() {
                            held[*w] = None;
                        }
                    }
                }
                Op::Complete(w) => {
                    if let Some(c) = held[*w].take() {
                        if s.complete(&c, &[], &result(), &end(), now).await.is_ok() {
                            assert!(completed.insert(c.job), "job {} completed twice", c.job);
                        }
                    }
                }
                Op::Release(w) => {
                    if let Some(c) = held[*w].take() {
                        let _ = s.release(&c, &end(), now).await;
                    }
                }
            }
            // invariant: of the workers that believe they hold the same job, at most
            // one can still write to it (a fenced write succeeds for one holder only)
            for a in 0..3 {
                for b in a + 1..3 {
                    if let (Some(x), Some(y)) = (held[a].clone(), held[b].clone()) {
                        if x.job == y.job {
                            let wx = s.heartbeat(&x, now, lease, 1.0).await.is_ok();
                            let wy = s.heartbeat(&y, now, lease, 1.0).await.is_ok();
                            assert!(!(wx && wy), "two holders of job {} both wrote", x.job);
                            if !wx {
                                held[a] = None;
                            }
                            if !wy {
                                held[b] = None;
                            }
                        }
                    }
                }
            }
            assert_eq!(count(s, "SELECT COUNT(*) FROM results").await as usize, completed.len());
        }
        // drain: every job finishes exactly once
        now += 1000.0;
        while let Some(c) = s.claim(&who("drain", 1), None, now, lease).await.unwrap() {
            s.complete(&c, &[], &result(), &end(), now).await.unwrap();
            assert!(completed.insert(c.job));
        }
        assert_eq!(completed.len(), 4);
        assert_eq!(count(s, "SELECT COUNT(*) FROM jobs WHERE state = 'done'").await, 4);
        assert_eq!(count(s, "SELECT COUNT(*) FROM results").await, 4);
    });
}

/// On PostgreSQL the lease times come from the server's clock, whatever the worker's
/// clock says: a worker whose clock is an hour behind (or at the epoch) still gets a lease
/// that ends `lease_s` after the server's now, and cannot see a live lease as expired.
#[test]
fn postgres_lease_times_come_from_the_server_clock() {
    rt().block_on(async {
        let Some(f) = Fixture::new(Backend::Postgres).await else { return };
        let s = Store::open(&f.target).await.unwrap(); // the server's clock (the default)
        submit(&s, "c", &jobs(2, "a"), 3).await;
        let wall = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_secs_f64();
        let a = s.claim(&who("A", 1), None, 0.0, 30.0).await.unwrap().unwrap();
        let st = s.status(None).await.unwrap();
        let expires = st.running[0].lease_expires;
        assert!(
            (expires - (wall + 30.0)).abs() < 60.0,
            "lease ends at {expires}, the server's now is about {wall}"
        );
        // a worker whose clock is far ahead does not take the live lease
        assert!(s.claim(&who("B", 2), None, wall + 1e6, 30.0).await.unwrap().map(|c| c.job) != Some(a.job));
        let started = s.attempts(a.job).await.unwrap()[0].started_at;
        assert!((started - wall).abs() < 60.0, "attempt started at {started}");
        assert!((s.clock(0.0).await.unwrap() - wall).abs() < 60.0);
    });
}

both! {
    fn a_claim_for_one_campaign_takes_only_its_jobs(f) {
        let s = &f.s;
        submit(s, "a", &jobs(3, "a"), 3).await;
        submit(s, "b", &jobs(2, "b"), 3).await;
        let mut got = Vec::new();
        while let Some(c) = s.claim(&who("W", 1), Some("b"), 0.0, 10.0).await.unwrap() {
            got.push(c.job);
            s.complete(&c, &[], &result(), &end(), 0.5).await.unwrap();
        }
        assert_eq!(got, [4, 5], "claimed outside campaign b");
        assert!(s.claim(&who("W", 1), Some("no such"), 0.0, 10.0).await.unwrap().is_none());
        assert_eq!(s.claim(&who("W", 1), None, 1.0, 10.0).await.unwrap().unwrap().job, 1);
    }
}

both! {
    fn queries_answer_sums_averages_and_any_type(f) {
        let s = &f.s;
        submit(s, "c", &jobs(3, "a"), 3).await;
        let (names, rows) = s
            .query("SELECT SUM(max_attempts) AS total, AVG(max_attempts) AS mean, COUNT(*) AS n, MIN(hash) AS first FROM jobs")
            .await
            .unwrap();
        assert_eq!(names, ["total", "mean", "n", "first"]);
        assert_eq!(rows[0][0], serde_json::json!(9));
        assert_eq!(rows[0][1].as_f64(), Some(3.0));
        assert_eq!(rows[0][2], serde_json::json!(3));
        assert_eq!(rows[0][3], serde_json::json!("a0000aaaaaa"));
        let (names, rows) = s.query("SELECT id FROM jobs WHERE id < 0").await.unwrap();
        assert_eq!((names.len(), rows.len()), (1, 0), "an empty answer keeps its column names");
        if f.backend == Backend::Postgres {
            // types the Any driver cannot read, through the text protocol
            let (_, rows) = s.query("SELECT now() AS t, '{\"a\": 1}'::jsonb AS j, 1.5::numeric AS x").await.unwrap();
            assert!(rows[0][0].as_str().is_some_and(|t| t.starts_with("20")), "{rows:?}");
            assert_eq!(rows[0][2].as_f64(), Some(1.5));
        }
    }
}

both! {
    /// Issue 22, item 4: every sample and result is written with its checksum, a job's rows
    /// check clean, and one digit changed behind the store's back (d 0.137 -> 0.937) is
    /// named as damaged; a -0.0 (read back by SQLite as 0.0) and a NULL are not.
    fn samples_and_results_carry_checksums_that_find_a_changed_digit(f) {
        let s = &f.s;
        submit(s, "c", &jobs(1, "a"), 3).await;
        let a = s.claim(&who("A", 1), None, 0.0, 10.0).await.unwrap().unwrap();
        let cols = s.sample_columns().to_vec();
        let d = cols.iter().position(|c| c == "d").unwrap();
        let rows: Vec<SampleRow> = (0..4)
            .map(|i| {
                let mut values = vec![None; cols.len()];
                values[d] = Some(0.137 + i as f64);
                values[0] = Some(-0.0);
                values[1] = Some(f64::NAN);
                SampleRow { idx: i, t: i as f64 * 0.5, values, extra: "{}".into(), frame: None }
            })
            .collect();
        s.checkpoint(&a, &rows[..2], &ck(0.5, 2, b"state"), 1.0).await.unwrap();
        s.complete(&a, &rows[2..], &result(), &end(), 2.0).await.unwrap();
        let clean = s.check_rows(a.job).await.unwrap();
        // 4 samples, 1 result, 1 checkpoint
        assert_eq!(clean, queue::RowCheck { checked: 6, unchecked: 0, damaged: vec![] });
        let raw = f.raw().await;
        sqlx::query("UPDATE samples SET d = 0.937 WHERE idx = 0").execute(&raw).await.unwrap();
        sqlx::query("UPDATE results SET reason = 'edited'").execute(&raw).await.unwrap();
        // a row without a checksum (as stored before them) is unchecked, not damaged
        sqlx::query("UPDATE samples SET checksum = NULL WHERE idx = 3").execute(&raw).await.unwrap();
        raw.close().await;
        let found = s.check_rows(a.job).await.unwrap();
        assert_eq!(found.checked, 3, "{found:?}");
        assert_eq!(found.unchecked, 1, "{found:?}");
        assert_eq!(found.damaged, [format!("job {} sample 0", a.job), format!("job {} result", a.job)]);
    }
}

both! {
    /// A page as long as the campaign (the report asks for every line) of more jobs than
    /// SQLite binds in one statement (32,766): every line, in campaign order.
    fn a_page_of_every_job_of_a_large_campaign_is_read_in_chunks(f) {
        let n = 33_000;
        submit(&f.s, "big", &jobs(n, "big"), 1).await;
        let id = f.s.campaign_record("big").await.unwrap().unwrap().id;
        let page = f.s.job_page(id, queue::JobOrder::Seq, 0, i64::MAX).await.unwrap();
        assert_eq!(page.len(), n);
        assert!(page.windows(2).all(|w| w[0].seq < w[1].seq));
        assert_eq!(page[n - 1].params.get("e_g"), Some(&((n - 1) as f64)));
    }
}

both! {
    /// The worst jobs of a campaign (the dashboard's `?order=worst`, the report's job
    /// pages): failed jobs first, then numerical outcomes and jobs whose newest label is
    /// undetermined, each group by its attempts' CPU time, most first; a job undetermined
    /// only under an older classifier, a completed labelled job and another campaign's
    /// numerical outcome are not among them.
    fn the_worst_jobs_are_failed_then_numerical_or_undetermined_by_cpu_time(f) {
        let s = &f.s;
        submit(s, "w", &jobs(5, "w"), 1).await;
        submit(s, "x", &jobs(1, "x"), 1).await;
        let numerical = JobResult {
            status: ResultStatus::Numerical,
            kind: Some("blowup".into()),
            reason: Some("NaN at t = 3".into()),
            t_reached: 3.0,
            ..result()
        };
        let mut ids = Vec::new();
        for (k, cpu_s) in [3.0, 1.0, 5.0, 2.0, 9.0, 7.0].into_iter().enumerate() {
            let c = s.claim(&who("A", 1), None, k as f64, 100.0).await.unwrap().unwrap();
            let end = AttemptEnd { cpu_s, ..end() };
            match k {
                1 => s.fail(&c, "boom", &end, k as f64).await.unwrap(),
                2 | 5 => s.complete(&c, &[], &numerical, &end, k as f64).await.unwrap(),
                _ => s.complete(&c, &[], &result(), &end, k as f64).await.unwrap(),
            }
            ids.push(c.job);
        }
        let label = |job: i64, version: i64, label: &str| queue::NewLabel {
            job,
            version,
            label: label.into(),
            metrics: "{}".into(),
        };
        s.put_labels(
            &[
                label(ids[0], 4, "undetermined"),
                label(ids[0], 5, "sliding"),
                label(ids[3], 5, "undetermined"),
                label(ids[4], 5, "sliding"),
            ],
            10.0,
        )
        .await
        .unwrap();
        let w = s.campaign_record("w").await.unwrap().unwrap().id;
        let page = s.job_page(w, queue::JobOrder::Worst, 0, 10).await.unwrap();
        let got: Vec<(i64, JobState)> = page.iter().map(|j| (j.id, j.state)).collect();
        assert_eq!(got, [(ids[1], JobState::Failed), (ids[2], JobState::Done), (ids[3], JobState::Done)]);
        assert_eq!(page.iter().map(|j| j.cpu_s).collect::<Vec<_>>(), [1.0, 5.0, 2.0]);
        assert_eq!(page[2].label, Some(("undetermined".to_string(), 5)));
        // pages of it, as the dashboard asks
        let second = s.job_page(w, queue::JobOrder::Worst, 1, 1).await.unwrap();
        assert_eq!(second.iter().map(|j| j.id).collect::<Vec<_>>(), [ids[2]]);
    }
}

both! {
    /// Labels counted by the database: grouped by the parameters asked for (a parameter a
    /// job lacks is a null of its own group), each group's size, the sum and count of a
    /// typed value (a null or absent one left out), the count below a bound; the whole
    /// store's or one campaign's; a label's whole rows by what it says.
    fn labels_are_counted_in_groups_by_the_database(f) {
        let mk = |i: usize, e_g: f64, alpha: Option<f64>| NewJob {
            hash: format!("grp{i:04}aaaaaa"),
            spec: format!("{{\"job\": {i}}}"),
            params: std::iter::once(("e_g".to_string(), e_g))
                .chain(alpha.map(|a| ("alpha_deg".to_string(), a)))
                .collect(),
            t_end: 10.0,
        };
        let js = vec![mk(0, 1.0, Some(30.0)), mk(1, 1.0, Some(30.0)), mk(2, 1.0, Some(30.0)), mk(3, 8.0, None)];
        submit(&f.s, "grp", &js, 1).await;
        submit(&f.s, "other", &[mk(4, 1.0, Some(30.0))], 1).await;
        let ids: Vec<i64> = f.s.campaign_jobs("grp").await.unwrap().iter().map(|j| j.id).collect();
        let other = f.s.campaign_jobs("other").await.unwrap()[0].id;
        let label = |job: i64, label: &str, metrics: &str| queue::NewLabel {
            job,
            version: 5,
            label: label.into(),
            metrics: metrics.into(),
        };
        f.s.put_labels(
            &[
                label(ids[0], "sliding", r#"{"d_s": 0.25, "gap": 0.5}"#),
                label(ids[1], "sliding", r#"{"d_s": 0.5, "gap": 3.0}"#),
                label(ids[2], "undetermined", r#"{"d_s": null, "gap": 1.0, "reason": "still"}"#),
                label(ids[3], "escaping", r#"{"k": 2.0}"#),
                label(other, "sliding", r#"{"d_s": 4.0, "gap": 0.1}"#),
                // another classifier version: not counted
                queue::NewLabel { version: 4, ..label(ids[0], "depositing", r#"{"d_s": 9.0}"#) },
            ],
            0.0,
        )
        .await
        .unwrap();
        let id = f.s.campaign_record("grp").await.unwrap().unwrap().id;
        let asked: (&[&str], &[&str], &[(&str, f64)]) = (&["e_g", "alpha_deg"], &["d_s"], &[("gap", 2.0)]);
        let (mut groups, saying) = f.s.label_table((Some(id), 5), asked, "undetermined").await.unwrap();
        groups.sort_by(|a, b| a.label.cmp(&b.label));
        let g = |params: Vec<Option<f64>>, label: &str, count, sums, below| queue::LabelGroup {
            params,
            label: label.into(),
            count,
            sums,
            below,
        };
        assert_eq!(
            groups,
            vec![
                g(vec![Some(8.0), None], "escaping", 1, vec![(0.0, 0)], vec![0]),
                g(vec![Some(1.0), Some(30.0)], "sliding", 2, vec![(0.75, 2)], vec![1]),
                g(vec![Some(1.0), Some(30.0)], "undetermined", 1, vec![(0.0, 0)], vec![1]),
            ]
        );
        assert_eq!(saying.len(), 1);
        assert_eq!((saying[0].job, saying[0].params.get("alpha_deg")), (ids[2], Some(&30.0)));
        assert!(saying[0].metrics.contains("still"), "{}", saying[0].metrics);
        assert!(f.s.label_table((Some(id), 5), asked, "trapped").await.unwrap().1.is_empty());
        // the whole store: the other campaign's label joins the sliding group
        let (all, sliding_rows) = f.s.label_table((None, 5), asked, "sliding").await.unwrap();
        let sliding = all.iter().find(|g| g.label == "sliding").unwrap();
        assert_eq!((sliding.count, sliding.sums[0], sliding.below[0]), (3, (4.75, 3), 2));
        assert_eq!(sliding_rows.len(), 3);
    }
}

both! {
    /// Labels and cells read a page at a time, each page after the last job of the one
    /// before: the pages of every size join into the whole read (a campaign's labels as
    /// `labels` reads them, of this version only, parameters and all; the store's; the
    /// cells in job order), jobs without a label between labelled ones (and another
    /// campaign's jobs) left out, and nothing after the last.
    fn labels_and_cells_read_a_page_at_a_time_are_the_whole_read(f) {
        submit(&f.s, "pages", &jobs(12, "pages"), 1).await;
        submit(&f.s, "else", &jobs(2, "else"), 1).await;
        let ids: Vec<i64> = f.s.campaign_jobs("pages").await.unwrap().iter().map(|j| j.id).collect();
        let other: Vec<i64> = f.s.campaign_jobs("else").await.unwrap().iter().map(|j| j.id).collect();
        let label = |job: i64, version: i64| queue::NewLabel {
            job,
            version,
            label: if job % 2 == 0 { "sliding".into() } else { "trapped".into() },
            metrics: format!("{{\"d_s\": {job}}}"),
        };
        // every job but the 4th and 9th, and one of another version, and the other campaign's
        let mut put: Vec<queue::NewLabel> =
            ids.iter().enumerate().filter(|(k, _)| *k != 3 && *k != 8).map(|(_, &j)| label(j, 5)).collect();
        put.push(label(ids[3], 4));
        put.extend(other.iter().map(|&j| label(j, 5)));
        f.s.put_labels(&put, 0.0).await.unwrap();
        let id = f.s.campaign_record("pages").await.unwrap().unwrap().id;
        let whole = f.s.labels(Some("pages"), 5).await.unwrap();
        assert_eq!(whole.len(), 10);
        let store_whole = f.s.labels(None, 5).await.unwrap();
        assert_eq!(store_whole.len(), 12);
        let cells = f.s.cells(id, &["e_g"]).await.unwrap();
        for size in [1, 3, 10, 50] {
            for (campaign, expected) in [(Some(id), &whole), (None, &store_whole)] {
                let (mut read, mut after, mut pages) = (Vec::new(), i64::MIN, 0);
                loop {
                    let page = f.s.labels_after((campaign, 5), after, size).await.unwrap();
                    assert!(page.len() <= size as usize);
                    let Some(last) = page.last() else { break };
                    after = last.job;
                    read.extend(page);
                    pages += 1;
                }
                let key = |l: &queue::LabelRow| (l.job, l.label.clone(), l.metrics.clone(), l.params.clone());
                assert_eq!(read.iter().map(key).collect::<Vec<_>>(), expected.iter().map(key).collect::<Vec<_>>());
                assert_eq!(pages, expected.len().div_ceil(size as usize), "pages of {size}");
            }
            let (mut read, mut after) = (Vec::new(), i64::MIN);
            loop {
                let page = f.s.cells_after(id, &["e_g"], after, size).await.unwrap();
                let Some(last) = page.last() else { break };
                after = last.job;
                read.extend(page.into_iter().map(|c| (c.job, c.values)));
            }
            let mut all: Vec<(i64, Vec<Option<f64>>)> = cells.iter().map(|c| (c.job, c.values.clone())).collect();
            all.sort_by_key(|c| c.0);
            assert_eq!(read, all, "cells in pages of {size}");
            assert_eq!(read.len(), 12);
        }
        assert!(f.s.labels_after((Some(id), 5), ids[11], 5).await.unwrap().is_empty());
        assert!(f.s.labels_after((Some(id), 3), i64::MIN, 5).await.unwrap().is_empty());
    }
}

both! {
    /// A live reader's labels: all of a campaign's (every version, in job and version
    /// order), or those stored since a time, with the count of labelled jobs beside them.
    fn a_campaign_s_labels_are_read_whole_or_since_a_time_with_their_count(f) {
        submit(&f.s, "live", &jobs(3, "live"), 1).await;
        submit(&f.s, "else", &jobs(1, "else"), 1).await;
        let ids: Vec<i64> = f.s.campaign_jobs("live").await.unwrap().iter().map(|j| j.id).collect();
        let other = f.s.campaign_jobs("else").await.unwrap()[0].id;
        let label = |job: i64, version: i64, label: &str| queue::NewLabel {
            job,
            version,
            label: label.into(),
            metrics: "{}".into(),
        };
        f.s.put_labels(&[label(ids[0], 5, "sliding"), label(ids[0], 4, "depositing"), label(other, 5, "trapped")], 100.0)
            .await
            .unwrap();
        f.s.put_labels(&[label(ids[2], 5, "escaping")], 200.0).await.unwrap();
        let id = f.s.campaign_record("live").await.unwrap().unwrap().id;
        let (all, labelled) = f.s.labels_of(id, None).await.unwrap();
        let seen: Vec<(i64, i64, &str, f64)> =
            all.iter().map(|s| (s.job, s.version, s.label.as_str(), s.stored_at)).collect();
        assert_eq!(
            seen,
            [(ids[0], 4, "depositing", 100.0), (ids[0], 5, "sliding", 100.0), (ids[2], 5, "escaping", 200.0)]
        );
        assert_eq!(labelled, 2);
        let (since, labelled) = f.s.labels_of(id, Some(150.0)).await.unwrap();
        assert_eq!((since.len(), since[0].job, labelled), (1, ids[2], 2));
        let (none, labelled) = f.s.labels_of(id, Some(250.0)).await.unwrap();
        assert!(none.is_empty() && labelled == 2);
    }
}

/// Three frames of three nodes, each a different bit pattern (a -0.0, a subnormal): the
/// first shared by every job (content addressing makes it one file).
fn frames_of(job: u64) -> Vec<Vec<u8>> {
    (0..3u64)
        .map(|k| {
            let base = if k == 0 { 0.0 } else { (job * 10 + k) as f64 };
            let v = [base + 0.1, -0.0, f64::MIN_POSITIVE / 4.0, 1.0 / 3.0, base, 2.5e-300, 7.0, -base, 1e300];
            v.iter().flat_map(|x| x.to_le_bytes()).collect()
        })
        .collect()
}

/// Sample rows 0, 1, ... of a job, each carrying its frame.
fn rows_with(s: &Store, frames: &[Vec<u8>]) -> Vec<SampleRow> {
    frames
        .iter()
        .enumerate()
        .map(|(i, f)| SampleRow {
            idx: i as i64,
            t: i as f64,
            values: vec![None; s.sample_columns().len()],
            extra: "{}".into(),
            frame: Some(f.clone()),
        })
        .collect()
}

/// A checkpoint of job `job`'s claim with the first two of its samples, carrying `frames`.
async fn work_with_frames_partly(s: &Store, c: &Claim, frames: &[Vec<u8>], t: f64) {
    s.checkpoint(c, &rows_with(s, &frames[..2]), &ck(1.0, 2, b"state"), t).await.unwrap();
}

/// Works job `job`'s claim through a checkpoint and its completion, its samples carrying
/// `frames`.
async fn work_with_frames(s: &Store, c: &Claim, frames: &[Vec<u8>], t: f64) {
    let rows = rows_with(s, frames);
    s.checkpoint(c, &rows[..2], &ck(1.0, 2, b"state"), t).await.unwrap();
    s.complete(c, &rows[2..], &result(), &end(), t + 1.0).await.unwrap();
}

both! {
    /// Frames in files beside the store (queue::frames): a store that names a folder
    /// writes each frame to the NumPy file of its checksum and keeps an empty row; reads
    /// give the bits written, whether the numbers are in the database or a file; moved
    /// to files and back nothing changes; a changed or missing file is named by reads
    /// and by the check and left where it is by a move; files no row names are removed
    /// only once old enough.
    fn frames_in_files_come_back_bit_for_bit_and_move_both_ways(f) {
        let s = &f.s;
        submit(s, "c", &jobs(2, "a"), 3).await;
        let a = s.claim(&who("A", 1), None, 0.0, 100.0).await.unwrap().unwrap();
        work_with_frames(s, &a, &frames_of(1), 1.0).await;
        let in_db = s.frames(a.job).await.unwrap();
        assert_eq!(in_db.len(), 3);
        assert_eq!(in_db[1].positions[0][1].to_bits(), (-0.0f64).to_bits());
        let dir = f._dir.path().join("frames");
        assert!(s.set_frames_dir(Some(std::path::Path::new("relative/frames"))).await.is_err(), "a relative folder");
        s.set_frames_dir(Some(&dir)).await.unwrap();
        assert_eq!(s.frames_dir().await.unwrap().as_deref(), Some(dir.as_path()));
        let b = s.claim(&who("B", 2), None, 3.0, 100.0).await.unwrap().unwrap();
        work_with_frames(s, &b, &frames_of(2), 4.0).await;
        assert_eq!(count(s, "SELECT COUNT(*) FROM frames WHERE in_file = 1 AND LENGTH(data) = 0").await, 3);
        let file = |data: &[u8]| queue::frame_path(&dir, &queue::checksum(data));
        for fr in frames_of(2) {
            let bytes = std::fs::read(file(&fr)).unwrap();
            assert_eq!(&bytes[..6], b"\x93NUMPY");
            assert_eq!(&bytes[bytes.len() - fr.len()..], &fr[..], "the numbers as written, after the header");
        }
        let b_frames = s.frames(b.job).await.unwrap();
        for (x, y) in b_frames.iter().zip(frames_of(2)) {
            let bits: Vec<u8> = x.positions.iter().flatten().flat_map(|v| v.to_le_bytes()).collect();
            assert_eq!(bits, y);
        }
        // job a's frames moved out: its first frame is b's first, one file
        let m = s.move_frames_to_files(&dir).await.unwrap();
        assert_eq!((m.moved, m.left, m.damaged.len()), (3, 0, 0));
        assert_eq!(s.frames(a.job).await.unwrap(), in_db);
        let home = s.frames_home().await.unwrap();
        assert_eq!((home.in_database, home.in_files), ((0, 0), (6, 5)));
        assert_eq!(s.check_rows(a.job).await.unwrap().damaged, Vec::<String>::new());
        // a changed file: named by the read and by the check, and left in its file by a move
        let changed = file(&frames_of(1)[1]);
        let good = std::fs::read(&changed).unwrap();
        let mut bad = good.clone();
        *bad.last_mut().unwrap() ^= 1;
        std::fs::write(&changed, &bad).unwrap();
        let err = s.frames(a.job).await.unwrap_err();
        assert!(matches!(err, QueueError::CorruptFrame { idx: 1, .. }), "{err}");
        assert!(err.to_string().contains(&changed.display().to_string()) && err.to_string().contains("checksum mismatch"), "{err}");
        let found = s.check_rows(a.job).await.unwrap().damaged;
        assert_eq!(found.len(), 1, "{found:?}");
        assert!(found[0].starts_with(&format!("job {} frame 1 (its file", a.job)), "{found:?}");
        let m = s.move_frames_to_database(&dir).await.unwrap();
        assert_eq!((m.moved, m.damaged.len()), (5, 1), "{m:?}");
        // a move into a folder the store does not name is refused at its first page
        let other = f._dir.path().join("elsewhere");
        let err = s.move_frames_to_files(&other).await.unwrap_err().to_string();
        assert!(err.contains("no longer names this frames folder"), "{err}");
        // mended, every frame back in the database as it was
        std::fs::write(&changed, &good).unwrap();
        let m = s.move_frames_to_database(&dir).await.unwrap();
        assert_eq!((m.moved, m.left, m.damaged.len()), (1, 0, 0));
        assert_eq!(count(s, "SELECT COUNT(*) FROM frames WHERE in_file = 0 AND LENGTH(data) = 72").await, 6);
        assert_eq!(s.frames(a.job).await.unwrap(), in_db);
        assert_eq!(s.frames(b.job).await.unwrap(), b_frames);
        // the five files no row names now: kept while young, removed once old enough
        let gc = s.collect_frame_files(&dir, queue::GC_AGE_S).await.unwrap();
        assert_eq!((gc.removed.0, gc.kept), (0, 5));
        let gc = s.collect_frame_files(&dir, 0.0).await.unwrap();
        assert_eq!((gc.removed.0, gc.kept), (5, 0));
        // in files again: a collection removes none of the files rows name, whatever their
        // age, and another folder is refused while these frames are in this one
        s.move_frames_to_files(&dir).await.unwrap();
        let gc = s.collect_frame_files(&dir, 0.0).await.unwrap();
        assert_eq!((gc.removed.0, gc.kept), (0, 5));
        assert_eq!(s.frames(a.job).await.unwrap(), in_db);
        let err = s.set_frames_dir(Some(&other)).await.unwrap_err().to_string();
        assert!(err.contains("keeps 6 frames in files in"), "{err}");
        assert_eq!(s.frames_dir().await.unwrap().as_deref(), Some(dir.as_path()));
        // a missing file: named
        std::fs::remove_file(file(&frames_of(2)[2])).unwrap();
        let err = s.frames(b.job).await.unwrap_err().to_string();
        assert!(err.contains(&file(&frames_of(2)[2]).display().to_string()), "{err}");
        // the folder cannot be forgotten while frames are in it; a store whose folder was
        // forgotten behind its back cannot read what is in files, and says so
        let err = s.set_frames_dir(None).await.unwrap_err().to_string();
        assert!(err.contains("keeps 6 frames in files in"), "{err}");
        let raw = f.raw().await;
        sqlx::query("DELETE FROM store_settings").execute(&raw).await.unwrap();
        raw.close().await;
        let err = s.frames(a.job).await.unwrap_err().to_string();
        assert!(err.contains("names no frames folder"), "{err}");
    }
}

//! Campaigns through the binary: submit, work, status, query, explain; workers killed with
//! SIGKILL at random moments and resumed give bit-identical results; four worker processes
//! share one database.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use super::{settle, stderr, write};

/// Four jobs of one to two seconds each on a coarse mesh.
const TINY: &str = r#"
name = "tiny"
[base.sheet]
n = 9
[base.wall]
d0 = 1.5
[axes]
e_g = [1.0, 40.0]
alpha_deg = [0.0, 60.0]
[run]
t_end = 60.0
sample_dt = 0.5
integrator = "rkc"
tol = 1e-6
"#;

/// The same grid, heavier: about 8 s on two cores, so that a worker can be killed often.
const KILLED: &str = r#"
name = "killed"
# every kill costs the running job an attempt (counted at claim)
max_attempts = 100
[base.sheet]
n = 13
[base.wall]
d0 = 1.5
[axes]
e_g = [1.0, 40.0]
alpha_deg = [0.0, 60.0]
[run]
t_end = 100.0
sample_dt = 0.5
integrator = "rkc"
tol = 1e-7
"#;

fn db_arg(dir: &Path, name: &str) -> String {
    dir.join(name).to_string_lossy().into_owned()
}

fn query(db: &str, sql: &str) -> String {
    let o = settle(&["query", sql, "--db", db, "--format", "csv"], None);
    assert!(o.status.success(), "{}", stderr(&o));
    String::from_utf8(o.stdout).unwrap()
}

/// Everything physical the database holds, in a canonical order.
fn physics(db: &str) -> String {
    let samples = query(db, "SELECT j.hash, s.idx, s.t, s.data FROM samples s JOIN jobs j ON j.id = s.job_id ORDER BY j.hash, s.idx");
    let results = query(
        db,
        "SELECT j.hash, r.status, r.t_reached, json_extract(r.summary, '$.final'), json_extract(r.summary, '$.steps')
         FROM results r JOIN jobs j ON j.id = r.job_id ORDER BY j.hash",
    );
    format!("{samples}\n{results}")
}

#[test]
fn a_campaign_runs_and_answers_queries() {
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "tiny.toml", TINY);
    let db = db_arg(dir.path(), "s.db");
    let o = settle(&["run", &file, "--db", &db], None);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("4 new"), "{}", stderr(&o));
    let status = String::from_utf8(o.stdout).unwrap();
    assert!(status.contains("done 4"), "{status}");
    // submitting again is a no-op
    let o = settle(&["run", &file, "--db", &db], None);
    assert!(stderr(&o).contains("0 new, 4 already"), "{}", stderr(&o));
    let csv = query(&db, "SELECT e_g, alpha_deg, status FROM finished ORDER BY e_g, alpha_deg");
    assert_eq!(csv, "e_g,alpha_deg,status\n1.0,0.0,completed\n1.0,60.0,completed\n40.0,0.0,completed\n40.0,60.0,completed\n");
    let n = query(&db, "SELECT COUNT(*) FROM series WHERE d IS NOT NULL");
    assert_eq!(n, "COUNT(*)\n484\n", "121 samples per job");
    let o = settle(&["explain", "1", "--db", &db], None);
    let text = String::from_utf8(o.stdout).unwrap();
    assert!(text.contains("will not run again") && text.contains("\"model_version\""), "{text}");
    // a write through `query` is refused
    let o = settle(&["query", "DELETE FROM jobs", "--db", &db], None);
    assert!(!o.status.success());
}

fn spawn_worker(db: &str) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_settle"))
        .args(["work", "--db", db, "--workers", "1", "--lease", "0.6", "--checkpoint-interval", "0.15"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

#[test]
fn workers_killed_at_random_moments_lose_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "killed.toml", KILLED);
    // the uninterrupted run
    let clean = db_arg(dir.path(), "clean.db");
    let o = settle(&["run", &file, "--db", &clean, "--workers", "1"], None);
    assert!(o.status.success(), "{}", stderr(&o));
    // the same campaign, killed with SIGKILL again and again
    let db = db_arg(dir.path(), "killed.db");
    assert!(settle(&["run", &file, "--db", &db, "--submit-only"], None).status.success());
    let mut kills = 0;
    let mut seed = 0x9e37_79b9_7f4a_7c15u64;
    let deadline = Instant::now() + Duration::from_secs(240);
    loop {
        let mut child = spawn_worker(&db);
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        let wait = Duration::from_millis(200 + seed % 600);
        let start = Instant::now();
        let mut finished = false;
        while start.elapsed() < wait {
            if let Some(status) = child.try_wait().unwrap() {
                assert!(status.success(), "worker failed");
                finished = true;
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        if finished {
            break;
        }
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
        kills += 1;
        assert!(Instant::now() < deadline, "did not finish after {kills} kills");
    }
    assert!(kills >= 10, "only {kills} kills before the campaign finished");
    let status = query(&db, "SELECT state, COUNT(*) FROM jobs GROUP BY state");
    assert_eq!(status, "state,COUNT(*)\ndone,4\n", "after {kills} kills");
    let per_job = query(&db, "SELECT COUNT(*) FROM results GROUP BY job_id HAVING COUNT(*) <> 1");
    assert_eq!(per_job, "COUNT(*)\n", "exactly one accepted result per job");
    let resumed = query(&db, "SELECT COUNT(*) FROM attempts WHERE resumed_from_t > 0");
    assert_ne!(resumed, "COUNT(*)\n0\n", "no attempt resumed from a checkpoint");
    assert!(physics(&db) == physics(&clean), "killed and resumed run differs from the uninterrupted one");
}

#[test]
fn four_worker_processes_share_one_database() {
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "tiny.toml", TINY);
    let db = db_arg(dir.path(), "s.db");
    assert!(settle(&["run", &file, "--db", &db, "--submit-only"], None).status.success());
    let children: Vec<_> = (0..4)
        .map(|_| {
            Command::new(env!("CARGO_BIN_EXE_settle"))
                .args(["work", "--db", &db, "--workers", "1", "--checkpoint-interval", "0.1"])
                .stdout(Stdio::null())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    for c in children {
        let o = c.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        assert!(o.status.success(), "{err}");
        assert!(!err.contains("locked"), "{err}");
    }
    assert_eq!(query(&db, "SELECT state, COUNT(*) FROM jobs GROUP BY state"), "state,COUNT(*)\ndone,4\n");
    // no job was ever held by two workers: one attempt each, none lost
    assert_eq!(query(&db, "SELECT COUNT(*) FROM attempts"), "COUNT(*)\n4\n");
    assert_eq!(
        query(&db, "SELECT COUNT(DISTINCT worker) > 1 FROM attempts"),
        "COUNT(DISTINCT worker) > 1\n1\n"
    );
}

#[test]
fn malformed_campaign_files_name_file_line_and_key() {
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "bad.toml", "name = \"x\"\n[axes]\nalpha = [1.0]\n");
    let o = settle(&["run", &file, "--db", &db_arg(dir.path(), "s.db")], None);
    assert_eq!(o.status.code(), Some(1));
    let err = stderr(&o);
    assert!(
        err.contains("bad.toml")
            && err.contains("line 3")
            && err.contains("alpha")
            && err.contains("did you mean"),
        "{err}"
    );
}

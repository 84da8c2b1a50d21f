//! Faults of a PostgreSQL store, on a server of the test's own (scripts/pg-up.sh in a
//! temporary folder), so that it can be stopped and started: a server that goes away
//! mid-campaign and comes back (the workers wait and the campaign completes, bit-identical
//! to an uninterrupted run, no attempt lost or doubled); one that stays away longer than
//! the workers' budget (they exit non-zero naming the server, and a later worker finishes
//! the campaign); a wrong password, a database that does not exist, a port nobody listens
//! on: clear errors naming the server, never its password.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use super::campaign::{physics, KILLED};
use super::{db_arg, query, required, settle, stderr, write};

fn script(name: &str, dir: &Path) -> String {
    let s = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts").join(name);
    let o = Command::new("bash").arg(&s).arg(dir).output().unwrap();
    assert!(o.status.success(), "{name}: {}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout).unwrap().trim().to_string()
}

/// Stops the test's server when dropped (also when the test fails).
struct Server<'a>(&'a Path);

impl Drop for Server<'_> {
    fn drop(&mut self) {
        let _ = Command::new("bash")
            .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/pg-down.sh"))
            .arg(self.0)
            .status();
    }
}

/// A `settle work` process with `workers` workers checkpointing every 0.1 s, and `flags`.
fn worker(db: &str, retry_s: &str, workers: &str, flags: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_settle"))
        .args(["work", "--db", db, "--workers", workers, "--checkpoint-interval", "0.1"])
        .args(flags)
        .env("SETTLE_PG_RETRY_S", retry_s)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn wait_for_checkpoint(db: &str) {
    let start = Instant::now();
    while query(db, "SELECT COUNT(*) AS n FROM checkpoints") == "n\n0\n" {
        assert!(start.elapsed() < Duration::from_secs(60), "no checkpoint");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn wait_exit(child: Child, limit: Duration) -> (bool, String) {
    let start = Instant::now();
    let mut child = child;
    while child.try_wait().unwrap().is_none() {
        assert!(start.elapsed() < limit, "the worker did not end within {limit:?}");
        std::thread::sleep(Duration::from_millis(50));
    }
    let o = child.wait_with_output().unwrap();
    (o.status.success(), String::from_utf8_lossy(&o.stderr).into_owned())
}

#[test]
fn a_postgres_server_that_goes_away_loses_nothing_and_bad_urls_are_named() {
    let found = Command::new("bash")
        .args(["-c", "ls /usr/lib/postgresql/*/bin/initdb || command -v initdb"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !required(found, "PostgreSQL's server (initdb, pg_ctl)") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let admin = script("pg-up.sh", dir.path());
    let _server = Server(dir.path());
    let work = tempfile::tempdir().unwrap();
    let file = write(work.path(), "killed.toml", KILLED);
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    let fresh = |name: &str| rt.block_on(queue::create_database(&admin, name)).unwrap();
    let port = admin.rsplit(':').next().unwrap().split('/').next().unwrap().to_string();
    let shown = format!("postgres://settle:***@127.0.0.1:{port}");

    // the uninterrupted run, on SQLite
    let clean = db_arg(work.path(), "clean.db");
    let fig = work.path().join("fig").to_string_lossy().into_owned();
    let o = settle(&["run", &file, "--db", &clean, "--figures", &fig], None);
    assert!(o.status.success(), "{}", stderr(&o));

    // 1. the server stops mid-campaign for 3 s and comes back: the workers wait
    let db = fresh("away");
    assert!(settle(&["run", &file, "--db", &db, "--submit-only"], None).status.success());
    let mut w = worker(&db, "120", "2", &[]);
    wait_for_checkpoint(&db);
    script("pg-down.sh", dir.path());
    std::thread::sleep(Duration::from_secs(3));
    assert!(w.try_wait().unwrap().is_none(), "the worker ended while the server was away");
    script("pg-up.sh", dir.path());
    let (ok, err) = wait_exit(w, Duration::from_secs(180));
    assert!(ok, "{err}");
    assert_eq!(query(&db, "SELECT state, COUNT(*) AS n FROM jobs GROUP BY state"), "state,n\ndone,4\n");
    // one attempt per job, none lost or doubled, one result each
    assert_eq!(
        query(&db, "SELECT outcome, COUNT(*) AS n FROM attempts GROUP BY outcome"),
        "outcome,n\ndone,4\n",
        "{err}"
    );
    assert!(physics(&db) == physics(&clean), "the run that waited for its server differs");

    // 1b. away for longer than the lease (issue 22, item 7): with a lease of 2 s and the
    // server gone for 8 s every lease has expired when it returns, and idle workers (six
    // workers, four jobs) reach it as soon as the holders; the first claim after the
    // outage extends each expired lease once instead of taking the job, so the holders,
    // which computed on, renew: nothing is lost, no attempt charged, whoever came back first
    let db = fresh("outage");
    assert!(settle(&["run", &file, "--db", &db, "--submit-only"], None).status.success());
    let w1 = worker(&db, "120", "6", &["--lease", "2"]);
    wait_for_checkpoint(&db);
    script("pg-down.sh", dir.path());
    std::thread::sleep(Duration::from_secs(8));
    script("pg-up.sh", dir.path());
    let (ok, err) = wait_exit(w1, Duration::from_secs(180));
    assert!(ok, "{err}");
    assert_eq!(query(&db, "SELECT state, COUNT(*) AS n FROM jobs GROUP BY state"), "state,n\ndone,4\n");
    assert_eq!(
        query(&db, "SELECT outcome, COUNT(*) AS n FROM attempts GROUP BY outcome"),
        "outcome,n\ndone,4\n",
        "an attempt was lost to the outage: {err}"
    );
    // the grace was given (the running attempts' leases had expired) and is on record
    let graced = query(&db, "SELECT COUNT(*) AS n FROM attempts WHERE grace_at IS NOT NULL");
    assert_ne!(graced, "n\n0\n", "no lease had expired: the outage was too short to test anything");
    assert!(physics(&db) == physics(&clean), "the run that outlived its leases differs");

    // 2. away for longer than the budget: the worker exits non-zero naming the server;
    // a later worker on this host takes the jobs back and finishes the campaign
    let db = fresh("gone");
    assert!(settle(&["run", &file, "--db", &db, "--submit-only"], None).status.success());
    w = worker(&db, "2", "2", &[]);
    wait_for_checkpoint(&db);
    script("pg-down.sh", dir.path());
    let start = Instant::now();
    let (ok, err) = wait_exit(w, Duration::from_secs(90));
    assert!(!ok, "the worker succeeded without its server");
    assert!(err.contains("could not be reached") && err.contains(&shown), "{err}");
    assert!(!err.contains("settle-test"), "the password was printed: {err}");
    eprintln!("the worker gave up after {:.1} s: {}", start.elapsed().as_secs_f64(), err.trim());
    script("pg-up.sh", dir.path());
    let o = settle(&["work", "--db", &db, "--workers", "2"], None);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(query(&db, "SELECT state, COUNT(*) AS n FROM jobs GROUP BY state"), "state,n\ndone,4\n");
    // the attempts the server's absence cut short are lost, none counted against the jobs
    // (they had made progress), and none doubled: one result per job
    let bad = query(&db, "SELECT COUNT(*) AS n FROM attempts WHERE outcome NOT IN ('done', 'lost')");
    assert_eq!(bad, "n\n0\n");
    assert_eq!(query(&db, "SELECT COUNT(*) AS n FROM results"), "n\n4\n");
    assert!(physics(&db) == physics(&clean), "the run resumed after the server came back differs");

    // 3. a wrong password, a database that does not exist, a port nobody listens on
    let wrong = admin.replace("settle-test", "not-the-password");
    let o = settle(&["status", "--db", &wrong], None);
    let err = stderr(&o);
    assert!(
        !o.status.success() && err.contains("password authentication failed") && err.contains(&shown),
        "{err}"
    );
    assert!(!err.contains("not-the-password"), "the password was printed: {err}");
    let missing = admin.replace("/postgres", "/no_such_database");
    let o = settle(&["status", "--db", &missing], None);
    assert!(!o.status.success() && stderr(&o).contains("does not exist"), "{}", stderr(&o));
    let nobody = "postgres://settle@127.0.0.1:1/postgres".to_string();
    let start = Instant::now();
    let o = Command::new(env!("CARGO_BIN_EXE_settle"))
        .args(["status", "--db", &nobody])
        .env("SETTLE_PG_CONNECT_S", "1")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("127.0.0.1:1"), "{err}");
    assert!(start.elapsed() < Duration::from_secs(10), "a refused connection took {:?}", start.elapsed());
}

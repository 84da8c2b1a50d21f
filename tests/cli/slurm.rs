//! `settle slurm`: the sbatch script of array workers on shards, run as SLURM would run a
//! task (its environment variables, the batch shell signalled with USR1 before the
//! walltime), with a stand-in `sbatch` on PATH that records its arguments; and
//! `settle work --deadline`.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use super::{settle, stderr, write};

const LONG: &str = r#"
name = "arr"
max_attempts = 100
[base.sheet]
n = 13
[base.wall]
d0 = 1.5
[axes]
e_g = [1.0, 40.0]
[run]
t_end = 100.0
sample_dt = 0.5
integrator = "rkc"
tol = 1e-7
"#;

fn query(db: &str, sql: &str) -> String {
    let o = settle(&["query", "--db", db, "--format", "csv", sql], None);
    assert!(o.status.success(), "{}", stderr(&o));
    String::from_utf8_lossy(&o.stdout).lines().nth(1).unwrap_or("").to_string()
}

#[test]
fn array_tasks_work_their_shards_leave_on_usr1_and_resubmit_themselves() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_string_lossy().into_owned();
    let file = write(dir.path(), "arr.toml", LONG);
    let db = p("arr.db");
    assert!(settle(&["run", &file, "--db", &db, "--submit-only"], None).status.success());
    // without shards: refused, saying why and what to do
    let e = settle(&["slurm", &file, "--db", &db, "--time", "00:10:00"], None);
    assert!(!e.status.success() && stderr(&e).contains("settle export-shards"), "{}", stderr(&e));
    let shards = p("shards");
    assert!(settle(&["export-shards", "arr", "--db", &db, "--into", &shards, "--shards", "2"], None)
        .status
        .success());
    let e = settle(&["slurm", &file, "--shards", &shards, "--time", "soon"], None);
    assert!(!e.status.success() && stderr(&e).contains("--time soon"), "{}", stderr(&e));
    let out = p("slurm");
    let o = settle(
        &[
            "slurm",
            &file,
            "--shards",
            &shards,
            "--time",
            "1-02:00:00",
            "--cpus-per-task",
            "1",
            "--partition",
            "short",
            "--resubmit",
            "--out",
            &out,
        ],
        None,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let script = format!("{out}/arr.sbatch");
    let text = std::fs::read_to_string(&script).unwrap();
    for line in [
        "#SBATCH --array=0-1",
        "#SBATCH --time=1-02:00:00",
        "#SBATCH --cpus-per-task=1",
        "#SBATCH --signal=B:USR1@120",
        "#SBATCH --partition=short",
        "export SETTLE_DEADLINE=$(( $(date +%s) + 93600 ))",
    ] {
        assert!(text.contains(line), "{line} missing from\n{text}");
    }
    assert!(String::from_utf8_lossy(&o.stdout).contains(&format!("submit with: sbatch {script}")));
    // a stand-in sbatch that records how it was called
    let bin = p("bin");
    std::fs::create_dir(&bin).unwrap();
    let calls = p("sbatch-calls");
    write(dir.path(), "bin/sbatch", &format!("#!/bin/sh\necho \"$@\" >> {calls}\n"));
    Command::new("chmod").args(["+x", &format!("{bin}/sbatch")]).status().unwrap();
    let path = format!("{bin}:{}", std::env::var("PATH").unwrap());
    let task = |k: &str| {
        Command::new("bash")
            .arg(&script)
            .env("PATH", &path)
            .env("SLURM_JOB_ID", "77")
            .env("SLURM_ARRAY_JOB_ID", "76")
            .env("SLURM_ARRAY_TASK_ID", k)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    // task 0: SLURM's warning (USR1 to the batch shell) once its worker runs a job
    let shard0 = format!("{shards}/arr-shard-00.db");
    let child = task("0");
    let deadline = Instant::now() + Duration::from_secs(120);
    while query(&shard0, "SELECT COUNT(*) FROM attempts") == "0" {
        assert!(Instant::now() < deadline, "the task's worker never claimed a job");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(200));
    assert!(Command::new("kill").args(["-USR1", &child.id().to_string()]).status().unwrap().success());
    let o = child.wait_with_output().unwrap();
    let log = format!("{}{}", String::from_utf8_lossy(&o.stdout), stderr(&o));
    assert_eq!(o.status.code(), Some(0), "{log}");
    assert!(log.contains("released"), "{log}");
    // given back without using an attempt, checkpointed, the task's SLURM id recorded
    assert_eq!(query(&shard0, "SELECT outcome FROM attempts"), "released");
    assert_eq!(query(&shard0, "SELECT SUM(attempts) FROM jobs"), "0");
    assert_eq!(query(&shard0, "SELECT COUNT(*) FROM checkpoints"), "1");
    assert!(query(&shard0, "SELECT worker FROM attempts").ends_with("(slurm 76_0)"));
    assert!(query(&shard0, "SELECT json_extract(provenance, '$.batch_job') FROM attempts") == "slurm 76_0");
    // work was left, so the task submitted itself again, after itself
    let recorded = std::fs::read_to_string(&calls).unwrap();
    assert_eq!(recorded.trim(), format!("--array=0 --dependency=afterany:77 {script}"));
    // task 1 runs to the end: nothing left, no resubmission
    let o = task("1").wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let shard1 = format!("{shards}/arr-shard-01.db");
    assert_eq!(query(&shard1, "SELECT COUNT(*) FROM jobs WHERE state = 'done'"), "1");
    assert_eq!(std::fs::read_to_string(&calls).unwrap(), recorded);
    // the resubmitted task 0 resumes from its checkpoint; both shards merge back
    assert_eq!(task("0").wait_with_output().unwrap().status.code(), Some(0));
    assert_eq!(query(&shard0, "SELECT COUNT(*) FROM attempts WHERE resumed_from_t > 0"), "1");
    let o = settle(&["merge", &db, &shard0, &shard1], None);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(query(&db, "SELECT COUNT(*) FROM jobs WHERE state = 'done'"), "2");
}

#[test]
fn a_worker_leaves_by_its_deadline() {
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "arr.toml", LONG);
    let db = dir.path().join("d.db").to_string_lossy().into_owned();
    assert!(settle(&["run", &file, "--db", &db, "--submit-only"], None).status.success());
    let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_secs_f64();
    // closer than one checkpoint interval: claims nothing
    let soon = format!("{}", now + 5.0);
    let o = settle(&["work", "--db", &db, "--checkpoint-interval", "10", "--deadline", &soon], None);
    assert!(o.status.success() && stderr(&o).contains("claiming nothing"), "{}", stderr(&o));
    assert_eq!(query(&db, "SELECT COUNT(*) FROM attempts"), "0");
    // 11.5 s away with checkpoints every 10 s: it works for 1.5 s, then leaves
    let later = format!("{}", now + 11.5);
    let t0 = Instant::now();
    let o = Command::new(env!("CARGO_BIN_EXE_settle"))
        .args(["work", "--db", &db, "--workers", "1", "--checkpoint-interval", "10"])
        .env("SETTLE_DEADLINE", &later)
        .output()
        .unwrap();
    let waited = t0.elapsed().as_secs_f64();
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(stderr(&o).contains("to the deadline"), "{}", stderr(&o));
    assert!(waited < 8.0, "left after {waited} s");
    assert_eq!(query(&db, "SELECT COUNT(*) FROM attempts WHERE outcome = 'released'"), "1");
    assert_eq!(query(&db, "SELECT SUM(attempts) FROM jobs"), "0");
}

//! `settle slurm`: the sbatch script of array workers on shards, run as SLURM would run a
//! task (its environment variables, the batch shell signalled with USR1 before the
//! walltime), with a stand-in `sbatch` on PATH that records its arguments; and
//! `settle work --deadline`.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use super::value as query;
use super::{db_arg, settle, stderr, write};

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

/// A stand-in `sbatch` in DIR/bin that appends its arguments to DIR/sbatch-calls: the PATH
/// that finds it first, and the calls file.
fn stand_in_sbatch(dir: &std::path::Path) -> (String, String) {
    let bin = dir.join("bin");
    std::fs::create_dir(&bin).unwrap();
    let calls = dir.join("sbatch-calls").to_string_lossy().into_owned();
    write(dir, "bin/sbatch", &format!("#!/bin/sh\necho \"$@\" >> {calls}\n"));
    Command::new("chmod").arg("+x").arg(bin.join("sbatch")).status().unwrap();
    (format!("{}:{}", bin.display(), std::env::var("PATH").unwrap()), calls)
}

/// Runs `script` as SLURM runs array task k of array job 76 (job 77), with `env` added.
fn slurm_task(script: &str, path: &str, k: &str, env: &[(&str, &str)]) -> std::process::Child {
    Command::new("bash")
        .arg(script)
        .env("PATH", path)
        .envs(env.iter().copied())
        .env("SLURM_JOB_ID", "77")
        .env("SLURM_ARRAY_JOB_ID", "76")
        .env("SLURM_ARRAY_TASK_ID", k)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Sends SLURM's warning (USR1 to the batch shell) once the task's worker has claimed a
/// job in `db`; the task must then exit 0, having released its job.
fn warned_once_working(child: std::process::Child, db: &str) {
    let deadline = Instant::now() + Duration::from_secs(120);
    while query(db, "SELECT COUNT(*) FROM attempts") == "0" {
        assert!(Instant::now() < deadline, "the task's worker never claimed a job");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(200));
    assert!(Command::new("kill").args(["-USR1", &child.id().to_string()]).status().unwrap().success());
    let o = child.wait_with_output().unwrap();
    let log = format!("{}{}", String::from_utf8_lossy(&o.stdout), stderr(&o));
    assert_eq!(o.status.code(), Some(0), "{log}");
    assert!(log.contains("released"), "{log}");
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
    // a site's MaxArraySize (a stand-in scontrol saying 1) refuses 2 tasks before
    // anything is written; --throttle caps the tasks running at once
    let fake = dir.path().join("fake");
    std::fs::create_dir(&fake).unwrap();
    write(&fake, "scontrol", "#!/bin/sh\necho 'MaxArraySize            = 1'\n");
    Command::new("chmod").arg("+x").arg(fake.join("scontrol")).status().unwrap();
    let fake_path = format!("{}:{}", fake.display(), std::env::var("PATH").unwrap());
    let capped = |path: &str, extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_settle"))
            .args(["slurm", &file, "--shards", &shards, "--time", "00:10:00", "--out", &p("capped")])
            .args(extra)
            .env("PATH", path)
            .output()
            .unwrap()
    };
    let e = capped(&fake_path, &[]);
    assert!(!e.status.success() && stderr(&e).contains("MaxArraySize is 1"), "{}", stderr(&e));
    assert!(!dir.path().join("capped/arr.sbatch").exists());
    let o = capped(&std::env::var("PATH").unwrap(), &["--throttle", "1"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(dir.path().join("capped/arr.sbatch")).unwrap();
    assert!(text.contains("#SBATCH --array=0-1%1"), "{text}");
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
        "#SBATCH --no-requeue",
        "#SBATCH --open-mode=append",
        "export SETTLE_DEADLINE=$(( $(date +%s) + 93600 ))",
    ] {
        assert!(text.contains(line), "{line} missing from\n{text}");
    }
    assert!(String::from_utf8_lossy(&o.stdout).contains(&format!("submit with: sbatch {script}")));
    // a stand-in sbatch that records how it was called
    let (path, calls) = stand_in_sbatch(dir.path());
    let task = |k: &str| slurm_task(&script, &path, k, &[]);
    // task 0: SLURM's warning (USR1 to the batch shell) once its worker runs a job
    let shard0 = format!("{shards}/arr-shard-00.db");
    warned_once_working(task("0"), &shard0);
    // given back without using an attempt, checkpointed, the task's SLURM id recorded
    assert_eq!(query(&shard0, "SELECT outcome FROM attempts"), "released");
    assert_eq!(query(&shard0, "SELECT SUM(attempts) FROM jobs"), "0");
    assert_eq!(query(&shard0, "SELECT COUNT(*) FROM checkpoints"), "1");
    assert!(query(&shard0, "SELECT worker FROM attempts").ends_with("(slurm 76_0)"));
    assert!(query(&shard0, "SELECT json_extract(provenance, '$.batch_job') FROM attempts") == "slurm 76_0");
    // and how it ended: released at the batch system's warning before the walltime
    assert_eq!(
        query(&shard0, "SELECT json_extract(provenance, '$.stopped_by') FROM attempts"),
        "SIGUSR1 (the batch system's warning before the walltime)"
    );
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

/// The same with a PostgreSQL store: every task works the one queue on the server; the
/// campaign is submitted by `settle slurm`; the password never enters the script (the
/// tasks take it from PGPASSWORD, as sbatch passes the submitter's environment).
#[test]
fn array_tasks_share_a_postgres_store_leave_on_usr1_and_resubmit() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_string_lossy().into_owned();
    let file = write(dir.path(), "arr.toml", LONG);
    let Some(db) = super::store_arg("postgres", dir.path(), "arr") else { return };
    let e = settle(&["slurm", &file, "--db", &db, "--time", "00:10:00"], None);
    assert!(!e.status.success() && stderr(&e).contains("--array K"), "{}", stderr(&e));
    // bad arguments are refused before the campaign is submitted (the call below adds 2)
    for (args, why) in [
        (["--array", "2", "--time", "soon"], "not a SLURM time"),
        (["--array", "0", "--time", "00:10:00"], "--array must be at least 1"),
    ] {
        let e = settle(&[&["slurm", file.as_str(), "--db", db.as_str()][..], &args[..]].concat(), None);
        assert!(!e.status.success() && stderr(&e).contains(why), "{}", stderr(&e));
    }
    let out = p("slurm");
    let o = settle(
        &["slurm", &file, "--db", &db, "--array", "2", "--time", "00:10:00", "--resubmit", "--out", &out],
        None,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("2 new"), "the campaign was not submitted: {}", stderr(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("export PGPASSWORD"), "{stdout}");
    let script = format!("{out}/arr.sbatch");
    let text = std::fs::read_to_string(&script).unwrap();
    assert!(!text.contains("settle-test"), "the password is in the script:\n{text}");
    assert!(text.contains("#SBATCH --array=0-1") && text.contains("--campaign 'arr'"), "{text}");
    assert!(text.contains("DB='postgres://settle@127.0.0.1:"), "{text}");
    // the campaign's own checkpoint interval: no --checkpoint-interval given, none passed
    assert!(!text.contains("--checkpoint-interval"), "{text}");
    let (path, calls) = stand_in_sbatch(dir.path());
    let task = |k: &str| slurm_task(&script, &path, k, &[("PGPASSWORD", "settle-test")]);
    // task 0 gets SLURM's warning once its worker runs a job
    warned_once_working(task("0"), &db);
    assert_eq!(query(&db, "SELECT SUM(attempts) FROM jobs"), "0", "a release used an attempt");
    let recorded = std::fs::read_to_string(&calls).unwrap();
    assert_eq!(recorded.trim(), format!("--array=0 --dependency=afterany:77 {script}"));
    // task 1 works the shared queue to the end, the released job resumed from its checkpoint
    let o = task("1").wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(query(&db, "SELECT COUNT(*) FROM jobs WHERE state = 'done'"), "2");
    assert_eq!(query(&db, "SELECT COUNT(*) FROM attempts WHERE resumed_from_t > 0"), "1");
    assert_eq!(query(&db, "SELECT COUNT(*) FROM attempts WHERE worker LIKE '%(slurm 76_1)'"), "2");
    assert_eq!(std::fs::read_to_string(&calls).unwrap(), recorded, "task 1 resubmitted with nothing left");
}

#[test]
fn a_worker_leaves_by_its_deadline() {
    let dir = tempfile::tempdir().unwrap();
    // one job that never ends within the test: whatever runs at the deadline is it
    let file = write(dir.path(), "endless.toml", ENDLESS);
    let db = db_arg(dir.path(), "d.db");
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

/// A one-node SLURM cluster (munged, slurmctld, slurmd) started by scripts/slurm-up.sh in
/// a temporary folder and stopped when dropped, also when the test fails.
struct Cluster {
    state: std::path::PathBuf,
    conf: String,
}

impl Cluster {
    /// Starts it, or says why not: without SLURM installed a developer's machine skips
    /// (saying so); CI, where `.ci/run` installs it, must have it.
    fn start(state: std::path::PathBuf) -> Option<Cluster> {
        if !super::required(
            std::path::Path::new("/usr/sbin/slurmctld").exists(),
            "SLURM (slurm-wlm and munge)",
        ) {
            return None;
        }
        let script = concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/slurm-up.sh");
        let o = Command::new("bash").arg(script).arg(&state).output().unwrap();
        assert!(o.status.success(), "the cluster did not start: {}", stderr(&o));
        let out = String::from_utf8_lossy(&o.stdout).into_owned();
        let conf = out
            .lines()
            .find_map(|l| l.strip_prefix("export SLURM_CONF="))
            .unwrap_or_else(|| panic!("no SLURM_CONF in {out}"))
            .trim_matches('\'')
            .to_string();
        Some(Cluster { state, conf })
    }

    fn cmd(&self, program: &str) -> Command {
        let mut c = Command::new(program);
        c.env("SLURM_CONF", &self.conf);
        c
    }

    /// Waits (bounded) until none of `jobs` is queued or running.
    fn wait_gone(&self, jobs: &[&str], seconds: u64) {
        let deadline = Instant::now() + Duration::from_secs(seconds);
        loop {
            let o = self.cmd("squeue").args(["-h", "-o", "%A %T"]).output().unwrap();
            let listed = String::from_utf8_lossy(&o.stdout).into_owned();
            if !jobs.iter().any(|j| listed.lines().any(|l| l.starts_with(&format!("{j} ")))) {
                return;
            }
            assert!(
                Instant::now() < deadline,
                "SLURM jobs {jobs:?} still there after {seconds} s:\n{listed}"
            );
            std::thread::sleep(Duration::from_millis(500));
        }
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let script = concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/slurm-down.sh");
        let _ = Command::new("bash").arg(script).arg(&self.state).status();
    }
}

const SHORT: &str = r#"
name = "real"
[base.sheet]
n = 5
[base.wall]
d0 = 1.5
[axes]
e_g = [1.0, 8.0]
[run]
t_end = 10.0
sample_dt = 1.0
integrator = "rkc"
tol = 1e-4
"#;

const ENDLESS: &str = r#"
name = "endless"
max_attempts = 100
[base.sheet]
n = 13
[base.wall]
d0 = 1.5
[run]
t_end = 100000.0
sample_dt = 1.0
integrator = "rkc"
tol = 1e-7
"#;

#[test]
fn on_a_real_slurm_cluster_the_array_runs_and_leaves_before_the_walltime() {
    if super::skip_slow("a real one-node SLURM cluster") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let Some(cluster) = Cluster::start(dir.path().join("cluster")) else { return };
    let p = |name: &str| dir.path().join(name).to_string_lossy().into_owned();
    let submit = |file: &str, db: &str, shards: &str, n: &str, extra: &[&str]| {
        assert!(settle(&["run", file, "--db", db, "--submit-only"], None).status.success());
        assert!(settle(
            &["export-shards", &file_name(file), "--db", db, "--into", shards, "--shards", n],
            None
        )
        .status
        .success());
        let mut args = vec!["slurm", file, "--shards", shards, "--out", shards, "--submit"];
        args.extend_from_slice(extra);
        let o = Command::new(env!("CARGO_BIN_EXE_settle"))
            .args(&args)
            .env("SLURM_CONF", &cluster.conf)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        let out = String::from_utf8_lossy(&o.stdout).into_owned();
        out.lines().find_map(|l| l.strip_prefix("submitted: job ")).expect("a job id").trim().to_string()
    };
    // two short jobs, one array task each, to the end
    let file = write(dir.path(), "real.toml", SHORT);
    let (db, shards) = (p("real.db"), p("real-shards"));
    let job = submit(&file, &db, &shards, "2", &["--time", "00:05:00"]);
    cluster.wait_gone(&[&job], 120);
    for k in 0..2 {
        let shard = format!("{shards}/real-shard-{k:02}.db");
        assert_eq!(query(&shard, "SELECT COUNT(*) FROM jobs WHERE state = 'done'"), "1", "task {k}");
        assert!(query(&shard, "SELECT worker FROM attempts").ends_with(&format!("(slurm {job}_{k})")));
        assert!(std::path::Path::new(&format!("{shards}/real-{job}_{k}.log")).exists());
    }
    let o = settle(
        &["merge", &db, &format!("{shards}/real-shard-00.db"), &format!("{shards}/real-shard-01.db")],
        None,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(query(&db, "SELECT COUNT(*) FROM jobs WHERE state = 'done'"), "2");
    // the same two jobs on a PostgreSQL store, two tasks sharing its queue; the password
    // reaches them only through PGPASSWORD, which `--submit` sets from the URL
    if let Some(pg) = super::store_arg("postgres", dir.path(), "real") {
        let out = p("real-pg");
        let o = Command::new(env!("CARGO_BIN_EXE_settle"))
            .args([
                "slurm", &file, "--db", &pg, "--array", "2", "--time", "00:05:00", "--out", &out, "--submit",
            ])
            .env("SLURM_CONF", &cluster.conf)
            .env_remove("PGPASSWORD")
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
        let job = stdout
            .lines()
            .find_map(|l| l.strip_prefix("submitted: job "))
            .expect("a job id")
            .trim()
            .to_string();
        cluster.wait_gone(&[&job], 120);
        assert_eq!(query(&pg, "SELECT COUNT(*) FROM jobs WHERE state = 'done'"), "2");
        assert_eq!(
            query(&pg, &format!("SELECT COUNT(*) FROM attempts WHERE worker LIKE '%(slurm {job}_%'")),
            "2"
        );
        let script = std::fs::read_to_string(format!("{out}/real.sbatch")).unwrap();
        assert!(!script.contains("settle-test"), "the password is in the script");
    }
    // a job longer than its one-minute walltime: SLURM's USR1 comes (M = 30 s before the
    // end; the worker's own deadline would stop it 10 s before), the worker checkpoints and
    // releases, the task resubmits itself
    let file = write(dir.path(), "endless.toml", ENDLESS);
    let (db, shards) = (p("endless.db"), p("endless-shards"));
    let job = submit(&file, &db, &shards, "1", &["--time", "1", "--checkpoint-interval", "10", "--resubmit"]);
    let shard = format!("{shards}/endless-shard-00.db");
    let deadline = Instant::now() + Duration::from_secs(150);
    while query(&shard, "SELECT COUNT(*) FROM attempts WHERE outcome = 'released'") == "0" {
        assert!(Instant::now() < deadline, "no release before the walltime");
        std::thread::sleep(Duration::from_millis(500));
    }
    cluster.wait_gone(&[&job], 60);
    let log = std::fs::read_to_string(format!("{shards}/endless-{job}_0.log")).unwrap();
    // SLURM's signal, not the worker's own deadline (10 s before the end), made it leave
    assert!(
        log.contains("stopping: finishing the current step") && !log.contains("to the deadline"),
        "{log}"
    );
    assert!(log.contains("released") && log.contains("submitting task 0 again"), "{log}");
    assert_eq!(query(&shard, "SELECT SUM(attempts) FROM jobs"), "0");
    assert!(query(&shard, "SELECT COUNT(*) FROM checkpoints") != "0");
    // the resubmitted task is queued or running: cancel it
    let o = cluster.cmd("squeue").args(["-h", "-o", "%A"]).output().unwrap();
    let next = String::from_utf8_lossy(&o.stdout).trim().to_string();
    assert!(!next.is_empty() && next != job, "no resubmitted job: {next:?}");
    cluster.cmd("scancel").arg(&next).status().unwrap();
}

fn file_name(campaign_file: &str) -> String {
    let text = std::fs::read_to_string(campaign_file).unwrap();
    text.lines()
        .find_map(|l| l.strip_prefix("name = \""))
        .map(|n| n.trim_end_matches('"').to_string())
        .unwrap()
}

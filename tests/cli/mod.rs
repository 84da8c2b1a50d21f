//! The binary's commands, driven through `std::process::Command`.

mod campaign;
mod classify;
mod export;
mod extend;
mod frames;
mod map;
mod paged;
mod postgres;
mod probe;
mod refine;
mod report;
mod secrets;
mod sensitivity;
mod serve;
mod shards;
mod simulate;
mod slurm;
mod typed;

use std::path::Path;
use std::process::{Command, Output, Stdio};

/// `settle query SQL --db DB --format csv`: the whole CSV, header first.
pub fn query(db: &str, sql: &str) -> String {
    let o = settle(&["query", sql, "--db", db, "--format", "csv"], None);
    assert!(o.status.success(), "{sql}: {}", stderr(&o));
    String::from_utf8(o.stdout).unwrap()
}

/// The first row of `query` (a count, a sum, one value), without the header.
pub fn value(db: &str, sql: &str) -> String {
    query(db, sql).lines().nth(1).unwrap_or_default().to_string()
}

pub fn settle(args: &[&str], stdin: Option<&str>) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_settle"));
    cmd.args(args).stdin(Stdio::piped()).stdout(Stdio::piped()).stderr(Stdio::piped());
    let mut child = cmd.spawn().expect("run settle");
    if let Some(text) = stdin {
        use std::io::Write;
        child.stdin.take().unwrap().write_all(text.as_bytes()).unwrap();
    } else {
        drop(child.stdin.take());
    }
    child.wait_with_output().unwrap()
}

/// The slow process-level tests (SIGKILL loops, several worker processes) run by default
/// and in CI; `SETTLE_SKIP_SLOW=1` skips them on a developer's machine, saying so.
pub fn skip_slow(name: &str) -> bool {
    let skip = std::env::var_os("SETTLE_SKIP_SLOW").is_some_and(|v| !v.is_empty() && v != "0");
    if skip {
        eprintln!("SKIPPED (SETTLE_SKIP_SLOW is set): {name}");
    }
    skip
}

/// Unmounts a mount point when dropped (also when the test fails).
pub struct Unmount(pub std::path::PathBuf);

impl Drop for Unmount {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

/// After a mount that failed: only a non-root user may skip (it returns true, saying so);
/// as root (CI, the development machines) it is a failure, so the test cannot pass without
/// running.
pub fn skip_unmountable(what: &str) -> bool {
    let uid =
        Command::new("id").arg("-u").output().map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string());
    assert_ne!(uid.as_deref().unwrap_or("0"), "0", "root could not {what}");
    eprintln!("SKIPPED: not root, cannot {what}");
    true
}

/// The path of `name` in `dir`, as a command-line argument.
pub fn db_arg(dir: &Path, name: &str) -> String {
    dir.join(name).to_string_lossy().into_owned()
}

pub fn write(dir: &Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.to_string_lossy().into_owned()
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Whether `python3` imports `modules` (comma-separated, as in an import statement).
pub fn python_imports(modules: &str) -> bool {
    Command::new("python3")
        .args(["-c", &format!("import {modules}")])
        .output()
        .is_ok_and(|o| o.status.success())
}

/// A tool a test needs: present (true), or missing, which fails in CI (where `.ci/run`
/// installs it) and skips on a developer's machine, saying so (false).
pub fn required(present: bool, what: &str) -> bool {
    if !present {
        assert!(std::env::var_os("CI").is_none(), "CI must have {what} (.ci/run installs it)");
        eprintln!("SKIPPED: this test needs {what}, which is not installed");
    }
    present
}

/// The store a process-level test uses, on `backend` ("sqlite" or "postgres"): a file
/// `name` in `dir`, or a new database on the test PostgreSQL server (`SETTLE_TEST_PG`,
/// which .ci/run starts; `scripts/pg-up.sh DIR` prints one). None, saying so, where there
/// is no server and CI does not require one.
pub fn store_arg(backend: &str, dir: &Path, name: &str) -> Option<String> {
    match backend {
        "sqlite" => Some(dir.join(name).to_string_lossy().into_owned()),
        "postgres" => {
            let admin = std::env::var("SETTLE_TEST_PG").ok().filter(|u| !u.is_empty());
            if !required(admin.is_some(), "a PostgreSQL server (SETTLE_TEST_PG)") {
                return None;
            }
            static NEXT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
            let db = format!(
                "settle_cli_{}_{}_{}",
                std::process::id(),
                name.replace(|c: char| !c.is_ascii_alphanumeric(), "_"),
                NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
            );
            let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
            Some(rt.block_on(queue::create_database(&admin.unwrap(), &db)).expect("create a test database"))
        }
        other => panic!("no backend {other}"),
    }
}

/// Waits (at most 60 s) until process `pid` catches signal `sig` (its handler installed:
/// the bit in /proc's SigCgt mask), so that a test signals a process that is ready for it
/// rather than after a delay guessed for this machine's speed.
pub fn wait_until_it_catches(pid: u32, sig: u32) {
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    loop {
        let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
        let caught = status
            .lines()
            .find_map(|l| l.strip_prefix("SigCgt:"))
            .and_then(|m| u64::from_str_radix(m.trim(), 16).ok())
            .is_some_and(|m| m & (1 << (sig - 1)) != 0);
        if caught {
            return;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "process {pid} never installed its handler of signal {sig}"
        );
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
}

//! A password in a `--db` URL is never printed, whatever the URL makes of it: every
//! command that takes a database, given URLs whose passwords hold the characters that
//! break a URL (`#`, `/`, `?`, `@`) or a bad port, fails without the password in its
//! output.

use super::write;
use std::process::{Command, Stdio};

/// Runs settle with the connection retries off (the servers named here do not exist).
fn settle_quick(args: &[&str]) -> (bool, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_settle"))
        .args(args)
        .env("SETTLE_PG_CONNECT_S", "0")
        .env("SETTLE_PG_RETRY_S", "0")
        .env_remove("SETTLE_DB")
        .stdin(Stdio::null())
        .output()
        .expect("run settle");
    let text = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    (o.status.success(), text)
}

#[test]
fn passwords_are_never_printed_by_any_command() {
    let dir = tempfile::tempdir().unwrap();
    // a valid campaign, so that `run` and `slurm` get as far as the URL
    let campaign = write(dir.path(), "c.toml", super::campaign::TINY);
    let shard = write(dir.path(), "shard.db", "");
    let out = dir.path().join("out").display().to_string();
    // each password is unique text, so that any part of it in the output is found
    let urls = [
        ("Pw#1secret", "postgres://settle:Pw#1secret@127.0.0.1:1/db"),
        ("Pw/2secret", "postgres://settle:Pw/2secret@127.0.0.1:1/db"),
        ("Pw?3secret", "postgresql://settle:Pw?3secret@127.0.0.1:1/db"),
        ("Pw@4secret", "postgres://settle:Pw@4secret@127.0.0.1:1/db"),
        ("Pw5secret", "postgres://settle:Pw5secret@127.0.0.1:99999/db"),
        ("Pw6secret", "postgres://settle:Pw6secret@127.0.0.1:notaport/db"),
        ("Pw7secret", "postgres://settle@127.0.0.1:1/db?password=Pw7secret"),
        ("8417/2963", "postgres://settle:8417/2963@127.0.0.1/db"),
    ];
    for (password, url) in urls {
        let commands: Vec<Vec<&str>> = vec![
            vec!["status", "--db", url],
            vec!["query", "SELECT 1", "--db", url],
            vec!["work", "--db", url, "--progress", "never"],
            vec!["run", &campaign, "--db", url],
            vec!["slurm", &campaign, "--db", url, "--array", "2", "--time", "01:00:00"],
            vec!["merge", url, &shard],
            vec!["export-shards", "c", "--db", url, "--into", &out, "--shards", "2"],
            vec!["explain", "1", "--db", url],
            vec!["table", "phase-diagram", "--db", url],
            vec!["report", "c", "--db", url],
            vec!["classify", "--db", url],
            vec!["backup", &out, "--db", url],
            vec!["extend", &campaign, "--db", url, "--t-end", "10"],
            vec!["retry", "1", "--db", url],
            vec!["cancel", "1", "--db", url],
        ];
        for args in commands {
            let (ok, text) = settle_quick(&args);
            assert!(!ok, "{args:?} succeeded: {text}");
            // clap's own usage errors are no test of the URL: every command must reach it,
            // and name the URL with its password hidden
            assert!(!text.contains("Usage:"), "{args:?}: {text}");
            assert!(text.contains("***"), "{args:?} did not get as far as the URL: {text}");
            let pieces: Vec<&str> = password.split(['#', '/', '?', '@']).filter(|p| p.len() >= 3).collect();
            for piece in pieces {
                assert!(!text.contains(piece), "{args:?} printed the password ({piece}): {text}");
            }
        }
    }
}

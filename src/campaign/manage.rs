//! `settle explain`, `backup`, `retry` and `cancel`: one job's whole story, a consistent
//! copy of the store, and jobs queued again or cancelled by a selector.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;

use crate::db::{now, open_existing, open_read_only, runtime};

/// `settle backup OUT.db`.
#[derive(clap::Args)]
pub struct BackupArgs {
    /// The copy to write (a new file).
    pub out: PathBuf,
    #[command(flatten)]
    pub db: crate::db::DbArg,
}

/// `settle explain|retry|cancel SELECTOR`.
#[derive(clap::Args)]
pub struct SelectArgs {
    /// A job id, a hash prefix (6+ hex digits) or a campaign name.
    pub selector: String,
    #[command(flatten)]
    pub db: crate::db::DbArg,
}

pub fn explain(args: SelectArgs) -> Result<ExitCode> {
    runtime()?.block_on(async {
        let store = open_read_only(&args.db).await?;
        for mut e in store.explain(&args.selector).await? {
            let job = &e["job"];
            let state = job["state"].as_str().unwrap_or("");
            let (attempts, max) = (job["attempts"].as_i64().unwrap_or(0), job["max_attempts"].as_i64().unwrap_or(0));
            let why = match state {
                "done" => "done: its result is recorded; it will not run again".to_string(),
                "queued" => format!("queued: the next worker will run it (attempt {} of {max})", attempts + 1),
                "running" => {
                    let left = job["lease_expires"].as_f64().unwrap_or(0.0) - now();
                    if left > 0.0 {
                        format!("running: its lease is live for {left:.0} s more; if the worker dies, another takes over then")
                    } else if attempts < max {
                        "running, but its lease expired: the next worker takes it over, resuming from its newest checkpoint".into()
                    } else {
                        "its lease expired with no attempts left: it will be failed; `settle retry` queues it again".into()
                    }
                }
                "failed" => format!("failed after {attempts} attempts: `settle retry {}` queues it again", args.selector),
                "cancelled" => format!("cancelled: `settle retry {}` queues it again", args.selector),
                _ => String::new(),
            };
            if let Some(spec) = job.get("spec").and_then(|s| s.as_str()) {
                e["hash_input"] = serde_json::from_str(spec).unwrap_or_default();
                e["job"]["spec"] = serde_json::Value::Null;
            }
            // each attempt's provenance (the code that ran it: commit, dirty tree, compiler,
            // executable, the kernels' instruction set, threads) as an object, not a string
            if let Some(list) = e["attempts"].as_array_mut() {
                for a in list {
                    if let Some(p) = a.get("provenance").and_then(|p| p.as_str()).and_then(|p| serde_json::from_str(p).ok()) {
                        a["provenance"] = p;
                    }
                }
            }
            e["why"] = why.into();
            println!("{}", serde_json::to_string_pretty(&e)?);
        }
        store.close().await;
        Ok(ExitCode::SUCCESS)
    })
}

pub fn backup(args: BackupArgs) -> Result<ExitCode> {
    runtime()?.block_on(async {
        let store = open_existing(&args.db).await?;
        store.backup(&args.out).await?;
        let frames = store.frames_home().await?;
        store.close().await;
        println!("{} copied to {}", args.db.display(), args.out.display());
        if let (n @ 1.., files) = frames.in_files {
            let dir = frames.dir.map_or("a folder the store no longer names".into(), |d| d.display().to_string());
            println!(
                "its {n} frames in files ({files} files in {dir}) are not in the copy: copy that folder too (its files never change: `rsync -a` copies only new ones)"
            );
        }
        Ok(ExitCode::SUCCESS)
    })
}

pub fn retry(args: SelectArgs) -> Result<ExitCode> {
    runtime()?.block_on(async {
        let store = open_existing(&args.db).await?;
        let n = store.retry(&args.selector, now()).await?;
        println!("{n} jobs queued again");
        store.close().await;
        Ok(ExitCode::SUCCESS)
    })
}

pub fn cancel(args: SelectArgs) -> Result<ExitCode> {
    runtime()?.block_on(async {
        let store = open_existing(&args.db).await?;
        let n = store.cancel(&args.selector, now()).await?;
        println!("{n} jobs cancelled");
        store.close().await;
        Ok(ExitCode::SUCCESS)
    })
}

//! `settle export-shards` and `settle merge`: a campaign's queued jobs split into
//! self-contained SQLite files to be worked anywhere, and their results brought back
//! (queue::Store::export_shards and merge).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};

use crate::db::{now, open_existing, runtime};

/// `settle export-shards`.
#[derive(clap::Args)]
pub struct ExportShardsArgs {
    /// The campaign (its name in the database).
    pub campaign: String,
    #[command(flatten)]
    pub db: crate::db::DbArg,
    /// The folder the shards go in.
    #[arg(long)]
    pub into: PathBuf,
    /// How many shards.
    #[arg(long)]
    pub shards: usize,
}

/// `settle merge DB SHARD...`.
#[derive(clap::Args)]
pub struct MergeArgs {
    /// The database the results go into.
    pub db: PathBuf,
    /// The worked shards.
    #[arg(required = true)]
    pub shards: Vec<PathBuf>,
}

pub fn export(args: ExportShardsArgs) -> Result<ExitCode> {
    runtime()?.block_on(async {
        let store = open_existing(&args.db).await?;
        crate::db::known_campaign(&store, Some(&args.campaign)).await?;
        let written = store
            .export_shards(&args.campaign, &args.into, args.shards)
            .await
            .with_context(|| format!("cannot export shards of campaign {}", args.campaign))?;
        for (path, jobs) in &written {
            println!("{} ({jobs} jobs): settle work --db {}", path.display(), path.display());
        }
        store.close().await;
        Ok(ExitCode::SUCCESS)
    })
}

pub fn merge(args: MergeArgs) -> Result<ExitCode> {
    runtime()?.block_on(async {
        let store = open_existing(&args.db).await?;
        for shard in &args.shards {
            let m = store.merge(shard, now()).await?;
            println!(
                "{}: {} jobs merged, {} already here, {} not finished in the shard",
                shard.display(),
                m.merged,
                m.already,
                m.unfinished
            );
        }
        store.close().await;
        Ok(ExitCode::SUCCESS)
    })
}

//! `settle classify` and `settle table phase-diagram`: labels from the stored time series
//! (never rerunning a simulation), and the phase-diagram tables regenerated from the
//! database. Cells, d0 groups and columns come from the data.

use std::process::ExitCode;

use anyhow::Result;
use classify::CLASSIFIER_VERSION;

use crate::db::{now, open_existing, open_read_only, runtime};

/// `settle classify`.
#[derive(clap::Args)]
pub struct ClassifyArgs {
    #[command(flatten)]
    pub db: crate::db::DbArg,
    /// Only this campaign's jobs.
    #[arg(long)]
    pub campaign: Option<String>,
    /// Relabel jobs that already have a label of this classifier version.
    #[arg(long)]
    pub force: bool,
}

/// `settle table phase-diagram`.
#[derive(clap::Args)]
pub struct TableArgs {
    /// Which table (only `phase-diagram`).
    #[arg(value_parser = ["phase-diagram"])]
    pub which: String,
    #[command(flatten)]
    pub db: crate::db::DbArg,
    /// Only this campaign's jobs.
    #[arg(long)]
    pub campaign: Option<String>,
    /// Markdown (default) or CSV.
    #[arg(long, default_value = "md", value_parser = ["md", "csv"])]
    pub format: String,
}

pub fn classify(args: ClassifyArgs) -> Result<ExitCode> {
    runtime()?.block_on(async {
        let store = open_existing(&args.db).await?;
        crate::db::known_campaign(&store, args.campaign.as_deref()).await?;
        let n = runner::label::label_jobs(&store, args.campaign.as_deref(), args.force, now).await?;
        println!("{n} jobs labelled (classifier version {CLASSIFIER_VERSION})");
        store.close().await;
        Ok(ExitCode::SUCCESS)
    })
}

pub fn table(args: TableArgs) -> Result<ExitCode> {
    runtime()?.block_on(async {
        let store = open_read_only(&args.db).await?;
        crate::db::known_campaign(&store, args.campaign.as_deref()).await?;
        let csv = args.format == "csv";
        print!("{}", study::table::phase_tables_of(&store, args.campaign.as_deref(), csv).await?);
        store.close().await;
        Ok(ExitCode::SUCCESS)
    })
}

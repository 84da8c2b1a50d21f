//! `settle extend`: a campaign's finished runs on to a later t_end (or, with `--decided`, the
//! runs that ended early on to theirs), from their last checkpoints; then worked, labelled
//! and reported as `settle run` does.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};

use super::{load_campaign, run, RunArgs, WorkArgs};
use crate::db::{now, open_existing, runtime};

/// `settle extend CAMPAIGN.toml --t-end T`.
#[derive(clap::Args)]
pub struct ExtendArgs {
    /// The campaign file (already run).
    pub campaign: PathBuf,
    /// The later end time (a multiple of the runs' sample_dt); with --decided, left out:
    /// each run's own t_end.
    #[arg(long, required_unless_present = "decided")]
    pub t_end: Option<f64>,
    /// Extend every completed run, not only the undetermined ones.
    #[arg(long, conflicts_with = "decided")]
    pub all: bool,
    /// Continue the runs that ended early, their labels decided (`run.stop_when =
    /// "decided"`), to their t_end (or --t-end).
    #[arg(long)]
    pub decided: bool,
    #[command(flatten)]
    pub work: WorkArgs,
    /// Where the campaign's figures go (in a folder named after it).
    #[arg(long, default_value = "figures")]
    pub figures: PathBuf,
}

/// Extends the campaign's undetermined (or all) finished runs to a later t_end from their
/// last checkpoints, then works, labels and reports the campaign as `run` does.
pub fn extend(args: ExtendArgs) -> Result<ExitCode> {
    let (campaign, _) = load_campaign(&args.campaign)?;
    let name = campaign.file.name.clone();
    let which = if args.all { runner::extend::Which::All } else { runner::extend::Which::Undetermined };
    runtime()?.block_on(async {
        let store = open_existing(&args.work.db).await?;
        crate::db::known_campaign(&store, Some(&name)).await?;
        // labels first, so that "undetermined" is this classifier's verdict on every run
        runner::label::label_jobs(&store, Some(&name), false, now).await?;
        let done = match (args.decided, args.t_end) {
            (true, t_end) => runner::extend::extend_decided(&store, &name, t_end, now()).await,
            (false, Some(t_end)) => runner::extend::extend(&store, &name, t_end, which, now()).await,
            (false, None) => unreachable!("clap requires --t-end without --decided"),
        }
        .with_context(|| format!("cannot extend campaign {name}"))?;
        let what = match (args.decided, args.all) {
            (true, _) => "decided",
            (false, true) => "completed",
            (false, false) => "undetermined",
        };
        let to = args.t_end.map_or("its t_end".to_string(), |t| format!("t = {t}"));
        if done.is_empty() {
            eprintln!("campaign {name}: no {what} run ends before {to}; nothing to extend");
        } else if args.decided {
            eprintln!(
                "campaign {name}: continuing {} runs that ended decided (jobs {}) to {to}, {}",
                done.len(),
                done.iter().map(|d| d.job.to_string()).collect::<Vec<_>>().join(", "),
                resumes(&done)
            );
        } else {
            let mut froms: Vec<f64> = done.iter().map(|d| d.from).collect();
            froms.sort_by(f64::total_cmp);
            froms.dedup();
            let froms: Vec<String> = froms.into_iter().map(study::fmt).collect();
            eprintln!(
                "campaign {name}: extending {} {what} runs (jobs {}) from t = {} to {to}, {}",
                done.len(),
                done.iter().map(|d| d.job.to_string()).collect::<Vec<_>>().join(", "),
                froms.join(", "),
                resumes(&done)
            );
        }
        store.close().await;
        Ok::<_, anyhow::Error>(())
    })?;
    run(RunArgs {
        campaign: args.campaign,
        work: args.work,
        submit_only: false,
        force: false,
        figures: args.figures,
        // the campaign was submitted before (extend needs it in the store)
        yes: true,
    })
}

/// Where the extended runs start again, exactly: from their end (a checkpoint at it), from
/// an earlier checkpoint, or from t = 0 (no checkpoint: runs of an earlier version that
/// finished within one checkpoint interval).
fn resumes(done: &[runner::extend::Extended]) -> String {
    let at_end = done.iter().filter(|d| d.resumes_at == Some(d.from)).count();
    let earlier: Vec<&runner::extend::Extended> =
        done.iter().filter(|d| d.resumes_at.is_some_and(|t| t != d.from)).collect();
    let fresh: Vec<String> =
        done.iter().filter(|d| d.resumes_at.is_none()).map(|d| d.job.to_string()).collect();
    let mut parts = Vec::new();
    if at_end == done.len() {
        return "each from its checkpoint at its end".into();
    }
    if at_end > 0 {
        parts.push(format!("{at_end} from a checkpoint at their end"));
    }
    if !earlier.is_empty() {
        let list: Vec<String> = earlier
            .iter()
            .map(|d| format!("job {} from t = {}", d.job, study::fmt(d.resumes_at.unwrap_or(0.0))))
            .collect();
        parts.push(format!("{} from an earlier checkpoint ({})", earlier.len(), list.join(", ")));
    }
    if !fresh.is_empty() {
        parts.push(format!("{} from t = 0, having no checkpoint (jobs {})", fresh.len(), fresh.join(", ")));
    }
    parts.join("; ")
}

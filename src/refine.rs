//! `settle refine`: bisects the boundaries of a campaign's labels along one axis. Between
//! two neighbouring grid points of a line (every other parameter fixed) whose labels
//! differ, it adds the midpoint as a single point (`[[points]]`), runs it, labels it and
//! repeats, so a boundary such as "depositing turns into sliding at alpha = 30" comes out
//! as a value with an interval. The refined campaign is an ordinary campaign file
//! (`NAME.refine-AXIS`, written to --out) holding the grid and the points; its jobs run
//! through the store like any other, share the grid's jobs with the campaign, and a rerun
//! of the command computes only what is missing.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use study::refine::{Refine, Round};

use crate::campaign::{load_campaign, stop_on_signals, work_campaign, WorkArgs};
use crate::db::{open, runtime, write_atomic};

/// `settle refine`.
#[derive(clap::Args)]
pub struct RefineArgs {
    /// The campaign file whose grid is refined.
    pub campaign: PathBuf,
    /// The axis to bisect along (one of the campaign's numeric axes, e.g. `e_g` or
    /// `alpha_deg`).
    #[arg(long)]
    pub axis: String,
    /// Bisection rounds: each halves every interval where the label changes.
    #[arg(long, default_value_t = 3)]
    pub depth: u32,
    /// Where the refined campaign file and its report go.
    #[arg(long, default_value = "refine")]
    pub out: PathBuf,
    /// Redefine the campaign if its file changed since it was run.
    #[arg(long)]
    pub force: bool,
    #[command(flatten)]
    pub work: WorkArgs,
}

/// Works one round of an adaptive study (refine, map): writes a new round's campaign file to
/// `file`, submits and works it (a worse exit status kept in `code`), and stops the study
/// with an error when a signal asked the workers to stop.
pub(crate) async fn work_round(
    store: &queue::Store,
    work: &WorkArgs,
    file: &std::path::Path,
    r: Round<'_>,
    stop: &std::sync::Arc<std::sync::atomic::AtomicBool>,
    force: bool,
    code: &mut ExitCode,
) -> Result<()> {
    if r.new {
        write_atomic(file, r.text)?;
    }
    let more = work_campaign(store, work, r.file, r.text, r.campaign, stop.clone(), force).await?;
    if more != ExitCode::SUCCESS {
        *code = more;
    }
    if stop.load(std::sync::atomic::Ordering::SeqCst) {
        bail!("stopped; run the same command again to go on where it stopped");
    }
    Ok(())
}

pub fn run(args: RefineArgs) -> Result<ExitCode> {
    let (base, text) = load_campaign(&args.campaign)?;
    let refine = Refine::new(&base, &args.axis)?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    let file = args.out.join(format!("{}.toml", refine.name));
    let shown = file.display().to_string();
    runtime()?.block_on(async {
        let store = open(&args.work.db).await?;
        let stop = stop_on_signals();
        let started = std::time::Instant::now();
        let mut code = ExitCode::SUCCESS;
        let work = async |r: Round<'_>| -> Result<()> {
            work_round(&store, &args.work, &file, r, &stop, args.force, &mut code).await
        };
        let say = |round: usize, n: usize| eprintln!("refine round {round}: {n} new points");
        let refined = refine.run(&store, &text, &shown, args.depth as usize, work, say).await?;
        write_atomic(&file, &refined.text)?;
        let command =
            format!("settle refine {} --axis {} --depth {}", args.campaign.display(), args.axis, args.depth);
        let md = refine.markdown(&base, &refined, &command, started.elapsed().as_secs_f64(), &shown);
        let report = args.out.join(format!("{}.md", refine.name));
        write_atomic(&report, &md)?;
        print!("{md}");
        eprintln!("wrote {} and {}", report.display(), file.display());
        store.close().await;
        Ok(code)
    })
}

//! Campaign commands: `run`, `work`, `status`, `query`, `explain`, `retry`, `cancel`.
//! The worker loop is `runner`'s; this module parses, prints and picks exit codes.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use anyhow::{Context, Result};
use queue::{ResultStatus, Store};
use sweep::Campaign;

use crate::db::{now, open, open_existing, runtime};

mod extend;
mod large;
mod manage;
mod query;
mod status;
mod worker;

pub use extend::{extend, ExtendArgs};
pub use manage::{backup, cancel, explain, retry, BackupArgs, SelectArgs};
pub use query::{query, QueryArgs};
use status::print_status;
pub use status::{status, StatusArgs};
use worker::{label_finished, leave_by, report_failures, work_queue};

/// The stop flag of the campaign commands: the first signal checkpoints and releases.
pub fn stop_on_signals() -> Arc<AtomicBool> {
    crate::signals::stop_on_signals(Some(
        "stopping: finishing the current step, checkpointing and releasing (signal again to exit at once)",
    ))
}

/// Exit status of `run` and `work` when jobs failed (attempts used up, or a bad spec).
pub const EXIT_JOBS_FAILED: u8 = 4;

/// Database and worker options shared by `run` and `work`.
#[derive(clap::Args, Clone)]
pub struct WorkArgs {
    #[command(flatten)]
    pub db: crate::db::DbArg,
    /// Jobs run in parallel by this process (default: one per core, one thread each).
    #[arg(long)]
    pub workers: Option<usize>,
    /// Threads per job (default: cores / workers).
    #[arg(long)]
    pub threads_per_job: Option<usize>,
    /// Lease length in seconds; a worker that stops heartbeating loses its jobs after this.
    #[arg(long, default_value_t = 30.0)]
    pub lease: f64,
    /// Seconds between checkpoints (default: the campaign's, 60 unless it says otherwise).
    #[arg(long)]
    pub checkpoint_interval: Option<f64>,
    /// A line per job event on stderr.
    #[arg(long)]
    pub verbose: bool,
    /// Campaign progress on stderr: a bar with the running jobs' t / t_end and an ETA on a
    /// terminal, a line per finished job and every `--progress-every` seconds a line of the
    /// running jobs otherwise (auto), always a bar, or nothing.
    #[arg(long, value_enum, default_value = "auto")]
    pub progress: crate::progress::When,
    /// Seconds between the plain lines naming the running jobs' simulated time t / t_end
    /// (progress `auto` when stderr is not a terminal, and `--verbose`); the bar on a
    /// terminal shows them as they change.
    #[arg(long, default_value_t = 60.0)]
    pub progress_every: f64,
    /// Leave by this time (seconds since the Unix epoch), as before a batch system's
    /// walltime: one checkpoint interval before it the workers stop claiming, checkpoint,
    /// give their jobs back without using an attempt, and the process exits 0.
    #[arg(long, env = "SETTLE_DEADLINE")]
    pub deadline: Option<f64>,
}

/// `settle run CAMPAIGN.toml`.
#[derive(clap::Args)]
pub struct RunArgs {
    /// The campaign file.
    pub campaign: PathBuf,
    #[command(flatten)]
    pub work: WorkArgs,
    /// Only submit; do not work.
    #[arg(long)]
    pub submit_only: bool,
    /// Redefine a campaign whose stored definition has jobs the file no longer has (they
    /// leave the campaign; their results stay in the database).
    #[arg(long)]
    pub force: bool,
    /// Where the campaign's figures go (in a folder named after it).
    #[arg(long, default_value = "figures")]
    pub figures: PathBuf,
    /// Submit a campaign of more than 100,000 jobs (refused without it, saying how many
    /// and the estimated CPU-hours).
    #[arg(long)]
    pub yes: bool,
}

/// Loads, validates and expands a campaign file; returns it with the file's text.
pub fn load_campaign(path: &Path) -> Result<(Campaign, String)> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read campaign file {}", path.display()))?;
    Ok((Campaign::parse(&path.display().to_string(), &text)?, text))
}

/// The largest campaign whose report `settle run` writes at its end:
/// `SETTLE_RUN_REPORT_MAX_JOBS`, or `report::RUN_REPORT_MAX_JOBS`.
fn run_report_max() -> Result<usize> {
    match std::env::var("SETTLE_RUN_REPORT_MAX_JOBS") {
        Ok(v) => {
            v.parse().with_context(|| format!("SETTLE_RUN_REPORT_MAX_JOBS = `{v}`: not a number of jobs"))
        }
        Err(_) => Ok(crate::report::RUN_REPORT_MAX_JOBS),
    }
}

/// What `settle run` prints and writes once its jobs are worked: the results table, the
/// labels of the jobs without one, the phase table, the figures and the atlas (each drawn
/// once) and the report (up to `max` jobs) in `dir`. The campaign is read once: each
/// result and each label one time.
async fn outputs(store: &Store, name: &str, dir: &Path, jobs: usize, max: usize) -> Result<()> {
    let mut view = study::CampaignView::load(store, name).await?;
    print_results(&view);
    let labelled = view.label_missing(store, now()).await?;
    if labelled > 0 {
        eprintln!("{labelled} runs labelled");
    }
    println!("\n{}", study::table::phase_tables(view.labels(), false));
    print_confirmed(&view);
    // each figure and the atlas drawn once, for their files and the report alike
    let drawn = crate::report::Drawn::of(store, &view, true).await?;
    // the figures' PNGs and the atlas's (the largest picture) on two cores at once
    let (files, atlas_png) =
        rayon::join(|| crate::plot::write_figures(&drawn.figures, dir), || drawn.atlas_png());
    let files = files?;
    if let (Some((_, shapes)), Some(png)) = (&drawn.atlas, atlas_png?) {
        let atlas = dir.join("atlas.png");
        crate::db::write_bytes_atomic(&atlas, png)?;
        println!("atlas: {} ({shapes} shapes)", atlas.display());
    }
    if files.is_empty() {
        println!("figures: none (no labelled run has a value to plot: undetermined runs have no metrics)");
    } else {
        println!("figures: {}", files.iter().map(|f| f.display().to_string()).collect::<Vec<_>>().join(", "));
    }
    let html = dir.join("report.html");
    if jobs > max {
        // a section per job does not scale (20,000 jobs: 276 s, 243 MB): not at the end
        // of every run
        println!(
            "report: not written ({} jobs, more than {max}; `settle report {name}` writes it, SETTLE_RUN_REPORT_MAX_JOBS raises the limit)",
            jobs,
        );
    } else {
        let what = crate::report::write(store, &view, &drawn, &html, 5, crate::report::job::SECTIONS).await?;
        println!("report: {} ({what})", html.display());
    }
    Ok(())
}

pub fn run(args: RunArgs) -> Result<ExitCode> {
    let max = run_report_max()?;
    let (text, count) = large::checked(&args.campaign, args.yes)?;
    let campaign = large::expand(&args.campaign, &text, count, args.work.progress)?;
    let rt = runtime()?;
    rt.block_on(async {
        let store = open(&args.work.db).await?;
        let file = args.campaign.display().to_string();
        let progress = large::submit_progress(count, args.work.progress);
        let sub =
            runner::submit::submit_reporting(&store, &file, &text, &campaign, now(), args.force, &progress)
                .await?;
        if sub.dropped > 0 {
            eprintln!(
                "campaign {} redefined: {} jobs left it (kept in the database; queued ones cancelled)",
                campaign.file.name, sub.dropped
            );
        }
        eprintln!(
            "campaign {}: {} jobs ({} new, {} already in {})",
            campaign.file.name,
            campaign.jobs.len(),
            sub.added,
            sub.existing,
            store.path()
        );
        if let Some(note) = large::frames_note(&store, &campaign).await? {
            eprintln!("{note}");
        }
        if args.submit_only {
            store.close().await;
            return Ok(ExitCode::SUCCESS);
        }
        let name = campaign.file.name.as_str();
        let stop = stop_on_signals();
        if let Some(deadline) = args.work.deadline {
            leave_by(deadline, args.work.checkpoint_interval.unwrap_or(60.0), stop.clone())?;
        }
        let report = work_queue(&store, &args.work, Some(name.to_string()), stop).await?;
        print_status(&store, Some(name)).await?;
        eprintln!("{} jobs finished by this process", report.done);
        outputs(&store, name, &args.figures.join(name), campaign.jobs.len(), max).await?;
        let code = report_failures(&store, Some(name)).await?;
        store.close().await;
        Ok(code)
    })
}

/// Submits a campaign, works its jobs and labels them (for studies that run several
/// campaigns); the exit status says whether jobs failed.
pub async fn work_campaign(
    store: &Store,
    args: &WorkArgs,
    file: &str,
    text: &str,
    campaign: &Campaign,
    stop: Arc<AtomicBool>,
    force: bool,
) -> Result<ExitCode> {
    let name = campaign.file.name.as_str();
    let sub = runner::submit::submit(store, file, text, campaign, now(), force).await?;
    eprintln!(
        "campaign {name}: {} jobs ({} new, {} already in the database)",
        campaign.jobs.len(),
        sub.added,
        sub.existing
    );
    work_queue(store, args, Some(name.to_string()), stop).await?;
    runner::label::label_jobs(store, Some(name), false, now).await?;
    report_failures(store, Some(name)).await
}

/// `settle work`: the worker options, and which campaign's jobs to take.
#[derive(clap::Args)]
pub struct WorkCmd {
    #[command(flatten)]
    pub work: WorkArgs,
    /// Only this campaign's jobs (default: whatever is queued).
    #[arg(long)]
    pub campaign: Option<String>,
}

pub fn work(cmd: WorkCmd) -> Result<ExitCode> {
    let args = cmd.work;
    let rt = runtime()?;
    rt.block_on(async {
        // a typo in --db must not create an empty database and report 0 jobs
        let store = open_existing(&args.db).await?;
        crate::db::known_campaign(&store, cmd.campaign.as_deref()).await?;
        let stop = stop_on_signals();
        if let Some(deadline) = args.deadline {
            leave_by(deadline, args.checkpoint_interval.unwrap_or(60.0), stop.clone())?;
        }
        let report = work_queue(&store, &args, cmd.campaign.clone(), stop.clone()).await?;
        eprintln!("{} jobs finished by this process", report.done);
        if !stop.load(std::sync::atomic::Ordering::SeqCst) {
            label_finished(&store, cmd.campaign.as_deref()).await;
        }
        let code = report_failures(&store, cmd.campaign.as_deref()).await?;
        store.close().await;
        Ok(code)
    })
}

/// The runs whose first pass was in doubt and ran again at the tighter tolerance
/// (`run.confirm`): the first pass's label and margin, and the label they carry now.
fn print_confirmed(view: &study::CampaignView) {
    let now: std::collections::BTreeMap<i64, &str> =
        view.labels().iter().map(|l| (l.job, l.phase.as_str())).collect();
    let confirmed: Vec<(i64, runner::confirm::FirstPass)> = view
        .results()
        .filter_map(|f| Some((f.row.job, runner::confirm::first_pass_of(&f.row.spec)?)))
        .collect();
    let Some((_, first)) = confirmed.first() else { return };
    println!(
        "confirmed: {} runs in doubt at tol {:e} (undetermined, or within a factor {} of a threshold) ran again at tol {:e}:",
        confirmed.len(),
        first.tol,
        first.confirm.within,
        first.confirm.tol
    );
    for (job, f) in &confirmed {
        println!(
            "  job {job}: {} ({}) at tol {:e}, {} at tol {:e}",
            f.label,
            f.doubt(),
            f.tol,
            now.get(job).copied().unwrap_or("unlabelled"),
            f.confirm.tol
        );
    }
}

/// The campaign's finished jobs as a Markdown table.
fn print_results(view: &study::CampaignView) {
    let mut rows: Vec<(&queue::ResultRow, &Option<runner::SampleRecord>)> =
        view.results().map(|f| (&f.row, &f.stored.result.final_sample)).collect();
    if rows.is_empty() {
        return;
    }
    rows.sort_by(|a, b| study::by_params(&a.0.params, &b.0.params).then(a.0.job.cmp(&b.0.job)));
    let num = |v: Option<f64>, digits: usize| v.map_or("-".to_string(), |x| format!("{x:.digits$}"));
    println!("\n| E_G | alpha | d0 | phi | outcome | t reached | d(t reached) | v_sed | B | drift |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for (r, last) in &rows {
        // parameters as given (7.5 stays 7.5, never rounded to 8)
        let p = |k: &str| r.params.get(k).map_or("-".to_string(), |v| study::fmt(*v));
        let outcome = match (&r.result.status, &r.result.kind) {
            (ResultStatus::Completed, Some(k)) if k == runner::record::DECIDED => "decided".to_string(),
            (ResultStatus::Completed, _) => "completed".to_string(),
            (s, Some(k)) => format!("{s}: {k}"),
            (s, None) => s.to_string(),
        };
        println!(
            "| {} | {} | {} | {} | {outcome} | {} | {} | {} | {} | {} |",
            p(sweep::axis::E_G),
            p(sweep::axis::ALPHA_DEG),
            p(sweep::axis::D0),
            p(sweep::axis::PHI_DEG),
            num(Some(r.result.t_reached), 1),
            num(last.as_ref().and_then(|l| l.d), 3),
            num(last.as_ref().map(|l| l.v_sed), 4),
            num(last.as_ref().map(|l| l.b), 4),
            num(last.as_ref().map(|l| l.drift), 3)
        );
    }
}

#[cfg(test)]
mod tests {
    use std::sync::atomic::AtomicBool;
    use std::sync::Arc;

    use queue::{ReadCounts, Store};
    use runner::{Context, ManualClock, Silent, WorkerConfig};

    /// Four short jobs on a coarse mesh (well under a second of CPU each).
    const SMALL: &str = "name = \"small\"\n[base.sheet]\nn = 5\n[base.wall]\nd0 = 1.5\n[axes]\ne_g = [1.0, 40.0]\nalpha_deg = [0.0, 60.0]\n[run]\nt_end = 6.0\nsample_dt = 0.5\nintegrator = \"rkc\"\ntol = 1e-6\nsnapshot_dt = 2.0\n";

    #[test]
    fn settle_run_reads_each_result_and_each_label_once() {
        let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
        rt.block_on(async {
            let dir = tempfile::tempdir().unwrap();
            let store = Store::open(&dir.path().join("s.db")).await.unwrap();
            let c = sweep::Campaign::parse("small.toml", SMALL).unwrap();
            runner::submit::submit(&store, "small.toml", SMALL, &c, 1000.0, false).await.unwrap();
            let clock = Arc::new(ManualClock::new(1000.0, 1.0));
            let context = Context {
                store: store.clone(),
                config: WorkerConfig {
                    workers: 2,
                    threads_per_job: 1,
                    campaign: None,
                    lease_s: 600.0,
                    checkpoint_s: None,
                    batch_job: None,
                    label_each: false,
                },
                clock,
                events: Arc::new(Silent),
                stop: Arc::new(AtomicBool::new(false)),
                code: Default::default(),
                stop_cause: Default::default(),
            };
            assert_eq!(runner::work(context).await.unwrap().done, 4);
            let before = store.read_counts();
            super::outputs(&store, "small", &dir.path().join("figures"), 4, 100).await.unwrap();
            let after = store.read_counts();
            let read = |a: ReadCounts, b: ReadCounts| {
                (
                    a.results - b.results,
                    a.result_rows - b.result_rows,
                    a.labels - b.labels,
                    a.label_rows - b.label_rows,
                )
            };
            // one read of the results (four rows) and one of the labels (none yet: the
            // four are made from the results already read)
            assert_eq!(read(after, before), (1, 4, 1, 0));
            assert!(dir.path().join("figures/report.html").exists());
            assert!(dir.path().join("figures/atlas.png").exists());
            assert_eq!(
                store.labels(Some("small"), classify::CLASSIFIER_VERSION as i64).await.unwrap().len(),
                4
            );
            // run again: the labels stored are read once, nothing is labelled again
            let before = store.read_counts();
            super::outputs(&store, "small", &dir.path().join("figures"), 4, 100).await.unwrap();
            assert_eq!(read(store.read_counts(), before), (1, 4, 1, 4));
        });
    }
}

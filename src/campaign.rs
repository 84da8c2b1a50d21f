//! Campaign commands: `run`, `work`, `status`, `query`, `explain`, `retry`, `cancel`.
//! The worker loop is `runner`'s; this module parses, prints and picks exit codes.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::ValueEnum;
use queue::{JobState, ResultStatus, Store};
use runner::{Event, Events};
use sweep::Campaign;

use crate::db::{now, open, open_existing, open_read_only, runtime};

/// Exit status of `run` and `work` when jobs failed (attempts used up, or a bad spec).
pub const EXIT_JOBS_FAILED: u8 = 4;

/// Database and worker options shared by `run` and `work`.
#[derive(clap::Args, Clone)]
pub struct WorkArgs {
    /// The job store: an SQLite file, or a PostgreSQL server as a `postgres://` URL (env SETTLE_DB).
    #[arg(long, env = "SETTLE_DB", hide_env_values = true, default_value = "settle.db")]
    pub db: PathBuf,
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
    /// Campaign progress on stderr: a bar with ETA on a terminal, a line per finished job
    /// otherwise (auto), always a bar, or nothing.
    #[arg(long, value_enum, default_value = "auto")]
    pub progress: crate::progress::When,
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
}

/// `settle status`.
#[derive(clap::Args)]
pub struct StatusArgs {
    /// The job store: an SQLite file, or a PostgreSQL server as a `postgres://` URL (env SETTLE_DB).
    #[arg(long, env = "SETTLE_DB", hide_env_values = true, default_value = "settle.db")]
    pub db: PathBuf,
    /// Only this campaign.
    #[arg(long)]
    pub campaign: Option<String>,
}

/// Output format of `settle query`.
#[derive(Clone, Copy, ValueEnum)]
pub enum Format {
    /// Aligned text table.
    Table,
    /// CSV with a header.
    Csv,
    /// JSON array of objects.
    Json,
}

/// `settle query SQL`.
#[derive(clap::Args)]
pub struct QueryArgs {
    /// A read-only SQL statement.
    pub sql: String,
    /// The job store: an SQLite file, or a PostgreSQL server as a `postgres://` URL (env SETTLE_DB).
    #[arg(long, env = "SETTLE_DB", hide_env_values = true, default_value = "settle.db")]
    pub db: PathBuf,
    /// Output format.
    #[arg(long, value_enum, default_value = "table")]
    pub format: Format,
    /// At most this many rows (0: all of them, streamed). Rows are streamed, never held;
    /// when the limit cuts the rows, stderr says so.
    #[arg(long, default_value_t = 10_000)]
    pub limit: u64,
}

/// `settle backup OUT.db`.
#[derive(clap::Args)]
pub struct BackupArgs {
    /// The copy to write (a new file).
    pub out: PathBuf,
    /// The job store: an SQLite file, or a PostgreSQL server as a `postgres://` URL (env SETTLE_DB).
    #[arg(long, env = "SETTLE_DB", hide_env_values = true, default_value = "settle.db")]
    pub db: PathBuf,
}

/// `settle explain|retry|cancel SELECTOR`.
#[derive(clap::Args)]
pub struct SelectArgs {
    /// A job id, a hash prefix (6+ hex digits) or a campaign name.
    pub selector: String,
    /// The job store: an SQLite file, or a PostgreSQL server as a `postgres://` URL (env SETTLE_DB).
    #[arg(long, env = "SETTLE_DB", hide_env_values = true, default_value = "settle.db")]
    pub db: PathBuf,
}

/// Loads, validates and expands a campaign file; returns it with the file's text.
pub fn load_campaign(path: &Path) -> Result<(Campaign, String)> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read campaign file {}", path.display()))?;
    Ok((Campaign::parse(&path.display().to_string(), &text)?, text))
}

/// Prints the workers' events on stderr: warnings always; finished jobs as a campaign bar
/// (terminal) or a line each with the count and an ETA; job lines with `--verbose`.
struct Printer {
    verbose: bool,
    bar: Option<indicatif::ProgressBar>,
    lines: bool,
    total: usize,
    done: std::sync::atomic::AtomicUsize,
    done_here: std::sync::atomic::AtomicUsize,
    started: std::time::Instant,
    last_wait: std::sync::Mutex<Option<std::time::Instant>>,
}

impl Printer {
    fn new(args: &WorkArgs, total: usize, done: usize) -> Printer {
        use crate::progress::When;
        let tty = std::io::stderr().is_terminal();
        let bar = (args.progress == When::Always || (args.progress == When::Auto && tty)).then(|| {
            let b = indicatif::ProgressBar::with_draw_target(
                Some(total as u64),
                indicatif::ProgressDrawTarget::stderr_with_hz(4),
            );
            b.set_style(
                indicatif::ProgressStyle::with_template(
                    "campaign [{bar:40}] {pos}/{len} jobs done, elapsed {elapsed}, eta {eta}",
                )
                .expect("a valid template")
                .progress_chars("=> "),
            );
            b.set_position(done as u64);
            b
        });
        Printer {
            verbose: args.verbose,
            lines: bar.is_none() && args.progress == When::Auto,
            bar,
            total,
            done: done.into(),
            done_here: 0.into(),
            started: std::time::Instant::now(),
            last_wait: std::sync::Mutex::new(None),
        }
    }

    fn say(&self, line: String) {
        match &self.bar {
            Some(b) => b.println(line),
            None => eprintln!("{line}"),
        }
    }
}

impl Drop for Printer {
    fn drop(&mut self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

impl Events for Printer {
    fn on(&self, event: &Event) {
        use std::sync::atomic::Ordering;
        match event {
            Event::Claimed { worker, job, attempt_no } if self.verbose => {
                self.say(format!("worker {worker}: job {job} attempt {attempt_no}"))
            }
            Event::Finished { job, status, wall_s } => {
                let done = self.done.fetch_add(1, Ordering::SeqCst) + 1;
                let here = self.done_here.fetch_add(1, Ordering::SeqCst) + 1;
                if let Some(b) = &self.bar {
                    b.set_position(done as u64);
                }
                if self.lines || self.verbose {
                    let left = self.total.saturating_sub(done);
                    let eta = self.started.elapsed().as_secs_f64() / here as f64 * left as f64;
                    let status = if *status == ResultStatus::Completed { String::new() } else { format!(" ({status})") };
                    self.say(format!(
                        "job {job} done{status} in {wall_s:.1} s; {done}/{} done, ETA {eta:.0} s",
                        self.total
                    ));
                }
            }
            // this process's own workers holding the last jobs is no news
            Event::Waiting { others: false, .. } => {}
            Event::Waiting { seconds, others: true, .. } => {
                // at most one line a minute while other processes hold the remaining jobs
                let mut last = self.last_wait.lock().unwrap_or_else(|e| e.into_inner());
                if last.is_none_or(|t| t.elapsed().as_secs_f64() > 60.0) {
                    *last = Some(std::time::Instant::now());
                    self.say(format!(
                        "waiting for jobs held by other processes' workers (their leases run out if they died); next try in {seconds:.1} s"
                    ));
                }
            }
            Event::CheckpointSkipped { job, why } => self.say(format!("warning: job {job}: {why}; skipped")),
            Event::Released { job, t } => {
                self.say(format!("job {job} stopped at t = {t:.3} and released; it resumes from there"))
            }
            Event::LeaseLost { job } => self.say(format!(
                "warning: lost the lease on job {job} (it expired and another worker claimed the job); nothing recorded"
            )),
            Event::Cancelled { job } => self.say(format!("job {job} was cancelled; its run stopped")),
            Event::HolderGone { job, pid } => self.say(format!(
                "job {job}: its worker (pid {pid} on this host) is gone; taking it back without waiting for its lease"
            )),
            Event::HeartbeatFailed { job, error } => self.say(format!("warning: heartbeat of job {job} failed: {error}")),
            Event::Failed { job, error } => self.say(format!("job {job} failed: {error}")),
            _ => {}
        }
    }
}

/// Lists the failed jobs (of a campaign) on stderr; the exit status for them.
async fn report_failures(store: &Store, campaign: Option<&str>) -> Result<ExitCode> {
    let failed = store.failed_jobs(campaign).await?;
    if failed.is_empty() {
        return Ok(ExitCode::SUCCESS);
    }
    eprintln!(
        "{} jobs failed (`settle explain ID` shows why, `settle retry ID` queues one again):",
        failed.len()
    );
    for f in &failed {
        let params = f.params.iter().map(|(k, v)| format!("{k} = {v}")).collect::<Vec<_>>().join(", ");
        eprintln!("  job {} ({params}) after {} attempts: {}", f.job, f.attempts, f.error);
    }
    Ok(ExitCode::from(EXIT_JOBS_FAILED))
}

fn install_signals(stop: Arc<AtomicBool>) {
    tokio::spawn(async move {
        use tokio::signal::unix::{signal, SignalKind};
        let (Ok(mut int), Ok(mut term), Ok(mut usr1)) = (
            signal(SignalKind::interrupt()),
            signal(SignalKind::terminate()),
            signal(SignalKind::user_defined1()),
        ) else {
            return;
        };
        let mut count = 0;
        loop {
            tokio::select! {
                _ = int.recv() => {}
                _ = term.recv() => {}
                // a batch system's warning before the walltime (SLURM's --signal=USR1@M):
                // leave as on SIGTERM
                _ = usr1.recv() => {}
            }
            count += 1;
            if count == 1 {
                eprintln!("stopping: finishing the current step, checkpointing and releasing (signal again to exit at once)");
                stop.store(true, Ordering::SeqCst);
            } else {
                // every write is a committed transaction or none: exiting now loses at most
                // the work since the last checkpoint, and the lease simply expires
                std::process::exit(130);
            }
        }
    });
}

fn config(w: &WorkArgs, campaign: Option<String>) -> Result<runner::WorkerConfig> {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    anyhow::ensure!(w.workers != Some(0), "--workers 0: at least one worker is needed");
    anyhow::ensure!(w.threads_per_job != Some(0), "--threads-per-job 0: each job needs at least one thread");
    let workers = w.workers.unwrap_or(cores);
    let threads = w.threads_per_job.unwrap_or((cores / workers).max(1));
    anyhow::ensure!(w.lease.is_finite() && w.lease >= 0.3, "--lease {} must be at least 0.3 s", w.lease);
    if let Some(c) = w.checkpoint_interval {
        anyhow::ensure!(c.is_finite() && c > 0.0, "--checkpoint-interval {c} must be positive");
    }
    Ok(runner::WorkerConfig {
        workers,
        threads_per_job: threads,
        campaign,
        lease_s: w.lease,
        checkpoint_s: w.checkpoint_interval,
        batch_job: batch_job(),
    })
}

/// A stop flag set by the first SIGINT or SIGTERM (the second exits at once).
pub fn stop_on_signals() -> Arc<AtomicBool> {
    let stop = Arc::new(AtomicBool::new(false));
    install_signals(stop.clone());
    stop
}

/// Sets `stop` one checkpoint interval (`margin` seconds) before `deadline`: from then on
/// no job could reach its next checkpoint, so the workers stop claiming, checkpoint and
/// give their jobs back. A deadline already that close stops at once.
fn leave_by(deadline: f64, margin: f64, stop: Arc<AtomicBool>) -> Result<()> {
    anyhow::ensure!(deadline.is_finite(), "--deadline {deadline} is not a time");
    let wait = deadline - margin - now();
    if wait <= 0.0 {
        eprintln!("the deadline is less than one checkpoint interval ({margin} s) away: claiming nothing");
        stop.store(true, Ordering::SeqCst);
        return Ok(());
    }
    tokio::spawn(async move {
        tokio::time::sleep(Duration::from_secs_f64(wait)).await;
        if !stop.swap(true, Ordering::SeqCst) {
            eprintln!("{margin} s to the deadline: stopping claiming, checkpointing and releasing");
        }
    });
    Ok(())
}

/// The batch system's id of this process: SLURM's array job and task, or its job.
fn batch_job() -> Option<String> {
    let var = |k: &str| std::env::var(k).ok().filter(|v| !v.is_empty());
    match (var("SLURM_ARRAY_JOB_ID"), var("SLURM_ARRAY_TASK_ID"), var("SLURM_JOB_ID")) {
        (Some(a), Some(t), _) => Some(format!("slurm {a}_{t}")),
        (_, _, Some(j)) => Some(format!("slurm {j}")),
        _ => None,
    }
}

/// Works the queue (of `campaign`) with this process's workers until nothing is left or
/// `stop` is set.
async fn work_queue(
    store: &Store,
    args: &WorkArgs,
    campaign: Option<String>,
    stop: Arc<AtomicBool>,
) -> Result<runner::WorkReport> {
    let st = store.status(campaign.as_deref()).await?;
    let printer = Printer::new(args, st.total() as usize, st.count(JobState::Done) as usize);
    let ctx = runner::Context {
        store: store.clone(),
        config: config(args, campaign)?,
        clock: Arc::new(runner::SystemClock),
        events: Arc::new(printer),
        stop,
        code_version: env!("CARGO_PKG_VERSION"),
    };
    Ok(runner::work(ctx).await?)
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
    // each figure and the atlas drawn once, for their files and the report alike
    let drawn = crate::report::Drawn::of(store, &view).await?;
    let files = crate::plot::write_figures(&drawn.figures, dir)?;
    if let Some((svg, shapes)) = &drawn.atlas {
        let atlas = crate::render::write_atlas(svg, &dir.join("atlas.png"))?;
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
        let what = crate::report::write(store, &view, &drawn, &html, 5).await?;
        println!("report: {} ({what})", html.display());
    }
    Ok(())
}

pub fn run(args: RunArgs) -> Result<ExitCode> {
    let max = run_report_max()?;
    let (campaign, text) = load_campaign(&args.campaign)?;
    let rt = runtime()?;
    rt.block_on(async {
        let store = open(&args.work.db).await?;
        let file = args.campaign.display().to_string();
        let sub = runner::submit::submit(&store, &file, &text, &campaign, now(), args.force).await?;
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

/// `settle extend CAMPAIGN.toml --t-end T`.
#[derive(clap::Args)]
pub struct ExtendArgs {
    /// The campaign file (already run).
    pub campaign: PathBuf,
    /// The later end time (a multiple of the runs' sample_dt).
    #[arg(long)]
    pub t_end: f64,
    /// Extend every completed run, not only the undetermined ones.
    #[arg(long)]
    pub all: bool,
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
        runner::label::label_jobs(&store, Some(&name), false, now()).await?;
        let done = runner::extend::extend(&store, &name, args.t_end, which, now())
            .await
            .with_context(|| format!("cannot extend campaign {name}"))?;
        let what = if args.all { "completed" } else { "undetermined" };
        if done.is_empty() {
            eprintln!("campaign {name}: no {what} run ends before t = {}; nothing to extend", args.t_end);
        } else {
            let mut froms: Vec<f64> = done.iter().map(|d| d.from).collect();
            froms.sort_by(f64::total_cmp);
            froms.dedup();
            let froms: Vec<String> = froms.into_iter().map(study::fmt).collect();
            eprintln!(
                "campaign {name}: extending {} {what} runs (jobs {}) from t = {} to t = {}, each from its last checkpoint",
                done.len(),
                done.iter().map(|d| d.job.to_string()).collect::<Vec<_>>().join(", "),
                froms.join(", "),
                args.t_end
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
    runner::label::label_jobs(store, Some(name), false, now()).await?;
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
        let report = work_queue(&store, &args, cmd.campaign.clone(), stop).await?;
        eprintln!("{} jobs finished by this process", report.done);
        let code = report_failures(&store, cmd.campaign.as_deref()).await?;
        store.close().await;
        Ok(code)
    })
}

async fn print_status(store: &Store, campaign: Option<&str>) -> Result<()> {
    let st = store.status(campaign).await?;
    let (total, done) = (st.total(), st.count(JobState::Done));
    let tty = std::io::stderr().is_terminal();
    let states = st.states.iter().map(|(s, n)| format!("{s} {n}")).collect::<Vec<_>>().join(", ");
    println!("jobs: {total} ({states}); lost leases: {}", st.lost);
    // the attempts' times are the store's clock (the server's, on PostgreSQL)
    let t = store.clock(now()).await?;
    let bars = indicatif::MultiProgress::with_draw_target(if tty {
        indicatif::ProgressDrawTarget::stderr()
    } else {
        indicatif::ProgressDrawTarget::hidden()
    });
    if total > 0 {
        let bar = bars.add(indicatif::ProgressBar::new(total as u64));
        bar.set_style(
            indicatif::ProgressStyle::with_template("campaign [{bar:40}] {pos}/{len} jobs done").unwrap(),
        );
        bar.set_position(done as u64);
        bar.abandon();
    }
    for r in &st.running {
        let elapsed = (t - r.started_at).max(1e-9);
        let rate = (r.progress_t - r.resumed_from_t) / elapsed; // simulated time per second
        let eta =
            if rate > 0.0 { format!("{:.0} s", (r.t_end - r.progress_t) / rate) } else { "unknown".into() };
        let lease = if r.lease_expires > t {
            format!("lease live {:.0} s", r.lease_expires - t)
        } else {
            format!("LEASE EXPIRED {:.0} s ago", t - r.lease_expires)
        };
        if tty {
            let bar = bars.add(indicatif::ProgressBar::new(1000));
            bar.set_style(
                indicatif::ProgressStyle::with_template("  job {prefix} [{bar:30}] {msg}").unwrap(),
            );
            bar.set_prefix(r.job.to_string());
            bar.set_position((1000.0 * r.progress_t / r.t_end.max(1e-300)) as u64);
            bar.set_message(format!(
                "t = {:.1} / {}, eta {eta}, {lease}, {}",
                r.progress_t, r.t_end, r.owner
            ));
            bar.abandon();
        } else {
            println!(
                "  job {}: t = {:.2} / {} ({:.0} %), eta {eta}, {lease}, held by {}",
                r.job,
                r.progress_t,
                r.t_end,
                100.0 * r.progress_t / r.t_end.max(1e-300),
                r.owner
            );
        }
    }
    for (cause, n) in &st.failures {
        println!("  {n} x {cause}");
    }
    Ok(())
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
    println!("\n| E_G | alpha | d0 | phi | outcome | t reached | d(t_end) | v_sed | B | drift |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for (r, last) in &rows {
        // parameters as given (7.5 stays 7.5, never rounded to 8)
        let p = |k: &str| r.params.get(k).map_or("-".to_string(), |v| study::fmt(*v));
        let outcome = match (&r.result.status, &r.result.kind) {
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

pub fn status(args: StatusArgs) -> Result<ExitCode> {
    runtime()?.block_on(async {
        let store = open_read_only(&args.db).await?;
        crate::db::known_campaign(&store, args.campaign.as_deref()).await?;
        print_status(&store, args.campaign.as_deref()).await?;
        store.close().await;
        Ok(ExitCode::SUCCESS)
    })
}

pub fn query(args: QueryArgs) -> Result<ExitCode> {
    runtime()?.block_on(async {
        let store = open_read_only(&args.db).await?;
        let limit = (args.limit > 0).then_some(args.limit);
        let out = std::cell::RefCell::new(QueryOut::new(args.format));
        let end = store
            .query_each(&args.sql, limit, |names| out.borrow_mut().columns(names), |row| out.borrow_mut().row(row))
            .await;
        out.borrow_mut().finish();
        store.close().await;
        let end = end?;
        if end.truncated {
            eprintln!(
                "settle query: the first {} rows are shown and more match (--limit N for more, --limit 0 for all)",
                end.rows
            );
        }
        Ok(ExitCode::SUCCESS)
    })
}

/// `settle query`'s rows printed as they come: CSV and JSON row by row; the table's
/// column widths from its first 200 rows (held until then), later rows printed at once.
struct QueryOut {
    format: Format,
    names: Vec<String>,
    held: Vec<Vec<String>>,
    width: Option<Vec<usize>>,
    rows: u64,
}

impl QueryOut {
    const TABLE_SAMPLE: usize = 200;

    fn new(format: Format) -> QueryOut {
        QueryOut { format, names: Vec::new(), held: Vec::new(), width: None, rows: 0 }
    }

    fn cell(v: &serde_json::Value) -> String {
        match v {
            serde_json::Value::String(s) => s.clone(),
            serde_json::Value::Null => String::new(),
            other => other.to_string(),
        }
    }

    fn columns(&mut self, names: &[String]) {
        self.names = names.to_vec();
        match self.format {
            Format::Csv => println!("{}", names.join(",")),
            Format::Json => println!("["),
            Format::Table => {}
        }
    }

    fn row(&mut self, row: Vec<serde_json::Value>) {
        self.rows += 1;
        match self.format {
            Format::Json => {
                let obj: serde_json::Map<_, _> = self.names.iter().cloned().zip(row).collect();
                let sep = if self.rows > 1 { "," } else { " " };
                println!("{sep}{}", serde_json::Value::from(obj));
            }
            Format::Csv => {
                let cells: Vec<String> = row
                    .iter()
                    .map(|v| {
                        let s = Self::cell(v);
                        if s.contains([',', '"', '\n']) {
                            format!("\"{}\"", s.replace('"', "\"\""))
                        } else {
                            s
                        }
                    })
                    .collect();
                println!("{}", cells.join(","));
            }
            Format::Table => {
                let cells: Vec<String> = row.iter().map(Self::cell).collect();
                if self.width.is_some() {
                    self.table_line(&cells);
                } else {
                    self.held.push(cells);
                    if self.held.len() >= Self::TABLE_SAMPLE {
                        self.flush_table();
                    }
                }
            }
        }
    }

    fn table_line(&self, cells: &[String]) {
        let width = self.width.as_deref().unwrap_or_default();
        let line: Vec<String> = cells
            .iter()
            .enumerate()
            .map(|(i, c)| format!("{:w$}", c, w = width.get(i).copied().unwrap_or(0)))
            .collect();
        println!("{}", line.join("  "));
    }

    fn flush_table(&mut self) {
        let mut width: Vec<usize> = self.names.iter().map(|n| n.len()).collect();
        for r in &self.held {
            for (i, c) in r.iter().enumerate() {
                width[i] = width[i].max(c.len().min(60));
            }
        }
        self.width = Some(width);
        self.table_line(&self.names);
        for r in std::mem::take(&mut self.held) {
            self.table_line(&r);
        }
    }

    fn finish(&mut self) {
        match self.format {
            Format::Json if !self.names.is_empty() => println!("]"),
            Format::Table if self.width.is_none() && !self.names.is_empty() => self.flush_table(),
            _ => {}
        }
    }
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
        store.close().await;
        println!("{} copied to {}", args.db.display(), args.out.display());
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
                },
                clock,
                events: Arc::new(Silent),
                stop: Arc::new(AtomicBool::new(false)),
                code_version: "test",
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

//! Campaign commands: `run`, `work`, `status`, `query`, `explain`, `retry`, `cancel`.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use anyhow::{Context, Result};
use clap::ValueEnum;
use queue::{NewJob, Store};
use sweep::Campaign;

use crate::worker::{self, now};

/// Database and worker options shared by `run` and `work`.
#[derive(clap::Args, Clone)]
pub struct WorkArgs {
    /// The job database.
    #[arg(long, default_value = "settle.db")]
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
    /// Where the campaign's figures go (in a folder named after it).
    #[arg(long, default_value = "figures")]
    pub figures: PathBuf,
}

/// `settle status`.
#[derive(clap::Args)]
pub struct StatusArgs {
    /// The job database.
    #[arg(long, default_value = "settle.db")]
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
    /// The job database.
    #[arg(long, default_value = "settle.db")]
    pub db: PathBuf,
    /// Output format.
    #[arg(long, value_enum, default_value = "table")]
    pub format: Format,
}

/// `settle explain|retry|cancel SELECTOR`.
#[derive(clap::Args)]
pub struct SelectArgs {
    /// A job id, a hash prefix (6+ hex digits) or a campaign name.
    pub selector: String,
    /// The job database.
    #[arg(long, default_value = "settle.db")]
    pub db: PathBuf,
}

async fn open(db: &Path) -> Result<Store> {
    Ok(Store::open(db).await?)
}

async fn open_existing(db: &Path) -> Result<Store> {
    Ok(Store::open_existing(db).await?)
}

/// The async runtime of the database commands (two threads: the work is I/O).
pub(crate) fn runtime() -> Result<tokio::runtime::Runtime> {
    Ok(tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?)
}

/// Loads, validates and expands a campaign file.
pub fn load_campaign(path: &Path) -> Result<Campaign> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read campaign file {}", path.display()))?;
    Ok(Campaign::parse(&path.display().to_string(), &text)?)
}

async fn submit(store: &Store, path: &Path, c: &Campaign) -> Result<queue::Submitted> {
    let text = std::fs::read_to_string(path)?;
    let jobs: Vec<NewJob> = c
        .jobs
        .iter()
        .map(|j| NewJob {
            hash: j.hash.clone(),
            spec: j.canonical.clone(),
            params: j.params.iter().map(|(k, v)| (k.to_string(), *v)).collect(),
            t_end: j.spec.run.t_end,
        })
        .collect();
    Ok(store
        .submit(
            &c.file.name,
            &path.display().to_string(),
            &text,
            c.checkpoint_interval_s,
            c.file.priority,
            c.file.max_attempts as i64,
            &jobs,
            now(),
        )
        .await?)
}

fn install_signals(stop: Arc<AtomicBool>) {
    tokio::spawn(async move {
        use tokio::signal::unix::{signal, SignalKind};
        let (Ok(mut int), Ok(mut term)) = (signal(SignalKind::interrupt()), signal(SignalKind::terminate()))
        else {
            return;
        };
        let mut count = 0;
        loop {
            tokio::select! {
                _ = int.recv() => {}
                _ = term.recv() => {}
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

fn config(w: &WorkArgs, campaign: Option<String>) -> Result<worker::Config> {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let workers = w.workers.unwrap_or(cores).max(1);
    let threads = w.threads_per_job.unwrap_or((cores / workers).max(1)).max(1);
    anyhow::ensure!(w.lease.is_finite() && w.lease >= 0.3, "--lease {} must be at least 0.3 s", w.lease);
    if let Some(c) = w.checkpoint_interval {
        anyhow::ensure!(c.is_finite() && c > 0.0, "--checkpoint-interval {c} must be positive");
    }
    Ok(worker::Config {
        workers,
        threads_per_job: threads,
        campaign,
        lease_s: w.lease,
        checkpoint_s: w.checkpoint_interval,
        verbose: w.verbose,
    })
}

pub fn run(args: RunArgs) -> Result<ExitCode> {
    let campaign = load_campaign(&args.campaign)?;
    let rt = runtime()?;
    rt.block_on(async {
        let store = open(&args.work.db).await?;
        let sub = submit(&store, &args.campaign, &campaign).await?;
        eprintln!(
            "campaign {}: {} jobs ({} new, {} already in {})",
            campaign.file.name,
            campaign.jobs.len(),
            sub.added,
            sub.existing,
            args.work.db.display()
        );
        if args.submit_only {
            return Ok(ExitCode::SUCCESS);
        }
        let stop = Arc::new(AtomicBool::new(false));
        install_signals(stop.clone());
        let cfg = config(&args.work, Some(campaign.file.name.clone()))?;
        let done = worker::work(store.clone(), cfg, stop.clone()).await?;
        print_status(&store, Some(&campaign.file.name)).await?;
        eprintln!("{done} jobs finished by this process");
        print_results(&store, &campaign.file.name).await?;
        let labelled = crate::classify_cmd::classify_jobs(&store, Some(&campaign.file.name), false).await?;
        if labelled > 0 {
            eprintln!("{labelled} runs labelled");
        }
        println!("\n{}", crate::classify_cmd::phase_tables(&store, Some(&campaign.file.name), false).await?);
        let dir = args.figures.join(&campaign.file.name);
        let files = crate::plot::figures(&store, Some(&campaign.file.name), &dir).await?;
        if !files.is_empty() {
            println!(
                "figures: {}",
                files.iter().map(|f| f.display().to_string()).collect::<Vec<_>>().join(", ")
            );
        }
        store.close().await;
        Ok(ExitCode::SUCCESS)
    })
}

pub fn work(args: WorkArgs) -> Result<ExitCode> {
    let rt = runtime()?;
    rt.block_on(async {
        let store = open(&args.db).await?;
        let stop = Arc::new(AtomicBool::new(false));
        install_signals(stop.clone());
        let done = worker::work(store.clone(), config(&args, None)?, stop).await?;
        eprintln!("{done} jobs finished by this process");
        store.close().await;
        Ok(ExitCode::SUCCESS)
    })
}

async fn print_status(store: &Store, campaign: Option<&str>) -> Result<()> {
    let st = store.status(campaign).await?;
    let total: i64 = st.states.iter().map(|s| s.1).sum();
    let done: i64 = st.states.iter().filter(|s| s.0 == "done").map(|s| s.1).sum();
    let tty = std::io::stderr().is_terminal();
    let states = st.states.iter().map(|(s, n)| format!("{s} {n}")).collect::<Vec<_>>().join(", ");
    println!("jobs: {total} ({states}); lost leases: {}", st.lost);
    let t = now();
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
async fn print_results(store: &Store, campaign: &str) -> Result<()> {
    let name = campaign.replace('\'', "''");
    let (_, rows) = store
        .query(&format!(
            "SELECT e_g, alpha_deg, d0, phi_deg, status, kind, t_reached, d_end, v_sed_end, b_end, drift_end FROM finished
             WHERE campaign = '{name}' ORDER BY e_g, alpha_deg, d0, phi_deg"
        ))
        .await?;
    if rows.is_empty() {
        return Ok(());
    }
    let num = |v: &serde_json::Value, digits: usize| {
        v.as_f64().map_or("-".to_string(), |x| format!("{x:.digits$}"))
    };
    println!("\n| E_G | alpha | d0 | phi | outcome | t reached | d(t_end) | v_sed | B | drift |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for r in &rows {
        let outcome = match (r[4].as_str(), r[5].as_str()) {
            (Some("completed"), _) => "completed".to_string(),
            (Some(s), Some(k)) => format!("{s}: {k}"),
            (Some(s), None) => s.to_string(),
            _ => "-".into(),
        };
        println!(
            "| {} | {} | {} | {} | {outcome} | {} | {} | {} | {} | {} |",
            num(&r[0], 2),
            num(&r[1], 0),
            num(&r[2], 2),
            num(&r[3], 0),
            num(&r[6], 1),
            num(&r[7], 3),
            num(&r[8], 4),
            num(&r[9], 4),
            num(&r[10], 3)
        );
    }
    Ok(())
}

pub fn status(args: StatusArgs) -> Result<ExitCode> {
    runtime()?.block_on(async {
        let store = open_existing(&args.db).await?;
        print_status(&store, args.campaign.as_deref()).await?;
        store.close().await;
        Ok(ExitCode::SUCCESS)
    })
}

pub fn query(args: QueryArgs) -> Result<ExitCode> {
    runtime()?.block_on(async {
        let store = open_existing(&args.db).await?;
        let (names, rows) = store.query(&args.sql).await?;
        let cell = |v: &serde_json::Value| match v {
            serde_json::Value::String(s) => s.clone(),
            serde_json::Value::Null => String::new(),
            other => other.to_string(),
        };
        match args.format {
            Format::Json => {
                let objs: Vec<serde_json::Value> = rows
                    .iter()
                    .map(|r| {
                        names.iter().cloned().zip(r.iter().cloned()).collect::<serde_json::Map<_, _>>().into()
                    })
                    .collect();
                println!("{}", serde_json::to_string_pretty(&objs)?);
            }
            Format::Csv => {
                println!("{}", names.join(","));
                for r in &rows {
                    let cells: Vec<String> = r
                        .iter()
                        .map(|v| {
                            let s = cell(v);
                            if s.contains([',', '"', '\n']) {
                                format!("\"{}\"", s.replace('"', "\"\""))
                            } else {
                                s
                            }
                        })
                        .collect();
                    println!("{}", cells.join(","));
                }
            }
            Format::Table => {
                let mut width: Vec<usize> = names.iter().map(|n| n.len()).collect();
                let text: Vec<Vec<String>> = rows.iter().map(|r| r.iter().map(cell).collect()).collect();
                for r in &text {
                    for (i, c) in r.iter().enumerate() {
                        width[i] = width[i].max(c.len().min(60));
                    }
                }
                let line = |cells: &[String]| {
                    cells
                        .iter()
                        .enumerate()
                        .map(|(i, c)| format!("{:w$}", c, w = width[i]))
                        .collect::<Vec<_>>()
                        .join("  ")
                };
                println!("{}", line(&names));
                for r in &text {
                    println!("{}", line(r));
                }
            }
        }
        store.close().await;
        Ok(ExitCode::SUCCESS)
    })
}

pub fn explain(args: SelectArgs) -> Result<ExitCode> {
    runtime()?.block_on(async {
        let store = open_existing(&args.db).await?;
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

pub fn retry(args: SelectArgs) -> Result<ExitCode> {
    runtime()?.block_on(async {
        let store = open_existing(&args.db).await?;
        let n = store.retry(&args.selector, now()).await?;
        println!("{n} jobs queued again");
        Ok(ExitCode::SUCCESS)
    })
}

pub fn cancel(args: SelectArgs) -> Result<ExitCode> {
    runtime()?.block_on(async {
        let store = open_existing(&args.db).await?;
        let n = store.cancel(&args.selector, now()).await?;
        println!("{n} jobs cancelled");
        Ok(ExitCode::SUCCESS)
    })
}

//! The workers of `run` and `work`: their configuration from the flags, the event printer
//! (progress, warnings, finished jobs), the deadline, and the failed jobs' summary.

use std::io::IsTerminal;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::Result;

use crate::db::now;
use queue::{JobState, ResultStatus, Store};
use runner::{Event, Events};

use super::{WorkArgs, EXIT_JOBS_FAILED};

/// Prints the workers' events on stderr: warnings always; progress as a campaign bar
/// (terminal) with the running jobs' simulated time and an ETA from their progress, or
/// else a line per finished job and every `--progress-every` seconds a line of the running
/// jobs; job lines with `--verbose`.
struct Printer {
    verbose: bool,
    bar: Option<indicatif::ProgressBar>,
    lines: bool,
    total: usize,
    done: std::sync::atomic::AtomicUsize,
    done_here: std::sync::atomic::AtomicUsize,
    started: std::time::Instant,
    last_wait: std::sync::Mutex<Option<std::time::Instant>>,
    running: std::sync::Mutex<crate::progress::Running>,
    every: f64,
    last_line: std::sync::Mutex<std::time::Instant>,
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
                indicatif::ProgressStyle::with_template("campaign [{bar:30}] {pos}/{len} jobs done, {msg}")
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
            running: Default::default(),
            every: args.progress_every,
            last_line: std::sync::Mutex::new(std::time::Instant::now()),
        }
    }

    /// The ETA of the campaign, from finished and running jobs' progress.
    fn eta(&self, running: &crate::progress::Running) -> String {
        use std::sync::atomic::Ordering;
        let (done, here) = (self.done.load(Ordering::SeqCst), self.done_here.load(Ordering::SeqCst));
        let eta = running.eta(done, here, self.total, self.started.elapsed().as_secs_f64());
        eta.map_or("?".into(), crate::progress::span)
    }

    /// Shows the running jobs: on the bar at once; as a plain line at most every
    /// `--progress-every` seconds.
    fn show_running(&self) {
        let running = self.running.lock().unwrap_or_else(|e| e.into_inner());
        let now = std::time::Instant::now();
        let elapsed = crate::progress::span(self.started.elapsed().as_secs_f64());
        if let Some(b) = &self.bar {
            b.set_message(format!("{}; elapsed {elapsed}, eta {}", running.summary(now), self.eta(&running)));
        } else if self.lines || self.verbose {
            let mut last = self.last_line.lock().unwrap_or_else(|e| e.into_inner());
            if last.elapsed().as_secs_f64() >= self.every {
                *last = now;
                let done = self.done.load(std::sync::atomic::Ordering::SeqCst);
                self.say(format!(
                    "{}; {done}/{} done, elapsed {elapsed}, ETA {}",
                    running.summary(now),
                    self.total,
                    self.eta(&running)
                ));
            }
        }
    }

    /// Job `job` no longer runs here.
    fn ended(&self, job: i64) {
        self.running.lock().unwrap_or_else(|e| e.into_inner()).end(job);
    }

    fn ended_saying(&self, job: i64, line: String) {
        self.ended(job);
        self.say(line);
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
            Event::Progress { job, t, t_end } => {
                self.running.lock().unwrap_or_else(|e| e.into_inner()).update(
                    *job,
                    *t,
                    *t_end,
                    std::time::Instant::now(),
                );
                self.show_running();
            }
            Event::Finished { job, status, wall_s } => {
                self.ended(*job);
                let done = self.done.fetch_add(1, Ordering::SeqCst) + 1;
                self.done_here.fetch_add(1, Ordering::SeqCst);
                if let Some(b) = &self.bar {
                    b.set_position(done as u64);
                    self.show_running();
                }
                if self.lines || self.verbose {
                    let eta = self.eta(&self.running.lock().unwrap_or_else(|e| e.into_inner()));
                    let status = if *status == ResultStatus::Completed { String::new() } else { format!(" ({status})") };
                    self.say(format!("job {job} done{status} in {wall_s:.1} s; {done}/{} done, ETA {eta}", self.total));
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
                self.ended(*job);
                self.say(format!("job {job} stopped at t = {t:.3} and released; it resumes from there"))
            }
            Event::LeaseLost { job } => self.ended_saying(*job, format!(
                "warning: lost the lease on job {job} (it expired and another worker claimed the job); nothing recorded"
            )),
            Event::Cancelled { job } => self.ended_saying(*job, format!("job {job} was cancelled; its run stopped")),
            Event::GivenBack { job, released: true, .. } => {
                self.ended_saying(*job, format!("job {job} given back to the queue after the store error (resumes from its last checkpoint)"))
            }
            Event::GivenBack { job, released: false, error } => self.ended_saying(*job, format!(
                "job {job} could not be given back either ({}): its lease expires and a worker resumes it then",
                error.as_deref().unwrap_or("no reason given")
            )),
            Event::HolderGone { job, pid } => self.say(format!(
                "job {job}: its worker (pid {pid} on this host) is gone; taking it back without waiting for its lease"
            )),
            Event::HeartbeatFailed { job, error } => self.say(format!("warning: heartbeat of job {job} failed: {error}")),
            Event::Failed { job, error } => self.ended_saying(*job, format!("job {job} failed: {error}")),
            Event::Confirming { job, first } => self.ended_saying(*job, format!(
                "job {job}: {} at tol {:e} is in doubt ({}); running it again at tol {:e}",
                first.label,
                first.tol,
                first.doubt(),
                first.confirm.tol
            )),
            _ => {}
        }
    }
}

/// Lists the failed jobs (of a campaign) on stderr; the exit status for them.
pub(super) async fn report_failures(store: &Store, campaign: Option<&str>) -> Result<ExitCode> {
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

fn config(w: &WorkArgs, campaign: Option<String>) -> Result<runner::WorkerConfig> {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    anyhow::ensure!(w.workers != Some(0), "--workers 0: at least one worker is needed");
    anyhow::ensure!(w.threads_per_job != Some(0), "--threads-per-job 0: each job needs at least one thread");
    let workers = w.workers.unwrap_or(cores);
    let threads = w.threads_per_job.unwrap_or((cores / workers).max(1));
    anyhow::ensure!(w.lease.is_finite() && w.lease >= 0.3, "--lease {} must be at least 0.3 s", w.lease);
    anyhow::ensure!(
        w.progress_every.is_finite() && w.progress_every > 0.0,
        "--progress-every {} must be a positive number of seconds",
        w.progress_every
    );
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
        label_each: true,
    })
}

/// Sets `stop` one checkpoint interval (`margin` seconds) before `deadline`: from then on
/// no job could reach its next checkpoint, so the workers stop claiming, checkpoint and
/// give their jobs back. A deadline already that close stops at once.
pub(super) fn leave_by(deadline: f64, margin: f64, stop: Arc<AtomicBool>) -> Result<()> {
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
pub(super) async fn work_queue(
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
        code: Arc::new(crate::build_info::code()),
        stop_cause: crate::signals::cause(),
    };
    Ok(runner::work(ctx).await?)
}

/// After `settle work` ran its queue empty (not on a stop or a deadline): the finished runs
/// without a label of this classifier version (of `campaign`, or of every campaign) get
/// one, so the tables, the report and the exports see them without a `settle classify`; a
/// labelling error is a warning, the work being stored either way.
pub(super) async fn label_finished(store: &Store, campaign: Option<&str>) {
    match runner::label::label_jobs(store, campaign, false, now).await {
        Ok(0) => {}
        Ok(n) => eprintln!("{n} runs labelled (classifier version {})", classify::CLASSIFIER_VERSION),
        Err(e) => eprintln!("warning: the finished runs were not labelled ({e}); run `settle classify`"),
    }
}

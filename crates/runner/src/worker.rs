//! The worker loop: claim a job, find its resume point, run it with a heartbeat and
//! periodic checkpoints, record how it ended; until nothing claimable is left or a stop is
//! asked for. Killing the process at any moment loses at most the work since the last
//! checkpoint.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use queue::{AttemptEnd, Claim, Claimant, JobState, Store};
use sheet_core::{Scene, SceneSpec};

use crate::attempt::{run_attempt, AttemptEnv, AttemptPlan};
use crate::clock::SharedClock;
use crate::error::RunnerError;
use crate::events::{Event, SharedEvents};
use crate::heartbeat::{Heartbeat, Signals};
use crate::provenance::{host, process_cpu_seconds, Provenance};
use crate::record::{record, JobEnd};
use crate::records::spec_of;
use crate::resume::ResumePoint;

/// How this process's workers run.
#[derive(Debug, Clone, PartialEq)]
pub struct WorkerConfig {
    /// Jobs run at once.
    pub workers: usize,
    /// Threads of each job's velocity sums.
    pub threads_per_job: usize,
    /// Only this campaign's jobs.
    pub campaign: Option<String>,
    /// Lease length, seconds (heartbeat every third of it).
    pub lease_s: f64,
    /// Overrides the campaigns' checkpoint interval, seconds.
    pub checkpoint_s: Option<f64>,
    /// The batch system's id of this process (a SLURM job and array task), recorded in
    /// the worker name at claim and in the attempts' provenance.
    pub batch_job: Option<String>,
    /// Label each job as it finishes (what `settle work` does, so that a live view's
    /// diagram fills in); otherwise finished jobs wait for `label::label_jobs`.
    pub label_each: bool,
}

/// What the workers of one call of [`work`] did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct WorkReport {
    /// Results recorded.
    pub done: usize,
    /// Jobs given back after a graceful stop.
    pub released: usize,
    /// Attempts whose lease was lost.
    pub lost: usize,
    /// Attempts that failed (the job is queued again while attempts remain).
    pub failed: usize,
    /// Attempts whose job was cancelled while they ran.
    pub cancelled: usize,
    /// First passes whose label was in doubt (`run.confirm`): queued again.
    pub confirming: usize,
}

impl WorkReport {
    fn add(&mut self, end: &JobEnd) {
        match end {
            JobEnd::Done(_) => self.done += 1,
            JobEnd::Released { .. } => self.released += 1,
            JobEnd::LeaseLost => self.lost += 1,
            JobEnd::Failed { .. } => self.failed += 1,
            JobEnd::Cancelled => self.cancelled += 1,
            JobEnd::Confirming(_) => self.confirming += 1,
        }
    }

    fn merge(&mut self, o: &WorkReport) {
        self.done += o.done;
        self.released += o.released;
        self.lost += o.lost;
        self.failed += o.failed;
        self.cancelled += o.cancelled;
        self.confirming += o.confirming;
    }
}

/// What every worker of a process shares.
#[derive(Clone)]
pub struct Context {
    /// The store.
    pub store: Store,
    /// The configuration.
    pub config: WorkerConfig,
    /// The clock of every time written and every checkpoint interval.
    pub clock: SharedClock,
    /// Where events go.
    pub events: SharedEvents,
    /// Set to stop: workers stop claiming, checkpoint, release and return.
    pub stop: Arc<AtomicBool>,
    /// Which code runs (the calling program's build and executable), for provenance.
    pub code: Arc<crate::provenance::CodeIdentity>,
    /// Why `stop` was set, once known (the signal, in words): an attempt released after a
    /// stop records it (walltime warning, preemption, interrupt).
    pub stop_cause: Arc<std::sync::OnceLock<&'static str>>,
}

/// Runs `config.workers` workers until no claimable work is left (or `stop` is set).
///
/// A worker that meets an error it cannot handle (the store unwritable: a full disk, the
/// server gone past the retry budget) stops the others too: they checkpoint and give their
/// jobs back rather than run on into the same wall. A job whose release failed then is
/// released once more after every worker has ended (a full SQLite disk often takes a small
/// write once the other connections' transactions are gone), so that what this process
/// holds goes back to the queue on every exit path it controls.
pub async fn work(ctx: Context) -> Result<WorkReport, RunnerError> {
    let mut handles = Vec::new();
    for w in 0..ctx.config.workers {
        let ctx = ctx.clone();
        handles.push(tokio::spawn(async move {
            let out = worker_loop(w, &ctx).await;
            if out.is_err() {
                let _ = ctx.stop_cause.set("an error in another worker of this process");
                ctx.stop.store(true, Ordering::SeqCst);
            }
            out
        }));
    }
    let mut report = WorkReport::default();
    let mut first_err = None;
    let mut held = Vec::new();
    for h in handles {
        match h.await {
            Ok(Ok(r)) => report.merge(&r),
            Ok(Err((e, claim))) => {
                held.extend(claim);
                first_err.get_or_insert(e);
            }
            Err(e) => {
                first_err.get_or_insert(RunnerError::Thread {
                    job: 0,
                    why: format!("a worker task panicked: {e}"),
                });
            }
        }
    }
    for claim in &held {
        let tried = ctx.store.release_after_error(claim, &AttemptEnd::default(), ctx.clock.now()).await;
        let released = tried.is_ok();
        if let Some(RunnerError::Unwritable { job, released: r, .. }) = first_err.as_mut() {
            if *job == claim.job && released {
                *r = true;
            }
        }
        ctx.events.on(&Event::GivenBack {
            job: claim.job,
            released,
            error: tried.err().map(|e| e.to_string()),
        });
    }
    match first_err {
        Some(e) => Err(e),
        None => Ok(report),
    }
}

/// Whether jobs remain queued or running, and whether a process other than this one
/// (whose workers are named `prefix...`) holds any of the running ones.
async fn runnable(store: &Store, campaign: Option<&str>, prefix: &str) -> Result<(bool, bool), RunnerError> {
    let st = store.status(campaign).await?;
    let others = st.running.iter().any(|r| !r.owner.starts_with(prefix));
    Ok((st.count(JobState::Queued) + st.count(JobState::Running) > 0, others))
}

/// A worker's loop; its error comes with the claim it still held when a store error kept
/// its job from being given back (`RunnerError::Unwritable` with `released: false`).
async fn worker_loop(w: usize, ctx: &Context) -> Result<WorkReport, (RunnerError, Option<Claim>)> {
    let mut report = WorkReport::default();
    worker_steps(w, ctx, &mut report).await?;
    Ok(report)
}

async fn worker_steps(
    w: usize,
    ctx: &Context,
    report: &mut WorkReport,
) -> Result<(), (RunnerError, Option<Claim>)> {
    let plain = |e: RunnerError| (e, None);
    let (host, pid) = (host(), std::process::id());
    let name = match &ctx.config.batch_job {
        Some(b) => format!("{host}:{pid}:{w} ({b})"),
        None => format!("{host}:{pid}:{w}"),
    };
    let who = Claimant { worker: &name, host: &host, pid };
    let cfg = &ctx.config;
    while !ctx.stop.load(Ordering::SeqCst) {
        match ctx
            .store
            .claim(&who, cfg.campaign.as_deref(), ctx.clock.now(), cfg.lease_s)
            .await
            .map_err(|e| plain(e.into()))?
        {
            Some(claim) => {
                ctx.events.on(&Event::Claimed { worker: w, job: claim.job, attempt_no: claim.attempt_no });
                let held = claim.clone();
                let end = run_job(ctx, claim).await.map_err(|e| match e {
                    RunnerError::Unwritable { released: false, .. } => (e, Some(held)),
                    e => (e, None),
                })?;
                report.add(&end);
            }
            None => {
                let (left, others) = runnable(&ctx.store, cfg.campaign.as_deref(), &format!("{host}:{pid}:"))
                    .await
                    .map_err(plain)?;
                if !left {
                    break;
                }
                // a holder on this host that no longer exists gives its jobs back at once
                if crate::reclaim::reclaim_local(&ctx.store, &host, pid, ctx.clock.now(), ctx.events.as_ref())
                    .await
                    .map_err(plain)?
                    > 0
                {
                    continue;
                }
                // work held by others: wait for it to finish or for a lease to expire
                let seconds = (cfg.lease_s / 4.0).clamp(0.05, 2.0);
                ctx.events.on(&Event::Waiting { worker: w, seconds, others });
                tokio::time::sleep(Duration::from_secs_f64(seconds)).await;
            }
        }
    }
    Ok(())
}

fn checked_spec(claim: &Claim) -> Result<(SceneSpec, Option<sweep::Confirm>), String> {
    let spec = spec_of(&claim.spec).map_err(|e| e.to_string())?;
    Scene::check(&spec).map_err(|e| e.to_string())?;
    let confirm = crate::confirm::confirm_of(&claim.spec).map_err(|e| e.to_string())?;
    Ok((spec, confirm))
}

/// Runs one claimed job to its end: resume point, heartbeat, simulation, record.
pub async fn run_job(ctx: &Context, claim: Claim) -> Result<JobEnd, RunnerError> {
    let (store, cfg, clock) = (&ctx.store, &ctx.config, &ctx.clock);
    let started = Instant::now();
    let cpu0 = process_cpu_seconds();
    let (spec, confirm) = match checked_spec(&claim) {
        Ok(s) => s,
        Err(e) => {
            let error = format!("bad job spec: {e}");
            store
                .fail(
                    &claim,
                    &error,
                    &AttemptEnd { provenance: "{}".into(), ..AttemptEnd::default() },
                    clock.now(),
                )
                .await?;
            ctx.events.on(&Event::Failed { job: claim.job, error: error.clone() });
            return Ok(JobEnd::Failed { error });
        }
    };
    let resume = ResumePoint::load(store, &claim, clock.as_ref(), ctx.events.as_ref()).await?;
    let resumed_from = resume.t();
    let setup_db_s = resume.db_s;
    let signals = Signals::at(resumed_from.unwrap_or(0.0));
    let heartbeat = Heartbeat::start(
        store.clone(),
        claim.clone(),
        cfg.lease_s,
        signals.clone(),
        clock.clone(),
        ctx.events.clone(),
    );
    let threads = cfg.threads_per_job;
    let plan = AttemptPlan {
        decide_from: decide_from(store, &claim, &spec, &resume).await?,
        spec,
        resume,
        threads,
        checkpoint_s: cfg.checkpoint_s.unwrap_or(claim.checkpoint_interval_s),
        snapshot_dt: claim.snapshot_dt,
    };
    let start_s = claim.claim_s + started.elapsed().as_secs_f64();
    let handle = tokio::runtime::Handle::current();
    let (store2, claim2, signals2, stop2, clock2, events2) =
        (store.clone(), claim.clone(), signals.clone(), ctx.stop.clone(), clock.clone(), ctx.events.clone());
    let joined = tokio::task::spawn_blocking(move || {
        let env = AttemptEnv {
            store: &store2,
            claim: &claim2,
            signals: &signals2,
            stop: &stop2,
            clock: clock2.as_ref(),
            events: events2.as_ref(),
            handle: &handle,
        };
        run_attempt(&env, plan)
    })
    .await
    .map_err(|e| RunnerError::Thread { job: claim.job, why: e.to_string() })?;
    drop(heartbeat);
    let run = joined?;
    let cost = run.cost();
    let provenance =
        provenance_of(ctx, &run, threads, resumed_from, (run.db_s + setup_db_s, claim.claim_s, start_s));
    let end = AttemptEnd {
        provenance: serde_json::to_string(&provenance).expect("provenance serialises"),
        wall_s: started.elapsed().as_secs_f64(),
        // one thread per job (the default): that thread's CPU time; more: the process's,
        // which then includes the other jobs of this process
        cpu_s: if threads == 1 { run.cpu_s } else { process_cpu_seconds() - cpu0 },
        steps: cost.steps as i64,
        rejected: cost.rejected as i64,
        evals: cost.evals as i64,
    };
    let wall_s = end.wall_s;
    let job_end =
        record(store, &claim, run, &end, (signals.is_lost(), confirm.as_ref()), clock.now()).await?;
    if cfg.label_each {
        label_done(store, &job_end, claim.job, clock.now()).await;
    }
    match &job_end {
        JobEnd::Done(status) => ctx.events.on(&Event::Finished { job: claim.job, status: *status, wall_s }),
        JobEnd::Released { t } => ctx.events.on(&Event::Released { job: claim.job, t: *t }),
        JobEnd::LeaseLost => ctx.events.on(&Event::LeaseLost { job: claim.job }),
        JobEnd::Cancelled => ctx.events.on(&Event::Cancelled { job: claim.job }),
        JobEnd::Failed { error } => ctx.events.on(&Event::Failed { job: claim.job, error: error.clone() }),
        JobEnd::Confirming(first) => {
            ctx.events.on(&Event::Confirming { job: claim.job, first: first.clone() })
        }
    }
    Ok(job_end)
}

/// The provenance of an attempt: the code, the machine's choices, the run's settings and
/// the store's share of its time (`(db_s, claim_s, start_s)`).
fn provenance_of(
    ctx: &Context,
    run: &crate::attempt::AttemptRun,
    threads: usize,
    resumed_from_t: Option<f64>,
    (db_s, claim_s, start_s): (f64, f64, f64),
) -> Provenance {
    let spec_run = &run.sim.scene().spec().run;
    Provenance {
        code_version: ctx.code.version.clone(),
        commit: ctx.code.commit.clone(),
        dirty: ctx.code.dirty,
        rustc: ctx.code.rustc.clone(),
        binary_sha256: ctx.code.binary_sha256.clone(),
        cpu_features: sheet_core::kernel_target(),
        model_version: sheet_core::MODEL_VERSION,
        host: host(),
        threads,
        integrator: spec_run.integrator.name(),
        tol: spec_run.tol,
        dt: run.sim.stability().dt,
        kernels: format!("{:?}", spec_run.kernels).to_lowercase(),
        resumed_from_t,
        db_s,
        claim_s,
        start_s,
        batch_job: ctx.config.batch_job.clone(),
        stopped_by: matches!(run.outcome, sheet_core::Outcome::Stopped)
            .then(|| ctx.stop_cause.get().copied())
            .flatten(),
    }
}

/// A job that finished is labelled at once (a live view's diagram fills in); an error here
/// leaves it unlabelled, and the labelling after the queue ran empty (or `settle
/// classify`) reports it.
async fn label_done(store: &Store, end: &JobEnd, job: i64, now: f64) {
    if matches!(end, JobEnd::Done(_)) {
        let _ = crate::label::label_job(store, job, now).await;
    }
}

/// With `run.stop_when = "decided"` (a wall run): the samples stored before the resume
/// point, to replay the decision over (none for a fresh start); None otherwise.
async fn decide_from(
    store: &Store,
    claim: &Claim,
    spec: &SceneSpec,
    resume: &ResumePoint,
) -> Result<Option<Vec<crate::records::SampleRecord>>, RunnerError> {
    Ok(match (claim.stop_when_decided && spec.wall.is_some(), resume.checkpoint.is_some()) {
        (false, _) => None,
        (true, false) => Some(Vec::new()),
        (true, true) => Some(crate::label::samples_of(store, claim.job).await?),
    })
}

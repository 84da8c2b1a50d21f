//! The worker loop: claim a job, resume it from its newest valid checkpoint, run it with
//! periodic checkpoints and a heartbeat, and record its one result. Killing the process at
//! any moment loses at most the work since the last checkpoint.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result};
use queue::{AttemptEnd, Claim, JobResult, QueueError, SampleRow, Store};
use serde_json::{json, Map, Value};
use sheet_core::sim::Checkpoint;
use sheet_core::{Outcome, Sample, Scene, SceneSpec, Simulation};

/// Seconds since the Unix epoch.
pub fn now() -> f64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64())
}

/// How workers run.
#[derive(Debug, Clone)]
pub struct Config {
    /// Parallel jobs in this process.
    pub workers: usize,
    /// Threads per job.
    pub threads_per_job: usize,
    /// Only this campaign's jobs.
    pub campaign: Option<String>,
    /// Lease length, seconds (heartbeat every third of it).
    pub lease_s: f64,
    /// Overrides the campaigns' checkpoint interval.
    pub checkpoint_s: Option<f64>,
    /// Print a line per job event.
    pub verbose: bool,
}

/// The host name, for provenance.
pub fn host() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|_| "unknown".into())
}

/// utime + stime, in seconds (clock ticks of 100 Hz), of the whole process or of the
/// calling thread.
fn cpu_seconds_of(which: &str) -> f64 {
    std::fs::read_to_string(which)
        .ok()
        .and_then(|s| {
            let rest = s.rsplit_once(')')?.1.to_string();
            let f: Vec<&str> = rest.split_whitespace().collect();
            Some((f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?) / 100.0)
        })
        .unwrap_or(0.0)
}

fn cpu_seconds() -> f64 {
    cpu_seconds_of("/proc/self/stat")
}

fn thread_cpu_seconds() -> f64 {
    cpu_seconds_of("/proc/thread-self/stat")
}

/// A sample as a JSON object keyed like the CSV columns.
pub fn sample_json(s: &Sample) -> Value {
    let mut m = Map::new();
    for (k, v) in s.csv_header().into_iter().zip(s.csv_row()) {
        m.insert(k, json!(v + 0.0));
    }
    Value::Object(m)
}

/// The spec inside a job's canonical identity JSON.
pub fn spec_of(canonical: &str) -> Result<SceneSpec> {
    let v: Value = serde_json::from_str(canonical).context("job spec is not JSON")?;
    let scene = v.get("scene").cloned().context("job spec has no `scene`")?;
    serde_json::from_value(scene).context("job spec does not describe a scene")
}

/// Runs workers until no claimable work is left (or `stop` is set). Returns jobs finished.
pub async fn work(store: Store, cfg: Config, stop: Arc<AtomicBool>) -> Result<usize> {
    let mut handles = Vec::new();
    for w in 0..cfg.workers {
        let (store, cfg, stop) = (store.clone(), cfg.clone(), stop.clone());
        handles.push(tokio::spawn(async move { worker_loop(w, store, cfg, stop).await }));
    }
    let mut done = 0;
    let mut first_err = None;
    for h in handles {
        match h.await.context("worker task panicked")? {
            Ok(n) => done += n,
            Err(e) => {
                if first_err.is_none() {
                    first_err = Some(e);
                }
            }
        }
    }
    match first_err {
        Some(e) => Err(e),
        None => Ok(done),
    }
}

async fn runnable(store: &Store, campaign: Option<&str>) -> Result<bool> {
    let st = store.status(campaign).await?;
    Ok(st.states.iter().any(|(s, n)| (s == "queued" || s == "running") && *n > 0))
}

async fn worker_loop(w: usize, store: Store, cfg: Config, stop: Arc<AtomicBool>) -> Result<usize> {
    let name = format!("{}:{}:{w}", host(), std::process::id());
    let mut done = 0;
    while !stop.load(Ordering::SeqCst) {
        let claim = store
            .claim(&name, &host(), std::process::id(), cfg.campaign.as_deref(), now(), cfg.lease_s)
            .await?;
        match claim {
            Some(claim) => {
                if cfg.verbose {
                    eprintln!("worker {w}: job {} attempt {}", claim.job, claim.attempt_no);
                }
                if run_job(&store, &cfg, claim, &stop).await? {
                    done += 1;
                }
            }
            None => {
                if !runnable(&store, cfg.campaign.as_deref()).await? {
                    break;
                }
                // work held by others: wait for it to finish or for a lease to expire
                tokio::time::sleep(Duration::from_secs_f64((cfg.lease_s / 4.0).clamp(0.05, 2.0))).await;
            }
        }
    }
    Ok(done)
}

/// What the simulation thread hands back: outcome, simulation, unsaved samples, a store
/// error that stopped it, and the seconds spent writing checkpoints.
/// Last: CPU seconds of the simulation thread.
type SimRun = (Outcome, Simulation, Vec<SampleRow>, Option<String>, f64, f64);

/// Runs one claimed job; true when its result was recorded.
async fn run_job(store: &Store, cfg: &Config, claim: Claim, stop: &Arc<AtomicBool>) -> Result<bool> {
    let started = Instant::now();
    let cpu0 = cpu_seconds();
    let spec = match spec_of(&claim.spec).and_then(|s| Scene::check(&s).map(|_| s).map_err(Into::into)) {
        Ok(s) => s,
        Err(e) => {
            let end = AttemptEnd { provenance: "{}".into(), wall_s: 0.0, cpu_s: 0.0, steps: 0, rejected: 0 };
            store.fail(&claim, &format!("bad job spec: {e:#}"), &end, now()).await?;
            return Ok(false);
        }
    };
    let setup_start = Instant::now();
    let (ck, corrupt) = store.latest_checkpoint(claim.job).await?;
    for c in &corrupt {
        eprintln!("warning: {c}; skipped");
    }
    let checkpoint: Option<Checkpoint> = ck.as_ref().and_then(|c| match serde_json::from_slice(&c.data) {
        Ok(ck) => Some(ck),
        Err(e) => {
            eprintln!(
                "warning: checkpoint {} of job {} cannot be read ({e}); starting over",
                c.id, claim.job
            );
            None
        }
    });
    let from = checkpoint.as_ref().map_or(0, |c| c.samples as i64);
    let resumed_from = checkpoint.as_ref().map(|c| c.t);
    store.truncate_samples(&claim, from, checkpoint.as_ref().map(|c| c.t), now()).await?;
    let setup_db_s = setup_start.elapsed().as_secs_f64();

    let lost = Arc::new(AtomicBool::new(false));
    let progress_bits = Arc::new(AtomicU64::new(checkpoint.as_ref().map_or(0.0, |c| c.t).to_bits()));
    // heartbeat
    let hb = {
        let (store, claim, lost, progress_bits, lease) =
            (store.clone(), claim.clone(), lost.clone(), progress_bits.clone(), cfg.lease_s);
        tokio::spawn(async move {
            loop {
                tokio::time::sleep(Duration::from_secs_f64(lease / 3.0)).await;
                let t = f64::from_bits(progress_bits.load(Ordering::Relaxed));
                match store.heartbeat(&claim, now(), lease, t).await {
                    Ok(()) => {}
                    Err(QueueError::LeaseLost { .. }) => {
                        lost.store(true, Ordering::SeqCst);
                        break;
                    }
                    Err(e) => eprintln!("warning: heartbeat of job {} failed: {e}", claim.job),
                }
            }
        })
    };
    let interval = cfg.checkpoint_s.unwrap_or(claim.checkpoint_interval_s);
    let threads = cfg.threads_per_job;
    let handle = tokio::runtime::Handle::current();
    let (store2, claim2, stop2, lost2) = (store.clone(), claim.clone(), stop.clone(), lost.clone());
    let joined = tokio::task::spawn_blocking(move || -> Result<SimRun> {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
        pool.install(|| {
            let thread_cpu0 = thread_cpu_seconds();
            let scene = Scene::new(spec)?;
            let mut sim = match &checkpoint {
                Some(c) => Simulation::resume(scene, c)?,
                None => Simulation::new(scene)?,
            };
            let mut pending: Vec<SampleRow> = Vec::new();
            let mut last_ck = Instant::now();
            let mut store_error: Option<String> = None;
            let mut db_s = 0.0;
            let outcome = sim.run(&mut |sim, p| {
                if let Some(s) = sim.samples().last() {
                    pending.push(SampleRow {
                        idx: sim.samples_taken() as i64 - 1,
                        t: s.t,
                        data: sample_json(s).to_string(),
                    });
                }
                progress_bits.store(p.t.to_bits(), Ordering::Relaxed);
                if stop2.load(Ordering::SeqCst) || lost2.load(Ordering::SeqCst) {
                    return false;
                }
                if last_ck.elapsed().as_secs_f64() >= interval && p.t < p.t_end {
                    let db_start = Instant::now();
                    let ck = sim.checkpoint();
                    let data = serde_json::to_vec(&ck).expect("checkpoints serialise");
                    let written = handle.block_on(store2.checkpoint(
                        &claim2,
                        &pending,
                        ck.t,
                        ck.samples as i64,
                        &data,
                        now(),
                    ));
                    db_s += db_start.elapsed().as_secs_f64();
                    match written {
                        Ok(()) => pending.clear(),
                        Err(QueueError::LeaseLost { .. }) => {
                            lost2.store(true, Ordering::SeqCst);
                            return false;
                        }
                        Err(e) => {
                            store_error = Some(e.to_string());
                            return false;
                        }
                    }
                    last_ck = Instant::now();
                }
                true
            });
            Ok((outcome, sim, pending, store_error, db_s, thread_cpu_seconds() - thread_cpu0))
        })
    })
    .await
    .context("simulation thread panicked")?;
    hb.abort();
    let (outcome, sim, pending, store_error, ck_db_s, thread_cpu) = joined?;
    let db_s = ck_db_s + setup_db_s;
    let stats = sim.adaptive_stats().cloned().unwrap_or_default();
    let spec_run = &sim.scene().spec.run;
    let end = AttemptEnd {
        provenance: json!({
            "code_version": env!("CARGO_PKG_VERSION"),
            "model_version": sheet_core::MODEL_VERSION,
            "host": host(),
            "threads": threads,
            "integrator": spec_run.integrator.name(),
            "tol": spec_run.tol,
            "dt": sim.stability().dt,
            "kernels": format!("{:?}", spec_run.kernels).to_lowercase(),
            "resumed_from_t": resumed_from,
            "db_s": db_s,
        })
        .to_string(),
        wall_s: started.elapsed().as_secs_f64(),
        // one thread per job (the default): that thread's CPU time; more: the process's,
        // which then includes the other jobs of this process
        cpu_s: if threads == 1 { thread_cpu } else { cpu_seconds() - cpu0 },
        steps: sim.steps() as i64,
        rejected: (stats.rejected_error + stats.rejected_failure) as i64,
    };
    if lost.load(Ordering::SeqCst) {
        eprintln!("warning: lost the lease on job {}; another worker owns it now", claim.job);
        return Ok(false);
    }
    if let Some(e) = store_error {
        let _ = store.release(&claim, &end, now()).await;
        anyhow::bail!("cannot write to the database: {e}; job {} is back in the queue", claim.job);
    }
    let summary = |status: &str| {
        json!({
            "outcome": outcome,
            "status": status,
            "final": sim.samples().last().map(sample_json),
            "steps": sim.steps(),
            "evals": sim.evals(),
            "adaptive": sim.adaptive_stats(),
            "effects": sim.scene().effects(),
            "stability": sim.stability(),
            "final_positions": sim.positions(),
        })
        .to_string()
    };
    match &outcome {
        Outcome::Completed | Outcome::Failed { .. } => {
            let result = match &outcome {
                Outcome::Failed { kind, reason, t, .. } => JobResult {
                    status: "numerical".into(),
                    kind: Some(kind.to_string()),
                    reason: Some(reason.clone()),
                    t_reached: *t,
                    summary: summary("numerical"),
                },
                _ => JobResult {
                    status: "completed".into(),
                    kind: None,
                    reason: None,
                    t_reached: sim.time(),
                    summary: summary("completed"),
                },
            };
            match store.complete(&claim, &pending, &result, &end, now()).await {
                Ok(()) => Ok(true),
                Err(QueueError::LeaseLost { .. }) => {
                    eprintln!("warning: lost the lease on job {} before recording its result", claim.job);
                    Ok(false)
                }
                Err(e) => {
                    let _ = store.release(&claim, &end, now()).await;
                    Err(e).context(format!("cannot record the result of job {}", claim.job))
                }
            }
        }
        Outcome::Stopped => {
            // graceful stop: keep everything computed, give the job back
            let ck = sim.checkpoint();
            let data = serde_json::to_vec(&ck).expect("checkpoints serialise");
            store.checkpoint(&claim, &pending, ck.t, ck.samples as i64, &data, now()).await?;
            store.release(&claim, &end, now()).await?;
            eprintln!("job {} stopped at t = {:.3} and released; it resumes from there", claim.job, ck.t);
            Ok(false)
        }
    }
}

//! One attempt's simulation, on a blocking thread in a rayon pool of its own: resume or
//! start, run to t_end, store the samples with a checkpoint every `checkpoint_s` (of the
//! injected clock) and stop between samples when asked or when the lease is lost.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use queue::{Claim, NewCheckpoint, QueueError, SampleRow, Store};
use sheet_core::{Outcome, Scene, SceneSpec, Simulation};

use crate::clock::Clock;
use crate::decide::Decider;
use crate::error::RunnerError;
use crate::events::{Event, Events};
use crate::heartbeat::Signals;
use crate::provenance::thread_cpu_seconds;
use crate::records::{Cost, SampleRecord};
use crate::resume::ResumePoint;

/// What the attempt is to run, and how.
pub struct AttemptPlan {
    /// The job's scene.
    pub spec: SceneSpec,
    /// Where it starts.
    pub resume: ResumePoint,
    /// Threads of the velocity sums.
    pub threads: usize,
    /// Seconds (of the clock) between checkpoints.
    pub checkpoint_s: f64,
    /// Simulated time between frames (0: none).
    pub snapshot_dt: f64,
    /// With `run.stop_when = "decided"`: the samples stored before the resume point (none
    /// for a fresh start), from which the decision is replayed; None: run to t_end.
    pub decide_from: Option<Vec<SampleRecord>>,
}

/// What the simulation thread hands back.
pub struct AttemptRun {
    /// How the simulation ended (`Stopped` when asked to stop or the lease was lost).
    pub outcome: Outcome,
    /// The simulation, as it ended.
    pub sim: Simulation,
    /// Samples not yet stored.
    pub pending: Vec<SampleRow>,
    /// A store error that stopped the run (other than a lost lease).
    pub store_error: Option<QueueError>,
    /// Wall seconds spent writing checkpoints.
    pub db_s: f64,
    /// CPU seconds of the simulation thread.
    pub cpu_s: f64,
    /// The simulation's counters when the attempt started (for its cost).
    pub start: Cost,
    /// Why the run ended early, its label decided (`run.stop_when = "decided"`).
    pub decided: Option<String>,
}

impl AttemptRun {
    /// The work this attempt did.
    pub fn cost(&self) -> Cost {
        Cost::counters(&self.sim).since(&self.start)
    }
}

/// A sample as the store keeps it, with the frame taken at it, if any.
pub fn sample_row(
    idx: u64,
    s: &sheet_core::Sample,
    frame: Option<&[[f64; 3]]>,
    columns: &[String],
) -> SampleRow {
    let frame = frame.map(|x| x.iter().flatten().flat_map(|v| v.to_le_bytes()).collect());
    SampleRecord::of(s).to_row(idx as i64, columns, frame)
}

/// Whether sample `k` (of `total`, at times min(k dt, t_end)) is a frame: the first sample
/// at or after each multiple of `every`, and the last; none when `every` is 0. A function of
/// the index alone, so a resumed attempt takes the same frames.
pub fn is_frame(k: u64, total: u64, dt: f64, t_end: f64, every: f64) -> bool {
    if !(every > 0.0) {
        return false;
    }
    if k == 0 || k + 1 == total {
        return true;
    }
    let t = |k: u64| (k as f64 * dt).min(t_end);
    let slot = |t: f64| (t / every * (1.0 + 1e-12)).floor();
    slot(t(k)) > slot(t(k - 1))
}

/// Stores `pending` and a checkpoint of `sim` (fenced); clears `pending` when written.
pub(crate) async fn store_checkpoint(
    store: &Store,
    claim: &Claim,
    sim: &Simulation,
    pending: &mut Vec<SampleRow>,
    now: f64,
) -> Result<(), QueueError> {
    let ck = sim.checkpoint();
    let data = serde_json::to_vec(&ck).expect("checkpoints serialise");
    store
        .checkpoint(
            claim,
            pending,
            &NewCheckpoint { t: ck.t, samples_total: ck.samples as i64, data: &data },
            now,
        )
        .await?;
    pending.clear();
    Ok(())
}

/// What the simulation thread works with.
pub struct AttemptEnv<'a> {
    /// The store.
    pub store: &'a Store,
    /// The claim.
    pub claim: &'a Claim,
    /// The lease's flags.
    pub signals: &'a Signals,
    /// Set to stop between samples.
    pub stop: &'a AtomicBool,
    /// The clock of the checkpoint interval.
    pub clock: &'a dyn Clock,
    /// Where events go.
    pub events: &'a dyn Events,
    /// Runs the store's futures from this blocking thread.
    pub handle: &'a tokio::runtime::Handle,
}

/// Runs the attempt on the calling (blocking) thread.
pub fn run_attempt(env: &AttemptEnv<'_>, plan: AttemptPlan) -> Result<AttemptRun, RunnerError> {
    let AttemptEnv { store, claim, signals, stop, clock, events, handle } = *env;
    let thread_err = |why: String| RunnerError::Thread { job: claim.job, why };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(plan.threads)
        .build()
        .map_err(|e| thread_err(e.to_string()))?;
    pool.install(|| {
        let cpu0 = thread_cpu_seconds();
        let scene = Scene::new(plan.spec, sheet_core::Exec::threads(plan.threads))?;
        let mut sim = match &plan.resume.checkpoint {
            Some(c) => Simulation::resume(scene, c)?,
            None => Simulation::new(scene)?,
        };
        let start = Cost::counters(&sim);
        let mut pending: Vec<SampleRow> = Vec::new();
        let mut last_ck = clock.now();
        let mut store_error: Option<QueueError> = None;
        let mut db_s = 0.0;
        let (dt, t_end) = (sim.scene().spec().run.sample_dt, sim.scene().spec().run.t_end);
        let total = sim.total_samples();
        // the decision replayed over the stored samples, so that it falls where an
        // uninterrupted run's would
        let mut decided_before = None;
        let mut decider = plan.decide_from.and_then(|prior| {
            let mut d = Decider::new(sim.scene().spec(), total)?;
            prior.into_iter().for_each(|r| decided_before = d.push(r));
            Some(d)
        });
        let mut decided = None;
        // resumed from the checkpoint written where the run was decided (killed before its
        // result): decided there, as the uninterrupted run was, not one sample later
        if let Some(why) = decided_before.filter(|_| sim.time() < t_end) {
            return Ok(AttemptRun {
                outcome: sheet_core::Outcome::Stopped,
                sim,
                pending,
                store_error: None,
                db_s: 0.0,
                cpu_s: thread_cpu_seconds() - cpu0,
                start,
                decided: Some(why),
            });
        }
        let mut shown: Option<Instant> = None;
        let outcome = sim.run(&mut |sim, p| {
            if let Some(s) = sim.samples().last() {
                let k = sim.samples_taken() - 1;
                let frame = is_frame(k, total, dt, t_end, plan.snapshot_dt).then(|| sim.positions());
                pending.push(sample_row(k, s, frame, store.sample_columns()));
                if let Some(why) = decider.as_mut().and_then(|d| d.push(SampleRecord::of(s))) {
                    if p.t < p.t_end {
                        decided = Some(why);
                        return false;
                    }
                }
            }
            signals.set_progress(p.t);
            // for the eyes only (wall time never reaches the results)
            if shown.is_none_or(|i| i.elapsed().as_secs_f64() >= 1.0) {
                shown = Some(Instant::now());
                events.on(&Event::Progress { job: claim.job, t: p.t, t_end: p.t_end });
            }
            if stop.load(Ordering::SeqCst) || signals.is_lost() {
                return false;
            }
            let now = clock.now();
            if now - last_ck >= plan.checkpoint_s && p.t < p.t_end {
                let t0 = Instant::now();
                let written = handle.block_on(store_checkpoint(store, claim, sim, &mut pending, now));
                db_s += t0.elapsed().as_secs_f64();
                match written {
                    Ok(()) => {
                        last_ck = now;
                        events.on(&Event::Checkpointed { job: claim.job, t: p.t });
                    }
                    Err(QueueError::LeaseLost { .. }) => {
                        signals.set_lost();
                        return false;
                    }
                    Err(e) => {
                        store_error = Some(e);
                        return false;
                    }
                }
            }
            true
        });
        Ok(AttemptRun {
            outcome,
            sim,
            pending,
            store_error,
            db_s,
            cpu_s: thread_cpu_seconds() - cpu0,
            start,
            decided,
        })
    })
}

//! The end of an attempt, recorded: the one result (completed or a numerical outcome),
//! or the job given back after a graceful stop, or nothing when the lease was lost.

use queue::{AttemptEnd, Claim, JobResult, QueueError, ResultStatus, Store};
use sheet_core::Outcome;

use sweep::Confirm;

use crate::attempt::{store_checkpoint, AttemptRun};
use crate::confirm::{confirming_spec, in_doubt, FirstPass};
use crate::error::RunnerError;
use crate::records::{ResultRecord, SampleRecord, StoredResult};

/// The result kind of a run that ended early, its label decided (`run.stop_when =
/// "decided"`; status completed, t_reached the time it ended).
pub const DECIDED: &str = "decided";

/// How a claimed job's attempt ended.
#[derive(Debug, Clone, PartialEq)]
pub enum JobEnd {
    /// Its result is recorded.
    Done(ResultStatus),
    /// Given back after a graceful stop at simulated time `t` (no attempt used).
    Released {
        /// Simulated time reached.
        t: f64,
    },
    /// The lease was lost; another worker owns the job.
    LeaseLost,
    /// The job was cancelled while this attempt ran (nothing recorded but its cost).
    Cancelled,
    /// The attempt failed with an error of the worker (recorded in the store).
    Failed {
        /// The error.
        error: String,
    },
    /// Its label was in doubt (`run.confirm`): the job is queued again at the tighter
    /// tolerance, from t = 0.
    Confirming(FirstPass),
}

/// The result the store keeps for a run that ended (completed, decided early, or
/// numerical).
pub fn job_result(run: &AttemptRun) -> JobResult {
    job_result_ending(run, None)
}

/// As [`job_result`], with the run's last sample given where the attempt took none (one
/// resumed from a checkpoint at its very end: its last sample is already in the store).
fn job_result_ending(run: &AttemptRun, stored_last: Option<SampleRecord>) -> JobResult {
    let mut record = ResultRecord::of(&run.sim, &run.outcome);
    if record.final_sample.is_none() {
        record.final_sample = stored_last;
    }
    let summary = StoredResult { result: record, final_positions: run.sim.positions().to_vec() }.to_json();
    if let Some(why) = &run.decided {
        return JobResult {
            status: ResultStatus::Completed,
            kind: Some(DECIDED.into()),
            reason: Some(why.clone()),
            t_reached: run.sim.time(),
            summary,
        };
    }
    match &run.outcome {
        Outcome::Failed { kind, reason, t, .. } => JobResult {
            status: ResultStatus::Numerical,
            kind: Some(kind.to_string()),
            reason: Some(reason.clone()),
            t_reached: *t,
            summary,
        },
        _ => JobResult {
            status: ResultStatus::Completed,
            kind: None,
            reason: None,
            t_reached: run.sim.time(),
            summary,
        },
    }
}

/// Best effort after a failed write: gives the job back now if the store takes the
/// release (not when its server could not be reached at all: that would only wait again);
/// otherwise its lease expires and another worker resumes it.
async fn give_back(store: &Store, claim: &Claim, end: &AttemptEnd, now: f64, cause: &QueueError) -> bool {
    !matches!(cause, QueueError::Unreachable { .. }) && store.release(claim, end, now).await.is_ok()
}

/// Records the end of `claim`'s attempt. `lost` says the lease was lost while it ran;
/// `confirm`, the job's `run.confirm` while it is not yet confirmed.
pub async fn record(
    store: &Store,
    claim: &Claim,
    mut run: AttemptRun,
    end: &AttemptEnd,
    (lost, confirm): (bool, Option<&Confirm>),
    now: f64,
) -> Result<JobEnd, RunnerError> {
    if lost {
        return lease_lost(store, claim, end).await;
    }
    if let Some(cause) = run.store_error.take() {
        // best effort: if the store is writable enough, give the job back now; otherwise
        // its lease expires and another worker resumes it
        let released = give_back(store, claim, end, now, &cause).await;
        return Err(RunnerError::Unwritable { job: claim.job, released, cause });
    }
    if run.decided.is_some() || run.outcome == Outcome::Completed {
        // a checkpoint at the end first, from which `settle extend` continues the run (a
        // run that reached t_end, or ended early once decided), whenever it ended: without
        // it a run shorter than one checkpoint interval would start again from t = 0
        match store_checkpoint(store, claim, &run.sim, &mut run.pending, now).await {
            Ok(()) => {}
            Err(QueueError::LeaseLost { .. }) => return lease_lost(store, claim, end).await,
            Err(cause) => return Err(RunnerError::Unwritable { job: claim.job, released: false, cause }),
        }
        return complete(store, claim, &run, end, confirm, now).await;
    }
    match &run.outcome {
        Outcome::Completed | Outcome::Failed { .. } => complete(store, claim, &run, end, confirm, now).await,
        Outcome::Stopped => {
            // graceful stop: keep everything computed, give the job back
            let t = run.sim.time();
            match store_checkpoint(store, claim, &run.sim, &mut run.pending, now).await {
                Ok(()) => {}
                Err(QueueError::LeaseLost { .. }) => return lease_lost(store, claim, end).await,
                Err(cause) => return Err(RunnerError::Unwritable { job: claim.job, released: false, cause }),
            }
            match store.release(claim, end, now).await {
                Ok(()) => Ok(JobEnd::Released { t }),
                Err(QueueError::LeaseLost { .. }) => lease_lost(store, claim, end).await,
                Err(cause) => Err(RunnerError::Unwritable { job: claim.job, released: false, cause }),
            }
        }
    }
}

/// The result of `run` into the store, the job done; or, with `confirm` and its label in
/// doubt, the job queued again at the tighter tolerance.
async fn complete(
    store: &Store,
    claim: &Claim,
    run: &AttemptRun,
    end: &AttemptEnd,
    confirm: Option<&Confirm>,
    now: f64,
) -> Result<JobEnd, RunnerError> {
    // an attempt resumed from the checkpoint written at the run's end (the worker was
    // killed between that checkpoint and the result) takes no sample: the result's last
    // sample is the stored one, so that it equals the uninterrupted run's byte for byte
    // the store unreachable: the job given back for another try; a row that does not
    // decode: the same on every try, so the attempt fails with the reason
    let fail = async |error: String| match store.fail(claim, &error, end, now).await {
        Ok(()) => Ok(JobEnd::Failed { error }),
        Err(QueueError::LeaseLost { .. }) => lease_lost(store, claim, end).await,
        Err(cause) => Err(RunnerError::Unwritable { job: claim.job, released: false, cause }),
    };
    let stored = if run.sim.samples().is_empty() || confirm.is_some() {
        match crate::label::samples_of(store, claim.job).await {
            Ok(s) => Some(s),
            Err(e @ RunnerError::Store(_)) => {
                let cause =
                    QueueError::Query(format!("cannot read the stored samples of job {}: {e}", claim.job));
                let released = give_back(store, claim, end, now, &cause).await;
                return Err(RunnerError::Unwritable { job: claim.job, released, cause });
            }
            Err(e) => {
                return fail(format!("a stored sample of job {} does not decode: {e}", claim.job)).await
            }
        }
    } else {
        None
    };
    let stored_last =
        if run.sim.samples().is_empty() { stored.as_ref().and_then(|s| s.last().cloned()) } else { None };
    let result = job_result_ending(run, stored_last);
    if let (Some(c), Some(mut samples)) = (confirm, stored) {
        let columns = store.sample_columns();
        for row in &run.pending {
            match SampleRecord::from_row(row, columns, claim.job) {
                Ok(r) => samples.push(r),
                Err(e) => {
                    return fail(format!("run.confirm: a sample of this attempt does not decode: {e}")).await
                }
            }
        }
        let spec = run.sim.scene().spec();
        let numerical = crate::label::numerical_of(&result);
        let decision = in_doubt(spec, c, &samples, numerical, result.t_reached, claim.job).and_then(|d| {
            d.map(|first| confirming_spec(&claim.spec, spec, &first).map(|s| (first, s))).transpose()
        });
        let decision = match decision {
            Ok(d) => d,
            // a spec or series the confirmation cannot read fails the attempt, as a bad spec
            Err(e) => return fail(format!("run.confirm: {e}")).await,
        };
        if let Some((first, again)) = decision {
            return match store.requeue_confirming(claim, &again, end, now).await {
                Ok(()) => Ok(JobEnd::Confirming(first)),
                Err(QueueError::LeaseLost { .. }) => lease_lost(store, claim, end).await,
                Err(cause) => {
                    let released = give_back(store, claim, end, now, &cause).await;
                    Err(RunnerError::Unwritable { job: claim.job, released, cause })
                }
            };
        }
    }
    match store.complete(claim, &run.pending, &result, end, now).await {
        Ok(()) => Ok(JobEnd::Done(result.status)),
        Err(QueueError::LeaseLost { .. }) => lease_lost(store, claim, end).await,
        Err(cause) => {
            let released = give_back(store, claim, end, now, &cause).await;
            Err(RunnerError::Unwritable { job: claim.job, released, cause })
        }
    }
}

/// A lost lease: cancelled (the attempt row says so, and takes this attempt's cost) or
/// taken by another worker.
async fn lease_lost(store: &Store, claim: &Claim, end: &AttemptEnd) -> Result<JobEnd, RunnerError> {
    match store.cancelled_attempt(claim, end).await {
        Ok(true) => Ok(JobEnd::Cancelled),
        // the cost is only bookkeeping: a store error here loses nothing of the job
        Ok(false) | Err(_) => Ok(JobEnd::LeaseLost),
    }
}

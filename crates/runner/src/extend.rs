//! Extending finished runs to a later t_end from their last checkpoint, instead of
//! rerunning them: a run too short to decide (undetermined because d still trends) goes
//! on until it is decided.
//!
//! Identity rule: an extended job keeps its hash, the identity of the spec it was
//! submitted with, so resubmitting its campaign file finds it and computes nothing; its
//! stored spec and t_end become the extended ones, and the store keeps the t_end it was
//! submitted with (`jobs.extended_from`). Because sample times do not depend on t_end and
//! a resumed run equals an uninterrupted one, an extended job's samples and result are bit
//! for bit those of the same spec submitted with the later t_end (a test checks it).

use classify::{Phase, CLASSIFIER_VERSION};
use queue::Store;

use crate::error::RunnerError;
use crate::records::spec_of;

/// Which finished runs to extend.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Which {
    /// Runs labelled undetermined (by this classifier version).
    Undetermined,
    /// Every run that ended completed.
    All,
}

/// A job that was extended.
#[derive(Debug, Clone, PartialEq)]
pub struct Extended {
    /// Job id.
    pub job: i64,
    /// The t_end it had.
    pub from: f64,
    /// Where its next attempt starts: its newest checkpoint's t (its t_end for a run that
    /// ended with one), or `None` from t = 0 (a run of an earlier version that finished
    /// before its first checkpoint).
    pub resumes_at: Option<f64>,
}

/// Extends the chosen finished jobs of `campaign` to `t_end` (queued again; the caller
/// works them). Refuses, before changing anything, a t_end that is not a sample time of the
/// runs or a job whose current t_end is not one (its last sample would not be a sample of
/// the extended run). Jobs that already reach `t_end`, or ended on a numerical outcome, are
/// left alone.
pub async fn extend(
    store: &Store,
    campaign: &str,
    t_end: f64,
    which: Which,
    now: f64,
) -> Result<Vec<Extended>, RunnerError> {
    let bad = |why: String| RunnerError::Record { what: format!("--t-end {t_end}"), cause: why };
    if !(t_end.is_finite() && t_end > 0.0) {
        return Err(bad("must be a positive number".into()));
    }
    let undetermined: std::collections::BTreeSet<i64> = store
        .labels(Some(campaign), i64::from(CLASSIFIER_VERSION))
        .await?
        .into_iter()
        .filter(|l| l.label == Phase::Undetermined.as_str())
        .map(|l| l.job)
        .collect();
    let mut plan = Vec::new();
    for j in store.completed_jobs(campaign).await? {
        if j.t_end >= t_end || (which == Which::Undetermined && !undetermined.contains(&j.job)) {
            continue;
        }
        plan.push(planned(&j, t_end, &bad)?);
    }
    apply(store, plan, now).await
}

/// Continues the runs of `campaign` that ended early, their labels decided (`run.stop_when
/// = "decided"`), from their last checkpoints to `t_end`, or to their own t_end when None
/// (queued again; an extended run goes to its t_end). The same checks as `extend`.
pub async fn extend_decided(
    store: &Store,
    campaign: &str,
    t_end: Option<f64>,
    now: f64,
) -> Result<Vec<Extended>, RunnerError> {
    if let Some(t) = t_end.filter(|t| !(t.is_finite() && *t > 0.0)) {
        return Err(RunnerError::Record {
            what: format!("--t-end {t}"),
            cause: "must be a positive number".into(),
        });
    }
    let mut plan = Vec::new();
    for j in store.completed_jobs(campaign).await? {
        let to = t_end.unwrap_or(j.t_end);
        let bad = |why: String| RunnerError::Record { what: format!("--t-end {to}"), cause: why };
        if !j.decided || to < j.t_end {
            continue;
        }
        plan.push(planned(&j, to, &bad)?);
    }
    apply(store, plan, now).await
}

/// Extends the planned jobs: (job, its t_end, the spec with the new one, the new t_end).
async fn apply(
    store: &Store,
    plan: Vec<(i64, f64, String, f64)>,
    now: f64,
) -> Result<Vec<Extended>, RunnerError> {
    let mut out = Vec::new();
    for (job, from, spec, t_end) in plan {
        if store.extend(job, &spec, t_end, now).await? {
            let resumes_at = store.newest_checkpoint_t(job).await?;
            out.push(Extended { job, from, resumes_at });
        }
    }
    Ok(out)
}

/// The extension of completed job `j` to `t_end`: its spec with the new t_end, after the
/// checks that both end times are sample times of the run.
fn planned(
    j: &queue::CompletedJob,
    t_end: f64,
    bad: &dyn Fn(String) -> RunnerError,
) -> Result<(i64, f64, String, f64), RunnerError> {
    let mut doc: serde_json::Value = serde_json::from_str(&j.spec).map_err(|e| RunnerError::Record {
        what: format!("the spec of job {}", j.job),
        cause: e.to_string(),
    })?;
    let mut spec = spec_of(&j.spec)?;
    let dt = spec.run.sample_dt;
    let on_grid = |t: f64| ((t / dt) - (t / dt).round()).abs() < 1e-9 * (t / dt).max(1.0);
    if !on_grid(t_end) {
        return Err(bad(format!("not a multiple of job {}'s sample_dt = {dt}", j.job)));
    }
    if !on_grid(j.t_end) {
        return Err(RunnerError::Record {
            what: format!("job {}", j.job),
            cause: format!(
                "its t_end = {} is not a multiple of its sample_dt = {dt}, so its last sample is not a sample of a longer run; rerun it with the longer t_end instead",
                j.t_end
            ),
        });
    }
    spec.run.t_end = t_end;
    doc["scene"] = serde_json::to_value(&spec).map_err(|e| RunnerError::Record {
        what: format!("the spec of job {}", j.job),
        cause: e.to_string(),
    })?;
    Ok((j.job, j.t_end, doc.to_string(), t_end))
}

//! Two passes where a label is in doubt (`run.confirm = { tol, within }`): a wall run first
//! runs at its own `run.tol`; when it ends, its label is computed from its samples as the
//! labelling after the run would; one that is undetermined (a numerical outcome included)
//! or within a factor `within` of a threshold of the classifier ([`classify::wall_margin`])
//! is queued again from t = 0 with the scene at `confirm.tol`, and that run's samples,
//! result and label are the job's. Its spec then holds the confirming scene and, under
//! `confirmed`, what the first pass found (its tolerance, label, margin, t reached) instead
//! of `confirm`, so it is confirmed once. The decision depends on the samples alone, so an
//! attempt resumed from the first pass's final checkpoint decides the same.

use classify::{classify_wall, wall_margin, Phase};
use serde::{Deserialize, Serialize};
use sheet_core::SceneSpec;
use sweep::{Confirm, CONFIRMED_KEY, CONFIRM_KEY};

use crate::error::RunnerError;
use crate::label::{run_info, series_of};
use crate::records::SampleRecord;

/// What the first pass of a confirmed job found (its spec's `confirmed` key).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FirstPass {
    /// Its tolerance.
    pub tol: f64,
    /// The confirmation asked for.
    pub confirm: Confirm,
    /// Its label.
    pub label: String,
    /// Its margin in e-folds (`classify::wall_margin`; none: undetermined).
    pub margin: Option<f64>,
    /// The simulated time it reached.
    pub t_reached: f64,
}

impl FirstPass {
    /// Why it was in doubt, in words: "within a factor 1.84 of a threshold", or
    /// "undetermined or numerical".
    pub fn doubt(&self) -> String {
        self.margin.map_or("undetermined or numerical".into(), |m| {
            format!("within a factor {:.2} of a threshold", m.exp())
        })
    }
}

/// The `run.confirm` of a job's spec (its hash input), if it asks for one and is not yet
/// confirmed.
pub fn confirm_of(canonical: &str) -> Result<Option<Confirm>, RunnerError> {
    let bad = |cause: String| RunnerError::Record { what: "the job spec's `confirm`".into(), cause };
    let v: serde_json::Value = serde_json::from_str(canonical).map_err(|e| bad(e.to_string()))?;
    match v.get(CONFIRM_KEY) {
        None => Ok(None),
        Some(c) => serde_json::from_value(c.clone()).map(Some).map_err(|e| bad(e.to_string())),
    }
}

/// What the first pass of a job found, when it was confirmed.
pub fn first_pass_of(canonical: &str) -> Option<FirstPass> {
    let v: serde_json::Value = serde_json::from_str(canonical).ok()?;
    serde_json::from_value(v.get(CONFIRMED_KEY)?.clone()).ok()
}

/// The first pass's finding when its label is in doubt (to be confirmed), or None. The
/// label is the classifier's on `samples` with the run's numerical outcome, if any.
pub fn in_doubt(
    spec: &SceneSpec,
    confirm: &Confirm,
    samples: &[SampleRecord],
    numerical: Option<(String, String)>,
    t_reached: f64,
    job: i64,
) -> Result<Option<FirstPass>, RunnerError> {
    let Some(wall) = &spec.wall else { return Ok(None) };
    let series = series_of(samples, true, job)?;
    let label = classify_wall(&series, &run_info(spec, numerical));
    let margin = wall_margin(label.label, wall.alpha_deg == 0.0, |k| label.metrics.get(k).copied());
    let doubt = label.label == Phase::Undetermined || margin.is_none_or(|m| m < confirm.within.ln());
    Ok(doubt.then(|| FirstPass {
        tol: spec.run.tol,
        confirm: *confirm,
        label: label.label.as_str().to_string(),
        margin,
        t_reached,
    }))
}

/// The spec a job in doubt is queued again with: its scene (`spec`, the scene of
/// `canonical`) at `confirm.tol`, and its first pass under `confirmed` in place of `confirm`.
pub fn confirming_spec(canonical: &str, spec: &SceneSpec, first: &FirstPass) -> Result<String, RunnerError> {
    let bad = |cause: String| RunnerError::Record { what: "the job spec".into(), cause };
    let mut doc: serde_json::Value = serde_json::from_str(canonical).map_err(|e| bad(e.to_string()))?;
    let obj = doc.as_object_mut().ok_or_else(|| bad("not a JSON object".into()))?;
    let mut spec = spec.clone();
    spec.run.tol = first.confirm.tol;
    obj.remove(CONFIRM_KEY);
    obj.insert("scene".into(), serde_json::to_value(&spec).map_err(|e| bad(e.to_string()))?);
    obj.insert(CONFIRMED_KEY.into(), serde_json::to_value(first).map_err(|e| bad(e.to_string()))?);
    Ok(doc.to_string())
}

//! Labelling finished jobs from their stored time series (no simulation is rerun): the
//! records are decoded, the classifier picks the label, the label and its evidence go
//! back to the store under `CLASSIFIER_VERSION`.

use classify::{classify_free, classify_wall, Label, Phase, RunInfo, Series, CLASSIFIER_VERSION};
use queue::{JobResult, NewLabel, ResultRow, ResultStatus, Store};
use sheet_core::mesh::Mesh;

use crate::error::RunnerError;
use crate::records::{spec_of, SampleRecord, StoredResult};

/// The classifier's series of a run's samples; wall-only fields filled for wall runs only.
pub fn series_of(samples: &[SampleRecord], wall: bool, job: i64) -> Result<Series, RunnerError> {
    let mut s = Series::default();
    for r in samples {
        s.t.push(r.t);
        s.b.push(r.b);
        s.v_sed.push(r.v_sed);
        s.drift.push(r.drift);
        s.normal.push(r.normal());
        if wall {
            let (d, gap) = r.wall().map_err(|key| RunnerError::Record {
                what: format!("a sample of job {job} at t = {}", r.t),
                cause: format!("a wall run's sample has no `{key}`"),
            })?;
            s.d.push(d);
            s.min_wall_gap.push(gap);
        }
    }
    Ok(s)
}

/// What the classifier is told of a run of `spec`: the wall's repulsion range and tilt, the
/// resolution near the wall (the spacing of the points the fluid sees and their blob size,
/// refined with `sheet.quadrature`) and the numerical trouble it ended on, if any.
pub fn run_info(spec: &sheet_core::SceneSpec, numerical: Option<(String, String)>) -> RunInfo {
    RunInfo {
        d_lim: spec.wall.as_ref().map(|w| w.d_lim),
        alpha_deg: spec.wall.as_ref().map(|w| w.alpha_deg),
        numerical,
        l_min: Some(spec.sheet.fluid_spacing()),
        blob: Some(spec.sheet.fluid_blob()),
    }
}

/// The numerical trouble a result ended on (its kind and reason), for [`run_info`].
pub fn numerical_of(result: &JobResult) -> Option<(String, String)> {
    (result.status == ResultStatus::Numerical)
        .then(|| (result.kind.clone().unwrap_or_default(), result.reason.clone().unwrap_or_default()))
}

/// A job's stored samples, decoded, in order.
pub async fn samples_of(store: &Store, job: i64) -> Result<Vec<SampleRecord>, RunnerError> {
    let columns = store.sample_columns();
    store.samples(job).await?.iter().map(|s| SampleRecord::from_row(s, columns, job)).collect()
}

/// The label of one finished job from its result row, that row's decoded summary and its
/// samples.
pub fn label_of(
    row: &ResultRow,
    stored: &StoredResult,
    samples: &[SampleRecord],
) -> Result<Label, RunnerError> {
    let spec = spec_of(&row.spec)?;
    let wall = spec.wall.is_some();
    let series = series_of(samples, wall, row.job)?;
    let info = run_info(&spec, numerical_of(&row.result));
    if wall {
        return Ok(classify_wall(&series, &info));
    }
    let mesh = Mesh::of(&spec.sheet)?;
    let x = &stored.final_positions;
    if x.len() != mesh.nodes() {
        return Ok(Label {
            label: Phase::Undetermined,
            reason: format!("the result's final shape has {} nodes, the mesh {}", x.len(), mesh.nodes()),
            metrics: Default::default(),
            version: CLASSIFIER_VERSION,
        });
    }
    // free space: gravity along +x
    let shape = classify::FinalShape { positions: x, gravity: [1.0, 0.0, 0.0] };
    Ok(classify_free(&series, &info, &mesh.rest, &shape))
}

/// The row the store keeps for job `job`'s label `l` (its metrics as `metrics_json`).
pub fn new_label(job: i64, l: &Label) -> NewLabel {
    NewLabel { job, version: l.version as i64, label: l.label.as_str().to_string(), metrics: metrics_json(l) }
}

/// The metrics JSON the store keeps with a label: the classifier's numbers and its reason.
pub fn metrics_json(l: &Label) -> String {
    let mut m = serde_json::to_value(&l.metrics).unwrap_or_default();
    m["reason"] = l.reason.clone().into();
    m.to_string()
}

/// Labels every finished job (of a campaign) that has no label of this classifier version
/// (every one with `force`); returns how many. The labels are stored with the time `now`
/// gives when they are stored, after the pass (a live reader finds labels by the time they
/// were stored: a pass of minutes stamped with its start would hide them).
pub async fn label_jobs(
    store: &Store,
    campaign: Option<&str>,
    force: bool,
    now: impl Fn() -> f64,
) -> Result<usize, RunnerError> {
    let unlabelled = (!force).then_some(CLASSIFIER_VERSION as i64);
    let rows = store.results(campaign, unlabelled).await?;
    let mut labels = Vec::with_capacity(rows.len());
    for row in &rows {
        let samples = samples_of(store, row.job).await?;
        let stored = StoredResult::from_json(&row.result.summary, row.job)?;
        labels.push(new_label(row.job, &label_of(row, &stored, &samples)?));
    }
    store.put_labels(&labels, now()).await?;
    Ok(labels.len())
}

/// Labels one finished job (the worker does it as each job finishes, so that a live view
/// sees the phase diagram fill in); nothing when the job has no result.
pub async fn label_job(store: &Store, job: i64, now: f64) -> Result<bool, RunnerError> {
    let Some(row) = store.result_row(job).await? else { return Ok(false) };
    let samples = samples_of(store, job).await?;
    let stored = StoredResult::from_json(&row.result.summary, job)?;
    store.put_labels(&[new_label(job, &label_of(&row, &stored, &samples)?)], now).await?;
    Ok(true)
}

//! A stored label, decoded, and the order and number format of every table.

use classify::Phase;
use queue::LabelRow;

use crate::error::StudyError;

/// A stored label, decoded.
#[derive(Debug, Clone)]
pub struct Labelled {
    /// Job id.
    pub job: i64,
    /// Swept parameters.
    pub params: queue::Params,
    /// The phase.
    pub phase: Phase,
    /// The metrics that decided it (and `reason`).
    pub metrics: serde_json::Value,
}

impl Labelled {
    /// Decodes a stored label.
    pub fn decode(r: LabelRow) -> Result<Labelled, StudyError> {
        let phase =
            r.label.parse::<Phase>().map_err(|e| StudyError::Label { job: r.job, cause: e.to_string() })?;
        let metrics = serde_json::from_str(&r.metrics).map_err(|e| StudyError::Label {
            job: r.job,
            cause: format!("the label's metrics cannot be read: {e}"),
        })?;
        Ok(Labelled { job: r.job, params: r.params, phase, metrics })
    }

    /// A swept parameter.
    pub fn param(&self, name: &str) -> Option<f64> {
        self.params.get(name).copied()
    }

    /// A metric.
    pub fn metric(&self, name: &str) -> Option<f64> {
        self.metrics.get(name).and_then(serde_json::Value::as_f64)
    }

    /// The label's reason, as stored.
    pub fn reason(&self) -> &str {
        self.metrics.get("reason").and_then(serde_json::Value::as_str).unwrap_or("")
    }

    /// The reason as a table shows it: the criterion's name or the kind of outcome.
    pub fn short_reason(&self) -> String {
        let r = self.reason();
        if r.starts_with("APPROACH") {
            "still approaching".into()
        } else if let Some(rest) = r.strip_prefix("numerical outcome ") {
            format!("numerical: {}", rest.split(':').next().unwrap_or(rest))
        } else if r.starts_with("too short") {
            "too short".into()
        } else if r.starts_with("too few samples") {
            "too few samples".into()
        } else if r.starts_with("no criterion met") {
            "no criterion met".into()
        } else {
            r.split(':').next().unwrap_or(r).to_string()
        }
    }

    /// Whether the label's state is below the resolution near the wall
    /// (`classify::under_resolved`); false when the label does not record it.
    pub fn under_resolved(&self) -> bool {
        classify::under_resolved(self.metric(classify::metric::GAP_MIN_LMIN)) == Some(true)
    }

    /// Whether this is a wall run (it has a wall tilt).
    pub fn is_wall(&self) -> bool {
        self.param(sweep::axis::ALPHA_DEG).is_some()
    }
}

/// Decodes stored labels and orders them by their swept parameters (then job).
pub fn decode_all(rows: Vec<LabelRow>) -> Result<Vec<Labelled>, StudyError> {
    let mut out = rows.into_iter().map(Labelled::decode).collect::<Result<Vec<_>, _>>()?;
    out.sort_by(|a, b| by_params(&a.params, &b.params).then(a.job.cmp(&b.job)));
    Ok(out)
}

/// The order of tables: E_G, then alpha, d0, phi (a missing parameter first).
pub fn by_params(a: &queue::Params, b: &queue::Params) -> std::cmp::Ordering {
    let key = |p: &queue::Params| sweep::axis::ALL.map(|k| p.get(k).copied().unwrap_or(f64::NEG_INFINITY));
    key(a)
        .iter()
        .zip(key(b).iter())
        .map(|(x, y)| x.total_cmp(y))
        .find(|o| o.is_ne())
        .unwrap_or(std::cmp::Ordering::Equal)
}

/// A number as a table shows it: integers without a decimal point.
pub fn fmt(v: f64) -> String {
    if v == v.round() && v.abs() < 1e6 {
        format!("{v:.0}")
    } else {
        format!("{v}")
    }
}

/// `v` to `digits` significant digits, as short text (`1.414`, `45`, `0.0625`).
pub fn sig(v: f64, digits: i32) -> String {
    if v == 0.0 || !v.is_finite() {
        return fmt(v);
    }
    let decimals = (digits - 1 - v.abs().log10().floor() as i32).max(0) as usize;
    let t = format!("{v:.decimals$}");
    if t.contains('.') {
        t.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        t
    }
}

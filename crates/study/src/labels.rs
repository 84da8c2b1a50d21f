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
    pub metrics: Metrics,
}

/// A label's metrics, held compactly (a view of 10^5 labels held each as a JSON map of about
/// 20 entries took about 2.5 KB a label): the numbers by name, sorted, the names shared
/// between labels; the reason; any other value as JSON. [`Metrics::to_value`] gives back
/// the JSON map as stored, key for key and number for number.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Metrics {
    nums: Vec<(Name, f64)>,
    reason: Option<Box<str>>,
    other: Vec<(Name, serde_json::Value)>,
}

/// A metric's name: shared between the labels of a view (see [`intern`]).
type Name = std::borrow::Cow<'static, str>;

/// Distinct metric names shared at most: beyond them (a store with unbounded names) each
/// label keeps its own copy.
const INTERNED_MAX: usize = 1024;

/// The one copy of a metric name, kept for the life of the program (at most
/// [`INTERNED_MAX`] names; beyond that an owned copy).
fn intern(name: &str) -> Name {
    static NAMES: std::sync::Mutex<std::collections::BTreeSet<&'static str>> =
        std::sync::Mutex::new(std::collections::BTreeSet::new());
    let Ok(mut names) = NAMES.lock() else { return Name::Owned(name.to_string()) };
    if let Some(n) = names.get(name) {
        return Name::Borrowed(n);
    }
    if names.len() >= INTERNED_MAX {
        return Name::Owned(name.to_string());
    }
    let n: &'static str = Box::leak(name.to_string().into_boxed_str());
    names.insert(n);
    Name::Borrowed(n)
}

impl Metrics {
    /// Reads stored metrics (a JSON object).
    pub fn parse(text: &str) -> Result<Metrics, String> {
        let map: serde_json::Map<String, serde_json::Value> =
            serde_json::from_str(text).map_err(|e| e.to_string())?;
        Ok(Metrics::from_map(map))
    }

    /// From a JSON map: numbers stored as floating point become numbers, `reason` as text
    /// the reason, anything else (integers included, to write them back as they were) JSON.
    pub fn from_map(map: serde_json::Map<String, serde_json::Value>) -> Metrics {
        let mut m = Metrics::default();
        for (k, v) in map {
            match v {
                serde_json::Value::Number(n) if n.is_f64() => {
                    m.nums.push((intern(&k), n.as_f64().unwrap_or(f64::NAN)))
                }
                serde_json::Value::String(r) if k == "reason" => m.reason = Some(r.into_boxed_str()),
                v => m.other.push((intern(&k), v)),
            }
        }
        m.nums.sort_by(|a, b| a.0.cmp(&b.0));
        m.nums.shrink_to_fit();
        m.other.shrink_to_fit();
        m
    }

    /// A metric as a number (an integer too).
    pub fn get(&self, name: &str) -> Option<f64> {
        match self.nums.binary_search_by(|(k, _)| k.as_ref().cmp(name)) {
            Ok(i) => Some(self.nums[i].1),
            Err(_) => self.other.iter().find(|(k, _)| k == name).and_then(|(_, v)| v.as_f64()),
        }
    }

    /// The reason, when stored as text.
    pub fn reason(&self) -> Option<&str> {
        self.reason.as_deref()
    }

    /// The metrics as the JSON map they were read from.
    pub fn to_value(&self) -> serde_json::Value {
        let mut map = serde_json::Map::new();
        for (k, v) in &self.nums {
            map.insert(k.to_string(), serde_json::Value::from(*v));
        }
        if let Some(r) = &self.reason {
            map.insert("reason".into(), serde_json::Value::from(r.as_ref()));
        }
        for (k, v) in &self.other {
            map.insert(k.to_string(), v.clone());
        }
        serde_json::Value::Object(map)
    }
}

impl From<serde_json::Value> for Metrics {
    /// A JSON object's metrics (anything else has none).
    fn from(v: serde_json::Value) -> Metrics {
        match v {
            serde_json::Value::Object(map) => Metrics::from_map(map),
            _ => Metrics::default(),
        }
    }
}

impl std::fmt::Display for Metrics {
    /// The stored JSON text (keys in order).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.to_value())
    }
}

impl Labelled {
    /// Decodes a stored label.
    pub fn decode(r: LabelRow) -> Result<Labelled, StudyError> {
        let phase =
            r.label.parse::<Phase>().map_err(|e| StudyError::Label { job: r.job, cause: e.to_string() })?;
        let metrics = Metrics::parse(&r.metrics).map_err(|e| StudyError::Label {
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
        self.metrics.get(name)
    }

    /// The label's reason, as stored.
    pub fn reason(&self) -> &str {
        self.metrics.reason().unwrap_or("")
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
    sort_by_params(&mut out);
    Ok(out)
}

/// Orders labels as tables do (by [`by_params`], then job), each label's key computed once:
/// a comparison that looked its parameters up by name was most of `settle table`'s time at
/// 10^5 labels.
pub fn sort_by_params(labels: &mut Vec<Labelled>) {
    let mut keyed: Vec<(ParamsKey, Labelled)> =
        labels.drain(..).map(|l| (params_key(&l.params), l)).collect();
    keyed.sort_by(|a, b| cmp_keys(&a.0, &b.0).then(a.1.job.cmp(&b.1.job)));
    labels.extend(keyed.into_iter().map(|(_, l)| l));
}

/// The swept axes' values of a run, in the order of tables (a missing one as -inf).
type ParamsKey = [f64; sweep::axis::ALL.len()];

fn params_key(p: &queue::Params) -> ParamsKey {
    sweep::axis::ALL.map(|k| p.get(k).copied().unwrap_or(f64::NEG_INFINITY))
}

fn cmp_keys(a: &ParamsKey, b: &ParamsKey) -> std::cmp::Ordering {
    a.iter()
        .zip(b.iter())
        .map(|(x, y)| x.total_cmp(y))
        .find(|o| o.is_ne())
        .unwrap_or(std::cmp::Ordering::Equal)
}

/// The order of tables: E_G, then alpha, d0, phi (a missing parameter first).
pub fn by_params(a: &queue::Params, b: &queue::Params) -> std::cmp::Ordering {
    cmp_keys(&params_key(a), &params_key(b))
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

#[cfg(test)]
mod tests {
    use super::Metrics;

    /// The compact metrics give back the stored JSON text exactly (floating-point numbers,
    /// an integer kept an integer, the reason, a nested value), answer `get` for numbers
    /// and integers, and share their names between labels.
    #[test]
    fn metrics_are_held_compactly_and_written_back_as_stored() {
        let text = r#"{"b_mean":0.03577413993511481,"d_zero_crossings":2.0,"gap_min_lmin":97.8154725754645,"k":-1e-300,"reason":"ESCAPE: d grew by 0.903","steps":17,"window":[450.0,600.0]}"#;
        let m = Metrics::parse(text).unwrap();
        assert_eq!(m.to_string(), text);
        assert_eq!(m.get("b_mean"), Some(0.03577413993511481));
        assert_eq!(m.get("k"), Some(-1e-300));
        assert_eq!(m.get("steps"), Some(17.0));
        assert_eq!(m.get("window"), None);
        assert_eq!(m.get("absent"), None);
        assert_eq!(m.reason(), Some("ESCAPE: d grew by 0.903"));
        let other = Metrics::parse(r#"{"b_mean":1.5}"#).unwrap();
        assert!(std::ptr::eq(m.nums[0].0.as_ref(), other.nums[0].0.as_ref()), "one copy of a name");
        assert!(Metrics::parse("[1.0]").is_err());
        assert_eq!(Metrics::from(serde_json::json!({"d_s": 0.5})).get("d_s"), Some(0.5));
    }
}

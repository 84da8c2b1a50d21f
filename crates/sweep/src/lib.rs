//! sweep: campaign files (TOML) expanded into jobs in a fixed order, each with a canonical
//! spec and a content hash.
//!
//! A campaign is a base scene (the vocabulary of `settle simulate`), axes for E_G, alpha,
//! d0 and phi (lists, or linear or logarithmic ranges), run control, max attempts and a
//! priority. A job's identity is the SHA-256 of the canonical JSON of
//! `{"model_version": V, "scene": spec}` with every default filled in, keys sorted and
//! numbers written in their shortest round-trip form (so 8, 8.0 and 8.00 are one job); the
//! model version is bumped by hand when the physics changes. This crate knows nothing of
//! databases.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use serde_json::Value;
use sha2::{Digest, Sha256};
use sheet_core::scene::WallSpec;
use sheet_core::{Method, SceneSpec, MODEL_VERSION};
use thiserror::Error;

/// What is wrong with a campaign file; always names the file, and the key (with the line
/// when the parser knows it).
#[derive(Debug, Clone, PartialEq, Error)]
#[error("{file}: {message}")]
pub struct CampaignError {
    /// The campaign file.
    pub file: String,
    /// The problem, naming key, value and line.
    pub message: String,
}

/// An axis: a list of values, or a range.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Axis {
    /// Explicit values.
    List(Vec<f64>),
    /// `{ from, to, steps, scale = "linear" | "log" }`, both ends included.
    Range(Range),
}

/// A linear or logarithmic range with both ends included.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Range {
    /// First value.
    pub from: f64,
    /// Last value.
    pub to: f64,
    /// Number of values (>= 2, or 1 when from == to).
    pub steps: usize,
    /// `linear` (default) or `log`.
    #[serde(default)]
    pub scale: Scale,
}

/// Spacing of a range.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Scale {
    /// Evenly spaced.
    #[default]
    Linear,
    /// Evenly spaced in the logarithm.
    Log,
}

/// The swept parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Axes {
    /// Elasto-gravitational number.
    pub e_g: Option<Axis>,
    /// Wall tilt, degrees (needs a wall).
    pub alpha_deg: Option<Axis>,
    /// Initial wall-normal distance (needs a wall).
    pub d0: Option<Axis>,
    /// Initial orientation, degrees.
    pub phi_deg: Option<Axis>,
}

/// Run control shared by every job of a campaign (overrides the base scene's `[run]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct RunControl {
    /// Simulated end time.
    pub t_end: Option<f64>,
    /// Sampling interval.
    pub sample_dt: Option<f64>,
    /// Integrator.
    pub integrator: Option<Method>,
    /// Adaptive tolerance.
    pub tol: Option<f64>,
    /// Mesh nodes per side.
    pub n: Option<usize>,
    /// Seconds of wall time between checkpoints (not part of a job's identity).
    pub checkpoint_interval_s: Option<f64>,
}

/// A campaign file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CampaignFile {
    /// Campaign name (letters, digits, `-`, `_`).
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// The base scene.
    #[serde(default)]
    pub base: SceneSpec,
    /// The swept parameters.
    #[serde(default)]
    pub axes: Axes,
    /// Run control.
    #[serde(default)]
    pub run: RunControl,
    /// Attempts per job before it is failed (counted at claim).
    #[serde(default = "default_attempts")]
    pub max_attempts: u32,
    /// Higher runs first.
    #[serde(default)]
    pub priority: i64,
}

fn default_attempts() -> u32 {
    3
}

/// One job: its canonical spec, hash and swept parameter values.
#[derive(Debug, Clone, PartialEq)]
pub struct Job {
    /// Position in the expansion order.
    pub index: usize,
    /// The complete scene.
    pub spec: SceneSpec,
    /// Canonical JSON of the hash input.
    pub canonical: String,
    /// SHA-256 of `canonical`, hex.
    pub hash: String,
    /// Swept parameters by name (`e_g`, `alpha_deg`, `d0`, `phi_deg`), in that order.
    pub params: Vec<(&'static str, f64)>,
}

/// A parsed and validated campaign.
#[derive(Debug, Clone, PartialEq)]
pub struct Campaign {
    /// The file as parsed.
    pub file: CampaignFile,
    /// The file name it came from.
    pub path: String,
    /// Checkpoint interval in seconds (default 60).
    pub checkpoint_interval_s: f64,
    /// The jobs, in expansion order.
    pub jobs: Vec<Job>,
}

fn levenshtein(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut cur = vec![i + 1; b.len() + 1];
        for (j, cb) in b.iter().enumerate() {
            cur[j + 1] = (prev[j] + usize::from(ca != *cb)).min(prev[j + 1] + 1).min(cur[j] + 1);
        }
        prev = cur;
    }
    prev[b.len()]
}

/// Adds "did you mean" to serde's "unknown field `x`, expected one of `a`, `b`".
fn did_you_mean(message: &str) -> String {
    let Some(rest) = message.split("unknown field `").nth(1) else { return message.to_string() };
    let Some((field, expected)) = rest.split_once('`') else { return message.to_string() };
    let best = expected
        .split('`')
        .enumerate()
        .filter(|(i, _)| i % 2 == 1)
        .map(|(_, name)| {
            let prefix = name.starts_with(field) || field.starts_with(name);
            (if prefix { 0 } else { levenshtein(field, name) }, name)
        })
        .min();
    match best {
        Some((d, name)) if d <= 3 => format!("{message}\ndid you mean `{name}`?"),
        _ => message.to_string(),
    }
}

fn values(key: &str, axis: &Axis) -> Result<Vec<f64>, String> {
    let v = match axis {
        Axis::List(v) => v.clone(),
        Axis::Range(r) => {
            if r.steps == 0 || (r.steps == 1 && r.from != r.to) {
                return Err(format!(
                    "`axes.{key}`: steps = {} must be at least 2 (or 1 with from == to)",
                    r.steps
                ));
            }
            if r.steps > 10_000 {
                return Err(format!("`axes.{key}`: steps = {} is more than 10000", r.steps));
            }
            if r.scale == Scale::Log && !(r.from > 0.0 && r.to > 0.0) {
                return Err(format!(
                    "`axes.{key}`: a log range needs positive ends (from = {}, to = {})",
                    r.from, r.to
                ));
            }
            (0..r.steps)
                .map(|k| {
                    let u = if r.steps == 1 { 0.0 } else { k as f64 / (r.steps - 1) as f64 };
                    match r.scale {
                        Scale::Linear => r.from + u * (r.to - r.from),
                        Scale::Log => (r.from.ln() + u * (r.to.ln() - r.from.ln())).exp(),
                    }
                })
                .collect()
        }
    };
    if v.is_empty() {
        return Err(format!("`axes.{key}` is empty"));
    }
    if let Some(bad) = v.iter().find(|x| !x.is_finite()) {
        return Err(format!("`axes.{key}` has a non-finite value {bad}"));
    }
    Ok(v)
}

/// Canonical JSON: keys sorted (serde_json's map is ordered), numbers in shortest
/// round-trip form, -0 written as 0.
fn canonical(value: &Value) -> String {
    fn normalise(v: &Value) -> Value {
        match v {
            Value::Object(m) => Value::Object(m.iter().map(|(k, v)| (k.clone(), normalise(v))).collect()),
            Value::Array(a) => Value::Array(a.iter().map(normalise).collect()),
            Value::Number(n) => match n.as_f64() {
                Some(f) if n.is_f64() && f == 0.0 => Value::from(0.0),
                _ => v.clone(),
            },
            other => other.clone(),
        }
    }
    normalise(value).to_string()
}

/// The names of the swept parameters, as stored with each job and read by tables and
/// plots.
pub mod axis {
    /// Elasto-gravitational number.
    pub const E_G: &str = "e_g";
    /// Wall tilt, degrees.
    pub const ALPHA_DEG: &str = "alpha_deg";
    /// Initial wall-normal distance.
    pub const D0: &str = "d0";
    /// Initial orientation, degrees.
    pub const PHI_DEG: &str = "phi_deg";
    /// All, in expansion order (outermost first).
    pub const ALL: [&str; 4] = [E_G, ALPHA_DEG, D0, PHI_DEG];
}

/// The identity of a scene: canonical JSON of the hash input and its SHA-256.
pub fn identity(spec: &SceneSpec) -> (String, String) {
    let mut map = BTreeMap::new();
    map.insert("model_version", serde_json::json!(MODEL_VERSION));
    map.insert("scene", serde_json::to_value(spec).expect("scene specs serialise"));
    let text = canonical(&serde_json::to_value(map).expect("maps serialise"));
    let hash = Sha256::digest(text.as_bytes()).iter().map(|b| format!("{b:02x}")).collect();
    (text, hash)
}

impl Campaign {
    /// Parses, validates and expands a campaign file's text; `path` is used in errors.
    pub fn parse(path: &str, text: &str) -> Result<Campaign, CampaignError> {
        let err = |message: String| CampaignError { file: path.to_string(), message };
        let file: CampaignFile = toml::from_str(text).map_err(|e| err(did_you_mean(&e.to_string())))?;
        if file.name.is_empty()
            || !file.name.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        {
            return Err(err(format!("`name` = {:?}: use letters, digits, `-` and `_`", file.name)));
        }
        if file.max_attempts == 0 {
            return Err(err("`max_attempts` = 0: must be at least 1".into()));
        }
        let mut base = file.base.clone();
        let rc = &file.run;
        if let Some(v) = rc.t_end {
            base.run.t_end = v;
        }
        if let Some(v) = rc.sample_dt {
            base.run.sample_dt = v;
        }
        if let Some(v) = rc.integrator {
            base.run.integrator = v;
        }
        if let Some(v) = rc.tol {
            base.run.tol = v;
        }
        if let Some(v) = rc.n {
            base.sheet.n = v;
        }
        let checkpoint_interval_s = rc.checkpoint_interval_s.unwrap_or(60.0);
        if !(checkpoint_interval_s.is_finite() && checkpoint_interval_s > 0.0) {
            return Err(err(format!(
                "`run.checkpoint_interval_s` = {checkpoint_interval_s}: must be positive"
            )));
        }
        let axis = |key: &str, a: &Option<Axis>, default: f64| -> Result<Vec<f64>, CampaignError> {
            match a {
                Some(a) => values(key, a).map_err(err),
                None => Ok(vec![default]),
            }
        };
        let wall_default = base.wall.clone();
        let wants_wall = file.axes.alpha_deg.is_some() || file.axes.d0.is_some();
        if wants_wall && wall_default.is_none() {
            return Err(err(
                "`axes.alpha_deg` / `axes.d0` sweep a wall, but `[base.wall]` is absent (free space)".into(),
            ));
        }
        let w = wall_default.clone().unwrap_or_default();
        let e_g = axis(axis::E_G, &file.axes.e_g, base.sheet.e_g)?;
        let alpha = axis(axis::ALPHA_DEG, &file.axes.alpha_deg, w.alpha_deg)?;
        let d0 = axis(axis::D0, &file.axes.d0, w.d0)?;
        let phi = axis(axis::PHI_DEG, &file.axes.phi_deg, base.start.phi_deg)?;
        let mut jobs = Vec::new();
        for &eg in &e_g {
            for &al in &alpha {
                for &d in &d0 {
                    for &ph in &phi {
                        let mut spec = base.clone();
                        spec.sheet.e_g = eg;
                        spec.start.phi_deg = ph;
                        let mut params = vec![(axis::E_G, eg)];
                        if let Some(wall) = &wall_default {
                            spec.wall = Some(WallSpec { alpha_deg: al, d0: d, ..wall.clone() });
                            params.push((axis::ALPHA_DEG, al));
                            params.push((axis::D0, d));
                        }
                        params.push((axis::PHI_DEG, ph));
                        // building the scene checks every value, including the start geometry
                        sheet_core::Scene::check(&spec)
                            .map_err(|e| err(format!("job {} ({}): {e}", jobs.len(), describe(&params))))?;
                        let (canonical, hash) = identity(&spec);
                        jobs.push(Job { index: jobs.len(), spec, canonical, hash, params });
                    }
                }
            }
        }
        let mut seen = std::collections::HashSet::new();
        for j in &jobs {
            if !seen.insert(j.hash.clone()) {
                return Err(err(format!(
                    "job {} ({}) repeats an earlier grid point",
                    j.index,
                    describe(&j.params)
                )));
            }
        }
        Ok(Campaign { file, path: path.to_string(), checkpoint_interval_s, jobs })
    }
}

/// `e_g = 8, alpha_deg = 30, ...`
pub fn describe(params: &[(&str, f64)]) -> String {
    params.iter().map(|(k, v)| format!("{k} = {v}")).collect::<Vec<_>>().join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    const DEMO: &str = r#"
name = "t"
[base.sheet]
n = 5
[base.wall]
d0 = 1.5
[axes]
e_g = [1.0, 8.0]
alpha_deg = { from = 0, to = 60, steps = 3 }
d0 = [1.5, 3.0]
[run]
t_end = 1.0
"#;

    #[test]
    fn expands_in_a_fixed_order_with_unique_stable_hashes() {
        let c = Campaign::parse("t.toml", DEMO).unwrap();
        assert_eq!(c.jobs.len(), 2 * 3 * 2);
        assert_eq!(c.jobs[0].params, vec![("e_g", 1.0), ("alpha_deg", 0.0), ("d0", 1.5), ("phi_deg", 90.0)]);
        assert_eq!(
            c.jobs[11].params,
            vec![("e_g", 8.0), ("alpha_deg", 60.0), ("d0", 3.0), ("phi_deg", 90.0)]
        );
        let again = Campaign::parse("t.toml", DEMO).unwrap();
        assert_eq!(
            c.jobs.iter().map(|j| &j.hash).collect::<Vec<_>>(),
            again.jobs.iter().map(|j| &j.hash).collect::<Vec<_>>()
        );
        // 8 and 8.0 are the same number; a comment or reordering changes nothing
        let respelled =
            DEMO.replace("e_g = [1.0, 8.0]", "e_g = [1, 8] # the same").replace("n = 5", "n = 5\ne_g = 8.0");
        let r = Campaign::parse("t.toml", &respelled).unwrap();
        assert_eq!(r.jobs[0].hash, c.jobs[0].hash);
        assert_eq!(c.jobs[0].hash.len(), 64);
    }

    /// Every leaf of a scene spec's JSON, by path.
    fn leaves(v: &Value, path: String, out: &mut Vec<(String, Value)>) {
        match v {
            Value::Object(m) => {
                for (k, x) in m {
                    leaves(x, if path.is_empty() { k.clone() } else { format!("{path}.{k}") }, out);
                }
            }
            other => out.push((path, other.clone())),
        }
    }

    /// A different valid value for a leaf.
    fn changed(path: &str, v: &Value) -> Value {
        match v {
            Value::Bool(b) => Value::Bool(!b),
            Value::Number(n) if n.is_u64() => Value::from(n.as_u64().unwrap() + 1),
            Value::Number(n) => Value::from(n.as_f64().unwrap() * 2.0 + 0.125),
            Value::String(s) => Value::from(match (path, s.as_str()) {
                ("run.integrator", "rkc") => "bs23",
                ("run.integrator", _) => "rkc",
                ("run.kernels", "fast") => "reference",
                ("run.kernels", _) => "fast",
                ("run.dt", "paper") => "stable",
                ("run.dt", _) => "paper",
                (p, s) => panic!("no alternative for {p} = {s:?}: add one here"),
            }),
            other => panic!("{path}: unexpected leaf {other}"),
        }
    }

    #[test]
    fn identity_changes_with_every_physical_value_and_not_with_checkpoints() {
        let mut base = SceneSpec { wall: Some(WallSpec::default()), ..SceneSpec::default() };
        base.run.h_max = Some(0.25);
        let (_, hash) = identity(&base);
        let mut all = Vec::new();
        leaves(&serde_json::to_value(&base).unwrap(), String::new(), &mut all);
        // every key of the scene vocabulary, the wall's and the optional ones included
        assert!(all.len() >= 23, "only {} leaves: {all:?}", all.len());
        for (path, v) in &all {
            let mut spec = serde_json::to_value(&base).unwrap();
            let slot = path.split('.').fold(&mut spec, |x, k| &mut x[k]);
            *slot = changed(path, v);
            let other: SceneSpec = serde_json::from_value(spec).unwrap_or_else(|e| panic!("{path}: {e}"));
            assert_ne!(other, base, "{path}: the change did not reach the spec");
            assert_ne!(identity(&other).1, hash, "the identity ignores {path}");
        }
        // run control that is not physics does not move it
        let c = Campaign::parse("t.toml", DEMO).unwrap();
        let ck =
            Campaign::parse("t.toml", &DEMO.replace("t_end = 1.0", "t_end = 1.0\ncheckpoint_interval_s = 5"))
                .unwrap();
        assert_eq!(c.jobs[0].hash, ck.jobs[0].hash);
        assert!(c.jobs[0].canonical.contains("\"model_version\""));
    }

    /// One identity pinned: it may change only together with MODEL_VERSION (bump both in
    /// the same commit, and say so: every stored job's identity changes with it).
    #[test]
    fn a_pinned_identity_changes_only_with_the_model_version() {
        let c = Campaign::parse("t.toml", DEMO).unwrap();
        assert_eq!(
            (MODEL_VERSION, c.jobs[0].hash.as_str()),
            (3, "818fb8c9dc234487fbfa9cf85b6f6390ed76d2084561a9893e0d2c42e3218139"),
            "the identity of the first DEMO job changed: if results changed, bump MODEL_VERSION and re-pin"
        );
    }

    #[test]
    fn log_ranges() {
        let c = Campaign::parse(
            "t.toml",
            "name = \"l\"\n[axes]\ne_g = { from = 1, to = 100, steps = 3, scale = \"log\" }\n",
        )
        .unwrap();
        let v: Vec<f64> = c.jobs.iter().map(|j| j.params[0].1).collect();
        assert!((v[0] - 1.0).abs() < 1e-12 && (v[1] - 10.0).abs() < 1e-12 && (v[2] - 100.0).abs() < 1e-9);
    }

    fn error_of(text: &str) -> String {
        Campaign::parse("bad.toml", text).unwrap_err().to_string()
    }

    #[test]
    fn bad_files_name_file_line_and_key() {
        let e = error_of("name = \"x\"\n[axes]\ne_gg = [1.0]\n");
        assert!(
            e.starts_with("bad.toml:")
                && e.contains("e_gg")
                && e.contains("line 3")
                && e.contains("did you mean `e_g`"),
            "{e}"
        );
        let e = error_of("name = \"x\"\n[base.sheet]\nca = -1.0\n");
        assert!(e.contains("sheet.ca") && e.contains("-1"), "{e}");
        let e = error_of("name = \"x\"\n[axes]\nalpha_deg = [10.0]\n");
        assert!(e.contains("axes.alpha_deg"), "{e}");
        let e = error_of("name = \"x\"\n[base.wall]\n[axes]\nalpha_deg = [10.0, 95.0]\n");
        assert!(e.contains("wall.alpha_deg") && e.contains("95"), "{e}");
        let e = error_of("name = \"x\"\n[axes]\ne_g = { from = 1, to = 2, steps = 0 }\n");
        assert!(e.contains("axes.e_g") && e.contains("steps"), "{e}");
        let e = error_of("name = \"a b\"\n");
        assert!(e.contains("name"), "{e}");
        let e = error_of("name = \"x\"\nmax_attempts = 0\n");
        assert!(e.contains("max_attempts"), "{e}");
        let e = error_of("name = \"x\"\n[run]\nt_end = nan\n");
        assert!(e.contains("run.t_end"), "{e}");
        let e = error_of("name = \"x\"\n[axes]\ne_g = [1.0, 1.0]\n");
        assert!(e.contains("repeats"), "{e}");
    }
}

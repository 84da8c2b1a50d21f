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

// A library never prints: the binary does (ENGINEERING: only the binary prints).
#![deny(clippy::print_stdout, clippy::print_stderr, clippy::dbg_macro)]
#![warn(unreachable_pub)]

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use serde_json::Value;
use sha2::{Digest, Sha256};
use sheet_core::{Method, SceneSpec, MODEL_VERSION};
use thiserror::Error;

pub mod edit;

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

/// The swept parameters: any scene key (by its name, e.g. `d_lim`, or its path, e.g.
/// `wall.d_lim`) with a list of values or a range. Kept as written; see [`Campaign::parse`].
pub type Axes = BTreeMap<String, toml::Value>;

/// One axis, resolved: the scene key it sets and its values.
#[derive(Debug, Clone, PartialEq)]
pub struct SweptAxis {
    /// The key's name (its last part), as stored with each job.
    pub name: String,
    /// The key's path in the scene (`wall.d_lim`).
    pub path: &'static str,
    /// The values, as JSON (numbers, booleans or strings).
    pub values: Vec<Value>,
}

impl SweptAxis {
    /// The value stored with a job for `values[i]`: a number as it is, a boolean as 0 or 1,
    /// a string as its position in the axis's list.
    pub fn stored(&self, i: usize) -> f64 {
        match &self.values[i] {
            Value::Number(n) => n.as_f64().unwrap_or(f64::NAN),
            Value::Bool(b) => f64::from(u8::from(*b)),
            _ => i as f64,
        }
    }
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
    /// Simulated time between frames (node positions stored with the job; the first
    /// sample at or after each multiple, and the last). Default 10; 0 turns frames off.
    /// Not part of a job's identity.
    pub snapshot_dt: Option<f64>,
    /// When a run ends: `"end"` (default, at t_end) or `"decided"` (a wall run, once the
    /// classifier's label has held over a window as long as the classification window).
    /// Not part of a job's identity: the samples of a run that ended early are those of the
    /// full run up to there, and `settle extend --decided` continues it.
    pub stop_when: Option<StopWhen>,
    /// Two passes where a label is in doubt: every wall run first runs at `tol`; one whose
    /// label is undetermined, a numerical outcome, or within a factor `within` of a
    /// threshold of the classifier (`classify::wall_margin`) runs again from t = 0 at
    /// `confirm.tol`, and that run's samples and label are the job's. Part of a job's
    /// identity.
    pub confirm: Option<Confirm>,
}

/// `run.confirm = { tol = 1e-5, within = 2.0 }`: the tighter tolerance a label in doubt is
/// confirmed at, and how near a threshold (a factor, at least 1) counts as in doubt.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Confirm {
    /// The tolerance of the confirming run (below the job's `run.tol`).
    pub tol: f64,
    /// A label whose metrics lie within this factor of a threshold is confirmed (1: only
    /// undetermined and numerical ones).
    pub within: f64,
}

/// When a campaign's runs end (`run.stop_when`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum StopWhen {
    /// At t_end.
    #[default]
    End,
    /// Once decided (wall runs; free-space runs go to t_end).
    Decided,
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
    /// Runs of every grid point with perturbation seeds 1..=N (a `seed` axis).
    #[serde(default)]
    pub replicates: Option<u32>,
    /// Single grid points beyond the axes' product (`[[points]]`, as `settle refine`
    /// writes them): each a table with one value for every axis, by the axis's key.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub points: Vec<toml::Table>,
    /// Run control.
    #[serde(default)]
    pub run: RunControl,
    /// Attempts per job before it is failed (counted at claim).
    #[serde(default = "default_attempts")]
    pub max_attempts: u32,
    /// Higher runs first.
    #[serde(default)]
    pub priority: i64,
    /// Allow jobs with `wall.blakelet = "printed"` (the paper's printed sign, no slip
    /// violated: for comparing with the paper only). Refused without it.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub allow_printed_blakelet: bool,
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
    /// Swept parameters by name: `e_g`, `alpha_deg`, `d0` (wall scenes), `phi_deg` always,
    /// then every other axis in the campaign's order.
    pub params: Vec<(String, f64)>,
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
    /// Simulated time between frames (default 10; 0: no frames).
    pub snapshot_dt: f64,
    /// When its runs end.
    pub stop_when: StopWhen,
    /// The axes beyond E_G, alpha, d0 and phi, innermost last (sorted by path).
    pub extra_axes: Vec<SweptAxis>,
    /// `run.confirm`: labels in doubt run again at a tighter tolerance.
    pub confirm: Option<Confirm>,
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
pub fn did_you_mean(message: &str) -> String {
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

/// What an axis may be, for error messages.
const AXIS_FORMS: &str = "an axis is a list of values (`[1.0, 8.0, 40.0]`, `[true, false]`, `[\"alternating\", \"uniform\"]`) or a range (`{ from = 1, to = 100, steps = 5, scale = \"log\" }`, scale `linear` or `log`)";

/// The line (1-based) of `key = ...` in the `[axes]` table of a campaign file's text.
fn axis_line(text: &str, key: &str) -> Option<usize> {
    let mut in_axes = false;
    for (i, line) in text.lines().enumerate() {
        let l = line.trim();
        if l.starts_with('[') {
            in_axes = l.trim_start_matches('[').trim_end_matches(']').trim() == "axes";
        } else if in_axes {
            if let Some((k, _)) = l.split_once('=') {
                if k.trim().trim_matches('"') == key {
                    return Some(i + 1);
                }
            }
        }
    }
    None
}

/// Resolves an axis key (a name or a `table.key` path) to a scene key path; the error
/// lists the keys and suggests the nearest.
pub fn resolve(key: &str) -> Result<&'static str, String> {
    let keys = sheet_core::scene::SCENE_KEYS;
    if let Some(p) = keys.iter().find(|p| **p == key) {
        return Ok(p);
    }
    let by_name: Vec<&&str> = keys.iter().filter(|p| p.rsplit('.').next() == Some(key)).collect();
    if let [one] = by_name[..] {
        return Ok(one);
    }
    let names = keys.iter().map(|p| format!("`{}`", p.rsplit('.').next().unwrap_or(p))).collect::<Vec<_>>();
    Err(did_you_mean(&format!("`axes.{key}`: unknown field `{key}`, expected one of {}", names.join(", "))))
}

/// The values of an axis as JSON.
fn axis_values(key: &str, v: &toml::Value) -> Result<Vec<Value>, String> {
    let bad = || format!("`axes.{key}` = {v}: {AXIS_FORMS}");
    match v {
        toml::Value::Array(items) => {
            if items.is_empty() {
                return Err(format!("`axes.{key}` is empty"));
            }
            let json: Vec<Value> = items
                .iter()
                .map(|x| match x {
                    toml::Value::Integer(i) => Ok(Value::from(*i)),
                    toml::Value::Float(f) if f.is_finite() => Ok(Value::from(*f)),
                    toml::Value::Float(f) => Err(format!("`axes.{key}` has a non-finite value {f}")),
                    toml::Value::Boolean(b) => Ok(Value::from(*b)),
                    toml::Value::String(s) => Ok(Value::from(s.clone())),
                    _ => Err(bad()),
                })
                .collect::<Result<_, _>>()?;
            let kinds: std::collections::BTreeSet<u8> = json
                .iter()
                .map(|x| match x {
                    Value::Number(_) => 0,
                    Value::Bool(_) => 1,
                    _ => 2,
                })
                .collect();
            if kinds.len() > 1 {
                return Err(format!("`axes.{key}` mixes numbers, booleans and strings: {v}"));
            }
            Ok(json)
        }
        toml::Value::Table(_) => {
            let range: Range = v.clone().try_into().map_err(|e: toml::de::Error| {
                format!("`axes.{key}`: {}; {AXIS_FORMS}", did_you_mean(e.message()))
            })?;
            Ok(values(key, &Axis::Range(range))?.into_iter().map(Value::from).collect())
        }
        _ => Err(bad()),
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

/// The key of a job's spec (its hash input) that holds its `run.confirm`; once confirmed,
/// the spec holds the confirming scene and [`CONFIRMED_KEY`] instead.
pub const CONFIRM_KEY: &str = "confirm";
/// The key of a confirmed job's spec that records its first pass (tolerance, label, margin).
pub const CONFIRMED_KEY: &str = "confirmed";

/// The identity of a scene: canonical JSON of the hash input and its SHA-256.
pub fn identity(spec: &SceneSpec) -> (String, String) {
    identity_confirmed(spec, None)
}

/// The identity of a scene run with `run.confirm` (the same as [`identity`] without one):
/// the confirmation is a key of the hash input beside the scene, so a job confirmed in
/// doubt is a job of its own.
pub fn identity_confirmed(spec: &SceneSpec, confirm: Option<&Confirm>) -> (String, String) {
    let mut map = BTreeMap::new();
    map.insert("model_version", serde_json::json!(MODEL_VERSION));
    map.insert("scene", serde_json::to_value(spec).expect("scene specs serialise"));
    if let Some(c) = confirm {
        map.insert(CONFIRM_KEY, serde_json::to_value(c).expect("confirm settings serialise"));
    }
    let text = canonical(&serde_json::to_value(map).expect("maps serialise"));
    let hash = Sha256::digest(text.as_bytes()).iter().map(|b| format!("{b:02x}")).collect();
    (text, hash)
}

impl Campaign {
    /// Parses, validates and expands a campaign file's text; `path` is used in errors.
    pub fn parse(path: &str, text: &str) -> Result<Campaign, CampaignError> {
        let err = |message: String| CampaignError { file: path.to_string(), message };
        let file: CampaignFile = toml::from_str(text).map_err(|e| err(did_you_mean(&e.to_string())))?;
        let (base, checkpoint_interval_s, snapshot_dt) = validated(&file).map_err(err)?;
        let axes = swept_axes(&file, text, &base).map_err(err)?;
        let mut picks = grid_picks(&axes).map_err(err)?;
        for (pi, point) in file.points.iter().enumerate() {
            picks.push(point_pick(point, &axes).map_err(|m| err(format!("`points` entry {}: {m}", pi + 1)))?);
        }
        let jobs = expand(&base, &axes, &picks, file.run.confirm.as_ref()).map_err(err)?;
        if !file.allow_printed_blakelet {
            if let Some(job) = jobs.iter().find(|j| {
                j.spec.wall.as_ref().is_some_and(|w| w.blakelet == sheet_core::scene::BlakeletForm::Printed)
            }) {
                return Err(err(format!(
                    "`wall.blakelet` = \"printed\" (job {}, {}): the paper's printed sign of the potential dipole violates no slip on the wall; it is for comparing with the paper only: add `allow_printed_blakelet = true` at the top of the campaign to run it",
                    job.index + 1,
                    describe(&job.params)
                )));
            }
        }
        let extra_axes = axes.into_iter().filter(|a| !CLASSIC.contains(&a.path)).collect();
        let stop_when = file.run.stop_when.unwrap_or_default();
        let confirm = file.run.confirm;
        Ok(Campaign {
            file,
            path: path.to_string(),
            checkpoint_interval_s,
            snapshot_dt,
            stop_when,
            confirm,
            extra_axes,
            jobs,
        })
    }
}

impl CampaignFile {
    /// The base scene with the `[run]` section applied (what every job starts from before
    /// its axes' values), validated; the error names the key.
    pub fn base_scene(&self) -> Result<SceneSpec, String> {
        validated(self).map(|(base, _, _)| base)
    }
}

impl Campaign {
    /// How many jobs the campaign file's text expands to (the axes' product and the single
    /// points), and its base scene, without expanding it: what `settle run` checks before
    /// a large expansion. The errors are `parse`'s.
    pub fn count(path: &str, text: &str) -> Result<(usize, SceneSpec), CampaignError> {
        let err = |message: String| CampaignError { file: path.to_string(), message };
        let file: CampaignFile = toml::from_str(text).map_err(|e| err(did_you_mean(&e.to_string())))?;
        let (base, _, _) = validated(&file).map_err(err)?;
        let axes = swept_axes(&file, text, &base).map_err(err)?;
        let grid = axes.iter().try_fold(1usize, |n, a| n.checked_mul(a.values.len())).unwrap_or(usize::MAX);
        Ok((grid.saturating_add(file.points.len()), base))
    }
}

/// The classic axes' paths, outermost first: E_G, alpha, d0, phi.
const CLASSIC: [&str; 4] = ["sheet.e_g", "wall.alpha_deg", "wall.d0", "start.phi_deg"];

/// The campaign file's own checks, and its base scene with the `[run]` section applied (the
/// one home of `t_end`, `sample_dt`, `integrator`, `tol` and `n` in a campaign): the base,
/// the checkpoint interval and the frames' spacing.
fn validated(file: &CampaignFile) -> Result<(SceneSpec, f64, f64), String> {
    if file.name.is_empty()
        || file.name.starts_with('.')
        || !file.name.chars().all(|c| c.is_ascii_alphanumeric() || "-_.=".contains(c))
    {
        return Err(format!("`name` = {:?}: use letters, digits, `-`, `_`, `.` and `=`", file.name));
    }
    if file.max_attempts == 0 {
        return Err("`max_attempts` = 0: must be at least 1".into());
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
        return Err(format!("`run.checkpoint_interval_s` = {checkpoint_interval_s}: must be positive"));
    }
    let snapshot_dt = rc.snapshot_dt.unwrap_or(10.0);
    if !(snapshot_dt.is_finite() && snapshot_dt >= 0.0) {
        return Err(format!("`run.snapshot_dt` = {snapshot_dt}: must be 0 (no frames) or positive"));
    }
    // the base's values first (a NaN cannot travel through JSON to the jobs)
    base.validate().map_err(|e| format!("in the base scene: {e}"))?;
    if let Some(c) = &rc.confirm {
        if !(c.tol.is_finite() && c.tol > 0.0) {
            return Err(format!("`run.confirm.tol` = {}: must be a positive number", c.tol));
        }
        if !(c.within.is_finite() && c.within >= 1.0) {
            return Err(format!(
                "`run.confirm.within` = {}: must be a factor of at least 1 (1: confirm only undetermined and numerical labels)",
                c.within
            ));
        }
        if base.wall.is_none() {
            return Err(
                "`run.confirm`: only wall runs are confirmed (their labels' margins are the wall classifier's); `[base.wall]` is absent".into(),
            );
        }
        // the integrator (an axis can set it) and `confirm.tol` against `run.tol`: per job
    }
    Ok((base, checkpoint_interval_s, snapshot_dt))
}

/// The axes (with `replicates` as a seed axis), each resolved to its scene path once, in
/// their order: E_G, alpha, d0, phi (E_G outermost), then the others sorted by path.
fn swept_axes(file: &CampaignFile, text: &str, base: &SceneSpec) -> Result<Vec<SweptAxis>, String> {
    let mut axes: Vec<SweptAxis> = Vec::new();
    for (key, v) in &file.axes {
        let at = |m: String| match axis_line(text, key) {
            Some(line) => format!("line {line}: {m}"),
            None => m,
        };
        let path = resolve(key).map_err(at)?;
        if axes.iter().any(|a| a.path == path) {
            return Err(at(format!("`axes.{key}` sweeps `{path}`, which another axis already sweeps")));
        }
        let values = axis_values(key, v).map_err(at)?;
        let name = path.rsplit('.').next().unwrap_or(path).to_string();
        axes.push(SweptAxis { name, path, values });
    }
    if let Some(n) = file.replicates {
        if n == 0 {
            return Err("`replicates` = 0: must be at least 1".into());
        }
        if axes.iter().any(|a| a.path == "start.seed") {
            return Err("`replicates` and `axes.seed` both set the seeds: keep one".into());
        }
        axes.push(SweptAxis {
            name: "seed".into(),
            path: "start.seed",
            values: (1..=n).map(Value::from).collect(),
        });
    }
    if base.wall.is_none() {
        if let Some(a) = axes.iter().find(|a| a.path.starts_with("wall.")) {
            return Err(format!(
                "`axes.{}` sweeps the wall, but `[base.wall]` is absent (free space)",
                a.name
            ));
        }
    }
    let rank = |a: &SweptAxis| CLASSIC.iter().position(|c| *c == a.path).unwrap_or(CLASSIC.len());
    axes.sort_by(|a, b| rank(a).cmp(&rank(b)).then(a.path.cmp(b.path)));
    Ok(axes)
}

/// One axis value of a job: as written, and as stored (a string's or boolean's position).
type Pick = Vec<(Value, f64)>;

/// Each grid job's value for every axis (mixed-radix digits, the last axis fastest).
fn grid_picks(axes: &[SweptAxis]) -> Result<Vec<Pick>, String> {
    let total: usize = axes.iter().map(|a| a.values.len()).product();
    if total > 1_000_000 {
        return Err(format!("the axes make {total} jobs; at most 1000000"));
    }
    Ok((0..total)
        .map(|k| {
            let mut rest = k;
            let mut pick = vec![(Value::Null, 0.0); axes.len()];
            for (i, a) in axes.iter().enumerate().rev() {
                let j = rest % a.values.len();
                pick[i] = (a.values[j].clone(), a.stored(j));
                rest /= a.values.len();
            }
            pick
        })
        .collect())
}

/// A single point's value for every axis: exactly one per axis, and no other key.
fn point_pick(point: &toml::Table, axes: &[SweptAxis]) -> Result<Pick, String> {
    let mut pick = Vec::new();
    for a in axes {
        let given: Vec<(&String, &toml::Value)> =
            point.iter().filter(|(k, _)| resolve(k).ok() == Some(a.path)).collect();
        let [(key, v)] = given[..] else {
            return Err(format!("give exactly one value for the axis `{}`", a.name));
        };
        let value = match v {
            toml::Value::Integer(i) => Value::from(*i),
            toml::Value::Float(f) if f.is_finite() => Value::from(*f),
            toml::Value::Boolean(b) => Value::from(*b),
            toml::Value::String(s) => Value::from(s.clone()),
            other => return Err(format!("`{key}` = {other}: a point takes one number, boolean or string")),
        };
        let stored = match &value {
            Value::Number(n) => n.as_f64().unwrap_or(f64::NAN),
            _ => match a.values.iter().position(|x| *x == value) {
                Some(j) => a.stored(j),
                None => return Err(format!("`{key}` = {v}: not one of the axis's values")),
            },
        };
        pick.push((value, stored));
    }
    if let Some((k, _)) = point.iter().find(|(k, _)| !axes.iter().any(|a| resolve(k).ok() == Some(a.path))) {
        return Err(format!("`{k}` is not one of the campaign's axes"));
    }
    Ok(pick)
}

/// The jobs: each pick set in the base's JSON and read back as a scene (so an axis can
/// never reach a key the vocabulary does not have), checked completely, with its identity
/// and stored parameters; a job that repeats an earlier one is refused.
fn expand(
    base: &SceneSpec,
    axes: &[SweptAxis],
    picks: &[Pick],
    confirm: Option<&Confirm>,
) -> Result<Vec<Job>, String> {
    let base_json = serde_json::to_value(base).expect("scene specs serialise");
    let get = |path: &str| path.split('.').try_fold(&base_json, |v, k| v.get(k)).and_then(Value::as_f64);
    let mut jobs: Vec<Job> = Vec::new();
    for (k, pick) in picks.iter().enumerate() {
        let mut json = base_json.clone();
        for (a, (v, _)) in axes.iter().zip(pick) {
            let (table, leaf) = a.path.split_once('.').expect("scene keys are table.key");
            let mut value = v.clone();
            // an integral number for an integer key (n, seed)
            if matches!(leaf, "n" | "seed") {
                if let Some(f) = value.as_f64().filter(|f| f.fract() == 0.0 && *f >= 0.0) {
                    value = Value::from(f as u64);
                }
            }
            json[table][leaf] = value;
        }
        let spec: SceneSpec = serde_json::from_value(json).map_err(|e| {
            let what =
                axes.iter().zip(pick).map(|(a, (v, _))| format!("{} = {v}", a.name)).collect::<Vec<_>>();
            format!("job {k} ({}): {e}", what.join(", "))
        })?;
        let value_of = |path: &str| {
            axes.iter().zip(pick).find(|(a, _)| a.path == path).map(|(_, (_, x))| *x).or_else(|| get(path))
        };
        let mut params: Vec<(String, f64)> = Vec::new();
        params.push((axis::E_G.into(), value_of("sheet.e_g").unwrap_or(f64::NAN)));
        if base.wall.is_some() {
            params.push((axis::ALPHA_DEG.into(), value_of("wall.alpha_deg").unwrap_or(f64::NAN)));
            params.push((axis::D0.into(), value_of("wall.d0").unwrap_or(f64::NAN)));
        }
        params.push((axis::PHI_DEG.into(), value_of("start.phi_deg").unwrap_or(f64::NAN)));
        for (a, (_, x)) in axes.iter().zip(pick) {
            if !CLASSIC.contains(&a.path) {
                params.push((a.name.clone(), *x));
            }
        }
        // building the scene checks every value, including the start geometry
        sheet_core::Scene::check(&spec)
            .map_err(|e| format!("job {} ({}): {e}", jobs.len(), describe(&params)))?;
        if let Some(c) = confirm.filter(|_| spec.run.integrator.fixed().is_some()) {
            return Err(format!(
                "job {} ({}): `run.confirm` (tol = {}) needs an adaptive integrator; `{}` has a fixed step",
                jobs.len(),
                describe(&params),
                c.tol,
                spec.run.integrator.name()
            ));
        }
        if let Some(c) = confirm.filter(|c| !(c.tol < spec.run.tol)) {
            return Err(format!(
                "job {} ({}): `run.confirm.tol` = {} is not below its `run.tol` = {}",
                jobs.len(),
                describe(&params),
                c.tol,
                spec.run.tol
            ));
        }
        let (canonical, hash) = identity_confirmed(&spec, confirm);
        jobs.push(Job { index: jobs.len(), spec, canonical, hash, params });
    }
    let mut seen = std::collections::HashSet::new();
    for j in &jobs {
        if !seen.insert(j.hash.clone()) {
            return Err(format!("job {} ({}) repeats an earlier grid point", j.index, describe(&j.params)));
        }
    }
    Ok(jobs)
}

/// `e_g = 8, alpha_deg = 30, ...`
pub fn describe(params: &[(String, f64)]) -> String {
    params.iter().map(|(k, v)| format!("{k} = {v}")).collect::<Vec<_>>().join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;
    use sheet_core::scene::WallSpec;

    fn params(v: &[(&str, f64)]) -> Vec<(String, f64)> {
        v.iter().map(|(k, x)| (k.to_string(), *x)).collect()
    }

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
        assert_eq!(
            c.jobs[0].params,
            params(&[("e_g", 1.0), ("alpha_deg", 0.0), ("d0", 1.5), ("phi_deg", 90.0)])
        );
        assert_eq!(
            c.jobs[11].params,
            params(&[("e_g", 8.0), ("alpha_deg", 60.0), ("d0", 3.0), ("phi_deg", 90.0)])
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
        // the keys written only when not at their default
        for (path, change) in [
            (
                "sheet.diagonals",
                &(|s: &mut SceneSpec| s.sheet.diagonals = sheet_core::scene::Diagonals::Uniform)
                    as &dyn Fn(&mut SceneSpec),
            ),
            ("wall.repulsion", &|s: &mut SceneSpec| s.wall.as_mut().unwrap().repulsion = false),
            ("sheet.quadrature", &|s: &mut SceneSpec| s.sheet.quadrature = 2),
            ("start.phi_from", &|s: &mut SceneSpec| s.start.phi_from = sheet_core::scene::PhiFrom::Wall),
            ("run.preconditioner", &|s: &mut SceneSpec| {
                s.run.preconditioner = sheet_core::scene::Preconditioner::Dense
            }),
            ("run.far_field", &|s: &mut SceneSpec| s.run.far_field = sheet_core::scene::FarField::Patches),
            ("run.krylov", &|s: &mut SceneSpec| s.run.krylov = sheet_core::scene::Krylov::Gcro),
            ("wall.repulsion_on", &|s: &mut SceneSpec| {
                s.wall.as_mut().unwrap().repulsion_on = sheet_core::scene::RepulsionOn::Centre
            }),
            ("wall.blakelet", &|s: &mut SceneSpec| {
                s.wall.as_mut().unwrap().blakelet = sheet_core::scene::BlakeletForm::Printed
            }),
            ("start.perturbation_mode", &|s: &mut SceneSpec| {
                s.start.perturbation_mode = sheet_core::scene::PerturbationMode::Random3d
            }),
            ("run.far_order", &|s: &mut SceneSpec| {
                s.run.far_field = sheet_core::scene::FarField::Patches;
                s.run.far_order = Some(6);
            }),
        ] {
            let mut other = base.clone();
            change(&mut other);
            assert_ne!(identity(&other).1, hash, "the identity ignores {path}");
        }
        // the order of the patch far field is part of the identity too
        let mut patches = base.clone();
        patches.run.far_field = sheet_core::scene::FarField::Patches;
        let mut order = patches.clone();
        order.run.far_order = Some(6);
        assert_ne!(identity(&patches).1, identity(&order).1, "the identity ignores run.far_order");
        // every key of the vocabulary is covered above
        let covered: std::collections::BTreeSet<String> = all
            .iter()
            .map(|(p, _)| p.clone())
            .chain(
                [
                    "sheet.diagonals",
                    "sheet.quadrature",
                    "wall.repulsion",
                    "start.phi_from",
                    "run.preconditioner",
                    "run.krylov",
                    "run.far_field",
                    "run.far_order",
                    "wall.repulsion_on",
                    "wall.blakelet",
                    "start.perturbation_mode",
                ]
                .map(String::from),
            )
            .collect();
        let vocabulary: std::collections::BTreeSet<String> =
            sheet_core::scene::SCENE_KEYS.iter().map(|s| s.to_string()).collect();
        assert_eq!(covered, vocabulary);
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
            (5, "f278e546d70641db28b902408639462bbe4d3cc360ea4826e724c8c8bab55548"),
            "the identity of the first DEMO job changed: if results changed, bump MODEL_VERSION and re-pin"
        );
    }

    #[test]
    fn any_scene_key_is_an_axis_and_default_values_keep_their_identity() {
        let text = DEMO.replace(
            "d0 = [1.5, 3.0]",
            "d0 = [1.5, 3.0]\nd_lim = [0.1, 0.3]\n\"sheet.kb_ratio\" = [1.03]\ndiagonals = [\"alternating\", \"uniform\"]\nrepulsion = [true, false]\nphi_from = [\"gravity\", \"wall\"]\nn = [5, 7.0]",
        );
        let c = Campaign::parse("t.toml", &text).unwrap();
        let plain = Campaign::parse("t.toml", DEMO).unwrap();
        assert_eq!(c.jobs.len(), plain.jobs.len() * 2 * 2 * 2 * 2 * 2);
        let names: Vec<&str> = c.jobs[0].params.iter().map(|p| p.0.as_str()).collect();
        assert_eq!(
            names,
            [
                "e_g",
                "alpha_deg",
                "d0",
                "phi_deg",
                "diagonals",
                "kb_ratio",
                "n",
                "phi_from",
                "d_lim",
                "repulsion"
            ]
        );
        // the jobs whose extra values are the defaults are the plain campaign's jobs
        let defaults: Vec<&Job> = c
            .jobs
            .iter()
            .filter(|j| {
                j.params[4..]
                    == params(&[
                        ("diagonals", 0.0),
                        ("kb_ratio", 1.03),
                        ("n", 5.0),
                        ("phi_from", 0.0),
                        ("d_lim", 0.1),
                        ("repulsion", 1.0),
                    ])
            })
            .collect();
        assert_eq!(
            defaults.iter().map(|j| &j.hash).collect::<Vec<_>>(),
            plain.jobs.iter().map(|j| &j.hash).collect::<Vec<_>>()
        );
        // each extra value is in the spec
        let last = c.jobs.last().unwrap();
        let w = last.spec.wall.as_ref().unwrap();
        assert_eq!((w.d_lim, w.repulsion, last.spec.sheet.n), (0.3, false, 7));
        assert_eq!(last.spec.sheet.diagonals, sheet_core::scene::Diagonals::Uniform);
        assert_eq!(last.spec.start.phi_from, sheet_core::scene::PhiFrom::Wall);
        let hashes: std::collections::HashSet<_> = c.jobs.iter().map(|j| &j.hash).collect();
        assert_eq!(hashes.len(), c.jobs.len(), "every value of every axis is its own job");
    }

    /// The hypotheses' keys as axes: their defaults keep the plain jobs' identities; the
    /// printed Blakelet is refused unless the campaign allows it, and `with_axis` (what
    /// `settle study sensitivity --vary blakelet=printed` writes) allows it.
    #[test]
    fn the_hypotheses_keys_sweep_and_the_printed_kernel_needs_its_permission() {
        let plain = Campaign::parse("t.toml", DEMO).unwrap();
        let text = DEMO.replace(
            "d0 = [1.5, 3.0]",
            "d0 = [1.5, 3.0]\ndiagonals = [\"union-jack\", \"rows\", \"columns\"]\nperturbation_mode = [\"normal\", \"random3d\"]\nrepulsion_on = [\"nodes\", \"centre\"]",
        );
        let c = Campaign::parse("t.toml", &text).unwrap();
        assert_eq!(c.jobs.len(), plain.jobs.len() * 12);
        let defaults: Vec<&String> =
            c.jobs.iter().filter(|j| j.params[4..].iter().all(|p| p.1 == 0.0)).map(|j| &j.hash).collect();
        assert_eq!(defaults, plain.jobs.iter().map(|j| &j.hash).collect::<Vec<_>>());
        let printed =
            DEMO.replace("d0 = [1.5, 3.0]", "d0 = [1.5, 3.0]\nblakelet = [\"regularized\", \"printed\"]");
        let e = Campaign::parse("t.toml", &printed).unwrap_err().to_string();
        assert!(
            e.contains("t.toml")
                && e.contains("wall.blakelet")
                && e.contains("allow_printed_blakelet = true"),
            "{e}"
        );
        let allowed = format!("allow_printed_blakelet = true\n{printed}");
        let c = Campaign::parse("t.toml", &allowed).unwrap();
        assert_eq!(c.jobs.len(), plain.jobs.len() * 2);
        let variant = edit::with_axis(
            "t.toml",
            DEMO,
            "demo.blakelet=printed",
            "blakelet",
            &toml::Value::from("printed"),
        )
        .unwrap();
        let v = Campaign::parse("v.toml", &variant).unwrap();
        assert!(v.file.allow_printed_blakelet);
        assert!(v
            .jobs
            .iter()
            .all(|j| j.spec.wall.as_ref().unwrap().blakelet == sheet_core::scene::BlakeletForm::Printed));
    }

    #[test]
    fn single_points_add_jobs_beyond_the_grid_with_the_same_identity_rules() {
        let with = |points: &str| Campaign::parse("t.toml", &format!("{DEMO}{points}"));
        let c = with("[[points]]\ne_g = 2.83\nalpha_deg = 30\nd0 = 1.5\n").unwrap();
        assert_eq!(c.jobs.len(), 12 + 1);
        assert_eq!(
            c.jobs[12].params,
            params(&[("e_g", 2.83), ("alpha_deg", 30.0), ("d0", 1.5), ("phi_deg", 90.0)])
        );
        // the same scene reached by the grid has the same hash
        let grid =
            Campaign::parse("t.toml", &DEMO.replace("e_g = [1.0, 8.0]", "e_g = [1.0, 2.83, 8.0]")).unwrap();
        assert!(grid.jobs.iter().any(|j| j.hash == c.jobs[12].hash));
        let e = with("[[points]]\ne_g = 2.83\nalpha_deg = 30\n").unwrap_err().to_string();
        assert!(e.contains("`points` entry 1") && e.contains("`d0`"), "{e}");
        let e =
            with("[[points]]\ne_g = 2.83\nalpha_deg = 30\nd0 = 1.5\nd_lim = 0.2\n").unwrap_err().to_string();
        assert!(e.contains("`d_lim` is not one of the campaign's axes"), "{e}");
        let e = with("[[points]]\ne_g = 8.0\nalpha_deg = 30\nd0 = 1.5\n").unwrap_err().to_string();
        assert!(e.contains("repeats an earlier grid point"), "{e}");
        let e = with("[[points]]\ne_g = -1.0\nalpha_deg = 30\nd0 = 1.5\n").unwrap_err().to_string();
        assert!(e.contains("e_g"), "{e}");
    }

    #[test]
    fn replicates_run_each_cell_with_several_seeds() {
        let c =
            Campaign::parse("t.toml", &DEMO.replace("name = \"t\"", "name = \"t\"\nreplicates = 3")).unwrap();
        assert_eq!(c.jobs.len(), 12 * 3);
        let seeds: Vec<f64> = c.jobs[..3].iter().map(|j| j.params.last().unwrap().1).collect();
        assert_eq!(seeds, [1.0, 2.0, 3.0]);
        assert_eq!(c.jobs[2].spec.start.seed, 3);
        assert_eq!(c.extra_axes.len(), 1);
        let e = error_of(
            &DEMO
                .replace("name = \"t\"", "name = \"t\"\nreplicates = 2")
                .replace("d0 = [1.5, 3.0]", "d0 = [1.5, 3.0]\nseed = [1, 2]"),
        );
        assert!(e.contains("replicates") && e.contains("seed"), "{e}");
    }

    #[test]
    fn bad_axes_say_what_an_axis_may_be() {
        let e = error_of("name = \"x\"\n[base.wall]\n[axes]\nalpha_deg = 30\n");
        assert!(
            e.contains("line 4") && e.contains("axes.alpha_deg") && e.contains("a list of values"),
            "{e}"
        );
        let e = error_of("name = \"x\"\n[axes]\ne_g = { from = 1, to = 10, step = 3 }\n");
        assert!(e.contains("axes.e_g") && e.contains("did you mean `steps`"), "{e}");
        let e = error_of(
            "name = \"x\"\n[axes]\ne_g = { from = 1, to = 10, steps = 3, scale = \"logarithmic\" }\n",
        );
        assert!(e.contains("axes.e_g") && e.contains("log"), "{e}");
        let e = error_of("name = \"x\"\n[axes]\ne_g = [1.0, \"two\"]\n");
        assert!(e.contains("mixes"), "{e}");
        let e = error_of("name = \"x\"\n[axes]\nd_lim = [0.1]\n");
        assert!(e.contains("axes.d_lim") && e.contains("[base.wall]"), "{e}");
        let e = error_of("name = \"x\"\n[axes]\nkbratio = [1.0]\n");
        assert!(e.contains("line 3") && e.contains("did you mean `kb_ratio`"), "{e}");
        let e = error_of("name = \"x\"\n[axes]\ne_g = [8.0]\n\"sheet.e_g\" = [9.0]\n");
        assert!(e.contains("already"), "{e}");
    }

    /// `run.confirm`: part of the identity (a job with it is another job), its bad values
    /// named by key and value.
    #[test]
    fn confirm_is_part_of_the_identity_and_its_bad_values_are_named() {
        let wall =
            "name = \"w\"\n[base.wall]\n[axes]\ne_g = [1.0, 8.0]\n[run]\nintegrator = \"rosw\"\ntol = 1e-4\n";
        let plain = Campaign::parse("w.toml", wall).unwrap();
        let text = format!("{wall}confirm = {{ tol = 1e-5, within = 2.0 }}\n");
        let c = Campaign::parse("w.toml", &text).unwrap();
        assert_eq!(c.confirm, Some(Confirm { tol: 1e-5, within: 2.0 }));
        for (a, b) in plain.jobs.iter().zip(&c.jobs) {
            assert_eq!(a.spec, b.spec, "the scene is the same");
            assert_ne!(a.hash, b.hash, "the confirmation is part of the identity");
            assert_eq!(identity(&a.spec).1, a.hash, "without it the identity is the scene's");
            assert!(b.canonical.contains("\"confirm\":{\"tol\":0.00001,\"within\":2.0}"), "{}", b.canonical);
        }
        let e = error_of(&text.replace("within = 2.0", "within = 0.5"));
        assert!(e.contains("run.confirm.within") && e.contains("0.5"), "{e}");
        let e = error_of(&text.replace("tol = 1e-5,", "tol = -1e-5,"));
        assert!(e.contains("run.confirm.tol") && e.contains("-0.00001"), "{e}");
        let e = error_of(&text.replace("tol = 1e-5,", "tol = 1e-3,"));
        assert!(e.contains("run.confirm.tol") && e.contains("0.001") && e.contains("not below"), "{e}");
        let e = error_of(&text.replace("within = 2.0", "near = 2.0"));
        assert!(e.contains("near") && e.contains("within"), "{e}");
        let e = error_of(&text.replace("integrator = \"rosw\"", "integrator = \"euler\""));
        assert!(e.contains("run.confirm") && e.contains("euler"), "{e}");
        let e = error_of(&text.replace("[base.wall]\n", ""));
        assert!(e.contains("run.confirm") && e.contains("[base.wall]"), "{e}");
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

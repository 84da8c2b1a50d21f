//! The results schema, once: a sample, a result and the cost of an attempt as serde
//! structs. The worker writes them, `settle simulate` writes the same names, and every
//! reader (labelling, tables, plots) decodes them; a missing key is an error, never a NaN.
//! The SQL views in `migrations/` read some of these keys with `json_extract`: a test
//! checks that every path they read is a field here.
//!
//! A stored value that was NaN is written as JSON `null` (serde_json's rule) and read back
//! as NaN.

use serde::{Deserialize, Deserializer, Serialize};
use sheet_core::integrate::AdaptiveStats;
use sheet_core::{Outcome, Sample, SceneSpec, Stability};

use crate::error::RunnerError;

fn nan() -> f64 {
    f64::NAN
}

fn nan_if_null<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// A value of a sample's column: always there, or only in some scenes.
trait Column: Sized {
    fn push(&self, name: &'static str, out: &mut Vec<(&'static str, f64)>);
    /// The value from a stored column: `None` when the store has no such column (or
    /// key), `Some(None)` when it holds NULL (NaN, or absent in this scene).
    fn take(stored: Option<Option<f64>>, name: &'static str) -> Result<Self, &'static str>;
}

impl Column for f64 {
    fn push(&self, name: &'static str, out: &mut Vec<(&'static str, f64)>) {
        out.push((name, *self));
    }
    fn take(stored: Option<Option<f64>>, name: &'static str) -> Result<Self, &'static str> {
        stored.map(|v| v.unwrap_or(f64::NAN)).ok_or(name)
    }
}

impl Column for Option<f64> {
    fn push(&self, name: &'static str, out: &mut Vec<(&'static str, f64)>) {
        if let Some(v) = self {
            out.push((name, *v));
        }
    }
    fn take(stored: Option<Option<f64>>, _: &'static str) -> Result<Self, &'static str> {
        Ok(stored.flatten())
    }
}

macro_rules! sample_record {
    ($( $(#[$doc:meta])* $name:ident : $ty:ty $([$($attr:tt)*])? ),+ $(,)?) => {
        /// One sample of the observables, keyed like the columns of `samples.csv` (the
        /// names are the field names, in this order). Wall-only and term-only columns are
        /// absent where the scene has no wall or no such term.
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        pub struct SampleRecord {
            $( $(#[$doc])* $(#[serde($($attr)*)])? pub $name: $ty, )+
        }

        impl SampleRecord {
            /// (column, value) in column order; absent columns left out.
            pub fn columns(&self) -> Vec<(&'static str, f64)> {
                let mut out = Vec::new();
                $( Column::push(&self.$name, stringify!($name), &mut out); )+
                out
            }

            /// Every column name, in order (`t` first).
            pub const NAMES: &'static [&'static str] = &[$( stringify!($name) ),+];

            /// The record from stored values looked up by column name; the name of a
            /// column it must have and `get` lacks is the error.
            fn from_lookup(get: impl Fn(&str) -> Option<Option<f64>>) -> Result<SampleRecord, &'static str> {
                Ok(SampleRecord { $( $name: Column::take(get(stringify!($name)), stringify!($name))?, )+ })
            }
        }
    };
}

sample_record! {
    /// Simulated time.
    t: f64 [deserialize_with = "nan_if_null"],
    /// Centre of mass, x.
    com_x: f64 [deserialize_with = "nan_if_null"],
    /// Centre of mass, y.
    com_y: f64 [deserialize_with = "nan_if_null"],
    /// Centre of mass, z.
    com_z: f64 [deserialize_with = "nan_if_null"],
    /// Centre-of-mass velocity, x.
    v_x: f64 [deserialize_with = "nan_if_null"],
    /// Centre-of-mass velocity, y.
    v_y: f64 [deserialize_with = "nan_if_null"],
    /// Centre-of-mass velocity, z.
    v_z: f64 [deserialize_with = "nan_if_null"],
    /// Settling velocity along gravity.
    v_sed: f64 [deserialize_with = "nan_if_null"],
    /// Displacement of the centre of mass across gravity since t = 0.
    drift: f64 [deserialize_with = "nan_if_null"],
    /// Wall-normal distance of the centre of mass (wall scenes).
    d: Option<f64> [default, skip_serializing_if = "Option::is_none"],
    /// Smallest node-to-wall distance (wall scenes).
    min_wall_gap: Option<f64> [default, skip_serializing_if = "Option::is_none"],
    /// Wrinkling B = sum (1 - cos theta).
    b: f64 [deserialize_with = "nan_if_null"],
    /// Area-weighted mean unit normal, x.
    n_x: f64 [deserialize_with = "nan_if_null"],
    /// Mean normal, y.
    n_y: f64 [deserialize_with = "nan_if_null"],
    /// Mean normal, z.
    n_z: f64 [deserialize_with = "nan_if_null"],
    /// Angle of the mean normal to e_perp, degrees.
    phi_deg: f64 [deserialize_with = "nan_if_null"],
    /// Membrane energy.
    e_membrane: Option<f64> [default, skip_serializing_if = "Option::is_none"],
    /// Bending energy.
    e_bending: Option<f64> [default, skip_serializing_if = "Option::is_none"],
    /// Gravitational energy.
    e_gravity: Option<f64> [default, skip_serializing_if = "Option::is_none"],
    /// Self-repulsion energy (when the term is on).
    e_self_repulsion: Option<f64> [default, skip_serializing_if = "Option::is_none"],
    /// Wall-repulsion energy (wall scenes).
    e_wall_repulsion: Option<f64> [default, skip_serializing_if = "Option::is_none"],
    /// Largest principal in-plane strain |lambda - 1|.
    max_strain: f64 [deserialize_with = "nan_if_null"],
    /// Smallest distance between non-3-ring nodes, capped at `SELF_GAP_RANGE`.
    min_self_gap: f64 [deserialize_with = "nan_if_null"],
}

impl SampleRecord {
    /// A wall run's d and smallest node-to-wall gap; the name of the column that is
    /// absent if either is.
    pub fn wall(&self) -> Result<(f64, f64), &'static str> {
        Ok((self.d.ok_or("d")?, self.min_wall_gap.ok_or("min_wall_gap")?))
    }

    /// The record of a sample. Every value gets `+ 0.0`, so a stored -0.0 reads +0.0
    /// (the bits the store has always kept).
    pub fn of(s: &Sample) -> SampleRecord {
        let z = |v: f64| v + 0.0;
        let energy = |name: &str| s.energies.iter().find(|e| e.0 == name).map(|e| z(e.1));
        SampleRecord {
            t: z(s.t),
            com_x: z(s.com[0]),
            com_y: z(s.com[1]),
            com_z: z(s.com[2]),
            v_x: z(s.v_com[0]),
            v_y: z(s.v_com[1]),
            v_z: z(s.v_com[2]),
            v_sed: z(s.v_sed),
            drift: z(s.drift),
            d: s.d.map(z),
            min_wall_gap: s.min_wall_gap.map(z),
            b: z(s.b),
            n_x: z(s.normal[0]),
            n_y: z(s.normal[1]),
            n_z: z(s.normal[2]),
            phi_deg: z(s.phi_deg),
            e_membrane: energy("membrane"),
            e_bending: energy("bending"),
            e_gravity: energy("gravity"),
            e_self_repulsion: energy("self_repulsion"),
            e_wall_repulsion: energy("wall_repulsion"),
            max_strain: z(s.max_strain),
            min_self_gap: z(s.min_self_gap),
        }
    }

    /// The mean normal.
    pub fn normal(&self) -> [f64; 3] {
        [self.n_x, self.n_y, self.n_z]
    }

    /// The JSON the store keeps (keys sorted, as the store has always written them).
    pub fn to_json(&self) -> String {
        serde_json::to_value(self).expect("sample records serialise").to_string()
    }

    /// The row the store keeps: each value in the store's column of its name (`columns`,
    /// [`queue::Store::sample_columns`]), any value the store has no column for in the
    /// row's JSON (so nothing is lost to an older schema).
    pub fn to_row(&self, idx: i64, columns: &[String], frame: Option<Vec<u8>>) -> queue::SampleRow {
        let have = self.columns();
        let values = columns
            .iter()
            .map(|c| have.iter().find(|(n, _)| n == c).and_then(|(_, v)| (!v.is_nan()).then_some(*v)));
        let mut extra = serde_json::Map::new();
        for (name, v) in &have {
            if *name != "t" && !columns.iter().any(|c| c == name) {
                extra.insert(name.to_string(), serde_json::json!(v));
            }
        }
        queue::SampleRow {
            idx,
            t: self.t,
            values: values.collect(),
            extra: serde_json::Value::Object(extra).to_string(),
            frame,
        }
    }

    /// Decodes a stored row (values in `columns` order, then its JSON); `job` names it in
    /// the error.
    pub fn from_row(
        row: &queue::SampleRow,
        columns: &[String],
        job: i64,
    ) -> Result<SampleRecord, RunnerError> {
        let bad =
            |cause: String| RunnerError::Record { what: format!("sample {} of job {job}", row.idx), cause };
        let extra = match row.extra.as_str() {
            "{}" => serde_json::Map::new(),
            text => match serde_json::from_str(text) {
                Ok(serde_json::Value::Object(map)) => map,
                _ => return Err(bad(format!("its extra values are not a JSON object: {text:.80}"))),
            },
        };
        SampleRecord::from_lookup(|name| {
            if name == "t" {
                return Some(Some(row.t));
            }
            if let Some(i) = columns.iter().position(|c| c == name) {
                return row.values.get(i).copied();
            }
            match extra.get(name) {
                Some(serde_json::Value::Null) => Some(None),
                Some(v) => v.as_f64().map(Some),
                None => None,
            }
        })
        .map_err(|name| bad(format!("missing field `{name}`")))
    }

    /// Decodes a stored sample; `job` and `idx` name it in the error.
    pub fn from_json(text: &str, job: i64, idx: i64) -> Result<SampleRecord, RunnerError> {
        serde_json::from_str(text).map_err(|e| RunnerError::Record {
            what: format!("sample {idx} of job {job}"),
            cause: e.to_string(),
        })
    }
}

/// The stability estimate of a run; non-finite values (RKC's infinite limit, an adaptive
/// run's undefined fixed step) are absent.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StabilityRecord {
    /// Estimated spectral radius of the Jacobian at t = 0.
    pub spectral_radius: Option<f64>,
    /// Largest stable fixed step of the method (absent for RKC: unbounded).
    pub dt_limit: Option<f64>,
    /// The fixed step used (absent for adaptive methods).
    pub dt: Option<f64>,
    /// The paper's step for the scene.
    pub dt_paper: Option<f64>,
}

impl From<Stability> for StabilityRecord {
    fn from(s: Stability) -> StabilityRecord {
        let f = |v: f64| v.is_finite().then_some(v);
        StabilityRecord {
            spectral_radius: f(s.spectral_radius),
            dt_limit: f(s.dt_limit),
            dt: f(s.dt),
            dt_paper: f(s.dt_paper),
        }
    }
}

/// What the physics produced: the same for a resumed run as for an uninterrupted one,
/// byte for byte (the cost of the work is in [`Cost`], with the attempt).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResultRecord {
    /// How the run ended (`status`: completed | failed | stopped; a failure has its kind,
    /// step, time and reason).
    pub outcome: Outcome,
    /// Simulated time reached (absent from results stored before this field existed: NaN;
    /// the results table has it in its own column).
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub t_reached: f64,
    /// The last sample.
    #[serde(rename = "final")]
    pub final_sample: Option<SampleRecord>,
    /// The effects the scene included (force terms and the fluid kernel).
    pub effects: Vec<String>,
    /// The stability estimate at t = 0.
    pub stability: StabilityRecord,
}

impl ResultRecord {
    /// The result of a simulation as it stands.
    pub fn of(sim: &sheet_core::Simulation, outcome: &Outcome) -> ResultRecord {
        ResultRecord {
            outcome: outcome.clone(),
            t_reached: sim.time(),
            final_sample: sim.samples().last().map(SampleRecord::of),
            effects: sim.scene().effects().into_iter().map(String::from).collect(),
            stability: sim.stability().into(),
        }
    }
}

/// A job's result as the store keeps it: the result and the final node positions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StoredResult {
    /// The result.
    #[serde(flatten)]
    pub result: ResultRecord,
    /// Node positions at the end.
    pub final_positions: Vec<[f64; 3]>,
}

impl StoredResult {
    /// Decodes a stored result summary of `job`.
    pub fn from_json(text: &str, job: i64) -> Result<StoredResult, RunnerError> {
        serde_json::from_str(text).map_err(|e| RunnerError::Record {
            what: format!("the result of job {job}"),
            cause: e.to_string(),
        })
    }

    /// The JSON the store keeps (keys sorted at every level, like the samples).
    pub fn to_json(&self) -> String {
        serde_json::to_value(self).expect("results serialise").to_string()
    }
}

/// The cost of the work an attempt (or a `simulate` run) did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Cost {
    /// Steps taken (accepted).
    pub steps: u64,
    /// Velocity evaluations of the integrator.
    pub evals: u64,
    /// Steps rejected (by the error estimate or a failed stage).
    pub rejected: u64,
    /// Wall seconds.
    pub wall_s: f64,
    /// CPU seconds.
    pub cpu_s: f64,
}

impl Cost {
    /// The counters of a simulation now, for differences (`since`).
    pub fn counters(sim: &sheet_core::Simulation) -> Cost {
        let rejected = sim.adaptive_stats().map_or(0, |a| a.rejected_error + a.rejected_failure);
        Cost { steps: sim.steps(), evals: sim.evals(), rejected, wall_s: 0.0, cpu_s: 0.0 }
    }

    /// The work done since `start` (counters of the same simulation).
    pub fn since(&self, start: &Cost) -> Cost {
        Cost {
            steps: self.steps.saturating_sub(start.steps),
            evals: self.evals.saturating_sub(start.evals),
            rejected: self.rejected.saturating_sub(start.rejected),
            wall_s: self.wall_s,
            cpu_s: self.cpu_s,
        }
    }
}

/// `settle simulate`'s summary.json: the scene, what it included, the result and the cost,
/// with the names the store uses.
#[derive(Debug, Clone, Serialize)]
pub struct SimulateSummary {
    /// settle's version.
    pub settle_version: String,
    /// `MODEL_VERSION`.
    pub model_version: u32,
    /// The scene with every default filled in.
    pub scene: SceneSpec,
    /// The fluid kernel.
    pub kernel: String,
    /// Regularization parameter.
    pub kappa: f64,
    /// Shortest rest edge.
    pub l_min: f64,
    /// Bending constant.
    pub k_b: f64,
    /// G = 1/Ca.
    pub shear_modulus: f64,
    /// Nodes.
    pub nodes: usize,
    /// Triangles.
    pub triangles: usize,
    /// Integrator name.
    pub integrator: String,
    /// Worker threads of the velocity sums.
    pub threads: usize,
    /// Warnings given before the run.
    pub warnings: Vec<String>,
    /// The result.
    #[serde(flatten)]
    pub result: ResultRecord,
    /// The cost.
    #[serde(flatten)]
    pub cost: Cost,
    /// Counters of the adaptive integrator, if any.
    pub adaptive: Option<AdaptiveStats>,
}

/// The scene spec inside a job's canonical identity JSON (`{"model_version", "scene"}`).
pub fn spec_of(canonical: &str) -> Result<SceneSpec, RunnerError> {
    let bad = |cause: String| RunnerError::Record { what: "the job spec".into(), cause };
    let v: serde_json::Value = serde_json::from_str(canonical).map_err(|e| bad(e.to_string()))?;
    let scene = v.get("scene").cloned().ok_or_else(|| bad("no `scene` key".into()))?;
    serde_json::from_value(scene).map_err(|e| bad(e.to_string()))
}

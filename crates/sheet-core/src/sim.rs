//! A run of one scene: fixed-step integration from t = 0 to t_end with observables sampled
//! every `sample_dt`; numerical trouble ends the run as an outcome with its step and reason.

use serde::Serialize;

use crate::error::{RhsError, SceneError};
use crate::integrate::{spectral_radius, FixedStep, Rhs};
use crate::observe::{centre_of_mass, Sample};
use crate::scene::{Scene, StepRule, StepSize};
use crate::vec3::V3;

/// How a run ended.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum Outcome {
    /// Reached t_end.
    Completed,
    /// Stopped by numerical trouble.
    Failed {
        /// Step at which the trouble was found.
        step: u64,
        /// Simulated time of that step.
        t: f64,
        /// Machine-readable kind: `non_finite`, `wall_penetration`, `degenerate_triangle`, `blow_up`.
        kind: &'static str,
        /// Human-readable reason.
        reason: String,
    },
}

/// The explicit-stability estimate made at the start of a run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stability {
    /// Estimated spectral radius of the Jacobian at t = 0.
    pub spectral_radius: f64,
    /// Largest stable step of the chosen method for that radius.
    pub dt_limit: f64,
    /// The step used.
    pub dt: f64,
    /// The paper's step for this scene.
    pub dt_paper: f64,
}

/// Progress of a run, reported after each sample.
#[derive(Debug, Clone, Copy)]
pub struct Progress {
    /// Current simulated time.
    pub t: f64,
    /// End time.
    pub t_end: f64,
    /// Steps taken.
    pub step: u64,
}

/// A scene being integrated.
pub struct Simulation {
    scene: Scene,
    stepper: FixedStep,
    y: Vec<f64>,
    v: Vec<V3>,
    step: u64,
    dt: f64,
    total_steps: u64,
    steps_per_sample: u64,
    com0: V3,
    samples: Vec<Sample>,
    stability: Stability,
}

fn kind(e: &RhsError) -> &'static str {
    match e {
        RhsError::NonFinite { .. } => "non_finite",
        RhsError::WallPenetration { .. } => "wall_penetration",
        RhsError::DegenerateTriangle { .. } => "degenerate_triangle",
        RhsError::BlowUp { .. } => "blow_up",
    }
}

impl Simulation {
    /// Prepares the run: initial state, step size, stability estimate.
    pub fn new(mut scene: Scene) -> Result<Simulation, SceneError> {
        let y: Vec<f64> = scene.initial.as_flattened().to_vec();
        let method = scene.spec.run.integrator;
        let dt_paper = scene.spec.paper_dt();
        let (rho, _) = spectral_radius(&mut scene, 0.0, &y, 40).map_err(|e| SceneError {
            key: "start".into(),
            value: "initial state".into(),
            why: format!("the initial state cannot be evaluated: {e}"),
        })?;
        let dt_limit = method.real_stability_bound() / rho;
        let want = match scene.spec.run.dt {
            StepSize::Fixed(dt) => dt,
            StepSize::Rule(StepRule::Paper) => dt_paper,
            StepSize::Rule(StepRule::Stable) => dt_paper.min(0.9 * dt_limit),
        };
        let sample_dt = scene.spec.run.sample_dt;
        let steps_per_sample = ((sample_dt / want) * (1.0 - 1e-12)).ceil().max(1.0) as u64;
        let dt = sample_dt / steps_per_sample as f64;
        let total_steps = ((scene.spec.run.t_end / dt) * (1.0 - 1e-12)).ceil().max(1.0) as u64;
        let com0 = centre_of_mass(&scene.mesh.areas, &scene.initial);
        let n = scene.mesh.nodes();
        let dim = scene.dim();
        Ok(Simulation {
            scene,
            stepper: FixedStep::new(method, dim),
            y,
            v: vec![[0.0; 3]; n],
            step: 0,
            dt,
            total_steps,
            steps_per_sample,
            com0,
            samples: Vec::new(),
            stability: Stability { spectral_radius: rho, dt_limit, dt, dt_paper },
        })
    }

    /// The scene.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// Current node positions.
    pub fn positions(&self) -> &[V3] {
        self.y.as_chunks::<3>().0
    }

    /// Samples so far.
    pub fn samples(&self) -> &[Sample] {
        &self.samples
    }

    /// The stability estimate and step used.
    pub fn stability(&self) -> Stability {
        self.stability
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// Velocity evaluations of the integrator (not counting samples and the estimate).
    pub fn evals(&self) -> u64 {
        self.stepper.evals()
    }

    /// Current simulated time (exact multiples of sample_dt at the samples).
    pub fn time(&self) -> f64 {
        let k = self.step / self.steps_per_sample;
        let m = self.step % self.steps_per_sample;
        k as f64 * self.scene.spec.run.sample_dt + m as f64 * self.dt
    }

    fn sample(&mut self) -> Result<(), RhsError> {
        let t = self.time();
        let x: Vec<V3> = self.positions().to_vec();
        self.scene.velocity(&x, &mut self.v)?;
        self.samples.push(Sample::observe(&self.scene, t, &x, &self.v, self.com0));
        Ok(())
    }

    fn fail(&self, e: RhsError) -> Outcome {
        Outcome::Failed { step: self.step, t: self.time(), kind: kind(&e), reason: e.to_string() }
    }

    /// Runs to t_end, calling `progress` after every sample.
    pub fn run(&mut self, progress: &mut dyn FnMut(Progress)) -> Outcome {
        if self.step == 0 && self.samples.is_empty() {
            if let Err(e) = self.sample() {
                return self.fail(e);
            }
        }
        let t_end = self.scene.spec.run.t_end;
        while self.step < self.total_steps {
            let t = self.time();
            if let Err(e) = self.stepper.step(&mut self.scene, t, &mut self.y, self.dt) {
                return self.fail(e);
            }
            self.step += 1;
            if self.step.is_multiple_of(self.steps_per_sample) || self.step == self.total_steps {
                if let Err(e) = self.sample() {
                    return self.fail(e);
                }
                progress(Progress { t: self.time(), t_end, step: self.step });
            }
        }
        Outcome::Completed
    }
}

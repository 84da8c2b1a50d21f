//! A run of one scene from t = 0 to t_end, with observables sampled every `sample_dt`
//! (and at t_end): fixed steps (Euler, RK4) or adaptive ones (RKC, BS23). Numerical
//! trouble ends the run as an outcome with its step, time and reason, never a panic.
//! A run can be checkpointed between samples and resumed bit-identically.

use serde::{Deserialize, Serialize};

use crate::error::{RhsError, SceneError};
use crate::integrate::Method;
use crate::integrate::{
    spectral_radius, Adaptive, AdaptiveState, AdaptiveStats, FixedStep, IntegrationError, Rhs,
};
use crate::observe::{centre_of_mass, Sample};
use crate::rosw::{Rosw, RoswState};
use crate::scene::{Krylov, Preconditioner, Scene, StepRule, StepSize, MODEL_VERSION};
use crate::vec3::V3;

/// What kind of numerical trouble ended a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FailureKind {
    /// A position, force or velocity became NaN or infinite.
    NonFinite,
    /// A node reached or crossed the wall.
    WallPenetration,
    /// A triangle collapsed or inverted.
    DegenerateTriangle,
    /// A node moved implausibly fast (an unstable step).
    BlowUp,
    /// The adaptive step fell below its floor.
    StepTooSmall,
}

impl FailureKind {
    /// Every kind.
    pub const ALL: [FailureKind; 5] = [
        FailureKind::NonFinite,
        FailureKind::WallPenetration,
        FailureKind::DegenerateTriangle,
        FailureKind::BlowUp,
        FailureKind::StepTooSmall,
    ];

    /// The machine-readable name (as serialised).
    pub fn as_str(self) -> &'static str {
        match self {
            FailureKind::NonFinite => "non_finite",
            FailureKind::WallPenetration => "wall_penetration",
            FailureKind::DegenerateTriangle => "degenerate_triangle",
            FailureKind::BlowUp => "blow_up",
            FailureKind::StepTooSmall => "step_too_small",
        }
    }
}

impl std::fmt::Display for FailureKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for FailureKind {
    type Err = String;
    fn from_str(s: &str) -> Result<FailureKind, String> {
        FailureKind::ALL
            .into_iter()
            .find(|k| k.as_str() == s)
            .ok_or_else(|| format!("unknown failure kind `{s}`"))
    }
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum Outcome {
    /// Reached t_end.
    Completed,
    /// Stopped by numerical trouble.
    Failed {
        /// Accepted steps before the trouble.
        step: u64,
        /// Simulated time reached.
        t: f64,
        /// What kind of trouble.
        kind: FailureKind,
        /// Human-readable reason.
        reason: String,
    },
    /// Stopped on request between samples (resumable from its checkpoint).
    Stopped,
}

/// The explicit-stability estimate made at the start of a run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stability {
    /// Estimated spectral radius of the Jacobian at t = 0.
    pub spectral_radius: f64,
    /// Largest stable fixed step of the chosen method for that radius (infinite for RKC).
    pub dt_limit: f64,
    /// The fixed step used (NaN for adaptive methods).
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

/// Everything needed to resume a run bit-identically (scratch memory excluded).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    /// Model version that wrote it.
    pub model_version: u32,
    /// Samples taken so far (the next sample index).
    pub samples: u64,
    /// Simulated time.
    pub t: f64,
    /// Accepted steps (fixed-step methods count every step).
    pub steps: u64,
    /// Flattened node positions.
    pub y: Vec<f64>,
    /// Initial centre of mass (for the drift).
    pub com0: V3,
    /// Adaptive integrator state, if adaptive.
    pub adaptive: Option<AdaptiveState>,
    /// The linearly implicit integrator's state, if it is the one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rosw: Option<RoswState>,
}

enum Stepper {
    Fixed { stepper: FixedStep, dt: f64, steps_per_sample: u64 },
    Adaptive(Box<Adaptive>),
    Rosw(Box<Rosw>),
}

/// A scene being integrated.
pub struct Simulation {
    scene: Scene,
    stepper: Stepper,
    y: Vec<f64>,
    v: Vec<V3>,
    t: f64,
    steps: u64,
    /// Index of the next sample to take (sample k is at min(k sample_dt, t_end)).
    next_sample: u64,
    com0: V3,
    samples: Vec<Sample>,
    stability: Stability,
}

fn kind(e: &RhsError) -> FailureKind {
    match e {
        RhsError::NonFinite { .. } => FailureKind::NonFinite,
        RhsError::WallPenetration { .. } => FailureKind::WallPenetration,
        RhsError::DegenerateTriangle { .. } => FailureKind::DegenerateTriangle,
        RhsError::BlowUp { .. } => FailureKind::BlowUp,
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
        let sample_dt = scene.spec.run.sample_dt;
        let dim = scene.dim();
        let (stepper, dt) = match method.fixed() {
            Some(fixed) => {
                let want = match scene.spec.run.dt {
                    StepSize::Fixed(dt) => dt,
                    StepSize::Rule(StepRule::Paper) => dt_paper,
                    StepSize::Rule(StepRule::Stable) => dt_paper.min(0.9 * dt_limit),
                };
                let steps_per_sample = ((sample_dt / want) * (1.0 - 1e-12)).ceil().max(1.0) as u64;
                let dt = sample_dt / steps_per_sample as f64;
                (Stepper::Fixed { stepper: FixedStep::new(fixed, dim), dt, steps_per_sample }, dt)
            }
            None if method == Method::Rosw => {
                // steps are not tied to the samples (dense output): by default only the
                // error controller limits them
                let h_max = scene.spec.run.h_max.unwrap_or(scene.spec.run.t_end);
                (
                    Stepper::Rosw(Box::new(
                        Rosw::new(
                            scene.spec.run.tol,
                            h_max,
                            dim,
                            scene.spec.run.preconditioner == Preconditioner::Sparse,
                        )
                        .augmented(scene.spec.run.krylov == Krylov::Gcro),
                    )),
                    f64::NAN,
                )
            }
            None => {
                let adaptive = method.adaptive().expect("a method is fixed or adaptive");
                let h_max = scene.spec.run.h_max.unwrap_or(sample_dt);
                (
                    Stepper::Adaptive(Box::new(Adaptive::new(adaptive, scene.spec.run.tol, h_max, dim))),
                    f64::NAN,
                )
            }
        };
        let com0 = centre_of_mass(&scene.mesh.areas, &scene.initial);
        let n = scene.mesh.nodes();
        Ok(Simulation {
            scene,
            stepper,
            y,
            v: vec![[0.0; 3]; n],
            t: 0.0,
            steps: 0,
            next_sample: 0,
            com0,
            samples: Vec::new(),
            stability: Stability { spectral_radius: rho, dt_limit, dt, dt_paper },
        })
    }

    /// Resumes a run of `scene` from `checkpoint`.
    pub fn resume(scene: Scene, checkpoint: &Checkpoint) -> Result<Simulation, SceneError> {
        let bad = |why: String| SceneError { key: "checkpoint".into(), value: String::new(), why };
        if checkpoint.model_version != MODEL_VERSION {
            return Err(bad(format!(
                "written by model version {}, this is {MODEL_VERSION}",
                checkpoint.model_version
            )));
        }
        if checkpoint.y.len() != scene.dim() || !checkpoint.y.iter().all(|v| v.is_finite()) {
            return Err(bad("state does not fit the scene or is not finite".into()));
        }
        let mut sim = Simulation::new(scene)?;
        match (&mut sim.stepper, &checkpoint.adaptive, &checkpoint.rosw) {
            (Stepper::Adaptive(a), Some(state), None) => a.restore(state.clone()),
            (Stepper::Rosw(r), None, Some(state)) => {
                if state.y.len() != checkpoint.y.len() || !state.y.iter().all(|v| v.is_finite()) {
                    return Err(bad("the integrator's state does not fit the scene or is not finite".into()));
                }
                r.restore(state.clone())
            }
            (Stepper::Fixed { .. }, None, None) => {}
            _ => return Err(bad("integrator kind does not match the scene".into())),
        }
        sim.y.copy_from_slice(&checkpoint.y);
        sim.t = checkpoint.t;
        sim.steps = checkpoint.steps;
        sim.next_sample = checkpoint.samples;
        sim.com0 = checkpoint.com0;
        Ok(sim)
    }

    /// The state to resume from (valid between samples, e.g. in the progress callback).
    pub fn checkpoint(&self) -> Checkpoint {
        Checkpoint {
            model_version: MODEL_VERSION,
            samples: self.next_sample,
            t: self.t,
            steps: self.steps,
            y: self.y.clone(),
            com0: self.com0,
            adaptive: match &self.stepper {
                Stepper::Adaptive(a) => Some(a.state().clone()),
                Stepper::Fixed { .. } | Stepper::Rosw(_) => None,
            },
            rosw: match &self.stepper {
                Stepper::Rosw(r) => Some(r.state().clone()),
                _ => None,
            },
        }
    }

    /// The scene.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// Current node positions.
    pub fn positions(&self) -> &[V3] {
        self.y.as_chunks::<3>().0
    }

    /// Samples taken by this process (a resumed run starts with none).
    pub fn samples(&self) -> &[Sample] {
        &self.samples
    }

    /// Index of the next sample (samples already taken, across resumes).
    pub fn samples_taken(&self) -> u64 {
        self.next_sample
    }

    /// The stability estimate and step used.
    pub fn stability(&self) -> Stability {
        self.stability
    }

    /// Accepted steps.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Velocity evaluations of the integrator (the start-up estimate and samples excluded).
    pub fn evals(&self) -> u64 {
        match &self.stepper {
            Stepper::Fixed { stepper, .. } => stepper.evals(),
            Stepper::Adaptive(a) => a.stats().evals,
            Stepper::Rosw(r) => r.stats().evals,
        }
    }

    /// The linearly implicit integrator's state (W computations, factorisations), if it
    /// is the one.
    pub fn rosw_state(&self) -> Option<&RoswState> {
        match &self.stepper {
            Stepper::Rosw(r) => Some(r.state()),
            _ => None,
        }
    }

    /// Counters of the adaptive integrator, if any.
    pub fn adaptive_stats(&self) -> Option<&AdaptiveStats> {
        match &self.stepper {
            Stepper::Adaptive(a) => Some(a.stats()),
            Stepper::Rosw(r) => Some(r.stats()),
            Stepper::Fixed { .. } => None,
        }
    }

    /// Current simulated time.
    pub fn time(&self) -> f64 {
        self.t
    }

    fn sample_time(&self, k: u64) -> f64 {
        let run = &self.scene.spec.run;
        (k as f64 * run.sample_dt).min(run.t_end)
    }

    /// Number of samples of a complete run: t = 0, sample_dt, ..., and t_end.
    pub fn total_samples(&self) -> u64 {
        let run = &self.scene.spec.run;
        ((run.t_end / run.sample_dt) * (1.0 - 1e-12)).ceil() as u64 + 1
    }

    fn sample(&mut self) -> Result<(), RhsError> {
        let x: Vec<V3> = self.positions().to_vec();
        match &self.stepper {
            // inside a step of the linearly implicit integrator: the interpolant's
            // derivative, not f at the interpolated state, whose small error in the stiff
            // modes would show in the velocity many times over
            Stepper::Rosw(r) if self.t != r.state().t && r.state().t > r.state().t_prev => {
                r.derivative(self.t, self.v.as_flattened_mut());
            }
            _ => self.scene.velocity(&x, &mut self.v)?,
        }
        self.samples.push(Sample::observe(&self.scene, self.t, &x, &self.v, self.com0));
        self.next_sample += 1;
        Ok(())
    }

    fn fail(&self, e: RhsError) -> Outcome {
        Outcome::Failed { step: self.steps, t: self.t, kind: kind(&e), reason: e.to_string() }
    }

    /// Advances to the next sample time `target` (sample index k).
    fn advance(&mut self, target: f64, k: u64) -> Result<(), Outcome> {
        let last = k + 1 == self.total_samples();
        let t_end = self.scene.spec.run.t_end;
        let failed = |steps: u64, t: f64, e: RhsError| Outcome::Failed {
            step: steps,
            t,
            kind: kind(&e),
            reason: e.to_string(),
        };
        match &mut self.stepper {
            Stepper::Fixed { stepper, dt, steps_per_sample } => {
                // step counts are exact: sample k is reached after k * steps_per_sample
                // steps (the last sample, at t_end, after the steps that reach it)
                let goal =
                    if last { ((t_end / *dt) * (1.0 - 1e-12)).ceil() as u64 } else { k * *steps_per_sample };
                while self.steps < goal {
                    let t = self.steps as f64 * *dt;
                    if let Err(e) = stepper.step(&mut self.scene, t, &mut self.y, *dt) {
                        self.t = t;
                        return Err(failed(self.steps, t, e));
                    }
                    self.steps += 1;
                }
                self.t = target;
                Ok(())
            }
            Stepper::Rosw(r) => {
                let before = r.stats().steps;
                let res = r.advance(&mut self.scene, self.t, &mut self.y, target, t_end);
                self.steps += r.stats().steps - before;
                match res {
                    Ok(()) => {
                        self.t = target;
                        Ok(())
                    }
                    Err(IntegrationError::Rhs(e)) => Err(failed(self.steps, r.state().t, e)),
                    Err(e @ IntegrationError::StepTooSmall { .. }) => Err(Outcome::Failed {
                        step: self.steps,
                        t: r.state().t,
                        kind: FailureKind::StepTooSmall,
                        reason: e.to_string(),
                    }),
                }
            }
            Stepper::Adaptive(a) => {
                let mut t = self.t;
                let before = a.stats().steps;
                let res = a.advance(&mut self.scene, &mut t, &mut self.y, target);
                self.steps += a.stats().steps - before;
                self.t = t;
                match res {
                    Ok(()) => Ok(()),
                    Err(IntegrationError::Rhs(e)) => Err(failed(self.steps, t, e)),
                    Err(e @ IntegrationError::StepTooSmall { .. }) => Err(Outcome::Failed {
                        step: self.steps,
                        t,
                        kind: FailureKind::StepTooSmall,
                        reason: e.to_string(),
                    }),
                }
            }
        }
    }

    /// Runs to t_end, calling `progress` after every sample; `progress` returns false to
    /// stop (between samples, so that `checkpoint` then resumes exactly).
    pub fn run(&mut self, progress: &mut dyn FnMut(&Simulation, Progress) -> bool) -> Outcome {
        let total = self.total_samples();
        let t_end = self.scene.spec.run.t_end;
        while self.next_sample < total {
            let k = self.next_sample;
            if k > 0 {
                let target = self.sample_time(k);
                if let Err(outcome) = self.advance(target, k) {
                    return outcome;
                }
            }
            if let Err(e) = self.sample() {
                return self.fail(e);
            }
            if !progress(self, Progress { t: self.t, t_end, step: self.steps }) && self.next_sample < total {
                return Outcome::Stopped;
            }
        }
        Outcome::Completed
    }
}

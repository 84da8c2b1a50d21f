//! Scenes: a validated specification (free space, or a wall with tilt alpha; d0, phi, E_G,
//! Ca, n, perturbation and seed) built once into exactly the force terms and the one fluid
//! kernel it calls for, exposed to integrators as a right-hand side dX/dt = v(X).
//!
//! Geometry (MODEL-NOTES section 6): the wall is y = 0 with fluid in y > 0; a tilted wall is
//! modelled by tilting gravity, g_hat = (cos alpha, -sin alpha, 0); e_perp =
//! (sin alpha, cos alpha, 0); the initial normal is n = sin(phi) g_hat + cos(phi) e_perp and
//! one in-plane edge lies along z. Free space uses alpha = 0 and puts the centre at the origin.

use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use crate::error::{RhsError, SceneError};
use crate::forces::{Bending, ForceTerm, Gravity, LocalForces, Membrane, SelfRepulsion, WallRepulsion};
use crate::integrate::{Method, Rhs};
use crate::kernels::{FastVelocity, Kernel};
use crate::mesh::Mesh;
use crate::rng::SplitMix64;
use crate::vec3::{add, cross, dot, norm, scale, V3};

/// Version of the physical model; bump by hand whenever a change alters results.
/// 2: the fast free-space engine's symmetric passes (results change in the last bits).
/// 3: a fourth-order 1/sqrt in every fast pass (last bits again, beside the wall too).
/// 4: the Blakelet's far pass once per pair (its sums in another order: last bits).
/// 5: beside the wall, the near pass of the direct terms once per pair and the image
/// corrections only for the pairs whose image lies near; the far image terms share g h
/// between the two directions; bending sums each triangle's hinge gradients first (last
/// bits); rosw's sparse preconditioner, its GMRES stop and its quadratic interpolant.
pub const MODEL_VERSION: u32 = 5;

fn is_default<T: Default + PartialEq>(v: &T) -> bool {
    *v == T::default()
}

fn is_true(v: &bool) -> bool {
    *v
}

fn yes() -> bool {
    true
}

/// The triangulation's diagonals (the paper does not say which).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Diagonals {
    /// Alternating ("checkerboard") diagonals: mirror-symmetric about both mid-lines.
    #[default]
    Alternating,
    /// Every cell split along the same diagonal (lower left to upper right).
    Uniform,
}

/// What the initial orientation phi is measured against (the same for a vertical wall and
/// in free space; the paper does not say which beside a tilted wall).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum PhiFrom {
    /// n = sin(phi) g_hat + cos(phi) e_perp: phi = 90 puts the sheet perpendicular to
    /// gravity.
    #[default]
    Gravity,
    /// n = sin(phi) x + cos(phi) y (x down the wall, y its normal): phi = 90 puts the sheet
    /// perpendicular to the wall.
    Wall,
}

/// The sheet's material and mesh.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SheetSpec {
    /// Nodes per side (n x n nodes).
    pub n: usize,
    /// Elasto-gravitational number E_G = Delta_rho g a^3 h0 / K_B.
    pub e_g: f64,
    /// Capillary number Ca = Delta_rho g a h0 / G.
    pub ca: f64,
    /// k_b / K_B (the paper's 1.03).
    pub kb_ratio: f64,
    /// kappa l_min (the paper's 2.1842).
    pub kappa_lmin: f64,
    /// Viscosity (1 in the project's units).
    pub eta: f64,
    /// The triangulation's diagonals (written only when not the default, so that the
    /// identities of jobs from before this key existed do not change).
    #[serde(skip_serializing_if = "is_default")]
    pub diagonals: Diagonals,
}

impl Default for SheetSpec {
    fn default() -> Self {
        SheetSpec {
            n: 25,
            e_g: 8.0,
            ca: 0.01,
            kb_ratio: 1.03,
            kappa_lmin: 2.1842,
            eta: 1.0,
            diagonals: Diagonals::Alternating,
        }
    }
}

/// A no-slip wall at y = 0. Absent: free space.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WallSpec {
    /// Tilt of the wall from vertical, degrees, in [0, 90).
    pub alpha_deg: f64,
    /// Initial wall-normal distance of the centre of mass.
    pub d0: f64,
    /// Range of the wall repulsion (nodes closer than this are pushed away).
    pub d_lim: f64,
    /// Strength of the wall repulsion, same form and units as phi0.
    pub phi_w: f64,
    /// Include the wall repulsion at all (written only when off).
    #[serde(default = "yes", skip_serializing_if = "is_true")]
    pub repulsion: bool,
}

impl Default for WallSpec {
    fn default() -> Self {
        WallSpec { alpha_deg: 0.0, d0: 1.5, d_lim: 0.1, phi_w: 4e-6, repulsion: true }
    }
}

/// Initial condition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StartSpec {
    /// Angle between the sheet normal and e_perp (+y for alpha = 0), degrees.
    pub phi_deg: f64,
    /// Amplitude of the random normal displacement of each node.
    pub perturbation: f64,
    /// Seed of the perturbation.
    pub seed: u64,
    /// What phi is measured against beside a tilted wall (written only when not the
    /// default).
    #[serde(skip_serializing_if = "is_default")]
    pub phi_from: PhiFrom,
}

impl Default for StartSpec {
    fn default() -> Self {
        StartSpec { phi_deg: 90.0, perturbation: 1e-4, seed: 1, phi_from: PhiFrom::Gravity }
    }
}

/// Self-repulsion (truncated Lennard-Jones between non-neighbours).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RepulsionSpec {
    /// Include the term at all.
    pub enabled: bool,
    /// Range sigma (the paper's 0.06 a).
    pub sigma: f64,
    /// Strength phi0 (the paper's 4e-6).
    pub phi0: f64,
}

impl Default for RepulsionSpec {
    fn default() -> Self {
        RepulsionSpec { enabled: true, sigma: 0.06, phi0: 4e-6 }
    }
}

/// How to step `dt`: the paper's rule or a given value.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum StepSize {
    /// A fixed step.
    Fixed(f64),
    /// `"paper"`: dt = min(0.1 Ca l_min, 5e-4).
    Rule(StepRule),
}

/// Named step-size rules.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum StepRule {
    /// dt = min(0.1 Ca l_min, 5e-4).
    Paper,
    /// The paper's dt, or 0.9 of the stability limit estimated at the start if smaller.
    Stable,
}

/// Which implementation of the velocity sums to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum KernelImpl {
    /// Singular far field over all pairs plus regularized near corrections (kernels::fast),
    /// equal to the reference within 1e-13 relative.
    #[default]
    Fast,
    /// The straightforward direct summation of the regularized kernels.
    Reference,
}

/// The preconditioner of the linearly implicit integrator (`run.integrator = "rosw"`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Preconditioner {
    /// Each node's own mobility block times the derivative of the local forces (D H),
    /// factorised by a sparse LU: cheap enough to be made again at most steps, and a cost
    /// that grows like the node count.
    #[default]
    Sparse,
    /// The whole mobility times H (M H), a dense single-precision LU: fewer GMRES
    /// iterations, a cost that grows like the cube of the node count.
    Dense,
}

/// Run control.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunSpec {
    /// Simulated end time.
    pub t_end: f64,
    /// Sampling interval of the observables (simulated time).
    pub sample_dt: f64,
    /// Time integrator.
    pub integrator: Method,
    /// Step size: `"paper"` (default), `"stable"`, or a number.
    pub dt: StepSize,
    /// Velocity-sum implementation: `"fast"` (default) or `"reference"`.
    pub kernels: KernelImpl,
    /// Absolute local-error tolerance of the adaptive integrators (in units of a).
    pub tol: f64,
    /// Largest adaptive step; default: sample_dt.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub h_max: Option<f64>,
    /// The linearly implicit integrator's preconditioner: `"sparse"` (default) or
    /// `"dense"`.
    #[serde(skip_serializing_if = "is_default")]
    pub preconditioner: Preconditioner,
}

impl Default for RunSpec {
    fn default() -> Self {
        RunSpec {
            t_end: 300.0,
            sample_dt: 0.5,
            integrator: Method::Euler,
            dt: StepSize::Rule(StepRule::Paper),
            kernels: KernelImpl::Fast,
            tol: 1e-5,
            h_max: None,
            preconditioner: Preconditioner::Sparse,
        }
    }
}

/// Every key of the scene vocabulary, as `table.key` (what a campaign may sweep).
pub const SCENE_KEYS: &[&str] = &[
    "sheet.n",
    "sheet.e_g",
    "sheet.ca",
    "sheet.kb_ratio",
    "sheet.kappa_lmin",
    "sheet.eta",
    "sheet.diagonals",
    "wall.alpha_deg",
    "wall.d0",
    "wall.d_lim",
    "wall.phi_w",
    "wall.repulsion",
    "start.phi_deg",
    "start.perturbation",
    "start.seed",
    "start.phi_from",
    "repulsion.enabled",
    "repulsion.sigma",
    "repulsion.phi0",
    "run.t_end",
    "run.sample_dt",
    "run.integrator",
    "run.dt",
    "run.kernels",
    "run.tol",
    "run.h_max",
    "run.preconditioner",
];

/// A whole scene as written in a scene file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct SceneSpec {
    /// Sheet.
    pub sheet: SheetSpec,
    /// Wall; `None` is free space.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wall: Option<WallSpec>,
    /// Initial condition.
    pub start: StartSpec,
    /// Self-repulsion.
    pub repulsion: RepulsionSpec,
    /// Run control.
    pub run: RunSpec,
}

fn positive(key: &str, v: f64) -> Result<(), SceneError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(SceneError::invalid(key, v, "must be positive and finite"))
    }
}

fn non_negative(key: &str, v: f64) -> Result<(), SceneError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(SceneError::invalid(key, v, "must be non-negative and finite"))
    }
}

impl SceneSpec {
    /// Checks every value; the error names the key and the value.
    pub fn validate(&self) -> Result<(), SceneError> {
        let s = &self.sheet;
        if s.n < 3 {
            return Err(SceneError::invalid("sheet.n", s.n as f64, "must be at least 3"));
        }
        if s.n > 201 {
            return Err(SceneError::invalid("sheet.n", s.n as f64, "must be at most 201"));
        }
        positive("sheet.e_g", s.e_g)?;
        positive("sheet.ca", s.ca)?;
        positive("sheet.kb_ratio", s.kb_ratio)?;
        positive("sheet.kappa_lmin", s.kappa_lmin)?;
        positive("sheet.eta", s.eta)?;
        if let Some(w) = &self.wall {
            if !(w.alpha_deg.is_finite() && (0.0..90.0).contains(&w.alpha_deg)) {
                return Err(SceneError::invalid("wall.alpha_deg", w.alpha_deg, "must lie in [0, 90)"));
            }
            positive("wall.d0", w.d0)?;
            positive("wall.d_lim", w.d_lim)?;
            non_negative("wall.phi_w", w.phi_w)?;
        }
        if self.wall.is_none() && self.start.phi_from == PhiFrom::Wall {
            return Err(SceneError::invalid_str(
                "start.phi_from",
                "wall",
                "needs a wall (this scene is free space)",
            ));
        }
        if !self.start.phi_deg.is_finite() {
            return Err(SceneError::invalid("start.phi_deg", self.start.phi_deg, "must be finite"));
        }
        non_negative("start.perturbation", self.start.perturbation)?;
        if self.start.perturbation > 0.1 {
            return Err(SceneError::invalid(
                "start.perturbation",
                self.start.perturbation,
                "must be at most 0.1",
            ));
        }
        positive("repulsion.sigma", self.repulsion.sigma)?;
        non_negative("repulsion.phi0", self.repulsion.phi0)?;
        positive("run.t_end", self.run.t_end)?;
        positive("run.sample_dt", self.run.sample_dt)?;
        if self.run.sample_dt > self.run.t_end {
            return Err(SceneError::invalid(
                "run.sample_dt",
                self.run.sample_dt,
                &format!("is longer than run.t_end = {} (the run would keep two samples)", self.run.t_end),
            ));
        }
        if let StepSize::Fixed(dt) = self.run.dt {
            positive("run.dt", dt)?;
        }
        positive("run.tol", self.run.tol)?;
        if let Some(h) = self.run.h_max {
            positive("run.h_max", h)?;
        }
        Ok(())
    }

    /// The paper's step, dt = min(0.1 Ca l_min, 5e-4).
    pub fn paper_dt(&self) -> f64 {
        let l_min = 2.0 / (self.sheet.n - 1) as f64;
        (0.1 * self.sheet.ca * l_min).min(5e-4)
    }
}

/// The terms a scene includes; `None` where the scene does not call for it.
pub struct Terms {
    /// In-plane elasticity.
    pub membrane: Membrane,
    /// Bending.
    pub bending: Bending,
    /// Body force.
    pub gravity: Gravity,
    /// Self-repulsion, if enabled.
    pub self_repulsion: Option<SelfRepulsion>,
    /// Wall repulsion, wall scenes only.
    pub wall_repulsion: Option<WallRepulsion>,
}

impl Terms {
    /// Adds the forces of every included term, in a fixed order (no allocation: this runs
    /// at every velocity evaluation).
    pub fn add_forces(&mut self, x: &[V3], out: &mut [V3]) -> Result<(), RhsError> {
        self.membrane.add_forces(x, out)?;
        self.bending.add_forces(x, out)?;
        self.gravity.add_forces(x, out)?;
        self.add_repulsions(x, out)
    }

    /// Adds the repulsions' forces, the terms after the local ones (`LocalForces` computes
    /// the others, in the same order).
    pub fn add_repulsions(&mut self, x: &[V3], out: &mut [V3]) -> Result<(), RhsError> {
        if let Some(t) = &mut self.self_repulsion {
            t.add_forces(x, out)?;
        }
        if let Some(t) = &mut self.wall_repulsion {
            t.add_forces(x, out)?;
        }
        Ok(())
    }

    /// Energy of each included term, by name.
    pub fn energies(&self, x: &[V3]) -> Vec<(&'static str, f64)> {
        let mut v = vec![
            (self.membrane.name(), self.membrane.energy(x)),
            (self.bending.name(), self.bending.energy(x)),
            (self.gravity.name(), self.gravity.energy(x)),
        ];
        if let Some(t) = &self.self_repulsion {
            v.push((t.name(), t.energy(x)));
        }
        if let Some(t) = &self.wall_repulsion {
            v.push((t.name(), t.energy(x)));
        }
        v
    }
}

/// A built scene: mesh, initial state, force terms, fluid kernel.
pub struct Scene {
    /// The validated specification.
    pub spec: SceneSpec,
    /// The rest mesh.
    pub mesh: Mesh,
    /// Unit gravity direction.
    pub g_hat: V3,
    /// Unit vector across gravity, away from the wall, in the x-y plane.
    pub e_perp: V3,
    /// The fluid kernel.
    pub kernel: Kernel,
    /// The force terms. With more than one thread the fast engine computes the membrane,
    /// bending and gravity forces of its evaluations from copies of these made with the
    /// scene (`LocalForces`), so a term replaced here changes only `forces` and the
    /// Jacobians: build a new scene instead.
    pub terms: Terms,
    /// The fast engine, when the scene uses it.
    fast: Option<FastVelocity>,
    /// Initial node positions.
    pub initial: Vec<V3>,
    forces: Vec<V3>,
    velocities: Vec<V3>,
    evals: u64,
    /// Wall time in the forces, the kernel sums and whole velocity evaluations so far (a
    /// statistic for `eval_split`; no result reads it).
    timing: EvalTiming,
    /// The colouring of the approximate Jacobian (made when first needed).
    plan: Option<crate::jacobian::Plan>,
}

impl Scene {
    /// Validates `spec` and builds the scene.
    pub fn new(spec: SceneSpec) -> Result<Scene, SceneError> {
        let (mesh, g_hat, e_perp, initial) = Self::geometry(&spec)?;
        let kappa = spec.sheet.kappa_lmin / mesh.l_min;
        let eta = spec.sheet.eta;
        let kernel = match spec.wall {
            Some(_) => Kernel::Blakelet { kappa, eta },
            None => Kernel::Stokeslet { kappa, eta },
        };
        let terms = Terms {
            membrane: Membrane::new(&mesh, 1.0 / spec.sheet.ca),
            bending: Bending::new(&mesh, spec.sheet.kb_ratio / spec.sheet.e_g),
            gravity: Gravity::new(&mesh, g_hat),
            self_repulsion: spec
                .repulsion
                .enabled
                .then(|| SelfRepulsion::new(spec.repulsion.sigma, spec.repulsion.phi0, mesh.ring3.clone())),
            wall_repulsion: spec
                .wall
                .as_ref()
                .filter(|w| w.repulsion)
                .map(|w| WallRepulsion::new(w.d_lim, w.phi_w)),
        };
        let nn = mesh.nodes();
        let threads = rayon::current_num_threads();
        let fast = (spec.run.kernels == KernelImpl::Fast).then(|| {
            let mut engine = FastVelocity::new(kernel, nn, threads);
            if threads > 1 {
                // the local forces on the engine's threads too (the same bits)
                let t = &terms;
                engine.set_forces(Box::new(LocalForces::new(
                    &t.membrane,
                    &t.bending,
                    &t.gravity,
                    nn,
                    threads,
                )));
            }
            engine
        });
        Ok(Scene {
            fast,
            spec,
            mesh,
            g_hat,
            e_perp,
            kernel,
            terms,
            initial,
            forces: vec![[0.0; 3]; nn],
            velocities: vec![[0.0; 3]; nn],
            evals: 0,
            timing: EvalTiming::default(),
            plan: None,
        })
    }

    /// Checks a spec completely (values and start geometry) without building the scene.
    pub fn check(spec: &SceneSpec) -> Result<(), SceneError> {
        Self::geometry(spec).map(|_| ())
    }

    /// Validated spec -> mesh, g_hat, e_perp and initial positions.
    #[allow(clippy::type_complexity)]
    fn geometry(spec: &SceneSpec) -> Result<(Mesh, V3, V3, Vec<V3>), SceneError> {
        spec.validate()?;
        let mesh = Mesh::of(&spec.sheet)?;
        let alpha = spec.wall.as_ref().map_or(0.0, |w| w.alpha_deg.to_radians());
        let g_hat = [alpha.cos(), -alpha.sin(), 0.0];
        let e_perp = [alpha.sin(), alpha.cos(), 0.0];
        let phi = spec.start.phi_deg.to_radians();
        let normal = match spec.start.phi_from {
            PhiFrom::Gravity => add(scale(phi.sin(), g_hat), scale(phi.cos(), e_perp)),
            PhiFrom::Wall => [phi.sin(), phi.cos(), 0.0],
        };
        let t2 = [0.0, 0.0, 1.0];
        let t1 = cross(t2, normal);
        let centre = match &spec.wall {
            Some(w) => [0.0, w.d0, 0.0],
            None => [0.0; 3],
        };
        let mut rng = SplitMix64::new(spec.start.seed);
        let initial: Vec<V3> = mesh
            .rest
            .iter()
            .map(|p| {
                let bump = spec.start.perturbation * rng.symmetric();
                add(add(centre, add(scale(p[0], t1), scale(p[1], t2))), scale(bump, normal))
            })
            .collect();
        if let Some(w) = &spec.wall {
            let (node, y) = initial
                .iter()
                .enumerate()
                .map(|(i, p)| (i, p[1]))
                .fold((0, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a });
            if y < w.d_lim {
                return Err(SceneError::invalid(
                    "wall.d0",
                    w.d0,
                    &format!(
                        "puts node {node} at y = {y:.4}, inside d_lim = {} of the wall (with phi_deg = {})",
                        w.d_lim, spec.start.phi_deg
                    ),
                ));
            }
        }
        Ok((mesh, g_hat, e_perp, initial))
    }

    /// Names of the effects this scene simulates (force terms, then the kernel).
    pub fn effects(&self) -> Vec<&'static str> {
        let mut v = vec!["membrane", "bending", "gravity"];
        if self.terms.self_repulsion.is_some() {
            v.push("self_repulsion");
        }
        if self.terms.wall_repulsion.is_some() {
            v.push("wall_repulsion");
        }
        v.push(self.kernel.name());
        v
    }

    /// How often the fast engine's neighbour lists were rebuilt (0 without the engine).
    pub fn list_rebuilds(&self) -> u64 {
        self.fast.as_ref().map_or(0, FastVelocity::rebuilds)
    }

    /// Whether the scene has a wall.
    pub fn has_wall(&self) -> bool {
        self.spec.wall.is_some()
    }

    /// Regularization parameter kappa.
    pub fn kappa(&self) -> f64 {
        match self.kernel {
            Kernel::Stokeslet { kappa, .. } | Kernel::Blakelet { kappa, .. } => kappa,
        }
    }

    /// Wall time spent in the forces, the kernel sums and whole velocity evaluations so far.
    pub fn timing(&self) -> EvalTiming {
        self.timing
    }

    /// Right-hand-side evaluations so far.
    pub fn evals(&self) -> u64 {
        self.evals
    }

    /// Total nodal force (the force each node exerts on the fluid) at configuration `x`.
    pub fn forces(&mut self, x: &[V3], out: &mut [V3]) -> Result<(), RhsError> {
        for f in out.iter_mut() {
            *f = [0.0; 3];
        }
        self.terms.add_forces(x, out)
    }

    /// Node velocities at configuration `x`, with all checks.
    pub fn velocity(&mut self, x: &[V3], out: &mut [V3]) -> Result<(), RhsError> {
        let start = Instant::now();
        let res = self.velocity_timed(x, out);
        self.timing.evaluations += start.elapsed();
        res
    }

    fn velocity_timed(&mut self, x: &[V3], out: &mut [V3]) -> Result<(), RhsError> {
        if let Some(node) = x.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
            return Err(RhsError::NonFinite { what: "position", node });
        }
        if self.has_wall() {
            if let Some(node) = x.iter().position(|p| !(p[1] > 0.0)) {
                return Err(RhsError::WallPenetration { node, y: x[node][1] });
            }
        }
        let mut forces = std::mem::take(&mut self.forces);
        let start = Instant::now();
        let res = match self.fast.as_mut().and_then(|e| e.forces(x, &mut forces)) {
            Some(local) => local.and_then(|()| self.terms.add_repulsions(x, &mut forces)),
            None => self.forces(x, &mut forces),
        };
        self.timing.forces += start.elapsed();
        let res = res.and_then(|()| {
            if let Some(node) = forces.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
                return Err(RhsError::NonFinite { what: "force", node });
            }
            let start = Instant::now();
            match &mut self.fast {
                Some(engine) => engine.velocities(x, &forces, out),
                None => self.kernel.velocities(x, &forces, x, out),
            }
            self.timing.kernel_sums += start.elapsed();
            if let Some(node) = out.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
                return Err(RhsError::NonFinite { what: "velocity", node });
            }
            // (|v|^2 against the square: no root per node)
            if let Some(node) = out.iter().position(|v| dot(*v, *v) > BLOWUP_SPEED * BLOWUP_SPEED) {
                return Err(RhsError::BlowUp { node, speed: norm(out[node]) });
            }
            Ok(())
        });
        self.forces = forces;
        self.evals += 1;
        res
    }
}

/// Wall time a scene spent evaluating velocities (`Scene::timing`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct EvalTiming {
    /// In the forces (all terms).
    pub forces: Duration,
    /// In the kernel sums (the fast engine's or the reference summation).
    pub kernel_sums: Duration,
    /// In whole evaluations (checks, forces and kernel sums).
    pub evaluations: Duration,
}

/// A node speed beyond this (about 1e5 times the settling speed of a flat sheet) is a
/// numerical blow-up, not physics.
pub const BLOWUP_SPEED: f64 = 1e4;

impl Rhs for Scene {
    fn dim(&self) -> usize {
        3 * self.mesh.nodes()
    }

    fn eval(&mut self, _t: f64, y: &[f64], dydt: &mut [f64]) -> Result<(), RhsError> {
        let (x, _) = y.as_chunks::<3>();
        let mut v = std::mem::take(&mut self.velocities);
        let res = self.velocity(x, &mut v);
        if res.is_ok() {
            dydt.copy_from_slice(v.as_flattened());
        }
        self.velocities = v;
        res
    }

    /// J = M H: the mobility times the derivative of the local forces (crate::jacobian).
    fn jacobian(&mut self, _t: f64, y: &[f64], jac: &mut [f64]) -> Result<(), RhsError> {
        let (x, _) = y.as_chunks::<3>();
        let plan = self.plan.get_or_insert_with(|| crate::jacobian::Plan::new(&self.mesh));
        crate::jacobian::jacobian(plan, &self.kernel, &mut self.terms, x, jac)
    }

    /// D H: each node's own mobility block times the derivative of the local forces
    /// (crate::jacobian::local_jacobian).
    fn jacobian_sparse(
        &mut self,
        _t: f64,
        y: &[f64],
        out: &mut Vec<(usize, usize, f64)>,
    ) -> Result<bool, RhsError> {
        let (x, _) = y.as_chunks::<3>();
        let plan = self.plan.get_or_insert_with(|| crate::jacobian::Plan::new(&self.mesh));
        crate::jacobian::local_jacobian(plan, &self.kernel, &mut self.terms, x, out)?;
        Ok(true)
    }
}

//! Scenes: a validated specification (free space, or a wall with tilt alpha; d0, phi, E_G,
//! Ca, n, perturbation and seed) built once into exactly the force terms and the one fluid
//! kernel it calls for, exposed to integrators as a right-hand side dX/dt = v(X).
//!
//! Geometry (docs/MODEL-CHOICES.md section 6): the wall is y = 0 with fluid in y > 0; a tilted wall is
//! modelled by tilting gravity, g_hat = (cos alpha, -sin alpha, 0); e_perp =
//! (sin alpha, cos alpha, 0); the initial normal is n = sin(phi) g_hat + cos(phi) e_perp and
//! one in-plane edge lies along z. Free space uses alpha = 0 and puts the centre at the origin.

use std::time::{Duration, Instant};

use crate::error::{RhsError, SceneError};
use crate::forces::{Bending, Gravity, LocalForces, Membrane, SelfRepulsion, WallRepulsion};
use crate::integrate::Rhs;
use crate::kernels::{FastVelocity, Kernel};
use crate::mesh::Mesh;
use crate::quadrature::Quadrature;
use crate::rng::SplitMix64;
use crate::vec3::{add, cross, dot, norm, scale, V3};

pub use crate::forces::Terms;
pub use crate::spec::*;

/// Runs `f` on `pool` (or, without one, on the caller's).
fn in_pool<R: Send>(pool: Option<&rayon::ThreadPool>, f: impl FnOnce() -> R + Send) -> R {
    match pool {
        Some(p) => p.install(f),
        None => f(),
    }
}

/// A built scene: mesh, initial state, force terms, fluid kernel.
pub struct Scene {
    /// The validated specification.
    pub(crate) spec: SceneSpec,
    /// The rest mesh.
    pub(crate) mesh: Mesh,
    /// Unit gravity direction.
    pub(crate) g_hat: V3,
    /// Unit vector across gravity, away from the wall, in the x-y plane.
    pub(crate) e_perp: V3,
    /// The fluid kernel.
    pub(crate) kernel: Kernel,
    /// The force terms. With more than one thread the fast engine computes the membrane,
    /// bending and gravity forces of its evaluations from copies of these made with the
    /// scene (`LocalForces`), so a term replaced here would change only `forces` and the
    /// Jacobians: private, so that only a new scene changes them.
    pub(crate) terms: Terms,
    /// The fast engine, when the scene uses it.
    fast: Option<FastVelocity>,
    /// The finer quadrature of the fluid (`sheet.quadrature` > 1).
    quadrature: Option<Quadrature>,
    /// The threads of the direct sums outside the fast engine (the reference kernels, the
    /// refined quadrature, the printed Blakelet's difference): `exec.threads` of them, so
    /// that no sum runs on the process-wide pool. Each target's sum runs in order on one
    /// thread, so the bits do not depend on the count.
    pool: Option<std::sync::Arc<rayon::ThreadPool>>,
    /// Initial node positions.
    pub(crate) initial: Vec<V3>,
    forces: Vec<V3>,
    velocities: Vec<V3>,
    /// The refined quadrature's positions, forces and velocities (scratch of its
    /// evaluations, kept so that none allocates).
    fine: [Vec<V3>; 3],
    evals: u64,
    /// Wall time in the forces, the kernel sums and whole velocity evaluations so far (a
    /// statistic for `eval_split`; no result reads it).
    timing: EvalTiming,
    /// The colouring of the approximate Jacobian (made when first needed).
    plan: Option<crate::jacobian::Plan>,
}

/// How a scene computes: how many threads its velocity evaluations use. The results are
/// the same bits for every count (each thread sums a fixed part, in a fixed order); only
/// the wall time changes. Passed to `Scene::new` explicitly: no global pool carries it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Exec {
    /// Threads of the fast engine (at least 1).
    pub threads: usize,
}

impl Exec {
    /// One thread.
    pub fn serial() -> Exec {
        Exec { threads: 1 }
    }

    /// `n` threads (at least 1).
    pub fn threads(n: usize) -> Exec {
        Exec { threads: n.max(1) }
    }

    /// One thread per core this process may use (`std::thread::available_parallelism`).
    pub fn available() -> Exec {
        Exec::threads(std::thread::available_parallelism().map_or(1, |n| n.get()))
    }
}

impl Scene {
    /// Validates `spec` and builds the scene, its evaluations on `exec.threads` threads.
    pub fn new(spec: SceneSpec, exec: Exec) -> Result<Scene, SceneError> {
        let (mesh, g_hat, e_perp, initial) = Self::geometry(&spec)?;
        let kappa = spec.sheet.kappa_lmin / mesh.l_min;
        let eta = spec.sheet.eta;
        let kernel = match &spec.wall {
            Some(w) if w.blakelet == BlakeletForm::Printed => Kernel::BlakeletPrinted { kappa, eta },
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
            wall_repulsion: spec.wall.as_ref().filter(|w| w.repulsion).map(|w| match w.repulsion_on {
                RepulsionOn::Nodes => WallRepulsion::new(w.d_lim, w.phi_w),
                RepulsionOn::Centre => WallRepulsion::on_centre(w.d_lim, w.phi_w, &mesh.areas),
            }),
        };
        let nn = mesh.nodes();
        let threads = exec.threads.max(1);
        let quadrature = (spec.sheet.quadrature > 1)
            .then(|| Quadrature::new(spec.sheet.n, spec.sheet.quadrature, &kernel));
        // the fluid's points: the nodes, or the refined quadrature's (a grid numbered like
        // the nodes, every node one of them)
        let (fluid_kernel, fluid_points, fluid_side) = match &quadrature {
            Some(q) => (q.kernel(), q.len(), q.side()),
            None => (kernel, nn, spec.sheet.n),
        };
        let fast = (spec.run.kernels == KernelImpl::Fast).then(|| {
            let mut engine = FastVelocity::new(fluid_kernel, fluid_points, threads);
            if spec.run.far_field == FarField::Patches {
                // validated: the sheet is large enough (a refined grid is larger still)
                let fitted = engine.use_patches(fluid_side, spec.run.far_order());
                debug_assert!(fitted);
            }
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
        let direct = fast.is_none() || matches!(kernel, Kernel::BlakeletPrinted { .. });
        let pool = direct
            .then(|| {
                rayon::ThreadPoolBuilder::new().num_threads(threads).build().ok().map(std::sync::Arc::new)
            })
            .flatten();
        Ok(Scene {
            fast,
            quadrature,
            pool,
            spec,
            mesh,
            g_hat,
            e_perp,
            kernel,
            terms,
            initial,
            forces: vec![[0.0; 3]; nn],
            velocities: vec![[0.0; 3]; nn],
            fine: Default::default(),
            evals: 0,
            timing: EvalTiming::default(),
            plan: None,
        })
    }

    /// The validated specification.
    pub fn spec(&self) -> &SceneSpec {
        &self.spec
    }

    /// The rest mesh.
    pub fn mesh(&self) -> &Mesh {
        &self.mesh
    }

    /// Unit gravity direction.
    pub fn g_hat(&self) -> V3 {
        self.g_hat
    }

    /// Unit vector across gravity, away from the wall, in the x-y plane.
    pub fn e_perp(&self) -> V3 {
        self.e_perp
    }

    /// The fluid kernel (of the nodes; with `sheet.quadrature` > 1 the fluid sees the
    /// finer quadrature's: [`Scene::mobility_matrix`]).
    pub fn kernel(&self) -> Kernel {
        self.kernel
    }

    /// The dense 3N x 3N mobility u = M F of the nodes at `x`, through the finer quadrature
    /// where the scene has one.
    pub fn mobility_matrix(&self, x: &[V3]) -> nalgebra::DMatrix<f64> {
        crate::quadrature::nodes_mobility(&self.kernel, self.quadrature.as_ref(), x)
    }

    /// The force terms (read only: a changed term would not reach the fast engine's
    /// copies; build a new scene).
    pub fn terms(&self) -> &Terms {
        &self.terms
    }

    /// Initial node positions.
    pub fn initial(&self) -> &[V3] {
        &self.initial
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
                let amp = spec.start.perturbation;
                let bump = match spec.start.perturbation_mode {
                    PerturbationMode::Normal => scale(amp * rng.symmetric(), normal),
                    PerturbationMode::Random3d => {
                        let x = amp * rng.symmetric();
                        let y = amp * rng.symmetric();
                        [x, y, amp * rng.symmetric()]
                    }
                };
                add(add(centre, add(scale(p[0], t1), scale(p[1], t2))), bump)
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
        if self.quadrature.is_some() {
            v.push("refined_quadrature");
        }
        v
    }

    /// How often the fast engine's neighbour lists were rebuilt (0 without the engine).
    pub fn list_rebuilds(&self) -> u64 {
        self.fast.as_ref().map_or(0, FastVelocity::rebuilds)
    }

    /// With `run.far_field = "patches"`: the evaluations that summed every pair directly
    /// (a far pair of patches too close, the sheet folded onto itself) and the patches per
    /// side.
    pub fn far_field_stats(&self) -> Option<(u64, usize)> {
        self.fast.as_ref().and_then(FastVelocity::patch_stats)
    }

    /// Whether the scene has a wall.
    pub fn has_wall(&self) -> bool {
        self.spec.wall.is_some()
    }

    /// Regularization parameter kappa.
    pub fn kappa(&self) -> f64 {
        match self.kernel {
            Kernel::Stokeslet { kappa, .. }
            | Kernel::Blakelet { kappa, .. }
            | Kernel::BlakeletPrinted { kappa, .. } => kappa,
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
            match (&mut self.fast, &self.quadrature) {
                (Some(engine), Some(q)) => {
                    // the engine sums every fine point's velocity; the nodes' are at theirs
                    let [xq, fq, uq] = &mut self.fine;
                    q.positions_into(x, xq);
                    q.forces_into(&forces, fq);
                    uq.resize(q.len(), [0.0; 3]);
                    engine.velocities(xq, fq, uq);
                    for (i, u) in out.iter_mut().enumerate() {
                        *u = uq[q.node_point(i)];
                    }
                }
                (Some(engine), None) => {
                    engine.velocities(x, &forces, out);
                    if let Kernel::BlakeletPrinted { kappa, eta } = self.kernel {
                        // the engine sums the regularized Blakelet; the printed sign's
                        // difference, pair by pair in a fixed order
                        let add = || crate::kernels::add_printed_difference(kappa, eta, x, &forces, out);
                        in_pool(self.pool.as_deref(), add);
                    }
                }
                (None, quadrature) => {
                    let kernel = &self.kernel;
                    in_pool(self.pool.as_deref(), || match quadrature {
                        Some(q) => q.velocities(x, &forces, out),
                        None => kernel.velocities(x, &forces, x, out),
                    })
                }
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

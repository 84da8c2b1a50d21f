//! The scene vocabulary: what a scene file may say (`SceneSpec` and its tables, every key
//! in `SCENE_KEYS`), its defaults, and its validation (every error names the key and the
//! value). Nothing here builds a mesh or a force: `scene` builds a `Scene` from a spec.

use serde::{Deserialize, Serialize};

use crate::error::SceneError;
use crate::integrate::Method;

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

fn is_one(v: &usize) -> bool {
    *v == 1
}

fn yes() -> bool {
    true
}

/// The triangulation's diagonals (the paper does not say which).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Diagonals {
    /// Alternating ("checkerboard") diagonals, cell (i, j) split from its lower left corner
    /// when i + j is even: the union-jack pattern (the diagonals of each 2 x 2 block meet
    /// at its centre, every other node has eight edges), mirror-symmetric about both
    /// mid-lines. `"union-jack"` is another name for it.
    #[default]
    #[serde(alias = "union-jack", alias = "unionjack")]
    Alternating,
    /// Every cell split along the same diagonal (lower left to upper right).
    Uniform,
    /// Row stripes: the diagonal's direction alternates from row to row (cell (i, j) from
    /// its lower left corner when j is even), the same along a row.
    Rows,
    /// Column stripes: the direction alternates from column to column (i even), the same
    /// along a column.
    Columns,
}

/// The direction of each node's initial random displacement (`start.perturbation_mode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum PerturbationMode {
    /// Along the sheet's normal, amplitude uniform in [-perturbation, perturbation] (one
    /// draw per node).
    #[default]
    Normal,
    /// In 3-D: each Cartesian component uniform in [-perturbation, perturbation] (three
    /// draws per node, x, y, z), in-plane displacements included.
    Random3d,
}

/// Where the wall repulsion acts (`wall.repulsion_on`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum RepulsionOn {
    /// On every node within d_lim of the wall, each with the full potential (the paper's
    /// reading).
    #[default]
    Nodes,
    /// On the centre of mass: the potential of its height y_c (the area-weighted mean of
    /// the nodes' heights), its force shared among the nodes by their area. Nodes may then
    /// reach the wall (a wall penetration, recorded as the run's outcome).
    Centre,
}

/// The Blakelet's image system (`wall.blakelet`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum BlakeletForm {
    /// The regularized Blakelet with the paper's typos corrected (docs/FORMULAS.md 2.1):
    /// no slip on the wall.
    #[default]
    Regularized,
    /// The potential dipole with the sign the paper prints (FORMULA-NOTES typo T2): no slip
    /// fails at every kappa. For comparing with the paper only: a campaign must say
    /// `allow_printed_blakelet = true` to use it.
    Printed,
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
    /// The fluid's quadrature, the mesh refined this many times (`crate::quadrature`):
    /// 1 (the default, the paper's model) makes each node one blob; r > 1 spreads the
    /// nodes' forces over the grid refined r times with blobs r times smaller. Written only
    /// when not 1, so the identities of jobs from before this key do not change.
    #[serde(skip_serializing_if = "is_one")]
    pub quadrature: usize,
}

/// The largest `sheet.quadrature`.
pub const MAX_QUADRATURE: usize = 8;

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
            quadrature: 1,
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
    /// Where the repulsion acts: `"nodes"` (default) or `"centre"` (written only when not
    /// the default).
    #[serde(skip_serializing_if = "is_default")]
    pub repulsion_on: RepulsionOn,
    /// The kernel's image system: `"regularized"` (default) or `"printed"` (written only
    /// when not the default).
    #[serde(skip_serializing_if = "is_default")]
    pub blakelet: BlakeletForm,
}

impl Default for WallSpec {
    fn default() -> Self {
        WallSpec {
            alpha_deg: 0.0,
            d0: 1.5,
            d_lim: 0.1,
            phi_w: 4e-6,
            repulsion: true,
            repulsion_on: RepulsionOn::Nodes,
            blakelet: BlakeletForm::Regularized,
        }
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
    /// The perturbation's direction: `"normal"` (default) or `"random3d"` (written only
    /// when not the default).
    #[serde(skip_serializing_if = "is_default")]
    pub perturbation_mode: PerturbationMode,
}

impl Default for StartSpec {
    fn default() -> Self {
        StartSpec {
            phi_deg: 90.0,
            perturbation: 1e-4,
            seed: 1,
            phi_from: PhiFrom::Gravity,
            perturbation_mode: PerturbationMode::Normal,
        }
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

/// The linearly implicit integrator's Krylov solver (`run.krylov`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Krylov {
    /// GMRES started outside the span of the directions the step's earlier stage solves
    /// found (their part of the right-hand side solved at once).
    #[default]
    Gmres,
    /// GMRES augmented with those directions (GCRO, de Sturler 1996): its Krylov space
    /// built outside their span and the residual minimised over both; fewer iterations on
    /// fine meshes (docs/BENCH.md), the same solution to the stage tolerance.
    Gcro,
}

/// How the far field of the velocity sums is summed (`run.far_field`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum FarField {
    /// Every pair directly, in double precision: the reference.
    #[default]
    Direct,
    /// Pairs of neighbouring patches directly, the others through (p + 1)^2 interpolation
    /// proxies per patch (kernels::patches): for fine meshes, the error set by the order.
    Patches,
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
    /// The linearly implicit integrator's Krylov solver: `"gmres"` (default) or `"gcro"`.
    #[serde(skip_serializing_if = "is_default")]
    pub krylov: Krylov,
    /// The far field: `"direct"` (default) or `"patches"`.
    #[serde(skip_serializing_if = "is_default")]
    pub far_field: FarField,
    /// With `far_field = "patches"`: the interpolation order per axis (2 to 10; default 5).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub far_order: Option<u32>,
}

impl RunSpec {
    /// The interpolation order of `far_field = "patches"`.
    pub fn far_order(&self) -> usize {
        self.far_order.map_or(crate::kernels::patches::DEFAULT_ORDER, |p| p as usize)
    }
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
            krylov: Krylov::Gmres,
            far_field: FarField::Direct,
            far_order: None,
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
    "sheet.quadrature",
    "wall.alpha_deg",
    "wall.d0",
    "wall.d_lim",
    "wall.phi_w",
    "wall.repulsion",
    "wall.repulsion_on",
    "wall.blakelet",
    "start.phi_deg",
    "start.perturbation",
    "start.seed",
    "start.phi_from",
    "start.perturbation_mode",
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
    "run.krylov",
    "run.far_field",
    "run.far_order",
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
    /// The sheet's keys (and the quadrature's compatibility with the wall's kernel).
    fn validate_sheet(&self) -> Result<(), SceneError> {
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
        if !(1..=MAX_QUADRATURE).contains(&s.quadrature) {
            return Err(SceneError::invalid(
                "sheet.quadrature",
                s.quadrature as f64,
                &format!("must be 1 to {MAX_QUADRATURE} (1: each node one blob, the paper's model)"),
            ));
        }
        if s.quadrature > 1 && self.wall.as_ref().is_some_and(|w| w.blakelet == BlakeletForm::Printed) {
            return Err(SceneError::invalid(
                "sheet.quadrature",
                s.quadrature as f64,
                "is for the regularized kernels: wall.blakelet = \"printed\" is a comparison of the paper's nodes only",
            ));
        }
        Ok(())
    }

    /// Checks every value; the error names the key and the value.
    pub fn validate(&self) -> Result<(), SceneError> {
        self.validate_sheet()?;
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
        if self.run.krylov != Krylov::Gmres && self.run.integrator != Method::Rosw {
            return Err(SceneError::invalid_str(
                "run.krylov",
                "gcro",
                "applies only with run.integrator = \"rosw\" (the other integrators solve nothing)",
            ));
        }
        if let Some(p) = self.run.far_order {
            if self.run.far_field != FarField::Patches {
                return Err(SceneError::invalid(
                    "run.far_order",
                    f64::from(p),
                    "applies only with run.far_field = \"patches\"",
                ));
            }
            if !(2..=10).contains(&p) {
                return Err(SceneError::invalid("run.far_order", f64::from(p), "must lie in 2..=10"));
            }
        }
        if self.run.far_field == FarField::Patches {
            if self.run.kernels != KernelImpl::Fast {
                return Err(SceneError::invalid_str(
                    "run.far_field",
                    "patches",
                    "needs run.kernels = \"fast\" (the reference kernels sum every pair)",
                ));
            }
            let p = self.run.far_order();
            let n = self.sheet.n;
            if crate::kernels::patches::PatchPlan::patches_per_side(n, p).is_none() {
                return Err(SceneError::invalid_str(
                    "run.far_field",
                    "patches",
                    &format!("needs sheet.n at least {} at run.far_order = {p} (3 patches of p + 1 nodes a side); sheet.n is {}", 3 * (p + 1), n),
                ));
            }
        }
        Ok(())
    }

    /// The paper's step, dt = min(0.1 Ca l_min, 5e-4).
    pub fn paper_dt(&self) -> f64 {
        (0.1 * self.sheet.ca * self.sheet.l_min()).min(5e-4)
    }
}

impl SheetSpec {
    /// The node spacing of the n x n mesh of side 2 (the mesh's shortest edge).
    pub fn l_min(&self) -> f64 {
        2.0 / (self.n - 1) as f64
    }

    /// The blob size 1/kappa = l_min / (kappa l_min).
    pub fn blob(&self) -> f64 {
        self.l_min() / self.kappa_lmin
    }

    /// The spacing of the points the fluid sees: l_min, or l_min / r with the quadrature
    /// refined r times (`quadrature`): the resolution near the wall (docs/VALIDATION.md
    /// section 6: the sheet's lubrication drag depends on the gap in these spacings).
    pub fn fluid_spacing(&self) -> f64 {
        self.l_min() / self.quadrature as f64
    }

    /// The blobs the fluid sees: 1/kappa, or 1/(r kappa) with the quadrature refined r times.
    pub fn fluid_blob(&self) -> f64 {
        self.blob() / self.quadrature as f64
    }
}

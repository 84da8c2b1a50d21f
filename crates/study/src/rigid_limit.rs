//! The discrete sheet in its rigid limit beside a tilted wall (issue 24, section 2): the
//! flat n x n sheet of regularized Blakelets, moving rigidly under its weight, and its glide
//! states, found with the same Newton method as the continuum plate's
//! (`continuum::glide::fixed_point`), so that the two answers can be compared state for
//! state.

use continuum::glide::{characterise, fixed_point, Glide};
use sheet_core::kernels::Kernel;
use sheet_core::mesh::Mesh;
use sheet_core::quadrature::{nodes_mobility, Quadrature};
use sheet_core::rigid::{resistance_of, rigid_motion_of};
use sheet_core::spec::SheetSpec;

use crate::error::StudyError;

/// The discrete sheet: n x n nodes, blobs of size 1 / kappa with kappa l_min = `kappa_lmin`.
#[derive(Debug, Clone)]
pub struct RigidSheet {
    mesh: Mesh,
    kernel: Kernel,
    /// The finer quadrature of the fluid (`sheet.quadrature` > 1).
    quadrature: Option<Quadrature>,
}

impl RigidSheet {
    /// The sheet of the scene vocabulary's defaults with `n` nodes per side and the given
    /// kappa l_min.
    pub fn new(n: usize, kappa_lmin: f64) -> Result<RigidSheet, StudyError> {
        let spec = SheetSpec { n, kappa_lmin, ..SheetSpec::default() };
        let mesh = Mesh::of(&spec)?;
        let kernel = Kernel::Blakelet { kappa: kappa_lmin / mesh.l_min, eta: spec.eta };
        Ok(RigidSheet { mesh, kernel, quadrature: None })
    }

    /// The same sheet whose fluid sees its forces through the quadrature refined `r` times
    /// (the scene key `sheet.quadrature`; 1: the paper's model, each node one blob).
    pub fn with_quadrature(mut self, r: usize) -> RigidSheet {
        self.quadrature = (r > 1).then(|| Quadrature::new(self.mesh.n, r, &self.kernel));
        self
    }

    /// The nodes' mobility at `x`.
    fn mobility(&self, x: &[[f64; 3]]) -> nalgebra::DMatrix<f64> {
        nodes_mobility(&self.kernel, self.quadrature.as_ref(), x)
    }

    /// (d', theta' in degrees) of the rigid sheet with its centre at height `d`, tilted by
    /// `tilt_deg` from the wall plane (as `continuum::Plate::beside_wall`), under gravity
    /// (cos alpha, -sin alpha, 0) with its weight 4 spread by the nodes' areas.
    pub fn rates(&self, d: f64, tilt_deg: f64, alpha_deg: f64) -> Option<[f64; 2]> {
        let (u, w) = self.motion(d, tilt_deg, alpha_deg)?;
        Some([u[1], -w[2].to_degrees()])
    }

    /// The nodes at a state (placed as `continuum::Plate::beside_wall` places the plate);
    /// `None` when a node is not above the wall.
    fn positions(&self, d: f64, tilt_deg: f64) -> Option<Vec<[f64; 3]>> {
        let t = tilt_deg.to_radians();
        let (e1, e2) = ([t.cos(), -t.sin(), 0.0], [0.0, 0.0, -1.0]);
        let x: Vec<[f64; 3]> = self
            .mesh
            .rest
            .iter()
            .map(|p| std::array::from_fn(|i| [0.0, d, 0.0][i] + p[0] * e1[i] + p[1] * e2[i]))
            .collect();
        x.iter().all(|p| p[1] > 0.0).then_some(x)
    }

    /// The rigid motion (U, Omega) at a state; `None` when a node is not above the wall.
    fn motion(&self, d: f64, tilt_deg: f64, alpha_deg: f64) -> Option<([f64; 3], [f64; 3])> {
        let a = alpha_deg.to_radians();
        let x = self.positions(d, tilt_deg)?;
        let f: Vec<[f64; 3]> = self.mesh.areas.iter().map(|w| [w * a.cos(), -w * a.sin(), 0.0]).collect();
        rigid_motion_of(self.mobility(&x), &x, &f, [0.0, d, 0.0]).ok()
    }

    /// The 6 x 6 resistance matrix about the centre at a state, in the continuum's layout
    /// (`continuum::Resistance::matrix`: U then Omega, force then torque); `None` when a
    /// node is not above the wall or the mobility is singular.
    pub fn resistance(&self, d: f64, tilt_deg: f64) -> Option<[[f64; 6]; 6]> {
        let x = self.positions(d, tilt_deg)?;
        let r = resistance_of(self.mobility(&x), &x, [0.0, d, 0.0]).ok()?;
        Some(std::array::from_fn(|i| std::array::from_fn(|j| r[(i, j)])))
    }

    /// The glide state reached by Newton's method from (d, tilt), with its speed down the
    /// wall; `None` when there is none near.
    pub fn glide(&self, alpha_deg: f64, d: f64, tilt_deg: f64) -> Option<Glide> {
        let (d, th, j) = fixed_point(&mut |d, th| self.rates(d, th, alpha_deg), d, tilt_deg)?;
        let (u, _) = self.motion(d, th, alpha_deg)?;
        Some(characterise(d, th, j, u[0]))
    }
}

//! The plate, its panels and its resistance matrix.

use crate::green::image;
use crate::panel::{edges, rectangle, GAUSS4};

use crate::{cross, V3};

/// What can go wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ContinuumError {
    /// The plate touches or crosses the wall.
    #[error("the plate's lowest point is at y = {gap}: it must be above the wall y = 0")]
    NotAboveTheWall {
        /// The lowest point's height.
        gap: f64,
    },
    /// Too few panels to mean anything, or too many for a dense solve.
    #[error("{0} panels per side: give 2 to 64")]
    Panels(usize),
    /// A value that is not a finite number.
    #[error("{what} = {value}: not a finite number")]
    NotFinite {
        /// Which value.
        what: &'static str,
        /// It.
        value: f64,
    },
    /// The solve produced no finite answer.
    #[error("the boundary-element system could not be solved (a NaN in the solution)")]
    Singular,
}

/// Where the fluid is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fluid {
    /// Unbounded.
    Free,
    /// Above the no-slip wall y = 0.
    Wall,
}

/// A square plate of side 2: its centre and two orthonormal in-plane axes (the normal is
/// `e1 x e2`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plate {
    /// The centre.
    pub centre: V3,
    /// The first in-plane axis.
    pub e1: V3,
    /// The second in-plane axis.
    pub e2: V3,
}

impl Plate {
    /// At the origin, its normal along y.
    pub fn free() -> Plate {
        Plate { centre: [0.0; 3], e1: [1.0, 0.0, 0.0], e2: [0.0, 0.0, -1.0] }
    }

    /// Its centre at height `d` above the wall, tilted by `tilt_deg` from the wall plane
    /// about the z axis (0: parallel to the wall, normal along y); refused when it does not
    /// clear the wall.
    pub fn beside_wall(d: f64, tilt_deg: f64) -> Result<Plate, ContinuumError> {
        for (what, value) in [("d", d), ("tilt", tilt_deg)] {
            if !value.is_finite() {
                return Err(ContinuumError::NotFinite { what, value });
            }
        }
        let t = tilt_deg.to_radians();
        let p = Plate { centre: [0.0, d, 0.0], e1: [t.cos(), -t.sin(), 0.0], e2: [0.0, 0.0, -1.0] };
        if p.gap() <= 0.0 {
            return Err(ContinuumError::NotAboveTheWall { gap: p.gap() });
        }
        Ok(p)
    }

    /// The unit normal.
    pub fn normal(&self) -> V3 {
        cross(self.e1, self.e2)
    }

    /// The height of its lowest point above y = 0.
    pub fn gap(&self) -> f64 {
        self.centre[1] - self.e1[1].abs() - self.e2[1].abs()
    }

    fn at(&self, s: f64, t: f64) -> V3 {
        std::array::from_fn(|i| self.centre[i] + s * self.e1[i] + t * self.e2[i])
    }
}

/// The 6 x 6 resistance matrix of a plate: (F, T) = R (U, Omega), the force and the torque
/// about the centre that the plate exerts on the fluid when it translates with U and
/// rotates with Omega (viscosity 1). Symmetric positive definite.
#[derive(Debug, Clone, PartialEq)]
pub struct Resistance {
    /// Rows and columns: U_x, U_y, U_z, Omega_x, Omega_y, Omega_z.
    pub matrix: [[f64; 6]; 6],
    /// Panels per side.
    pub panels: usize,
}

/// One panel: its parameter rectangle, centre and area.
struct Panel {
    s: (f64, f64),
    t: (f64, f64),
    centre: V3,
    area: f64,
}

fn panels(plate: &Plate, n: usize) -> Vec<Panel> {
    let e = edges(n);
    let mut out = Vec::with_capacity(n * n);
    for i in 0..n {
        for j in 0..n {
            let (s, t) = ((e[i], e[i + 1]), (e[j], e[j + 1]));
            let centre = plate.at(0.5 * (s.0 + s.1), 0.5 * (t.0 + t.1));
            out.push(Panel { s, t, centre, area: (s.1 - s.0) * (t.1 - t.0) });
        }
    }
    out
}

/// The free-space kernel integrated over panel `p` at the centre of panel `m` (both in the
/// plate's plane), in global components: the integral of delta/r + r r/r^3.
fn free_block(plate: &Plate, p: &Panel, m: &Panel) -> [[f64; 3]; 3] {
    let (sm, tm) = (0.5 * (m.s.0 + m.s.1), 0.5 * (m.t.0 + m.t.1));
    // y - x in the plane: the integration variable minus the target
    let [i0, iss, itt, ist] = rectangle(p.s.0 - sm, p.s.1 - sm, p.t.0 - tm, p.t.1 - tm);
    let local = [[i0 + iss, ist, 0.0], [ist, i0 + itt, 0.0], [0.0, 0.0, i0]];
    let q = [plate.e1, plate.e2, plate.normal()];
    std::array::from_fn(|i| {
        std::array::from_fn(|j| {
            let mut v = 0.0;
            for a in 0..3 {
                for b in 0..3 {
                    v += q[a][i] * local[a][b] * q[b][j];
                }
            }
            v
        })
    })
}

/// The image kernel integrated over panel `p` at `x`: Gauss quadrature on sub-panels no
/// larger than half the distance from `x` to the panel's image.
fn image_block(plate: &Plate, p: &Panel, x: V3) -> [[f64; 3]; 3] {
    let low =
        [plate.at(p.s.0, p.t.0), plate.at(p.s.1, p.t.0), plate.at(p.s.0, p.t.1), plate.at(p.s.1, p.t.1)]
            .iter()
            .map(|c| c[1])
            .fold(f64::INFINITY, f64::min);
    let dist = x[1] + low;
    let size = (p.s.1 - p.s.0).max(p.t.1 - p.t.0);
    let k = ((2.0 * size / dist).ceil() as usize).clamp(1, 32);
    let (hs, ht) = ((p.s.1 - p.s.0) / k as f64, (p.t.1 - p.t.0) / k as f64);
    let mut out = [[0.0; 3]; 3];
    for a in 0..k {
        for b in 0..k {
            let (s0, t0) = (p.s.0 + a as f64 * hs, p.t.0 + b as f64 * ht);
            for (u, wu) in GAUSS4 {
                for (v, wv) in GAUSS4 {
                    let y = plate.at(s0 + 0.5 * hs * (u + 1.0), t0 + 0.5 * ht * (v + 1.0));
                    let w = 0.25 * hs * ht * wu * wv;
                    let g = image(x, y);
                    for i in 0..3 {
                        for j in 0..3 {
                            out[i][j] += w * g[i][j];
                        }
                    }
                }
            }
        }
    }
    out
}

/// The resistance matrix of `plate` in `fluid`, with `n` x `n` panels.
pub fn resistance(plate: &Plate, fluid: Fluid, n: usize) -> Result<Resistance, ContinuumError> {
    if !(2..=64).contains(&n) {
        return Err(ContinuumError::Panels(n));
    }
    if fluid == Fluid::Wall && plate.gap() <= 0.0 {
        return Err(ContinuumError::NotAboveTheWall { gap: plate.gap() });
    }
    let ps = panels(plate, n);
    let dim = 3 * ps.len();
    let scale = 1.0 / (8.0 * std::f64::consts::PI);
    let mut a = faer::Mat::<f64>::zeros(dim, dim);
    for (mi, m) in ps.iter().enumerate() {
        for (pi, p) in ps.iter().enumerate() {
            let mut blk = free_block(plate, p, m);
            if fluid == Fluid::Wall {
                let b = image_block(plate, p, m.centre);
                for i in 0..3 {
                    for j in 0..3 {
                        blk[i][j] += b[i][j];
                    }
                }
            }
            for i in 0..3 {
                for j in 0..3 {
                    a[(3 * mi + i, 3 * pi + j)] = scale * blk[i][j];
                }
            }
        }
    }
    // the six rigid motions: u(x) = U + Omega x (x - c) at every collocation point
    let mut rhs = faer::Mat::<f64>::zeros(dim, 6);
    for (mi, m) in ps.iter().enumerate() {
        let r: V3 = std::array::from_fn(|i| m.centre[i] - plate.centre[i]);
        for e in 0..3 {
            let mut unit = [0.0; 3];
            unit[e] = 1.0;
            rhs[(3 * mi + e, e)] = 1.0;
            let w = cross(unit, r);
            for i in 0..3 {
                rhs[(3 * mi + i, 3 + e)] = w[i];
            }
        }
    }
    let f = solve_sequential(a, rhs);
    let mut matrix = [[0.0; 6]; 6];
    for col in 0..6 {
        let (mut force, mut torque) = ([0.0; 3], [0.0; 3]);
        for (pi, p) in ps.iter().enumerate() {
            let fp: V3 = std::array::from_fn(|i| f[(3 * pi + i, col)] * p.area);
            let r: V3 = std::array::from_fn(|i| p.centre[i] - plate.centre[i]);
            let t = cross(r, fp);
            for i in 0..3 {
                force[i] += fp[i];
                torque[i] += t[i];
            }
        }
        for i in 0..3 {
            matrix[i][col] = force[i];
            matrix[3 + i][col] = torque[i];
        }
    }
    if matrix.iter().flatten().any(|v| !v.is_finite()) {
        return Err(ContinuumError::Singular);
    }
    Ok(Resistance { matrix, panels: n })
}

/// A^-1 b by faer's LU with partial pivoting, called with its parallelism explicit and
/// sequential, so that the bits do not depend on the machine's cores (faer's solver types
/// read a process-wide setting instead; this is the same algorithm, the same factors).
fn solve_sequential(mut a: faer::Mat<f64>, mut b: faer::Mat<f64>) -> faer::Mat<f64> {
    use faer::dyn_stack::{MemBuffer, MemStack};
    use faer::linalg::lu::partial_pivoting::{factor, solve};
    let (n, par) = (a.nrows(), faer::Par::Seq);
    let (mut fwd, mut bwd) = (vec![0usize; n], vec![0usize; n]);
    let mut buf = MemBuffer::new(factor::lu_in_place_scratch::<usize, f64>(n, n, par, Default::default()));
    factor::lu_in_place(a.as_mut(), &mut fwd, &mut bwd, par, MemStack::new(&mut buf), Default::default());
    let l = faer::Mat::from_fn(n, n, |i, j| match i.cmp(&j) {
        std::cmp::Ordering::Greater => a[(i, j)],
        std::cmp::Ordering::Equal => 1.0,
        std::cmp::Ordering::Less => 0.0,
    });
    let u = faer::Mat::from_fn(n, n, |i, j| if i <= j { a[(i, j)] } else { 0.0 });
    let mut buf = MemBuffer::new(solve::solve_in_place_scratch::<usize, f64>(n, b.ncols(), par));
    let perm = faer::perm::PermRef::new_checked(&fwd, &bwd, n);
    solve::solve_in_place_with_conj(
        l.as_ref(),
        u.as_ref(),
        perm,
        faer::Conj::No,
        b.as_mut(),
        par,
        MemStack::new(&mut buf),
    );
    b
}

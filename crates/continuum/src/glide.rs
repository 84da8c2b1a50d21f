//! The rigid plate sedimenting beside the wall: its velocity and rotation under gravity
//! tilted toward the wall, and the glide states, where it neither approaches nor leaves
//! the wall and does not turn.
//!
//! Conventions (settle's, for a tilted wall): the wall is y = 0, gravity is g_hat =
//! (cos alpha, -sin alpha, 0) (alpha = 0: a vertical wall, gravity along it), the weight
//! is 4 (body force 1 per unit area on the plate's area 4) and acts at the centre, so the
//! torque about the centre is zero. The plate's state is its centre's height d and its
//! tilt theta from the wall plane about z (`Plate::beside_wall`); d' = U_y and theta' =
//! -Omega_z.

use crate::plate::{resistance, ContinuumError, Fluid, Plate};
use crate::V3;

/// The plate's rigid motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    /// Velocity of the centre.
    pub u: V3,
    /// Angular velocity.
    pub omega: V3,
}

/// Solves the 6 x 6 system `m x = b` by Gaussian elimination with partial pivoting.
fn solve6(m: &[[f64; 6]; 6], b: [f64; 6]) -> Option<[f64; 6]> {
    let mut a = [[0.0; 7]; 6];
    for i in 0..6 {
        a[i][..6].copy_from_slice(&m[i]);
        a[i][6] = b[i];
    }
    for c in 0..6 {
        let p = (c..6).max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))?;
        a.swap(c, p);
        if a[c][c] == 0.0 {
            return None;
        }
        for r in c + 1..6 {
            let f = a[r][c] / a[c][c];
            for k in c..7 {
                a[r][k] -= f * a[c][k];
            }
        }
    }
    let mut x = [0.0; 6];
    for i in (0..6).rev() {
        let s = a[i][6] - (i + 1..6).map(|k| a[i][k] * x[k]).sum::<f64>();
        x[i] = s / a[i][i];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// The settling motion of the plate at height `d` and tilt `tilt_deg` beside a wall
/// tilted by `alpha_deg` (`n` panels per side).
pub fn settling(d: f64, tilt_deg: f64, alpha_deg: f64, n: usize) -> Result<Motion, ContinuumError> {
    let plate = Plate::beside_wall(d, tilt_deg)?;
    let r = resistance(&plate, Fluid::Wall, n)?;
    let a = alpha_deg.to_radians();
    let force = [4.0 * a.cos(), -4.0 * a.sin(), 0.0, 0.0, 0.0, 0.0];
    let x = solve6(&r.matrix, force).ok_or(ContinuumError::Singular)?;
    Ok(Motion { u: [x[0], x[1], x[2]], omega: [x[3], x[4], x[5]] })
}

/// (d', theta' in degrees per unit time) at a state.
fn rates(d: f64, tilt_deg: f64, alpha_deg: f64, n: usize) -> Result<[f64; 2], ContinuumError> {
    let m = settling(d, tilt_deg, alpha_deg, n)?;
    Ok([m.u[1], -m.omega[2].to_degrees()])
}

/// A glide state: the plate at a steady height and tilt, moving along the wall.
#[derive(Debug, Clone, PartialEq)]
pub struct Glide {
    /// The centre's height.
    pub d: f64,
    /// The lowest point's height.
    pub gap: f64,
    /// The tilt from the wall plane, degrees.
    pub tilt_deg: f64,
    /// The speed down the wall (along +x).
    pub u_along: f64,
    /// The eigenvalues of the linearised (d, theta) dynamics there, as (re, im) pairs
    /// (theta in degrees).
    pub eigenvalues: [(f64, f64); 2],
    /// Whether both have negative real parts.
    pub stable: bool,
}

/// Newton's method on (d', theta') = 0 from (d, tilt), finite differences for the
/// Jacobian; `None` when it leaves the fluid or does not converge.
fn newton(d: f64, th: f64, alpha_deg: f64, n: usize) -> Option<(f64, f64, [[f64; 2]; 2])> {
    fixed_point(&mut |d, th| rates(d, th, alpha_deg, n).ok(), d, th)
}

/// Newton's method on `rates(d, theta) = (d', theta')` = 0 (theta in degrees) from
/// (d, theta): finite differences for the Jacobian, steps damped to half the gap and 10
/// degrees; the state and the Jacobian there, or `None` when `rates` fails, the state
/// leaves the fluid (a gap below 0.01) or 20 steps do not converge. For any model of the
/// plate's motion: the continuum's or the discrete sheet's.
pub fn fixed_point(
    rates: &mut dyn FnMut(f64, f64) -> Option<[f64; 2]>,
    mut d: f64,
    mut th: f64,
) -> Option<(f64, f64, [[f64; 2]; 2])> {
    for _ in 0..20 {
        let f = rates(d, th)?;
        let (hd, ht) = (1e-5 * d.max(0.1), 1e-3);
        let fd = rates(d + hd, th)?;
        let ft = rates(d, th + ht)?;
        let j = [[(fd[0] - f[0]) / hd, (ft[0] - f[0]) / ht], [(fd[1] - f[1]) / hd, (ft[1] - f[1]) / ht]];
        let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
        if det == 0.0 || !det.is_finite() {
            return None;
        }
        let dd = (j[1][1] * f[0] - j[0][1] * f[1]) / det;
        let dt = (-j[1][0] * f[0] + j[0][0] * f[1]) / det;
        // damped: never more than half the gap, never more than 10 degrees at once
        let gap = d - th.to_radians().sin().abs();
        let s = 1f64.min(0.5 * gap / dd.abs().max(1e-300)).min(10.0 / dt.abs().max(1e-300));
        d -= s * dd;
        th -= s * dt;
        // a start that runs onto the wall (or edge-on) has no glide to find; a gap below
        // 0.01 is not resolved by the panels either
        if d - th.to_radians().sin().abs() <= 0.01 || th.abs() >= 89.0 {
            return None;
        }
        if (s * dd).abs() < 1e-9 && (s * dt).abs() < 1e-7 {
            return Some((d, th, j));
        }
    }
    None
}

/// The glide states of the plate beside a wall tilted by `alpha_deg`, found by Newton's
/// method from a grid of starts (heights `d` and tilts in `tilts_deg`); each distinct state
/// once, sorted by height.
pub fn glides(
    alpha_deg: f64,
    n: usize,
    heights: &[f64],
    tilts_deg: &[f64],
) -> Result<Vec<Glide>, ContinuumError> {
    let mut found: Vec<Glide> = Vec::new();
    for &th in tilts_deg {
        for &d in heights {
            if d - th.to_radians().sin().abs() <= 0.0 {
                continue;
            }
            let Some((d, th, j)) = newton(d, th, alpha_deg, n) else { continue };
            if found.iter().any(|g| (g.d - d).abs() < 1e-4 && (g.tilt_deg - th).abs() < 1e-2) {
                continue;
            }
            found.push(state(d, th, j, alpha_deg, n)?);
        }
    }
    found.sort_by(|a, b| a.d.total_cmp(&b.d));
    Ok(found)
}

/// The glide state at (d, th) with the Jacobian `j` of its dynamics there.
fn state(d: f64, th: f64, j: [[f64; 2]; 2], alpha_deg: f64, n: usize) -> Result<Glide, ContinuumError> {
    let m = settling(d, th, alpha_deg, n)?;
    Ok(characterise(d, th, j, m.u[0]))
}

/// A glide state from its (d, theta), the Jacobian `j` of (d', theta') there and its speed
/// down the wall.
pub fn characterise(d: f64, th: f64, j: [[f64; 2]; 2], u_along: f64) -> Glide {
    let (tr, det) = (j[0][0] + j[1][1], j[0][0] * j[1][1] - j[0][1] * j[1][0]);
    let disc = 0.25 * tr * tr - det;
    let eigenvalues = if disc >= 0.0 {
        [(0.5 * tr + disc.sqrt(), 0.0), (0.5 * tr - disc.sqrt(), 0.0)]
    } else {
        [(0.5 * tr, (-disc).sqrt()), (0.5 * tr, -(-disc).sqrt())]
    };
    Glide {
        d,
        gap: d - th.to_radians().sin().abs(),
        tilt_deg: th,
        u_along,
        eigenvalues,
        stable: eigenvalues.iter().all(|e| e.0 < 0.0),
    }
}

/// The glide state `g` (found with fewer panels) followed to `n` panels per side by
/// Newton's method from it: how the state converges in the panel count. `None` when it is
/// lost.
pub fn follow(g: &Glide, alpha_deg: f64, n: usize) -> Result<Option<Glide>, ContinuumError> {
    match newton(g.d, g.tilt_deg, alpha_deg, n) {
        Some((d, th, j)) => Ok(Some(state(d, th, j, alpha_deg, n)?)),
        None => Ok(None),
    }
}

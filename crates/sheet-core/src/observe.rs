//! Observables sampled along a run (docs/MODEL-CHOICES.md section 8), in the crate's units: lengths in
//! a, velocities in Delta_rho g h0 a / eta, energies in Delta_rho g h0 a^3.

use serde::Serialize;

use crate::forces::{min_self_gap, wrinkling};
use crate::scene::Scene;
use crate::vec3::{add, cross, dot, norm, scale, sub, V3};

/// One sample of the observables.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Sample {
    /// Simulated time.
    pub t: f64,
    /// Area-weighted centre of mass.
    pub com: V3,
    /// Velocity of the centre of mass.
    pub v_com: V3,
    /// Settling velocity, v_com . g_hat.
    pub v_sed: f64,
    /// Lateral drift: displacement of the centre of mass across g_hat since t = 0.
    pub drift: f64,
    /// Wall-normal distance of the centre of mass (its y); wall scenes only.
    pub d: Option<f64>,
    /// Smallest node-to-wall distance; wall scenes only.
    pub min_wall_gap: Option<f64>,
    /// Wrinkling parameter B = sum (1 - cos theta).
    pub b: f64,
    /// Area-weighted mean unit normal.
    pub normal: V3,
    /// Angle between the mean normal and e_perp, degrees (90 = perpendicular to gravity).
    pub phi_deg: f64,
    /// Energy of each included term, by name.
    pub energies: Vec<(&'static str, f64)>,
    /// Largest principal in-plane strain |lambda - 1|.
    pub max_strain: f64,
    /// Smallest distance between nodes that are not 3-ring neighbours, capped at
    /// `SELF_GAP_RANGE` (so a value below the cap means the sheet nearly touches itself).
    pub min_self_gap: f64,
}

/// The range within which `min_self_gap` is measured.
pub const SELF_GAP_RANGE: f64 = 0.25;

/// Area-weighted centre of mass.
pub fn centre_of_mass(areas: &[f64], x: &[V3]) -> V3 {
    let total: f64 = areas.iter().sum();
    let mut c = [0.0; 3];
    for (a, p) in areas.iter().zip(x) {
        c = add(c, scale(*a, *p));
    }
    scale(1.0 / total, c)
}

impl Sample {
    /// Observes configuration `x` with node velocities `v` at time `t`; `com0` is the
    /// initial centre of mass.
    pub fn observe(scene: &Scene, t: f64, x: &[V3], v: &[V3], com0: V3) -> Sample {
        let areas = &scene.mesh.areas;
        let com = centre_of_mass(areas, x);
        let v_com = centre_of_mass(areas, v);
        let disp = sub(com, com0);
        let along = dot(disp, scene.g_hat);
        let drift = norm(sub(disp, scale(along, scene.g_hat)));
        let mut nsum = [0.0; 3];
        for t in &scene.mesh.triangles {
            nsum = add(nsum, cross(sub(x[t[1]], x[t[0]]), sub(x[t[2]], x[t[0]])));
        }
        let normal = scale(1.0 / norm(nsum), nsum);
        let phi_deg = dot(normal, scene.e_perp).clamp(-1.0, 1.0).acos().to_degrees();
        let wall = scene.has_wall();
        Sample {
            t,
            com,
            v_com,
            v_sed: dot(v_com, scene.g_hat),
            drift,
            d: wall.then_some(com[1]),
            min_wall_gap: wall.then(|| x.iter().map(|p| p[1]).fold(f64::INFINITY, f64::min)),
            b: wrinkling(&scene.mesh, x),
            normal,
            phi_deg,
            energies: scene.terms.energies(x),
            max_strain: scene.terms.membrane.max_strain(x),
            min_self_gap: min_self_gap(x, SELF_GAP_RANGE, &scene.mesh.ring3),
        }
    }
}

//! Truncated Lennard-Jones repulsions (docs/MODEL-CHOICES.md section 5).
//!
//! Self-repulsion: E = 4 phi0 [(s/r)^12 - (s/r)^6] for r < s between nodes that are not
//! within 3 rings of each other on the rest mesh. Pairs come from a neighbour list built
//! with a spatial grid (O(N)) and reused until some node has moved, relative to the mean
//! displacement, by more than half the list's skin; a sheet far from touching itself has an
//! empty list and the term costs one O(N) displacement check. A list rebuilt again within
//! 8 evaluations doubles its skin (up to 8 sigma). Forces are summed over the
//! interacting pairs in lexicographic order, so the result does not depend on when the list
//! was built (a resumed run gives the same bits).
//!
//! Wall repulsion: E = 4 phi_w [(d_lim/y)^12 - (d_lim/y)^6] for y < d_lim, acting along the
//! wall normal (the y axis) only.

use super::ForceTerm;
use crate::error::RhsError;
use crate::vec3::{add_to, dot, moved_beyond, scale, sub, sub_from, V3};

/// Self-repulsion between non-neighbouring nodes.
#[derive(Debug, Clone)]
pub struct SelfRepulsion {
    sigma: f64,
    phi0: f64,
    skin: f64,
    ring3: Vec<Vec<usize>>,
    /// Candidate pairs (i < j), sorted, within sigma + skin at the last build.
    pairs: Vec<(u32, u32)>,
    /// Positions at the last build (empty: never built).
    reference: Vec<V3>,
    rebuilds: u64,
    /// Evaluations so far, and at the last build: a list rebuilt again within a few
    /// evaluations (the stages of a long implicit step lie far apart) gets a wider skin.
    evals: u64,
    built_at: u64,
}

impl SelfRepulsion {
    /// Repulsion of range `sigma` and strength `phi0`; `ring3` lists, per node, the sorted
    /// nodes it never interacts with.
    pub fn new(sigma: f64, phi0: f64, ring3: Vec<Vec<usize>>) -> SelfRepulsion {
        SelfRepulsion {
            sigma,
            phi0,
            skin: sigma,
            ring3,
            pairs: Vec::new(),
            reference: Vec::new(),
            rebuilds: 0,
            evals: 0,
            built_at: 0,
        }
    }

    /// How many times the neighbour list was rebuilt.
    pub fn rebuilds(&self) -> u64 {
        self.rebuilds
    }

    /// Number of candidate pairs in the current neighbour list.
    pub fn candidate_pairs(&self) -> usize {
        self.pairs.len()
    }

    fn pair_energy(&self, r2: f64) -> f64 {
        let s6 = (self.sigma * self.sigma / r2).powi(3);
        4.0 * self.phi0 * (s6 * s6 - s6)
    }

    fn needs_rebuild(&self, x: &[V3]) -> bool {
        moved_beyond(x, &self.reference, 0.5 * self.skin, [true; 3])
    }
}

/// Pairs (i < j), sorted, closer than `radius` and not within 3 rings, found with a grid of
/// cells of size `radius`: a node's partners lie in its cell and the 26 around it. The
/// nodes are sorted by cell, so each occupied cell finds the three cells along z of each of
/// its 9 (x, y) columns with one binary search.
fn close_pairs(x: &[V3], radius: f64, ring3: &[Vec<usize>]) -> Vec<(u32, u32)> {
    let cell = |p: V3| -> [i64; 3] {
        [(p[0] / radius).floor() as i64, (p[1] / radius).floor() as i64, (p[2] / radius).floor() as i64]
    };
    let mut order: Vec<([i64; 3], u32)> = x.iter().enumerate().map(|(i, p)| (cell(*p), i as u32)).collect();
    order.sort_unstable();
    let r2max = radius * radius;
    let mut pairs = Vec::new();
    let mut a = 0;
    while a < order.len() {
        let key = order[a].0;
        let b = a + order[a..].iter().take_while(|e| e.0 == key).count();
        for dx in -1..=1i64 {
            for dy in -1..=1i64 {
                let (cx, cy) = (key[0].saturating_add(dx), key[1].saturating_add(dy));
                let first = [cx, cy, key[2].saturating_sub(1)];
                let last = [cx, cy, key[2].saturating_add(1)];
                let lo = order.partition_point(|e| e.0 < first);
                let hi = lo + order[lo..].iter().take_while(|e| e.0 <= last).count();
                for &(_, i) in &order[a..b] {
                    let (i, p) = (i as usize, x[i as usize]);
                    for &(_, j) in &order[lo..hi] {
                        let j = j as usize;
                        if j <= i {
                            continue;
                        }
                        let dv = sub(x[j], p);
                        if dot(dv, dv) < r2max && ring3[i].binary_search(&j).is_err() {
                            pairs.push((i as u32, j as u32));
                        }
                    }
                }
            }
        }
        a = b;
    }
    pairs.sort_unstable();
    pairs
}

/// Smallest distance between two nodes that are not within 3 rings of each other, if any
/// pair is closer than `radius` (else `radius`): how near the sheet is to touching itself.
pub fn min_self_gap(x: &[V3], radius: f64, ring3: &[Vec<usize>]) -> f64 {
    close_pairs(x, radius, ring3)
        .iter()
        .map(|&(i, j)| {
            let d = sub(x[j as usize], x[i as usize]);
            dot(d, d).sqrt()
        })
        .fold(radius, f64::min)
}

impl ForceTerm for SelfRepulsion {
    fn name(&self) -> &'static str {
        "self_repulsion"
    }

    fn energy(&self, x: &[V3]) -> f64 {
        let r2 = |&(i, j): &(u32, u32)| {
            let d = sub(x[j as usize], x[i as usize]);
            dot(d, d)
        };
        if !self.needs_rebuild(x) {
            // the forces' list still holds every pair within sigma: the same pairs in the
            // same (sorted) order as a fresh search, without the search
            let s2 = self.sigma * self.sigma;
            return self.pairs.iter().map(r2).filter(|&r2| r2 < s2).map(|r2| self.pair_energy(r2)).sum();
        }
        close_pairs(x, self.sigma, &self.ring3).iter().map(|p| self.pair_energy(r2(p))).sum()
    }

    fn add_forces(&mut self, x: &[V3], f: &mut [V3]) -> Result<(), RhsError> {
        if self.needs_rebuild(x) {
            if let Some(node) = x.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
                return Err(RhsError::NonFinite { what: "position", node });
            }
            if self.rebuilds > 0 && self.evals - self.built_at < 8 {
                // the list's range changes which pairs are candidates, never which interact
                // (those within sigma, summed in order), so no result's bits
                self.skin = (2.0 * self.skin).min(8.0 * self.sigma);
            }
            self.pairs = close_pairs(x, self.sigma + self.skin, &self.ring3);
            self.reference.clear();
            self.reference.extend_from_slice(x);
            self.rebuilds += 1;
            self.built_at = self.evals;
        }
        self.evals += 1;
        let s2 = self.sigma * self.sigma;
        for &(i, j) in &self.pairs {
            let (i, j) = (i as usize, j as usize);
            let d = sub(x[j], x[i]);
            let r2 = dot(d, d);
            if r2 >= s2 {
                continue;
            }
            // -dE/dr / r, with E(r) = 4 phi0 (s^12 r^-12 - s^6 r^-6)
            let s6 = (s2 / r2).powi(3);
            let coef = 4.0 * self.phi0 * (12.0 * s6 * s6 - 6.0 * s6) / r2;
            let fij = scale(coef, d);
            add_to(&mut f[j], fij);
            sub_from(&mut f[i], fij);
        }
        Ok(())
    }
}

/// Wall-normal repulsion from the wall y = 0: on every node within d_lim (the paper's
/// reading), or on the centre of mass (`wall.repulsion_on = "centre"`).
#[derive(Debug, Clone)]
pub struct WallRepulsion {
    d_lim: f64,
    phi_w: f64,
    /// On the centre of mass: each node's share of the mass (its area over the total), in
    /// node order; `None`: on every node.
    centre: Option<Vec<f64>>,
}

impl WallRepulsion {
    /// Repulsion of every node within `d_lim` of the wall with strength `phi_w`.
    pub fn new(d_lim: f64, phi_w: f64) -> WallRepulsion {
        WallRepulsion { d_lim, phi_w, centre: None }
    }

    /// The same potential of the centre of mass's height y_c = sum w_i y_i (w_i = the
    /// node's area over the sheet's), its force -W'(y_c) w_i on node i.
    pub fn on_centre(d_lim: f64, phi_w: f64, areas: &[f64]) -> WallRepulsion {
        let total: f64 = areas.iter().sum();
        WallRepulsion { d_lim, phi_w, centre: Some(areas.iter().map(|a| a / total).collect()) }
    }

    /// Whether the term acts on the centre of mass (it then couples every node: the
    /// approximate Jacobian leaves it out).
    pub fn on_the_centre(&self) -> bool {
        self.centre.is_some()
    }

    /// W(y) = 4 phi_w ((d_lim/y)^12 - (d_lim/y)^6) below d_lim, 0 above.
    fn potential(&self, y: f64) -> f64 {
        if y < self.d_lim {
            let s6 = (self.d_lim / y).powi(6);
            4.0 * self.phi_w * (s6 * s6 - s6)
        } else {
            0.0
        }
    }

    /// -W'(y), the repulsion's push away from the wall at height y.
    fn push(&self, y: f64) -> f64 {
        if y < self.d_lim {
            let s6 = (self.d_lim / y).powi(6);
            4.0 * self.phi_w * (12.0 * s6 * s6 - 6.0 * s6) / y
        } else {
            0.0
        }
    }

    fn centre_height(w: &[f64], x: &[V3]) -> f64 {
        w.iter().zip(x).map(|(w, p)| w * p[1]).sum()
    }
}

impl ForceTerm for WallRepulsion {
    fn name(&self) -> &'static str {
        "wall_repulsion"
    }

    fn energy(&self, x: &[V3]) -> f64 {
        match &self.centre {
            None => x.iter().map(|p| self.potential(p[1])).sum(),
            Some(w) => self.potential(Self::centre_height(w, x)),
        }
    }

    fn add_forces(&mut self, x: &[V3], f: &mut [V3]) -> Result<(), RhsError> {
        if let Some(w) = &self.centre {
            let yc = Self::centre_height(w, x);
            if !(yc > 0.0) {
                let node = x.iter().position(|p| !(p[1] > 0.0)).unwrap_or(0);
                return Err(RhsError::WallPenetration { node, y: x[node][1] });
            }
            let push = self.push(yc);
            if push != 0.0 {
                for (fi, wi) in f.iter_mut().zip(w) {
                    fi[1] += push * wi;
                }
            }
            return Ok(());
        }
        for (node, (p, fi)) in x.iter().zip(f.iter_mut()).enumerate() {
            let y = p[1];
            if y < self.d_lim {
                if !(y > 0.0) {
                    return Err(RhsError::WallPenetration { node, y });
                }
                fi[1] += self.push(y);
            }
        }
        Ok(())
    }
}

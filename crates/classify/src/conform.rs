//! The free-space conformation of a final shape (criteria `CONFORM`): flat, a taco that is
//! convex (an open U) or concave (its wings curl in), a bowl, or complex.
//!
//! Decided on the whole final shape, in three steps. (1) The height along gravity over the
//! rest coordinates is fitted by a quadratic form: flat if B < `FLAT_B`; complex if the fit
//! leaves more than `COMPLEX_RESIDUAL` of the height's range unexplained; a bowl unless the
//! smaller principal curvature is below `TACO_RATIO` of the larger (|k2| < 0.5 |k1|). (2)
//! A taco is bent about one axis, the fold axis (perpendicular to k1's direction in the
//! rest plane), so its lines along that axis stay straight in space; where the sheet's
//! middle half has lines straying from straight lines by more than `COMPLEX_RULING` of the
//! side (the median over strips one node spacing wide of their RMS distance from a surface
//! straight along them, `ruling_dev`), it is folded more than once: complex. (3) The middle cross-section across the fold, seen along gravity: an open U
//! has its wing tips as its widest points (`tip_ratio` = tip separation over widest
//! extent = 1); where the wings curl in, the tips come closer than `CONCAVE_TIP_RATIO` of
//! the widest extent: a concave taco. At n = 25, t = 400 (free-space-terminal.toml) the
//! tip ratio falls from 1.00 (E_G = 8, 13) through 0.86, 0.53, 0.35, 0.18 to 0.03
//! (E_G = 18, 28, 40, 60, 100), and the ruling deviation is at most 0.0035 of the side
//! up to E_G = 100 and 0.098, 0.104 at E_G = 150, 198.

use std::collections::BTreeMap;

use crate::{metric, threshold as T, Phase};

/// A run's final shape: node positions and the unit vector of gravity.
#[derive(Debug, Clone, Copy)]
pub struct FinalShape<'a> {
    /// Node positions, in the mesh's order (the order of the rest coordinates).
    pub positions: &'a [[f64; 3]],
    /// Unit vector along gravity.
    pub gravity: [f64; 3],
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// The unit eigenvector of the largest eigenvalue of a symmetric positive semi-definite
/// 3 x 3 matrix, by power iteration from its largest column (`None` for a zero matrix).
fn principal(c: [[f64; 3]; 3]) -> Option<[f64; 3]> {
    let norm = |v: [f64; 3]| dot(v, v).sqrt();
    let mut v = (0..3).map(|i| c[i]).max_by(|a, b| norm(*a).total_cmp(&norm(*b)))?;
    for _ in 0..200 {
        let n = norm(v);
        if n == 0.0 || !n.is_finite() {
            return None;
        }
        let u = [v[0] / n, v[1] / n, v[2] / n];
        v = [dot(c[0], u), dot(c[1], u), dot(c[2], u)];
    }
    let n = norm(v);
    (n > 0.0 && n.is_finite()).then(|| [v[0] / n, v[1] / n, v[2] / n])
}

/// Mean and covariance (per point) of points.
fn covariance(pts: &[[f64; 3]]) -> ([f64; 3], [[f64; 3]; 3]) {
    let k = pts.len().max(1) as f64;
    let mut m = [0.0; 3];
    for p in pts {
        for i in 0..3 {
            m[i] += p[i] / k;
        }
    }
    let mut c = [[0.0; 3]; 3];
    for p in pts {
        for i in 0..3 {
            for j in 0..3 {
                c[i][j] += (p[i] - m[i]) * (p[j] - m[j]) / k;
            }
        }
    }
    (m, c)
}

/// RMS distance of a strip's points from the best surface that is straight along the
/// strip: positions fitted by least squares on 1, t, du, du^2 (t along the strip, du
/// across it from the strip's middle), each coordinate apart, by Gram-Schmidt (columns that
/// vanish, as du does on a strip of one grid line, left out). A strip of a surface bent
/// about lines along it fits to the curvature's third order; a line bent sideways does not.
fn off_straight(strip: &[(f64, f64, [f64; 3])], spacing: f64) -> f64 {
    let cols: [fn(f64, f64) -> f64; 4] = [|_, _| 1.0, |_, t| t, |du, _| du, |du, _| du * du];
    // du only where the strip has width: on a strip of one grid line du is rounding (or a
    // fold direction a hair off the grid's, du proportional to t), and a du^2 column
    // would then fit the bend along the strip that this is to see
    let wide = strip.iter().map(|s| s.0.abs()).fold(0.0, f64::max) > 1e-3 * spacing;
    let mut basis: Vec<Vec<f64>> = Vec::new();
    for f in cols.into_iter().take(if wide { 4 } else { 2 }) {
        let mut v: Vec<f64> = strip.iter().map(|(du, t, _)| f(*du, *t)).collect();
        let scale = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        for b in &basis {
            let c: f64 = v.iter().zip(b).map(|(x, y)| x * y).sum();
            v.iter_mut().zip(b).for_each(|(x, y)| *x -= c * y);
        }
        let n = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        if n > 1e-9 * scale.max(1e-300) {
            basis.push(v.iter().map(|x| x / n).collect());
        }
    }
    let mut sum = 0.0;
    for k in 0..3 {
        // about the strip's mean first: far from the origin the basis's small loss of
        // orthogonality would otherwise leak the offset into the residual
        let mean = strip.iter().map(|s| s.2[k]).sum::<f64>() / strip.len().max(1) as f64;
        let mut r: Vec<f64> = strip.iter().map(|s| s.2[k] - mean).collect();
        for b in &basis {
            let c: f64 = r.iter().zip(b).map(|(x, y)| x * y).sum();
            r.iter_mut().zip(b).for_each(|(x, y)| *x -= c * y);
        }
        sum += r.iter().map(|x| x * x).sum::<f64>();
    }
    (sum / strip.len().max(1) as f64).sqrt()
}

/// The quadratic fit of the height over the rest coordinates: coefficients of
/// [X^2, Y^2, XY, X, Y, 1] and the RMS residual (`None` if the normal equations are
/// singular).
fn quadratic_fit(rest: &[[f64; 2]], along: &[f64]) -> Option<([f64; 6], f64)> {
    let rows: Vec<[f64; 6]> =
        rest.iter().map(|p| [p[0] * p[0], p[1] * p[1], p[0] * p[1], p[0], p[1], 1.0]).collect();
    let mut a = [[0.0; 7]; 6];
    for (r, w) in rows.iter().zip(along) {
        for i in 0..6 {
            for j in 0..6 {
                a[i][j] += r[i] * r[j];
            }
            a[i][6] += r[i] * w;
        }
    }
    for col in 0..6 {
        let piv = (col..6).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs())).unwrap_or(col);
        a.swap(col, piv);
        if a[col][col].abs() < 1e-300 {
            return None;
        }
        for r in 0..6 {
            if r != col {
                let f = a[r][col] / a[col][col];
                for c in col..7 {
                    a[r][c] -= f * a[col][c];
                }
            }
        }
    }
    let mut coef = [0.0; 6];
    for i in 0..6 {
        coef[i] = a[i][6] / a[i][i];
    }
    let resid = rows
        .iter()
        .zip(along)
        .map(|(r, w)| (w - r.iter().zip(&coef).map(|(x, c)| x * c).sum::<f64>()).powi(2))
        .sum::<f64>()
        / rows.len().max(1) as f64;
    Some((coef, resid.sqrt()))
}

/// The geometry of a taco: the rest coordinate across the fold (`u`, along k1's
/// direction) and along it (`t`) of every node, the node spacing and the side.
struct Fold {
    u: Vec<f64>,
    t: Vec<f64>,
    spacing: f64,
    side: f64,
}

impl Fold {
    fn new(rest: &[[f64; 2]], across: [f64; 2]) -> Fold {
        let u: Vec<f64> = rest.iter().map(|p| p[0] * across[0] + p[1] * across[1]).collect();
        let t: Vec<f64> = rest.iter().map(|p| -p[0] * across[1] + p[1] * across[0]).collect();
        let span = |v: &[f64]| {
            v.iter().cloned().fold(f64::MIN, f64::max) - v.iter().cloned().fold(f64::MAX, f64::min)
        };
        let side = span(&u).max(span(&t));
        let per_side = (rest.len() as f64).sqrt().max(2.0);
        Fold { spacing: side / (per_side - 1.0), side, u, t }
    }

    /// Median over the middle half (across the fold) of each line along the fold axis's
    /// RMS distance from a straight line, over the side.
    fn ruling_dev(&self, x: &[[f64; 3]]) -> f64 {
        let lo = self.u.iter().cloned().fold(f64::MAX, f64::min);
        let hi = self.u.iter().cloned().fold(f64::MIN, f64::max);
        let mid = 0.5 * (lo + hi);
        let mut strips: BTreeMap<i64, Vec<(f64, f64, [f64; 3])>> = BTreeMap::new();
        for (k, &u) in self.u.iter().enumerate() {
            // a strip is in by its centre (with a margin for rounding), so that a grid
            // line lying on the middle half's edge is never in by one bit and out by another
            let bin = ((u - lo) / self.spacing).round();
            let centre = lo + bin * self.spacing;
            if (centre - mid).abs() <= 0.25 * (hi - lo) + 1e-6 * self.spacing {
                strips.entry(bin as i64).or_default().push((u - centre, self.t[k], x[k]));
            }
        }
        let mut devs: Vec<f64> =
            strips.values().filter(|l| l.len() >= 6).map(|l| off_straight(l, self.spacing)).collect();
        if devs.is_empty() {
            return 0.0;
        }
        devs.sort_by(f64::total_cmp);
        devs[devs.len() / 2] / self.side
    }

    /// The middle cross-section across the fold seen along gravity: its wing tips'
    /// separation over its widest extent.
    fn tip_ratio(&self, x: &[[f64; 3]], g: [f64; 3]) -> Option<f64> {
        let lo = self.t.iter().cloned().fold(f64::MAX, f64::min);
        let hi = self.t.iter().cloned().fold(f64::MIN, f64::max);
        let mid = 0.5 * (lo + hi);
        let near = self.t.iter().map(|t| (t - mid).abs()).fold(f64::MAX, f64::min);
        let mut row: Vec<(f64, [f64; 3])> = (0..x.len())
            .filter(|&k| ((self.t[k] - mid).abs() - near).abs() <= 0.25 * self.spacing)
            .map(|k| {
                let a = dot(x[k], g);
                (self.u[k], [x[k][0] - a * g[0], x[k][1] - a * g[1], x[k][2] - a * g[2]])
            })
            .collect();
        if row.len() < 3 {
            return None;
        }
        row.sort_by(|a, b| a.0.total_cmp(&b.0));
        let pts: Vec<[f64; 3]> = row.iter().map(|r| r.1).collect();
        let (m, c) = covariance(&pts);
        let axis = principal(c)?;
        let w: Vec<f64> = pts.iter().map(|p| dot([p[0] - m[0], p[1] - m[1], p[2] - m[2]], axis)).collect();
        let width = w.iter().cloned().fold(f64::MIN, f64::max) - w.iter().cloned().fold(f64::MAX, f64::min);
        (width > 0.0).then(|| (w[w.len() - 1] - w[0]).abs() / width)
    }
}

/// The conformation of a final shape (see the module doc), with its metrics: `b`, and
/// for every shape not flat `k1`, `k2` and `fit_residual`, for tacos `ruling_dev` and
/// `tip_ratio`. `rest` are the nodes' rest coordinates (X, Y), in the order of
/// `shape.positions`.
pub fn conformation(rest: &[[f64; 2]], shape: &FinalShape, b_final: f64) -> (Phase, BTreeMap<String, f64>) {
    let mut m = BTreeMap::new();
    m.insert(metric::B_FINAL.into(), b_final);
    if b_final < T::FLAT_B {
        return (Phase::Flat, m);
    }
    let g = shape.gravity;
    // heights about their mean: a sheet that has fallen far (x ~ 1000) keeps its digits
    let mean = shape.positions.iter().map(|p| dot(*p, g)).sum::<f64>() / shape.positions.len().max(1) as f64;
    let along: Vec<f64> = shape.positions.iter().map(|p| dot(*p, g) - mean).collect();
    let Some((coef, resid)) = quadratic_fit(rest, &along) else {
        return (Phase::Complex, m);
    };
    let range =
        along.iter().cloned().fold(f64::MIN, f64::max) - along.iter().cloned().fold(f64::MAX, f64::min);
    // principal curvatures: eigenvalues of [[2a, c], [c, 2b]]
    let (p, q, r) = (2.0 * coef[0], 2.0 * coef[1], coef[2]);
    let mid = 0.5 * (p + q);
    let rad = (0.25 * (p - q).powi(2) + r * r).sqrt();
    let (e1, e2) = (mid + rad, mid - rad);
    let (k1, k2) = if e1.abs() >= e2.abs() { (e1, e2) } else { (e2, e1) };
    m.insert(metric::K1.into(), k1);
    m.insert(metric::K2.into(), k2);
    m.insert(metric::FIT_RESIDUAL.into(), resid / range.max(1e-300));
    if resid > T::COMPLEX_RESIDUAL * range {
        return (Phase::Complex, m);
    }
    if k2.abs() >= T::TACO_RATIO * k1.abs() {
        return (Phase::Bowl, m);
    }
    // k1's direction: an eigenvector of [[p, r], [r, q]] for k1
    let v = if (k1 - p).abs() + r.abs() >= (k1 - q).abs() + r.abs() { [r, k1 - p] } else { [k1 - q, r] };
    let n = (v[0] * v[0] + v[1] * v[1]).sqrt();
    let across = if n > 1e-12 * (p.abs() + q.abs() + r.abs()).max(1e-300) {
        [v[0] / n, v[1] / n]
    } else if p.abs() >= q.abs() {
        [1.0, 0.0]
    } else {
        [0.0, 1.0]
    };
    let fold = Fold::new(rest, across);
    let ruling = fold.ruling_dev(shape.positions);
    m.insert(metric::RULING_DEV.into(), ruling);
    if ruling > T::COMPLEX_RULING {
        return (Phase::Complex, m);
    }
    let tips = fold.tip_ratio(shape.positions, g).unwrap_or(1.0);
    m.insert(metric::TIP_RATIO.into(), tips);
    let phase = if tips < T::CONCAVE_TIP_RATIO { Phase::ConcaveTaco } else { Phase::ConvexTaco };
    (phase, m)
}

/// The evidence of a conformation, with the numbers that decided it.
pub(crate) fn evidence(shape: Phase, m: &BTreeMap<String, f64>) -> String {
    let get = |k: &str| m.get(k).copied().unwrap_or(f64::NAN);
    let b = format!("B {:.3}", get(metric::B_FINAL));
    let why = match shape {
        Phase::Flat => format!("{b} < {}", T::FLAT_B),
        Phase::Bowl => format!("|k2| {:.3} >= {} |k1| {:.3}", get(metric::K2).abs(), T::TACO_RATIO, get(metric::K1).abs()),
        Phase::Complex if m.contains_key(metric::RULING_DEV) => format!(
            "a taco's quadratic form, but its lines along the fold stray from straight lines by {:.3} of the side > {}: folded more than once",
            get(metric::RULING_DEV),
            T::COMPLEX_RULING
        ),
        Phase::Complex => format!(
            "the quadratic fit leaves {:.3} of the height's range > {}",
            get(metric::FIT_RESIDUAL),
            T::COMPLEX_RESIDUAL
        ),
        _ => format!(
            "a taco (|k2| {:.3} < {} |k1| {:.3}, lines along the fold straight to {:.4} of the side), wing tips {:.2} of the widest cross-section ({} {})",
            get(metric::K2).abs(),
            T::TACO_RATIO,
            get(metric::K1).abs(),
            get(metric::RULING_DEV),
            get(metric::TIP_RATIO),
            if shape == Phase::ConcaveTaco { "<" } else { ">=" },
            T::CONCAVE_TIP_RATIO
        ),
    };
    format!("CONFORM: {shape}: {why}")
}

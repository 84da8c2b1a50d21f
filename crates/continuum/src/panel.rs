//! Panels on the plate: the graded grid, and the analytic integrals of the free-space
//! kernel over a flat rectangle at a point of its plane.

/// The panel edges along one side of the plate, s in [-1, 1]: cosine-graded (Chebyshev),
/// so the panels shrink toward the edges like the square of their distance from them,
/// where the traction has its inverse square-root singularity.
pub fn edges(n: usize) -> Vec<f64> {
    (0..=n).map(|k| -(std::f64::consts::PI * k as f64 / n as f64).cos()).collect()
}

/// ln(t + sqrt(s^2 + t^2)), computed without cancellation when t < 0.
fn log_plus(t: f64, s: f64, r: f64) -> f64 {
    if t >= 0.0 {
        (t + r).ln()
    } else {
        // t + r = s^2 / (r - t)
        (s * s).ln() - (r - t).ln()
    }
}

/// The antiderivatives at the corner (s, t) (the point of the plane at the origin, the
/// corner at neither axis): int int 1/r, s^2/r^3, t^2/r^3 and s t/r^3 over ds dt.
fn corner(s: f64, t: f64) -> [f64; 4] {
    let r = (s * s + t * t).sqrt();
    let (ls, lt) = (log_plus(s, t, r), log_plus(t, s, r));
    let ss = t * ls;
    let tt = s * lt;
    [ss + tt, ss, tt, -r]
}

/// The integrals over the rectangle [s0, s1] x [t0, t1] of the plane, at the origin of the
/// plane (inside the rectangle or not, never on the line of an edge): [int 1/r,
/// int s^2/r^3, int t^2/r^3, int s t/r^3].
pub fn rectangle(s0: f64, s1: f64, t0: f64, t1: f64) -> [f64; 4] {
    let (a, b, c, d) = (corner(s1, t1), corner(s0, t1), corner(s1, t0), corner(s0, t0));
    std::array::from_fn(|k| a[k] - b[k] - c[k] + d[k])
}

/// Gauss-Legendre nodes and weights on [-1, 1] (4 points).
pub const GAUSS4: [(f64, f64); 4] = [
    (-0.861_136_311_594_052_6, 0.347_854_845_137_453_85),
    (-0.339_981_043_584_856_25, 0.652_145_154_862_546_1),
    (0.339_981_043_584_856_25, 0.652_145_154_862_546_1),
    (0.861_136_311_594_052_6, 0.347_854_845_137_453_85),
];

#[cfg(test)]
mod tests {
    use super::*;

    /// The integrals by brute-force midpoint sums (the point outside the rectangle).
    fn brute(s0: f64, s1: f64, t0: f64, t1: f64, m: usize) -> [f64; 4] {
        let mut out = [0.0; 4];
        let (hs, ht) = ((s1 - s0) / m as f64, (t1 - t0) / m as f64);
        for i in 0..m {
            for j in 0..m {
                let (s, t) = (s0 + (i as f64 + 0.5) * hs, t0 + (j as f64 + 0.5) * ht);
                let r = (s * s + t * t).sqrt();
                let w = hs * ht;
                out[0] += w / r;
                out[1] += w * s * s / (r * r * r);
                out[2] += w * t * t / (r * r * r);
                out[3] += w * s * t / (r * r * r);
            }
        }
        out
    }

    #[test]
    fn the_analytic_integrals_match_quadrature() {
        for (s0, s1, t0, t1) in [(0.5, 1.5, 0.2, 0.9), (-2.0, -0.7, 0.3, 1.1), (-1.0, 2.0, -3.0, -0.4)] {
            let (a, b) = (rectangle(s0, s1, t0, t1), brute(s0, s1, t0, t1, 800));
            for k in 0..4 {
                assert!((a[k] - b[k]).abs() < 1e-5 * (1.0 + b[k].abs()), "{k}: {a:?} {b:?}");
            }
        }
        // at the centre of the unit square: int 1/r = 4 ln(1 + sqrt 2) (times 2 for side 2)
        let inside = rectangle(-1.0, 1.0, -1.0, 1.0);
        assert!((inside[0] - 8.0 * (1.0 + 2f64.sqrt()).ln()).abs() < 1e-12, "{inside:?}");
        // by symmetry s^2 and t^2 share the whole, and s t vanishes
        assert!((inside[1] - inside[2]).abs() < 1e-12 && inside[3].abs() < 1e-12);
        assert!((inside[1] + inside[2] - inside[0]).abs() < 1e-12);
        // an eccentric point, inside: the sum rule holds too; cancellation-free for t < 0
        let e = rectangle(-0.3, 1.7, -1.9, 0.1);
        assert!((e[1] + e[2] - e[0]).abs() < 1e-12 && e.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn the_edges_are_graded_and_symmetric() {
        let e = edges(8);
        assert_eq!((e[0], e[8]), (-1.0, 1.0));
        assert!(e[1] - e[0] < 0.2 * (e[5] - e[4]));
        for k in 0..=8 {
            assert!((e[k] + e[8 - k]).abs() < 1e-15);
        }
    }
}

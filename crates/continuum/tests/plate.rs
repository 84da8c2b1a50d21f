//! The continuum plate against what is known exactly: the free-space broadside drag of
//! the square plate, 16 pi C with C = 0.3667874 its capacitance; symmetry and positivity
//! of the resistance matrix; the wall's effect fading with distance; convergence in the
//! panel count.

use continuum::{resistance, ContinuumError, Fluid, Plate};

const BROADSIDE: f64 = 16.0 * std::f64::consts::PI * 0.366_787_4;

/// Richardson extrapolation of values at n0 < n1 panels per side, the error falling like
/// 1/n^2 (measured: the free-space errors at n = 16, 24, 32 fall by 2.2 and 1.8 per step).
fn richardson(n0: usize, v0: f64, n1: usize, v1: f64) -> f64 {
    let q = (n1 as f64 / n0 as f64).powi(2);
    (q * v1 - v0) / (q - 1.0)
}

#[test]
fn the_free_broadside_drag_is_sixteen_pi_times_the_capacitance() {
    let r24 = resistance(&Plate::free(), Fluid::Free, 24).unwrap().matrix;
    let r32 = resistance(&Plate::free(), Fluid::Free, 32).unwrap().matrix;
    let rel = |v: f64| (v - BROADSIDE) / BROADSIDE;
    // the normal is y: broadside is R_yy
    assert!(rel(r32[1][1]).abs() < 1e-3, "n = 32: {} ({:.2e})", r32[1][1], rel(r32[1][1]));
    let x = richardson(24, r24[1][1], 32, r32[1][1]);
    assert!(rel(x).abs() < 1e-4, "extrapolated {x} ({:.2e})", rel(x));
    // edgewise: below broadside, the same along both edges (a square), no coupling
    assert!(r32[0][0] < 0.7 * r32[1][1], "{}", r32[0][0]);
    assert!((r32[0][0] - r32[2][2]).abs() < 1e-9 * r32[0][0]);
    assert!(r32[0][1].abs() < 1e-9 && r32[0][2].abs() < 1e-9);
}

/// Symmetric (to the discretisation) and positive definite: the leading minors of the
/// symmetrised matrix are positive.
fn check_spd(m: &[[f64; 6]; 6], what: &str) {
    let scale = (0..6).map(|i| m[i][i].abs()).fold(0.0, f64::max);
    for i in 0..6 {
        for j in 0..6 {
            assert!(
                (m[i][j] - m[j][i]).abs() < 2e-3 * scale,
                "{what}: R[{i}][{j}] {} vs {}",
                m[i][j],
                m[j][i]
            );
        }
    }
    // Cholesky of the symmetric part
    let mut a = [[0.0; 6]; 6];
    for i in 0..6 {
        for j in 0..6 {
            a[i][j] = 0.5 * (m[i][j] + m[j][i]);
        }
    }
    for k in 0..6 {
        let d = a[k][k] - (0..k).map(|p| a[k][p] * a[k][p]).sum::<f64>();
        assert!(d > 0.0, "{what}: not positive definite at {k} ({d})");
        let d = d.sqrt();
        a[k][k] = d;
        for i in k + 1..6 {
            a[i][k] = (a[i][k] - (0..k).map(|p| a[i][p] * a[k][p]).sum::<f64>()) / d;
        }
    }
}

#[test]
fn the_resistance_is_symmetric_positive_definite_in_free_space_and_beside_the_wall() {
    check_spd(&resistance(&Plate::free(), Fluid::Free, 16).unwrap().matrix, "free");
    for (d, tilt) in [(1.5, 0.0), (1.0, 30.0), (1.2, 60.0)] {
        let p = Plate::beside_wall(d, tilt).unwrap();
        let r = resistance(&p, Fluid::Wall, 16).unwrap();
        check_spd(&r.matrix, &format!("d = {d}, tilt {tilt}"));
        // the wall adds resistance to every motion
        let free = resistance(&Plate::free(), Fluid::Free, 16).unwrap().matrix;
        for i in 0..3 {
            assert!(
                r.matrix[i][i] > free[i][i] * 0.999,
                "d = {d}: R[{i}][{i}] {} vs free {}",
                r.matrix[i][i],
                free[i][i]
            );
        }
    }
}

#[test]
fn far_from_the_wall_the_drag_tends_to_free_space_like_one_over_the_distance() {
    let free = resistance(&Plate::free(), Fluid::Free, 12).unwrap().matrix[1][1];
    let excess: Vec<f64> = [5.0, 10.0, 20.0]
        .iter()
        .map(|&d| {
            resistance(&Plate::beside_wall(d, 0.0).unwrap(), Fluid::Wall, 12).unwrap().matrix[1][1] / free
                - 1.0
        })
        .collect();
    // each doubling of the distance about halves the wall's share
    assert!(excess[0] > 0.0 && excess[2] > 0.0, "{excess:?}");
    for w in excess.windows(2) {
        let ratio = w[0] / w[1];
        assert!((1.7..2.3).contains(&ratio), "{excess:?}");
    }
    assert!(excess[2] < 0.07, "{excess:?}");
}

#[test]
fn beside_the_wall_the_drag_converges_in_the_panel_count_where_panels_are_finer_than_the_gap() {
    // a plate parallel to the wall at gap 1 and 0.3: n = 16 and 24 agree to 0.5 % and 1 %
    // (the centre panels, 2 pi / n wide, must be finer than the gap: at gap 0.1 they are
    // not, and the values still move by 3 % between n = 16 and 24)
    for (gap, tol) in [(1.0, 5e-3), (0.3, 1e-2)] {
        let p = Plate::beside_wall(gap, 0.0).unwrap();
        let (a, b) = (
            resistance(&p, Fluid::Wall, 16).unwrap().matrix[1][1],
            resistance(&p, Fluid::Wall, 24).unwrap().matrix[1][1],
        );
        assert!(((a - b) / b).abs() < tol, "gap {gap}: {a} vs {b}");
    }
}

#[test]
fn bad_plates_are_refused_with_the_reason() {
    assert_eq!(
        Plate::beside_wall(0.5, 60.0).unwrap_err(),
        ContinuumError::NotAboveTheWall { gap: 0.5 - 60f64.to_radians().sin() }
    );
    assert!(matches!(Plate::beside_wall(f64::NAN, 0.0), Err(ContinuumError::NotFinite { what: "d", .. })));
    assert_eq!(resistance(&Plate::free(), Fluid::Free, 1).unwrap_err(), ContinuumError::Panels(1));
    let p = Plate::beside_wall(1.0, 30.0).unwrap();
    assert!((p.gap() - 0.5).abs() < 1e-12);
    assert!((p.normal()[1] - 30f64.to_radians().cos()).abs() < 1e-12);
}

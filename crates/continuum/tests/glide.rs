//! The rigid plate under gravity beside a tilted wall: far away it falls as in free space;
//! parallel to a vertical wall it neither approaches nor leaves it (symmetry); every glide
//! state found is a state of rest in d and tilt.

use continuum::glide::{glides, settling};
use continuum::{resistance, Fluid, Plate};

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

#[test]
fn far_from_the_wall_the_plate_falls_broadside_as_in_free_space() {
    let n = 8;
    let alpha = 30.0;
    // perpendicular to gravity g = (cos 30, -sin 30, 0): tilt alpha - 90
    let m = settling(100.0, alpha - 90.0, alpha, n).unwrap();
    let free = 4.0 / resistance(&Plate::free(), Fluid::Free, n).unwrap().matrix[1][1];
    let speed = norm(m.u);
    assert!(((speed - free) / free).abs() < 0.02, "{speed} vs {free}");
    let a = f64::to_radians(alpha);
    let along = (m.u[0] * a.cos() - m.u[1] * a.sin()) / speed;
    assert!(along > 1f64.to_radians().cos(), "{m:?}");
    assert!(norm(m.omega) < 1e-3, "{m:?}");
}

#[test]
fn parallel_to_a_vertical_wall_the_plate_neither_approaches_nor_leaves_it() {
    let m = settling(0.5, 0.0, 0.0, 8).unwrap();
    assert!(m.u[0] > 0.0, "{m:?}");
    for v in [m.u[1], m.u[2], m.omega[0], m.omega[1]] {
        assert!(v.abs() < 1e-9 * m.u[0], "{m:?}");
    }
    // and it is slower than in free space (edgewise): the wall holds it back
    let free = 4.0 / resistance(&Plate::free(), Fluid::Free, 8).unwrap().matrix[0][0];
    assert!(m.u[0] < free, "{} vs {free}", m.u[0]);
}

#[test]
fn beside_a_30_degree_wall_the_plate_glides_stably_at_rest_in_height_and_tilt() {
    // one start near the state (the full search of `settle continuum glide` takes minutes)
    let found = glides(30.0, 6, &[0.8], &[-20.0]).unwrap();
    assert_eq!(found.len(), 1, "{found:?}");
    let g = &found[0];
    // at rest: neither approaching nor leaving the wall, not turning
    let m = settling(g.d, g.tilt_deg, 30.0, 6).unwrap();
    assert!(m.u[1].abs() < 1e-7 && m.omega[2].abs() < 1e-7, "{g:?}: {m:?}");
    assert!((g.gap - (g.d - g.tilt_deg.to_radians().sin().abs())).abs() < 1e-12);
    // the state at 6 x 6 panels (measured by `settle continuum glide --alpha 30`): d 0.7605,
    // tilt -18.65 degrees, moving down the wall at 0.16, both eigenvalues negative
    assert!((g.d - 0.7605).abs() < 1e-3 && (g.tilt_deg + 18.65).abs() < 0.02, "{g:?}");
    assert!(g.u_along > 0.1 && g.stable, "{g:?}");
    assert_eq!(g.stable, g.eigenvalues.iter().all(|e| e.0 < 0.0));
}

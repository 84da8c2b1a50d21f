//! Hydrodynamic validation: a rigid disk's Stokes drag (16 eta a U broadside, 32/3 eta a U
//! edgewise) approached as the discretisation is refined at fixed kappa l_min.

use sheet_core::kernels::Kernel;
use sheet_core::rigid::resistance;
use sheet_core::vec3::V3;
use std::f64::consts::PI;

/// A unit disk in the x-y plane as concentric rings of spacing h = 1/k (ring j has
/// round(2 pi j) points), nodes on the rim included.
fn disk(rings: usize) -> (Vec<V3>, f64) {
    let h = 1.0 / rings as f64;
    let mut x = vec![[0.0; 3]];
    for j in 1..=rings {
        let m = (2.0 * PI * j as f64).round() as usize;
        let r = j as f64 * h;
        let phase = if j % 2 == 0 { 0.5 } else { 0.0 };
        for k in 0..m {
            let t = 2.0 * PI * (k as f64 + phase) / m as f64;
            x.push([r * t.cos(), r * t.sin(), 0.0]);
        }
    }
    (x, h)
}

#[test]
fn rigid_disk_drag_converges_to_the_exact_values() {
    let eta = 1.7;
    let mut broad = Vec::new();
    let mut edge = Vec::new();
    for rings in [3, 6, 12] {
        let (x, h) = disk(rings);
        let kernel = Kernel::Stokeslet { kappa: 2.1842 / h, eta };
        let r = resistance(&kernel, &x, [0.0; 3]).unwrap();
        broad.push(r[(2, 2)] / (16.0 * eta));
        edge.push(r[(0, 0)] / (32.0 / 3.0 * eta));
    }
    // measured: broadside 1.0288, 1.0080, 1.0006; edgewise 1.1378, 1.0723, 1.0377
    for k in 1..3 {
        assert!((broad[k] - 1.0).abs() < (broad[k - 1] - 1.0).abs(), "broadside {broad:?}");
        assert!((edge[k] - 1.0).abs() < (edge[k - 1] - 1.0).abs(), "edgewise {edge:?}");
    }
    assert!((broad[2] - 1.0).abs() < 2e-3, "broadside {broad:?}");
    assert!((edge[2] - 1.0).abs() < 0.05, "edgewise {edge:?}");
    // edgewise converges at first order in h: the Richardson extrapolate is within 1 %
    let extrapolated = 2.0 * edge[2] - edge[1];
    assert!((extrapolated - 1.0).abs() < 0.01, "edgewise extrapolated {extrapolated}");
}

//! The Green's functions, times 8 pi (viscosity 1): the Oseen tensor and the image system
//! of Blake (1971) for the no-slip wall y = 0.

use crate::V3;

/// The Oseen tensor delta/r + r r / r^3 at r = x - y (8 pi times the velocity at x per
/// unit point force at y).
pub fn oseen(r: V3) -> [[f64; 3]; 3] {
    let r2 = r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
    let ir = 1.0 / r2.sqrt();
    let ir3 = ir * ir * ir;
    std::array::from_fn(|i| std::array::from_fn(|j| if i == j { ir } else { 0.0 } + r[i] * r[j] * ir3))
}

/// The image system of a point force at `y` (height h = y[1] > 0 above the wall y = 0), at
/// `x`: Blake's G(x, y) = oseen(x - y) + image(x, y). With R = x - y*, y* = (y0, -h, y2)
/// the image point and M = diag(1, -1, 1):
/// image_ij = -S_ij(R) + 2 h M_jj d/dR_j [h R_i / R^3 - (delta_i1 / R + R_i R_1 / R^3)].
pub fn image(x: V3, y: V3) -> [[f64; 3]; 3] {
    let h = y[1];
    let big = [x[0] - y[0], x[1] + h, x[2] - y[2]];
    let r2 = big[0] * big[0] + big[1] * big[1] + big[2] * big[2];
    let ir = 1.0 / r2.sqrt();
    let (ir3, ir5) = (ir * ir * ir, ir * ir * ir * ir * ir);
    let m = [1.0, -1.0, 1.0];
    let d = |i: usize, j: usize| if i == j { 1.0 } else { 0.0 };
    std::array::from_fn(|i| {
        std::array::from_fn(|j| {
            let s = d(i, j) * ir + big[i] * big[j] * ir3;
            // d/dR_j of h R_i/R^3 and of (delta_i1/R + R_i R_1/R^3)
            let dipole = h * (d(i, j) * ir3 - 3.0 * big[i] * big[j] * ir5);
            let stokes = -d(i, 1) * big[j] * ir3 + d(i, j) * big[1] * ir3 + big[i] * d(1, j) * ir3
                - 3.0 * big[i] * big[1] * big[j] * ir5;
            -s + 2.0 * h * m[j] * (dipole - stokes)
        })
    })
}

/// Blake's Green's function (times 8 pi): the velocity at `x` per unit point force at `y`
/// beside the wall y = 0.
pub fn blake(x: V3, y: V3) -> [[f64; 3]; 3] {
    let o = oseen([x[0] - y[0], x[1] - y[1], x[2] - y[2]]);
    let b = image(x, y);
    std::array::from_fn(|i| std::array::from_fn(|j| o[i][j] + b[i][j]))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small deterministic stream of numbers in [-1, 1).
    fn stream(seed: u64) -> impl FnMut() -> f64 {
        let mut s = seed;
        move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        }
    }

    #[test]
    fn blakes_velocity_vanishes_on_the_wall() {
        let mut r = stream(7);
        for _ in 0..200 {
            let y = [3.0 * r(), 0.05 + 2.0 * (r() + 1.0), 3.0 * r()];
            let x = [3.0 * r(), 0.0, 3.0 * r()];
            let g = blake(x, y);
            let scale = oseen([x[0] - y[0], x[1] - y[1], x[2] - y[2]])[0][0];
            for row in g {
                for v in row {
                    assert!(v.abs() < 1e-12 * scale.max(1.0), "{g:?} at {x:?} from {y:?}");
                }
            }
        }
    }

    #[test]
    fn far_from_the_wall_the_image_fades_and_near_it_the_reciprocity_holds() {
        // the image's size falls like 1/h far from the wall
        let (x, y) = ([0.3, 200.0, -0.2], [0.0, 200.5, 0.1]);
        let (o, b) = (oseen([0.3, -0.5, -0.3]), image(x, y));
        assert!(b[0][0].abs() < 1e-2 * o[0][0], "{b:?}");
        // Lorentz reciprocity: G_ij(x, y) = G_ji(y, x)
        let mut r = stream(11);
        for _ in 0..50 {
            let x = [r(), 0.1 + (r() + 1.0), r()];
            let y = [r(), 0.1 + (r() + 1.0), r()];
            let (a, c) = (blake(x, y), blake(y, x));
            for i in 0..3 {
                for j in 0..3 {
                    assert!((a[i][j] - c[j][i]).abs() < 1e-12 * (1.0 + a[i][j].abs()), "{a:?} {c:?}");
                }
            }
        }
    }
}

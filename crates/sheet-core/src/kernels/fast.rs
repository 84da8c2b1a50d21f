//! Fast direct summation of the regularized kernels for the sheet's own nodes.
//!
//! The velocity is split exactly as u = sum_j S(x_i, X_j) F_j + sum_near [T - S](x_i, X_j) F_j
//! with S the singular kernel (Oseen, or Blake's image system) and T the regularized one:
//!
//! - the far pass sums S over all pairs, eight targets per SIMD lane group, each target's sum
//!   in source order (so the bits do not depend on the vector width or the thread split);
//! - the near pass adds T - S for the pairs with kappa rho < 6.5 (rho = |r| or, beside a
//!   wall, the image distance |R|); beyond that the difference is below double rounding
//!   (erfc(6.5) = 4e-20, 6.5 exp(-6.5^2) = 3e-18). It uses branch-free exp and erfcx
//!   (`vmath`) for 1 <= kappa rho < 6.5 and the reference formulas minus S for the rare
//!   pairs below 1 (the node's own term among them).
//!
//! Units as in the parent module.

use multiversion::multiversion;

use super::vmath::{erfcx, exp_neg, rsqrt};
use super::{blakelet, stokeslet};
use crate::vec3::V3;

/// Targets per lane group of the far pass.
pub const LANES: usize = 16;
/// Pairs per group of the near pass: several independent 8-wide chains, so that the long
/// dependency chains of exp and erfcx overlap.
pub const NEAR_LANES: usize = 32;
/// kappa rho beyond which the regularization changes nothing in double precision.
pub const CUTOFF: f64 = 6.5;

const PI: f64 = std::f64::consts::PI;
const TWO_OVER_SQRT_PI: f64 = std::f64::consts::FRAC_2_SQRT_PI;

/// Free space or beside the wall y = 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flavour {
    /// Regularized Stokeslet.
    Free,
    /// Regularized Blakelet.
    Wall,
}

/// Node positions and forces as structure of arrays.
#[derive(Debug, Clone, Default)]
pub struct Soa {
    /// x coordinates.
    pub x: Vec<f64>,
    /// y coordinates.
    pub y: Vec<f64>,
    /// z coordinates.
    pub z: Vec<f64>,
    /// force x components.
    pub fx: Vec<f64>,
    /// force y components.
    pub fy: Vec<f64>,
    /// force z components.
    pub fz: Vec<f64>,
}

impl Soa {
    /// Copies positions and forces in.
    pub fn load(&mut self, x: &[V3], f: &[V3]) {
        let n = x.len();
        for v in [&mut self.x, &mut self.y, &mut self.z, &mut self.fx, &mut self.fy, &mut self.fz] {
            v.resize(n, 0.0);
        }
        for i in 0..n {
            self.x[i] = x[i][0];
            self.y[i] = x[i][1];
            self.z[i] = x[i][2];
            self.fx[i] = f[i][0];
            self.fy[i] = f[i][1];
            self.fz[i] = f[i][2];
        }
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    fn pos(&self, i: usize) -> V3 {
        [self.x[i], self.y[i], self.z[i]]
    }

    fn force(&self, i: usize) -> V3 {
        [self.fx[i], self.fy[i], self.fz[i]]
    }
}

/// 8 pi eta times the Oseen velocity at t from force f at s; zero when t == s.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn oseen_pair(tx: f64, ty: f64, tz: f64, sx: f64, sy: f64, sz: f64, fx: f64, fy: f64, fz: f64) -> [f64; 3] {
    let (rx, ry, rz) = (tx - sx, ty - sy, tz - sz);
    let r2 = rz.mul_add(rz, ry.mul_add(ry, rx * rx));
    let inv = if r2 > 0.0 { rsqrt(r2) } else { 0.0 };
    let c = rz.mul_add(fz, ry.mul_add(fy, rx * fx)) * (inv * inv * inv);
    [fx.mul_add(inv, rx * c), fy.mul_add(inv, ry * c), fz.mul_add(inv, rz * c)]
}

/// 8 pi eta times Blake's singular velocity at t from force f at s (wall y = 0), with the
/// direct term dropped when t == s: S(r)F - S(R)F - 2h D(R)MF + 2h^2 P(R)MF collected as
/// -F/R - g t_y MF/R^3 + c_R R + e_y g (R.MF)/R^3, g = 2h, t_y the target's height.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn blake_pair(tx: f64, ty: f64, tz: f64, sx: f64, sy: f64, sz: f64, fx: f64, fy: f64, fz: f64) -> [f64; 3] {
    let d = oseen_pair(tx, ty, tz, sx, sy, sz, fx, fy, fz);
    let (rx, by, rz) = (tx - sx, ty + sy, tz - sz);
    let big2 = rz.mul_add(rz, by.mul_add(by, rx * rx));
    let ir = if big2 > 0.0 { rsqrt(big2) } else { 0.0 };
    let ir2 = ir * ir;
    let ir3 = ir2 * ir;
    let g = 2.0 * sy;
    let rxz = rz.mul_add(fz, rx * fx);
    let rf = by.mul_add(fy, rxz);
    let rmf = (-by).mul_add(fy, rxz);
    let gir3 = g * ir3;
    // c = -rf/R^3 + 3 g t_y rmf/R^5 + g f_y/R^3
    let c = ir3.mul_add(g.mul_add(fy, -rf), gir3 * (3.0 * ty * rmf * ir2));
    let a = ir + ty * gir3; // coefficient of f_x and f_z
    let b = ir - ty * gir3; // coefficient of f_y
    [
        c.mul_add(rx, (-a).mul_add(fx, d[0])),
        c.mul_add(by, (-b).mul_add(fy, gir3.mul_add(rmf, d[1]))),
        c.mul_add(rz, (-a).mul_add(fz, d[2])),
    ]
}

/// One lane group of targets and the sources.
struct FarGroup<'a> {
    tx: &'a [f64; LANES],
    ty: &'a [f64; LANES],
    tz: &'a [f64; LANES],
    s: &'a Soa,
}

/// Oseen sums of sources j0..j1 into the group's accumulators; GUARD handles r = 0.
/// (A function, not a closure: closures do not inherit the caller's target features.)
#[inline(always)]
fn free_sources<const GUARD: bool>(
    g: &FarGroup,
    j0: usize,
    j1: usize,
    ux: &mut [f64; LANES],
    uy: &mut [f64; LANES],
    uz: &mut [f64; LANES],
) {
    let n = g.s.len();
    let (sx, sy, sz) = (&g.s.x[..n], &g.s.y[..n], &g.s.z[..n]);
    let (fx, fy, fz) = (&g.s.fx[..n], &g.s.fy[..n], &g.s.fz[..n]);
    for j in j0..j1 {
        for l in 0..LANES {
            let (rx, ry, rz) = (g.tx[l] - sx[j], g.ty[l] - sy[j], g.tz[l] - sz[j]);
            let r2 = rz.mul_add(rz, ry.mul_add(ry, rx * rx));
            let inv = if GUARD && !(r2 > 0.0) { 0.0 } else { rsqrt(r2) };
            let c = rz.mul_add(fz[j], ry.mul_add(fy[j], rx * fx[j])) * (inv * inv * inv);
            ux[l] = rx.mul_add(c, fx[j].mul_add(inv, ux[l]));
            uy[l] = ry.mul_add(c, fy[j].mul_add(inv, uy[l]));
            uz[l] = rz.mul_add(c, fz[j].mul_add(inv, uz[l]));
        }
    }
}

/// The far (singular) pass for targets `a..b` of the nodes in `s`, scaled by 1/(8 pi eta);
/// `out` has length b - a.
#[multiversion(targets("x86_64+avx512f+avx512dq", "x86_64+avx2", "aarch64+neon"))]
pub fn far_range(flavour: Flavour, s: &Soa, a: usize, b: usize, k: f64, out: &mut [V3]) {
    let n = s.len();
    let (sx, sy, sz) = (&s.x[..n], &s.y[..n], &s.z[..n]);
    let (fx, fy, fz) = (&s.fx[..n], &s.fy[..n], &s.fz[..n]);
    let mut i = a;
    while i < b {
        let mut tx = [0.0; LANES];
        let mut ty = [0.0; LANES];
        let mut tz = [0.0; LANES];
        for l in 0..LANES {
            let t = (i + l).min(b - 1);
            tx[l] = sx[t];
            ty[l] = sy[t];
            tz[l] = sz[t];
        }
        let mut ux = [0.0; LANES];
        let mut uy = [0.0; LANES];
        let mut uz = [0.0; LANES];
        match flavour {
            Flavour::Free => {
                // Only sources i..i+LANES can coincide with a target of this group (padded
                // lanes repeat target b-1 < i+LANES), so only they need the r = 0 test.
                let (own0, own1) = (i.min(n), (i + LANES).min(n));
                let group = FarGroup { tx: &tx, ty: &ty, tz: &tz, s };
                free_sources::<false>(&group, 0, own0, &mut ux, &mut uy, &mut uz);
                free_sources::<true>(&group, own0, own1, &mut ux, &mut uy, &mut uz);
                free_sources::<false>(&group, own1, n, &mut ux, &mut uy, &mut uz);
            }
            Flavour::Wall => {
                for j in 0..n {
                    for l in 0..LANES {
                        let v = blake_pair(tx[l], ty[l], tz[l], sx[j], sy[j], sz[j], fx[j], fy[j], fz[j]);
                        ux[l] += v[0];
                        uy[l] += v[1];
                        uz[l] += v[2];
                    }
                }
            }
        }
        for l in 0..LANES {
            if i + l < b {
                out[i + l - a] = [k * ux[l], k * uy[l], k * uz[l]];
            }
        }
        i += LANES;
    }
}

/// What a near pair contributes.
pub const PAIR_ZERO: u8 = 0;
/// Computed in the vector pass.
pub const PAIR_VECTOR: u8 = 1;
/// Needs the reference formulas (kappa rho < 1 for r or R).
pub const PAIR_SCALAR: u8 = 2;

/// Regularized-minus-singular radial functions for 1 <= s = kappa rho < 6.5, given
/// inv = 1/rho: returns (dA, dC, E) with dA = A - 1/rho and dC = C - 1/rho^3.
#[inline(always)]
fn delta_radial(inv: f64, s: f64) -> (f64, f64, f64) {
    let e = exp_neg(-(s * s));
    let ex = erfcx(s);
    let two_s = TWO_OVER_SQRT_PI * s;
    let da = e * (two_s - ex) * inv;
    let dc = -e * (ex + two_s) * (inv * inv * inv);
    (da, dc, e)
}

/// kappa rho clamped into the vector range, and the lane's class: (s, inv, regular, small).
#[inline(always)]
fn classify(kappa: f64, r2: f64) -> (f64, f64, bool, bool) {
    let inv = rsqrt(r2);
    let s = kappa * (r2 * inv);
    let regular = r2 > 0.0 && (1.0..CUTOFF).contains(&s);
    // r2 == 0 (a node's own term) is handled by the caller; NaN counts as small
    let small = !(r2 == 0.0 || s >= 1.0);
    let sc = if regular { s } else { 1.0 };
    let invc = if regular { inv } else { kappa };
    (sc, invc, regular, small)
}

/// Constants of the near pass.
#[derive(Clone, Copy)]
struct NearConst {
    kappa: f64,
    inv_eta: f64,
    k: f64,
    k3: f64,
    inv_pi32: f64,
}

const INV_4PI: f64 = 1.0 / (4.0 * PI);

/// (T - S) F of the direct (free-space) part, 1 <= kappa r < 6.5; flags (regular, small).
#[inline(always)]
fn near_free_lane(c: NearConst, r: V3, f: V3) -> (V3, bool, bool) {
    let r2 = r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
    let (sc, inv, regular, small) = classify(c.kappa, r2);
    let (da, dc, _) = delta_radial(inv, sc);
    // the node's own term: G(0) = A(0) I / (8 pi eta), A(0) = 4 kappa / sqrt(pi)
    let own = r2 == 0.0;
    let da = if own { 2.0 * TWO_OVER_SQRT_PI * c.kappa } else { da };
    let dc = if own { 0.0 } else { dc };
    let rfd = (r[0] * f[0] + r[1] * f[1] + r[2] * f[2]) * dc;
    let u = [c.k * (da * f[0] + rfd * r[0]), c.k * (da * f[1] + rfd * r[1]), c.k * (da * f[2] + rfd * r[2])];
    (if regular || own { u } else { [0.0; 3] }, regular || own, small)
}

/// (T - S) F of the image part at R = (r_x, t_y + h, r_z) for a source at height h.
#[inline(always)]
fn near_image_lane(c: NearConst, big: V3, h: f64, f: V3) -> (V3, bool, bool) {
    let (rx, by, rz) = (big[0], big[1], big[2]);
    let b2 = rx * rx + by * by + rz * rz;
    let (sc, inv, regular, small) = classify(c.kappa, b2);
    let (da, dc, e) = delta_radial(inv, sc);
    let inv2 = inv * inv;
    let k3e = c.k3 * e;
    let da1 = -dc - 2.0 * TWO_OVER_SQRT_PI * k3e;
    let dc1 = 2.0 * TWO_OVER_SQRT_PI * k3e * inv2 - 3.0 * dc * inv2;
    let dp1 = dc * INV_4PI - k3e * c.inv_pi32;
    let dp2 = dc1 * INV_4PI;
    let w = k3e * c.inv_pi32;
    let (fx, fy, fz) = (f[0], f[1], f[2]);
    let (mfx, mfy, mfz) = (fx, -fy, fz);
    let bf = rx * fx + by * fy + rz * fz;
    let bmf = rx * mfx + by * mfy + rz * mfz;
    let hp = h * h * c.inv_eta;
    let hw = h * w * c.inv_eta;
    let g = -2.0 * h * c.k;
    let k = c.k;
    let u = [
        -k * (da * fx + dc * bf * rx)
            + g * (dc1 * by * rx * bmf + dc * (mfx * by + rx * mfy))
            + hp * (dp1 * mfx + dp2 * rx * bmf)
            + hw * (fx * by),
        -k * (da * fy + dc * bf * by)
            + g * (da1 * bmf + dc1 * by * by * bmf + dc * (mfy * by + by * mfy))
            + hp * (dp1 * mfy + dp2 * by * bmf)
            + hw * (fy * by - bf),
        -k * (da * fz + dc * bf * rz)
            + g * (dc1 * by * rz * bmf + dc * (mfz * by + rz * mfy))
            + hp * (dp1 * mfz + dp2 * rz * bmf)
            + hw * (fz * by),
    ];
    (if regular { u } else { [0.0; 3] }, regular, small)
}

/// Near corrections (T - S) F for the listed pairs: target `ti[p]`, source `sj[p]`. Writes
/// the correction and its kind per pair; PAIR_SCALAR pairs are left for `near_scalar`.
#[multiversion(targets("x86_64+avx512f+avx512dq", "x86_64+avx2", "aarch64+neon"))]
#[allow(clippy::too_many_arguments)]
pub fn near_vector(
    flavour: Flavour,
    kappa: f64,
    eta: f64,
    s: &Soa,
    ti: &[u32],
    sj: &[u32],
    du: &mut [V3],
    kind: &mut [u8],
) {
    let c = NearConst {
        kappa,
        inv_eta: 1.0 / eta,
        k: 1.0 / (8.0 * PI * eta),
        k3: kappa * kappa * kappa,
        inv_pi32: 1.0 / (PI * PI.sqrt()),
    };
    let len = ti.len();
    let mut p0 = 0;
    while p0 < len {
        let m = NEAR_LANES.min(len - p0);
        let mut r = [[0.0; 3]; NEAR_LANES];
        let mut big = [[0.0; 3]; NEAR_LANES];
        let mut h = [0.0; NEAR_LANES];
        let mut f = [[0.0; 3]; NEAR_LANES];
        for l in 0..NEAR_LANES {
            let p = p0 + l.min(m - 1);
            let (i, j) = (ti[p] as usize, sj[p] as usize);
            r[l] = [s.x[i] - s.x[j], s.y[i] - s.y[j], s.z[i] - s.z[j]];
            big[l] = [r[l][0], s.y[i] + s.y[j], r[l][2]];
            h[l] = s.y[j];
            f[l] = [s.fx[j], s.fy[j], s.fz[j]];
        }
        let mut u = [[0.0; 3]; NEAR_LANES];
        let mut act = [false; NEAR_LANES];
        let mut sml = [false; NEAR_LANES];
        for l in 0..NEAR_LANES {
            let (v, reg, small) = near_free_lane(c, r[l], f[l]);
            u[l] = v;
            act[l] = reg;
            sml[l] = small;
        }
        if flavour == Flavour::Wall {
            for l in 0..NEAR_LANES {
                let (v, reg, small) = near_image_lane(c, big[l], h[l], f[l]);
                u[l] = [u[l][0] + v[0], u[l][1] + v[1], u[l][2] + v[2]];
                act[l] |= reg;
                sml[l] |= small;
            }
        }
        for l in 0..m {
            du[p0 + l] = u[l];
            kind[p0 + l] = if sml[l] {
                PAIR_SCALAR
            } else if act[l] {
                PAIR_VECTOR
            } else {
                PAIR_ZERO
            };
        }
        p0 += NEAR_LANES;
    }
}

/// The correction of one pair from the reference formulas: T F - S F.
pub fn near_scalar(flavour: Flavour, kappa: f64, eta: f64, s: &Soa, i: usize, j: usize) -> V3 {
    let (t, x0, f) = (s.pos(i), s.pos(j), s.force(j));
    let k = 1.0 / (8.0 * PI * eta);
    let (exact, singular) = match flavour {
        Flavour::Free => (
            stokeslet(kappa, eta, t, x0, f),
            oseen_pair(t[0], t[1], t[2], x0[0], x0[1], x0[2], f[0], f[1], f[2]),
        ),
        Flavour::Wall => (
            blakelet(kappa, eta, t, x0, f),
            blake_pair(t[0], t[1], t[2], x0[0], x0[1], x0[2], f[0], f[1], f[2]),
        ),
    };
    [exact[0] - k * singular[0], exact[1] - k * singular[1], exact[2] - k * singular[2]]
}

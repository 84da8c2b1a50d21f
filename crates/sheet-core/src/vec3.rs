//! Small fixed-size vector helpers on `[f64; 3]` (dimensionless, see the crate's units).
//!
//! The hot loops work on plain arrays so the layout is obvious and the arithmetic order
//! (and so the rounding) is fixed by the code, not by a library's internals.

/// A point or vector in 3-D space.
pub type V3 = [f64; 3];

/// `a + b`
#[inline(always)]
pub fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

/// `a - b`
#[inline(always)]
pub fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// `s * a`
#[inline(always)]
pub fn scale(s: f64, a: V3) -> V3 {
    [s * a[0], s * a[1], s * a[2]]
}

/// Dot product.
#[inline(always)]
pub fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Cross product `a x b`.
#[inline(always)]
pub fn cross(a: V3, b: V3) -> V3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// Euclidean norm.
#[inline(always)]
pub fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}

/// `a += b`
#[inline(always)]
pub fn add_to(a: &mut V3, b: V3) {
    a[0] += b[0];
    a[1] += b[1];
    a[2] += b[2];
}

/// `a -= b`
#[inline(always)]
pub fn sub_from(a: &mut V3, b: V3) {
    a[0] -= b[0];
    a[1] -= b[1];
    a[2] -= b[2];
}

/// True when some point of `x` has moved more than `limit` from its place in `reference`
/// (after removing the mean motion along the axes `mean_axes`: a common translation
/// changes no distance, and beside the wall y = 0 one along x or z changes no image
/// distance either), or the two differ in length. The test is `!(|u| <= limit)`, so a NaN
/// displacement counts as moved. For neighbour lists with a skin: pair distances cannot
/// have changed by more than 2 limit.
pub fn moved_beyond(x: &[V3], reference: &[V3], limit: f64, mean_axes: [bool; 3]) -> bool {
    if reference.len() != x.len() {
        return true;
    }
    let mut mean = [0.0; 3];
    if mean_axes.contains(&true) && !x.is_empty() {
        for (p, q) in x.iter().zip(reference) {
            add_to(&mut mean, sub(*p, *q));
        }
        mean = scale(1.0 / x.len() as f64, mean);
        for (m, keep) in mean.iter_mut().zip(mean_axes) {
            if !keep {
                *m = 0.0;
            }
        }
    }
    x.iter().zip(reference).any(|(p, q)| {
        let u = sub(sub(*p, *q), mean);
        !(dot(u, u) <= limit * limit)
    })
}

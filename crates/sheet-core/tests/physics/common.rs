//! Shared helpers of the sheet-core integration tests: a seeded generator and small
//! vector utilities.

#![allow(dead_code, missing_docs)]

use sheet_core::rng::SplitMix64;
use sheet_core::vec3::V3;

pub fn rng(seed: u64) -> SplitMix64 {
    SplitMix64::new(seed)
}

pub fn uniform(g: &mut SplitMix64, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * 0.5 * (g.symmetric() + 1.0)
}

pub fn rand_v3(g: &mut SplitMix64, scale: f64) -> V3 {
    [scale * g.symmetric(), scale * g.symmetric(), scale * g.symmetric()]
}

pub fn max_abs(v: &[V3]) -> f64 {
    v.iter().flat_map(|p| p.iter()).fold(0.0f64, |m, x| m.max(x.abs()))
}

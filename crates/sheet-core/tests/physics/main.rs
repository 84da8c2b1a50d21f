//! sheet-core's integration tests, in one binary (one link instead of six):
//! `kernels` (docs/FORMULAS.md section 4), `forces` (finite differences, invariances,
//! anchors), `hydro` (rigid disk drag), `dynamics` (whole coarse runs), `fast` (the fast
//! engine against the reference), `hard` (hard cases; the paper's mesh in the ignored slow
//! tier: `cargo test --release -p sheet-core --test physics -- --ignored`).

mod common;
mod dynamics;
mod fast;
mod forces;
mod hard;
mod hydro;
mod kernels;

//! Rebuilds the crate when a migration is added or changed: `sqlx::migrate!` embeds the
//! folders at compile time, and cargo does not watch them by itself (sqlx's documented
//! remedy).
fn main() {
    println!("cargo:rerun-if-changed=../../migrations");
}

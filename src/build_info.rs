//! Which code this binary is: its build (the commit, whether the checkout was dirty, the
//! compiler, from build.rs) and its executable's SHA-256 (read once).

use std::sync::OnceLock;

/// The code identity every attempt of this process records.
pub fn code() -> runner::CodeIdentity {
    static SHA: OnceLock<String> = OnceLock::new();
    let sha = SHA.get_or_init(|| {
        std::env::current_exe()
            .and_then(std::fs::File::open)
            .and_then(queue::checksum_of_reader)
            .unwrap_or_else(|e| format!("unknown ({e})"))
    });
    runner::CodeIdentity {
        version: env!("CARGO_PKG_VERSION").to_string(),
        commit: env!("SETTLE_GIT_COMMIT").to_string(),
        dirty: env!("SETTLE_GIT_DIRTY") == "true",
        rustc: env!("SETTLE_RUSTC").to_string(),
        binary_sha256: sha.clone(),
    }
}

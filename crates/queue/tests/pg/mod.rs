//! The PostgreSQL server of the tests: `SETTLE_TEST_PG` names its administrative database
//! (scripts/pg-up.sh prints one; .ci/run starts one). Each test gets a database of its
//! own. Without a server the PostgreSQL tests are skipped, saying so, except in CI (CI
//! set), where they are required.

use std::sync::atomic::{AtomicUsize, Ordering};

static NEXT: AtomicUsize = AtomicUsize::new(0);

/// The URL of a new, empty database on the test server, or None (with a message) where
/// there is no server and CI does not require one.
pub async fn fresh_database() -> Option<String> {
    let admin = match std::env::var("SETTLE_TEST_PG") {
        Ok(u) if !u.is_empty() => u,
        _ if std::env::var_os("CI").is_some() => {
            panic!("CI requires a PostgreSQL server for these tests: SETTLE_TEST_PG is not set (.ci/run starts one)")
        }
        _ => {
            eprintln!("SKIPPED: no PostgreSQL server (set SETTLE_TEST_PG, e.g. from scripts/pg-up.sh DIR)");
            return None;
        }
    };
    let name = format!("settle_q_{}_{}", std::process::id(), NEXT.fetch_add(1, Ordering::Relaxed));
    Some(queue::create_database(&admin, &name).await.expect("create a test database"))
}

//! The database side shared by the commands: the async runtime and opening the store.
//! Leaf module: it imports no other command module.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use queue::Store;

/// The async runtime of the database commands (two threads: the work is I/O).
pub fn runtime() -> Result<tokio::runtime::Runtime> {
    Ok(tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?)
}

/// Opens (creating if needed) the database of `run` and `work`.
pub async fn open(db: &Path) -> Result<Store> {
    Ok(Store::open(db).await?)
}

/// Opens a database that must exist (commands that only read or manage jobs).
pub async fn open_existing(db: &Path) -> Result<Store> {
    Ok(Store::open_existing(db).await?)
}

/// Opens a database for reading only: never creates, migrates or writes it.
pub async fn open_read_only(db: &Path) -> Result<Store> {
    Ok(Store::open_read_only(db).await?)
}

/// Seconds since the Unix epoch (the store's times).
pub fn now() -> f64 {
    use runner::Clock;
    runner::SystemClock.now()
}

/// Refuses a `--campaign` the database does not hold, naming the ones it does.
pub async fn known_campaign(store: &Store, campaign: Option<&str>) -> Result<()> {
    let Some(name) = campaign else { return Ok(()) };
    let all = store.campaigns().await?;
    if all.iter().any(|c| c == name) {
        return Ok(());
    }
    let near = all
        .iter()
        .filter(|c| c.contains(name) || name.contains(c.as_str()))
        .map(|c| format!(" (did you mean `{c}`?)"))
        .next()
        .unwrap_or_default();
    let list = if all.is_empty() { "none".to_string() } else { all.join(", ") };
    anyhow::bail!("{}: no campaign `{name}`{near}; its campaigns: {list}", store.path())
}

/// A temporary name beside `path` that no other process or thread uses: its pid and a
/// counter (two `settle run` of one campaign in one folder write the same figures; each
/// writes its own temporary file and the last rename wins).
pub fn temp_beside(path: &Path) -> std::path::PathBuf {
    use std::sync::atomic::{AtomicU64, Ordering};
    static NEXT: AtomicU64 = AtomicU64::new(0);
    let k = NEXT.fetch_add(1, Ordering::Relaxed);
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!(".{name}.{}.{k}.tmp", std::process::id()))
}

/// Writes `bytes` to `path` through a temporary file of this process's own and a rename,
/// so that a reader never sees a half-written file and concurrent writers never collide.
pub fn write_bytes_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = temp_beside(path);
    if let Err(e) = std::fs::write(&tmp, bytes) {
        let _ = std::fs::remove_file(&tmp);
        return Err(e).with_context(|| format!("cannot write {}", path.display()));
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        anyhow::Error::new(e).context(format!("cannot rename {} to {}", tmp.display(), path.display()))
    })
}

/// `write_bytes_atomic` of text.
pub fn write_atomic(path: &Path, text: &str) -> Result<()> {
    write_bytes_atomic(path, text.as_bytes())
}

/// The one job `selector` names (an id or a hash prefix), or an error saying how many it
/// names.
pub async fn one_job(store: &Store, selector: &str) -> Result<i64> {
    let ids = store.select(selector).await?;
    let [job] = ids[..] else {
        anyhow::bail!("`{selector}` names {} jobs; give one job (its id or a longer hash prefix)", ids.len());
    };
    Ok(job)
}

/// Creates the output folder `out`, refusing a path that is a file.
pub fn out_dir(out: &Path) -> Result<()> {
    if out.exists() && !out.is_dir() {
        anyhow::bail!("{} exists and is not a folder", out.display());
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))
}

/// The centre of mass of equal-mass nodes.
pub fn centre_of(x: &[[f64; 3]]) -> [f64; 3] {
    let mut c = [0.0; 3];
    for p in x {
        for d in 0..3 {
            c[d] += p[d] / x.len() as f64;
        }
    }
    c
}

/// The `--db` option of every command that opens the job store (flattened into each).
#[derive(clap::Args, Clone, Debug)]
pub struct DbArg {
    /// The job store: an SQLite file, or a PostgreSQL server as a `postgres://` URL (env SETTLE_DB).
    #[arg(long = "db", env = "SETTLE_DB", hide_env_values = true, default_value = "settle.db")]
    pub db: PathBuf,
}

impl std::ops::Deref for DbArg {
    type Target = Path;

    fn deref(&self) -> &Path {
        &self.db
    }
}

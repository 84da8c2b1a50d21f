//! Opening a database: refusing network filesystems and newer schemas, migrating, and the
//! two pools (one writer connection, a few read-only ones).

use std::path::Path;
use std::str::FromStr;
use std::time::Duration;

use sha2::{Digest, Sha256};
use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous,
};
use sqlx::{Sqlite, Transaction};

use crate::error::QueueError;

static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("../../migrations");

/// The store: one writer connection, a small read-only pool.
#[derive(Clone)]
pub struct Store {
    pub(crate) path: String,
    pub(crate) writer: SqlitePool,
    pub(crate) reader: SqlitePool,
}

fn network_fs(path: &Path) -> Option<String> {
    let abs =
        std::fs::canonicalize(path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new(".")))
            .ok()?;
    let mounts = std::fs::read_to_string("/proc/mounts").ok()?;
    let mut best: Option<(usize, String)> = None;
    for line in mounts.lines() {
        let mut it = line.split_whitespace();
        let (_, mnt, fs) = (it.next()?, it.next()?, it.next()?);
        if abs.starts_with(mnt) && best.as_ref().is_none_or(|b| mnt.len() > b.0) {
            best = Some((mnt.len(), fs.to_string()));
        }
    }
    let fs = best?.1;
    let network =
        ["nfs", "nfs4", "cifs", "smb3", "smbfs", "lustre", "gpfs", "fuse.sshfs", "ceph", "glusterfs", "9p"];
    network.iter().any(|n| fs == *n).then_some(fs)
}

/// Whether a file can be created in `dir` (the permission bits say too little as root).
fn tempfile_probe(dir: &Path) -> bool {
    let probe = dir.join(format!(".settle-probe-{}", std::process::id()));
    match std::fs::File::create(&probe) {
        Ok(_) => {
            let _ = std::fs::remove_file(&probe);
            true
        }
        Err(_) => false,
    }
}

/// Digest of checkpoint data.
pub fn checksum(data: &[u8]) -> String {
    Sha256::digest(data).iter().map(|b| format!("{b:02x}")).collect()
}

impl Store {
    pub(crate) fn db(&self) -> impl Fn(sqlx::Error) -> QueueError + '_ {
        move |source| QueueError::Db { path: self.path.clone(), cause: source }
    }

    /// Opens an existing database (for commands that only read or manage jobs).
    pub async fn open_existing(path: &Path) -> Result<Store, QueueError> {
        if !path.exists() {
            return Err(QueueError::Missing { path: path.display().to_string() });
        }
        Self::open(path).await
    }

    /// Opens an existing database for reading only (`status`, `query`, `explain`, `table`,
    /// `plot`): never creates, migrates or writes anything, and refuses a file that is not
    /// a settle database or has another schema version. In a folder it cannot write (where
    /// SQLite could not create its shared-memory file) the file is opened as immutable,
    /// which is exact for a database settle closed (its log folded in).
    pub async fn open_read_only(path: &Path) -> Result<Store, QueueError> {
        let shown = path.display().to_string();
        let meta = std::fs::metadata(path).map_err(|_| QueueError::Missing { path: shown.clone() })?;
        let not_settle = |why: &str| QueueError::Query(format!("{shown} is not a settle database ({why})"));
        if meta.len() == 0 {
            return Err(not_settle("an empty file"));
        }
        let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
        let writable = tempfile_probe(dir);
        let db = |source| QueueError::Db { path: shown.clone(), cause: source };
        let mut opts = SqliteConnectOptions::from_str("sqlite://")
            .map_err(db)?
            .filename(path)
            .busy_timeout(Duration::from_secs(30))
            .read_only(true);
        if !writable {
            opts = opts.immutable(true);
        }
        let reader = SqlitePoolOptions::new().max_connections(4).connect_with(opts).await.map_err(db)?;
        let found: Option<i64> =
            match sqlx::query_scalar("SELECT MAX(version) FROM _sqlx_migrations WHERE success = 1")
                .fetch_one(&reader)
                .await
            {
                Ok(v) => v,
                Err(sqlx::Error::Database(e)) if e.message().contains("no such table") => {
                    return Err(not_settle("no settle schema in it"));
                }
                Err(e) if e.to_string().contains("file is not a database") => {
                    return Err(not_settle("not an SQLite file"));
                }
                Err(e) => return Err(db(e)),
            };
        let known = MIGRATOR.iter().map(|m| m.version).max().unwrap_or(0);
        match found {
            Some(f) if f > known => return Err(QueueError::NewerSchema { path: shown, found: f, known }),
            Some(f) if f < known => {
                return Err(QueueError::Query(format!(
                    "{shown} has schema version {f}, this settle reads {known}; a command that writes (settle work --db {shown}, or settle run) upgrades it"
                )))
            }
            None => return Err(not_settle("no migrations recorded")),
            _ => {}
        }
        Ok(Store { path: shown, writer: reader.clone(), reader })
    }

    /// Opens (creating if needed) the database at `path` and applies migrations.
    pub async fn open(path: &Path) -> Result<Store, QueueError> {
        let shown = path.display().to_string();
        if let Some(fs) = network_fs(path) {
            return Err(QueueError::NetworkFilesystem { path: shown, fs });
        }
        let db = |source| QueueError::Db { path: shown.clone(), cause: source };
        let base = SqliteConnectOptions::from_str("sqlite://")
            .map_err(db)?
            .filename(path)
            .busy_timeout(Duration::from_secs(30))
            .synchronous(SqliteSynchronous::Full)
            .foreign_keys(true);
        let exists = path.exists();
        // journal_mode = WAL is persistent in the file; setting it on every writer
        // connection is a no-op after the first
        let writer_opts = base.clone().create_if_missing(true).journal_mode(SqliteJournalMode::Wal);
        let writer = SqlitePoolOptions::new()
            .max_connections(1)
            .acquire_timeout(Duration::from_secs(60))
            .connect_with(writer_opts)
            .await
            .map_err(db)?;
        let known = MIGRATOR.iter().map(|m| m.version).max().unwrap_or(0);
        let newest = || async {
            sqlx::query_scalar::<_, Option<i64>>(
                "SELECT MAX(version) FROM _sqlx_migrations WHERE success = 1",
            )
            .fetch_optional(&writer)
            .await
            .ok()
            .flatten()
            .flatten()
        };
        // refuse a schema this binary does not know before touching anything
        let found = newest().await;
        if exists {
            if let Some(found) = found {
                if found > known {
                    return Err(QueueError::NewerSchema { path: shown, found, known });
                }
            }
        }
        if found.is_none_or(|f| f < known) {
            // create or upgrade under an exclusive lock, so that processes opening a new
            // database together (a job array starting) migrate it once and the others find
            // it done; an up-to-date database takes no lock. The lock is a flock on the
            // database's folder, never on the file itself: closing a second descriptor of
            // the database would drop this process's SQLite (POSIX) locks on it, and
            // another writer could then corrupt it (a test reproduces that).
            let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
            let io = |e: std::io::Error| QueueError::Db { path: shown.clone(), cause: sqlx::Error::Io(e) };
            let guard = std::fs::File::open(dir).map_err(io)?;
            guard.lock().map_err(io)?;
            MIGRATOR
                .run(&writer)
                .await
                .map_err(|source| QueueError::Migrate { path: shown.clone(), cause: source })?;
            drop(guard);
        }
        let reader = SqlitePoolOptions::new()
            .max_connections(4)
            .connect_with(base.read_only(true))
            .await
            .map_err(db)?;
        Ok(Store { path: shown, writer, reader })
    }

    /// The file path.
    pub fn path(&self) -> &str {
        &self.path
    }

    /// A write transaction that holds SQLite's write lock from its first statement.
    pub(crate) async fn begin(&self) -> Result<Transaction<'static, Sqlite>, QueueError> {
        self.writer.begin_with("BEGIN IMMEDIATE").await.map_err(self.db())
    }

    /// Closes the pools, first moving the write-ahead log into the database file
    /// (`wal_checkpoint(TRUNCATE)`), so that a copy of the closed file alone is complete.
    /// (Another process still writing keeps its own -wal; the checkpoint then does what it
    /// can, and the last writer to close completes it.)
    pub async fn close(&self) {
        self.reader.close().await;
        let _ = sqlx::query("PRAGMA wal_checkpoint(TRUNCATE)").execute(&self.writer).await;
        self.writer.close().await;
    }

    /// Writes a consistent copy of the database to `out` (a new file) while it may be in
    /// use: `VACUUM INTO`, one read transaction, so the copy is a snapshot.
    pub async fn backup(&self, out: &Path) -> Result<(), QueueError> {
        if out.exists() {
            return Err(QueueError::Query(format!(
                "{}: the backup file exists already; choose a new name",
                out.display()
            )));
        }
        let target =
            out.to_str().ok_or_else(|| QueueError::Query(format!("{}: not a UTF-8 path", out.display())))?;
        sqlx::query("VACUUM INTO ?1").bind(target).execute(&self.writer).await.map_err(self.db())?;
        Ok(())
    }
}

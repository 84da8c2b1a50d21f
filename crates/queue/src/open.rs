//! Opening a store: a SQLite file (network filesystems and newer schemas refused,
//! migrations under a folder lock, one writer connection beside a read-only pool) or a
//! PostgreSQL server (`postgres://` URL: its own migrations under sqlx's advisory lock, a
//! newer schema refused, a pool of connections, lease times from the server's clock).
//! Both are reached through sqlx's `Any` driver, so every statement is written once; the
//! few places the dialects differ ask [`Store::backend`].

use std::path::Path;
use std::time::Duration;

use sha2::{Digest, Sha256};
use sqlx::any::AnyPoolOptions;
use sqlx::AnyPool;
use sqlx::{Any, Transaction};

use crate::error::QueueError;

static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("../../migrations");
static PG_MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("../../migrations/postgres");

/// Which database engine holds the store.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    /// A SQLite file on a local disk.
    Sqlite,
    /// A PostgreSQL server.
    Postgres,
}

/// The store: on SQLite one writer connection and a small read-only pool; on PostgreSQL
/// one pool for both.
#[derive(Clone)]
pub struct Store {
    pub(crate) path: String,
    pub(crate) writer: AnyPool,
    pub(crate) reader: AnyPool,
    pub(crate) backend: Backend,
    /// PostgreSQL only: take "now" from the server (`now()`) rather than the caller.
    pub(crate) server_clock: bool,
    /// PostgreSQL only: the URL as given (password included), for `settle query`'s own
    /// connection.
    pub(crate) url: Option<String>,
    /// SQLite only: opened as immutable (a folder it cannot write), as `settle query`'s
    /// own connection must be too.
    pub(crate) immutable: bool,
    /// How many reads of results and labels this store (and its clones) made.
    pub(crate) reads: std::sync::Arc<ReadCounter>,
    /// The observable columns of `samples` and their statements (read at open).
    pub(crate) columns: std::sync::Arc<crate::types::SampleColumns>,
    /// PostgreSQL only: when this store (and its clones) last found the server unreachable
    /// (seconds since the Unix epoch as f64 bits; 0: never): a claim soon after gives the
    /// leases that expired meanwhile one grace (`lease::record_expired`).
    pub(crate) unreachable_at: std::sync::Arc<std::sync::atomic::AtomicU64>,
}

/// This process's wall clock, in seconds since the Unix epoch (for what the store keeps
/// about itself, never for a job's times, which come from the caller or the server).
pub(crate) fn wall_now() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64())
}

/// On PostgreSQL, the longest wait between two tries of an operation while the server is
/// away (`retry`; the grace after an outage covers it, `lease`).
pub(crate) const MAX_BACKOFF_S: f64 = 5.0;

/// Counts of the reads a campaign's readers are judged by (results and labels), shared
/// by a store's clones.
#[derive(Debug, Default)]
pub(crate) struct ReadCounter {
    pub(crate) results: std::sync::atomic::AtomicU64,
    pub(crate) result_rows: std::sync::atomic::AtomicU64,
    pub(crate) labels: std::sync::atomic::AtomicU64,
    pub(crate) label_rows: std::sync::atomic::AtomicU64,
}

/// Whether `target` names a PostgreSQL server rather than a SQLite file.
pub fn is_postgres(target: &Path) -> bool {
    target.to_str().is_some_and(|s| s.starts_with("postgres://") || s.starts_with("postgresql://"))
}

/// `text` (a URL as it may be shown, or a message holding URLs) with every password of a
/// PostgreSQL URL in it replaced by `***`, decided on the
/// text alone, before and whatever any parser makes of it: a password may hold an
/// unencoded `#`, `/`, `?` or `@`, with which the URL does not parse (or parses to another
/// host, with part of the password as its path). In `scheme://userinfo@host...` the
/// userinfo runs to the last `@`; a `:` in it starts the password, which is hidden up to
/// that `@` (more than the password is hidden when the path or query holds an `@`: a
/// URL shown in an error may lose its host, never leak its password). A `password=`
/// parameter is hidden up to the next `&` or space. Text that holds no URL is returned
/// as it is.
pub fn redacted(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(start) =
        ["postgres://", "postgresql://"].iter().filter_map(|s| rest.find(s).map(|i| (i, s.len()))).min()
    {
        let (i, len) = start;
        out.push_str(&rest[..i + len]);
        let after = &rest[i + len..];
        // the URL ends at white space or a quote (an error message around it), unless its
        // userinfo has a `:` and the `@` comes later on the line (a password with a space)
        let stop = |t: &str| {
            t.find(|c: char| c.is_whitespace() || c == '`' || c == '\'' || c == '"').unwrap_or(t.len())
        };
        let mut end = stop(after);
        let line = after.find('\n').unwrap_or(after.len());
        if !after[..end].contains('@') && after[..end].contains(':') {
            if let Some(at) = after[..line].rfind('@') {
                end = at + stop(&after[at..]);
            }
        }
        let url = &after[..end];
        let mut shown = match (url.rfind('@'), url.find(':')) {
            (Some(at), Some(colon)) if colon < at => format!("{}:***{}", &url[..colon], &url[at..]),
            _ => url.to_string(),
        };
        if let Some(p) = shown.to_ascii_lowercase().find("password=") {
            let v = p + "password=".len();
            let e = shown[v..].find('&').map_or(shown.len(), |k| v + k);
            shown.replace_range(v..e, "***");
        }
        out.push_str(&shown);
        rest = &after[end..];
    }
    out.push_str(rest);
    out
}

/// A PostgreSQL URL without its password, and the password (percent-decoded), if it had one.
pub fn split_password(url: &str) -> (String, Option<String>) {
    match url::Url::parse(url) {
        Ok(mut u) if u.password().is_some() => {
            let pass = u
                .password()
                .map(|p| percent_encoding::percent_decode_str(p).decode_utf8_lossy().into_owned());
            let _ = u.set_password(None);
            (u.to_string(), pass)
        }
        _ => (url.to_string(), None),
    }
}

/// A path percent-encoded for a SQLite URI (`sqlite://` for sqlx, `file:` for `settle
/// query`'s own connection).
pub(crate) fn uri_path(path: &Path) -> Result<String, QueueError> {
    let text =
        path.to_str().ok_or_else(|| QueueError::Query(format!("{}: not a UTF-8 path", path.display())))?;
    let mut enc = String::new();
    for b in text.bytes() {
        match b {
            b'%' | b'?' | b'#' | b' ' | b'"' | b'<' | b'>' | b'`' | b'{' | b'}' | 0..=0x1f | 0x7f.. => {
                enc.push_str(&format!("%{b:02X}"))
            }
            _ => enc.push(b as char),
        }
    }
    Ok(enc)
}

fn sqlite_url(path: &Path, mode: &str, immutable: bool) -> Result<String, QueueError> {
    let imm = if immutable { "&immutable=true" } else { "" };
    Ok(format!("sqlite://{}?mode={mode}{imm}", uri_path(path)?))
}

/// A SQLite pool: `busy_timeout` 30 s, `synchronous = FULL`, foreign keys on; the writer
/// also asks for the WAL journal (persistent in the file once set); `cache_mib`, a page
/// cache of that size for each connection (else SQLite's 2 MiB).
async fn sqlite_pool(
    url: &str,
    max: u32,
    writer: bool,
    cache_mib: Option<u32>,
) -> Result<AnyPool, sqlx::Error> {
    AnyPoolOptions::new()
        .max_connections(max)
        .acquire_timeout(Duration::from_secs(60))
        // a connection whose COMMIT failed (a full disk) can come back with its transaction
        // still open, its rollback not yet done: closed instead of reused (closing rolls
        // back), so the next write (a release after the error) does not fail with "begin
        // at non-zero transaction depth"
        .before_acquire(|conn, _| {
            Box::pin(async move {
                use sqlx::Connection;
                Ok(!conn.is_in_transaction())
            })
        })
        .after_connect(move |conn, _| {
            Box::pin(async move {
                use sqlx::Executor;
                conn.execute("PRAGMA busy_timeout = 30000").await?;
                conn.execute("PRAGMA foreign_keys = ON").await?;
                if writer {
                    conn.execute("PRAGMA journal_mode = WAL").await?;
                    conn.execute("PRAGMA synchronous = FULL").await?;
                }
                if let Some(mib) = cache_mib {
                    // negative: KiB, allocated as pages are read
                    conn.execute(format!("PRAGMA cache_size = -{}", u64::from(mib) * 1024).as_str()).await?;
                }
                Ok(())
            })
        })
        .connect(url)
        .await
}

/// A PostgreSQL pool; connecting is retried with back-off for up to `SETTLE_PG_CONNECT_S`
/// seconds (default 30) while the server cannot be reached (starting, restarting), never
/// on a refusal that waiting cannot mend (a wrong password, no such database).
async fn pg_pool(url: &str, shown: &str) -> Result<AnyPool, QueueError> {
    if let Err(e) = url::Url::parse(url) {
        return Err(QueueError::Query(format!(
            "{shown}: not a valid URL ({e}); a `#`, `/`, `?`, `@` or `:` in the user name or password must be percent-encoded (%23, %2F, %3F, %40, %3A)"
        )));
    }
    let budget =
        std::env::var("SETTLE_PG_CONNECT_S").ok().and_then(|s| s.parse::<f64>().ok()).unwrap_or(30.0);
    let start = std::time::Instant::now();
    let mut wait = 0.1;
    loop {
        // one plain connection first: its error says why (refused, unknown host, wrong
        // password), where a pool's would only say it timed out
        use sqlx::Connection;
        match sqlx::AnyConnection::connect(url).await {
            Ok(c) => {
                let _ = c.close().await;
                // no ping before each use: a connection the server dropped fails its next
                // statement, which is tried again (`retry`) on a fresh one
                let pool = AnyPoolOptions::new()
                    .max_connections(8)
                    .min_connections(0)
                    .test_before_acquire(false)
                    .acquire_timeout(Duration::from_secs(10))
                    .connect_lazy(url)
                    .map_err(|e| QueueError::Db { path: shown.to_string(), cause: e })?;
                return Ok(pool);
            }
            Err(e) if transient(&e) && start.elapsed().as_secs_f64() + wait < budget => {
                tokio::time::sleep(Duration::from_secs_f64(wait)).await;
                wait = (wait * 2.0).min(5.0);
            }
            Err(e) => return Err(QueueError::Db { path: shown.to_string(), cause: e }),
        }
    }
}

/// Whether a database error may go away by waiting: the server unreachable, restarting or
/// shutting down, too many connections, or a pool that timed out waiting for one.
pub(crate) fn transient(e: &sqlx::Error) -> bool {
    match e {
        sqlx::Error::Io(_) | sqlx::Error::PoolTimedOut | sqlx::Error::PoolClosed => true,
        sqlx::Error::Database(d) => {
            // 57P01 admin_shutdown, 57P02 crash_shutdown, 57P03 cannot_connect_now,
            // 53300 too_many_connections, 08xxx connection exceptions
            d.code()
                .is_some_and(|c| c.starts_with("08") || matches!(&*c, "57P01" | "57P02" | "57P03" | "53300"))
        }
        _ => false,
    }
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
    hex(&Sha256::digest(data))
}

/// The SHA-256 of what `r` reads, as [`checksum`] writes it, read 64 KiB at a time (a file
/// hashed without holding it: the executable is 29 MB).
pub fn checksum_of_reader(mut r: impl std::io::Read) -> std::io::Result<String> {
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 64 * 1024];
    loop {
        match r.read(&mut buf) {
            Ok(0) => return Ok(hex(&h.finalize())),
            Ok(n) => h.update(&buf[..n]),
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
}

fn hex(digest: &[u8]) -> String {
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

impl Store {
    pub(crate) fn db(&self) -> impl Fn(sqlx::Error) -> QueueError + '_ {
        move |source| QueueError::Db { path: self.path.clone(), cause: source }
    }

    /// Which engine holds the store.
    pub fn backend(&self) -> Backend {
        self.backend
    }

    /// PostgreSQL: use the times the caller passes instead of the server's clock (tests
    /// with an injected clock). No effect on SQLite, whose times always come from the
    /// caller.
    pub fn with_caller_clock(mut self) -> Store {
        self.server_clock = false;
        self
    }

    /// The "now" of a write: the caller's, or on PostgreSQL the server's (`now()`, the
    /// transaction's start), so that hosts whose clocks differ agree on leases.
    pub(crate) async fn now_in(
        &self,
        tx: &mut Transaction<'static, Any>,
        now: f64,
    ) -> Result<f64, QueueError> {
        if !self.server_clock {
            return Ok(now);
        }
        sqlx::query_scalar("SELECT CAST(EXTRACT(EPOCH FROM now()) AS DOUBLE PRECISION)")
            .fetch_one(&mut **tx)
            .await
            .map_err(self.db())
    }

    /// The store's clock now: the server's on PostgreSQL, else `local`.
    pub async fn clock(&self, local: f64) -> Result<f64, QueueError> {
        if !self.server_clock {
            return Ok(local);
        }
        sqlx::query_scalar("SELECT CAST(EXTRACT(EPOCH FROM clock_timestamp()) AS DOUBLE PRECISION)")
            .fetch_one(&self.writer)
            .await
            .map_err(self.db())
    }

    /// Opens an existing database (for commands that only read or manage jobs).
    pub async fn open_existing(path: &Path) -> Result<Store, QueueError> {
        if !is_postgres(path) && !path.exists() {
            return Err(QueueError::Missing { path: path.display().to_string() });
        }
        Self::open(path).await
    }

    async fn schema_version(pool: &AnyPool, shown: &str) -> Result<Option<i64>, QueueError> {
        let not_settle = |why: &str| QueueError::Query(format!("{shown} is not a settle database ({why})"));
        match sqlx::query_scalar::<_, Option<i64>>("SELECT MAX(version) FROM _sqlx_migrations WHERE success")
            .fetch_one(pool)
            .await
        {
            Ok(v) => Ok(v),
            Err(sqlx::Error::Database(e))
                if e.message().contains("no such table") || e.message().contains("does not exist") =>
            {
                Err(not_settle("no settle schema in it"))
            }
            Err(e) if e.to_string().contains("file is not a database") => {
                Err(not_settle("not an SQLite file"))
            }
            Err(e) => Err(QueueError::Db { path: shown.to_string(), cause: e }),
        }
    }

    /// Opens a database for reading only (`status`, `query`, `explain`, `table`,
    /// `plot`): never creates, migrates or writes anything, and refuses a database that is
    /// not a settle database or has another schema version. On SQLite, in a folder it
    /// cannot write (where SQLite could not create its shared-memory file) the file is
    /// opened as immutable, which is exact for a database settle closed (its log folded
    /// in). On PostgreSQL every read runs as the server's connections do; `settle query`
    /// runs in a read-only transaction.
    pub async fn open_read_only(path: &Path) -> Result<Store, QueueError> {
        Self::open_read_only_cached(path, None).await
    }

    /// [`Store::open_read_only`] for a long-lived reader (`settle serve`): on SQLite each
    /// of its connections caches up to `cache_mib` MiB of pages (SQLite's default is 2 MiB).
    /// A dashboard's aggregates over a 10^5-job campaign touch 5-50 MB each, and a query
    /// that ran on a connection whose cache could not hold them read every page again from
    /// the file: 0.15-0.25 s against 0.03-0.06 s. One-shot readers keep the default: they
    /// read most pages once, and four 64 MiB caches raised a paged report's peak memory
    /// from 184 to 481 MB at no gain in time.
    pub async fn open_read_only_cached(path: &Path, cache_mib: Option<u32>) -> Result<Store, QueueError> {
        sqlx::any::install_default_drivers();
        if is_postgres(path) {
            let url = path.to_str().expect("a URL is UTF-8");
            let shown = redacted(url);
            let pool = pg_pool(url, &shown).await?;
            let found = Self::schema_version(&pool, &shown).await?;
            let known = PG_MIGRATOR.iter().map(|m| m.version).max().unwrap_or(0);
            Self::check_version(&shown, found, known)?;
            return Store::postgres(shown, pool, url).read_ready().await;
        }
        let shown = path.display().to_string();
        let meta = std::fs::metadata(path).map_err(|_| QueueError::Missing { path: shown.clone() })?;
        if meta.len() == 0 {
            return Err(QueueError::Query(format!("{shown} is not a settle database (an empty file)")));
        }
        let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
        let writable = tempfile_probe(dir);
        let db = |source| QueueError::Db { path: shown.clone(), cause: source };
        let reader =
            sqlite_pool(&sqlite_url(path, "ro", !writable)?, 4, false, cache_mib).await.map_err(db)?;
        let found = Self::schema_version(&reader, &shown).await?;
        let known = MIGRATOR.iter().map(|m| m.version).max().unwrap_or(0);
        Self::check_version(&shown, found, known)?;
        let store = Store {
            path: shown,
            writer: reader.clone(),
            reader,
            backend: Backend::Sqlite,
            server_clock: false,
            url: None,
            immutable: !writable,
            reads: Default::default(),
            columns: Default::default(),
            unreachable_at: Default::default(),
        };
        store.read_ready().await
    }

    /// A store opened for reading, its sample columns read; refused while the rows stored
    /// before typed values have not been moved yet (a writer's open does it).
    async fn read_ready(mut self) -> Result<Store, QueueError> {
        self.load_columns().await?;
        if !self.typed_done().await? {
            return Err(QueueError::Query(format!(
                "{}: its stored samples and results are not yet in typed columns; a command that writes (settle work --db {}, or settle run) upgrades it",
                self.path, self.path
            )));
        }
        Ok(self)
    }

    fn check_version(shown: &str, found: Option<i64>, known: i64) -> Result<(), QueueError> {
        match found {
            Some(f) if f > known => Err(QueueError::NewerSchema { path: shown.to_string(), found: f, known }),
            Some(f) if f < known => Err(QueueError::Query(format!(
                "{shown} has schema version {f}, this settle reads {known}; a command that writes (settle work --db {shown}, or settle run) upgrades it"
            ))),
            None => Err(QueueError::Query(format!("{shown} is not a settle database (no migrations recorded)"))),
            _ => Ok(()),
        }
    }

    /// Opens (creating if needed) the store at `path` (a SQLite file, or a `postgres://`
    /// URL naming a database that exists) and applies migrations.
    pub async fn open(path: &Path) -> Result<Store, QueueError> {
        sqlx::any::install_default_drivers();
        if is_postgres(path) {
            return Self::open_postgres(path.to_str().expect("a URL is UTF-8")).await;
        }
        let shown = path.display().to_string();
        if let Some(fs) = network_fs(path) {
            return Err(QueueError::NetworkFilesystem { path: shown, fs });
        }
        let db = |source| QueueError::Db { path: shown.clone(), cause: source };
        let exists = path.exists();
        // SQLite writes the file and its -wal and -shm beside it: a folder that cannot be
        // written is said at once (the pool would wait 60 s, then say it timed out)
        let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
        if !tempfile_probe(dir) {
            let why = match std::fs::metadata(dir) {
                Err(_) => "it does not exist".to_string(),
                Ok(_) => "permission denied, or a read-only filesystem".to_string(),
            };
            return Err(QueueError::Query(format!(
                "{shown}: cannot write in the folder {} ({why}); SQLite writes the database and its -wal and -shm files there: choose a folder you can write (commands that only read, such as settle status and settle query, need no write access)",
                dir.display()
            )));
        }
        let writer = sqlite_pool(&sqlite_url(path, "rwc", false)?, 1, true, None).await.map_err(db)?;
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
        let reader = sqlite_pool(&sqlite_url(path, "ro", false)?, 4, false, None).await.map_err(db)?;
        let mut store = Store {
            path: shown.clone(),
            writer,
            reader,
            backend: Backend::Sqlite,
            server_clock: false,
            url: None,
            immutable: false,
            reads: Default::default(),
            columns: Default::default(),
            unreachable_at: Default::default(),
        };
        store.load_columns().await?;
        if !store.typed_done().await? {
            // the same folder lock as the migrations: processes opening together upgrade once
            let io = |e: std::io::Error| QueueError::Db { path: shown.clone(), cause: sqlx::Error::Io(e) };
            let guard = std::fs::File::open(dir).map_err(io)?;
            guard.lock().map_err(io)?;
            store.upgrade_typed().await?;
            drop(guard);
        }
        Ok(store)
    }

    /// A PostgreSQL store on `pool`: one pool for reads and writes, the server's clock.
    fn postgres(shown: String, pool: AnyPool, url: &str) -> Store {
        Store {
            path: shown,
            writer: pool.clone(),
            reader: pool,
            backend: Backend::Postgres,
            server_clock: true,
            url: Some(url.to_string()),
            immutable: false,
            reads: Default::default(),
            columns: Default::default(),
            unreachable_at: Default::default(),
        }
    }

    async fn open_postgres(url: &str) -> Result<Store, QueueError> {
        let shown = redacted(url);
        let pool = pg_pool(url, &shown).await?;
        let known = PG_MIGRATOR.iter().map(|m| m.version).max().unwrap_or(0);
        // refuse a schema this binary does not know before touching anything
        let found = match Self::schema_version(&pool, &shown).await {
            Ok(v) => v,
            Err(QueueError::Query(_)) => None, // an empty database: migrations create it
            Err(e) => return Err(e),
        };
        if let Some(f) = found {
            if f > known {
                return Err(QueueError::NewerSchema { path: shown, found: f, known });
            }
        }
        if found.is_none_or(|f| f < known) {
            // sqlx's migrator takes a PostgreSQL advisory lock: workers starting together
            // migrate once
            PG_MIGRATOR
                .run(&pool)
                .await
                .map_err(|source| QueueError::Migrate { path: shown.clone(), cause: source })?;
        }
        let mut store = Store::postgres(shown, pool, url);
        store.load_columns().await?;
        // workers opening together may both move old rows: every step is idempotent
        store.upgrade_typed().await?;
        Ok(store)
    }

    /// The file path, or the server's URL without its password.
    pub fn path(&self) -> &str {
        &self.path
    }

    /// A write transaction: on SQLite one that holds the write lock from its first
    /// statement (`BEGIN IMMEDIATE`); on PostgreSQL an ordinary one (READ COMMITTED, the
    /// fence's row locks and `FOR UPDATE SKIP LOCKED` doing the rest).
    pub(crate) async fn begin(&self) -> Result<Transaction<'static, Any>, QueueError> {
        match self.backend {
            Backend::Sqlite => self.writer.begin_with("BEGIN IMMEDIATE").await.map_err(self.db()),
            Backend::Postgres => self.writer.begin().await.map_err(self.db()),
        }
    }

    /// A read transaction that sees one state of the store: on SQLite a deferred one on a
    /// read-only connection (its first read takes the snapshot); on PostgreSQL REPEATABLE
    /// READ, READ ONLY (READ COMMITTED takes a snapshot a statement).
    pub(crate) async fn snapshot(&self) -> Result<Transaction<'static, Any>, QueueError> {
        match self.backend {
            Backend::Sqlite => self.reader.begin().await.map_err(self.db()),
            Backend::Postgres => self
                .reader
                .begin_with("BEGIN TRANSACTION ISOLATION LEVEL REPEATABLE READ, READ ONLY")
                .await
                .map_err(self.db()),
        }
    }

    /// Closes the pools, first moving the write-ahead log into the database file
    /// (`wal_checkpoint(TRUNCATE)`), so that a copy of the closed file alone is complete.
    /// (Another process still writing keeps its own -wal; the checkpoint then does what it
    /// can, and the last writer to close completes it.)
    pub async fn close(&self) {
        if self.backend == Backend::Postgres {
            self.writer.close().await;
            return;
        }
        self.reader.close().await;
        let _ = sqlx::query("PRAGMA wal_checkpoint(TRUNCATE)").execute(&self.writer).await;
        self.writer.close().await;
    }

    /// Writes a consistent copy of the database to `out` (a new file) while it may be in
    /// use: `VACUUM INTO`, one read transaction, so the copy is a snapshot.
    pub async fn backup(&self, out: &Path) -> Result<(), QueueError> {
        if self.backend == Backend::Postgres {
            return Err(QueueError::Query(format!(
                "{}: a PostgreSQL store is copied with the server's tools (pg_dump), not by settle",
                self.path
            )));
        }
        if out.exists() {
            return Err(QueueError::Query(format!(
                "{}: the backup file exists already; choose a new name",
                out.display()
            )));
        }
        let target =
            out.to_str().ok_or_else(|| QueueError::Query(format!("{}: not a UTF-8 path", out.display())))?;
        sqlx::query("VACUUM INTO $1").bind(target).execute(&self.writer).await.map_err(self.db())?;
        Ok(())
    }
}

/// Creates the database `name` on the PostgreSQL server of `admin_url` (a URL of any
/// database there the user may connect to) and returns the URL of the new one; an existing
/// database of that name is an error. `name` must be a plain identifier (letters, digits,
/// underscores). For set-up scripts and tests; settle itself never creates databases.
pub async fn create_database(admin_url: &str, name: &str) -> Result<String, QueueError> {
    use sqlx::{Connection, Executor};
    if name.is_empty() || !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
        return Err(QueueError::Query(format!("`{name}` is not a plain database name")));
    }
    let shown = redacted(admin_url);
    let db = |cause| QueueError::Db { path: shown.clone(), cause };
    let mut conn = sqlx::PgConnection::connect(admin_url).await.map_err(db)?;
    conn.execute(format!("CREATE DATABASE {name}").as_str()).await.map_err(db)?;
    let _ = conn.close().await;
    let mut url = url::Url::parse(admin_url).map_err(|e| QueueError::Query(format!("{shown}: {e}")))?;
    url.set_path(name);
    Ok(url.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn urls_are_shown_without_their_password_and_split_from_it() {
        let u = "postgres://settle:p%40ss+w@db.example:5433/campaigns?sslmode=require";
        assert_eq!(redacted(u), "postgres://settle:***@db.example:5433/campaigns?sslmode=require");
        assert_eq!(
            split_password(u),
            (
                "postgres://settle@db.example:5433/campaigns?sslmode=require".to_string(),
                Some("p@ss+w".to_string())
            )
        );
        for plain in ["postgres://settle@h/db", "postgres:///db?host=/tmp/sock", "not a url"] {
            assert_eq!(redacted(plain), plain);
            assert_eq!(split_password(plain), (plain.to_string(), None));
        }
    }

    #[test]
    fn passwords_are_hidden_whatever_the_url_makes_of_them() {
        // unencoded characters that make the URL fail to parse, or parse to another host
        for (pass, tail) in [
            ("pa#ss", "@127.0.0.1:1/db"),
            ("pa/ss", "@127.0.0.1:5432/db"),
            ("pa?ss", "@h/db"),
            ("p@ss", "@h:99999/db"),
            ("12/34", "@h/db"),
            ("s3cr:et", "@h/db"),
            ("x y", "@h/db"),
        ] {
            let url = format!("postgres://settle:{pass}{tail}");
            let shown = redacted(&url);
            assert!(!shown.contains(pass), "{url} shown as {shown}");
            assert!(shown.starts_with("postgres://settle:***@"), "{shown}");
            let in_text = redacted(&format!("error: database {url}: invalid port number"));
            assert!(!in_text.contains(pass) && in_text.ends_with("invalid port number"), "{in_text}");
        }
        let q = redacted("postgresql://u@h/db?sslmode=require&password=hunter2&x=1");
        assert_eq!(q, "postgresql://u@h/db?sslmode=require&password=***&x=1");
        assert_eq!(
            redacted("two: postgres://a:b@h/x and postgres://c:d@k/y"),
            "two: postgres://a:***@h/x and postgres://c:***@k/y"
        );
        for plain in ["postgres://settle@h:5432/db", "postgres://h:5432/db", "settle.db", "/tmp/a:b@c.db"] {
            assert_eq!(redacted(plain), plain);
        }
    }

    /// The streamed SHA-256 is the one-shot one, across reads of 64 KiB and a reader that
    /// hands out odd lengths; and SHA-256 itself (FIPS 180-2's "abc").
    #[test]
    fn a_reader_s_checksum_is_the_checksum_of_its_bytes() {
        assert_eq!(
            super::checksum(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
        let data: Vec<u8> = (0..200_000u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 24) as u8).collect();
        assert_eq!(super::checksum_of_reader(&data[..]).unwrap(), super::checksum(&data));
        /// Reads at most 1000 bytes a call.
        struct Dribble<'a>(&'a [u8]);
        impl std::io::Read for Dribble<'_> {
            fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
                let n = buf.len().min(1000).min(self.0.len());
                buf[..n].copy_from_slice(&self.0[..n]);
                self.0 = &self.0[n..];
                Ok(n)
            }
        }
        assert_eq!(super::checksum_of_reader(Dribble(&data)).unwrap(), super::checksum(&data));
        assert_eq!(super::checksum_of_reader(&[][..]).unwrap(), super::checksum(&[]));
    }
}

//! `settle query`: the user's SQL, read-only, with the database engine as the boundary.
//!
//! No text filter decides what the SQL is: the engine's own parser does.
//!
//! - **PostgreSQL**: a connection of its own whose sessions default to read-only
//!   (`default_transaction_read_only`), inside `BEGIN TRANSACTION READ ONLY`. The text is
//!   first prepared by the extended protocol (Parse, Describe), which the server refuses
//!   for more than one statement ("cannot insert multiple commands into a prepared
//!   statement") and which says whether the statement returns rows: one that returns
//!   none (COPY, SET, CALL, DO, COMMIT, ...) is refused unexecuted. The same text, now
//!   known to the server's parser to be one statement that returns rows, runs once in the
//!   read-only transaction, through the simple protocol so that every server type comes
//!   back as text; the transaction is rolled back and the connection closed. A read-only
//!   transaction refuses every write to a table or sequence, and a statement cannot end
//!   it and go on (it is one statement). Side effects that are not writes (a superuser's
//!   `pg_terminate_backend`) are the role's: give `settle query` a role without
//!   superuser on a shared server (docs/store-and-clusters.md).
//! - **SQLite**: a connection of its own (rusqlite over the same SQLite library) opened
//!   read-only, no database may be attached (`SQLITE_LIMIT_ATTACHED` = 0, which also stops
//!   `VACUUM INTO`, the one statement that writes a file from a read-only connection), and
//!   an authorizer that allows reads, selects, functions and recursive queries only.
//!   SQLite's parser splits the text (rusqlite's `Batch`): a second statement is refused,
//!   and the statement must be
//!   `sqlite3_stmt_readonly` and return rows.
//!
//! Rows are streamed to the caller and capped by `limit`: a runaway query never holds
//! more than one row in memory.

use std::path::Path;

use crate::error::QueueError;
use crate::open::{Backend, Store};

/// How a query ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct QueryEnd {
    /// Rows given to the caller.
    pub rows: u64,
    /// More rows matched than the limit let through.
    pub truncated: bool,
}

fn refused(why: impl std::fmt::Display) -> QueueError {
    QueueError::Sql(format!("refused: {why}"))
}

fn failed(why: impl std::fmt::Display) -> QueueError {
    QueueError::Sql(why.to_string())
}

impl Store {
    /// Runs one read-only SQL statement that returns rows (`settle query`): `columns` is
    /// called once with the column names, then `row` with each row's values (integers and
    /// reals as JSON numbers, text as strings, NULL as null, a blob `<n bytes>`), at most
    /// `limit` of them when given. The engine refuses what is not one statement or would
    /// write (see the module's documentation).
    pub async fn query_each(
        &self,
        sql: &str,
        limit: Option<u64>,
        columns: impl FnOnce(&[String]),
        row: impl FnMut(Vec<serde_json::Value>),
    ) -> Result<QueryEnd, QueueError> {
        if sql.contains('\0') {
            return Err(refused("the SQL contains a NUL character"));
        }
        match (&self.backend, &self.url) {
            (Backend::Postgres, Some(url)) => pg_query(url, sql, limit, columns, row).await,
            (Backend::Postgres, None) => Err(failed("no server URL kept for settle query")),
            (Backend::Sqlite, _) => {
                let path = std::path::PathBuf::from(&self.path);
                sqlite_query(path, self.immutable, sql.to_string(), limit, columns, row).await
            }
        }
    }

    /// `query_each` with every row collected (for small results: tests, benches).
    pub async fn query(&self, sql: &str) -> Result<(Vec<String>, Vec<Vec<serde_json::Value>>), QueueError> {
        let mut names = Vec::new();
        let mut rows = Vec::new();
        self.query_each(sql, None, |n| names = n.to_vec(), |r| rows.push(r)).await?;
        Ok((names, rows))
    }
}

/// A PostgreSQL error's own words (the server's message, not sqlx's wrapping).
fn pg_words(e: &sqlx::Error) -> String {
    match e {
        sqlx::Error::Database(d) => d.message().to_string(),
        other => other.to_string(),
    }
}

async fn pg_query(
    url: &str,
    sql: &str,
    limit: Option<u64>,
    columns: impl FnOnce(&[String]),
    mut row: impl FnMut(Vec<serde_json::Value>),
) -> Result<QueryEnd, QueueError> {
    use futures_util::TryStreamExt;
    use sqlx::postgres::PgConnectOptions;
    use sqlx::{Column, ConnectOptions, Executor, Row, TypeInfo, ValueRef};
    let opts: PgConnectOptions =
        url.parse().map_err(|e: sqlx::Error| failed(crate::open::redacted(&e.to_string())))?;
    let opts = opts.options([("default_transaction_read_only", "on")]);
    let mut conn = opts.connect().await.map_err(|e| failed(pg_words(&e)))?;
    conn.execute("BEGIN TRANSACTION READ ONLY").await.map_err(|e| failed(pg_words(&e)))?;
    // the server's parser: one statement, and whether it returns rows
    let names: Vec<String> = match (&mut conn).prepare(sql).await {
        Ok(st) => {
            use sqlx::Statement;
            st.columns().iter().map(|c| c.name().to_string()).collect()
        }
        Err(e) => {
            let m = pg_words(&e);
            return Err(if m.contains("multiple commands") {
                refused("one statement at a time (the server parsed more than one)")
            } else {
                failed(m)
            });
        }
    };
    if names.is_empty() {
        return Err(refused(
            "the statement returns no rows, so it is not a query (SELECT, WITH, VALUES, TABLE, SHOW, EXPLAIN)",
        ));
    }
    columns(&names);
    let mut end = QueryEnd { rows: 0, truncated: false };
    {
        let mut rows = sqlx::raw_sql(sql).fetch(&mut conn);
        while let Some(r) = rows.try_next().await.map_err(|e| read_only_words(pg_words(&e)))? {
            if limit.is_some_and(|l| end.rows >= l) {
                end.truncated = true;
                break;
            }
            let mut vals = Vec::with_capacity(r.columns().len());
            for i in 0..r.columns().len() {
                let raw = r.try_get_raw(i).map_err(|e| failed(pg_words(&e)))?;
                if raw.is_null() {
                    vals.push(serde_json::Value::Null);
                    continue;
                }
                let ty = raw.type_info().name().to_string();
                let text: String = r.try_get_unchecked(i).map_err(|e| failed(pg_words(&e)))?;
                vals.push(pg_value(&ty, text));
            }
            row(vals);
            end.rows += 1;
        }
    }
    if end.truncated {
        // the rest of the rows are not read: dropping the connection ends the transaction
        drop(conn);
    } else {
        let _ = conn.execute("ROLLBACK").await;
        use sqlx::Connection;
        let _ = conn.close().await;
    }
    Ok(end)
}

/// A PostgreSQL value given as text, as JSON: integers, reals and NUMERIC as numbers (a
/// whole NUMERIC an integer, as SQLite's SUM is), booleans as booleans, BYTEA
/// `<n bytes>`, everything else its text.
fn pg_value(ty: &str, text: String) -> serde_json::Value {
    let number = |t: &str| t.parse::<f64>().ok().filter(|x| x.is_finite()).map(serde_json::Value::from);
    match ty {
        "INT2" | "INT4" | "INT8" | "NUMERIC" if text.parse::<i64>().is_ok() => {
            serde_json::Value::from(text.parse::<i64>().expect("checked"))
        }
        "FLOAT4" | "FLOAT8" | "NUMERIC" => number(&text).unwrap_or(serde_json::Value::String(text)),
        "BOOL" => serde_json::Value::Bool(text == "t"),
        "BYTEA" => serde_json::json!(format!("<{} bytes>", text.len().saturating_sub(2) / 2)),
        _ => serde_json::Value::String(text),
    }
}

fn read_only_words(m: String) -> QueueError {
    if m.contains("read-only transaction") || m.contains("readonly") || m.contains("not authorized") {
        refused(format!("read-only ({m})"))
    } else {
        failed(m)
    }
}

/// `file:` URI of a SQLite database opened read-only (and immutable where its folder
/// cannot be written, as the store's own reader does).
fn sqlite_uri(path: &Path, immutable: bool) -> Result<String, QueueError> {
    let imm = if immutable { "&immutable=1" } else { "" };
    Ok(format!("file:{}?mode=ro{imm}", crate::open::uri_path(path)?))
}

/// The pragmas a query may read (`SELECT * FROM pragma_table_info('jobs')`, `PRAGMA
/// user_version`): introspection only. The first list reads whatever its argument (a
/// table, a check's limit); the second only without one (`user_version = 9` writes).
fn reading_pragma(name: &str, value: Option<&str>) -> bool {
    const WITH_ARGUMENT: [&str; 9] = [
        "table_info",
        "table_xinfo",
        "table_list",
        "index_list",
        "index_info",
        "index_xinfo",
        "foreign_key_list",
        "foreign_key_check",
        "integrity_check",
    ];
    const WITHOUT: [&str; 13] = [
        "quick_check",
        "database_list",
        "collation_list",
        "function_list",
        "module_list",
        "pragma_list",
        "compile_options",
        "user_version",
        "schema_version",
        "page_count",
        "page_size",
        "freelist_count",
        "encoding",
    ];
    let name = name.to_ascii_lowercase();
    WITH_ARGUMENT.contains(&name.as_str()) || (value.is_none() && WITHOUT.contains(&name.as_str()))
}

enum SqliteMsg {
    Columns(Vec<String>),
    Row(Vec<serde_json::Value>),
    Error(QueueError),
}

/// Prepares and runs `sql` on a read-only, attach-less, authorized connection, sending
/// the column names, then at most `cap` rows (`None`: all), then stops.
fn sqlite_run(
    uri: &str,
    sql: &str,
    cap: Option<u64>,
    tx: &tokio::sync::mpsc::Sender<SqliteMsg>,
) -> Result<(), QueueError> {
    use rusqlite::hooks::{AuthAction, Authorization};
    use rusqlite::types::ValueRef;
    use rusqlite::{limits::Limit, OpenFlags};
    let words = |e: rusqlite::Error| read_only_words(e.to_string());
    let conn = rusqlite::Connection::open_with_flags(
        uri,
        OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_URI | OpenFlags::SQLITE_OPEN_NO_MUTEX,
    )
    .map_err(failed)?;
    conn.busy_timeout(std::time::Duration::from_secs(30)).map_err(failed)?;
    conn.set_limit(Limit::SQLITE_LIMIT_ATTACHED, 0);
    conn.authorizer(Some(|ctx: rusqlite::hooks::AuthContext<'_>| match ctx.action {
        AuthAction::Select
        | AuthAction::Read { .. }
        | AuthAction::Function { .. }
        | AuthAction::Recursive => Authorization::Allow,
        AuthAction::Pragma { pragma_name, pragma_value } if reading_pragma(pragma_name, pragma_value) => {
            Authorization::Allow
        }
        _ => Authorization::Deny,
    }));
    // SQLite's parser splits the text: the first statement, and nothing after it but
    // white space and comments
    let mut batch = rusqlite::Batch::new(&conn, sql);
    let mut st = match batch.next() {
        Ok(Some(st)) => st,
        Ok(None) => return Err(refused("no statement (only white space or comments)")),
        Err(e) => return Err(words(e)),
    };
    match batch.next() {
        Ok(None) => {}
        Ok(Some(_)) | Err(_) => return Err(refused("one statement at a time (SQLite parsed more than one)")),
    }
    if !st.readonly() {
        return Err(refused("read-only (SQLite says the statement writes)"));
    }
    if st.column_count() == 0 {
        return Err(refused(
            "the statement returns no rows, so it is not a query (SELECT, WITH, VALUES, EXPLAIN)",
        ));
    }
    let names: Vec<String> = st.column_names().iter().map(|s| s.to_string()).collect();
    let n = names.len();
    if tx.blocking_send(SqliteMsg::Columns(names)).is_err() {
        return Ok(());
    }
    let mut rows = st.raw_query();
    let mut sent = 0u64;
    while let Some(r) = rows.next().map_err(words)? {
        if cap.is_some_and(|c| sent >= c) {
            break;
        }
        let mut vals = Vec::with_capacity(n);
        for i in 0..n {
            vals.push(match r.get_ref(i).map_err(failed)? {
                ValueRef::Null => serde_json::Value::Null,
                ValueRef::Integer(v) => serde_json::json!(v),
                ValueRef::Real(v) => serde_json::json!(v),
                ValueRef::Text(t) => serde_json::Value::String(String::from_utf8_lossy(t).into_owned()),
                ValueRef::Blob(b) => serde_json::json!(format!("<{} bytes>", b.len())),
            });
        }
        if tx.blocking_send(SqliteMsg::Row(vals)).is_err() {
            break;
        }
        sent += 1;
    }
    Ok(())
}

async fn sqlite_query(
    path: std::path::PathBuf,
    immutable: bool,
    sql: String,
    limit: Option<u64>,
    columns: impl FnOnce(&[String]),
    mut row: impl FnMut(Vec<serde_json::Value>),
) -> Result<QueryEnd, QueueError> {
    let uri = sqlite_uri(&path, immutable)?;
    let (tx, mut rx) = tokio::sync::mpsc::channel(256);
    // one row beyond the limit tells that the limit cut the rows
    let cap = limit.map(|l| l + 1);
    let worker = tokio::task::spawn_blocking(move || {
        if let Err(e) = sqlite_run(&uri, &sql, cap, &tx) {
            let _ = tx.blocking_send(SqliteMsg::Error(e));
        }
    });
    let mut columns = Some(columns);
    let mut end = QueryEnd { rows: 0, truncated: false };
    let mut error = None;
    while let Some(m) = rx.recv().await {
        match m {
            SqliteMsg::Columns(names) => {
                if let Some(f) = columns.take() {
                    f(&names)
                }
            }
            SqliteMsg::Row(vals) => {
                if limit.is_some_and(|l| end.rows >= l) {
                    end.truncated = true;
                    break;
                }
                row(vals);
                end.rows += 1;
            }
            SqliteMsg::Error(e) => {
                error = Some(e);
                break;
            }
        }
    }
    drop(rx);
    worker.await.map_err(|e| failed(format!("the query's thread ended: {e}")))?;
    match error {
        Some(e) => Err(e),
        None => Ok(end),
    }
}

//! `settle serve`: a live dashboard over a store, read-only, while workers write it.
//!
//! axum on tokio; pages are HTML made on the server from short reads of the store (a page
//! of jobs at a time); one small script (`/live.js`, no CDN) listens to server-sent events
//! (`/events`, the store's change stamp polled every `--poll-s`) and reloads the parts of
//! the page marked `data-live` when the store changed. The store is opened read-only
//! (`Store::open_read_only`: on SQLite a read-only connection, on PostgreSQL every read of
//! its own); no handler writes. Every URL parameter is parsed into a typed value (an id, a
//! page number, an order from a fixed list), unknown parameters refused, and bound into
//! the queue's statements, never written into SQL. Binding to an address that is not
//! loopback needs a token (`--token`, `--token-file` or `SETTLE_SERVE_TOKEN`), checked on
//! every request (a `Bearer` header, the `token` parameter once, then its cookie); without
//! a token only requests whose Host is this machine's loopback name are answered, so that
//! another site cannot reach the dashboard through a name it points at 127.0.0.1.

mod labels;
mod pages;
mod svg;

use std::convert::Infallible;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use axum::extract::{Path, Query, Request, State};
use axum::http::{header, HeaderValue, StatusCode};
use axum::middleware::{self, Next};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::get;
use axum::Router;
use queue::Store;
use serde::Deserialize;

use crate::db::runtime;

/// Arguments of `settle serve`.
#[derive(clap::Args)]
pub struct ServeArgs {
    /// The store: a SQLite file or a `postgres://` URL (opened read-only).
    #[arg(long)]
    db: PathBuf,
    /// Address and port to listen on (port 0: any free port, printed at start).
    #[arg(long, default_value = "127.0.0.1:8080")]
    bind: SocketAddr,
    /// The token every request must carry; needed to bind to an address that is not
    /// loopback. Prefer --token-file or SETTLE_SERVE_TOKEN: a command line is visible to
    /// every user of the machine.
    #[arg(long, env = "SETTLE_SERVE_TOKEN", hide_env_values = true)]
    token: Option<String>,
    /// A file holding the token (its first line).
    #[arg(long, conflicts_with = "token")]
    token_file: Option<PathBuf>,
    /// Jobs per page of a campaign's table.
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(i64).range(1..=1000))]
    page_size: i64,
    /// Seconds between looks at the store for changes (the live pages' updates).
    #[arg(long, default_value_t = 1.0)]
    poll_s: f64,
}

/// The page cache of each of the server's SQLite connections, MiB (see
/// `Store::open_read_only_cached`).
pub(crate) const SERVE_CACHE_MIB: u32 = 64;

/// A campaign's labels as last read, locked while they are read again.
pub(crate) type LabelSlot = Arc<tokio::sync::Mutex<Option<labels::LabelCache>>>;

/// A campaign's job count when its cells were read, and the cells.
pub(crate) type CachedCells = (i64, Arc<Vec<queue::Cell>>);

/// What every handler shares.
pub(crate) struct App {
    pub(crate) store: Store,
    token: Option<String>,
    bind: SocketAddr,
    pub(crate) page_size: i64,
    poll: Duration,
    /// Per campaign: its job count when read and its diagram cells (their parameters,
    /// which never change; their labels come from `labels`).
    pub(crate) cells: tokio::sync::Mutex<std::collections::HashMap<i64, CachedCells>>,
    /// Per campaign: its labels as last read, each campaign's behind a lock of its own
    /// (those stored since are added at each request; see [`labels::LabelCache`]).
    pub(crate) labels: tokio::sync::Mutex<std::collections::HashMap<i64, LabelSlot>>,
}

/// A handler's failure, answered as a page with its status.
pub(crate) struct Failure(StatusCode, String);

impl From<anyhow::Error> for Failure {
    fn from(e: anyhow::Error) -> Self {
        Failure(StatusCode::INTERNAL_SERVER_ERROR, queue::redacted(&format!("{e:#}")))
    }
}

impl From<queue::QueueError> for Failure {
    fn from(e: queue::QueueError) -> Self {
        Failure(StatusCode::INTERNAL_SERVER_ERROR, queue::redacted(&e.to_string()))
    }
}

pub(crate) fn not_found(what: String) -> Failure {
    Failure(StatusCode::NOT_FOUND, what)
}

impl IntoResponse for Failure {
    fn into_response(self) -> Response {
        let body =
            pages::shell("settle serve", &format!("<p class=\"error\">{}</p>", crate::report::esc(&self.1)));
        (self.0, Html(body)).into_response()
    }
}

/// The query string of a campaign's page.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct PageQuery {
    /// 1-based page.
    pub(crate) page: Option<u32>,
    /// `seq` (the campaign's order), `slowest` or `worst`.
    pub(crate) order: Option<pages::Order>,
    /// The token, once (then its cookie).
    #[allow(dead_code)]
    token: Option<String>,
}

/// A query string with nothing but the token.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Plain {
    #[allow(dead_code)]
    token: Option<String>,
}

fn token_of(args: &ServeArgs) -> Result<Option<String>> {
    let token = match (&args.token, &args.token_file) {
        (Some(t), _) => Some(t.trim().to_string()),
        (None, Some(f)) => {
            let text = std::fs::read_to_string(f)
                .with_context(|| format!("cannot read the token file {}", f.display()))?;
            Some(text.lines().next().unwrap_or("").trim().to_string())
        }
        (None, None) => None,
    };
    if let Some(t) = &token {
        if t.len() < 16 || !t.chars().all(|c| c.is_ascii_graphic() && c != ';' && c != ',') {
            bail!("the token must be at least 16 visible ASCII characters, without `;` or `,` (e.g. `openssl rand -hex 16`)");
        }
    }
    if token.is_none() && !args.bind.ip().is_loopback() {
        bail!(
            "--bind {}: an address that is not loopback needs a token (--token-file FILE or SETTLE_SERVE_TOKEN), checked on every request",
            args.bind
        );
    }
    Ok(token)
}

pub fn run(args: ServeArgs) -> Result<ExitCode> {
    if !(args.poll_s > 0.0 && args.poll_s <= 60.0) {
        bail!("--poll-s {}: give a number of seconds in (0, 60]", args.poll_s);
    }
    let token = token_of(&args)?;
    runtime()?.block_on(async move {
        let store = Store::open_read_only_cached(&args.db, Some(SERVE_CACHE_MIB)).await?;
        let listener = tokio::net::TcpListener::bind(args.bind)
            .await
            .with_context(|| format!("cannot listen on {}", args.bind))?;
        let bind = listener.local_addr()?;
        let app = Arc::new(App {
            store,
            token,
            bind,
            page_size: args.page_size,
            poll: Duration::from_secs_f64(args.poll_s),
            cells: Default::default(),
            labels: Default::default(),
        });
        println!("settle serve: http://{bind}/ (store {}, read-only; Ctrl-C stops)", app.store.path());
        tokio::spawn(labels::warm(app.clone()));
        let router = router(app.clone());
        axum::serve(listener, router)
            .with_graceful_shutdown(async {
                let _ = tokio::signal::ctrl_c().await;
            })
            .await
            .context("the server stopped")?;
        app.store.close().await;
        Ok(ExitCode::SUCCESS)
    })
}

/// The shared state of a server over `store` (for `settle bench serve`).
pub(crate) fn app(store: Store, bind: SocketAddr, page_size: i64) -> Arc<App> {
    Arc::new(App {
        store,
        token: None,
        bind,
        page_size,
        poll: Duration::from_secs(1),
        cells: Default::default(),
        labels: Default::default(),
    })
}

pub(crate) fn router(app: Arc<App>) -> Router {
    Router::new()
        .route("/", get(index))
        .route("/live", get(index_live))
        .route("/campaigns/{id}", get(campaign))
        .route("/campaigns/{id}/live", get(campaign_live))
        .route("/jobs/{id}", get(job))
        .route("/jobs/{id}/live", get(job_live))
        .route("/events", get(events))
        .route("/live.js", get(script))
        .fallback(|| async { not_found("no such page".into()) })
        .layer(middleware::from_fn_with_state(app.clone(), guard))
        .with_state(app)
}

/// Equal without telling how much of it matched by the time it takes.
fn same(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// The token a request carries: its `Authorization: Bearer` header, its `settle_token`
/// cookie, or its `token` parameter (then answered with the cookie).
fn offered(req: &Request) -> (Vec<String>, bool) {
    let mut found = Vec::new();
    let h = req.headers();
    if let Some(b) =
        h.get(header::AUTHORIZATION).and_then(|v| v.to_str().ok()).and_then(|v| v.strip_prefix("Bearer "))
    {
        found.push(b.trim().to_string());
    }
    for c in h.get_all(header::COOKIE).iter().filter_map(|v| v.to_str().ok()) {
        for part in c.split(';') {
            if let Some(v) = part.trim().strip_prefix("settle_token=") {
                found.push(v.to_string());
            }
        }
    }
    let mut in_query = false;
    for pair in req.uri().query().unwrap_or("").split('&') {
        if let Some(v) = pair.strip_prefix("token=") {
            found.push(percent_decode(v));
            in_query = true;
        }
    }
    (found, in_query)
}

fn percent_decode(v: &str) -> String {
    percent_encoding::percent_decode_str(&v.replace('+', " ")).decode_utf8_lossy().into_owned()
}

/// Every request: the token, or (without one) a loopback Host; only GET and HEAD; the
/// answer's headers (no caching, no sniffing, scripts and styles from this server only).
async fn guard(State(app): State<Arc<App>>, req: Request, next: Next) -> Response {
    if req.method() != axum::http::Method::GET && req.method() != axum::http::Method::HEAD {
        return (StatusCode::METHOD_NOT_ALLOWED, "settle serve only reads\n").into_response();
    }
    let mut set_cookie = None;
    match &app.token {
        Some(want) => {
            let (found, in_query) = offered(&req);
            if !found.iter().any(|t| same(t.as_bytes(), want.as_bytes())) {
                let body = pages::shell(
                    "settle serve: token needed",
                    "<p class=\"error\">This dashboard needs its token: open the address settle serve printed with <code>?token=...</code>, or send <code>Authorization: Bearer ...</code>.</p>",
                );
                return (StatusCode::UNAUTHORIZED, Html(body)).into_response();
            }
            if in_query {
                set_cookie = Some(format!("settle_token={want}; HttpOnly; SameSite=Strict; Path=/"));
            }
        }
        None => {
            let host = req.headers().get(header::HOST).and_then(|h| h.to_str().ok()).unwrap_or("");
            let name = host
                .rsplit_once(':')
                .filter(|(_, p)| p.chars().all(|c| c.is_ascii_digit()))
                .map_or(host, |(n, _)| n);
            let ok = ["localhost", "127.0.0.1", "[::1]"].contains(&name) || name == app.bind.ip().to_string();
            if !ok {
                return (
                    StatusCode::FORBIDDEN,
                    "settle serve answers only requests for this machine's loopback address\n",
                )
                    .into_response();
            }
        }
    }
    let mut res = next.run(req).await;
    let h = res.headers_mut();
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    h.insert(header::X_CONTENT_TYPE_OPTIONS, HeaderValue::from_static("nosniff"));
    h.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(
            "default-src 'self'; style-src 'self' 'unsafe-inline'; img-src 'self' data:",
        ),
    );
    if let Some(c) = set_cookie.and_then(|c| HeaderValue::from_str(&c).ok()) {
        h.insert(header::SET_COOKIE, c);
    }
    res
}

async fn index(State(app): State<Arc<App>>, _q: Query<Plain>) -> Result<Html<String>, Failure> {
    Ok(Html(pages::shell(
        "settle: campaigns",
        &format!("<div data-live=\"/live\">{}</div>", pages::index(&app).await?),
    )))
}

async fn index_live(State(app): State<Arc<App>>, _q: Query<Plain>) -> Result<Html<String>, Failure> {
    Ok(Html(pages::index(&app).await?))
}

async fn campaign(
    State(app): State<Arc<App>>,
    Path(id): Path<i64>,
    Query(q): Query<PageQuery>,
) -> Result<Html<String>, Failure> {
    Ok(Html(pages::campaign(&app, id, &q).await?))
}

async fn campaign_live(
    State(app): State<Arc<App>>,
    Path(id): Path<i64>,
    Query(q): Query<PageQuery>,
) -> Result<Html<String>, Failure> {
    Ok(Html(pages::campaign_live(&app, id, &q).await?))
}

async fn job(
    State(app): State<Arc<App>>,
    Path(id): Path<i64>,
    _q: Query<Plain>,
) -> Result<Html<String>, Failure> {
    let body = pages::job(&app, id).await?;
    Ok(Html(pages::shell(
        &format!("settle: job {id}"),
        &format!("<div data-live=\"/jobs/{id}/live\">{body}</div>"),
    )))
}

async fn job_live(
    State(app): State<Arc<App>>,
    Path(id): Path<i64>,
    _q: Query<Plain>,
) -> Result<Html<String>, Failure> {
    Ok(Html(pages::job(&app, id).await?))
}

/// The store's change stamp, sent whenever it changes (and once at the start).
async fn events(
    State(app): State<Arc<App>>,
    _q: Query<Plain>,
) -> Sse<impl futures_util::Stream<Item = Result<Event, Infallible>>> {
    let stream = futures_util::stream::unfold((app, String::new()), |(app, last)| async move {
        loop {
            let stamp = app.store.change_stamp().await.unwrap_or_else(|e| format!("error: {e}"));
            if stamp != last {
                return Some((Ok(Event::default().event("change").data(stamp.clone())), (app, stamp)));
            }
            tokio::time::sleep(app.poll).await;
        }
    });
    Sse::new(stream).keep_alive(KeepAlive::default())
}

async fn script() -> impl IntoResponse {
    ([(header::CONTENT_TYPE, "text/javascript; charset=utf-8")], pages::LIVE_JS)
}

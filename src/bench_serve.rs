//! `settle bench serve`: the dashboard's pages over a campaign of `--jobs` jobs (10^5 by
//! default), `--finished` of them finished (an attempt, a result and a label each, written
//! by the database itself), on SQLite or PostgreSQL. The server runs in this process on a
//! loopback port; each page is fetched over HTTP `--repeat` times and the median reported,
//! with the page's size and this process's peak memory.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use queue::{NewJob, Store};
use sweep::axis;
use tokio::io::{AsyncReadExt, AsyncWriteExt};

use crate::db::{now, runtime};

/// Arguments of `settle bench serve`.
#[derive(clap::Args)]
pub struct ServeBenchArgs {
    /// The store: a new SQLite file, or a `postgres://` URL of an empty database.
    #[arg(long)]
    db: PathBuf,
    /// Jobs (a multiple of 2000: 50 E_G x 20 alpha x 2 d0 x jobs/2000 phi).
    #[arg(long, default_value_t = 100_000)]
    jobs: usize,
    /// Of them finished and labelled.
    #[arg(long, default_value_t = 50_000)]
    finished: i64,
    /// Fetches of each page (the median is reported).
    #[arg(long, default_value_t = 3)]
    repeat: usize,
}

fn grid(jobs: usize) -> Vec<NewJob> {
    (0..jobs)
        .map(|i| NewJob {
            hash: format!("serve-bench-{i:08}"),
            spec: format!("{{\"bench\": {i}}}"),
            params: vec![
                (axis::E_G.into(), (1 + i % 50) as f64),
                (axis::ALPHA_DEG.into(), (3 * ((i / 50) % 20)) as f64),
                (axis::D0.into(), if (i / 1000) % 2 == 0 { 1.5 } else { 3.0 }),
                (axis::PHI_DEG.into(), 90.0 - (i / 2000) as f64),
            ],
            t_end: 300.0,
        })
        .collect()
}

/// GET `path` from the server at `port`: (status, bytes of the answer).
async fn fetch(port: u16, path: &str) -> Result<(u16, usize)> {
    let mut s = tokio::net::TcpStream::connect(("127.0.0.1", port)).await?;
    s.write_all(
        format!("GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nConnection: close\r\n\r\n").as_bytes(),
    )
    .await?;
    let mut buf = Vec::new();
    s.read_to_end(&mut buf).await?;
    let status = String::from_utf8_lossy(&buf[..buf.len().min(16)])
        .split(' ')
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    Ok((status, buf.len()))
}

fn peak_rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

pub fn run(args: ServeBenchArgs) -> Result<ExitCode> {
    anyhow::ensure!(
        args.jobs >= 2000 && args.jobs.is_multiple_of(2000),
        "--jobs must be a positive multiple of 2000"
    );
    runtime()?.block_on(async {
        let store = crate::bench_series::open_empty(&args.db).await?;
        let campaign = crate::bench_series::bench_campaign("serve-bench", "serve-bench.toml", "(settle bench serve)");
        let start = Instant::now();
        store.submit(&campaign, &grid(args.jobs), now()).await?;
        let submit_s = start.elapsed().as_secs_f64();
        let start = Instant::now();
        let labels = ["depositing", "sliding", "escaping", "trapped", "undetermined"];
        let finished = store.synthetic_finished(args.finished, classify::CLASSIFIER_VERSION as i64, &labels).await?;
        let finish_s = start.elapsed().as_secs_f64();
        println!(
            "store {} ({:?}): {} jobs submitted in {submit_s:.1} s; {finished} finished and labelled in {finish_s:.1} s",
            store.path(),
            store.backend(),
            args.jobs
        );
        store.close().await;
        let reader = Store::open_read_only_cached(&args.db, Some(crate::serve::SERVE_CACHE_MIB)).await?;
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
        let addr = listener.local_addr()?;
        let app = crate::serve::app(reader, addr, 100);
        let server = tokio::spawn(async move { axum::serve(listener, crate::serve::router(app)).await });
        let mid = args.jobs / 2;
        let last = args.jobs.div_ceil(100);
        let pages = [
            "/".to_string(),
            "/campaigns/1".to_string(),
            format!("/campaigns/1?page={}", last / 2),
            format!("/campaigns/1?page={last}"),
            "/campaigns/1?order=slowest".to_string(),
            "/campaigns/1?order=worst".to_string(),
            "/campaigns/1/live".to_string(),
            format!("/jobs/{mid}"),
            "/events".to_string(),
        ];
        println!("| page | status | KB | median ms ({} fetches) |\n| --- | ---: | ---: | ---: |", args.repeat);
        for p in &pages {
            if p == "/events" {
                continue; // a stream, not a page
            }
            let mut times = Vec::new();
            let mut answer = (0, 0);
            for _ in 0..args.repeat.max(1) {
                let start = Instant::now();
                answer = fetch(addr.port(), p).await.with_context(|| p.clone())?;
                times.push(start.elapsed().as_secs_f64());
            }
            times.sort_by(f64::total_cmp);
            println!("| `{p}` | {} | {:.0} | {:.0} |", answer.0, answer.1 as f64 / 1024.0, times[times.len() / 2] * 1e3);
        }
        println!("peak memory of this process (server and benchmark): {:.0} MB", peak_rss_mb());
        server.abort();
        Ok(ExitCode::SUCCESS)
    })
}

//! `settle bench series`: reads of typed series at scale, on SQLite or PostgreSQL.
//!
//! A campaign of `--jobs` no-op jobs on a grid (E_G = 1..25 x alpha = 0, 5, ..., 95 x
//! d0 = 1.5, 3 x as many phi as it takes) is submitted, every job given `--samples`
//! synthetic samples (t = 0, 0.3, ...; every observable a full REAL) written by the database
//! itself, and then the queries a user asks of the series view are timed through the path
//! `settle query` takes (its own read-only connection, every row turned into values): by
//! parameter and time, by two parameters and time, one job's series, and a count. Each
//! figure is the median of `--repeat` runs; the query plan of the first is printed, and
//! the store's size.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use queue::{NewCampaign, NewJob, Store};
use sweep::axis;

use crate::db::{now, runtime};

/// Arguments of `settle bench series`.
#[derive(clap::Args)]
pub struct SeriesArgs {
    /// The store to fill and query: a new SQLite file, or a `postgres://` URL of an empty
    /// database. Everything the benchmark makes stays there.
    #[arg(long)]
    db: PathBuf,
    /// Jobs (a multiple of 1000: 25 E_G x 20 alpha x 2 d0 x jobs/1000 phi).
    #[arg(long, default_value_t = 10_000)]
    jobs: usize,
    /// Samples per job.
    #[arg(long, default_value_t = 1000)]
    samples: i64,
    /// Runs of each query (the median is reported).
    #[arg(long, default_value_t = 5)]
    repeat: usize,
}

fn grid(jobs: usize) -> Vec<NewJob> {
    (0..jobs)
        .map(|i| {
            let e_g = (1 + i % 25) as f64;
            let alpha = (5 * ((i / 25) % 20)) as f64;
            let d0 = if (i / 500) % 2 == 0 { 1.5 } else { 3.0 };
            let phi = 90.0 - (i / 1000) as f64;
            NewJob {
                hash: format!("series-bench-{i:08}"),
                spec: format!("{{\"bench\": {i}}}"),
                params: vec![
                    (axis::E_G.into(), e_g),
                    (axis::ALPHA_DEG.into(), alpha),
                    (axis::D0.into(), d0),
                    (axis::PHI_DEG.into(), phi),
                ],
                t_end: 300.0,
            }
        })
        .collect()
}

/// A store for a benchmark that fills it: opened (created), refused unless empty.
pub(crate) async fn open_empty(db: &std::path::Path) -> Result<Store> {
    let store = Store::open(db).await?;
    let (_, rows) = store.query("SELECT COUNT(*) FROM jobs").await?;
    anyhow::ensure!(
        rows.first().and_then(|r| r[0].as_i64()) == Some(0),
        "{}: the benchmark needs an empty store",
        store.path()
    );
    Ok(store)
}

/// The campaign a benchmark submits its synthetic jobs as (one attempt each).
pub(crate) fn bench_campaign(
    name: &'static str,
    file: &'static str,
    definition: &'static str,
) -> NewCampaign<'static> {
    NewCampaign {
        name,
        file,
        definition,
        checkpoint_interval_s: 60.0,
        snapshot_dt: 0.0,
        stop_when_decided: false,
        priority: 0,
        max_attempts: 1,
        replace: false,
    }
}

/// Median seconds and rows of `sql` through `settle query`'s path.
async fn timed(store: &Store, sql: &str, repeat: usize) -> Result<(f64, usize)> {
    let mut times = Vec::with_capacity(repeat);
    let mut rows = 0;
    for _ in 0..repeat.max(1) {
        let start = Instant::now();
        let mut n = 0;
        store.query_each(sql, None, |_| {}, |_| n += 1).await.with_context(|| sql.to_string())?;
        times.push(start.elapsed().as_secs_f64());
        rows = n;
    }
    times.sort_by(f64::total_cmp);
    Ok((times[times.len() / 2], rows))
}

pub fn run(args: SeriesArgs) -> Result<ExitCode> {
    anyhow::ensure!(
        args.jobs >= 1000 && args.jobs.is_multiple_of(1000),
        "--jobs must be a positive multiple of 1000"
    );
    anyhow::ensure!(args.samples >= 10, "--samples must be at least 10");
    runtime()?.block_on(async {
        let store = open_empty(&args.db).await?;
        let campaign = bench_campaign("series-bench", "series-bench.toml", "(settle bench series)");
        let start = Instant::now();
        store.submit(&campaign, &grid(args.jobs), now()).await?;
        let submit_s = start.elapsed().as_secs_f64();
        let start = Instant::now();
        let written = store.synthetic_series(args.samples, 0.3, 100).await?;
        let fill_s = start.elapsed().as_secs_f64();
        println!(
            "store {} ({:?}): {} jobs submitted in {submit_s:.1} s; {written} sample rows ({} columns each) written in {fill_s:.1} s",
            store.path(),
            store.backend(),
            args.jobs,
            store.sample_columns().len() + 1
        );
        let t_late = 0.3 * (args.samples as f64 - 1.0) - 10.0;
        let queries = [
            ("by E_G and time", format!("SELECT job_id, t, d, v_sed FROM series WHERE e_g = 13 AND t > {t_late}")),
            (
                "by E_G, alpha and time",
                "SELECT job_id, t, d, b FROM series WHERE e_g = 13 AND alpha_deg = 45 AND t > 100".to_string(),
            ),
            ("one job's series", format!("SELECT t, d, v_sed, b FROM series WHERE job_id = {}", args.jobs / 2)),
            ("count by E_G and time", format!("SELECT COUNT(*) FROM series WHERE e_g = 13 AND t > {t_late}")),
        ];
        let explain = match store.backend() {
            queue::Backend::Sqlite => "EXPLAIN QUERY PLAN ",
            queue::Backend::Postgres => "EXPLAIN ",
        };
        let (_, plan) = store.query(&format!("{explain}{}", queries[0].1)).await?;
        println!("plan of `{}`:", queries[0].1);
        for r in plan {
            println!("  {}", r.iter().map(|v| v.as_str().map_or(v.to_string(), str::to_string)).collect::<Vec<_>>().join(" | "));
        }
        println!("| query | rows | median ms ({} runs) |\n| --- | ---: | ---: |", args.repeat);
        for (what, sql) in &queries {
            let (s, rows) = timed(&store, sql, args.repeat).await?;
            println!("| {what}: `{sql}` | {rows} | {:.1} |", s * 1e3);
        }
        let size_sql = match store.backend() {
            queue::Backend::Sqlite => "SELECT page_count * page_size FROM pragma_page_count(), pragma_page_size()",
            queue::Backend::Postgres => "SELECT pg_database_size(current_database())",
        };
        let (_, rows) = store.query(size_sql).await?;
        if let Some(b) = rows.first().and_then(|r| r[0].as_f64()) {
            println!("store size {:.2} GB ({:.0} bytes a sample row)", b / 1e9, b / written.max(1) as f64);
        }
        store.close().await;
        Ok(ExitCode::SUCCESS)
    })
}

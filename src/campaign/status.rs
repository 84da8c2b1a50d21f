//! `settle status`: the jobs by state, running jobs with their progress and ETA.

use std::io::IsTerminal;
use std::process::ExitCode;

use anyhow::Result;
use queue::{JobState, Store};

use crate::db::{now, open_read_only, runtime};

/// `settle status`.
#[derive(clap::Args)]
pub struct StatusArgs {
    #[command(flatten)]
    pub db: crate::db::DbArg,
    /// Only this campaign.
    #[arg(long)]
    pub campaign: Option<String>,
    /// Print the status again every SECONDS until no job is queued or running (or until
    /// interrupted).
    #[arg(long, value_name = "SECONDS")]
    pub watch: Option<f64>,
}

/// Prints the status; returns the number of jobs queued or running in what it printed.
pub(super) async fn print_status(store: &Store, campaign: Option<&str>) -> Result<i64> {
    let st = store.status(campaign).await?;
    let (total, done) = (st.total(), st.count(JobState::Done));
    let tty = std::io::stderr().is_terminal();
    let states = st.states.iter().map(|(s, n)| format!("{s} {n}")).collect::<Vec<_>>().join(", ");
    println!("jobs: {total} ({states}); lost leases: {}", st.lost);
    // the attempts' times are the store's clock (the server's, on PostgreSQL)
    let t = store.clock(now()).await?;
    let bars = indicatif::MultiProgress::with_draw_target(if tty {
        indicatif::ProgressDrawTarget::stderr()
    } else {
        indicatif::ProgressDrawTarget::hidden()
    });
    if total > 0 {
        let bar = bars.add(indicatif::ProgressBar::new(total as u64));
        bar.set_style(
            indicatif::ProgressStyle::with_template("campaign [{bar:40}] {pos}/{len} jobs done").unwrap(),
        );
        bar.set_position(done as u64);
        bar.abandon();
    }
    for r in &st.running {
        let elapsed = (t - r.started_at).max(1e-9);
        let rate = (r.progress_t - r.resumed_from_t) / elapsed; // simulated time per second
        let eta =
            if rate > 0.0 { format!("{:.0} s", (r.t_end - r.progress_t) / rate) } else { "unknown".into() };
        let lease = if r.lease_expires > t {
            format!("lease live {:.0} s", r.lease_expires - t)
        } else {
            format!("LEASE EXPIRED {:.0} s ago", t - r.lease_expires)
        };
        if tty {
            let bar = bars.add(indicatif::ProgressBar::new(1000));
            bar.set_style(
                indicatif::ProgressStyle::with_template("  job {prefix} [{bar:30}] {msg}").unwrap(),
            );
            bar.set_prefix(r.job.to_string());
            bar.set_position((1000.0 * r.progress_t / r.t_end.max(1e-300)) as u64);
            bar.set_message(format!(
                "t = {:.1} / {}, eta {eta}, {lease}, {}",
                r.progress_t, r.t_end, r.owner
            ));
            bar.abandon();
        } else {
            println!(
                "  job {}: t = {:.2} / {} ({:.0} %), eta {eta}, {lease}, held by {}",
                r.job,
                r.progress_t,
                r.t_end,
                100.0 * r.progress_t / r.t_end.max(1e-300),
                r.owner
            );
        }
    }
    for (cause, n) in &st.failures {
        println!("  {n} x {cause}");
    }
    Ok(st.count(JobState::Queued) + st.count(JobState::Running))
}

pub fn status(args: StatusArgs) -> Result<ExitCode> {
    runtime()?.block_on(async {
        let store = open_read_only(&args.db).await?;
        crate::db::known_campaign(&store, args.campaign.as_deref()).await?;
        if let Some(every) = args.watch {
            anyhow::ensure!(
                every.is_finite() && every > 0.0 && every <= 86_400.0,
                "--watch {every}: give a positive number of seconds (at most a day)"
            );
        }
        let mut open = print_status(&store, args.campaign.as_deref()).await?;
        if let Some(every) = args.watch {
            use std::sync::atomic::Ordering;
            let stop = crate::signals::stop_on_signals(None);
            // the last status printed is the one that shows nothing open; the wait is
            // cut in tenths of a second so that a signal ends it at once
            'watch: while open > 0 {
                let until = std::time::Instant::now() + std::time::Duration::from_secs_f64(every);
                while std::time::Instant::now() < until {
                    if stop.load(Ordering::SeqCst) {
                        break 'watch;
                    }
                    tokio::time::sleep(std::time::Duration::from_millis(100)).await;
                }
                println!();
                open = print_status(&store, args.campaign.as_deref()).await?;
            }
        }
        store.close().await;
        Ok(ExitCode::SUCCESS)
    })
}

//! Progress output on stderr: a bar when stderr is a terminal (or when forced), plain
//! rate-limited lines otherwise, nothing with `--progress never`.

use std::io::IsTerminal;
use std::time::{Duration, Instant};

use clap::ValueEnum;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// When to show progress.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum When {
    /// A bar on a terminal, plain lines otherwise.
    Auto,
    /// Always a bar.
    Always,
    /// Nothing.
    Never,
}

/// Progress of one run in simulated time.
pub struct SimProgress {
    bar: Option<ProgressBar>,
    plain: bool,
    last: Instant,
    label: String,
}

const SCALE: f64 = 1000.0;

impl SimProgress {
    /// Progress up to simulated time `t_end`.
    pub fn new(when: When, t_end: f64, label: &str) -> SimProgress {
        let tty = std::io::stderr().is_terminal();
        let bar = match when {
            When::Never => None,
            When::Auto if !tty => None,
            _ => {
                let b = ProgressBar::with_draw_target(
                    Some((t_end * SCALE) as u64),
                    ProgressDrawTarget::stderr_with_hz(4),
                );
                b.set_style(
                    ProgressStyle::with_template("{msg} [{bar:40}] t = {pos_t} / {len_t}  eta {eta}")
                        .unwrap()
                        .with_key("pos_t", |s: &indicatif::ProgressState, w: &mut dyn std::fmt::Write| {
                            let _ = write!(w, "{:.2}", s.pos() as f64 / SCALE);
                        })
                        .with_key("len_t", |s: &indicatif::ProgressState, w: &mut dyn std::fmt::Write| {
                            let _ = write!(w, "{:.2}", s.len().unwrap_or(0) as f64 / SCALE);
                        })
                        .progress_chars("=> "),
                );
                b.set_message(label.to_string());
                Some(b)
            }
        };
        SimProgress { bar, plain: when == When::Auto && !tty, last: Instant::now(), label: label.to_string() }
    }

    /// Reports simulated time `t` of `t_end`.
    pub fn update(&mut self, t: f64, t_end: f64) {
        if let Some(b) = &self.bar {
            b.set_position((t * SCALE) as u64);
        } else if self.plain && self.last.elapsed() > Duration::from_secs(10) {
            self.last = Instant::now();
            eprintln!("{}: t = {t:.3} / {t_end}", self.label);
        }
    }

    /// Clears the bar.
    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

/// A span of seconds for people: `42s`, `5m02s`, `3h07m`, `2d04h`.
pub fn span(s: f64) -> String {
    if !s.is_finite() || s < 0.0 {
        return "?".into();
    }
    let s = s.round() as u64;
    match s {
        0..60 => format!("{s}s"),
        60..3600 => format!("{}m{:02}s", s / 60, s % 60),
        3600..86400 => format!("{}h{:02}m", s / 3600, s % 3600 / 60),
        _ => format!("{}d{:02}h", s / 86400, s % 86400 / 3600),
    }
}

/// One running job as the workers report it.
struct RunningJob {
    t: f64,
    t_end: f64,
    /// Simulated time at which this process took it up (its resume point).
    t_first: f64,
    since: Instant,
}

/// This process's running jobs, from their progress events: what the campaign bar and
/// the plain progress lines show, and the campaign's ETA from the running jobs' progress
/// (not only from finished jobs, which for long jobs leaves it blank for hours).
#[derive(Default)]
pub struct Running {
    jobs: std::collections::BTreeMap<i64, RunningJob>,
}

/// Jobs named one by one in a summary; the rest are counted.
const NAMED: usize = 4;

impl Running {
    /// Job `job` reached `t` of `t_end` (first seen now, if new).
    pub fn update(&mut self, job: i64, t: f64, t_end: f64, now: Instant) {
        let e = self.jobs.entry(job).or_insert(RunningJob { t, t_end, t_first: t, since: now });
        e.t = t;
        e.t_end = t_end;
    }

    /// Job `job` is no longer running here.
    pub fn end(&mut self, job: i64) {
        self.jobs.remove(&job);
    }

    /// The running jobs, each with its simulated time and how long it has run here:
    /// `job 4 t = 120.0/400 (2m10s), job 5 t = 30.5/400 (40s) and 3 more`.
    pub fn summary(&self, now: Instant) -> String {
        if self.jobs.is_empty() {
            return "none running".into();
        }
        let mut parts: Vec<String> = self
            .jobs
            .iter()
            .take(NAMED)
            .map(|(id, j)| {
                format!(
                    "job {id} t = {:.1}/{} ({})",
                    j.t,
                    j.t_end,
                    span(now.duration_since(j.since).as_secs_f64())
                )
            })
            .collect();
        if self.jobs.len() > NAMED {
            parts.push(format!("and {} more", self.jobs.len() - NAMED));
        }
        format!("running {}", parts.join(", "))
    }

    /// Seconds left for the `total` jobs of which `done` are finished (`done_here` by this
    /// process in `elapsed` seconds), every job counted as one unit of work and a running
    /// one by its share t / t_end: the rate of this process's work so far, over what is
    /// left. `None` before any progress.
    pub fn eta(&self, done: usize, done_here: usize, total: usize, elapsed: f64) -> Option<f64> {
        let running: f64 = self.jobs.values().map(|j| (j.t / j.t_end.max(1e-300)).clamp(0.0, 1.0)).sum();
        let here: f64 = done_here as f64
            + self
                .jobs
                .values()
                .map(|j| ((j.t - j.t_first) / j.t_end.max(1e-300)).clamp(0.0, 1.0))
                .sum::<f64>();
        let left = (total as f64 - done as f64 - running).max(0.0);
        (here > 0.0 && elapsed > 0.0).then(|| elapsed * left / here)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_eta_counts_the_running_jobs_progress() {
        let t0 = Instant::now();
        let mut r = Running::default();
        // nothing yet
        assert_eq!(r.eta(0, 0, 10, 5.0), None);
        // two jobs of ten, a quarter of the way each after 100 s, none finished: half a
        // job's work in 100 s, 9.5 left
        r.update(1, 0.0, 400.0, t0);
        r.update(2, 0.0, 400.0, t0);
        r.update(1, 100.0, 400.0, t0);
        r.update(2, 100.0, 400.0, t0);
        assert!((r.eta(0, 0, 10, 100.0).unwrap() - 1900.0).abs() < 1e-9);
        // a job resumed at t = 200 counts only what it did here, but all it has done is
        // no longer left
        r.end(2);
        r.update(3, 200.0, 400.0, t0);
        r.update(3, 300.0, 400.0, t0);
        // here: 0.25 + 0.25 = 0.5 units; left: 10 - 0.25 - 0.75 = 9
        assert!((r.eta(0, 0, 10, 100.0).unwrap() - 1800.0).abs() < 1e-9);
        let s = r.summary(t0 + Duration::from_secs(130));
        assert_eq!(s, "running job 1 t = 100.0/400 (2m10s), job 3 t = 300.0/400 (2m10s)");
        for j in 4..9 {
            r.update(j, 1.0, 10.0, t0);
        }
        assert!(r.summary(t0).ends_with("and 3 more"), "{}", r.summary(t0));
        assert_eq!(span(42.4), "42s");
        assert_eq!(span(3725.0), "1h02m");
        assert_eq!(span(f64::NAN), "?");
    }
}

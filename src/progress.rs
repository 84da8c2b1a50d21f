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

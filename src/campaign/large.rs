//! Large campaigns in `settle run`: counted before they are expanded, refused above
//! `LARGE_CAMPAIGN` jobs without `--yes` (saying how many jobs and the estimated
//! CPU-hours), and expanded and submitted with progress lines instead of minutes of
//! silence.

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use sweep::Campaign;

use crate::progress::When;

/// Above this many jobs `settle run` asks for `--yes`.
pub const LARGE_CAMPAIGN: usize = 100_000;

/// From this many jobs `settle run` says what it is doing while it expands and submits.
pub const TALKATIVE: usize = 10_000;

/// The campaign file's text and its job count, refused when it is large and `yes` is not
/// given; the refusal names the file, the count and the estimate.
pub fn checked(path: &Path, yes: bool) -> Result<(String, usize)> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read campaign file {}", path.display()))?;
    let (jobs, base) = Campaign::count(&path.display().to_string(), &text)?;
    if jobs > LARGE_CAMPAIGN && !yes {
        anyhow::bail!(
            "{}: the campaign expands to {jobs} jobs, {}; that is more than {LARGE_CAMPAIGN}: run it again with --yes to submit them",
            path.display(),
            estimate(jobs, &base)
        );
    }
    Ok((text, jobs))
}

/// "about H CPU-hours (...)", or why there is no estimate.
pub fn estimate(jobs: usize, base: &sheet_core::scene::SceneSpec) -> String {
    match study::cost::job_cpu_s(base) {
        Some(s) => format!(
            "about {:.0} CPU-hours at the base scene's n = {}, t_end = {} and integrator {} (settle's measured campaign averages; a job's physics moves it several fold)",
            jobs as f64 * s / 3600.0,
            base.sheet.n,
            study::fmt(base.run.t_end),
            base.run.integrator.name()
        ),
        None => format!(
            "CPU-hours not estimated (no campaign with integrator {} was measured; explicit steps at the stability limit cost far more than rosw)",
            base.run.integrator.name()
        ),
    }
}

/// Expands the campaign text, with a line before and after when it is large.
pub fn expand(path: &Path, text: &str, jobs: usize, when: When) -> Result<Campaign> {
    let talk = jobs >= TALKATIVE && when != When::Never;
    let start = Instant::now();
    if talk {
        eprintln!("expanding {jobs} jobs of {} ...", path.display());
    }
    let campaign = Campaign::parse(&path.display().to_string(), text)?;
    if talk {
        eprintln!("expanded in {:.1} s; submitting", start.elapsed().as_secs_f64());
    }
    Ok(campaign)
}

/// The progress callback of a submission: a line every `queue::SUBMIT_PROGRESS_EVERY` jobs
/// when the campaign is large.
pub fn submit_progress(jobs: usize, when: When) -> impl Fn(usize) + Send + Sync {
    let talk = jobs >= TALKATIVE && when != When::Never;
    let start = Instant::now();
    move |done: usize| {
        if talk {
            eprintln!("submitted {done} of {jobs} jobs ({:.0} s)", start.elapsed().as_secs_f64());
        }
    }
}

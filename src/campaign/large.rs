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

/// From this many bytes of frames a campaign keeping them in the store file is told of
/// `settle frames --to files`.
pub const FRAMES_IN_FILES_FROM: f64 = 2e9;

/// The bytes of frames a campaign's jobs will store: 24 bytes a node at every
/// `snapshot_dt` of simulated time and at the end.
pub fn frame_bytes(campaign: &Campaign) -> f64 {
    if campaign.snapshot_dt <= 0.0 {
        return 0.0;
    }
    campaign
        .jobs
        .iter()
        .map(|j| {
            // every snapshot_dt from t = 0 and the last sample, at most one a sample
            let count = |dt: f64| {
                let spaced = (j.spec.run.t_end / dt).floor();
                spaced + 1.0 + if spaced * dt < j.spec.run.t_end { 1.0 } else { 0.0 }
            };
            let frames = count(campaign.snapshot_dt).min(count(j.spec.run.sample_dt));
            frames * 24.0 * (j.spec.sheet.n * j.spec.sheet.n) as f64
        })
        .sum()
}

/// A note when a campaign's frames would make the store file large while the store keeps
/// them in it (queue::frames), or None.
pub async fn frames_note(store: &queue::Store, campaign: &Campaign) -> Result<Option<String>> {
    let bytes = frame_bytes(campaign);
    if bytes < FRAMES_IN_FILES_FROM || store.frames_dir().await?.is_some() {
        return Ok(None);
    }
    let (what, how) = match store.backend() {
        queue::Backend::Sqlite => {
            ("the store file", format!("`settle frames --db {} --to files`", store.path()))
        }
        queue::Backend::Postgres => (
            "the database",
            "`settle frames --db URL --to files --dir DIR` (a folder every worker reaches)".to_string(),
        ),
    };
    Ok(Some(format!(
        "note: the frames of campaign {} will take about {:.0} GB in {what}; {how} keeps them in files beside it (docs/store-and-clusters.md)",
        campaign.file.name,
        bytes / 1e9,
    )))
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

#[cfg(test)]
mod tests {
    use super::*;

    /// 61 frames of 625 nodes a job at t_end = 600 and snapshot_dt = 10 (t = 0, 10, ...,
    /// 600), one more where t_end is not a multiple, none without frames.
    #[test]
    fn a_campaign_s_frames_are_counted_as_its_runs_store_them() {
        let text = |t_end: f64, dt: f64| {
            format!("name = \"f\"\n[base.sheet]\nn = 25\n[base.wall]\nd0 = 1.5\n[axes]\ne_g = [1.0, 8.0]\n[run]\nt_end = {t_end}\nsample_dt = 1.0\nsnapshot_dt = {dt}\n")
        };
        let bytes = |t_end, dt| frame_bytes(&Campaign::parse("f.toml", &text(t_end, dt)).unwrap());
        assert_eq!(bytes(600.0, 10.0), 2.0 * 61.0 * 24.0 * 625.0);
        assert_eq!(bytes(605.0, 10.0), 2.0 * 62.0 * 24.0 * 625.0);
        assert_eq!(bytes(600.0, 0.0), 0.0);
        // snapshots closer than the samples: one a sample (601 at sample_dt = 1)
        assert_eq!(bytes(600.0, 0.5), 2.0 * 601.0 * 24.0 * 625.0);
    }
}

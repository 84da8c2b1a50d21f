//! `settle report`: one self-contained HTML file of a campaign, for any browser and offline
//! (no script, no CDN, no server; figures inline as SVG, pictures as PNG data): progress and
//! cost, the phase table whose cells link to the runs, the campaign's figures and atlas,
//! a line per job, and a section per job (with its series, label and evidence, shapes
//! over time, attempts and provenance) for every job of a campaign of up to `--sections`
//! jobs, or for that many of the most telling ones of a larger campaign (failed,
//! numerical, undetermined, then the slowest), so that the file stays readable at 10^5
//! jobs. A campaign still running gives a report marked partial.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use base64::Engine as _;
use classify::Phase;
use queue::{JobBrief, JobState, Store};

use crate::db::{open_read_only, runtime, write_atomic};
use study::{fmt, CampaignView, Labelled};

pub(crate) mod job;
pub(crate) mod map;
pub(crate) mod paged;
mod table;
use job::job_section;

/// `settle report`.
#[derive(clap::Args)]
pub struct ReportArgs {
    /// The campaign (its name in the database).
    pub campaign: String,
    #[command(flatten)]
    pub db: crate::db::DbArg,
    /// The HTML file to write (default: report-CAMPAIGN.html); for a paged report the
    /// folder (default: report-CAMPAIGN/).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write the paged report (a folder: index.html, a page per cell of the phase table,
    /// the sections ten a page) whatever the campaign's size; campaigns of 10,000 jobs or
    /// more always get it.
    #[arg(long)]
    pub paged: bool,
    /// Shapes over time shown per job (frames evenly spread, the last always among them).
    #[arg(long, default_value_t = 5)]
    pub shapes: usize,
    /// Jobs given a full section: every job of a campaign of up to this many; otherwise
    /// this many of the most telling (failed, numerical, undetermined first, then the
    /// slowest). Every job keeps its line in the table of runs.
    #[arg(long, default_value_t = job::SECTIONS)]
    pub sections: usize,
}

pub fn run(args: ReportArgs) -> Result<ExitCode> {
    runtime()?.block_on(async {
        let store = open_read_only(&args.db).await?;
        crate::db::known_campaign(&store, Some(&args.campaign)).await?;
        let record = store.campaign_record(&args.campaign).await?;
        let members = match &record {
            Some(c) => store.member_count(c.id).await?,
            None => 0,
        };
        if let Some(c) = record.filter(|_| args.paged || members >= paged::PAGED_JOBS) {
            // the figures from the labels folded a page at a time (no view of them held)
            let shell = CampaignView::shell(&args.campaign, store.campaign(&args.campaign).await?);
            let drawn = Drawn::of(&store, &shell, false).await?;
            let out = args.out.clone().unwrap_or_else(|| PathBuf::from(format!("report-{}", args.campaign)));
            let summary = paged::write_paged(
                &store,
                &args.campaign,
                c.id,
                members as usize,
                &drawn,
                &out,
                (args.shapes, args.sections),
            )
            .await?;
            store.close().await;
            println!("{} ({summary})", out.join("index.html").display());
            return Ok(ExitCode::SUCCESS);
        }
        let out = args.out.clone().unwrap_or_else(|| PathBuf::from(format!("report-{}.html", args.campaign)));
        // a campaign small enough for the atlas is read whole (the atlas draws every final
        // shape); a larger one without its results, each section reading its own (the atlas
        // is embedded up to ATLAS_CELLS shapes: 960 made an 18 MB picture)
        let small = members <= ATLAS_CELLS as i64;
        let view = if small {
            CampaignView::load(&store, &args.campaign).await?
        } else {
            CampaignView::load_lean(&store, &args.campaign).await?
        };
        let drawn = Drawn::of(&store, &view, small).await?;
        let summary = write(&store, &view, &drawn, &out, args.shapes, args.sections).await?;
        store.close().await;
        println!("{} ({summary})", out.display());
        Ok(ExitCode::SUCCESS)
    })
}

/// Escapes text for HTML.
pub(crate) fn esc(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            _ => o.push(c),
        }
    }
    o
}

/// A PNG as an `<img>` of inline data.
fn img(png: &[u8], alt: &str, class: &str) -> String {
    format!(
        "<img class=\"{class}\" alt=\"{}\" src=\"data:image/png;base64,{}\">",
        esc(alt),
        base64::engine::general_purpose::STANDARD.encode(png)
    )
}

/// The label's colour, as the figures draw it.
pub(crate) fn colour(p: Phase) -> String {
    crate::plot::phase_hex(p)
}

/// The swept parameters as `k = v, ...`.
pub(crate) fn params_text(p: &queue::Params) -> String {
    p.iter().map(|(k, v)| format!("{k} = {}", fmt(*v))).collect::<Vec<_>>().join(", ")
}

/// `settle run` writes the report at its end only for campaigns of at most this many
/// jobs (the report has a section per job: 20,000 jobs took 276 s and wrote 243 MB).
pub const RUN_REPORT_MAX_JOBS: usize = 2000;

/// Whether a job ran to its end (done, or failed for good); a cancelled job did not.
fn finished(s: JobState) -> bool {
    matches!(s, JobState::Done | JobState::Failed)
}

/// A campaign's figures and atlas, drawn once for the files and the report alike.
pub struct Drawn {
    /// `settle plot`'s figures.
    pub figures: Vec<crate::plot::Figure>,
    /// The atlas's SVG text and the number of shapes in it (none before any label).
    pub atlas: Option<(String, usize)>,
    /// The phase boundaries' section, for a campaign of `settle map`.
    pub map: Option<String>,
    /// The atlas as a PNG, rendered once for its file and the report alike.
    atlas_png: std::sync::OnceLock<Vec<u8>>,
}

impl Drawn {
    /// The atlas as a PNG (rendered at the first call), if there is an atlas.
    pub fn atlas_png(&self) -> Result<Option<&[u8]>> {
        let Some((svg, _)) = &self.atlas else { return Ok(None) };
        if let Some(png) = self.atlas_png.get() {
            return Ok(Some(png));
        }
        let png = crate::plot::png_bytes(svg.as_bytes())?;
        Ok(Some(self.atlas_png.get_or_init(|| png)))
    }

    /// Draws the figures and, when `atlas`, the atlas of a view.
    pub async fn of(store: &Store, view: &CampaignView, atlas: bool) -> Result<Drawn> {
        // a view's labels when it holds them (`settle run` reads each label once), else
        // the campaign's folded a page at a time
        let digest = if view.labels().is_empty() {
            crate::plot::Digest::read(store, view.name.as_deref()).await?
        } else {
            crate::plot::Digest::of(view.labels())
        };
        let figures = crate::plot::figure_svgs(store, &digest).await?;
        let atlas = if view.labels().is_empty() || !atlas {
            None
        } else {
            Some(crate::atlas::atlas_svg(store, view).await?)
        };
        let map = match (&view.name, &view.campaign) {
            (Some(name), Some(c)) if map::is_map(name) => {
                // a map's labels (as many as its budget of points) for its boundaries
                let read;
                let labels = if view.labels().is_empty() {
                    read = CampaignView::load_labels(store, Some(name)).await?;
                    read.labels()
                } else {
                    view.labels()
                };
                match map::stored_map(name, &c.file, &c.definition, labels) {
                    Some((map, slices)) => Some(map::map_html(name, &map, &slices)?),
                    None => None,
                }
            }
            _ => None,
        };
        Ok(Drawn { figures, atlas, map, atlas_png: std::sync::OnceLock::new() })
    }
}

/// Writes the report of a campaign's view to `out` (through a temporary name), with its
/// figures and atlas as drawn; returns a line that says what it holds.
pub async fn write(
    store: &Store,
    view: &CampaignView,
    drawn: &Drawn,
    out: &Path,
    shapes: usize,
    sections: usize,
) -> Result<String> {
    let campaign = view.name.as_deref().unwrap_or("");
    if out.is_dir() {
        anyhow::bail!(
            "{} is a folder: give --out a file name, such as {}/report.html",
            out.display(),
            out.display()
        );
    }
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let jobs = &view.jobs;
    let labels = view.labels();
    let by_job: BTreeMap<i64, &Labelled> = labels.iter().map(|l| (l.job, l)).collect();
    let stored = &view.campaign;
    let (lines, progressed) = job::lines(store, campaign).await?;
    let chosen = job::chosen(store, campaign, jobs.len(), sections).await?;
    let done = jobs.iter().filter(|j| finished(j.state)).count();
    let cancelled = jobs.iter().filter(|j| j.state == JobState::Cancelled).count();
    let partial = done + cancelled < jobs.len();

    let mut h = String::new();
    h.push_str("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">");
    let _ = write!(h, "<title>settle report: {}</title>", esc(campaign));
    h.push_str(STYLE);
    h.push_str("</head><body>");
    let _ = write!(h, "<h1>Campaign <code>{}</code></h1>", esc(campaign));
    if let Some(c) = &stored {
        table::campaign_header(&mut h, c);
    }
    if partial {
        let _ = write!(
            h,
            "<p class=\"partial\" id=\"partial\">Partial: {done} of {} jobs finished. This report shows what is done so far; run it again when the campaign ends.</p>",
            jobs.len()
        );
    }
    progress(&mut h, jobs, progressed.as_ref());
    h.push_str("<h2 id=\"phase-table\">Phase table</h2>");
    table::phase_table(&mut h, jobs, &by_job, &chosen);
    if let Some(map) = &drawn.map {
        h.push_str(map);
    }
    figures(&mut h, drawn, labels.len())?;
    job::runs_table(&mut h, &lines, &by_job, &chosen, jobs.len());
    for j in jobs.iter().filter(|j| chosen.contains(&j.id)) {
        let attempts = store.attempts(j.id).await?;
        job_section(&mut h, store, view, j, by_job.get(&j.id).copied(), &attempts, (shapes, "#phase-table"))
            .await?;
    }
    h.push_str("</body></html>\n");
    write_atomic(out, &h)?;
    Ok(format!(
        "{} jobs, {done} finished, {}{} labelled{}",
        jobs.len(),
        if cancelled > 0 { format!("{cancelled} cancelled, ") } else { String::new() },
        labels.len(),
        if partial { "; partial" } else { "" }
    ))
}

pub(crate) const STYLE: &str = "<style>
body { font-family: sans-serif; margin: 1.5em 2.5em; color: #222; max-width: 1400px; }
h1 { font-size: 1.6em; } h2 { border-bottom: 1px solid #ccc; margin-top: 1.6em; }
table { border-collapse: collapse; margin: 0.6em 0; }
td, th { border: 1px solid #ccc; padding: 3px 8px; text-align: left; font-size: 0.92em; }
th { background: #f2f2f2; }
table.phase td { text-align: center; }
a.label { text-decoration: none; font-weight: bold; }
.partial { background: #fff3b0; border: 2px solid #e0b000; padding: 8px; font-weight: bold; }
section.job { border: 1px solid #ddd; padding: 0.4em 1em 1em; margin: 1em 0; }
section.job:target { background: #fff3b0; border: 3px solid #e0b000; }
.shapes { display: flex; flex-wrap: wrap; gap: 6px; }
.shapes figure { margin: 0; text-align: center; font-size: 0.85em; }
pre { background: #f6f6f6; padding: 6px; overflow-x: auto; font-size: 0.85em; }
.reason { font-size: 0.9em; }
</style>";

/// States, CPU used, and an estimate of what remains (from the store's totals: no job's
/// attempts are read for it).
fn progress(h: &mut String, jobs: &[JobBrief], totals: Option<&queue::CampaignProgress>) {
    h.push_str("<h2 id=\"progress\">Progress</h2><table><tr><th>state</th><th>jobs</th></tr>");
    for s in [JobState::Done, JobState::Running, JobState::Queued, JobState::Failed, JobState::Cancelled] {
        let n = jobs.iter().filter(|j| j.state == s).count();
        if n > 0 {
            let _ = write!(h, "<tr><td>{s}</td><td>{n}</td></tr>");
        }
    }
    h.push_str("</table>");
    // folds from +0.0: an empty f64 sum is -0.0, shown as "-0.000 CPU-hours"
    let (used, done_cpu) = totals.map_or((0.0, 0.0), |t| (t.cpu_s + 0.0, t.done_cpu_s + 0.0));
    let n_att: i64 = jobs.iter().map(|j| j.attempts).sum();
    let done: Vec<&JobBrief> = jobs.iter().filter(|j| j.state == JobState::Done).collect();
    let _ = write!(h, "<p>CPU used: {:.3} CPU-hours in {n_att} attempts.", used / 3600.0);
    if !done.is_empty() {
        let per_t = done_cpu / done.iter().map(|j| j.t_end).sum::<f64>();
        let left: f64 = jobs
            .iter()
            .filter(|j| matches!(j.state, JobState::Queued | JobState::Running))
            .map(|j| (j.t_end - j.progress_t).max(0.0) * per_t)
            .sum();
        if left == 0.0 {
            h.push_str(" Nothing remains.</p>");
            return;
        }
        let _ = write!(
            h,
            " Remaining: about {:.3} CPU-hours (the finished jobs' {:.3} CPU-s per unit of simulated time, times the simulated time left), {:.2} hours on two cores.",
            left / 3600.0,
            per_t,
            left / 7200.0
        );
    }
    h.push_str("</p>");
}

/// The most final shapes the report's atlas shows.
pub(crate) const ATLAS_CELLS: usize = 240;

/// The campaign's figures (`settle plot`'s, inline) and its atlas.
pub(crate) fn figures(h: &mut String, d: &Drawn, labelled: usize) -> Result<()> {
    h.push_str("<h2 id=\"figures\">Figures</h2>");
    if labelled == 0 {
        h.push_str("<p>None yet: no run is labelled.</p>");
        return Ok(());
    }
    for (_, svg) in &d.figures {
        let body = svg.find("<svg").map(|i| &svg[i..]).unwrap_or(svg);
        let _ = write!(h, "<figure>{body}</figure>");
    }
    let Some((_, drawn)) = d.atlas.as_ref().filter(|a| a.1 <= ATLAS_CELLS) else {
        let _ = write!(
            h,
            "<p id=\"atlas\">The atlas of final shapes is not embedded for {labelled} labelled runs (at most {ATLAS_CELLS}): <code>settle atlas</code> draws it as a file.</p>"
        );
        return Ok(());
    };
    let _ = write!(
        h,
        "<h3 id=\"atlas\">Atlas ({drawn} final shapes)</h3>{}",
        img(d.atlas_png()?.unwrap_or_default(), "atlas of final shapes", "atlas")
    );
    Ok(())
}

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
use study::{fmt, CampaignView, GridKey, Labelled};

pub(crate) mod job;
pub(crate) mod map;
use job::job_section;

/// `settle report`.
#[derive(clap::Args)]
pub struct ReportArgs {
    /// The campaign (its name in the database).
    pub campaign: String,
    #[command(flatten)]
    pub db: crate::db::DbArg,
    /// The HTML file to write (default: report-CAMPAIGN.html).
    #[arg(long)]
    pub out: Option<PathBuf>,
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
        let out = args.out.clone().unwrap_or_else(|| PathBuf::from(format!("report-{}.html", args.campaign)));
        // a campaign small enough for the atlas is read whole (the atlas draws every final
        // shape); a larger one without its results, each section reading its own (the atlas
        // is embedded up to ATLAS_CELLS shapes: 960 made an 18 MB picture)
        let small = match store.campaign_record(&args.campaign).await? {
            Some(c) => store.member_count(c.id).await? <= ATLAS_CELLS as i64,
            None => true,
        };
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
fn colour(p: Phase) -> String {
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
}

impl Drawn {
    /// Draws the figures and, when `atlas`, the atlas of a view.
    pub async fn of(store: &Store, view: &CampaignView, atlas: bool) -> Result<Drawn> {
        let figures = crate::plot::figure_svgs(store, view).await?;
        let atlas = if view.labels().is_empty() || !atlas {
            None
        } else {
            Some(crate::atlas::atlas_svg(store, view).await?)
        };
        let map = match (&view.name, &view.campaign) {
            (Some(name), Some(c)) => match map::stored_map(name, &c.file, &c.definition, view.labels()) {
                Some((map, slices)) => Some(map::map_html(name, &map, &slices)?),
                None => None,
            },
            _ => None,
        };
        Ok(Drawn { figures, atlas, map })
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
        campaign_header(&mut h, c);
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
    phase_table(&mut h, jobs, &by_job, &chosen);
    if let Some(map) = &drawn.map {
        h.push_str(map);
    }
    figures(&mut h, drawn, labels.len())?;
    job::runs_table(&mut h, &lines, &by_job, &chosen, jobs.len());
    for j in jobs.iter().filter(|j| chosen.contains(&j.id)) {
        let attempts = store.attempts(j.id).await?;
        job_section(&mut h, store, view, j, by_job.get(&j.id).copied(), &attempts, shapes).await?;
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

/// The campaign itself, at the top: its file and description, the base scene's mesh,
/// Ca, kappa l_min, t_end, tol and integrator, what it sweeps, and which code wrote the
/// report (each attempt's own code is in its job's section).
fn campaign_header(h: &mut String, c: &queue::StoredCampaign) {
    let code = crate::build_info::code();
    let _ = write!(
        h,
        "<p id=\"campaign\">From <code>{}</code>. Report by settle {} (commit <code>{}</code>{}).</p>",
        esc(&c.file),
        code.version,
        esc(&code.commit),
        if code.dirty { ", with uncommitted changes" } else { "" }
    );
    let Ok(file) = toml::from_str::<sweep::CampaignFile>(&c.definition) else {
        return;
    };
    if !file.description.is_empty() {
        let _ = write!(h, "<p><i>{}</i></p>", esc(&file.description));
    }
    if let Ok(base) = file.base_scene() {
        let wall = match &base.wall {
            Some(w) => format!(
                "a wall (alpha = {} deg, d0 = {}, d_lim = {})",
                fmt(w.alpha_deg),
                fmt(w.d0),
                fmt(w.d_lim)
            ),
            None => "free space".into(),
        };
        let _ = write!(
            h,
            "<p>Base scene: n = {} nodes a side, E_G = {}, Ca = {}, kappa l_min = {}, {wall}; t_end = {}, integrator {}, tol = {}.</p>",
            base.sheet.n,
            fmt(base.sheet.e_g),
            fmt(base.sheet.ca),
            fmt(base.sheet.kappa_lmin),
            fmt(base.run.t_end),
            base.run.integrator.name(),
            fmt(base.run.tol),
        );
    }
    let swept: Vec<String> = file
        .axes
        .iter()
        .map(|(k, v)| match v.as_array() {
            Some(a) => format!("{k} ({} values)", a.len()),
            None => format!("{k} (a range)"),
        })
        .collect();
    if !swept.is_empty() {
        let _ = write!(
            h,
            "<p>Swept: {}{}.</p>",
            esc(&swept.join(", ")),
            if file.points.is_empty() {
                String::new()
            } else {
                format!("; and {} single points", file.points.len())
            }
        );
    }
}

const STYLE: &str = "<style>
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

/// The phase table: a row per E_G (largest first), a column per value of the other swept
/// parameters; each cell links to its runs' sections.
fn phase_table(
    h: &mut String,
    jobs: &[JobBrief],
    labels: &BTreeMap<i64, &Labelled>,
    chosen: &std::collections::BTreeSet<i64>,
) {
    let anchor = |id: i64| if chosen.contains(&id) { format!("job-{id}") } else { format!("run-{id}") };
    let key = GridKey::of;
    let e_g = |j: &JobBrief| j.params.get(sweep::axis::E_G).copied();
    let col_of = |j: &JobBrief| -> Vec<(String, GridKey)> {
        j.params
            .iter()
            .filter(|(k, _)| k.as_str() != sweep::axis::E_G)
            .map(|(k, v)| (k.clone(), key(*v)))
            .collect()
    };
    let mut rows: Vec<GridKey> = jobs.iter().filter_map(e_g).map(key).collect();
    rows.sort_unstable();
    rows.dedup();
    rows.reverse();
    let mut cols: Vec<Vec<(String, GridKey)>> = jobs.iter().map(col_of).collect();
    cols.sort();
    cols.dedup();
    // the columns' heads name the parameters that vary between them; the rest is said once
    let varies = |k: &str| {
        cols.iter()
            .map(|c| c.iter().find(|(n, _)| n == k).map(|x| x.1))
            .collect::<std::collections::BTreeSet<_>>()
            .len()
            > 1
    };
    let fixed: Vec<String> = cols
        .first()
        .map(|c| c.iter().filter(|(k, _)| !varies(k)).map(|(k, v)| format!("{k} = {v}")).collect())
        .unwrap_or_default();
    if !fixed.is_empty() {
        let _ = write!(h, "<p>In every run: {}.</p>", esc(&fixed.join(", ")));
    }
    h.push_str("<table class=\"phase\"><tr><th>E_G</th>");
    for c in &cols {
        let head: Vec<String> =
            c.iter().filter(|(k, _)| varies(k)).map(|(k, v)| format!("{k} = {v}")).collect();
        let _ = write!(h, "<th>{}</th>", esc(&head.join(", ")));
    }
    h.push_str("</tr>");
    let rows: Vec<Option<GridKey>> =
        if rows.is_empty() { vec![None] } else { rows.into_iter().map(Some).collect() };
    // each job's cell computed once (a filter per cell was cells x jobs: 107 s at 10^4 jobs)
    let mut cells: BTreeMap<(Option<GridKey>, study::grid::Coord), Vec<&JobBrief>> = BTreeMap::new();
    for j in jobs {
        cells.entry((e_g(j).map(key), col_of(j))).or_default().push(j);
    }
    for r in &rows {
        let _ = write!(h, "<tr><th>{}</th>", r.map(|v| v.to_string()).unwrap_or_else(|| "-".into()));
        for c in &cols {
            h.push_str("<td>");
            let cell: &[&JobBrief] = cells.get(&(*r, c.clone())).map_or(&[], Vec::as_slice);
            let links: Vec<String> = cell
                .iter()
                .map(|j| match labels.get(&j.id) {
                    Some(l) => format!(
                        "<a class=\"label\" href=\"#{}\" style=\"color:{}\" title=\"job {}{}\">{}{}</a>{}",
                        anchor(j.id),
                        colour(l.phase),
                        j.id,
                        if l.under_resolved() { ": under-resolved" } else { "" },
                        l.phase,
                        if l.under_resolved() { " ‡" } else { "" },
                        cell_metric(l)
                    ),
                    None => format!("<a href=\"#{}\" title=\"job {}\">({})</a>", anchor(j.id), j.id, j.state),
                })
                .collect();
            h.push_str(&links.join(" "));
            h.push_str("</td>");
        }
        h.push_str("</tr>");
    }
    h.push_str("</table>");
    if labels.values().any(|l| l.under_resolved()) {
        let _ = write!(
            h,
            "<p>‡ under-resolved: the run's smallest gap to the wall over its final window is below {} node spacings (docs/VALIDATION.md).</p>",
            study::fmt(classify::threshold::RESOLVED_GAP_LMIN)
        );
    }
}

/// A label's number in its phase-table cell: d_s of a slide, d of a trapped run, k of an
/// escape (over the final window; over t = 100..300 too where the run covers it).
fn cell_metric(l: &Labelled) -> String {
    use classify::metric;
    let v = |name| l.metric(name).map(|v| study::labels::sig(v, 3));
    let text = match l.phase {
        Phase::Sliding => v(metric::D_S).map(|d| format!("d_s = {d}")),
        Phase::Trapped => v(metric::D_TRAP).map(|d| format!("d = {d}")),
        Phase::Escaping => v(metric::K).map(|k| match v(metric::K_100_300) {
            Some(k2) => format!("k = {k} (final window), {k2} (t = 100..300)"),
            None => format!("k = {k} (final window)"),
        }),
        _ => None,
    };
    text.map(|t| format!(" <small>({})</small>", esc(&t))).unwrap_or_default()
}

/// The most final shapes the report's atlas shows.
pub(crate) const ATLAS_CELLS: usize = 240;

/// The campaign's figures (`settle plot`'s, inline) and its atlas.
fn figures(h: &mut String, d: &Drawn, labelled: usize) -> Result<()> {
    h.push_str("<h2 id=\"figures\">Figures</h2>");
    if labelled == 0 {
        h.push_str("<p>None yet: no run is labelled.</p>");
        return Ok(());
    }
    for (_, svg) in &d.figures {
        let body = svg.find("<svg").map(|i| &svg[i..]).unwrap_or(svg);
        let _ = write!(h, "<figure>{body}</figure>");
    }
    let Some((atlas, drawn)) = d.atlas.as_ref().filter(|a| a.1 <= ATLAS_CELLS) else {
        let _ = write!(
            h,
            "<p id=\"atlas\">The atlas of final shapes is not embedded for {labelled} labelled runs (at most {ATLAS_CELLS}): <code>settle atlas</code> draws it as a file.</p>"
        );
        return Ok(());
    };
    let _ = write!(
        h,
        "<h3 id=\"atlas\">Atlas ({drawn} final shapes)</h3>{}",
        img(&crate::plot::png_bytes(atlas.as_bytes())?, "atlas of final shapes", "atlas")
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::cell_metric;
    use classify::Phase;

    fn label(phase: Phase, metrics: serde_json::Value) -> study::Labelled {
        study::Labelled { job: 1, params: Default::default(), phase, metrics }
    }

    /// The phase table's numbers: d_s of a slide, d of a trap, k of an escape with its
    /// window named; nothing for the others.
    #[test]
    fn a_phase_cell_shows_its_label_s_number_and_says_which_k() {
        assert_eq!(
            cell_metric(&label(Phase::Sliding, serde_json::json!({"d_s": 0.47361}))),
            " <small>(d_s = 0.474)</small>"
        );
        assert_eq!(
            cell_metric(&label(Phase::Trapped, serde_json::json!({"d_trap": 1.2}))),
            " <small>(d = 1.2)</small>"
        );
        assert_eq!(
            cell_metric(&label(Phase::Escaping, serde_json::json!({"k": 0.558, "k_100_300": 0.87}))),
            " <small>(k = 0.558 (final window), 0.87 (t = 100..300))</small>"
        );
        assert_eq!(
            cell_metric(&label(Phase::Escaping, serde_json::json!({"k": 0.5}))),
            " <small>(k = 0.5 (final window))</small>"
        );
        assert_eq!(cell_metric(&label(Phase::Depositing, serde_json::json!({"d_s": 0.1}))), "");
    }
}

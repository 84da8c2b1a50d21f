//! The paged report of a large campaign (`settle report` of [`PAGED_JOBS`] jobs or more, or
//! `--paged`): a folder, `index.html` (the campaign, its progress, the phase table by E_G and
//! one more swept axis with each cell's label counts, the figures, the sections' pages), a
//! page per cell of that table (`cells/`, its jobs' lines) and a page per
//! [`SECTIONS_PER_PAGE`] sections (`sections/`). Written a cell at a time from the store:
//! memory holds the cells' job ids (8 bytes a job) and one cell's lines and labels, never
//! every job's lines or labels (the figures fold the labels a page at a time,
//! `plot::Digest`).

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};
use classify::Phase;
use queue::{JobBrief, JobLine, JobState, Store};
use study::{CampaignView, GridKey, Labelled};

use super::job::{job_section, runs_rows};
use super::{colour, esc, Drawn, STYLE};
use crate::db::write_atomic;

/// A campaign of this many jobs or more gets the paged report (`--paged` asks for it at any
/// size): one file with a line per job was 10.7 MB at 10^4 jobs.
pub const PAGED_JOBS: i64 = 10_000;

/// Sections a page of `sections/`.
pub const SECTIONS_PER_PAGE: usize = 10;

/// Jobs read from the store at a time within a cell.
const CHUNK: usize = 1000;

/// A cell of the index's table: (row value, column value).
type CellKey = (Option<GridKey>, Option<GridKey>);

/// What a cell holds, counted while its page is written.
#[derive(Default)]
struct Tally {
    jobs: usize,
    phases: BTreeMap<Phase, usize>,
    under_resolved: usize,
    file: String,
}

/// The campaign's progress, summed over the cells' lines.
#[derive(Default)]
struct Totals {
    states: BTreeMap<String, usize>,
    attempts: i64,
    done_t: f64,
    left_t: f64,
    jobs: usize,
    finished: usize,
}

impl Totals {
    fn add(&mut self, j: &JobLine) {
        *self.states.entry(j.state.to_string()).or_default() += 1;
        self.attempts += j.attempts;
        self.jobs += 1;
        match j.state {
            JobState::Done => {
                self.done_t += j.t_end;
                self.finished += 1;
            }
            JobState::Failed | JobState::Cancelled => self.finished += 1,
            JobState::Queued | JobState::Running => self.left_t += (j.t_end - j.progress_t).max(0.0),
        }
    }
}

/// The two axes of the index's table: E_G (or the first swept parameter) as rows, the wall
/// tilt (or the next parameter) as columns; the others are listed on each cell's page.
fn axes(first: &queue::Params) -> (Option<String>, Option<String>) {
    let names: Vec<&String> = first.keys().collect();
    let row = names.iter().find(|k| k.as_str() == sweep::axis::E_G).or(names.first()).map(|k| k.to_string());
    let col = names
        .iter()
        .find(|k| k.as_str() == sweep::axis::ALPHA_DEG && Some(k.as_str()) != row.as_deref())
        .or_else(|| names.iter().find(|k| Some(k.as_str()) != row.as_deref()))
        .map(|k| k.to_string());
    (row, col)
}

/// A job's brief from its line (what a section shows of it).
fn brief(j: &JobLine) -> JobBrief {
    JobBrief {
        id: j.id,
        hash: j.hash.clone(),
        state: j.state,
        progress_t: j.progress_t,
        t_end: j.t_end,
        attempts: j.attempts,
        params: j.params.clone(),
    }
}

/// Writes the paged report of campaign `campaign` (store id `cid`, `n` jobs) into `dir`;
/// returns a line that says what it holds.
pub async fn write_paged(
    store: &Store,
    campaign: &str,
    cid: i64,
    n: usize,
    drawn: &Drawn,
    dir: &Path,
    (shapes, sections): (usize, usize),
) -> Result<String> {
    if dir.is_file() {
        anyhow::bail!(
            "{} is a file: the report of a campaign of {n} jobs is a folder (index.html and its pages); give --out a folder",
            dir.display()
        );
    }
    for sub in ["cells", "sections"] {
        let d = dir.join(sub);
        std::fs::create_dir_all(&d).with_context(|| format!("cannot create {}", d.display()))?;
    }
    let stored = store.campaign(campaign).await?;
    let first = store.job_page(cid, queue::JobOrder::Seq, 0, 1).await?;
    let (row, col) = first.first().map(|j| axes(&j.params)).unwrap_or((None, None));
    let names: Vec<&str> = row.iter().chain(col.iter()).map(String::as_str).collect();
    // the cells' job ids (8 bytes a job), read a page of jobs at a time in job order
    let mut grid: BTreeMap<CellKey, Vec<i64>> = BTreeMap::new();
    let mut after = i64::MIN;
    loop {
        let page = store.cells_after(cid, &names, after, CHUNK as i64).await?;
        let Some(last) = page.last().map(|c| c.job) else { break };
        for c in page {
            let v = |k: usize| c.values.get(k).copied().flatten().map(GridKey::of);
            let key = (row.as_ref().and_then(|_| v(0)), col.as_ref().and_then(|_| v(1)));
            grid.entry(key).or_default().push(c.job);
        }
        after = last;
    }
    let chosen = super::job::chosen(store, campaign, n, sections).await?;
    let page_of: BTreeMap<i64, usize> =
        chosen.iter().enumerate().map(|(k, id)| (*id, k / SECTIONS_PER_PAGE)).collect();
    let href = |id: i64| page_of.get(&id).map(|p| format!("../sections/{p}.html#job-{id}"));

    let rows: Vec<Option<GridKey>> =
        grid.keys().map(|k| k.0).collect::<BTreeSet<_>>().into_iter().rev().collect();
    let cols: Vec<Option<GridKey>> = grid.keys().map(|k| k.1).collect::<BTreeSet<_>>().into_iter().collect();
    let mut tallies: BTreeMap<CellKey, Tally> = BTreeMap::new();
    let mut totals = Totals::default();
    let axis_text = |name: &Option<String>, v: Option<GridKey>| match (name, v) {
        (Some(k), Some(v)) => format!("{k} = {v}"),
        (Some(k), None) => format!("{k} unset"),
        _ => String::new(),
    };
    for (key, ids) in &grid {
        let at = (
            rows.iter().position(|r| *r == key.0).unwrap_or(0),
            cols.iter().position(|c| *c == key.1).unwrap_or(0),
        );
        let title = [axis_text(&row, key.0), axis_text(&col, key.1)]
            .into_iter()
            .filter(|s| !s.is_empty())
            .collect::<Vec<_>>()
            .join(", ");
        let t = write_cell(store, (campaign, cid), (at, &title), ids, &mut totals, &href, dir).await?;
        tallies.insert(*key, t);
    }
    let pages = write_sections(store, campaign, cid, stored.clone(), &chosen, dir, shapes).await?;
    let progress = store.progress(Some(cid)).await?.into_iter().find(|p| p.id == cid);
    let mut h = page_head(campaign);
    let _ = write!(h, "<h1>Campaign <code>{}</code></h1>", esc(campaign));
    if let Some(c) = &stored {
        super::table::campaign_header(&mut h, c);
    }
    index_progress(&mut h, &totals, progress.as_ref());
    index_table(&mut h, (&row, &col), &rows, &cols, &tallies);
    if let Some(map) = &drawn.map {
        h.push_str(map);
    }
    let labelled: usize = tallies.values().map(|t| t.phases.values().sum::<usize>()).sum();
    super::figures(&mut h, drawn, labelled)?;
    index_sections(&mut h, &chosen, n);
    h.push_str("</body></html>\n");
    write_atomic(&dir.join("index.html"), &h)?;
    Ok(format!(
        "{n} jobs, {} finished, {labelled} labelled; {} cell pages, {pages} section pages{}",
        totals.finished,
        tallies.len(),
        if totals.finished < totals.jobs { "; partial" } else { "" }
    ))
}

/// Writes the page of the cell at (row, column) `at`, titled `title`, with the lines of its
/// jobs `ids` read a chunk at a time; adds them to `totals`; returns the cell's tally.
async fn write_cell(
    store: &Store,
    (campaign, cid): (&str, i64),
    (at, title): ((usize, usize), &str),
    ids: &[i64],
    totals: &mut Totals,
    href: &dyn Fn(i64) -> Option<String>,
    dir: &Path,
) -> Result<Tally> {
    let file = format!("r{}-c{}.html", at.0, at.1);
    let mut h = page_head(&format!("{campaign}: {title}"));
    let _ = write!(
        h,
        "<p><a href=\"../index.html#phase-table\">back to the index</a></p><h1>Campaign <code>{}</code>: {}</h1><p>{} jobs.</p>",
        esc(campaign),
        esc(title),
        ids.len()
    );
    let mut t = Tally { file: file.clone(), ..Tally::default() };
    for chunk in ids.chunks(CHUNK) {
        let lines = store.job_lines(cid, chunk).await?;
        let labels = study::labels::decode_all(
            store.labels_of_jobs(chunk, classify::CLASSIFIER_VERSION as i64).await?,
        )?;
        let by_job: BTreeMap<i64, &Labelled> = labels.iter().map(|l| (l.job, l)).collect();
        for j in &lines {
            totals.add(j);
        }
        t.jobs += lines.len();
        for l in &labels {
            *t.phases.entry(l.phase).or_default() += 1;
            t.under_resolved += usize::from(l.under_resolved());
        }
        runs_rows(&mut h, &lines, &by_job, href);
    }
    h.push_str("</body></html>\n");
    write_atomic(&dir.join("cells").join(&file), &h)?;
    Ok(t)
}

/// The head of a page, with the report's style.
fn page_head(title: &str) -> String {
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>settle report: {}</title>{STYLE}</head><body>",
        esc(title)
    )
}

/// The sections of the chosen jobs, [`SECTIONS_PER_PAGE`] a page; returns the pages.
async fn write_sections(
    store: &Store,
    campaign: &str,
    cid: i64,
    stored: Option<queue::StoredCampaign>,
    chosen: &BTreeSet<i64>,
    dir: &Path,
    shapes: usize,
) -> Result<usize> {
    let view = CampaignView::shell(campaign, stored);
    let ids: Vec<i64> = chosen.iter().copied().collect();
    for (p, page) in ids.chunks(SECTIONS_PER_PAGE).enumerate() {
        let lines = store.job_lines(cid, page).await?;
        let labels = study::labels::decode_all(
            store.labels_of_jobs(page, classify::CLASSIFIER_VERSION as i64).await?,
        )?;
        let by_job: BTreeMap<i64, &Labelled> = labels.iter().map(|l| (l.job, l)).collect();
        let mut h = page_head(&format!("{campaign}: sections {}", p + 1));
        let _ = write!(
            h,
            "<p><a href=\"../index.html#sections\">back to the index</a></p><h1>Campaign <code>{}</code>: sections, page {} of {}</h1>",
            esc(campaign),
            p + 1,
            ids.len().div_ceil(SECTIONS_PER_PAGE)
        );
        for j in &lines {
            let attempts = store.attempts(j.id).await?;
            let back = (shapes, "../index.html#phase-table");
            job_section(&mut h, store, &view, &brief(j), by_job.get(&j.id).copied(), &attempts, back).await?;
        }
        h.push_str("</body></html>\n");
        write_atomic(&dir.join("sections").join(format!("{p}.html")), &h)?;
    }
    Ok(ids.len().div_ceil(SECTIONS_PER_PAGE))
}

/// The index's progress: jobs by state, CPU used and what remains.
fn index_progress(h: &mut String, t: &Totals, p: Option<&queue::CampaignProgress>) {
    if t.finished < t.jobs {
        let _ = write!(
            h,
            "<p class=\"partial\" id=\"partial\">Partial: {} of {} jobs finished. This report shows what is done so far; run it again when the campaign ends.</p>",
            t.finished, t.jobs
        );
    }
    h.push_str("<h2 id=\"progress\">Progress</h2><table><tr><th>state</th><th>jobs</th></tr>");
    for (s, n) in &t.states {
        let _ = write!(h, "<tr><td>{}</td><td>{n}</td></tr>", esc(s));
    }
    h.push_str("</table>");
    let (used, done_cpu) = p.map_or((0.0, 0.0), |p| (p.cpu_s + 0.0, p.done_cpu_s + 0.0));
    let _ = write!(h, "<p>CPU used: {:.3} CPU-hours in {} attempts.", used / 3600.0, t.attempts);
    if t.done_t > 0.0 && t.left_t > 0.0 {
        let left = t.left_t * done_cpu / t.done_t;
        let _ = write!(
            h,
            " Remaining: about {:.3} CPU-hours (the finished jobs' CPU-s per unit of simulated time, times the simulated time left), {:.2} hours on two cores.",
            left / 3600.0,
            left / 7200.0
        );
    }
    h.push_str("</p>");
}

/// The index's phase table: a row per value of the first axis (largest first), a column per
/// value of the second, each cell its jobs' label counts, coloured by the most common label
/// and linked to the cell's page.
fn index_table(
    h: &mut String,
    (row, col): (&Option<String>, &Option<String>),
    rows: &[Option<GridKey>],
    cols: &[Option<GridKey>],
    tallies: &BTreeMap<CellKey, Tally>,
) {
    let name = |a: &Option<String>| a.clone().unwrap_or_else(|| "-".into());
    let _ = write!(
        h,
        "<h2 id=\"phase-table\">Phase table</h2><p>Rows {}, columns {}; each cell counts its jobs' labels (classifier version {}) over the other swept parameters and links to a page with a line per job. ‡: under-resolved near the wall.</p><table class=\"phase\"><tr><th>{}</th>",
        esc(&name(row)),
        esc(&name(col)),
        classify::CLASSIFIER_VERSION,
        esc(&name(row))
    );
    let show = |v: &Option<GridKey>| v.map(|v| v.to_string()).unwrap_or_else(|| "-".into());
    for c in cols {
        let _ = write!(h, "<th>{}</th>", esc(&show(c)));
    }
    h.push_str("</tr>");
    for r in rows {
        let _ = write!(h, "<tr><th>{}</th>", esc(&show(r)));
        for c in cols {
            let Some(t) = tallies.get(&(*r, *c)) else {
                h.push_str("<td></td>");
                continue;
            };
            let top = t.phases.iter().max_by_key(|(p, k)| (**k, std::cmp::Reverse(**p))).map(|(p, _)| *p);
            let counts: Vec<String> = t.phases.iter().map(|(p, k)| format!("{p} {k}")).collect();
            let unlabelled = t.jobs - t.phases.values().sum::<usize>();
            let mut text = counts.join(", ");
            if unlabelled > 0 {
                let _ = write!(text, "{}{unlabelled} not labelled", if text.is_empty() { "" } else { ", " });
            }
            if t.under_resolved > 0 {
                let _ = write!(text, " (‡ {})", t.under_resolved);
            }
            let _ = write!(
                h,
                "<td><a class=\"label\" href=\"cells/{}\" style=\"color:{}\">{}</a></td>",
                t.file,
                top.map(colour).unwrap_or_else(|| "#555".into()),
                esc(&text)
            );
        }
        h.push_str("</tr>");
    }
    h.push_str("</table>");
}

/// The list of the sections' pages and the jobs on each.
fn index_sections(h: &mut String, chosen: &BTreeSet<i64>, n: usize) {
    let _ = write!(
        h,
        "<h2 id=\"sections\">Sections</h2><p>{} of the {n} jobs have a section (the failed, numerical and undetermined ones first, then the slowest; <code>settle report --sections N</code> chooses how many, <code>settle serve</code> shows every job's page):</p><ul>",
        chosen.len()
    );
    let ids: Vec<i64> = chosen.iter().copied().collect();
    for (p, page) in ids.chunks(SECTIONS_PER_PAGE).enumerate() {
        let links: Vec<String> =
            page.iter().map(|id| format!("<a href=\"sections/{p}.html#job-{id}\">{id}</a>")).collect();
        let _ =
            write!(h, "<li><a href=\"sections/{p}.html\">page {}</a>: jobs {}</li>", p + 1, links.join(", "));
    }
    h.push_str("</ul>");
}

//! The dashboard's pages, as HTML made on the server.

use std::fmt::Write as _;

use queue::{CampaignProgress, JobOrder, JobState};
use serde::Deserialize;
use study::fmt;

use super::{not_found, App, Failure, PageQuery};
use crate::report::{esc, params_text};

/// The order of a campaign's table, as its URL names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub(crate) enum Order {
    /// The campaign's order.
    Seq,
    /// Most CPU first.
    Slowest,
    /// Failed, numerical and undetermined first.
    Worst,
}

impl Order {
    fn queue(self) -> JobOrder {
        match self {
            Order::Seq => JobOrder::Seq,
            Order::Slowest => JobOrder::Slowest,
            Order::Worst => JobOrder::Worst,
        }
    }

    fn name(self) -> &'static str {
        match self {
            Order::Seq => "seq",
            Order::Slowest => "slowest",
            Order::Worst => "worst",
        }
    }
}

/// The live pages' script: on each change the server announces, every element marked
/// `data-live` is fetched again and replaced.
pub(crate) const LIVE_JS: &str = r#"// settle serve: reload the parts of the page marked data-live when the store changes
(function () {
  var last = null;
  var es = new EventSource('/events');
  es.addEventListener('change', function (e) {
    if (last !== null && e.data !== last) {
      document.querySelectorAll('[data-live]').forEach(function (el) {
        fetch(el.getAttribute('data-live') + window.location.search, {credentials: 'same-origin'})
          .then(function (r) { return r.ok ? r.text() : null; })
          .then(function (t) { if (t !== null) { el.innerHTML = t; window.settleUpdates = (window.settleUpdates || 0) + 1; } });
      });
    }
    last = e.data;
  });
})();
"#;

const STYLE: &str = "body{font-family:sans-serif;margin:1.5em;max-width:1200px}table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #ccc;padding:2px 6px;font-size:13px;text-align:left}.bar{display:inline-block;height:12px}.error{color:#b00}nav a{margin-right:1em}.shapes{display:flex;flex-wrap:wrap;gap:8px}pre{background:#f6f6f6;padding:6px;font-size:12px;overflow:auto}";

/// A whole page around `body`.
pub(crate) fn shell(title: &str, body: &str) -> String {
    format!(
        "<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>{}</title><style>{STYLE}</style></head><body><nav><a href=\"/\">campaigns</a></nav>{body}<script src=\"/live.js\"></script></body></html>",
        esc(title)
    )
}

fn state_colour(s: JobState) -> &'static str {
    match s {
        JobState::Done => "#2a8a3a",
        JobState::Running => "#2f6fd0",
        JobState::Queued => "#bbbbbb",
        JobState::Failed => "#c0302a",
        JobState::Cancelled => "#777777",
    }
}

/// A campaign's progress: a bar by state, the counts, CPU time used and an estimate of
/// what is left, lost leases and failures.
fn progress_block(h: &mut String, c: &CampaignProgress) {
    let total = c.total().max(1) as f64;
    h.push_str("<div class=\"progress\" style=\"width:600px;border:1px solid #999\">");
    for (s, n) in &c.states {
        let _ = write!(
            h,
            "<span class=\"bar\" title=\"{s}: {n}\" style=\"width:{:.2}%;background:{}\"></span>",
            100.0 * *n as f64 / total,
            state_colour(*s)
        );
    }
    h.push_str("</div>");
    let counts: Vec<String> =
        c.states.iter().map(|(s, n)| format!("<span class=\"state-{s}\">{s} {n}</span>")).collect();
    let done = c.count(JobState::Done);
    let open = c.count(JobState::Queued) + c.count(JobState::Running);
    let left = if done > 0 {
        format!("about {:.2} CPU-hours left (the mean of the finished jobs, {:.1} CPU-s each, for the {open} open)", c.done_cpu_s / done as f64 * open as f64 / 3600.0, c.done_cpu_s / done as f64)
    } else {
        "CPU time left: no job finished yet to estimate it from".to_string()
    };
    let _ = write!(
        h,
        "<p><span class=\"total\">{} jobs</span>: {}; <span class=\"labelled\">{} labelled</span>. {:.2} CPU-hours used; {left}. Lost leases: {}.</p>",
        c.total(),
        counts.join(", "),
        c.labelled,
        c.cpu_s / 3600.0,
        c.lost
    );
    if !c.failures.is_empty() {
        h.push_str("<table><tr><th>failed jobs</th><th>error</th></tr>");
        for (e, n) in &c.failures {
            let _ = write!(h, "<tr><td>{n}</td><td>{}</td></tr>", esc(e));
        }
        h.push_str("</table>");
    }
}

/// Every campaign with its progress.
pub(crate) async fn index(app: &App) -> Result<String, Failure> {
    let mut h = String::from("<h1>Campaigns</h1>");
    let all = app.store.progress(None).await?;
    if all.is_empty() {
        h.push_str("<p>No campaign in this store yet.</p>");
    }
    for c in &all {
        let _ = write!(h, "<h2><a href=\"/campaigns/{}\">{}</a></h2>", c.id, esc(&c.name));
        progress_block(&mut h, c);
    }
    Ok(h)
}

async fn find(app: &App, id: i64) -> Result<CampaignProgress, Failure> {
    app.store
        .progress(Some(id))
        .await?
        .into_iter()
        .find(|c| c.id == id)
        .ok_or_else(|| not_found(format!("no campaign {id} in this store")))
}

/// A campaign's page: its live part, then the page of its jobs.
pub(crate) async fn campaign(app: &App, id: i64, q: &PageQuery) -> Result<String, Failure> {
    let (name, live) = live_of(app, id, q).await?;
    Ok(shell(&format!("settle: {name}"), &format!("<div data-live=\"/campaigns/{id}/live\">{live}</div>")))
}

/// What changes as workers write: progress, throughput, the phase diagram and the page of
/// jobs the URL asks for.
pub(crate) async fn campaign_live(app: &App, id: i64, q: &PageQuery) -> Result<String, Failure> {
    Ok(live_of(app, id, q).await?.1)
}

/// The campaign's name and live part, its reads made together (each on a connection of
/// its own).
async fn live_of(app: &App, id: i64, q: &PageQuery) -> Result<(String, String), Failure> {
    let members = app.store.member_count(id).await?;
    let order = q.order.unwrap_or(Order::Seq);
    let pages = ((members + app.page_size - 1) / app.page_size).max(1);
    let page = i64::from(q.page.unwrap_or(1)).clamp(1, pages);
    let (c, counts, cells, jobs) = tokio::try_join!(
        find(app, id),
        async { Ok::<_, Failure>(app.store.throughput(id, 30).await?) },
        super::labels::cells_of(app, id),
        async {
            Ok::<_, Failure>(
                app.store.job_page(id, order.queue(), (page - 1) * app.page_size, app.page_size).await?,
            )
        },
    )?;
    let mut h = format!("<h1>{}</h1>", esc(&c.name));
    progress_block(&mut h, &c);
    h.push_str(&super::svg::throughput(counts));
    h.push_str("<h2>Phase diagram</h2>");
    h.push_str(&super::svg::diagram(&cells));
    if c.name.contains(".map-") {
        h.push_str(&map_of(app, &c.name).await?);
    }
    let link = |p: i64, o: Order, text: &str| {
        format!("<a href=\"/campaigns/{id}?page={p}&amp;order={}\">{text}</a>", o.name())
    };
    let _ = write!(
        h,
        "<h2>Jobs</h2><p class=\"orders\">order: {} {} {}</p><p class=\"pager\">page <span class=\"page\">{page}</span> of {pages}: {} {} {} {}</p>",
        link(1, Order::Seq, "campaign order"),
        link(1, Order::Slowest, "slowest first"),
        link(1, Order::Worst, "worst first (failed, numerical, undetermined)"),
        link(1, order, "first"),
        link((page - 1).max(1), order, "previous"),
        link((page + 1).min(pages), order, "next"),
        link(pages, order, "last"),
    );
    h.push_str("<table class=\"jobs\"><tr><th>#</th><th>job</th><th>parameters</th><th>state</th><th>t</th><th>attempts</th><th>CPU s</th><th>label</th><th>error</th></tr>");
    for j in &jobs {
        let label = j.label.as_ref().map(|(l, v)| format!("{} (v{v})", esc(l))).unwrap_or_default();
        let _ = write!(
            h,
            "<tr><td>{}</td><td><a href=\"/jobs/{}\">{}</a></td><td>{}</td><td>{}</td><td>{} / {}</td><td>{}</td><td>{:.1}</td><td>{label}</td><td>{}</td></tr>",
            j.seq + 1,
            j.id,
            j.id,
            esc(&params_text(&j.params)),
            j.state,
            fmt(j.progress_t),
            fmt(j.t_end),
            j.attempts,
            j.cpu_s,
            esc(j.last_error.as_deref().unwrap_or(""))
        );
    }
    h.push_str("</table>");
    if jobs.is_empty() && order == Order::Worst {
        h.push_str("<p>No failed, numerical or undetermined job.</p>");
    }
    Ok((c.name, h))
}

/// The phase boundaries of a campaign of `settle map`, from its labels so far.
async fn map_of(app: &App, name: &str) -> Result<String, Failure> {
    let Some(c) = app.store.campaign(name).await? else { return Ok(String::new()) };
    let rows = app.store.labels(Some(name), classify::CLASSIFIER_VERSION as i64).await?;
    let labels = study::labels::decode_all(rows).map_err(anyhow::Error::from)?;
    match crate::report::map::stored_map(name, &c.file, &c.definition, &labels) {
        Some((map, slices)) => Ok(crate::report::map::map_html(name, &map, &slices)?),
        None => Ok(String::new()),
    }
}

/// A job's page: parameters, label with its evidence, series, shapes, attempts.
pub(crate) async fn job(app: &App, id: i64) -> Result<String, Failure> {
    let j = app.store.job_detail(id).await?.ok_or_else(|| not_found(format!("no job {id} in this store")))?;
    let mut h = format!(
        "<h1>Job {id}</h1><p>{}; campaign(s) {}; hash <code>{}</code>; <span class=\"state\">{}</span>, t = {} of {}, {} attempt(s) used.</p>",
        esc(&params_text(&j.params)),
        esc(&j.campaigns.join(", ")),
        esc(&j.hash[..j.hash.len().min(16)]),
        j.state,
        fmt(j.progress_t),
        fmt(j.t_end),
        j.attempts
    );
    if let Some(e) = &j.last_error {
        let _ = write!(h, "<p class=\"error\">last error: {}</p>", esc(e));
    }
    if let Some((status, kind, reason)) = &j.result {
        let _ = write!(
            h,
            "<p>Result: {} {} {}</p>",
            esc(status),
            esc(kind.as_deref().unwrap_or("")),
            esc(reason.as_deref().unwrap_or(""))
        );
    }
    match &j.label {
        Some((label, metrics, version)) => {
            let m: serde_json::Value = serde_json::from_str(metrics).unwrap_or_default();
            let reason = m.get("reason").and_then(|r| r.as_str()).unwrap_or("");
            let colour = label
                .parse::<classify::Phase>()
                .map(crate::plot::phase_hex)
                .unwrap_or_else(|_| "#000".into());
            let _ = write!(
                h,
                "<p>Label: <b class=\"label\" style=\"color:{colour}\">{}</b> (classifier version {version}). Why: {}</p>",
                esc(label),
                esc(reason)
            );
            if let Some(obj) = m.as_object() {
                h.push_str("<table class=\"metrics\"><tr><th>metric</th><th>value</th></tr>");
                for (k, v) in obj.iter().filter(|(k, _)| k.as_str() != "reason") {
                    let v = v.as_f64().map(|x| format!("{x:.6}")).unwrap_or_else(|| v.to_string());
                    let _ = write!(h, "<tr><td>{}</td><td>{}</td></tr>", esc(k), esc(&v));
                }
                h.push_str("</table>");
            }
        }
        None => h.push_str("<p>No label yet.</p>"),
    }
    let recs = runner::label::samples_of(&app.store, id).await.map_err(anyhow::Error::from)?;
    crate::report::job::series_part(&mut h, &recs)?;
    shapes(app, &mut h, id, &j.spec).await?;
    h.push_str("<h2>Attempts</h2>");
    let attempts = app.store.attempts(id).await?;
    crate::report::job::attempts_part(&mut h, &attempts);
    Ok(h)
}

/// The sheet at its stored frames (at most six, evenly spread, the last among them), as
/// inline SVG.
async fn shapes(app: &App, h: &mut String, id: i64, spec: &str) -> Result<(), Failure> {
    let frames = app.store.frames(id).await?;
    if frames.is_empty() {
        h.push_str(
            "<p>No frames stored yet (the campaign's snapshot_dt is 0, or the job has not stored one).</p>",
        );
        return Ok(());
    }
    let spec = runner::records::spec_of(spec).map_err(anyhow::Error::from)?;
    let scene = sheet_core::Scene::new(spec, sheet_core::Exec::serial()).map_err(anyhow::Error::from)?;
    let (n, m) = (frames.len(), frames.len().min(6));
    let pick: Vec<usize> = if m == 1 { vec![n - 1] } else { (0..m).map(|k| k * (n - 1) / (m - 1)).collect() };
    h.push_str("<h2>Shapes</h2><div class=\"shapes\">");
    for k in pick {
        let f = &frames[k];
        let (w, ht) = (170.0, 140.0);
        let _ = write!(h, "<figure class=\"frame\"><svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{ht}\" viewBox=\"0 0 {w} {ht}\"><rect width=\"100%\" height=\"100%\" fill=\"white\"/>");
        crate::render::thumbnail(h, &scene, &f.positions, (2.0, 2.0, w - 4.0, ht - 4.0));
        let _ = write!(h, "</svg><figcaption>t = {}</figcaption></figure>", fmt(f.t));
    }
    h.push_str("</div>");
    Ok(())
}

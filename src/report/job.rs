//! One job's section of the report.

use std::fmt::Write as _;

use anyhow::Result;
use plotters::prelude::*;
use queue::{AttemptRow, JobBrief, Store};
use sheet_core::Scene;
use study::{fmt, CampaignView, Labelled};

use super::{colour, esc, img, params_text};

/// A small line chart of one series.
fn chart(title: &str, xy: &[(f64, f64)]) -> Result<String> {
    let e = |err: &dyn std::fmt::Display| anyhow::anyhow!("report chart {title}: {err}");
    let pts: Vec<(f64, f64)> = xy.iter().copied().filter(|p| p.0.is_finite() && p.1.is_finite()).collect();
    let mut s = String::new();
    if pts.len() < 2 {
        return Ok(s);
    }
    let (x0, x1) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, p| (a.0.min(p.0), a.1.max(p.0)));
    let (y0, y1) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, p| (a.0.min(p.1), a.1.max(p.1)));
    let pad = 0.08 * (y1 - y0).max(1e-6 * y1.abs().max(1e-9));
    {
        let root = SVGBackend::with_string(&mut s, (330, 220)).into_drawing_area();
        root.fill(&WHITE).map_err(|x| e(&x))?;
        let mut c = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 15))
            .margin(6)
            .margin_right(18)
            .x_label_area_size(28)
            .y_label_area_size(52)
            .build_cartesian_2d(x0..x1.max(x0 + 1e-9), (y0 - pad)..(y1 + pad))
            .map_err(|x| e(&x))?;
        c.configure_mesh()
            .disable_mesh()
            .x_desc("t")
            .label_style(("sans-serif", 11))
            .draw()
            .map_err(|x| e(&x))?;
        c.draw_series(LineSeries::new(pts, BLUE.stroke_width(2))).map_err(|x| e(&x))?;
        root.present().map_err(|x| e(&x))?;
    }
    Ok(s)
}

/// One job's section: its identity, label and evidence, series, shapes over time,
/// attempts and provenance; `table` is the link back to the phase table.
pub(super) async fn job_section(
    h: &mut String,
    store: &Store,
    view: &CampaignView,
    j: &JobBrief,
    label: Option<&Labelled>,
    attempts: &[AttemptRow],
    (shapes, table): (usize, &str),
) -> Result<()> {
    let _ = write!(
        h,
        "<section class=\"job\" id=\"job-{}\"><h3>Job {}: {}</h3><p>hash <code>{}</code>; {}, t = {} of {}, {} attempt(s) used. <a href=\"{table}\">back to the table</a></p>",
        j.id,
        j.id,
        esc(&params_text(&j.params)),
        esc(&j.hash[..j.hash.len().min(16)]),
        j.state,
        fmt(j.progress_t),
        fmt(j.t_end),
        j.attempts
    );
    label_part(h, label);
    let recs = view.samples(store, j.id).await?;
    series_part(h, &recs)?;
    shapes_part(h, store, view, j, shapes).await?;
    attempts_part(h, attempts);
    h.push_str("</section>");
    Ok(())
}

/// The label, its reason and its metrics.
fn label_part(h: &mut String, label: Option<&Labelled>) {
    if let Some(l) = label {
        let reason = l.reason();
        let _ = write!(
            h,
            "<p>Label: <b style=\"color:{}\">{}</b> (classifier version {}). <span class=\"reason\">Why: {}</span></p>",
            colour(l.phase),
            l.phase,
            classify::CLASSIFIER_VERSION,
            esc(reason)
        );
        if let serde_json::Value::Object(m) = l.metrics.to_value() {
            h.push_str("<table><tr><th>metric</th><th>value</th></tr>");
            for (k, v) in m.iter().filter(|(k, _)| k.as_str() != "reason") {
                let v = v.as_f64().map(|x| format!("{x:.6}")).unwrap_or_else(|| v.to_string());
                let _ = write!(h, "<tr><td>{}</td><td>{}</td></tr>", esc(k), esc(&v));
            }
            h.push_str("</table>");
        }
    } else {
        h.push_str("<p>No label yet.</p>");
    }
}

/// Charts of d(t), v_sed(t) and B(t).
pub(crate) fn series_part(h: &mut String, recs: &[runner::SampleRecord]) -> Result<()> {
    if !recs.is_empty() {
        h.push_str("<div class=\"shapes\">");
        let d: Vec<(f64, f64)> = recs.iter().filter_map(|r| Some((r.t, r.d?))).collect();
        if !d.is_empty() {
            h.push_str(&chart("d(t), distance from the wall", &d)?);
        }
        h.push_str(&chart("v_sed(t)", &recs.iter().map(|r| (r.t, r.v_sed)).collect::<Vec<_>>())?);
        h.push_str(&chart("B(t), wrinkling", &recs.iter().map(|r| (r.t, r.b)).collect::<Vec<_>>())?);
        h.push_str("</div>");
    }
    Ok(())
}

/// The shapes over time: frames evenly spread, the last among them; a run recorded
/// without frames shows its final shape.
async fn shapes_part(
    h: &mut String,
    store: &Store,
    view: &CampaignView,
    j: &JobBrief,
    shapes: usize,
) -> Result<()> {
    // the frames to show: evenly spread, the last among them; a run recorded without
    // frames shows its final shape
    let mut frames: Vec<(f64, Vec<[f64; 3]>)> =
        store.frames(j.id).await?.into_iter().map(|f| (f.t, f.positions)).collect();
    let mut note = "";
    let result = view.result_of(store, j.id).await?;
    if frames.is_empty() {
        if let Some(r) = &result {
            frames.push((j.progress_t, r.stored.final_positions.clone()));
            note = " (final; no frames stored)";
        }
    }
    if frames.is_empty() {
        h.push_str("<p>No frames (snapshot_dt = 0, or the job has not run yet).</p>");
    } else if shapes > 0 {
        let spec = match &result {
            Some(r) => runner::records::spec_of(&r.row.spec)?,
            None => runner::records::spec_of(&store.job_spec(j.id).await?)?,
        };
        let scene = Scene::new(spec, sheet_core::Exec::serial())?;
        let (n, m) = (frames.len(), shapes.min(frames.len()));
        let pick: Vec<usize> =
            if m == 1 { vec![n - 1] } else { (0..m).map(|k| k * (n - 1) / (m - 1)).collect() };
        h.push_str("<div class=\"shapes\">");
        // the pictures are drawn on every core (most of a large report's time), then
        // written in their order
        use rayon::prelude::*;
        let pngs: Vec<Vec<u8>> = pick
            .par_iter()
            .map(|&k| {
                let (w, ht) = (170.0, 140.0);
                let mut svg = format!("<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{ht}\" viewBox=\"0 0 {w} {ht}\"><rect width=\"100%\" height=\"100%\" fill=\"white\"/>");
                crate::render::thumbnail(&mut svg, &scene, &frames[k].1, (2.0, 2.0, w - 4.0, ht - 4.0));
                svg.push_str("</svg>");
                crate::plot::png_bytes(svg.as_bytes())
            })
            .collect::<Result<_>>()?;
        for (k, png) in pick.into_iter().zip(pngs) {
            let t = &frames[k].0;
            let _ = write!(
                h,
                "<figure>{}<figcaption>t = {}{note}</figcaption></figure>",
                img(&png, &format!("job {} at t = {}", j.id, t), "shape"),
                fmt(*t)
            );
        }
        h.push_str("</div>");
    }
    Ok(())
}

/// The attempts' table and the last attempt's provenance.
pub(crate) fn attempts_part(h: &mut String, attempts: &[AttemptRow]) {
    h.push_str("<table><tr><th>attempt</th><th>host</th><th>pid</th><th>outcome</th><th>resumed from t</th><th>wall s</th><th>CPU s</th><th>steps</th><th>rejected</th><th>evaluations</th><th>error</th></tr>");
    let opt = |v: Option<f64>| v.map(|x| format!("{x:.2}")).unwrap_or_default();
    let opti = |v: Option<i64>| v.map(|x| x.to_string()).unwrap_or_default();
    // numbered within the job (1, 2, ...), as "attempt(s) used" counts them; the store's
    // attempt id in the tooltip
    for (k, a) in attempts.iter().enumerate() {
        let _ = write!(
            h,
            "<tr><td title=\"attempt id {}\">{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            a.id,
            k + 1,
            esc(&a.host),
            a.pid,
            a.outcome,
            a.resumed_from_t.map(fmt).unwrap_or_default(),
            opt(a.wall_s),
            opt(a.cpu_s),
            opti(a.steps),
            opti(a.rejected),
            opti(a.evals),
            esc(a.error.as_deref().unwrap_or(""))
        );
    }
    h.push_str("</table>");
    if let Some(p) = attempts.iter().rev().find_map(|a| a.provenance.as_deref()) {
        let pretty = serde_json::from_str::<serde_json::Value>(p)
            .ok()
            .and_then(|v| serde_json::to_string_pretty(&v).ok())
            .unwrap_or_else(|| p.to_string());
        let _ = write!(
            h,
            "<details><summary>provenance of the last attempt</summary><pre>{}</pre></details>",
            esc(&pretty)
        );
    }
}

/// Jobs given a full section by default (`settle report --sections`).
pub(crate) const SECTIONS: usize = 100;

/// Every job's line (one query: state, label, CPU, last error) and the campaign's totals.
pub(super) async fn lines(
    store: &Store,
    campaign: &str,
) -> Result<(Vec<queue::JobLine>, Option<queue::CampaignProgress>)> {
    let Some(c) = store.campaign_record(campaign).await? else { return Ok((Vec::new(), None)) };
    let n = store.member_count(c.id).await?;
    let lines = store.job_page(c.id, queue::JobOrder::Seq, 0, n.max(1)).await?;
    let totals = store.progress(Some(c.id)).await?.into_iter().find(|p| p.id == c.id);
    Ok((lines, totals))
}

/// The jobs given a full section: every job of a campaign of up to `n`; otherwise `n` of
/// the most telling: the worst (failed, numerical outcomes, undetermined) up to half,
/// then the slowest.
pub(super) async fn chosen(
    store: &Store,
    campaign: &str,
    jobs: usize,
    n: usize,
) -> Result<std::collections::BTreeSet<i64>> {
    let Some(c) = store.campaign_record(campaign).await? else { return Ok(Default::default()) };
    let all = n.max(jobs) as i64;
    if jobs <= n {
        return Ok(store
            .job_page(c.id, queue::JobOrder::Seq, 0, all)
            .await?
            .into_iter()
            .map(|j| j.id)
            .collect());
    }
    let bad = |j: &queue::JobLine| {
        j.state == queue::JobState::Failed
            || j.last_error.is_some()
            || j.label.as_ref().is_some_and(|l| l.0 == classify::Phase::Undetermined.as_str())
    };
    let mut out: std::collections::BTreeSet<i64> = store
        .job_page(c.id, queue::JobOrder::Worst, 0, (n / 2) as i64)
        .await?
        .into_iter()
        .filter(bad)
        .map(|j| j.id)
        .collect();
    for j in store.job_page(c.id, queue::JobOrder::Slowest, 0, n as i64).await? {
        if out.len() >= n {
            break;
        }
        out.insert(j.id);
    }
    Ok(out)
}

/// The table of runs: a line per job (anchor `run-ID`), linking to its section when it has
/// one.
pub(super) fn runs_table(
    h: &mut String,
    lines: &[queue::JobLine],
    labels: &std::collections::BTreeMap<i64, &Labelled>,
    chosen: &std::collections::BTreeSet<i64>,
    jobs: usize,
) {
    h.push_str("<h2 id=\"runs\">Runs</h2>");
    if chosen.len() < jobs {
        let _ = write!(
            h,
            "<p>A line per job; {} of the {jobs} jobs have a section below (the failed, numerical and undetermined ones first, then the slowest; <code>settle report --sections N</code> chooses how many, <code>settle serve</code> shows every job's page).</p>",
            chosen.len()
        );
    }
    runs_rows(h, lines, labels, &|id| chosen.contains(&id).then(|| format!("#job-{id}")));
}

/// The lines of `lines` as a table, each job's id linked to `section(id)` where it has one.
pub(super) fn runs_rows(
    h: &mut String,
    lines: &[queue::JobLine],
    labels: &std::collections::BTreeMap<i64, &Labelled>,
    section: &dyn Fn(i64) -> Option<String>,
) {
    h.push_str("<table class=\"runs\"><tr><th>job</th><th>parameters</th><th>state</th><th>t</th><th>attempts</th><th>CPU s</th><th>label</th><th>reason</th><th>error</th></tr>");
    for j in lines {
        let id = match section(j.id) {
            Some(href) => format!("<a href=\"{}\">{}</a>", esc(&href), j.id),
            None => j.id.to_string(),
        };
        let (label, reason) = match labels.get(&j.id) {
            Some(l) => (
                format!(
                    "<span style=\"color:{}\">{}</span>{}{}",
                    colour(l.phase),
                    l.phase,
                    l.metric(classify::metric::D_S).map_or(String::new(), |d| format!(" (d_s = {d:.3})")),
                    if l.under_resolved() { " ‡" } else { "" }
                ),
                esc(&l.short_reason()),
            ),
            None => (String::new(), String::new()),
        };
        let _ = write!(
            h,
            "<tr id=\"run-{}\"><td>{id}</td><td>{}</td><td>{}</td><td>{} / {}</td><td>{}</td><td>{:.1}</td><td>{label}</td><td class=\"reason\">{reason}</td><td>{}</td></tr>",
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
}

#[cfg(test)]
mod tests {
    use super::*;
    use classify::Phase;

    fn line(id: i64) -> queue::JobLine {
        queue::JobLine {
            id,
            seq: id,
            state: queue::JobState::Done,
            progress_t: 600.0,
            t_end: 600.0,
            attempts: 1,
            label: None,
            cpu_s: 2.0,
            last_error: None,
            params: [("e_g".to_string(), 1.0)].into_iter().collect(),
            hash: String::new(),
        }
    }

    /// A run's line names its label, its d_s when it has one, and "‡" when under-resolved.
    #[test]
    fn a_run_s_line_says_its_label_and_its_d_s() {
        let label = |job, phase, metrics: serde_json::Value| Labelled {
            job,
            params: Default::default(),
            phase,
            metrics: metrics.into(),
        };
        let sliding = label(1, Phase::Sliding, serde_json::json!({ "d_s": 0.6866, "gap_min_lmin": 3.0 }));
        let deposit = label(2, Phase::Depositing, serde_json::json!({ "gap_min_lmin": 1.07 }));
        let labels: std::collections::BTreeMap<i64, &Labelled> = [(1, &sliding), (2, &deposit)].into();
        let mut h = String::new();
        runs_rows(&mut h, &[line(1), line(2), line(3)], &labels, &|_| None);
        let rows: Vec<&str> = h.split("<tr id=\"run-").skip(1).collect();
        assert!(rows[0].contains(">sliding</span> (d_s = 0.687)</td>"), "{}", rows[0]);
        assert!(rows[1].contains(">depositing</span> ‡</td>") && !rows[1].contains("d_s"), "{}", rows[1]);
        assert!(rows[2].contains("<td></td><td class=\"reason\"></td>"), "{}", rows[2]);
    }
}

//! The report's top: the campaign itself (file, description, base scene, sweep, the code)
//! and its phase table, each cell linked to its job's section or line, with its label's
//! number.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use classify::Phase;
use queue::JobBrief;
use study::{fmt, GridKey, Labelled};

use super::{colour, esc};

/// The campaign itself, at the top: its file and description, the base scene's mesh,
/// Ca, kappa l_min, t_end, tol and integrator, what it sweeps, and which code wrote the
/// report (each attempt's own code is in its job's section).
pub(super) fn campaign_header(h: &mut String, c: &queue::StoredCampaign) {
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

/// The phase table: a row per E_G (largest first), a column per value of the other swept
/// parameters; each cell links to its runs' sections.
pub(super) fn phase_table(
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

#[cfg(test)]
mod tests {
    use super::cell_metric;
    use classify::Phase;

    fn label(phase: Phase, metrics: serde_json::Value) -> study::Labelled {
        study::Labelled { job: 1, params: Default::default(), phase, metrics: metrics.into() }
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

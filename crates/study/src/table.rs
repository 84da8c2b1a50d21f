//! The phase-diagram tables as text (Markdown or CSV), from labels alone.

use std::collections::{BTreeMap, BTreeSet};

use classify::{metric, Phase};
use sweep::axis;

use crate::grid::{Columns, Grid, GridKey};
use crate::labels::{fmt, Labelled};

/// One cell of the phase table: its runs grouped by d0 (in order); a group whose runs (seeds,
/// or other axes) agree shows the label, one that disagrees the share of each label; the
/// groups side by side ("a / b") when they differ. d_s is the group's mean; an
/// undetermined group says why (the reason shortened); "‡" marks a group whose labels are
/// all under-resolved near the wall ("‡ k/n" when k of its n are).
pub fn cell_text(runs: &[&Labelled]) -> String {
    let mut groups: BTreeMap<Option<GridKey>, Vec<&Labelled>> = BTreeMap::new();
    for l in runs {
        groups.entry(l.param(axis::D0).map(GridKey::of)).or_default().push(l);
    }
    let parts: Vec<String> = groups
        .values()
        .map(|g| {
            let mut counts: BTreeMap<Phase, usize> = BTreeMap::new();
            for l in g {
                *counts.entry(l.phase).or_default() += 1;
            }
            let ds: Vec<f64> = g.iter().filter_map(|l| l.metric(metric::D_S)).collect();
            let d_s = (!ds.is_empty()).then(|| ds.iter().sum::<f64>() / ds.len() as f64);
            let under = g.iter().filter(|l| l.under_resolved()).count();
            let mark = match under {
                0 => String::new(),
                k if k == g.len() => " ‡".to_string(),
                k => format!(" ‡ {k}/{}", g.len()),
            };
            if counts.len() == 1 {
                let (p, n) = counts.iter().next().expect("one label");
                let share = if *n > 1 { format!(" {n}/{n}") } else { String::new() };
                let mut why: Vec<String> = g.iter().map(|l| l.short_reason()).collect();
                why.sort();
                why.dedup();
                match d_s {
                    Some(d) => format!("{p}{share} (d_s = {d:.2}){mark}"),
                    None if *p == Phase::Undetermined => format!("{p}{share} ({}){mark}", why.join(", ")),
                    None => format!("{p}{share}{mark}"),
                }
            } else {
                let mut by: Vec<(&Phase, &usize)> = counts.iter().collect();
                by.sort_by(|x, y| y.1.cmp(x.1).then(x.0.cmp(y.0)));
                let shares = by.iter().map(|(p, n)| format!("{p} {n}/{}", g.len())).collect::<Vec<_>>();
                format!("{}{mark}", shares.join(", "))
            }
        })
        .collect();
    let mut uniq = parts.clone();
    uniq.dedup();
    if uniq.len() == 1 {
        uniq.remove(0)
    } else {
        parts.join(" / ")
    }
}

/// The phase-diagram tables as text: wall runs as E_G x alpha (the d0 values of a cell
/// side by side when their labels differ), free-space runs as a table against E_G.
pub fn phase_tables(labels: &[Labelled], csv: bool) -> String {
    let mut out = String::new();
    let wall: Vec<&Labelled> =
        labels.iter().filter(|l| l.is_wall() && l.param(axis::E_G).is_some()).collect();
    let free: Vec<&Labelled> =
        labels.iter().filter(|l| !l.is_wall() && l.param(axis::E_G).is_some()).collect();
    let sep = if csv { "," } else { " | " };
    // a CSV cell with a comma or a quote is quoted (RFC 4180)
    let quote =
        |c: String| if c.contains([',', '"']) { format!("\"{}\"", c.replace('"', "\"\"")) } else { c };
    let line = |cols: Vec<String>| {
        if csv {
            cols.into_iter().map(quote).collect::<Vec<_>>().join(sep)
        } else {
            format!("| {} |", cols.join(sep))
        }
    };
    let grid = Grid::new(wall.iter().copied(), axis::E_G, Columns::Axes(&[axis::ALPHA_DEG]));
    if !grid.is_empty() {
        if !csv {
            let d0s: BTreeSet<GridKey> =
                wall.iter().filter_map(|l| l.param(axis::D0)).map(GridKey::of).collect();
            let d0_text = d0s.iter().map(GridKey::to_string).collect::<Vec<_>>();
            let split = if d0_text.len() > 1 {
                format!("; \"a / b\": the labels at d0 = {} when they differ", d0_text.join(", "))
            } else {
                String::new()
            };
            out.push_str(&format!(
                "Phase diagram (labels by E_G and wall tilt alpha{split}; d_s of sliding runs{}):\n\n",
                if wall.iter().any(|l| l.under_resolved()) {
                    format!(
                        "; ‡: under-resolved, the smallest gap to the wall below {} node spacings",
                        fmt(classify::threshold::RESOLVED_GAP_LMIN)
                    )
                } else {
                    String::new()
                }
            ));
        }
        let mut header = vec!["E_G".to_string()];
        header.extend(grid.cols.iter().map(|c| format!("alpha = {}", c[0].1)));
        out.push_str(&line(header));
        out.push('\n');
        if !csv {
            out.push_str(&line(vec!["---".into(); grid.cols.len() + 1]));
            out.push('\n');
        }
        for eg in &grid.rows {
            let mut row = vec![eg.to_string()];
            for c in &grid.cols {
                let runs = grid.cell(*eg, c);
                row.push(if runs.is_empty() { "-".to_string() } else { cell_text(runs) });
            }
            out.push_str(&line(row));
            out.push('\n');
        }
    }
    if !free.is_empty() {
        if !csv {
            out.push_str("\nFree space (conformation, terminal settling velocity, final B, largest lateral drift):\n\n");
        }
        out.push_str(&line(
            ["E_G", "phi", "conformation", metric::V_SED, "B", "max drift"].map(String::from).to_vec(),
        ));
        out.push('\n');
        if !csv {
            out.push_str(&line(vec!["---".into(); 6]));
            out.push('\n');
        }
        for l in free {
            let g = |k: &str| l.metric(k).map_or("-".to_string(), |v| format!("{v:.4}"));
            out.push_str(&line(vec![
                l.param(axis::E_G).map_or("-".into(), fmt),
                l.param(axis::PHI_DEG).map_or("-".into(), fmt),
                l.phase.to_string(),
                g(metric::V_TERMINAL),
                g(metric::B_FINAL),
                g(metric::MAX_DRIFT),
            ]));
            out.push('\n');
        }
    }
    if out.is_empty() {
        out.push_str("no labelled runs (run `settle classify` after the campaign finishes)\n");
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(eg: f64, alpha: f64, d0: f64, seed: f64, phase: Phase, d_s: Option<f64>) -> Labelled {
        let params = [("e_g", eg), ("alpha_deg", alpha), ("d0", d0), ("phi_deg", 90.0), ("seed", seed)]
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect();
        let metrics = match d_s {
            Some(d) => serde_json::json!({ "d_s": d }),
            None => serde_json::json!({}),
        };
        Labelled { job: 0, params, phase, metrics: metrics.into() }
    }

    #[test]
    fn cells_show_any_d0_values_and_the_share_of_seeds_per_label() {
        let labels = vec![
            run(1.0, 0.0, 2.0, 1.0, Phase::Escaping, None),
            run(1.0, 0.0, 4.0, 1.0, Phase::Trapped, None),
            run(1.0, 30.0, 2.0, 1.0, Phase::Sliding, Some(0.5)),
            run(1.0, 30.0, 2.0, 2.0, Phase::Sliding, Some(0.7)),
            run(1.0, 30.0, 4.0, 1.0, Phase::Sliding, Some(0.6)),
            run(1.0, 30.0, 4.0, 2.0, Phase::Depositing, None),
            run(1.0, 30.0, 4.0, 3.0, Phase::Sliding, Some(0.6)),
        ];
        let t = phase_tables(&labels, false);
        assert!(t.contains("the labels at d0 = 2, 4 when they differ"), "{t}");
        assert!(
            t.contains("| 1 | escaping / trapped | sliding 2/2 (d_s = 0.60) / sliding 2/3, depositing 1/3 |"),
            "{t}"
        );
    }

    #[test]
    fn a_tilt_written_as_a_sum_is_one_column() {
        let labels = vec![
            run(1.0, 0.3, 2.0, 1.0, Phase::Sliding, Some(0.5)),
            run(8.0, 0.1 + 0.2, 2.0, 1.0, Phase::Depositing, None),
        ];
        let t = phase_tables(&labels, true);
        assert_eq!(t, "E_G,alpha = 0.3\n1,sliding (d_s = 0.50)\n8,depositing\n");
    }
}

//! The phase-diagram tables as text (Markdown or CSV), from labels, or from the labels'
//! groups as the database counts them ([`phase_tables_of`]: a 10^5-job campaign's table
//! without a row a job).

use std::collections::{BTreeMap, BTreeSet};

use classify::{metric, Phase, CLASSIFIER_VERSION};
use queue::{LabelGroup, Store};
use sweep::axis;

use crate::error::StudyError;
use crate::grid::{coord_of, Coord, GridKey};
use crate::labels::{fmt, Labelled};
use crate::view::CampaignView;

/// What the runs of one d0 group of a table cell say, however they were read: how many
/// carry each label, the sum and count of their d_s, how many are under-resolved near the
/// wall, and the short reasons of the undetermined ones.
#[derive(Debug, Clone, Default)]
struct Tally {
    counts: BTreeMap<Phase, usize>,
    d_s: (f64, usize),
    under: usize,
    reasons: BTreeSet<String>,
}

impl Tally {
    fn add(&mut self, l: &Labelled) {
        *self.counts.entry(l.phase).or_default() += 1;
        if let Some(d) = l.metric(metric::D_S) {
            self.d_s.0 += d;
            self.d_s.1 += 1;
        }
        self.under += usize::from(l.under_resolved());
        if l.phase == Phase::Undetermined {
            self.reasons.insert(l.short_reason());
        }
    }

    /// Adds a group the database counted (its sums: d_s; its counts below: the gap).
    fn add_group(&mut self, phase: Phase, g: &LabelGroup) {
        let n = |v: i64| usize::try_from(v).unwrap_or(0);
        *self.counts.entry(phase).or_default() += n(g.count);
        if let Some(&(sum, k)) = g.sums.first() {
            self.d_s.0 += sum;
            self.d_s.1 += n(k);
        }
        self.under += g.below.first().copied().map_or(0, n);
    }

    fn len(&self) -> usize {
        self.counts.values().sum()
    }

    /// The group's text: its label (with "k/k" when it has several runs), d_s's mean, the
    /// reasons of an undetermined group, "‡" when all are under-resolved ("‡ k/n" for k of
    /// n); a group whose runs disagree, the share of each label.
    fn text(&self) -> String {
        let len = self.len();
        let mark = match self.under {
            0 => String::new(),
            k if k == len => " ‡".to_string(),
            k => format!(" ‡ {k}/{len}"),
        };
        let d_s = (self.d_s.1 > 0).then(|| self.d_s.0 / self.d_s.1 as f64);
        if self.counts.len() == 1 {
            let (p, n) = self.counts.iter().next().expect("one label");
            let share = if *n > 1 { format!(" {n}/{n}") } else { String::new() };
            let why: Vec<&str> = self.reasons.iter().map(String::as_str).collect();
            match d_s {
                Some(d) => format!("{p}{share} (d_s = {d:.2}){mark}"),
                None if *p == Phase::Undetermined => format!("{p}{share} ({}){mark}", why.join(", ")),
                None => format!("{p}{share}{mark}"),
            }
        } else {
            let mut by: Vec<(&Phase, &usize)> = self.counts.iter().collect();
            by.sort_by(|x, y| y.1.cmp(x.1).then(x.0.cmp(y.0)));
            let shares = by.iter().map(|(p, n)| format!("{p} {n}/{len}")).collect::<Vec<_>>();
            format!("{}{mark}", shares.join(", "))
        }
    }
}

/// A table cell's runs by d0 (None: runs without one).
type CellTally = BTreeMap<Option<GridKey>, Tally>;

/// The wall table's cells by E_G and tilt.
type WallCells = BTreeMap<(GridKey, Coord), CellTally>;

/// One cell of the phase table: its runs grouped by d0 (in order); a group whose runs (seeds,
/// or other axes) agree shows the label, one that disagrees the share of each label; the
/// groups side by side ("a / b") when they differ. d_s is the group's mean; an
/// undetermined group says why (the reason shortened); "‡" marks a group whose labels are
/// all under-resolved near the wall ("‡ k/n" when k of its n are).
pub fn cell_text(runs: &[&Labelled]) -> String {
    let mut groups = CellTally::new();
    for l in runs {
        groups.entry(l.param(axis::D0).map(GridKey::of)).or_default().add(l);
    }
    cell_text_of(&groups)
}

fn cell_text_of(groups: &CellTally) -> String {
    let parts: Vec<String> = groups.values().map(Tally::text).collect();
    let mut uniq = parts.clone();
    uniq.dedup();
    if uniq.len() == 1 {
        uniq.remove(0)
    } else {
        parts.join(" / ")
    }
}

/// Table lines in Markdown or CSV.
struct Lines {
    csv: bool,
}

impl Lines {
    fn line(&self, cols: Vec<String>) -> String {
        if self.csv {
            // a CSV cell with a comma or a quote is quoted (RFC 4180)
            let quote = |c: String| {
                if c.contains([',', '"']) {
                    format!("\"{}\"", c.replace('"', "\"\""))
                } else {
                    c
                }
            };
            cols.into_iter().map(quote).collect::<Vec<_>>().join(",")
        } else {
            format!("| {} |", cols.join(" | "))
        }
    }
}

/// The wall runs' table: E_G down, the tilts across, with its heading in Markdown.
fn wall_table(cells: &WallCells, lines: &Lines) -> String {
    let mut out = String::new();
    if cells.is_empty() {
        return out;
    }
    let mut rows: Vec<GridKey> = cells.keys().map(|k| k.0).collect();
    rows.dedup();
    let mut cols: Vec<&Coord> = cells.keys().map(|k| &k.1).collect();
    cols.sort();
    cols.dedup();
    if !lines.csv {
        let d0s: BTreeSet<GridKey> = cells.values().flat_map(|c| c.keys().flatten().copied()).collect();
        let d0_text = d0s.iter().map(GridKey::to_string).collect::<Vec<_>>();
        let split = if d0_text.len() > 1 {
            format!("; \"a / b\": the labels at d0 = {} when they differ", d0_text.join(", "))
        } else {
            String::new()
        };
        let under = cells.values().flat_map(|c| c.values()).any(|t| t.under > 0);
        out.push_str(&format!(
            "Phase diagram (labels by E_G and wall tilt alpha{split}; d_s of sliding runs{}):\n\n",
            if under {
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
    header.extend(cols.iter().map(|c| format!("alpha = {}", c[0].1)));
    out.push_str(&lines.line(header));
    out.push('\n');
    if !lines.csv {
        out.push_str(&lines.line(vec!["---".into(); cols.len() + 1]));
        out.push('\n');
    }
    for eg in &rows {
        let mut row = vec![eg.to_string()];
        for c in &cols {
            row.push(cells.get(&(*eg, (*c).clone())).map_or("-".to_string(), cell_text_of));
        }
        out.push_str(&lines.line(row));
        out.push('\n');
    }
    out
}

/// The free-space runs' table, a line a run.
fn free_table(free: &[&Labelled], lines: &Lines) -> String {
    let mut out = String::new();
    if !lines.csv {
        out.push_str(
            "\nFree space (conformation, terminal settling velocity, final B, largest lateral drift):\n\n",
        );
    }
    out.push_str(
        &lines
            .line(["E_G", "phi", "conformation", metric::V_SED, "B", "max drift"].map(String::from).to_vec()),
    );
    out.push('\n');
    if !lines.csv {
        out.push_str(&lines.line(vec!["---".into(); 6]));
        out.push('\n');
    }
    for l in free {
        let g = |k: &str| l.metric(k).map_or("-".to_string(), |v| format!("{v:.4}"));
        out.push_str(&lines.line(vec![
            l.param(axis::E_G).map_or("-".into(), fmt),
            l.param(axis::PHI_DEG).map_or("-".into(), fmt),
            l.phase.to_string(),
            g(metric::V_TERMINAL),
            g(metric::B_FINAL),
            g(metric::MAX_DRIFT),
        ]));
        out.push('\n');
    }
    out
}

/// A wall run's cell of the table (E_G, tilt) and its d0 group; None for a run without a
/// tilt or an E_G.
fn wall_cell(l: &Labelled) -> Option<((GridKey, Coord), Option<GridKey>)> {
    let eg = l.param(axis::E_G).filter(|_| l.is_wall())?;
    Some(((GridKey::of(eg), coord_of(l, &[axis::ALPHA_DEG])), l.param(axis::D0).map(GridKey::of)))
}

/// What a table says when it has no run.
const NO_RUNS: &str = "no labelled runs (run `settle classify` after the campaign finishes)\n";

/// The phase-diagram tables as text: wall runs as E_G x alpha (the d0 values of a cell
/// side by side when their labels differ), free-space runs as a table against E_G.
pub fn phase_tables(labels: &[Labelled], csv: bool) -> String {
    let lines = Lines { csv };
    let mut cells = WallCells::new();
    for l in labels {
        let Some((at, d0)) = wall_cell(l) else { continue };
        cells.entry(at).or_default().entry(d0).or_default().add(l);
    }
    let mut out = wall_table(&cells, &lines);
    let free: Vec<&Labelled> =
        labels.iter().filter(|l| !l.is_wall() && l.param(axis::E_G).is_some()).collect();
    if !free.is_empty() {
        out.push_str(&free_table(&free, &lines));
    }
    if out.is_empty() {
        out.push_str(NO_RUNS);
    }
    out
}

/// [`phase_tables`] of the labels of this classifier version of a campaign (`None`: of the
/// whole store), the wall runs counted by the database a group of (E_G, tilt, d0, label)
/// at a time and only the undetermined labels read whole (for their reasons): the same
/// text as the tables of the labels read one by one, whose rows a 10^5-job campaign has
/// 6 x 10^5 of (d_s's mean summed in the database's order, not the labels': its two
/// decimals can differ only at a rounding tie). A campaign with free-space runs (listed a
/// line a run) is read whole. The groups and the undetermined labels' reasons are read in
/// one transaction (`Store::label_table`), one state of a store being relabelled.
pub async fn phase_tables_of(store: &Store, campaign: Option<&str>, csv: bool) -> Result<String, StudyError> {
    let version = CLASSIFIER_VERSION as i64;
    let id = match campaign {
        Some(name) => match store.campaign_record(name).await? {
            Some(c) => Some(c.id),
            None => return Ok(phase_tables(&[], csv)),
        },
        None => None,
    };
    let (groups, undetermined) = store
        .label_table(
            (id, version),
            (
                &[axis::E_G, axis::ALPHA_DEG, axis::D0],
                &[metric::D_S],
                &[(metric::GAP_MIN_LMIN, classify::threshold::RESOLVED_GAP_LMIN)],
            ),
            Phase::Undetermined.as_str(),
        )
        .await?;
    if groups.iter().any(|g| g.params[0].is_some() && g.params[1].is_none()) {
        let view = CampaignView::load_labels(store, campaign).await?;
        return Ok(phase_tables(view.labels(), csv));
    }
    let mut cells = WallCells::new();
    for g in &groups {
        let (Some(eg), Some(alpha)) = (g.params[0], g.params[1]) else { continue };
        let phase = g.label.parse::<Phase>().map_err(|e| {
            StudyError::Study(format!("a stored label of the jobs at E_G = {eg}, alpha = {alpha}: {e}"))
        })?;
        let at = (GridKey::of(eg), vec![(axis::ALPHA_DEG.to_string(), GridKey::of(alpha))]);
        cells.entry(at).or_default().entry(g.params[2].map(GridKey::of)).or_default().add_group(phase, g);
    }
    for row in undetermined {
        let l = Labelled::decode(row)?;
        let Some((at, d0)) = wall_cell(&l) else { continue };
        if let Some(t) = cells.get_mut(&at).and_then(|c| c.get_mut(&d0)) {
            t.reasons.insert(l.short_reason());
        }
    }
    let mut out = wall_table(&cells, &Lines { csv });
    if out.is_empty() {
        out.push_str(NO_RUNS);
    }
    Ok(out)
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

//! `settle study certify`: is each label converged physics or numerics? Every cell of a
//! campaign is rerun under variants (a finer mesh, nearby regularizations: each a campaign
//! of its own through the store, as `settle study sensitivity` makes them), and its label
//! is
//!
//! - **certified**: the same label under every variant, and its number (d_s of a slide,
//!   d_trap of a trapped sheet, k of an escape, the period of a roll) within the stated
//!   tolerance of the baseline's under each;
//! - **fragile**: some variant moved it (another label, or its number beyond the
//!   tolerance; each named);
//! - **under-resolved**: its state sits closer to the wall than the discrete model resolves
//!   (`classify::under_resolved`: the smallest gap below `RESOLVED_GAP_LMIN` node
//!   spacings), whatever the variants say: agreement between under-resolved variants
//!   certifies nothing;
//! - **undetermined**: the baseline has no label to certify (its reason, shortened).
//!
//! Pure functions of labels: the binary works the campaigns and prints.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use classify::{metric, Phase};
use sweep::axis;

use crate::grid::{Columns, Grid};
use crate::labels::{fmt, Labelled};
use crate::sensitivity::{cell, cell_name};

/// How far a certified label's number may move under a variant (relative).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tolerance {
    /// d_s, d_trap and the rolling period.
    pub d_rel: f64,
    /// The escape rate k.
    pub k_rel: f64,
}

impl Default for Tolerance {
    fn default() -> Tolerance {
        Tolerance { d_rel: 0.05, k_rel: 0.25 }
    }
}

/// A label's verdict.
#[derive(Debug, Clone, PartialEq)]
pub enum Status {
    /// The same under every variant, its number within the tolerance.
    Certified,
    /// Moved by some variant: what moved it, one entry per variant.
    Fragile(Vec<String>),
    /// Below the resolution near the wall (the smallest gap in node spacings), and what the
    /// variants did.
    UnderResolved {
        /// gap_min / l_min.
        gap_lmin: f64,
        /// What moved it (empty: the variants agree).
        moved: Vec<String>,
    },
    /// No label to certify: the baseline's reason, shortened.
    Undetermined(String),
}

impl Status {
    /// Its word in tables.
    pub fn word(&self) -> &'static str {
        match self {
            Status::Certified => "certified",
            Status::Fragile(_) => "fragile",
            Status::UnderResolved { .. } => "under-resolved",
            Status::Undetermined(_) => "undetermined",
        }
    }

    /// Its mark in the phase table.
    pub fn mark(&self) -> &'static str {
        match self {
            Status::Certified => "✓",
            Status::Fragile(_) => "~",
            Status::UnderResolved { .. } => "‡",
            Status::Undetermined(_) => "?",
        }
    }
}

/// One variant's labels: its name (`n=33`), the parameter it varies and its labels.
#[derive(Debug, Clone)]
pub struct VariantLabels {
    /// `KEY=VALUE`.
    pub name: String,
    /// The varied parameter (left out of a cell's identity when it is a swept axis).
    pub param: String,
    /// Its labels.
    pub labels: Vec<Labelled>,
}

/// The verdict on one baseline label.
#[derive(Debug, Clone)]
pub struct Verdict {
    /// The baseline's label.
    pub base: Labelled,
    /// The verdict.
    pub status: Status,
    /// Under each variant (in order): its label and number, if it has one.
    pub under: Vec<Option<(Phase, Option<f64>)>>,
}

/// The number a label is certified by, and its tolerance.
fn number(l: &Labelled, tol: &Tolerance) -> Option<(&'static str, f64, f64)> {
    let (name, rel) = match l.phase {
        Phase::Sliding => (metric::D_S, tol.d_rel),
        Phase::Trapped => (metric::D_TRAP, tol.d_rel),
        Phase::Escaping => (metric::K, tol.k_rel),
        Phase::Rolling => (metric::PERIOD, tol.d_rel),
        _ => return None,
    };
    l.metric(name).map(|v| (name, v, rel))
}

/// What a variant's label `v` says against the baseline's `b`: nothing when it agrees.
fn moved(b: &Labelled, v: Option<&Labelled>, name: &str, tol: &Tolerance) -> Option<String> {
    let Some(v) = v else { return Some(format!("{name}: no label")) };
    if v.phase != b.phase {
        return Some(format!("{name}: {} -> {}", b.phase, v.phase));
    }
    let (what, x, rel) = number(b, tol)?;
    let y = v.metric(what)?;
    let change = (y - x) / x.abs().max(1e-300);
    (change.abs() > rel).then(|| format!("{name}: {what} {x:.4} -> {y:.4} ({:+.1} %)", 100.0 * change))
}

/// The verdict on every baseline label under the variants.
pub fn certify(base: &[Labelled], variants: &[VariantLabels], tol: &Tolerance) -> Vec<Verdict> {
    let index: Vec<BTreeMap<_, &Labelled>> =
        variants.iter().map(|v| v.labels.iter().map(|l| (cell(l, &v.param), l)).collect()).collect();
    base.iter()
        .map(|b| {
            let found: Vec<Option<&Labelled>> =
                variants.iter().zip(&index).map(|(v, ix)| ix.get(&cell(b, &v.param)).copied()).collect();
            let under =
                found.iter().map(|l| l.map(|l| (l.phase, number(l, tol).map(|(_, x, _)| x)))).collect();
            let mut moves: Vec<String> =
                variants.iter().zip(&found).filter_map(|(v, l)| moved(b, *l, &v.name, tol)).collect();
            // a variant below the resolution cannot confirm the label
            for (v, l) in variants.iter().zip(&found) {
                if let Some(l) = l.filter(|l| l.under_resolved() && l.phase == b.phase) {
                    let g = l.metric(metric::GAP_MIN_LMIN).unwrap_or(f64::NAN);
                    moves.push(format!("{}: under-resolved ({g:.2} l_min)", v.name));
                }
            }
            let gap = b.metric(metric::GAP_MIN_LMIN);
            let status = if b.phase == Phase::Undetermined {
                Status::Undetermined(b.short_reason())
            } else if classify::under_resolved(gap) == Some(true) {
                Status::UnderResolved { gap_lmin: gap.unwrap_or(f64::NAN), moved: moves }
            } else if moves.is_empty() {
                Status::Certified
            } else {
                Status::Fragile(moves)
            };
            Verdict { base: b.clone(), status, under }
        })
        .collect()
}

/// How many verdicts of each status, in the order certified, fragile, under-resolved,
/// undetermined.
pub fn shares(vs: &[Verdict]) -> [(&'static str, usize); 4] {
    let count = |w: &str| vs.iter().filter(|v| v.status.word() == w).count();
    ["certified", "fragile", "under-resolved", "undetermined"].map(|w| (w, count(w)))
}

/// The certified phase table (Markdown): E_G x alpha, each cell's labels by d0 with their
/// marks, and the legend.
pub fn table(vs: &[Verdict]) -> String {
    let by_job: BTreeMap<i64, &Verdict> = vs.iter().map(|v| (v.base.job, v)).collect();
    let wall: Vec<&Labelled> = vs.iter().map(|v| &v.base).filter(|l| l.is_wall()).collect();
    let grid = Grid::new(wall.iter().copied(), axis::E_G, Columns::Axes(&[axis::ALPHA_DEG]));
    let mut out = String::new();
    let mut header = vec!["E_G".to_string()];
    header.extend(grid.cols.iter().map(|c| format!("alpha = {}", c[0].1)));
    let _ = writeln!(out, "| {} |", header.join(" | "));
    let _ = writeln!(out, "|{}", " --- |".repeat(header.len()));
    for eg in &grid.rows {
        let mut row = vec![eg.to_string()];
        for c in &grid.cols {
            let runs = grid.cell(*eg, c);
            let texts: Vec<String> = runs
                .iter()
                .map(|l| {
                    let v = by_job[&l.job];
                    let num = match (l.phase, l.metric(metric::D_S)) {
                        (Phase::Sliding, Some(d)) => format!(" {d:.2}"),
                        _ => String::new(),
                    };
                    let why = match &v.status {
                        Status::Undetermined(r) => format!(" ({r})"),
                        _ => String::new(),
                    };
                    format!("{} {}{num}{why}", v.status.mark(), l.phase)
                })
                .collect();
            row.push(if texts.is_empty() { "-".into() } else { texts.join(" / ") });
        }
        let _ = writeln!(out, "| {} |", row.join(" | "));
    }
    out
}

/// The certification report: shares, the table, each fragile and under-resolved label
/// with what moved it. `names` are the variants' names, `tol` the tolerances, `command`
/// the command line that made it.
pub fn markdown(campaign: &str, names: &[String], vs: &[Verdict], tol: &Tolerance, command: &str) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "# Certified labels of campaign `{campaign}`\n");
    let _ = writeln!(
        md,
        "Generated by `{command}`. Each label is compared with its cell's label under every variant ({}). \
         A label is **certified** (✓) when every variant gives the same label and its number within the tolerance \
         (d_s, d_trap and the rolling period {:.0} %, k {:.0} %); **fragile** (~) when some variant moves it; \
         **under-resolved** (‡) when its smallest gap to the wall over the final window is below {} node spacings \
         (classify::threshold::RESOLVED_GAP_LMIN; docs/VALIDATION.md), whatever the variants say; **undetermined** (?) \
         when there is no label (its reason in brackets).\n",
        names.join(", "),
        100.0 * tol.d_rel,
        100.0 * tol.k_rel,
        fmt(classify::threshold::RESOLVED_GAP_LMIN)
    );
    let total = vs.len().max(1) as f64;
    let s = shares(vs);
    let _ = writeln!(
        md,
        "{} labels: {}.\n",
        vs.len(),
        s.iter()
            .map(|(w, n)| format!("{n} {w} ({:.0} %)", 100.0 * *n as f64 / total))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let _ = writeln!(
        md,
        "Labels by E_G and wall tilt alpha (the d0 values side by side, \"a / b\"; d_s of slides):\n"
    );
    md.push_str(&table(vs));
    let _ = writeln!(md, "\n## What moved the labels that are not certified\n");
    for v in vs {
        let what = match &v.status {
            Status::Certified | Status::Undetermined(_) => continue,
            Status::Fragile(m) => m.join("; "),
            Status::UnderResolved { gap_lmin, moved } => {
                let agree =
                    if moved.is_empty() { "the variants agree".to_string() } else { moved.join("; ") };
                format!("smallest gap {gap_lmin:.2} l_min; {agree}")
            }
        };
        let _ = writeln!(md, "- {} ({}, {}): {what}", cell_name(&v.base), v.base.phase, v.status.word());
    }
    md
}

/// One CSV row per label: its cell, label, status, what moved it, and each variant's label
/// and number.
pub fn csv(names: &[String], vs: &[Verdict]) -> String {
    let mut out = String::from("job,e_g,alpha_deg,d0,phi_deg,label,number,status,gap_min_lmin,why");
    for n in names {
        let _ = write!(out, ",{n} label,{n} number");
    }
    out.push('\n');
    let tol = Tolerance::default();
    for v in vs {
        let p = |k: &str| v.base.param(k).map_or(String::new(), fmt);
        let why = match &v.status {
            Status::Certified => String::new(),
            Status::Fragile(m) => m.join("; "),
            Status::UnderResolved { moved, .. } => moved.join("; "),
            Status::Undetermined(r) => r.clone(),
        };
        let num = number(&v.base, &tol).map_or(String::new(), |(_, x, _)| format!("{x}"));
        let gap = v.base.metric(metric::GAP_MIN_LMIN).map_or(String::new(), |g| format!("{g}"));
        let _ = write!(
            out,
            "{},{},{},{},{},{},{num},{},{gap},\"{}\"",
            v.base.job,
            p(axis::E_G),
            p(axis::ALPHA_DEG),
            p(axis::D0),
            p(axis::PHI_DEG),
            v.base.phase,
            v.status.word(),
            why.replace('"', "'")
        );
        for u in &v.under {
            match u {
                Some((ph, x)) => {
                    let _ = write!(out, ",{ph},{}", x.map_or(String::new(), |x| format!("{x}")));
                }
                None => out.push_str(",,"),
            }
        }
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(job: i64, eg: f64, alpha: f64, phase: Phase, d_s: Option<f64>, gap_lmin: f64) -> Labelled {
        let mut m = serde_json::json!({ "gap_min_lmin": gap_lmin, "reason": "SLIDE: steady" });
        if let Some(d) = d_s {
            m["d_s"] = d.into();
        }
        if phase == Phase::Undetermined {
            m["reason"] = "APPROACH: still approaching d = 0.7".into();
        }
        Labelled {
            job,
            params: [("e_g".to_string(), eg), ("alpha_deg".to_string(), alpha), ("d0".to_string(), 1.5)]
                .into_iter()
                .collect(),
            phase,
            metrics: m.into(),
        }
    }

    #[test]
    fn each_label_is_certified_fragile_under_resolved_or_undetermined() {
        let base = vec![
            run(1, 1.0, 30.0, Phase::Sliding, Some(0.70), 4.5),
            run(2, 8.0, 30.0, Phase::Sliding, Some(0.70), 4.5),
            run(3, 1.0, 60.0, Phase::Depositing, None, 0.96),
            run(4, 8.0, 60.0, Phase::Undetermined, None, 3.0),
            run(5, 28.0, 30.0, Phase::Sliding, Some(0.60), 3.0),
        ];
        // a finer mesh: job 2's d_s moves by 10 %; job 5 deposits
        let fine = vec![
            run(11, 1.0, 30.0, Phase::Sliding, Some(0.71), 6.0),
            run(12, 8.0, 30.0, Phase::Sliding, Some(0.77), 6.0),
            run(13, 1.0, 60.0, Phase::Depositing, None, 1.3),
            run(14, 8.0, 60.0, Phase::Sliding, Some(0.2), 3.0),
            run(15, 28.0, 30.0, Phase::Depositing, None, 1.0),
        ];
        // another regularization: everything the same, job 5 missing
        let kappa: Vec<Labelled> = base.iter().filter(|l| l.job != 5).cloned().collect();
        let vs = [
            VariantLabels { name: "n=33".into(), param: "n".into(), labels: fine },
            VariantLabels { name: "kappa_lmin=1.8".into(), param: "kappa_lmin".into(), labels: kappa },
        ];
        let out = certify(&base, &vs, &Tolerance::default());
        let words: Vec<&str> = out.iter().map(|v| v.status.word()).collect();
        assert_eq!(words, ["certified", "fragile", "under-resolved", "undetermined", "fragile"]);
        assert_eq!(out[1].status, Status::Fragile(vec!["n=33: d_s 0.7000 -> 0.7700 (+10.0 %)".into()]));
        assert_eq!(
            out[4].status,
            Status::Fragile(vec!["n=33: sliding -> depositing".into(), "kappa_lmin=1.8: no label".into()])
        );
        assert_eq!(out[3].status, Status::Undetermined("still approaching".into()));
        assert_eq!(out[0].under[0], Some((Phase::Sliding, Some(0.71))));
        assert_eq!(shares(&out).map(|s| s.1), [1, 2, 1, 1]);
        let md = markdown("pd", &["n=33".into(), "kappa_lmin=1.8".into()], &out, &Tolerance::default(), "x");
        assert!(md.contains("| 1 | ✓ sliding 0.70 | ‡ depositing |"), "{md}");
        assert!(md.contains("? undetermined (still approaching)"), "{md}");
        assert!(md.contains("5 labels: 1 certified (20 %), 2 fragile (40 %)"), "{md}");
        let c = csv(&["n=33".into(), "kappa_lmin=1.8".into()], &out);
        assert_eq!(c.lines().count(), 6);
        assert!(c.lines().nth(2).unwrap().starts_with("2,8,30,1.5,,sliding,0.7,fragile,4.5,"), "{c}");
    }
}

//! `settle classify` and `settle table phase-diagram`: labels from the stored time series
//! (never rerunning a simulation), and the phase-diagram tables regenerated from the
//! database. Cells, d0 groups and columns come from the data.

use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use classify::{Phase, CLASSIFIER_VERSION};
use queue::{LabelRow, Store};

use crate::db::{now, open_existing, open_read_only, runtime};

/// `settle classify`.
#[derive(clap::Args)]
pub struct ClassifyArgs {
    /// The job store: an SQLite file, or a PostgreSQL server as a `postgres://` URL (env SETTLE_DB).
    #[arg(long, env = "SETTLE_DB", hide_env_values = true, default_value = "settle.db")]
    pub db: PathBuf,
    /// Only this campaign's jobs.
    #[arg(long)]
    pub campaign: Option<String>,
    /// Relabel jobs that already have a label of this classifier version.
    #[arg(long)]
    pub force: bool,
}

/// `settle table phase-diagram`.
#[derive(clap::Args)]
pub struct TableArgs {
    /// Which table (only `phase-diagram`).
    #[arg(value_parser = ["phase-diagram"])]
    pub which: String,
    /// The job store: an SQLite file, or a PostgreSQL server as a `postgres://` URL (env SETTLE_DB).
    #[arg(long, env = "SETTLE_DB", hide_env_values = true, default_value = "settle.db")]
    pub db: PathBuf,
    /// Only this campaign's jobs.
    #[arg(long)]
    pub campaign: Option<String>,
    /// Markdown (default) or CSV.
    #[arg(long, default_value = "md", value_parser = ["md", "csv"])]
    pub format: String,
}

pub fn classify(args: ClassifyArgs) -> Result<ExitCode> {
    runtime()?.block_on(async {
        let store = open_existing(&args.db).await?;
        crate::db::known_campaign(&store, args.campaign.as_deref()).await?;
        let n = runner::label::label_jobs(&store, args.campaign.as_deref(), args.force, now()).await?;
        println!("{n} jobs labelled (classifier version {CLASSIFIER_VERSION})");
        store.close().await;
        Ok(ExitCode::SUCCESS)
    })
}

/// A stored label, decoded.
#[derive(Debug, Clone)]
pub struct Labelled {
    /// Job id.
    pub job: i64,
    /// Swept parameters.
    pub params: queue::Params,
    /// The phase.
    pub phase: Phase,
    /// The metrics that decided it (and `reason`).
    pub metrics: serde_json::Value,
}

impl Labelled {
    /// A swept parameter.
    pub fn param(&self, name: &str) -> Option<f64> {
        self.params.get(name).copied()
    }

    /// A metric.
    pub fn metric(&self, name: &str) -> Option<f64> {
        self.metrics.get(name).and_then(serde_json::Value::as_f64)
    }

    /// Whether this is a wall run (it has a wall tilt).
    pub fn is_wall(&self) -> bool {
        self.param(sweep::axis::ALPHA_DEG).is_some()
    }
}

/// The labels of this classifier version (of a campaign), decoded, ordered by their swept
/// parameters.
pub async fn labels(store: &Store, campaign: Option<&str>) -> Result<Vec<Labelled>> {
    let rows: Vec<LabelRow> = store.labels(campaign, CLASSIFIER_VERSION as i64).await?;
    let mut out = rows
        .into_iter()
        .map(|r| {
            let phase = r.label.parse::<Phase>().map_err(|e| anyhow::anyhow!("job {}: {e}", r.job))?;
            let metrics = serde_json::from_str(&r.metrics)
                .map_err(|e| anyhow::anyhow!("job {}: the label's metrics cannot be read: {e}", r.job))?;
            Ok(Labelled { job: r.job, params: r.params, phase, metrics })
        })
        .collect::<Result<Vec<_>>>()?;
    out.sort_by(|a, b| by_params(&a.params, &b.params).then(a.job.cmp(&b.job)));
    Ok(out)
}

/// The order of tables: E_G, then alpha, d0, phi (a missing parameter first).
pub fn by_params(a: &queue::Params, b: &queue::Params) -> std::cmp::Ordering {
    let key = |p: &queue::Params| sweep::axis::ALL.map(|k| p.get(k).copied().unwrap_or(f64::NEG_INFINITY));
    key(a)
        .iter()
        .zip(key(b).iter())
        .map(|(x, y)| x.total_cmp(y))
        .find(|o| o.is_ne())
        .unwrap_or(std::cmp::Ordering::Equal)
}

/// A number as a table shows it: integers without a decimal point.
pub fn fmt(v: f64) -> String {
    if v == v.round() && v.abs() < 1e6 {
        format!("{v:.0}")
    } else {
        format!("{v}")
    }
}

/// A parameter value as a map key (exact to a millionth).
fn key(v: f64) -> i64 {
    (v * 1e6).round() as i64
}

/// One cell of the phase table: its runs grouped by d0 (in order); a group whose runs (seeds,
/// or other axes) agree shows the label, one that disagrees the share of each label; the
/// groups side by side ("a / b") when they differ. d_s is the group's mean.
fn cell_text(runs: &[(Option<f64>, Phase, Option<f64>)]) -> String {
    let mut groups: BTreeMap<i64, Vec<(Phase, Option<f64>)>> = BTreeMap::new();
    for (d0, phase, ds) in runs {
        groups.entry(d0.map_or(i64::MIN, key)).or_default().push((*phase, *ds));
    }
    let parts: Vec<String> = groups
        .values()
        .map(|g| {
            let mut counts: BTreeMap<Phase, usize> = BTreeMap::new();
            for (p, _) in g {
                *counts.entry(*p).or_default() += 1;
            }
            let ds: Vec<f64> = g.iter().filter_map(|x| x.1).collect();
            let d_s = (!ds.is_empty()).then(|| ds.iter().sum::<f64>() / ds.len() as f64);
            if counts.len() == 1 {
                let (p, n) = counts.iter().next().expect("one label");
                let share = if *n > 1 { format!(" {n}/{n}") } else { String::new() };
                match d_s {
                    Some(d) => format!("{p}{share} (d_s = {d:.2})"),
                    None => format!("{p}{share}"),
                }
            } else {
                let mut by: Vec<(&Phase, &usize)> = counts.iter().collect();
                by.sort_by(|x, y| y.1.cmp(x.1).then(x.0.cmp(y.0)));
                by.iter().map(|(p, n)| format!("{p} {n}/{}", g.len())).collect::<Vec<_>>().join(", ")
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
    // (E_G, alpha) -> (d0, label, d_s) of each run in the cell
    type Cell = Vec<(Option<f64>, Phase, Option<f64>)>;
    let mut cells: BTreeMap<(i64, i64), Cell> = BTreeMap::new();
    let mut alphas = BTreeSet::new();
    let mut d0s = BTreeSet::new();
    let mut free = Vec::new();
    for l in labels {
        let Some(eg) = l.param(sweep::axis::E_G) else { continue };
        match l.param(sweep::axis::ALPHA_DEG) {
            Some(alpha) => {
                alphas.insert(key(alpha));
                if let Some(d0) = l.param(sweep::axis::D0) {
                    d0s.insert(key(d0));
                }
                cells.entry((key(eg), key(alpha))).or_default().push((
                    l.param(sweep::axis::D0),
                    l.phase,
                    l.metric(classify::metric::D_S),
                ));
            }
            None => free.push((eg, l)),
        }
    }
    let sep = if csv { "," } else { " | " };
    let line = |cols: Vec<String>| if csv { cols.join(sep) } else { format!("| {} |", cols.join(sep)) };
    if !cells.is_empty() {
        let alphas: Vec<i64> = alphas.into_iter().collect();
        let mut egs: Vec<i64> = cells.keys().map(|k| k.0).collect();
        egs.dedup();
        if !csv {
            let d0_text = d0s.iter().map(|d| fmt(*d as f64 / 1e6)).collect::<Vec<_>>();
            let split = if d0_text.len() > 1 {
                format!("; \"a / b\": the labels at d0 = {} when they differ", d0_text.join(", "))
            } else {
                String::new()
            };
            out.push_str(&format!(
                "Phase diagram (labels by E_G and wall tilt alpha{split}; d_s of sliding runs):\n\n"
            ));
        }
        let mut header = vec!["E_G".to_string()];
        header.extend(alphas.iter().map(|a| format!("alpha = {}", fmt(*a as f64 / 1e6))));
        out.push_str(&line(header));
        out.push('\n');
        if !csv {
            out.push_str(&line(vec!["---".into(); alphas.len() + 1]));
            out.push('\n');
        }
        for eg in egs {
            let mut row = vec![fmt(eg as f64 / 1e6)];
            for a in &alphas {
                let text = match cells.get(&(eg, *a)) {
                    None => "-".to_string(),
                    Some(v) => cell_text(v),
                };
                row.push(text);
            }
            out.push_str(&line(row));
            out.push('\n');
        }
    }
    if !free.is_empty() {
        if !csv {
            out.push_str("\nFree space (conformation, terminal settling velocity, final B, largest lateral drift):\n\n");
        }
        out.push_str(&line(vec![
            "E_G".into(),
            "phi".into(),
            "conformation".into(),
            "v_sed".into(),
            "B".into(),
            "max drift".into(),
        ]));
        out.push('\n');
        if !csv {
            out.push_str(&line(vec!["---".into(); 6]));
            out.push('\n');
        }
        for (eg, l) in free {
            let g = |k: &str| l.metric(k).map_or("-".to_string(), |v| format!("{v:.4}"));
            out.push_str(&line(vec![
                fmt(eg),
                l.param(sweep::axis::PHI_DEG).map_or("-".into(), fmt),
                l.phase.to_string(),
                g(classify::metric::V_TERMINAL),
                g(classify::metric::B_FINAL),
                g(classify::metric::MAX_DRIFT),
            ]));
            out.push('\n');
        }
    }
    if out.is_empty() {
        out.push_str("no labelled runs (run `settle classify` after the campaign finishes)\n");
    }
    out
}

pub fn table(args: TableArgs) -> Result<ExitCode> {
    runtime()?.block_on(async {
        let store = open_read_only(&args.db).await?;
        crate::db::known_campaign(&store, args.campaign.as_deref()).await?;
        let labels = labels(&store, args.campaign.as_deref()).await?;
        print!("{}", phase_tables(&labels, args.format == "csv"));
        store.close().await;
        Ok(ExitCode::SUCCESS)
    })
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
        Labelled { job: 0, params, phase, metrics }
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
}

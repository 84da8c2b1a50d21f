//! `settle classify` and `settle table phase-diagram`: labels from the stored time series
//! (never rerunning a simulation), and the phase-diagram tables regenerated from the
//! database.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use classify::{classify_free, classify_wall, RunInfo, Series, CLASSIFIER_VERSION};
use queue::Store;
use serde_json::Value;
use sheet_core::mesh::Mesh;

use crate::campaign::runtime;
use crate::worker::{now, spec_of};

/// `settle classify`.
#[derive(clap::Args)]
pub struct ClassifyArgs {
    /// The job database.
    #[arg(long, default_value = "settle.db")]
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
    /// The job database.
    #[arg(long, default_value = "settle.db")]
    pub db: PathBuf,
    /// Only this campaign's jobs.
    #[arg(long)]
    pub campaign: Option<String>,
    /// Markdown (default) or CSV.
    #[arg(long, default_value = "md", value_parser = ["md", "csv"])]
    pub format: String,
}

fn sql_str(s: &str) -> String {
    format!("'{}'", s.replace('\'', "''"))
}

/// A query's rows as maps from column name to value.
pub(crate) async fn rows(store: &Store, sql: &str) -> Result<Vec<BTreeMap<String, Value>>> {
    let (names, rows) = store.query(sql).await?;
    Ok(rows.into_iter().map(|r| names.iter().cloned().zip(r).collect()).collect())
}

/// Labels every finished job (of a campaign) that has no label of this version.
pub async fn classify_jobs(store: &Store, campaign: Option<&str>, force: bool) -> Result<usize> {
    let filter = campaign.map_or(String::new(), |c| format!("AND jp.campaign = {}", sql_str(c)));
    let skip = if force {
        String::new()
    } else {
        format!("AND NOT EXISTS (SELECT 1 FROM labels l WHERE l.job_id = r.job_id AND l.classifier_version = {CLASSIFIER_VERSION})")
    };
    let jobs = rows(
        store,
        &format!(
            "SELECT DISTINCT r.job_id, j.spec, r.status, r.kind, r.reason, r.summary FROM results r
             JOIN jobs j ON j.id = r.job_id JOIN job_params jp ON jp.job_id = r.job_id
             WHERE 1 {filter} {skip} ORDER BY r.job_id"
        ),
    )
    .await?;
    let mut labelled = Vec::new();
    for job in &jobs {
        let id = job["job_id"].as_i64().context("job id")?;
        let spec = spec_of(job["spec"].as_str().unwrap_or(""))?;
        let samples =
            rows(store, &format!("SELECT data FROM samples WHERE job_id = {id} ORDER BY idx")).await?;
        let mut s = Series::default();
        for r in &samples {
            let d: Value = serde_json::from_str(r["data"].as_str().unwrap_or("{}"))?;
            let f = |k: &str| d.get(k).and_then(Value::as_f64).unwrap_or(f64::NAN);
            s.t.push(f("t"));
            s.d.push(f("d"));
            s.min_wall_gap.push(f("min_wall_gap"));
            s.b.push(f("b"));
            s.v_sed.push(f("v_sed"));
            s.drift.push(f("drift"));
            s.normal.push([f("n_x"), f("n_y"), f("n_z")]);
        }
        let numerical = (job["status"].as_str() == Some("numerical")).then(|| {
            (job["kind"].as_str().unwrap_or("").to_string(), job["reason"].as_str().unwrap_or("").to_string())
        });
        let info = RunInfo { d_lim: spec.wall.as_ref().map(|w| w.d_lim), numerical };
        let label = if spec.wall.is_some() {
            classify_wall(&s, &info)
        } else {
            let summary: Value = serde_json::from_str(job["summary"].as_str().unwrap_or("{}"))?;
            let x: Vec<[f64; 3]> =
                serde_json::from_value(summary["final_positions"].clone()).unwrap_or_default();
            let mesh = Mesh::square(spec.sheet.n)?;
            let along = if x.len() == mesh.nodes() {
                let com = sheet_core::observe::centre_of_mass(&mesh.areas, &x);
                x.iter().map(|p| p[0] - com[0]).collect() // free space: gravity along +x
            } else {
                Vec::new()
            };
            if along.is_empty() {
                classify::Label {
                    label: "undetermined".into(),
                    reason: "the result has no final shape".into(),
                    metrics: BTreeMap::new(),
                    version: CLASSIFIER_VERSION,
                }
            } else {
                classify_free(&s, &info, &mesh.rest, &along)
            }
        };
        labelled.push((id, label));
    }
    let n = labelled.len();
    store
        .put_labels(
            &labelled
                .iter()
                .map(|(id, l)| {
                    let mut m = serde_json::to_value(&l.metrics).unwrap_or_default();
                    m["reason"] = l.reason.clone().into();
                    (*id, l.version as i64, l.label.clone(), m.to_string())
                })
                .collect::<Vec<_>>(),
            now(),
        )
        .await?;
    Ok(n)
}

pub fn classify(args: ClassifyArgs) -> Result<ExitCode> {
    runtime()?.block_on(async {
        let store = Store::open_existing(&args.db).await?;
        let n = classify_jobs(&store, args.campaign.as_deref(), args.force).await?;
        println!("{n} jobs labelled (classifier version {CLASSIFIER_VERSION})");
        Ok(ExitCode::SUCCESS)
    })
}

fn fmt(v: f64) -> String {
    if v == v.round() && v.abs() < 1e6 {
        format!("{v:.0}")
    } else {
        format!("{v}")
    }
}

/// The phase-diagram tables as text: wall runs as E_G x alpha (both d0 in one cell when
/// they differ), free-space runs as a table against E_G.
pub async fn phase_tables(store: &Store, campaign: Option<&str>, csv: bool) -> Result<String> {
    let filter = campaign.map_or(String::new(), |c| format!("AND jp.campaign = {}", sql_str(c)));
    let labels = rows(
        store,
        &format!(
            "SELECT jp.e_g, jp.alpha_deg, jp.d0, jp.phi_deg, l.label, l.metrics FROM labels l
             JOIN job_params jp ON jp.job_id = l.job_id
             WHERE l.classifier_version = {CLASSIFIER_VERSION} {filter}
             ORDER BY jp.e_g, jp.alpha_deg, jp.d0, jp.phi_deg"
        ),
    )
    .await?;
    let num = |r: &BTreeMap<String, Value>, k: &str| r.get(k).and_then(Value::as_f64);
    let mut out = String::new();
    // wall: cells keyed by (E_G, alpha)
    // (E_G, alpha) in millionths -> (d0, label, d_s) of each run in the cell
    type Cell = Vec<(f64, String, Option<f64>)>;
    let mut cells: BTreeMap<(i64, i64), Cell> = BTreeMap::new();
    let mut alphas = std::collections::BTreeSet::new();
    let mut free = Vec::new();
    for r in &labels {
        let metrics: Value = serde_json::from_str(r["metrics"].as_str().unwrap_or("{}")).unwrap_or_default();
        let (Some(eg), label) = (num(r, "e_g"), r["label"].as_str().unwrap_or("?").to_string()) else {
            continue;
        };
        match num(r, "alpha_deg") {
            Some(alpha) => {
                let key = ((eg * 1e6).round() as i64, (alpha * 1e6).round() as i64);
                alphas.insert(key.1);
                cells.entry(key).or_default().push((
                    num(r, "d0").unwrap_or(f64::NAN),
                    label,
                    metrics["d_s"].as_f64(),
                ));
            }
            None => free.push((eg, num(r, "phi_deg").unwrap_or(f64::NAN), label, metrics)),
        }
    }
    let sep = if csv { "," } else { " | " };
    let line = |cols: Vec<String>| if csv { cols.join(sep) } else { format!("| {} |", cols.join(sep)) };
    if !cells.is_empty() {
        let alphas: Vec<i64> = alphas.into_iter().collect();
        let mut egs: Vec<i64> = cells.keys().map(|k| k.0).collect();
        egs.dedup();
        if !csv {
            out.push_str("Phase diagram (labels by E_G and wall tilt alpha; \"a / b\" when d0 = 1.5 and 3 differ; d_s of sliding runs):\n\n");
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
                    Some(v) => {
                        let parts: Vec<String> = v
                            .iter()
                            .map(|(_, l, ds)| match ds {
                                Some(d) => format!("{l} (d_s = {d:.2})"),
                                None => l.clone(),
                            })
                            .collect();
                        let mut uniq = parts.clone();
                        uniq.dedup();
                        if uniq.len() == 1 {
                            uniq[0].clone()
                        } else {
                            parts.join(" / ")
                        }
                    }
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
        for (eg, phi, label, m) in free {
            let g = |k: &str| m[k].as_f64().map_or("-".to_string(), |v| format!("{v:.4}"));
            out.push_str(&line(vec![fmt(eg), fmt(phi), label, g("v_terminal"), g("b"), g("max_drift")]));
            out.push('\n');
        }
    }
    if out.is_empty() {
        out.push_str("no labelled runs (run `settle classify` after the campaign finishes)\n");
    }
    Ok(out)
}

pub fn table(args: TableArgs) -> Result<ExitCode> {
    runtime()?.block_on(async {
        let store = Store::open_existing(&args.db).await?;
        print!("{}", phase_tables(&store, args.campaign.as_deref(), args.format == "csv").await?);
        Ok(ExitCode::SUCCESS)
    })
}

//! `settle study sensitivity`: a campaign rerun with one of its fixed choices varied at a
//! time, and what each variant changes against the baseline: labels cell by cell, the
//! median relative change of d_s and k, the CPU time.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use classify::metric;
use queue::Store;
use sweep::{axis, Campaign};

use crate::error::StudyError;
use crate::grid::{boundaries, coord_text, Coord, GridKey};
use crate::labels::{fmt, Labelled};
use crate::view::CampaignView;

/// One varied choice and its values.
#[derive(Debug, Clone, PartialEq)]
pub struct Choice {
    /// The scene key, as given.
    pub key: String,
    /// Its values.
    pub values: Vec<toml::Value>,
}

impl Choice {
    /// Parses `KEY=V1,V2,...` (a value: a number, a boolean, or else a string).
    pub fn parse(v: &str) -> Result<Choice, StudyError> {
        let bad = |m: String| StudyError::Study(format!("--vary {v}: {m}"));
        let (key, values) = v.split_once('=').ok_or_else(|| bad("write KEY=V1,V2,...".into()))?;
        let key = key.trim().to_string();
        sweep::resolve(&key).map_err(bad)?;
        let values = values
            .split(',')
            .map(|x| {
                let x = x.trim();
                if x.is_empty() {
                    return Err(bad("an empty value".into()));
                }
                Ok(toml::from_str::<toml::Table>(&format!("v = {x}"))
                    .ok()
                    .and_then(|t| t.get("v").cloned())
                    .unwrap_or_else(|| toml::Value::String(x.to_string())))
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Choice { key, values })
    }

    /// The parameter name the key stands for (`wall.d_lim` -> `d_lim`).
    pub fn param(&self) -> &'static str {
        sweep::resolve(&self.key).map_or("", |p| p.rsplit('.').next().unwrap_or(p))
    }
}

/// A value as the report shows it (a string without quotes).
pub fn shown(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// One variant: the campaign with one choice set to one value.
#[derive(Debug, Clone)]
pub struct Variant {
    /// Which choice (an index into the choices).
    pub choice: usize,
    /// Its value.
    pub value: toml::Value,
    /// The variant campaign's name.
    pub name: String,
    /// Parsed.
    pub campaign: Campaign,
    /// Its text.
    pub text: String,
}

/// Every variant of `base` (from `text` of the file `file`), each built and checked
/// before anything runs.
pub fn variants(
    base: &Campaign,
    text: &str,
    file: &str,
    choices: &[Choice],
) -> Result<Vec<Variant>, StudyError> {
    let mut out = Vec::new();
    for (ci, c) in choices.iter().enumerate() {
        for v in &c.values {
            let name = format!("{}.{}={}", base.file.name, c.key, shown(v));
            let vtext = sweep::edit::with_axis(file, text, &name, &c.key, v)
                .map_err(|e| StudyError::Study(format!("--vary {}: {}", c.key, e.message)))?;
            let shown_file = format!("{file} with {}={}", c.key, shown(v));
            let campaign =
                Campaign::parse(&shown_file, &vtext).map_err(|e| StudyError::Study(e.to_string()))?;
            out.push(Variant { choice: ci, value: v.clone(), name, campaign, text: vtext });
        }
    }
    Ok(out)
}

/// A cell's identity across variants: the classic parameters (and seeds, if any), less the
/// varied one.
pub(crate) fn cell(l: &Labelled, varied: &str) -> Coord {
    let mut k: Coord = axis::ALL
        .iter()
        .chain(["seed"].iter())
        .filter(|n| **n != varied)
        .filter_map(|n| l.param(n).map(|v| (n.to_string(), GridKey::of(v))))
        .collect();
    k.sort();
    k
}

pub(crate) fn cell_name(l: &Labelled) -> String {
    let mut parts = vec![format!("E_G = {}", l.param(axis::E_G).map_or("-".into(), fmt))];
    if let Some(a) = l.param(axis::ALPHA_DEG) {
        parts.push(format!("alpha = {}", fmt(a)));
    }
    if let Some(d) = l.param(axis::D0) {
        parts.push(format!("d0 = {}", fmt(d)));
    }
    if let Some(s) = l.param("seed") {
        parts.push(format!("seed {}", fmt(s)));
    }
    parts.join(", ")
}

/// Where the label changes along E_G, for each (alpha, d0) line of the wall runs:
/// "alpha_deg = a, d0 = b: x -> y between E_G = u and v".
pub fn e_g_boundaries(ls: &[Labelled]) -> Vec<String> {
    boundaries(ls.iter().filter(|l| l.is_wall()), axis::E_G, &[axis::ALPHA_DEG, axis::D0])
        .into_iter()
        .map(|b| {
            format!(
                "{}: {} -> {} between E_G = {} and {}",
                coord_text(&b.line),
                b.from.1,
                b.to.1,
                fmt(b.from.0),
                fmt(b.to.0)
            )
        })
        .collect()
}

/// What one variant did against the baseline.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Compared {
    /// The cells whose label changed, described.
    pub changed: Vec<String>,
    /// Relative changes of d_s in the cells whose label held.
    pub d_s_rel: Vec<f64>,
    /// Relative changes of k in the cells whose label held.
    pub k_rel: Vec<f64>,
}

/// Compares a variant's labels with the baseline's, cell by cell (`varied`: the varied
/// parameter's name, left out of a cell's identity).
pub fn compare(base: &[Labelled], other: &[Labelled], varied: &str) -> Compared {
    let index: BTreeMap<_, &Labelled> = base.iter().map(|l| (cell(l, varied), l)).collect();
    let mut c = Compared::default();
    for l in other {
        let Some(b) = index.get(&cell(l, varied)) else { continue };
        if b.phase != l.phase {
            c.changed.push(format!("{}: {} -> {}", cell_name(l), b.phase, l.phase));
        }
        for (m, out) in [(metric::D_S, &mut c.d_s_rel), (metric::K, &mut c.k_rel)] {
            if let (Some(x), Some(y)) = (b.metric(m), l.metric(m)) {
                if b.phase == l.phase && x.abs() > 1e-12 {
                    out.push((y - x) / x);
                }
            }
        }
    }
    c
}

/// The median (a relative change of a tiny k would swamp a mean).
pub fn median(v: &[f64]) -> Option<f64> {
    let mut v: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    (n > 0).then(|| if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) })
}

/// CPU-hours of every attempt of a campaign's jobs.
pub async fn cpu_hours(store: &Store, name: &str) -> Result<f64, StudyError> {
    let mut s = 0.0;
    for job in store.select(name).await? {
        s += store.attempts(job).await?.iter().filter_map(|a| a.cpu_s).sum::<f64>();
    }
    Ok(s / 3600.0)
}

/// The study's report: Markdown and a CSV of every variant's cells.
#[derive(Debug, Clone)]
pub struct Report {
    /// The Markdown text.
    pub md: String,
    /// The CSV text.
    pub csv: String,
}

/// The report of a worked study: `command` is the command line, `wall_s` its wall time.
pub async fn report(
    store: &Store,
    base: &Campaign,
    choices: &[Choice],
    variants: &[Variant],
    command: &str,
    wall_s: f64,
) -> Result<Report, StudyError> {
    let base_view = CampaignView::load(store, &base.file.name).await?;
    let base_labels = base_view.labels();
    let base_cpu = cpu_hours(store, &base.file.name).await?;
    let mut md = String::new();
    let mut csv =
        String::from("key,value,e_g,alpha_deg,d0,phi_deg,seed,label,d_s,k,baseline_label,changed\n");
    let _ = writeln!(md, "# Sensitivity of campaign `{}`\n", base.file.name);
    let _ = writeln!(
        md,
        "Generated by `{command}` ({} cells per variant; {wall_s:.0} s of wall time for this call, which reruns no job already in the store). \
         The baseline is the campaign as written ({base_cpu:.3} CPU-hours, figures in `{}/`).\n",
        base.jobs.len(),
        base.file.name
    );
    let _ = writeln!(md, "Baseline label boundaries along E_G:\n");
    let bb = e_g_boundaries(base_labels);
    if bb.is_empty() {
        let _ = writeln!(md, "- none: every (alpha, d0) line has one label");
    }
    for b in bb {
        let _ = writeln!(md, "- {b}");
    }
    let mut cpu: BTreeMap<&str, f64> = BTreeMap::new();
    for v in variants {
        cpu.insert(&v.name, cpu_hours(store, &v.name).await?);
    }
    let total_cpu = base_cpu + cpu.values().sum::<f64>();
    let _ = writeln!(
        md,
        "\nAll variants and the baseline: {total_cpu:.3} CPU-hours of attempts (jobs shared between variants counted once per variant)."
    );
    for (ci, c) in choices.iter().enumerate() {
        let vs: Vec<&Variant> = variants.iter().filter(|x| x.choice == ci).collect();
        choice_section(store, c, &vs, base_labels, &cpu, (&mut md, &mut csv)).await?;
    }
    Ok(Report { md, csv })
}

/// One choice's section of the report (its table, each value's changes and figure) and
/// its rows of the CSV.
async fn choice_section(
    store: &Store,
    c: &Choice,
    variants: &[&Variant],
    base_labels: &[Labelled],
    cpu: &BTreeMap<&str, f64>,
    (md, csv): (&mut String, &mut String),
) -> Result<(), StudyError> {
    let varied = c.param();
    let _ = writeln!(md, "\n## `{}`\n", c.key);
    let _ = writeln!(
        md,
        "| value | cells | labels changed | median change of d_s | median change of k | CPU-seconds |"
    );
    let _ = writeln!(md, "| --- | --- | --- | --- | --- | --- |");
    let mut details = String::new();
    let index: BTreeMap<_, &Labelled> = base_labels.iter().map(|l| (cell(l, varied), l)).collect();
    for v in variants {
        let view = CampaignView::load(store, &v.name).await?;
        let ls = view.labels();
        let cmp = compare(base_labels, ls, varied);
        let pct = |x: Option<f64>| x.map_or("-".to_string(), |x| format!("{:+.1} %", 100.0 * x));
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {:.0} |",
            shown(&v.value),
            ls.len(),
            cmp.changed.len(),
            pct(median(&cmp.d_s_rel)),
            pct(median(&cmp.k_rel)),
            3600.0 * cpu[v.name.as_str()]
        );
        let _ = writeln!(details, "\n{} = {}:\n", c.key, shown(&v.value));
        if cmp.changed.is_empty() {
            let _ = writeln!(details, "- no cell changes label");
        }
        for ch in &cmp.changed {
            let _ = writeln!(details, "- {ch}");
        }
        let b = e_g_boundaries(ls);
        if !b.is_empty() {
            let _ = writeln!(details, "- boundaries: {}", b.join("; "));
        }
        let _ = writeln!(
            details,
            "\n![phase diagram, {} = {}]({}/phase-diagram.png)",
            c.key,
            shown(&v.value),
            v.name
        );
        for l in ls {
            let bl = index.get(&cell(l, varied)).map(|b| b.phase.to_string()).unwrap_or_default();
            let p = |k: &str| l.param(k).map_or(String::new(), |x| x.to_string());
            let m = |k: &str| l.metric(k).map_or(String::new(), |x| x.to_string());
            let _ = writeln!(
                csv,
                "{},{},{},{},{},{},{},{},{},{},{},{}",
                c.key,
                shown(&v.value),
                p(axis::E_G),
                p(axis::ALPHA_DEG),
                p(axis::D0),
                p(axis::PHI_DEG),
                p("seed"),
                l.phase,
                m(metric::D_S),
                m(metric::K),
                bl,
                u8::from(bl != l.phase.to_string())
            );
        }
    }
    md.push_str(&details);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use classify::Phase;

    fn run(eg: f64, alpha: f64, d_lim: f64, phase: Phase, d_s: f64) -> Labelled {
        let params = [("e_g", eg), ("alpha_deg", alpha), ("d0", 1.5), ("d_lim", d_lim)]
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect();
        Labelled { job: 0, params, phase, metrics: serde_json::json!({ "d_s": d_s }).into() }
    }

    #[test]
    fn variants_are_compared_cell_by_cell() {
        let base = vec![run(1.0, 30.0, 0.1, Phase::Sliding, 0.5), run(8.0, 30.0, 0.1, Phase::Sliding, 0.4)];
        let other =
            vec![run(1.0, 30.0, 0.3, Phase::Sliding, 0.6), run(8.0, 30.0, 0.3, Phase::Depositing, 0.4)];
        let c = compare(&base, &other, "d_lim");
        assert_eq!(c.changed, vec!["E_G = 8, alpha = 30, d0 = 1.5: sliding -> depositing".to_string()]);
        assert_eq!(c.d_s_rel.len(), 1);
        assert!((c.d_s_rel[0] - 0.2).abs() < 1e-12);
        assert_eq!(median(&[0.3, -1.0, 0.1, f64::NAN]), Some(0.1));
        assert_eq!(median(&[0.3, 0.1]), Some(0.2));
        assert_eq!(
            e_g_boundaries(&other),
            vec!["alpha_deg = 30, d0 = 1.5: sliding -> depositing between E_G = 1 and 8"]
        );
        // an alpha that is not a whole number of millionths is not truncated
        let odd = vec![run(1.0, 0.3, 0.1, Phase::Sliding, 0.5), run(8.0, 0.3, 0.1, Phase::Rolling, 0.5)];
        assert_eq!(
            e_g_boundaries(&odd),
            vec!["alpha_deg = 0.3, d0 = 1.5: sliding -> rolling between E_G = 1 and 8"]
        );
    }

    #[test]
    fn choices_parse_numbers_booleans_and_strings() {
        let c = Choice::parse("wall.d_lim=0.3, 0.5").unwrap();
        assert_eq!((c.key.as_str(), c.param()), ("wall.d_lim", "d_lim"));
        assert_eq!(c.values, vec![toml::Value::Float(0.3), toml::Value::Float(0.5)]);
        let c = Choice::parse("repulsion=false").unwrap();
        assert_eq!(c.values, vec![toml::Value::Boolean(false)]);
        assert!(Choice::parse("d_lim=").unwrap_err().to_string().contains("an empty value"));
        assert!(Choice::parse("nonsense=1").is_err());
    }
}

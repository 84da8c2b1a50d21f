//! `settle study sensitivity CAMPAIGN.toml --vary KEY=V1,V2,...`: the campaign's grid rerun
//! with one model choice changed at a time (everything else at the campaign's values),
//! through the job store like any campaign (each variant is a campaign of its own, named
//! `NAME.KEY=VALUE`; a value equal to the campaign's own shares its jobs), then a report of
//! which cells change label under which value, how d_s, k and the label boundaries move,
//! and what each variant cost, as Markdown, CSV and one phase diagram per variant.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use classify::{metric, Phase};
use queue::Store;
use sweep::Campaign;

use crate::campaign::{load_campaign, stop_on_signals, work_campaign, WorkArgs};
use crate::db::{open, runtime, write_atomic};
use crate::tables::{fmt, labels, Labelled};

/// `settle study sensitivity`.
#[derive(clap::Args)]
pub struct SensitivityArgs {
    /// The campaign file whose grid is rerun.
    pub campaign: PathBuf,
    /// A choice and its values, `KEY=V1,V2,...` (KEY: any scene key, e.g. `d_lim`,
    /// `wall.phi_w`, `phi_from`, `diagonals`, `repulsion`, `n`, `seed`); repeat for more
    /// choices, each varied alone.
    #[arg(long = "vary", required = true)]
    pub vary: Vec<String>,
    /// Where the report goes (Markdown, CSV, a folder of figures per variant).
    #[arg(long, default_value = "sensitivity")]
    pub out: PathBuf,
    /// Redefine the campaign (and its variants) if its file changed since it was run.
    #[arg(long)]
    pub force: bool,
    #[command(flatten)]
    pub work: WorkArgs,
}

/// One varied choice.
struct Choice {
    key: String,
    values: Vec<toml::Value>,
}

fn parse_vary(v: &str) -> Result<Choice> {
    let (key, values) = v.split_once('=').with_context(|| format!("--vary {v}: write KEY=V1,V2,..."))?;
    let key = key.trim().to_string();
    sweep::resolve(&key).map_err(|e| anyhow::anyhow!("--vary {v}: {e}"))?;
    let values = values
        .split(',')
        .map(|x| {
            let x = x.trim();
            anyhow::ensure!(!x.is_empty(), "--vary {v}: an empty value");
            // a number, a boolean, or else a string
            Ok(toml::from_str::<toml::Table>(&format!("v = {x}"))
                .ok()
                .and_then(|t| t.get("v").cloned())
                .unwrap_or_else(|| toml::Value::String(x.to_string())))
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(Choice { key, values })
}

fn shown(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// The campaign file's text with `[axes] KEY = [value]` and a new name.
fn variant(text: &str, base: &Campaign, key: &str, value: &toml::Value) -> Result<(String, String)> {
    let mut doc: toml::Table = toml::from_str(text)?;
    let name = format!("{}.{key}={}", base.file.name, shown(value));
    doc.insert("name".into(), toml::Value::String(name.clone()));
    let axes = doc.entry("axes").or_insert_with(|| toml::Value::Table(toml::Table::new()));
    let axes = axes.as_table_mut().context("`axes` is not a table")?;
    let path = sweep::resolve(key).map_err(|e| anyhow::anyhow!(e))?;
    if axes.keys().any(|k| sweep::resolve(k).ok() == Some(path)) {
        anyhow::bail!("--vary {key}: the campaign already sweeps `{path}`; vary a choice it holds fixed");
    }
    axes.insert(key.to_string(), toml::Value::Array(vec![value.clone()]));
    Ok((name, toml::to_string(&doc)?))
}

/// A cell's identity across variants: the classic parameters (and seeds, if any), less the
/// varied one (`varied`, a parameter name).
fn cell(l: &Labelled, varied: &str) -> Vec<(String, i64)> {
    let mut k: Vec<(String, i64)> = sweep::axis::ALL
        .iter()
        .chain(["seed"].iter())
        .filter(|n| **n != varied)
        .filter_map(|n| l.param(n).map(|v| (n.to_string(), (v * 1e6).round() as i64)))
        .collect();
    k.sort();
    k
}

fn cell_name(l: &Labelled) -> String {
    let mut parts = vec![format!("E_G = {}", l.param(sweep::axis::E_G).map_or("-".into(), fmt))];
    if let Some(a) = l.param(sweep::axis::ALPHA_DEG) {
        parts.push(format!("alpha = {}", fmt(a)));
    }
    if let Some(d) = l.param(sweep::axis::D0) {
        parts.push(format!("d0 = {}", fmt(d)));
    }
    if let Some(s) = l.param("seed") {
        parts.push(format!("seed {}", fmt(s)));
    }
    parts.join(", ")
}

/// Where the label changes along E_G, for each (alpha, d0): "a -> b between E_G = x and y".
fn boundaries(ls: &[Labelled]) -> Vec<String> {
    let mut lines: BTreeMap<(i64, i64), Vec<(f64, Phase)>> = BTreeMap::new();
    for l in ls {
        let (Some(eg), Some(a)) = (l.param(sweep::axis::E_G), l.param(sweep::axis::ALPHA_DEG)) else {
            continue;
        };
        let d0 = l.param(sweep::axis::D0).unwrap_or(f64::NAN);
        lines.entry(((a * 1e6) as i64, (d0 * 1e6) as i64)).or_default().push((eg, l.phase));
    }
    let mut out = Vec::new();
    for ((a, d0), mut v) in lines {
        v.sort_by(|x, y| x.0.total_cmp(&y.0));
        for w in v.windows(2) {
            if w[0].1 != w[1].1 {
                out.push(format!(
                    "alpha = {}, d0 = {}: {} -> {} between E_G = {} and {}",
                    fmt(a as f64 / 1e6),
                    fmt(d0 as f64 / 1e6),
                    w[0].1,
                    w[1].1,
                    fmt(w[0].0),
                    fmt(w[1].0)
                ));
            }
        }
    }
    out
}

/// CPU-hours of every attempt of a campaign's jobs.
async fn cpu_hours(store: &Store, name: &str) -> Result<f64> {
    let mut s = 0.0;
    for job in store.select(name).await? {
        s += store.attempts(job).await?.iter().filter_map(|a| a.cpu_s).sum::<f64>();
    }
    Ok(s / 3600.0)
}

/// What one variant did against the baseline.
struct Compared {
    changed: Vec<String>,
    d_s_rel: Vec<f64>,
    k_rel: Vec<f64>,
}

fn compare(base: &[Labelled], other: &[Labelled], varied: &str) -> Compared {
    let index: BTreeMap<_, &Labelled> = base.iter().map(|l| (cell(l, varied), l)).collect();
    let mut c = Compared { changed: Vec::new(), d_s_rel: Vec::new(), k_rel: Vec::new() };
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
fn median(v: &[f64]) -> Option<f64> {
    let mut v: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    (n > 0).then(|| if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) })
}

pub fn run(args: SensitivityArgs) -> Result<ExitCode> {
    let (base, text) = load_campaign(&args.campaign)?;
    let choices = args.vary.iter().map(|v| parse_vary(v)).collect::<Result<Vec<_>>>()?;
    // every variant is built (and checked) before anything runs
    let mut variants: Vec<(usize, toml::Value, String, Campaign, String)> = Vec::new();
    for (ci, c) in choices.iter().enumerate() {
        for v in &c.values {
            let (name, vtext) = variant(&text, &base, &c.key, v)?;
            let parsed =
                Campaign::parse(&format!("{} with {}={}", args.campaign.display(), c.key, shown(v)), &vtext)?;
            variants.push((ci, v.clone(), name, parsed, vtext));
        }
    }
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    let file = args.campaign.display().to_string();
    runtime()?.block_on(async {
        let store = open(&args.work.db).await?;
        let started = std::time::Instant::now();
        let stop = stop_on_signals();
        let mut code = work_campaign(&store, &args.work, &file, &text, &base, stop.clone(), args.force).await?;
        for (_, _, _, c, vtext) in &variants {
            if stop.load(std::sync::atomic::Ordering::SeqCst) {
                anyhow::bail!("stopped; run the same command again to go on where it stopped");
            }
            let more = work_campaign(&store, &args.work, &file, vtext, c, stop.clone(), args.force).await?;
            if more != ExitCode::SUCCESS {
                code = more;
            }
        }
        let wall = started.elapsed().as_secs_f64();
        let base_labels = labels(&store, Some(&base.file.name)).await?;
        let base_cpu = cpu_hours(&store, &base.file.name).await?;
        let mut md = String::new();
        let mut csv = String::from("key,value,e_g,alpha_deg,d0,phi_deg,seed,label,d_s,k,baseline_label,changed\n");
        let _ = writeln!(md, "# Sensitivity of campaign `{}`\n", base.file.name);
        let _ = writeln!(
            md,
            "Generated by `settle study sensitivity {} {}` ({} cells per variant; {:.0} s of wall time for this call, which reruns no job already in the store). \
             The baseline is the campaign as written ({:.3} CPU-hours, figures in `{}/`).\n",
            args.campaign.display(),
            args.vary.iter().map(|v| format!("--vary {v}")).collect::<Vec<_>>().join(" "),
            base.jobs.len(),
            wall,
            base_cpu,
            base.file.name
        );
        let _ = writeln!(md, "Baseline label boundaries along E_G:\n");
        let bb = boundaries(&base_labels);
        if bb.is_empty() {
            let _ = writeln!(md, "- none: every (alpha, d0) line has one label");
        }
        for b in bb {
            let _ = writeln!(md, "- {b}");
        }
        let mut cpu: BTreeMap<&str, f64> = BTreeMap::new();
        for (_, _, name, _, _) in &variants {
            cpu.insert(name, cpu_hours(&store, name).await?);
        }
        let total_cpu = base_cpu + cpu.values().sum::<f64>();
        let _ = writeln!(
            md,
            "\nAll variants and the baseline: {:.3} CPU-hours of attempts (jobs shared between variants counted once per variant).",
            total_cpu
        );
        for (ci, c) in choices.iter().enumerate() {
            let varied = sweep::resolve(&c.key).map_err(|e| anyhow::anyhow!(e))?.rsplit('.').next().unwrap_or("");
            let _ = writeln!(md, "\n## `{}`\n", c.key);
            let _ = writeln!(md, "| value | cells | labels changed | median change of d_s | median change of k | CPU-seconds |");
            let _ = writeln!(md, "| --- | --- | --- | --- | --- | --- |");
            let mut details = String::new();
            for (_, v, name, _, _) in variants.iter().filter(|x| x.0 == ci) {
                let ls = labels(&store, Some(name)).await?;
                let cmp = compare(&base_labels, &ls, varied);
                let pct = |x: Option<f64>| x.map_or("-".to_string(), |x| format!("{:+.1} %", 100.0 * x));
                let _ = writeln!(
                    md,
                    "| {} | {} | {} | {} | {} | {:.0} |",
                    shown(v),
                    ls.len(),
                    cmp.changed.len(),
                    pct(median(&cmp.d_s_rel)),
                    pct(median(&cmp.k_rel)),
                    3600.0 * cpu[name.as_str()]
                );
                let _ = writeln!(details, "\n{} = {}:\n", c.key, shown(v));
                if cmp.changed.is_empty() {
                    let _ = writeln!(details, "- no cell changes label");
                }
                for ch in &cmp.changed {
                    let _ = writeln!(details, "- {ch}");
                }
                let b = boundaries(&ls);
                if !b.is_empty() {
                    let _ = writeln!(details, "- boundaries: {}", b.join("; "));
                }
                let _ = writeln!(details, "\n![phase diagram, {} = {}]({name}/phase-diagram.png)", c.key, shown(v));
                let index: BTreeMap<_, &Labelled> = base_labels.iter().map(|l| (cell(l, varied), l)).collect();
                for l in &ls {
                    let bl = index.get(&cell(l, varied)).map(|b| b.phase.to_string()).unwrap_or_default();
                    let p = |k: &str| l.param(k).map_or(String::new(), |x| x.to_string());
                    let m = |k: &str| l.metric(k).map_or(String::new(), |x| x.to_string());
                    let _ = writeln!(
                        csv,
                        "{},{},{},{},{},{},{},{},{},{},{},{}",
                        c.key,
                        shown(v),
                        p(sweep::axis::E_G),
                        p(sweep::axis::ALPHA_DEG),
                        p(sweep::axis::D0),
                        p(sweep::axis::PHI_DEG),
                        p("seed"),
                        l.phase,
                        m(metric::D_S),
                        m(metric::K),
                        bl,
                        u8::from(bl != l.phase.to_string())
                    );
                }
                crate::plot::figures(&store, Some(name), &args.out.join(name)).await?;
            }
            md.push_str(&details);
        }
        crate::plot::figures(&store, Some(&base.file.name), &args.out.join(&base.file.name)).await?;
        let stem = format!("sensitivity-{}", base.file.name);
        write_atomic(&args.out.join(format!("{stem}.md")), &md)?;
        write_atomic(&args.out.join(format!("{stem}.csv")), &csv)?;
        print!("{md}");
        eprintln!("wrote {}", args.out.join(format!("{stem}.md")).display());
        store.close().await;
        Ok(code)
    })
}

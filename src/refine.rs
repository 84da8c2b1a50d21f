//! `settle refine`: bisects the boundaries of a campaign's labels along one axis. Between
//! two neighbouring grid points of a line (every other parameter fixed) whose labels
//! differ, it adds the midpoint as a single point (`[[points]]`), runs it, labels it and
//! repeats, so a boundary such as "depositing turns into sliding at alpha = 30" comes out
//! as a value with an interval. The refined campaign is an ordinary campaign file
//! (`NAME.refine-AXIS`, written to --out) holding the grid and the points; its jobs run
//! through the store like any other, share the grid's jobs with the campaign, and a rerun
//! of the command computes only what is missing.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use classify::Phase;
use sweep::Campaign;

use crate::campaign::{load_campaign, stop_on_signals, work_campaign, WorkArgs};
use crate::db::{open, runtime, write_atomic};
use crate::tables::{fmt, labels, Labelled};

/// `settle refine`.
#[derive(clap::Args)]
pub struct RefineArgs {
    /// The campaign file whose grid is refined.
    pub campaign: PathBuf,
    /// The axis to bisect along (one of the campaign's numeric axes, e.g. `e_g` or
    /// `alpha_deg`).
    #[arg(long)]
    pub axis: String,
    /// Bisection rounds: each halves every interval where the label changes.
    #[arg(long, default_value_t = 3)]
    pub depth: u32,
    /// Where the refined campaign file and its report go.
    #[arg(long, default_value = "refine")]
    pub out: PathBuf,
    /// Redefine the campaign if its file changed since it was run.
    #[arg(long)]
    pub force: bool,
    #[command(flatten)]
    pub work: WorkArgs,
}

/// One line of the grid: every axis but the refined one, as (key, stored value).
type Line = Vec<(String, i64)>;

/// The campaign's axes as written (key, parameter name), the seed axis of `replicates`
/// included.
fn axes_of(c: &Campaign) -> Result<Vec<(String, String)>> {
    let mut out = Vec::new();
    for key in c.file.axes.keys() {
        let path = sweep::resolve(key).map_err(|e| anyhow::anyhow!(e))?;
        out.push((key.clone(), path.rsplit('.').next().unwrap_or(path).to_string()));
    }
    if c.file.replicates.is_some() {
        out.push(("seed".into(), "seed".into()));
    }
    Ok(out)
}

/// The midpoint of `a < b`: geometric for E_G (swept on a log scale, as in the paper),
/// arithmetic otherwise; rounded to 4 significant digits, `None` when that meets an end.
fn midpoint(axis: &str, a: f64, b: f64) -> Option<f64> {
    let m = if axis == sweep::axis::E_G && a > 0.0 { (a * b).sqrt() } else { 0.5 * (a + b) };
    let scale = 10f64.powf(m.abs().log10().floor() - 3.0);
    let m = (m / scale).round() * scale;
    (m > a && m < b).then_some(m)
}

/// A line's points along the axis, in order, with their labels.
fn lines(ls: &[Labelled], axes: &[(String, String)], along: &str) -> BTreeMap<Line, Vec<(f64, Phase)>> {
    let mut out: BTreeMap<Line, Vec<(f64, Phase)>> = BTreeMap::new();
    for l in ls {
        let Some(x) = l.param(along) else { continue };
        let line: Line = axes
            .iter()
            .filter(|(_, name)| name != along)
            .filter_map(|(_, name)| l.param(name).map(|v| (name.clone(), (v * 1e9).round() as i64)))
            .collect();
        out.entry(line).or_default().push((x, l.phase));
    }
    for v in out.values_mut() {
        v.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    out
}

fn line_name(line: &Line) -> String {
    if line.is_empty() {
        return "the whole grid".into();
    }
    line.iter().map(|(k, v)| format!("{k} = {}", fmt(*v as f64 / 1e9))).collect::<Vec<_>>().join(", ")
}

/// A job's parameters, rounded, as a set key.
fn key_of<'a>(params: impl Iterator<Item = (&'a str, f64)>) -> Vec<(String, i64)> {
    let mut key: Vec<(String, i64)> =
        params.map(|(k, v)| (k.to_string(), (v * 1e9).round() as i64)).collect();
    key.sort();
    key
}

/// The campaign file's text under a new name with `points` added.
fn refined_text(text: &str, name: &str, points: &[toml::Table]) -> Result<String> {
    let mut doc: toml::Table = toml::from_str(text)?;
    doc.insert("name".into(), toml::Value::String(name.into()));
    let mut all: Vec<toml::Value> = match doc.remove("points") {
        Some(toml::Value::Array(a)) => a,
        _ => Vec::new(),
    };
    all.extend(points.iter().cloned().map(toml::Value::Table));
    if !all.is_empty() {
        doc.insert("points".into(), toml::Value::Array(all));
    }
    Ok(toml::to_string(&doc)?)
}

/// The value of a point's key: the axis's own value (strings and booleans are stored as
/// their position or 0/1) from its stored number.
fn point_value(c: &Campaign, name: &str, stored: f64) -> toml::Value {
    if let Some(a) = c.extra_axes.iter().find(|a| a.name == name) {
        if let Some(i) = (0..a.values.len()).find(|&i| a.stored(i) == stored) {
            match &a.values[i] {
                serde_json::Value::Bool(b) => return toml::Value::Boolean(*b),
                serde_json::Value::String(s) => return toml::Value::String(s.clone()),
                _ => {}
            }
        }
    }
    if stored.fract() == 0.0 && name == "seed" {
        toml::Value::Integer(stored as i64)
    } else {
        toml::Value::Float(stored)
    }
}

pub fn run(args: RefineArgs) -> Result<ExitCode> {
    let (base, text) = load_campaign(&args.campaign)?;
    let axes = axes_of(&base)?;
    let path = sweep::resolve(&args.axis).map_err(|e| anyhow::anyhow!("--axis {}: {e}", args.axis))?;
    let along = path.rsplit('.').next().unwrap_or(path).to_string();
    let Some((axis_key, _)) = axes.iter().find(|(_, n)| *n == along) else {
        bail!(
            "--axis {}: the campaign {} does not sweep it (its axes: {})",
            args.axis,
            args.campaign.display(),
            axes.iter().map(|(k, _)| k.as_str()).collect::<Vec<_>>().join(", ")
        );
    };
    let axis_key = axis_key.clone();
    if base.extra_axes.iter().any(|a| a.name == along && a.values.iter().any(|v| !v.is_number())) {
        bail!("--axis {}: only a numeric axis can be bisected", args.axis);
    }
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    let name = format!("{}.refine-{along}", base.file.name);
    let file = args.out.join(format!("{name}.toml"));
    runtime()?.block_on(async {
        let store = open(&args.work.db).await?;
        let stop = stop_on_signals();
        let started = std::time::Instant::now();
        // a campaign of this name from an earlier call: its rounds are replayed from the
        // store (labels are deterministic, so they find the same points) without
        // resubmitting a subset of its jobs
        let earlier = match store.campaign(&name).await? {
            Some(s) => Campaign::parse(&s.file, &s.definition).ok().map(|c| (s, c)),
            None => None,
        };
        let mut worked_earlier = false;
        let mut points: Vec<toml::Table> = Vec::new();
        let mut code = ExitCode::SUCCESS;
        let mut rounds = 0;
        let ls = loop {
            let refined = refined_text(&text, &name, &points)?;
            let shown = file.display().to_string();
            let c = Campaign::parse(&shown, &refined)?;
            let known = earlier.as_ref().filter(|(_, e)| c.jobs.iter().all(|j| e.jobs.iter().any(|k| k.hash == j.hash)));
            let more = match known {
                Some((s, e)) if !worked_earlier => {
                    worked_earlier = true;
                    work_campaign(&store, &args.work, &s.file, &s.definition, e, stop.clone(), args.force).await?
                }
                Some(_) => ExitCode::SUCCESS,
                None => {
                    write_atomic(&file, &refined)?;
                    work_campaign(&store, &args.work, &shown, &refined, &c, stop.clone(), args.force).await?
                }
            };
            if more != ExitCode::SUCCESS {
                code = more;
            }
            if stop.load(std::sync::atomic::Ordering::SeqCst) {
                bail!("stopped; run the same command again to go on where it stopped");
            }
            // this round's jobs only (the campaign may hold later rounds' points already)
            let mine: BTreeSet<Vec<(String, i64)>> = c.jobs.iter().map(|j| key_of(j.params.iter().map(|(k, v)| (k.as_str(), *v)))).collect();
            let ls: Vec<Labelled> = labels(&store, Some(&name))
                .await?
                .into_iter()
                .filter(|l| mine.contains(&key_of(l.params.iter().map(|(k, v)| (k.as_str(), *v)))))
                .collect();
            if rounds == args.depth {
                if known.is_some() {
                    write_atomic(&file, &refined)?;
                }
                break ls;
            }
            let mut new = Vec::new();
            for (line, pts) in lines(&ls, &axes, &along) {
                for w in pts.windows(2) {
                    if w[0].1 == w[1].1 {
                        continue;
                    }
                    let Some(m) = midpoint(&along, w[0].0, w[1].0) else { continue };
                    let mut point = toml::Table::new();
                    for (key, pname) in &axes {
                        let v = if *pname == along {
                            toml::Value::Float(m)
                        } else {
                            let stored = line.iter().find(|(k, _)| k == pname).map(|(_, v)| *v as f64 / 1e9);
                            let Some(stored) = stored else { continue };
                            point_value(&c, pname, stored)
                        };
                        point.insert(key.clone(), v);
                    }
                    new.push(point);
                }
            }
            rounds += 1;
            if new.is_empty() {
                if known.is_some() {
                    write_atomic(&file, &refined)?;
                }
                break ls;
            }
            eprintln!("refine round {rounds}: {} new points", new.len());
            points.extend(new);
        };
        let mut md = String::new();
        let _ = writeln!(md, "# Boundaries of `{}` along `{axis_key}`\n", base.file.name);
        let _ = writeln!(
            md,
            "Generated by `settle refine {} --axis {} --depth {}`: {} bisection rounds, {} points beyond the grid, {:.0} s of wall time for this call (jobs already in the store are not rerun). Campaign file: `{}`.\n",
            args.campaign.display(),
            args.axis,
            args.depth,
            rounds,
            points.len(),
            started.elapsed().as_secs_f64(),
            file.display()
        );
        let _ = writeln!(md, "| line | from | to | boundary in | midpoint | points on the line |");
        let _ = writeln!(md, "| --- | --- | --- | --- | --- | --- |");
        let mut any = false;
        for (line, pts) in lines(&ls, &axes, &along) {
            for w in pts.windows(2) {
                if w[0].1 != w[1].1 {
                    any = true;
                    let mid = midpoint(&along, w[0].0, w[1].0).map_or("-".into(), fmt);
                    let _ = writeln!(
                        md,
                        "| {} | {} | {} | ({}, {}) | {} | {} |",
                        line_name(&line),
                        w[0].1,
                        w[1].1,
                        fmt(w[0].0),
                        fmt(w[1].0),
                        mid,
                        pts.len()
                    );
                }
            }
        }
        if !any {
            let _ = writeln!(md, "| every line | - | - | no label changes along `{axis_key}` | - | - |");
        }
        let report = args.out.join(format!("{name}.md"));
        write_atomic(&report, &md)?;
        print!("{md}");
        eprintln!("wrote {} and {}", report.display(), file.display());
        store.close().await;
        Ok(code)
    })
}

//! `settle study accuracy`: what accuracy costs in time. Runs the reference cases over mesh
//! resolutions and integrators, measures wall time, evaluations, steps and rejections, and
//! the error of the observables against a converged reference (RKC at tol 1e-9 on the same
//! mesh, and the finest mesh for the discretisation error); writes a Markdown report, a
//! CSV and an SVG plot of error against cost.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use plotters::prelude::*;
use sheet_core::scene::{Preconditioner, StepSize, WallSpec};
use sheet_core::vec3::{norm, sub};
use sheet_core::{Method, Outcome, Scene, SceneSpec, Simulation};

/// Arguments of `settle study`.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    what: What,
}

#[derive(clap::Subcommand)]
enum What {
    /// Error against cost for meshes x integrators on the reference cases.
    Accuracy {
        /// Mesh resolutions (nodes per side).
        #[arg(long, value_delimiter = ',', default_value = "9,13,17,25,33")]
        meshes: Vec<usize>,
        /// Output directory for ACCURACY.md, accuracy.csv and accuracy.svg.
        #[arg(long, default_value = "docs")]
        out: PathBuf,
        /// End time of the wall case's full window (the paper's 300).
        #[arg(long, default_value_t = 300.0)]
        wall_t_end: f64,
        /// End time of the free-space case's full window.
        #[arg(long, default_value_t = 30.0)]
        free_t_end: f64,
        /// Short window, in which every integrator (also the slow fixed-step ones) runs.
        #[arg(long, default_value_t = 2.0)]
        window: f64,
    },
    /// A campaign's grid rerun with one model choice varied at a time, through the job
    /// store: which cells change label, how d_s, k and the boundaries move, the cost.
    Sensitivity(crate::sensitivity::SensitivityArgs),
    /// Redraw the error-against-cost plot from a study's CSV (no runs).
    Replot {
        /// The study's accuracy.csv.
        csv: PathBuf,
        /// The SVG to write.
        #[arg(long)]
        out: PathBuf,
    },
}

pub fn run(args: Args) -> Result<ExitCode> {
    match args.what {
        What::Accuracy { meshes, out, wall_t_end, free_t_end, window } => {
            accuracy(&meshes, &out, wall_t_end, free_t_end, window)
        }
        What::Sensitivity(a) => crate::sensitivity::run(a),
        What::Replot { csv, out } => {
            let rows = read_csv(&csv)?;
            plot(&out, &rows)?;
            println!("wrote {} from {} rows of {}", out.display(), rows.len(), csv.display());
            Ok(ExitCode::SUCCESS)
        }
    }
}

#[derive(Clone, Copy, PartialEq)]
pub(crate) enum Case {
    /// Beside a vertical wall.
    Wall,
    /// Free space.
    Free,
}

impl Case {
    fn name(self) -> &'static str {
        match self {
            Case::Wall => "wall",
            Case::Free => "free",
        }
    }
}

/// The reference scenes: E_G = 8, phi = 90; beside a vertical wall at d0 = 1.5, or in free
/// space.
pub(crate) fn scene(case: Case, n: usize, t_end: f64) -> SceneSpec {
    let mut s = SceneSpec::default();
    s.sheet.n = n;
    s.sheet.e_g = 8.0;
    s.sheet.ca = 0.01;
    if case == Case::Wall {
        s.wall = Some(WallSpec { alpha_deg: 0.0, d0: 1.5, ..WallSpec::default() });
    }
    s.run.t_end = t_end;
    s.run.sample_dt = t_end;
    s.run.h_max = Some(2.0);
    s
}

#[derive(Clone)]
struct Config {
    label: String,
    method: Method,
    dt: Option<f64>,
    tol: f64,
}

struct RunResult {
    case: Case,
    n: usize,
    window: &'static str,
    t_end: f64,
    label: String,
    dt: Option<f64>,
    wall_s: f64,
    evals: u64,
    steps: u64,
    rejected: (u64, u64),
    outcome: String,
    observable: f64,
    b: f64,
    positions: Vec<[f64; 3]>,
    err_obs: f64,
    err_pos: f64,
    err_mesh: f64,
}

fn observable(case: Case, s: &sheet_core::Sample) -> f64 {
    match case {
        Case::Wall => s.d.unwrap_or(f64::NAN),
        Case::Free => s.v_sed,
    }
}

/// Runs the reference scene of `case` on an n x n mesh to `t_end` with `method` (a fixed
/// step `dt`, or adaptive at `tol`; rosw with `preconditioner`); returns the simulation,
/// its outcome and the wall seconds of the run.
pub(crate) fn run_timed(
    case: Case,
    n: usize,
    t_end: f64,
    method: Method,
    dt: Option<f64>,
    tol: f64,
    preconditioner: Preconditioner,
) -> Result<(Simulation, Outcome, f64)> {
    let mut spec = scene(case, n, t_end);
    spec.run.integrator = method;
    spec.run.preconditioner = preconditioner;
    spec.run.tol = tol;
    if method == Method::Rosw {
        // its steps are not tied to the samples; only its error controller limits them
        spec.run.h_max = None;
    }
    if let Some(dt) = dt {
        spec.run.dt = StepSize::Fixed(dt);
    }
    let mut sim = Simulation::new(Scene::new(spec)?)?;
    let start = Instant::now();
    let outcome = sim.run(&mut |_, _| true);
    Ok((sim, outcome, start.elapsed().as_secs_f64()))
}

fn run_one(case: Case, n: usize, window: &'static str, t_end: f64, cfg: &Config) -> Result<RunResult> {
    let (sim, outcome, wall_s) =
        run_timed(case, n, t_end, cfg.method, cfg.dt, cfg.tol, Preconditioner::default())?;
    let last = sim.samples().last().cloned();
    let stats = sim.adaptive_stats().cloned().unwrap_or_default();
    let r = RunResult {
        case,
        n,
        window,
        t_end,
        label: cfg.label.clone(),
        dt: cfg.dt,
        wall_s,
        evals: sim.evals(),
        steps: sim.steps(),
        rejected: (stats.rejected_error, stats.rejected_failure),
        outcome: match &outcome {
            Outcome::Completed => "completed".into(),
            Outcome::Failed { kind, t, .. } => format!("{kind} at t = {t:.3}"),
            Outcome::Stopped => "stopped".into(),
        },
        observable: last.as_ref().map_or(f64::NAN, |s| observable(case, s)),
        b: last.as_ref().map_or(f64::NAN, |s| s.b),
        positions: sim.positions().to_vec(),
        err_obs: f64::NAN,
        err_pos: f64::NAN,
        err_mesh: f64::NAN,
    };
    eprintln!(
        "  {} n={n} {window} t={t_end} {}: {:.2} s, {} evals, {} steps, obs {:.9} ({})",
        case.name(),
        cfg.label,
        r.wall_s,
        r.evals,
        r.steps,
        r.observable,
        r.outcome
    );
    Ok(r)
}

/// The largest forward-Euler step that stays stable over `steps` steps from t = 0, by
/// search around the power-iteration estimate: (largest stable, smallest unstable).
pub(crate) fn euler_limit(case: Case, n: usize) -> Result<(f64, f64)> {
    let probe = Simulation::new(Scene::new(scene(case, n, 1.0))?)?;
    let estimate = probe.stability().dt_limit;
    // 3000 Euler steps (tol is read only by the adaptive methods)
    let stable = |dt: f64| -> Result<bool> {
        let (sim, outcome, _) =
            run_timed(case, n, 3000.0 * dt, Method::Euler, Some(dt), 1e-5, Preconditioner::default())?;
        Ok(outcome == Outcome::Completed && sim.samples().last().is_some_and(|s| s.max_strain < 0.05))
    };
    let (mut lo, mut hi) = (0.0, f64::INFINITY);
    let mut f = 1.2;
    while f > 0.3 {
        let dt = f * estimate;
        if stable(dt)? {
            lo = dt;
            break;
        }
        hi = dt;
        f -= 0.1;
    }
    // refine between lo and hi by bisection (3 halvings)
    if hi.is_finite() && lo > 0.0 {
        for _ in 0..3 {
            let mid = 0.5 * (lo + hi);
            if stable(mid)? {
                lo = mid;
            } else {
                hi = mid;
            }
        }
    }
    Ok((lo, hi))
}

fn accuracy(meshes: &[usize], out: &Path, wall_t_end: f64, free_t_end: f64, window: f64) -> Result<ExitCode> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let threads = rayon::current_num_threads();
    let started = Instant::now();
    let mut rows: Vec<RunResult> = Vec::new();
    let mut limits = Vec::new();
    let reference = Config { label: "rkc 1e-9 (reference)".into(), method: Method::Rkc, dt: None, tol: 1e-9 };
    // the adaptive stiff integrators, side by side on every mesh and window
    let rkc: Vec<Config> = [1e-3, 1e-4, 1e-5, 1e-6]
        .iter()
        .map(|&tol| Config { label: format!("rkc {tol:e}"), method: Method::Rkc, dt: None, tol })
        .chain([1e-3, 1e-4, 1e-5].iter().map(|&tol| Config {
            label: format!("rosw {tol:e}"),
            method: Method::Rosw,
            dt: None,
            tol,
        }))
        .collect();
    for case in [Case::Wall, Case::Free] {
        let full = match case {
            Case::Wall => wall_t_end,
            Case::Free => free_t_end,
        };
        for &n in meshes {
            eprintln!("{} n = {n}", case.name());
            let (lo, hi) = euler_limit(case, n)?;
            let paper = scene(case, n, 1.0).paper_dt();
            limits.push((case, n, paper, lo, hi));
            let mut short = vec![
                Config { label: "euler, paper dt".into(), method: Method::Euler, dt: Some(paper), tol: 1e-5 },
                Config {
                    label: "euler, 0.95 x limit".into(),
                    method: Method::Euler,
                    dt: Some(0.95 * lo),
                    tol: 1e-5,
                },
                Config {
                    label: "rk4, 0.95 x limit".into(),
                    method: Method::Rk4,
                    dt: Some(0.95 * lo * Method::Rk4.real_stability_bound() / 2.0),
                    tol: 1e-5,
                },
                Config { label: "bs23 1e-5".into(), method: Method::Bs23, dt: None, tol: 1e-5 },
            ];
            short.extend(rkc.iter().cloned());
            for (window_name, t_end, configs) in [("short", window, short), ("full", full, rkc.clone())] {
                let mut reference_run = run_one(case, n, window_name, t_end, &reference)?;
                let mut runs: Vec<RunResult> = Vec::new();
                for cfg in &configs {
                    runs.push(run_one(case, n, window_name, t_end, cfg)?);
                }
                for r in &mut runs {
                    r.err_obs = ((r.observable - reference_run.observable) / reference_run.observable).abs();
                    let rms = r
                        .positions
                        .iter()
                        .zip(&reference_run.positions)
                        .map(|(a, b)| norm(sub(*a, *b)).powi(2))
                        .sum::<f64>()
                        / r.positions.len() as f64;
                    r.err_pos = rms.sqrt();
                }
                reference_run.err_obs = 0.0;
                reference_run.err_pos = 0.0;
                rows.push(reference_run);
                rows.extend(runs);
            }
        }
    }
    // discretisation error: each row's observable against the finest mesh's reference
    let finest = *meshes.iter().max().unwrap_or(&25);
    let refs: Vec<(Case, &'static str, f64)> = rows
        .iter()
        .filter(|r| r.n == finest && r.label.contains("reference"))
        .map(|r| (r.case, r.window, r.observable))
        .collect();
    for r in &mut rows {
        if let Some((_, _, v)) = refs.iter().find(|(c, w, _)| *c == r.case && *w == r.window) {
            r.err_mesh = ((r.observable - v) / v).abs();
        }
    }
    write_csv(&out.join("accuracy.csv"), &rows)?;
    plot(&out.join("accuracy.svg"), &rows)?;
    let elapsed = started.elapsed().as_secs_f64();
    let args: Vec<String> = std::env::args().collect();
    write_report(
        &out.join("ACCURACY.md"),
        &rows,
        &limits,
        threads,
        elapsed,
        &args.join(" "),
        window,
        wall_t_end,
    )?;
    println!(
        "wrote {}, accuracy.csv and accuracy.svg in {:.0} s",
        out.join("ACCURACY.md").display(),
        elapsed
    );
    Ok(ExitCode::SUCCESS)
}

fn write_csv(path: &Path, rows: &[RunResult]) -> Result<()> {
    let mut s = String::from(
        "case,n,window,t_end,integrator,dt,wall_s,evals,steps,rejected_error,rejected_failure,outcome,observable,b,err_observable,err_positions,err_vs_finest_mesh\n",
    );
    for r in rows {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{:.4},{},{},{},{},{},{:.12e},{:.9e},{:.3e},{:.3e},{:.3e}",
            r.case.name(),
            r.n,
            r.window,
            r.t_end,
            csv_field(&r.label),
            r.dt.map_or(String::new(), |d| format!("{d:.4e}")),
            r.wall_s,
            r.evals,
            r.steps,
            r.rejected.0,
            r.rejected.1,
            csv_field(&r.outcome),
            r.observable,
            r.b,
            r.err_obs,
            r.err_pos,
            r.err_mesh
        );
    }
    std::fs::write(path, s).with_context(|| format!("cannot write {}", path.display()))
}

/// A CSV field, quoted when it holds a comma or a quote.
fn csv_field(s: &str) -> String {
    if s.contains([',', '"']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// Splits one CSV line, honouring quoted fields.
fn csv_split(line: &str) -> Vec<String> {
    let mut out = vec![String::new()];
    let mut quoted = false;
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '"' if quoted && chars.peek() == Some(&'"') => {
                chars.next();
                out.last_mut().unwrap().push('"');
            }
            '"' => quoted = !quoted,
            ',' if !quoted => out.push(String::new()),
            c => out.last_mut().unwrap().push(c),
        }
    }
    out
}

/// The rows of a study's CSV that the plot needs.
fn read_csv(path: &Path) -> Result<Vec<RunResult>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut lines = text.lines();
    let header = csv_split(lines.next().context("empty CSV")?);
    let col =
        |name: &str| header.iter().position(|h| *h == name).with_context(|| format!("no column {name}"));
    let (c_case, c_window, c_label, c_wall, c_err, c_n) =
        (col("case")?, col("window")?, col("integrator")?, col("wall_s")?, col("err_observable")?, col("n")?);
    let mut rows = Vec::new();
    for line in lines {
        let f = csv_split(line);
        let num = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(f64::NAN);
        let text = |i: usize| f.get(i).map_or("", |s| s.as_str());
        rows.push(RunResult {
            case: if text(c_case) == "wall" { Case::Wall } else { Case::Free },
            n: num(c_n) as usize,
            window: if text(c_window) == "short" { "short" } else { "full" },
            t_end: f64::NAN,
            label: text(c_label).to_string(),
            dt: None,
            wall_s: num(c_wall),
            evals: 0,
            steps: 0,
            rejected: (0, 0),
            outcome: String::new(),
            observable: f64::NAN,
            b: f64::NAN,
            positions: Vec::new(),
            err_obs: num(c_err),
            err_pos: f64::NAN,
            err_mesh: f64::NAN,
        });
    }
    Ok(rows)
}

/// The plot's families of runs: (label prefix, legend name, colour), the first prefix that
/// matches a run's label wins.
const FAMILIES: [(&str, &str, RGBColor); 6] = [
    ("euler, paper", "euler, paper dt", RGBColor(200, 30, 30)),
    ("euler", "euler at its limit", RGBColor(240, 140, 20)),
    ("rk4", "rk4 at its limit", RGBColor(150, 80, 200)),
    ("bs23", "bs23", RGBColor(30, 150, 60)),
    ("rosw", "rosw", RGBColor(0, 170, 170)),
    ("rkc", "rkc", RGBColor(30, 90, 200)),
];

fn family(label: &str) -> (&'static str, RGBColor) {
    let f = FAMILIES.iter().find(|f| label.starts_with(f.0)).unwrap_or(&FAMILIES[FAMILIES.len() - 1]);
    (f.1, f.2)
}

fn plot(path: &Path, rows: &[RunResult]) -> Result<()> {
    let root = SVGBackend::new(path, (1000, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
    let panels = root.split_evenly((2, 1));
    for (panel, case) in panels.iter().zip([Case::Wall, Case::Free]) {
        let pts: Vec<(&RunResult, f64, f64)> = rows
            .iter()
            .filter(|r| r.case == case && r.window == "short" && !r.label.contains("reference"))
            .filter(|r| r.err_obs.is_finite() && r.err_obs > 0.0)
            .map(|r| (r, r.wall_s.max(1e-4), r.err_obs))
            .collect();
        if pts.is_empty() {
            continue;
        }
        let (xmin, xmax) = pts.iter().fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p.1), a.1.max(p.1)));
        let (ymin, ymax) = pts.iter().fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p.2), a.1.max(p.2)));
        let title = match case {
            Case::Wall => "beside a wall: error of d(t) vs wall time (short window)",
            Case::Free => "free space: error of v_sed(t) vs wall time (short window)",
        };
        let mut chart = ChartBuilder::on(panel)
            .caption(title, ("sans-serif", 20))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(70)
            // a decade and a bit of room right of the slowest run: the legend sits there, over
            // no point (it hid one when the axis ended at twice the slowest run)
            .build_cartesian_2d((xmin / 2.0..xmax * 20.0).log_scale(), (ymin / 3.0..ymax * 3.0).log_scale())
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        chart
            .configure_mesh()
            .x_desc("wall time [s]")
            .y_desc("relative error")
            .y_label_formatter(&|v| format!("{v:.0e}"))
            .draw()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        for fam in FAMILIES.map(|f| f.1) {
            let series: Vec<(f64, f64)> =
                pts.iter().filter(|p| family(&p.0.label).0 == fam).map(|p| (p.1, p.2)).collect();
            if series.is_empty() {
                continue;
            }
            let color =
                pts.iter().find(|p| family(&p.0.label).0 == fam).map(|p| family(&p.0.label).1).unwrap();
            chart
                .draw_series(series.iter().map(|&(x, y)| Circle::new((x, y), 5, color.filled())))
                .map_err(|e| anyhow::anyhow!("{e}"))?
                .label(fam)
                .legend(move |(x, y)| Circle::new((x, y), 5, color.filled()));
        }
        // Pareto front: runs no other run beats in both cost and error
        let mut front: Vec<(f64, f64)> =
            pts.iter().filter(|p| !pts.iter().any(|q| q.1 < p.1 && q.2 < p.2)).map(|p| (p.1, p.2)).collect();
        front.sort_by(|a, b| a.0.total_cmp(&b.0));
        chart
            .draw_series(LineSeries::new(front, BLACK.stroke_width(1)))
            .map_err(|e| anyhow::anyhow!("{e}"))?
            .label("Pareto front")
            .legend(|(x, y)| PathElement::new(vec![(x - 10, y), (x + 10, y)], BLACK));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn write_report(
    path: &Path,
    rows: &[RunResult],
    limits: &[(Case, usize, f64, f64, f64)],
    threads: usize,
    elapsed: f64,
    command: &str,
    window: f64,
    wall_t_end: f64,
) -> Result<()> {
    let mut s = String::new();
    let _ = writeln!(s, "# What accuracy costs in time\n");
    let _ = writeln!(
        s,
        "Generated by `{command}` ({elapsed:.0} s, {threads} threads, on {}). Every number below comes from that run.\n",
        machine()
    );
    let _ = writeln!(
        s,
        "Cases: E_G = 8, Ca = 0.01, phi = 90, beside a vertical wall at d0 = 1.5 (observable: the \
         wall-normal distance d at the end) and in free space (observable: the settling velocity \
         v_sed at the end). `err obs` is the relative error of the observable against RKC at tol 1e-9 \
         on the same mesh (the time-integration error), `err pos` the RMS node-position error against \
         it (units of a), `err mesh` the relative difference from the finest mesh's reference (the \
         discretisation error). The fixed-step methods run only in the short window (t = {window}); \
         their cost over the full window is extrapolated linearly from it.\n"
    );
    let _ = writeln!(s, "## Forward Euler's real stability limit\n");
    let _ = writeln!(
        s,
        "Found by running Euler for 3000 steps at trial steps around the power-iteration estimate.\n"
    );
    let _ =
        writeln!(s, "| case | n | paper dt | largest stable dt | smallest unstable dt | limit / paper dt |");
    let _ = writeln!(s, "|---|---|---|---|---|---|");
    for (case, n, paper, lo, hi) in limits {
        let _ =
            writeln!(s, "| {} | {n} | {paper:.3e} | {lo:.3e} | {hi:.3e} | {:.1} |", case.name(), lo / paper);
    }
    // headline: the reference wall case at n = 25
    if let (Some(fast), Some(euler), Some(limit)) = (
        best_full(rows, 25, 0.005),
        rows.iter().find(|r| {
            r.case == Case::Wall && r.n == 25 && r.window == "short" && r.label == "euler, paper dt"
        }),
        rows.iter().find(|r| {
            r.case == Case::Wall && r.n == 25 && r.window == "short" && r.label == "euler, 0.95 x limit"
        }),
    ) {
        let scale = wall_t_end / euler.t_end;
        let (te, tl) = (euler.wall_s * scale, limit.wall_s * scale);
        let _ = writeln!(s, "\n## The paper's reference wall case (n = 25, t_end = {wall_t_end})\n");
        let _ = writeln!(
            s,
            "Fastest run with d(t_end) within 0.5 % of the reference: **{}**, {:.1} s wall time \
             (d error {:.2e}, {} evaluations, {} steps, {} + {} rejected). Forward Euler at the paper's dt: \
             {:.0} s extrapolated from t = {} ({:.0}x slower); at 0.95 x its own stability limit: {:.0} s \
             ({:.1}x slower).\n",
            fast.label,
            fast.wall_s,
            fast.err_obs,
            fast.evals,
            fast.steps,
            fast.rejected.0,
            fast.rejected.1,
            te,
            euler.t_end,
            te / fast.wall_s,
            tl,
            tl / fast.wall_s
        );
    }
    for (case, title) in [(Case::Wall, "Beside a wall"), (Case::Free, "Free space")] {
        for window_name in ["full", "short"] {
            let _ = writeln!(s, "\n## {title}, {window_name} window\n");
            let _ = writeln!(
                s,
                "| n | integrator | dt | wall s | evals | steps | rejected (err/fail) | observable | err obs | err pos | err mesh | outcome |"
            );
            let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|---|");
            for r in rows.iter().filter(|r| r.case == case && r.window == window_name) {
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | {:.2} | {} | {} | {}/{} | {:.9} | {:.1e} | {:.1e} | {:.1e} | {} |",
                    r.n,
                    r.label,
                    r.dt.map_or("adaptive".into(), |d| format!("{d:.2e}")),
                    r.wall_s,
                    r.evals,
                    r.steps,
                    r.rejected.0,
                    r.rejected.1,
                    r.observable,
                    r.err_obs,
                    r.err_pos,
                    r.err_mesh,
                    r.outcome
                );
            }
        }
    }
    let _ = writeln!(s, "\n![error against cost](accuracy.svg)\n");
    std::fs::write(path, s).with_context(|| format!("cannot write {}", path.display()))
}

/// The fastest full-window wall run at mesh n whose observable error is within `tol`.
fn best_full(rows: &[RunResult], n: usize, tol: f64) -> Option<&RunResult> {
    rows.iter()
        .filter(|r| r.case == Case::Wall && r.n == n && r.window == "full" && !r.label.contains("reference"))
        .filter(|r| r.err_obs <= tol)
        .min_by(|a, b| a.wall_s.total_cmp(&b.wall_s))
}

/// CPU model and core count, for the report.
pub fn machine() -> String {
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    format!("{model}, {cores} cores")
}

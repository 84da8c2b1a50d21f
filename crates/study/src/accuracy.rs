//! `settle study accuracy`'s computation: what accuracy costs in time. The reference cases
//! over mesh resolutions and integrators, each run's wall time, evaluations, steps and
//! rejections, and the error of its observables against a converged reference (RKC at
//! tol 1e-9 on the same mesh, and the finest mesh for the discretisation error); the
//! largest stable forward-Euler step by bisection. The binary writes the CSV, the plot
//! and the report.

use std::fmt::Write as _;
use std::time::Instant;

use sheet_core::scene::{Preconditioner, StepSize, WallSpec};
use sheet_core::vec3::{norm, sub};
use sheet_core::{Exec, Method, Outcome, Scene, SceneSpec, Simulation};

use crate::error::StudyError;

/// The study's reference cases.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Case {
    /// Beside a vertical wall.
    Wall,
    /// Free space.
    Free,
}

impl Case {
    /// Its name in tables (`wall`, `free`).
    pub fn name(self) -> &'static str {
        match self {
            Case::Wall => "wall",
            Case::Free => "free",
        }
    }
}

/// The reference scenes: E_G = 8, phi = 90; beside a vertical wall at d0 = 1.5, or in free
/// space.
pub fn scene(case: Case, n: usize, t_end: f64) -> SceneSpec {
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

/// One integrator setting of the study.
#[derive(Debug, Clone)]
pub struct Config {
    /// Its name in tables.
    pub label: String,
    /// The integrator.
    pub method: Method,
    /// A fixed step, or adaptive.
    pub dt: Option<f64>,
    /// The adaptive methods' tolerance.
    pub tol: f64,
}

impl Config {
    /// How it integrates (with the default preconditioner).
    pub fn integration(&self) -> Integration {
        Integration {
            method: self.method,
            dt: self.dt,
            tol: self.tol,
            preconditioner: Preconditioner::default(),
        }
    }
}

/// One run of the study and its errors.
#[derive(Debug, Clone)]
pub struct RunResult {
    /// The reference case.
    pub case: Case,
    /// Nodes per side.
    pub n: usize,
    /// `short` or `full`.
    pub window: &'static str,
    /// The window's end time.
    pub t_end: f64,
    /// The setting's name.
    pub label: String,
    /// Its fixed step, if any.
    pub dt: Option<f64>,
    /// Wall seconds of the run.
    pub wall_s: f64,
    /// Evaluations of the right-hand side.
    pub evals: u64,
    /// Steps taken.
    pub steps: u64,
    /// Steps rejected (by the error test, by a failure).
    pub rejected: (u64, u64),
    /// How it ended.
    pub outcome: String,
    /// The observable at the end: d beside the wall, v_sed in free space.
    pub observable: f64,
    /// Final wrinkling.
    pub b: f64,
    /// Final positions.
    pub positions: Vec<[f64; 3]>,
    /// Relative error of the observable against the same mesh's reference.
    pub err_obs: f64,
    /// RMS distance of the positions from the reference's.
    pub err_pos: f64,
    /// Relative error of the observable against the finest mesh's reference.
    pub err_mesh: f64,
}

/// The case's observable in a sample.
pub fn observable(case: Case, s: &sheet_core::Sample) -> f64 {
    match case {
        Case::Wall => s.d.unwrap_or(f64::NAN),
        Case::Free => s.v_sed,
    }
}

/// How a run of the study integrates: the method, a fixed step `dt` or adaptive at `tol`,
/// and (rosw) the preconditioner.
#[derive(Debug, Clone, Copy)]
pub struct Integration {
    /// The integrator.
    pub method: Method,
    /// A fixed step, or adaptive.
    pub dt: Option<f64>,
    /// The adaptive methods' tolerance.
    pub tol: f64,
    /// rosw's preconditioner.
    pub preconditioner: Preconditioner,
}

/// Runs the reference scene of `case` on an n x n mesh to `t_end` as `how` says; returns
/// the simulation, its outcome and the wall seconds of the run.
pub fn run_timed(
    case: Case,
    n: usize,
    t_end: f64,
    how: Integration,
    exec: Exec,
) -> Result<(Simulation, Outcome, f64), StudyError> {
    let Integration { method, dt, tol, preconditioner } = how;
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
    let mut sim = Simulation::new(Scene::new(spec, exec)?)?;
    let start = Instant::now();
    let outcome = sim.run(&mut |_, _| true);
    Ok((sim, outcome, start.elapsed().as_secs_f64()))
}

/// One run of the study (its errors not yet set).
pub fn run_one(
    case: Case,
    n: usize,
    window: &'static str,
    t_end: f64,
    cfg: &Config,
    exec: Exec,
) -> Result<RunResult, StudyError> {
    let (sim, outcome, wall_s) = run_timed(case, n, t_end, cfg.integration(), exec)?;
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
    Ok(r)
}

/// The largest forward-Euler step that stays stable over `steps` steps from t = 0, by
/// search around the power-iteration estimate: (largest stable, smallest unstable).
pub fn euler_limit(case: Case, n: usize, exec: Exec) -> Result<(f64, f64), StudyError> {
    let probe = Simulation::new(Scene::new(scene(case, n, 1.0), exec)?)?;
    let estimate = probe.stability().dt_limit;
    // 3000 Euler steps (tol is read only by the adaptive methods)
    let stable = |dt: f64| -> Result<bool, StudyError> {
        let (sim, outcome, _) = run_timed(
            case,
            n,
            3000.0 * dt,
            Integration {
                method: Method::Euler,
                dt: Some(dt),
                tol: 1e-5,
                preconditioner: Preconditioner::default(),
            },
            exec,
        )?;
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

/// The largest stable forward-Euler step of a mesh: (case, n, the paper's dt, largest
/// stable, smallest unstable).
pub type Limit = (Case, usize, f64, f64, f64);

/// The whole study: every mesh of `meshes`, both cases, the short window (every
/// integrator) and the full one (the adaptive stiff ones), errors set; `on_mesh` and
/// `on_run` are told each mesh as it starts and each run as it ends.
pub fn study(
    meshes: &[usize],
    wall_t_end: f64,
    free_t_end: f64,
    window: f64,
    exec: Exec,
    mut on_mesh: impl FnMut(Case, usize),
    mut on_run: impl FnMut(&RunResult),
) -> Result<(Vec<RunResult>, Vec<Limit>), StudyError> {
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
            on_mesh(case, n);
            let (lo, hi) = euler_limit(case, n, exec)?;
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
                let mut reference_run = run_one(case, n, window_name, t_end, &reference, exec)?;
                on_run(&reference_run);
                let mut runs: Vec<RunResult> = Vec::new();
                for cfg in &configs {
                    let r = run_one(case, n, window_name, t_end, cfg, exec)?;
                    on_run(&r);
                    runs.push(r);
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
    Ok((rows, limits))
}

/// The fastest full-window wall run at mesh n whose observable error is within `tol`.
pub fn best_full(rows: &[RunResult], n: usize, tol: f64) -> Option<&RunResult> {
    rows.iter()
        .filter(|r| r.case == Case::Wall && r.n == n && r.window == "full" && !r.label.contains("reference"))
        .filter(|r| r.err_obs <= tol)
        .min_by(|a, b| a.wall_s.total_cmp(&b.wall_s))
}

/// How the study was run, for its report.
#[derive(Debug, Clone, Copy)]
pub struct Provenance<'a> {
    /// The command line.
    pub command: &'a str,
    /// Its wall time, seconds.
    pub elapsed_s: f64,
    /// Threads of the runs.
    pub threads: usize,
    /// The machine (CPU model and cores).
    pub machine: &'a str,
    /// The short window's end time.
    pub window: f64,
    /// The wall case's full window.
    pub wall_t_end: f64,
}

/// The study's report (Markdown): the cases, forward Euler's limits, the headline of the
/// reference wall case, a table per case and window.
pub fn markdown(rows: &[RunResult], limits: &[Limit], p: &Provenance<'_>) -> String {
    let mut s = intro(limits, p);
    s.push_str(&headline(rows, p.wall_t_end));
    s.push_str(&tables(rows));
    s.push_str("\n![error against cost](accuracy.svg)\n\n");
    s
}

fn intro(limits: &[Limit], p: &Provenance<'_>) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# What accuracy costs in time\n");
    let _ = writeln!(
        s,
        "Generated by `{}` ({:.0} s, {} threads, on {}). Every number below comes from that run.\n",
        p.command, p.elapsed_s, p.threads, p.machine
    );
    let _ = writeln!(
        s,
        "Cases: E_G = 8, Ca = 0.01, phi = 90, beside a vertical wall at d0 = 1.5 (observable: the \
         wall-normal distance d at the end) and in free space (observable: the settling velocity \
         v_sed at the end). `err obs` is the relative error of the observable against RKC at tol 1e-9 \
         on the same mesh (the time-integration error), `err pos` the RMS node-position error against \
         it (units of a), `err mesh` the relative difference from the finest mesh's reference (the \
         discretisation error). The fixed-step methods run only in the short window (t = {}); \
         their cost over the full window is extrapolated linearly from it.\n",
        p.window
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
    s
}

/// The reference wall case at n = 25: the fastest run within 0.5 % against forward Euler.
fn headline(rows: &[RunResult], wall_t_end: f64) -> String {
    let mut s = String::new();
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
    s
}

/// A table per case and window.
fn tables(rows: &[RunResult]) -> String {
    let mut s = String::new();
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
    s
}

//! `settle bench`: timings measured in one run against baselines measured in the same run.
//! `settle bench kernels` compares the fast velocity engine with the straightforward
//! reference summation on sheets of N = n^2 nodes, free space and beside a wall.

use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use sheet_core::{Method, Outcome};

use sheet_core::kernels::{FastVelocity, Kernel};
use sheet_core::mesh::Mesh;
use sheet_core::rng::SplitMix64;
use sheet_core::scene::Preconditioner;
use sheet_core::vec3::{norm, sub, V3};
use study::accuracy::{euler_limit, run_timed, scene, Case, Integration};

/// The benchmarks' threads: the global pool's (`--threads`).
fn exec() -> sheet_core::Exec {
    sheet_core::Exec::threads(rayon::current_num_threads())
}

/// Arguments of `settle bench`.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    what: What,
}

#[derive(clap::Subcommand)]
enum What {
    /// Whole runs of the paper's reference wall case (E_G = 8, alpha = 0, d0 = 1.5, phi = 90):
    /// RKC against forward Euler at the paper's dt and at its own stability limit, the
    /// Euler runs over a short window and extrapolated.
    Runs {
        /// Nodes per side.
        #[arg(long, default_value_t = 25)]
        n: usize,
        /// Simulated end time.
        #[arg(long, default_value_t = 300.0)]
        t_end: f64,
        /// RKC tolerance.
        #[arg(long, default_value_t = 1e-4)]
        tol: f64,
        /// Window of the Euler runs.
        #[arg(long, default_value_t = 2.0)]
        window: f64,
        /// Tolerance of the converged RKC reference for d(t_end) (0: skip it).
        #[arg(long, default_value_t = 1e-8)]
        reference_tol: f64,
    },
    /// Whole runs of the reference wall case with RKC and the linearly implicit ROS34PW2
    /// at several tolerances, each against a converged reference of d(t_end); the best
    /// setting of each that keeps d within --accuracy, and their ratio.
    Integrators {
        /// Nodes per side (one table per mesh).
        #[arg(long, value_delimiter = ',', default_value = "25")]
        n: Vec<usize>,
        /// Simulated end time.
        #[arg(long, default_value_t = 300.0)]
        t_end: f64,
        /// Tolerances tried for each integrator.
        #[arg(long, value_delimiter = ',', default_value = "1e-3,1e-4,1e-5")]
        tols: Vec<f64>,
        /// Tolerance of the RKC reference.
        #[arg(long, default_value_t = 1e-8)]
        reference_tol: f64,
        /// The accuracy a setting must keep: |d - d_ref| / d_ref.
        #[arg(long, default_value_t = 5e-3)]
        accuracy: f64,
        /// Also run rosw with the dense preconditioner (run.preconditioner = "dense";
        /// minutes per run at n = 49).
        #[arg(long)]
        dense: bool,
    },
    /// The job store (SQLite or PostgreSQL): claim latency among many queued jobs, worker
    /// processes on short jobs (nothing lost or doubled, claim-to-start time), and the
    /// store's share of real jobs' wall time.
    Store(crate::bench_store::StoreArgs),
    /// Typed series at scale: a store filled with `--jobs` x `--samples` sample rows, and
    /// the series view queried by parameter and time (median of runs, the query plan).
    Series(crate::bench_series::SeriesArgs),
    /// The dashboard's pages over a campaign of 10^5 jobs (half finished and labelled).
    Serve(crate::bench_serve::ServeBenchArgs),
    /// Velocity kernels: reference vs fast, ns per pair and ms per evaluation.
    Kernels {
        /// Nodes per side of the test sheets.
        #[arg(long, value_delimiter = ',', default_value = "13,25,49")]
        n: Vec<usize>,
        /// Seconds of timing per kernel and size, for the reference and the fast engine
        /// together (alternating batches; each figure is the median batch).
        #[arg(long, default_value_t = 2.0)]
        seconds: f64,
    },
}

/// A gently bent sheet 0.6 a from the wall (or in free space), with forces like gravity's.
fn sheet(n: usize) -> Result<(Vec<V3>, Vec<V3>)> {
    let mesh = Mesh::square(n).with_context(|| format!("--n {n}"))?;
    let mut g = SplitMix64::new(42);
    let x = mesh
        .rest
        .iter()
        .map(|p| [p[0], 1.6 + 0.1 * (1.3 * p[0]).sin() + 1e-3 * g.symmetric(), p[1]])
        .collect();
    let f = mesh.areas.iter().map(|a| [*a, 1e-3 * g.symmetric(), 0.0]).collect();
    Ok((x, f))
}

/// Rounds of the kernel timing: the reference and the fast engine alternate, one batch
/// each per round, so that a slow spell of a shared machine hits both alike.
const ROUNDS: usize = 9;

/// Mean seconds per call of `f` over a batch lasting at least `seconds` (3 calls at least).
fn batch(seconds: f64, f: &mut impl FnMut()) -> f64 {
    let start = Instant::now();
    let mut reps = 0u32;
    while start.elapsed().as_secs_f64() < seconds || reps < 3 {
        f();
        reps += 1;
    }
    start.elapsed().as_secs_f64() / reps as f64
}

/// Median seconds per call of `a` and of `b` over ROUNDS alternating batches of
/// `seconds / ROUNDS` each, after a warm-up call of each.
fn time_pair(seconds: f64, mut a: impl FnMut(), mut b: impl FnMut()) -> (f64, f64) {
    a();
    b();
    let (mut ta, mut tb) = (Vec::with_capacity(ROUNDS), Vec::with_capacity(ROUNDS));
    for _ in 0..ROUNDS {
        ta.push(batch(seconds / ROUNDS as f64, &mut a));
        tb.push(batch(seconds / ROUNDS as f64, &mut b));
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    (median(ta), median(tb))
}

pub fn run(args: Args) -> Result<ExitCode> {
    match args.what {
        What::Kernels { n, seconds } => kernels(&n, seconds),
        What::Store(a) => crate::bench_store::run(a),
        What::Series(a) => crate::bench_series::run(a),
        What::Serve(a) => crate::bench_serve::run(a),
        What::Runs { n, t_end, tol, window, reference_tol } => runs(n, t_end, tol, window, reference_tol),
        What::Integrators { n, t_end, tols, reference_tol, accuracy, dense } => {
            integrators(&n, t_end, &tols, reference_tol, accuracy, dense)
        }
    }
}

fn kernels(sizes: &[usize], seconds: f64) -> Result<ExitCode> {
    anyhow::ensure!(seconds.is_finite() && seconds > 0.0, "--seconds {seconds} must be positive");
    // every size checked before any timing starts
    let sheets = sizes.iter().map(|&n| Ok((n, sheet(n)?))).collect::<Result<Vec<_>>>()?;
    let threads = rayon::current_num_threads();
    println!(
        "kernels on {threads} threads; baseline: straightforward scalar summation (libm erf/exp), same run; \
         median of {ROUNDS} alternating batches each"
    );
    println!("| kernel | N | reference ms | fast ms | reference ns/pair | fast ns/pair | speed-up | max rel. diff |");
    println!("|---|---|---|---|---|---|---|---|");
    for (n, (x, f)) in sheets {
        let nodes = x.len();
        let pairs = (nodes * nodes) as f64;
        let kappa = 2.1842 * (n - 1) as f64 / 2.0;
        for kernel in [Kernel::Stokeslet { kappa, eta: 1.0 }, Kernel::Blakelet { kappa, eta: 1.0 }] {
            let mut want = vec![[0.0; 3]; nodes];
            let mut engine = FastVelocity::new(kernel, nodes, threads);
            let mut got = vec![[0.0; 3]; nodes];
            let (t_ref, t_fast) = time_pair(
                seconds,
                || kernel.velocities(&x, &f, &x, &mut want),
                || engine.velocities(&x, &f, &mut got),
            );
            let scale = want.iter().map(|v| norm(*v)).fold(0.0, f64::max);
            let diff = got.iter().zip(&want).map(|(a, b)| norm(sub(*a, *b))).fold(0.0, f64::max) / scale;
            println!(
                "| {} | {nodes} | {:.3} | {:.4} | {:.2} | {:.3} | {:.1}x | {diff:.1e} |",
                kernel.name(),
                t_ref * 1e3,
                t_fast * 1e3,
                t_ref * 1e9 / pairs,
                t_fast * 1e9 / pairs,
                t_ref / t_fast
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// `settle bench integrators`.
fn integrators(
    ns: &[usize],
    t_end: f64,
    tols: &[f64],
    reference_tol: f64,
    accuracy: f64,
    dense: bool,
) -> Result<ExitCode> {
    println!(
        "reference wall case (E_G = 8, alpha = 0, d0 = 1.5, phi = 90), t_end = {t_end}, {} threads on {}",
        rayon::current_num_threads(),
        crate::studies::machine()
    );
    for &n in ns {
        let (ref_s, _, d_ref) = timed(n, t_end, Method::Rkc, None, reference_tol)?;
        println!("\nn = {n}: reference rkc tol {reference_tol:e}: {ref_s:.1} s, d(t_end) = {d_ref:.9}\n");
        println!("| integrator | tol | wall s | evaluations | steps | d(t_end) | rel. error of d |");
        println!("|---|---|---|---|---|---|---|");
        let mut best: Vec<(&str, f64, f64)> = Vec::new();
        let mut configs = vec![
            ("rkc", Method::Rkc, Preconditioner::Sparse),
            ("rosw", Method::Rosw, Preconditioner::Sparse),
        ];
        if dense {
            configs.push(("rosw (dense)", Method::Rosw, Preconditioner::Dense));
        }
        for (name, method, pre) in configs {
            for &tol in tols {
                let (sim, outcome, wall) = run_timed(
                    Case::Wall,
                    n,
                    t_end,
                    Integration { method, dt: None, tol, preconditioner: pre },
                    exec(),
                )?;
                let d = sim.samples().last().and_then(|s| s.d).unwrap_or(f64::NAN);
                let err = ((d - d_ref) / d_ref).abs();
                let steps = sim.adaptive_stats().map_or(0, |s| s.steps);
                let note =
                    if outcome == Outcome::Completed { String::new() } else { format!(" ({outcome:?})") };
                println!(
                    "| {name} | {tol:e} | {wall:.2} | {} | {steps} | {d:.9} | {err:.2e}{note} |",
                    sim.evals()
                );
                if outcome == Outcome::Completed && err <= accuracy {
                    best.push((name, tol, wall));
                }
            }
        }
        let fastest = |m: &str| best.iter().filter(|b| b.0 == m).min_by(|a, b| a.2.total_cmp(&b.2)).copied();
        if let (Some(r), Some(w)) = (fastest("rkc"), fastest("rosw (dense)")) {
            println!(
                "\nn = {n}, within {accuracy:e} of the reference: rkc at its best (tol {:e}) {:.2} s, rosw with the dense preconditioner at its best (tol {:e}) {:.2} s: {:.1}x",
                r.1,
                r.2,
                w.1,
                w.2,
                r.2 / w.2
            );
        }
        if let (Some(r), Some(w)) = (fastest("rkc"), fastest("rosw")) {
            println!(
                "\nn = {n}, within {accuracy:e} of the reference: rkc at its best (tol {:e}) {:.2} s, rosw at its best (tol {:e}) {:.2} s: {:.1}x",
                r.1,
                r.2,
                w.1,
                w.2,
                r.2 / w.2
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// Runs one configuration; returns (wall seconds, evaluations, d at the end).
fn timed(n: usize, t_end: f64, method: Method, dt: Option<f64>, tol: f64) -> Result<(f64, u64, f64)> {
    let (sim, outcome, wall) = run_timed(
        Case::Wall,
        n,
        t_end,
        Integration { method, dt, tol, preconditioner: Preconditioner::default() },
        exec(),
    )?;
    anyhow::ensure!(outcome == Outcome::Completed, "{} run ended as {outcome:?}", method.name());
    let d = sim.samples().last().and_then(|s| s.d).unwrap_or(f64::NAN);
    Ok((wall, sim.evals(), d))
}

fn runs(n: usize, t_end: f64, tol: f64, window: f64, reference_tol: f64) -> Result<ExitCode> {
    println!(
        "reference wall case, n = {n}, t_end = {t_end}, {} threads on {}",
        rayon::current_num_threads(),
        crate::studies::machine()
    );
    let (rkc_s, rkc_evals, d) = timed(n, t_end, Method::Rkc, None, tol)?;
    println!("rkc tol {tol:e}: {rkc_s:.1} s, {rkc_evals} evaluations, d(t_end) = {d:.9}");
    if reference_tol > 0.0 {
        let (ref_s, _, d_ref) = timed(n, t_end, Method::Rkc, None, reference_tol)?;
        println!(
            "rkc tol {reference_tol:e} (reference): {ref_s:.1} s, d(t_end) = {d_ref:.9}; relative error of d: {:.2e}",
            ((d - d_ref) / d_ref).abs()
        );
    }
    let paper = scene(Case::Wall, n, 1.0).paper_dt();
    let (e_s, _, _) = timed(n, window, Method::Euler, Some(paper), tol)?;
    let e_full = e_s * t_end / window;
    println!(
        "euler at the paper's dt {paper:.3e}: {e_s:.1} s for t = {window}, {e_full:.0} s extrapolated: {:.1}x the rkc run",
        e_full / rkc_s
    );
    let (limit, unstable) = euler_limit(Case::Wall, n, exec())?;
    let (l_s, _, _) = timed(n, window, Method::Euler, Some(0.95 * limit), tol)?;
    let l_full = l_s * t_end / window;
    println!(
        "euler at 0.95 x its stability limit ({limit:.3e} stable, {unstable:.3e} not): {l_s:.1} s for t = {window}, {l_full:.0} s extrapolated: {:.1}x the rkc run",
        l_full / rkc_s
    );
    Ok(ExitCode::SUCCESS)
}

//! `settle bench`: timings measured in one run against baselines measured in the same run.
//! `settle bench kernels` compares the fast velocity engine with the straightforward
//! reference summation on sheets of N = n^2 nodes, free space and beside a wall.

use std::process::ExitCode;
use std::time::Instant;

use anyhow::Result;
use sheet_core::kernels::{FastVelocity, Kernel};
use sheet_core::mesh::Mesh;
use sheet_core::rng::SplitMix64;
use sheet_core::vec3::{norm, sub, V3};

/// Arguments of `settle bench`.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    what: What,
}

#[derive(clap::Subcommand)]
enum What {
    /// Velocity kernels: reference vs fast, ns per pair and ms per evaluation.
    Kernels {
        /// Nodes per side of the test sheets.
        #[arg(long, value_delimiter = ',', default_value = "13,25,49")]
        n: Vec<usize>,
        /// Minimum seconds of timing per case.
        #[arg(long, default_value_t = 1.0)]
        seconds: f64,
    },
}

/// A gently bent sheet 0.6 a from the wall (or in free space), with forces like gravity's.
fn sheet(n: usize) -> (Vec<V3>, Vec<V3>) {
    let mesh = Mesh::square(n).expect("n >= 3");
    let mut g = SplitMix64::new(42);
    let x = mesh
        .rest
        .iter()
        .map(|p| [p[0], 1.6 + 0.1 * (1.3 * p[0]).sin() + 1e-3 * g.symmetric(), p[1]])
        .collect();
    let f = mesh.areas.iter().map(|a| [*a, 1e-3 * g.symmetric(), 0.0]).collect();
    (x, f)
}

fn time(seconds: f64, mut f: impl FnMut()) -> f64 {
    f();
    let start = Instant::now();
    let mut reps = 0u32;
    while start.elapsed().as_secs_f64() < seconds || reps < 3 {
        f();
        reps += 1;
    }
    start.elapsed().as_secs_f64() / reps as f64
}

pub fn run(args: Args) -> Result<ExitCode> {
    match args.what {
        What::Kernels { n, seconds } => kernels(&n, seconds),
    }
}

fn kernels(sizes: &[usize], seconds: f64) -> Result<ExitCode> {
    let threads = rayon::current_num_threads();
    println!(
        "kernels on {threads} threads; baseline: straightforward scalar summation (libm erf/exp), same run"
    );
    println!("| kernel | N | reference ms | fast ms | reference ns/pair | fast ns/pair | speed-up | max rel. diff |");
    println!("|---|---|---|---|---|---|---|---|");
    for &n in sizes {
        let (x, f) = sheet(n);
        let nodes = x.len();
        let pairs = (nodes * nodes) as f64;
        let kappa = 2.1842 * (n - 1) as f64 / 2.0;
        for kernel in [Kernel::Stokeslet { kappa, eta: 1.0 }, Kernel::Blakelet { kappa, eta: 1.0 }] {
            let mut want = vec![[0.0; 3]; nodes];
            let t_ref = time(seconds, || kernel.velocities(&x, &f, &x, &mut want));
            let mut engine = FastVelocity::new(kernel, nodes, threads);
            let mut got = vec![[0.0; 3]; nodes];
            let t_fast = time(seconds, || engine.velocities(&x, &f, &mut got));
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

//! settle: run, resume and analyse campaigns of an elastic sheet sedimenting in Stokes
//! flow. This file parses the command line and dispatches; each command lives in its own
//! module and is a thin layer over the library crates.

mod bench;
mod probe;
mod progress;
mod rigid;
mod simulate;
mod study;

use std::process::ExitCode;

use anyhow::Result;
use clap::{Parser, Subcommand};

/// Command-line interface.
#[derive(Parser)]
#[command(
    name = "settle",
    version,
    about = "Elastic sheets sedimenting in Stokes flow: simulate, probe kernels, check against rigid-body hydrodynamics"
)]
struct Cli {
    /// Worker threads for the velocity sums (default: all cores). Results do not depend on it.
    #[arg(long, global = true)]
    threads: Option<usize>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run one scene file and write samples.csv, summary.json and the final mesh to --out.
    Simulate(simulate::Args),
    /// Evaluate a fluid kernel: JSON on stdin, velocities as JSON on stdout.
    Probe(probe::Args),
    /// Rigid-body settling velocity of a scene's initial sheet (dense mobility solve).
    Rigid(rigid::Args),
    /// Benchmarks measured against baselines in the same run.
    Bench(bench::Args),
    /// Studies: what accuracy costs in time.
    Study(study::Args),
}

fn run() -> Result<ExitCode> {
    let cli = Cli::parse();
    if let Some(t) = cli.threads {
        anyhow::ensure!(t >= 1, "--threads must be at least 1 (got {t})");
        rayon::ThreadPoolBuilder::new().num_threads(t).build_global()?;
    }
    match cli.command {
        Command::Simulate(a) => simulate::run(a),
        Command::Probe(a) => probe::run(a),
        Command::Rigid(a) => rigid::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Study(a) => study::run(a),
    }
}

fn main() -> ExitCode {
    match run() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}

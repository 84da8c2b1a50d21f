//! settle: run, resume and analyse campaigns of an elastic sheet sedimenting in Stokes
//! flow. This file parses the command line and dispatches; each command lives in its own
//! module and is a thin layer over the library crates.

mod atlas;
mod bench;
mod bench_series;
mod bench_serve;
mod bench_store;
mod build_info;
mod campaign;
mod certify;
mod db;
mod exact;
mod export;
mod frames;
mod map;
mod parquet_out;
mod plot;
mod probe;
mod progress;
mod refine;
mod render;
mod report;
mod rigid;
mod rigid_glide;
mod rocrate;
mod sensitivity;
mod serve;
mod shards;
mod signals;
mod simulate;
mod slurm;
mod studies;
mod tables;
mod verify;

use std::process::ExitCode;

use anyhow::Result;
use clap::{Parser, Subcommand};

/// Command-line interface.
#[derive(Parser)]
#[command(
    name = "settle",
    version,
    about = "Elastic sheets sedimenting in Stokes flow: campaigns on a crash-safe job store (the main job: `settle run campaigns/demo.toml`), labels, phase tables and figures, sensitivity studies, single runs, kernel probes and benchmarks"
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
    /// The exact continuum reference: a rigid flat plate by a boundary-element solve, in
    /// free space or beside the wall.
    Continuum(exact::Args),
    /// Benchmarks measured against baselines in the same run.
    Bench(bench::Args),
    /// A live dashboard of the store in a browser (read-only; loopback unless a token is
    /// given): campaigns with progress, the phase diagram filling in, every job's page.
    Serve(serve::ServeArgs),
    /// Rerun a finished job and say whether its results are bit-identical (and if not,
    /// which provenance differs). Exit status 4 when they differ.
    Verify(verify::VerifyArgs),
    /// Studies: what accuracy costs in time.
    Study(studies::Args),
    /// Submit a campaign file and work its jobs (default database ./settle.db). Exit status:
    /// 0 every job done, 4 some jobs failed (listed on stderr), 1 an error.
    Run(campaign::RunArgs),
    /// Work whatever is queued. Exit status: 0 nothing failed, 4 some jobs failed (listed on
    /// stderr), 1 an error.
    Work(campaign::WorkCmd),
    /// Jobs by state, running jobs, lost leases, failures by cause.
    Status(campaign::StatusArgs),
    /// A read-only SQL query on the database, as a table, CSV or JSON.
    Query(campaign::QueryArgs),
    /// Spec, hash inputs, attempts, checkpoints of a job, and why it will or will not run.
    Explain(campaign::SelectArgs),
    /// A consistent copy of the database while it may be in use (the -wal file is part of a
    /// live database: copy it with this, not with cp).
    Backup(campaign::BackupArgs),
    /// Queue failed or cancelled jobs (or a whole campaign) again.
    Retry(campaign::SelectArgs),
    /// Cancel queued or running jobs (or a whole campaign).
    Cancel(campaign::SelectArgs),
    /// Label finished runs from their stored time series (no simulation is rerun).
    Classify(tables::ClassifyArgs),
    /// Tables regenerated from the database: `settle table phase-diagram`.
    Table(tables::TableArgs),
    /// SVG figures regenerated from the database (phase diagram, d(t), free-space trends).
    Plot(plot::PlotArgs),
    /// Run a campaign's undetermined (or all) finished runs on to a later t_end from their
    /// last checkpoints, then label and report it as `run` does.
    Extend(campaign::ExtendArgs),
    /// Pictures of a job's sheet in 3D from its stored frames (PNG; --all for a movie's frames).
    Render(render::RenderArgs),
    /// One image of a campaign's final shapes on its (E_G, alpha, d0) grid, each with its label.
    Atlas(atlas::AtlasArgs),
    /// One self-contained HTML report of a campaign (offline, any browser): progress and
    /// cost, the phase table linked to every run, figures, atlas, each run's series, label,
    /// shapes over time, attempts and provenance.
    Report(report::ReportArgs),
    /// Split a campaign's queued jobs into self-contained SQLite files, each to be worked
    /// anywhere with `settle work --db SHARD` (no server needed).
    ExportShards(shards::ExportShardsArgs),
    /// Bring worked shards' results back into the database, matched by job identity (all
    /// or nothing per shard; a second merge of the same shard changes nothing).
    Merge(shards::MergeArgs),
    /// Write (and with --submit, submit) one sbatch script of array tasks, each a worker
    /// on its shard that leaves before the walltime and can resubmit itself.
    Slurm(slurm::SlurmArgs),
    /// Rerun a job and write frames every --dt as a VTK series (equal bit for bit to the
    /// stored frames at the same samples).
    Replay(export::ReplayArgs),
    /// Where the store's frames live: in the database, or in content-addressed NumPy files
    /// in a folder beside it (`--to files`, `--to database`; `--gc` removes unnamed files).
    Frames(frames::FramesArgs),
    /// Export stored results for other tools: `settle export vtk JOB` (ParaView series).
    Export(export::ExportArgs),
    /// Bisect the label boundaries of a campaign along one axis (adds points where
    /// neighbouring labels differ, runs them, repeats); reports each boundary's interval.
    Refine(refine::RefineArgs),
    /// Map the phase boundaries over two axes (E_G x alpha, per value of the others):
    /// adds points where a triangle's corners differ in label, widest first, in batches
    /// of jobs, to a budget or a width; writes the boundaries (Markdown, CSV) and a figure.
    Map(map::MapArgs),
}

fn run() -> Result<ExitCode> {
    let cli = Cli::parse();
    if let Some(t) = cli.threads {
        anyhow::ensure!(t >= 1, "--threads must be at least 1 (got {t})");
        rayon::ThreadPoolBuilder::new().num_threads(t).build_global()?;
    }
    match cli.command {
        Command::Simulate(a) => simulate::run(a, cli.threads.is_some()),
        Command::Probe(a) => probe::run(a),
        Command::Rigid(a) => rigid::run(a),
        Command::Continuum(a) => exact::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Serve(a) => serve::run(a),
        Command::Verify(a) => verify::verify(a),
        Command::Study(a) => studies::run(a),
        Command::Run(a) => campaign::run(a),
        Command::Work(a) => campaign::work(a),
        Command::Status(a) => campaign::status(a),
        Command::Query(a) => campaign::query(a),
        Command::Explain(a) => campaign::explain(a),
        Command::Backup(a) => campaign::backup(a),
        Command::Retry(a) => campaign::retry(a),
        Command::Cancel(a) => campaign::cancel(a),
        Command::Classify(a) => tables::classify(a),
        Command::Table(a) => tables::table(a),
        Command::Plot(a) => plot::plot(a),
        Command::Refine(a) => refine::run(a),
        Command::Map(a) => map::run(a),
        Command::Export(a) => export::run(a),
        Command::Frames(a) => frames::run(a),
        Command::Replay(a) => export::replay(a),
        Command::Render(a) => render::run(a),
        Command::Atlas(a) => atlas::run_atlas(a),
        Command::Report(a) => report::run(a),
        Command::ExportShards(a) => shards::export(a),
        Command::Merge(a) => shards::merge(a),
        Command::Slurm(a) => slurm::run(a),
        Command::Extend(a) => campaign::extend(a),
    }
}

/// Output piped into a reader that stops early (`settle query ... | head`) ends settle
/// quietly, as it would any Unix filter, instead of panicking on the closed pipe.
fn quiet_on_closed_pipe() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let text = info
            .payload()
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| info.payload().downcast_ref::<&str>().copied())
            .unwrap_or("");
        if text.starts_with("failed printing to std") && text.contains("Broken pipe") {
            std::process::exit(141);
        }
        default(info);
    }));
}

fn main() -> ExitCode {
    quiet_on_closed_pipe();
    match run() {
        Ok(code) => code,
        Err(e) => {
            // the last guard of the passwords: whatever error carried a URL, it is shown
            // without its password (the store's errors already name it redacted)
            eprintln!("error: {}", queue::redacted(&format!("{e:#}")));
            ExitCode::from(1)
        }
    }
}

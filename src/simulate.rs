//! `settle simulate SCENE.toml --out DIR`: one scene, run to t_end, with samples.csv,
//! summary.json, final_positions.csv and final_mesh.obj written to DIR.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use runner::{Cost, ResultRecord, SampleRecord, SimulateSummary};
use sheet_core::{Outcome, Scene, SceneSpec, Simulation, MODEL_VERSION};

use crate::db::write_atomic;
use crate::progress::{SimProgress, When};

/// Arguments of `settle simulate`.
#[derive(clap::Args)]
pub struct Args {
    /// Scene file (TOML: [sheet], [wall], [start], [repulsion], [run]).
    scene: PathBuf,
    /// Output directory (created if needed).
    #[arg(long)]
    out: PathBuf,
    /// Progress on stderr.
    #[arg(long, value_enum, default_value = "auto")]
    progress: When,
}

/// Reads and validates a scene file; errors name the file, and the key and value.
pub fn load_scene(path: &Path) -> Result<SceneSpec> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read scene file {}", path.display()))?;
    let table: toml::Table =
        toml::from_str(&text).with_context(|| format!("in scene file {}", path.display()))?;
    anyhow::ensure!(
        !table.is_empty(),
        "scene file {} is empty: it would run the whole default scene (n = 25, t = 300, Euler at the paper's dt: hours); \
         write the tables you mean, e.g. [sheet] and [run] (an empty [sheet] runs the defaults on purpose)",
        path.display()
    );
    let spec: SceneSpec = toml::from_str(&text)
        .map_err(|e| anyhow::anyhow!(sweep::did_you_mean(&e.to_string())))
        .with_context(|| format!("in scene file {}", path.display()))?;
    spec.validate().with_context(|| format!("in scene file {}", path.display()))?;
    Ok(spec)
}

/// Below this many nodes a scene runs on one thread unless `--threads` says otherwise: a
/// second thread gained 5-10 % on an idle machine and lost 12-18 % on a loaded one at n = 13
/// (docs/BENCH.md), so the default must not be the one that can lose.
const SMALL_MESH_NODES: usize = 256;

/// `settle simulate`; `threads_given`: whether `--threads` chose the thread count.
pub fn run(args: Args, threads_given: bool) -> Result<ExitCode> {
    let spec = load_scene(&args.scene)?;
    if !threads_given && spec.sheet.n * spec.sheet.n < SMALL_MESH_NODES {
        let one = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
        return one.install(|| run_scene(args, spec));
    }
    run_scene(args, spec)
}

fn run_scene(args: Args, spec: SceneSpec) -> Result<ExitCode> {
    let scene = Scene::new(spec, sheet_core::Exec::threads(rayon::current_num_threads()))
        .with_context(|| format!("in scene file {}", args.scene.display()))?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create output directory {}", args.out.display()))?;
    let mut sim =
        Simulation::new(scene).with_context(|| format!("in scene file {}", args.scene.display()))?;
    let st = sim.stability();
    let mut warnings = Vec::new();
    if st.dt > st.dt_limit && !st.dt.is_nan() {
        warnings.push(format!(
            "dt = {:.3e} exceeds the estimated stability limit {:.3e} of {} for this scene; the run will likely blow up (set run.dt = \"stable\" or a smaller number)",
            st.dt,
            st.dt_limit,
            sim.scene().spec().run.integrator.name()
        ));
    }
    for w in &warnings {
        eprintln!("warning: {w}");
    }
    let t_end = sim.scene().spec().run.t_end;
    let label = args.scene.file_name().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let mut bar = SimProgress::new(args.progress, t_end, &label);
    let start = Instant::now();
    let cpu0 = runner::provenance::thread_cpu_seconds();
    // Ctrl-C (or SIGTERM) stops between samples; the outputs so far are written, with
    // outcome "stopped"
    let stop = crate::signals::stop_on_signals(None);
    let outcome = sim.run(&mut |_, p| {
        bar.update(p.t, p.t_end);
        !stop.load(std::sync::atomic::Ordering::SeqCst)
    });
    let cost = Cost {
        wall_s: start.elapsed().as_secs_f64(),
        cpu_s: runner::provenance::thread_cpu_seconds() - cpu0,
        ..Cost::counters(&sim)
    };
    let wall = cost.wall_s;
    bar.finish();

    write_outputs(&args.out, &sim, &outcome, cost, &warnings)?;
    match &outcome {
        Outcome::Completed => {
            eprintln!(
                "completed t = {t_end} in {} steps, {wall:.1} s; wrote {}",
                sim.steps(),
                args.out.display()
            );
            Ok(ExitCode::SUCCESS)
        }
        Outcome::Failed { step, t, reason, .. } => {
            eprintln!(
                "run ended at step {step} (t = {t:.4}): {reason}; partial results in {}",
                args.out.display()
            );
            Ok(ExitCode::from(3))
        }
        Outcome::Stopped => {
            eprintln!(
                "stopped at t = {:.4} ({} samples); partial results in {}",
                sim.time(),
                sim.samples().len(),
                args.out.display()
            );
            Ok(ExitCode::from(130))
        }
    }
}

fn write_outputs(
    out: &Path,
    sim: &Simulation,
    outcome: &Outcome,
    cost: Cost,
    warnings: &[String],
) -> Result<()> {
    let scene = sim.scene();
    let mut csv = String::new();
    let records: Vec<SampleRecord> = sim.samples().iter().map(SampleRecord::of).collect();
    if let Some(first) = records.first() {
        csv.push_str(&first.columns().iter().map(|c| c.0).collect::<Vec<_>>().join(","));
        csv.push('\n');
    }
    for r in &records {
        let row: Vec<String> = r.columns().iter().map(|(_, v)| format!("{v:e}")).collect();
        csv.push_str(&row.join(","));
        csv.push('\n');
    }
    write_atomic(&out.join("samples.csv"), &csv)?;

    let x = sim.positions();
    let mut pos = String::from("node,x,y,z\n");
    let mut obj = String::from("# settle final mesh\n");
    for (i, p) in x.iter().enumerate() {
        let _ = writeln!(pos, "{i},{:e},{:e},{:e}", p[0], p[1], p[2]);
        let _ = writeln!(obj, "v {:e} {:e} {:e}", p[0], p[1], p[2]);
    }
    for t in &scene.mesh().triangles {
        let _ = writeln!(obj, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1);
    }
    write_atomic(&out.join("final_positions.csv"), &pos)?;
    write_atomic(&out.join("final_mesh.obj"), &obj)?;

    let summary = SimulateSummary {
        settle_version: env!("CARGO_PKG_VERSION").into(),
        model_version: MODEL_VERSION,
        scene: scene.spec().clone(),
        kernel: scene.kernel().name().into(),
        kappa: scene.kappa(),
        l_min: scene.mesh().l_min,
        k_b: scene.terms().bending.k_b(),
        shear_modulus: 1.0 / scene.spec().sheet.ca,
        nodes: scene.mesh().nodes(),
        triangles: scene.mesh().triangles.len(),
        integrator: scene.spec().run.integrator.name().into(),
        threads: rayon::current_num_threads(),
        warnings: warnings.to_vec(),
        result: ResultRecord::of(sim, outcome),
        cost,
        adaptive: sim.adaptive_stats().cloned(),
    };
    write_atomic(&out.join("summary.json"), &serde_json::to_string_pretty(&summary)?)?;
    Ok(())
}

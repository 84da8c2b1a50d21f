//! `settle export vtk JOB`: a job's frames as a ParaView series. One `.vtu` per frame
//! (VTK's XML unstructured grid: the triangles; point data velocity, force and the
//! displacement from the rest shape; cell data the membrane and bending energy densities),
//! `wall.vtu` (the wall plane, for wall scenes) and one `.pvd` collection with the real
//! simulated times. The fields are recomputed from each stored frame with the job's own
//! scene, so they are the model's, not an interpolation.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use queue::{FrameRow, Store};
use sheet_core::Scene;

use crate::db::{centre_of, one_job, open_read_only, out_dir, runtime, write_atomic};

/// `settle export`.
#[derive(clap::Args)]
pub struct ExportArgs {
    #[command(subcommand)]
    pub what: ExportWhat,
}

/// `settle replay`.
#[derive(clap::Args)]
pub struct ReplayArgs {
    /// The job: its id or a hash prefix (6 characters or more).
    pub job: String,
    /// Simulated time between frames (frames at the first sample at or after each
    /// multiple, and at the last).
    #[arg(long)]
    pub dt: f64,
    #[command(flatten)]
    pub db: crate::db::DbArg,
    /// Output folder of the VTK series.
    #[arg(long, default_value = "replay")]
    pub out: PathBuf,
}

/// Reruns a job from t = 0 (its stored checkpoints are only the newest few) and writes
/// frames every `dt` as a VTK series; the database is only read. Because a run is
/// deterministic, a replayed frame equals the stored frame of the same sample bit for bit.
pub fn replay(args: ReplayArgs) -> Result<ExitCode> {
    if !(args.dt.is_finite() && args.dt > 0.0) {
        bail!("--dt {}: must be a positive number", args.dt);
    }
    let rt = runtime()?;
    let (job, spec) = rt.block_on(async {
        let store = open_read_only(&args.db).await?;
        let job = one_job(&store, &args.job).await?;
        let spec = store.job_spec(job).await?;
        store.close().await;
        Ok::<_, anyhow::Error>((job, spec))
    })?;
    let spec = runner::records::spec_of(&spec)?;
    let mut sim = sheet_core::Simulation::new(Scene::new(
        spec.clone(),
        sheet_core::Exec::threads(rayon::current_num_threads()),
    )?)?;
    let (total, dt, t_end) = (sim.total_samples(), spec.run.sample_dt, spec.run.t_end);
    // Ctrl-C stops the replay between samples
    let stop = crate::signals::stop_on_signals(None);
    let mut frames = Vec::new();
    let outcome = sim.run(&mut |sim, _| {
        let k = sim.samples_taken() - 1;
        if runner::attempt::is_frame(k, total, dt, t_end, args.dt) {
            frames.push(FrameRow { idx: k as i64, t: sim.time(), positions: sim.positions().to_vec() });
        }
        !stop.load(std::sync::atomic::Ordering::SeqCst)
    });
    if let sheet_core::Outcome::Stopped = outcome {
        bail!("stopped at t = {:.3}; nothing written", sim.time());
    }
    let (pvd, n) = write_series(spec, &frames, job, &args.out)?;
    println!("{} ({n} frames, replayed to t = {:.3}: {outcome:?})", pvd.display(), sim.time());
    Ok(ExitCode::SUCCESS)
}

#[derive(clap::Subcommand)]
pub enum ExportWhat {
    /// A job's frames as VTK files for ParaView: one .vtu per frame, wall.vtu and a .pvd
    /// collection with the simulated times.
    Vtk(VtkArgs),
    /// A campaign's finished runs, time series, labels and attempts as Parquet files, the
    /// swept parameters as typed columns.
    Parquet(ParquetArgs),
    /// A campaign as an RO-Crate: its file, jobs, results (Parquet), every attempt's
    /// provenance and ro-crate-metadata.json describing them.
    RoCrate(crate::rocrate::RoCrateArgs),
}

#[derive(clap::Args)]
pub struct ParquetArgs {
    /// The campaign.
    pub campaign: String,
    #[command(flatten)]
    pub db: crate::db::DbArg,
    /// Output folder (finished.parquet, series.parquet, labels.parquet, attempts.parquet).
    #[arg(long, default_value = "parquet")]
    pub out: PathBuf,
    /// Jobs read from the store at a time, each chunk a row group of the files (memory
    /// holds one chunk, whatever the campaign's size).
    #[arg(long, default_value_t = crate::parquet_out::CHUNK, value_parser = clap::value_parser!(u64).range(1..))]
    pub chunk: u64,
}

#[derive(clap::Args)]
pub struct VtkArgs {
    /// The job: its id or a hash prefix (6 characters or more).
    pub job: String,
    #[command(flatten)]
    pub db: crate::db::DbArg,
    /// Output folder (created; files of an earlier export of the same job are replaced).
    #[arg(long, default_value = "vtk")]
    pub out: PathBuf,
}

/// Numbers as Rust writes them: the shortest text that reads back to the same f64.
fn numbers(out: &mut String, values: impl IntoIterator<Item = f64>) {
    for (k, v) in values.into_iter().enumerate() {
        if k > 0 {
            out.push(' ');
        }
        let _ = write!(out, "{v:?}");
    }
}

fn array(out: &mut String, name: &str, components: usize, values: impl IntoIterator<Item = f64>) {
    let _ = write!(
        out,
        "        <DataArray type=\"Float64\" Name=\"{name}\" NumberOfComponents=\"{components}\" format=\"ascii\">\n          "
    );
    numbers(out, values);
    out.push_str("\n        </DataArray>\n");
}

/// One frame of the sheet as an unstructured grid of triangles.
pub fn sheet_vtu(scene: &mut Scene, x: &[[f64; 3]]) -> Result<String> {
    let n = x.len();
    let mut v = vec![[0.0; 3]; n];
    scene.velocity(x, &mut v).context("the velocity at this frame")?;
    let mut f = vec![[0.0; 3]; n];
    scene.forces(x, &mut f).context("the forces at this frame")?;
    // displacement from the rest shape: the frame against the initial placement, both
    // taken about their centres of mass
    let (c, c0) = (centre_of(x), centre_of(scene.initial()));
    let disp =
        x.iter().zip(scene.initial()).flat_map(|(p, q)| (0..3).map(move |d| (p[d] - c[d]) - (q[d] - c0[d])));
    let tri = &scene.mesh().triangles;
    let (membrane, bending) = scene.terms().energy_densities(x);
    let mut s = String::new();
    let _ = write!(
        s,
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\">\n  <UnstructuredGrid>\n    <Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{}\">\n      <PointData Vectors=\"velocity\">\n",
        tri.len()
    );
    array(&mut s, "velocity", 3, v.iter().flatten().copied());
    array(&mut s, "force", 3, f.iter().flatten().copied());
    array(&mut s, "displacement", 3, disp);
    s.push_str("      </PointData>\n      <CellData Scalars=\"bending_energy_density\">\n");
    array(&mut s, "membrane_energy_density", 1, membrane.iter().copied());
    array(&mut s, "bending_energy_density", 1, bending.iter().copied());
    s.push_str("      </CellData>\n      <Points>\n");
    array(&mut s, "positions", 3, x.iter().flatten().copied());
    s.push_str("      </Points>\n");
    cells(&mut s, tri.iter().map(|t| t.to_vec()).collect(), 5);
    s.push_str("    </Piece>\n  </UnstructuredGrid>\n</VTKFile>\n");
    Ok(s)
}

/// The cells block: connectivity, offsets and one VTK cell type for all.
fn cells(s: &mut String, cells: Vec<Vec<usize>>, kind: u8) {
    let join = |v: Vec<String>| v.join(" ");
    let conn = join(cells.iter().flatten().map(|i| i.to_string()).collect());
    let mut end = 0;
    let offsets = join(
        cells
            .iter()
            .map(|c| {
                end += c.len();
                end.to_string()
            })
            .collect(),
    );
    let types = join(cells.iter().map(|_| kind.to_string()).collect());
    let _ = write!(
        s,
        "      <Cells>\n        <DataArray type=\"Int64\" Name=\"connectivity\" format=\"ascii\">\n          {conn}\n        </DataArray>\n        <DataArray type=\"Int64\" Name=\"offsets\" format=\"ascii\">\n          {offsets}\n        </DataArray>\n        <DataArray type=\"UInt8\" Name=\"types\" format=\"ascii\">\n          {types}\n        </DataArray>\n      </Cells>\n"
    );
}

/// The wall (the plane y = 0) as one quad spanning the sheet's path, with a margin.
fn wall_vtu(frames: &[FrameRow]) -> String {
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for p in frames.iter().flat_map(|f| &f.positions) {
        for d in 0..3 {
            lo[d] = lo[d].min(p[d]);
            hi[d] = hi[d].max(p[d]);
        }
    }
    let m = 1.0;
    let corners = [
        [lo[0] - m, 0.0, lo[2] - m],
        [hi[0] + m, 0.0, lo[2] - m],
        [hi[0] + m, 0.0, hi[2] + m],
        [lo[0] - m, 0.0, hi[2] + m],
    ];
    let mut s = String::from(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\">\n  <UnstructuredGrid>\n    <Piece NumberOfPoints=\"4\" NumberOfCells=\"1\">\n      <Points>\n",
    );
    array(&mut s, "positions", 3, corners.iter().flatten().copied());
    s.push_str("      </Points>\n");
    cells(&mut s, vec![vec![0, 1, 2, 3]], 9);
    s.push_str("    </Piece>\n  </UnstructuredGrid>\n</VTKFile>\n");
    s
}

/// Writes the series of `job` into `out`; returns the .pvd path and the frame count.
pub async fn write_vtk(store: &Store, job: i64, out: &Path) -> Result<(PathBuf, usize)> {
    let spec = runner::records::spec_of(&store.job_spec(job).await?)?;
    let frames = store.frames(job).await?;
    if frames.is_empty() {
        bail!(
            "job {job} has no frames (its campaign had snapshot_dt = 0, it has not run yet, or it ran before frames were stored; `settle replay {job}` recomputes them)"
        );
    }
    write_series(spec, &frames, job, out)
}

/// Writes `frames` of `job` (whose scene is `spec`) as a series into `out`.
pub fn write_series(
    spec: sheet_core::SceneSpec,
    frames: &[FrameRow],
    job: i64,
    out: &Path,
) -> Result<(PathBuf, usize)> {
    out_dir(out)?;
    let mut scene = Scene::new(spec, sheet_core::Exec::serial())?;
    let nodes = scene.initial().len();
    let mut pvd = String::from(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\">\n  <Collection>\n",
    );
    let has_wall = scene.has_wall();
    if has_wall {
        write_atomic(&out.join("wall.vtu"), &wall_vtu(frames))?;
    }
    for fr in frames {
        if fr.positions.len() != nodes {
            bail!("frame {} of job {job} has {} nodes, its scene {nodes}", fr.idx, fr.positions.len());
        }
        let name = format!("job-{job}-{:06}.vtu", fr.idx);
        write_atomic(&out.join(&name), &sheet_vtu(&mut scene, &fr.positions)?)?;
        let _ = writeln!(pvd, "    <DataSet timestep=\"{:?}\" part=\"0\" file=\"{name}\"/>", fr.t);
        if has_wall {
            let _ = writeln!(pvd, "    <DataSet timestep=\"{:?}\" part=\"1\" file=\"wall.vtu\"/>", fr.t);
        }
    }
    pvd.push_str("  </Collection>\n</VTKFile>\n");
    let path = out.join(format!("job-{job}.pvd"));
    write_atomic(&path, &pvd)?;
    Ok((path, frames.len()))
}

pub fn run(args: ExportArgs) -> Result<ExitCode> {
    match args.what {
        ExportWhat::Parquet(a) => crate::parquet_out::run(&a.campaign, &a.db, &a.out, a.chunk as usize),
        ExportWhat::RoCrate(a) => crate::rocrate::run(a),
        ExportWhat::Vtk(a) => runtime()?.block_on(async {
            let store = open_read_only(&a.db).await?;
            let job = one_job(&store, &a.job).await?;
            let (pvd, n) = write_vtk(&store, job, &a.out).await?;
            println!("{} ({n} frames)", pvd.display());
            store.close().await;
            Ok(ExitCode::SUCCESS)
        }),
    }
}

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
use study::accuracy::{self, Case, RunResult};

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
    /// Physics or numerics: every cell rerun on a finer mesh and at nearby
    /// regularizations, each label marked certified, fragile, under-resolved or
    /// undetermined.
    Certify(crate::certify::CertifyArgs),
    /// The discrete sheet in its rigid limit beside a tilted wall against the exact plate:
    /// its glide state for each mesh and regularization, from the plate's.
    RigidGlide(crate::rigid_glide::RigidGlideArgs),
    /// The rigid discrete sheet's 6 x 6 resistance at a height and tilt beside the wall
    /// against the exact plate's.
    RigidResistance(crate::rigid_glide::RigidResistanceArgs),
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
        What::Certify(a) => crate::certify::run(a),
        What::RigidGlide(a) => crate::rigid_glide::run(a),
        What::RigidResistance(a) => crate::rigid_glide::resistance(a),
        What::Replot { csv, out } => {
            let rows = read_csv(&csv)?;
            plot(&out, &rows)?;
            println!("wrote {} from {} rows of {}", out.display(), rows.len(), csv.display());
            Ok(ExitCode::SUCCESS)
        }
    }
}

fn accuracy(meshes: &[usize], out: &Path, wall_t_end: f64, free_t_end: f64, window: f64) -> Result<ExitCode> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let threads = rayon::current_num_threads();
    let started = Instant::now();
    let (rows, limits) = accuracy::study(
        meshes,
        wall_t_end,
        free_t_end,
        window,
        sheet_core::Exec::threads(threads),
        |case, n| eprintln!("{} n = {n}", case.name()),
        |r| {
            eprintln!(
                "  {} n={} {} t={} {}: {:.2} s, {} evals, {} steps, obs {:.9} ({})",
                r.case.name(),
                r.n,
                r.window,
                r.t_end,
                r.label,
                r.wall_s,
                r.evals,
                r.steps,
                r.observable,
                r.outcome
            )
        },
    )?;
    write_csv(&out.join("accuracy.csv"), &rows)?;
    plot(&out.join("accuracy.svg"), &rows)?;
    let elapsed = started.elapsed().as_secs_f64();
    let args: Vec<String> = std::env::args().collect();
    let command = args.join(" ");
    let machine = machine();
    let p = accuracy::Provenance {
        command: &command,
        elapsed_s: elapsed,
        threads,
        machine: &machine,
        window,
        wall_t_end,
    };
    let path = out.join("ACCURACY.md");
    std::fs::write(&path, accuracy::markdown(&rows, &limits, &p))
        .with_context(|| format!("cannot write {}", path.display()))?;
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

//! `settle continuum`: the exact continuum reference (the `continuum` crate): a rigid,
//! zero-thickness square plate of side 2 in Stokes flow, by a boundary-element solve, in
//! free space or beside the no-slip wall y = 0.

use std::process::ExitCode;

use anyhow::Result;
use continuum::{resistance, Fluid, Plate};

/// `settle continuum`.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    what: What,
}

#[derive(clap::Subcommand)]
enum What {
    /// The plate's 6 x 6 resistance matrix: (F, T) = R (U, Omega), force and torque about
    /// its centre (viscosity 1; rows and columns x, y, z translation, then rotation).
    Resistance {
        /// Height of the plate's centre above the wall.
        #[arg(long, default_value_t = 1.5)]
        d: f64,
        /// Tilt from the wall plane, degrees, about z (0: parallel to the wall).
        #[arg(long, default_value_t = 0.0)]
        tilt: f64,
        /// In free space (no wall; d and tilt ignored).
        #[arg(long)]
        free: bool,
        /// Panels per side (graded toward the edges).
        #[arg(long, default_value_t = 16)]
        panels: usize,
        /// A table (text) or JSON.
        #[arg(long, default_value = "text", value_parser = ["text", "json"])]
        format: String,
    },
    /// The plate's glide states beside a wall tilted by alpha (gravity g = (cos alpha,
    /// -sin alpha, 0), weight 4): where it neither approaches nor leaves the wall and does
    /// not turn, with the eigenvalues of its (d, tilt) dynamics there; or that none was
    /// found from the starts tried.
    Glide {
        /// Wall tilt alpha, degrees (0: a vertical wall).
        #[arg(long)]
        alpha: f64,
        /// Panels per side: the states are searched for with the first count and followed
        /// to the others (their convergence in the panel count).
        #[arg(long, value_delimiter = ',', default_value = "6")]
        panels: Vec<usize>,
        /// A table (text) or JSON.
        #[arg(long, default_value = "text", value_parser = ["text", "json"])]
        format: String,
    },
    /// The plate's motion in time from the paper's start (perpendicular to the tilted
    /// gravity, the edge ahead raised), by fourth-order Runge-Kutta on (d, tilt): d, the
    /// lowest point's gap, the tilt and the speed down the wall at each sample.
    Trajectory {
        /// Wall tilt alpha, degrees (0: a vertical wall).
        #[arg(long)]
        alpha: f64,
        /// Height of the centre at t = 0.
        #[arg(long, default_value_t = 1.5)]
        d0: f64,
        /// Tilt at t = 0, degrees (default: alpha - 90, perpendicular to gravity).
        #[arg(long)]
        tilt: Option<f64>,
        /// End time.
        #[arg(long, default_value_t = 300.0)]
        t_end: f64,
        /// Step.
        #[arg(long, default_value_t = 0.5)]
        dt: f64,
        /// Time between printed samples.
        #[arg(long, default_value_t = 10.0)]
        sample_dt: f64,
        /// Panels per side.
        #[arg(long, default_value_t = 8)]
        panels: usize,
        /// A table (text) or JSON.
        #[arg(long, default_value = "text", value_parser = ["text", "json"])]
        format: String,
    },
}

/// The starts of the glide search: heights of the centre and tilts from the wall plane.
const GLIDE_HEIGHTS: [f64; 3] = [0.3, 0.8, 1.5];
const GLIDE_TILTS: [f64; 5] = [-30.0, -15.0, 0.0, 15.0, 30.0];

fn glide(alpha: f64, panels: &[usize], json: bool) -> Result<ExitCode> {
    anyhow::ensure!(
        alpha.is_finite() && (0.0..90.0).contains(&alpha),
        "--alpha {alpha}: give 0 to 90 degrees (not 90)"
    );
    let first = panels.first().copied().unwrap_or(6);
    let found = continuum::glide::glides(alpha, first, &GLIDE_HEIGHTS, &GLIDE_TILTS)?;
    let starts = GLIDE_HEIGHTS.len() * GLIDE_TILTS.len();
    // each state followed to the finer panel counts: (panels, state or lost)
    let mut rows: Vec<(usize, Option<continuum::glide::Glide>)> = Vec::new();
    for g in &found {
        rows.push((first, Some(g.clone())));
        let mut last = g.clone();
        for &n in &panels[1..] {
            let next = continuum::glide::follow(&last, alpha, n)?;
            if let Some(s) = &next {
                last = s.clone();
            }
            rows.push((n, next));
        }
    }
    if json {
        let states: Vec<serde_json::Value> = rows
            .iter()
            .map(|(n, g)| match g {
                Some(g) => serde_json::json!({"panels": n, "d": g.d, "gap": g.gap, "tilt_deg": g.tilt_deg,
                    "u_along": g.u_along, "eigenvalues": g.eigenvalues, "stable": g.stable}),
                None => serde_json::json!({"panels": n, "lost": true}),
            })
            .collect();
        println!("{}", serde_json::json!({"alpha_deg": alpha, "starts": starts, "glides": states}));
    } else if found.is_empty() {
        println!("alpha = {alpha}, {first} x {first} panels: no glide state found from {starts} starts (d 0.3 to 1.5, tilt -30 to 30 degrees)");
    } else {
        println!(
            "alpha = {alpha}: {} glide state(s) from {starts} starts at {first} x {first} panels",
            found.len()
        );
        println!("| panels | d | gap | tilt deg | u along | eigenvalues | stable |");
        println!("|---|---|---|---|---|---|---|");
        for (n, g) in &rows {
            let Some(g) = g else {
                println!("| {n} | lost | | | | | |");
                continue;
            };
            let ev: Vec<String> = g
                .eigenvalues
                .iter()
                .map(|(re, im)| if *im == 0.0 { format!("{re:.4}") } else { format!("{re:.4} {im:+.4}i") })
                .collect();
            println!(
                "| {n} | {:.4} | {:.4} | {:.2} | {:.4} | {} | {} |",
                g.d,
                g.gap,
                g.tilt_deg,
                g.u_along,
                ev.join(", "),
                g.stable
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// `settle continuum trajectory`.
fn trajectory(
    alpha: f64,
    d0: f64,
    tilt: Option<f64>,
    times: (f64, f64, f64),
    panels: usize,
    json: bool,
) -> Result<ExitCode> {
    use continuum::trajectory::{integrate, paper_start_tilt, End};
    anyhow::ensure!(
        alpha.is_finite() && (0.0..90.0).contains(&alpha),
        "--alpha {alpha}: give 0 to 90 degrees (not 90)"
    );
    let tilt = tilt.unwrap_or_else(|| paper_start_tilt(alpha));
    let (samples, end) = integrate(alpha, d0, tilt, times, panels)?;
    let ended = match end {
        End::Reached => format!("reached t = {}", times.0),
        End::Wall(t) => {
            format!("the lowest point came within {} of the wall at t = {t}", continuum::trajectory::MIN_GAP)
        }
    };
    if json {
        let rows: Vec<serde_json::Value> = samples
            .iter()
            .map(|s| serde_json::json!({"t": s.t, "d": s.d, "gap": s.gap, "tilt_deg": s.tilt_deg, "u_along": s.u_along}))
            .collect();
        let wall_t = match end {
            End::Wall(t) => Some(t),
            End::Reached => None,
        };
        println!(
            "{}",
            serde_json::json!({"alpha_deg": alpha, "d0": d0, "tilt0_deg": tilt, "panels": panels, "samples": rows, "wall_at": wall_t})
        );
    } else {
        println!("alpha = {alpha}, d0 = {d0}, tilt0 = {tilt} degrees, {panels} x {panels} panels, dt = {}: {ended}", times.1);
        println!("| t | d | gap | tilt deg | u along |");
        println!("|---|---|---|---|---|");
        for s in &samples {
            println!("| {} | {:.4} | {:.4} | {:.2} | {:.4} |", s.t, s.d, s.gap, s.tilt_deg, s.u_along);
        }
    }
    Ok(ExitCode::SUCCESS)
}

pub fn run(args: Args) -> Result<ExitCode> {
    match args.what {
        What::Trajectory { alpha, d0, tilt, t_end, dt, sample_dt, panels, format } => {
            trajectory(alpha, d0, tilt, (t_end, dt, sample_dt), panels, format == "json")
        }
        What::Glide { alpha, panels, format } => glide(alpha, &panels, format == "json"),
        What::Resistance { d, tilt, free, panels, format } => {
            let (plate, fluid) =
                if free { (Plate::free(), Fluid::Free) } else { (Plate::beside_wall(d, tilt)?, Fluid::Wall) };
            let r = resistance(&plate, fluid, panels)?;
            if format == "json" {
                let out = serde_json::json!({
                    "fluid": if free { "free" } else { "wall" },
                    "d": if free { None } else { Some(d) },
                    "tilt_deg": if free { None } else { Some(tilt) },
                    "gap": if free { None } else { Some(plate.gap()) },
                    "panels": r.panels,
                    "resistance": r.matrix,
                });
                println!("{out}");
            } else {
                if free {
                    println!("free space, {panels} x {panels} panels");
                } else {
                    println!(
                        "beside the wall: d = {d}, tilt {tilt} deg, gap {:.4}; {panels} x {panels} panels",
                        plate.gap()
                    );
                }
                for row in r.matrix {
                    println!("{}", row.iter().map(|v| format!("{v:>11.5}")).collect::<Vec<_>>().join(" "));
                }
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}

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
}

pub fn run(args: Args) -> Result<ExitCode> {
    match args.what {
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

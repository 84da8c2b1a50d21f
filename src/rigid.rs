//! `settle rigid SCENE.toml`: the velocity at which the scene's initial sheet would settle
//! if it were rigid, from a dense solve of the same regularized kernel (an independent
//! check of the flexible solver's steady state for stiff sheets).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use sheet_core::observe::centre_of_mass;
use sheet_core::rigid::rigid_motion_of;
use sheet_core::vec3::dot;
use sheet_core::Scene;

use crate::simulate::load_scene;

/// Arguments of `settle rigid`.
#[derive(clap::Args)]
pub struct Args {
    /// Scene file.
    scene: PathBuf,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let spec = load_scene(&args.scene)?;
    let mut scene = Scene::new(spec, sheet_core::Exec::threads(rayon::current_num_threads()))
        .with_context(|| format!("in scene file {}", args.scene.display()))?;
    let x = scene.initial().to_vec();
    let mut f = vec![[0.0; 3]; x.len()];
    scene.forces(&x, &mut f).context("cannot evaluate the forces of the initial sheet")?;
    let c = centre_of_mass(&scene.mesh().areas, &x);
    let (u, w) = rigid_motion_of(scene.mobility_matrix(&x), &x, &f, c)?;
    let out = RigidMotion {
        kernel: scene.kernel().name(),
        nodes: x.len(),
        velocity: u,
        angular_velocity: w,
        v_sed: dot(u, scene.g_hat()),
    };
    println!("{}", serde_json::to_string_pretty(&out)?);
    Ok(ExitCode::SUCCESS)
}

/// `settle rigid`'s output, a field per key (the keys in the alphabetical order the
/// output has always had).
#[derive(serde::Serialize)]
struct RigidMotion {
    angular_velocity: [f64; 3],
    kernel: &'static str,
    nodes: usize,
    /// The settling velocity, the sample observable's name.
    v_sed: f64,
    velocity: [f64; 3],
}

//! `settle probe`: evaluate the regularized Stokeslet or Blakelet for given point forces at
//! given targets. JSON in on stdin, JSON out on stdout.

use std::io::Read;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use serde::Deserialize;
use sheet_core::Kernel;

/// Arguments of `settle probe` (none: the request comes on stdin).
#[derive(clap::Args)]
pub struct Args {}

#[derive(Deserialize)]
#[serde(rename_all = "lowercase")]
enum KernelName {
    Stokeslet,
    Blakelet,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Source {
    x: [f64; 3],
    f: [f64; 3],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Request {
    kernel: KernelName,
    kappa: f64,
    #[serde(default = "one")]
    eta: f64,
    sources: Vec<Source>,
    targets: Vec<[f64; 3]>,
}

fn one() -> f64 {
    1.0
}

pub fn run(_args: Args) -> Result<ExitCode> {
    let mut text = String::new();
    std::io::stdin().read_to_string(&mut text).context("cannot read the probe request from stdin")?;
    let req: Request = serde_json::from_str(&text).context("in the probe request on stdin")?;
    if !(req.kappa.is_finite() && req.kappa > 0.0) {
        bail!("in the probe request: `kappa` = {} must be positive and finite", req.kappa);
    }
    if !(req.eta.is_finite() && req.eta > 0.0) {
        bail!("in the probe request: `eta` = {} must be positive and finite", req.eta);
    }
    for (i, s) in req.sources.iter().enumerate() {
        if !s.x.iter().chain(&s.f).all(|v| v.is_finite()) {
            bail!("in the probe request: `sources[{i}]` has a non-finite value");
        }
        if matches!(req.kernel, KernelName::Blakelet) && s.x[1] < 0.0 {
            bail!("in the probe request: `sources[{i}].x[1]` = {} lies behind the wall y = 0 (the fluid is y >= 0)", s.x[1]);
        }
    }
    for (i, t) in req.targets.iter().enumerate() {
        if !t.iter().all(|v| v.is_finite()) {
            bail!("in the probe request: `targets[{i}]` has a non-finite value");
        }
    }
    let kernel = match req.kernel {
        KernelName::Stokeslet => Kernel::Stokeslet { kappa: req.kappa, eta: req.eta },
        KernelName::Blakelet => Kernel::Blakelet { kappa: req.kappa, eta: req.eta },
    };
    let xs: Vec<_> = req.sources.iter().map(|s| s.x).collect();
    let fs: Vec<_> = req.sources.iter().map(|s| s.f).collect();
    let mut out = vec![[0.0; 3]; req.targets.len()];
    kernel.velocities(&xs, &fs, &req.targets, &mut out);
    println!("{}", serde_json::json!({ "velocities": out }));
    Ok(ExitCode::SUCCESS)
}

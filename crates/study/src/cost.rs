//! What a job will cost, roughly, before it runs: for the question "how many CPU-hours is
//! this campaign?" asked before a large submission. The model is the campaign averages
//! measured on settle's own campaigns (docs/BENCH.md, docs/PHASE-DIAGRAM.md), not a
//! promise: a job's cost depends on its physics (stiff sheets, near-wall states) several
//! fold.

use sheet_core::integrate::Method;
use sheet_core::scene::SceneSpec;

/// CPU seconds per unit of simulated time at n = 25 with the linearly implicit integrator:
/// campaigns/phase-diagram-rosw.toml, 120 jobs to t = 600, 2877 CPU-s (24 s a job).
const ROSW_N25_PER_T: f64 = 2877.0 / 120.0 / 600.0;

/// How the cost grows with the node count N = n^2, fitted between the n = 13 and n = 25
/// rosw campaigns (2.5 CPU-s a job to t = 400 at n = 13: campaigns/map-n13-fine.toml, 960
/// jobs, 2374 CPU-s).
const EXPONENT_IN_N: f64 = 1.4;

/// The estimated CPU seconds of one job of `spec`, or `None` for an integrator no
/// campaign of settle's measured (the explicit ones step at the stability limit: far
/// more).
pub fn job_cpu_s(spec: &SceneSpec) -> Option<f64> {
    let factor = match spec.run.integrator {
        Method::Rosw => 1.0,
        // campaigns/paper-claims.toml (rkc, n = 13, t = 400): 4.7 CPU-s a job, 1.9 times
        // the rosw jobs of the same mesh and t_end
        Method::Rkc => 1.9,
        _ => return None,
    };
    let nodes = (spec.sheet.n * spec.sheet.n) as f64;
    Some(factor * ROSW_N25_PER_T * spec.run.t_end * (nodes / 625.0).powf(EXPONENT_IN_N))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The model reproduces the campaigns it was taken from, and refuses to guess for the
    /// explicit integrators.
    #[test]
    fn the_estimate_reproduces_the_measured_campaign_averages() {
        let mut s = SceneSpec::default();
        s.run.integrator = Method::Rosw;
        s.run.t_end = 600.0;
        assert!((job_cpu_s(&s).unwrap() - 23.975).abs() < 1e-3);
        s.sheet.n = 13;
        s.run.t_end = 400.0;
        let n13 = job_cpu_s(&s).unwrap();
        assert!((n13 - 2374.0 / 960.0).abs() < 0.3, "{n13}");
        s.run.integrator = Method::Rkc;
        assert!((job_cpu_s(&s).unwrap() - 4.7).abs() < 0.5);
        s.run.integrator = Method::Euler;
        assert_eq!(job_cpu_s(&s), None);
    }
}

//! Where the linearly implicit integrator's time goes at n = 25 beside the wall:
//! `cargo run --release -p sheet-core --example rosw_prof [n] [t_end] [tol] [rkc|rosw] [free|wall] [run|all] [p] [E_G] [alpha] [sparse|dense] [gmres|gcro]`
//! (one sample at the end, as in `settle bench integrators`; `free`: the same sheet in free
//! space; `run`: the run alone, without the dense Jacobian, factorisation and evaluation
//! timings first, so that a peak-memory reading is the run's own; p: the far field by
//! patches at order p, `run.far_field = "patches"`, 0 or left out: direct; E_G, default 8,
//! and the wall's tilt alpha in degrees, default 0; the preconditioner, default sparse; the Krylov solver, default gmres).

use std::time::Instant;

use sheet_core::integrate::{Method, Rhs};
use sheet_core::{Scene, SceneSpec, Simulation};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).map_or(25, |s| s.parse().unwrap());
    let t_end: f64 = args.get(2).map_or(30.0, |s| s.parse().unwrap());
    let tol: f64 = args.get(3).map_or(1e-4, |s| s.parse().unwrap());
    let method = match args.get(4).map(String::as_str) {
        Some("rkc") => Method::Rkc,
        _ => Method::Rosw,
    };
    let mut spec = SceneSpec::default();
    spec.sheet.n = n;
    spec.sheet.e_g = args.get(8).map_or(8.0, |s| s.parse().unwrap());
    if args.get(5).map(String::as_str) != Some("free") {
        let alpha_deg = args.get(9).map_or(0.0, |s| s.parse().unwrap());
        spec.wall = Some(sheet_core::scene::WallSpec { alpha_deg, ..Default::default() });
    }
    spec.start.phi_deg = 90.0;
    spec.run.t_end = t_end;
    spec.run.sample_dt = t_end;
    spec.run.integrator = method;
    spec.run.tol = tol;
    if let Some(p) = args.get(7).map(|s| s.parse::<u32>().unwrap()).filter(|&p| p > 0) {
        spec.run.far_field = sheet_core::scene::FarField::Patches;
        spec.run.far_order = Some(p);
    }
    if args.get(10).map(String::as_str) == Some("dense") {
        spec.run.preconditioner = sheet_core::spec::Preconditioner::Dense;
    }
    if args.get(11).map(String::as_str) == Some("gcro") {
        spec.run.krylov = sheet_core::spec::Krylov::Gcro;
    }
    if args.get(6).map(String::as_str) != Some("run") {
        dense_timings(&spec);
    }
    run(spec, method, t_end);
}

/// The dense Jacobian, its factorisation and one evaluation, timed (each (3N)^2 matrix is
/// 1.3 GB at n = 65).
fn dense_timings(spec: &SceneSpec) {
    let mut scene = Scene::new(spec.clone(), sheet_core::Exec::available()).unwrap();
    let y: Vec<f64> = scene.initial().as_flattened().to_vec();
    let dim = y.len();
    let mut jac = vec![0.0; dim * dim];
    let t = Instant::now();
    scene.jacobian(0.0, &y, &mut jac).unwrap();
    println!("jacobian: {:.1} ms (first, with the colouring)", t.elapsed().as_secs_f64() * 1e3);
    let t = Instant::now();
    scene.jacobian(0.0, &y, &mut jac).unwrap();
    println!("jacobian: {:.1} ms", t.elapsed().as_secs_f64() * 1e3);
    let mut f = vec![0.0; dim];
    let t = Instant::now();
    for _ in 0..20 {
        scene.eval(0.0, &y, &mut f).unwrap();
    }
    println!("evaluation: {:.3} ms", t.elapsed().as_secs_f64() * 1e3 / 20.0);
    let t = Instant::now();
    let a =
        faer::Mat::<f64>::from_fn(dim, dim, |i, j| if i == j { 1.0 } else { 0.0 } - 0.1 * jac[j * dim + i]);
    let _lu = sheet_core::lu::DenseLu::new(a, faer::Par::Seq);
    println!("factorisation: {:.1} ms", t.elapsed().as_secs_f64() * 1e3);
}

fn run(spec: SceneSpec, method: Method, t_end: f64) {
    let mut sim = Simulation::new(Scene::new(spec, sheet_core::Exec::available()).unwrap()).unwrap();
    let t = Instant::now();
    let out = sim.run(&mut |_, _| true);
    if method == Method::Rkc {
        let st = sim.adaptive_stats().unwrap();
        println!(
            "rkc to t = {t_end}: {:?} in {:.2} s, {} steps, {} evaluations, {} list rebuilds, d = {:.9}",
            out,
            t.elapsed().as_secs_f64(),
            st.steps,
            st.evals,
            sim.scene().list_rebuilds(),
            sim.samples().last().unwrap().d.unwrap_or(f64::NAN)
        );
        return;
    }
    let st = sim.rosw_state().unwrap();
    println!(
        "run to t = {t_end}: {:?} in {:.2} s, {} steps, {} rejected ({} by GMRES failures), {} evaluations ({} in GMRES, {} iterations), {} W, {} factorisations, d = {:.9}",
        out,
        t.elapsed().as_secs_f64(),
        st.stats.steps,
        st.stats.rejected_error + st.stats.rejected_failure,
        st.stats.rejected_failure,
        st.stats.evals,
        st.krylov_evals,
        st.krylov_iterations,
        st.jacobians,
        st.factorisations,
        sim.samples().last().unwrap().d.unwrap_or(f64::NAN)
    );
    if let Some((fallbacks, k)) = sim.scene().far_field_stats() {
        println!(
            "far field by {k} x {k} patches: {fallbacks} evaluations summed directly (a far pair too close)"
        );
    }
}

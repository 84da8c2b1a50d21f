//! Where a velocity evaluation's time goes outside the kernel sum, at n = 25 beside the
//! wall and in free space, on the sheet of an RKC run at t = 20 (bent, not flat):
//! `cargo run --release -p sheet-core --example eval_split`. Each figure is the best of
//! 15 batches of 40, in ms; the whole-run line divides an RKC run's wall time by its
//! evaluations (integrator vector work, power iterations and samples included).
use std::time::Instant;

use sheet_core::integrate::{Method, Rhs};
use sheet_core::kernels::FastVelocity;
use sheet_core::scene::WallSpec;
use sheet_core::{Scene, SceneSpec, Simulation};

fn best(mut f: impl FnMut()) -> f64 {
    let mut best = f64::INFINITY;
    for _ in 0..15 {
        let t = Instant::now();
        for _ in 0..40 {
            f();
        }
        best = best.min(t.elapsed().as_secs_f64() / 40.0 * 1e3);
    }
    best
}

fn main() {
    let threads = rayon::current_num_threads();
    println!("n = 25, {threads} threads; ms per evaluation (best of 15 x 40)");
    println!("| scene | kernel sum | forces | whole evaluation | outside the kernel sum | RKC run, wall / evaluations |");
    println!("|---|---|---|---|---|---|");
    for wall in [true, false] {
        let mut spec = SceneSpec::default();
        spec.sheet.n = 25;
        spec.sheet.e_g = 8.0;
        if wall {
            spec.wall = Some(WallSpec { alpha_deg: 0.0, d0: 1.5, ..WallSpec::default() });
        }
        spec.start.phi_deg = 90.0;
        spec.run.t_end = 20.0;
        spec.run.sample_dt = 1.0;
        spec.run.integrator = Method::Rkc;
        spec.run.tol = 1e-4;
        let mut sim = Simulation::new(Scene::new(spec.clone()).unwrap()).unwrap();
        let t0 = Instant::now();
        sim.run(&mut |_, _| true);
        let per_eval_run = t0.elapsed().as_secs_f64() * 1e3 / sim.evals() as f64;
        let x = sim.positions().to_vec();
        let mut scene = Scene::new(spec).unwrap();
        let nn = x.len();
        let mut f = vec![[0.0; 3]; nn];
        scene.forces(&x, &mut f).unwrap();
        let mut engine = FastVelocity::new(scene.kernel, nn, threads);
        let mut u = vec![[0.0; 3]; nn];
        let t_kernel = best(|| engine.velocities(&x, &f, &mut u));
        let mut want = vec![[0.0; 3]; nn];
        scene.kernel.velocities(&x, &f, &x, &mut want);
        let scale = want.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
        let diff =
            u.iter().flatten().zip(want.iter().flatten()).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        eprintln!("fast against reference: max difference {:.1e} of the largest velocity", diff / scale);
        let mut g = vec![[0.0; 3]; nn];
        let t_forces = best(|| scene.forces(&x, &mut g).unwrap());
        let y: Vec<f64> = x.as_flattened().to_vec();
        let mut dy = vec![0.0; y.len()];
        let t_eval = best(|| scene.eval(0.0, &y, &mut dy).unwrap());
        println!(
            "| {} | {t_kernel:.3} | {t_forces:.3} | {t_eval:.3} | {:.0} % | {per_eval_run:.3} ({:.0} % outside) |",
            if wall { "wall (Blakelet)" } else { "free (Stokeslet)" },
            100.0 * (t_eval - t_kernel) / t_kernel,
            100.0 * (per_eval_run - t_kernel) / t_kernel
        );
    }
}

//! Where a velocity evaluation's time goes outside the kernel sum, at n = 25 beside the
//! wall and in free space: `cargo run --release -p sheet-core --example eval_split`.
//!
//! The split is read inside the same evaluations (`Scene::timing`: the forces, the kernel
//! sum, the whole evaluation), so the kernel sum and the rest share the caches and the
//! machine's moment; on a shared 2-core machine timings of separate loops drift by tens of
//! percent between runs. Per scene: 60 batches of 40 evaluations on the sheet of an RKC
//! run at t = 20 (bent, not flat); the table gives the median batch, in ms per
//! evaluation. The run lines split whole runs to t = 20 (RKC and rosw) the same way: the
//! time outside the kernel sums is then the forces, the integrator's vector work (for
//! rosw its linear algebra), the samples, the list rebuilds and the checks. A last table
//! times the forces on the calling thread alone and one sample.
use std::time::{Duration, Instant};

use sheet_core::integrate::{Method, Rhs};
use sheet_core::scene::{EvalTiming, WallSpec};
use sheet_core::{Sample, Scene, SceneSpec, Simulation};

fn ms(d: Duration, evals: u64) -> f64 {
    d.as_secs_f64() * 1e3 / evals as f64
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn spec(wall: bool, integrator: Method) -> SceneSpec {
    let mut spec = SceneSpec::default();
    spec.sheet.n = 25;
    spec.sheet.e_g = 8.0;
    if wall {
        spec.wall = Some(WallSpec { alpha_deg: 0.0, d0: 1.5, ..WallSpec::default() });
    }
    spec.start.phi_deg = 90.0;
    spec.run.t_end = 20.0;
    spec.run.sample_dt = 1.0;
    spec.run.integrator = integrator;
    spec.run.tol = if integrator == Method::Rkc { 1e-4 } else { 1e-3 };
    spec
}

fn main() {
    let threads = rayon::current_num_threads();
    println!("n = 25, {threads} threads; ms per evaluation, the median of 60 batches of 40, split inside the evaluations");
    println!("| scene | kernel sum | forces | whole evaluation | outside the kernel sum | forces | rest |");
    println!("|---|---|---|---|---|---|---|");
    let mut runs = Vec::new();
    let mut serial_forces = Vec::new();
    for wall in [true, false] {
        let name = if wall { "wall (Blakelet)" } else { "free (Stokeslet)" };
        let mut sim =
            Simulation::new(Scene::new(spec(wall, Method::Rkc), sheet_core::Exec::threads(threads)).unwrap())
                .unwrap();
        let t0 = Instant::now();
        sim.run(&mut |_, _| true);
        runs.push((name, "rkc 1e-4", t0.elapsed(), sim.evals(), sim.scene().timing()));
        let mut rosw = Simulation::new(
            Scene::new(spec(wall, Method::Rosw), sheet_core::Exec::threads(threads)).unwrap(),
        )
        .unwrap();
        let t0 = Instant::now();
        rosw.run(&mut |_, _| true);
        runs.push((name, "rosw 1e-3", t0.elapsed(), rosw.evals(), rosw.scene().timing()));

        let y: Vec<f64> = sim.positions().as_flattened().to_vec();
        let mut scene = Scene::new(spec(wall, Method::Rkc), sheet_core::Exec::threads(threads)).unwrap();
        let mut dy = vec![0.0; y.len()];
        let (mut kernel, mut forces, mut whole) = (Vec::new(), Vec::new(), Vec::new());
        for batch in 0..61 {
            let before = scene.timing();
            for _ in 0..40 {
                scene.eval(0.0, &y, &mut dy).unwrap();
            }
            let after = scene.timing();
            if batch > 0 {
                // (the first batch warms the caches and the lists)
                kernel.push(ms(after.kernel_sums - before.kernel_sums, 40));
                forces.push(ms(after.forces - before.forces, 40));
                whole.push(ms(after.evaluations - before.evaluations, 40));
            }
        }
        // the same forces on the calling thread alone (Scene::forces), and one sample
        let x = sim.positions().to_vec();
        let mut f = vec![[0.0; 3]; x.len()];
        let serial: Vec<f64> = (0..60)
            .map(|_| {
                let t0 = Instant::now();
                for _ in 0..40 {
                    scene.forces(&x, &mut f).unwrap();
                }
                ms(t0.elapsed(), 40)
            })
            .collect();
        let sample: Vec<f64> = (0..20)
            .map(|_| {
                let t0 = Instant::now();
                std::hint::black_box(Sample::observe(&scene, 0.0, &x, &x, [0.0; 3]));
                ms(t0.elapsed(), 1)
            })
            .collect();
        serial_forces.push((name, median(serial), median(sample)));
        let outside: Vec<f64> = whole.iter().zip(&kernel).map(|(w, k)| (w - k) / k).collect();
        let of_forces: Vec<f64> = forces.iter().zip(&kernel).map(|(f, k)| f / k).collect();
        let rest: Vec<f64> =
            whole.iter().zip(&kernel).zip(&forces).map(|((w, k), f)| (w - k - f) / k).collect();
        println!(
            "| {name} | {:.4} | {:.4} | {:.4} | {:.1} % | {:.1} % | {:.1} % |",
            median(kernel),
            median(forces),
            median(whole),
            100.0 * median(outside),
            100.0 * median(of_forces),
            100.0 * median(rest)
        );
    }
    println!();
    println!("The forces on the calling thread alone (Scene::forces, median of 60 batches of 40) and one sample (Sample::observe, median of 20), ms:");
    println!("| scene | forces, one thread | a sample |");
    println!("|---|---|---|");
    for (name, forces, sample) in serial_forces {
        println!("| {name} | {forces:.4} | {sample:.3} |");
    }
    println!();
    println!("Whole runs to t = 20 (one each), split inside the run:");
    println!("| scene | integrator | evaluations | wall per evaluation | kernel sum | outside it, in the evaluations | outside it, in the run |");
    println!("|---|---|---|---|---|---|---|");
    for (name, integrator, wall, evals, t) in runs {
        let t: EvalTiming = t;
        let k = t.kernel_sums.as_secs_f64();
        println!(
            "| {name} | {integrator} | {evals} | {:.4} | {:.4} | {:.1} % | {:.1} % |",
            ms(wall, evals),
            ms(t.kernel_sums, evals),
            100.0 * (t.evaluations.as_secs_f64() - k) / k,
            100.0 * (wall.as_secs_f64() - k) / k
        );
    }
}

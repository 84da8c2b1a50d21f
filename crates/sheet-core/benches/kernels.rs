//! `cargo bench -p sheet-core`: the velocity sums (reference and fast) and one integrator
//! step on sheets of N = n^2 nodes. Timings only; `settle bench kernels` prints the ratios.

use sheet_core::integrate::{Adaptive, AdaptiveMethod, FixedMethod, FixedStep};
use sheet_core::kernels::{FastVelocity, Kernel};
use sheet_core::mesh::Mesh;
use sheet_core::scene::WallSpec;
use sheet_core::{Scene, SceneSpec};

fn main() {
    divan::main();
}

fn sheet(n: usize) -> (Vec<[f64; 3]>, Vec<[f64; 3]>, f64) {
    let mesh = Mesh::square(n).unwrap();
    let x = mesh.rest.iter().map(|p| [p[0], 1.6 + 0.1 * (1.3 * p[0]).sin(), p[1]]).collect();
    let f = mesh.areas.iter().map(|a| [*a, 0.0, 0.0]).collect();
    (x, f, 2.1842 * (n - 1) as f64 / 2.0)
}

fn kernel(wall: bool, kappa: f64) -> Kernel {
    if wall {
        Kernel::Blakelet { kappa, eta: 1.0 }
    } else {
        Kernel::Stokeslet { kappa, eta: 1.0 }
    }
}

#[divan::bench(args = [(13, false), (25, false), (49, false), (13, true), (25, true), (49, true)])]
fn reference(bencher: divan::Bencher, (n, wall): (usize, bool)) {
    let (x, f, kappa) = sheet(n);
    let k = kernel(wall, kappa);
    let mut out = vec![[0.0; 3]; x.len()];
    bencher.bench_local(|| k.velocities(&x, &f, &x, &mut out));
}

#[divan::bench(args = [(13, false), (25, false), (49, false), (13, true), (25, true), (49, true)])]
fn fast(bencher: divan::Bencher, (n, wall): (usize, bool)) {
    let (x, f, kappa) = sheet(n);
    let mut engine = FastVelocity::new(kernel(wall, kappa), x.len(), rayon::current_num_threads());
    let mut out = vec![[0.0; 3]; x.len()];
    bencher.bench_local(|| engine.velocities(&x, &f, &mut out));
}

fn wall_scene(n: usize) -> Scene {
    let mut spec = SceneSpec::default();
    spec.sheet.n = n;
    spec.wall = Some(WallSpec::default());
    Scene::new(spec, sheet_core::Exec::available()).unwrap()
}

/// One forward-Euler step of the paper's wall scene (one velocity evaluation).
#[divan::bench(args = [13, 25])]
fn euler_step(bencher: divan::Bencher, n: usize) {
    let mut scene = wall_scene(n);
    let mut y = scene.initial().as_flattened().to_vec();
    let mut stepper = FixedStep::new(FixedMethod::Euler, y.len());
    bencher.bench_local(|| stepper.step(&mut scene, 0.0, &mut y, 1e-6).unwrap());
}

/// One RKC step of 0.1 time units of the paper's wall scene (about 20 evaluations).
#[divan::bench(args = [13, 25])]
fn rkc_step(bencher: divan::Bencher, n: usize) {
    let mut scene = wall_scene(n);
    let y0 = scene.initial().as_flattened().to_vec();
    bencher.bench_local(|| {
        let mut it = Adaptive::new(AdaptiveMethod::Rkc, 1e3, 0.1, y0.len());
        let (mut t, mut y) = (0.0, y0.clone());
        it.advance(&mut scene, &mut t, &mut y, 0.1).unwrap();
    });
}

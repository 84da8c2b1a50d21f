//! Whole runs on coarse meshes: a stiff sheet settles like a rigid body, a flexible sheet
//! folds symmetrically, an unstable step is an outcome, results do not depend on the thread
//! count, and scenes build only what they call for.

use sheet_core::observe::centre_of_mass;
use sheet_core::rigid::rigid_motion;
use sheet_core::scene::{FarField, StepRule, StepSize, WallSpec};
use sheet_core::vec3::dot;
use sheet_core::Exec;
use sheet_core::{Method, Outcome, Scene, SceneSpec, Simulation};

fn free(n: usize, e_g: f64, t_end: f64) -> SceneSpec {
    let mut s = SceneSpec::default();
    s.sheet.n = n;
    s.sheet.e_g = e_g;
    s.run.t_end = t_end;
    s.run.sample_dt = 0.1;
    s
}

fn run(spec: SceneSpec) -> Simulation {
    run_on(spec, Exec::available())
}

fn run_on(spec: SceneSpec, exec: Exec) -> Simulation {
    let mut sim = Simulation::new(Scene::new(spec, exec).unwrap()).unwrap();
    let out = sim.run(&mut |_, _| true);
    assert_eq!(out, Outcome::Completed);
    sim
}

#[test]
fn stiff_flat_sheet_settles_broadside_like_a_rigid_body() {
    // E_G = 0.1 at n = 9 relaxes in t ~ 0.1 (measured: v_sed 0.2445 at t = 0, 0.21188 at
    // t = 1, constant to 1e-9 from t = 2)
    let mut spec = free(9, 0.1, 2.5);
    spec.run.dt = StepSize::Rule(StepRule::Stable);
    let sim = run(spec);
    let samples = sim.samples();
    let last = samples.last().unwrap();
    let before = &samples[samples.len() - 6];
    assert!((last.t - before.t - 0.5).abs() < 1e-9);
    assert!(
        (last.v_sed - before.v_sed).abs() < 1e-7 * last.v_sed,
        "not steady: {} vs {}",
        before.v_sed,
        last.v_sed
    );
    assert!(last.b < 1e-3, "did not stay flat: B = {}", last.b);
    // the 1e-4 random perturbation makes a sheet drift by about 3e-6 of its fall
    let fall = dot(sheet_core::vec3::sub(last.com, samples[0].com), sim.scene().g_hat());
    assert!(last.drift < 1e-5 * fall, "drifted sideways by {} in a fall of {fall}", last.drift);
    assert!((last.phi_deg - 90.0).abs() < 0.01);
    // the same kernel, solved as a rigid body on the final shape with the final forces
    let x = sim.positions().to_vec();
    let mut scene = Scene::new(sim.scene().spec().clone(), Exec::available()).unwrap();
    let mut f = vec![[0.0; 3]; x.len()];
    scene.forces(&x, &mut f).unwrap();
    let c = centre_of_mass(&scene.mesh().areas, &x);
    let (u, _) = rigid_motion(&scene.kernel(), &x, &f, c).unwrap();
    let rigid = dot(u, scene.g_hat());
    assert!((last.v_sed - rigid).abs() < 1e-5 * rigid, "flexible {} vs rigid {rigid}", last.v_sed);
}

#[test]
fn flexible_sheet_folds_and_stays_mirror_symmetric() {
    let n = 9;
    let mut spec = free(n, 8.0, 2.0);
    spec.start.perturbation = 0.0;
    let sim = run(spec);
    let b: Vec<f64> = sim.samples().iter().map(|s| s.b).collect();
    assert!(b.windows(2).all(|w| w[1] > w[0]), "B must grow: {b:?}");
    assert!(*b.last().unwrap() > 0.01, "B = {}", b.last().unwrap());
    // the checkerboard mesh is symmetric under (i, j) -> (j, i) (a reflection swapping the
    // sheet's in-plane axes, here y and z) and under the half turn (i, j) -> (n-1-i, n-1-j)
    let x = sim.positions();
    let id = |i: usize, j: usize| j * n + i;
    let com = centre_of_mass(&sim.scene().mesh().areas, x);
    let mut worst = 0.0f64;
    for j in 0..n {
        for i in 0..n {
            let (p, q, r) = (x[id(i, j)], x[id(j, i)], x[id(n - 1 - i, n - 1 - j)]);
            worst = worst.max((p[0] - q[0]).abs()).max((p[1] - q[2]).abs()).max((p[2] - q[1]).abs());
            worst = worst
                .max((p[0] - r[0]).abs())
                .max((p[1] - com[1] + r[1] - com[1]).abs())
                .max((p[2] - com[2] + r[2] - com[2]).abs());
        }
    }
    assert!(worst < 1e-10, "symmetry broken by {worst:e}");
    // folded: the edges lag behind the centre along gravity
    let centre = x[id(n / 2, n / 2)][0];
    let corner = x[id(0, 0)][0];
    assert!(corner < centre - 0.05, "corner {corner} centre {centre}");
}

#[test]
fn an_unstable_step_ends_the_run_as_an_outcome() {
    let spec = free(9, 8.0, 1.0);
    let probe = Simulation::new(Scene::new(spec.clone(), Exec::available()).unwrap()).unwrap();
    let limit = probe.stability().dt_limit;
    let mut spec = spec;
    spec.run.dt = StepSize::Fixed(4.0 * limit);
    let mut sim = Simulation::new(Scene::new(spec, Exec::available()).unwrap()).unwrap();
    match sim.run(&mut |_, _| true) {
        Outcome::Failed { step, kind, reason, .. } => {
            assert!(step > 0);
            assert!(
                ["blow_up", "degenerate_triangle", "non_finite"].contains(&kind.as_str()),
                "{kind}: {reason}"
            );
        }
        other => panic!("a step 4x above the stability limit ended as {other:?}"),
    }
}

#[test]
fn stability_estimate_brackets_the_real_euler_limit() {
    // Euler just below the estimated limit is stable; 1.5x above it is not.
    let spec = free(7, 8.0, 0.3);
    let limit =
        Simulation::new(Scene::new(spec.clone(), Exec::available()).unwrap()).unwrap().stability().dt_limit;
    let mut ok = spec.clone();
    ok.run.dt = StepSize::Fixed(0.9 * limit);
    let mut bad = spec;
    bad.run.dt = StepSize::Fixed(1.5 * limit);
    let mut sim = Simulation::new(Scene::new(ok, Exec::available()).unwrap()).unwrap();
    assert_eq!(sim.run(&mut |_, _| true), Outcome::Completed);
    assert!(sim.samples().last().unwrap().max_strain < 1e-2);
    let mut sim = Simulation::new(Scene::new(bad, Exec::available()).unwrap()).unwrap();
    assert!(matches!(sim.run(&mut |_, _| true), Outcome::Failed { .. }));
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let mut spec = free(9, 8.0, 0.2);
    spec.run.integrator = Method::Rk4;
    spec.wall = Some(WallSpec { d0: 1.3, ..WallSpec::default() });
    let mut runs = Vec::new();
    for threads in [1, 2, 4] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let sim = pool.install(|| run_on(spec.clone(), Exec::threads(threads)));
        runs.push((sim.positions().to_vec(), sim.samples().to_vec()));
    }
    assert!(runs[0] == runs[1] && runs[0] == runs[2]);
}

#[test]
fn the_linearly_implicit_integrator_agrees_with_rkc_and_keeps_its_bits() {
    // a wall run of n = 9 to t = 20: ROS34PW2 at tol 1e-4 against RKC at 1e-7
    let mut spec = free(9, 8.0, 20.0);
    spec.sheet.n = 9;
    spec.run.sample_dt = 0.5;
    spec.wall = Some(WallSpec { alpha_deg: 30.0, d0: 1.5, ..WallSpec::default() });
    let mut reference = spec.clone();
    reference.run.integrator = Method::Rkc;
    reference.run.tol = 1e-7;
    let rkc = run(reference);
    spec.run.integrator = Method::Rosw;
    spec.run.tol = 1e-4;
    let rosw = run(spec.clone());
    let (a, b) = (rkc.samples(), rosw.samples());
    assert_eq!(a.len(), b.len());
    for (p, q) in a.iter().zip(b) {
        assert_eq!(p.t, q.t);
        let (dp, dq) = (p.d.unwrap(), q.d.unwrap());
        assert!((dp - dq).abs() < 2e-3 * dp, "d at t = {}: {dp} (rkc) vs {dq} (rosw)", p.t);
        assert!(
            (p.v_sed - q.v_sed).abs() < 2e-3 * p.v_sed,
            "v_sed at t = {}: {} vs {}",
            p.t,
            p.v_sed,
            q.v_sed
        );
        assert!((p.b - q.b).abs() < 1e-2 * p.b + 1e-3, "B at t = {}: {} vs {}", p.t, p.b, q.b);
    }
    // steps over the stiff modes: long steps, not tied to the samples (cost is the
    // benchmark's business, docs/BENCH.md)
    let st = rosw.rosw_state().unwrap();
    assert!(
        st.stats.steps < 40 && st.stats.max_step > 1.0,
        "{} steps, largest {}",
        st.stats.steps,
        st.stats.max_step
    );
    // W made more than once, so that the restores below rebuild one made after the start
    assert!(st.jacobians > 1, "{} W", st.jacobians);
    // the same bits for any thread count
    for threads in [1, 3] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let again = pool.install(|| run_on(spec.clone(), Exec::threads(threads)));
        assert!(
            again.samples() == rosw.samples() && again.positions() == rosw.positions(),
            "{threads} threads"
        );
    }
    // stopped mid-run and resumed from the checkpoint (through JSON, as the store keeps
    // it): the same samples bit for bit
    for stop_after in [3, 17, 30] {
        let (all, resumed) = stopped_and_resumed(&spec, stop_after);
        assert!(all == rosw.samples(), "resumed after {stop_after} samples");
        assert_eq!(resumed.positions(), rosw.positions());
    }
}

/// A run of `spec` stopped after `stop_after` samples and resumed from its checkpoint
/// (through JSON, as the store keeps it) to the end: the samples of both parts, and the
/// resumed simulation.
fn stopped_and_resumed(spec: &SceneSpec, stop_after: usize) -> (Vec<sheet_core::Sample>, Simulation) {
    let mut first = Simulation::new(Scene::new(spec.clone(), Exec::available()).unwrap()).unwrap();
    let mut seen = 0;
    let out = first.run(&mut |_, _| {
        seen += 1;
        seen < stop_after
    });
    assert_eq!(out, Outcome::Stopped);
    let saved = serde_json::to_string(&first.checkpoint()).unwrap();
    let mut resumed = Simulation::resume(
        Scene::new(spec.clone(), Exec::available()).unwrap(),
        &serde_json::from_str(&saved).unwrap(),
    )
    .unwrap();
    assert_eq!(resumed.run(&mut |_, _| true), Outcome::Completed);
    let mut all = first.samples().to_vec();
    all.extend_from_slice(resumed.samples());
    (all, resumed)
}

/// The same rosw run beside a 30-degree wall (n, t_end, sample_dt, tol) as given and
/// with `change`: both, after checking that d agrees at every sample within `rel` of d.
fn rosw_pair(
    (n, t_end, sample_dt, tol): (usize, f64, f64, f64),
    change: impl Fn(&mut SceneSpec),
    rel: f64,
) -> (Simulation, Simulation) {
    let mut spec = free(n, 8.0, t_end);
    spec.run.sample_dt = sample_dt;
    spec.wall = Some(WallSpec { alpha_deg: 30.0, d0: 1.5, ..WallSpec::default() });
    spec.run.integrator = Method::Rosw;
    spec.run.tol = tol;
    let base = run(spec.clone());
    change(&mut spec);
    let other = run(spec);
    let (a, b) = (base.samples(), other.samples());
    assert_eq!(a.len(), b.len());
    for (p, q) in a.iter().zip(b) {
        let (dp, dq) = (p.d.unwrap(), q.d.unwrap());
        assert!((dp - dq).abs() < rel * dp, "d at t = {}: {dp} (default) vs {dq} (changed)", p.t);
    }
    (base, other)
}

#[test]
fn both_preconditioners_of_the_linearly_implicit_integrator_agree() {
    // the same n = 9 wall run with the sparse D H and the dense M H preconditioner: they
    // change only how GMRES converges, not what it converges to (to the tolerance)
    let dense = |s: &mut SceneSpec| s.run.preconditioner = sheet_core::scene::Preconditioner::Dense;
    let (sparse, dense) = rosw_pair((9, 20.0, 0.5, 1e-4), dense, 5e-4);
    let (s, d) = (sparse.rosw_state().unwrap(), dense.rosw_state().unwrap());
    assert!(!s.dense_fallback && s.jacobians > 0 && d.jacobians > 0);
}

#[test]
fn the_augmented_krylov_solver_converges_to_the_same_run_in_fewer_iterations() {
    // run.krylov = "gcro" changes how each stage's GMRES converges (its Krylov space built
    // outside the directions the step's earlier stages found), not what it converges to
    let gcro = |s: &mut SceneSpec| s.run.krylov = sheet_core::scene::Krylov::Gcro;
    let (plain, gcro) = rosw_pair((17, 40.0, 1.0, 1e-3), gcro, 1e-3);
    let (s, g) = (plain.rosw_state().unwrap(), gcro.rosw_state().unwrap());
    assert!(
        g.krylov_iterations < s.krylov_iterations,
        "GMRES iterations: {} with gcro, {} without",
        g.krylov_iterations,
        s.krylov_iterations
    );
}

#[test]
fn scenes_build_only_what_they_call_for() {
    let free_scene = Scene::new(free(5, 8.0, 1.0), Exec::available()).unwrap();
    assert_eq!(free_scene.effects(), ["membrane", "bending", "gravity", "self_repulsion", "stokeslet"]);
    let mut spec = free(5, 8.0, 1.0);
    spec.wall = Some(WallSpec::default());
    spec.repulsion.enabled = false;
    let wall_scene = Scene::new(spec, Exec::available()).unwrap();
    assert_eq!(wall_scene.effects(), ["membrane", "bending", "gravity", "wall_repulsion", "blakelet"]);
}

#[test]
fn sheet_beside_a_wall_runs_and_reports_wall_observables() {
    let mut spec = free(9, 8.0, 0.5);
    spec.wall = Some(WallSpec { alpha_deg: 30.0, d0: 1.5, ..WallSpec::default() });
    let sim = run(spec);
    let first = &sim.samples()[0];
    let last = sim.samples().last().unwrap();
    assert!((first.d.unwrap() - 1.5).abs() < 1e-3);
    let gap = last.min_wall_gap.unwrap();
    assert!(gap > 0.1 && gap < last.d.unwrap());
    // phi = 90 starts perpendicular to the tilted gravity
    assert!((first.phi_deg - 90.0).abs() < 0.01);
    // hindered by the wall: slower than in free space
    let free_run = run(free(9, 8.0, 0.5));
    assert!(last.v_sed < free_run.samples().last().unwrap().v_sed);
}

#[test]
fn bad_scenes_are_refused_naming_key_and_value() {
    type Edit = Box<dyn Fn(&mut SceneSpec)>;
    let cases: Vec<(Edit, &str)> = vec![
        (Box::new(|s| s.sheet.e_g = 0.0), "sheet.e_g"),
        (Box::new(|s| s.sheet.e_g = f64::NAN), "sheet.e_g"),
        (Box::new(|s| s.sheet.ca = -0.01), "sheet.ca"),
        (Box::new(|s| s.sheet.ca = f64::INFINITY), "sheet.ca"),
        (Box::new(|s| s.sheet.n = 2), "sheet.n"),
        (Box::new(|s| s.wall = Some(WallSpec { alpha_deg: 90.0, ..WallSpec::default() })), "wall.alpha_deg"),
        (Box::new(|s| s.wall = Some(WallSpec { alpha_deg: -1.0, ..WallSpec::default() })), "wall.alpha_deg"),
        (Box::new(|s| s.wall = Some(WallSpec { d0: 1.05, ..WallSpec::default() })), "wall.d0"),
        (Box::new(|s| s.run.t_end = -1.0), "run.t_end"),
        (Box::new(|s| s.run.dt = StepSize::Fixed(0.0)), "run.dt"),
        // the patch far field: a 9 x 9 sheet is too small for 3 patches of 6 nodes a side
        (Box::new(|s| s.run.far_field = FarField::Patches), "run.far_field"),
        (Box::new(|s| s.run.far_order = Some(4)), "run.far_order"),
        // the augmented Krylov solver belongs to rosw (the default integrator is Euler)
        (Box::new(|s| s.run.krylov = sheet_core::scene::Krylov::Gcro), "run.krylov"),
        (
            Box::new(|s| {
                s.sheet.n = 33;
                s.run.far_field = FarField::Patches;
                s.run.far_order = Some(11);
            }),
            "run.far_order",
        ),
        (
            Box::new(|s| {
                s.sheet.n = 33;
                s.run.far_field = FarField::Patches;
                s.run.kernels = sheet_core::scene::KernelImpl::Reference;
            }),
            "run.far_field",
        ),
    ];
    for (edit, key) in cases {
        let mut s = free(9, 8.0, 1.0);
        edit(&mut s);
        let err = Scene::new(s, Exec::available()).err().unwrap_or_else(|| panic!("{key} accepted"));
        assert_eq!(err.key, key, "{err}");
        assert!(err.to_string().contains(key));
    }
    // edge-on (phi = 0) at d0 = 0.5 is fine: the sheet's normal is along the wall normal, its
    // nodes all at the centre's distance
    let mut s = free(9, 8.0, 1.0);
    s.wall = Some(WallSpec { d0: 0.5, ..WallSpec::default() });
    s.start.phi_deg = 0.0;
    assert!(Scene::new(s, Exec::available()).is_ok());
}

/// The model choices the paper leaves open, as scene keys: what phi is measured against
/// beside a tilted wall, the wall repulsion on or off, and the triangulation's diagonals.
#[test]
fn the_open_model_choices_change_what_they_say() {
    use sheet_core::scene::{Diagonals, PhiFrom};
    let mut spec = SceneSpec::default();
    spec.sheet.n = 9;
    spec.wall = Some(WallSpec { alpha_deg: 30.0, d0: 1.5, ..WallSpec::default() });
    let normal = |s: &Scene| {
        let x = s.initial();
        let mesh = s.mesh();
        let mut n = [0.0; 3];
        for t in &mesh.triangles {
            let c = sheet_core::vec3::cross(
                sheet_core::vec3::sub(x[t[1]], x[t[0]]),
                sheet_core::vec3::sub(x[t[2]], x[t[0]]),
            );
            n = sheet_core::vec3::add(n, c);
        }
        let l = sheet_core::vec3::norm(n);
        n.map(|v| v / l)
    };
    // phi = 90 against gravity: the sheet is perpendicular to gravity (normal along g_hat)
    let s = Scene::new(spec.clone(), Exec::available()).unwrap();
    let n = normal(&s);
    assert!(dot(n, s.g_hat()).abs() > 0.999, "{n:?} vs g {:?}", s.g_hat());
    // against the wall: perpendicular to the wall (normal along the wall, x)
    spec.start.phi_from = PhiFrom::Wall;
    let s = Scene::new(spec.clone(), Exec::available()).unwrap();
    let n = normal(&s);
    assert!(n[0].abs() > 0.999 && n[1].abs() < 1e-3, "{n:?}");
    assert!(s.effects().contains(&"wall_repulsion"));
    spec.wall.as_mut().unwrap().repulsion = false;
    let s = Scene::new(spec.clone(), Exec::available()).unwrap();
    assert!(!s.effects().contains(&"wall_repulsion"), "{:?}", s.effects());
    assert!(s.terms().wall_repulsion.is_none());
    // free space has no wall to measure phi against
    let mut free = SceneSpec::default();
    free.start.phi_from = PhiFrom::Wall;
    assert!(Scene::check(&free).unwrap_err().to_string().contains("start.phi_from"));
    // uniform diagonals: every cell split the same way, the same areas and hinge count
    let a = sheet_core::Mesh::with_diagonals(9, Diagonals::Alternating).unwrap();
    let u = sheet_core::Mesh::with_diagonals(9, Diagonals::Uniform).unwrap();
    assert_ne!(a.triangles, u.triangles);
    assert_eq!(a.hinges.len(), u.hinges.len());
    assert!((u.areas.iter().sum::<f64>() - 4.0).abs() < 1e-13);
    assert!(
        u.triangles.chunks(2).all(|t| t[0][0] + 1 == t[0][1] && t[0][2] == t[1][1]),
        "one diagonal direction"
    );
}

/// The hypotheses of issue 24 section 5 as scene keys: the perturbation in 3-D, the wall
/// repulsion on the centre of mass, the printed Blakelet (the fast engine plus its
/// difference equal to the reference sum of the printed kernel), the stripe triangulations.
#[test]
fn the_hypotheses_keys_build_what_they_name() {
    use sheet_core::integrate::Rhs;
    use sheet_core::scene::{BlakeletForm, Diagonals, KernelImpl, PerturbationMode, RepulsionOn};
    let mut spec = SceneSpec::default();
    spec.sheet.n = 9;
    spec.start.perturbation = 1e-2;
    spec.wall = Some(WallSpec { alpha_deg: 30.0, d0: 1.5, ..WallSpec::default() });
    let plain = Scene::new(spec.clone(), Exec::serial()).unwrap();
    let normal = plain.g_hat();
    // along the normal: every displacement from the flat sheet is parallel to it
    let flat = {
        let mut s = spec.clone();
        s.start.perturbation = 0.0;
        Scene::new(s, Exec::serial()).unwrap().initial().to_vec()
    };
    let along = |x: &[sheet_core::vec3::V3]| {
        x.iter().zip(&flat).map(|(a, b)| sheet_core::vec3::sub(*a, *b)).collect::<Vec<_>>()
    };
    for d in along(plain.initial()) {
        let n = sheet_core::vec3::norm(d);
        assert!((dot(d, normal).abs() - n).abs() < 1e-12, "{d:?} not along {normal:?}");
    }
    spec.start.perturbation_mode = PerturbationMode::Random3d;
    let random = Scene::new(spec.clone(), Exec::serial()).unwrap();
    let d = along(random.initial());
    let off_normal =
        d.iter().filter(|d| (dot(**d, normal).abs() - sheet_core::vec3::norm(**d)).abs() > 1e-4).count();
    assert!(off_normal > 70, "only {off_normal} of 81 displaced off the normal");
    assert!(d.iter().all(|v| v.iter().all(|c| c.abs() <= 1e-2)), "each component within the amplitude");
    spec.start.perturbation_mode = PerturbationMode::Normal;
    // the centre's repulsion: the term is there, on the centre
    let mut centre = spec.clone();
    centre.wall.as_mut().unwrap().repulsion_on = RepulsionOn::Centre;
    let s = Scene::new(centre, Exec::serial()).unwrap();
    assert!(s.terms().wall_repulsion.as_ref().unwrap().on_the_centre());
    assert!(!plain.terms().wall_repulsion.as_ref().unwrap().on_the_centre());
    // the printed Blakelet: fast engine + difference = reference sum, to rounding; and it
    // moves the sheet differently from the regularized kernel
    let mut printed = spec.clone();
    printed.wall.as_mut().unwrap().d0 = 1.0;
    let regular = printed.clone();
    printed.wall.as_mut().unwrap().blakelet = BlakeletForm::Printed;
    let mut reference = printed.clone();
    reference.run.kernels = KernelImpl::Reference;
    let y: Vec<f64> = Scene::new(printed.clone(), Exec::serial()).unwrap().initial().as_flattened().to_vec();
    let v = |spec: SceneSpec| {
        let mut s = Scene::new(spec, Exec::threads(2)).unwrap();
        let mut out = vec![0.0; y.len()];
        s.eval(0.0, &y, &mut out).unwrap();
        out
    };
    let (fast, slow, right) = (v(printed.clone()), v(reference), v(regular));
    let big = slow.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let err = fast.iter().zip(&slow).fold(0.0f64, |m, (a, b)| m.max((a - b).abs())) / big;
    assert!(err < 1e-12, "fast + difference vs reference: {err:e}");
    let moved = fast.iter().zip(&right).fold(0.0f64, |m, (a, b)| m.max((a - b).abs())) / big;
    assert!(moved > 1e-3, "the printed sign changed the velocities by only {moved:e}");
    assert!(Scene::new(printed, Exec::serial()).unwrap().effects().contains(&"blakelet_printed"));
    // the stripe triangulations build
    for d in [Diagonals::Rows, Diagonals::Columns] {
        let mut s = spec.clone();
        s.sheet.diagonals = d;
        assert_eq!(Scene::new(s, Exec::serial()).unwrap().mesh().triangles.len(), 128);
    }
}

/// A 7 x 7 sheet beside a 30-degree wall, bent by an RKC run to t = 2, self-repulsion off:
/// its spec and the run.
fn bent_beside_the_wall() -> (SceneSpec, Simulation) {
    let mut spec = free(7, 8.0, 2.0);
    spec.wall = Some(WallSpec { alpha_deg: 30.0, d0: 1.2, ..WallSpec::default() });
    spec.repulsion.enabled = false;
    spec.run.integrator = Method::Rkc;
    spec.run.tol = 1e-6;
    (spec.clone(), run(spec))
}

#[test]
fn the_approximate_jacobian_is_the_velocity_s_derivative_less_the_mobility_s_change() {
    use sheet_core::integrate::Rhs;
    // a bent sheet beside the wall, self-repulsion off: J = M H leaves out only dM/dx F,
    // small beside the stiff M H
    let (spec, sim) = bent_beside_the_wall();
    let y: Vec<f64> = sim.positions().as_flattened().to_vec();
    let mut scene = Scene::new(spec, Exec::available()).unwrap();
    let n = y.len();
    let mut j = vec![0.0; n * n];
    scene.jacobian(0.0, &y, &mut j).unwrap();
    // central differences of the whole velocity, column by column
    let (mut fp, mut fm) = (vec![0.0; n], vec![0.0; n]);
    let mut fd = vec![0.0; n * n];
    for c in 0..n {
        let h = 1e-6;
        let mut yp = y.clone();
        yp[c] += h;
        scene.eval(0.0, &yp, &mut fp).unwrap();
        yp[c] = y[c] - h;
        scene.eval(0.0, &yp, &mut fm).unwrap();
        for r in 0..n {
            fd[c * n + r] = (fp[r] - fm[r]) / (2.0 * h);
        }
    }
    let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    let diff: Vec<f64> = j.iter().zip(&fd).map(|(a, b)| a - b).collect();
    let rel = norm(&diff) / norm(&fd);
    assert!(rel < 1e-3, "|J - J_fd| / |J_fd| = {rel:e}");
    // the colouring: a 25 x 25 sheet's local forces need 3 x (colours) evaluations
    let mesh = sheet_core::Mesh::square(25).unwrap();
    let colours = sheet_core::jacobian::Plan::new(&mesh).colours();
    assert_eq!(colours, 18, "colours of the greedy colouring at n = 25");
    eprintln!("relative difference {rel:e}; {colours} colours at n = 25");
}

#[test]
fn the_sparse_approximate_jacobian_is_each_node_s_own_mobility_times_h() {
    use sheet_core::integrate::Rhs;
    // the same bent sheet: the sparse W applied to a vector equals each node's own
    // mobility block times a central difference of the forces along that vector
    let (spec, sim) = bent_beside_the_wall();
    let x = sim.positions().to_vec();
    let y: Vec<f64> = x.as_flattened().to_vec();
    let mut scene = Scene::new(spec, Exec::available()).unwrap();
    let mut triplets = Vec::new();
    assert!(scene.jacobian_sparse(0.0, &y, &mut triplets).unwrap());
    let n = y.len();
    let v: Vec<f64> = (0..n).map(|i| ((i * 7919) % 13) as f64 / 13.0 - 0.5).collect();
    let mut wv = vec![0.0; n];
    for &(r, c, w) in &triplets {
        wv[r] += w * v[c];
    }
    let h = 1e-6;
    let shifted = |sign: f64| -> Vec<[f64; 3]> {
        x.iter().enumerate().map(|(i, p)| std::array::from_fn(|d| p[d] + sign * h * v[3 * i + d])).collect()
    };
    let (mut fp, mut fm) = (vec![[0.0; 3]; x.len()], vec![[0.0; 3]; x.len()]);
    scene.forces(&shifted(1.0), &mut fp).unwrap();
    scene.forces(&shifted(-1.0), &mut fm).unwrap();
    let mut want = vec![0.0; n];
    for k in 0..x.len() {
        let own = scene.kernel().tensor(x[k], x[k]);
        for r in 0..3 {
            want[3 * k + r] = (0..3).map(|c| own[r][c] * (fp[k][c] - fm[k][c]) / (2.0 * h)).sum();
        }
    }
    let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    let diff: Vec<f64> = wv.iter().zip(&want).map(|(a, b)| a - b).collect();
    let rel = norm(&diff) / norm(&want);
    assert!(rel < 1e-5, "|W v - D H v| / |D H v| = {rel:e}");
    // as sparse as H: 3 rows per node of each column's force support, at most 13 nodes
    // (itself, its 6 neighbours and the 6 far corners of its hinges)
    assert!(triplets.len() <= 39 * n, "{} entries for {n} columns", triplets.len());
}

#[test]
fn a_wall_run_with_the_patch_far_field_follows_the_direct_one_and_resumes_bit_for_bit() {
    // n = 25 beside the wall with rosw to t = 20 (the reference case's start): 4 x 4
    // patches at order 4
    let mut spec = free(25, 8.0, 20.0);
    spec.wall = Some(WallSpec::default());
    spec.start.phi_deg = 90.0;
    spec.run.integrator = Method::Rosw;
    spec.run.tol = 1e-3;
    spec.run.sample_dt = 2.0;
    let direct = run(spec.clone());
    spec.run.far_field = FarField::Patches;
    spec.run.far_order = Some(4);
    let patched = run(spec.clone());
    assert_eq!(patched.scene().far_field_stats(), Some((0, 4)));
    for (p, q) in patched.samples().iter().zip(direct.samples()) {
        let (dp, dq) = (p.d.unwrap(), q.d.unwrap());
        // measured when written: at most 1.25e-4 apart, at t = 16 (the tolerance is 1e-3
        // a step: the two runs take different steps; the velocities' own difference is
        // the business of the kernel tests)
        assert!((dp - dq).abs() < 3e-4, "d at t = {}: {dp} vs {dq}", p.t);
    }
    assert_ne!(patched.samples().last(), direct.samples().last(), "the approximation changed nothing");
    let (all, resumed) = stopped_and_resumed(&spec, 5);
    assert!(all == patched.samples(), "resumed after 5 samples");
    assert_eq!(resumed.positions(), patched.positions());
    let one = run_on(spec, Exec::threads(1));
    assert!(one.samples() == patched.samples(), "one thread");
}

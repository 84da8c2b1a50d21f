//! Hard cases stay numerically stable: a very flexible sheet folding onto itself, an
//! edge-on start that must reorient, a stiff sheet deposited on a steep wall under wall
//! repulsion for a long time, Ca = 0.001, and a start a few l_min from the wall. Coarse
//! meshes here; the paper's mesh in the slow tier (`cargo test --release -- --ignored`).

use sheet_core::scene::WallSpec;
use sheet_core::{Method, Outcome, Sample, Scene, SceneSpec, Simulation};

thread_local! {
    /// The integrator the hard cases run with (RKC, or the linearly implicit ROS34PW2).
    static METHOD: std::cell::Cell<Method> = const { std::cell::Cell::new(Method::Rkc) };
}

fn spec(n: usize, e_g: f64, t_end: f64, sample_dt: f64) -> SceneSpec {
    let mut s = SceneSpec::default();
    s.sheet.n = n;
    s.sheet.e_g = e_g;
    s.run.t_end = t_end;
    s.run.sample_dt = sample_dt;
    s.run.integrator = METHOD.get();
    s.run.tol = 1e-5;
    s
}

/// Runs to completion and checks what every hard case must satisfy: completed, finite,
/// never through the wall, never through itself, stats reported.
fn run_stable(spec: SceneSpec) -> (Simulation, Vec<Sample>) {
    let name =
        format!("n={} E_G={} wall={:?} phi={}", spec.sheet.n, spec.sheet.e_g, spec.wall, spec.start.phi_deg);
    let mut sim = Simulation::new(Scene::new(spec, sheet_core::Exec::available()).unwrap()).unwrap();
    let outcome = sim.run(&mut |_, _| true);
    let stats = sim.adaptive_stats().unwrap().clone();
    eprintln!(
        "{name}: {outcome:?}, {} steps, {} rejected (error), {} rejected (failure: {:?}), {} evals, {} stages max",
        stats.steps, stats.rejected_error, stats.rejected_failure, stats.last_failure, stats.evals, stats.max_stages
    );
    assert_eq!(outcome, Outcome::Completed, "{name}");
    assert!(stats.steps > 0);
    let samples = sim.samples().to_vec();
    for s in &samples {
        assert!(s.com.iter().all(|c| c.is_finite()) && s.b.is_finite(), "{name}: non-finite at t = {}", s.t);
        if let Some(g) = s.min_wall_gap {
            assert!(g > 0.0, "{name}: through the wall at t = {}", s.t);
        }
        // the repulsion keeps non-neighbouring nodes apart (sigma = 0.06)
        assert!(s.min_self_gap > 0.03, "{name}: self-contact {} at t = {}", s.min_self_gap, s.t);
        assert!(s.max_strain < 0.05, "{name}: strain {} at t = {}", s.max_strain, s.t);
    }
    (sim, samples)
}

fn energy(s: &Sample, name: &str) -> f64 {
    s.energies.iter().find(|e| e.0 == name).map_or(0.0, |e| e.1)
}

fn folding_onto_itself(n: usize, t_end: f64) {
    let (_, samples) = run_stable(spec(n, 198.0, t_end, 2.0));
    let touched = samples.iter().filter(|s| energy(s, "self_repulsion") > 0.0).count();
    assert!(touched >= 3, "self-repulsion never engaged");
    assert!(samples.last().unwrap().b > 10.0);
}

#[test]
fn very_flexible_sheet_folds_onto_itself() {
    // measured at n = 17: nodes come within sigma from t ~ 40 and are held at ~0.05
    folding_onto_itself(17, 60.0);
}

fn edge_on_reorients(n: usize, t_end: f64) {
    let mut s = spec(n, 8.0, t_end, 10.0);
    s.start.phi_deg = 0.0;
    let (_, samples) = run_stable(s);
    let last = samples.last().unwrap();
    assert!((last.phi_deg - 90.0).abs() < 2.0, "ended at phi = {}", last.phi_deg);
    assert!(last.drift > 0.5, "reorientation drifts sideways: {}", last.drift);
}

#[test]
fn edge_on_sheet_reorients_broadside() {
    // measured at n = 9: phi 0 -> 50 degrees at t = 160, 89.98 at t = 300, drift 2.1
    edge_on_reorients(9, 300.0);
}

fn deposits_on_steep_wall(n: usize, t_end: f64) {
    let mut s = spec(n, 1.0, t_end, 2.0);
    s.wall = Some(WallSpec { alpha_deg: 60.0, d0: 1.5, ..WallSpec::default() });
    let d_lim = 0.1;
    let (_, samples) = run_stable(s);
    // it reaches the repulsion range at t ~ 52 and must then rest there
    let late: Vec<&Sample> = samples.iter().filter(|s| s.t >= t_end - 50.0).collect();
    assert!(late.iter().all(|s| s.min_wall_gap.unwrap() < d_lim), "not resting on the wall repulsion");
    assert!(late.iter().all(|s| energy(s, "wall_repulsion") > 0.0));
    let (a, b) = (late[late.len() - 6].d.unwrap(), late.last().unwrap().d.unwrap());
    assert!((a - b).abs() < 1e-3, "still moving off the wall: d {a} -> {b}");
}

#[test]
fn stiff_sheet_deposits_on_a_steep_wall() {
    // measured at n = 9: the lowest node enters d_lim at t ~ 52, then rests ~0.075 from
    // the wall
    deposits_on_steep_wall(9, 120.0);
}

fn very_inextensible(n: usize) {
    let mut stiff = spec(n, 8.0, 3.0, 0.5);
    stiff.sheet.ca = 0.001;
    let (_, a) = run_stable(stiff);
    let (_, b) = run_stable(spec(n, 8.0, 3.0, 0.5));
    let (sa, sb) = (a.last().unwrap().max_strain, b.last().unwrap().max_strain);
    // a stiffer membrane strains less (measured at t = 3: ratio above 5 at n = 9, 3.9 at
    // n = 25, where the largest strain sits in the fold)
    assert!(sa < sb / 2.5, "Ca = 0.001 strain {sa} vs Ca = 0.01 strain {sb}");
    // and it folds alike (the paper: no qualitative change); measured at n = 9, t = 3:
    // B = 0.235 at Ca = 0.001, 0.179 at Ca = 0.01
    let (ba, bb) = (a.last().unwrap().b, b.last().unwrap().b);
    assert!(ba > 0.1 && (0.7..1.5).contains(&(ba / bb)), "B {ba} vs {bb}");
}

#[test]
fn capillary_number_a_tenth_of_the_paper() {
    very_inextensible(9);
}

fn start_near_the_wall(n: usize) {
    let l_min = 2.0 / (n - 1) as f64;
    let mut s = spec(n, 8.0, 10.0, 1.0);
    s.start.phi_deg = 0.0; // parallel to the wall
    s.wall = Some(WallSpec { d0: 2.0 * l_min, ..WallSpec::default() });
    let (_, samples) = run_stable(s);
    let first = &samples[0];
    assert!((first.min_wall_gap.unwrap() - 2.0 * l_min).abs() < 1e-3);
    // it stays beside the wall: its centre ends within one half-width of it
    let last = samples.last().unwrap();
    assert!(last.d.unwrap() < 1.0);
}

#[test]
fn sheet_started_two_l_min_from_the_wall() {
    start_near_the_wall(9);
}

/// Every hard case again with the linearly implicit integrator.
#[test]
fn hard_cases_with_the_linearly_implicit_integrator() {
    METHOD.set(Method::Rosw);
    very_flexible_sheet_folds_onto_itself();
    edge_on_sheet_reorients_broadside();
    stiff_sheet_deposits_on_a_steep_wall();
    capillary_number_a_tenth_of_the_paper();
    sheet_started_two_l_min_from_the_wall();
}

#[test]
#[ignore = "slow tier: the paper's mesh (cargo test --release -- --ignored)"]
fn slow_paper_mesh_hard_cases() {
    folding_onto_itself(25, 150.0); // engages from t ~ 60 at n = 25
    edge_on_reorients(25, 300.0);
    deposits_on_steep_wall(25, 200.0); // enters d_lim at t ~ 80, at rest from t ~ 130
    very_inextensible(25);
    start_near_the_wall(25);
    METHOD.set(Method::Rosw);
    folding_onto_itself(25, 150.0);
    edge_on_reorients(25, 300.0);
    deposits_on_steep_wall(25, 200.0);
    very_inextensible(25);
    start_near_the_wall(25);
}

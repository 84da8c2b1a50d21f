//! Every force term against a central difference of its energy on random deformed sheets;
//! rigid-motion invariance of the energies; zero net force and torque of internal forces;
//! the analytic anchors of docs/MODEL-CHOICES.md sections 3 and 4.

use super::common::{rand_v3, rng, uniform};
use sheet_core::forces::{Bending, ForceTerm, Gravity, Membrane, SelfRepulsion, WallRepulsion};
use sheet_core::mesh::Mesh;
use sheet_core::vec3::{add, cross, norm, scale, V3};

/// A smoothly bent, stretched and randomly jittered sheet.
fn deformed(mesh: &Mesh, seed: u64, jitter: f64) -> Vec<V3> {
    let mut g = rng(seed);
    mesh.rest
        .iter()
        .map(|p| {
            let (x, y) = (p[0], p[1]);
            let base = [
                x * (1.0 + 0.03 * y),
                y * (1.0 - 0.02 * x),
                0.3 * (1.3 * x).sin() * (0.9 * y).cos() + 0.1 * x * y,
            ];
            add(base, rand_v3(&mut g, jitter))
        })
        .collect()
}

/// max over nodes and components of |F - F_fd| / max |F|, F_fd from central differences.
fn fd_error(term: &mut dyn ForceTerm, x: &[V3], h: f64) -> f64 {
    let mut f = vec![[0.0; 3]; x.len()];
    term.add_forces(x, &mut f).unwrap();
    let fmax = f.iter().map(|v| norm(*v)).fold(0.0, f64::max);
    assert!(fmax > 0.0, "{}: no force at all", term.name());
    let mut worst = 0.0f64;
    let mut y = x.to_vec();
    for i in 0..x.len() {
        for d in 0..3 {
            y[i][d] = x[i][d] + h;
            let ep = term.energy(&y);
            y[i][d] = x[i][d] - h;
            let em = term.energy(&y);
            y[i][d] = x[i][d];
            let fd = -(ep - em) / (2.0 * h);
            worst = worst.max((fd - f[i][d]).abs() / fmax);
        }
    }
    worst
}

#[test]
fn membrane_forces_match_energy_differences() {
    let mesh = Mesh::square(7).unwrap();
    for seed in 1..4 {
        let x = deformed(&mesh, seed, 0.02);
        let mut m = Membrane::new(&mesh, 100.0);
        let err = fd_error(&mut m, &x, 1e-6);
        assert!(err < 1e-7, "seed {seed}: {err:e}");
    }
}

#[test]
fn bending_forces_match_energy_differences() {
    let mesh = Mesh::square(7).unwrap();
    for seed in 1..4 {
        let x = deformed(&mesh, seed, 0.05);
        let mut b = Bending::new(&mesh, 1.03 / 8.0);
        let err = fd_error(&mut b, &x, 1e-6);
        assert!(err < 1e-7, "seed {seed}: {err:e}");
    }
}

/// The per-triangle energies (what a VTK export shows per cell) sum to the energy, and a
/// triangle's share is where the deformation is: zero on the flat rest sheet.
#[test]
fn triangle_energies_sum_to_the_energy_and_vanish_at_rest() {
    let mesh = Mesh::square(7).unwrap();
    let x = deformed(&mesh, 2, 0.05);
    let m = Membrane::new(&mesh, 100.0);
    let b = Bending::new(&mesh, 1.03 / 8.0);
    for (name, per, total) in [
        ("membrane", m.triangle_energies(&x), m.energy(&x)),
        ("bending", b.triangle_energies(&x), b.energy(&x)),
    ] {
        assert_eq!(per.len(), mesh.triangles.len());
        let sum: f64 = per.iter().sum();
        assert!((sum - total).abs() <= 1e-12 * total.abs(), "{name}: {sum} against {total}");
        assert!(per.iter().all(|e| *e >= -1e-15), "{name}: a negative share");
    }
    let rest: Vec<V3> = mesh.rest.iter().map(|p| [p[0], p[1], 0.0]).collect();
    assert!(m.triangle_energies(&rest).iter().chain(&b.triangle_energies(&rest)).all(|e| e.abs() < 1e-12));
}

#[test]
fn gravity_forces_match_energy_differences() {
    let mesh = Mesh::square(5).unwrap();
    let x = deformed(&mesh, 2, 0.05);
    let a = 0.4f64;
    let mut g = Gravity::new(&mesh, [a.cos(), -a.sin(), 0.0]);
    assert!(fd_error(&mut g, &x, 1e-6) < 1e-8);
    let mut f = vec![[0.0; 3]; x.len()];
    g.add_forces(&x, &mut f).unwrap();
    let total = f.iter().fold([0.0; 3], |s, v| add(s, *v));
    assert!((norm(total) - 4.0).abs() < 1e-13, "total weight {}", norm(total));
}

/// An n = 9 sheet folded in half along X = 0 so that its halves face each other 0.045
/// apart, closer than sigma = 0.06.
fn folded(mesh: &Mesh, gap: f64, seed: u64) -> Vec<V3> {
    let mut g = rng(seed);
    mesh.rest
        .iter()
        .map(|p| {
            let base = if p[0] > 0.0 { [-p[0], p[1], gap] } else { [p[0], p[1], 0.0] };
            add(base, rand_v3(&mut g, 0.003))
        })
        .collect()
}

#[test]
fn self_repulsion_forces_match_energy_differences() {
    let mesh = Mesh::square(9).unwrap();
    let x = folded(&mesh, 0.045, 4);
    let mut s = SelfRepulsion::new(0.06, 4e-6, mesh.ring3.clone());
    assert!(s.energy(&x) > 0.0);
    let err = fd_error(&mut s, &x, 1e-7);
    assert!(err < 1e-6, "{err:e}");
    assert!(s.candidate_pairs() > 10);
}

#[test]
fn self_repulsion_ignores_ring_neighbours_and_a_flat_sheet() {
    let mesh = Mesh::square(25).unwrap();
    let x: Vec<V3> = mesh.rest.iter().map(|p| [p[0], p[1], 0.0]).collect();
    let mut s = SelfRepulsion::new(0.06, 4e-6, mesh.ring3.clone());
    let mut f = vec![[0.0; 3]; x.len()];
    s.add_forces(&x, &mut f).unwrap();
    assert_eq!(s.energy(&x), 0.0);
    assert_eq!(s.candidate_pairs(), 0, "a flat sheet has no candidate pairs");
    assert!(f.iter().all(|v| *v == [0.0; 3]));
}

#[test]
fn self_repulsion_neighbour_list_never_changes_the_forces() {
    // A persistent term (reusing its list) and a fresh term (building a new one) give the
    // same bits at every step of a folding motion.
    let mesh = Mesh::square(9).unwrap();
    let mut kept = SelfRepulsion::new(0.06, 4e-6, mesh.ring3.clone());
    let mut g = rng(9);
    let mut x = folded(&mesh, 0.11, 1);
    for step in 0..60 {
        for p in x.iter_mut() {
            if p[2] > 0.02 {
                p[2] -= 0.0012;
            }
            *p = add(*p, rand_v3(&mut g, 5e-4));
            p[0] += 0.002; // a common drift does not force rebuilds
        }
        let mut f1 = vec![[0.0; 3]; x.len()];
        let mut f2 = vec![[0.0; 3]; x.len()];
        kept.add_forces(&x, &mut f1).unwrap();
        let mut fresh = SelfRepulsion::new(0.06, 4e-6, mesh.ring3.clone());
        fresh.add_forces(&x, &mut f2).unwrap();
        assert_eq!(f1, f2, "step {step}");
        // the energy from the kept list (and from the fresh one, built at x) is that of a
        // fresh search
        let want = SelfRepulsion::new(0.06, 4e-6, mesh.ring3.clone()).energy(&x);
        assert_eq!(kept.energy(&x).to_bits(), want.to_bits(), "step {step}");
        assert_eq!(fresh.energy(&x).to_bits(), want.to_bits(), "step {step}");
    }
    assert!(kept.rebuilds() < 30, "{} rebuilds", kept.rebuilds());
    assert!(kept.energy(&x) > 0.0);
}

#[test]
fn wall_repulsion_forces_match_energy_differences() {
    let mesh = Mesh::square(7).unwrap();
    let mut g = rng(6);
    let x: Vec<V3> = mesh.rest.iter().map(|p| [p[0], uniform(&mut g, 0.04, 0.095), p[1]]).collect();
    let mut w = WallRepulsion::new(0.1, 4e-6);
    let err = fd_error(&mut w, &x, 1e-8);
    assert!(err < 1e-6, "{err:e}");
    let mut f = vec![[0.0; 3]; x.len()];
    w.add_forces(&x, &mut f).unwrap();
    assert!(f.iter().all(|v| v[0] == 0.0 && v[2] == 0.0 && v[1] > 0.0), "wall-normal and repulsive only");
    let far: Vec<V3> = x.iter().map(|p| [p[0], 0.1 + p[1], p[2]]).collect();
    assert_eq!(w.energy(&far), 0.0);
}

/// `wall.repulsion_on = "centre"`: the potential of the centre of mass's height, its force
/// shared by area; against central differences of that energy, and its total equal to one
/// node's push at the centre's height.
#[test]
fn wall_repulsion_on_the_centre_matches_energy_differences() {
    let mesh = Mesh::square(7).unwrap();
    let mut g = rng(7);
    // a tilted sheet whose centre lies within d_lim: its lowest nodes below, the highest above
    let x: Vec<V3> =
        mesh.rest.iter().map(|p| [p[0], 0.06 + 0.02 * p[0] + uniform(&mut g, -0.005, 0.005), p[1]]).collect();
    let mut w = WallRepulsion::on_centre(0.1, 4e-6, &mesh.areas);
    assert!(w.on_the_centre());
    let err = fd_error(&mut w, &x, 1e-8);
    assert!(err < 1e-6, "{err:e}");
    let mut f = vec![[0.0; 3]; x.len()];
    w.add_forces(&x, &mut f).unwrap();
    let yc: f64 = mesh.areas.iter().zip(&x).map(|(a, p)| a * p[1]).sum::<f64>() / 4.0;
    let mut one = WallRepulsion::new(0.1, 4e-6);
    let mut single = vec![[0.0; 3]];
    one.add_forces(&[[0.0, yc, 0.0]], &mut single).unwrap();
    let total: f64 = f.iter().map(|v| v[1]).sum();
    assert!((total - single[0][1]).abs() < 1e-12 * total, "{total} vs {}", single[0][1]);
    // by area: a corner node gets a quarter of an interior node's share
    assert!((f[0][1] * 4.0 - f[8][1]).abs() < 1e-12 * f[8][1]);
    // the centre above d_lim: nothing, even with nodes below it
    let high: Vec<V3> = mesh.rest.iter().map(|p| [p[0], 0.15 + 0.1 * p[0], p[1]]).collect();
    assert_eq!(w.energy(&high), 0.0);
    let mut f = vec![[0.0; 3]; x.len()];
    w.add_forces(&high, &mut f).unwrap();
    assert!(f.iter().all(|v| *v == [0.0; 3]));
}

fn rotate(x: &[V3], axis: V3, angle: f64, shift: V3) -> Vec<V3> {
    let k = scale(1.0 / norm(axis), axis);
    let (s, c) = angle.sin_cos();
    x.iter()
        .map(|v| {
            // Rodrigues
            let kv = cross(k, *v);
            let kd = k[0] * v[0] + k[1] * v[1] + k[2] * v[2];
            add(add(add(scale(c, *v), scale(s, kv)), scale((1.0 - c) * kd, k)), shift)
        })
        .collect()
}

fn internal_terms(mesh: &Mesh) -> Vec<Box<dyn ForceTerm>> {
    vec![
        Box::new(Membrane::new(mesh, 100.0)),
        Box::new(Bending::new(mesh, 0.3)),
        Box::new(SelfRepulsion::new(0.06, 4e-6, mesh.ring3.clone())),
    ]
}

#[test]
fn energies_are_invariant_under_rigid_motions() {
    let mesh = Mesh::square(9).unwrap();
    let mut tested = std::collections::BTreeSet::new();
    for (k, x) in [deformed(&mesh, 3, 0.03), folded(&mesh, 0.045, 2)].into_iter().enumerate() {
        let moved = rotate(&x, [0.3, -1.0, 0.7], 1.1, [2.0, -0.5, 3.0]);
        for term in internal_terms(&mesh) {
            let (e0, e1) = (term.energy(&x), term.energy(&moved));
            assert!((e0 - e1).abs() <= 1e-12 * e0.abs(), "{} config {k}: {e0} vs {e1}", term.name());
            if e0 > 0.0 {
                tested.insert(term.name());
            }
        }
    }
    assert_eq!(tested.len(), 3, "every term must have energy in some configuration: {tested:?}");
}

#[test]
fn internal_forces_have_zero_net_force_and_torque() {
    let mesh = Mesh::square(9).unwrap();
    let mut tested = std::collections::BTreeSet::new();
    for x in [deformed(&mesh, 5, 0.03), folded(&mesh, 0.045, 3)] {
        for mut term in internal_terms(&mesh) {
            let mut f = vec![[0.0; 3]; x.len()];
            term.add_forces(&x, &mut f).unwrap();
            let size: f64 = f.iter().map(|v| norm(*v)).sum();
            let total = f.iter().fold([0.0; 3], |s, v| add(s, *v));
            let torque = x.iter().zip(&f).fold([0.0; 3], |s, (p, v)| add(s, cross(*p, *v)));
            if size > 0.0 {
                tested.insert(term.name());
            }
            assert!(norm(total) <= 1e-13 * size, "{}: net force {:e} of {size:e}", term.name(), norm(total));
            assert!(norm(torque) <= 1e-13 * size, "{}: net torque {:e}", term.name(), norm(torque));
        }
    }
    assert_eq!(tested.len(), 3, "every term must have forces in some configuration: {tested:?}");
}

#[test]
fn membrane_energy_of_uniform_stretches() {
    let mesh = Mesh::square(25).unwrap();
    let m = Membrane::new(&mesh, 1.0);
    let l: f64 = 1.1;
    let uni: Vec<V3> = mesh.rest.iter().map(|p| [l * p[0], p[1], 0.0]).collect();
    let want = 4.0 * 0.5 * (l * l + 1.0 + 1.0 / (l * l) - 3.0);
    assert!((m.energy(&uni) - want).abs() < 1e-12, "{} vs {want}", m.energy(&uni));
    let bi: Vec<V3> = mesh.rest.iter().map(|p| [l * p[0], l * p[1], 0.0]).collect();
    let want = 2.0 * (2.0 * l * l + l.powi(-4) - 3.0);
    assert!((m.energy(&bi) - want).abs() < 1e-12);
    assert!((m.max_strain(&bi) - 0.1).abs() < 1e-12);
    let rest: Vec<V3> = mesh.rest.iter().map(|p| [p[0], p[1], 0.0]).collect();
    assert!(m.energy(&rest).abs() < 1e-13);
}

#[test]
fn bending_onto_a_cylinder_about_a_side() {
    // docs/MODEL-CHOICES.md 4: a sheet bent onto a cylinder about a side axis has discrete energy
    // k_b (n-2)/(n-1) times the continuum (K_B/2) c^2 * area when k_b = K_B.
    for n in [9, 25] {
        let mesh = Mesh::square(n).unwrap();
        let c = 0.02;
        let x: Vec<V3> =
            mesh.rest.iter().map(|p| [(c * p[0]).sin() / c, p[1], (1.0 - (c * p[0]).cos()) / c]).collect();
        let b = Bending::new(&mesh, 1.0);
        let ratio = b.energy(&x) / (0.5 * c * c * 4.0);
        let want = (n - 2) as f64 / (n - 1) as f64;
        assert!((ratio - want).abs() < 1e-3, "n = {n}: {ratio} vs {want}");
    }
}

#[test]
fn degenerate_triangles_are_reported_not_hidden() {
    let mesh = Mesh::square(5).unwrap();
    let mut x: Vec<V3> = mesh.rest.iter().map(|p| [p[0], p[1], 0.0]).collect();
    x[6] = x[7]; // collapse a triangle
    let mut m = Membrane::new(&mesh, 100.0);
    let mut f = vec![[0.0; 3]; x.len()];
    let err = m.add_forces(&x, &mut f).unwrap_err();
    assert!(err.to_string().contains("degenerated"), "{err}");
}

/// The serial membrane + bending + gravity forces of `x`, or their error.
fn serial_local(mesh: &Mesh, x: &[V3]) -> Result<Vec<V3>, sheet_core::RhsError> {
    let (mut m, mut b, mut g) =
        (Membrane::new(mesh, 37.0), Bending::new(mesh, 0.13), Gravity::new(mesh, [0.6, -0.8, 0.0]));
    let mut f = vec![[0.0; 3]; x.len()];
    m.add_forces(x, &mut f)?;
    b.add_forces(x, &mut f)?;
    g.add_forces(x, &mut f)?;
    Ok(f)
}

/// The same in `shares` node shares (`LocalForces`, as the fast engine's threads compute
/// them), the shares computed in reverse order.
fn shared_local(mesh: &Mesh, x: &[V3], shares: usize) -> Result<Vec<V3>, sheet_core::RhsError> {
    use sheet_core::kernels::NodeForces;
    let (m, b, g) =
        (Membrane::new(mesh, 37.0), Bending::new(mesh, 0.13), Gravity::new(mesh, [0.6, -0.8, 0.0]));
    let mut local = sheet_core::forces::LocalForces::new(&m, &b, &g, x.len(), shares);
    assert_eq!(local.shares(), shares.min(x.len()));
    local.load(x);
    (0..local.shares()).rev().for_each(|s| local.compute(s));
    let mut f = vec![[f64::NAN; 3]; x.len()];
    local.gather(&mut f)?;
    Ok(f)
}

/// The fast engine's threads compute the local forces in node shares; each node's sum must
/// be the serial one bit for bit, whatever the number of shares and on either mesh
/// diagonal pattern, and the error of a sheet with degenerate triangles the serial error
/// (the lowest triangle), whichever share meets it.
#[test]
fn local_forces_in_node_shares_are_the_serial_bits() {
    for (n, mesh) in [
        (9, Mesh::square(9).unwrap()),
        (13, Mesh::with_diagonals(13, sheet_core::scene::Diagonals::Uniform).unwrap()),
    ] {
        for seed in 0..3 {
            let x = deformed(&mesh, 40 + seed, 0.02);
            let want = serial_local(&mesh, &x).unwrap();
            for shares in [1, 2, 3, 5, 8] {
                let got = shared_local(&mesh, &x, shares).unwrap();
                assert!(
                    got.iter().flatten().zip(want.iter().flatten()).all(|(a, b)| a.to_bits() == b.to_bits()),
                    "n = {n}, seed {seed}, {shares} shares: the forces differ from the serial bits"
                );
            }
        }
        // two collapsed triangles, one near each end of the node range
        let mut x = deformed(&mesh, 7, 0.0);
        let last = x.len() - 2;
        x[last] = x[last - n];
        x[1] = x[n + 1];
        let want = serial_local(&mesh, &x).unwrap_err();
        assert!(matches!(want, sheet_core::RhsError::DegenerateTriangle { .. }), "{want}");
        for shares in [1, 2, 3, 8] {
            assert_eq!(shared_local(&mesh, &x, shares).unwrap_err(), want, "n = {n}, {shares} shares");
        }
    }
}

/// FNV-1a over the bits of `f`.
fn bits_hash(f: &[V3]) -> u64 {
    f.iter()
        .flatten()
        .flat_map(|v| v.to_bits().to_le_bytes())
        .fold(0xcbf2_9ce4_8422_2325, |h, b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3))
}

/// The forces' bits are pinned: a change that moves them must bump `MODEL_VERSION`
/// (scene.rs; job identities and checkpoints depend on it) and then re-pin these. The
/// vectorized and threaded paths of this round kept them (the same hashes at 1b6b7f4, the
/// commit before them).
#[test]
fn the_forces_bits_are_pinned() {
    let mesh = Mesh::square(13).unwrap();
    let local = serial_local(&mesh, &deformed(&mesh, 11, 0.02)).unwrap();
    let mesh9 = Mesh::square(9).unwrap();
    let x = folded(&mesh9, 0.05, 2);
    let mut rep = vec![[0.0; 3]; x.len()];
    SelfRepulsion::new(0.06, 4e-6, mesh9.ring3.clone()).add_forces(&x, &mut rep).unwrap();
    assert!(rep.iter().flatten().any(|v| *v != 0.0), "the folded sheet touches itself");
    let got = (bits_hash(&local), bits_hash(&rep));
    assert_eq!(
        got,
        (0xbec7_beac_c766_7caf, 0x3ede_cd5b_1c84_ee15),
        "the forces' bits moved: bump MODEL_VERSION and re-pin ({got:#x?})"
    );
}

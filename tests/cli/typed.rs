//! Typed series as a new user checks them (issue 26): `settle simulate` of a job's scene
//! against `settle query "SELECT ... FROM series"` of the worker's run of it, every column,
//! every sample, bit for bit, on both backends.

use super::{query, settle, stderr, store_arg, write};

const SCENE: &str = r#"
[sheet]
n = 5
e_g = 8.0
[wall]
alpha_deg = 30.0
d0 = 1.5
[start]
perturbation = 1e-4
seed = 3
[run]
t_end = 3.0
sample_dt = 0.05
integrator = "rkc"
tol = 1e-6
"#;

fn check(backend: &str) {
    let dir = tempfile::tempdir().unwrap();
    let Some(db) = store_arg(backend, dir.path(), "typed.db") else { return };
    // the scene alone, and the same scene as a one-job campaign
    let scene = write(dir.path(), "scene.toml", SCENE);
    let campaign = SCENE
        .replace("[sheet]", "[base.sheet]")
        .replace("[wall]", "[base.wall]")
        .replace("[start]", "[base.start]");
    let campaign = write(
        dir.path(),
        "one.toml",
        &format!("name = \"one\"\n{}", campaign.replace("[run]", "[base.run]")),
    );
    let o = settle(&["run", &campaign, "--db", &db, "--progress", "never"], None);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = dir.path().join("sim");
    let o = settle(&["simulate", &scene, "--out", out.to_str().unwrap(), "--progress", "never"], None);
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = std::fs::read_to_string(out.join("samples.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let sim: Vec<Vec<f64>> = lines.map(|l| l.split(',').map(|v| v.parse().unwrap()).collect()).collect();
    let got = query(&db, &format!("SELECT {} FROM series ORDER BY idx", header.join(", ")));
    let mut rows = got.lines();
    assert_eq!(rows.next().unwrap(), header.join(","), "the series view names the CSV's columns");
    let view: Vec<Vec<f64>> = rows.map(|l| l.split(',').map(|v| v.parse().unwrap()).collect()).collect();
    assert_eq!(view.len(), sim.len());
    assert!(sim.len() == 61 && header.len() >= 20, "{} samples of {} columns", sim.len(), header.len());
    let mut differ = Vec::new();
    for (i, (a, b)) in sim.iter().zip(&view).enumerate() {
        for (c, (x, y)) in a.iter().zip(b).enumerate() {
            if x.to_bits() != y.to_bits() {
                differ.push(format!("sample {i} {}: simulate {x:e}, series {y:e}", header[c]));
            }
        }
    }
    assert!(differ.is_empty(), "{} of {} values differ: {differ:?}", differ.len(), sim.len() * header.len());
}

#[test]
fn the_series_view_returns_the_simulations_bits_on_sqlite() {
    check("sqlite");
}

#[test]
fn the_series_view_returns_the_simulations_bits_on_postgres() {
    check("postgres");
}

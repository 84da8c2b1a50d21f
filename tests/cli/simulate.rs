//! `settle simulate`: the files it writes, and how it refuses bad scene files.

use super::{settle, stderr, write};

const WALL_SCENE: &str = r#"
[sheet]
n = 5
e_g = 8.0
ca = 0.01
[wall]
alpha_deg = 30.0
d0 = 1.5
[start]
phi_deg = 90.0
perturbation = 1e-4
seed = 3
[run]
t_end = 0.05
sample_dt = 0.01
integrator = "rk4"
"#;

#[test]
fn writes_samples_summary_and_final_mesh() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write(dir.path(), "wall.toml", WALL_SCENE);
    let out = dir.path().join("out");
    let o = settle(&["simulate", &scene, "--out", out.to_str().unwrap(), "--progress", "never"], None);
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = std::fs::read_to_string(out.join("samples.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    for col in ["t", "com_x", "com_y", "com_z", "v_sed", "b", "d", "min_wall_gap"] {
        assert!(header.contains(&col), "missing column {col}: {header:?}");
    }
    let rows: Vec<Vec<f64>> = lines.map(|l| l.split(',').map(|v| v.parse().unwrap()).collect()).collect();
    assert_eq!(rows.len(), 6, "samples at t = 0, 0.01, ..., 0.05");
    let t = header.iter().position(|c| *c == "t").unwrap();
    let d = header.iter().position(|c| *c == "d").unwrap();
    assert!((rows[5][t] - 0.05).abs() < 1e-12);
    assert!((rows[0][d] - 1.5).abs() < 1e-3);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["outcome"]["status"], "completed");
    assert_eq!(summary["kernel"], "blakelet");
    let effects: Vec<&str> =
        summary["effects"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
    assert_eq!(effects, ["membrane", "bending", "gravity", "self_repulsion", "wall_repulsion", "blakelet"]);
    assert_eq!(summary["scene"]["sheet"]["kb_ratio"], 1.03);
    // the names the job store uses: evals, and the final sample keyed like the CSV's columns
    assert!(summary["evals"].as_u64().unwrap() > 0 && summary["steps"].as_u64().unwrap() > 0);
    let mut keys: Vec<&str> = summary["final"].as_object().unwrap().keys().map(|k| k.as_str()).collect();
    let mut cols = header.clone();
    keys.sort_unstable();
    cols.sort_unstable();
    assert_eq!(keys, cols);
    let obj = std::fs::read_to_string(out.join("final_mesh.obj")).unwrap();
    assert_eq!(obj.lines().filter(|l| l.starts_with("v ")).count(), 25);
    assert_eq!(obj.lines().filter(|l| l.starts_with("f ")).count(), 32);
}

#[test]
fn free_space_scene_has_no_wall_columns() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write(dir.path(), "free.toml", "[sheet]\nn = 5\n[run]\nt_end = 0.01\nsample_dt = 0.01\n");
    let out = dir.path().join("o");
    let o = settle(&["simulate", &scene, "--out", out.to_str().unwrap()], None);
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = std::fs::read_to_string(out.join("samples.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    assert!(
        !header.split(',').any(|c| c == "d" || c == "min_wall_gap" || c == "e_wall_repulsion"),
        "{header}"
    );
}

fn refused(text: &str) -> String {
    let dir = tempfile::tempdir().unwrap();
    let scene = write(dir.path(), "bad.toml", text);
    let out = dir.path().join("o");
    let o = settle(&["simulate", &scene, "--out", out.to_str().unwrap()], None);
    assert_eq!(o.status.code(), Some(1), "accepted: {text}");
    assert!(!out.join("samples.csv").exists());
    let err = stderr(&o);
    assert!(err.contains("bad.toml"), "error does not name the file: {err}");
    err
}

#[test]
fn bad_scene_files_are_refused_with_file_key_and_value() {
    let err = refused("[sheet]\nn = 5\ne_gg = 8.0\n");
    assert!(
        err.contains("e_gg") && err.contains("unknown field") && err.contains("did you mean `e_g`"),
        "{err}"
    );
    assert!(err.contains("line 3"), "{err}");
    let err = refused("[sheet]\ne_g = -2.0\n");
    assert!(err.contains("sheet.e_g") && err.contains("-2"), "{err}");
    let err = refused("[sheet]\nca = nan\n");
    assert!(err.contains("sheet.ca") && err.contains("NaN"), "{err}");
    let err = refused("[sheet]\nn = 2\n");
    assert!(err.contains("sheet.n"), "{err}");
    let err = refused("[wall]\nalpha_deg = 95.0\n");
    assert!(err.contains("wall.alpha_deg") && err.contains("95"), "{err}");
    let err = refused("[wall]\nd0 = 0.9\n");
    assert!(err.contains("wall.d0") && err.contains("d_lim"), "{err}");
    let err = refused("[run]\nintegrator = \"leapfrog\"\n");
    assert!(err.contains("leapfrog"), "{err}");
    let err = refused("[oven]\ntemperature = 3\n");
    assert!(err.contains("oven"), "{err}");
    let err = refused("[sheet\nn = 5\n");
    assert!(err.contains("line 1"), "{err}");
    let err = refused("# nothing here\n");
    assert!(err.contains("is empty"), "{err}");
}

#[test]
fn ctrl_c_writes_the_samples_so_far_with_outcome_stopped() {
    let dir = tempfile::tempdir().unwrap();
    // long enough to be interrupted: n = 9, t = 2000 with RKC
    let scene = write(
        dir.path(),
        "long.toml",
        "[sheet]\nn = 9\n[wall]\nd0 = 1.5\n[run]\nt_end = 2000.0\nsample_dt = 1.0\nintegrator = \"rkc\"\n",
    );
    let out = dir.path().join("o");
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_settle"))
        .args(["simulate", &scene, "--out", out.to_str().unwrap(), "--progress", "never"])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // signal once its handler is installed (not after a guessed delay)
    super::wait_until_it_catches(child.id(), 2);
    assert!(std::process::Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap()
        .success());
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(130), "{}", stderr(&o));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["outcome"]["status"], "stopped");
    let t = summary["t_reached"].as_f64().unwrap();
    assert!(t > 0.0 && t < 2000.0, "{t}");
    let rows = std::fs::read_to_string(out.join("samples.csv")).unwrap().lines().count() - 1;
    assert_eq!(rows as f64, t + 1.0, "every sample up to the stop");
}

#[test]
fn an_unstable_run_is_recorded_with_its_reason() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write(
        dir.path(),
        "unstable.toml",
        "[sheet]\nn = 7\ne_g = 0.05\n[run]\nt_end = 0.5\nsample_dt = 0.05\ndt = 0.01\n",
    );
    let out = dir.path().join("o");
    let o = settle(&["simulate", &scene, "--out", out.to_str().unwrap()], None);
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    assert!(stderr(&o).contains("stability limit"), "{}", stderr(&o));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["outcome"]["status"], "failed");
    assert!(summary["outcome"]["step"].as_u64().unwrap() > 0);
    assert!(!summary["warnings"].as_array().unwrap().is_empty());
}

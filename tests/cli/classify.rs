//! Labels from real short runs, and the phase table regenerated from the database
//! (reclassifying never reruns a simulation).

use super::{settle, stderr, write};

const STIFF: &str = r#"
name = "stiff"
[base.sheet]
n = 9
e_g = 1.0
[base.wall]
d0 = 1.5
[axes]
alpha_deg = [0.0, 60.0]
[run]
t_end = 200.0
sample_dt = 1.0
integrator = "rkc"
"#;

fn out(args: &[&str]) -> String {
    let o = settle(args, None);
    assert!(o.status.success(), "{}", stderr(&o));
    String::from_utf8(o.stdout).unwrap()
}

#[test]
fn stiff_sheets_escape_a_vertical_wall_and_deposit_on_a_steep_one() {
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "stiff.toml", STIFF);
    let db = dir.path().join("s.db").to_string_lossy().into_owned();
    let figures = dir.path().join("fig").to_string_lossy().into_owned();
    let run = out(&["run", &file, "--db", &db, "--figures", &figures]);
    // `settle run` labels the campaign and prints its table and figures
    assert!(run.contains("| 1 | escaping | depositing |"), "{run}");
    assert!(run.contains("phase-diagram.svg") && dir.path().join("fig/stiff/d-of-t.svg").exists(), "{run}");
    let table = out(&["table", "phase-diagram", "--db", &db]);
    assert_eq!(
        table,
        "Phase diagram (labels by E_G and wall tilt alpha; d_s of sliding runs):\n\n\
         | E_G | alpha = 0 | alpha = 60 |\n\
         | --- | --- | --- |\n\
         | 1 | escaping | depositing |\n"
    );
    let csv = out(&["table", "phase-diagram", "--db", &db, "--format", "csv"]);
    assert_eq!(csv, "E_G,alpha = 0,alpha = 60\n1,escaping,depositing\n");
    // the escaping run reports its dipole-law fit
    let k = out(&[
        "query",
        "SELECT json_extract(metrics, '$.k') > 0 FROM labels WHERE label = 'escaping'",
        "--db",
        &db,
        "--format",
        "csv",
    ]);
    assert!(k.ends_with("\n1\n"), "{k}");
    // already labelled: nothing to do; forced: relabelled from the stored series, no run
    assert_eq!(out(&["classify", "--db", &db]), "0 jobs labelled (classifier version 2)\n");
    assert_eq!(out(&["classify", "--db", &db, "--force"]), "2 jobs labelled (classifier version 2)\n");
    assert_eq!(out(&["table", "phase-diagram", "--db", &db]), table);
    let attempts = out(&["query", "SELECT COUNT(*) FROM attempts", "--db", &db, "--format", "csv"]);
    assert_eq!(attempts, "COUNT(*)\n2\n");
}

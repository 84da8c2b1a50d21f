//! Labels from real short runs, and the phase table regenerated from the database
//! (reclassifying never reruns a simulation).

use super::{db_arg, settle, stderr, write};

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
    let db = db_arg(dir.path(), "s.db");
    let figures = dir.path().join("fig").to_string_lossy().into_owned();
    let run = out(&["run", &file, "--db", &db, "--figures", &figures]);
    // `settle run` labels the campaign and prints its table and figures
    // the deposit sits on the repulsion at a gap below two node spacings: under-resolved
    assert!(run.contains("| 1 | escaping | depositing ‡ |"), "{run}");
    assert!(run.contains("phase-diagram.svg") && dir.path().join("fig/stiff/d-of-t.svg").exists(), "{run}");
    let table = out(&["table", "phase-diagram", "--db", &db]);
    assert_eq!(
        table,
        "Phase diagram (labels by E_G and wall tilt alpha; d_s of sliding runs; \
         ‡: under-resolved, the smallest gap to the wall below 2 node spacings):\n\n\
         | E_G | alpha = 0 | alpha = 60 |\n\
         | --- | --- | --- |\n\
         | 1 | escaping | depositing ‡ |\n"
    );
    let csv = out(&["table", "phase-diagram", "--db", &db, "--format", "csv"]);
    assert_eq!(csv, "E_G,alpha = 0,alpha = 60\n1,escaping,depositing ‡\n");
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
    assert_eq!(out(&["classify", "--db", &db]), "0 jobs labelled (classifier version 5)\n");
    assert_eq!(out(&["classify", "--db", &db, "--force"]), "2 jobs labelled (classifier version 5)\n");
    assert_eq!(out(&["table", "phase-diagram", "--db", &db]), table);
    let attempts = out(&["query", "SELECT COUNT(*) FROM attempts", "--db", &db, "--format", "csv"]);
    assert_eq!(attempts, "COUNT(*)\n2\n");
}

/// A real slow escape: a flexible sheet started at d0 = 3 beside a vertical wall rises by
/// less than 5 % over the last quarter of the run (classifier 1 left it undetermined) and
/// is decided from the dipole-law fit.
#[test]
fn a_flexible_sheet_far_from_a_vertical_wall_is_a_slow_escape() {
    let dir = tempfile::tempdir().unwrap();
    let file = write(
        dir.path(),
        "slow.toml",
        "name = \"slow\"\n[base.sheet]\nn = 9\ne_g = 28.0\n[base.wall]\nd0 = 3.0\n[run]\nt_end = 400.0\nsample_dt = 1.0\nintegrator = \"rkc\"\ntol = 1e-5\n",
    );
    let db = db_arg(dir.path(), "s.db");
    let figures = dir.path().join("fig").to_string_lossy().into_owned();
    out(&["run", &file, "--db", &db, "--figures", &figures]);
    let row = out(&[
        "query",
        "SELECT label, json_extract(metrics, '$.reason'), json_extract(metrics, '$.d_change') / json_extract(metrics, '$.d_mean'), json_extract(metrics, '$.r2'), json_extract(metrics, '$.k') FROM labels",
        "--db",
        &db,
        "--format",
        "csv",
    ]);
    let fields: Vec<&str> = row.lines().nth(1).unwrap().split(',').collect();
    assert_eq!(fields[0], "escaping", "{row}");
    assert!(fields[1].starts_with("\"ESCAPE_SLOW"), "{row}");
    let rise: f64 = fields[fields.len() - 3].parse().unwrap();
    let r2: f64 = fields[fields.len() - 2].parse().unwrap();
    let k: f64 = fields[fields.len() - 1].parse().unwrap();
    assert!(rise > 0.01 && rise < 0.05, "not a slow one: {rise}");
    assert!(r2 > 0.999 && k > 0.0, "{row}");
}

/// A real trapped sheet: with every cell split along the same diagonal (a choice the paper
/// leaves open) a sheet beside a wall tilted by 30 degrees keeps a nearly constant distance
/// while its shape keeps oscillating; with alternating diagonals the same sheet slides.
#[test]
fn uniform_diagonals_trap_a_sheet_that_alternating_ones_let_slide() {
    let dir = tempfile::tempdir().unwrap();
    let file = write(
        dir.path(),
        "trap.toml",
        "name = \"trap\"\n[base.sheet]\nn = 13\ne_g = 8.0\n[base.wall]\nalpha_deg = 30.0\nd0 = 1.5\n[axes]\ndiagonals = [\"alternating\", \"uniform\"]\n[run]\nt_end = 400.0\nsample_dt = 1.0\nintegrator = \"rkc\"\ntol = 1e-5\n",
    );
    let db = db_arg(dir.path(), "s.db");
    let figures = dir.path().join("fig").to_string_lossy().into_owned();
    out(&["run", &file, "--db", &db, "--figures", &figures]);
    let rows = out(&[
        "query",
        "SELECT p.value AS diagonals, l.label, json_extract(l.metrics, '$.b_rel_std') > 0.01 FROM labels l JOIN params p ON p.job_id = l.job_id AND p.name = 'diagonals' ORDER BY p.value",
        "--db",
        &db,
        "--format",
        "csv",
    ]);
    assert_eq!(
        rows, "diagonals,label,json_extract(l.metrics, '$.b_rel_std') > 0.01\n0.0,sliding,0\n1.0,trapped,1\n",
        "{rows}"
    );
}

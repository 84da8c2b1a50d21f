//! `settle extend`: undetermined runs go on from their last checkpoints to a later t_end.

use super::value as count;
use super::{db_arg, settle, stderr, write};

const SHORT: &str = r#"
name = "short"
[base.sheet]
n = 5
e_g = 8.0
[base.wall]
d0 = 1.5
[axes]
alpha_deg = [0.0, 60.0]
[run]
t_end = 4.0
sample_dt = 1.0
integrator = "rkc"
tol = 1e-4
checkpoint_interval_s = 0.05
"#;

#[test]
fn undetermined_runs_are_extended_from_their_checkpoints_and_keep_their_identity() {
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "short.toml", SHORT);
    let db = db_arg(dir.path(), "e.db");
    let figs = dir.path().join("figures");
    let o = settle(&["run", &file, "--db", &db, "--figures", figs.to_str().unwrap()], None);
    assert!(o.status.success(), "{}", stderr(&o));
    let hashes = count(&db, "SELECT group_concat(hash) FROM jobs");
    assert_eq!(
        count(&db, "SELECT COUNT(*) FROM labels WHERE label = 'undetermined'"),
        "2",
        "t = 4 decides nothing"
    );
    let o =
        settle(&["extend", &file, "--t-end", "60", "--db", &db, "--figures", figs.to_str().unwrap()], None);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("extending 2 undetermined runs"), "{}", stderr(&o));
    // the runs ended within one checkpoint interval, with a checkpoint at their end: said
    // exactly (it said "each from its last checkpoint" and reran them from t = 0)
    assert!(stderr(&o).contains("each from its checkpoint at its end"), "{}", stderr(&o));
    assert_eq!(count(&db, "SELECT COUNT(*) FROM attempts WHERE resumed_from_t = 4"), "2");
    assert_eq!(count(&db, "SELECT COUNT(*) FROM results WHERE t_reached = 60"), "2");
    assert_eq!(count(&db, "SELECT COUNT(*) FROM jobs WHERE extended_from = 4"), "2");
    assert_eq!(count(&db, "SELECT COUNT(*) FROM samples"), "122", "61 samples per run, none twice");
    assert_eq!(count(&db, "SELECT group_concat(hash) FROM jobs"), hashes, "the identities changed");
    assert!(count(&db, "SELECT COUNT(*) FROM labels WHERE label = 'undetermined'") != "2");
    // the campaign file as it was computes nothing more
    let o = settle(&["run", &file, "--db", &db, "--figures", figs.to_str().unwrap()], None);
    assert!(o.status.success() && stderr(&o).contains("(0 new, 2 already"), "{}", stderr(&o));
    assert_eq!(count(&db, "SELECT COUNT(*) FROM results WHERE t_reached = 60"), "2");
    // a run without any checkpoint (as runs of earlier versions that ended within one
    // interval were) starts again from t = 0, and the message says which
    let o = std::process::Command::new("python3")
        .args(["-c", "import sqlite3, sys; c = sqlite3.connect(sys.argv[1]); c.execute('DELETE FROM checkpoints WHERE job_id = 1'); c.commit()", &db])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let o = settle(
        &["extend", &file, "--t-end", "62", "--all", "--db", &db, "--figures", figs.to_str().unwrap()],
        None,
    );
    let text = stderr(&o);
    assert!(o.status.success(), "{text}");
    assert!(
        text.contains("1 from a checkpoint at their end; 1 from t = 0, having no checkpoint (jobs 1)"),
        "{text}"
    );
    assert_eq!(count(&db, "SELECT COUNT(*) FROM results WHERE t_reached = 62"), "2");
    // an end time off the sample grid is refused, naming it
    let e = settle(&["extend", &file, "--t-end", "62.5", "--all", "--db", &db], None);
    assert!(!e.status.success() && stderr(&e).contains("--t-end 62.5"), "{}", stderr(&e));
}

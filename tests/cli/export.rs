//! Frames out: `settle export vtk` (a job's frames as a ParaView series, read back by an
//! independent reader: Python's meshio, and the frames straight from SQLite with Python's
//! sqlite3) and `settle render` (PNG pictures of them).

use super::{db_arg, settle, stderr, write};

const FRAMES: &str = r#"
name = "frames"
[base.sheet]
n = 5
e_g = 8.0
[base.wall]
d0 = 1.5
alpha_deg = 30.0
[run]
t_end = 20.0
sample_dt = 1.0
integrator = "rkc"
tol = 1e-4
snapshot_dt = 5.0
"#;

const CHECK: &str = r#"
import sys, json, sqlite3, xml.etree.ElementTree as ET
import numpy as np, meshio, pyarrow.parquet as pq
db, out, parquet = sys.argv[1], sys.argv[2], sys.argv[3]
con = sqlite3.connect(db)
fin = pq.read_table(parquet + "/finished.parquet").to_pylist()
view = con.execute("SELECT job_id, e_g, alpha_deg, d0, d_end, t_reached FROM finished WHERE campaign = 'frames'").fetchall()
assert [(r["job_id"], r["e_g"], r["alpha_deg"], r["d0"], r["d_end"], r["t_reached"]) for r in fin] == view, (fin, view)
series = pq.read_table(parquet + "/series.parquet")
assert series.num_rows == con.execute("SELECT COUNT(*) FROM samples").fetchone()[0] == 21
assert series.schema.field("d").type == "double" and series.schema.field("job_id").type == "int64"
assert series.column("t").to_pylist() == [float(k) for k in range(21)]
# every observable of the series equals the store's typed column (null where the scene has none)
cols = [d[0] for d in con.execute("SELECT * FROM samples LIMIT 0").description]
stored = con.execute("SELECT * FROM samples ORDER BY job_id, idx").fetchall()
shared = [c for c in series.schema.names if c in cols and c not in ("job_id", "idx")]
assert len(shared) >= 15 and "d" in shared and "min_wall_gap" in shared, shared
for c in shared:
    assert series.column(c).to_pylist() == [r[cols.index(c)] for r in stored], c
labels = pq.read_table(parquet + "/labels.parquet").to_pylist()
assert [l["label"] for l in labels] == [r[0] for r in con.execute("SELECT label FROM labels ORDER BY job_id")]
assert [json.loads(l["metrics"]) for l in labels] == [json.loads(r[0]) for r in con.execute("SELECT metrics FROM labels ORDER BY job_id")]
assert labels[0]["d_s"] == json.loads(labels[0]["metrics"]).get("d_s"), labels[0]
att = pq.read_table(parquet + "/attempts.parquet").to_pylist()
assert len(att) == 1 and att[0]["outcome"] == "done" and att[0]["evals"] > 0
rows = sqlite3.connect(db).execute("SELECT idx, t, nodes, data FROM frames WHERE job_id = 1 ORDER BY idx").fetchall()
assert [r[1] for r in rows] == [0.0, 5.0, 10.0, 15.0, 20.0], [r[1] for r in rows]
pvd = ET.parse(out + "/job-1.pvd").getroot()
sets = [d for d in pvd.iter("DataSet") if d.get("part") == "0"]
assert [float(d.get("timestep")) for d in sets] == [r[1] for r in rows]
assert len([d for d in pvd.iter("DataSet") if d.get("file") == "wall.vtu"]) == len(rows)
for (idx, t, nodes, data), d in zip(rows, sets):
    m = meshio.read(out + "/" + d.get("file"))
    stored = np.frombuffer(data, dtype="<f8").reshape(nodes, 3)
    assert m.points.shape == (25, 3) and np.array_equal(m.points, stored), idx
    tri = m.cells_dict["triangle"]
    assert tri.shape == (32, 3) and tri.min() == 0 and tri.max() == 24
    area = 0.5 * np.linalg.norm(np.cross(m.points[tri[:, 1]] - m.points[tri[:, 0]], m.points[tri[:, 2]] - m.points[tri[:, 0]]), axis=1)
    assert (area > 0).all()
    for name in ("velocity", "force", "displacement"):
        assert m.point_data[name].shape == (25, 3) and np.isfinite(m.point_data[name]).all(), name
    for name in ("membrane_energy_density", "bending_energy_density"):
        e = m.cell_data[name][0].reshape(-1)
        assert e.shape == (32,) and (e >= -1e-12).all(), name
    # the sheet settles: its velocity points down the tilted wall (gravity along +x)
    assert m.point_data["velocity"][:, 0].mean() > 0
    if idx == 0:
        assert np.abs(m.point_data["displacement"]).max() < 1e-3
        assert np.abs(m.cell_data["bending_energy_density"][0]).max() < 1e-6, "bent at t = 0"
wall = meshio.read(out + "/wall.vtu")
assert wall.points.shape == (4, 3) and (wall.points[:, 1] == 0).all()
print("ok", len(rows))
"#;

#[test]
fn a_vtk_series_reads_back_in_meshio_with_the_stored_frames_and_times() {
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "frames.toml", FRAMES);
    let db = db_arg(dir.path(), "f.db");
    let figs = dir.path().join("figures");
    let o = settle(&["run", &file, "--db", &db, "--figures", figs.to_str().unwrap()], None);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = dir.path().join("vtk");
    let o = settle(&["export", "vtk", "1", "--db", &db, "--out", out.to_str().unwrap()], None);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("(5 frames)"));
    // bad input: no such job, a file where the folder should be
    let e = settle(&["export", "vtk", "99", "--db", &db, "--out", out.to_str().unwrap()], None);
    assert!(!e.status.success() && stderr(&e).contains("99"), "{}", stderr(&e));
    let blocker = write(dir.path(), "blocker", "a file");
    let e = settle(&["export", "vtk", "1", "--db", &db, "--out", &blocker], None);
    assert!(!e.status.success() && stderr(&e).contains("not a folder"), "{}", stderr(&e));
    // replayed at the stored spacing: the same files byte for byte; at another spacing,
    // the frames asked for
    let replay = dir.path().join("replay");
    let o = settle(&["replay", "1", "--dt", "5", "--db", &db, "--out", replay.to_str().unwrap()], None);
    assert!(o.status.success(), "{}", stderr(&o));
    let names = |d: &std::path::Path| {
        let mut v: Vec<String> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    };
    assert_eq!(names(&replay), names(&out));
    for n in names(&out) {
        assert!(
            std::fs::read(out.join(&n)).unwrap() == std::fs::read(replay.join(&n)).unwrap(),
            "{n} differs when replayed"
        );
    }
    let o = settle(
        &["replay", "1", "--dt", "2", "--db", &db, "--out", dir.path().join("every2").to_str().unwrap()],
        None,
    );
    assert!(
        o.status.success() && String::from_utf8_lossy(&o.stdout).contains("(11 frames"),
        "{}",
        stderr(&o)
    );
    // pictures: every frame, one camera; the frame nearest a time; not blank
    let pics = dir.path().join("render");
    let o = settle(&["render", "1", "--all", "--db", &db, "--out", pics.to_str().unwrap()], None);
    assert!(o.status.success(), "{}", stderr(&o));
    let files: Vec<String> = String::from_utf8_lossy(&o.stdout).lines().map(String::from).collect();
    assert_eq!(files.len(), 5, "{files:?}");
    for f in &files {
        let img = resvg::tiny_skia::Pixmap::load_png(f).unwrap();
        assert_eq!((img.width(), img.height()), (800, 600));
        let colours: std::collections::BTreeSet<[u8; 4]> =
            img.pixels().iter().map(|p| [p.red(), p.green(), p.blue(), p.alpha()]).collect();
        assert!(colours.len() > 50, "{f}: {} colours, a blank picture", colours.len());
    }
    let o = settle(
        &["render", "1", "--t", "7", "--colour", "bending", "--db", &db, "--out", pics.to_str().unwrap()],
        None,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        String::from_utf8_lossy(&o.stdout).trim().ends_with("job-1-000005.png"),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    assert!(
        stderr(&o).contains("the frame at t = ") && stderr(&o).contains("the nearest to --t 7"),
        "{}",
        stderr(&o)
    );
    // a time that is no time, or outside the run, is refused, never quietly the nearest
    for (t, why) in
        [("NaN", "not a time"), ("inf", "not a time"), ("=-1", "outside the run"), ("1e6", "outside the run")]
    {
        let arg = if t.starts_with("=") { format!("--t{t}") } else { format!("--t={t}") };
        let o = settle(&["render", "1", &arg, "--db", &db, "--out", pics.to_str().unwrap()], None);
        assert!(!o.status.success() && stderr(&o).contains(why), "--t {t}: {}", stderr(&o));
    }
    let o = settle(
        &["atlas", "frames", "--db", &db, "--out", dir.path().join("atlas.png").to_str().unwrap()],
        None,
    );
    assert!(
        o.status.success() && String::from_utf8_lossy(&o.stdout).contains("(1 shapes)"),
        "{}",
        stderr(&o)
    );
    assert!(figs.join("frames/atlas.png").exists(), "settle run writes the atlas beside its figures");
    let pq = dir.path().join("parquet");
    let o = settle(&["export", "parquet", "frames", "--db", &db, "--out", pq.to_str().unwrap()], None);
    assert!(
        o.status.success() && String::from_utf8_lossy(&o.stdout).contains("series.parquet (21 rows)"),
        "{}",
        stderr(&o)
    );
    if !super::required(
        super::python_imports("numpy, meshio, pyarrow"),
        "python3 with numpy, meshio and pyarrow",
    ) {
        return;
    }
    let py = "python3";
    let script = write(dir.path(), "check.py", CHECK);
    let o = std::process::Command::new(py)
        .args([&script, &db, out.to_str().unwrap(), pq.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}{}", String::from_utf8_lossy(&o.stdout), stderr(&o));
}

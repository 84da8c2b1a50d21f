//! Frames in files beside the store (`settle frames`, issue 26): a store told to keep its
//! frames in files writes each one to a content-addressed NumPy file, which numpy reads
//! back as the bits the database of an ordinary run holds; the VTK export of a job is the
//! same file either way; shards exported from such a store carry their jobs' frames in
//! their own file and merge back into files; moved into the database again every frame's
//! data is what an ordinary run stored; a missing file is named; the backup says the
//! folder is not in it.

use super::shards::SIX;
use super::{query, settle, stderr, value, write};

/// Every frame of a store by job identity: index, time, node count, checksum.
fn frames(db: &str) -> String {
    query(db, "SELECT j.hash, f.idx, f.t, f.nodes, f.checksum FROM frames f JOIN jobs j ON j.id = f.job_id ORDER BY j.hash, f.idx")
}

/// Every frame's numbers as hex, by job identity (an ordinary store's, or one whose
/// frames came back into the database).
fn data(db: &str) -> String {
    query(db, "SELECT j.hash, f.idx, hex(f.data) FROM frames f JOIN jobs j ON j.id = f.job_id ORDER BY j.hash, f.idx")
}

/// numpy reads each file of the folder that a frame of `files_db` names, and compares it
/// with the same frame's numbers in `ref_db`, an ordinary store of the same campaign.
const NUMPY: &str = r#"
import sqlite3, sys, hashlib, numpy
ref, files, folder = sys.argv[1], sys.argv[2], sys.argv[3]
want = {(h, i): d for h, i, d in sqlite3.connect(ref).execute("SELECT j.hash, f.idx, f.data FROM frames f JOIN jobs j ON j.id = f.job_id")}
rows = sqlite3.connect(files).execute("SELECT j.hash, f.idx, f.nodes, f.checksum, f.in_file, length(f.data) FROM frames f JOIN jobs j ON j.id = f.job_id").fetchall()
assert len(rows) == len(want) > 0, (len(rows), len(want))
for h, i, nodes, sum, in_file, length in rows:
    assert in_file == 1 and length == 0, (h, i, in_file, length)
    a = numpy.load(f"{folder}/{sum[:2]}/{sum}.npy")
    assert a.dtype == numpy.dtype("<f8") and a.shape == (nodes, 3), (a.dtype, a.shape)
    assert a.tobytes() == want[(h, i)], (h, i)
    assert hashlib.sha256(a.tobytes()).hexdigest() == sum
print(len(rows), "frames")
"#;

#[test]
fn frames_kept_in_files_are_the_bits_of_an_ordinary_store_and_move_with_their_jobs() {
    if !super::required(super::python_imports("numpy"), "python3 with numpy") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "six.toml", SIX);
    let p = |name: &str| dir.path().join(name).to_string_lossy().into_owned();
    let (whole, files) = (p("whole.db"), p("files.db"));
    let o = settle(&["run", &file, "--db", &whole, "--figures", &p("fig")], None);
    assert!(o.status.success(), "{}", stderr(&o));
    // the same campaign in a store told first to keep its frames in files
    assert!(settle(&["run", &file, "--db", &files, "--submit-only"], None).status.success());
    let o = settle(&["frames", "--db", &files, "--to", "files"], None);
    let folder = std::fs::canonicalize(p("files.db.frames")).unwrap().to_string_lossy().into_owned();
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        o.status.success() && out.contains(&format!("0 frames moved into files in {folder}")),
        "{out}{}",
        stderr(&o)
    );
    assert!(out.contains(&format!("new frames go to {folder}")), "{out}");
    let o = settle(&["work", "--db", &files, "--progress", "never"], None);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(frames(&files), frames(&whole));
    assert_eq!(value(&files, "SELECT COUNT(*) FROM frames"), "18");
    let o =
        std::process::Command::new("python3").args(["-c", NUMPY, &whole, &files, &folder]).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(String::from_utf8_lossy(&o.stdout).trim(), "18 frames");
    // the pictures read from files: the same VTK series
    for (db, out) in [(&whole, p("vtk-whole")), (&files, p("vtk-files"))] {
        let o = settle(&["export", "vtk", "1", "--db", db, "--out", &out], None);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let series = |d: &str| {
        let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().path())
            .map(|f| (f.file_name().unwrap().to_string_lossy().into_owned(), std::fs::read(&f).unwrap()))
            .collect();
        v.sort();
        v
    };
    let (a, b) = (series(&p("vtk-whole")), series(&p("vtk-files")));
    assert_eq!(a.len(), 5, "three frames, the wall and the collection");
    assert!(a == b, "the VTK series of the two stores differ");
    // the backup says the folder is not in it
    let o = settle(&["backup", "--db", &files, &p("copy.db")], None);
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success() && out.contains("18 frames in files") && out.contains(&folder), "{out}");
    // shards of a second campaign: their frames in the shard's file, merged back into files
    let more = write(
        dir.path(),
        "more.toml",
        &SIX.replace("name = \"shards\"", "name = \"more\"").replace("[1.0, 8.0, 28.0]", "[2.0]"),
    );
    assert!(settle(&["run", &more, "--db", &files, "--submit-only"], None).status.success());
    let o = settle(&["export-shards", "more", "--db", &files, "--into", &p("shards"), "--shards", "2"], None);
    assert!(o.status.success(), "{}", stderr(&o));
    let shard = |k: usize| p(&format!("shards/more-shard-{k:02}.db"));
    for k in 0..2 {
        assert_eq!(
            value(&shard(k), "SELECT COUNT(*) FROM store_settings"),
            "0",
            "a shard names no frames folder"
        );
        let o = settle(&["work", "--db", &shard(k), "--progress", "never"], None);
        assert!(o.status.success(), "{}", stderr(&o));
        assert_eq!(
            value(&shard(k), "SELECT COUNT(*) FROM frames WHERE in_file = 0 AND length(data) > 0"),
            "3"
        );
        let o = settle(&["merge", &files, &shard(k)], None);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    assert_eq!(value(&files, "SELECT COUNT(*) FROM frames WHERE in_file = 1"), "24");
    // a missing file is named by the read
    let sum = value(&files, "SELECT checksum FROM frames WHERE job_id = 1 AND idx = 10");
    let lost = format!("{folder}/{}/{sum}.npy", &sum[..2]);
    let kept = std::fs::read(&lost).unwrap();
    std::fs::remove_file(&lost).unwrap();
    let o = settle(&["export", "vtk", "1", "--db", &files, "--out", &p("vtk-lost")], None);
    assert!(!o.status.success() && stderr(&o).contains(&lost), "{}", stderr(&o));
    std::fs::write(&lost, kept).unwrap();
    // back into the database: every frame as an ordinary run stored it
    let o = settle(&["frames", "--db", &files, "--to", "database"], None);
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        o.status.success()
            && out.contains("24 frames moved from")
            && out.contains("new frames go into the database"),
        "{out}"
    );
    let lines = |db: &str| data(db).lines().map(String::from).collect::<std::collections::BTreeSet<_>>();
    let (ordinary, back) = (lines(&whole), lines(&files));
    assert_eq!(ordinary.len(), 18 + 1, "18 frames and the header");
    assert!(ordinary.is_subset(&back), "every frame of the first campaign as the ordinary store has it");
    assert_eq!(back.len(), ordinary.len() + 6, "and the second campaign's 6");
    assert_eq!(value(&files, "SELECT COUNT(*) FROM store_settings"), "0");
    // the files no frame names now: the folder is no longer the store's, so it is named;
    // its files are young (under an hour), so kept
    let o = settle(&["frames", "--db", &files, "--gc"], None);
    assert!(
        !o.status.success() && stderr(&o).contains("give the folder to collect with --dir"),
        "{}",
        stderr(&o)
    );
    let on_disk = walk(std::path::Path::new(&folder));
    let o = settle(&["frames", "--db", &files, "--gc", "--dir", &folder], None);
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        o.status.success()
            && out.contains(&format!("0 files no frame names removed (0.0 MB), {on_disk} kept")),
        "{out}{}",
        stderr(&o)
    );
}

/// The files under a folder, counted.
fn walk(dir: &std::path::Path) -> usize {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .map(|p| if p.is_dir() { walk(&p) } else { 1 })
        .sum()
}

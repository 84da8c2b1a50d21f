//! No server at all: `settle export-shards` splits a campaign's queued jobs into
//! self-contained SQLite files, each worked on its own, and `settle merge` brings them
//! back: the same results, samples and frames as one uninterrupted database, bit for bit;
//! a second merge changes nothing; a tampered, foreign or truncated shard is refused with
//! the database untouched.

use super::{query, settle, stderr, write};

/// Six jobs of n = 5 to t = 10 with frames every 5 (also the frames test's campaign).
pub(super) const SIX: &str = r#"
name = "shards"
[base.sheet]
n = 5
[base.wall]
d0 = 1.5
[axes]
e_g = [1.0, 8.0, 28.0]
alpha_deg = [0.0, 60.0]
[run]
t_end = 10.0
sample_dt = 1.0
integrator = "rkc"
tol = 1e-4
snapshot_dt = 5.0
"#;

/// Everything a merge must carry, keyed by identity (ids differ between databases).
fn dump(db: &str) -> String {
    // every typed column of every sample
    let cols: String =
        runner::SampleRecord::NAMES.iter().filter(|n| **n != "t").map(|n| format!(", s.{n}")).collect();
    [
        "SELECT j.hash, j.state, r.status, r.t_reached, r.summary FROM jobs j LEFT JOIN results r ON r.job_id = j.id ORDER BY j.hash".to_string(),
        format!("SELECT j.hash, s.idx, s.t, s.data{cols} FROM samples s JOIN jobs j ON j.id = s.job_id ORDER BY j.hash, s.idx"),
        "SELECT j.hash, f.idx, f.checksum, hex(f.data) FROM frames f JOIN jobs j ON j.id = f.job_id ORDER BY j.hash, f.idx".to_string(),
        "SELECT j.hash, v.name, v.value FROM result_values v JOIN jobs j ON j.id = v.job_id ORDER BY j.hash, v.name".to_string(),
    ]
    .map(|q| query(db, &q))
    .join("\n")
}

fn python(script: &str, args: &[&str]) -> std::process::Output {
    std::process::Command::new("python3").arg("-c").arg(script).args(args).output().unwrap()
}

#[test]
fn shards_worked_apart_merge_into_the_results_of_one_database() {
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "six.toml", SIX);
    let p = |name: &str| dir.path().join(name).to_string_lossy().into_owned();
    // the reference: the campaign in one database
    let whole = p("whole.db");
    let o = settle(&["run", &file, "--db", &whole, "--figures", &p("fig")], None);
    assert!(o.status.success(), "{}", stderr(&o));
    // the same campaign submitted, split into three shards, each worked on its own
    let main = p("main.db");
    assert!(settle(&["run", &file, "--db", &main, "--submit-only"], None).status.success());
    let shards = p("shards");
    let o = settle(&["export-shards", "shards", "--db", &main, "--into", &shards, "--shards", "3"], None);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert_eq!(out.matches("(2 jobs)").count(), 3, "{out}");
    let shard = |k: usize| format!("{shards}/shards-shard-{k:02}.db");
    // disjoint, and together every job
    let mut hashes: Vec<String> = (0..3)
        .flat_map(|k| {
            query(&shard(k), "SELECT hash FROM jobs").lines().skip(1).map(String::from).collect::<Vec<_>>()
        })
        .collect();
    hashes.sort();
    let all: Vec<String> =
        query(&main, "SELECT hash FROM jobs ORDER BY hash").lines().skip(1).map(String::from).collect();
    assert_eq!(hashes, all);
    let too_many =
        settle(&["export-shards", "shards", "--db", &main, "--into", &p("more"), "--shards", "7"], None);
    assert!(
        !too_many.status.success() && stderr(&too_many).contains("only 6 queued jobs"),
        "{}",
        stderr(&too_many)
    );
    let again = settle(&["export-shards", "shards", "--db", &main, "--into", &shards, "--shards", "3"], None);
    assert!(!again.status.success() && stderr(&again).contains("exists already"), "{}", stderr(&again));
    for k in 0..3 {
        let o = settle(&["work", "--db", &shard(k)], None);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    // bad shards first: each refused, the database untouched
    let before = dump(&main);
    let tampered = p("tampered.db");
    std::fs::copy(shard(1), &tampered).unwrap();
    let o = python(
        "import sqlite3, sys; c = sqlite3.connect(sys.argv[1]); c.execute(\"UPDATE results SET summary = replace(summary, '\\\"t_reached\\\":10.0', '\\\"t_reached\\\":10.5')\"); c.commit()",
        &[&tampered],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    // a changed result, and a sample with one digit changed (d 0.137 -> 0.937 in the
    // issue): SQLite's integrity check passes both; their checksums do not (issue 22, item 4)
    let e = settle(&["merge", &main, &tampered], None);
    let text = stderr(&e);
    assert!(
        !e.status.success() && text.contains("do not match their checksums") && text.contains(" result"),
        "{text}"
    );
    assert!(text.contains("nothing was merged"), "{text}");
    let digit = p("digit.db");
    std::fs::copy(shard(1), &digit).unwrap();
    let o = python(SAMPLE_DIGIT, &[&digit]);
    assert!(o.status.success(), "{}", stderr(&o));
    let changed = String::from_utf8_lossy(&o.stdout).trim().to_string();
    let e = settle(&["merge", &main, &digit], None);
    let text = stderr(&e);
    assert!(
        !e.status.success()
            && text.contains("1 of its rows do not match their checksums")
            && text.contains(" sample 5")
            && text.contains("nothing was merged"),
        "d changed {changed}: {text}"
    );
    // the result's checksum made to match its new content, as another machine's honest
    // result would: the conflict check still refuses it (below, once the good copy is here)
    let o = python(RESULT_RESUM, &[&tampered]);
    assert!(o.status.success(), "{}", stderr(&o));
    // the tampered shard's jobs are finished here too (merged from the good copy below),
    // so its results conflict
    let foreign = p("foreign.db");
    std::fs::copy(shard(2), &foreign).unwrap();
    let o = python(
        "import sqlite3, sys; c = sqlite3.connect(sys.argv[1]); c.execute(\"UPDATE jobs SET hash = 'ff' || substr(hash, 3)\"); c.commit()",
        &[&foreign],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let e = settle(&["merge", &main, &foreign], None);
    assert!(!e.status.success() && stderr(&e).contains("are not in this database"), "{}", stderr(&e));
    let truncated = p("truncated.db");
    let bytes = std::fs::read(shard(0)).unwrap();
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let e = settle(&["merge", &main, &truncated], None);
    assert!(!e.status.success() && stderr(&e).contains("nothing was merged"), "{}", stderr(&e));
    assert_eq!(dump(&main), before, "a refused shard changed the database");
    // the database into itself, by its name or a link: refused at once (it waited 30 s
    // on its own lock, then said "database is locked")
    let link = p("link.db");
    std::os::unix::fs::symlink(&main, &link).unwrap();
    for same in [&main, &link] {
        let t = std::time::Instant::now();
        let e = settle(&["merge", &main, same], None);
        assert!(
            !e.status.success() && stderr(&e).contains("it is the database being merged into"),
            "{}",
            stderr(&e)
        );
        assert!(t.elapsed().as_secs_f64() < 10.0, "{:?}", t.elapsed());
    }
    // a missing shard is a missing file, not a campaign to run
    let e = settle(&["merge", &main, &p("nowhere.db")], None);
    let text = stderr(&e);
    assert!(!e.status.success() && text.contains("no such file") && !text.contains("settle run"), "{text}");
    assert!(!text.contains("query refused or failed"), "{text}");
    assert_eq!(dump(&main), before, "a refused shard changed the database");
    // the three good shards
    let o = settle(&["merge", &main, &shard(0), &shard(1), &shard(2)], None);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert_eq!(out.matches("2 jobs merged, 0 already here, 0 not finished").count(), 3, "{out}");
    // the same bits as the database that ran everything itself, one attempt per job
    assert_eq!(dump(&main), dump(&whole));
    // export-shards and backup in their own words: nothing queued to shard, a folder that
    // cannot be made, a backup over an existing file
    let e = settle(&["export-shards", "shards", "--db", &main, "--into", &p("again"), "--shards", "2"], None);
    let text = stderr(&e);
    assert!(!e.status.success() && text.contains("has no queued jobs to put in shards"), "{text}");
    let e = settle(&["export-shards", "nope", "--db", &main, "--into", &p("again"), "--shards", "2"], None);
    assert!(!e.status.success() && stderr(&e).contains("no campaign `nope`"), "{}", stderr(&e));
    let e = settle(&["backup", "--db", &main, &shard(0)], None);
    let text = stderr(&e);
    assert!(!e.status.success() && text.contains("the backup file exists already"), "{text}");
    assert!(!text.contains("query refused or failed") && !text.contains("settle run"), "{text}");
    assert_eq!(query(&main, "SELECT COUNT(*) FROM attempts"), "COUNT(*)\n6\n");
    assert!(settle(&["classify", "--db", &main], None).status.success());
    assert_eq!(query(&main, "SELECT COUNT(*) FROM labels"), query(&whole, "SELECT COUNT(*) FROM labels"));
    // twice: nothing changes
    let merged = dump(&main);
    let o = settle(&["merge", &main, &shard(1)], None);
    assert!(
        o.status.success() && String::from_utf8_lossy(&o.stdout).contains("0 jobs merged, 2 already here")
    );
    assert_eq!(dump(&main), merged);
    assert_eq!(query(&main, "SELECT COUNT(*) FROM attempts"), "COUNT(*)\n6\n");
    // a conflicting result: refused, naming the job
    let e = settle(&["merge", &main, &tampered], None);
    assert!(!e.status.success() && stderr(&e).contains("with different results"), "{}", stderr(&e));
    assert_eq!(dump(&main), merged);
    // and the merged database answers like any other
    let o = settle(&["table", "phase-diagram", "--db", &main, "--campaign", "shards"], None);
    let w = settle(&["table", "phase-diagram", "--db", &whole, "--campaign", "shards"], None);
    assert!(o.status.success() && o.stdout == w.stdout, "{}", stderr(&o));
}

/// Changes the first decimal digit of `d` in sample 5 of the first finished job (0.137 ->
/// 0.937, or any digit to the next), printing the old and new value.
const SAMPLE_DIGIT: &str = r#"
import sqlite3, sys
c = sqlite3.connect(sys.argv[1])
job, d = c.execute("SELECT job_id, d FROM samples WHERE idx = 5 AND d IS NOT NULL ORDER BY job_id LIMIT 1").fetchone()
s = repr(d)
k = s.index('.') + 1
new = float(s[:k] + str((int(s[k]) + 8) % 10) + s[k + 1:])
c.execute("UPDATE samples SET d = ? WHERE job_id = ? AND idx = 5", (new, job))
c.commit()
print(d, new)
"#;

/// Recomputes every result's checksum from its content, as settle computes it
/// (crates/queue/src/integrity.rs: SHA-256 of a tag and the length-prefixed fields): an
/// independent reading of the documented encoding.
const RESULT_RESUM: &str = r#"
import sqlite3, sys, struct, hashlib
c = sqlite3.connect(sys.argv[1])
def text(s):
    if s is None:
        return b"\x00"
    b = s.encode()
    return b"\x01" + struct.pack("<Q", len(b)) + b
for job, status, kind, reason, t, summary in c.execute("SELECT job_id, status, kind, reason, t_reached, summary FROM results").fetchall():
    t = 0.0 if t == 0 else float(t)
    h = hashlib.sha256(b"settle result\x00" + text(status) + text(kind) + text(reason) + struct.pack("<d", t) + text(summary))
    c.execute("UPDATE results SET checksum = ? WHERE job_id = ?", (h.hexdigest(), job))
c.commit()
"#;

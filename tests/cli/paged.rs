//! The readers of a large campaign, at a size a test can run: the paged report (an index, a
//! page per cell of its phase table, the sections ten a page) and the Parquet export a
//! chunk of jobs at a time, on both backends, checked against the store and (the export)
//! by an independent reader, pyarrow.

use super::{settle, stderr, store_arg, write};

/// Twelve jobs: 3 E_G x 2 tilts x 2 d0, two jobs a cell of the index (E_G x tilt).
const TWELVE: &str = r#"
name = "paged"
[base.sheet]
n = 5
[base.wall]
d0 = 1.5
[axes]
e_g = [1.0, 8.0, 40.0]
alpha_deg = [0.0, 60.0]
d0 = [1.5, 3.0]
[run]
t_end = 12.0
sample_dt = 1.0
integrator = "rkc"
tol = 1e-4
snapshot_dt = 6.0
"#;

/// The same file as pyarrow reads it, for any chunk size; the row groups a chunk each.
const SAME: &str = r#"
import sys, json, pyarrow.parquet as pq
a, b, chunk, n, samples = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
for f in ("finished", "series", "labels", "attempts"):
    ta, tb = pq.read_table(f"{a}/{f}.parquet"), pq.read_table(f"{b}/{f}.parquet")
    assert ta.schema == tb.schema, f
    assert ta.to_pylist() == tb.to_pylist(), f
    assert ta.num_rows == (samples if f == "series" else n), (f, ta.num_rows)
    groups = pq.ParquetFile(f"{b}/{f}.parquet").metadata.num_row_groups
    if f != "series":
        assert groups == -(-n // chunk), (f, groups)
    ids = ta.column("job_id").to_pylist()
    assert ids == sorted(ids), f
labels = pq.read_table(f"{a}/labels.parquet").to_pylist()
assert all(isinstance(json.loads(l["metrics"]), dict) for l in labels)
print("ok")
"#;

#[test]
fn a_large_campaign_s_report_is_paged_and_its_export_streams_on_both_backends() {
    for backend in ["sqlite", "postgres"] {
        let dir = tempfile::tempdir().unwrap();
        let Some(db) = store_arg(backend, dir.path(), "p.db") else { continue };
        let file = write(dir.path(), "paged.toml", TWELVE);
        let figures = dir.path().join("figures");
        let o = settle(&["run", &file, "--db", &db, "--figures", figures.to_str().unwrap()], None);
        assert!(o.status.success(), "{backend}: {}", stderr(&o));
        paged_report(dir.path(), &db, backend);
        chunked_export(dir.path(), &db, backend);
    }
}

/// `settle report --paged`: each job on exactly one cell page, every link of the index and
/// of the pages to a page (and an anchor) that exists, nothing outside the folder.
fn paged_report(dir: &std::path::Path, db: &str, backend: &str) {
    let out = dir.join("report");
    let o = settle(
        &["report", "paged", "--db", db, "--paged", "--sections", "3", "--out", out.to_str().unwrap()],
        None,
    );
    assert!(o.status.success(), "{backend}: {}", stderr(&o));
    let said = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        said.contains("(12 jobs, 12 finished, 12 labelled; 6 cell pages, 1 section pages)"),
        "{backend}: {said}"
    );
    let index = std::fs::read_to_string(out.join("index.html")).unwrap();
    let read = |rel: &str| std::fs::read_to_string(out.join(rel)).unwrap_or_else(|e| panic!("{rel}: {e}"));
    let links = |text: &str, prefix: &str| -> Vec<String> {
        text.split("href=\"")
            .skip(1)
            .filter_map(|s| s.split('"').next())
            .filter(|h| h.starts_with(prefix))
            .map(str::to_string)
            .collect()
    };
    let cells = links(&index, "cells/");
    assert_eq!(cells.len(), 6, "{backend}: a link per cell of 3 E_G x 2 tilts: {cells:?}");
    let mut seen = Vec::new();
    for c in &cells {
        let page = read(c);
        assert!(page.contains("href=\"../index.html#phase-table\""), "{c}");
        for row in page.split("<tr id=\"run-").skip(1) {
            seen.push(row.split('"').next().unwrap().parse::<i64>().unwrap());
        }
        for s in links(&page, "../sections/") {
            let (file, anchor) = s.trim_start_matches("../").split_once('#').unwrap();
            assert!(read(file).contains(&format!("id=\"{anchor}\"")), "{c}: {s}");
        }
    }
    seen.sort_unstable();
    assert_eq!(seen, (1..=12).collect::<Vec<_>>(), "{backend}: each job on one cell page");
    // each cell counts its two jobs' labels ("escaping 2", "sliding 1, depositing 1")
    for text in index.split("class=\"label\" href=\"cells/").skip(1) {
        let text = text.split('>').nth(1).unwrap().split('<').next().unwrap();
        let counts = text.split(" (‡").next().unwrap();
        let n: usize =
            counts.split(", ").map(|c| c.split(' ').find_map(|w| w.parse::<usize>().ok()).unwrap()).sum();
        assert_eq!(n, 2, "{backend}: {text}");
    }
    let sections = read("sections/0.html");
    assert_eq!(sections.matches("<section class=\"job\"").count(), 3, "{backend}");
    assert_eq!(
        sections.matches("href=\"../index.html#phase-table\">back to the table").count(),
        3,
        "{backend}"
    );
    assert!(index.contains("id=\"phase-table\""), "{backend}: the sections link back to it");
    for bad in ["src=\"http", "href=\"http", "<script", "@import"] {
        assert!(!index.contains(bad) && !sections.contains(bad), "{backend}: outside the folder: {bad}");
    }
    // a file where the folder should be: refused, and the file left as it was
    let f = write(dir, "taken.html", "mine");
    let e = settle(&["report", "paged", "--db", db, "--paged", "--out", &f], None);
    assert!(!e.status.success() && stderr(&e).contains("is a file"), "{}", stderr(&e));
    assert_eq!(std::fs::read_to_string(&f).unwrap(), "mine");
}

/// `settle export parquet --chunk 1` writes the same tables as one chunk, a row group a job.
fn chunked_export(dir: &std::path::Path, db: &str, backend: &str) {
    let (whole, per_job) = (dir.join("pq-whole"), dir.join("pq-per-job"));
    for (out, chunk) in [(&whole, "1000"), (&per_job, "1")] {
        let o = settle(
            &["export", "parquet", "paged", "--db", db, "--out", out.to_str().unwrap(), "--chunk", chunk],
            None,
        );
        assert!(o.status.success(), "{backend}: {}", stderr(&o));
        assert!(String::from_utf8_lossy(&o.stdout).contains("finished.parquet (12 rows)"), "{backend}");
    }
    let e = settle(&["export", "parquet", "paged", "--db", db, "--chunk", "0"], None);
    assert!(!e.status.success() && stderr(&e).contains("--chunk"), "{}", stderr(&e));
    if !super::required(super::python_imports("pyarrow"), "python3 with pyarrow") {
        return;
    }
    let q = settle(&["query", "--db", db, "--format", "csv", "SELECT COUNT(*) FROM samples"], None);
    let samples = String::from_utf8_lossy(&q.stdout).lines().last().unwrap().trim().to_string();
    assert_eq!(samples.parse::<u64>().unwrap(), 12 * 13, "{backend}: every job's 13 samples");
    let script = write(dir, "same.py", SAME);
    let o = std::process::Command::new("python3")
        .args([&script, whole.to_str().unwrap(), per_job.to_str().unwrap(), "1", "12", &samples])
        .output()
        .unwrap();
    assert!(o.status.success(), "{backend}: {}{}", String::from_utf8_lossy(&o.stdout), stderr(&o));
}

//! `settle export parquet CAMPAIGN --out DIR`: the campaign's `finished`, `series`,
//! `labels` and `attempts` as Parquet files, the swept parameters as typed columns (one
//! DOUBLE column per parameter, a string axis by its position in the axis's list, as the
//! store keeps it). Written with the `parquet` crate's column writer (no Arrow), each file
//! through a temporary name and a rename, a chunk of jobs at a time (memory does not grow with
//! the campaign).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::{Context, Result};
use parquet::data_type::{ByteArray, ByteArrayType, DoubleType, Int64Type};
use parquet::file::properties::WriterProperties;
use parquet::file::writer::SerializedFileWriter;
use parquet::schema::parser::parse_message_type;
use queue::Store;
use runner::SampleRecord;
use study::{Finished, Labelled};

use crate::db::{open_read_only, runtime};

/// One typed column; `None` is a null.
enum Values {
    F64(Vec<Option<f64>>),
    I64(Vec<Option<i64>>),
    Str(Vec<Option<String>>),
}

struct Table {
    columns: Vec<(String, Values)>,
}

impl Table {
    fn new() -> Table {
        Table { columns: Vec::new() }
    }
    fn f64(&mut self, name: &str, v: Vec<Option<f64>>) {
        self.columns.push((name.into(), Values::F64(v)));
    }
    fn i64(&mut self, name: &str, v: Vec<Option<i64>>) {
        self.columns.push((name.into(), Values::I64(v)));
    }
    fn str(&mut self, name: &str, v: Vec<Option<String>>) {
        self.columns.push((name.into(), Values::Str(v)));
    }

    /// Its rows (the first column's length).
    fn rows(&self) -> usize {
        match self.columns.first().map(|c| &c.1) {
            Some(Values::F64(v)) => v.len(),
            Some(Values::I64(v)) => v.len(),
            Some(Values::Str(v)) => v.len(),
            None => 0,
        }
    }
}

/// A Parquet file written a row group at a time (through a temporary name), so that a
/// table larger than memory streams through it; every group has the first's columns.
struct RowGroups {
    w: SerializedFileWriter<std::fs::File>,
    tmp: PathBuf,
    path: PathBuf,
}

impl RowGroups {
    /// A file of the columns (names and types) of `like`.
    fn create(like: &Table, name: &str, path: &Path) -> Result<RowGroups> {
        let fields: Vec<String> = like
            .columns
            .iter()
            .map(|(n, v)| match v {
                Values::F64(_) => format!("OPTIONAL DOUBLE {n};"),
                Values::I64(_) => format!("OPTIONAL INT64 {n};"),
                Values::Str(_) => format!("OPTIONAL BYTE_ARRAY {n} (UTF8);"),
            })
            .collect();
        let schema = Arc::new(parse_message_type(&format!("message {name} {{ {} }}", fields.join(" ")))?);
        let tmp = crate::db::temp_beside(path);
        let file = std::fs::File::create(&tmp).with_context(|| format!("cannot create {}", tmp.display()))?;
        let w = SerializedFileWriter::new(file, schema, Arc::new(WriterProperties::builder().build()))?;
        Ok(RowGroups { w, tmp, path: path.to_path_buf() })
    }

    /// Writes `t` as the next row group.
    fn put(&mut self, t: &Table) -> Result<()> {
        let mut rg = self.w.next_row_group()?;
        let mut k = 0;
        while let Some(mut col) = rg.next_column()? {
            let (_, values) = &t.columns[k];
            fn split<T: Clone>(v: &[Option<T>]) -> (Vec<T>, Vec<i16>) {
                (v.iter().flatten().cloned().collect(), v.iter().map(|x| i16::from(x.is_some())).collect())
            }
            match values {
                Values::F64(v) => {
                    let (vals, defs) = split(v);
                    col.typed::<DoubleType>().write_batch(&vals, Some(&defs), None)?;
                }
                Values::I64(v) => {
                    let (vals, defs) = split(v);
                    col.typed::<Int64Type>().write_batch(&vals, Some(&defs), None)?;
                }
                Values::Str(v) => {
                    let (vals, defs) = split(v);
                    let vals: Vec<ByteArray> =
                        vals.into_iter().map(|s| ByteArray::from(s.into_bytes())).collect();
                    col.typed::<ByteArrayType>().write_batch(&vals, Some(&defs), None)?;
                }
            }
            col.close()?;
            k += 1;
        }
        rg.close()?;
        Ok(())
    }

    /// Closes the file and gives it its name.
    fn finish(self) -> Result<()> {
        self.w.close()?;
        std::fs::rename(&self.tmp, &self.path)
            .with_context(|| format!("cannot rename {} to {}", self.tmp.display(), self.path.display()))
    }
}

/// The swept parameters `names` of `rows` as one DOUBLE column each (null where a row has
/// none): the same columns in every row group.
fn params(t: &mut Table, names: &[String], rows: &[&queue::Params]) {
    for n in names {
        t.f64(n, rows.iter().map(|p| p.get(n).copied()).collect());
    }
}

/// Jobs read from the store at a time: the export holds one chunk's results, labels and
/// attempts (and up to [`SERIES_GROUP`] samples), never the campaign's.
pub const CHUNK: u64 = 1000;

/// Samples per row group of series.parquet: the export holds one group at a time.
const SERIES_GROUP: usize = 100_000;

/// Writes the four files of `campaign` into `out`; returns their paths and row counts. One
/// pass over the campaign's jobs in id order, a chunk at a time, each file a row group a
/// chunk (series.parquet a group per [`SERIES_GROUP`] samples).
pub async fn export(
    store: &Store,
    campaign: &str,
    out: &Path,
    chunk: usize,
) -> Result<Vec<(PathBuf, usize)>> {
    crate::db::out_dir(out)?;
    let Some(c) = store.campaign_record(campaign).await? else {
        return Files::create(&[], out)?.finish();
    };
    let mut files = Files::create(&store.param_names(c.id).await?, out)?;
    // the jobs a chunk at a time, each chunk read after the last (no list of every job)
    let (size, mut after) = (chunk.max(1) as i64, i64::MIN);
    loop {
        let ids: Vec<i64> =
            store.cells_after(c.id, &[], after, size).await?.into_iter().map(|c| c.job).collect();
        let Some(&last) = ids.last() else { break };
        files.add(store, &ids).await?;
        after = last;
    }
    files.finish()
}

/// The four files being written, and their row counts.
struct Files {
    names: Vec<String>,
    finished: (RowGroups, usize),
    series: (RowGroups, usize),
    labels: (RowGroups, usize),
    attempts: (RowGroups, usize),
    samples: Vec<(i64, i64, SampleRecord)>,
    paths: [PathBuf; 4],
}

impl Files {
    fn create(names: &[String], out: &Path) -> Result<Files> {
        let paths = ["finished", "series", "labels", "attempts"].map(|f| out.join(format!("{f}.parquet")));
        Ok(Files {
            names: names.to_vec(),
            finished: (RowGroups::create(&finished(names, &[]), "finished", &paths[0])?, 0),
            series: (RowGroups::create(&series(&[]), "series", &paths[1])?, 0),
            labels: (RowGroups::create(&labels(names, &[]), "labels", &paths[2])?, 0),
            attempts: (RowGroups::create(&attempts(&[]), "attempts", &paths[3])?, 0),
            samples: Vec::new(),
            paths,
        })
    }

    /// The jobs `chunk`: their results, samples, labels and attempts.
    async fn add(&mut self, store: &Store, chunk: &[i64]) -> Result<()> {
        let mut results = Vec::new();
        for row in store.results_of_jobs(chunk).await? {
            let stored = runner::StoredResult::from_json(&row.result.summary, row.job)?;
            results.push(Finished { row, stored });
        }
        put(&mut self.finished, &finished(&self.names, &results))?;
        for r in &results {
            let job = r.row.job;
            for (idx, s) in runner::label::samples_of(store, job).await?.into_iter().enumerate() {
                self.samples.push((job, idx as i64, s));
            }
            if self.samples.len() >= SERIES_GROUP {
                put(&mut self.series, &series(&self.samples))?;
                self.samples.clear();
            }
        }
        let decoded = study::labels::decode_all(
            store.labels_of_jobs(chunk, classify::CLASSIFIER_VERSION as i64).await?,
        )?;
        let mut l: Vec<&Labelled> = decoded.iter().collect();
        l.sort_by_key(|l| l.job);
        put(&mut self.labels, &labels(&self.names, &l))?;
        let mut att = Vec::new();
        for &job in chunk {
            for a in store.attempts(job).await? {
                att.push((job, a));
            }
        }
        put(&mut self.attempts, &attempts(&att))
    }

    /// The last samples, and every file closed and renamed (a file of no rows has one empty
    /// row group).
    fn finish(mut self) -> Result<Vec<(PathBuf, usize)>> {
        if !self.samples.is_empty() {
            put(&mut self.series, &series(&self.samples))?;
        }
        let mut out = Vec::new();
        let empty = [finished(&self.names, &[]), series(&[]), labels(&self.names, &[]), attempts(&[])];
        for ((mut w, n), (path, none)) in [self.finished, self.series, self.labels, self.attempts]
            .into_iter()
            .zip(self.paths.into_iter().zip(empty))
        {
            if n == 0 {
                w.put(&none)?;
            }
            w.finish()?;
            out.push((path, n));
        }
        Ok(out)
    }
}

/// Writes a table of rows as the file's next row group (none for no rows).
fn put(file: &mut (RowGroups, usize), t: &Table) -> Result<()> {
    let rows = t.rows();
    if rows > 0 {
        file.0.put(t)?;
        file.1 += rows;
    }
    Ok(())
}

/// finished.parquet's rows: one per result.
fn finished(names: &[String], results: &[Finished]) -> Table {
    let mut finished = Table::new();
    let rows: Vec<&queue::ResultRow> = results.iter().map(|r| &r.row).collect();
    finished.i64("job_id", rows.iter().map(|r| Some(r.job)).collect());
    params(&mut finished, names, &rows.iter().map(|r| &r.params).collect::<Vec<_>>());
    finished.str("status", rows.iter().map(|r| Some(r.result.status.as_str().to_string())).collect());
    finished.str("kind", rows.iter().map(|r| r.result.kind.clone()).collect());
    finished.str("reason", rows.iter().map(|r| r.result.reason.clone()).collect());
    finished.f64("t_reached", rows.iter().map(|r| Some(r.result.t_reached)).collect());
    // the final sample's fields, read from the record (a renamed field is a compile error,
    // never an all-null column)
    let last = |field: fn(&SampleRecord) -> Option<f64>| -> Vec<Option<f64>> {
        results.iter().map(|d| d.stored.result.final_sample.as_ref().and_then(field)).collect()
    };
    finished.f64("d_end", last(|s| s.d));
    finished.f64("v_sed_end", last(|s| Some(s.v_sed)));
    finished.f64("b_end", last(|s| Some(s.b)));
    finished.f64("drift_end", last(|s| Some(s.drift)));
    finished
}

/// series.parquet's rows, (job, sample index, the sample): every observable a column (null
/// where a run has none, such as d in free space).
fn series(rows: &[(i64, i64, SampleRecord)]) -> Table {
    let mut t = Table::new();
    t.i64("job_id", rows.iter().map(|r| Some(r.0)).collect());
    t.i64("idx", rows.iter().map(|r| Some(r.1)).collect());
    // a column a name, filled a sample at a time: `columns` is in the order of `NAMES`,
    // absent columns left out (each sample's list let go at once: 10^5 of them held
    // together were 77 MB)
    let mut cols: Vec<Vec<Option<f64>>> =
        SampleRecord::NAMES.iter().map(|_| Vec::with_capacity(rows.len())).collect();
    for r in rows {
        let mut present = r.2.columns().into_iter().peekable();
        for (n, col) in SampleRecord::NAMES.iter().zip(cols.iter_mut()) {
            col.push(present.next_if(|x| x.0 == *n).map(|x| x.1));
        }
    }
    for (n, col) in SampleRecord::NAMES.iter().zip(cols) {
        t.f64(n, col);
    }
    t
}

/// labels.parquet's rows: the metrics tables read most, and all of them as JSON.
fn labels(names: &[String], labels: &[&Labelled]) -> Table {
    let mut lt = Table::new();
    lt.i64("job_id", labels.iter().map(|l| Some(l.job)).collect());
    params(&mut lt, names, &labels.iter().map(|l| &l.params).collect::<Vec<_>>());
    lt.str("label", labels.iter().map(|l| Some(l.phase.as_str().to_string())).collect());
    lt.i64(
        "classifier_version",
        labels.iter().map(|_| Some(i64::from(classify::CLASSIFIER_VERSION))).collect(),
    );
    let metric = |name: &str| -> Vec<Option<f64>> { labels.iter().map(|l| l.metrics.get(name)).collect() };
    for m in
        [classify::metric::D_S, classify::metric::K, classify::metric::V_TERMINAL, classify::metric::B_FINAL]
    {
        lt.f64(m, metric(m));
    }
    lt.str("metrics", labels.iter().map(|l| Some(l.metrics.to_string())).collect());
    lt
}

/// attempts.parquet's rows: (job, attempt).
fn attempts(attempts: &[(i64, queue::AttemptRow)]) -> Table {
    let mut at = Table::new();
    at.i64("job_id", attempts.iter().map(|a| Some(a.0)).collect());
    at.i64("attempt_id", attempts.iter().map(|a| Some(a.1.id)).collect());
    at.str("worker", attempts.iter().map(|a| Some(a.1.worker.clone())).collect());
    at.str("host", attempts.iter().map(|a| Some(a.1.host.clone())).collect());
    at.i64("pid", attempts.iter().map(|a| Some(a.1.pid)).collect());
    at.f64("started_at", attempts.iter().map(|a| Some(a.1.started_at)).collect());
    at.f64("ended_at", attempts.iter().map(|a| a.1.ended_at).collect());
    at.str("outcome", attempts.iter().map(|a| Some(a.1.outcome.as_str().to_string())).collect());
    at.str("error", attempts.iter().map(|a| a.1.error.clone()).collect());
    at.f64("resumed_from_t", attempts.iter().map(|a| a.1.resumed_from_t).collect());
    at.f64("wall_s", attempts.iter().map(|a| a.1.wall_s).collect());
    at.f64("cpu_s", attempts.iter().map(|a| a.1.cpu_s).collect());
    at.i64("steps", attempts.iter().map(|a| a.1.steps).collect());
    at.i64("rejected", attempts.iter().map(|a| a.1.rejected).collect());
    at.i64("evals", attempts.iter().map(|a| a.1.evals).collect());
    at
}

pub fn run(campaign: &str, db: &Path, out: &Path, chunk: usize) -> Result<ExitCode> {
    runtime()?.block_on(async {
        let store = open_read_only(db).await?;
        crate::db::known_campaign(&store, Some(campaign)).await?;
        for (p, n) in export(&store, campaign, out, chunk).await? {
            println!("{} ({n} rows)", p.display());
        }
        store.close().await;
        Ok(ExitCode::SUCCESS)
    })
}

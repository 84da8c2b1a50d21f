//! `settle export parquet CAMPAIGN --out DIR`: the campaign's `finished`, `series`,
//! `labels` and `attempts` as Parquet files, the swept parameters as typed columns (one
//! DOUBLE column per parameter, a string axis by its position in the axis's list, as the
//! store keeps it). Written with the `parquet` crate's column writer (no Arrow), each file
//! through a temporary name and a rename.

use std::collections::BTreeSet;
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
use study::{CampaignView, Finished, Labelled};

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

    /// Writes the table as one row group.
    fn write(&self, name: &str, path: &Path) -> Result<()> {
        let mut w = RowGroups::create(self, name, path)?;
        w.put(self)?;
        w.finish()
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

/// The swept parameters of `rows` as one DOUBLE column each.
fn params(t: &mut Table, rows: &[&queue::Params]) {
    let names: BTreeSet<&String> = rows.iter().flat_map(|p| p.keys()).collect();
    for n in names {
        t.f64(n, rows.iter().map(|p| p.get(n).copied()).collect());
    }
}

/// Writes the four files of `campaign` into `out`; returns their paths and row counts.
pub async fn export(store: &Store, campaign: &str, out: &Path) -> Result<Vec<(PathBuf, usize)>> {
    crate::db::out_dir(out)?;
    let view = CampaignView::load(store, campaign).await?;
    let results: Vec<&Finished> = view.results().collect();
    Ok(vec![
        finished(&results, out)?,
        series(store, &results, out).await?,
        labels(&view, out)?,
        attempts(store, &view, out).await?,
    ])
}

/// finished.parquet: one row per result.
fn finished(results: &[&Finished], out: &Path) -> Result<(PathBuf, usize)> {
    let mut finished = Table::new();
    let rows: Vec<&queue::ResultRow> = results.iter().map(|r| &r.row).collect();
    finished.i64("job_id", rows.iter().map(|r| Some(r.job)).collect());
    params(&mut finished, &rows.iter().map(|r| &r.params).collect::<Vec<_>>());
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
    let path = out.join("finished.parquet");
    finished.write("finished", &path)?;
    Ok((path, results.len()))
}

/// Samples per row group of series.parquet: the export holds one group at a time.
const SERIES_GROUP: usize = 100_000;

/// series.parquet: every sample of every finished job, every observable (a column each,
/// null where a run has none, such as d in free space), streamed a row group at a time.
async fn series(store: &Store, results: &[&Finished], out: &Path) -> Result<(PathBuf, usize)> {
    let path = out.join("series.parquet");
    // (job, sample index, the sample)
    let group = |rows: &[(i64, i64, SampleRecord)]| {
        let mut t = Table::new();
        t.i64("job_id", rows.iter().map(|r| Some(r.0)).collect());
        t.i64("idx", rows.iter().map(|r| Some(r.1)).collect());
        let values: Vec<Vec<(&'static str, f64)>> = rows.iter().map(|r| r.2.columns()).collect();
        for n in SampleRecord::NAMES {
            t.f64(n, values.iter().map(|c| c.iter().find(|x| x.0 == *n).map(|x| x.1)).collect());
        }
        t
    };
    let mut w = RowGroups::create(&group(&[]), "series", &path)?;
    let (mut rows, mut total) = (Vec::new(), 0);
    for r in results {
        let job = r.row.job;
        for (idx, s) in runner::label::samples_of(store, job).await?.into_iter().enumerate() {
            rows.push((job, idx as i64, s));
        }
        if rows.len() >= SERIES_GROUP {
            w.put(&group(&rows))?;
            total += rows.len();
            rows.clear();
        }
    }
    if !rows.is_empty() || total == 0 {
        w.put(&group(&rows))?;
        total += rows.len();
    }
    w.finish()?;
    Ok((path, total))
}

/// labels.parquet: the metrics tables read most, and all of them as JSON; in job order.
fn labels(view: &CampaignView, out: &Path) -> Result<(PathBuf, usize)> {
    let mut labels: Vec<&Labelled> = view.labels().iter().collect();
    labels.sort_by_key(|l| l.job);
    let mut lt = Table::new();
    lt.i64("job_id", labels.iter().map(|l| Some(l.job)).collect());
    params(&mut lt, &labels.iter().map(|l| &l.params).collect::<Vec<_>>());
    lt.str("label", labels.iter().map(|l| Some(l.phase.as_str().to_string())).collect());
    lt.i64(
        "classifier_version",
        labels.iter().map(|_| Some(i64::from(classify::CLASSIFIER_VERSION))).collect(),
    );
    let metric = |name: &str| -> Vec<Option<f64>> {
        labels.iter().map(|l| l.metrics.get(name).and_then(|v| v.as_f64())).collect()
    };
    for m in
        [classify::metric::D_S, classify::metric::K, classify::metric::V_TERMINAL, classify::metric::B_FINAL]
    {
        lt.f64(m, metric(m));
    }
    lt.str("metrics", labels.iter().map(|l| Some(l.metrics.to_string())).collect());
    let path = out.join("labels.parquet");
    lt.write("labels", &path)?;
    Ok((path, labels.len()))
}

/// attempts.parquet: every attempt of every job of the campaign.
async fn attempts(store: &Store, view: &CampaignView, out: &Path) -> Result<(PathBuf, usize)> {
    let mut attempts = Vec::new();
    for job in &view.jobs {
        for a in store.attempts(job.id).await? {
            attempts.push((job.id, a));
        }
    }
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
    let path = out.join("attempts.parquet");
    at.write("attempts", &path)?;
    Ok((path, attempts.len()))
}

pub fn run(campaign: &str, db: &Path, out: &Path) -> Result<ExitCode> {
    runtime()?.block_on(async {
        let store = open_read_only(db).await?;
        crate::db::known_campaign(&store, Some(campaign)).await?;
        for (p, n) in export(&store, campaign, out).await? {
            println!("{} ({n} rows)", p.display());
        }
        store.close().await;
        Ok(ExitCode::SUCCESS)
    })
}

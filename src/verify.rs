//! `settle verify JOB`: checks the job's stored samples, result, checkpoints and frames
//! against their checksums, then reruns it from t = 0 with this binary and says whether
//! every stored sample and the final shape are bit-identical; if not, the first values that
//! differ and which parts of the provenance of the attempts that produced them differ from
//! this run's (commit, dirty tree, compiler, executable, the kernels' instruction set,
//! threads). The store is only read. Exit status 0 identical, 4 different, 1 an error.

use std::process::ExitCode;

use anyhow::{bail, Result};
use queue::AttemptOutcome;
use sheet_core::Scene;

use crate::db::{one_job, open_read_only, runtime, DbArg};

/// Arguments of `settle verify`.
#[derive(clap::Args)]
pub struct VerifyArgs {
    /// The job: its id or a hash prefix (6+ hex digits).
    pub job: String,
    #[command(flatten)]
    pub db: DbArg,
    /// Threads of the rerun's velocity sums (results do not depend on it).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
}

/// The provenance fields a rerun is compared by, as this binary has them.
fn this_run(threads: usize) -> Vec<(&'static str, serde_json::Value)> {
    let code = crate::build_info::code();
    vec![
        ("code_version", code.version.into()),
        ("commit", code.commit.into()),
        ("dirty", code.dirty.into()),
        ("rustc", code.rustc.into()),
        ("binary_sha256", code.binary_sha256.into()),
        ("cpu_features", sheet_core::kernel_target().into()),
        ("model_version", sheet_core::MODEL_VERSION.into()),
        ("threads", threads.into()),
    ]
}

/// Says what the check of a job's stored rows against their checksums found: a damaged
/// row is said as such, not only as a value the rerun does not reproduce.
fn say_rows(job: i64, rows: &queue::RowCheck) {
    let unchecked = if rows.unchecked > 0 {
        format!("; {} stored before checksums, not checked", rows.unchecked)
    } else {
        String::new()
    };
    if rows.damaged.is_empty() {
        println!("job {job}: {} stored rows match their checksums{unchecked}", rows.checked);
        return;
    }
    println!(
        "job {job}: {} stored rows do not match their checksums (changed after they were written){unchecked}:",
        rows.damaged.len()
    );
    for d in rows.damaged.iter().take(10) {
        println!("  {d}");
    }
}

pub fn verify(args: VerifyArgs) -> Result<ExitCode> {
    let rt = runtime()?;
    let (job, spec, stored, result, attempts, rows) = rt.block_on(async {
        let store = open_read_only(&args.db).await?;
        let job = one_job(&store, &args.job).await?;
        let Some(row) = store.result_row(job).await? else {
            bail!("job {job} has no result to verify (not finished)");
        };
        let rows = store.check_rows(job).await?;
        let stored = runner::label::samples_of(&store, job).await?;
        let result = runner::StoredResult::from_json(&row.result.summary, job)?;
        let attempts = store.attempts(job).await?;
        store.close().await;
        Ok((job, row.spec, stored, result, attempts, rows))
    })?;
    say_rows(job, &rows);
    let first_tol = runner::confirm::first_pass_of(&spec).map(|f| f.tol);
    let spec = runner::records::spec_of(&spec)?;
    let mut sim =
        sheet_core::Simulation::new(Scene::new(spec, sheet_core::Exec::threads(args.threads.max(1)))?)?;
    // as many samples as were stored (a run that ended early, decided, stopped there)
    let want = stored.len();
    let stop = crate::signals::stop_on_signals(None);
    sim.run(&mut |sim, _| {
        sim.samples_taken() < want as u64 && !stop.load(std::sync::atomic::Ordering::SeqCst)
    });
    let fresh: Vec<runner::SampleRecord> = sim.samples().iter().map(runner::SampleRecord::of).collect();
    let mut differ = Vec::new();
    if fresh.len() != want {
        differ.push(format!("{} samples stored, {} now", want, fresh.len()));
    }
    for (k, (a, b)) in stored.iter().zip(&fresh).enumerate() {
        for ((name, x), (_, y)) in a.columns().iter().zip(b.columns()) {
            if x.to_bits() != y.to_bits() && !(x.is_nan() && y.is_nan()) {
                differ.push(format!("sample {k} {name}: stored {x:e}, now {y:e}"));
            }
        }
    }
    let positions = sim.positions();
    let moved = result
        .final_positions
        .iter()
        .zip(positions)
        .filter(|(a, b)| a.iter().zip(b.iter()).any(|(x, y)| x.to_bits() != y.to_bits()))
        .count();
    if moved > 0 || result.final_positions.len() != positions.len() {
        differ.push(format!("{moved} of {} final node positions", positions.len()));
    }
    if differ.is_empty() && rows.damaged.is_empty() {
        println!(
            "job {job}: bit-identical ({} samples of {} values and {} final positions, rerun to t = {})",
            want,
            fresh.first().map_or(0, |r| r.columns().len()),
            positions.len(),
            sim.time()
        );
        return Ok(ExitCode::SUCCESS);
    }
    if differ.is_empty() {
        println!("job {job}: the rerun reproduces the stored values, but stored rows are damaged");
        return Ok(ExitCode::from(4));
    }
    println!("job {job}: differs from its stored results ({} values):", differ.len());
    for d in differ.iter().take(10) {
        println!("  {d}");
    }
    say_provenance(&attempts, first_tol, args.threads.max(1));
    Ok(ExitCode::from(4))
}

/// Which of the producing attempts' provenance differs from this run's. `first_tol`: a
/// confirmed job's first-pass tolerance (`run.confirm`); its attempts at it produced none of
/// the stored values and are left out.
fn say_provenance(attempts: &[queue::AttemptRow], first_tol: Option<f64>, threads: usize) {
    let now = this_run(threads);
    for a in attempts.iter().filter(|a| {
        matches!(a.outcome, AttemptOutcome::Done | AttemptOutcome::Released | AttemptOutcome::Lost)
    }) {
        let p: serde_json::Value =
            a.provenance.as_deref().and_then(|p| serde_json::from_str(p).ok()).unwrap_or_default();
        if first_tol.is_some() && p.get("tol").and_then(|t| t.as_f64()) == first_tol {
            continue;
        }
        let diffs: Vec<String> = now
            .iter()
            .filter(|(k, v)| p.get(*k) != Some(v))
            .map(|(k, v)| {
                format!("{k}: {} then, {v} now", p.get(*k).map_or("(not recorded)".into(), |x| x.to_string()))
            })
            .collect();
        if diffs.is_empty() {
            println!("  attempt {} ({}): the same provenance as this run", a.id, a.outcome);
        } else {
            println!("  attempt {} ({}): {}", a.id, a.outcome, diffs.join("; "));
        }
    }
}

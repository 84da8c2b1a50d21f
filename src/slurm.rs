//! `settle slurm`: one sbatch script of K array tasks, each a pull worker (never one SLURM
//! job per grid point). With `--db postgres://...` every task works the campaign's queue on
//! the server (the campaign is submitted first, idempotently); with `--shards DIR` task k
//! works shard k (`settle export-shards`), for sites without a server: an SQLite file
//! cannot be shared by tasks on several nodes. A password in the URL is never written into
//! the script: the tasks read it from ~/.pgpass or PGPASSWORD (sbatch passes the submitting
//! environment; `--submit` sets PGPASSWORD from the URL for the job it submits). The script asks SLURM for USR1 a while before the walltime and forwards it to the
//! worker, which stops claiming, checkpoints, gives its jobs back without using an attempt
//! and exits 0; the worker also leaves by the walltime on its own (`--deadline`), should
//! the signal be lost. With `--resubmit` a task whose shard still has work submits itself
//! again, after itself (`--dependency=afterany`).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};

use crate::db::write_atomic;

/// `settle slurm`.
#[derive(clap::Args)]
pub struct SlurmArgs {
    /// The campaign file (with --shards: already exported to shards; with a PostgreSQL
    /// --db: submitted here).
    pub campaign: PathBuf,
    /// The shards folder written by `settle export-shards`: array task k works shard k.
    #[arg(long)]
    pub shards: Option<PathBuf>,
    /// The job store the tasks share: a `postgres://` URL (env SETTLE_DB). An SQLite file
    /// cannot be shared across nodes: give --shards instead.
    #[arg(long, env = "SETTLE_DB", hide_env_values = true)]
    pub db: Option<PathBuf>,
    /// Array tasks (default: one per shard; required with a PostgreSQL store).
    #[arg(long)]
    pub array: Option<usize>,
    /// Walltime of each task: [D-]HH:MM:SS or MM:SS.
    #[arg(long)]
    pub time: String,
    /// SLURM partition.
    #[arg(long)]
    pub partition: Option<String>,
    /// SLURM account.
    #[arg(long)]
    pub account: Option<String>,
    /// Cores of each task (that many jobs at once, one thread each).
    #[arg(long, default_value_t = 1)]
    pub cpus_per_task: usize,
    /// Seconds between checkpoints (default: the campaign's own
    /// `run.checkpoint_interval_s`); the warning signal comes this plus 60 s before the
    /// walltime.
    #[arg(long)]
    pub checkpoint_interval: Option<f64>,
    /// A task whose shard still has work when it leaves submits itself again.
    #[arg(long)]
    pub resubmit: bool,
    /// At most this many tasks at once (`--array=0-K%N`; sites cap running tasks per
    /// user).
    #[arg(long)]
    pub throttle: Option<usize>,
    /// Submit the script (sbatch) and print the job id.
    #[arg(long)]
    pub submit: bool,
    /// Where the script and the tasks' logs go.
    #[arg(long, default_value = "slurm")]
    pub out: PathBuf,
}

/// Seconds of a SLURM time: [D-]HH:MM:SS, HH:MM:SS, MM:SS or minutes.
pub fn walltime_s(t: &str) -> Result<u64> {
    let bad = || anyhow::anyhow!("--time {t}: not a SLURM time ([D-]HH:MM:SS, MM:SS or minutes)");
    let (days, rest) = match t.split_once('-') {
        Some((d, r)) => (d.parse::<u64>().map_err(|_| bad())?, r),
        None => (0, t),
    };
    let parts: Vec<u64> =
        rest.split(':').map(|p| p.parse::<u64>().map_err(|_| bad())).collect::<Result<_>>()?;
    let s = match parts[..] {
        [m] if days == 0 => m * 60,
        [m, s] if days == 0 => m * 60 + s,
        [h, m, s] => h * 3600 + m * 60 + s,
        [h] => h * 3600,
        [h, m] => h * 3600 + m * 60,
        _ => return Err(bad()),
    };
    let total = days * 86_400 + s;
    if total == 0 {
        return Err(bad());
    }
    Ok(total)
}

fn abs(p: &Path) -> Result<PathBuf> {
    std::fs::canonicalize(p).with_context(|| format!("{} does not exist", p.display()))
}

/// Quotes a string for bash.
fn sh(s: &str) -> String {
    format!("'{}'", s.replace('\'', "'\\''"))
}

/// What the array's tasks work: one PostgreSQL store, or one shard each.
enum Target {
    Postgres { url: String, password: Option<String> },
    Shards(PathBuf),
}

pub fn run(args: SlurmArgs) -> Result<ExitCode> {
    let (campaign, text) = crate::campaign::load_campaign(&args.campaign)?;
    let name = campaign.file.name.clone();
    // every argument checked before anything is submitted: a refusal changes nothing
    let wall = walltime_s(&args.time)?;
    anyhow::ensure!(args.array != Some(0), "--array must be at least 1");
    anyhow::ensure!(args.cpus_per_task >= 1, "--cpus-per-task must be at least 1");
    if let Some(ci) = args.checkpoint_interval {
        anyhow::ensure!(ci.is_finite() && ci > 0.0, "--checkpoint-interval {ci} must be positive");
    }
    let interval = args.checkpoint_interval.unwrap_or(campaign.checkpoint_interval_s);
    anyhow::ensure!(args.throttle != Some(0), "--throttle must be at least 1");
    let (target, k) = target(&args, &campaign, &text)?;
    anyhow::ensure!(k >= 1, "--array must be at least 1");
    if let Some(max) = max_array_size() {
        anyhow::ensure!(
            k <= max,
            "--array {k}: this cluster's MaxArraySize is {max} (scontrol show config), so task ids stop at {}; use at most {max} tasks (each works jobs until none is left) or shards of the campaign",
            max - 1
        );
    }
    // the warning: a checkpoint interval and a minute before the end, at most half the time
    let lead = ((interval + 60.0).ceil() as u64).min(wall / 2).max(1);
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    let out = abs(&args.out)?;
    let script = out.join(format!("{name}.sbatch"));
    let exe = std::env::current_exe().context("cannot find the settle binary")?;
    let s = script_text(&args, &name, &target, k, (wall, lead), (&exe, &script), &out);
    write_atomic(&script, &s)?;
    println!("{}", script.display());
    submit(&args, &script, &target)?;
    Ok(ExitCode::SUCCESS)
}

/// Where the array tasks work, and how many there are: a PostgreSQL store (the campaign
/// submitted to it now, so a wrong URL or password shows here and not in K queued tasks)
/// or a folder of shards.
fn target(args: &SlurmArgs, campaign: &sweep::Campaign, text: &str) -> Result<(Target, usize)> {
    let name = &campaign.file.name;
    Ok(match (&args.shards, &args.db) {
        (Some(_), Some(db)) if queue::is_postgres(db) => {
            bail!("give either --db postgres://... (tasks share the server) or --shards DIR (a shard each), not both")
        }
        (None, Some(db)) if queue::is_postgres(db) => {
            let url = db.to_str().expect("a URL is UTF-8").to_string();
            let Some(k) = args.array else {
                bail!(
                    "--array K: how many tasks should work {} (each runs --cpus-per-task jobs at once)",
                    queue::redacted(&url)
                )
            };
            // the tasks only work: submit the campaign now (idempotent), so a wrong URL
            // or password is found here and not by K tasks in the queue
            crate::db::runtime()?.block_on(async {
                let store = crate::db::open(db).await?;
                let file = args.campaign.display().to_string();
                let sub =
                    runner::submit::submit(&store, &file, text, campaign, crate::db::now(), false).await?;
                eprintln!(
                    "campaign {name}: {} jobs ({} new, {} already in {})",
                    campaign.jobs.len(),
                    sub.added,
                    sub.existing,
                    store.path()
                );
                store.close().await;
                anyhow::Ok(())
            })?;
            let (url, password) = queue::split_password(&url);
            (Target::Postgres { url, password }, k)
        }
        (None, db) => {
            let db = db.as_deref().unwrap_or(Path::new("settle.db"));
            bail!(
                "{}: an SQLite database cannot be shared by array tasks on several nodes; give --db postgres://... (a PostgreSQL server all nodes reach), or split the campaign with `settle export-shards {name} --db {} --into shards --shards K` and give --shards shards (task k works shard k; `settle merge` brings the results back)",
                db.display(),
                db.display()
            );
        }
        (Some(shards), _) => {
            let shards = abs(shards)?;
            let found: Vec<PathBuf> = (0..)
                .map(|k| shards.join(format!("{name}-shard-{k:02}.db")))
                .take_while(|p| p.exists())
                .collect();
            if found.is_empty() {
                bail!(
                    "{}: no shards of campaign {name} (settle export-shards {name} --into {})",
                    shards.display(),
                    shards.display()
                );
            }
            let k = args.array.unwrap_or(found.len());
            if k == 0 || k > found.len() {
                bail!(
                    "--array {k}: {} holds {} shards of {name} (one task per shard)",
                    shards.display(),
                    found.len()
                );
            }
            (Target::Shards(shards), k)
        }
    })
}

/// The cluster's MaxArraySize (`scontrol show config`), where scontrol answers.
fn max_array_size() -> Option<usize> {
    let o = std::process::Command::new("scontrol").args(["show", "config"]).output().ok()?;
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    text.lines()
        .find(|l| l.trim_start().starts_with("MaxArraySize"))
        .and_then(|l| l.split('=').nth(1)?.trim().parse().ok())
}

/// The sbatch script's text.
fn script_text(
    args: &SlurmArgs,
    name: &str,
    target: &Target,
    k: usize,
    times: (u64, u64),
    files: (&Path, &Path),
    out: &Path,
) -> String {
    let (wall, lead) = times;
    let (exe, script) = files;
    let mut s = String::new();
    s.push_str("#!/bin/bash\n");
    let (what, db_line, campaign_arg) = match target {
        Target::Postgres { url, .. } => (
            format!("every task works the queue on {url}"),
            format!("DB={}", sh(url)),
            format!(" --campaign {}", sh(name)),
        ),
        Target::Shards(shards) => (
            format!("task k works shard k of {}", shards.display()),
            format!(
                "DB=$(printf '%s/{name}-shard-%02d.db' {} \"$SLURM_ARRAY_TASK_ID\")",
                sh(&shards.to_string_lossy())
            ),
            String::new(),
        ),
    };
    s.push_str(&format!("# written by settle slurm: campaign {name}, {k} array tasks; {what}\n"));
    let throttle = args.throttle.map(|n| format!("%{n}")).unwrap_or_default();
    s.push_str(&format!("#SBATCH --job-name=settle-{name}\n#SBATCH --array=0-{}{throttle}\n", k - 1));
    // settle resubmits and resumes its own work: SLURM must not requeue a task too (a
    // preempted task would run twice), and a task run again appends to its log
    s.push_str("#SBATCH --no-requeue\n#SBATCH --open-mode=append\n");
    s.push_str(&format!("#SBATCH --time={}\n#SBATCH --cpus-per-task={}\n", args.time, args.cpus_per_task));
    s.push_str(&format!("#SBATCH --signal=B:USR1@{lead}\n"));
    s.push_str(&format!("#SBATCH --output={}/{name}-%A_%a.log\n", out.display()));
    if let Some(p) = &args.partition {
        s.push_str(&format!("#SBATCH --partition={p}\n"));
    }
    if let Some(a) = &args.account {
        s.push_str(&format!("#SBATCH --account={a}\n"));
    }
    s.push_str(&format!(
        r#"set -u
SETTLE={exe}
SCRIPT={script}
{db_line}
# leave by the walltime even if the warning is lost: the worker stops claiming one
# checkpoint interval before it
export SETTLE_DEADLINE=$(( $(date +%s) + {wall} ))
"$SETTLE" work --db "$DB"{campaign_arg} --workers {c} --threads-per-job 1{ci} --progress never &
pid=$!
# SLURM signals this shell (--signal=B:...); the worker leaves on USR1 as on SIGTERM
trap 'kill -USR1 "$pid" 2>/dev/null' USR1 TERM
while :; do
    wait "$pid"
    code=$?
    kill -0 "$pid" 2>/dev/null || break
done
if [ {resubmit} = 1 ] && [ "$code" = 0 ]; then
    left=$("$SETTLE" query --db "$DB" --format csv "{left_sql}" | tail -n 1)
    if [ "$left" != 0 ]; then
        echo "$left jobs left in $DB: submitting task $SLURM_ARRAY_TASK_ID again"
        sbatch --array="$SLURM_ARRAY_TASK_ID" --dependency=afterany:"$SLURM_JOB_ID" "$SCRIPT"
    fi
fi
exit "$code"
"#,
        exe = sh(&exe.to_string_lossy()),
        script = sh(&script.to_string_lossy()),
        c = args.cpus_per_task,
        left_sql = match target {
            Target::Postgres { .. } => format!(
                "SELECT COUNT(*) FROM job_params WHERE campaign = '{}' AND state IN ('queued', 'running')",
                name.replace('\'', "''")
            ),
            Target::Shards(_) => "SELECT COUNT(*) FROM jobs WHERE state IN ('queued', 'running')".to_string(),
        },
        // the campaign's own interval unless one was given here
        ci = args.checkpoint_interval.map(|c| format!(" --checkpoint-interval {c}")).unwrap_or_default(),
        resubmit = u8::from(args.resubmit),
    ));
    s
}

/// Submits the script with sbatch (`--submit`), or says how to.
fn submit(args: &SlurmArgs, script: &Path, target: &Target) -> Result<()> {
    if args.submit {
        let mut cmd = std::process::Command::new("sbatch");
        cmd.arg("--parsable").arg(script);
        if let Target::Postgres { password: Some(p), .. } = target {
            if std::env::var_os("PGPASSWORD").is_none() {
                cmd.env("PGPASSWORD", p);
            }
        }
        let o = cmd.output().context("cannot run sbatch (is SLURM installed here?)")?;
        if !o.status.success() {
            bail!("sbatch {} failed: {}", script.display(), String::from_utf8_lossy(&o.stderr).trim());
        }
        println!("submitted: job {}", String::from_utf8_lossy(&o.stdout).trim());
    } else {
        println!("submit with: sbatch {}", script.display());
        if let Target::Postgres { password: Some(_), .. } = target {
            println!("the password is not in the script: export PGPASSWORD (or use ~/.pgpass) before sbatch");
        }
    }
    Ok(())
}

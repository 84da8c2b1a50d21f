//! `settle study sensitivity CAMPAIGN.toml --vary KEY=V1,V2,...`: the campaign's grid rerun
//! with one model choice changed at a time (everything else at the campaign's values),
//! through the job store like any campaign (each variant is a campaign of its own, named
//! `NAME.KEY=VALUE`; a value equal to the campaign's own shares its jobs), then a report of
//! which cells change label under which value, how d_s, k and the label boundaries move,
//! and what each variant cost, as Markdown, CSV and one phase diagram per variant.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use study::sensitivity::{report, variants, Choice};

use crate::campaign::{load_campaign, stop_on_signals, work_campaign, WorkArgs};
use crate::db::{open, runtime, write_atomic};

/// `settle study sensitivity`.
#[derive(clap::Args)]
pub struct SensitivityArgs {
    /// The campaign file whose grid is rerun.
    pub campaign: PathBuf,
    /// A choice and its values, `KEY=V1,V2,...` (KEY: any scene key, e.g. `d_lim`,
    /// `wall.phi_w`, `phi_from`, `diagonals`, `repulsion`, `n`, `seed`); repeat for more
    /// choices, each varied alone.
    #[arg(long = "vary", required = true)]
    pub vary: Vec<String>,
    /// Where the report goes (Markdown, CSV, a folder of figures per variant).
    #[arg(long, default_value = "sensitivity")]
    pub out: PathBuf,
    /// Redefine the campaign (and its variants) if its file changed since it was run.
    #[arg(long)]
    pub force: bool,
    #[command(flatten)]
    pub work: WorkArgs,
}

/// Works a campaign (its file's name, text and parse) and then each variant of it through
/// the store, as `settle study sensitivity` and `settle study certify` do; the worst exit
/// status. A signal stops it before the next campaign, and a stop at any point is an error,
/// so that no report is written from half-worked variants.
pub(crate) async fn work_variants(
    store: &queue::Store,
    work: &WorkArgs,
    (file, text, base): (&str, &str, &sweep::Campaign),
    variants: &[study::sensitivity::Variant],
    force: bool,
) -> Result<ExitCode> {
    use std::sync::atomic::Ordering;
    let stop = stop_on_signals();
    let stopped = || {
        anyhow::anyhow!("stopped; run the same command again to go on where it stopped (no report written)")
    };
    let mut code = work_campaign(store, work, file, text, base, stop.clone(), force).await?;
    for v in variants {
        if stop.load(Ordering::SeqCst) {
            return Err(stopped());
        }
        let more = work_campaign(store, work, file, &v.text, &v.campaign, stop.clone(), force).await?;
        if more != ExitCode::SUCCESS {
            code = more;
        }
    }
    if stop.load(Ordering::SeqCst) {
        return Err(stopped());
    }
    Ok(code)
}

pub fn run(args: SensitivityArgs) -> Result<ExitCode> {
    let (base, text) = load_campaign(&args.campaign)?;
    let file = args.campaign.display().to_string();
    let choices = args.vary.iter().map(|v| Choice::parse(v)).collect::<Result<Vec<_>, _>>()?;
    // every variant is built (and checked) before anything runs
    let variants = variants(&base, &text, &file, &choices)?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    runtime()?.block_on(async {
        let store = open(&args.work.db).await?;
        let started = std::time::Instant::now();
        let code = work_variants(&store, &args.work, (&file, &text, &base), &variants, args.force).await?;
        let command = format!(
            "settle study sensitivity {} {}",
            args.campaign.display(),
            args.vary.iter().map(|v| format!("--vary {v}")).collect::<Vec<_>>().join(" ")
        );
        let r = report(&store, &base, &choices, &variants, &command, started.elapsed().as_secs_f64()).await?;
        for name in variants.iter().map(|v| v.name.as_str()).chain([base.file.name.as_str()]) {
            crate::plot::figures(&store, Some(name), &args.out.join(name)).await?;
        }
        let stem = format!("sensitivity-{}", base.file.name);
        write_atomic(&args.out.join(format!("{stem}.md")), &r.md)?;
        write_atomic(&args.out.join(format!("{stem}.csv")), &r.csv)?;
        print!("{}", r.md);
        eprintln!("wrote {}", args.out.join(format!("{stem}.md")).display());
        store.close().await;
        Ok(code)
    })
}

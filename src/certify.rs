//! `settle study certify CAMPAIGN.toml [--refine n=33] [--vary kappa_lmin=1.8,2.6]`: every
//! cell of the campaign rerun at the finer mesh and at the nearby regularizations (each a
//! campaign of its own through the job store, named `NAME.KEY=VALUE` as `settle study
//! sensitivity` names them, so the two share their jobs; resumable: run the same command
//! again after a stop), then each label marked certified, fragile (naming what moved it),
//! under-resolved or undetermined, as Markdown, CSV and a phase diagram with the marks
//! (`study::certify`).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use study::certify::{certify, csv, markdown, Status, Tolerance, VariantLabels};
use study::sensitivity::{shown, variants, Choice};

use crate::campaign::{load_campaign, WorkArgs};
use crate::db::{open, runtime, write_atomic};
use crate::plot::{ringed_phase_diagram, write_figures, Ring, Rings};

/// `settle study certify`.
#[derive(clap::Args)]
pub struct CertifyArgs {
    /// The campaign file whose labels are certified.
    pub campaign: PathBuf,
    /// The refinement, `KEY=VALUE` (e.g. `n=33`: every cell on the finer mesh); repeat for
    /// more. Default: `n=` the next odd count with about 4/3 the nodes per side.
    #[arg(long)]
    pub refine: Vec<String>,
    /// Nearby values of a numerical choice, `KEY=V1,V2,...` (default:
    /// `kappa_lmin=1.8,2.6`, either side of the paper's 2.1842); repeat for more.
    #[arg(long = "vary")]
    pub vary: Vec<String>,
    /// The relative change of d_s, d_trap or a rolling period that a certified label may
    /// show under a variant.
    #[arg(long, default_value_t = 0.05)]
    pub tol_d: f64,
    /// The relative change of the escape rate k that a certified label may show.
    #[arg(long, default_value_t = 0.25)]
    pub tol_k: f64,
    /// Where the report goes (Markdown, CSV, the marked phase diagram).
    #[arg(long, default_value = "certify")]
    pub out: PathBuf,
    /// Redefine the campaign (and its variants) if its file changed since it was run.
    #[arg(long)]
    pub force: bool,
    #[command(flatten)]
    pub work: WorkArgs,
}

/// The default refinement of a campaign on an n x n mesh: about 4/3 the nodes per side,
/// odd (25 -> 33, 13 -> 17).
fn default_refine(n: usize) -> String {
    let m = ((n - 1) as f64 * 4.0 / 3.0).round() as usize;
    format!("n={}", m + 1 + (m % 2))
}

pub fn run(args: CertifyArgs) -> Result<ExitCode> {
    for (name, v) in [("--tol-d", args.tol_d), ("--tol-k", args.tol_k)] {
        anyhow::ensure!(v.is_finite() && v > 0.0, "{name} = {v}: a tolerance must be positive and finite");
    }
    let (base, text) = load_campaign(&args.campaign)?;
    let file = args.campaign.display().to_string();
    let n = base.jobs.first().map_or(25, |j| j.spec.sheet.n);
    let refine = if args.refine.is_empty() { vec![default_refine(n)] } else { args.refine.clone() };
    let vary = if args.vary.is_empty() { vec!["kappa_lmin=1.8,2.6".to_string()] } else { args.vary.clone() };
    let choices = refine.iter().chain(&vary).map(|v| Choice::parse(v)).collect::<Result<Vec<_>, _>>()?;
    // every variant is built (and checked) before anything runs
    let variants = variants(&base, &text, &file, &choices)?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    let tol = Tolerance { d_rel: args.tol_d, k_rel: args.tol_k };
    runtime()?.block_on(async {
        let store = open(&args.work.db).await?;
        let code = crate::sensitivity::work_variants(
            &store,
            &args.work,
            (&file, &text, &base),
            &variants,
            args.force,
        )
        .await?;
        let base_view = study::CampaignView::load_labels(&store, Some(&base.file.name)).await?;
        let mut labelled = Vec::new();
        for v in &variants {
            let view = study::CampaignView::load_labels(&store, Some(&v.name)).await?;
            let c = &choices[v.choice];
            labelled.push(VariantLabels {
                name: format!("{}={}", c.key, shown(&v.value)),
                param: c.param().to_string(),
                labels: view.labels().to_vec(),
            });
        }
        let verdicts = certify(base_view.labels(), &labelled, &tol);
        let names: Vec<String> = labelled.iter().map(|v| v.name.clone()).collect();
        let command = format!(
            "settle study certify {} {}",
            args.campaign.display(),
            refine
                .iter()
                .map(|r| format!("--refine {r}"))
                .chain(vary.iter().map(|v| format!("--vary {v}")))
                .collect::<Vec<_>>()
                .join(" ")
        );
        let md = markdown(&base.file.name, &names, &verdicts, &tol, &command);
        let stem = format!("certify-{}", base.file.name);
        write_atomic(&args.out.join(format!("{stem}.md")), &md)?;
        write_atomic(&args.out.join(format!("{stem}.csv")), &csv(&names, &verdicts))?;
        let rings: Rings = verdicts
            .iter()
            .filter_map(|v| match v.status {
                Status::Fragile(_) => Some((v.base.job, Ring::Fragile)),
                Status::UnderResolved { .. } => Some((v.base.job, Ring::UnderResolved)),
                _ => None,
            })
            .collect();
        let wall: Vec<&study::Labelled> = base_view.wall().collect();
        let caption = format!("certified labels of {}", base.file.name);
        if let Some((_, svg)) = ringed_phase_diagram(&wall, &rings, &caption)? {
            write_figures(&[("certified-phase-diagram", svg)], &args.out)?;
        }
        print!("{md}");
        eprintln!("wrote {}", args.out.join(format!("{stem}.md")).display());
        store.close().await;
        Ok(code)
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_default_refinement_has_about_four_thirds_the_nodes_per_side() {
        assert_eq!(super::default_refine(25), "n=33");
        assert_eq!(super::default_refine(13), "n=17");
        assert_eq!(super::default_refine(33), "n=45");
    }
}

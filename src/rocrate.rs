//! `settle export ro-crate CAMPAIGN --out DIR`: the campaign as an RO-Crate 1.1 (the
//! research-object packaging Snakemake and Nextflow export): its campaign file, the jobs
//! with their parameters, states and labels (CSV), the results as Parquet (the four files
//! of `settle export parquet`), every attempt's provenance (JSON), and
//! `ro-crate-metadata.json` describing them: the root dataset, one File entity per file
//! (size and SHA-256), settle as the SoftwareApplication (version, commit) and the run as
//! a CreateAction from the campaign file to the results, with each distinct code identity
//! of its attempts.

use std::collections::BTreeSet;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use serde_json::{json, Value};

use crate::db::{open_read_only, runtime};

/// Arguments of `settle export ro-crate`.
#[derive(clap::Args)]
pub struct RoCrateArgs {
    /// The campaign.
    pub campaign: String,
    #[command(flatten)]
    pub db: crate::db::DbArg,
    /// Output folder (created; must be new or empty).
    #[arg(long)]
    pub out: PathBuf,
}

fn iso(t: f64) -> String {
    // seconds since the epoch as an ISO 8601 UTC time, without a date library
    let secs = t.max(0.0) as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // civil from days (Howard Hinnant's algorithm)
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z", rem / 3600, rem % 3600 / 60, rem % 60)
}

fn file_entity(out: &Path, rel: &str, name: &str, format: &str) -> Result<Value> {
    let bytes = std::fs::read(out.join(rel)).with_context(|| format!("cannot read {rel}"))?;
    Ok(json!({
        "@id": rel, "@type": "File", "name": name, "encodingFormat": format,
        "contentSize": bytes.len().to_string(), "sha256": queue::checksum(&bytes),
    }))
}

pub fn run(args: RoCrateArgs) -> Result<ExitCode> {
    let out = args.out.clone();
    if out.exists() && std::fs::read_dir(&out).map(|mut d| d.next().is_some()).unwrap_or(true) {
        anyhow::bail!("{}: the folder exists and is not empty; choose a new one", out.display());
    }
    std::fs::create_dir_all(out.join("results"))
        .with_context(|| format!("cannot create {}", out.display()))?;
    runtime()?.block_on(async {
        let store = open_read_only(&args.db).await?;
        let Some(c) = store.campaign_record(&args.campaign).await? else {
            anyhow::bail!("no campaign `{}` in {}", args.campaign, store.path())
        };
        let (definition, file, id) = (c.definition.as_str(), c.file.as_str(), c.id);
        let (created, updated) = (c.created_at, c.updated_at);
        std::fs::write(out.join("campaign.toml"), definition)?;
        // the jobs: parameters, state, newest label
        let page = store.job_page(id, queue::JobOrder::Seq, 0, i64::MAX).await?;
        let names: BTreeSet<&String> = page.iter().flat_map(|j| j.params.keys()).collect();
        let mut csv = String::from("job,seq,state,attempts,cpu_s,label,classifier_version");
        names.iter().for_each(|n| csv.push_str(&format!(",{n}")));
        csv.push('\n');
        for j in &page {
            let (label, v) = j.label.clone().map_or((String::new(), String::new()), |(l, v)| (l, v.to_string()));
            let _ = write!(csv, "{},{},{},{},{},{label},{v}", j.id, j.seq, j.state, j.attempts, j.cpu_s);
            for n in &names {
                let _ = write!(csv, ",{}", j.params.get(*n).map(|x| format!("{x:e}")).unwrap_or_default());
            }
            csv.push('\n');
        }
        std::fs::write(out.join("jobs.csv"), csv)?;
        let parquet = crate::parquet_out::export(&store, &args.campaign, &out.join("results"), crate::parquet_out::CHUNK as usize)
            .await?;
        // every attempt's provenance; the distinct code identities among them
        let mut attempts = Vec::new();
        let mut codes: BTreeSet<(String, String, bool, String, String)> = BTreeSet::new();
        for j in &page {
            for a in store.attempts(j.id).await? {
                let p: Value = a.provenance.as_deref().and_then(|p| serde_json::from_str(p).ok()).unwrap_or(Value::Null);
                let s = |k: &str| p.get(k).and_then(|v| v.as_str()).unwrap_or("").to_string();
                if !p.is_null() {
                    codes.insert((s("code_version"), s("commit"), p["dirty"].as_bool().unwrap_or(false), s("binary_sha256"), s("cpu_features")));
                }
                attempts.push(json!({"job": j.id, "attempt": a.id, "host": a.host, "outcome": a.outcome.to_string(),
                    "started_at": a.started_at, "ended_at": a.ended_at, "cpu_s": a.cpu_s, "provenance": p}));
            }
        }
        std::fs::write(out.join("provenance.json"), serde_json::to_string_pretty(&attempts)?)?;
        store.close().await;
        let mut files = vec![
            file_entity(&out, "campaign.toml", &format!("the campaign file ({file})"), "application/toml")?,
            file_entity(&out, "jobs.csv", "the jobs: parameters, state, CPU seconds, newest label", "text/csv")?,
            file_entity(&out, "provenance.json", "every attempt: host, outcome, times and the code that ran it", "application/json")?,
        ];
        for (p, n) in &parquet {
            let rel = format!("results/{}", p.file_name().and_then(|f| f.to_str()).unwrap_or(""));
            files.push(file_entity(&out, &rel, &format!("{rel} ({n} rows)"), "application/vnd.apache.parquet")?);
        }
        let build = crate::build_info::code();
        let instruments: Vec<Value> = codes
            .iter()
            .enumerate()
            .map(|(k, (v, commit, dirty, sha, cpu))| {
                json!({"@id": format!("#settle-{k}"), "@type": "SoftwareApplication", "name": "settle", "version": v,
                    "identifier": commit, "description": format!("commit {commit}{}, executable SHA-256 {sha}, kernels {cpu}",
                    if *dirty { " with uncommitted changes" } else { "" })})
            })
            .collect();
        let ids = |v: &[Value]| v.iter().map(|e| json!({"@id": e["@id"]})).collect::<Vec<_>>();
        let results: Vec<Value> = files.iter().skip(1).map(|e| json!({"@id": e["@id"]})).collect();
        let mut graph = vec![
            json!({"@id": "ro-crate-metadata.json", "@type": "CreativeWork",
                "conformsTo": {"@id": "https://w3id.org/ro/crate/1.1"}, "about": {"@id": "./"}}),
            json!({"@id": "./", "@type": "Dataset", "name": format!("settle campaign {}", args.campaign),
                "description": format!("The campaign {} of settle (sedimenting elastic sheets in Stokes flow): its file, its {} jobs with their parameters and labels, their results and every attempt's provenance.", args.campaign, page.len()),
                "datePublished": iso(crate::db::now()), "hasPart": ids(&files), "mentions": [{"@id": "#run"}]}),
            json!({"@id": "#run", "@type": "CreateAction", "name": format!("settle run {file}"),
                "startTime": iso(created), "endTime": iso(updated), "instrument": ids(&instruments),
                "object": [{"@id": "campaign.toml"}], "result": results}),
            json!({"@id": "#exporter", "@type": "SoftwareApplication", "name": "settle", "version": build.version,
                "identifier": build.commit, "description": "the settle that wrote this crate"}),
        ];
        graph.extend(files);
        graph.extend(instruments);
        let meta = json!({"@context": "https://w3id.org/ro/crate/1.1/context", "@graph": graph});
        std::fs::write(out.join("ro-crate-metadata.json"), serde_json::to_string_pretty(&meta)?)?;
        println!("{} (RO-Crate: {} jobs, {} attempts, {} code identities)", out.display(), page.len(), attempts.len(), codes.len());
        Ok(ExitCode::SUCCESS)
    })
}

//! Submitting a campaign: its expanded jobs, identified by their content hash, into the
//! store. Submitting the same file again changes nothing and adding grid points adds only
//! those jobs; any other change of a campaign's definition under the same name is a
//! redefinition, refused unless forced, so that a campaign's tables never mix two
//! definitions.

use std::collections::{BTreeMap, BTreeSet};

use queue::{NewCampaign, NewJob, Store, Submitted};
use serde_json::Value;
use sweep::Campaign;

use crate::error::RunnerError;

/// What differs between two definitions of a campaign, one line per change.
pub fn changes(old: &Campaign, new: &Campaign) -> Vec<String> {
    fn leaves(v: &Value, path: String, out: &mut BTreeMap<String, String>) {
        match v {
            Value::Object(m) => {
                for (k, x) in m {
                    leaves(x, if path.is_empty() { k.clone() } else { format!("{path}.{k}") }, out);
                }
            }
            other => {
                out.insert(path, other.to_string());
            }
        }
    }
    let flat = |c: &Campaign| {
        let mut out = BTreeMap::new();
        let f = &c.file;
        leaves(&serde_json::to_value(&f.base).unwrap_or_default(), "base".into(), &mut out);
        leaves(&serde_json::to_value(&f.run).unwrap_or_default(), "run".into(), &mut out);
        for (k, v) in &f.axes {
            out.insert(format!("axes.{k}"), v.to_string());
        }
        out.insert("max_attempts".into(), f.max_attempts.to_string());
        out.insert("priority".into(), f.priority.to_string());
        out.insert("replicates".into(), f.replicates.map_or("none".into(), |r| r.to_string()));
        out.insert("points".into(), format!("{} single points", f.points.len()));
        out
    };
    let (a, b) = (flat(old), flat(new));
    let keys: BTreeSet<&String> = a.keys().chain(b.keys()).collect();
    let none = "(absent)".to_string();
    keys.into_iter()
        .filter(|k| a.get(*k) != b.get(*k))
        .map(|k| format!("{k}: {} -> {}", a.get(k).unwrap_or(&none), b.get(k).unwrap_or(&none)))
        .collect()
}

/// Submits `campaign` (parsed from `file`, whose text is `text`) at time `now`. A campaign
/// of the same name whose jobs are not all among the new ones is a redefinition: refused,
/// naming what changed, unless `force`; forced, the campaign's jobs become the new ones.
pub async fn submit(
    store: &Store,
    file: &str,
    text: &str,
    campaign: &Campaign,
    now: f64,
    force: bool,
) -> Result<Submitted, RunnerError> {
    submit_reporting(store, file, text, campaign, now, force, &|_| {}).await
}

/// `submit`, telling `progress` how many jobs are written so far
/// (`queue::Store::submit_reporting`).
pub async fn submit_reporting(
    store: &Store,
    file: &str,
    text: &str,
    campaign: &Campaign,
    now: f64,
    force: bool,
    progress: &(dyn Fn(usize) + Send + Sync),
) -> Result<Submitted, RunnerError> {
    let name = &campaign.file.name;
    let mut replace = false;
    if let Some(stored) = store.campaign(name).await? {
        if stored.definition != text {
            match Campaign::parse(&stored.file, &stored.definition) {
                Ok(old) => {
                    let new_hashes: BTreeSet<&str> = campaign.jobs.iter().map(|j| j.hash.as_str()).collect();
                    let dropped = old.jobs.iter().filter(|j| !new_hashes.contains(j.hash.as_str())).count();
                    if dropped > 0 {
                        if !force {
                            return Err(RunnerError::Redefined {
                                name: name.clone(),
                                dropped,
                                changes: changes(&old, campaign),
                            });
                        }
                        replace = true;
                    }
                }
                // a stored definition this version cannot read (an older vocabulary) is
                // replaced only on request
                Err(e) if !force => {
                    return Err(RunnerError::Redefined {
                        name: name.clone(),
                        dropped: 0,
                        changes: vec![e.to_string()],
                    })
                }
                Err(_) => replace = true,
            }
        }
    }
    let jobs: Vec<NewJob> = campaign
        .jobs
        .iter()
        .map(|j| NewJob {
            hash: j.hash.clone(),
            spec: j.canonical.clone(),
            params: j.params.iter().map(|(k, v)| (k.to_string(), *v)).collect(),
            t_end: j.spec.run.t_end,
        })
        .collect();
    let c = NewCampaign {
        name,
        file,
        definition: text,
        checkpoint_interval_s: campaign.checkpoint_interval_s,
        snapshot_dt: campaign.snapshot_dt,
        stop_when_decided: campaign.stop_when == sweep::StopWhen::Decided,
        priority: campaign.file.priority,
        max_attempts: campaign.file.max_attempts as i64,
        replace,
    };
    Ok(store.submit_reporting(&c, &jobs, now, progress).await?)
}

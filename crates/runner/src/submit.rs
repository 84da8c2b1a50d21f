//! Submitting a campaign: its expanded jobs, identified by their content hash, into the
//! store.

use queue::{NewCampaign, NewJob, QueueError, Store, Submitted};
use sweep::Campaign;

/// Submits `campaign` (parsed from `file`, whose text is `text`) at time `now`.
pub async fn submit(
    store: &Store,
    file: &str,
    text: &str,
    campaign: &Campaign,
    now: f64,
) -> Result<Submitted, QueueError> {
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
        name: &campaign.file.name,
        file,
        definition: text,
        checkpoint_interval_s: campaign.checkpoint_interval_s,
        priority: campaign.file.priority,
        max_attempts: campaign.file.max_attempts as i64,
    };
    store.submit(&c, &jobs, now).await
}

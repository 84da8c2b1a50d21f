//! Where a claimed job starts: its newest valid checkpoint (corrupted, unreadable or
//! foreign ones skipped with an event), with the samples after it discarded, since the
//! attempt recomputes them bit-identically.

use std::time::Instant;

use queue::{Claim, Store};
use sheet_core::sim::Checkpoint;
use sheet_core::MODEL_VERSION;

use crate::clock::Clock;
use crate::error::RunnerError;
use crate::events::{Event, Events};

/// The state a claimed job resumes from.
#[derive(Debug, Clone, PartialEq)]
pub struct ResumePoint {
    /// The checkpoint, or `None` for a fresh start.
    pub checkpoint: Option<Checkpoint>,
    /// Wall seconds spent in the store finding it.
    pub db_s: f64,
}

impl ResumePoint {
    /// Simulated time it resumes from (`None`: t = 0).
    pub fn t(&self) -> Option<f64> {
        self.checkpoint.as_ref().map(|c| c.t)
    }

    /// Finds the resume point of `claim`'s job and discards the samples after it.
    pub async fn load(
        store: &Store,
        claim: &Claim,
        clock: &dyn Clock,
        events: &dyn Events,
    ) -> Result<ResumePoint, RunnerError> {
        let start = Instant::now();
        // a job that had no checkpoint when claimed has none now (only its lease holder
        // writes them): no read
        let (stored, corrupt) =
            if claim.checkpointed { store.latest_checkpoint(claim.job).await? } else { (None, Vec::new()) };
        // a job with no checkpoint at all has no samples or frames either (they are stored
        // only with a checkpoint, or with the result): nothing to truncate, and the
        // attempt's resumed_from_t stays NULL, so its start needs no write
        let untouched = stored.is_none() && corrupt.is_empty();
        for c in &corrupt {
            events.on(&Event::CheckpointSkipped { job: claim.job, why: c.to_string() });
        }
        let checkpoint = stored.and_then(|c| match serde_json::from_slice::<Checkpoint>(&c.data) {
            Ok(ck) if ck.model_version == MODEL_VERSION => Some(ck),
            Ok(ck) => {
                events.on(&Event::CheckpointSkipped {
                    job: claim.job,
                    why: format!(
                        "checkpoint {} was written by model version {}, this is {MODEL_VERSION}; starting over",
                        c.id, ck.model_version
                    ),
                });
                None
            }
            Err(e) => {
                events.on(&Event::CheckpointSkipped {
                    job: claim.job,
                    why: format!("checkpoint {} cannot be read ({e}); starting over", c.id),
                });
                None
            }
        });
        let from = checkpoint.as_ref().map_or(0, |c| c.samples as i64);
        if !untouched {
            store.truncate_samples(claim, from, checkpoint.as_ref().map(|c| c.t), clock.now()).await?;
        }
        Ok(ResumePoint { checkpoint, db_s: start.elapsed().as_secs_f64() })
    }
}

//! The heartbeat: renews the lease every third of it with the progress reached, and raises
//! the `lost` flag when the store says the lease is gone.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use queue::{Claim, QueueError, Store};

use crate::clock::SharedClock;
use crate::events::{Event, SharedEvents};

/// Flags shared by the heartbeat, the simulation thread and the worker.
#[derive(Debug, Clone, Default)]
pub struct Signals {
    /// The lease is lost: stop and record nothing.
    pub lost: Arc<AtomicBool>,
    /// Simulated time reached (f64 bits).
    pub progress: Arc<AtomicU64>,
}

impl Signals {
    /// Flags for a job resuming at simulated time `t`.
    pub fn at(t: f64) -> Signals {
        Signals { lost: Arc::new(AtomicBool::new(false)), progress: Arc::new(AtomicU64::new(t.to_bits())) }
    }

    /// Whether the lease was lost.
    pub fn is_lost(&self) -> bool {
        self.lost.load(Ordering::SeqCst)
    }

    /// Marks the lease lost.
    pub fn set_lost(&self) {
        self.lost.store(true, Ordering::SeqCst);
    }

    /// Records progress.
    pub fn set_progress(&self, t: f64) {
        self.progress.store(t.to_bits(), Ordering::Relaxed);
    }

    /// Progress reached.
    pub fn progress(&self) -> f64 {
        f64::from_bits(self.progress.load(Ordering::Relaxed))
    }
}

/// A running heartbeat; stopped when dropped.
pub struct Heartbeat {
    task: tokio::task::JoinHandle<()>,
}

impl Heartbeat {
    /// Starts renewing `claim`'s lease of `lease_s` seconds every `lease_s / 3` (of real
    /// time; the times written come from `clock`).
    pub fn start(
        store: Store,
        claim: Claim,
        lease_s: f64,
        signals: Signals,
        clock: SharedClock,
        events: SharedEvents,
    ) -> Heartbeat {
        let task = tokio::spawn(async move {
            loop {
                tokio::time::sleep(Duration::from_secs_f64(lease_s / 3.0)).await;
                match store.heartbeat(&claim, clock.now(), lease_s, signals.progress()).await {
                    Ok(()) => {}
                    Err(QueueError::LeaseLost { .. }) => {
                        signals.set_lost();
                        break;
                    }
                    Err(e) => events.on(&Event::HeartbeatFailed { job: claim.job, error: e.to_string() }),
                }
            }
        });
        Heartbeat { task }
    }
}

impl Drop for Heartbeat {
    fn drop(&mut self) {
        self.task.abort();
    }
}

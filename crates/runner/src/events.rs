//! What a worker tells its caller as it goes. The runner never prints: the binary decides
//! what each event looks like on a terminal or in a log.

use std::sync::Arc;

use queue::ResultStatus;

/// Something a worker did or met.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// Worker `worker` claimed `job` for its attempt number `attempt_no`.
    Claimed {
        /// Worker index in this process.
        worker: usize,
        /// Job id.
        job: i64,
        /// Attempt number (1-based).
        attempt_no: i64,
    },
    /// A checkpoint was skipped: corrupted, unreadable, or from another model version.
    CheckpointSkipped {
        /// Job id.
        job: i64,
        /// Why.
        why: String,
    },
    /// A checkpoint (with the samples before it) is stored at simulated time `t`. Sent
    /// from the simulation thread.
    Checkpointed {
        /// Job id.
        job: i64,
        /// Simulated time of the checkpoint.
        t: f64,
    },
    /// A running job reached simulated time `t` of its `t_end` (at most one a second of
    /// wall time per job, and once as the run starts or resumes). Sent from the simulation
    /// thread.
    Progress {
        /// Job id.
        job: i64,
        /// Simulated time reached.
        t: f64,
        /// The run's end.
        t_end: f64,
    },
    /// The job's result is recorded.
    Finished {
        /// Job id.
        job: i64,
        /// Completed or numerical.
        status: ResultStatus,
        /// Wall seconds of this attempt.
        wall_s: f64,
    },
    /// The job's first pass ended with its label in doubt (`run.confirm`): it is queued
    /// again at the tighter tolerance.
    Confirming {
        /// Job id.
        job: i64,
        /// What the first pass found.
        first: crate::confirm::FirstPass,
    },
    /// A graceful stop gave the job back at simulated time `t`.
    Released {
        /// Job id.
        job: i64,
        /// Simulated time reached (it resumes from there).
        t: f64,
    },
    /// After a store error stopped this process's workers, the release of a job whose own
    /// release had failed was tried once more (`released`: whether it went back to the
    /// queue; if not, its lease expires and another worker resumes it).
    GivenBack {
        /// Job id.
        job: i64,
        /// Whether the release was written.
        released: bool,
        /// Why not, when it was not.
        error: Option<String>,
    },
    /// The lease was lost: it expired and another worker claimed the job.
    LeaseLost {
        /// Job id.
        job: i64,
    },
    /// The lease holder of a job, a process on this host, is gone: its lease was ended so
    /// that the job can be claimed at once.
    HolderGone {
        /// Job id.
        job: i64,
        /// The holder's pid.
        pid: i64,
    },
    /// The job was cancelled while this worker ran it; the worker stopped it.
    Cancelled {
        /// Job id.
        job: i64,
    },
    /// A heartbeat could not be written (the lease may still be live).
    HeartbeatFailed {
        /// Job id.
        job: i64,
        /// The store's error.
        error: String,
    },
    /// The attempt failed with an error of the worker (recorded; retried while attempts
    /// remain).
    Failed {
        /// Job id.
        job: i64,
        /// The error.
        error: String,
    },
    /// Nothing claimable now, but workers hold runnable jobs: waiting `seconds`.
    Waiting {
        /// Worker index.
        worker: usize,
        /// Seconds until the next try.
        seconds: f64,
        /// Whether another process holds some of them (else only this process's own
        /// workers do).
        others: bool,
    },
}

/// Receives the workers' events (from several threads).
pub trait Events: Send + Sync {
    /// One event.
    fn on(&self, event: &Event);
}

/// Events shared by the worker's tasks.
pub type SharedEvents = Arc<dyn Events>;

/// Ignores every event.
#[derive(Debug, Clone, Copy, Default)]
pub struct Silent;

impl Events for Silent {
    fn on(&self, _: &Event) {}
}

/// Collects events (for tests).
#[derive(Debug, Default)]
pub struct Collect(pub std::sync::Mutex<Vec<Event>>);

impl Events for Collect {
    fn on(&self, event: &Event) {
        self.0.lock().unwrap_or_else(|e| e.into_inner()).push(event.clone());
    }
}

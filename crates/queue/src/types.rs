//! What goes in and out of the store: jobs to submit, claims, checkpoints, samples,
//! attempts' ends, results, labels, and the typed rows of the reads. The enums are the
//! only spellings of the states and outcomes the schema's CHECK constraints allow.

use std::collections::BTreeMap;
use std::fmt;
use std::str::FromStr;

use serde::Serialize;

/// Swept parameters of a job, by name (e.g. `e_g`, `alpha_deg`).
pub type Params = BTreeMap<String, f64>;

macro_rules! string_enum {
    ($(#[$doc:meta])* $name:ident, $what:literal { $($(#[$vdoc:meta])* $variant:ident => $text:literal),+ $(,)? }) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
        #[serde(rename_all = "snake_case")]
        pub enum $name {
            $($(#[$vdoc])* $variant),+
        }
        impl $name {
            /// Every value, in declaration order.
            pub const ALL: &'static [$name] = &[$($name::$variant),+];
            /// The spelling stored in the database.
            pub fn as_str(self) -> &'static str {
                match self { $($name::$variant => $text),+ }
            }
        }
        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(self.as_str())
            }
        }
        impl FromStr for $name {
            type Err = String;
            fn from_str(s: &str) -> Result<Self, String> {
                match s {
                    $($text => Ok($name::$variant),)+
                    other => Err(format!("unknown {} `{other}`", $what)),
                }
            }
        }
    };
}

string_enum!(
    /// Where a job is in its life.
    JobState, "job state" {
        /// Waiting for a worker.
        Queued => "queued",
        /// Claimed by a worker (its lease may have expired).
        Running => "running",
        /// Its one result is recorded.
        Done => "done",
        /// Out of attempts (or a bad spec); `retry` queues it again.
        Failed => "failed",
        /// Cancelled by a user; `retry` queues it again.
        Cancelled => "cancelled",
    }
);

string_enum!(
    /// How a recorded result ended.
    ResultStatus, "result status" {
        /// The simulation reached t_end.
        Completed => "completed",
        /// The simulation ended on numerical trouble (the result says which and why).
        Numerical => "numerical",
    }
);

string_enum!(
    /// How an attempt ended.
    AttemptOutcome, "attempt outcome" {
        /// Still running (or its worker died and nobody has claimed the job since).
        Running => "running",
        /// Recorded the job's result.
        Done => "done",
        /// Failed with an error of the worker (not a numerical outcome).
        Failed => "failed",
        /// Gave the job back after a graceful stop (uses no attempt).
        Released => "released",
        /// Its lease expired and another claim took the job.
        Lost => "lost",
        /// The job was cancelled while it ran.
        Cancelled => "cancelled",
    }
);

/// A job to submit.
#[derive(Debug, Clone)]
pub struct NewJob {
    /// Content hash (identity).
    pub hash: String,
    /// Canonical spec (opaque).
    pub spec: String,
    /// Swept parameters.
    pub params: Vec<(String, f64)>,
    /// Simulated end time (for progress).
    pub t_end: f64,
}

/// A campaign to submit: its definition and run control.
#[derive(Debug, Clone)]
pub struct NewCampaign<'a> {
    /// Unique name.
    pub name: &'a str,
    /// The file it came from.
    pub file: &'a str,
    /// The file's text.
    pub definition: &'a str,
    /// Seconds between checkpoints.
    pub checkpoint_interval_s: f64,
    /// Simulated time between frames (0: none).
    pub snapshot_dt: f64,
    /// Whether its wall runs end once their label is decided (`run.stop_when = "decided"`).
    pub stop_when_decided: bool,
    /// Claim priority of its new jobs (higher first).
    pub priority: i64,
    /// Attempts each new job may use.
    pub max_attempts: i64,
    /// Redefine the campaign: its jobs become exactly these (the memberships of the others
    /// are dropped; their jobs, attempts and results stay, and queued ones that no
    /// campaign holds any more are cancelled).
    pub replace: bool,
}

/// What a submission did.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Submitted {
    /// Jobs new to the database.
    pub added: usize,
    /// Jobs already there (untouched).
    pub existing: usize,
    /// Jobs no longer in the campaign (only with `replace`).
    pub dropped: usize,
}

/// A campaign as stored: the file it came from and its text at the last submission.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StoredCampaign {
    /// The file.
    pub file: String,
    /// Its text.
    pub definition: String,
}

/// Who claims: recorded with the attempt.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Claimant<'a> {
    /// Worker name (host:pid:index).
    pub worker: &'a str,
    /// Host name.
    pub host: &'a str,
    /// Process id.
    pub pid: u32,
}

/// A claimed job.
#[derive(Debug, Clone, PartialEq)]
pub struct Claim {
    /// Job id.
    pub job: i64,
    /// Fencing token of this attempt.
    pub token: i64,
    /// Attempt id.
    pub attempt: i64,
    /// Attempt number (1-based, counted at claim).
    pub attempt_no: i64,
    /// The opaque spec.
    pub spec: String,
    /// Checkpoint interval of the job's campaign, seconds.
    pub checkpoint_interval_s: f64,
    /// Simulated time between frames (the smallest positive one of the job's campaigns;
    /// 0: none).
    pub snapshot_dt: f64,
    /// Whether the run may end once its label is decided: every campaign of the job asks
    /// for it (`run.stop_when = "decided"`) and the job was not extended (an extended run
    /// goes to its t_end).
    pub stop_when_decided: bool,
    /// Whether the job had any checkpoint when claimed (if not, there is nothing to resume
    /// from and no sample to truncate).
    pub checkpointed: bool,
    /// Seconds the claim took, from asking to the answer (tries again included): the
    /// store's part of the time between one job and the next.
    pub claim_s: f64,
}

/// A stored checkpoint, verified.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredCheckpoint {
    /// Id.
    pub id: i64,
    /// Simulated time.
    pub t: f64,
    /// Samples stored up to it.
    pub samples: i64,
    /// The data.
    pub data: Vec<u8>,
}

/// A new checkpoint: the resumable state at simulated time `t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NewCheckpoint<'a> {
    /// Simulated time.
    pub t: f64,
    /// Samples taken up to it (the next sample index).
    pub samples_total: i64,
    /// The opaque state.
    pub data: &'a [u8],
}

/// A sample row.
#[derive(Debug, Clone, PartialEq)]
pub struct SampleRow {
    /// Index in the series.
    pub idx: i64,
    /// Time.
    pub t: f64,
    /// The observables, one for each of [`crate::Store::sample_columns`] in its order
    /// (`None`: absent in this scene, or a NaN; both are NULL in the store).
    pub values: Vec<Option<f64>>,
    /// The observables no column holds, as a JSON object (`{}` when every one has a
    /// column, as for every sample settle writes today).
    pub extra: String,
    /// The frame taken at this sample, if any: node positions as little-endian f64
    /// (x, y, z of node 0, 1, ...). Stored in `frames`; `samples` reads leave it `None`.
    pub frame: Option<Vec<u8>>,
}

/// A stored frame, its checksum verified.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameRow {
    /// Index of the sample it was taken at.
    pub idx: i64,
    /// Time.
    pub t: f64,
    /// Node positions.
    pub positions: Vec<[f64; 3]>,
}

/// How an attempt ended: its provenance and the cost of the work it did.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct AttemptEnd {
    /// Provenance JSON (code version, host, threads, integrator settings).
    pub provenance: String,
    /// Wall seconds.
    pub wall_s: f64,
    /// CPU seconds.
    pub cpu_s: f64,
    /// Steps this attempt took.
    pub steps: i64,
    /// Steps this attempt rejected.
    pub rejected: i64,
    /// Velocity evaluations this attempt made.
    pub evals: i64,
}

/// The accepted result of a job.
#[derive(Debug, Clone, PartialEq)]
pub struct JobResult {
    /// Completed or numerical.
    pub status: ResultStatus,
    /// Kind of numerical outcome.
    pub kind: Option<String>,
    /// Reason.
    pub reason: Option<String>,
    /// Time reached.
    pub t_reached: f64,
    /// Summary JSON (opaque to the store).
    pub summary: String,
}

/// A label to store.
#[derive(Debug, Clone, PartialEq)]
pub struct NewLabel {
    /// Job id.
    pub job: i64,
    /// Classifier version.
    pub version: i64,
    /// The label.
    pub label: String,
    /// Metrics JSON.
    pub metrics: String,
}

/// Counts by state and the lost leases, for `settle status`.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Status {
    /// (state, count), for the states that have jobs.
    pub states: Vec<(JobState, i64)>,
    /// Running jobs.
    pub running: Vec<RunningJob>,
    /// Attempts whose lease was lost.
    pub lost: i64,
    /// Failures by cause: (cause, count).
    pub failures: Vec<(String, i64)>,
}

impl Status {
    /// Jobs in `state`.
    pub fn count(&self, state: JobState) -> i64 {
        self.states.iter().filter(|s| s.0 == state).map(|s| s.1).sum()
    }

    /// All jobs.
    pub fn total(&self) -> i64 {
        self.states.iter().map(|s| s.1).sum()
    }
}

/// A running job.
#[derive(Debug, Clone, Serialize)]
pub struct RunningJob {
    /// Job id.
    pub job: i64,
    /// Simulated time reached.
    pub progress_t: f64,
    /// End time.
    pub t_end: f64,
    /// Lease expiry.
    pub lease_expires: f64,
    /// Worker holding it.
    pub owner: String,
    /// When the current attempt started.
    pub started_at: f64,
    /// Simulated time it resumed from (0 for a fresh start).
    pub resumed_from_t: f64,
}

/// A recorded result with its job's spec and swept parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct ResultRow {
    /// Job id.
    pub job: i64,
    /// The job's opaque spec.
    pub spec: String,
    /// Swept parameters.
    pub params: Params,
    /// The result.
    pub result: JobResult,
}

/// A stored label with its job's swept parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelRow {
    /// Job id.
    pub job: i64,
    /// Swept parameters.
    pub params: Params,
    /// The label.
    pub label: String,
    /// Metrics JSON.
    pub metrics: String,
}

/// One attempt of a job.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AttemptRow {
    /// Attempt id.
    pub id: i64,
    /// Fencing token it held.
    pub token: i64,
    /// Worker name.
    pub worker: String,
    /// Host.
    pub host: String,
    /// Process id.
    pub pid: i64,
    /// Claimed at.
    pub started_at: f64,
    /// Last heartbeat.
    pub heartbeat_at: f64,
    /// Ended at.
    pub ended_at: Option<f64>,
    /// How it ended.
    pub outcome: AttemptOutcome,
    /// Its error, if it failed or was lost.
    pub error: Option<String>,
    /// Simulated time it resumed from.
    pub resumed_from_t: Option<f64>,
    /// Wall seconds.
    pub wall_s: Option<f64>,
    /// CPU seconds.
    pub cpu_s: Option<f64>,
    /// Steps it took.
    pub steps: Option<i64>,
    /// Steps it rejected.
    pub rejected: Option<i64>,
    /// Velocity evaluations it made.
    pub evals: Option<i64>,
    /// Provenance JSON.
    pub provenance: Option<String>,
}

/// A job that failed, with why.
#[derive(Debug, Clone, PartialEq)]
pub struct FailedJob {
    /// Job id.
    pub job: i64,
    /// Swept parameters.
    pub params: Params,
    /// Attempts used.
    pub attempts: i64,
    /// The last error.
    pub error: String,
}

/// A finished job that ended completed.
#[derive(Debug, Clone, PartialEq)]
pub struct CompletedJob {
    /// Job id.
    pub job: i64,
    /// Its spec (opaque).
    pub spec: String,
    /// Its t_end.
    pub t_end: f64,
    /// Whether it ended early, its label decided (`run.stop_when = "decided"`).
    pub decided: bool,
}

/// A job of a campaign in brief: what a report lists for it.
#[derive(Debug, Clone, PartialEq)]
pub struct JobBrief {
    /// Job id.
    pub id: i64,
    /// Its identity.
    pub hash: String,
    /// Its state.
    pub state: JobState,
    /// Simulated time reached.
    pub progress_t: f64,
    /// End time.
    pub t_end: f64,
    /// Attempts used.
    pub attempts: i64,
    /// Swept parameters.
    pub params: Params,
}

/// The reads of results and labels a store made (`Store::read_counts`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReadCounts {
    /// Calls of `Store::results`.
    pub results: u64,
    /// Result rows they returned.
    pub result_rows: u64,
    /// Calls of `Store::labels`.
    pub labels: u64,
    /// Label rows they returned.
    pub label_rows: u64,
}

/// What the store knows of its `samples` table: the observable columns (in table order)
/// and the statements that write and read them, built once at open from the schema (never
/// from a caller's text).
#[derive(Debug, Default)]
pub(crate) struct SampleColumns {
    pub(crate) names: Vec<String>,
    pub(crate) insert: String,
    pub(crate) select: String,
}

impl SampleColumns {
    pub(crate) fn new(names: Vec<String>) -> SampleColumns {
        let n = names.len();
        let list = names.join(", ");
        let params: Vec<String> = (6..6 + n).map(|i| format!("${i}")).collect();
        let updates: Vec<String> = names.iter().map(|c| format!(", {c} = excluded.{c}")).collect();
        let comma = if n == 0 { "" } else { ", " };
        SampleColumns {
            insert: format!(
                "INSERT INTO samples (job_id, idx, t, data, checksum{comma}{list}) VALUES ($1, $2, $3, $4, $5{comma}{})
                 ON CONFLICT (job_id, idx) DO UPDATE SET t = excluded.t, data = excluded.data, checksum = excluded.checksum{}",
                params.join(", "),
                updates.concat()
            ),
            select: format!("SELECT idx, t, data{comma}{list} FROM samples WHERE job_id = $1 ORDER BY idx"),
            names,
        }
    }
}

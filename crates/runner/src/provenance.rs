//! Where and how an attempt ran: host, CPU time, and the provenance JSON kept with it.

use serde::Serialize;

/// The host name, for provenance.
pub fn host() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|_| "unknown".into())
}

/// utime + stime, in seconds (clock ticks of 100 Hz), from a /proc stat file.
fn cpu_seconds_of(which: &str) -> f64 {
    std::fs::read_to_string(which)
        .ok()
        .and_then(|s| {
            let rest = s.rsplit_once(')')?.1.to_string();
            let f: Vec<&str> = rest.split_whitespace().collect();
            Some((f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?) / 100.0)
        })
        .unwrap_or(0.0)
}

/// CPU seconds of the whole process.
pub fn process_cpu_seconds() -> f64 {
    cpu_seconds_of("/proc/self/stat")
}

/// CPU seconds of the calling thread.
pub fn thread_cpu_seconds() -> f64 {
    cpu_seconds_of("/proc/thread-self/stat")
}

/// Which code runs: given by the binary (what the build and the executable say), kept
/// with every attempt.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct CodeIdentity {
    /// settle's version (the crate's).
    pub version: String,
    /// The git commit it was built from ("unknown" outside a git checkout).
    pub commit: String,
    /// Whether the checkout had changes not committed when it was built.
    pub dirty: bool,
    /// The compiler (`rustc --version`).
    pub rustc: String,
    /// SHA-256 of the executable that runs.
    pub binary_sha256: String,
}

/// The provenance JSON of an attempt.
#[derive(Debug, Clone, Serialize)]
pub struct Provenance {
    /// settle's version.
    pub code_version: String,
    /// The git commit of the build.
    pub commit: String,
    /// Whether its checkout had uncommitted changes.
    pub dirty: bool,
    /// The compiler.
    pub rustc: String,
    /// SHA-256 of the executable.
    pub binary_sha256: String,
    /// The instruction set the kernels chose on this CPU (`sheet_core::kernel_target`).
    pub cpu_features: &'static str,
    /// `MODEL_VERSION`.
    pub model_version: u32,
    /// Host.
    pub host: String,
    /// Threads of the velocity sums.
    pub threads: usize,
    /// Integrator.
    pub integrator: &'static str,
    /// Its tolerance (adaptive methods).
    pub tol: f64,
    /// The fixed step (NaN, written null, for adaptive methods).
    pub dt: f64,
    /// Kernel implementation (`fast` or `reference`).
    pub kernels: String,
    /// Simulated time the attempt resumed from.
    pub resumed_from_t: Option<f64>,
    /// Seconds spent in the store (checkpoints and set-up).
    pub db_s: f64,
    /// Seconds the claim of this attempt took (in the store).
    pub claim_s: f64,
    /// Seconds from asking for a job to its simulation starting: the claim, the resume
    /// point (newest checkpoint, samples truncated) and the set-up.
    pub start_s: f64,
    /// The batch system's id of the process (SLURM job and array task), if any.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub batch_job: Option<String>,
    /// What stopped a released attempt: the signal, in words (the walltime warning,
    /// SIGTERM of a preemption or cancel, an interrupt).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stopped_by: Option<&'static str>,
}

//! The study crate's errors.

/// What can go wrong reading a campaign or building a study.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    /// The store refused or failed a read or a write.
    #[error(transparent)]
    Queue(#[from] queue::QueueError),
    /// A stored record could not be decoded, or labelling failed.
    #[error(transparent)]
    Runner(#[from] runner::RunnerError),
    /// A stored label does not decode (an unknown phase, unreadable metrics).
    #[error("job {job}: {cause}")]
    Label {
        /// The job.
        job: i64,
        /// What is wrong.
        cause: String,
    },
    /// A scene could not be built or simulated.
    #[error(transparent)]
    Scene(#[from] sheet_core::SceneError),
    /// A study was asked for something its campaign cannot give.
    #[error("{0}")]
    Study(String),
}

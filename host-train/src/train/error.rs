//! Why training stopped.

use super::*;

/// Why training stopped.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// A config value out of range.
    #[error("train config field `{field}`: allowed {allowed}")]
    Config {
        /// Field.
        field: &'static str,
        /// Allowed values.
        allowed: &'static str,
    },
    /// The scenario is invalid.
    #[error(transparent)]
    Scenario(#[from] aerocharge_core::ScenarioError),
    /// A file could not be read or written.
    #[error("{path}: {message}")]
    Io {
        /// File.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The checkpoint is unreadable or from another version.
    #[error("{path}: not a readable checkpoint ({message})")]
    Checkpoint {
        /// File.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// Export or evaluation failed.
    #[error(transparent)]
    Export(#[from] crate::export::ExportError),
    /// The environment refused a step.
    #[error(transparent)]
    Eval(#[from] crate::evaluate::EvalError),
}

pub(super) fn io_err(path: &Path, e: impl std::fmt::Display) -> TrainError {
    TrainError::Io {
        path: path.to_owned(),
        message: e.to_string(),
    }
}

//! The crate's one error type.

use std::path::PathBuf;

/// Everything that can go wrong while preparing data, training or writing outputs.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TrainError {
    /// The world could not be read or rendered.
    #[error(transparent)]
    Env(#[from] sali_env::EnvError),
    /// A model could not be built, loaded or run.
    #[error(transparent)]
    Policy(#[from] sali_policy::PolicyError),
    /// An imagination model could not be built or run, or its data was malformed.
    #[error(transparent)]
    Imagine(#[from] sali_imagine::ImagineError),
    /// Guidance could not be splatted.
    #[error(transparent)]
    Projector(#[from] sali_projector::ProjectorError),
    /// Episodes or their split could not be loaded (e.g. a split the world has no episodes for).
    #[error(transparent)]
    Agent(#[from] sali_agent::AgentError),
    /// A navigation graph could not be read.
    #[error(transparent)]
    Eval(#[from] sali_eval::EvalError),
    /// An imagination model's weights directory is missing, malformed, or disagrees with its config or with the
    /// other models (names the model, and the file or key).
    #[error("{model} weights: {problem}")]
    ImagineWeights {
        /// The model directory (`inpaint`, `room-type`, `spade`, `waypoint`).
        model: &'static str,
        /// What is wrong.
        problem: crate::imagine_weights::WeightsProblem,
    },
    /// A tensor operation failed inside candle.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A JSON file (manifest, log) could not be parsed or written.
    #[error("{path}: {message}")]
    Json {
        /// The file.
        path: PathBuf,
        /// What the parser said.
        message: String,
    },
    /// A training or data configuration cannot be run (names the setting).
    #[error("config: {0}")]
    Config(String),
    /// A curves picture could not be drawn or encoded.
    #[error("{path}: drawing the curves: {message}")]
    Plot {
        /// The picture.
        path: PathBuf,
        /// What the drawing or encoding said.
        message: String,
    },
    /// The loss became NaN or infinite (names the step).
    #[error("step {step}: loss is {value}")]
    NonFinite {
        /// Training step.
        step: usize,
        /// The value.
        value: f32,
    },
}

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, TrainError>;

pub(crate) fn io_err(path: &std::path::Path, source: std::io::Error) -> TrainError {
    TrainError::Io { path: path.to_path_buf(), source }
}

//! `AgentError`: every way a run of the loop can be refused, naming the item.

use std::path::PathBuf;

use sali_env::EnvError;
use sali_eval::EvalError;
use sali_graph::GraphError;
use sali_policy::PolicyError;

/// Errors of `sali-agent`.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    /// An episode names a scan the world (connectivity or feature source) does not have.
    #[error("episode `{instr_id}`: unknown scan `{scan}`")]
    UnknownScan {
        /// The episode's instruction id (empty when not tied to an episode).
        instr_id: String,
        /// The scan.
        scan: String,
    },
    /// An episode or a feature request names a viewpoint its scan does not have.
    #[error("episode `{instr_id}`: scan `{scan}` has no viewpoint `{viewpoint}`")]
    UnknownViewpoint {
        /// The episode's instruction id (empty when not tied to an episode).
        instr_id: String,
        /// The scan.
        scan: String,
        /// The viewpoint.
        viewpoint: String,
    },
    /// View or object features of the wrong size.
    #[error("features of {scan}/{viewpoint}: {what} has {got} values, expected {expected}")]
    FeatureShape {
        /// The scan.
        scan: String,
        /// The viewpoint.
        viewpoint: String,
        /// Which features (`views`, `object 12`, ...).
        what: String,
        /// Values expected.
        expected: usize,
        /// Values given.
        got: usize,
    },
    /// A NaN or infinite value where the loop needs a number.
    #[error("{what} of `{item}` is not finite")]
    NonFinite {
        /// What was not finite.
        what: &'static str,
        /// Where.
        item: String,
    },
    /// A feedback mode that needs the goal got an episode without one.
    #[error("episode `{instr_id}`: feedback `{feedback}` needs a goal (an annotated path of at least two viewpoints)")]
    MissingGoal {
        /// The episode.
        instr_id: String,
        /// The feedback mode.
        feedback: &'static str,
    },
    /// A world folder has no episodes for the requested split and task.
    #[error("{path}: no {task} episodes for split `{split}`")]
    NoEpisodes {
        /// The annotation file looked for.
        path: PathBuf,
        /// The split.
        split: String,
        /// `r2r` or `reverie`.
        task: &'static str,
    },
    /// A configuration the loop cannot run (zero batch, imagination asked but not plugged in, ...).
    #[error("agent config: {0}")]
    Config(String),
    /// The model and the inputs disagree (a head the task needs is missing, a logit row of the wrong size).
    #[error("model output `{what}`: {reason}")]
    ModelOutput {
        /// Which output.
        what: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// A recorded scene contradicts the loop (parity replay).
    #[error("scene item `{item}`: {reason}")]
    Scene {
        /// The item (`batch.steps[2].obs[1].viewpoint`, ...).
        item: String,
        /// What is wrong.
        reason: String,
    },
    /// A file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A JSON file could not be parsed.
    #[error("{path}: {message}")]
    Json {
        /// The file.
        path: PathBuf,
        /// What serde said.
        message: String,
    },
    /// From the simulator or the world.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// A DUET HDF5 feature file (boxed: it names file, dataset and shapes, and errors stay small).
    #[error(transparent)]
    Hdf5(Box<crate::hdf5_features::Hdf5FeatureError>),
    /// From the memory.
    #[error(transparent)]
    Graph(#[from] GraphError),
    /// From the policy.
    #[error(transparent)]
    Policy(#[from] PolicyError),
    /// From the evaluators' readers.
    #[error(transparent)]
    Eval(#[from] EvalError),
    /// From a candle tensor operation.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
}

/// Result alias of this crate.
pub type Result<T, E = AgentError> = std::result::Result<T, E>;

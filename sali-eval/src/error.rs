//! The one error type of `sali-eval`.

use std::path::PathBuf;

/// Everything that can go wrong while loading data or scoring a submission.
///
/// Every variant names the item at fault (file, instruction id, viewpoint) so that a user can fix the input without a
/// debugger. The evaluators we reproduce abort on the first of these; so do we, in the same order.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EvalError {
    /// A file or directory could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A file is not valid JSON, or not of the expected schema.
    #[error("{path}:{line}:{column}: {message}")]
    Json { path: PathBuf, line: usize, column: usize, message: String },
    /// A file parsed but its content breaks an invariant of its format.
    #[error("{path}: {message}")]
    Format { path: PathBuf, message: String },
    /// A scan named by the annotations has no connectivity file.
    #[error("unknown scan {scan}: no {scan}_connectivity.json in the connectivity directory")]
    UnknownScan { scan: String },
    /// A submitted instruction id is not in the annotations (DUET protocol: DUET raises `KeyError`).
    #[error("instruction {instr_id}: not in the annotations")]
    UnknownInstruction { instr_id: String },
    /// Instruction ids the official evaluator expects are missing from the submission.
    #[error("trajectories not provided for {count} instruction ids (first: {})", first.join(", "))]
    MissingInstructions { count: usize, first: Vec<String> },
    /// A trajectory has no viewpoint at all.
    #[error("instruction {instr_id}: empty trajectory")]
    EmptyTrajectory { instr_id: String },
    /// A trajectory does not begin at the annotated start viewpoint.
    #[error("instruction {instr_id}: trajectory starts at {found}, but the episode starts at {expected}")]
    StartMismatch { instr_id: String, expected: String, found: String },
    /// A trajectory names a viewpoint that is not a node of the scan's navigation graph.
    #[error("instruction {instr_id}: viewpoint {viewpoint} is not a node of the navigation graph of scan {scan}")]
    UnknownViewpoint { instr_id: String, scan: String, viewpoint: String },
    /// Consecutive trajectory viewpoints that the navigation graph does not join (official R2R protocol).
    #[error(
        "instruction {instr_id}: the trajectory moves from {from} to {to} but the navigation graph of scan {scan} \
         has no edge between them (use --allow-jumps to charge the graph distance instead)"
    )]
    NoEdge { instr_id: String, scan: String, from: String, to: String },
    /// The official REVERIE evaluator needs `predObjId` in every scored item.
    #[error("instruction {instr_id}: no predObjId (or pred_objid) in the submission item")]
    MissingObjectPrediction { instr_id: String },
    /// An episode that cannot be scored: no goal (test split) or a start equal to its goal (SPL would divide by zero).
    #[error("instruction {instr_id}: {message}")]
    Unscorable { instr_id: String, message: String },
    /// The annotations hold no instruction that the protocol can score.
    #[error("nothing to score: no instruction of the annotations was selected")]
    NothingToScore,
    /// A REVERIE target object is visible from no viewpoint of its scan.
    #[error("instruction {instr_id}: object {obj_id} of scan {scan} is visible from no viewpoint in the bboxes file")]
    InvisibleObject { instr_id: String, scan: String, obj_id: String },
    /// Two runs compared item by item do not cover the same instructions, or the comparison is ill-posed.
    #[error("paired comparison: {message}")]
    Pairing { message: String },
}

/// `Result` with [`EvalError`].
pub type Result<T, E = EvalError> = std::result::Result<T, E>;

impl EvalError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io { path: path.into(), source }
    }

    pub(crate) fn json(path: impl Into<PathBuf>, err: &serde_json::Error) -> Self {
        // serde_json appends " at line L column C" to its message; we print the position in front instead.
        let message = err.to_string();
        let message = match message.rfind(" at line ") {
            Some(i) => message[..i].to_owned(),
            None => message,
        };
        Self::Json { path: path.into(), line: err.line(), column: err.column(), message }
    }
}

/// Read a whole file, naming it on failure.
pub(crate) fn read_file(path: &std::path::Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| EvalError::io(path, e))
}

/// Parse JSON from bytes read from `path`, naming the file and position on failure.
pub(crate) fn parse_json<'a, T: serde::Deserialize<'a>>(path: &std::path::Path, bytes: &'a [u8]) -> Result<T> {
    serde_json::from_slice(bytes).map_err(|e| EvalError::json(path, &e))
}

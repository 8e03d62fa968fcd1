//! R2R and REVERIE evaluation that reproduces the official and DUET evaluators exactly, fast, with clear errors.
//!
//! `sali-eval` reads Matterport3D connectivity graphs, R2R/REVERIE annotations, REVERIE object visibility
//! (`BBoxes.json`) and submissions (standard or DUET segment form), and computes NE, TL, SR, SPL, OSR, nDTW, SDTW,
//! CLS, RGS and RGSPL under two [`Protocol`]s:
//!
//! * [`Protocol::Official`] — Matterport3DSimulator `tasks/R2R/eval.py` and REVERIE `eval_release.py`;
//! * [`Protocol::Duet`] — VLN-DUET's `eval_metrics`.
//!
//! Each reproduces its evaluator's numbers, id rules and refusals (to floating-point identity where the Python code
//! is deterministic: numpy's pairwise sums and networkx's Dijkstra direction are mimicked). Shortest paths are computed
//! only from the viewpoints a submission needs, scans in parallel. It does no IO beyond reading the files it is given,
//! depends on no ML crate, and never panics on bad input: every refusal is an [`EvalError`] that names the
//! instruction, viewpoint or file position.
//!
//! ```no_run
//! use std::path::Path;
//! use sali_eval::{Annotations, Connectivity, EvalConfig, Evaluator, Submission, SubmissionFormat};
//!
//! let annotations = Annotations::load_r2r(&[Path::new("R2R_val_unseen.json")])?;
//! let connectivity = Connectivity::load(Path::new("connectivity"), &annotations.scans())?;
//! let submission = Submission::load(Path::new("submit_val_unseen.json"), SubmissionFormat::Auto)?;
//! let report = Evaluator::new(&connectivity, &annotations, None).evaluate(&submission, &EvalConfig::default())?;
//! println!("SR {:.2} SPL {:.2}", 100.0 * report.summary.sr, 100.0 * report.summary.spl);
//! # Ok::<(), sali_eval::EvalError>(())
//! ```

pub mod annotations;
pub mod bootstrap;
pub mod connectivity;
mod error;
mod fast_submission;
pub mod inputs;
mod json_cursor;
pub mod metrics;
pub mod numpy;
pub mod report;
pub mod submission;
pub mod subsets;

pub use annotations::{
    Annotations, BBoxObject, BBoxesFile, Instruction, ObjectVisibility, R2rEpisode, ReverieEpisode, Task,
};
pub use connectivity::{Connectivity, NodeIndex, ScanGraph, ViewpointRecord};
pub use error::{EvalError, Result};
pub use inputs::{EvalFiles, EvalInputs};
pub use metrics::{ERROR_MARGIN, EvalConfig, Evaluator, ItemScore, Protocol, Report, Summary, Warning};
pub use submission::{Prediction, Submission, SubmissionFormat, SubmissionItem};

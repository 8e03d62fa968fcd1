//! Loading everything one evaluation needs, with the independent files read in parallel.

use std::path::{Path, PathBuf};

use crate::annotations::{Annotations, ObjectVisibility, Task};
use crate::connectivity::Connectivity;
use crate::error::Result;
use crate::metrics::{EvalConfig, Evaluator, Report};
use crate::submission::{Submission, SubmissionFormat};

/// The files of one evaluation.
#[derive(Debug, Clone)]
pub struct EvalFiles {
    /// Which annotations these are.
    pub task: Task,
    /// Directory of `<scan>_connectivity.json` files.
    pub connectivity: PathBuf,
    /// Annotation files (their instructions are joined).
    pub annotations: Vec<PathBuf>,
    /// The submission.
    pub submission: PathBuf,
    /// How to read the submission.
    pub format: SubmissionFormat,
    /// REVERIE object visibility (`BBoxes.json`); required for [`Task::Reverie`].
    pub bboxes: Option<PathBuf>,
}

/// Everything loaded.
#[derive(Debug, Clone)]
pub struct EvalInputs {
    /// Ground truth.
    pub annotations: Annotations,
    /// Graphs of the annotations' scans.
    pub connectivity: Connectivity,
    /// REVERIE object visibility.
    pub visibility: Option<ObjectVisibility>,
    /// The agent's output.
    pub submission: Submission,
}

impl EvalInputs {
    /// Read the files: the submission and the bboxes in parallel with the annotations and then their scans' graphs.
    /// Errors are those of the individual loaders; when several files are bad, the annotations' error is reported.
    pub fn load(files: &EvalFiles) -> Result<Self> {
        let paths: Vec<&Path> = files.annotations.iter().map(PathBuf::as_path).collect();
        let (ground_truth, (submission, visibility)) = rayon::join(
            || -> Result<(Annotations, Connectivity)> {
                let annotations = match files.task {
                    Task::R2r => Annotations::load_r2r(&paths)?,
                    Task::Reverie => Annotations::load_reverie(&paths)?,
                };
                let connectivity = Connectivity::load(&files.connectivity, &annotations.scans())?;
                Ok((annotations, connectivity))
            },
            || {
                rayon::join(
                    || Submission::load(&files.submission, files.format),
                    || files.bboxes.as_deref().map(ObjectVisibility::load).transpose(),
                )
            },
        );
        let (annotations, connectivity) = ground_truth?;
        Ok(Self { annotations, connectivity, visibility: visibility?, submission: submission? })
    }

    /// Score the loaded submission.
    pub fn evaluate(&self, config: &EvalConfig) -> Result<Report> {
        Evaluator::new(&self.connectivity, &self.annotations, self.visibility.as_ref())
            .evaluate(&self.submission, config)
    }
}

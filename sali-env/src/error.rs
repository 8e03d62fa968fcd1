//! The crate's one error type.

use std::path::{Path, PathBuf};

/// Everything that can go wrong in `sali-env`; each variant names the item at fault.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EnvError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A JSON file is not valid JSON or does not have the expected schema.
    #[error("{path}:{line}:{column}: {message}")]
    Json {
        /// The file.
        path: PathBuf,
        /// 1-based line of the error.
        line: usize,
        /// 1-based column of the error.
        column: usize,
        /// What serde_json said.
        message: String,
    },
    /// A house description parses but is not a valid scene (degenerate room, NaN, dangling reference, ...).
    #[error("house {scan}: {message}")]
    InvalidHouse {
        /// Scan id of the house.
        scan: String,
        /// What is wrong.
        message: String,
    },
    /// A scan id that the simulator or observation source does not know.
    #[error("unknown scan {scan}")]
    UnknownScan {
        /// The scan id.
        scan: String,
    },
    /// A viewpoint id that is not a node of its scan's graph.
    #[error("scan {scan}: unknown viewpoint {viewpoint}")]
    UnknownViewpoint {
        /// The scan id.
        scan: String,
        /// The viewpoint id.
        viewpoint: String,
    },
    /// A connectivity file MatterSim's rule cannot read (rows of the wrong length, a repeated id).
    #[error("scan {scan}: {message}")]
    InvalidScanGraph {
        /// The scan id.
        scan: String,
        /// What is wrong.
        message: String,
    },
    /// A step to a viewpoint that is not adjacent to the current one.
    #[error("scan {scan}: viewpoint {to} is not adjacent to {from}")]
    NotAdjacent {
        /// The scan id.
        scan: String,
        /// The current viewpoint.
        from: String,
        /// The requested viewpoint.
        to: String,
    },
    /// `step` or `observation` was called before `new_episode`.
    #[error("no episode: call new_episode first")]
    NoEpisode,
    /// A configuration value is out of range (zero resolution, non-finite heading, ...).
    #[error("invalid configuration: {message}")]
    InvalidConfig {
        /// What is wrong.
        message: String,
    },
    /// An image file is unreadable, of the wrong pixel format or of the wrong size.
    #[error("{path}: {message}")]
    Image {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The generator could not build a valid house from a seed (for example no connected graph).
    #[error("generating house {scan}: {message}")]
    Generation {
        /// Scan id being generated.
        scan: String,
        /// What failed.
        message: String,
    },
    /// Reading official formats through `sali-eval` failed.
    #[error(transparent)]
    Eval(#[from] sali_eval::EvalError),
}

/// Result with [`EnvError`].
pub type Result<T, E = EnvError> = std::result::Result<T, E>;

impl EnvError {
    /// An IO error on `path`.
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        EnvError::Io { path: path.to_owned(), source }
    }

    /// A JSON error on `path`.
    pub fn json(path: &Path, err: &serde_json::Error) -> Self {
        EnvError::Json { path: path.to_owned(), line: err.line(), column: err.column(), message: err.to_string() }
    }

    /// An invalid configuration.
    pub fn config(message: impl Into<String>) -> Self {
        EnvError::InvalidConfig { message: message.into() }
    }
}

/// Read a whole file.
pub(crate) fn read_file(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| EnvError::io(path, e))
}

/// Write a whole file, creating its directory; atomically (see [`write_atomically`]).
pub(crate) fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomically(path, |w| w.write_all(bytes))
}

/// Write `path` through a temporary file in the same directory, renamed over it once `write` has succeeded, so
/// that a failed or interrupted write leaves the previous file whole (and no temporary behind on failure). Creates
/// the directory.
pub fn write_atomically(path: &Path, write: impl FnOnce(&mut dyn std::io::Write) -> std::io::Result<()>) -> Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    std::fs::create_dir_all(dir).map_err(|e| EnvError::io(dir, e))?;
    sali_io::write_atomically(path, write).map_err(|e| EnvError::io(path, e))
}

//! The crate's one error type.

use std::path::PathBuf;

/// Everything that can go wrong while loading or running the policy.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PolicyError {
    /// A file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A safetensors file is malformed (bad header, truncated data).
    #[error("{path}: not a valid safetensors file: {message}")]
    Safetensors {
        /// The file.
        path: PathBuf,
        /// What the parser said.
        message: String,
    },
    /// A PyTorch checkpoint could not be read or has an unexpected layout.
    #[error("{path}: checkpoint: {message}")]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A `config.json` could not be parsed or holds a value this port does not support.
    #[error("config: {0}")]
    Config(String),
    /// The model needs a weight the file does not have.
    #[error("missing weight `{key}`")]
    MissingWeight {
        /// Full key, DUET's name.
        key: String,
    },
    /// A weight has the wrong shape.
    #[error("weight `{key}`: expected shape {expected:?}, found {found:?}")]
    WeightShape {
        /// Full key.
        key: String,
        /// Shape the config implies.
        expected: Vec<usize>,
        /// Shape in the file.
        found: Vec<usize>,
    },
    /// A weight has the wrong dtype (the port runs f32, as DUET).
    #[error("weight `{key}`: expected dtype {expected}, found {found}")]
    WeightDtype {
        /// Full key.
        key: String,
        /// Dtype the model needs.
        expected: String,
        /// Dtype in the file.
        found: String,
    },
    /// The file holds weights the model does not use (a wrong config, or another model).
    #[error("{count} unused weight(s), first `{first}`")]
    UnusedWeights {
        /// How many keys were not consumed.
        count: usize,
        /// The first of them in sorted order.
        first: String,
    },
    /// A model input has the wrong shape, dtype or value.
    #[error("input `{name}`: {message}")]
    Input {
        /// DUET's name of the input.
        name: String,
        /// What is wrong.
        message: String,
    },
    /// A tensor a reference folder should hold is absent.
    #[error("{path}: no tensor `{name}`")]
    MissingTensor {
        /// The file.
        path: PathBuf,
        /// The tensor name.
        name: String,
    },
    /// A feature file is well-formed safetensors but not a valid feature file (layout, index, offsets).
    #[error("{path}: not a valid feature file: {message}")]
    FeatureFile {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// Features have another width than the model needs.
    #[error("{path}: features are {found} wide, expected {expected}")]
    FeatureSize {
        /// The file.
        path: PathBuf,
        /// Width the caller needs (the policy's `image_feat_size`).
        expected: usize,
        /// Width in the file.
        found: usize,
    },
    /// A feature file has no row for a viewpoint.
    #[error("{path}: no features for scan {scan} viewpoint {viewpoint}")]
    UnknownViewpoint {
        /// The file.
        path: PathBuf,
        /// Scan id.
        scan: String,
        /// Viewpoint id.
        viewpoint: String,
    },
    /// The tokenizer could not be built or failed on a text.
    #[error("tokenizer: {0}")]
    Tokenizer(String),
    /// A tensor operation failed inside candle.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
}

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, PolicyError>;

pub(crate) fn input_err(name: &str, message: impl Into<String>) -> PolicyError {
    PolicyError::Input { name: name.to_string(), message: message.into() }
}

//! The fallback reader: serde_json over the fields the graph reads, for files the fast reader declines.
//!
//! It runs only on unusual files (string escapes, unknown keys, missing `visible` or `height`, or invalid JSON), so
//! it needs no speed: plain serde, which reports any error with its line and column.

use std::path::Path;

use serde::Deserialize;

use super::records::GraphRecord;
use crate::error::{Result, parse_json};

/// One record as the fallback reads it; other keys are ignored.
#[derive(Debug, Deserialize)]
pub(super) struct SerdeRecord {
    pub(super) image_id: String,
    pub(super) pose: [f64; 16],
    pub(super) included: bool,
    pub(super) unobstructed: Vec<bool>,
}

impl SerdeRecord {
    pub(super) fn as_graph_record(&self) -> GraphRecord<'_> {
        GraphRecord {
            image_id: &self.image_id,
            pose: self.pose,
            included: self.included,
            unobstructed: &self.unobstructed,
        }
    }
}

/// Parse `bytes` (`path` names the file in errors).
pub(super) fn serde_records(path: &Path, bytes: &[u8]) -> Result<Vec<SerdeRecord>> {
    parse_json(path, bytes)
}

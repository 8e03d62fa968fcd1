//! The records of a connectivity file: every field of Matterport's schema, and the view the graph builder reads.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Result, parse_json, read_file};

/// One viewpoint of a connectivity file, with every field of Matterport's schema.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ViewpointRecord {
    /// Viewpoint id (the Matterport skybox prefix).
    pub image_id: String,
    /// Row-major 4×4 camera-to-world pose, z up, metres.
    pub pose: [f64; 16],
    /// Whether the simulator uses this viewpoint.
    pub included: bool,
    /// Which viewpoints can be seen from this one (unused by the evaluators).
    pub visible: Vec<bool>,
    /// Which viewpoints can be walked to from this one.
    pub unobstructed: Vec<bool>,
    /// Camera height above the floor in metres (unused by the evaluators).
    pub height: f64,
}

impl ViewpointRecord {
    /// Position in the world frame: the translation column of `pose`.
    pub fn position(&self) -> [f64; 3] {
        position_in_world(&self.pose)
    }
}

/// The translation column of a row-major 4×4 pose.
fn position_in_world(pose: &[f64; 16]) -> [f64; 3] {
    [pose[3], pose[7], pose[11]]
}

/// What the graph builder reads of one viewpoint, borrowed from whichever reader parsed the file.
#[derive(Debug, Clone, Copy)]
pub(super) struct GraphRecord<'a> {
    pub(super) image_id: &'a str,
    pub(super) pose: [f64; 16],
    pub(super) included: bool,
    pub(super) unobstructed: &'a [bool],
}

impl GraphRecord<'_> {
    /// Position in the world frame: the translation column of `pose`.
    pub(super) fn position(&self) -> [f64; 3] {
        position_in_world(&self.pose)
    }
}

impl<'a> From<&'a ViewpointRecord> for GraphRecord<'a> {
    fn from(r: &'a ViewpointRecord) -> Self {
        GraphRecord { image_id: &r.image_id, pose: r.pose, included: r.included, unobstructed: &r.unobstructed }
    }
}

/// What the graph loader reads of one record: `(image_id, pose, included, unobstructed)`.
pub type LeanFields = (String, [f64; 16], bool, Vec<bool>);

/// Read a connectivity file with every field (for tools that rewrite or inspect it).
pub fn read_records(path: &Path) -> Result<Vec<ViewpointRecord>> {
    let bytes = read_file(path)?;
    parse_json(path, &bytes)
}

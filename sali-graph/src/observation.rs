//! What the agent hands the memory at each step: where it is, what it can reach, its panorama tokens.

use serde::{Deserialize, Serialize};

use crate::error::{GraphError, Result};

/// A navigable candidate of the current viewpoint, in the simulator's candidate order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Candidate {
    /// Viewpoint id of the candidate.
    pub viewpoint_id: String,
    /// Its position in the Matterport world frame (metres, z up).
    pub position_in_world: [f64; 3],
}

/// One observation of the agent (DUET's `ob` fields that the graph reads).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// Current viewpoint id.
    pub viewpoint: String,
    /// Current position in the world frame.
    pub position_in_world: [f64; 3],
    /// Camera heading in radians (from +y, turning right), as the simulator reports it.
    pub heading: f64,
    /// Camera elevation in radians (positive up).
    pub elevation: f64,
    /// Navigable candidates in the simulator's order; row `j` of the panorama tokens is candidate `j`.
    pub candidates: Vec<Candidate>,
}

impl Observation {
    /// Checks finiteness, self-candidates and duplicate candidates.
    pub fn validate(&self) -> Result<()> {
        let finite3 = |p: &[f64; 3]| p.iter().all(|v| v.is_finite());
        if !finite3(&self.position_in_world) {
            return Err(GraphError::NonFinite { what: "position", item: self.viewpoint.clone() });
        }
        if !self.heading.is_finite() || !self.elevation.is_finite() {
            return Err(GraphError::NonFinite { what: "heading/elevation", item: self.viewpoint.clone() });
        }
        for (j, cand) in self.candidates.iter().enumerate() {
            if cand.viewpoint_id == self.viewpoint {
                return Err(GraphError::SelfCandidate { viewpoint: self.viewpoint.clone() });
            }
            if !finite3(&cand.position_in_world) {
                return Err(GraphError::NonFinite { what: "candidate position", item: cand.viewpoint_id.clone() });
            }
            if self.candidates[..j].iter().any(|c| c.viewpoint_id == cand.viewpoint_id) {
                return Err(GraphError::DuplicateCandidate {
                    viewpoint: self.viewpoint.clone(),
                    candidate: cand.viewpoint_id.clone(),
                });
            }
        }
        Ok(())
    }
}

/// The panorama encoder's output at the current viewpoint (DUET's `pano_embeds` row of one sample).
///
/// Token order is DUET's: the navigable candidates first (row `j` = candidate `j`), then the other
/// views, then objects (REVERIE). Rows past `view_lens + obj_lens` are padding and are ignored.
#[derive(Debug, Clone, Copy)]
pub struct PanoramaTokens<'a> {
    /// `rows x dim` values, row-major.
    pub embeds: &'a [f32],
    /// Embedding size `D`.
    pub dim: usize,
    /// Number of view tokens (`n_cand + 36 - #distinct candidate pointIds`).
    pub view_lens: usize,
    /// Number of object tokens (0 for R2R).
    pub obj_lens: usize,
}

impl PanoramaTokens<'_> {
    /// Valid tokens: views then objects (DUET's `pano_masks` sum).
    pub fn valid_len(&self) -> usize {
        self.view_lens + self.obj_lens
    }

    /// Row `j` of the embeddings.
    pub fn row(&self, j: usize) -> &[f32] {
        &self.embeds[j * self.dim..(j + 1) * self.dim]
    }

    /// Checks sizes against the observation and that valid rows are finite.
    pub fn validate(&self, obs: &Observation) -> Result<()> {
        let bad = |reason: String| GraphError::BadPanorama { viewpoint: obs.viewpoint.clone(), reason };
        if self.dim == 0 {
            return Err(bad("embedding size is 0".into()));
        }
        if !self.embeds.len().is_multiple_of(self.dim) {
            return Err(bad(format!("{} values is not a whole number of {}-wide rows", self.embeds.len(), self.dim)));
        }
        let rows = self.embeds.len() / self.dim;
        if self.valid_len() == 0 {
            return Err(bad("no valid token (view_lens + obj_lens = 0)".into()));
        }
        if self.valid_len() > rows {
            return Err(bad(format!("view_lens + obj_lens = {} exceeds the {rows} rows given", self.valid_len())));
        }
        if obs.candidates.len() > self.view_lens {
            return Err(bad(format!("{} candidates but only {} view tokens", obs.candidates.len(), self.view_lens)));
        }
        if self.embeds[..self.valid_len() * self.dim].iter().any(|v| !v.is_finite()) {
            return Err(GraphError::NonFinite { what: "panorama embedding", item: obs.viewpoint.clone() });
        }
        Ok(())
    }
}

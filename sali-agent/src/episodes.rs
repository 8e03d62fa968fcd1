//! The episodes the loop runs: one instruction each, with its start, and its goal when annotated.

use std::path::Path;

use sali_eval::{R2rEpisode, ReverieEpisode};
use serde::{Deserialize, Serialize};

use crate::error::{AgentError, Result};

/// The task of a run: which annotations, and whether objects are predicted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TaskKind {
    /// Room-to-Room.
    R2r,
    /// REVERIE: also name the target object at the stop node (`predObjId`).
    Reverie,
}

impl TaskKind {
    /// `r2r` / `reverie`.
    pub fn name(self) -> &'static str {
        match self {
            TaskKind::R2r => "r2r",
            TaskKind::Reverie => "reverie",
        }
    }
}

/// One instruction to follow.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    /// `{path_id}_{k}` (R2R) or `{path_id}_{objId}_{k}` (REVERIE), the evaluators' ids.
    pub instr_id: String,
    /// Scan id.
    pub scan: String,
    /// Start viewpoint.
    pub start: String,
    /// Start heading, radians.
    pub heading: f64,
    /// The instruction text.
    pub instruction: String,
    /// The annotated path (start first); the goal is its last viewpoint. One viewpoint (released test splits)
    /// means no goal.
    pub path: Vec<String>,
    /// REVERIE target object id.
    pub obj_id: Option<String>,
}

impl Episode {
    /// The goal viewpoint, when the path has one beyond the start.
    pub fn goal(&self) -> Option<&str> {
        if self.path.len() > 1 { self.path.last().map(String::as_str) } else { None }
    }
}

/// R2R episodes, one per instruction, under the official evaluator's ids (`{path_id}_{k}`, k < 3).
pub fn r2r_episodes(episodes: &[R2rEpisode]) -> Vec<Episode> {
    let mut out = Vec::new();
    for ep in episodes {
        let Some(start) = ep.path.first() else { continue };
        for (k, text) in ep.instructions.iter().enumerate().take(3) {
            out.push(Episode {
                instr_id: format!("{}_{k}", ep.path_id),
                scan: ep.scan.clone(),
                start: start.clone(),
                heading: ep.heading,
                instruction: text.clone(),
                path: ep.path.clone(),
                obj_id: None,
            });
        }
    }
    out
}

/// REVERIE episodes, one per instruction (`{id}_{k}`); released test files name no target object (`obj_id`
/// `None`), and the agent still names the one it stops at.
pub fn reverie_episodes(episodes: &[ReverieEpisode]) -> Vec<Episode> {
    let mut out = Vec::new();
    for ep in episodes {
        let Some(start) = ep.path.first() else { continue };
        for (k, text) in ep.instructions.iter().enumerate() {
            out.push(Episode {
                instr_id: format!("{}_{k}", ep.id),
                scan: ep.scan.clone(),
                start: start.clone(),
                heading: ep.heading,
                instruction: text.clone(),
                path: ep.path.clone(),
                obj_id: ep.obj_id.map(|o| o.to_string()),
            });
        }
    }
    out
}

/// The annotation file of a split in a world folder (`r2r/R2R_<split>.json`, `reverie/REVERIE_<split>.json`).
pub fn annotation_path(world: &Path, task: TaskKind, split: &str) -> std::path::PathBuf {
    match task {
        TaskKind::R2r => world.join("r2r").join(format!("R2R_{split}.json")),
        TaskKind::Reverie => world.join("reverie").join(format!("REVERIE_{split}.json")),
    }
}

/// The annotations a split is scored against: [`annotation_path`], except for `test` where the world keeps its
/// evaluation-server copy with goals (`sali_env::TEST_GOALS_DIR`; the released test file has none).
pub fn scoring_annotation_path(world: &Path, task: TaskKind, split: &str) -> std::path::PathBuf {
    let released = annotation_path(world, task, split);
    if split == "test"
        && let Some(name) = released.file_name()
    {
        let goals = world.join(sali_env::TEST_GOALS_DIR).join(name);
        if goals.is_file() {
            return goals;
        }
    }
    released
}

/// The episodes of a split of a world folder; [`AgentError::NoEpisodes`] when the file is absent or empty.
pub fn load_episodes(world: &Path, task: TaskKind, split: &str) -> Result<Vec<Episode>> {
    let path = annotation_path(world, task, split);
    let none = || AgentError::NoEpisodes { path: path.clone(), split: split.into(), task: task.name() };
    if !path.is_file() {
        return Err(none());
    }
    let bytes = std::fs::read(&path).map_err(|source| AgentError::Io { path: path.clone(), source })?;
    let json = |e: serde_json::Error| AgentError::Json { path: path.clone(), message: e.to_string() };
    let episodes = match task {
        TaskKind::R2r => r2r_episodes(&serde_json::from_slice::<Vec<R2rEpisode>>(&bytes).map_err(json)?),
        TaskKind::Reverie => reverie_episodes(&serde_json::from_slice::<Vec<ReverieEpisode>>(&bytes).map_err(json)?),
    };
    if episodes.is_empty() {
        return Err(none());
    }
    Ok(episodes)
}

//! The real loop end to end: episodes in batches over the simulator, the memory and the policy; results as
//! sali-eval submissions.

use std::sync::Arc;

use sali_env::{ObservationSource, heading_between};
use sali_eval::{Connectivity, SubmissionItem};
use sali_graph::{ExportConfig, MemoryConfig};
use sali_policy::BertTokenizer;
use serde::{Deserialize, Serialize};

use crate::episodes::Episode;
use crate::error::{AgentError, Result};
use crate::features::FeatureSource;
use crate::imagine::{ImaginationParts, MemoryMode, TreeImagination};
use crate::navigator::ModelNavigator;
use crate::policy::Policy;
use crate::rollout::{EndRule, EpisodeRecord, RealityOnly, RolloutConfig, run_rollout};
use crate::rules::{Feedback, FeedbackRule, Goal};
use crate::world::SimWorld;

/// Settings of an [`Agent`] run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AgentConfig {
    /// Episodes stepped together.
    pub batch_size: usize,
    /// DUET's `max_action_len`.
    pub max_action_len: usize,
    /// How actions are chosen.
    pub feedback: Feedback,
    /// Where a stopped episode ends up.
    pub end: EndRule,
    /// The memory's settings.
    pub memory: MemoryConfig,
    /// Which memory: reality only, imagination only, or hybrid (M, K and the switches are the tree's config in
    /// [`Agent::imagination`]; N̄ is `memory.pruning.max_imagined`).
    pub memory_mode: MemoryMode,
    /// Memory snapshots in the step records (`None`: none).
    pub snapshots: Option<ExportConfig>,
}

impl Default for AgentConfig {
    /// DUET's evaluation: batch 8, 15 actions, argmax, stop at the best stop probability, reality only.
    fn default() -> Self {
        Self {
            batch_size: 8,
            max_action_len: 15,
            feedback: Feedback::Argmax,
            end: EndRule::BestStopProbability,
            memory: MemoryConfig::default(),
            memory_mode: MemoryMode::Reality,
            snapshots: None,
        }
    }
}

/// One finished episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeResult {
    /// The evaluators' instruction id.
    pub instr_id: String,
    /// Scan id.
    pub scan: String,
    /// Start heading (the first trajectory entry's).
    pub heading: f64,
    /// What the driver recorded.
    pub record: EpisodeRecord,
}

/// The navigation agent: a policy, its tokenizer, view features, the world's graphs and observations, and (SALI)
/// the imagination models.
pub struct Agent<'a> {
    /// The policy (DUET, or SALI for an imagination or hybrid memory).
    pub model: Policy<'a>,
    /// The instruction tokenizer.
    pub tokenizer: &'a BertTokenizer,
    /// View (and object) features.
    pub features: &'a dyn FeatureSource,
    /// The scans' navigation graphs.
    pub connectivity: &'a Connectivity,
    /// The simulators' panoramas (read by imagination); `None` for a run on precomputed features alone (real
    /// Matterport connectivity without images), where asking for a panorama is an error.
    pub source: Option<Arc<dyn ObservationSource>>,
    /// The imagination models (needed unless the memory is reality only).
    pub imagination: Option<ImaginationParts<'a>>,
    /// Settings.
    pub config: AgentConfig,
}

impl std::fmt::Debug for Agent<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Agent").field("config", &self.config).finish_non_exhaustive()
    }
}

impl Agent<'_> {
    /// Runs `episodes` in batches of `config.batch_size`, in order; `on_batch(done)` after each batch.
    ///
    /// Sample feedback draws batch `k` from the stream seeded by `seed + k`, so a run is reproducible.
    pub fn run(&self, episodes: &[Episode], on_batch: &mut dyn FnMut(usize)) -> Result<Vec<EpisodeResult>> {
        let c = &self.config;
        if c.batch_size == 0 {
            return Err(AgentError::Config("batch_size must be at least 1".into()));
        }
        let imagination = match (c.memory_mode, &self.imagination, self.model.sali(), &self.source) {
            (MemoryMode::Reality, _, _, _) => None,
            (mode, None, _, _) => {
                return Err(AgentError::Config(format!("memory `{}` needs the imagination models", mode.name())));
            }
            (mode, Some(_), None, _) => {
                return Err(AgentError::Config(format!(
                    "memory `{}` needs a SALI policy (imagination_encoder, imagination_sap_head, imagination_fuse_linear)",
                    mode.name()
                )));
            }
            (mode, Some(_), Some(_), None) => {
                return Err(AgentError::Config(format!(
                    "memory `{}` needs the world's panoramas (an observation source)",
                    mode.name()
                )));
            }
            (mode, Some(parts), Some(_), Some(source)) => Some((mode, *parts, source.clone())),
        };
        let rollout =
            RolloutConfig { max_action_len: c.max_action_len, end: c.end, memory: c.memory, snapshots: c.snapshots };
        let mut out = Vec::with_capacity(episodes.len());
        for (k, chunk) in episodes.chunks(c.batch_size).enumerate() {
            let mut world = SimWorld::new(self.connectivity, self.source.clone(), chunk)?;
            let mut goals = Vec::with_capacity(chunk.len());
            for (i, ep) in chunk.iter().enumerate() {
                let goal = match ep.goal() {
                    Some(vp) => {
                        let graph = world.graph(i).ok_or_else(|| AgentError::Config("batch slot".into()))?;
                        Some(Goal::new(graph, vp).map_err(|e| with_instr(e, &ep.instr_id))?)
                    }
                    None if c.feedback.needs_goal() => {
                        return Err(AgentError::MissingGoal {
                            instr_id: ep.instr_id.clone(),
                            feedback: c.feedback.name(),
                        });
                    }
                    None => None,
                };
                goals.push(goal);
            }
            let feedback = match c.feedback {
                Feedback::Sample { seed } => Feedback::Sample { seed: seed.wrapping_add(k as u64) },
                f => f,
            };
            let mut rule = FeedbackRule::new(feedback, goals);
            let texts: Vec<&str> = chunk.iter().map(|e| e.instruction.as_str()).collect();
            let mut net = ModelNavigator::new(self.model, self.tokenizer, self.features, &texts)?;
            let records = match &imagination {
                None => run_rollout(&mut world, &mut net, &mut rule, &mut RealityOnly, &rollout)?,
                Some((mode, parts, source)) => {
                    let mut imagine =
                        TreeImagination::new(*parts, self.model.duet(), source.clone(), *mode, chunk.len())?;
                    run_rollout(&mut world, &mut net, &mut rule, &mut imagine, &rollout)?
                }
            };
            for (ep, record) in chunk.iter().zip(records) {
                out.push(EpisodeResult {
                    instr_id: ep.instr_id.clone(),
                    scan: ep.scan.clone(),
                    heading: ep.heading,
                    record,
                });
            }
            on_batch(out.len());
        }
        Ok(out)
    }
}

fn with_instr(e: AgentError, instr_id: &str) -> AgentError {
    match e {
        AgentError::UnknownViewpoint { scan, viewpoint, .. } => {
            AgentError::UnknownViewpoint { instr_id: instr_id.into(), scan, viewpoint }
        }
        other => other,
    }
}

/// The results as a standard submission (`[viewpoint, heading, elevation]` per visited node, `predObjId` for
/// REVERIE): the first entry has the start heading, each later one the heading of the hop that reached it.
pub fn submission(results: &[EpisodeResult], connectivity: &Connectivity) -> Result<Vec<SubmissionItem>> {
    results
        .iter()
        .map(|r| {
            let graph = connectivity
                .graph(&r.scan)
                .map_err(|_| AgentError::UnknownScan { instr_id: r.instr_id.clone(), scan: r.scan.clone() })?;
            let pos = |vp: &str| {
                graph.index_of(vp).map(|n| graph.position(n)).ok_or_else(|| AgentError::UnknownViewpoint {
                    instr_id: r.instr_id.clone(),
                    scan: r.scan.clone(),
                    viewpoint: vp.into(),
                })
            };
            let path = r.record.path();
            let mut trajectory = Vec::with_capacity(path.len());
            for (k, vp) in path.iter().enumerate() {
                let heading = if k == 0 { r.heading } else { heading_between(pos(&path[k - 1])?, pos(vp)?) };
                trajectory.push((vp.clone(), heading, 0.0));
            }
            let pred_obj_id = match &r.record.pred_obj_id {
                Some(id) => Some(id.parse::<i64>().map_err(|_| AgentError::ModelOutput {
                    what: "predObjId",
                    reason: format!("{}: object id `{id}` is not an integer", r.instr_id),
                })?),
                None => None,
            };
            Ok(SubmissionItem { instr_id: r.instr_id.clone(), trajectory, pred_obj_id })
        })
        .collect()
}

/// The submission as JSON, ready to write: [`submission`]'s items, and for REVERIE `"predObjId": null` where no
/// object was in view at the final node (DUET writes Python's `None` there; the evaluators need the key).
pub fn submission_json(
    results: &[EpisodeResult],
    connectivity: &Connectivity,
    task: crate::episodes::TaskKind,
) -> Result<serde_json::Value> {
    let items = submission(results, connectivity)?;
    let mut json = serde_json::to_value(&items).map_err(|e| AgentError::Config(format!("submission JSON: {e}")))?;
    if task == crate::episodes::TaskKind::Reverie
        && let Some(list) = json.as_array_mut()
    {
        for item in list.iter_mut().filter_map(serde_json::Value::as_object_mut) {
            item.entry("predObjId").or_insert(serde_json::Value::Null);
        }
    }
    Ok(json)
}

//! The one driver of a batch of episodes, DUET's `GMapNavAgent.rollout` (`map_nav_src/r2r/agent.py`,
//! cshizhe/VLN-DUET 93e8b23) with the world, the network and the action rule behind traits.
//!
//! Per step t, for every sample (ended ones too: DUET keeps running the model on them, and the padding of the
//! batch depends on it): observe → mode `panorama` → memory update (`record_step`, not for ended samples) →
//! imagination (the seam; M = 0 is reality only) → policy inputs → mode `navigation` → stop probability
//! recorded at the current node → the rule's action → stop (slot 0, no unvisited node left, or `t =
//! max_action_len − 1`), or move along the map's shortest path to the chosen node and `update_graph`. On stop,
//! DUET's agent appends the path to the visited node with the highest recorded stop probability
//! ([`EndRule::BestStopProbability`]).
//!
//! The same driver runs the real loop ([`crate::SimWorld`], [`crate::ModelNavigator`], [`crate::FeedbackRule`])
//! and check-parity's replay of DUET's recorded rollouts ([`crate::replay`]).

use std::collections::BTreeMap;

use sali_graph::{
    ExportConfig, HostTensor, HybridMemory, MemoryConfig, MemorySnapshot, Observation, PolicyInputs, SampleInput,
    StepPanorama,
};
use serde::{Deserialize, Serialize};

use crate::error::{AgentError, Result};

/// What the world shows one sample at one step.
#[derive(Debug, Clone, PartialEq)]
pub struct StepObservation {
    /// Scan id.
    pub scan: String,
    /// DUET's `viewIndex`: the discrete view the agent faces (base of the panorama's relative angles).
    pub view_index: usize,
    /// What the memory reads (viewpoint, position, heading, elevation, candidates in the simulator's order).
    pub observation: Observation,
    /// Per candidate (same order): the view it is seen in and its absolute heading and elevation. Empty where
    /// the world does not know views (recorded scenes, whose panoramas come recorded).
    pub candidate_views: Vec<CandidateView>,
}

/// How a navigable candidate is seen from the current viewpoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CandidateView {
    /// Discrete view index (`pointId`).
    pub view_index: usize,
    /// Absolute heading of the direction to it, radians.
    pub heading: f64,
    /// Absolute elevation of that direction, radians.
    pub elevation: f64,
}

/// The world side of a rollout: observations and moves.
pub trait EpisodeWorld {
    /// Number of samples.
    fn batch(&self) -> usize;
    /// The observation of sample `i` at step `t` (an ended sample stays where it stopped).
    fn observe(&mut self, t: usize, i: usize) -> Result<StepObservation>;
    /// Move sample `i` along `path` (the map's shortest path to the chosen node, current node excluded; each
    /// hop must be a graph edge) after step `t`.
    fn advance(&mut self, t: usize, i: usize, path: &[String]) -> Result<()>;
}

/// Mode `panorama` of one step, with the object ids of the object tokens.
#[derive(Debug, Clone, PartialEq)]
pub struct PanoramaStep {
    /// `pano_embeds` `[B, Lp, D]`, view and object token counts.
    pub panorama: StepPanorama,
    /// Per sample, the object id of object token j (REVERIE; may be empty when the source has no ids).
    pub object_ids: Vec<Vec<String>>,
}

/// Mode `navigation` of one step, on the host.
#[derive(Debug, Clone, PartialEq)]
pub struct NavigationStep {
    /// `[B, Lg]` fused logits (`-inf` at masked slots).
    pub fused_logits: HostTensor<f32>,
    /// `[B, Lg]` `softmax(fused_logits)`.
    pub fused_probs: HostTensor<f32>,
    /// `[B, Lv]` object logits (REVERIE): vp token `1 + view_lens + j` is object j.
    pub obj_logits: Option<HostTensor<f32>>,
    /// `[B]` SALI's γ_t, when imagination nodes took part in this step.
    pub gamma: Option<Vec<f32>>,
}

/// The network side of a rollout.
pub trait Navigator {
    /// Mode `panorama` at step `t` for every sample.
    fn panorama(&mut self, t: usize, observations: &[StepObservation]) -> Result<PanoramaStep>;
    /// Mode `navigation` on the inputs built at step `t`.
    fn navigation(&mut self, t: usize, inputs: &PolicyInputs) -> Result<NavigationStep>;
}

/// What the action rule sees for one sample.
#[derive(Debug, Clone, Copy)]
pub struct ChoiceContext<'a> {
    /// Step.
    pub t: usize,
    /// Sample index in the batch.
    pub sample: usize,
    /// The sample's observation.
    pub observation: &'a StepObservation,
    /// The sample's memory after this step's update.
    pub memory: &'a HybridMemory,
    /// `gmap_vpids` of the sample (slot 0 = stop = `None`), padding excluded.
    pub gmap_vpids: &'a [Option<String>],
    /// Its `gmap_visited_masks` row (valid slots).
    pub visited: &'a [bool],
    /// Its fused logits (valid slots).
    pub logits: &'a [f32],
    /// Its fused probabilities (valid slots).
    pub probs: &'a [f32],
}

/// The rule's choice: a gmap slot (0 = stop) and, where the rule knows one, the expert's slot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Decision {
    /// Executed action.
    pub slot: usize,
    /// The expert's action at this step (training target), if the rule computes one.
    pub expert: Option<usize>,
}

/// How actions are chosen (argmax, sampled, teacher, or recorded).
pub trait ActionRule {
    /// The action of one not-ended sample.
    fn choose(&mut self, ctx: &ChoiceContext<'_>) -> Result<Decision>;
}

/// Imagination between the memory update and navigation: the seam where `sali-imagine`'s tree plugs in.
pub trait Imagination {
    /// Add (or prune) imagination nodes of every not-ended sample's memory at step `t`.
    fn imagine(
        &mut self,
        t: usize,
        observations: &[StepObservation],
        memories: &mut [HybridMemory],
        ended: &[bool],
    ) -> Result<()>;
}

/// Reality only (M = 0): no imagination node is ever added, so the inputs are DUET's exactly.
#[derive(Debug, Clone, Copy, Default)]
pub struct RealityOnly;

impl Imagination for RealityOnly {
    fn imagine(&mut self, _: usize, _: &[StepObservation], _: &mut [HybridMemory], _: &[bool]) -> Result<()> {
        Ok(())
    }
}

/// Where an episode ends up once it has stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum EndRule {
    /// DUET (every feedback mode): move to the visited node with the highest recorded stop probability.
    #[default]
    BestStopProbability,
    /// Stay where the episode stopped (to score what a rule executed, e.g. the expert).
    StayAtStop,
}

/// Settings of the driver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RolloutConfig {
    /// DUET's `max_action_len` (15): at step `max_action_len − 1` the episode stops whatever was chosen.
    pub max_action_len: usize,
    /// Where a stopped episode ends up.
    pub end: EndRule,
    /// The memory's settings.
    pub memory: MemoryConfig,
    /// Record a snapshot of each sample's memory at every step (for pictures of the map); `None` records none.
    pub snapshots: Option<ExportConfig>,
}

impl Default for RolloutConfig {
    fn default() -> Self {
        Self { max_action_len: 15, end: EndRule::default(), memory: MemoryConfig::default(), snapshots: None }
    }
}

/// Why an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum EndReason {
    /// The rule chose the stop slot.
    Stop,
    /// No unvisited node was left in the map.
    NoNodeLeft,
    /// The maximum action length was reached.
    MaxLength,
}

/// One model step of one sample, for pictures and training.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    /// Step.
    pub t: usize,
    /// Where the agent was.
    pub viewpoint: String,
    /// Its navigable candidates (the local branch's slots 1..).
    pub candidates: Vec<String>,
    /// `gmap_vpids` (slot 0 = stop = `None`).
    pub gmap_vpids: Vec<Option<String>>,
    /// Fused logits per gmap slot (`-inf` masked, written as `null` in JSON).
    pub fused_logits: Vec<f32>,
    /// Stop probability (slot 0 of the fused probabilities).
    pub stop_prob: f32,
    /// Executed slot (0 = stop).
    pub action: usize,
    /// The node moved to (`None` on stop).
    pub target: Option<String>,
    /// The expert's slot, when the rule computed one.
    pub expert: Option<usize>,
    /// REVERIE: the object the object head chose here.
    pub object: Option<String>,
    /// SALI's γ_t at this step (`None`: no imagination node took part).
    #[serde(default)]
    pub gamma: Option<f32>,
    /// Imagination nodes and merged navigable nodes the policy saw at this step.
    #[serde(default)]
    pub imagined: ImaginedCounts,
    /// The memory as navigation saw it (after this step's update and imagination), when asked for.
    pub memory: Option<MemorySnapshot>,
}

/// How much imagination a step's memory held.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ImaginedCounts {
    /// Imagination nodes (at most N̄).
    pub nodes: usize,
    /// Navigable nodes carrying a merged imagined feature.
    pub merged: usize,
}

/// What the driver produced for one sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    /// DUET's `path`: the start as the first leg, then the map path of each move (and of the move to the best
    /// stop node).
    pub legs: Vec<Vec<String>>,
    /// Stop probability recorded at each node the model ran at (DUET's `details`).
    pub stop_probs: BTreeMap<String, f32>,
    /// The model steps.
    pub steps: Vec<StepRecord>,
    /// Why it ended (`None` if the world ran out of steps first, which the driver refuses).
    pub end: Option<EndReason>,
    /// REVERIE: the object chosen at the final node.
    pub pred_obj_id: Option<String>,
}

impl EpisodeRecord {
    /// The visited viewpoints in order (the legs concatenated).
    pub fn path(&self) -> Vec<String> {
        self.legs.iter().flatten().cloned().collect()
    }
}

/// Runs one batch to the end; every sample's [`EpisodeRecord`].
pub fn run_rollout(
    world: &mut dyn EpisodeWorld,
    net: &mut dyn Navigator,
    rule: &mut dyn ActionRule,
    imagination: &mut dyn Imagination,
    config: &RolloutConfig,
) -> Result<Vec<EpisodeRecord>> {
    let batch = world.batch();
    if batch == 0 {
        return Err(AgentError::Config("a rollout needs at least one sample".into()));
    }
    if config.max_action_len == 0 {
        return Err(AgentError::Config("max_action_len must be at least 1".into()));
    }
    let mut obs: Vec<StepObservation> = (0..batch).map(|i| world.observe(0, i)).collect::<Result<_>>()?;
    let mut memories = Vec::with_capacity(batch);
    for o in &obs {
        let mut m = HybridMemory::new(o.observation.viewpoint.clone(), config.memory)?;
        m.update_graph(&o.observation)?;
        memories.push(m);
    }
    let mut records: Vec<EpisodeRecord> = obs
        .iter()
        .map(|o| EpisodeRecord {
            legs: vec![vec![o.observation.viewpoint.clone()]],
            stop_probs: BTreeMap::new(),
            steps: Vec::new(),
            end: None,
            pred_obj_id: None,
        })
        .collect();
    // REVERIE: the object chosen at each node the model ran at (DUET's `node_stop_scores[vp]['og']`).
    let mut node_objects: Vec<BTreeMap<String, Option<String>>> = vec![BTreeMap::new(); batch];
    let mut ended = vec![false; batch];

    for t in 0..config.max_action_len {
        // Moved samples were observed when their memory learnt the new node; ended ones stay put.
        for i in (0..batch).filter(|_| t > 0) {
            if ended[i] {
                obs[i] = world.observe(t, i)?;
            }
        }
        let pano = net.panorama(t, &obs)?;
        let tokens = panorama_tokens(t, &pano.panorama, batch)?;
        for i in 0..batch {
            if !ended[i] {
                memories[i].record_step(t, &obs[i].observation, &tokens[i])?;
            }
        }
        imagination.imagine(t, &obs, &mut memories, &ended)?;
        let samples: Vec<SampleInput<'_>> = (0..batch)
            .map(|i| SampleInput { memory: &memories[i], observation: &obs[i].observation, panorama: tokens[i] })
            .collect();
        let inputs = sali_graph::build_policy_inputs(&samples)?;
        let nav = net.navigation(t, &inputs)?;
        let lg = inputs.gmap_masks.shape[1];
        for (what, h) in [("fused_logits", &nav.fused_logits), ("fused_probs", &nav.fused_probs)] {
            if h.shape != [batch, lg] {
                return Err(AgentError::ModelOutput {
                    what,
                    reason: format!("shape {:?} at step {t}, the inputs have [{batch}, {lg}]", h.shape),
                });
            }
        }
        let lv = inputs.vp_masks.shape[1];
        if let Some(o) = &nav.obj_logits
            && o.shape != [batch, lv]
        {
            return Err(AgentError::ModelOutput {
                what: "obj_logits",
                reason: format!("shape {:?} at step {t}, the inputs have [{batch}, {lv}]", o.shape),
            });
        }

        for i in 0..batch {
            if ended[i] {
                continue;
            }
            let n_valid = inputs.gmap_masks.data[i * lg..(i + 1) * lg].iter().filter(|&&m| m != 0).count();
            let logits = &nav.fused_logits.data[i * lg..i * lg + n_valid];
            let probs = &nav.fused_probs.data[i * lg..i * lg + n_valid];
            let visited: Vec<bool> =
                inputs.gmap_visited_masks.data[i * lg..i * lg + n_valid].iter().map(|&m| m != 0).collect();
            let vpids = &inputs.gmap_vpids[i][..n_valid.min(inputs.gmap_vpids[i].len())];
            let cur_vp = obs[i].observation.viewpoint.clone();
            let stop_prob = probs[0];
            if !stop_prob.is_finite() {
                return Err(AgentError::NonFinite { what: "stop probability", item: cur_vp });
            }
            let cur = memories[i].graph().node(&cur_vp)?;
            memories[i].record_stop_prob(cur, stop_prob)?;

            let object = match &nav.obj_logits {
                Some(o) => choose_object(&o.data[i * lv..(i + 1) * lv], &pano, &tokens[i], i),
                None => None,
            };
            node_objects[i].insert(cur_vp.clone(), object.clone());

            let ctx = ChoiceContext {
                t,
                sample: i,
                observation: &obs[i],
                memory: &memories[i],
                gmap_vpids: vpids,
                visited: &visited,
                logits,
                probs,
            };
            let decision = rule.choose(&ctx)?;
            if decision.slot >= n_valid {
                return Err(AgentError::ModelOutput {
                    what: "action",
                    reason: format!("slot {} at step {t} of sample {i}, the map has {n_valid} slots", decision.slot),
                });
            }
            let end = if decision.slot == 0 {
                Some(EndReason::Stop)
            } else if inputs.no_vp_left[i] {
                Some(EndReason::NoNodeLeft)
            } else if t + 1 == config.max_action_len {
                Some(EndReason::MaxLength)
            } else {
                None
            };
            let mut target = None;
            if end.is_none() {
                let vp = vpids[decision.slot].clone().ok_or_else(|| AgentError::ModelOutput {
                    what: "action",
                    reason: format!("slot {} of sample {i} is the stop slot", decision.slot),
                })?;
                if visited[decision.slot] {
                    return Err(AgentError::ModelOutput {
                        what: "action",
                        reason: format!("slot {} of sample {i} is the visited node `{vp}`", decision.slot),
                    });
                }
                target = Some(vp);
            }
            records[i].steps.push(StepRecord {
                t,
                viewpoint: cur_vp.clone(),
                candidates: obs[i].observation.candidates.iter().map(|c| c.viewpoint_id.clone()).collect(),
                gmap_vpids: vpids.to_vec(),
                fused_logits: logits.to_vec(),
                stop_prob,
                action: decision.slot,
                target: target.clone(),
                expert: decision.expert,
                object,
                gamma: nav.gamma.as_ref().and_then(|g| g.get(i).copied()),
                imagined: ImaginedCounts {
                    nodes: memories[i].imagination().len(),
                    merged: memories[i].imagination().attachments().count(),
                },
                memory: config.snapshots.map(|c| memories[i].snapshot(c)).transpose()?,
            });

            let graph = memories[i].graph();
            if let Some(vp) = target {
                let to = graph.node(&vp)?;
                let path = names(&memories[i], &graph.path(cur, to)?)?;
                world.advance(t, i, &path)?;
                records[i].legs.push(path);
            } else {
                ended[i] = true;
                records[i].end = end;
                let last = match config.end {
                    EndRule::BestStopProbability => {
                        let best = graph.best_stop_node().unwrap_or(cur);
                        if best != cur {
                            records[i].legs.push(names(&memories[i], &graph.path(cur, best)?)?);
                        }
                        graph.viewpoint(best)?.to_owned()
                    }
                    EndRule::StayAtStop => cur_vp.clone(),
                };
                records[i].pred_obj_id = node_objects[i].get(&last).cloned().flatten();
            }
        }
        if ended.iter().all(|&e| e) {
            break;
        }
        // The memories of moved samples learn their new node before the next step.
        for i in 0..batch {
            if !ended[i] {
                let o = world.observe(t + 1, i)?;
                memories[i].update_graph(&o.observation)?;
                obs[i] = o;
            }
        }
    }
    for (r, m) in records.iter_mut().zip(&memories) {
        let g = m.graph();
        r.stop_probs = (0..g.len())
            .filter_map(|k| Some((g.viewpoints()[k].clone(), g.stop_prob(sali_graph::RealNodeId(k))?)))
            .collect();
    }
    Ok(records)
}

/// The object with the highest object logit among sample `i`'s object tokens.
fn choose_object(
    obj_logits: &[f32],
    pano: &PanoramaStep,
    tokens: &sali_graph::PanoramaTokens<'_>,
    i: usize,
) -> Option<String> {
    let first = 1 + tokens.view_lens;
    let row = obj_logits.get(first..first + tokens.obj_lens)?;
    let best = argmax(row)?;
    pano.object_ids.get(i)?.get(best).cloned()
}

/// Index of the first maximum (torch's argmax on CPU); `None` when empty or all NaN.
pub fn argmax(values: &[f32]) -> Option<usize> {
    let mut best: Option<(usize, f32)> = None;
    for (k, &v) in values.iter().enumerate() {
        if v.is_nan() {
            continue;
        }
        if best.is_none_or(|(_, b)| v > b) {
            best = Some((k, v));
        }
    }
    best.map(|(k, _)| k)
}

fn names(memory: &HybridMemory, path: &[sali_graph::RealNodeId]) -> Result<Vec<String>> {
    Ok(path.iter().map(|&n| memory.graph().viewpoint(n).map(str::to_owned)).collect::<Result<_, _>>()?)
}

fn panorama_tokens(t: usize, pano: &StepPanorama, batch: usize) -> Result<Vec<sali_graph::PanoramaTokens<'_>>> {
    let bad = |reason: String| AgentError::ModelOutput { what: "pano_embeds", reason: format!("step {t}: {reason}") };
    let [b, lp, dim] = pano.embeds.shape[..] else {
        return Err(bad(format!("shape {:?}, expected [B, Lp, D]", pano.embeds.shape)));
    };
    if b != batch || pano.view_lens.len() != batch || pano.obj_lens.len() != batch {
        return Err(bad(format!(
            "{b} rows, {} view_lens, {} obj_lens for {batch} samples",
            pano.view_lens.len(),
            pano.obj_lens.len()
        )));
    }
    if pano.embeds.data.len() != b * lp * dim {
        return Err(bad(format!("{} values for shape {:?}", pano.embeds.data.len(), pano.embeds.shape)));
    }
    Ok((0..batch)
        .map(|i| sali_graph::PanoramaTokens {
            embeds: &pano.embeds.data[i * lp * dim..(i + 1) * lp * dim],
            dim,
            view_lens: pano.view_lens[i],
            obj_lens: pano.obj_lens[i],
        })
        .collect())
}

//! DUET reference scenes (`shared/reference/duet-small*/scene.json`) and a teacher-forced rollout over them.
//!
//! [`DuetScene`] parses a scene file's text into typed observations, teacher actions and the trajectories DUET
//! returned. [`teacher_forced_rollout`] then drives [`HybridMemory`] exactly as DUET's
//! `GMapNavAgent.rollout` (`map_nav_src/r2r/agent.py`, cshizhe/VLN-DUET 93e8b23) does under
//! `feedback = "teacher"`: per step `record_step` with the panorama embeddings, `build_policy_inputs`,
//! the stop probability from the fused probabilities, the teacher's move (or, on stop, the move to the
//! best stop node) and `update_graph`. The network is the caller's, behind [`RolloutModel`], so this
//! crate stays free of any ML framework: a test can feed DUET's recorded tensors, the policy its own.

use std::collections::BTreeMap;

use serde_json::Value;

use crate::error::{GraphError, Result};
use crate::graph_map::RealNodeId;
use crate::inputs::{PolicyInputs, SampleInput, build_policy_inputs};
use crate::memory::{HybridMemory, MemoryConfig};
use crate::observation::{Candidate, Observation, PanoramaTokens};
use crate::tensor::HostTensor;

/// `teacher_action` of a sample that has already ended (DUET's ignore index).
pub const TEACHER_ENDED: i64 = -100;

/// Which recorded rollout of a scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RolloutKind {
    /// `scene.episode`: one sample (B = 1).
    Episode,
    /// `scene.batch`: several samples rolled out together, with DUET's padding.
    Batch,
}

impl RolloutKind {
    /// Both, in the order the reference folders list them.
    pub const ALL: [RolloutKind; 2] = [RolloutKind::Episode, RolloutKind::Batch];

    /// The key in `scene.json` (`"episode"` / `"batch"`).
    pub fn key(self) -> &'static str {
        match self {
            RolloutKind::Episode => "episode",
            RolloutKind::Batch => "batch",
        }
    }
}

/// One step of a recorded rollout: what every sample observed and what the teacher chose.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneStep {
    /// Per sample, the observation the agent saw (ended samples included: DUET keeps feeding them).
    pub observations: Vec<Observation>,
    /// Per sample, the gmap index the teacher chose: 0 = stop, [`TEACHER_ENDED`] = already ended.
    pub teacher_actions: Vec<i64>,
    /// Per sample, DUET's `gmap_vpids` (`None` = stop slot).
    pub gmap_vpids: Vec<Vec<Option<String>>>,
    /// Per sample, DUET's `vp_cand_vpids` (`None` = stop slot).
    pub vp_cand_vpids: Vec<Vec<Option<String>>>,
}

/// What DUET returned for one sample.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneTrajectory {
    /// `path`: a list of legs, each the FloydGraph path of one move (the first leg is the start).
    pub path: Vec<Vec<String>>,
    /// `details[vp].stop_prob` for every node the model was run at.
    pub stop_probs: BTreeMap<String, f32>,
}

/// One recorded rollout (`scene.episode` or `scene.batch`).
#[derive(Debug, Clone, PartialEq)]
pub struct SceneRollout {
    /// Which of the scene's rollouts this is (names the items in errors).
    pub kind: RolloutKind,
    /// The tensor file DUET's calls were recorded to (`episode.safetensors`, ...), relative to the scene.
    pub file: String,
    /// Indices into `scene.episodes`, one per sample.
    pub episodes: Vec<usize>,
    /// The steps, in order.
    pub steps: Vec<SceneStep>,
    /// DUET's returned trajectory per sample.
    pub trajectories: Vec<SceneTrajectory>,
}

impl SceneRollout {
    /// Number of samples.
    pub fn batch(&self) -> usize {
        self.episodes.len()
    }
}

/// A DUET reference scene: the dataset flavour and its recorded rollouts.
#[derive(Debug, Clone, PartialEq)]
pub struct DuetScene {
    /// `"r2r"` or `"reverie"`.
    pub dataset: String,
    /// The single-episode rollout.
    pub episode: SceneRollout,
    /// The batched rollout.
    pub batch: SceneRollout,
    /// `step.file` and `step.from_episode_step`: the single-step file is that episode step, unprefixed.
    pub step: Option<(String, usize)>,
}

impl DuetScene {
    /// Parses the text of a `scene.json` (the caller reads the file: this crate does no IO).
    pub fn from_json(text: &str) -> Result<Self> {
        let root: Value = serde_json::from_str(text).map_err(|e| scene_err("scene.json", e.to_string()))?;
        let dataset = str_at(&root, "", "dataset")?.to_owned();
        let positions = Positions(field(&root, "", "positions")?);
        let episode = parse_rollout(&root, &positions, RolloutKind::Episode)?;
        let batch = parse_rollout(&root, &positions, RolloutKind::Batch)?;
        let step = match root.get("step") {
            None => None,
            Some(s) => Some((
                str_at(s, "step", "file")?.to_owned(),
                usize_of(field(s, "step", "from_episode_step")?, "step.from_episode_step")?,
            )),
        };
        if let Some((_, t)) = &step
            && *t >= episode.steps.len()
        {
            return Err(scene_err(
                "step.from_episode_step",
                format!("{t} is past the episode's {} steps", episode.steps.len()),
            ));
        }
        Ok(Self { dataset, episode, batch, step })
    }

    /// The rollout of `kind`.
    pub fn rollout(&self, kind: RolloutKind) -> &SceneRollout {
        match kind {
            RolloutKind::Episode => &self.episode,
            RolloutKind::Batch => &self.batch,
        }
    }

    /// REVERIE scenes carry object tokens (`vp_obj_masks`, `obj_lens`).
    pub fn has_objects(&self) -> bool {
        self.dataset == "reverie"
    }
}

/// The panorama encoder's output for one step of the batch.
#[derive(Debug, Clone, PartialEq)]
pub struct StepPanorama {
    /// `[B, Lp, D]` `pano_embeds`; rows past `view_lens + obj_lens` are padding.
    pub embeds: HostTensor<f32>,
    /// Per sample, number of view tokens.
    pub view_lens: Vec<usize>,
    /// Per sample, number of object tokens (0 for R2R).
    pub obj_lens: Vec<usize>,
}

/// The network side of a rollout, supplied by the caller (recorded tensors, or a policy).
pub trait RolloutModel {
    /// The caller's error; graph errors convert into it.
    type Error: From<GraphError>;

    /// Mode `panorama` at step `t` for every sample (ended ones too).
    fn panorama(&mut self, t: usize, observations: &[Observation]) -> Result<StepPanorama, Self::Error>;

    /// `softmax(fused_logits)` `[B, Lg]` of mode `navigation` on the inputs built at step `t`.
    fn fused_probs(&mut self, t: usize, inputs: &PolicyInputs) -> Result<HostTensor<f32>, Self::Error>;
}

/// What a teacher-forced rollout produced.
#[derive(Debug, Clone, PartialEq)]
pub struct RolloutRecord {
    /// The policy inputs built at every step.
    pub inputs: Vec<PolicyInputs>,
    /// Per sample, the legs of DUET's `path` (start, each move's FloydGraph path).
    pub trajectories: Vec<Vec<Vec<String>>>,
    /// Per sample, the stop probability recorded at each node the model was run at (DUET's `details`).
    pub stop_probs: Vec<BTreeMap<String, f32>>,
}

/// Replays `rollout` under teacher forcing, with node embeddings and stop probabilities from `model`.
///
/// The rollout is as long as the recorded one: DUET's forced stop at `max_action_len` is not modelled
/// (every reference rollout ends with the teacher's stop).
///
/// Fails with [`GraphError::Scene`] when the scene contradicts the agent (a teacher action outside the
/// map, an ended sample with an action, a next observation somewhere the agent did not move to).
pub fn teacher_forced_rollout<M: RolloutModel>(
    rollout: &SceneRollout,
    config: MemoryConfig,
    model: &mut M,
) -> Result<RolloutRecord, M::Error> {
    let batch = rollout.batch();
    let key = rollout.kind.key();
    let first = rollout.steps.first().ok_or_else(|| scene_err(format!("{key}.steps"), "no step recorded".into()))?;
    // The fields are public, so a caller may have edited them since parsing.
    for (t, step) in rollout.steps.iter().enumerate() {
        if step.observations.len() != batch || step.teacher_actions.len() != batch {
            return Err(scene_err(
                format!("{key}.steps[{t}]"),
                format!(
                    "{} observations and {} teacher actions for {batch} samples",
                    step.observations.len(),
                    step.teacher_actions.len()
                ),
            )
            .into());
        }
    }
    let mut memories = Vec::with_capacity(batch);
    for ob in &first.observations {
        let mut m = HybridMemory::new(ob.viewpoint.clone(), config)?;
        m.update_graph(ob)?;
        memories.push(m);
    }
    let mut ended = vec![false; batch];
    let mut legs: Vec<Vec<Vec<String>>> = first.observations.iter().map(|o| vec![vec![o.viewpoint.clone()]]).collect();
    let mut all_inputs = Vec::with_capacity(rollout.steps.len());

    for (t, step) in rollout.steps.iter().enumerate() {
        let obs = &step.observations;
        let pano = model.panorama(t, obs)?;
        let tokens = panorama_tokens(t, &pano, obs)?;
        for i in 0..batch {
            // DUET stops updating an ended sample's graph but still runs the model on it.
            if !ended[i] {
                memories[i].record_step(t, &obs[i], &tokens[i])?;
            }
        }
        let samples: Vec<SampleInput<'_>> = (0..batch)
            .map(|i| SampleInput { memory: &memories[i], observation: &obs[i], panorama: tokens[i] })
            .collect();
        let inputs = build_policy_inputs(&samples)?;
        let probs = model.fused_probs(t, &inputs)?;
        let lg = inputs.gmap_masks.shape[1];
        if probs.shape != [batch, lg] {
            return Err(GraphError::DimensionMismatch {
                what: "fused probabilities",
                item: format!("step {t}"),
                expected: batch * lg,
                got: probs.data.len(),
            }
            .into());
        }

        // The agent's side: stop probability at the current node, then the teacher's move or the stop.
        let mut just_ended = vec![false; batch];
        let mut targets: Vec<Option<String>> = vec![None; batch];
        for i in 0..batch {
            let action = step.teacher_actions[i];
            let item = || format!("{key}.steps[{t}].teacher_action[{i}]");
            if ended[i] {
                if action != TEACHER_ENDED {
                    return Err(
                        scene_err(item(), format!("{action} for a sample that has ended (expected -100)")).into()
                    );
                }
                continue;
            }
            let memory = &mut memories[i];
            let cur = memory.graph().node(&obs[i].viewpoint)?;
            let stop_prob = probs.data[i * lg];
            if !stop_prob.is_finite() {
                return Err(GraphError::NonFinite { what: "stop probability", item: obs[i].viewpoint.clone() }.into());
            }
            memory.record_stop_prob(cur, stop_prob)?;
            let graph = memory.graph();
            if action == 0 || inputs.no_vp_left[i] {
                just_ended[i] = true;
                let best = graph.best_stop_node().ok_or_else(|| scene_err(item(), "no stop node".into()))?;
                if best != cur {
                    legs[i].push(names(memory, &graph.path(cur, best)?)?);
                }
            } else {
                let slot =
                    usize::try_from(action).ok().filter(|&k| k < inputs.gmap_vpids[i].len()).ok_or_else(|| {
                        scene_err(item(), format!("{action} is not a gmap index (Lg = {})", inputs.gmap_vpids[i].len()))
                    })?;
                let vp = inputs.gmap_vpids[i][slot]
                    .clone()
                    .ok_or_else(|| scene_err(item(), "targets the stop slot".into()))?;
                let target = graph.node(&vp)?;
                legs[i].push(names(memory, &graph.path(cur, target)?)?);
                targets[i] = Some(vp);
            }
        }
        if let Some(next) = rollout.steps.get(t + 1) {
            for i in 0..batch {
                if ended[i] || just_ended[i] {
                    continue;
                }
                let ob = &next.observations[i];
                if targets[i].as_deref() != Some(ob.viewpoint.as_str()) {
                    return Err(scene_err(
                        format!("{key}.steps[{}].obs[{i}].viewpoint", t + 1),
                        format!(
                            "`{}`, but the teacher moved the agent to `{}`",
                            ob.viewpoint,
                            targets[i].as_deref().unwrap_or("?")
                        ),
                    )
                    .into());
                }
                memories[i].update_graph(ob)?;
            }
        }
        for i in 0..batch {
            ended[i] |= just_ended[i];
        }
        all_inputs.push(inputs);
    }

    let stop_probs: Vec<BTreeMap<String, f32>> = memories
        .iter()
        .map(|m| {
            let g = m.graph();
            (0..g.len())
                .filter_map(|k| Some((g.viewpoints()[k].clone(), g.stop_prob(RealNodeId(k))?)))
                .collect::<BTreeMap<_, _>>()
        })
        .collect();
    Ok(RolloutRecord { inputs: all_inputs, trajectories: legs, stop_probs })
}

fn panorama_tokens<'a>(t: usize, pano: &'a StepPanorama, obs: &[Observation]) -> Result<Vec<PanoramaTokens<'a>>> {
    let batch = obs.len();
    let bad = |reason: String| GraphError::BadPanorama { viewpoint: format!("step {t}"), reason };
    let [b, lp, dim] = pano.embeds.shape[..] else {
        return Err(bad(format!("embeddings of shape {:?}, expected [B, Lp, D]", pano.embeds.shape)));
    };
    if b != batch || pano.view_lens.len() != batch || pano.obj_lens.len() != batch {
        return Err(bad(format!(
            "{b} embedding rows, {} view_lens, {} obj_lens for {batch} samples",
            pano.view_lens.len(),
            pano.obj_lens.len()
        )));
    }
    if pano.embeds.data.len() != b * lp * dim {
        return Err(bad(format!("{} values for shape {:?}", pano.embeds.data.len(), pano.embeds.shape)));
    }
    Ok((0..batch)
        .map(|i| PanoramaTokens {
            embeds: &pano.embeds.data[i * lp * dim..(i + 1) * lp * dim],
            dim,
            view_lens: pano.view_lens[i],
            obj_lens: pano.obj_lens[i],
        })
        .collect())
}

fn names(memory: &HybridMemory, path: &[RealNodeId]) -> Result<Vec<String>> {
    path.iter().map(|&n| memory.graph().viewpoint(n).map(str::to_owned)).collect()
}

fn scene_err(item: impl Into<String>, reason: String) -> GraphError {
    GraphError::Scene { item: item.into(), reason }
}

fn join(at: &str, key: &str) -> String {
    if at.is_empty() { key.to_owned() } else { format!("{at}.{key}") }
}

fn field<'a>(v: &'a Value, at: &str, key: &str) -> Result<&'a Value> {
    v.get(key).ok_or_else(|| scene_err(join(at, key), "missing".into()))
}

fn str_at<'a>(v: &'a Value, at: &str, key: &str) -> Result<&'a str> {
    field(v, at, key)?.as_str().ok_or_else(|| scene_err(join(at, key), "not a string".into()))
}

fn f64_at(v: &Value, at: &str, key: &str) -> Result<f64> {
    field(v, at, key)?.as_f64().ok_or_else(|| scene_err(join(at, key), "not a number".into()))
}

fn array<'a>(v: &'a Value, item: &str) -> Result<&'a [Value]> {
    v.as_array().map(Vec::as_slice).ok_or_else(|| scene_err(item, "not a list".into()))
}

/// Every element of `values` (the list at `at`) through `f(element, "at[i]")`.
fn each<T>(values: &[Value], at: &str, f: impl Fn(&Value, &str) -> Result<T>) -> Result<Vec<T>> {
    values.iter().enumerate().map(|(i, v)| f(v, &format!("{at}[{i}]"))).collect()
}

/// `v[key]` as a list, each element through `f(element, "at.key[i]")`.
fn list<T>(v: &Value, at: &str, key: &str, f: impl Fn(&Value, &str) -> Result<T>) -> Result<Vec<T>> {
    let item = join(at, key);
    each(array(field(v, at, key)?, &item)?, &item, f)
}

/// One entry per sample, or an error naming `item`.
fn per_sample(item: &str, found: usize, batch: usize) -> Result<()> {
    if found == batch { Ok(()) } else { Err(scene_err(item, format!("{found} samples, expected {batch}"))) }
}

fn usize_of(v: &Value, item: &str) -> Result<usize> {
    v.as_u64().and_then(|n| usize::try_from(n).ok()).ok_or_else(|| scene_err(item, "not a non-negative integer".into()))
}

/// `scene.positions`: viewpoint id -> `[x, y, z]`.
struct Positions<'a>(&'a Value);

impl Positions<'_> {
    fn get(&self, vp: &str) -> Result<[f64; 3]> {
        let item = format!("positions.{vp}");
        let p = self.0.get(vp).ok_or_else(|| scene_err(item.clone(), "no position for this viewpoint".into()))?;
        let p = array(p, &item)?;
        if p.len() != 3 {
            return Err(scene_err(item, format!("{} coordinates, expected 3", p.len())));
        }
        let mut out = [0.0; 3];
        for (k, v) in p.iter().enumerate() {
            out[k] = v.as_f64().ok_or_else(|| scene_err(format!("{item}[{k}]"), "not a number".into()))?;
        }
        Ok(out)
    }
}

fn parse_observation(ob: &Value, at: &str, positions: &Positions<'_>) -> Result<Observation> {
    let viewpoint = str_at(ob, at, "viewpoint")?.to_owned();
    let candidates = list(ob, at, "candidates", |c, item| {
        let id = str_at(c, item, "viewpointId")?;
        Ok(Candidate { viewpoint_id: id.to_owned(), position_in_world: positions.get(id)? })
    })?;
    Ok(Observation {
        position_in_world: positions.get(&viewpoint)?,
        heading: f64_at(ob, at, "heading")?,
        elevation: f64_at(ob, at, "elevation")?,
        viewpoint,
        candidates,
    })
}

fn id_lists(v: &Value, at: &str, key: &str, batch: usize) -> Result<Vec<Vec<Option<String>>>> {
    let item = join(at, key);
    let lists: Vec<Vec<Option<String>>> =
        serde_json::from_value(field(v, at, key)?.clone()).map_err(|e| scene_err(item.clone(), e.to_string()))?;
    per_sample(&item, lists.len(), batch)?;
    Ok(lists)
}

fn parse_rollout(root: &Value, positions: &Positions<'_>, kind: RolloutKind) -> Result<SceneRollout> {
    let key = kind.key();
    let r = field(root, "", key)?;
    let file = str_at(r, key, "file")?.to_owned();
    let episodes = list(r, key, "episodes", usize_of)?;
    let batch = episodes.len();
    if batch == 0 {
        return Err(scene_err(join(key, "episodes"), "no sample".into()));
    }
    let steps = list(r, key, "steps", |s, at| {
        let obs_at = join(at, "obs");
        let obs = array(field(s, at, "obs")?, &obs_at)?;
        per_sample(&obs_at, obs.len(), batch)?;
        let observations = each(obs, &obs_at, |ob, item| parse_observation(ob, item, positions))?;
        let teacher_actions = list(s, at, "teacher_action", |v, item| {
            v.as_i64().ok_or_else(|| scene_err(item, "not an integer".into()))
        })?;
        per_sample(&join(at, "teacher_action"), teacher_actions.len(), batch)?;
        Ok(SceneStep {
            observations,
            teacher_actions,
            gmap_vpids: id_lists(s, at, "gmap_vpids", batch)?,
            vp_cand_vpids: id_lists(s, at, "vp_cand_vpids", batch)?,
        })
    })?;
    if steps.is_empty() {
        return Err(scene_err(join(key, "steps"), "no step".into()));
    }
    let trajectories = list(r, key, "trajectory", |tr, at| {
        let path: Vec<Vec<String>> = serde_json::from_value(field(tr, at, "path")?.clone())
            .map_err(|e| scene_err(join(at, "path"), e.to_string()))?;
        let mut stop_probs = BTreeMap::new();
        if let Some(details) = tr.get("details") {
            let details_at = join(at, "details");
            let map = details.as_object().ok_or_else(|| scene_err(details_at.clone(), "not an object".into()))?;
            for (vp, d) in map {
                let p = f64_at(d, &format!("{details_at}.{vp}"), "stop_prob")?;
                stop_probs.insert(vp.clone(), p as f32);
            }
        }
        Ok(SceneTrajectory { path, stop_probs })
    })?;
    per_sample(&join(key, "trajectory"), trajectories.len(), batch)?;
    Ok(SceneRollout { kind, file, episodes, steps, trajectories })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A three-node corridor A - B - C. Sample 0 goes A -> B, stops there and moves back to A (its best
    /// stop probability; a leg is FloydGraph's path without its start); sample 1 stops at once and is
    /// fed as ended afterwards.
    const SCENE: &str = r#"{
      "dataset": "r2r",
      "positions": {"A": [0, 0, 0], "B": [0, 2, 0], "C": [0, 4, 0]},
      "episode": {"file": "episode.safetensors", "episodes": [0], "steps": [
          {"obs": [{"viewpoint": "A", "heading": 0, "elevation": 0, "candidates": [{"viewpointId": "B"}]}],
           "teacher_action": [2], "gmap_vpids": [[null, "A", "B"]], "vp_cand_vpids": [[null, "B"]]},
          {"obs": [{"viewpoint": "B", "heading": 0, "elevation": 0,
                    "candidates": [{"viewpointId": "A"}, {"viewpointId": "C"}]}],
           "teacher_action": [0], "gmap_vpids": [[null, "A", "B", "C"]], "vp_cand_vpids": [[null, "A", "C"]]}],
        "trajectory": [{"path": [["A"], ["B"], ["A"]], "details": {"A": {"stop_prob": 0.5}, "B": {"stop_prob": 0.25}}}]},
      "batch": {"file": "batch.safetensors", "episodes": [0, 1], "steps": [
          {"obs": [{"viewpoint": "A", "heading": 0, "elevation": 0, "candidates": [{"viewpointId": "B"}]},
                   {"viewpoint": "A", "heading": 0, "elevation": 0, "candidates": [{"viewpointId": "B"}]}],
           "teacher_action": [2, 0], "gmap_vpids": [[null, "A", "B"], [null, "A", "B"]],
           "vp_cand_vpids": [[null, "B"], [null, "B"]]},
          {"obs": [{"viewpoint": "B", "heading": 0, "elevation": 0,
                    "candidates": [{"viewpointId": "A"}, {"viewpointId": "C"}]},
                   {"viewpoint": "A", "heading": 0, "elevation": 0, "candidates": [{"viewpointId": "B"}]}],
           "teacher_action": [0, -100], "gmap_vpids": [[null, "A", "B", "C"], [null, "A", "B"]],
           "vp_cand_vpids": [[null, "A", "C"], [null, "B"]]}],
        "trajectory": [{"path": [["A"], ["B"], ["A"]]}, {"path": [["A"]]}]},
      "step": {"file": "step.safetensors", "from_episode_step": 1}
    }"#;

    /// Two view tokens of width 2 per sample; the stop probability is 0.5 at step 0, 0.25 at step 1.
    struct Fixed;

    impl RolloutModel for Fixed {
        type Error = GraphError;

        fn panorama(&mut self, t: usize, obs: &[Observation]) -> Result<StepPanorama> {
            let b = obs.len();
            let data = (0..b * 4).map(|k| (t * 10 + k) as f32).collect();
            Ok(StepPanorama {
                embeds: HostTensor { shape: vec![b, 2, 2], data },
                view_lens: vec![2; b],
                obj_lens: vec![0; b],
            })
        }

        fn fused_probs(&mut self, t: usize, inputs: &PolicyInputs) -> Result<HostTensor<f32>> {
            let (b, lg) = (inputs.gmap_masks.shape[0], inputs.gmap_masks.shape[1]);
            let mut probs = HostTensor::full(&[b, lg], 0.0);
            for i in 0..b {
                probs.data[i * lg] = if t == 0 { 0.5 } else { 0.25 };
            }
            Ok(probs)
        }
    }

    #[test]
    fn rollout_follows_the_teacher_then_moves_to_the_best_stop() {
        let scene = DuetScene::from_json(SCENE).expect("scene");
        for kind in RolloutKind::ALL {
            let rollout = scene.rollout(kind);
            let record = teacher_forced_rollout(rollout, MemoryConfig::default(), &mut Fixed).expect("rollout");
            let paths: Vec<_> = rollout.trajectories.iter().map(|t| t.path.clone()).collect();
            assert_eq!(record.trajectories, paths, "{}", kind.key());
            for (t, (inputs, step)) in record.inputs.iter().zip(&rollout.steps).enumerate() {
                assert_eq!(inputs.gmap_vpids, step.gmap_vpids, "{} step {t}", kind.key());
                assert_eq!(inputs.vp_cand_vpids, step.vp_cand_vpids, "{} step {t}", kind.key());
            }
        }
        let record = teacher_forced_rollout(&scene.episode, MemoryConfig::default(), &mut Fixed).expect("rollout");
        assert_eq!(record.stop_probs[0], scene.episode.trajectories[0].stop_probs);
        // B's embedding is the mean of step 1's two tokens [10, 11] and [12, 13] (DUET's visited-node rule).
        assert_eq!(record.inputs[1].gmap_img_embeds.data[2 * 2..3 * 2], [11.0, 12.0]);
        // The ended batch sample kept its graph: still only A and B at step 1.
        let batch = teacher_forced_rollout(&scene.batch, MemoryConfig::default(), &mut Fixed).expect("rollout");
        assert_eq!(batch.stop_probs[1].keys().collect::<Vec<_>>(), ["A"]);
    }

    #[test]
    fn bad_model_outputs_are_typed_errors() {
        struct Short;
        impl RolloutModel for Short {
            type Error = GraphError;
            fn panorama(&mut self, _: usize, obs: &[Observation]) -> Result<StepPanorama> {
                Fixed.panorama(0, obs)
            }
            fn fused_probs(&mut self, _: usize, _: &PolicyInputs) -> Result<HostTensor<f32>> {
                Ok(HostTensor::full(&[1, 1], 0.5))
            }
        }
        let scene = DuetScene::from_json(SCENE).expect("scene");
        let err = teacher_forced_rollout(&scene.episode, MemoryConfig::default(), &mut Short).expect_err("short probs");
        assert!(matches!(err, GraphError::DimensionMismatch { what: "fused probabilities", .. }), "{err}");
        let mut rollout = scene.episode.clone();
        rollout.steps[1].teacher_actions.clear();
        let err = teacher_forced_rollout(&rollout, MemoryConfig::default(), &mut Fixed).expect_err("no action");
        assert!(matches!(&err, GraphError::Scene { item, .. } if item == "episode.steps[1]"), "{err}");
    }
}

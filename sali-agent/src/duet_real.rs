//! A DUET checkpoint on real scans with DUET's own inputs: annotations with pre-computed `instr_encodings`
//! (DUET's `*_enc.json`), HDF5 features ([`crate::Hdf5Features`]), MatterSim's candidates
//! ([`crate::MatterSimWorld`]) and DUET's test-time rules (argmax, 15 model calls / at most 14 moves, the move to
//! the visited node with the highest stop probability, M = 0). Output: DUET's submission form.
//!
//! The loop is the project's one driver ([`crate::run_rollout`]); this module adds only what DUET's inputs need:
//! episodes under DUET's `construct_instrs` ids with their token ids, and a navigator whose language mode reads
//! those ids instead of tokenizing text.

use std::path::Path;

use candle_core::{Device, Tensor};
use sali_policy::{Config, GlocalTextPathNavCMT, Weights};
use serde::Deserialize;

use crate::agent::EpisodeResult;
use crate::episodes::{Episode, TaskKind};
use crate::error::{AgentError, Result};
use crate::features::FeatureSource;
use crate::mattersim_world::{CandidateBuffer, MatterSimScans, MatterSimWorld, ObservedStep};
use crate::navigator::ModelNavigator;
use crate::rollout::{EndRule, RealityOnly, RolloutConfig, run_rollout};
use crate::rules::{Feedback, FeedbackRule};

/// DUET's `max_instr_len` at test time: encodings are cut to it before the model sees them.
pub const DUET_MAX_INSTR_LEN: usize = 200;

/// One instruction of a DUET annotation file with its token ids.
#[derive(Debug, Clone, PartialEq)]
pub struct EncodedEpisode {
    /// The episode (instruction text kept for reference; the model reads `encoding`).
    pub episode: Episode,
    /// `instr_encoding[:max_instr_len]`: BERT token ids with `[CLS]` … `[SEP]`.
    pub encoding: Vec<i64>,
}

/// The fields of a DUET `_enc.json` item that its `construct_instrs` reads.
#[derive(Debug, Deserialize)]
struct EncItem {
    scan: String,
    path: Vec<String>,
    heading: f64,
    path_id: Option<serde_json::Value>,
    /// REVERIE: `"{path_id}_{objId}"`.
    id: Option<String>,
    #[serde(rename = "objId")]
    obj_id: Option<serde_json::Value>,
    instructions: Vec<String>,
    instr_encodings: Vec<Vec<i64>>,
}

fn id_text(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// DUET's `construct_instrs` on an `_enc.json` file: one episode per instruction, R2R ids `{path_id}_{j}`,
/// REVERIE ids `{id}_{j}`, encodings cut to [`DUET_MAX_INSTR_LEN`].
pub fn load_encoded_episodes(path: &Path, task: TaskKind) -> Result<Vec<EncodedEpisode>> {
    let text = std::fs::read_to_string(path).map_err(|source| AgentError::Io { path: path.into(), source })?;
    let items: Vec<EncItem> = serde_json::from_str(&text)
        .map_err(|e| AgentError::Json { path: path.into(), message: format!("DUET _enc.json: {e}") })?;
    let mut out = Vec::new();
    for (k, item) in items.into_iter().enumerate() {
        let bad = |message: String| AgentError::Json { path: path.into(), message: format!("item {k}: {message}") };
        let prefix = match task {
            TaskKind::R2r => id_text(item.path_id.as_ref().ok_or_else(|| bad("no path_id".into()))?),
            TaskKind::Reverie => item.id.clone().ok_or_else(|| bad("no id (REVERIE)".into()))?,
        };
        if item.instr_encodings.len() != item.instructions.len() {
            return Err(bad(format!(
                "{} instructions but {} instr_encodings",
                item.instructions.len(),
                item.instr_encodings.len()
            )));
        }
        let start = item.path.first().cloned().ok_or_else(|| bad("empty path".into()))?;
        for (j, (instruction, mut encoding)) in item.instructions.into_iter().zip(item.instr_encodings).enumerate() {
            encoding.truncate(DUET_MAX_INSTR_LEN);
            if encoding.is_empty() {
                return Err(bad(format!("instruction {j} has an empty encoding")));
            }
            out.push(EncodedEpisode {
                episode: Episode {
                    instr_id: format!("{prefix}_{j}"),
                    scan: item.scan.clone(),
                    start: start.clone(),
                    heading: item.heading,
                    instruction,
                    path: item.path.clone(),
                    obj_id: item.obj_id.as_ref().map(id_text),
                },
                encoding,
            });
        }
    }
    if out.is_empty() {
        return Err(AgentError::Json { path: path.into(), message: "no instruction".into() });
    }
    Ok(out)
}

/// DUET's data order: its env runs `random.seed(seed); random.shuffle(data)` (seed 0 by default) on the
/// `construct_instrs` list, and its results and submission follow that order.
pub fn duet_env_order(episodes: &mut [EncodedEpisode], seed: u32) {
    crate::python_random::PythonRandom::new(seed).shuffle(episodes);
}

impl<'a> ModelNavigator<'a> {
    /// `GlocalTextPathNavCMT` over pre-encoded instructions (DUET's `_language_variable`: ids padded with 0, mask =
    /// the real tokens): mode `language` once for the batch; an encoding longer than the model's positions names the
    /// episode.
    pub fn from_encoded(
        model: &'a GlocalTextPathNavCMT,
        features: &'a dyn FeatureSource,
        episodes: &[&EncodedEpisode],
    ) -> Result<Self> {
        Self::check_features(model.into(), features)?;
        let cfg = model.config();
        if let Some(e) = episodes.iter().find(|e| e.encoding.len() > cfg.max_position_embeddings) {
            return Err(AgentError::Config(format!(
                "episode `{}`: {} tokens > the model's max_position_embeddings {}",
                e.episode.instr_id,
                e.encoding.len(),
                cfg.max_position_embeddings
            )));
        }
        let lt = episodes.iter().map(|e| e.encoding.len()).max().unwrap_or(0);
        let mut ids = vec![0i64; episodes.len() * lt];
        let mut masks = vec![0u8; episodes.len() * lt];
        for (i, e) in episodes.iter().enumerate() {
            ids[i * lt..i * lt + e.encoding.len()].copy_from_slice(&e.encoding);
            masks[i * lt..i * lt + e.encoding.len()].fill(1);
        }
        let dev = Device::Cpu;
        let text = model.forward_language(
            &Tensor::from_vec(ids, (episodes.len(), lt), &dev)?,
            &Tensor::from_vec(masks, (episodes.len(), lt), &dev)?,
        )?;
        Ok(Self::with_text(model.into(), features, text))
    }
}

/// Where a DUET model comes from: a checkpoint written by DUET's `torch.save` (told apart from safetensors by its
/// first bytes, whatever its name; converted in memory by `sali_policy::duet::checkpoint`, every key and shape
/// checked) or a safetensors file under DUET's keys; the config from `config` or, for a file written by
/// `cargo xtask convert-duet`, its metadata.
pub fn load_duet_model(checkpoint: &Path, config: Option<&Path>) -> Result<GlocalTextPathNavCMT> {
    let is_pt = !is_safetensors(checkpoint)?;
    let cfg = match config {
        Some(path) => Config::from_file(path)?,
        None if is_pt => {
            return Err(AgentError::Config(format!(
                "{}: a PyTorch checkpoint carries no model config; pass its config.json",
                checkpoint.display()
            )));
        }
        None => {
            let meta = sali_policy::read_safetensors_metadata(checkpoint)?;
            let text = meta.get("config").ok_or_else(|| {
                AgentError::Config(format!(
                    "{}: no `config` in the safetensors metadata; pass the model's config.json",
                    checkpoint.display()
                ))
            })?;
            Config::from_json(text)?
        }
    };
    let device = Device::Cpu;
    let weights = if is_pt {
        let stored = sali_policy::duet::checkpoint::read_state_dict(checkpoint)?;
        let (tensors, _dropped) = sali_policy::duet::checkpoint::map_to_model(checkpoint, stored, &cfg)?;
        Weights::from_tensors(tensors.into_iter().collect(), &device)
    } else {
        Weights::from_safetensors(checkpoint, &device)?
    };
    Ok(GlocalTextPathNavCMT::load(weights.root(), &cfg)?)
}

/// A safetensors file starts with its header's length (8 bytes) and the header's `{`; DUET's `torch.save` files
/// (often without an extension, e.g. `best_val_unseen`) are zip or pickle.
fn is_safetensors(path: &Path) -> Result<bool> {
    use std::io::Read;
    let mut head = [0u8; 9];
    let mut file = std::fs::File::open(path).map_err(|source| AgentError::Io { path: path.into(), source })?;
    let n = file.read(&mut head).map_err(|source| AgentError::Io { path: path.into(), source })?;
    Ok(n == 9 && head[8] == b'{')
}

/// Settings of [`run_duet`]: DUET's test-time values by default.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DuetRunConfig {
    /// Episodes stepped together (DUET's `--batch_size`, 8); results do not depend on it.
    pub batch_size: usize,
    /// DUET's `max_action_len` (15 model calls, at most 14 moves).
    pub max_action_len: usize,
}

impl Default for DuetRunConfig {
    fn default() -> Self {
        Self { batch_size: 8, max_action_len: 15 }
    }
}

/// What [`run_duet`] returns: the episodes and what the world showed each at each model step.
#[derive(Debug, Clone, PartialEq)]
pub struct DuetRun {
    /// One result per episode, in the given order.
    pub results: Vec<EpisodeResult>,
    /// `observed[e][t]`: episode e's observation at model step t (camera, `pointId`s, `cand_cached`).
    pub observed: Vec<Vec<ObservedStep>>,
}

/// Run `episodes` in order, in batches, with argmax and DUET's end rule; one candidate buffer for the whole run
/// (DUET's env keeps its buffer across batches). `on_batch(done)` after each batch.
pub fn run_duet(
    model: &GlocalTextPathNavCMT,
    features: &dyn FeatureSource,
    scans: &MatterSimScans,
    episodes: &[EncodedEpisode],
    config: DuetRunConfig,
    on_batch: &mut dyn FnMut(usize),
) -> Result<DuetRun> {
    if config.batch_size == 0 {
        return Err(AgentError::Config("batch_size must be at least 1".into()));
    }
    let rollout = RolloutConfig {
        max_action_len: config.max_action_len,
        end: EndRule::BestStopProbability,
        ..RolloutConfig::default()
    };
    let buffer = CandidateBuffer::default();
    let mut out = DuetRun { results: Vec::with_capacity(episodes.len()), observed: Vec::new() };
    for chunk in episodes.chunks(config.batch_size) {
        let plain: Vec<Episode> = chunk.iter().map(|e| e.episode.clone()).collect();
        let mut world = MatterSimWorld::new(scans, &buffer, &plain)?;
        let mut net = ModelNavigator::from_encoded(model, features, &chunk.iter().collect::<Vec<_>>())?;
        let mut rule = FeedbackRule::new(Feedback::Argmax, vec![None; chunk.len()]);
        let records = run_rollout(&mut world, &mut net, &mut rule, &mut RealityOnly, &rollout)?;
        let mut observed: Vec<Vec<ObservedStep>> = vec![Vec::new(); chunk.len()];
        for o in world.observed() {
            let i = o.sample;
            if let Some(steps) = records.get(i).map(|r| r.steps.len())
                && o.t < steps
                && observed[i].len() == o.t
            {
                observed[i].push(o.clone());
            }
        }
        for (ep, record) in plain.into_iter().zip(records) {
            out.results.push(EpisodeResult { instr_id: ep.instr_id, scan: ep.scan, heading: ep.heading, record });
        }
        out.observed.extend(observed);
        on_batch(out.results.len());
    }
    Ok(out)
}

/// DUET's submission (`submit_<split>.json`): `{"instr_id", "trajectory": legs}` (+ `"pred_objid"`, a string or
/// null, for REVERIE), keys sorted, as DUET's `json.dump(..., sort_keys=True, indent=4)` writes them.
pub fn duet_submission_json(results: &[EpisodeResult], task: TaskKind) -> Result<String> {
    let items: Vec<serde_json::Value> = results
        .iter()
        .map(|r| {
            let mut item = serde_json::Map::new();
            item.insert("instr_id".into(), r.instr_id.clone().into());
            if task == TaskKind::Reverie {
                item.insert("pred_objid".into(), r.record.pred_obj_id.clone().into());
            }
            item.insert("trajectory".into(), serde_json::to_value(&r.record.legs).unwrap_or_default());
            serde_json::Value::Object(item)
        })
        .collect();
    let mut buf = Vec::new();
    let mut ser =
        serde_json::Serializer::with_formatter(&mut buf, serde_json::ser::PrettyFormatter::with_indent(b"    "));
    serde::Serialize::serialize(&items, &mut ser).map_err(|e| AgentError::Config(format!("submission JSON: {e}")))?;
    String::from_utf8(buf).map_err(|e| AgentError::Config(format!("submission JSON: {e}")))
}

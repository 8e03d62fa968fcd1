//! The navigation loop: a batch of episodes stepped through the simulator, the hybrid memory and the policy.
//!
//! DUET's `agent.py` in Rust (DESIGN §4.7): per step observe (`sali-env`'s simulator) → view features
//! ([`FeatureSource`]) → mode `panorama` → memory update (`sali-graph`) → imagination (the [`Imagination`] seam:
//! [`RealityOnly`] for M = 0, [`TreeImagination`] runs `sali-imagine`'s tree) → mode `navigation` (`sali-policy`'s
//! DUET or SALI policy, [`Policy`]) →
//! action ([`Feedback`]: argmax, seeded sampling, or the teacher with DUET's expert) → move along the map's
//! shortest path. DUET's rules: at most `max_action_len` actions, stop when the stop token wins, then go to the
//! visited node with the highest stop probability; REVERIE names the object head's choice at that node.
//! Output: [`EpisodeRecord`]s (legs, stop probabilities, per-step logits and choices) and sali-eval submissions.
//!
//! One driver ([`run_rollout`]) serves the real loop ([`Agent`]) and check-parity's replay of DUET's recorded
//! rollouts ([`replay`]).
//!
//! ```no_run
//! use std::sync::Arc;
//! use sali_agent::{Agent, AgentConfig, HistogramConfig, SemanticHistogramFeatures, TaskKind, load_episodes};
//! use sali_env::{ObservationSource, RenderSource};
//! use sali_policy::{BertTokenizer, Config, GlocalTextPathNavCMT, Weights};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let dir = std::path::Path::new("fixtures/world");
//! let cfg = Config { vocab_size: 1000, max_position_embeddings: 256, image_feat_size: 64, ..Config::tiny() };
//! let model = GlocalTextPathNavCMT::load(Weights::random(1, 0.02, &candle_core::Device::Cpu).root(), &cfg)?;
//! let tokenizer = BertTokenizer::from_vocab_file("fixtures/vocab.txt".as_ref(), 200)?;
//! let data = Arc::new(sali_env::WorldData::from_dir(dir)?);
//! let features = SemanticHistogramFeatures::new(data.clone(), None, HistogramConfig::default())?;
//! let scans: Vec<String> = data.scans().map(str::to_owned).collect();
//! let source: Arc<dyn ObservationSource> =
//!     Arc::new(RenderSource::from_world_dir(dir, &scans, Default::default(), Default::default())?);
//! let connectivity = sali_eval::Connectivity::load_all(&dir.join("connectivity"))?;
//! let agent = Agent { model: (&model).into(), tokenizer: &tokenizer, features: &features,
//!                     connectivity: &connectivity, source: Some(source), imagination: None,
//!                     config: AgentConfig::default() };
//! let results = agent.run(&load_episodes(dir, TaskKind::R2r, "val_unseen")?, &mut |_done| {})?;
//! let submission = sali_agent::submission(&results, &connectivity)?; // Vec<sali_eval::SubmissionItem>
//! # Ok(()) }
//! ```

mod agent;
mod controls;
mod duet_real;
mod episodes;
mod error;
mod features;
mod hdf5_features;
mod imagine;
mod mattersim_world;
mod navigator;
mod policy;
mod python_random;
pub mod replay;
mod rollout;
mod rules;
mod world;

pub use agent::{Agent, AgentConfig, EpisodeResult, submission, submission_json};
pub use controls::{RandomWalkConfig, random_objects, random_walk, shuffle_instructions};
pub use duet_real::{
    DUET_MAX_INSTR_LEN, DuetRun, DuetRunConfig, EncodedEpisode, duet_env_order, duet_submission_json, load_duet_model,
    load_encoded_episodes, run_duet,
};
pub use episodes::{
    Episode, TaskKind, annotation_path, load_episodes, r2r_episodes, reverie_episodes, scoring_annotation_path,
};
pub use error::{AgentError, Result};
pub use features::{
    FeatureSource, FileFeatures, HISTOGRAM_RAW_DIM, HistogramConfig, ObjectFeature, SemanticHistogramFeatures,
    ViewpointFeatures,
};
pub use hdf5_features::{Hdf5FeatureConfig, Hdf5FeatureError, Hdf5Features};
pub use imagine::{
    EncodedNode, EncodedTree, ImaginationCache, ImaginationParts, ImaginationStats, MemoryMode, TreeImagination,
    imagined_frame, real_frame,
};
pub use mattersim_world::{CandidateBuffer, MatterSimScans, MatterSimWorld, ObservedStep};
pub use navigator::{
    ModelNavigator, encode_instructions, host_f32, imagination_inputs, navigation_inputs, panorama_inputs,
};
pub use policy::Policy;
pub use python_random::PythonRandom;
pub use rollout::{
    ActionRule, CandidateView, ChoiceContext, Decision, EndReason, EndRule, EpisodeRecord, EpisodeWorld, Imagination,
    ImaginedCounts, NavigationStep, Navigator, PanoramaStep, RealityOnly, RolloutConfig, StepObservation, StepRecord,
    argmax, run_rollout,
};
pub use rules::{Feedback, FeedbackRule, Goal};
pub use world::{SharedSource, SimWorld};

/// The memory's settings and snapshots, as `AgentConfig` / `RolloutConfig` name them.
pub use sali_graph::{ExportConfig, MemoryConfig, MemorySnapshot};

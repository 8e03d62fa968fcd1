//! SALI's hybrid real/imagined topological memory on top of an exact port of DUET's graph map.
//!
//! The real part ([`GraphMap`], [`FloydGraph`]) is DUET's agent-side graph memory, ported literally
//! (cshizhe/VLN-DUET 93e8b23, `map_nav_src/models/graph_utils.py` and the bookkeeping of
//! `r2r/agent.py`): nodes in insertion order, incremental shortest paths relaxed only through visited
//! nodes with DUET's 95959595 "unknown" distance, node embeddings, step ids and `pos7` position
//! features. The imagination part ([`Imagination`]) adds SALI's imagination nodes (paper §3.1.1):
//! parents and Euclidean edges, pruning by `cos(f_i, f_j) - MSE(p_i, p_j)`, a cap N̄, and the nearest
//! navigable node of each. [`build_policy_inputs`] turns a batch of memories into the padded tensors
//! the policy reads (DUET_SPEC §7.1 names, shapes and orders, plus the imagination inputs).
//!
//! [`DuetScene`] parses DUET's reference scenes (also read by `sali-agent`'s replay, which check-parity runs with candle
//! in the loop) and [`teacher_forced_rollout`] replays their teacher-forced rollouts through the memory alone, with
//! the recorded embeddings (this crate's parity test).
//!
//! It does no IO and runs no network: node embeddings come from the caller (the policy's panorama
//! encoder), imagined panoramas are opaque [`PanoramaHandle`]s, and tensors are plain
//! [`HostTensor`]s so this crate does not depend on candle.
//!
//! ```
//! use sali_graph::{Candidate, HybridMemory, MemoryConfig, Observation, PanoramaTokens, SampleInput};
//!
//! let obs = Observation {
//!     viewpoint: "A".into(),
//!     position_in_world: [0.0, 0.0, 0.0],
//!     heading: 0.0,
//!     elevation: 0.0,
//!     candidates: vec![Candidate { viewpoint_id: "B".into(), position_in_world: [0.0, 2.0, 0.0] }],
//! };
//! let mut memory = HybridMemory::new("A", MemoryConfig::default())?;
//! memory.update_graph(&obs)?;
//! let embeds = vec![0.5f32; 3 * 4]; // 3 panorama tokens of size 4, candidate B first
//! let pano = PanoramaTokens { embeds: &embeds, dim: 4, view_lens: 3, obj_lens: 0 };
//! memory.record_step(0, &obs, &pano)?;
//! let inputs = sali_graph::build_policy_inputs(&[SampleInput { memory: &memory, observation: &obs, panorama: pano }])?;
//! assert_eq!(inputs.gmap_vpids[0], vec![None, Some("A".to_string()), Some("B".to_string())]);
//! assert_eq!(inputs.gmap_pair_dists.get(&[0, 1, 2]), Some(2.0));
//! # Ok::<(), sali_graph::GraphError>(())
//! ```

mod duet_scene;
mod error;
mod export;
mod floyd;
mod graph_map;
mod imagination;
mod inputs;
mod memory;
mod observation;
mod pos;
mod tensor;

pub use duet_scene::{
    DuetScene, RolloutKind, RolloutModel, RolloutRecord, SceneRollout, SceneStep, SceneTrajectory, StepPanorama,
    TEACHER_ENDED, teacher_forced_rollout,
};
pub use error::{GraphError, Result};
pub use export::{DistanceSnapshot, EdgeSnapshot, ExportConfig, ImaginedSnapshot, MemorySnapshot, RealNodeSnapshot};
pub use floyd::{FloydGraph, UNKNOWN_DISTANCE};
pub use graph_map::{GraphMap, RealNodeId, euclidean};
pub use imagination::{
    Imagination, ImagineOutcome, ImaginedAttachment, ImaginedId, ImaginedNode, ImaginedNodeSpec, NodeKind, NodeRef,
    PanoramaHandle, PruningConfig, cosine, position_mse, pruning_criterion,
};
pub use inputs::{CAND_IDX_STOP, IDX_NONE, IDX_PAD, PolicyInputs, SampleInput, build_policy_inputs};
pub use memory::{HybridMemory, MemoryConfig};
pub use observation::{Candidate, Observation, PanoramaTokens};
pub use pos::{MAX_DIST, MAX_STEP, POS_DIM, STOP_POS_FTS, pos_fts_row, relative_heading_elevation};
pub use tensor::HostTensor;

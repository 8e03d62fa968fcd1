//! Imagination in the loop (paper §3.2, DESIGN §4.5 / §4.7): at every step, `sali-imagine`'s tree runs from each
//! sample's last K real panoramas; each imagined panorama becomes a node feature the way a real panorama does (its
//! 36 views resampled, the view encoder, the policy's panorama encoder, the mean of the view tokens); the memory
//! prunes, merges and caps the nodes (`sali-graph`).
//!
//! What is computed once: the tree's output (node positions and the imagined views' encoder features) depends only
//! on the scan, the history viewpoints and the tree's settings, so an [`ImaginationCache`] shared by the runs of an
//! ablation never imagines the same thing twice. The panorama encoder runs every step (its angle features are
//! relative to the agent's heading). Imagined panoramas are dropped once encoded; nodes keep features only.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use candle_core::{D, Device, Tensor};
use nalgebra::Point3;
use rayon::prelude::*;
use sali_env::{Frame, NUM_VIEWS, ObservationSource, ViewConfig, view_angles, views_from_panorama};
use sali_graph::{HybridMemory, ImaginedNodeSpec, NodeKind, NodeRef, PanoramaHandle};
use sali_imagine::{ImaginationTree, ImaginedNode, ImaginedPano};
use sali_policy::{GlocalTextPathNavCMT, PanoramaInputs, ViewEncoder, ViewPixels, views_tensor};
use sali_projector::{Channel, PanoFrame, PanoPose, PanoSize};
use serde::{Deserialize, Serialize};

use crate::error::{AgentError, Result};
use crate::rollout::{Imagination, StepObservation};

/// Which memory the agent keeps (the paper's Table 2 rows).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum MemoryMode {
    /// Real nodes only: no imagination runs (M = 0).
    #[default]
    Reality,
    /// Unvisited nodes carry imagined features only: every panorama imagined at a navigable node replaces that
    /// node's real feature (no pruning against it); farther imagination nodes are pruned as in hybrid.
    Imagination,
    /// Real and imagined nodes: imagined panoramas merge into the nodes they match (pruning, paper eq. 1).
    Hybrid,
}

impl MemoryMode {
    /// The flag's name.
    pub fn name(self) -> &'static str {
        match self {
            MemoryMode::Reality => "reality",
            MemoryMode::Imagination => "imagination",
            MemoryMode::Hybrid => "hybrid",
        }
    }
}

/// The models that turn imagined panoramas into node features, and the settings they run with.
#[derive(Debug, Clone, Copy)]
pub struct ImaginationParts<'a> {
    /// The recurrent imagination tree (its config holds M, K, the per-step cap and the ablation switches).
    pub tree: &'a ImaginationTree,
    /// The view encoder that made the real views' features (imagined views go through the same one).
    pub encoder: &'a ViewEncoder,
    /// The views resampled from an imagined panorama (the encoder's input size, 60° vertical field of view).
    pub views: ViewConfig,
    /// Shared across runs with the same tree and encoder; `None`: no caching.
    pub cache: Option<&'a ImaginationCache>,
}

/// One imagined node as the cache keeps it: where, from which parent, and its views' encoder features.
#[derive(Debug, Clone, PartialEq)]
pub struct EncodedNode {
    /// World position.
    pub position: [f64; 3],
    /// Index of the parent in the same tree; `None` = imagined at the navigable neighbour `neighbour`.
    pub parent: Option<usize>,
    /// For step-1 nodes, the index of the observation's candidate imagined.
    pub neighbour: Option<usize>,
    /// Imagination step, 1-based.
    pub step: usize,
    /// `[36, F]` view-encoder features, views in index order.
    pub view_features: Vec<f32>,
}

/// The tree's output for one history, encoded.
pub type EncodedTree = Arc<Vec<EncodedNode>>;

/// A tree to imagine: its cache key and, per neighbour position, the observation's candidate index.
#[derive(Debug, Clone)]
struct TreeRequest {
    key: (String, Vec<String>),
    neighbours: Vec<usize>,
}

/// A request's tree, imagined and encoded, with what it cost.
struct Imagined {
    sample: usize,
    nodes: Vec<EncodedNode>,
    tree_seconds: f64,
    encode_seconds: f64,
}

/// Trees already imagined, by scan, history viewpoints (oldest first) and the neighbours imagined, with counters.
#[derive(Debug, Default)]
pub struct ImaginationCache {
    trees: Mutex<HashMap<(String, Vec<String>), EncodedTree>>,
    stats: Mutex<ImaginationStats>,
}

/// What imagination cost.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct ImaginationStats {
    /// Trees imagined (cache misses).
    pub trees: usize,
    /// Trees served from the cache.
    pub cache_hits: usize,
    /// Panoramas imagined.
    pub panoramas: usize,
    /// Seconds in the tree (structure, room, SPADE, waypoints, splatting).
    pub tree_seconds: f64,
    /// Seconds resampling and encoding imagined views.
    pub encode_seconds: f64,
}

impl ImaginationCache {
    /// An empty cache.
    pub fn new() -> Self {
        Self::default()
    }

    /// The counters so far.
    pub fn stats(&self) -> ImaginationStats {
        *self.stats.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn get(&self, key: &(String, Vec<String>)) -> Option<EncodedTree> {
        self.trees.lock().unwrap_or_else(|p| p.into_inner()).get(key).cloned()
    }

    fn insert(&self, key: (String, Vec<String>), tree: EncodedTree) {
        self.trees.lock().unwrap_or_else(|p| p.into_inner()).insert(key, tree);
    }

    fn count(&self, f: impl FnOnce(&mut ImaginationStats)) {
        f(&mut self.stats.lock().unwrap_or_else(|p| p.into_inner()));
    }
}

/// A real panorama as the projector's world-aligned frame with its RGB (sali-env panoramas are world-aligned).
pub fn real_frame(frame: &Frame, position: [f64; 3]) -> Result<PanoFrame> {
    let size = PanoSize::new(frame.height).map_err(|e| AgentError::Config(format!("real panorama: {e}")))?;
    if frame.width != size.width() {
        return Err(AgentError::Config(format!("real panorama is {} × {}, not H × 2H", frame.height, frame.width)));
    }
    let pose = PanoPose::world_aligned(Point3::new(position[0], position[1], position[2]))
        .map_err(|e| AgentError::Config(format!("real panorama pose: {e}")))?;
    PanoFrame::new(size, pose, frame.depth.clone(), frame.semantic.clone())
        .and_then(|f| f.with_channel(Channel::rgb(frame.rgb.clone())))
        .map_err(|e| AgentError::Config(format!("real panorama: {e}")))
}

/// An imagined panorama as a renderer frame (no instances), so the same view resampling applies.
pub fn imagined_frame(p: &ImaginedPano) -> Frame {
    let n = p.depth_m.len();
    Frame {
        height: p.height,
        width: 2 * p.height,
        rgb: p.rgb.clone(),
        depth: p.depth_m.clone(),
        semantic: p.semantics.clone(),
        instance: vec![0; n],
    }
}

/// The [`Imagination`] of the loop: the tree, the encoders and the memory mode.
pub struct TreeImagination<'a> {
    parts: ImaginationParts<'a>,
    policy: &'a GlocalTextPathNavCMT,
    source: Arc<dyn ObservationSource>,
    mode: MemoryMode,
    /// Per sample: the real frames seen so far (viewpoint, frame), the last K kept.
    history: Vec<Vec<(String, Arc<PanoFrame>)>>,
    next_handle: u64,
    own_cache: ImaginationCache,
}

impl std::fmt::Debug for TreeImagination<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TreeImagination").field("mode", &self.mode).finish_non_exhaustive()
    }
}

impl<'a> TreeImagination<'a> {
    /// Imagination for a batch of `batch` samples; `mode` must not be reality.
    pub fn new(
        parts: ImaginationParts<'a>,
        policy: &'a GlocalTextPathNavCMT,
        source: Arc<dyn ObservationSource>,
        mode: MemoryMode,
        batch: usize,
    ) -> Result<Self> {
        if mode == MemoryMode::Reality {
            return Err(AgentError::Config("imagination with memory `reality`".into()));
        }
        let enc = parts.encoder.config();
        if enc.feature_size != policy.config().image_feat_size {
            return Err(AgentError::Config(format!(
                "view encoder features {} != the policy's image_feat_size {}",
                enc.feature_size,
                policy.config().image_feat_size
            )));
        }
        if [parts.views.width, parts.views.height] != [enc.width, enc.height] {
            return Err(AgentError::Config(format!(
                "imagined views of {}x{} for a view encoder of {}x{}",
                parts.views.width, parts.views.height, enc.width, enc.height
            )));
        }
        Ok(Self {
            parts,
            policy,
            source,
            mode,
            history: vec![Vec::new(); batch],
            next_handle: 0,
            own_cache: ImaginationCache::new(),
        })
    }

    fn cache(&self) -> &ImaginationCache {
        self.parts.cache.unwrap_or(&self.own_cache)
    }

    /// Record the sample's current real panorama (once per viewpoint arrival) and keep the last K.
    fn observe(&mut self, i: usize, obs: &StepObservation) -> Result<()> {
        let vp = &obs.observation.viewpoint;
        if self.history[i].last().is_some_and(|(v, _)| v == vp) {
            return Ok(());
        }
        let frame = self.source.panorama(&obs.scan, vp)?;
        let k = self.parts.tree.config().history;
        let h = &mut self.history[i];
        h.push((vp.clone(), Arc::new(real_frame(&frame, obs.observation.position_in_world)?)));
        let excess = h.len().saturating_sub(k);
        h.drain(..excess);
        Ok(())
    }

    /// What sample `i` imagines at this step: the cache key (scan, history viewpoints, the unvisited candidates
    /// imagined at) and the candidate index of each neighbour position. Visited neighbours are skipped: their real
    /// panorama wins over any imagined one (the memory would drop it).
    fn request(&self, i: usize, obs: &StepObservation, memory: &HybridMemory) -> Result<TreeRequest> {
        let mut neighbours = Vec::new();
        let mut ids = Vec::new();
        for (j, c) in obs.observation.candidates.iter().enumerate() {
            let node = memory.graph().node(&c.viewpoint_id)?;
            if memory.kind(NodeRef::Real(node))? == NodeKind::Navigable {
                neighbours.push(j);
                ids.push(c.viewpoint_id.clone());
            }
        }
        let mut key_vps: Vec<String> = self.history[i].iter().map(|(v, _)| v.clone()).collect();
        key_vps.push(String::new()); // separates the history from the neighbours
        key_vps.extend(ids);
        Ok(TreeRequest { key: (obs.scan.clone(), key_vps), neighbours })
    }

    /// Imagine and encode one request (a cache miss).
    fn imagine_request(&self, i: usize, obs: &StepObservation, req: &TreeRequest) -> Result<Imagined> {
        let start = Instant::now();
        let frames: Vec<PanoFrame> = self.history[i].iter().map(|(_, f)| (**f).clone()).collect();
        let positions: Vec<Point3<f64>> = req
            .neighbours
            .iter()
            .map(|&j| {
                let p = obs.observation.candidates[j].position_in_world;
                Point3::new(p[0], p[1], p[2])
            })
            .collect();
        let nodes = self.parts.tree.imagine(&frames, &positions).map_err(|e| {
            AgentError::Config(format!("imagination at {}/{}: {e}", obs.scan, obs.observation.viewpoint))
        })?;
        let tree_seconds = start.elapsed().as_secs_f64();
        let start = Instant::now();
        let mut encoded = self.encode(&nodes)?;
        // The tree numbers neighbours within the request; the memory wants the observation's candidate index.
        for n in &mut encoded {
            n.neighbour = n.neighbour.map(|k| req.neighbours[k]);
        }
        Ok(Imagined { sample: i, nodes: encoded, tree_seconds, encode_seconds: start.elapsed().as_secs_f64() })
    }

    /// The 36 views of every imagined panorama through the view encoder.
    fn encode(&self, nodes: &[ImaginedNode]) -> Result<Vec<EncodedNode>> {
        if nodes.is_empty() {
            return Ok(Vec::new());
        }
        let frames: Vec<Vec<Frame>> =
            nodes.iter().map(|n| views_from_panorama(&imagined_frame(&n.panorama), &self.parts.views)).collect();
        let pixels: Vec<(ViewPixels<'_>, Option<sali_policy::PixelBox>)> = frames
            .iter()
            .flatten()
            .map(|f| (ViewPixels { height: f.height, width: f.width, rgb: &f.rgb, depth: &f.depth }, None))
            .collect();
        let enc = self.parts.encoder.config();
        let fts = self.parts.encoder.forward(&views_tensor(&pixels, enc, &Device::Cpu)?)?.flatten_all()?.to_vec1()?;
        let per = NUM_VIEWS * enc.feature_size;
        Ok(nodes
            .iter()
            .enumerate()
            .map(|(k, n)| EncodedNode {
                position: [n.position.x, n.position.y, n.position.z],
                parent: n.parent,
                neighbour: n.neighbour,
                step: n.step,
                view_features: fts[k * per..(k + 1) * per].to_vec(),
            })
            .collect())
    }

    /// The policy's panorama encoder over each node's 36 imagined views (angles relative to the sample's heading),
    /// the mean of the view tokens: the node feature, as a visited node's embedding is the mean of its tokens.
    fn node_features(&self, trees: &[(usize, EncodedTree)], obs: &[StepObservation]) -> Result<Vec<Vec<Vec<f32>>>> {
        let f = self.parts.encoder.config().feature_size;
        let rows: Vec<(usize, &EncodedNode)> = trees.iter().flat_map(|(i, t)| t.iter().map(move |n| (*i, n))).collect();
        if rows.is_empty() {
            return Ok(trees.iter().map(|_| Vec::new()).collect());
        }
        let n = rows.len();
        let mut views = Vec::with_capacity(n * NUM_VIEWS * f);
        let mut loc = Vec::with_capacity(n * NUM_VIEWS * 7);
        for (i, node) in &rows {
            views.extend_from_slice(&node.view_features);
            let (base_h, base_e) = view_angles(obs[*i].view_index);
            for ix in 0..NUM_VIEWS {
                let (h, e) = view_angles(ix);
                let (h, e) = ((h - base_h) as f32, (e - base_e) as f32);
                loc.extend_from_slice(&[h.sin(), h.cos(), e.sin(), e.cos(), 1.0, 1.0, 1.0]);
            }
        }
        let dev = Device::Cpu;
        let with_objects = self.policy.config().has_objects();
        let inputs = PanoramaInputs {
            view_img_fts: Tensor::from_vec(views, (n, NUM_VIEWS, f), &dev)?,
            obj_img_fts: if with_objects {
                Some(Tensor::zeros((n, 0, f), candle_core::DType::F32, &dev)?)
            } else {
                None
            },
            loc_fts: Tensor::from_vec(loc, (n, NUM_VIEWS, 7), &dev)?,
            nav_types: Tensor::zeros((n, NUM_VIEWS), candle_core::DType::I64, &dev)?,
            view_lens: Tensor::full(NUM_VIEWS as i64, n, &dev)?,
            obj_lens: if with_objects { Some(Tensor::zeros(n, candle_core::DType::I64, &dev)?) } else { None },
        };
        let embeds = self.policy.forward_panorama(&inputs)?.pano_embeds.mean(D::Minus2)?.to_vec2::<f32>()?;
        let mut out: Vec<Vec<Vec<f32>>> = trees.iter().map(|_| Vec::new()).collect();
        let mut k = 0;
        for (slot, (_, t)) in trees.iter().enumerate() {
            for _ in t.iter() {
                out[slot].push(embeds[k].clone());
                k += 1;
            }
        }
        Ok(out)
    }

    /// Put one sample's imagined nodes into its memory, parents before children.
    fn insert(
        &mut self,
        memory: &mut HybridMemory,
        obs: &StepObservation,
        tree: &[EncodedNode],
        features: Vec<Vec<f32>>,
    ) -> Result<()> {
        let mut placed: Vec<Option<NodeRef>> = Vec::with_capacity(tree.len());
        for (node, feature) in tree.iter().zip(features) {
            let handle = PanoramaHandle(self.next_handle);
            self.next_handle += 1;
            let parent = match (node.parent, node.neighbour) {
                (Some(p), _) => placed.get(p).copied().flatten(),
                (None, Some(j)) => {
                    let cand = obs.observation.candidates.get(j).ok_or_else(|| {
                        AgentError::Config(format!("imagined neighbour {j} of {}", obs.observation.viewpoint))
                    })?;
                    Some(NodeRef::Real(memory.graph().node(&cand.viewpoint_id)?))
                }
                (None, None) => None,
            };
            // A parent that is visited (or dropped) cannot take imagined children: the real panorama there wins.
            let Some(parent) =
                parent.filter(|&p| memory.kind(p).is_ok_and(|k| !matches!(k, NodeKind::Visited | NodeKind::Current)))
            else {
                placed.push(None);
                continue;
            };
            let at_neighbour = node.parent.is_none();
            if let (MemoryMode::Imagination, true, NodeRef::Real(n)) = (self.mode, at_neighbour, parent) {
                memory.attach_imagined(n, feature, handle)?;
                placed.push(Some(parent));
                continue;
            }
            let outcome = memory.imagine(ImaginedNodeSpec {
                parent,
                position_in_world: node.position,
                feature,
                panorama: handle,
            })?;
            placed.push(outcome.resulting_node());
        }
        Ok(())
    }
}

impl Imagination for TreeImagination<'_> {
    fn imagine(
        &mut self,
        _t: usize,
        observations: &[StepObservation],
        memories: &mut [HybridMemory],
        ended: &[bool],
    ) -> Result<()> {
        if self.parts.tree.config().steps == 0 {
            return Ok(());
        }
        if observations.len() != self.history.len() || memories.len() != self.history.len() {
            return Err(AgentError::Config(format!(
                "imagination for {} samples got {} observations and {} memories",
                self.history.len(),
                observations.len(),
                memories.len()
            )));
        }
        // Cache hits now; misses imagined in parallel across the batch (each tree is sequential inside).
        let mut trees: Vec<(usize, Option<EncodedTree>, TreeRequest)> = Vec::new();
        for (i, obs) in observations.iter().enumerate() {
            if ended[i] {
                continue;
            }
            self.observe(i, obs)?;
            let req = self.request(i, obs, &memories[i])?;
            let hit = self.cache().get(&req.key);
            if hit.is_some() {
                self.cache().count(|s| s.cache_hits += 1);
            }
            trees.push((i, hit, req));
        }
        let this = &*self;
        let imagined: Vec<Result<Imagined>> = trees
            .par_iter()
            .filter(|(_, hit, _)| hit.is_none())
            .map(|(i, _, req)| this.imagine_request(*i, &observations[*i], req))
            .collect();
        for r in imagined {
            let Imagined { sample: i, nodes, tree_seconds, encode_seconds } = r?;
            let slot = trees
                .iter_mut()
                .find(|(k, hit, _)| *k == i && hit.is_none())
                .ok_or_else(|| AgentError::Config(format!("imagination: no request for sample {i}")))?;
            let tree = Arc::new(nodes);
            self.cache().count(|s| {
                s.trees += 1;
                s.panoramas += tree.len();
                s.tree_seconds += tree_seconds;
                s.encode_seconds += encode_seconds;
            });
            self.cache().insert(slot.2.key.clone(), tree.clone());
            slot.1 = Some(tree);
        }
        let trees: Vec<(usize, EncodedTree)> = trees.into_iter().filter_map(|(i, t, _)| t.map(|t| (i, t))).collect();
        let start = Instant::now();
        let features = self.node_features(&trees, observations)?;
        for ((i, tree), feats) in trees.iter().zip(features) {
            self.insert(&mut memories[*i], &observations[*i], tree, feats)?;
        }
        let seconds = start.elapsed().as_secs_f64();
        self.cache().count(|s| s.encode_seconds += seconds);
        Ok(())
    }
}

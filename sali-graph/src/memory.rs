//! The hybrid memory: DUET's graph map plus SALI's imagination nodes, pruning and distances.

use serde::{Deserialize, Serialize};

use crate::error::{GraphError, Result};
use crate::floyd::UNKNOWN_DISTANCE;
use crate::graph_map::{GraphMap, RealNodeId, euclidean};
use crate::imagination::{
    Imagination, ImagineOutcome, ImaginedAttachment, ImaginedId, ImaginedNode, ImaginedNodeSpec, NodeKind, NodeRef,
    PanoramaHandle, PruningConfig, mean_feature, pruning_criterion,
};
use crate::observation::{Observation, PanoramaTokens};

/// Settings of the hybrid memory.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct MemoryConfig {
    /// Merge rule and capacity of the imagination nodes.
    pub pruning: PruningConfig,
}

/// SALI's real/imagined topological memory for one episode.
///
/// The real part ([`GraphMap`]) is never modified by anything imagination does, so with no
/// imagination nodes the policy inputs are exactly DUET's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HybridMemory {
    graph: GraphMap,
    imagination: Imagination,
    config: MemoryConfig,
}

/// One step of an ancestry walk: a node, and the distance and edge count from the walk's start.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Ancestor {
    node: NodeRef,
    dist: f64,
    steps: usize,
}

/// A node's way up to the real node its imagination tree hangs from.
#[derive(Debug, Clone)]
pub(crate) struct Chain {
    links: Vec<Ancestor>,
    pub(crate) root: RealNodeId,
}

impl Chain {
    /// Distance and edge count from the node to its root.
    pub(crate) fn to_root(&self) -> (f64, usize) {
        let last = self.links[self.links.len() - 1];
        (last.dist, last.steps)
    }
}

impl HybridMemory {
    /// An empty memory for an episode that starts at `start_vp`.
    pub fn new(start_vp: impl Into<String>, config: MemoryConfig) -> Result<Self> {
        config.pruning.validate()?;
        Ok(Self { graph: GraphMap::new(start_vp), imagination: Imagination::default(), config })
    }

    /// Reads a memory from the JSON [`HybridMemory::to_json`] wrote, checking that it fits together.
    ///
    /// Inconsistent imagination data gives [`GraphError::CorruptMemory`]; an inconsistent graph part
    /// is refused while serde reads it, as [`GraphError::Serialization`] with a "corrupt memory" reason.
    pub fn from_json(json: &str) -> Result<Self> {
        let memory: Self =
            serde_json::from_str(json).map_err(|e| GraphError::Serialization { reason: e.to_string() })?;
        memory.config.pruning.validate()?;
        memory.check_imagination()?;
        Ok(memory)
    }

    /// Parents exist and are older than their children (so ancestry walks end), features fit.
    fn check_imagination(&self) -> Result<()> {
        let corrupt = |reason: String| Err(GraphError::CorruptMemory { reason });
        for (&id, node) in &self.imagination.nodes {
            if node.id != id || id.0 >= self.imagination.next_id {
                return corrupt(format!("imagined node {} is filed under a wrong id", id.0));
            }
            let parent_ok = match node.parent {
                NodeRef::Real(p) => p.0 < self.graph.len(),
                NodeRef::Imagined(p) => p < id && self.imagination.nodes.contains_key(&p),
            };
            if !parent_ok {
                return corrupt(format!("imagined node {} has no valid parent", id.0));
            }
            if self.feature_dim().is_some_and(|d| d != node.feature.len()) {
                return corrupt(format!("imagined node {} has a feature of the wrong size", id.0));
            }
        }
        if let Some((n, _)) = self.imagination.attachments.iter().find(|(n, _)| n.0 >= self.graph.len()) {
            return corrupt(format!("an attachment points at missing real node {}", n.0));
        }
        if self.imagination.len() > self.config.pruning.max_imagined {
            return corrupt("more imagination nodes than max_imagined".into());
        }
        Ok(())
    }

    /// The whole memory as JSON (lossless; see [`crate::MemorySnapshot`] for the picture-oriented snapshot).
    pub fn to_json(&self) -> Result<String> {
        serde_json::to_string(self).map_err(|e| GraphError::Serialization { reason: e.to_string() })
    }

    /// The real part.
    pub fn graph(&self) -> &GraphMap {
        &self.graph
    }

    /// The imagination part.
    pub fn imagination(&self) -> &Imagination {
        &self.imagination
    }

    /// The settings.
    pub fn config(&self) -> &MemoryConfig {
        &self.config
    }

    /// DUET's `update_graph(ob)`: at episode start and after every move.
    pub fn update_graph(&mut self, obs: &Observation) -> Result<RealNodeId> {
        self.graph.update_graph(obs)
    }

    /// DUET's per-step node bookkeeping at step `t` (see [`GraphMap::record_step`]).
    pub fn record_step(&mut self, t: usize, obs: &Observation, pano: &PanoramaTokens<'_>) -> Result<()> {
        self.graph.record_step(t, obs, pano)
    }

    /// Records the policy's stop probability at a node.
    pub fn record_stop_prob(&mut self, node: RealNodeId, prob: f32) -> Result<()> {
        self.graph.record_stop_prob(node, prob)
    }

    /// The kind of any node.
    pub fn kind(&self, node: NodeRef) -> Result<NodeKind> {
        match node {
            NodeRef::Real(n) => {
                self.graph.viewpoint(n)?;
                Ok(if self.graph.current() == Some(n) {
                    NodeKind::Current
                } else if self.graph.is_visited(n) {
                    NodeKind::Visited
                } else {
                    NodeKind::Navigable
                })
            }
            NodeRef::Imagined(id) => self.imagination.get(id).map(|_| NodeKind::Imagined),
        }
    }

    /// The nodes an action may target besides stop: every navigable node, in gmap order.
    /// Imagination nodes are never among them.
    pub fn action_targets(&self) -> Vec<RealNodeId> {
        (0..self.graph.len()).map(RealNodeId).filter(|&n| !self.graph.is_visited(n)).collect()
    }

    /// Position of any node.
    pub fn position(&self, node: NodeRef) -> Result<[f64; 3]> {
        match node {
            NodeRef::Real(n) => self.graph.position(n),
            NodeRef::Imagined(id) => Ok(self.imagination.get(id)?.position_in_world),
        }
    }

    /// The feature pruning compares: an imagination node's feature, a navigable node's attached
    /// (merged) feature if it has one, else the node's DUET embedding.
    pub fn feature(&self, node: NodeRef) -> Result<Vec<f32>> {
        match node {
            NodeRef::Real(n) => match self.imagination.attachment(n) {
                Some(att) => Ok(att.feature.clone()),
                None => self.graph.node_embed(n),
            },
            NodeRef::Imagined(id) => Ok(self.imagination.get(id)?.feature.clone()),
        }
    }

    fn describe(&self, node: NodeRef) -> String {
        match node {
            NodeRef::Real(n) => {
                self.graph.viewpoint(n).map(str::to_owned).unwrap_or_else(|_| format!("real node {}", n.0))
            }
            NodeRef::Imagined(id) => format!("imagined node {}", id.0),
        }
    }

    fn feature_dim(&self) -> Option<usize> {
        self.graph.embed_dim().or_else(|| self.imagination.nodes().next().map(|n| n.feature.len()))
    }

    /// Adds an imagination node, pruning it against every existing node (paper eq. 1).
    ///
    /// The best-matching node `j` (highest criterion; real nodes first, then imagination nodes by
    /// id, on ties) decides: above the threshold an imagination `j` absorbs it (features averaged,
    /// stays imagined), a navigable `j` gets the merged information attached (stays navigable),
    /// a visited or current `j` drops it. Otherwise it is inserted, evicting to stay within N̄.
    pub fn imagine(&mut self, spec: ImaginedNodeSpec) -> Result<ImagineOutcome> {
        let parent_name = self.describe(spec.parent);
        let parent_kind = self.kind(spec.parent)?;
        if matches!(parent_kind, NodeKind::Visited | NodeKind::Current) {
            return Err(GraphError::InvalidParent { parent: parent_name, kind: parent_kind.name() });
        }
        if spec.position_in_world.iter().any(|v| !v.is_finite()) {
            return Err(GraphError::NonFinite { what: "imagined position", item: format!("child of {parent_name}") });
        }
        if spec.feature.iter().any(|v| !v.is_finite()) {
            return Err(GraphError::NonFinite { what: "imagined feature", item: format!("child of {parent_name}") });
        }
        if let Some(d) = self.feature_dim()
            && d != spec.feature.len()
        {
            return Err(GraphError::DimensionMismatch {
                what: "imagined feature",
                item: format!("child of {parent_name}"),
                expected: d,
                got: spec.feature.len(),
            });
        }

        if let Some((j, criterion)) = self.best_match(&spec)?
            && criterion > self.config.pruning.merge_threshold
        {
            return self.merge(spec, j, criterion);
        }
        self.insert(spec)
    }

    /// The existing node with the highest pruning criterion against the proposal.
    fn best_match(&self, spec: &ImaginedNodeSpec) -> Result<Option<(NodeRef, f64)>> {
        let mut best: Option<(NodeRef, f64)> = None;
        let mut consider = |node: NodeRef, feature: &[f32], position: [f64; 3]| {
            let c = pruning_criterion(&spec.feature, spec.position_in_world, feature, position);
            if best.is_none_or(|(_, b)| c > b) {
                best = Some((node, c));
            }
        };
        for i in 0..self.graph.len() {
            let n = RealNodeId(i);
            let position = self.graph.position(n)?;
            match self.imagination.attachment(n) {
                Some(att) => consider(NodeRef::Real(n), &att.feature, position),
                // The sum points where the mean does: same cosine, no division.
                None => match self.graph.embed_sum(n) {
                    Some(sum) => consider(NodeRef::Real(n), sum, position),
                    None => continue, // never embedded: nothing to compare with
                },
            }
        }
        for node in self.imagination.nodes() {
            consider(NodeRef::Imagined(node.id), &node.feature, node.position_in_world);
        }
        Ok(best)
    }

    fn merge(&mut self, spec: ImaginedNodeSpec, into: NodeRef, criterion: f64) -> Result<ImagineOutcome> {
        match into {
            NodeRef::Imagined(id) => {
                let node = self.imagination.nodes.get_mut(&id).ok_or(GraphError::UnknownImagined { id: id.0 })?;
                node.feature = mean_feature(&node.feature, &spec.feature);
                node.panoramas.push(spec.panorama);
                node.merges += 1;
                Ok(ImagineOutcome::MergedIntoImagined { id, criterion })
            }
            NodeRef::Real(n) if self.graph.is_visited(n) => {
                Ok(ImagineOutcome::AbsorbedByVisited { node: n, criterion })
            }
            NodeRef::Real(n) => {
                let base = self.feature(NodeRef::Real(n))?;
                let att = self.imagination.attachments.entry(n).or_insert_with(|| ImaginedAttachment {
                    feature: Vec::new(),
                    panoramas: Vec::new(),
                    merges: 0,
                });
                att.feature = mean_feature(&base, &spec.feature);
                att.panoramas.push(spec.panorama);
                att.merges += 1;
                Ok(ImagineOutcome::MergedIntoNavigable { node: n, criterion })
            }
        }
    }

    fn insert(&mut self, spec: ImaginedNodeSpec) -> Result<ImagineOutcome> {
        let mut evicted = None;
        if self.imagination.len() >= self.config.pruning.max_imagined {
            // Oldest leaf first; the proposal's parent is about to gain a child, so it stays.
            let victim = self
                .imagination
                .nodes()
                .map(|n| n.id)
                .find(|&id| spec.parent != NodeRef::Imagined(id) && !self.imagination.has_children(id));
            match victim {
                Some(id) if self.config.pruning.max_imagined > 0 => {
                    self.imagination.nodes.remove(&id);
                    evicted = Some(id);
                }
                _ => return Ok(ImagineOutcome::Rejected),
            }
        }
        let parent_position = self.position(spec.parent)?;
        let level = match spec.parent {
            NodeRef::Real(_) => 1,
            NodeRef::Imagined(p) => self.imagination.get(p)?.level + 1,
        };
        let id = ImaginedId(self.imagination.next_id);
        self.imagination.next_id += 1;
        self.imagination.nodes.insert(
            id,
            ImaginedNode {
                id,
                parent: spec.parent,
                position_in_world: spec.position_in_world,
                edge_to_parent: euclidean(parent_position, spec.position_in_world),
                feature: spec.feature,
                panoramas: vec![spec.panorama],
                level,
                merges: 0,
            },
        );
        Ok(ImagineOutcome::Inserted { id, evicted })
    }

    /// Attaches an imagined panorama's feature to a navigable node without pruning and without its real
    /// embedding: the "imagination only" memory of the paper's Table 2, where unvisited nodes carry imagined
    /// features alone. A second attachment averages with the first (both imagined).
    pub fn attach_imagined(&mut self, node: RealNodeId, feature: Vec<f32>, panorama: PanoramaHandle) -> Result<()> {
        let name = self.describe(NodeRef::Real(node));
        let kind = self.kind(NodeRef::Real(node))?;
        if kind != NodeKind::Navigable {
            return Err(GraphError::InvalidParent { parent: name, kind: kind.name() });
        }
        if feature.iter().any(|v| !v.is_finite()) {
            return Err(GraphError::NonFinite { what: "imagined feature", item: name });
        }
        if let Some(d) = self.feature_dim()
            && d != feature.len()
        {
            return Err(GraphError::DimensionMismatch {
                what: "imagined feature",
                item: name,
                expected: d,
                got: feature.len(),
            });
        }
        let att = self.imagination.attachments.entry(node).or_insert_with(|| ImaginedAttachment {
            feature: Vec::new(),
            panoramas: Vec::new(),
            merges: 0,
        });
        att.feature = if att.feature.is_empty() { feature } else { mean_feature(&att.feature, &feature) };
        att.panoramas.push(panorama);
        att.merges += 1;
        Ok(())
    }

    /// Drops every imagination node and attachment (e.g. before re-imagining from a new pose).
    pub fn clear_imagination(&mut self) {
        let next_id = self.imagination.next_id;
        self.imagination = Imagination { next_id, ..Imagination::default() };
    }

    /// The navigable node nearest (Euclidean) to an imagination node, where the policy adds its
    /// score; `None` when no node is navigable. Ties go to the earlier node.
    pub fn nearest_navigable(&self, id: ImaginedId) -> Result<Option<RealNodeId>> {
        let p = self.imagination.get(id)?.position_in_world;
        self.nearest_of(p, &self.action_targets())
    }

    /// The node of `candidates` nearest to `p` (first on ties).
    pub(crate) fn nearest_of(&self, p: [f64; 3], candidates: &[RealNodeId]) -> Result<Option<RealNodeId>> {
        let mut best: Option<(RealNodeId, f64)> = None;
        for &n in candidates {
            let d = euclidean(p, self.graph.position(n)?);
            if best.is_none_or(|(_, bd)| d < bd) {
                best = Some((n, d));
            }
        }
        Ok(best.map(|(n, _)| n))
    }

    /// The chain from a node up to its real root, with cumulative edge lengths.
    pub(crate) fn chain(&self, node: NodeRef) -> Result<Chain> {
        let mut links = vec![Ancestor { node, dist: 0.0, steps: 0 }];
        let mut cur = match node {
            NodeRef::Real(root) => {
                self.graph.viewpoint(root)?;
                return Ok(Chain { links, root });
            }
            NodeRef::Imagined(id) => self.imagination.get(id)?,
        };
        loop {
            let last = links[links.len() - 1];
            links.push(Ancestor { node: cur.parent, dist: last.dist + cur.edge_to_parent, steps: last.steps + 1 });
            match cur.parent {
                NodeRef::Real(root) => return Ok(Chain { links, root }),
                // Parents are older than their children, so this walk ends; refuse anything else
                // (only a hand-made or corrupted memory can have it).
                NodeRef::Imagined(p) if p < cur.id => cur = self.imagination.get(p)?,
                NodeRef::Imagined(_) => {
                    return Err(GraphError::CorruptMemory {
                        reason: format!("imagined node {} has a parent that is not older", cur.id.0),
                    });
                }
            }
        }
    }

    /// Hybrid distance between two chained nodes; the edge count only when `count_steps`.
    pub(crate) fn chain_distance(&self, a: &Chain, b: &Chain, count_steps: bool) -> Result<(f64, usize)> {
        // A common ancestor (the tree path) is the only way between two nodes of one tree.
        for x in &a.links {
            if let Some(y) = b.links.iter().find(|y| y.node == x.node) {
                return Ok((x.dist + y.dist, x.steps + y.steps));
            }
        }
        let (ra, rb) = (a.links[a.links.len() - 1], b.links[b.links.len() - 1]);
        let d = self.graph.distance(a.root, b.root)?;
        if d >= UNKNOWN_DISTANCE {
            return Ok((UNKNOWN_DISTANCE, ra.steps + rb.steps + 1));
        }
        let steps = if count_steps { ra.steps + self.graph.path_len(a.root, b.root)? + rb.steps } else { 0 };
        Ok((ra.dist + d + rb.dist, steps))
    }

    /// Distance and edge count over the hybrid graph: FloydGraph distances between real nodes
    /// (DUET's values, unknown = 95959595) plus the Euclidean parent edges of imagination nodes.
    /// A pair with no known real connection reads as [`UNKNOWN_DISTANCE`].
    pub fn hybrid_distance(&self, a: NodeRef, b: NodeRef) -> Result<(f64, usize)> {
        self.chain_distance(&self.chain(a)?, &self.chain(b)?, true)
    }
}

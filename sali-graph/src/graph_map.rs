//! DUET's `GraphMap`: the real part of the memory, ported literally.
//!
//! Mirrors `map_nav_src/models/graph_utils.py::GraphMap` and the node bookkeeping of
//! `map_nav_src/r2r/agent.py::GMapNavAgent.rollout` (cshizhe/VLN-DUET 93e8b23):
//! nodes in insertion order (DUET's `node_positions` dict), FloydGraph distances, node embeddings
//! (visited: mean of its panorama tokens; unvisited: running mean of the candidate tokens it was seen
//! in), step ids (last step, 1-based, at which the node was current) and stop probabilities.

use std::collections::HashMap;

use serde::{Deserialize, Serialize};

use crate::error::{GraphError, Result};
use crate::floyd::FloydGraph;
use crate::observation::{Observation, PanoramaTokens};
use crate::pos::{POS_DIM, STOP_POS_FTS, pos_fts_row};

/// Index of a real node: its position in DUET's insertion order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct RealNodeId(pub usize);

/// DUET's `[sum, count]` node embedding.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct NodeEmbed {
    sum: Vec<f32>,
    count: u32,
}

/// The real (observed) topological map, exactly as DUET keeps it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "GraphMapRepr")]
pub struct GraphMap {
    start_vp: String,
    ids: Vec<String>,
    #[serde(skip)]
    index: HashMap<String, usize>,
    positions: Vec<[f64; 3]>,
    floyd: FloydGraph,
    embeds: Vec<Option<NodeEmbed>>,
    step_ids: Vec<Option<i64>>,
    stop_probs: Vec<Option<f32>>,
    /// Order in which stop probabilities were first recorded (DUET's `node_stop_scores` dict order).
    stop_order: Vec<usize>,
    /// Direct (Euclidean) edges in the order they were first added, for export and pictures.
    edges: Vec<(usize, usize, f64)>,
    current: Option<usize>,
    embed_dim: Option<usize>,
}

/// The serialised form of [`GraphMap`], checked before it becomes one.
#[derive(Deserialize)]
struct GraphMapRepr {
    start_vp: String,
    ids: Vec<String>,
    positions: Vec<[f64; 3]>,
    floyd: FloydGraph,
    embeds: Vec<Option<NodeEmbed>>,
    step_ids: Vec<Option<i64>>,
    stop_probs: Vec<Option<f32>>,
    stop_order: Vec<usize>,
    edges: Vec<(usize, usize, f64)>,
    current: Option<usize>,
    embed_dim: Option<usize>,
}

impl TryFrom<GraphMapRepr> for GraphMap {
    type Error = GraphError;

    fn try_from(r: GraphMapRepr) -> Result<Self> {
        let n = r.ids.len();
        let corrupt = |reason: String| Err(GraphError::CorruptMemory { reason });
        if [r.positions.len(), r.embeds.len(), r.step_ids.len(), r.stop_probs.len(), r.floyd.len()]
            .iter()
            .any(|&len| len != n)
        {
            return corrupt(format!("per-node tables do not all have {n} entries"));
        }
        if !r.floyd.is_consistent() {
            return corrupt("FloydGraph tables are not square or point outside the map".into());
        }
        let in_range = |i: usize| i < n;
        if !r.stop_order.iter().all(|&i| in_range(i))
            || !r.edges.iter().all(|&(a, b, _)| in_range(a) && in_range(b))
            || !r.current.is_none_or(in_range)
        {
            return corrupt("a node index points outside the map".into());
        }
        let dim_ok = |e: &Option<NodeEmbed>| e.as_ref().is_none_or(|e| Some(e.sum.len()) == r.embed_dim && e.count > 0);
        if !r.embeds.iter().all(dim_ok) {
            return corrupt("a node embedding does not match the embedding size".into());
        }
        let mut map = Self {
            start_vp: r.start_vp,
            ids: r.ids,
            index: HashMap::new(),
            positions: r.positions,
            floyd: r.floyd,
            embeds: r.embeds,
            step_ids: r.step_ids,
            stop_probs: r.stop_probs,
            stop_order: r.stop_order,
            edges: r.edges,
            current: r.current,
            embed_dim: r.embed_dim,
        };
        map.index = map.ids.iter().enumerate().map(|(i, id)| (id.clone(), i)).collect();
        if map.index.len() != n {
            return corrupt("a viewpoint id appears twice".into());
        }
        Ok(map)
    }
}

impl GraphMap {
    /// An empty map for an episode starting at `start_vp` (DUET's `GraphMap(start_vp)`).
    pub fn new(start_vp: impl Into<String>) -> Self {
        Self {
            start_vp: start_vp.into(),
            ids: Vec::new(),
            index: HashMap::new(),
            positions: Vec::new(),
            floyd: FloydGraph::default(),
            embeds: Vec::new(),
            step_ids: Vec::new(),
            stop_probs: Vec::new(),
            stop_order: Vec::new(),
            edges: Vec::new(),
            current: None,
            embed_dim: None,
        }
    }

    /// The episode's start viewpoint.
    pub fn start_vp(&self) -> &str {
        &self.start_vp
    }

    /// Number of real nodes.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// Whether no node was observed yet.
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// Viewpoint ids in insertion order.
    pub fn viewpoints(&self) -> &[String] {
        &self.ids
    }

    /// The node index of a viewpoint.
    pub fn node(&self, viewpoint: &str) -> Result<RealNodeId> {
        self.index
            .get(viewpoint)
            .map(|&i| RealNodeId(i))
            .ok_or_else(|| GraphError::UnknownViewpoint { viewpoint: viewpoint.to_owned() })
    }

    /// Viewpoint id of a node.
    pub fn viewpoint(&self, node: RealNodeId) -> Result<&str> {
        self.ids
            .get(node.0)
            .map(String::as_str)
            .ok_or(GraphError::NodeIndexOutOfRange { index: node.0, len: self.ids.len() })
    }

    fn check(&self, node: RealNodeId) -> Result<usize> {
        if node.0 < self.ids.len() {
            Ok(node.0)
        } else {
            Err(GraphError::NodeIndexOutOfRange { index: node.0, len: self.ids.len() })
        }
    }

    /// Position of a node in the world frame.
    pub fn position(&self, node: RealNodeId) -> Result<[f64; 3]> {
        Ok(self.positions[self.check(node)?])
    }

    /// The node of the latest [`GraphMap::update_graph`] call.
    pub fn current(&self) -> Option<RealNodeId> {
        self.current.map(RealNodeId)
    }

    /// Whether the node was visited (relaxed through by FloydGraph).
    pub fn is_visited(&self, node: RealNodeId) -> bool {
        self.floyd.visited(node.0)
    }

    /// The distance matrix.
    pub fn floyd(&self) -> &FloydGraph {
        &self.floyd
    }

    /// Direct edges `(a, b, euclidean metres)` in the order they were first observed.
    pub fn edges(&self) -> impl Iterator<Item = (RealNodeId, RealNodeId, f64)> + '_ {
        self.edges.iter().map(|&(a, b, d)| (RealNodeId(a), RealNodeId(b), d))
    }

    /// Embedding size, once a panorama was recorded.
    pub fn embed_dim(&self) -> Option<usize> {
        self.embed_dim
    }

    fn insert_node(&mut self, viewpoint: &str, position: [f64; 3]) -> usize {
        if let Some(&i) = self.index.get(viewpoint) {
            // DUET re-assigns the dict entry: the position is overwritten, the order is kept.
            self.positions[i] = position;
            return i;
        }
        let i = self.ids.len();
        self.ids.push(viewpoint.to_owned());
        self.index.insert(viewpoint.to_owned(), i);
        self.positions.push(position);
        self.embeds.push(None);
        self.step_ids.push(None);
        self.stop_probs.push(None);
        self.floyd.ensure_nodes(i + 1);
        i
    }

    /// DUET's `update_graph(ob)`: records positions, adds Euclidean edges to the candidates, then
    /// visits the current node (one Floyd relaxation through it).
    pub fn update_graph(&mut self, obs: &Observation) -> Result<RealNodeId> {
        obs.validate()?;
        let cur = self.insert_node(&obs.viewpoint, obs.position_in_world);
        for cand in &obs.candidates {
            let j = self.insert_node(&cand.viewpoint_id, cand.position_in_world);
            let dist = euclidean(obs.position_in_world, cand.position_in_world);
            // A pair can be known through a relaxed path and still get its first direct edge now.
            let seen = self.edges.iter().any(|&(a, b, _)| (a, b) == (cur, j) || (a, b) == (j, cur));
            if !seen {
                self.edges.push((cur, j, dist));
            }
            self.floyd.add_edge(cur, j, dist);
        }
        self.floyd.update(cur);
        self.current = Some(cur);
        Ok(RealNodeId(cur))
    }

    /// The per-step bookkeeping of DUET's rollout at step `t` (0-based): the current node's step id
    /// becomes `t + 1`, its embedding is rewritten with the mean of the valid panorama tokens, and
    /// every candidate that is not visited accumulates its token (row `j` for candidate `j`).
    pub fn record_step(&mut self, t: usize, obs: &Observation, pano: &PanoramaTokens<'_>) -> Result<()> {
        obs.validate()?;
        pano.validate(obs)?;
        if let Some(d) = self.embed_dim
            && d != pano.dim
        {
            return Err(GraphError::DimensionMismatch {
                what: "panorama embedding",
                item: obs.viewpoint.clone(),
                expected: d,
                got: pano.dim,
            });
        }
        let cur = self.node(&obs.viewpoint)?.0;
        let cand_nodes =
            obs.candidates.iter().map(|c| self.node(&c.viewpoint_id).map(|n| n.0)).collect::<Result<Vec<_>>>()?;
        self.embed_dim = Some(pano.dim);
        self.step_ids[cur] = Some(t as i64 + 1);

        // torch.sum(pano_embeds * pano_masks, 1) / torch.sum(pano_masks): f32 sum, then divide.
        let mut avg = vec![0.0f32; pano.dim];
        for r in 0..pano.valid_len() {
            for (a, v) in avg.iter_mut().zip(pano.row(r)) {
                *a += *v;
            }
        }
        let n_valid = pano.valid_len() as f32;
        avg.iter_mut().for_each(|a| *a /= n_valid);
        self.embeds[cur] = Some(NodeEmbed { sum: avg, count: 1 });

        for (j, &node) in cand_nodes.iter().enumerate() {
            if self.floyd.visited(node) {
                continue;
            }
            let row = pano.row(j);
            match &mut self.embeds[node] {
                Some(e) => {
                    e.sum.iter_mut().zip(row).for_each(|(s, v)| *s += *v);
                    e.count += 1;
                }
                slot @ None => *slot = Some(NodeEmbed { sum: row.to_vec(), count: 1 }),
            }
        }
        Ok(())
    }

    /// DUET's `get_node_embed(vp)`: `sum / count`, written into `out`.
    pub fn node_embed_into(&self, node: RealNodeId, out: &mut [f32]) -> Result<()> {
        let i = self.check(node)?;
        let e =
            self.embeds[i].as_ref().ok_or_else(|| GraphError::MissingEmbedding { viewpoint: self.ids[i].clone() })?;
        let count = e.count as f32;
        for (o, s) in out.iter_mut().zip(&e.sum) {
            *o = *s / count;
        }
        Ok(())
    }

    /// DUET's `get_node_embed(vp)` as a new vector.
    pub fn node_embed(&self, node: RealNodeId) -> Result<Vec<f32>> {
        let dim = self.embed_dim.unwrap_or(0);
        let mut out = vec![0.0; dim];
        self.node_embed_into(node, &mut out)?;
        Ok(out)
    }

    /// The un-normalised embedding sum (cosine similarity does not need the division).
    pub(crate) fn embed_sum(&self, node: RealNodeId) -> Option<&[f32]> {
        self.embeds.get(node.0)?.as_ref().map(|e| e.sum.as_slice())
    }

    /// How many panorama tokens the node's embedding averages (1 for visited nodes).
    pub fn embed_count(&self, node: RealNodeId) -> Option<u32> {
        self.embeds.get(node.0)?.as_ref().map(|e| e.count)
    }

    /// DUET's `node_step_ids.get(vp, 0)`.
    pub fn step_id(&self, node: RealNodeId) -> i64 {
        self.step_ids.get(node.0).copied().flatten().unwrap_or(0)
    }

    /// DUET's `graph.distance(a, b)` in metres.
    pub fn distance(&self, a: RealNodeId, b: RealNodeId) -> Result<f64> {
        Ok(self.floyd.distance(self.check(a)?, self.check(b)?))
    }

    /// DUET's `graph.path(a, b)`: the nodes after `a` up to `b`, the leg a move appends to the trajectory.
    pub fn path(&self, a: RealNodeId, b: RealNodeId) -> Result<Vec<RealNodeId>> {
        let (x, y) = (self.check(a)?, self.check(b)?);
        self.floyd.path(x, y).map(|p| p.into_iter().map(RealNodeId).collect()).ok_or_else(|| self.cycle(x, y))
    }

    /// `len(graph.path(a, b))`.
    pub fn path_len(&self, a: RealNodeId, b: RealNodeId) -> Result<usize> {
        let (x, y) = (self.check(a)?, self.check(b)?);
        self.floyd.path_len(x, y).ok_or_else(|| self.cycle(x, y))
    }

    fn cycle(&self, x: usize, y: usize) -> GraphError {
        GraphError::PathCycle { from: self.ids[x].clone(), to: self.ids[y].clone() }
    }

    /// DUET's `get_pos_fts` for one node (`None` = the stop token) seen from `cur`.
    pub fn pos_fts(
        &self,
        cur: RealNodeId,
        node: Option<RealNodeId>,
        heading: f64,
        elevation: f64,
    ) -> Result<[f32; POS_DIM]> {
        let Some(node) = node else {
            return Ok(STOP_POS_FTS);
        };
        Ok(pos_fts_row(
            self.position(cur)?,
            self.position(node)?,
            heading,
            elevation,
            self.distance(cur, node)?,
            self.path_len(cur, node)?,
        ))
    }

    /// DUET's gmap order: visited nodes, then unvisited ones, each in insertion order (without the stop slot).
    pub fn gmap_order(&self) -> Vec<RealNodeId> {
        let visited = (0..self.len()).filter(|&i| self.floyd.visited(i));
        let unvisited = (0..self.len()).filter(|&i| !self.floyd.visited(i));
        visited.chain(unvisited).map(RealNodeId).collect()
    }

    /// Records the stop probability the policy gave at a node (DUET's `node_stop_scores[vp]`).
    pub fn record_stop_prob(&mut self, node: RealNodeId, prob: f32) -> Result<()> {
        let i = self.check(node)?;
        if self.stop_probs[i].is_none() {
            self.stop_order.push(i);
        }
        self.stop_probs[i] = Some(prob);
        Ok(())
    }

    /// The recorded stop probability of a node.
    pub fn stop_prob(&self, node: RealNodeId) -> Option<f32> {
        self.stop_probs.get(node.0).copied().flatten()
    }

    /// The node with the highest recorded stop probability (first recorded wins ties), where DUET
    /// moves the agent when the episode ends.
    pub fn best_stop_node(&self) -> Option<RealNodeId> {
        // DUET starts from -inf and takes a node only when strictly better, so a node whose
        // probability is -inf or NaN is never chosen.
        let mut best: Option<usize> = None;
        let mut best_prob = f32::NEG_INFINITY;
        for &i in &self.stop_order {
            let p = self.stop_probs[i].unwrap_or(f32::NEG_INFINITY);
            if p > best_prob {
                best_prob = p;
                best = Some(i);
            }
        }
        best.map(RealNodeId)
    }
}

/// Straight-line distance in metres (DUET's `calc_position_distance`).
pub fn euclidean(a: [f64; 3], b: [f64; 3]) -> f64 {
    let (dx, dy, dz) = (b[0] - a[0], b[1] - a[1], b[2] - a[2]);
    (dx * dx + dy * dy + dz * dz).sqrt()
}

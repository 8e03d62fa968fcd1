//! Padded batch tensors the policy consumes, in DUET_SPEC §7.1's names, shapes and orders.
//!
//! Real part: DUET's `_nav_gmap_variable` and `_nav_vp_variable` (`map_nav_src/r2r/agent.py`,
//! cshizhe/VLN-DUET 93e8b23), including their padding. Imagination part: the same kind of inputs
//! for SALI's imagination nodes, in imagination-id (creation) order.

use serde::{Deserialize, Serialize};

use crate::error::{GraphError, Result};
use crate::floyd::UNKNOWN_DISTANCE;
use crate::graph_map::RealNodeId;
use crate::imagination::{ImaginedId, NodeRef};
use crate::memory::HybridMemory;
use crate::observation::{Observation, PanoramaTokens};
use crate::pos::{POS_DIM, STOP_POS_FTS, pos_fts_row};
use crate::tensor::HostTensor;

/// `vp_cand_gmap_idx` value of the local stop slot.
pub const CAND_IDX_STOP: i64 = -1;
/// `vp_cand_gmap_idx` / `imag_nearest_gmap_idx` value of padding.
pub const IDX_PAD: i64 = -2;
/// `imag_nearest_gmap_idx` value when no node is navigable.
pub const IDX_NONE: i64 = -1;

/// One sample of the batch: its memory, its current observation and its panorama tokens.
#[derive(Debug, Clone, Copy)]
pub struct SampleInput<'a> {
    /// The sample's memory (not updated here).
    pub memory: &'a HybridMemory,
    /// The agent's current observation (viewpoint, heading, elevation, candidates).
    pub observation: &'a Observation,
    /// The panorama encoder output at the current viewpoint.
    pub panorama: PanoramaTokens<'a>,
}

/// Everything the policy's navigation mode reads, padded over the batch.
///
/// `B` samples; `Lg = 1 + #real nodes` (slot 0 = stop), `Lv = 1 + #panorama tokens` (slot 0 = stop),
/// `Li = #imagination nodes`, `C = 1 + #candidates`, each padded to the batch maximum.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyInputs {
    /// `[None] + visited + unvisited` viewpoint ids per sample (not padded).
    pub gmap_vpids: Vec<Vec<Option<String>>>,
    /// `[B, Lg, D]` f32: zeros for stop, then DUET's node embeddings; padding 0.
    pub gmap_img_embeds: HostTensor<f32>,
    /// `[B, Lg]` i64: last step (1-based) a node was current; 0 for stop, unvisited and padding.
    pub gmap_step_ids: HostTensor<i64>,
    /// `[B, Lg, 7]` f32: `pos7` from the current pose; stop row `[0,1,0,1,0,0,0]`; padding 0.
    pub gmap_pos_fts: HostTensor<f32>,
    /// `[B, Lg]` u8: 1 = valid slot.
    pub gmap_masks: HostTensor<u8>,
    /// `[B, Lg, Lg]` f32: FloydGraph metres between nodes; stop row/column, diagonal, padding 0.
    pub gmap_pair_dists: HostTensor<f32>,
    /// `[B, Lg]` u8: 1 = visited node.
    pub gmap_visited_masks: HostTensor<u8>,
    /// Per sample: no unvisited node is left (DUET ends the episode).
    pub no_vp_left: Vec<bool>,
    /// `[B, Lg]` u8: 1 = navigable node carrying merged imagined information.
    pub gmap_imag_masks: HostTensor<u8>,
    /// `[B, Lg, D]` f32: that merged feature; 0 elsewhere.
    pub gmap_imag_embeds: HostTensor<f32>,

    /// `[None] + candidate ids` per sample (not padded).
    pub vp_cand_vpids: Vec<Vec<Option<String>>>,
    /// `[B, Lv, D]` f32: zeros (stop), then the valid panorama tokens; padding 0.
    pub vp_img_embeds: HostTensor<f32>,
    /// `[B, Lv, 14]` f32: cols 0..7 `pos7` of the start node on every row (padding rows too, as
    /// DUET); cols 7..14 `pos7` of candidate `j` on row `j + 1`, literal zeros elsewhere.
    pub vp_pos_fts: HostTensor<f32>,
    /// `[B, Lv]` u8: `arange(Lv) < view_lens + obj_lens + 1`.
    pub vp_masks: HostTensor<u8>,
    /// `[B, Lv]` u8: stop and navigable candidates.
    pub vp_nav_masks: HostTensor<u8>,
    /// `[B, Lv]` u8: object tokens (REVERIE); all 0 without objects.
    pub vp_obj_masks: HostTensor<u8>,
    /// `[B, C]` i64: gmap index of local slot `j`; -1 = stop slot, -2 = padding.
    pub vp_cand_gmap_idx: HostTensor<i64>,

    /// Imagination node ids per sample (not padded), in creation order.
    pub imag_ids: Vec<Vec<ImaginedId>>,
    /// `[B, Li, D]` f32: imagination node features; padding 0.
    pub imag_img_embeds: HostTensor<f32>,
    /// `[B, Li]` i64: all 0 (the paper's step encoding is 0 for imagination nodes).
    pub imag_step_ids: HostTensor<i64>,
    /// `[B, Li, 7]` f32: `pos7` from the current pose, distances over the hybrid graph; padding 0.
    pub imag_pos_fts: HostTensor<f32>,
    /// `[B, Li]` u8: 1 = valid slot.
    pub imag_masks: HostTensor<u8>,
    /// `[B, Li, Li]` f32: hybrid-graph metres between imagination nodes; diagonal, padding 0.
    pub imag_pair_dists: HostTensor<f32>,
    /// `[B, Li, Lg]` f32: hybrid-graph metres from imagination node to gmap slot; stop column and padding 0.
    pub imag_gmap_dists: HostTensor<f32>,
    /// `[B, Li]` i64: gmap index of the nearest navigable node (Euclidean), where the policy adds
    /// `gamma * score`; -1 = none navigable, -2 = padding.
    pub imag_nearest_gmap_idx: HostTensor<i64>,
}

/// Builds the padded policy inputs of a batch.
pub fn build_policy_inputs(samples: &[SampleInput<'_>]) -> Result<PolicyInputs> {
    if samples.is_empty() {
        return Err(GraphError::EmptyBatch);
    }
    let batch = samples.len();
    let dim = samples[0].panorama.dim;
    for s in samples {
        s.panorama.validate(s.observation)?;
        s.observation.validate()?;
        if s.panorama.dim != dim {
            return Err(GraphError::DimensionMismatch {
                what: "panorama embedding",
                item: s.observation.viewpoint.clone(),
                expected: dim,
                got: s.panorama.dim,
            });
        }
    }

    let orders: Vec<Vec<RealNodeId>> = samples.iter().map(|s| s.memory.graph().gmap_order()).collect();
    let lg = 1 + orders.iter().map(Vec::len).max().unwrap_or(0);
    let lv = 1 + samples.iter().map(|s| s.panorama.valid_len()).max().unwrap_or(0);
    let lc = 1 + samples.iter().map(|s| s.observation.candidates.len()).max().unwrap_or(0);
    let li = samples.iter().map(|s| s.memory.imagination().len()).max().unwrap_or(0);

    let mut out = PolicyInputs {
        gmap_vpids: Vec::with_capacity(batch),
        gmap_img_embeds: HostTensor::full(&[batch, lg, dim], 0.0),
        gmap_step_ids: HostTensor::full(&[batch, lg], 0),
        gmap_pos_fts: HostTensor::full(&[batch, lg, POS_DIM], 0.0),
        gmap_masks: HostTensor::full(&[batch, lg], 0),
        gmap_pair_dists: HostTensor::full(&[batch, lg, lg], 0.0),
        gmap_visited_masks: HostTensor::full(&[batch, lg], 0),
        no_vp_left: Vec::with_capacity(batch),
        gmap_imag_masks: HostTensor::full(&[batch, lg], 0),
        gmap_imag_embeds: HostTensor::full(&[batch, lg, dim], 0.0),
        vp_cand_vpids: Vec::with_capacity(batch),
        vp_img_embeds: HostTensor::full(&[batch, lv, dim], 0.0),
        vp_pos_fts: HostTensor::full(&[batch, lv, 2 * POS_DIM], 0.0),
        vp_masks: HostTensor::full(&[batch, lv], 0),
        vp_nav_masks: HostTensor::full(&[batch, lv], 0),
        vp_obj_masks: HostTensor::full(&[batch, lv], 0),
        vp_cand_gmap_idx: HostTensor::full(&[batch, lc], IDX_PAD),
        imag_ids: Vec::with_capacity(batch),
        imag_img_embeds: HostTensor::full(&[batch, li, dim], 0.0),
        imag_step_ids: HostTensor::full(&[batch, li], 0),
        imag_pos_fts: HostTensor::full(&[batch, li, POS_DIM], 0.0),
        imag_masks: HostTensor::full(&[batch, li], 0),
        imag_pair_dists: HostTensor::full(&[batch, li, li], 0.0),
        imag_gmap_dists: HostTensor::full(&[batch, li, lg], 0.0),
        imag_nearest_gmap_idx: HostTensor::full(&[batch, li], IDX_PAD),
    };

    for (b, (s, order)) in samples.iter().zip(&orders).enumerate() {
        fill_gmap(&mut out, b, s, order, lg)?;
        fill_vp(&mut out, b, s, order, lv)?;
        fill_imagination(&mut out, b, s, order, lg, li)?;
    }
    Ok(out)
}

fn fill_gmap(out: &mut PolicyInputs, b: usize, s: &SampleInput<'_>, order: &[RealNodeId], lg: usize) -> Result<()> {
    let graph = s.memory.graph();
    let obs = s.observation;
    let cur = graph.node(&obs.viewpoint)?;
    let dim = s.panorama.dim;
    if let Some(d) = graph.embed_dim()
        && d != dim
    {
        return Err(GraphError::DimensionMismatch {
            what: "node embedding",
            item: obs.viewpoint.clone(),
            expected: dim,
            got: d,
        });
    }

    let mut vpids = Vec::with_capacity(order.len() + 1);
    vpids.push(None);
    out.gmap_pos_fts.row_mut(&[b, 0]).copy_from_slice(&STOP_POS_FTS);
    out.gmap_masks.data[b * lg] = 1;
    for (k, &node) in order.iter().enumerate() {
        let slot = k + 1;
        vpids.push(Some(graph.viewpoint(node)?.to_owned()));
        graph.node_embed_into(node, out.gmap_img_embeds.row_mut(&[b, slot]))?;
        out.gmap_step_ids.data[b * lg + slot] = graph.step_id(node);
        let row = graph.pos_fts(cur, Some(node), obs.heading, obs.elevation)?;
        out.gmap_pos_fts.row_mut(&[b, slot]).copy_from_slice(&row);
        out.gmap_masks.data[b * lg + slot] = 1;
        out.gmap_visited_masks.data[b * lg + slot] = u8::from(graph.is_visited(node));
        if let Some(att) = s.memory.imagination().attachment(node) {
            if att.feature.len() != dim {
                return Err(GraphError::DimensionMismatch {
                    what: "attached imagined feature",
                    item: graph.viewpoint(node)?.to_owned(),
                    expected: dim,
                    got: att.feature.len(),
                });
            }
            out.gmap_imag_masks.data[b * lg + slot] = 1;
            out.gmap_imag_embeds.row_mut(&[b, slot]).copy_from_slice(&att.feature);
        }
    }
    // DUET fills i < j and mirrors; FloydGraph is symmetric, so this is the same matrix.
    let floyd = graph.floyd();
    let base = b * lg * lg;
    for (i, &ni) in order.iter().enumerate() {
        for (j, &nj) in order.iter().enumerate().skip(i + 1) {
            let d = floyd.distance(ni.0, nj.0) as f32;
            out.gmap_pair_dists.data[base + (i + 1) * lg + (j + 1)] = d;
            out.gmap_pair_dists.data[base + (j + 1) * lg + (i + 1)] = d;
        }
    }
    out.no_vp_left.push(order.iter().all(|&n| graph.is_visited(n)));
    out.gmap_vpids.push(vpids);
    Ok(())
}

fn fill_vp(out: &mut PolicyInputs, b: usize, s: &SampleInput<'_>, order: &[RealNodeId], lv: usize) -> Result<()> {
    let graph = s.memory.graph();
    let obs = s.observation;
    let pano = &s.panorama;
    let cur = graph.node(&obs.viewpoint)?;
    let start = graph.node(graph.start_vp())?;

    for r in 0..pano.valid_len() {
        out.vp_img_embeds.row_mut(&[b, r + 1]).copy_from_slice(pano.row(r));
    }
    let start_fts = graph.pos_fts(cur, Some(start), obs.heading, obs.elevation)?;
    for r in 0..lv {
        out.vp_pos_fts.row_mut(&[b, r])[..POS_DIM].copy_from_slice(&start_fts);
    }
    let lc = out.vp_cand_gmap_idx.shape[1];
    out.vp_cand_gmap_idx.data[b * lc] = CAND_IDX_STOP;
    let mut cand_vpids = Vec::with_capacity(obs.candidates.len() + 1);
    cand_vpids.push(None);
    for (j, cand) in obs.candidates.iter().enumerate() {
        let node = graph.node(&cand.viewpoint_id)?;
        let fts = graph.pos_fts(cur, Some(node), obs.heading, obs.elevation)?;
        out.vp_pos_fts.row_mut(&[b, j + 1])[POS_DIM..].copy_from_slice(&fts);
        let gmap_idx = order
            .iter()
            .position(|&n| n == node)
            .ok_or_else(|| GraphError::UnknownViewpoint { viewpoint: cand.viewpoint_id.clone() })?;
        out.vp_cand_gmap_idx.data[b * lc + j + 1] = gmap_idx as i64 + 1;
        cand_vpids.push(Some(cand.viewpoint_id.clone()));
    }
    for r in 0..=pano.valid_len() {
        out.vp_masks.data[b * lv + r] = 1;
    }
    for r in 0..=obs.candidates.len() {
        out.vp_nav_masks.data[b * lv + r] = 1;
    }
    for r in pano.view_lens + 1..=pano.valid_len() {
        out.vp_obj_masks.data[b * lv + r] = 1;
    }
    out.vp_cand_vpids.push(cand_vpids);
    Ok(())
}

fn fill_imagination(
    out: &mut PolicyInputs,
    b: usize,
    s: &SampleInput<'_>,
    order: &[RealNodeId],
    lg: usize,
    li: usize,
) -> Result<()> {
    let memory = s.memory;
    let graph = memory.graph();
    let obs = s.observation;
    let cur = graph.node(&obs.viewpoint)?;
    let cur_position = graph.position(cur)?;
    let dim = s.panorama.dim;
    let ids: Vec<ImaginedId> = memory.imagination().nodes().map(|n| n.id).collect();

    // Gmap slot of each navigable node, to map the nearest navigable node to its slot.
    let mut slot_of = vec![0usize; graph.len()];
    for (k, &n) in order.iter().enumerate() {
        slot_of[n.0] = k + 1;
    }
    let navigable = memory.action_targets();
    let chains = ids.iter().map(|&id| memory.chain(NodeRef::Imagined(id))).collect::<Result<Vec<_>>>()?;
    let floyd = graph.floyd();
    for (m, node) in memory.imagination().nodes().enumerate() {
        if node.feature.len() != dim {
            return Err(GraphError::DimensionMismatch {
                what: "imagined feature",
                item: format!("imagined node {}", node.id.0),
                expected: dim,
                got: node.feature.len(),
            });
        }
        out.imag_img_embeds.row_mut(&[b, m]).copy_from_slice(&node.feature);
        out.imag_masks.data[b * li + m] = 1;
        let chain = &chains[m];
        let (up_dist, up_steps) = chain.to_root();
        // From a real node x the hybrid path goes x -> root (FloydGraph) -> up the tree.
        let via_root = |x: RealNodeId| {
            let d = floyd.distance(chain.root.0, x.0);
            if d >= UNKNOWN_DISTANCE { UNKNOWN_DISTANCE } else { up_dist + d }
        };
        let steps_cur = up_steps + graph.path_len(cur, chain.root)?;
        let row =
            pos_fts_row(cur_position, node.position_in_world, obs.heading, obs.elevation, via_root(cur), steps_cur);
        out.imag_pos_fts.row_mut(&[b, m]).copy_from_slice(&row);
        for (m2, other) in chains.iter().enumerate().skip(m + 1) {
            let (d, _) = memory.chain_distance(chain, other, false)?;
            out.imag_pair_dists.data[(b * li + m) * li + m2] = d as f32;
            out.imag_pair_dists.data[(b * li + m2) * li + m] = d as f32;
        }
        let gmap_row = (b * li + m) * lg;
        for (k, &n) in order.iter().enumerate() {
            out.imag_gmap_dists.data[gmap_row + k + 1] = via_root(n) as f32;
        }
        let nearest = memory.nearest_of(node.position_in_world, &navigable)?;
        out.imag_nearest_gmap_idx.data[b * li + m] = nearest.map_or(IDX_NONE, |n| slot_of[n.0] as i64);
    }
    out.imag_ids.push(ids);
    Ok(())
}

impl PolicyInputs {
    /// One `[B, Lg + Li, Lg + Li]` f32 distance matrix over the hybrid graph, for a GASA layer that
    /// attends over real and imagination nodes together: gmap slots first (`gmap_pair_dists`),
    /// then imagination slots (`imag_gmap_dists` and its transpose, `imag_pair_dists`).
    pub fn hybrid_pair_dists(&self) -> HostTensor<f32> {
        let (batch, lg) = (self.gmap_masks.shape[0], self.gmap_masks.shape[1]);
        let li = self.imag_masks.shape[1];
        let lh = lg + li;
        let mut out = HostTensor::full(&[batch, lh, lh], 0.0f32);
        for b in 0..batch {
            let at = |i: usize, j: usize| (b * lh + i) * lh + j;
            for i in 0..lg {
                for j in 0..lg {
                    out.data[at(i, j)] = self.gmap_pair_dists.data[(b * lg + i) * lg + j];
                }
            }
            for m in 0..li {
                for k in 0..lg {
                    let d = self.imag_gmap_dists.data[(b * li + m) * lg + k];
                    out.data[at(lg + m, k)] = d;
                    out.data[at(k, lg + m)] = d;
                }
                for m2 in 0..li {
                    out.data[at(lg + m, lg + m2)] = self.imag_pair_dists.data[(b * li + m) * li + m2];
                }
            }
        }
        out
    }

    /// `[B, Lg + Li]` u8 validity in the order of [`PolicyInputs::hybrid_pair_dists`].
    pub fn hybrid_masks(&self) -> HostTensor<u8> {
        let (batch, lg) = (self.gmap_masks.shape[0], self.gmap_masks.shape[1]);
        let li = self.imag_masks.shape[1];
        let mut out = HostTensor::full(&[batch, lg + li], 0u8);
        for b in 0..batch {
            let row = &mut out.data[b * (lg + li)..(b + 1) * (lg + li)];
            row[..lg].copy_from_slice(&self.gmap_masks.data[b * lg..(b + 1) * lg]);
            row[lg..].copy_from_slice(&self.imag_masks.data[b * li..(b + 1) * li]);
        }
        out
    }
}

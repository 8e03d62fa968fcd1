//! SALI's imagination nodes (paper §3.1.1): places predicted, not seen, kept beside the real map.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::error::{GraphError, Result};
use crate::graph_map::RealNodeId;

/// Id of an imagination node; ids only grow, so id order is creation order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct ImaginedId(pub u64);

/// Opaque handle of an imagined panorama (RGB, depth, semantics) held by the imagination module.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct PanoramaHandle(pub u64);

/// Any node of the hybrid memory.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum NodeRef {
    /// An observed viewpoint.
    Real(RealNodeId),
    /// An imagination node.
    Imagined(ImaginedId),
}

/// The four node kinds of the paper (the stop node is virtual and lives only in the policy inputs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NodeKind {
    /// Visited before; not where the agent is now.
    Visited,
    /// Where the agent is now (also visited in DUET's sense).
    Current,
    /// Seen from a visited node but never visited: the only action targets besides stop.
    Navigable,
    /// Imagined; never an action target.
    Imagined,
}

impl NodeKind {
    /// Lower-case name, for messages.
    pub fn name(self) -> &'static str {
        match self {
            NodeKind::Visited => "visited",
            NodeKind::Current => "current",
            NodeKind::Navigable => "navigable",
            NodeKind::Imagined => "imagined",
        }
    }
}

/// An imagination node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImaginedNode {
    /// Its id.
    pub id: ImaginedId,
    /// The navigable or imagination node it was imagined from.
    pub parent: NodeRef,
    /// Predicted position in the world frame.
    pub position_in_world: [f64; 3],
    /// Node feature (same encoder and size as the real nodes' embeddings).
    pub feature: Vec<f32>,
    /// Imagined panoramas: its own first, then those of nodes merged into it.
    pub panoramas: Vec<PanoramaHandle>,
    /// Length of the Euclidean edge to the parent, metres.
    pub edge_to_parent: f64,
    /// Imagination depth: 1 for a child of a real node, parent's level + 1 otherwise.
    pub level: u32,
    /// How many later imagination nodes were merged into this one.
    pub merges: u32,
}

/// Imagined information attached to a navigable node after an imagination node merged into it.
///
/// The real node's DUET embedding is left untouched (DUET parity); the merged mean lives here.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImaginedAttachment {
    /// Mean of the node's feature (its attachment feature, or its DUET embedding the first time)
    /// and the merged imagination node's feature.
    pub feature: Vec<f32>,
    /// Panoramas of the merged imagination nodes.
    pub panoramas: Vec<PanoramaHandle>,
    /// Number of merges.
    pub merges: u32,
}

/// What the imagination module proposes as a new node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImaginedNodeSpec {
    /// The navigable or imagination node it is imagined from.
    pub parent: NodeRef,
    /// Predicted position in the world frame.
    pub position_in_world: [f64; 3],
    /// Its feature vector.
    pub feature: Vec<f32>,
    /// Its imagined panorama.
    pub panorama: PanoramaHandle,
}

/// Pruning rule and capacity (paper eq. 1 and N̄).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PruningConfig {
    /// A new imagination node merges into the best-matching node `j` when
    /// `cos(f_i, f_j) - MSE(p_i, p_j)` is strictly above this.
    ///
    /// Default 0.5: identical-looking nodes (cos = 1) merge within about 1.22 m (MSE < 0.5, the MSE
    /// being the mean of the three squared coordinate differences), roughly half Matterport's
    /// ~2.2 m edge; at cos = 0.9 the radius shrinks to about 1.1 m; nodes with cos <= 0.5 never merge.
    pub merge_threshold: f64,
    /// N̄: the most imagination nodes kept at once (the paper's default run uses 4).
    ///
    /// When a new node would exceed it, the oldest imagination node without imagined children
    /// (other than the new node's parent) is evicted; if there is none, the new node is rejected.
    pub max_imagined: usize,
}

impl Default for PruningConfig {
    fn default() -> Self {
        Self { merge_threshold: 0.5, max_imagined: 4 }
    }
}

impl PruningConfig {
    /// Checks the threshold is a number.
    pub fn validate(&self) -> Result<()> {
        if self.merge_threshold.is_nan() {
            return Err(GraphError::InvalidConfig { reason: "merge_threshold is NaN".into() });
        }
        Ok(())
    }
}

/// What [`crate::HybridMemory::imagine`] did with a proposed node.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "outcome")]
pub enum ImagineOutcome {
    /// Kept as a new imagination node, possibly after evicting another one.
    Inserted {
        /// The new node.
        id: ImaginedId,
        /// The node evicted to stay within N̄.
        evicted: Option<ImaginedId>,
    },
    /// Merged into an existing imagination node, which stays imagined.
    MergedIntoImagined {
        /// The node that absorbed it.
        id: ImaginedId,
        /// The pruning criterion that decided the merge.
        criterion: f64,
    },
    /// Merged into a navigable node, which stays navigable with the imagined information attached.
    MergedIntoNavigable {
        /// The node that absorbed it.
        node: RealNodeId,
        /// The pruning criterion that decided the merge.
        criterion: f64,
    },
    /// It matched a visited (or the current) node, whose real panorama supersedes it: dropped.
    AbsorbedByVisited {
        /// The matching node.
        node: RealNodeId,
        /// The pruning criterion.
        criterion: f64,
    },
    /// N̄ is reached and no node can be evicted (N̄ = 0, or the only candidate is its parent).
    Rejected,
}

impl ImagineOutcome {
    /// The node that now carries the proposal's information, if any: use it as the parent of the
    /// proposal's own children.
    pub fn resulting_node(&self) -> Option<NodeRef> {
        match *self {
            ImagineOutcome::Inserted { id, .. } | ImagineOutcome::MergedIntoImagined { id, .. } => {
                Some(NodeRef::Imagined(id))
            }
            ImagineOutcome::MergedIntoNavigable { node, .. } | ImagineOutcome::AbsorbedByVisited { node, .. } => {
                Some(NodeRef::Real(node))
            }
            ImagineOutcome::Rejected => None,
        }
    }
}

/// The imagination part of the memory: nodes by id plus attachments on navigable nodes.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Imagination {
    pub(crate) nodes: BTreeMap<ImaginedId, ImaginedNode>,
    pub(crate) attachments: BTreeMap<RealNodeId, ImaginedAttachment>,
    pub(crate) next_id: u64,
}

impl Imagination {
    /// Imagination nodes in creation order.
    pub fn nodes(&self) -> impl Iterator<Item = &ImaginedNode> {
        self.nodes.values()
    }

    /// Number of imagination nodes.
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// Whether there is no imagination node.
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    /// One node.
    pub fn get(&self, id: ImaginedId) -> Result<&ImaginedNode> {
        self.nodes.get(&id).ok_or(GraphError::UnknownImagined { id: id.0 })
    }

    /// The imagined information attached to a navigable node.
    pub fn attachment(&self, node: RealNodeId) -> Option<&ImaginedAttachment> {
        self.attachments.get(&node)
    }

    /// All attachments by node.
    pub fn attachments(&self) -> impl Iterator<Item = (RealNodeId, &ImaginedAttachment)> {
        self.attachments.iter().map(|(k, v)| (*k, v))
    }

    /// Whether some imagination node has `id` as its parent.
    pub(crate) fn has_children(&self, id: ImaginedId) -> bool {
        self.nodes.values().any(|n| n.parent == NodeRef::Imagined(id))
    }
}

/// Cosine similarity in f64; 0 when either vector has zero norm (no direction to compare).
pub fn cosine(a: &[f32], b: &[f32]) -> f64 {
    // Eight independent partial sums per quantity so the loop vectorises; f64 keeps it accurate.
    const LANES: usize = 8;
    let (mut ab, mut aa, mut bb) = ([0.0f64; LANES], [0.0f64; LANES], [0.0f64; LANES]);
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let (ca, cb) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (xa, xb) in ca.zip(cb) {
        for l in 0..LANES {
            let (x, y) = (xa[l] as f64, xb[l] as f64);
            ab[l] += x * y;
            aa[l] += x * x;
            bb[l] += y * y;
        }
    }
    for (l, (&x, &y)) in ra.iter().zip(rb).enumerate() {
        let (x, y) = (x as f64, y as f64);
        ab[l] += x * y;
        aa[l] += x * x;
        bb[l] += y * y;
    }
    let (ab, aa, bb): (f64, f64, f64) = (ab.iter().sum(), aa.iter().sum(), bb.iter().sum());
    if aa == 0.0 || bb == 0.0 {
        return 0.0;
    }
    ab / (aa.sqrt() * bb.sqrt())
}

/// Mean squared error of two positions: the mean over x, y, z of the squared differences.
pub fn position_mse(a: [f64; 3], b: [f64; 3]) -> f64 {
    a.iter().zip(&b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>() / 3.0
}

/// The paper's eq. 1: `cos(f_i, f_j) - MSE(p_i, p_j)`.
pub fn pruning_criterion(f_i: &[f32], p_i: [f64; 3], f_j: &[f32], p_j: [f64; 3]) -> f64 {
    cosine(f_i, f_j) - position_mse(p_i, p_j)
}

/// Element-wise mean of two features (the paper's "average pooling" of the merged pair).
pub(crate) fn mean_feature(a: &[f32], b: &[f32]) -> Vec<f32> {
    a.iter().zip(b).map(|(x, y)| 0.5 * (x + y)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The lane-split cosine agrees with the textbook formula, remainders and zero vectors included.
    #[test]
    fn cosine_matches_the_formula() {
        for n in [0usize, 1, 7, 8, 9, 31, 768] {
            let a: Vec<f32> = (0..n).map(|i| ((i * 7 % 11) as f32 - 5.0) / 3.0).collect();
            let b: Vec<f32> = (0..n).map(|i| ((i * 5 % 13) as f32 - 6.0) / 4.0).collect();
            let dot: f64 = a.iter().zip(&b).map(|(x, y)| *x as f64 * *y as f64).sum();
            let na: f64 = a.iter().map(|x| (*x as f64).powi(2)).sum::<f64>().sqrt();
            let nb: f64 = b.iter().map(|x| (*x as f64).powi(2)).sum::<f64>().sqrt();
            let expect = if n == 0 { 0.0 } else { dot / (na * nb) };
            assert!((cosine(&a, &b) - expect).abs() < 1e-12, "n = {n}");
        }
        assert_eq!(cosine(&[0.0, 0.0], &[1.0, 2.0]), 0.0);
        assert!((cosine(&[1.0, 2.0], &[2.0, 4.0]) - 1.0).abs() < 1e-15);
        assert!((position_mse([0.0, 0.0, 0.0], [1.0, 1.0, 1.0]) - 1.0).abs() < 1e-15);
    }
}

//! A readable JSON snapshot of the memory at one step, for map pictures and debugging.
//!
//! Like DUET's `GraphMap.save_to_json` (nodes with location and visited flag, plus edges), extended
//! with node kinds, step ids, stop probabilities, FloydGraph distances and the imagination nodes.

use serde::{Deserialize, Serialize};

use crate::error::{GraphError, Result};
use crate::floyd::UNKNOWN_DISTANCE;
use crate::graph_map::RealNodeId;
use crate::imagination::{NodeKind, NodeRef, PanoramaHandle};
use crate::memory::HybridMemory;

/// What to put in a snapshot.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ExportConfig {
    /// Include node features (large: `D` floats per node).
    pub include_features: bool,
}

/// A real node in the snapshot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RealNodeSnapshot {
    /// Viewpoint id.
    pub viewpoint: String,
    /// Its kind now.
    pub kind: NodeKind,
    /// World position (x, y, z), metres.
    pub location: [f64; 3],
    /// DUET's step id (0 = never current).
    pub step_id: i64,
    /// Recorded stop probability, if the node was current when the policy ran.
    pub stop_prob: Option<f32>,
    /// Imagination merges attached to it (navigable nodes only).
    pub imagined_merges: u32,
    /// Panoramas of the merged imagination nodes.
    pub imagined_panoramas: Vec<PanoramaHandle>,
    /// DUET's node embedding (only with `include_features`).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub feature: Option<Vec<f32>>,
}

/// A direct edge (observed navigability), metres.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EdgeSnapshot {
    /// One end.
    pub a: String,
    /// The other end.
    pub b: String,
    /// Euclidean length.
    pub euclidean: f64,
}

/// A known FloydGraph distance between two real nodes (unknown pairs are left out).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DistanceSnapshot {
    /// One end.
    pub a: String,
    /// The other end.
    pub b: String,
    /// FloydGraph distance, metres.
    pub distance: f64,
}

/// An imagination node in the snapshot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImaginedSnapshot {
    /// Its id.
    pub id: u64,
    /// Parent: a viewpoint id, or `"imagined:<id>"`.
    pub parent: String,
    /// World position, metres.
    pub location: [f64; 3],
    /// Euclidean edge to the parent, metres.
    pub edge_to_parent: f64,
    /// Imagination depth.
    pub level: u32,
    /// Later nodes merged into it.
    pub merges: u32,
    /// Its imagined panoramas.
    pub panoramas: Vec<PanoramaHandle>,
    /// The navigable node its score is fused into.
    pub nearest_navigable: Option<String>,
    /// Its feature (only with `include_features`).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub feature: Option<Vec<f32>>,
}

/// The memory at one step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MemorySnapshot {
    /// Episode start viewpoint.
    pub start_vp: String,
    /// Current viewpoint.
    pub current: Option<String>,
    /// Real nodes in DUET insertion order.
    pub nodes: Vec<RealNodeSnapshot>,
    /// Direct edges in observation order.
    pub edges: Vec<EdgeSnapshot>,
    /// Known FloydGraph distances, `a` before `b` in insertion order.
    pub distances: Vec<DistanceSnapshot>,
    /// Imagination nodes in creation order.
    pub imagined: Vec<ImaginedSnapshot>,
}

impl HybridMemory {
    /// A snapshot for pictures (see [`MemorySnapshot`]).
    pub fn snapshot(&self, config: ExportConfig) -> Result<MemorySnapshot> {
        let graph = self.graph();
        let name = |n: RealNodeId| graph.viewpoint(n).map(str::to_owned);
        let mut nodes = Vec::with_capacity(graph.len());
        for i in 0..graph.len() {
            let n = RealNodeId(i);
            let att = self.imagination().attachment(n);
            nodes.push(RealNodeSnapshot {
                viewpoint: name(n)?,
                kind: self.kind(NodeRef::Real(n))?,
                location: graph.position(n)?,
                step_id: graph.step_id(n),
                stop_prob: graph.stop_prob(n),
                imagined_merges: att.map_or(0, |a| a.merges),
                imagined_panoramas: att.map(|a| a.panoramas.clone()).unwrap_or_default(),
                feature: match (config.include_features, graph.embed_count(n)) {
                    (true, Some(_)) => Some(graph.node_embed(n)?),
                    _ => None,
                },
            });
        }
        let edges = graph
            .edges()
            .map(|(a, b, d)| Ok(EdgeSnapshot { a: name(a)?, b: name(b)?, euclidean: d }))
            .collect::<Result<Vec<_>>>()?;
        let mut distances = Vec::new();
        for i in 0..graph.len() {
            for j in i + 1..graph.len() {
                let d = graph.floyd().distance(i, j);
                if d < UNKNOWN_DISTANCE {
                    distances.push(DistanceSnapshot {
                        a: graph.viewpoints()[i].clone(),
                        b: graph.viewpoints()[j].clone(),
                        distance: d,
                    });
                }
            }
        }
        let mut imagined = Vec::with_capacity(self.imagination().len());
        for node in self.imagination().nodes() {
            imagined.push(ImaginedSnapshot {
                id: node.id.0,
                parent: match node.parent {
                    NodeRef::Real(p) => name(p)?,
                    NodeRef::Imagined(p) => format!("imagined:{}", p.0),
                },
                location: node.position_in_world,
                edge_to_parent: node.edge_to_parent,
                level: node.level,
                merges: node.merges,
                panoramas: node.panoramas.clone(),
                nearest_navigable: self.nearest_navigable(node.id)?.map(name).transpose()?,
                feature: config.include_features.then(|| node.feature.clone()),
            });
        }
        Ok(MemorySnapshot {
            start_vp: graph.start_vp().to_owned(),
            current: graph.current().map(name).transpose()?,
            nodes,
            edges,
            distances,
            imagined,
        })
    }

    /// The snapshot as pretty JSON.
    pub fn snapshot_json(&self, config: ExportConfig) -> Result<String> {
        let snapshot = self.snapshot(config)?;
        serde_json::to_string_pretty(&snapshot).map_err(|e| GraphError::Serialization { reason: e.to_string() })
    }
}

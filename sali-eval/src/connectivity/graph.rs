//! The navigation graph of one scan, built with the evaluators' rules, and networkx's Dijkstra on it.

use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::path::Path;

use super::fast_reader::{FastRecord, fast_graph_records};
use super::records::{GraphRecord, ViewpointRecord};
use super::serde_reader::{SerdeRecord, serde_records};
use crate::error::{EvalError, Result, read_file};
use rustc_hash::FxHashMap;

/// Index of a viewpoint in its [`ScanGraph`].
pub type NodeIndex = u32;

/// The navigation graph of one scan: nodes are the viewpoints with at least one edge, as in networkx.
#[derive(Debug, Clone)]
pub struct ScanGraph {
    scan: String,
    ids: Vec<String>,
    index: FxHashMap<String, NodeIndex>,
    positions: Vec<[f64; 3]>,
    /// Neighbours in networkx's insertion order, with edge weights.
    adjacency: Vec<Vec<(NodeIndex, f64)>>,
}

/// The edge weight exactly as Python computes `((dx)**2 + (dy)**2 + (dz)**2)**0.5`.
///
/// `x**2` is correctly rounded, so it equals `x * x`; `**0.5` calls the C library's `pow`, which is not always the
/// correctly rounded `sqrt`, so we call `pow` too.
fn edge_weight(a: [f64; 3], b: [f64; 3]) -> f64 {
    let dx = a[0] - b[0];
    let dy = a[1] - b[1];
    let dz = a[2] - b[2];
    (dx * dx + dy * dy + dz * dz).powf(0.5)
}

impl ScanGraph {
    /// Build the graph of `scan` from its records, with the evaluators' rules.
    ///
    /// `path` is used in error messages only.
    pub fn from_records(scan: &str, records: &[ViewpointRecord], path: &Path) -> Result<Self> {
        let records: Vec<GraphRecord<'_>> = records.iter().map(GraphRecord::from).collect();
        Self::build(scan, &records, path)
    }

    fn build(scan: &str, records: &[GraphRecord<'_>], path: &Path) -> Result<Self> {
        let n = records.len();
        let mut graph = ScanGraph {
            scan: scan.to_owned(),
            ids: Vec::new(),
            index: FxHashMap::default(),
            positions: Vec::new(),
            adjacency: Vec::new(),
        };
        let format_error = |message: String| EvalError::Format { path: path.to_owned(), message };
        for (i, record) in records.iter().enumerate() {
            if record.unobstructed.len() != n {
                return Err(format_error(format!(
                    "viewpoint {} (entry {i}): `unobstructed` has {} entries, the file has {n} viewpoints",
                    record.image_id,
                    record.unobstructed.len()
                )));
            }
        }
        let position = |i: usize| records[i].position();
        // Record index -> node index, so that only a node's first appearance is hashed.
        let mut node_of: Vec<Option<NodeIndex>> = vec![None; n];
        for (i, from) in records.iter().enumerate() {
            if !from.included {
                continue;
            }
            for (j, &conn) in from.unobstructed.iter().enumerate() {
                let to = &records[j];
                if !(conn && to.included) {
                    continue;
                }
                if !to.unobstructed[i] {
                    return Err(format_error(format!(
                        "viewpoint {} lists {} as unobstructed but not the reverse (the graph must be undirected)",
                        from.image_id, to.image_id
                    )));
                }
                let a = graph.node(&mut node_of, i, from.image_id, position(i));
                let b = graph.node(&mut node_of, j, to.image_id, position(j));
                graph.add_edge(a, b, edge_weight(position(i), position(j)));
            }
        }
        Ok(graph)
    }

    /// The node of record `record`, created on first use (a repeated id in the file maps to its first node).
    fn node(&mut self, node_of: &mut [Option<NodeIndex>], record: usize, id: &str, position: [f64; 3]) -> NodeIndex {
        if let Some(ix) = node_of[record] {
            return ix;
        }
        if let Some(&ix) = self.index.get(id) {
            node_of[record] = Some(ix);
            return ix;
        }
        let ix = self.ids.len() as NodeIndex;
        node_of[record] = Some(ix);
        self.ids.push(id.to_owned());
        self.index.insert(id.to_owned(), ix);
        self.positions.push(position);
        self.adjacency.push(Vec::new());
        ix
    }

    /// networkx `add_edge`: a repeated edge keeps its place and takes the new weight.
    fn add_edge(&mut self, a: NodeIndex, b: NodeIndex, weight: f64) {
        for (x, y) in [(a, b), (b, a)] {
            let list = &mut self.adjacency[x as usize];
            match list.iter_mut().find(|(n, _)| *n == y) {
                Some(entry) => entry.1 = weight,
                None => list.push((y, weight)),
            }
        }
    }

    /// Load `path` (a `<scan>_connectivity.json`).
    pub fn load(scan: &str, path: &Path) -> Result<Self> {
        let bytes = read_file(path)?;
        Self::from_json_bytes(scan, path, &bytes)
    }

    /// Parse the bytes of a `<scan>_connectivity.json` (`path` names it in errors): the fast reader, or serde_json
    /// when the fast reader declines.
    pub fn from_json_bytes(scan: &str, path: &Path, bytes: &[u8]) -> Result<Self> {
        if let Some(records) = fast_graph_records(bytes) {
            let records: Vec<GraphRecord<'_>> = records.iter().map(FastRecord::as_graph_record).collect();
            return Self::build(scan, &records, path);
        }
        let records = serde_records(path, bytes)?;
        let records: Vec<GraphRecord<'_>> = records.iter().map(SerdeRecord::as_graph_record).collect();
        Self::build(scan, &records, path)
    }

    /// The scan id.
    pub fn scan(&self) -> &str {
        &self.scan
    }

    /// Number of graph nodes.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// Whether the graph has no node.
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// Number of undirected edges.
    pub fn edge_count(&self) -> usize {
        self.adjacency.iter().map(Vec::len).sum::<usize>() / 2
    }

    /// Node index of a viewpoint id, if it is a graph node.
    pub fn index_of(&self, viewpoint: &str) -> Option<NodeIndex> {
        self.index.get(viewpoint).copied()
    }

    /// Viewpoint id of a node.
    pub fn id(&self, node: NodeIndex) -> &str {
        &self.ids[node as usize]
    }

    /// World position of a node.
    pub fn position(&self, node: NodeIndex) -> [f64; 3] {
        self.positions[node as usize]
    }

    /// Neighbours of a node with edge weights.
    pub fn neighbors(&self, node: NodeIndex) -> &[(NodeIndex, f64)] {
        &self.adjacency[node as usize]
    }

    /// Whether an edge joins `a` and `b`.
    pub fn has_edge(&self, a: NodeIndex, b: NodeIndex) -> bool {
        self.adjacency[a as usize].iter().any(|&(n, _)| n == b)
    }

    /// Single-source shortest path lengths from `source`, summed outward from the source as networkx's Dijkstra
    /// does, so that `d[source][x]` equals networkx's bit for bit (it need not equal `d[x][source]`).
    /// Unreachable nodes get `f64::INFINITY`.
    pub fn dijkstra(&self, source: NodeIndex) -> Vec<f64> {
        self.dijkstra_to(source, None)
    }

    /// [`Self::dijkstra`] that may stop once every node marked in `targets` is settled; the distances of settled
    /// nodes are the same, others may be left at `f64::INFINITY`.
    pub fn dijkstra_to(&self, source: NodeIndex, targets: Option<&[bool]>) -> Vec<f64> {
        let mut dist = vec![f64::INFINITY; self.len()];
        let mut work = DijkstraWork::default();
        match targets {
            Some(t) => {
                let count = t.iter().filter(|&&x| x).count();
                self.dijkstra_into(source, |v| t[v as usize], count, &mut work, &mut dist);
            }
            None => self.dijkstra_into(source, |_| false, usize::MAX, &mut work, &mut dist),
        }
        dist
    }

    /// The search of [`Self::dijkstra_to`] into `dist` (all `f64::INFINITY`, one entry per node), stopping once
    /// `target_count` nodes for which `is_target` holds are settled; `work` is scratch space reused across calls.
    pub(crate) fn dijkstra_into(
        &self,
        source: NodeIndex,
        is_target: impl Fn(NodeIndex) -> bool,
        target_count: usize,
        work: &mut DijkstraWork,
        dist: &mut [f64],
    ) {
        let n = self.len();
        work.start(n);
        let DijkstraWork { stamp, seen, heap, generation } = work;
        let generation = *generation;
        // `stamp[v]`: `generation` once v is reached (then `seen[v]` is its best tentative distance), `generation + 1`
        // once settled; older values mean neither in this search.
        let settled = generation + 1;
        let mut counter = 0u32;
        let mut remaining = target_count;
        stamp[source as usize] = generation;
        seen[source as usize] = 0.0;
        heap.push(heap_entry(0.0, counter, source));
        while let Some(Reverse((bits, tag))) = heap.pop() {
            let (d, v) = (f64::from_bits(bits), tag as NodeIndex);
            if stamp[v as usize] == settled {
                continue;
            }
            stamp[v as usize] = settled;
            dist[v as usize] = d;
            if remaining != usize::MAX && is_target(v) {
                remaining -= 1;
                if remaining == 0 {
                    break;
                }
            }
            for &(u, w) in &self.adjacency[v as usize] {
                let vu = d + w;
                let su = stamp[u as usize];
                if su == settled {
                    continue;
                }
                let best = if su == generation { seen[u as usize] } else { f64::INFINITY };
                if vu < best {
                    stamp[u as usize] = generation;
                    seen[u as usize] = vu;
                    counter += 1;
                    heap.push(heap_entry(vu, counter, u));
                }
            }
        }
        heap.clear();
    }
}

/// Heap entry of the Dijkstra search, ordered by distance, then push order (networkx breaks ties by a counter):
/// `(distance bits, counter << 32 | node)`. Every pushed distance is finite and non-negative (`vu < best` fails for
/// NaN and infinity, and weights are square roots), and for those the IEEE bits order as the values do, so integer
/// comparisons give `total_cmp`'s order.
type HeapEntry = Reverse<(u64, u64)>;

fn heap_entry(distance: f64, counter: u32, node: NodeIndex) -> HeapEntry {
    Reverse((distance.to_bits(), (u64::from(counter) << 32) | u64::from(node)))
}

/// Scratch space of [`ScanGraph::dijkstra_into`], so that many searches on one graph allocate nothing.
#[derive(Debug, Default)]
pub(crate) struct DijkstraWork {
    stamp: Vec<u32>,
    seen: Vec<f64>,
    heap: BinaryHeap<HeapEntry>,
    generation: u32,
}

impl DijkstraWork {
    /// Begin a search on a graph of `n` nodes: a fresh generation (two stamps per search), clearing on wrap-around.
    fn start(&mut self, n: usize) {
        if self.stamp.len() < n {
            self.stamp.resize(n, 0);
            self.seen.resize(n, f64::INFINITY);
        }
        if self.generation >= u32::MAX - 2 {
            self.stamp.fill(0);
            self.generation = 0;
        }
        self.generation += 2;
    }
}

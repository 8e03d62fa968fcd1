//! Matterport3D connectivity files and the navigation graphs every R2R/REVERIE evaluator builds from them.
//!
//! `<scan>_connectivity.json` is a JSON array with one [`ViewpointRecord`] per viewpoint. The evaluators
//! (Matterport3DSimulator `tasks/R2R/utils.py:load_nav_graphs`, and DUET's and REVERIE's copies of it) join viewpoints
//! `i` and `j` when both are `included` and `unobstructed[j]` holds for `i`; the edge weight is the 3-D distance of the
//! pose translations (entries 3, 7, 11 of the row-major 4×4 pose). A viewpoint without any edge is not a graph node.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{EvalError, Result, parse_json, read_file};

/// One viewpoint of a connectivity file, with every field of Matterport's schema.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ViewpointRecord {
    /// Viewpoint id (the Matterport skybox prefix).
    pub image_id: String,
    /// Row-major 4×4 camera-to-world pose, z up, metres.
    pub pose: [f64; 16],
    /// Whether the simulator uses this viewpoint.
    pub included: bool,
    /// Which viewpoints can be seen from this one (unused by the evaluators).
    pub visible: Vec<bool>,
    /// Which viewpoints can be walked to from this one.
    pub unobstructed: Vec<bool>,
    /// Camera height above the floor in metres (unused by the evaluators).
    pub height: f64,
}

impl ViewpointRecord {
    /// Position in the world frame: the translation column of `pose`.
    pub fn position(&self) -> [f64; 3] {
        [self.pose[3], self.pose[7], self.pose[11]]
    }
}

/// What the graph loader needs of a record; `visible` and `height` are skipped unparsed, which halves loading time.
#[derive(Deserialize)]
struct LeanRecord {
    image_id: String,
    pose: [f64; 16],
    included: bool,
    unobstructed: Vec<bool>,
}

/// Index of a viewpoint in its [`ScanGraph`].
pub type NodeIndex = u32;

/// The navigation graph of one scan: nodes are the viewpoints with at least one edge, as in networkx.
#[derive(Debug, Clone)]
pub struct ScanGraph {
    scan: String,
    ids: Vec<String>,
    index: HashMap<String, NodeIndex>,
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
        let lean: Vec<(&str, [f64; 16], bool, &[bool])> =
            records.iter().map(|r| (r.image_id.as_str(), r.pose, r.included, r.unobstructed.as_slice())).collect();
        Self::build(scan, &lean, path)
    }

    fn build(scan: &str, records: &[(&str, [f64; 16], bool, &[bool])], path: &Path) -> Result<Self> {
        let n = records.len();
        let mut graph = ScanGraph {
            scan: scan.to_owned(),
            ids: Vec::new(),
            index: HashMap::new(),
            positions: Vec::new(),
            adjacency: Vec::new(),
        };
        let format_error = |message: String| EvalError::Format { path: path.to_owned(), message };
        for (i, &(id, _, _, unobstructed)) in records.iter().enumerate() {
            if unobstructed.len() != n {
                return Err(format_error(format!(
                    "viewpoint {id} (entry {i}): `unobstructed` has {} entries, the file has {n} viewpoints",
                    unobstructed.len()
                )));
            }
        }
        let position = |i: usize| {
            let p = records[i].1;
            [p[3], p[7], p[11]]
        };
        for (i, &(id_i, _, included_i, unobstructed)) in records.iter().enumerate() {
            if !included_i {
                continue;
            }
            for (j, &conn) in unobstructed.iter().enumerate() {
                if !(conn && records[j].2) {
                    continue;
                }
                if !records[j].3[i] {
                    return Err(format_error(format!(
                        "viewpoint {id_i} lists {} as unobstructed but not the reverse (the graph must be undirected)",
                        records[j].0
                    )));
                }
                let a = graph.node(id_i, position(i));
                let b = graph.node(records[j].0, position(j));
                graph.add_edge(a, b, edge_weight(position(i), position(j)));
            }
        }
        Ok(graph)
    }

    fn node(&mut self, id: &str, position: [f64; 3]) -> NodeIndex {
        if let Some(&ix) = self.index.get(id) {
            return ix;
        }
        let ix = self.ids.len() as NodeIndex;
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
        let records: Vec<LeanRecord> = parse_json(path, &bytes)?;
        let lean: Vec<(&str, [f64; 16], bool, &[bool])> =
            records.iter().map(|r| (r.image_id.as_str(), r.pose, r.included, r.unobstructed.as_slice())).collect();
        Self::build(scan, &lean, path)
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
        use std::cmp::Reverse;
        use std::collections::BinaryHeap;

        /// Heap key: distance, then push order (networkx breaks ties by a counter).
        #[derive(PartialEq)]
        struct Key(f64, u32);
        impl Eq for Key {}
        impl PartialOrd for Key {
            fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
                Some(self.cmp(other))
            }
        }
        impl Ord for Key {
            fn cmp(&self, other: &Self) -> std::cmp::Ordering {
                self.0.total_cmp(&other.0).then(self.1.cmp(&other.1))
            }
        }

        let n = self.len();
        let mut dist = vec![f64::INFINITY; n];
        let mut done = vec![false; n];
        let mut seen = vec![f64::INFINITY; n];
        let mut heap = BinaryHeap::new();
        let mut counter = 0u32;
        seen[source as usize] = 0.0;
        heap.push(Reverse((Key(0.0, counter), source)));
        while let Some(Reverse((Key(d, _), v))) = heap.pop() {
            if done[v as usize] {
                continue;
            }
            done[v as usize] = true;
            dist[v as usize] = d;
            for &(u, w) in &self.adjacency[v as usize] {
                let vu = d + w;
                if !done[u as usize] && vu < seen[u as usize] {
                    seen[u as usize] = vu;
                    counter += 1;
                    heap.push(Reverse((Key(vu, counter), u)));
                }
            }
        }
        dist
    }
}

/// The graphs of a connectivity directory, loaded on demand.
#[derive(Debug, Clone, Default)]
pub struct Connectivity {
    graphs: HashMap<String, ScanGraph>,
}

/// Path of a scan's connectivity file in `dir`.
pub fn connectivity_path(dir: &Path, scan: &str) -> PathBuf {
    dir.join(format!("{scan}_connectivity.json"))
}

impl Connectivity {
    /// Load the graphs of `scans` from `dir`, in parallel. A scan without a file is [`EvalError::UnknownScan`].
    pub fn load(dir: &Path, scans: &[String]) -> Result<Self> {
        if !dir.is_dir() {
            return Err(EvalError::io(dir, std::io::Error::new(std::io::ErrorKind::NotFound, "not a directory")));
        }
        let mut unique: Vec<&String> = scans.iter().collect();
        unique.sort();
        unique.dedup();
        let graphs = unique
            .par_iter()
            .map(|scan| {
                let path = connectivity_path(dir, scan);
                if !path.is_file() {
                    return Err(EvalError::UnknownScan { scan: (*scan).clone() });
                }
                ScanGraph::load(scan, &path).map(|g| ((*scan).clone(), g))
            })
            .collect::<Result<HashMap<_, _>>>()?;
        Ok(Self { graphs })
    }

    /// Load every `<scan>_connectivity.json` in `dir`.
    pub fn load_all(dir: &Path) -> Result<Self> {
        let entries = std::fs::read_dir(dir).map_err(|e| EvalError::io(dir, e))?;
        let mut scans = Vec::new();
        for entry in entries {
            let entry = entry.map_err(|e| EvalError::io(dir, e))?;
            let name = entry.file_name();
            if let Some(scan) = name.to_str().and_then(|n| n.strip_suffix("_connectivity.json")) {
                scans.push(scan.to_owned());
            }
        }
        Self::load(dir, &scans)
    }

    /// Build from graphs made in memory.
    pub fn from_graphs(graphs: impl IntoIterator<Item = ScanGraph>) -> Self {
        Self { graphs: graphs.into_iter().map(|g| (g.scan.clone(), g)).collect() }
    }

    /// The graph of `scan`.
    pub fn graph(&self, scan: &str) -> Result<&ScanGraph> {
        self.graphs.get(scan).ok_or_else(|| EvalError::UnknownScan { scan: scan.to_owned() })
    }

    /// All loaded graphs.
    pub fn graphs(&self) -> impl Iterator<Item = &ScanGraph> {
        self.graphs.values()
    }
}

/// Read a connectivity file with every field (for tools that rewrite or inspect it).
pub fn read_records(path: &Path) -> Result<Vec<ViewpointRecord>> {
    let bytes = read_file(path)?;
    parse_json(path, &bytes)
}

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

/// What the graph loader needs of a record. `visible` and `height` are skipped, and `unobstructed` is kept as raw
/// text and decoded by [`decode_bools`]: going through serde's visitor for every boolean was most of the load time.
#[derive(Deserialize)]
struct LeanRecord<'a> {
    image_id: String,
    pose: [f64; 16],
    included: bool,
    #[serde(borrow)]
    unobstructed: &'a serde_json::value::RawValue,
}

/// Decode a JSON array of booleans (already validated as JSON by serde_json) into a `Vec<bool>`; `None` when it is
/// not an array of booleans.
fn decode_bools(raw: &str) -> Option<Vec<bool>> {
    let b = raw.as_bytes();
    let skip_ws = |mut i: usize| {
        while i < b.len() && b[i].is_ascii_whitespace() {
            i += 1;
        }
        i
    };
    let mut i = skip_ws(0);
    if b.get(i) != Some(&b'[') {
        return None;
    }
    let mut out = Vec::with_capacity(b.len() / 6);
    i = skip_ws(i + 1);
    if b.get(i) == Some(&b']') {
        return Some(out);
    }
    loop {
        if b[i..].starts_with(b"true") {
            out.push(true);
            i += 4;
        } else if b[i..].starts_with(b"false") {
            out.push(false);
            i += 5;
        } else {
            return None;
        }
        i = skip_ws(i);
        match b.get(i) {
            Some(b',') => i = skip_ws(i + 1),
            Some(b']') => return Some(out),
            _ => return None,
        }
    }
}

/// A record as the fast path reads it.
struct FastRecord<'a> {
    image_id: &'a str,
    pose: [f64; 16],
    included: bool,
    unobstructed: Vec<bool>,
}

/// A hand-written reader for the connectivity schema, faster than serde_json on these files (which are mostly two
/// N x N boolean matrices) because it matches the booleans as bytes instead of through serde's visitor. It accepts only plain, valid JSON of the exact schema (no string escapes, known
/// keys) and returns `None` for anything else, in which case the caller parses with serde_json, which then accepts the
/// file or reports the error with its position. Numbers are validated against JSON's grammar and converted with
/// `str::parse::<f64>`, which rounds correctly like Python's `float()`.
fn fast_records(b: &[u8]) -> Option<Vec<FastRecord<'_>>> {
    let mut r = Reader { b, i: 0 };
    let mut out = Vec::new();
    r.ws();
    r.eat(b'[')?;
    r.ws();
    if r.peek() == Some(b']') {
        r.i += 1;
    } else {
        loop {
            out.push(r.record()?);
            r.ws();
            match r.next()? {
                b',' => r.ws(),
                b']' => break,
                _ => return None,
            }
        }
    }
    r.ws();
    (r.i == b.len()).then_some(out)
}

struct Reader<'a> {
    b: &'a [u8],
    i: usize,
}

impl<'a> Reader<'a> {
    fn peek(&self) -> Option<u8> {
        self.b.get(self.i).copied()
    }

    fn next(&mut self) -> Option<u8> {
        let c = self.peek()?;
        self.i += 1;
        Some(c)
    }

    fn eat(&mut self, c: u8) -> Option<()> {
        (self.next()? == c).then_some(())
    }

    fn ws(&mut self) {
        while self.peek().is_some_and(|c| c.is_ascii_whitespace()) {
            self.i += 1;
        }
    }

    fn string(&mut self) -> Option<&'a str> {
        self.eat(b'"')?;
        let start = self.i;
        let len = self.b[start..].iter().position(|&c| c == b'"' || c == b'\\' || c < 0x20)?;
        self.i = start + len;
        self.eat(b'"')?;
        std::str::from_utf8(&self.b[start..start + len]).ok()
    }

    fn boolean(&mut self) -> Option<bool> {
        if self.b[self.i..].starts_with(b"true") {
            self.i += 4;
            Some(true)
        } else if self.b[self.i..].starts_with(b"false") {
            self.i += 5;
            Some(false)
        } else {
            None
        }
    }

    /// A JSON number: `-?(0|[1-9][0-9]*)(\.[0-9]+)?([eE][+-]?[0-9]+)?`.
    fn number(&mut self) -> Option<f64> {
        let start = self.i;
        let digits = |r: &mut Self| {
            let s = r.i;
            while r.peek().is_some_and(|c| c.is_ascii_digit()) {
                r.i += 1;
            }
            r.i > s
        };
        if self.peek() == Some(b'-') {
            self.i += 1;
        }
        if self.peek() == Some(b'0') {
            self.i += 1;
        } else if !digits(self) {
            return None;
        }
        if self.peek() == Some(b'.') {
            self.i += 1;
            if !digits(self) {
                return None;
            }
        }
        if matches!(self.peek(), Some(b'e' | b'E')) {
            self.i += 1;
            if matches!(self.peek(), Some(b'+' | b'-')) {
                self.i += 1;
            }
            if !digits(self) {
                return None;
            }
        }
        std::str::from_utf8(&self.b[start..self.i]).ok()?.parse().ok()
    }

    /// `[true, false, ...]`, each value handed to `each`: the hot loop of the reader, on raw bytes.
    fn bools(&mut self, mut each: impl FnMut(bool)) -> Option<()> {
        let b = self.b;
        let mut i = self.i;
        if b.get(i) != Some(&b'[') {
            return None;
        }
        i += 1;
        let skip = |mut i: usize| {
            while i < b.len() && matches!(b[i], b' ' | b'\n' | b'\r' | b'\t') {
                i += 1;
            }
            i
        };
        i = skip(i);
        if b.get(i) == Some(&b']') {
            self.i = i + 1;
            return Some(());
        }
        loop {
            match b.get(i..i + 4)? {
                b"true" => {
                    each(true);
                    i += 4;
                }
                b"fals" if b.get(i + 4) == Some(&b'e') => {
                    each(false);
                    i += 5;
                }
                _ => return None,
            }
            i = skip(i);
            match b.get(i)? {
                b',' => i = skip(i + 1),
                b']' => {
                    self.i = i + 1;
                    return Some(());
                }
                _ => return None,
            }
        }
    }

    /// `[v, v, ...]` with `item` reading each value.
    fn array<T>(&mut self, mut item: impl FnMut(&mut Self) -> Option<T>) -> Option<Vec<T>> {
        self.eat(b'[')?;
        let mut out = Vec::new();
        self.ws();
        if self.peek() == Some(b']') {
            self.i += 1;
            return Some(out);
        }
        loop {
            self.ws();
            out.push(item(self)?);
            self.ws();
            match self.next()? {
                b',' => {}
                b']' => return Some(out),
                _ => return None,
            }
        }
    }

    fn record(&mut self) -> Option<FastRecord<'a>> {
        self.eat(b'{')?;
        let (mut image_id, mut pose, mut included, mut unobstructed) = (None, None, None, None);
        loop {
            self.ws();
            let key = self.string()?;
            self.ws();
            self.eat(b':')?;
            self.ws();
            match key {
                "image_id" => image_id = Some(self.string()?),
                "pose" => pose = Some(<[f64; 16]>::try_from(self.array(Self::number)?).ok()?),
                "included" => included = Some(self.boolean()?),
                "unobstructed" => {
                    let mut flags = Vec::new();
                    self.bools(|v| flags.push(v))?;
                    unobstructed = Some(flags);
                }
                "visible" => self.bools(|_| {})?,
                "height" => {
                    self.number()?;
                }
                _ => return None,
            }
            self.ws();
            match self.next()? {
                b',' => {}
                b'}' => break,
                _ => return None,
            }
        }
        Some(FastRecord { image_id: image_id?, pose: pose?, included: included?, unobstructed: unobstructed? })
    }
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
        // Record index -> node index, so that only a node's first appearance is hashed.
        let mut node_of: Vec<Option<NodeIndex>> = vec![None; n];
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
                let a = graph.node(&mut node_of, i, id_i, position(i));
                let b = graph.node(&mut node_of, j, records[j].0, position(j));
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
        if let Some(records) = fast_records(bytes) {
            let lean: Vec<(&str, [f64; 16], bool, &[bool])> =
                records.iter().map(|r| (r.image_id, r.pose, r.included, r.unobstructed.as_slice())).collect();
            return Self::build(scan, &lean, path);
        }
        let records: Vec<LeanRecord<'_>> = parse_json(path, bytes)?;
        let unobstructed = records
            .iter()
            .map(|r| {
                decode_bools(r.unobstructed.get()).ok_or_else(|| EvalError::Format {
                    path: path.to_owned(),
                    message: format!("viewpoint {}: `unobstructed` is not a list of booleans", r.image_id),
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let lean: Vec<(&str, [f64; 16], bool, &[bool])> = records
            .iter()
            .zip(&unobstructed)
            .map(|(r, u)| (r.image_id.as_str(), r.pose, r.included, u.as_slice()))
            .collect();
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
        self.dijkstra_to(source, None)
    }

    /// [`Self::dijkstra`] that may stop once every node marked in `targets` is settled; the distances of settled
    /// nodes are the same, others may be left at `f64::INFINITY`.
    pub fn dijkstra_to(&self, source: NodeIndex, targets: Option<&[bool]>) -> Vec<f64> {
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
        let mut remaining = targets.map_or(usize::MAX, |t| t.iter().filter(|&&x| x).count());
        seen[source as usize] = 0.0;
        heap.push(Reverse((Key(0.0, counter), source)));
        while let Some(Reverse((Key(d, _), v))) = heap.pop() {
            if done[v as usize] {
                continue;
            }
            done[v as usize] = true;
            dist[v as usize] = d;
            if targets.is_some_and(|t| t[v as usize]) {
                remaining -= 1;
                if remaining == 0 {
                    break;
                }
            }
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

/// What the graph loader reads of one record: `(image_id, pose, included, unobstructed)`.
pub type LeanFields = (String, [f64; 16], bool, Vec<bool>);

/// The fast reader alone: `None` where it declines (the loader then asks serde_json). For differential fuzzing.
#[doc(hidden)]
pub fn fast_reader_fields(bytes: &[u8]) -> Option<Vec<LeanFields>> {
    let records = fast_records(bytes)?;
    Some(records.into_iter().map(|r| (r.image_id.to_owned(), r.pose, r.included, r.unobstructed)).collect())
}

/// The serde_json fallback alone: `None` where it refuses the bytes. For differential fuzzing.
#[doc(hidden)]
pub fn serde_reader_fields(bytes: &[u8]) -> Option<Vec<LeanFields>> {
    let records: Vec<LeanRecord<'_>> = serde_json::from_slice(bytes).ok()?;
    records.into_iter().map(|r| Some((r.image_id, r.pose, r.included, decode_bools(r.unobstructed.get())?))).collect()
}

/// Read a connectivity file with every field (for tools that rewrite or inspect it).
pub fn read_records(path: &Path) -> Result<Vec<ViewpointRecord>> {
    let bytes = read_file(path)?;
    parse_json(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::{LeanRecord, decode_bools, fast_records};

    #[test]
    fn fast_reader_agrees_with_serde_or_defers_to_it() {
        let good = r#"[{"image_id": "a", "pose": [1, 0, 0, 0.5, 0, 1, 0, -2.25e1, 0, 0, 1, 1.5, 0, 0, 0, 1],
            "included": true, "visible": [false, true], "unobstructed": [false, true], "height": 1.4},
            {"image_id": "b", "pose": [1, 0, 0, 3.0, 0, 1, 0, 0, 0, 0, 1, 1.5, 0, 0, 0, 1], "included": false,
            "visible": [true, false], "unobstructed": [true, false], "height": 1}]"#;
        let fast = fast_records(good.as_bytes()).unwrap();
        let slow: Vec<LeanRecord<'_>> = serde_json::from_str(good).unwrap();
        assert_eq!(fast.len(), slow.len());
        for (f, s) in fast.iter().zip(&slow) {
            assert_eq!(f.image_id, s.image_id);
            assert_eq!(f.pose, s.pose);
            assert_eq!(f.included, s.included);
            assert_eq!(Some(f.unobstructed.clone()), decode_bools(s.unobstructed.get()));
        }
        // Valid JSON the fast path does not handle, and invalid JSON: both defer to serde_json.
        for other in [
            r#"[{"image_id": "a\u0062", "pose": [], "included": true}]"#,
            r#"[{"image_id": "a", "extra": 1}]"#,
            r#"[{"image_id": "a", "pose": [01, 2]}]"#,
            r#"[{"image_id": "a", "pose": [1.]}]"#,
            r#"[{"image_id": "a", "included": tru}]"#,
            r#"[] trailing"#,
        ] {
            assert!(fast_records(other.as_bytes()).is_none(), "{other}");
        }
    }

    #[test]
    fn decodes_boolean_arrays_strictly() {
        assert_eq!(decode_bools("[true, false,true ]"), Some(vec![true, false, true]));
        assert_eq!(decode_bools(" [ ] "), Some(vec![]));
        for bad in ["[1, true]", "[[true]]", "true", "[true false]", "[null]", "{}"] {
            assert_eq!(decode_bools(bad), None, "{bad}");
        }
    }
}

//! Matterport3D connectivity files and the navigation graphs every R2R/REVERIE evaluator builds from them.
//!
//! `<scan>_connectivity.json` is a JSON array with one [`ViewpointRecord`] per viewpoint. The evaluators
//! (Matterport3DSimulator `tasks/R2R/utils.py:load_nav_graphs`, and DUET's and REVERIE's copies of it) join viewpoints
//! `i` and `j` when both are `included` and `unobstructed[j]` holds for `i`; the edge weight is the 3-D distance of the
//! pose translations (entries 3, 7, 11 of the row-major 4×4 pose). A viewpoint without any edge is not a graph node.
//!
//! A file is read by the schema-specific fast reader (`fast_reader.rs`), or, where it declines, by plain serde
//! (`serde_reader.rs`), which also reports errors with their position; both give the graph builder (`graph.rs`) the
//! same borrowed view of each record (`records.rs`).

mod fast_reader;
mod graph;
mod records;
mod serde_reader;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use rayon::prelude::*;

pub(crate) use graph::DijkstraWork;
pub use graph::{NodeIndex, ScanGraph};
pub use records::{LeanFields, ViewpointRecord, read_records};

use crate::error::{EvalError, Result};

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
        Self { graphs: graphs.into_iter().map(|g| (g.scan().to_owned(), g)).collect() }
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

/// The fast reader alone: `None` where it declines (the loader then asks serde_json). For differential fuzzing.
#[doc(hidden)]
pub fn fast_reader_fields(bytes: &[u8]) -> Option<Vec<LeanFields>> {
    let records = fast_reader::fast_records(bytes)?;
    Some(records.into_iter().map(|r| (r.image_id.to_owned(), r.pose, r.included, r.unobstructed)).collect())
}

/// The serde_json fallback alone: `None` where it refuses the bytes. For differential fuzzing.
#[doc(hidden)]
pub fn serde_reader_fields(bytes: &[u8]) -> Option<Vec<LeanFields>> {
    let records = serde_reader::serde_records(Path::new(""), bytes).ok()?;
    Some(records.into_iter().map(|r| (r.image_id, r.pose, r.included, r.unobstructed)).collect())
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::fast_reader::fast_records;
    use super::serde_reader::serde_records;
    use crate::{EvalError, ScanGraph};

    #[test]
    fn fast_reader_agrees_with_serde_or_defers_to_it() {
        let good = r#"[{"image_id": "a", "pose": [1, 0, 0, 0.5, 0, 1, 0, -2.25e1, 0, 0, 1, 1.5, 0, 0, 0, 1],
            "included": true, "visible": [false, true], "unobstructed": [false, true], "height": 1.4},
            {"image_id": "b", "pose": [1, 0, 0, 3.0, 0, 1, 0, 0, 0, 0, 1, 1.5, 0, 0, 0, 1], "included": false,
            "visible": [true, false], "unobstructed": [true, false], "height": 1}]"#;
        let fast = fast_records(good.as_bytes()).unwrap();
        let slow = serde_records(Path::new("good.json"), good.as_bytes()).unwrap();
        assert_eq!(fast.len(), slow.len());
        for (f, s) in fast.iter().zip(&slow) {
            assert_eq!(f.image_id, s.image_id);
            assert_eq!(f.pose.map(f64::to_bits), s.pose.map(f64::to_bits));
            assert_eq!(f.included, s.included);
            assert_eq!(f.unobstructed, s.unobstructed);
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
        // What serde refuses, the fast reader declines rather than reads: a form feed (not JSON whitespace), a
        // repeated key of the record, a number past f64's range (also where the graph leaves it unconverted).
        let record = |pose0: &str, tail: &str| {
            format!(
                r#"[{{"image_id": "a", "pose": [{pose0}, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1],
                "included": true, "visible": [true], "unobstructed": [false], "height": 1{tail}}}]"#
            )
        };
        for refused in [
            format!("{}{}", '\u{c}', record("1", "")),
            record("1", r#", "included": false"#),
            record("1", r#", "unobstructed": [true]"#),
            record("1e400", ""),
        ] {
            assert!(serde_records(Path::new("x.json"), refused.as_bytes()).is_err(), "serde refuses {refused}");
            assert!(fast_records(refused.as_bytes()).is_none(), "{refused}");
            assert!(super::fast_reader::fast_graph_records(refused.as_bytes()).is_none(), "{refused}");
        }
        assert!(fast_records(record("1", "").as_bytes()).is_some(), "the same record without them is read");
    }

    /// A file the fast reader declines (an escaped id, no `visible` or `height`) still loads through serde, and its
    /// booleans are read strictly there too.
    #[test]
    fn fallback_reads_unusual_files_and_refuses_non_booleans() {
        let pose = "[1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 1.5, 0, 0, 0, 1]";
        let file = |b: &str| {
            format!(
                r#"[{{"image_id": "\u0061", "pose": {pose}, "included": true, "unobstructed": {b}}},
                   {{"image_id": "b", "pose": {pose}, "included": true, "unobstructed": [true, false]}}]"#
            )
        };
        let good = file("[ false ,true ]");
        assert!(fast_records(good.as_bytes()).is_none());
        let graph = ScanGraph::from_json_bytes("s", Path::new("s.json"), good.as_bytes()).unwrap();
        assert_eq!((graph.len(), graph.edge_count()), (2, 1));
        assert_eq!(graph.index_of("a"), Some(0));
        for bad in ["[1, true]", "[[true], false]", "true", "[true false]", "[null, true]", "{}"] {
            let err = ScanGraph::from_json_bytes("s", Path::new("s.json"), file(bad).as_bytes()).unwrap_err();
            assert!(matches!(err, EvalError::Json { .. }), "{bad}: {err}");
        }
    }
}

//! A `<scan>_connectivity.json`: the fast reader, its serde fallback, the graph and Dijkstra from every node.
#![no_main]
use std::path::Path;

use libfuzzer_sys::fuzz_target;
use sali_eval::ScanGraph;

fuzz_target!(|data: &[u8]| {
    if let Ok(graph) = ScanGraph::from_json_bytes("scan", Path::new("fuzz.json"), data) {
        for node in 0..graph.len().min(8) as u32 {
            let _ = graph.dijkstra(node);
        }
    }
});

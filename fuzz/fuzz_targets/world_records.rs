//! Connectivity records with every field, as the world reader (`sali_env::WorldData::from_dir`) reads them,
//! then the graph built from them.
#![no_main]
use std::path::Path;

use libfuzzer_sys::fuzz_target;
use sali_eval::{ScanGraph, ViewpointRecord};

fuzz_target!(|data: &[u8]| {
    if let Ok(records) = serde_json_records(data) {
        let _ = ScanGraph::from_records("scan", &records, Path::new("fuzz.json"));
    }
});

fn serde_json_records(data: &[u8]) -> Result<Vec<ViewpointRecord>, sali_eval::EvalError> {
    let path = common::scratch_file("json", data);
    sali_eval::connectivity::read_records(&path)
}

#[path = "common.rs"]
mod common;

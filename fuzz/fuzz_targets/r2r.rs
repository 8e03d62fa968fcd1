//! An `R2R_<split>.json`: episodes, instruction ids under both protocols, scans.
#![no_main]
use std::path::Path;

use libfuzzer_sys::fuzz_target;
use sali_eval::Annotations;

fuzz_target!(|data: &[u8]| {
    if let Ok(a) = Annotations::r2r_from_json_bytes(Path::new("fuzz.json"), data) {
        let _ = (a.scans(), a.official_ids().len(), a.duet_ids().len());
    }
});

//! A REVERIE `BBoxes.json`.
#![no_main]
use std::path::Path;

use libfuzzer_sys::fuzz_target;
use sali_eval::ObjectVisibility;

fuzz_target!(|data: &[u8]| {
    if let Ok(v) = ObjectVisibility::from_json_bytes(Path::new("fuzz.json"), data) {
        let _ = v.is_visible("scan", "vp", "1");
    }
});

//! A house JSON (`houses/<scan>.json`): parse, validate, and derive its walls.
#![no_main]
use std::path::Path;

use libfuzzer_sys::fuzz_target;
use sali_env::House;

fuzz_target!(|data: &[u8]| {
    if let Ok(house) = House::from_json_bytes(Path::new("fuzz.json"), data) {
        let _ = house.walls();
    }
});

//! A per-world feature file (`cargo xtask features`) through `FeatureFile::open` and every lookup.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = common::scratch_file("safetensors", data);
    let _ = sali_policy::fuzzing::read_feature_file(&path);
});

#[path = "common.rs"]
mod common;

//! A safetensors file through `Weights` (mmap) and each model's `load`, plus the metadata reader.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = common::scratch_file("safetensors", data);
    let _ = sali_policy::fuzzing::load_models(&path);
});

#[path = "common.rs"]
mod common;

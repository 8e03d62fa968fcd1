//! A safetensors file through sali-imagine's `safetensors_vb` and each imagination model's `load`.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = common::scratch_file("safetensors", data);
    let _ = sali_imagine::fuzzing::load_models(&path);
});

#[path = "common.rs"]
mod common;

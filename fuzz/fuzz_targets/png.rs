//! A panorama PNG through sali-projector's readers (RGB, depth, semantics).
#![no_main]
use std::path::Path;

use libfuzzer_sys::fuzz_target;
use sali_projector::io::{decode_depth_png, decode_rgb_png, decode_semantic_png};

fuzz_target!(|data: &[u8]| {
    let path = Path::new("fuzz.png");
    let _ = decode_rgb_png(path, data);
    let _ = decode_depth_png(path, data);
    let _ = decode_semantic_png(path, data);
});

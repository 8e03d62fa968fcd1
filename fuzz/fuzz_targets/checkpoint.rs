//! A `.pt` checkpoint (torch.save zip archive with a pickle) through the state-dict reader.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = common::scratch_file("pt", data);
    let _ = sali_policy::duet::checkpoint::read_state_dict(&path);
});

#[path = "common.rs"]
mod common;

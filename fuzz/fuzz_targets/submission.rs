//! A submission in each form (the first byte picks auto, standard or segments).
#![no_main]
use std::path::Path;

use libfuzzer_sys::fuzz_target;
use sali_eval::{Submission, SubmissionFormat};

fuzz_target!(|data: &[u8]| {
    let Some((&pick, json)) = data.split_first() else { return };
    let format =
        [SubmissionFormat::Auto, SubmissionFormat::Standard, SubmissionFormat::Segments][usize::from(pick % 3)];
    let _ = Submission::from_json_bytes(Path::new("fuzz.json"), json, format);
});

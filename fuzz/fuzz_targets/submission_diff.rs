//! Differential: whatever the fast submission reader accepts, serde_json alone reads to the same submission (the
//! first byte picks auto, standard or segments). Where the fast reader declines, `from_json_bytes` is serde's.
#![no_main]
use std::path::Path;

use libfuzzer_sys::fuzz_target;
use sali_eval::{Submission, SubmissionFormat};

fuzz_target!(|data: &[u8]| {
    let Some((&pick, json)) = data.split_first() else { return };
    let format =
        [SubmissionFormat::Auto, SubmissionFormat::Standard, SubmissionFormat::Segments][usize::from(pick % 3)];
    let origin = Path::new("fuzz.json");
    if let Ok(fast) = Submission::from_json_bytes(origin, json, format) {
        let slow = Submission::from_json_bytes_serde(origin, json, format);
        assert_eq!(Some(&fast), slow.as_ref().ok(), "serde: {slow:?}");
    }
});

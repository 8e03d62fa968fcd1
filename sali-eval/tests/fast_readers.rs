//! The fast readers against serde_json on the real files: every reference submission, under every format, gives the
//! same submission (or the same error) both ways.

mod common;

use std::path::Path;

use sali_eval::{Submission, SubmissionFormat};

#[test]
fn fast_submission_reader_matches_serde_on_reference_submissions() {
    let Some(dir) = common::shared("reference/eval/submissions") else { return };
    let mut files = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let bytes = std::fs::read(&path).unwrap();
        for format in SubmissionFormat::ALL {
            let fast = Submission::from_json_bytes(Path::new("s.json"), &bytes, format);
            let slow = Submission::from_json_bytes_serde(Path::new("s.json"), &bytes, format);
            match (fast, slow) {
                (Ok(a), Ok(b)) => assert!(a == b, "{}: {format:?}: the readers differ", path.display()),
                (Err(a), Err(b)) => assert_eq!(a.to_string(), b.to_string(), "{}", path.display()),
                (a, b) => panic!("{} {format:?}: fast {:?}, serde {:?}", path.display(), a.err(), b.err()),
            }
        }
        files += 1;
    }
    assert!(files >= 9, "expected the nine reference submissions, found {files}");
}

//! A submission scored against the committed tiny example (R2R and REVERIE, both protocols, jumps allowed or not).
#![no_main]
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use sali_eval::{Annotations, Connectivity, EvalConfig, Evaluator, ObjectVisibility, Protocol, Submission};

struct Tiny {
    connectivity: Connectivity,
    r2r: Annotations,
    reverie: Annotations,
    visibility: ObjectVisibility,
}

fn tiny() -> &'static Tiny {
    static TINY: OnceLock<Tiny> = OnceLock::new();
    TINY.get_or_init(|| {
        let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures/tiny");
        let r2r = Annotations::load_r2r(&[&dir.join("R2R_tiny.json")]).expect("tiny R2R");
        let reverie = Annotations::load_reverie(&[&dir.join("REVERIE_tiny.json")]).expect("tiny REVERIE");
        let connectivity = Connectivity::load_all(&dir.join("connectivity")).expect("tiny connectivity");
        let visibility = ObjectVisibility::load(&dir.join("BBoxes_tiny.json")).expect("tiny bboxes");
        Tiny { connectivity, r2r, reverie, visibility }
    })
}

fuzz_target!(|data: &[u8]| {
    let Some((&pick, json)) = data.split_first() else { return };
    let Ok(submission) = Submission::from_json_bytes(Path::new("fuzz.json"), json, sali_eval::SubmissionFormat::Auto)
    else {
        return;
    };
    let t = tiny();
    let (annotations, visibility) = if pick & 1 == 0 { (&t.r2r, None) } else { (&t.reverie, Some(&t.visibility)) };
    let protocol = if pick & 2 == 0 { Protocol::Official } else { Protocol::Duet };
    let config = EvalConfig { protocol, allow_jumps: pick & 4 != 0 };
    let _ = Evaluator::new(&t.connectivity, annotations, visibility).evaluate(&submission, &config);
});

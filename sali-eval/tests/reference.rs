//! Every output of the official and DUET evaluators in `shared/reference/eval/`, reproduced.
//!
//! Summaries: 1e-9 (official, fractions) and 1e-7 (DUET, printed ×100); per-item lists: 1e-9; aborting runs: the
//! matching typed error.

mod common;

use std::path::{Path, PathBuf};

use sali_eval::{
    Annotations, Connectivity, EvalConfig, EvalError, Evaluator, ItemScore, ObjectVisibility, Protocol, Report,
    Submission, SubmissionFormat,
};
use serde_json::Value;

struct Data {
    connectivity: Connectivity,
    r2r: Annotations,
    reverie: Annotations,
    visibility: ObjectVisibility,
    submissions: PathBuf,
    reference: PathBuf,
}

fn data() -> Option<Data> {
    let conn = common::shared("data/matterport/connectivity")?;
    let r2r = common::shared("data/r2r/R2R_val_unseen.json")?;
    let rev = common::shared("data/reverie/REVERIE_val_unseen.json")?;
    let bboxes = common::shared("data/reverie/BBoxes.json")?;
    let reference = common::shared("reference/eval")?;
    let r2r = Annotations::load_r2r(&[&r2r]).unwrap();
    let reverie = Annotations::load_reverie(&[&rev]).unwrap();
    let mut scans = r2r.scans();
    scans.extend(reverie.scans());
    Some(Data {
        connectivity: Connectivity::load(&conn, &scans).unwrap(),
        r2r,
        reverie,
        visibility: ObjectVisibility::load(&bboxes).unwrap(),
        submissions: reference.join("submissions"),
        reference,
    })
}

fn load_json(path: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

impl Data {
    fn run(&self, name: &str, protocol: Protocol, format: SubmissionFormat) -> Result<Report, EvalError> {
        let sub = Submission::load(&self.submissions.join(format!("{name}.json")), format)?;
        let reverie = name.starts_with("reverie");
        let (ann, vis) = if reverie { (&self.reverie, Some(&self.visibility)) } else { (&self.r2r, None) };
        Evaluator::new(&self.connectivity, ann, vis).evaluate(&sub, &EvalConfig { protocol, allow_jumps: false })
    }

    fn reference(&self, protocol: &str, name: &str) -> Value {
        load_json(&self.reference.join(protocol).join(format!("{name}.json")))
    }
}

/// The largest difference measured against the peers' outputs when this file was last updated: every value is
/// reproduced bit for bit. The assertion below is the peers' tolerance; this snapshot makes a fall from exact to
/// merely within tolerance visible (raise it deliberately, with the reason, if a change makes that expected).
const MEASURED_MAX_DIFF: f64 = 0.0;

#[track_caller]
fn close(what: &str, ours: f64, theirs: f64, tol: f64) {
    let diff = (ours - theirs).abs();
    assert!(diff <= tol, "{what}: ours {ours:.17} vs reference {theirs:.17} (tolerance {tol:e})");
    assert!(
        diff <= MEASURED_MAX_DIFF,
        "{what}: ours {ours:.17} vs reference {theirs:.17}: within the tolerance {tol:e}, but no longer bit for bit \
         (snapshot {MEASURED_MAX_DIFF:e})"
    );
}

fn column(items: &[ItemScore], f: impl Fn(&ItemScore) -> f64) -> Vec<f64> {
    items.iter().map(f).collect()
}

#[track_caller]
fn same_list(what: &str, ours: &[f64], theirs: &Value) {
    let theirs: Vec<f64> = theirs.as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    assert_eq!(ours.len(), theirs.len(), "{what}: length");
    for (i, (a, b)) in ours.iter().zip(&theirs).enumerate() {
        close(&format!("{what}[{i}]"), *a, *b, 1e-9);
    }
}

fn check_official_r2r(d: &Data, name: &str, report: &Report) {
    let reference = d.reference("official", name);
    assert_eq!(reference["status"], "ok");
    let s = &reference["summary"];
    assert_eq!(report.summary.n as u64, reference["n_scored"].as_u64().unwrap());
    close("length", report.summary.tl, s["length"].as_f64().unwrap(), 1e-9);
    close("nav_error", report.summary.ne, s["nav_error"].as_f64().unwrap(), 1e-9);
    close("oracle success_rate", report.summary.osr, s["oracle success_rate"].as_f64().unwrap(), 1e-9);
    close("success_rate", report.summary.sr, s["success_rate"].as_f64().unwrap(), 1e-9);
    close("spl", report.summary.spl, s["spl"].as_f64().unwrap(), 1e-9);
    let p = &reference["per_item"];
    same_list("nav_errors", &column(&report.items, |i| i.nav_error), &p["nav_errors"]);
    same_list("oracle_errors", &column(&report.items, |i| i.oracle_error), &p["oracle_errors"]);
    same_list("trajectory_lengths", &column(&report.items, |i| i.trajectory_length), &p["trajectory_lengths"]);
    same_list("shortest_path_lengths", &column(&report.items, |i| i.shortest_path_length), &p["shortest_path_lengths"]);
}

fn check_duet(d: &Data, name: &str, report: &Report) {
    let reference = d.reference("duet", name);
    assert_eq!(reference["status"], "ok");
    let s = &reference["summary"];
    let sm = &report.summary;
    assert_eq!(sm.n as u64, reference["n_scored"].as_u64().unwrap());
    let pct = |key: &str, ours: f64| close(key, 100.0 * ours, s[key].as_f64().unwrap(), 1e-7);
    let plain = |key: &str, ours: f64| close(key, ours, s[key].as_f64().unwrap(), 1e-7);
    plain("action_steps", sm.action_steps);
    plain("steps", sm.steps);
    plain("lengths", sm.tl);
    pct("sr", sm.sr);
    pct("oracle_sr", sm.osr);
    pct("spl", sm.spl);
    let p = &reference["per_item"];
    let ids: Vec<&str> = p["instr_id"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
    let ours: Vec<&str> = report.items.iter().map(|i| i.instr_id.as_str()).collect();
    assert_eq!(ours, ids, "per-item order");
    same_list("action_steps", &column(&report.items, |i| i.action_steps), &p["action_steps"]);
    same_list("trajectory_steps", &column(&report.items, |i| i.steps), &p["trajectory_steps"]);
    same_list("trajectory_lengths", &column(&report.items, |i| i.trajectory_length), &p["trajectory_lengths"]);
    same_list("success", &column(&report.items, |i| i.success), &p["success"]);
    same_list("oracle_success", &column(&report.items, |i| i.oracle_success), &p["oracle_success"]);
    same_list("spl", &column(&report.items, |i| i.spl), &p["spl"]);
    if name.starts_with("reverie") {
        pct("rgs", sm.rgs.unwrap());
        pct("rgspl", sm.rgspl.unwrap());
        same_list("rgs", &column(&report.items, |i| i.rgs.unwrap()), &p["rgs"]);
        same_list("rgspl", &column(&report.items, |i| i.rgspl.unwrap()), &p["rgspl"]);
    } else {
        plain("nav_error", sm.ne);
        plain("oracle_error", sm.oracle_error);
        pct("nDTW", sm.ndtw);
        pct("SDTW", sm.sdtw);
        pct("CLS", sm.cls);
        same_list("nav_error", &column(&report.items, |i| i.nav_error), &p["nav_error"]);
        same_list("oracle_error", &column(&report.items, |i| i.oracle_error), &p["oracle_error"]);
        same_list("DTW", &column(&report.items, |i| i.dtw), &p["DTW"]);
        same_list("nDTW", &column(&report.items, |i| i.ndtw), &p["nDTW"]);
        same_list("SDTW", &column(&report.items, |i| i.sdtw), &p["SDTW"]);
        same_list("CLS", &column(&report.items, |i| i.cls), &p["CLS"]);
    }
}

const R2R_OK: [&str; 4] = [
    "r2r_val_unseen_shortest",
    "r2r_val_unseen_stop_early",
    "r2r_val_unseen_stop_at_start",
    "r2r_val_unseen_duplicate_first",
];

#[test]
fn official_r2r_summaries_and_items() {
    let Some(d) = data() else { return };
    for name in R2R_OK {
        let report = d.run(name, Protocol::Official, SubmissionFormat::Auto).unwrap();
        check_official_r2r(&d, name, &report);
    }
}

#[test]
fn official_r2r_duplicates_warn_and_first_wins() {
    let Some(d) = data() else { return };
    let report = d.run("r2r_val_unseen_duplicate_first", Protocol::Official, SubmissionFormat::Auto).unwrap();
    assert_eq!(report.warnings.len(), 1, "{:?}", report.warnings);
    assert!(matches!(&report.warnings[0], sali_eval::Warning::Duplicate { instr_id, .. } if instr_id == "4332_0"));
}

#[test]
fn official_r2r_missing_id_aborts() {
    let Some(d) = data() else { return };
    let reference = d.reference("official", "r2r_val_unseen_missing_one");
    assert_eq!(reference["error_type"], "AssertionError");
    match d.run("r2r_val_unseen_missing_one", Protocol::Official, SubmissionFormat::Auto) {
        Err(EvalError::MissingInstructions { count: 1, first }) => assert_eq!(first, ["6577_2"]),
        other => panic!("expected MissingInstructions, got {other:?}"),
    }
}

/// The official evaluator raises `KeyError: '<to>'` on the first step between viewpoints without an edge.
fn expect_no_edge(d: &Data, name: &str, reference_name: &str, format: SubmissionFormat) {
    let reference = d.reference("official", reference_name);
    assert_eq!(reference["error_type"], "KeyError");
    let vp = reference["error"].as_str().unwrap().trim_matches('\'').to_owned();
    match d.run(name, Protocol::Official, format) {
        Err(EvalError::NoEdge { to, .. }) => assert_eq!(to, vp),
        other => panic!("expected NoEdge to {vp}, got {other:?}"),
    }
}

#[test]
fn official_r2r_jump_aborts_on_the_same_step() {
    let Some(d) = data() else { return };
    expect_no_edge(&d, "r2r_val_unseen_jump", "r2r_val_unseen_jump", SubmissionFormat::Auto);
}

#[test]
fn official_r2r_duet_format_read_as_standard_aborts_like_the_official_evaluator() {
    let Some(d) = data() else { return };
    let name = "r2r_val_unseen_shortest_duetformat";
    expect_no_edge(&d, name, name, SubmissionFormat::Standard);
    // Detected as segments, the same file scores exactly like the standard one.
    let report = d.run(name, Protocol::Official, SubmissionFormat::Auto).unwrap();
    check_official_r2r(&d, "r2r_val_unseen_shortest", &report);
}

#[test]
fn official_r2r_allow_jumps_charges_graph_distance() {
    let Some(d) = data() else { return };
    let sub = Submission::load(&d.submissions.join("r2r_val_unseen_jump.json"), SubmissionFormat::Auto).unwrap();
    let config = EvalConfig { protocol: Protocol::Official, allow_jumps: true };
    let report = Evaluator::new(&d.connectivity, &d.r2r, None).evaluate(&sub, &config).unwrap();
    let duet = d.reference("duet", "r2r_val_unseen_jump");
    close("lengths", report.summary.tl, duet["summary"]["lengths"].as_f64().unwrap(), 1e-9);
    close("sr", 100.0 * report.summary.sr, duet["summary"]["sr"].as_f64().unwrap(), 1e-7);
}

#[test]
fn official_reverie() {
    let Some(d) = data() else { return };
    for name in ["reverie_val_unseen_shortest_correctobj", "reverie_val_unseen_stop_early_correctobj"] {
        let report = d.run(name, Protocol::Official, SubmissionFormat::Auto).unwrap();
        let reference = d.reference("official", name);
        let s = &reference["summary"];
        let sm = &report.summary;
        assert_eq!(sm.n, 3521);
        close("length", sm.tl, s["length"].as_f64().unwrap(), 1e-9);
        close("success_rate", sm.sr, s["success_rate"].as_f64().unwrap(), 1e-9);
        close("oracle success_rate", sm.osr, s["oracle success_rate"].as_f64().unwrap(), 1e-9);
        close("spl", sm.spl, s["spl"].as_f64().unwrap(), 1e-9);
        close("rgs", sm.rgs.unwrap(), s["rgs"].as_f64().unwrap(), 1e-9);
        close("rgspl", sm.rgspl.unwrap(), s["rgspl"].as_f64().unwrap(), 1e-9);
        let p = &reference["per_item"];
        same_list("rgs", &column(&report.items, |i| i.rgs.unwrap()), &p["rgs"]);
        same_list("visible", &column(&report.items, |i| i.success), &p["visible"]);
        same_list("oracle_visible", &column(&report.items, |i| i.oracle_success), &p["oracle_visible"]);
        same_list("trajectory_lengths", &column(&report.items, |i| i.trajectory_length), &p["trajectory_lengths"]);
        same_list(
            "shortest_path_lengths",
            &column(&report.items, |i| i.shortest_path_length),
            &p["shortest_path_lengths"],
        );
    }
}

#[test]
fn duet_protocol_every_reference() {
    let Some(d) = data() else { return };
    for name in [
        "r2r_val_unseen_shortest",
        "r2r_val_unseen_stop_early",
        "r2r_val_unseen_stop_at_start",
        "r2r_val_unseen_duplicate_first",
        "r2r_val_unseen_missing_one",
        "r2r_val_unseen_jump",
        "r2r_val_unseen_shortest_duetformat",
        "reverie_val_unseen_shortest_correctobj",
        "reverie_val_unseen_stop_early_correctobj",
    ] {
        let report = d.run(name, Protocol::Duet, SubmissionFormat::Auto).unwrap();
        check_duet(&d, name, &report);
    }
}

#[test]
fn duet_protocol_warns_about_missing_and_duplicates() {
    let Some(d) = data() else { return };
    let missing = d.run("r2r_val_unseen_missing_one", Protocol::Duet, SubmissionFormat::Auto).unwrap();
    assert_eq!(missing.warnings, [sali_eval::Warning::Missing { instr_id: "6577_2".into() }]);
    let dup = d.run("r2r_val_unseen_duplicate_first", Protocol::Duet, SubmissionFormat::Auto).unwrap();
    assert_eq!(dup.warnings.len(), 1);
}

/// R2R val_seen with a submission that follows every annotated path. Expected numbers: Matterport3DSimulator
/// `eval.py` @589d091b scores 1,020 items (path 757's fourth instruction is never expected), TL 10.185448644164826;
/// DUET `eval_metrics` @93e8b233 scores 1,021, TL 10.186418231418834 (both run on this machine on the same input).
#[test]
fn val_seen_id_rules() {
    let Some(conn) = common::shared("data/matterport/connectivity") else { return };
    let Some(path) = common::shared("data/r2r/R2R_val_seen.json") else { return };
    let episodes: Vec<sali_eval::R2rEpisode> = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    let predictions = episodes
        .iter()
        .flat_map(|ep| {
            (0..ep.instructions.len()).map(move |k| sali_eval::Prediction {
                instr_id: format!("{}_{k}", ep.path_id),
                path: ep.path.clone(),
                segments: ep.path.len(),
                pred_obj_id: None,
            })
        })
        .collect();
    let sub = Submission { predictions };
    let ann = Annotations::r2r(&episodes);
    let connectivity = Connectivity::load(&conn, &ann.scans()).unwrap();
    let eval = Evaluator::new(&connectivity, &ann, None);
    let official = eval.evaluate(&sub, &EvalConfig::default()).unwrap();
    assert_eq!(official.summary.n, 1020);
    close("official TL", official.summary.tl, 10.185448644164826, 1e-9);
    assert_eq!(official.warnings, [sali_eval::Warning::Extra { instr_id: "757_3".into() }]);
    let duet = eval.evaluate(&sub, &EvalConfig { protocol: Protocol::Duet, allow_jumps: false }).unwrap();
    assert_eq!(duet.summary.n, 1021);
    close("DUET TL", duet.summary.tl, 10.186418231418834, 1e-9);
}

//! The `sali-eval` binary end to end on the committed tiny example (`fixtures/tiny`), and every refusal.
//!
//! Expected numbers were produced by the peers' own code on these same files: Matterport3DSimulator
//! `tasks/R2R/eval.py` @ 589d091b (official) and VLN-DUET `eval_metrics` @ 93e8b233 (DUET, printed ×100).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

fn tiny() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../fixtures/tiny"))
}

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sali-eval")).args(args).output().unwrap()
}

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

/// `sali-eval r2r` on the tiny example with a submission file and extra flags.
fn r2r(submission: &Path, extra: &[&str]) -> Output {
    let t = tiny();
    let (conn, ann) = (t.join("connectivity"), t.join("R2R_tiny.json"));
    let mut args = vec!["r2r", "--connectivity", p(&conn), "--annotations", p(&ann), "--submission", p(submission)];
    args.extend_from_slice(extra);
    run(&args)
}

fn json_of(out: &Output) -> Value {
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

#[track_caller]
fn close(v: &Value, key: &str, expect: f64) {
    let got = v[key].as_f64().unwrap_or_else(|| panic!("no {key} in {v}"));
    assert!((got - expect).abs() <= 1e-12, "{key}: {got} vs {expect}");
}

/// A refusal: exit code 2 and exactly one stderr line, which contains every `needle`.
#[track_caller]
fn refused(out: &Output, needles: &[&str]) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stdout: {} stderr: {stderr}", String::from_utf8_lossy(&out.stdout));
    assert_eq!(stderr.lines().count(), 1, "one line expected: {stderr}");
    assert!(stderr.starts_with("error: "), "{stderr}");
    for n in needles {
        assert!(stderr.contains(n), "{n:?} not in {stderr}");
    }
    assert!(out.stdout.is_empty());
}

#[test]
fn official_matches_matterport_eval_py() {
    let out = r2r(&tiny().join("submission_r2r.json"), &["--json"]);
    let v = json_of(&out);
    assert_eq!(v["n"], 6, "the fourth instruction 2_3 is not expected by the official evaluator");
    close(&v, "tl", 4.774439060022284);
    close(&v, "ne", 1.0184162195757134);
    close(&v, "osr", 0.8333333333333334);
    close(&v, "sr", 0.8333333333333334);
    close(&v, "spl", 0.7399512432977372);
    assert!(String::from_utf8_lossy(&out.stderr).contains("instruction 2_3 is not expected: ignored"));
}

#[test]
fn duet_matches_duet_eval_metrics_in_both_forms() {
    for (file, action_steps) in
        [("submission_r2r_duet.json", 2.142857142857143), ("submission_r2r.json", 2.2857142857142856)]
    {
        let v = json_of(&r2r(&tiny().join(file), &["--json", "--protocol", "duet"]));
        assert_eq!(v["n"], 7);
        close(&v, "action_steps", action_steps);
        close(&v, "steps", 2.2857142857142856);
        close(&v, "tl", 4.406662051447672);
        close(&v, "ne", 1.15864247392204);
        close(&v, "oracle_error", 1.15864247392204);
        close(&v, "sr", 85.71428571428571 / 100.0);
        close(&v, "osr", 85.71428571428571 / 100.0);
        close(&v, "spl", 77.71010656837748 / 100.0);
        close(&v, "ndtw", 78.29859413241094 / 100.0);
        close(&v, "sdtw", 71.28290513952301 / 100.0);
        close(&v, "cls", 69.258686295321 / 100.0);
    }
}

#[test]
fn reverie_both_protocols() {
    let t = tiny();
    let (conn, ann, sub, bb) = (
        t.join("connectivity"),
        t.join("REVERIE_tiny.json"),
        t.join("submission_reverie.json"),
        t.join("BBoxes_tiny.json"),
    );
    for protocol in ["official", "duet"] {
        let out = run(&[
            "reverie",
            "--connectivity",
            p(&conn),
            "--annotations",
            p(&ann),
            "--submission",
            p(&sub),
            "--bboxes",
            p(&bb),
            "--json",
            "--protocol",
            protocol,
        ]);
        let v = json_of(&out);
        // DUET eval_metrics: lengths 5.958996317902258, sr 50, oracle_sr 100, spl 50, rgs 50, rgspl 50.
        close(&v, "tl", 5.958996317902258);
        close(&v, "sr", 0.5);
        close(&v, "osr", 1.0);
        close(&v, "spl", 0.5);
        close(&v, "rgs", 0.5);
        close(&v, "rgspl", 0.5);
    }
}

#[test]
fn table_per_item_and_subsets() {
    let dir = tempfile::tempdir().unwrap();
    let per_item = dir.path().join("items.json");
    let out = r2r(&tiny().join("submission_r2r.json"), &["--subsets", "--per-item", p(&per_item)]);
    assert!(out.status.success());
    let table = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = table.lines().collect();
    assert_eq!(lines[0], "| r2r official | n | TL | NE | OSR | SR | SPL | nDTW | SDTW | CLS |");
    assert!(lines[2].starts_with("| all | 6 | 4.77 | 1.02 | 83.33 | 83.33 | 74.00 |"), "{}", lines[2]);
    assert_eq!(lines.len(), 6, "header, rule, all, S1, S2, S3: {table}");
    assert!(lines[3].starts_with("| S1 "));
    let items: Value = serde_json::from_slice(&std::fs::read(&per_item).unwrap()).unwrap();
    assert_eq!(items.as_array().unwrap().len(), 6);
    assert_eq!(items[0]["instr_id"], "1_0");
    assert_eq!(items[0]["spl"], 1.0);
}

/// Write `text` as a submission in a temp dir and score it.
fn r2r_text(text: &str, extra: &[&str]) -> Output {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("sub.json");
    std::fs::write(&path, text).unwrap();
    r2r(&path, extra)
}

fn full_submission_with(replace: &str, with: &str) -> String {
    let text = std::fs::read_to_string(tiny().join("submission_r2r.json")).unwrap();
    assert!(text.contains(replace));
    text.replacen(replace, with, 1)
}

#[test]
fn refuses_a_missing_id() {
    let text = full_submission_with("\"1_2\"", "\"1_9\"");
    refused(&r2r_text(&text, &[]), &["1 instruction ids", "1_2"]);
}

#[test]
fn refuses_an_unknown_or_excluded_viewpoint() {
    for vp in ["nowhere", "vpf", "vpg"] {
        let text = full_submission_with("[\n    \"vpc\",", &format!("[\n    \"{vp}\","));
        refused(&r2r_text(&text, &[]), &["instruction 1_0", vp, "tinyhouse01"]);
    }
}

#[test]
fn refuses_a_wrong_start_and_an_empty_trajectory() {
    let text = r#"[{"instr_id": "1_0", "trajectory": [["vpb", 0, 0]]}]"#;
    refused(&r2r_text(text, &[]), &["instruction 1_0", "starts at vpb", "vpa"]);
    let text = r#"[{"instr_id": "1_0", "trajectory": []}]"#;
    refused(&r2r_text(text, &[]), &["instruction 1_0", "empty trajectory"]);
}

#[test]
fn refuses_a_jump_unless_allowed() {
    let text = full_submission_with(
        r#"[
    "vpb",
    0.0,
    0.0
   ],
   [
    "vpc","#,
        r#"[
    "vpc","#,
    );
    refused(&r2r_text(&text, &[]), &["instruction 1_0", "from vpa to vpc", "--allow-jumps"]);
    let v = json_of(&r2r_text(&text, &["--json", "--allow-jumps"]));
    assert_eq!(v["n"], 6);
    // DUET never checks adjacency.
    assert_eq!(json_of(&r2r_text(&text, &["--json", "--protocol", "duet"]))["n"], 7);
}

#[test]
fn duet_refuses_an_unknown_id_and_skips_missing_ones() {
    let text = full_submission_with("\"1_2\"", "\"1_9\"");
    refused(&r2r_text(&text, &["--protocol", "duet"]), &["instruction 1_9", "not in the annotations"]);
    let text = r#"[{"instr_id": "1_0", "trajectory": [["vpa", 0, 0], ["vpb", 0, 0]]}]"#;
    let out = r2r_text(text, &["--json", "--protocol", "duet"]);
    assert_eq!(json_of(&out)["n"], 1);
    assert!(String::from_utf8_lossy(&out.stderr).contains("has no trajectory: skipped"));
}

#[test]
fn refuses_malformed_json_with_its_position() {
    let out = r2r_text("[{\"instr_id\": \"1_0\",\n  \"trajectory\": [[\"vpa\" 0]]}]", &[]);
    refused(&out, &["sub.json:2:25", "expected"]);
    let out = r2r_text(r#"{"instr_id": "1_0"}"#, &[]);
    refused(&out, &["sub.json:1:", "expected a sequence"]);
}

#[test]
fn refuses_missing_files_and_scans() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope.json");
    refused(&r2r(&missing, &[]), &["cannot read", "nope.json"]);
    let empty_conn = dir.path().join("conn");
    std::fs::create_dir(&empty_conn).unwrap();
    let t = tiny();
    let (ann, sub) = (t.join("R2R_tiny.json"), t.join("submission_r2r.json"));
    let out = run(&["r2r", "--connectivity", p(&empty_conn), "--annotations", p(&ann), "--submission", p(&sub)]);
    refused(&out, &["unknown scan tinyhouse01"]);
}

#[test]
fn reverie_official_needs_an_object_prediction() {
    let dir = tempfile::tempdir().unwrap();
    let sub = dir.path().join("sub.json");
    std::fs::write(&sub, r#"[{"instr_id": "1_7_0", "trajectory": [["vpa", 0, 0]]}, {"instr_id": "1_7_1", "trajectory": [["vpa", 0, 0]]}]"#)
        .unwrap();
    let t = tiny();
    let (conn, ann, bb) = (t.join("connectivity"), t.join("REVERIE_tiny.json"), t.join("BBoxes_tiny.json"));
    let args =
        ["reverie", "--connectivity", p(&conn), "--annotations", p(&ann), "--submission", p(&sub), "--bboxes", p(&bb)];
    refused(&run(&args), &["instruction 1_7_0", "predObjId"]);
    // DUET reads `pred_objid` with `.get()`: a missing one is simply wrong.
    let mut duet = args.to_vec();
    duet.extend(["--protocol", "duet", "--json"]);
    let v = json_of(&run(&duet));
    assert_eq!(v["rgs"], 0.0);
}

#[test]
fn per_item_file_is_replaced_whole_or_left_alone() {
    let dir = tempfile::tempdir().unwrap();
    let per_item = dir.path().join("items.json");
    std::fs::write(&per_item, "previous results").unwrap();
    let text = full_submission_with("\"1_2\"", "\"1_9\"");
    let out = r2r_text(&text, &["--per-item", p(&per_item)]);
    assert_eq!(out.status.code(), Some(2));
    assert_eq!(std::fs::read_to_string(&per_item).unwrap(), "previous results");
}

/// `--paired-with`: a submission against itself differs by exactly zero; a missing baseline is refused.
#[test]
fn paired_bootstrap_against_a_baseline() {
    let sub = tiny().join("submission_r2r.json");
    let out = r2r(&sub, &["--paired-with", p(&sub), "--resamples", "500"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("ΔSR +0.0000  95 % CI [+0.0000, +0.0000]"), "{text}");
    assert!(text.contains("ΔSPL +0.0000"), "{text}");
    let missing = tiny().join("no_such_submission.json");
    let out = r2r(&sub, &["--paired-with", p(&missing)]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.lines().any(|l| l.starts_with("error: ") && l.contains("no_such_submission.json")), "{err}");
    assert!(out.stdout.is_empty());
}

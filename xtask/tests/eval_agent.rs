//! `cargo xtask eval --world ...`: the agent runs a split of the committed fixture world with seeded random tiny
//! weights, writes the submission, and the printed metrics are what sali-eval computes from the file alone.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use candle_core::Device;
use sali_eval::{Annotations, Connectivity, EvalConfig, Evaluator, ObjectVisibility, Submission, SubmissionFormat};
use sali_policy::{Config, GlocalTextPathNavCMT, Weights};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A policy folder with a tiny config sized for the fixture vocabulary and 64-wide histogram features.
fn random_policy(dir: &Path, reverie: bool) {
    let vocab = std::fs::read_to_string(root().join("fixtures/vocab.txt")).expect("vocab");
    let cfg = Config {
        vocab_size: vocab.lines().count(),
        max_position_embeddings: 256,
        image_feat_size: 64,
        obj_feat_size: if reverie { 64 } else { 0 },
        ..Config::tiny()
    };
    let weights = Weights::random(5, 0.2, &Device::Cpu);
    GlocalTextPathNavCMT::load(weights.root(), &cfg).expect("model");
    std::fs::create_dir_all(dir).expect("mkdir");
    candle_core::safetensors::save(&weights.loaded_tensors(), dir.join("weights.safetensors")).expect("save");
    std::fs::write(dir.join("config.json"), serde_json::to_string(&cfg).expect("config")).expect("write");
}

fn eval(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_xtask")).arg("eval").args(args).output().expect("run xtask")
}

fn run_task(task: &str, reverie: bool) {
    let tmp = tempfile::tempdir().expect("tmp");
    let weights = tmp.path().join("policy");
    random_policy(&weights, reverie);
    let out_dir = tmp.path().join("out");
    let world = root().join("fixtures/world");
    let out = eval(&[
        "--world",
        world.to_str().expect("utf8"),
        "--split",
        "val_unseen",
        "--task",
        task,
        "--memory",
        "reality",
        "--histogram-features",
        "--weights",
        weights.to_str().expect("utf8"),
        "--out",
        out_dir.to_str().expect("utf8"),
        "--json",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let printed: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json on stdout");
    let stem = if reverie { "submit_val_unseen_reverie" } else { "submit_val_unseen" };
    let sub = Submission::load(&out_dir.join(format!("{stem}.json")), SubmissionFormat::Auto).expect("submission");
    let conn = Connectivity::load_all(&world.join("connectivity")).expect("connectivity");
    let (ann, vis) = if reverie {
        (
            Annotations::load_reverie(&[&world.join("reverie/REVERIE_val_unseen.json")]).expect("ann"),
            Some(ObjectVisibility::load(&world.join("reverie/BBoxes.json")).expect("vis")),
        )
    } else {
        (Annotations::load_r2r(&[&world.join("r2r/R2R_val_unseen.json")]).expect("ann"), None)
    };
    assert_eq!(sub.predictions.len(), ann.official_ids().len());
    if reverie {
        assert!(sub.predictions.iter().any(|p| p.pred_obj_id.is_some()), "no predObjId written");
    }
    let report = Evaluator::new(&conn, &ann, vis.as_ref()).evaluate(&sub, &EvalConfig::default()).expect("score");
    assert_eq!(printed["sr"].as_f64(), Some(report.summary.sr), "{printed}");
    assert_eq!(printed["spl"].as_f64(), Some(report.summary.spl), "{printed}");
}

#[test]
fn r2r_submission_scores_the_same_through_sali_eval() {
    run_task("r2r", false);
}

#[test]
fn reverie_submission_scores_the_same_through_sali_eval() {
    run_task("reverie", true);
}

#[test]
fn missing_split_and_unfitting_weights_are_clear_errors() {
    let tmp = tempfile::tempdir().expect("tmp");
    let world = root().join("fixtures/world");
    let weights = tmp.path().join("policy");
    random_policy(&weights, false);
    let base = [
        "--world",
        world.to_str().expect("utf8"),
        "--memory",
        "reality",
        "--histogram-features",
        "--weights",
        weights.to_str().expect("utf8"),
    ];
    let out = eval(&[&base[..], &["--split", "no_such_split", "--out", tmp.path().to_str().expect("utf8")]].concat());
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no r2r episodes for split `no_such_split`"));

    // Weights of a 32-wide model under a config that says 48.
    let text = std::fs::read_to_string(weights.join("config.json")).expect("read");
    let mut cfg: serde_json::Value = serde_json::from_str(&text).expect("json");
    cfg["hidden_size"] = 48.into();
    std::fs::write(weights.join("config.json"), cfg.to_string()).expect("write");
    let out = eval(&[&base[..], &["--out", tmp.path().to_str().expect("utf8")]].concat());
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("do not fit"), "{err}");

    let out = eval(&[&base[..], &["--task", "reverie", "--out", tmp.path().to_str().expect("utf8")]].concat());
    assert_eq!(out.status.code(), Some(2));
}

/// The controls: a random walk needs no weights and scores below the annotated paths; shuffled instructions run the
/// same episodes (same ids and starts) with other paths' instructions; the test split scores against its goals.
#[test]
fn controls_and_the_test_split_run_and_score() {
    let tmp = tempfile::tempdir().expect("tmp");
    let world = root().join("fixtures/world");
    let w = world.to_str().expect("utf8");
    let run = |extra: &[&str], out: &str| -> serde_json::Value {
        let out_dir = tmp.path().join(out);
        let base = ["--world", w, "--memory", "reality", "--histogram-features", "--json", "--out"];
        let o = eval(&[&base[..], &[out_dir.to_str().expect("utf8")], extra].concat());
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice(&o.stdout).expect("json on stdout")
    };
    let walk = run(&["--control", "random-walk", "--seed", "3"], "walk");
    assert!(walk["sr"].as_f64().expect("sr") < 0.5, "{walk}");
    assert_eq!(walk, run(&["--control", "random-walk", "--seed", "3"], "walk2"), "seeded");
    let test = run(&["--control", "random-walk", "--split", "test"], "test");
    assert!(test["n"].as_u64().expect("n") > 0, "{test}");

    let weights = tmp.path().join("policy");
    random_policy(&weights, false);
    let p = weights.to_str().expect("utf8");
    let shuffled = run(&["--weights", p, "--control", "shuffled-instructions"], "shuffled");
    let plain = run(&["--weights", p], "plain");
    assert_eq!(shuffled["n"], plain["n"]);
    let records = |dir: &str| -> Vec<serde_json::Value> {
        let text =
            std::fs::read_to_string(tmp.path().join(dir).join("submit_val_unseen_records.json")).expect("records");
        serde_json::from_str(&text).expect("json")
    };
    let (a, b) = (records("plain"), records("shuffled"));
    assert_eq!(a.len(), b.len());
    assert!(
        a.iter()
            .zip(&b)
            .all(|(x, y)| x["instr_id"] == y["instr_id"] && x["record"]["legs"][0] == y["record"]["legs"][0])
    );
}

/// Imagination flags that contradict the memory, and a hybrid run on weights without SALI's heads, are refused with
/// exit code 2 and a message naming the problem.
#[test]
fn contradicting_imagination_flags_and_missing_heads_are_refused() {
    let tmp = tempfile::tempdir().expect("tmp");
    let world = root().join("fixtures/world");
    let weights = tmp.path().join("policy");
    random_policy(&weights, false);
    let (w, p, o) =
        (world.to_str().expect("utf8"), weights.to_str().expect("utf8"), tmp.path().to_str().expect("utf8"));
    let out =
        eval(&["--world", w, "--weights", p, "--out", o, "--memory", "reality", "--steps", "2", "--gamma", "0.5"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--steps, --gamma configure imagination"), "{err}");
    let out = eval(&["--world", w, "--weights", p, "--out", o, "--memory", "hybrid", "--steps", "0"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--steps 0"));
    let out = eval(&["--world", w, "--weights", p, "--out", o, "--gamma", "1.5"]);
    assert_eq!(out.status.code(), Some(2));
    // A DUET checkpoint has no imagination heads.
    let out = eval(&["--world", w, "--weights", p, "--out", o, "--histogram-features", "--memory", "hybrid"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("not a SALI checkpoint") && err.contains("imagination_"), "{err}");
}

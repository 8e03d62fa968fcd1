//! `cargo xtask gen-world` and `world-stats` as a user runs them: a small world is written and its statistics
//! printed; requests that cannot give a world exit with code 2 and one `error:` line, writing nothing.

use std::process::{Command, Output};

fn xtask(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_xtask")).args(args).output().expect("run xtask")
}

#[test]
fn a_small_world_is_written_and_described() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let gen_args = [
        "gen-world",
        "--out",
        out,
        "--preset",
        "small",
        "--seed",
        "3",
        "--train-houses",
        "1",
        "--val-unseen-houses",
        "1",
        "--test-houses",
        "0",
        "--paths-per-house",
        "3",
        "--reverie-per-house",
        "1",
    ];
    let run = xtask(&gen_args);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    assert!(String::from_utf8_lossy(&run.stdout).contains("2 small houses"));
    let manifest = std::fs::read_to_string(dir.path().join("world.json")).unwrap();
    assert!(manifest.contains("\"preset\": \"small\""), "{manifest}");
    let stats = xtask(&["world-stats", "--world", out, "--real", "/nonexistent"]);
    assert!(stats.status.success(), "{}", String::from_utf8_lossy(&stats.stderr));
    let table = String::from_utf8_lossy(&stats.stdout);
    for row in ["viewpoints per scan", "rooms a path stands in", "mutual information", "| related |", "P(predicted"] {
        assert!(table.contains(row), "no {row:?} in\n{table}");
    }
}

#[test]
fn impossible_worlds_exit_2_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("world");
    let out = out.to_str().unwrap();
    for extra in [
        &["--train-houses", "0", "--val-unseen-houses", "0", "--test-houses", "0"][..],
        &["--paths-per-house", "0"][..],
        &["--min-hops", "6", "--max-hops", "4"][..],
        &[
            "--train-houses",
            "1",
            "--val-unseen-houses",
            "0",
            "--test-houses",
            "0",
            "--min-hops",
            "30",
            "--max-hops",
            "35",
        ][..],
    ] {
        let mut args = vec!["gen-world", "--out", out, "--preset", "small"];
        args.extend_from_slice(extra);
        let run = xtask(&args);
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert_eq!(run.status.code(), Some(2), "{extra:?}: {stderr}");
        assert!(stderr.starts_with("error: ") && stderr.lines().count() == 1, "{extra:?}: {stderr}");
        assert!(!dir.path().join("world").exists(), "{extra:?} wrote files");
    }
    let bad_preset = xtask(&["gen-world", "--out", out, "--preset", "huge"]);
    assert_eq!(bad_preset.status.code(), Some(2));
}

#[test]
fn the_committed_vocabulary_tokenizes_every_fixture_instruction() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let tokenizer =
        sali_policy::BertTokenizer::from_vocab_file(&root.join("fixtures/vocab.txt"), 512).expect("fixtures/vocab.txt");
    let mut checked = 0;
    for split in ["train", "val_seen", "val_unseen", "test"] {
        let file = root.join(format!("fixtures/world/r2r/R2R_{split}.json"));
        let episodes: Vec<sali_eval::R2rEpisode> =
            serde_json::from_slice(&std::fs::read(&file).expect("fixture file")).expect("R2R json");
        for text in episodes.iter().flat_map(|e| &e.instructions) {
            let tokens = tokenizer.tokens(text).expect("tokenize");
            assert!(!tokens.iter().any(|t| t == "[UNK]"), "unknown word in {text:?}: {tokens:?}");
            checked += 1;
        }
    }
    assert!(checked > 100, "{checked} instructions");
}

#[test]
fn regenerating_into_a_world_refuses_without_force_and_replaces_it_with_force() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let gen_args = |seed: &'static str, houses: &'static str| {
        vec![
            "gen-world",
            "--out",
            out,
            "--preset",
            "small",
            "--seed",
            seed,
            "--train-houses",
            houses,
            "--val-unseen-houses",
            "0",
            "--test-houses",
            "0",
            "--paths-per-house",
            "2",
            "--reverie-per-house",
            "1",
        ]
    };
    // A file that is not the world's, and a README as in fixtures/world: both must survive.
    std::fs::write(dir.path().join("README.md"), "mine\n").unwrap();
    let first = xtask(&gen_args("4", "2"));
    assert!(first.status.success(), "{}", String::from_utf8_lossy(&first.stderr));
    let scans = |d: &std::path::Path| -> Vec<String> {
        let mut s: Vec<String> = std::fs::read_dir(d.join("houses"))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        s.sort();
        s
    };
    let before = scans(dir.path());
    assert_eq!(before.len(), 2);
    let world_json = std::fs::read(dir.path().join("world.json")).unwrap();

    // Without --force: exit 2, one line naming what would be overwritten, nothing touched.
    let refused = xtask(&gen_args("5", "1"));
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert_eq!(refused.status.code(), Some(2), "{stderr}");
    assert!(stderr.starts_with("error: ") && stderr.lines().count() == 1, "{stderr}");
    assert!(stderr.contains("already holds a world") && stderr.contains("--force"), "{stderr}");
    assert_eq!(std::fs::read(dir.path().join("world.json")).unwrap(), world_json);
    assert_eq!(scans(dir.path()), before);

    // With --force: the new world only (stale scans removed), the README kept.
    let mut forced = gen_args("5", "1");
    forced.push("--force");
    let run = xtask(&forced);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    assert!(String::from_utf8_lossy(&run.stdout).contains("stale"), "{}", String::from_utf8_lossy(&run.stdout));
    let after = scans(dir.path());
    assert_eq!(after.len(), 1, "{after:?}");
    let connectivity: Vec<_> = std::fs::read_dir(dir.path().join("connectivity")).unwrap().collect();
    assert_eq!(connectivity.len(), 2, "one scan's graph + scans.txt");
    assert_eq!(std::fs::read_to_string(dir.path().join("README.md")).unwrap(), "mine\n");
}

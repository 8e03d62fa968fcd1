//! `cargo xtask check-parity` end to end on the DUET reference folders: the recorded-input check and the
//! closed loop (candle panorama -> sali-graph rollout of scene.json -> candle navigation) both pass on
//! DUET's own data, and the closed loop fails when the weights or the scene are wrong.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use sali_testkit::shared;

const FOLDERS: [&str; 2] = ["duet-small", "duet-small-reverie"];

fn check_parity(reference: &Path, extra: &[&str]) -> (Output, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_xtask"))
        .arg("check-parity")
        .arg("--reference")
        .arg(reference)
        .args(extra)
        .output()
        .expect("run xtask");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    (out, stdout)
}

/// The table rows of the closed loop (`closed-loop episode|batch <tensor> ...`).
fn closed_rows(stdout: &str) -> Vec<&str> {
    stdout.lines().filter(|l| l.starts_with("closed-loop episode") || l.starts_with("closed-loop batch")).collect()
}

/// The table row of tensor `name` under `label` (`closed-loop batch`, `episode.safetensors`, ...).
fn row<'a>(stdout: &'a str, label: &str, name: &str) -> Option<&'a str> {
    let name_column = label.split_whitespace().count();
    stdout.lines().find(|l| l.starts_with(label) && l.split_whitespace().nth(name_column) == Some(name))
}

/// A copy of a reference folder whose files the test may edit.
fn copy_folder(src: &Path) -> tempfile::TempDir {
    let dir = tempfile::tempdir().expect("temp dir");
    for entry in std::fs::read_dir(src).expect("read reference folder") {
        let path = entry.expect("entry").path();
        if path.is_file() {
            std::fs::copy(&path, dir.path().join(path.file_name().expect("name"))).expect("copy");
        }
    }
    dir
}

fn edit_scene(dir: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
    let path = dir.join("scene.json");
    let mut scene: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).expect("read scene")).expect("scene json");
    edit(&mut scene);
    std::fs::write(&path, scene.to_string()).expect("write scene");
}

fn reference(folder: &str) -> Option<PathBuf> {
    shared(&format!("reference/{folder}"))
}

#[test]
fn closed_loop_matches_duet_on_both_folders() {
    for folder in FOLDERS {
        let Some(dir) = reference(folder) else {
            continue;
        };
        let (out, stdout) = check_parity(&dir, &[]);
        assert!(out.status.success(), "{folder}:\n{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
        let rows = closed_rows(&stdout);
        for kind in ["episode", "batch"] {
            let label = format!("closed-loop {kind}");
            // Three steps, each with node ids, graph-side inputs and outputs, then trajectory and stops.
            for name in ["t0.gmap_img_embeds", "t2.vp_pos_fts", "t2.gmap_embeds", "t2.fused_logits", "trajectory"] {
                let hit = row(&stdout, &label, name)
                    .unwrap_or_else(|| panic!("{folder}: no `{label} {name}` row in\n{stdout}"));
                assert!(hit.ends_with(" ok"), "{folder}: {hit}");
            }
        }
        assert!(rows.len() > 100, "{folder}: only {} closed-loop rows", rows.len());
        assert!(rows.iter().all(|r| r.ends_with(" ok")), "{folder}:\n{stdout}");
        if folder == "duet-small-reverie" {
            assert!(rows.iter().any(|r| r.contains("t0.obj_logits")), "REVERIE compares object logits");
        }
        eprintln!("{folder}:\n{}", rows.join("\n"));
    }
}

/// A perturbed pano-encoder bias: the recorded-input navigation rows cannot see it (they take DUET's
/// node embeddings), the closed loop does, through the node embeddings it builds from our panorama.
#[test]
fn closed_loop_catches_a_perturbed_panorama_weight() {
    let Some(dir) = reference("duet-small") else {
        return;
    };
    let weights = dir.join("weights.safetensors");
    let mut tensors = candle_core::safetensors::load(&weights, &candle_core::Device::Cpu).expect("load weights");
    let key = "img_embeddings.pano_encoder.layers.0.linear2.bias";
    // One element only: a shift of the whole bias would be removed by the encoder's final LayerNorm.
    let mut bias = tensors.get(key).expect("bias key").to_vec1::<f32>().expect("f32 bias");
    bias[0] += 0.05;
    let n = bias.len();
    tensors.insert(key.to_owned(), candle_core::Tensor::from_vec(bias, n, &candle_core::Device::Cpu).expect("tensor"));
    let tmp = tempfile::tempdir().expect("temp dir");
    let perturbed = tmp.path().join("perturbed.safetensors");
    candle_core::safetensors::save(&tensors, &perturbed).expect("save weights");

    let (out, stdout) = check_parity(&dir, &["--weights", perturbed.to_str().expect("utf-8 path")]);
    assert!(!out.status.success(), "a perturbed weight must fail:\n{stdout}");
    for kind in ["episode", "batch"] {
        let label = format!("closed-loop {kind}");
        let failed = |name: &str| row(&stdout, &label, name).is_some_and(|r| r.ends_with("FAIL"));
        assert!(failed("t1.gmap_img_embeds"), "{kind}: node embeddings must fail:\n{stdout}");
        assert!(failed("t1.gmap_embeds"), "{kind}: navigation outputs must fail:\n{stdout}");
    }
    // The recorded-input check of navigation takes DUET's node embeddings, so it still passes there.
    let recorded_nav = row(&stdout, "episode.safetensors", "t1.gmap_embeds")
        .unwrap_or_else(|| panic!("no recorded t1.gmap_embeds row:\n{stdout}"));
    assert!(recorded_nav.ends_with(" ok"), "{recorded_nav}");
}

/// A wrong teacher action in scene.json: the recorded files still pass, the closed loop stops with the
/// contradiction named.
#[test]
fn closed_loop_rejects_a_wrong_teacher_action() {
    let Some(src) = reference("duet-small") else {
        return;
    };
    let dir = copy_folder(&src);
    // Step 0 at A, gmap [stop, A, B, D1]: send the teacher to D1 instead of B.
    edit_scene(dir.path(), |s| s["episode"]["steps"][0]["teacher_action"][0] = 3.into());
    let (out, stdout) = check_parity(dir.path(), &[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "a wrong teacher action must fail:\n{stdout}");
    assert!(stderr.contains("episode.steps[1].obs[0].viewpoint"), "the error names the item:\n{stderr}");
    assert!(stdout.contains("0 failed"), "the recorded-input rows still pass:\n{stdout}");
}

/// A trajectory that differs from what the agent does (here: DUET's recorded final leg replaced) fails
/// the `trajectory` row, and a changed stop probability the `stop_probs` row.
#[test]
fn closed_loop_compares_trajectories_and_stop_probs() {
    let Some(src) = reference("duet-small") else {
        return;
    };
    let dir = copy_folder(&src);
    edit_scene(dir.path(), |s| {
        s["batch"]["trajectory"][0]["path"][3] = serde_json::json!(["B", "C2"]);
        let p = s["episode"]["trajectory"][0]["details"]["A"]["stop_prob"].as_f64().expect("stop prob");
        s["episode"]["trajectory"][0]["details"]["A"]["stop_prob"] = (p + 1e-3).into();
    });
    let (out, stdout) = check_parity(dir.path(), &[]);
    assert!(!out.status.success(), "must fail:\n{stdout}");
    let found = |label: &str, name: &str| {
        row(&stdout, label, name).unwrap_or_else(|| panic!("no `{label} {name}` row:\n{stdout}"))
    };
    assert!(found("closed-loop batch", "trajectory").ends_with("FAIL"));
    assert!(found("closed-loop episode", "trajectory").ends_with(" ok"));
    assert!(found("closed-loop episode", "stop_probs").ends_with("FAIL"));
    assert!(found("closed-loop batch", "stop_probs").ends_with(" ok"));
}

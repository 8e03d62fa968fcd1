//! `imagine_quality` on the committed fixture world with toy models trained a few steps: the report's keys and
//! ranges, samples spread over every held-out house, determinism for a seed, perfect scores for a copy of the
//! target, and typed errors for missing, mis-shaped and disagreeing weights.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use candle_core::{Device, Tensor};
use sali_env::semantics::NUM_CLASSES;
use sali_env::{PanoramaConfig, Split};
use sali_train::{
    ImagineWeights, InpaintTrainConfig, MANIFEST_FILE, PSNR_CAP_DB, Panorama, Provenance, QualityConfig,
    RoomTrainConfig, SpadeTrainConfig, TrainError, WaypointTrainConfig, WeightsProblem, WorldViews, imagine_quality,
    load_manifest, score, train_inpaint, train_room_type, train_spade, train_waypoint,
};

fn world_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/world")
}

fn world() -> &'static WorldViews {
    static WORLD: OnceLock<WorldViews> = OnceLock::new();
    WORLD.get_or_init(|| WorldViews::open(&world_dir()).expect("the committed fixture world"))
}

/// Toy weights of all four models at 16 × 32, each trained two steps, each with a manifest whose `config.model`
/// is the model's config.
fn write_tiny_weights(dir: &Path) {
    let provenance = Provenance { command: "test".into(), commit: "none".into(), world: world_dir() };
    train_inpaint(world(), &InpaintTrainConfig::tiny(2, 1), &provenance, Some(&dir.join("inpaint")), false).unwrap();
    train_room_type(world(), &RoomTrainConfig::tiny(2, 1), &provenance, Some(&dir.join("room-type")), false).unwrap();
    train_waypoint(world(), &WaypointTrainConfig::tiny(2, 1), &provenance, Some(&dir.join("waypoint")), false).unwrap();
    train_spade(world(), &SpadeTrainConfig::tiny(2, 1), &provenance, Some(&dir.join("spade")), false).unwrap();
}

/// The toy weights, written once per test run (under the target directory, so `cargo xtask imagine-quality
/// --weights` can try them).
fn weights_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("imagine-quality-weights");
        let _ = std::fs::remove_dir_all(&dir);
        write_tiny_weights(&dir);
        dir
    })
}

fn weights() -> ImagineWeights {
    ImagineWeights::load(weights_dir(), &Device::Cpu).unwrap()
}

fn config(seed: u64) -> QualityConfig {
    QualityConfig { samples: 6, waypoint_viewpoints: 6, seed, examples: 1, ..QualityConfig::default() }
}

const METRICS: [&str; 8] =
    ["psnr", "pearson", "sem_acc", "sem_miou", "depth_mae_m", "hole_psnr", "hole_sem_acc", "hole_depth_mae_m"];

fn check_metrics(what: &str, m: &serde_json::Value) {
    let obj = m.as_object().unwrap_or_else(|| panic!("{what} is not an object: {m}"));
    let mut keys: Vec<&str> = obj.keys().map(String::as_str).collect();
    keys.sort_unstable();
    let mut want = METRICS.to_vec();
    want.sort_unstable();
    assert_eq!(keys, want, "{what}");
    for k in METRICS {
        let v = obj[k].as_f64().unwrap_or_else(|| panic!("{what}.{k} is not a number: {}", obj[k]));
        let ok = match k {
            "psnr" | "hole_psnr" => v > 0.0 && v <= PSNR_CAP_DB,
            "pearson" => (-1.0..=1.0).contains(&v),
            "depth_mae_m" | "hole_depth_mae_m" => (0.0..10.0).contains(&v),
            _ => (0.0..=1.0).contains(&v),
        };
        assert!(ok, "{what}.{k} = {v}");
    }
}

#[test]
fn the_committed_weights_load_as_one_set_at_the_trees_size() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/weights/imagine");
    let weights = ImagineWeights::load(&dir, &Device::Cpu).expect("fixtures/weights/imagine");
    assert_eq!(weights.height(), 64);
    for model in ["inpaint", "room-type", "spade", "waypoint"] {
        let m = load_manifest(&dir.join(model).join(MANIFEST_FILE)).unwrap();
        assert_eq!(m.model, model);
        assert!(m.metrics["best_val_loss"] < m.metrics["initial_val_loss"], "{model} learned: {:?}", m.metrics);
    }
}

#[test]
fn the_report_has_every_key_in_range_over_every_held_out_house_and_repeats_for_a_seed() {
    let w = weights();
    let report = imagine_quality(world(), &w, &config(4)).unwrap();
    let json = serde_json::to_value(&report).unwrap();
    let mut keys: Vec<&str> = json.as_object().unwrap().keys().map(String::as_str).collect();
    keys.sort_unstable();
    assert_eq!(
        keys,
        ["by_step", "copy_baseline", "model", "n", "no_room_model", "projection_baseline", "size", "waypoint"]
    );
    assert_eq!(json["n"], 6);
    assert_eq!(json["size"], serde_json::json!([16, 32]));
    for k in ["model", "projection_baseline", "copy_baseline", "no_room_model"] {
        check_metrics(k, &json[k]);
    }
    assert_eq!(json["by_step"].as_object().unwrap().len(), 2);
    check_metrics("by_step.1", &json["by_step"]["1"]);
    check_metrics("by_step.2", &json["by_step"]["2"]);
    for k in ["model", "random_baseline"] {
        let m = &json["waypoint"][k];
        assert_eq!(m.as_object().unwrap().len(), 3, "{m}");
        let chamfer = m["chamfer_m"].as_f64().unwrap();
        let hausdorff = m["hausdorff_m"].as_f64().unwrap();
        assert!(chamfer > 0.0 && chamfer <= hausdorff + 1e-9 && hausdorff < 20.0, "{m}");
        assert!(m["count_diff"].as_f64().unwrap().abs() <= 10.0, "{m}");
    }
    // Equal counts by construction: the random baseline draws as many directions as the model kept.
    assert_eq!(json["waypoint"]["model"]["count_diff"], json["waypoint"]["random_baseline"]["count_diff"]);
    // Six samples, round-robin over the houses: every val_unseen house is visited.
    assert_eq!(report.houses, world().data().split_scans(Split::ValUnseen).len());
    assert!(report.houses > 1);
    assert!((report.random_distance_m - 2.0).abs() < 1.5, "{}", report.random_distance_m);
    // The models run, unlike the baselines: their numbers differ.
    assert_ne!(report.model, report.copy_baseline);
    assert_ne!(report.model, report.projection_baseline);
    // Step 2 stands further from the history: more holes.
    assert!(report.hole_fraction_by_step["2"] >= report.hole_fraction_by_step["1"] - 0.05, "{report:?}");
    assert_eq!(report.examples.len(), 2);
    for (e, step) in report.examples.iter().zip([1, 2]) {
        assert_eq!((e.sample, e.step), (0, step));
        assert_eq!(e.heatmap.len(), 1440);
        assert!((e.heatmap.iter().sum::<f64>() - 1.0).abs() < 1e-6);
        assert!(!e.waypoints.is_empty() && e.waypoints.len() <= 5);
        assert_eq!(e.heatmap_nms.iter().filter(|p| **p > 0.0).count(), e.waypoints.len());
    }
    let again = imagine_quality(world(), &w, &config(4)).unwrap();
    assert_eq!(serde_json::to_value(&again).unwrap(), json);
    let other = imagine_quality(world(), &w, &config(5)).unwrap();
    assert_ne!(serde_json::to_value(&other).unwrap(), json);
}

#[test]
fn a_copy_of_the_target_scores_perfectly_and_a_changed_one_does_not() {
    let data = world().data();
    let path = &data.paths(Split::ValUnseen)[0];
    let graph = data.scan(&path.scan).unwrap().graph();
    let frame = data.panorama(&path.scan, graph.id(path.nodes[1]), &PanoramaConfig { height: 16 }).unwrap();
    let truth = Panorama::of_frame(&frame);
    let holes: Vec<bool> = (0..truth.semantics.len()).map(|i| i % 3 == 0).collect();
    let m = score(&truth, &truth, &holes).unwrap();
    assert_eq!((m.psnr, m.hole_psnr), (Some(PSNR_CAP_DB), Some(PSNR_CAP_DB)));
    assert!((m.pearson.unwrap() - 1.0).abs() < 1e-9);
    assert_eq!((m.sem_acc, m.sem_miou, m.hole_sem_acc), (Some(1.0), Some(1.0), Some(1.0)));
    assert_eq!((m.depth_mae_m, m.hole_depth_mae_m), (Some(0.0), Some(0.0)));
    // Change the hole pixels only: the all-pixel scores drop, the hole scores drop further.
    let mut changed = truth.clone();
    for i in (0..holes.len()).filter(|&i| holes[i]) {
        changed.semantics[i] = (changed.semantics[i] + 1) % NUM_CLASSES as u8;
        changed.depth_m[i] += 0.5;
        changed.rgb[3 * i] = 255 - changed.rgb[3 * i];
    }
    let c = score(&changed, &truth, &holes).unwrap();
    assert!(c.psnr.unwrap() < 40.0 && c.hole_psnr.unwrap() < c.psnr.unwrap(), "{c:?}");
    assert!(c.sem_acc.unwrap() < 0.7 && c.hole_sem_acc == Some(0.0), "{c:?}");
    assert!((c.hole_depth_mae_m.unwrap() - 0.5).abs() < 1e-4 && c.depth_mae_m.unwrap() < 0.25, "{c:?}");
    // No holes: the hole metrics are undefined, not zero.
    let none = score(&changed, &truth, &vec![false; holes.len()]).unwrap();
    assert_eq!((none.hole_psnr, none.hole_sem_acc, none.hole_depth_mae_m), (None, None, None));
}

/// A copy of the toy weights to break.
fn copy_weights(to: &Path) {
    for m in sali_train::IMAGINE_MODELS {
        std::fs::create_dir_all(to.join(m)).unwrap();
        for f in ["model.safetensors", MANIFEST_FILE] {
            std::fs::copy(weights_dir().join(m).join(f), to.join(m).join(f)).unwrap();
        }
    }
}

fn problem(dir: &Path) -> (&'static str, WeightsProblem) {
    match ImagineWeights::load(dir, &Device::Cpu) {
        Err(TrainError::ImagineWeights { model, problem }) => (model, problem),
        other => panic!("expected a weights error, got {other:?}"),
    }
}

#[test]
fn missing_misshaped_and_disagreeing_weights_are_typed_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let (model, p) = problem(&tmp.path().join("nowhere"));
    assert_eq!(model, "inpaint");
    assert!(matches!(p, WeightsProblem::MissingFile { .. }), "{p}");

    let dir = tmp.path().join("w");
    copy_weights(&dir);
    assert!(ImagineWeights::load(&dir, &Device::Cpu).is_ok());

    // A checkpoint removed.
    std::fs::remove_file(dir.join("spade/model.safetensors")).unwrap();
    let (model, p) = problem(&dir);
    assert_eq!(model, "spade");
    assert!(matches!(&p, WeightsProblem::MissingFile { path } if path.ends_with("spade/model.safetensors")), "{p}");
    copy_weights(&dir);

    // One key of the inpaint checkpoint re-shaped, then one removed, then one added.
    let file = dir.join("inpaint/model.safetensors");
    let original = candle_core::safetensors::load(&file, &Device::Cpu).unwrap();
    let key = original.keys().min().unwrap().clone();
    let mut bad = original.clone();
    bad.insert(key.clone(), Tensor::zeros((3, 5), candle_core::DType::F32, &Device::Cpu).unwrap());
    candle_core::safetensors::save(&bad, &file).unwrap();
    let (model, p) = problem(&dir);
    assert_eq!(model, "inpaint");
    assert!(matches!(&p, WeightsProblem::Shape { key: k, found, .. } if *k == key && found == &[3, 5]), "{p}");
    let msg = TrainError::ImagineWeights { model, problem: p }.to_string();
    assert!(msg.contains("inpaint") && msg.contains(&key), "{msg}");
    let mut bad = original.clone();
    bad.remove(&key);
    candle_core::safetensors::save(&bad, &file).unwrap();
    assert!(matches!(problem(&dir), ("inpaint", WeightsProblem::MissingKey { key: k, .. }) if k == key));
    let mut bad = original.clone();
    bad.insert("stray.weight".into(), Tensor::zeros(2, candle_core::DType::F32, &Device::Cpu).unwrap());
    candle_core::safetensors::save(&bad, &file).unwrap();
    assert!(matches!(problem(&dir), ("inpaint", WeightsProblem::UnexpectedKey { key: k }) if k == "stray.weight"));
    let mut bad = original;
    let nan = Tensor::full(f32::NAN, bad[&key].dims(), &Device::Cpu).unwrap();
    bad.insert(key.clone(), nan);
    candle_core::safetensors::save(&bad, &file).unwrap();
    assert!(matches!(problem(&dir), ("inpaint", WeightsProblem::NonFinite { key: k }) if k == key));
    copy_weights(&dir);

    // A manifest whose config disagrees with the file (wider layers), one without a model config, and models
    // that disagree on the panorama size.
    let edit = |model: &str, f: &dyn Fn(&mut serde_json::Value)| {
        let path = dir.join(model).join(MANIFEST_FILE);
        let mut m = load_manifest(&path).unwrap();
        f(&mut m.config);
        m.save(&path).unwrap();
    };
    edit("room-type", &|c| {
        let wider = c["model"]["base_channels"].as_u64().unwrap() * 2;
        c["model"]["base_channels"] = serde_json::json!(wider);
    });
    let (model, p) = problem(&dir);
    assert_eq!(model, "room-type");
    assert!(matches!(p, WeightsProblem::Shape { .. }), "{p}");
    copy_weights(&dir);
    edit("waypoint", &|c| {
        c.as_object_mut().unwrap().remove("model");
    });
    assert!(matches!(problem(&dir), ("waypoint", WeightsProblem::Manifest { .. })));
    copy_weights(&dir);
    edit("spade", &|c| c["model"]["height"] = serde_json::json!(32));
    let (model, p) = problem(&dir);
    assert_eq!(model, "spade");
    assert!(
        matches!(p, WeightsProblem::SizeMismatch { field: "height", found: 32, other: "inpaint", expected: 16 }),
        "{p}"
    );
}

//! The view-encoder pipeline on the committed fixture world: targets, seeded batches, a toy training run whose
//! loss falls and repeats under the same seed, the checkpoint and manifest, and a feature file read back.

use std::path::{Path, PathBuf};

use candle_core::Device;
use sali_env::Split;
use sali_policy::{FeatureFile, ViewEncoderPretraining, Weights};
use sali_train::{
    CHECKPOINT_FILE, FeatureConfig, LOG_FILE, MANIFEST_FILE, Provenance, ViewBatches, ViewTrainConfig, WorldViews,
    extract_features, load_manifest, read_bboxes, train_view_encoder,
};

fn world_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/world")
}

fn world() -> WorldViews {
    WorldViews::open(&world_dir()).expect("the committed fixture world")
}

#[test]
fn batches_carry_the_free_targets_and_repeat_by_seed() {
    let world = world();
    let cfg = ViewTrainConfig::tiny(1, 3);
    let make = |seed| ViewBatches::new(&world, Split::Train, cfg.data.clone(), cfg.encoder.clone(), seed, &Device::Cpu);
    let batches = make(3).unwrap();
    let a = batches.batch(0).unwrap();
    assert_eq!(a.inputs.dims(), &[24, 4, 12, 16]);
    // Histograms are distributions; some view shows an object; most viewpoints stand in a room.
    let sem = a.targets.semantics.to_vec2::<f32>().unwrap();
    assert!(sem.iter().all(|row| (row.iter().sum::<f32>() - 1.0).abs() < 1e-5));
    let objects = a.targets.objects.to_vec2::<f32>().unwrap();
    assert!(objects.iter().flatten().any(|&v| v == 1.0));
    assert!(a.targets.room.iter().any(|&r| r >= 0));
    let again = make(3).unwrap().batch(0).unwrap();
    assert_eq!(
        a.inputs.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
        again.inputs.flatten_all().unwrap().to_vec1::<f32>().unwrap()
    );
    let other = make(4).unwrap().batch(0).unwrap();
    assert_ne!(a.targets.room, other.targets.room, "another seed draws other views");
}

#[test]
fn toy_training_lowers_the_loss_and_repeats_by_seed() {
    let world = world();
    let cfg = ViewTrainConfig::tiny(24, 11);
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("weights");
    let provenance = Provenance { command: "test".into(), commit: "none".into(), world: world_dir() };
    let report = train_view_encoder(&world, &cfg, &provenance, Some(&out), false).unwrap();
    let losses: Vec<f32> = report.steps.iter().map(|s| s.loss).collect();
    let head: f32 = losses[..4].iter().sum::<f32>() / 4.0;
    let tail: f32 = losses[losses.len() - 4..].iter().sum::<f32>() / 4.0;
    assert!(tail < 0.8 * head, "training loss {head} -> {tail}: {losses:?}");
    let (v0, v1) = (report.validation[0].1, report.validation.last().unwrap().1);
    assert!(v1 < 0.8 * v0, "validation loss {v0} -> {v1}");
    assert_eq!(report.best.0, cfg.steps, "the last validation is the best here");

    // Same seed, same losses (bit for bit); the run above wrote the same checkpoint.
    let again = train_view_encoder(&world, &cfg, &provenance, None, false).unwrap();
    assert_eq!(losses, again.steps.iter().map(|s| s.loss).collect::<Vec<_>>());
    let other = train_view_encoder(&world, &ViewTrainConfig::tiny(3, 12), &provenance, None, false).unwrap();
    assert_ne!(losses[..3], other.steps.iter().map(|s| s.loss).collect::<Vec<_>>()[..]);

    // The outputs: manifest, log, checkpoint loadable for inference under the same keys.
    let manifest = load_manifest(&out.join(MANIFEST_FILE)).unwrap();
    assert_eq!(manifest.seed, 11);
    assert_eq!(manifest.metrics["best_step"], cfg.steps as f64);
    let back: ViewTrainConfig = serde_json::from_value(manifest.config).unwrap();
    assert_eq!(back, cfg);
    let log = std::fs::read_to_string(out.join(LOG_FILE)).unwrap();
    assert_eq!(log.lines().filter(|l| l.contains("\"train\"")).count(), cfg.steps);
    let weights = Weights::from_safetensors(&out.join(CHECKPOINT_FILE), &Device::Cpu).unwrap();
    let model = ViewEncoderPretraining::load(weights.root(), &cfg.encoder).unwrap();
    weights.ensure_all_used().unwrap();

    // Features of the whole fixture world from that checkpoint, written and read back.
    let bboxes = read_bboxes(&world_dir()).unwrap().expect("the fixture has BBoxes.json");
    // Small crop views keep the test quick (the renderer runs unoptimised in tests).
    let fcfg = FeatureConfig {
        crop_view: sali_env::ViewConfig { width: 32, height: 24, vfov_degrees: 60.0 },
        ..FeatureConfig::new(cfg.data.clone())
    };
    let (writer, stats) = extract_features(&world, Some(&bboxes), &model, &fcfg, false).unwrap();
    let path = dir.path().join("features.safetensors");
    writer.write(&path).unwrap();
    let file = FeatureFile::open(&path).unwrap();
    assert_eq!(file.viewpoints().len(), stats.viewpoints);
    let scans: Vec<&str> = world.data().scans().collect();
    assert_eq!(stats.viewpoints, world.viewpoints(&scans).unwrap().len());
    let (scan, vp) = file.viewpoints()[0].clone();
    assert_eq!(file.view_features(&scan, &vp).unwrap().dims(), &[36, cfg.encoder.feature_size]);
    // Every REVERIE object of a viewpoint is there, by id.
    let key = bboxes.iter().find(|(_, objs)| !objs.is_empty()).map(|(k, _)| k.clone()).unwrap();
    let (scan, vp) = key.split_once('_').unwrap();
    let objs = file.object_features(scan, vp).unwrap();
    let mut want: Vec<&String> = bboxes[&key].keys().collect();
    want.sort();
    let mut got: Vec<&String> = objs.ids.iter().collect();
    got.sort();
    assert_eq!(got, want);
    assert!(objs.directions.iter().all(|d| d[0].is_finite() && d[1].abs() < 1.6));
    assert!(stats.objects > 0);
}

#[test]
fn committed_weights_load_under_their_manifest() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/weights/view-encoder");
    let manifest = load_manifest(&dir.join(MANIFEST_FILE)).unwrap();
    assert_eq!(manifest.model, "view-encoder");
    let cfg: ViewTrainConfig = serde_json::from_value(manifest.config).unwrap();
    // The committed encoder's heads fit the world's vocabularies as this code builds them.
    let current = ViewTrainConfig::default();
    assert_eq!(
        (cfg.encoder.num_object_classes, cfg.encoder.num_semantic_classes, cfg.encoder.num_room_types),
        (current.encoder.num_object_classes, current.encoder.num_semantic_classes, current.encoder.num_room_types)
    );
    let weights = Weights::from_safetensors(&dir.join(&manifest.weights), &Device::Cpu).unwrap();
    ViewEncoderPretraining::load(weights.root(), &cfg.encoder).unwrap();
    weights.ensure_all_used().unwrap();
    assert!(manifest.metrics["best_val_loss"] < manifest.metrics["initial_val_loss"]);
}

//! Policy fine-tuning on the committed fixture world: pre-training weights convert to the navigation model, a toy
//! DAgger run lowers its imitation loss, repeats by seed and writes what `cargo xtask eval` reads, and bad input is
//! a typed error.

mod common;

use std::path::{Path, PathBuf};

use common::{C, D, vocab, vocab_len, world_dir, write_features};
use sali_agent::TaskKind;
use sali_policy::GlocalTextPathNavCMT;
use sali_train::{
    MANIFEST_FILE, POLICY_CONFIG_FILE, POLICY_WEIGHTS_FILE, PolicyFinetuneConfig, PolicyFinetuneInputs,
    PolicyFinetuneReport, PolicyPretrainConfig, PolicyPretrainInputs, Provenance, TrainError, finetune_policy,
    load_manifest, load_pretrained, navigation_model, pretrain_policy,
};

struct Fixture {
    dir: tempfile::TempDir,
    features: PathBuf,
}

fn fixture() -> Fixture {
    let dir = tempfile::tempdir().unwrap();
    let features = dir.path().join("features.safetensors");
    write_features(&features, D);
    Fixture { dir, features }
}

fn inputs(f: &Fixture, init: Option<PathBuf>) -> PolicyFinetuneInputs {
    PolicyFinetuneInputs { world: world_dir(), features: f.features.clone(), vocab: vocab(), init }
}

fn tiny(task: TaskKind, iterations: usize, seed: u64) -> PolicyFinetuneConfig {
    let model = PolicyPretrainConfig::tiny(task, D, C, vocab_len(), 1, 0).model;
    PolicyFinetuneConfig {
        batch_size: 4,
        iterations,
        lr: 2e-3,
        eval_every: iterations.max(1),
        val_episodes: 8,
        report_splits: vec![],
        seed,
        ..PolicyFinetuneConfig::small(task, model)
    }
}

fn run(f: &Fixture, cfg: &PolicyFinetuneConfig, out: Option<&Path>) -> PolicyFinetuneReport {
    finetune_policy(&inputs(f, None), cfg, &Provenance::default(), out, false).unwrap()
}

fn mean(xs: impl Iterator<Item = f32>) -> f32 {
    let v: Vec<f32> = xs.collect();
    v.iter().sum::<f32>() / v.len() as f32
}

#[test]
fn pretrained_weights_become_the_navigation_model() {
    let f = fixture();
    let out = f.dir.path().join("pretrain");
    let cfg = PolicyPretrainConfig::tiny(TaskKind::Reverie, D, C, vocab_len(), 2, 0);
    let pre = PolicyPretrainInputs { world: world_dir(), features: f.features.clone(), vocab: vocab() };
    pretrain_policy(&pre, &cfg, &Provenance::default(), Some(&out), false).unwrap();
    let (model_cfg, weights) = load_pretrained(&out).unwrap();
    assert_eq!(model_cfg, cfg.model);
    // The encoders lose `bert.`, the heads keep their names, the pre-training-only heads are gone.
    assert!(weights.keys().any(|k| k.starts_with("lang_encoder.")));
    assert!(weights.keys().any(|k| k.starts_with("og_head.")));
    assert!(!weights.keys().any(|k| k.starts_with("bert.") || k.starts_with("mlm_head.")));
    let expected = sali_policy::expected_keys(|vb| GlocalTextPathNavCMT::load(vb, &cfg.model)).unwrap();
    assert_eq!(weights.len(), expected.len());
    navigation_model(weights.clone(), &cfg.model).unwrap();

    // A missing key is named.
    let mut pretrained =
        candle_core::safetensors::load(out.join(sali_train::CHECKPOINT_FILE), &candle_core::Device::Cpu).unwrap();
    pretrained.remove("bert.og_head.net.0.weight");
    pretrained.remove("og_head.net.0.weight");
    let err = sali_policy::pretrain::navigation_weights(pretrained, &cfg.model).unwrap_err();
    assert!(err.to_string().contains("og_head.net.0.weight"), "{err}");
    // A run that is not a pre-training run is refused.
    let err = load_pretrained(&world_dir()).unwrap_err();
    assert!(matches!(err, TrainError::Io { .. } | TrainError::Config(_)), "{err}");
}

#[test]
fn toy_dagger_lowers_the_imitation_loss_and_repeats_by_seed() {
    let f = fixture();
    let out = f.dir.path().join("policy");
    let report = run(
        &f,
        &PolicyFinetuneConfig { lr: 5e-3, report_splits: vec!["val_seen".into()], ..tiny(TaskKind::R2r, 60, 5) },
        Some(&out),
    );
    let it = &report.iterations;
    assert!(it.iter().all(|r| r.teacher_loss.is_finite() && r.sample_loss.is_finite() && r.grad_norm > 0.0));
    // The teacher rollout's loss is comparable across iterations (its length is the annotated path's); the
    // sampled one's grows while the agent learns not to stop at once, so the agent's validation shows the rest.
    let (first, last) = (mean(it[..15].iter().map(|r| r.teacher_loss)), mean(it[45..].iter().map(|r| r.teacher_loss)));
    assert!(last < 0.9 * first, "teacher loss {first} -> {last}");
    let (v0, v1) = (report.validation[0], report.validation[1]);
    assert!(v1.sr > v0.sr && v1.ne < v0.ne, "validation {v0:?} -> {v1:?}");
    assert_eq!(report.validation.len(), 2);
    assert!(report.validation.iter().all(|v| (0.0..=1.0).contains(&v.sr) && v.spl <= v.sr + 1e-9));

    // What `cargo xtask eval --weights` reads: config.json + weights.safetensors (+ vocab.txt), and a manifest.
    let cfg = sali_policy::Config::from_file(&out.join(POLICY_CONFIG_FILE)).unwrap();
    GlocalTextPathNavCMT::from_safetensors(&out.join(POLICY_WEIGHTS_FILE), &cfg, &candle_core::Device::Cpu).unwrap();
    assert!(out.join("vocab.txt").is_file());
    let manifest = load_manifest(&out.join(MANIFEST_FILE)).unwrap();
    assert_eq!(manifest.model, "policy-r2r");
    assert_eq!(manifest.metrics["best_iteration"], report.best.iteration as f64);
    assert!(report.splits["val_seen"].n > 0);
    assert_eq!(manifest.metrics["val_seen_sr"], report.splits["val_seen"].sr);

    let losses = |r: &PolicyFinetuneReport| -> Vec<(f32, f32)> {
        r.iterations.iter().map(|i| (i.teacher_loss, i.sample_loss)).collect()
    };
    let (a, b) = (run(&f, &tiny(TaskKind::R2r, 3, 1), None), run(&f, &tiny(TaskKind::R2r, 3, 1), None));
    assert_eq!(losses(&a), losses(&b), "same seed, same losses bit for bit");
    assert_ne!(losses(&a), losses(&run(&f, &tiny(TaskKind::R2r, 3, 2), None)), "another seed, another run");
}

#[test]
fn reverie_fine_tuning_trains_the_object_head() {
    let f = fixture();
    let report = run(&f, &tiny(TaskKind::Reverie, 4, 0), None);
    assert!(report.iterations.iter().any(|r| r.og_loss > 0.0), "no step stood at a goal with its object in view");
    assert!(report.best.rgs.is_some());
}

#[test]
fn bad_inputs_are_typed_errors() {
    let f = fixture();
    // An R2R model for REVERIE.
    let cfg = PolicyFinetuneConfig { task: TaskKind::Reverie, ..tiny(TaskKind::R2r, 1, 0) };
    let err = finetune_policy(&inputs(&f, None), &cfg, &Provenance::default(), None, false).unwrap_err();
    assert!(matches!(err, TrainError::Config(ref m) if m.contains("obj_feat_size")), "{err}");
    // A feature file of another width.
    let mut cfg = tiny(TaskKind::R2r, 1, 0);
    cfg.model.image_feat_size = D + 4;
    let err = finetune_policy(&inputs(&f, None), &cfg, &Provenance::default(), None, false).unwrap_err();
    assert!(matches!(err, TrainError::Policy(sali_policy::PolicyError::FeatureSize { .. })), "{err}");
    // A validation split the world does not have.
    let cfg = PolicyFinetuneConfig { val_split: "val_nowhere".into(), ..tiny(TaskKind::R2r, 1, 0) };
    let err = finetune_policy(&inputs(&f, None), &cfg, &Provenance::default(), None, false).unwrap_err();
    assert!(matches!(err, TrainError::Agent(sali_agent::AgentError::NoEpisodes { .. })), "{err}");
    // An initialisation directory without a pre-training run.
    let err = finetune_policy(
        &inputs(&f, Some(f.dir.path().to_path_buf())),
        &tiny(TaskKind::R2r, 1, 0),
        &Provenance::default(),
        None,
        false,
    )
    .unwrap_err();
    assert!(matches!(err, TrainError::Io { .. }), "{err}");
}

/// The committed policy and its pre-training run load as `cargo xtask eval` and `train policy --init` read them,
/// and their manifests agree with their files.
#[test]
fn committed_policy_weights_load() {
    let dir = common::root().join("fixtures/weights");
    let (pre_cfg, pre) = load_pretrained(&dir.join("policy-pretrain-r2r")).unwrap();
    let policy = dir.join("policy-r2r");
    let cfg = sali_policy::Config::from_file(&policy.join(POLICY_CONFIG_FILE)).unwrap();
    assert_eq!(cfg, pre_cfg, "fine-tuned from that pre-training run");
    let model =
        GlocalTextPathNavCMT::from_safetensors(&policy.join(POLICY_WEIGHTS_FILE), &cfg, &candle_core::Device::Cpu)
            .unwrap();
    assert_eq!(model.config().image_feat_size, 128, "the committed view encoder's D");
    let saved = candle_core::safetensors::load(policy.join(POLICY_WEIGHTS_FILE), &candle_core::Device::Cpu).unwrap();
    assert_eq!(saved.len(), pre.len());
    let manifest = load_manifest(&policy.join(MANIFEST_FILE)).unwrap();
    assert_eq!(manifest.model, "policy-r2r");
    let config: PolicyFinetuneConfig = serde_json::from_value(manifest.config).unwrap();
    assert_eq!(config.model, cfg);
    for key in ["val_unseen_sr", "val_unseen_spl", "test_sr", "test_spl", "iterations_run"] {
        assert!(manifest.metrics.contains_key(key), "manifest lacks {key}");
    }
}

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
    load_manifest, load_pretrained, navigation_model, pretrain_policy, spread_episodes,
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
    let pre = PolicyPretrainInputs { world: world_dir(), features: f.features.clone(), vocab: vocab(), init: None };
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

/// The committed policies (R2R, REVERIE) and their pre-training runs load as `cargo xtask eval` and `train policy
/// --init` read them, and their manifests agree with their files.
#[test]
fn committed_policy_weights_load() {
    let dir = common::root().join("fixtures/weights");
    for (task, keys) in [
        ("r2r", &["val_unseen_sr", "val_unseen_spl", "test_sr", "test_spl", "iterations_run"][..]),
        ("reverie", &["val_unseen_sr", "val_unseen_spl", "val_unseen_rgs", "val_unseen_rgspl", "iterations_run"][..]),
    ] {
        let (pre_cfg, pre) = load_pretrained(&dir.join(format!("policy-pretrain-{task}"))).unwrap();
        let policy = dir.join(format!("policy-{task}"));
        let cfg = sali_policy::Config::from_file(&policy.join(POLICY_CONFIG_FILE)).unwrap();
        assert_eq!(cfg, pre_cfg, "{task}: fine-tuned from that pre-training run");
        assert_eq!(cfg.has_objects(), task == "reverie", "{task}: an object head for REVERIE only");
        let model =
            GlocalTextPathNavCMT::from_safetensors(&policy.join(POLICY_WEIGHTS_FILE), &cfg, &candle_core::Device::Cpu)
                .unwrap();
        assert_eq!(model.config().image_feat_size, 128, "the committed view encoder's D");
        let saved =
            candle_core::safetensors::load(policy.join(POLICY_WEIGHTS_FILE), &candle_core::Device::Cpu).unwrap();
        assert_eq!(saved.len(), pre.len(), "{task}");
        let manifest = load_manifest(&policy.join(MANIFEST_FILE)).unwrap();
        assert_eq!(manifest.model, format!("policy-{task}"));
        let config: PolicyFinetuneConfig = serde_json::from_value(manifest.config).unwrap();
        assert_eq!(config.model, cfg);
        for key in keys {
            assert!(manifest.metrics.contains_key(*key), "{task}: manifest lacks {key}");
        }
    }
}

/// SALI fine-tuning on the committed fixture world with tiny models: the imitation loss falls, only the paper's
/// trained parts move (the panorama encoder, the local branch and DUET's heads stay bit for bit), the run writes a
/// SALI policy directory, and bad input is a typed error.
mod sali_finetuning {
    use std::path::Path;
    use std::sync::Arc;

    use crate::common::{C, D, vocab, vocab_len, world_dir, write_features};
    use candle_core::Device;
    use candle_nn::VarMap;
    use sali_agent::{ImaginationCache, ImaginationParts, TaskKind};
    use sali_env::{ObservationSource, PanoramaConfig, RenderSource, ViewConfig, WorldData};
    use sali_imagine::{
        ImaginationModels, ImaginationTree, InpaintConfig, Inpainter, NmsConfig, RoomRefinement, SpadeConfig,
        SpadeGenerator, TreeConfig, WaypointConfig, WaypointModel, WaypointSource, trainable_vb,
    };
    use sali_policy::{GlocalTextPathNavCMT, SaliConfig, SaliPolicy, ViewEncoder, ViewEncoderConfig, Weights};
    use sali_train::{
        MANIFEST_FILE, POLICY_CONFIG_FILE, POLICY_WEIGHTS_FILE, PolicyPretrainConfig, Provenance, SALI_TRAINED,
        SaliFinetuneConfig, SaliFinetuneInputs, finetune_sali, load_manifest,
    };

    const H: usize = 16;

    fn tree() -> ImaginationTree {
        let vm = VarMap::new();
        let vb = trainable_vb(&vm, 3, &Device::Cpu);
        let classes = sali_env::semantics::NUM_CLASSES;
        let inpaint =
            Inpainter::load(vb.pp("inpaint"), &InpaintConfig { classes, height: H, ..InpaintConfig::tiny() }).unwrap();
        let spade =
            SpadeGenerator::load(vb.pp("spade"), &SpadeConfig { classes, height: H, ..SpadeConfig::tiny() }).unwrap();
        let waypoint =
            WaypointModel::load(vb.pp("waypoint"), &WaypointConfig { height: H, ..WaypointConfig::tiny() }).unwrap();
        let models = ImaginationModels { inpaint, room: None, spade, waypoint: Some(waypoint) };
        let cfg = TreeConfig {
            steps: 2,
            history: 2,
            per_step_cap: 2,
            room: RoomRefinement::Off,
            waypoints: WaypointSource::Model(NmsConfig::default()),
            seed: 1,
        };
        ImaginationTree::new(models, cfg).unwrap()
    }

    fn encoder() -> ViewEncoder {
        let cfg = ViewEncoderConfig { feature_size: D, ..ViewEncoderConfig::tiny() };
        let w = Weights::from_tensors(
            sali_policy::ViewEncoderPretraining::init(&cfg, 2, &Device::Cpu).unwrap(),
            &Device::Cpu,
        );
        ViewEncoder::load(w.root().pp("encoder"), &cfg).unwrap()
    }

    /// A reality-only policy directory (seeded DUET weights), what `train sali --init` reads.
    fn duet_dir(dir: &Path) -> sali_policy::Config {
        let model = PolicyPretrainConfig::tiny(TaskKind::R2r, D, C, vocab_len(), 1, 0).model;
        let w = Weights::random(4, 0.05, &Device::Cpu);
        GlocalTextPathNavCMT::load(w.root(), &model).unwrap();
        std::fs::create_dir_all(dir).unwrap();
        candle_core::safetensors::save(&w.loaded_tensors(), dir.join(POLICY_WEIGHTS_FILE)).unwrap();
        std::fs::write(dir.join(POLICY_CONFIG_FILE), serde_json::to_vec(&model).unwrap()).unwrap();
        model
    }

    #[test]
    fn toy_sali_finetuning_lowers_the_loss_and_trains_only_the_papers_parts() {
        let tmp = tempfile::tempdir().unwrap();
        let features = tmp.path().join("features.safetensors");
        write_features(&features, D);
        let init = tmp.path().join("duet");
        let model = duet_dir(&init);
        let (tree, encoder) = (tree(), encoder());
        let cache = ImaginationCache::new();
        let data = WorldData::from_dir(&world_dir()).unwrap();
        let scans: Vec<String> = data.scans().map(str::to_owned).collect();
        let source: Arc<dyn ObservationSource> = Arc::new(
            RenderSource::from_world_dir(&world_dir(), &scans, PanoramaConfig { height: H }, ViewConfig::default())
                .unwrap(),
        );
        let views = ViewConfig { width: encoder.config().width, height: encoder.config().height, vfov_degrees: 60.0 };
        let inputs = SaliFinetuneInputs {
            world: world_dir(),
            features,
            vocab: vocab(),
            init: init.clone(),
            imagination: ImaginationParts { tree: &tree, encoder: &encoder, views, cache: Some(&cache) },
            source,
        };
        let cfg = SaliFinetuneConfig {
            batch_size: 3,
            iterations: 16,
            lr: 3e-3,
            train_paths: 1,
            eval_every: 16,
            val_episodes: 3,
            ..SaliFinetuneConfig::small(TaskKind::R2r, model.clone())
        };
        let out = tmp.path().join("sali");
        let report = finetune_sali(&inputs, &cfg, &Provenance::default(), Some(&out), false).unwrap();
        let l = &report.losses;
        assert_eq!(l.len(), 16);
        let mean = |xs: &[f32]| xs.iter().sum::<f32>() / xs.len() as f32;
        assert!(mean(&l[12..]) < 0.9 * mean(&l[..4]), "imitation loss {l:?}");
        // One path's three instructions share their teacher trajectory: after the first epoch imagination is cached.
        let stats = cache.stats();
        assert!(stats.trees > 0 && stats.cache_hits > stats.trees, "{stats:?}");

        // Only SALI's trained parts moved; everything else is the DUET checkpoint bit for bit.
        let before = candle_core::safetensors::load(init.join(POLICY_WEIGHTS_FILE), &Device::Cpu).unwrap();
        let after = candle_core::safetensors::load(out.join(POLICY_WEIGHTS_FILE), &Device::Cpu).unwrap();
        let bits = |t: &candle_core::Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let mut moved = 0;
        for (k, t) in &after {
            let trained = SALI_TRAINED.iter().any(|p| k.starts_with(p));
            match before.get(k) {
                Some(b) if !trained => assert_eq!(bits(b), bits(t), "frozen `{k}` changed"),
                Some(b) if bits(b) != bits(t) => moved += 1,
                _ => {}
            }
        }
        assert!(moved > 0 || report.best.iteration == 0, "nothing trained moved");
        assert!(after.keys().any(|k| k.starts_with("imagination_fuse_linear.")));
        SaliPolicy::from_safetensors(&out.join(POLICY_WEIGHTS_FILE), &model, SaliConfig::default(), &Device::Cpu)
            .unwrap();
        assert_eq!(load_manifest(&out.join(MANIFEST_FILE)).unwrap().model, "sali-r2r");

        // A policy directory without weights is named.
        let empty = tmp.path().join("empty");
        duet_dir(&empty);
        std::fs::remove_file(empty.join(POLICY_WEIGHTS_FILE)).unwrap();
        let bad = SaliFinetuneInputs { init: empty, ..inputs };
        let err =
            finetune_sali(&bad, &SaliFinetuneConfig { iterations: 1, ..cfg }, &Provenance::default(), None, false)
                .unwrap_err();
        assert!(err.to_string().contains(POLICY_WEIGHTS_FILE), "{err}");
    }
}

/// Validation subsets reach every part of the split (it is ordered house by house), keep its order and size.
#[test]
fn validation_subsets_spread_over_the_split() {
    let split: Vec<usize> = (0..10).collect();
    assert_eq!(spread_episodes(split.clone(), 4), vec![0, 2, 5, 7]);
    assert_eq!(spread_episodes(split.clone(), 1), vec![0]);
    assert_eq!(spread_episodes(split.clone(), 10), split);
    assert_eq!(spread_episodes(split.clone(), 25), split);
    let picked = spread_episodes((0..561).collect::<Vec<usize>>(), 200);
    assert_eq!(picked.len(), 200);
    assert!(picked.windows(2).all(|w| w[0] < w[1] && w[1] - w[0] <= 3), "evenly strided");
    assert!(*picked.last().unwrap() >= 557, "reaches the split's last houses");
}

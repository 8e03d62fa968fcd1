//! The imagination-model pipeline on the committed fixture world: pairs whose target is the panorama at the
//! sampled viewpoint and whose guidance agrees with it, seeded batches, toy inpaint and room-type runs whose
//! losses fall and repeat under the same seed, checkpoints that load, typed errors for bad configs.

use std::path::{Path, PathBuf};

use candle_core::Device;
use sali_env::{ImaginationConfig, ImaginationSamples, PanoramaConfig, PathSource, Split};
use sali_imagine::{
    GeneratorLossWeights, Inpainter, PerceptualFeatures, SpadeGenerator, generator_loss, safetensors_vb, tensors_vb,
};
use sali_train::{
    CHECKPOINT_FILE, CURVES_FILE, EncoderPerceptual, InpaintTrainConfig, LAYER_WEIGHTS, LOG_FILE, MANIFEST_FILE,
    Provenance, RoomTrainConfig, SpadeBatches, SpadeDataConfig, SpadeTrainConfig, StructureBatches,
    StructureDataConfig, TrainError, WaypointBatches, WaypointDataConfig, WaypointTrainConfig, WorldViews,
    load_manifest, splat_history, splat_history_rgb, train_inpaint, train_room_type, train_spade, train_waypoint,
};

fn world_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/world")
}

fn world() -> WorldViews {
    WorldViews::open(&world_dir()).expect("the committed fixture world")
}

fn provenance() -> Provenance {
    Provenance { command: "test".into(), commit: "none".into(), world: world_dir() }
}

fn flat(t: &candle_core::Tensor) -> Vec<f32> {
    t.flatten_all().unwrap().to_dtype(candle_core::DType::F32).unwrap().to_vec1().unwrap()
}

#[test]
fn a_pair_targets_the_rendered_panorama_and_its_guidance_agrees_with_it() {
    let world = world();
    let cfg = StructureDataConfig { height: 32, ..StructureDataConfig::default() };
    let batches = StructureBatches::new(&world, Split::Train, cfg, 5).unwrap();
    let mut errors = Vec::new();
    for i in 0..4 {
        let pair = batches.pair(i, None).unwrap();
        let rendered = world.data().panorama(&pair.scan, &pair.viewpoint, &PanoramaConfig { height: 32 }).unwrap();
        assert_eq!(pair.target.depth_m, rendered.depth, "pair {i}: target depth is the renderer's");
        assert_eq!(pair.target.semantics, rendered.semantic);
        assert_eq!(pair.room, world.room_type(&pair.scan, &pair.viewpoint).unwrap());
        assert!(pair.coverage > 0.05 && pair.coverage < 1.0, "pair {i}: coverage {}", pair.coverage);
        // Where the history reaches the target pose, the splatted depth is mostly the rendered one (same world
        // frame and panorama convention); surfaces the history never saw let farther points through, so the
        // check is on the median.
        errors.extend(
            (0..rendered.depth.len())
                .filter(|&p| pair.input.valid[p] && rendered.depth[p] > 0.0)
                .map(|p| (pair.input.depth_m[p] - rendered.depth[p]).abs() / rendered.depth[p]),
        );
    }
    errors.sort_by(f32::total_cmp);
    assert!(errors.len() > 1000, "{} guided pixels", errors.len());
    let median = errors[errors.len() / 2];
    assert!(median < 0.1, "median relative depth error {median}");

    // A frame splatted into its own pose is itself.
    let icfg = ImaginationConfig {
        history: 1,
        panorama: PanoramaConfig { height: 32 },
        samples_per_epoch: 1,
        source: PathSource::R2r,
        max_neighbours: Some(1),
    };
    let sample = ImaginationSamples::new(world.data(), Split::Train, icfg, 1).unwrap().sample(0).unwrap();
    let current = &sample.history[0];
    let own = splat_history(&sample.history, current, 32).unwrap();
    let hit: Vec<usize> =
        (0..own.valid.len()).filter(|&p| current.frame.semantic[p] != 0 && current.frame.depth[p] > 0.0).collect();
    assert!(hit.iter().all(|&p| own.valid[p] && (own.depth_m[p] - current.frame.depth[p]).abs() < 1e-3));
    assert!(hit.iter().all(|&p| own.semantics[p] == current.frame.semantic[p]));
}

#[test]
fn batches_repeat_by_seed_and_augmentation_rolls_input_and_target_together() {
    let world = world();
    let cfg = InpaintTrainConfig::tiny(1, 3);
    let make = |seed| StructureBatches::new(&world, Split::Train, cfg.data.clone(), seed).unwrap();
    let a = make(3).batch(1, &cfg.model, &Device::Cpu).unwrap();
    assert_eq!(a.input.dims(), &[2, 42 + 3, 16, 32]);
    assert_eq!(a.target_one_hot.dims(), &[2, 42, 16, 32]);
    let again = make(3).batch(1, &cfg.model, &Device::Cpu).unwrap();
    assert_eq!(flat(&a.input), flat(&again.input));
    assert_eq!(flat(&a.target_depth), flat(&again.target_depth));
    let other = make(4).batch(1, &cfg.model, &Device::Cpu).unwrap();
    assert_ne!(flat(&a.input), flat(&other.input), "another seed draws other pairs");

    // The augmented target is the plain target rolled by some shift; augmentation only removes guidance.
    let batches = make(3);
    let plain = batches.pair(7, None).unwrap();
    let aug = batches.pair(7, Some(99)).unwrap();
    let shift = (0..32).find(|&s| plain.target.roll_columns(s) == aug.target).expect("a roll of the target");
    let rolled = plain.input.roll_columns(shift);
    assert!(aug.input.valid.iter().zip(&rolled.valid).all(|(&a, &p)| !a || p));
    assert!(aug.input.valid.iter().filter(|&&v| v).count() <= rolled.valid.iter().filter(|&&v| v).count());
}

#[test]
fn toy_inpaint_training_lowers_the_loss_repeats_by_seed_and_writes_a_loadable_checkpoint() {
    let world = world();
    let cfg = InpaintTrainConfig::tiny(16, 11);
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("inpaint");
    let report = train_inpaint(&world, &cfg, &provenance(), Some(&out), false).unwrap();
    let losses: Vec<f32> = report.steps.iter().map(|s| s.loss).collect();
    assert_eq!(losses.len(), 16);
    let head: f32 = losses[..4].iter().sum::<f32>() / 4.0;
    let tail: f32 = losses[losses.len() - 4..].iter().sum::<f32>() / 4.0;
    assert!(tail < 0.7 * head, "training loss {head} -> {tail}: {losses:?}");
    let (v0, v1) = (report.validation[0].1, report.validation.last().unwrap().1);
    assert!(v1 < 0.7 * v0, "validation loss {v0} -> {v1}");
    assert!(report.best_metrics["sem_acc"] > 0.2, "{:?}", report.best_metrics);
    let baseline = report.best_metrics["baseline_sem_acc"];
    assert!(baseline > 0.0 && baseline < 1.0, "projection baseline {baseline}");

    let again = train_inpaint(&world, &cfg, &provenance(), None, false).unwrap();
    assert_eq!(losses, again.steps.iter().map(|s| s.loss).collect::<Vec<_>>(), "same seed, same losses");
    let other = train_inpaint(&world, &InpaintTrainConfig::tiny(16, 12), &provenance(), None, false).unwrap();
    assert_ne!(losses, other.steps.iter().map(|s| s.loss).collect::<Vec<_>>());

    // The checkpoint holds the best weights under the model's keys.
    let manifest = load_manifest(&out.join(MANIFEST_FILE)).unwrap();
    assert_eq!(manifest.model, "inpaint");
    assert_eq!(manifest.metrics["best_val_loss"], f64::from(report.best.1));
    let log = std::fs::read_to_string(out.join(LOG_FILE)).unwrap();
    assert_eq!(log.lines().filter(|l| l.contains("\"train\"")).count(), 16);
    let curves = image::open(out.join(CURVES_FILE)).expect("a PNG of the curves").to_rgb8();
    assert_eq!(curves.dimensions(), (900, 700));
    assert!(curves.pixels().any(|p| p.0 == [0, 0, 255]), "the running mean is drawn in blue");
    assert!(curves.pixels().any(|p| p.0 == [255, 0, 0]), "the validation curve in red");
    let dev = Device::Cpu;
    let loaded = Inpainter::load(safetensors_vb(&out.join(CHECKPOINT_FILE), &dev).unwrap(), &cfg.model).unwrap();
    let best = Inpainter::load(tensors_vb(report.best_weights.clone(), &dev), &cfg.model).unwrap();
    let val = StructureBatches::new(&world, Split::ValUnseen, cfg.data.clone(), 0).unwrap();
    let x = val.batch(0, &cfg.model, &dev).unwrap().input;
    assert_eq!(flat(&loaded.forward(&x).unwrap().logits), flat(&best.forward(&x).unwrap().logits));
}

#[test]
fn toy_room_type_training_lowers_the_loss() {
    let world = world();
    let cfg = RoomTrainConfig::tiny(40, 5);
    let report = train_room_type(&world, &cfg, &provenance(), None, false).unwrap();
    let losses: Vec<f32> = report.steps.iter().map(|s| s.loss).collect();
    assert!(losses.len() >= 36, "most batches hold a labelled target: {}", losses.len());
    let head: f32 = losses[..8].iter().sum::<f32>() / 8.0;
    let tail: f32 = losses[losses.len() - 8..].iter().sum::<f32>() / 8.0;
    assert!(tail < 0.8 * head, "training loss {head} -> {tail}: {losses:?}");
    assert!(report.best_metrics["labelled"] > 0.0);
}

#[test]
fn bad_configs_are_typed_errors() {
    let world = world();
    let zero_history = StructureDataConfig { history: 0, ..StructureDataConfig::default() };
    let err = StructureBatches::new(&world, Split::Train, zero_history, 0).unwrap_err();
    assert!(matches!(err, TrainError::Config(ref m) if m.contains("history")), "{err}");
    let zero_height = StructureDataConfig { height: 0, ..StructureDataConfig::default() };
    assert!(matches!(StructureBatches::new(&world, Split::Train, zero_height, 0), Err(TrainError::Config(_))));

    let mut cfg = InpaintTrainConfig::tiny(2, 0);
    cfg.model.height = 32;
    let err = train_inpaint(&world, &cfg, &provenance(), None, false).unwrap_err();
    assert!(matches!(err, TrainError::Config(ref m) if m.contains("height")), "{err}");
    let mut cfg = InpaintTrainConfig::tiny(2, 0);
    cfg.model.classes = 6;
    assert!(matches!(train_inpaint(&world, &cfg, &provenance(), None, false), Err(TrainError::Config(_))));
    let mut cfg = InpaintTrainConfig::tiny(2, 0);
    cfg.model.height = 18;
    cfg.data.height = 18;
    let err = train_inpaint(&world, &cfg, &provenance(), None, false).unwrap_err();
    assert!(matches!(err, TrainError::Imagine(_)), "an unhalvable height is the model's config error: {err}");
    let mut cfg = RoomTrainConfig::tiny(2, 0);
    cfg.model.rooms = 3;
    assert!(matches!(train_room_type(&world, &cfg, &provenance(), None, false), Err(TrainError::Config(_))));
}

#[test]
fn waypoint_targets_peak_at_the_graph_neighbours_and_toy_training_lowers_the_loss() {
    let world = world();
    let batches = WaypointBatches::new(&world, Split::Train, WaypointDataConfig { height: 16, batch: 4 }, 2).unwrap();
    let s = batches.sample(3).unwrap();
    let graph = world.data().scan(&s.scan).unwrap().graph();
    let node = graph.index_of(&s.viewpoint).unwrap();
    assert_eq!(s.waypoints.len(), graph.neighbors(node).len());
    let rendered = world.data().panorama(&s.scan, &s.viewpoint, &PanoramaConfig { height: 16 }).unwrap();
    assert_eq!(s.rgbd.len(), 4 * 16 * 32);
    assert_eq!(s.rgbd[3 * 512 + 100], (rendered.depth[100] / 10.0).clamp(0.0, 1.0));
    // Each neighbour's cell (3° angle bins, 0.25 m distance bins from 0.25 m) holds the peak 10 of its blob.
    for &(heading, distance) in &s.waypoints {
        let a = ((heading.to_degrees() / 3.0).round() as usize) % 120;
        let d = ((distance / 0.25).round() as usize).saturating_sub(1).min(11);
        let near = (0..3)
            .flat_map(|da| (0..3).map(move |dd| (da, dd)))
            .map(|(da, dd)| s.target[((a + 119 + da) % 120) * 12 + (d + dd).saturating_sub(1).min(11)]);
        assert!(near.fold(0.0f32, f32::max) > 5.0, "neighbour at {heading:.2} rad, {distance:.2} m");
    }
    let a = batches.batch(0, &Device::Cpu).unwrap();
    assert_eq!(a.rgbd.dims(), &[4, 4, 16, 32]);
    assert_eq!(flat(&a.target), flat(&batches.batch(0, &Device::Cpu).unwrap().target));

    let cfg = WaypointTrainConfig::tiny(16, 3);
    let report = train_waypoint(&world, &cfg, &provenance(), None, false).unwrap();
    let losses: Vec<f32> = report.steps.iter().map(|s| s.loss).collect();
    let head: f32 = losses[..4].iter().sum::<f32>() / 4.0;
    let tail: f32 = losses[losses.len() - 4..].iter().sum::<f32>() / 4.0;
    assert!(tail < 0.8 * head, "training loss {head} -> {tail}: {losses:?}");
    let again = train_waypoint(&world, &cfg, &provenance(), None, false).unwrap();
    assert_eq!(losses, again.steps.iter().map(|s| s.loss).collect::<Vec<_>>());
    assert!(report.best_metrics["chamfer_m"].is_finite());
    let bad = WaypointTrainConfig { data: WaypointDataConfig { height: 32, batch: 4 }, ..cfg };
    assert!(matches!(train_waypoint(&world, &bad, &provenance(), None, false), Err(TrainError::Config(_))));
}

#[test]
fn spade_pairs_carry_the_history_colour_and_roll_together() {
    let world = world();
    let cfg = SpadeDataConfig { height: 32, ..SpadeDataConfig::default() };
    let batches = SpadeBatches::new(&world, Split::Train, cfg, 5).unwrap();
    let (mut diffs, mut unrelated) = (Vec::new(), Vec::new());
    for i in 0..4 {
        let pair = batches.pair(i, None).unwrap();
        let rendered = world.data().panorama(&pair.scan, &pair.viewpoint, &PanoramaConfig { height: 32 }).unwrap();
        assert_eq!(pair.target_rgb, rendered.rgb, "pair {i}: the target is the rendered panorama");
        assert_eq!(pair.structure.semantics, rendered.semantic);
        let guided: Vec<usize> = (0..pair.guide_valid.len()).filter(|&p| pair.guide_valid[p]).collect();
        assert!(!guided.is_empty() && guided.len() < pair.guide_valid.len(), "pair {i}: partial guidance");
        assert!(
            (0..pair.guide_valid.len()).all(|p| pair.guide_valid[p] || pair.guide_rgb[3 * p..3 * p + 3] == [0, 0, 0])
        );
        // Where history points land, their colour is mostly the target's (same surfaces seen again). Shading
        // depends on the viewing ray, so equal surfaces differ a little: compare against the same pixels of the
        // target turned half a revolution.
        let diff = |a: &[u8], b: &[u8]| (0..3).map(|c| (i32::from(a[c]) - i32::from(b[c])).abs()).sum::<i32>();
        for &p in &guided {
            let turned = (p / 64) * 64 + (p % 64 + 32) % 64;
            diffs.push(diff(&pair.guide_rgb[3 * p..], &rendered.rgb[3 * p..]));
            unrelated.push(diff(&pair.guide_rgb[3 * p..], &rendered.rgb[3 * turned..]));
        }
    }
    diffs.sort_unstable();
    unrelated.sort_unstable();
    let (same, other) = (diffs[diffs.len() / 2], unrelated[unrelated.len() / 2]);
    assert!(same < other && 2 * diffs[diffs.len() / 10] < unrelated[unrelated.len() / 10], "{same} vs {other}");

    // A frame splatted into its own pose keeps its colour exactly where it hit something.
    let icfg = ImaginationConfig {
        history: 1,
        panorama: PanoramaConfig { height: 32 },
        samples_per_epoch: 1,
        source: PathSource::R2r,
        max_neighbours: Some(1),
    };
    let sample = ImaginationSamples::new(world.data(), Split::Train, icfg, 1).unwrap().sample(0).unwrap();
    let current = &sample.history[0];
    let own = splat_history_rgb(&sample.history, current, 32).unwrap();
    let rgb = own.rgb().expect("an RGB channel");
    let hit: Vec<usize> =
        (0..own.valid().len()).filter(|&p| current.frame.semantic[p] != 0 && current.frame.depth[p] > 0.0).collect();
    assert!(hit.len() > 1000);
    assert!(hit.iter().all(|&p| own.valid()[p] && rgb[3 * p..3 * p + 3] == current.frame.rgb[3 * p..3 * p + 3]));

    // A rolled training pair is the plain pair rolled: guide, mask, structure and target by one shift.
    let plain = batches.pair(7, None).unwrap();
    let rolled = batches.pair(7, Some(42)).unwrap();
    let shift = (0..64).find(|&s| plain.structure.roll_columns(s) == rolled.structure).expect("a roll");
    let w = 64;
    for p in 0..plain.guide_valid.len() {
        let q = (p / w) * w + (p % w + shift) % w;
        assert_eq!(rolled.guide_valid[q], plain.guide_valid[p]);
        assert_eq!(rolled.target_rgb[3 * q..3 * q + 3], plain.target_rgb[3 * p..3 * p + 3]);
        assert_eq!(rolled.guide_rgb[3 * q..3 * q + 3], plain.guide_rgb[3 * p..3 * p + 3]);
    }

    let b = batches.batch(2, 42, &Device::Cpu).unwrap();
    assert_eq!(b.conditioning.structure.dims(), &[2, 43, 32, 64]);
    assert_eq!(b.conditioning.guide_rgb.dims(), &[2, 3, 32, 64]);
    assert_eq!(b.real_rgb.dims(), &[2, 3, 32, 64]);
    assert_eq!(flat(&b.real_rgb), flat(&batches.batch(2, 42, &Device::Cpu).unwrap().real_rgb), "seeded");
    let zero = SpadeDataConfig { batch: 0, ..SpadeDataConfig::default() };
    assert!(matches!(SpadeBatches::new(&world, Split::Train, zero, 0), Err(TrainError::Config(_))));
}

#[test]
fn toy_spade_training_lowers_the_l1_keeps_the_ema_and_writes_a_loadable_generator() {
    let world = world();
    let cfg = SpadeTrainConfig::tiny(24, 3);
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("spade");
    let report = train_spade(&world, &cfg, &provenance(), Some(&out), false).unwrap();
    assert_eq!(report.steps.len(), 24);
    let l1: Vec<f32> = report.steps.iter().map(|s| s.parts["l1"]).collect();
    let head: f32 = l1[..4].iter().sum::<f32>() / 4.0;
    let tail: f32 = l1[l1.len() - 4..].iter().sum::<f32>() / 4.0;
    assert!(tail < 0.8 * head, "generator L1 {head} -> {tail}: {l1:?}");
    assert!(report.steps.iter().all(|s| s.parts.contains_key("discriminator") && !s.parts.contains_key("perceptual")));
    let (v0, v1) = (report.validation[0].1, report.best.1);
    assert!(v1 < v0, "the EMA generator's validation L1 {v0} -> {v1}");
    assert!(report.best_metrics["psnr"] > 0.0 && report.best_metrics["baseline_psnr"] > 0.0);
    let again = train_spade(&world, &cfg, &provenance(), None, false).unwrap();
    assert_eq!(l1, again.steps.iter().map(|s| s.parts["l1"]).collect::<Vec<_>>(), "same seed, same losses");

    // The checkpoint is the EMA generator at the best step, loadable as a SpadeGenerator alone.
    let manifest = load_manifest(&out.join(MANIFEST_FILE)).unwrap();
    assert_eq!(manifest.model, "spade");
    let dev = Device::Cpu;
    let loaded = SpadeGenerator::load(safetensors_vb(&out.join(CHECKPOINT_FILE), &dev).unwrap(), &cfg.model).unwrap();
    let best = SpadeGenerator::load(tensors_vb(report.best_weights.clone(), &dev), &cfg.model).unwrap();
    let val = SpadeBatches::new(&world, Split::ValUnseen, cfg.data.clone(), 0).unwrap();
    let cond = val.batch(0, 42, &dev).unwrap().conditioning;
    assert_eq!(flat(&loaded.forward(&cond).unwrap()), flat(&best.forward(&cond).unwrap()));
    assert!(report.best_weights.keys().all(|k| !k.contains("scale")), "no discriminator key in the generator file");

    let mut bad = SpadeTrainConfig::tiny(2, 0);
    bad.discriminator.in_channels = 7;
    let err = train_spade(&world, &bad, &provenance(), None, false).unwrap_err();
    assert!(matches!(err, TrainError::Config(ref m) if m.contains("discriminator")), "{err}");
    let bad = SpadeTrainConfig { ema_decay: 1.0, ..SpadeTrainConfig::tiny(2, 0) };
    assert!(matches!(train_spade(&world, &bad, &provenance(), None, false), Err(TrainError::Config(_))));
}

#[test]
fn the_perceptual_term_reads_the_committed_view_encoder_and_vanishes_on_equal_images() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/weights/view-encoder");
    let enc = EncoderPerceptual::load(&dir).unwrap();
    let dev = Device::Cpu;
    let depth = candle_core::Tensor::full(0.3f32, (1, 1, 32, 64), &dev).unwrap();
    let bound = enc.with_depth(&depth);
    let rgb = candle_core::Tensor::rand(0f32, 1f32, (1, 3, 32, 64), &dev).unwrap();
    let feats = bound.features(&rgb).unwrap();
    let sizes: Vec<Vec<usize>> = feats.iter().map(|(_, f)| f.dims().to_vec()).collect();
    assert_eq!(sizes, vec![vec![1, 16, 16, 32], vec![1, 32, 8, 16], vec![1, 64, 4, 8], vec![1, 128, 2, 4]]);
    assert_eq!(feats.iter().map(|(w, _)| *w).collect::<Vec<_>>(), LAYER_WEIGHTS.to_vec());
    let w = GeneratorLossWeights::default();
    let none: Vec<Vec<candle_core::Tensor>> = vec![];
    let same = generator_loss(&rgb, &rgb, &none, &none, &w, Some(&bound)).unwrap();
    assert_eq!(same.perceptual.unwrap().to_scalar::<f32>().unwrap(), 0.0);
    let darker = (&rgb * 0.5).unwrap();
    let diff = generator_loss(&darker, &rgb, &none, &none, &w, Some(&bound)).unwrap();
    assert!(diff.perceptual.unwrap().to_scalar::<f32>().unwrap() > 0.0);

    // A directory without a view-encoder run, and a checkpoint whose convolution has the wrong shape.
    let empty = tempfile::tempdir().unwrap();
    assert!(EncoderPerceptual::load(empty.path()).is_err());
    let broken = tempfile::tempdir().unwrap();
    std::fs::copy(dir.join(MANIFEST_FILE), broken.path().join(MANIFEST_FILE)).unwrap();
    let mut tensors = candle_core::safetensors::load(dir.join(CHECKPOINT_FILE), &dev).unwrap();
    tensors.insert(
        "encoder.conv.1.weight".into(),
        candle_core::Tensor::zeros((32, 8, 3, 3), candle_core::DType::F32, &dev).unwrap(),
    );
    candle_core::safetensors::save(&tensors, broken.path().join(CHECKPOINT_FILE)).unwrap();
    let err = EncoderPerceptual::load(broken.path()).unwrap_err();
    assert!(err.to_string().contains("encoder.conv.1.weight"), "{err}");
}

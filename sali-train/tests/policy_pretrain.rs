//! Policy pre-training on the committed fixture world: DUET's batches (SAP target = the next annotated node,
//! MLM/MRC masking rules), a toy run whose every task's loss falls and that repeats by seed, the checkpoint and
//! manifest, and typed errors on bad input.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use sali_agent::TaskKind;
use sali_policy::pretrain::{GlocalTextPathCmtPreTraining, Task, TaskLabels};
use sali_policy::{FeatureFile, PolicyError, Weights};
use sali_train::{
    CHECKPOINT_FILE, LOG_FILE, MANIFEST_FILE, MlmVocab, PolicyData, PolicyDataConfig, PolicyPretrainConfig,
    PolicyPretrainInputs, Provenance, TrainError, load_manifest, pretrain_policy,
};

mod common;

use common::{C, D, vocab, vocab_len, world_dir, write_features};

struct Fixture {
    _dir: tempfile::TempDir,
    features: PathBuf,
}

fn fixture() -> Fixture {
    let dir = tempfile::tempdir().unwrap();
    let features = dir.path().join("features.safetensors");
    write_features(&features, D);
    Fixture { _dir: dir, features }
}

fn data(f: &Fixture, task: TaskKind, split: &str, seed: u64) -> PolicyData {
    let file = Arc::new(FeatureFile::open(&f.features).unwrap());
    PolicyData::open(&world_dir(), split, file, &vocab(), PolicyDataConfig::new(task, 4), seed).unwrap()
}

fn inputs(f: &Fixture) -> PolicyPretrainInputs {
    PolicyPretrainInputs { world: world_dir(), features: f.features.clone(), vocab: vocab(), init: None }
}

#[test]
fn sap_target_is_the_next_node_of_the_annotated_path() {
    let f = fixture();
    let data = data(&f, TaskKind::R2r, "train", 5);
    let (mut moves, mut stops) = (0, 0);
    for draw in 0..6 {
        let batch = data.batch(Task::Sap, draw).unwrap();
        let eps = data.draw_episodes(Task::Sap, draw);
        let TaskLabels::Sap { global_act_labels, local_act_labels } = &batch.labels else { panic!("SAP labels") };
        for (i, &e) in eps.iter().enumerate() {
            let path = &data.episodes()[e].path;
            let traj = &batch.traj_vpids[i];
            // The input is a prefix of the annotated path.
            assert_eq!(traj[..], path[..traj.len()], "sample {i}");
            let (g, l) = (global_act_labels[i], local_act_labels[i]);
            if traj.len() == path.len() {
                assert_eq!((g, l), (0, 0), "stop at the goal");
                stops += 1;
            } else {
                let next = &path[traj.len()];
                assert_eq!(batch.gmap_vpids[i][g as usize].as_deref(), Some(next.as_str()));
                assert!(!batch.gmap_visited_masks[i][g as usize], "the next node is unvisited");
                let cands = batch.traj_cand_vpids[i].last().unwrap();
                assert_eq!(&cands[(l - 1) as usize], next);
                moves += 1;
            }
            // Map layout: [None] + visited in path order + unvisited.
            assert_eq!(batch.gmap_vpids[i][0], None);
            for (t, vp) in traj.iter().enumerate() {
                assert_eq!(batch.gmap_vpids[i][1 + t].as_deref(), Some(vp.as_str()));
            }
        }
    }
    assert!(moves > 0 && stops > 0, "moves {moves}, stops {stops}");
    // Same seed, same batch; the model accepts it.
    let a = data.batch(Task::Sap, 2).unwrap();
    let b = data.batch(Task::Sap, 2).unwrap();
    assert_eq!(a.traj_vpids, b.traj_vpids);
    let cfg = PolicyPretrainConfig::tiny(TaskKind::R2r, D, C, vocab_len(), 1, 0);
    let w = Weights::random(0, 0.02, &candle_core::Device::Cpu);
    let model = GlocalTextPathCmtPreTraining::load(w.root(), &cfg.model, &[Task::Sap]).unwrap();
    assert!(model.forward(&a).unwrap().loss.to_scalar::<f32>().unwrap().is_finite());
}

/// REVERIE's SAP: stop exactly where the target object is visible, else move to an unvisited map node; OG's label
/// names the target among the current node's objects.
#[test]
fn reverie_sap_stops_where_the_object_is_visible() {
    let f = fixture();
    let data = data(&f, TaskKind::Reverie, "train", 7);
    let file = FeatureFile::open(&f.features).unwrap();
    let (mut stops, mut moves) = (0, 0);
    for draw in 0..6 {
        let batch = data.batch(Task::Sap, draw).unwrap();
        let TaskLabels::Sap { global_act_labels, local_act_labels } = &batch.labels else { panic!("SAP labels") };
        for (i, &e) in data.draw_episodes(Task::Sap, draw).iter().enumerate() {
            let ep = &data.episodes()[e];
            let here = batch.traj_vpids[i].last().unwrap();
            let visible = file.object_features(&ep.scan, here).unwrap().ids.contains(ep.obj_id.as_ref().unwrap());
            let (g, l) = (global_act_labels[i], local_act_labels[i]);
            assert_eq!((g, l) == (0, 0), visible, "{}: stop iff the object is visible from {here}", ep.instr_id);
            if visible {
                stops += 1;
            } else {
                assert!(g > 0 && !batch.gmap_visited_masks[i][g as usize]);
                assert!(l >= 1 && (l as usize) <= batch.traj_cand_vpids[i].last().unwrap().len());
                moves += 1;
            }
        }
        let og = data.batch(Task::Og, draw).unwrap();
        let TaskLabels::Og { obj_labels } = &og.labels else { panic!("OG labels") };
        for (i, &e) in data.draw_episodes(Task::Og, draw).iter().enumerate() {
            let ep = &data.episodes()[e];
            let ids = file.object_features(&ep.scan, og.traj_vpids[i].last().unwrap()).unwrap().ids;
            assert!(obj_labels[i] >= 0, "{}: the goal node sees the target", ep.instr_id);
            assert_eq!(Some(&ids[obj_labels[i] as usize]), ep.obj_id.as_ref());
        }
    }
    assert!(stops > 0 && moves > 0, "stops {stops}, moves {moves}");
}

#[test]
fn mlm_and_mrc_masks_follow_duet() {
    let f = fixture();
    let data = data(&f, TaskKind::Reverie, "train", 1);
    let mlm_vocab = MlmVocab::from_vocab_file(&vocab()).unwrap();
    let (mut chosen, mut tokens, mut masked_views, mut views) = (0usize, 0usize, 0usize, 0usize);
    for draw in 0..8 {
        let batch = data.batch(Task::Mlm, draw).unwrap();
        let TaskLabels::Mlm { txt_labels } = &batch.labels else { panic!() };
        let ids = batch.txt_ids.to_vec2::<i64>().unwrap();
        for (i, row) in txt_labels.iter().enumerate() {
            let n = batch.txt_lens[i];
            assert!(row[..n].iter().any(|&l| l != -1), "at least one masked token");
            assert!(row[n..].iter().all(|&l| l == -1));
            for j in 0..n {
                if row[j] != -1 {
                    chosen += 1;
                    let id = ids[i][j];
                    assert!(
                        id == i64::from(mlm_vocab.mask_id)
                            || id == row[j]
                            || (i64::from(mlm_vocab.random_range.0)..i64::from(mlm_vocab.random_range.1)).contains(&id)
                    );
                }
            }
            tokens += n;
        }
        let batch = data.batch(Task::Mrc, draw).unwrap();
        let TaskLabels::Mrc { vp_view_mrc_masks, vp_view_probs, .. } = &batch.labels else { panic!() };
        let probs = vp_view_probs.to_vec3::<f32>().unwrap();
        let fts = batch.traj_view_img_fts.to_vec3::<f32>().unwrap();
        let mut last = 0;
        for (i, masks) in vp_view_mrc_masks.iter().enumerate() {
            last += batch.traj_step_lens[i];
            let n = batch.traj_vp_view_lens[last - 1];
            assert!(masks[..n].iter().any(|&m| m));
            for j in 0..n {
                assert!((probs[i][j].iter().sum::<f32>() - 1.0).abs() < 1e-5, "target is a distribution");
                if masks[j] {
                    masked_views += 1;
                    assert!(fts[last - 1][j].iter().all(|&v| v == 0.0), "masked input is zeroed");
                }
            }
            views += n;
        }
        // REVERIE batches carry the objects.
        assert!(batch.traj_vp_obj_lens.as_ref().unwrap().iter().any(|&n| n > 0));
    }
    let (p_mlm, p_mrc) = (chosen as f64 / tokens as f64, masked_views as f64 / views as f64);
    assert!((0.08..0.3).contains(&p_mlm), "MLM chose {p_mlm:.3} of the tokens");
    assert!((0.08..0.3).contains(&p_mrc), "MRC masked {p_mrc:.3} of the views");
}

fn run(f: &Fixture, task: TaskKind, steps: usize, seed: u64, out: Option<&Path>) -> sali_train::PolicyPretrainReport {
    let cfg = PolicyPretrainConfig::tiny(task, D, C, vocab_len(), steps, seed);
    let provenance = Provenance { command: "test".into(), commit: "none".into(), world: world_dir() };
    pretrain_policy(&inputs(f), &cfg, &provenance, out, false).unwrap()
}

#[test]
fn toy_r2r_pretraining_lowers_every_task_loss_and_repeats_by_seed() {
    let f = fixture();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("weights");
    let report = run(&f, TaskKind::R2r, 60, 3, Some(&out));
    for (task, (before, after)) in &report.probe_losses {
        assert!(after < before, "{task}: probe loss {before} -> {after}");
    }
    let tasks: std::collections::BTreeSet<&str> = report.steps.iter().map(|s| s.task.as_str()).collect();
    assert_eq!(tasks.into_iter().collect::<Vec<_>>(), ["mlm", "mrc", "sap"]);
    assert!(report.steps.iter().all(|s| s.loss.is_finite() && s.grad_norm.is_finite()));
    // Outputs: checkpoint under DUET's pre-training keys, manifest, log.
    let manifest = load_manifest(&out.join(MANIFEST_FILE)).unwrap();
    assert_eq!(manifest.model, "policy-pretrain-r2r");
    assert_eq!(manifest.metrics["best_step"], report.best.step as f64);
    let saved = candle_core::safetensors::load(out.join(CHECKPOINT_FILE), &candle_core::Device::Cpu).unwrap();
    assert!(saved.keys().any(|k| k.starts_with("bert.lang_encoder.")));
    assert!(saved.keys().any(|k| k.starts_with("global_sap_head.")));
    let log = std::fs::read_to_string(out.join(LOG_FILE)).unwrap();
    assert_eq!(log.lines().filter(|l| l.contains("\"train\"")).count(), 60);

    let losses = |r: &sali_train::PolicyPretrainReport| -> Vec<(String, f32)> {
        r.steps.iter().map(|s| (s.task.clone(), s.loss)).collect()
    };
    let (a, b) = (run(&f, TaskKind::R2r, 8, 3, None), run(&f, TaskKind::R2r, 8, 3, None));
    assert_eq!(losses(&a), losses(&b), "same seed, same tasks and losses bit for bit");
    assert_eq!(a.validation, b.validation);
    let other = run(&f, TaskKind::R2r, 8, 4, None);
    assert_ne!(losses(&a), losses(&other), "another seed, another run");
}

/// Each task trained alone lowers its loss on fixed probe batches of the training split.
#[test]
fn each_task_alone_lowers_its_loss() {
    let f = fixture();
    let provenance = Provenance::default();
    let mut failures = vec![];
    // The factor each probe loss must fall below (REVERIE's SAP, towards any node that sees the object on maps of
    // ~20 nodes, moves slowest in 40 steps: 6.23 -> 6.14 at this seed).
    for (kind, task, factor) in [
        (TaskKind::R2r, "mlm", 0.9),
        (TaskKind::R2r, "mrc", 0.95),
        (TaskKind::R2r, "sap", 0.9),
        (TaskKind::Reverie, "mrc", 0.97),
        (TaskKind::Reverie, "sap", 0.995),
        (TaskKind::Reverie, "og", 0.9),
    ] {
        // MRC's probe (a KL to view histograms, already low at the init) needs more steps than 40 to fall reliably
        // now that every projection trains (it rose 0.875 -> 0.916 in 40 at lr 5e-3).
        let steps = if task == "mrc" { 160 } else { 40 };
        let mut cfg = PolicyPretrainConfig::tiny(kind, D, C, vocab_len(), steps, 1);
        cfg.tasks = vec![(task.to_owned(), 1.0)];
        let report = pretrain_policy(&inputs(&f), &cfg, &provenance, None, false).unwrap();
        let (before, after) = report.probe_losses[task];
        println!("{} {task}: {before:.4} -> {after:.4}", kind.name());
        if after >= factor * before {
            failures.push(format!("{} {task}: probe loss {before} -> {after}", kind.name()));
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}

#[test]
fn bad_inputs_are_typed_errors() {
    let f = fixture();
    let provenance = Provenance::default();
    // A feature file of another width than the model's image_feat_size.
    let cfg = PolicyPretrainConfig::tiny(TaskKind::R2r, D + 8, C, vocab_len(), 1, 0);
    let err = pretrain_policy(&inputs(&f), &cfg, &provenance, None, false).unwrap_err();
    assert!(matches!(err, TrainError::Policy(PolicyError::FeatureSize { .. })), "{err}");
    // Another number of semantic classes than the MRC head's.
    let cfg = PolicyPretrainConfig::tiny(TaskKind::R2r, D, C + 1, vocab_len(), 1, 0);
    let err = pretrain_policy(&inputs(&f), &cfg, &provenance, None, false).unwrap_err();
    assert!(matches!(err, TrainError::Config(ref m) if m.contains("semantic classes")), "{err}");
    // A split the world has no episodes for.
    let cfg = PolicyPretrainConfig {
        val_split: "val_nowhere".into(),
        ..PolicyPretrainConfig::tiny(TaskKind::R2r, D, C, vocab_len(), 1, 0)
    };
    let err = pretrain_policy(&inputs(&f), &cfg, &provenance, None, false).unwrap_err();
    assert!(matches!(err, TrainError::Agent(sali_agent::AgentError::NoEpisodes { .. })), "{err}");
    // OG on R2R, and a vocabulary larger than the model's.
    let mut cfg = PolicyPretrainConfig::tiny(TaskKind::R2r, D, C, vocab_len(), 1, 0);
    cfg.tasks.push(("og".into(), 1.0));
    assert!(matches!(pretrain_policy(&inputs(&f), &cfg, &provenance, None, false), Err(TrainError::Config(_))));
    let mut cfg = PolicyPretrainConfig::tiny(TaskKind::R2r, D, C, vocab_len(), 1, 0);
    cfg.model.vocab_size = 100;
    assert!(matches!(pretrain_policy(&inputs(&f), &cfg, &provenance, None, false), Err(TrainError::Config(_))));
}

/// The checkpoint a run saves is the model it validated: reloaded (`init`), it scores the same SAP accuracy and
/// loss before any step. (A layer that copied its weights at load once broke this: training moved the variables
/// while the forward kept the copy.)
#[test]
fn a_saved_checkpoint_scores_what_it_scored_in_training() {
    let f = fixture();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("weights");
    let report = run(&f, TaskKind::R2r, 30, 3, Some(&out));
    let best = report.best;
    assert_eq!(best.step, 30, "the trained weights are the best ones at this seed (else the check is vacuous)");
    let cfg = PolicyPretrainConfig { lr: 1e-30, ..PolicyPretrainConfig::tiny(TaskKind::R2r, D, C, vocab_len(), 1, 3) };
    let again = PolicyPretrainInputs { init: Some(out.clone()), ..inputs(&f) };
    let reloaded = pretrain_policy(&again, &cfg, &Provenance::default(), None, false).unwrap();
    let v0 = reloaded.validation[0];
    assert_eq!(v0.accuracy, best.accuracy);
    assert!((v0.loss - best.loss).abs() < 1e-5, "SAP loss {} in training, {} reloaded", best.loss, v0.loss);
    // A run from the seeded init instead is another model.
    let fresh = pretrain_policy(&inputs(&f), &cfg, &Provenance::default(), None, false).unwrap();
    assert!((fresh.validation[0].loss - best.loss).abs() > 1e-3);
}

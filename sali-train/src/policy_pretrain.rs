//! DUET's policy pre-training loop (TRAINING_SPEC §1.3, §1.8, scaled down as §6 recommends): one task drawn per
//! step by the mix ratios, DUET's AdamW (β 0.9/0.98, ε 1e-6, decay after the step, no decay on biases and
//! `LayerNorm`s), global gradient clipping, linear warm-up then linear decay, and the best checkpoint by SAP
//! accuracy on a validation split.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use candle_core::{Device, Tensor, Var};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sali_agent::TaskKind;
use sali_policy::pretrain::{GlocalTextPathCmtPreTraining, IGNORE_INDEX, PretrainBatch, Task, TaskLabels};
use sali_policy::{Config, FeatureFile, Weights};
use serde::{Deserialize, Serialize};

use crate::checkpoint::{Manifest, Provenance, save_tensors};
use crate::error::{Result, TrainError};
use crate::optim::{AdamW, AdamWConfig, DecayOrder, duet_decays};
use crate::policy_data::{PolicyData, PolicyDataConfig};
use crate::view_data::mix;
use crate::view_training::{CHECKPOINT_FILE, Log, copy_vars, progress_bar};

/// Everything a policy pre-training run depends on (written into the manifest).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyPretrainConfig {
    /// Model sizes (`image_feat_size` = the feature file's `D`, `image_prob_size` = its semantic classes).
    pub model: Config,
    /// Sampling and masking.
    pub data: PolicyDataConfig,
    /// Tasks by DUET's names, with their mix ratios (DUET: all 1, i.e. uniform).
    pub tasks: Vec<(String, f64)>,
    /// Optimiser steps.
    pub steps: usize,
    /// Peak learning rate.
    pub lr: f64,
    /// Linear warm-up steps (DUET: `lr · s / warmup`), then linear decay to 0 at `steps`.
    pub warmup_steps: usize,
    /// Learning-rate floor (DUET: 1e-8).
    pub min_lr: f64,
    /// AdamW betas (DUET: 0.9, 0.98).
    pub betas: (f64, f64),
    /// AdamW epsilon (DUET: 1e-6).
    pub eps: f64,
    /// Weight decay, applied after the Adam step, not on biases and `LayerNorm`s (DUET: 0.01).
    pub weight_decay: f64,
    /// Global gradient-norm clip (DUET: 5).
    pub grad_clip: f64,
    /// Std of the normal init of matrices and embeddings (HF BERT: 0.02).
    pub init_std: f64,
    /// Validate every this many steps, and at the last.
    pub eval_every: usize,
    /// The validation split (its SAP accuracy picks the best checkpoint).
    pub val_split: String,
    /// Validation episodes, spread evenly over the split (as fine-tuning's).
    pub val_episodes: usize,
    /// Training episodes of the fixed probe batches each task's loss is measured on before and after training.
    pub probe_episodes: usize,
    /// Seed of initial weights, task draws and batches.
    pub seed: u64,
}

impl PolicyPretrainConfig {
    /// The scaled-down recipe (TRAINING_SPEC §6) for features of width `feature_size` with `semantic_classes`
    /// histogram classes and a vocabulary of `vocab_size` ids: `duet-small`'s sizes (hidden 64, 4 heads, FFN 256,
    /// L/P/X = 2/1/2), batch 16, 10 % warm-up, lr 3e-4.
    pub fn small(task: TaskKind, feature_size: usize, semantic_classes: usize, vocab_size: usize) -> Self {
        let model = Config {
            hidden_size: 64,
            num_attention_heads: 4,
            intermediate_size: 256,
            vocab_size,
            max_position_embeddings: 256,
            num_l_layers: 2,
            num_pano_layers: 1,
            num_x_layers: 2,
            image_feat_size: feature_size,
            obj_feat_size: if task == TaskKind::Reverie { feature_size } else { 0 },
            use_lang2visn_attn: true,
            image_prob_size: semantic_classes,
            ..Config::default()
        };
        let data = PolicyDataConfig::new(task, 16);
        let tasks = data.tasks().into_iter().map(|t| (t.name().to_owned(), 1.0)).collect();
        Self {
            model,
            data,
            tasks,
            steps: 3000,
            lr: 3e-4,
            warmup_steps: 300,
            min_lr: 1e-8,
            betas: (0.9, 0.98),
            eps: 1e-6,
            weight_decay: 0.01,
            grad_clip: 5.0,
            init_std: 0.02,
            eval_every: 250,
            val_split: "val_unseen".into(),
            val_episodes: 200,
            probe_episodes: 64,
            seed: 0,
        }
    }

    /// [`Self::small`] sized to `inputs`: `D` and the semantic classes of the feature file, the vocabulary's length.
    pub fn for_inputs(task: TaskKind, inputs: &PolicyPretrainInputs) -> Result<Self> {
        let features = FeatureFile::open(&inputs.features)?;
        let (scan, vp) = features
            .viewpoints()
            .first()
            .cloned()
            .ok_or_else(|| TrainError::Config(format!("{}: no viewpoints", inputs.features.display())))?;
        let classes = features.view_semantics(&scan, &vp)?.map(|t| t.dim(1)).transpose()?.ok_or_else(|| {
            TrainError::Config(format!("{}: no view semantics (the MRC target)", inputs.features.display()))
        })?;
        let vocab = crate::policy_data::MlmVocab::from_vocab_file(&inputs.vocab)?.random_range.1 as usize;
        Ok(Self::small(task, features.feature_size(), classes, vocab))
    }

    /// A tiny run for tests: hidden 32, one layer everywhere, batch 4, no warm-up.
    pub fn tiny(
        task: TaskKind,
        feature_size: usize,
        semantic_classes: usize,
        vocab_size: usize,
        steps: usize,
        seed: u64,
    ) -> Self {
        let base = Self::small(task, feature_size, semantic_classes, vocab_size);
        let model = Config {
            hidden_size: 32,
            num_attention_heads: 2,
            intermediate_size: 64,
            num_l_layers: 1,
            num_x_layers: 1,
            ..base.model.clone()
        };
        Self {
            model,
            data: PolicyDataConfig { batch_size: 4, ..base.data.clone() },
            steps,
            lr: 5e-3,
            warmup_steps: 0,
            eval_every: steps.max(1),
            val_episodes: 8,
            probe_episodes: 16,
            seed,
            ..base
        }
    }

    /// Learning rate at step `s` (1-based, as DUET's `get_lr_sched`).
    pub fn lr_at(&self, s: usize) -> f64 {
        let lr = if s < self.warmup_steps {
            self.lr * s as f64 / self.warmup_steps as f64
        } else {
            let span = self.steps.saturating_sub(self.warmup_steps).max(1) as f64;
            self.lr * ((self.steps as f64 - s as f64) / span).max(0.0)
        };
        lr.max(self.min_lr)
    }

    fn parsed_tasks(&self) -> Result<Vec<(Task, f64)>> {
        let tasks = self.tasks.iter().map(|(name, w)| Ok((Task::from_name(name)?, *w))).collect::<Result<Vec<_>>>()?;
        if tasks.is_empty()
            || tasks.iter().any(|(_, w)| !(w.is_finite() && *w >= 0.0))
            || tasks.iter().all(|t| t.1 == 0.0)
        {
            return Err(TrainError::Config("tasks need finite, non-negative mix ratios, one positive".into()));
        }
        if self.data.task == TaskKind::R2r && tasks.iter().any(|(t, _)| *t == Task::Og) {
            return Err(TrainError::Config("OG is a REVERIE task".into()));
        }
        Ok(tasks)
    }

    fn validate(&self) -> Result<()> {
        if self.steps == 0 || self.eval_every == 0 || self.val_episodes == 0 || self.probe_episodes == 0 {
            return Err(TrainError::Config(
                "steps, eval_every, val_episodes and probe_episodes must be positive".into(),
            ));
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return Err(TrainError::Config(format!("learning rate {} is not positive", self.lr)));
        }
        if !self.model.use_lang2visn_attn {
            return Err(TrainError::Config("pre-training needs model.use_lang2visn_attn = true (MLM)".into()));
        }
        self.model.validate()?;
        Ok(())
    }
}

/// One logged step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyStepRecord {
    /// Step (1-based).
    pub step: usize,
    /// The task drawn.
    pub task: String,
    /// Learning rate used.
    pub lr: f64,
    /// The task's loss (DUET's mean over units).
    pub loss: f32,
    /// Global gradient norm before clipping.
    pub grad_norm: f32,
}

/// One validation on the validation split's fixed SAP batches.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SapValidation {
    /// Step (0 = the initial weights).
    pub step: usize,
    /// Accuracy of the fused logits against the global label.
    pub accuracy: f32,
    /// Mean SAP loss.
    pub loss: f32,
    /// Accuracy when every sample reads another sample's instruction (texts rotated by one within each batch):
    /// `accuracy` minus this is what the model takes from the language.
    pub accuracy_other_text: f32,
}

/// What a run produced.
#[derive(Debug, Clone)]
pub struct PolicyPretrainReport {
    /// Every training step.
    pub steps: Vec<PolicyStepRecord>,
    /// Every validation.
    pub validation: Vec<SapValidation>,
    /// The best validation (highest accuracy, earliest on ties).
    pub best: SapValidation,
    /// Mean loss per task on fixed probe batches of the training split, before and after training.
    pub probe_losses: BTreeMap<String, (f32, f32)>,
    /// Trainable parameters.
    pub parameters: usize,
    /// The weights at the best step, under DUET's pre-training key names.
    pub best_weights: HashMap<String, Tensor>,
}

/// SAP accuracy (fused logits vs the global label), the same with other samples' instructions, and mean loss over
/// fixed batches, as validation `step`.
fn validate_sap(model: &GlocalTextPathCmtPreTraining, batches: &[PretrainBatch], step: usize) -> Result<SapValidation> {
    let (mut correct, mut correct_other, mut labelled, mut loss, mut n) = (0usize, 0usize, 0usize, 0f64, 0usize);
    for b in batches {
        let TaskLabels::Sap { global_act_labels, .. } = &b.labels else {
            return Err(TrainError::Config("validation batches must be SAP batches".into()));
        };
        let out = model.forward(b)?;
        let hits = |logits: Option<&Tensor>| -> Result<usize> {
            let fused = logits.ok_or_else(|| TrainError::Config("no SAP logits".into()))?;
            let argmax: Vec<u32> = fused.argmax(1)?.to_vec1()?;
            Ok(argmax.iter().zip(global_act_labels).filter(|&(&a, &l)| l != IGNORE_INDEX && i64::from(a) == l).count())
        };
        correct += hits(out.tensors.get("sap_fused_logits"))?;
        let other = model.forward(&with_other_texts(b)?)?;
        correct_other += hits(other.tensors.get("sap_fused_logits"))?;
        labelled += global_act_labels.iter().filter(|&&l| l != IGNORE_INDEX).count();
        loss += f64::from(out.loss.to_scalar::<f32>()?) * b.batch() as f64;
        n += b.batch();
    }
    let frac = |c: usize| c as f32 / labelled.max(1) as f32;
    Ok(SapValidation {
        step,
        accuracy: frac(correct),
        loss: (loss / n.max(1) as f64) as f32,
        accuracy_other_text: frac(correct_other),
    })
}

/// `b` with each sample's instruction replaced by the next sample's (the last reads the first's); a batch of one
/// keeps its own (nothing to swap with).
fn with_other_texts(b: &PretrainBatch) -> Result<PretrainBatch> {
    let n = b.batch();
    if n < 2 {
        return Ok(b.clone());
    }
    let rotated = Tensor::cat(&[b.txt_ids.narrow(0, 1, n - 1)?, b.txt_ids.narrow(0, 0, 1)?], 0)?;
    let mut lens = b.txt_lens.clone();
    lens.rotate_left(1);
    Ok(PretrainBatch { txt_ids: rotated, txt_lens: lens, ..b.clone() })
}

/// Mean of the batches' losses (each DUET's mean over its units).
fn mean_loss(model: &GlocalTextPathCmtPreTraining, batches: &[PretrainBatch]) -> Result<f32> {
    let mut total = 0f64;
    for b in batches {
        total += f64::from(model.forward(b)?.loss.to_scalar::<f32>()?);
    }
    Ok((total / batches.len().max(1) as f64) as f32)
}

/// What [`pretrain_policy`] reads: the world, its feature file and the vocabulary.
#[derive(Debug, Clone)]
pub struct PolicyPretrainInputs {
    /// World directory (`connectivity/`, `r2r/`, `reverie/`).
    pub world: PathBuf,
    /// The world's feature file (`cargo xtask features`), with view semantics.
    pub features: PathBuf,
    /// The tokenizer's `vocab.txt`.
    pub vocab: PathBuf,
    /// A pre-training run folder whose checkpoint starts this run (continued pre-training); `None`: the seeded init.
    pub init: Option<PathBuf>,
}

/// Pre-train DUET's policy on the world's train split with MLM, MRC, SAP (and OG for REVERIE), keeping the
/// checkpoint with the best SAP accuracy on `cfg.val_split`.
///
/// With `out`, writes there (each atomically): [`CHECKPOINT_FILE`] (DUET's pre-training keys: `bert.*` and the
/// heads), [`MANIFEST_FILE`](crate::MANIFEST_FILE) and [`LOG_FILE`](crate::LOG_FILE). Same seed and thread count ⇒ same losses and bytes. Typed errors:
/// a feature file whose `D` or class count disagrees with `cfg.model`, a vocabulary larger than
/// `cfg.model.vocab_size`, a split without episodes.
pub fn pretrain_policy(
    inputs: &PolicyPretrainInputs,
    cfg: &PolicyPretrainConfig,
    provenance: &Provenance,
    out: Option<&Path>,
    progress: bool,
) -> Result<PolicyPretrainReport> {
    cfg.validate()?;
    let tasks = cfg.parsed_tasks()?;
    let device = Device::Cpu;
    let features = Arc::new(FeatureFile::open(&inputs.features)?);
    features.ensure_feature_size(cfg.model.image_feat_size)?;
    let train = PolicyData::open(&inputs.world, "train", features.clone(), &inputs.vocab, cfg.data.clone(), cfg.seed)?;
    let val = PolicyData::open(&inputs.world, &cfg.val_split, features, &inputs.vocab, cfg.data.clone(), cfg.seed)?;
    if train.semantic_classes() != cfg.model.image_prob_size {
        return Err(TrainError::Config(format!(
            "feature file has {} semantic classes, model.image_prob_size is {}",
            train.semantic_classes(),
            cfg.model.image_prob_size
        )));
    }
    let vocab_len = crate::policy_data::MlmVocab::from_vocab_file(&inputs.vocab)?.random_range.1 as usize;
    if vocab_len > cfg.model.vocab_size {
        return Err(TrainError::Config(format!(
            "vocabulary has {vocab_len} tokens, model.vocab_size is {}",
            cfg.model.vocab_size
        )));
    }
    let task_list: Vec<Task> = tasks.iter().map(|t| t.0).collect();
    // The SAP heads are always built: validation (and fine-tuning, which keeps them) needs them.
    let mut head_tasks = task_list.clone();
    if !head_tasks.contains(&Task::Sap) {
        head_tasks.push(Task::Sap);
    }

    // HF BERT init (normal(std), LayerNorm 1, biases 0), seeded; LXMERT weights are not available offline.
    let init = match &inputs.init {
        Some(dir) => {
            let (manifest, model) = crate::policy_finetune::pretraining_run(dir)?;
            if model != cfg.model {
                return Err(TrainError::Config(format!(
                    "{}: the run's model config differs from this run's",
                    dir.display()
                )));
            }
            Weights::from_safetensors(&dir.join(&manifest.weights), &device)?
        }
        None => Weights::random(cfg.seed, cfg.init_std as f32, &device),
    };
    GlocalTextPathCmtPreTraining::load(init.root(), &cfg.model, &head_tasks)?;
    if inputs.init.is_some() {
        // Shapes were checked by `load`; a head this run does not train would be silently dropped.
        init.ensure_all_used()?;
    }
    let vars: HashMap<String, Var> =
        init.loaded_tensors().into_iter().map(|(k, t)| Ok((k, Var::from_tensor(&t)?))).collect::<Result<_>>()?;
    let sorted: BTreeMap<String, Var> = vars.clone().into_iter().collect();
    let parameters = sorted.values().map(|v| v.as_tensor().elem_count()).sum();
    let weights = Weights::from_vars(vars, &device);
    let model = GlocalTextPathCmtPreTraining::load(weights.root(), &cfg.model, &head_tasks)?;
    weights.ensure_all_used()?;
    let adamw =
        AdamWConfig { betas: cfg.betas, eps: cfg.eps, weight_decay: cfg.weight_decay, order: DecayOrder::AfterStep };
    let mut opt = AdamW::new(&sorted, adamw, duet_decays)?;
    let snapshot = || copy_vars(&sorted);

    let val_set = val.fixed_batches(Task::Sap, cfg.val_episodes)?;
    let probes: Vec<(Task, Vec<PretrainBatch>)> =
        task_list.iter().map(|&t| Ok((t, train.fixed_batches(t, cfg.probe_episodes)?))).collect::<Result<_>>()?;
    let mut probe_losses = BTreeMap::new();
    for (t, b) in &probes {
        probe_losses.insert(t.name().to_owned(), (mean_loss(&model, b)?, f32::NAN));
    }

    let mut log = Log::in_dir(out)?;
    let bar = progress_bar(cfg.steps, progress);
    let validation_record = |step: usize, log: &mut Option<Log>| -> Result<SapValidation> {
        let v = validate_sap(&model, &val_set, step)?;
        if let Some(log) = log {
            log.line(&serde_json::json!({"kind": "val", "step": step, "sap_accuracy": v.accuracy, "sap_loss": v.loss,
                "sap_accuracy_other_text": v.accuracy_other_text}))?;
        }
        Ok(v)
    };
    let mut validation = vec![validation_record(0, &mut log)?];
    let mut best = (validation[0], snapshot()?);
    let total: f64 = tasks.iter().map(|t| t.1).sum();
    let mut task_rng = ChaCha8Rng::seed_from_u64(mix(cfg.seed, 0x7a5c));
    let mut draws: HashMap<Task, u64> = HashMap::new();
    let mut steps = Vec::with_capacity(cfg.steps);
    for s in 1..=cfg.steps {
        // `MetaLoader`: one task per step, drawn by the mix ratios.
        let mut u: f64 = task_rng.random::<f64>() * total;
        let mut task = tasks[tasks.len() - 1].0;
        for (t, w) in &tasks {
            if u < *w {
                task = *t;
                break;
            }
            u -= w;
        }
        let draw = draws.entry(task).or_insert(0);
        let batch = train.batch(task, *draw)?;
        *draw += 1;
        let lr = cfg.lr_at(s);
        let output = model.forward(&batch)?;
        let loss = output.loss.to_scalar::<f32>()?;
        if !loss.is_finite() {
            return Err(TrainError::NonFinite { step: s, value: loss });
        }
        let grads = output.loss.backward()?;
        let grad_norm = opt.step(&grads, lr, cfg.grad_clip)?;
        let rec = PolicyStepRecord { step: s, task: task.name().to_owned(), lr, loss, grad_norm };
        if let Some(log) = &mut log {
            log.line(&serde_json::json!({"kind": "train", "step": s, "task": rec.task, "lr": lr, "loss": loss,
                "grad_norm": grad_norm}))?;
        }
        steps.push(rec);
        bar.set_message(format!("{} {loss:.4}", task.name()));
        bar.inc(1);
        if s % cfg.eval_every == 0 || s == cfg.steps {
            let v = validation_record(s, &mut log)?;
            validation.push(v);
            if v.accuracy > best.0.accuracy {
                best = (v, snapshot()?);
            }
        }
    }
    bar.finish_and_clear();
    for (t, b) in &probes {
        let after = mean_loss(&model, b)?;
        if let Some(entry) = probe_losses.get_mut(t.name()) {
            entry.1 = after;
        }
    }
    let report =
        PolicyPretrainReport { steps, validation, best: best.0, probe_losses, parameters, best_weights: best.1 };
    if let Some(dir) = out {
        save_tensors(&report.best_weights, &dir.join(CHECKPOINT_FILE))?;
        let mut metrics = BTreeMap::from([
            ("best_step".to_owned(), report.best.step as f64),
            ("best_val_sap_accuracy".to_owned(), f64::from(report.best.accuracy)),
            ("best_val_sap_loss".to_owned(), f64::from(report.best.loss)),
            ("best_val_sap_accuracy_other_text".to_owned(), f64::from(report.best.accuracy_other_text)),
            ("initial_val_sap_accuracy".to_owned(), f64::from(report.validation[0].accuracy)),
            ("parameters".to_owned(), parameters as f64),
            ("train_episodes".to_owned(), train.episodes().len() as f64),
            ("val_episodes".to_owned(), val.episodes().len().min(cfg.val_episodes) as f64),
        ]);
        for (t, (before, after)) in &report.probe_losses {
            metrics.insert(format!("probe_{t}_loss_before"), f64::from(*before));
            metrics.insert(format!("probe_{t}_loss_after"), f64::from(*after));
        }
        let model = format!("policy-pretrain-{}", cfg.data.task.name());
        Manifest::write_run(dir, model, cfg.seed, cfg, provenance, metrics, CHECKPOINT_FILE)?;
        if let Some(log) = log {
            log.finish()?;
        }
    }
    Ok(report)
}

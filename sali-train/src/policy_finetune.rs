//! DUET's fine-tuning (TRAINING_SPEC §2, scaled down as §6 recommends): per iteration a teacher rollout
//! (weight 0.2) and a sampled rollout (weight 1) on two different minibatches, both with DUET's SPL expert as
//! target and the forced stop at the goal; CE-sum/B on the fused logits (+ OG for REVERIE); feature dropout;
//! `torch.optim.AdamW` with no schedule and clip 40; validation by the agent itself (argmax) on a validation
//! split, the best checkpoint by SR + SPL.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor, Var};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use sali_agent::{
    Agent, AgentConfig, EndRule, Episode, Feedback, FeedbackRule, FileFeatures, Goal, HistogramConfig, Imagination,
    Policy, RealityOnly, RolloutConfig, SimWorld, TaskKind, load_episodes, run_rollout,
};
use sali_eval::{Annotations, Connectivity, EvalConfig, Evaluator, ObjectVisibility, Protocol, Submission};
use sali_policy::{BertTokenizer, Config, FeatureFile, GlocalTextPathNavCMT, Weights};
use serde::{Deserialize, Serialize};

use crate::checkpoint::{Manifest, Provenance, load_manifest, save_tensors};
use crate::error::{Result, TrainError, io_err};
use crate::optim::{AdamW, AdamWConfig, DecayOrder};
use crate::policy_rollout::{GradNavigator, RolloutLoss};
use crate::view_data::mix;
use crate::view_training::{Log, MANIFEST_FILE, copy_vars, progress_bar};

/// The navigation weights file of a fine-tuned policy (what `cargo xtask eval --weights DIR` reads).
pub const POLICY_WEIGHTS_FILE: &str = "weights.safetensors";
/// Its model config (DUET's `config.json` fields).
pub const POLICY_CONFIG_FILE: &str = "config.json";

/// Everything a fine-tuning run depends on (written into the manifest).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyFinetuneConfig {
    /// R2R or REVERIE.
    pub task: TaskKind,
    /// Model sizes (from the pre-training run when it initialises the weights).
    pub model: Config,
    /// Episodes per rollout (DUET: 8); an iteration runs two rollouts on different minibatches.
    pub batch_size: usize,
    /// Iterations (optimiser steps).
    pub iterations: usize,
    /// Constant learning rate (DUET: 1e-5 for BERT-sized models; §6 allows more for tiny ones).
    pub lr: f64,
    /// Weight of the teacher rollout's loss (DUET's `ml_weight`, 0.2); the sampled rollout's is 1.
    pub teacher_weight: f64,
    /// Dropout on view and object features (DUET: 0.4).
    pub feat_dropout: f64,
    /// DUET's `max_action_len` (15).
    pub max_action_len: usize,
    /// Global gradient-norm clip (DUET: 40).
    pub grad_clip: f64,
    /// AdamW betas (torch: 0.9, 0.999).
    pub betas: (f64, f64),
    /// AdamW epsilon (torch: 1e-8).
    pub eps: f64,
    /// Weight decay on every parameter, before the step (torch's AdamW default 0.01).
    pub weight_decay: f64,
    /// Validate every this many iterations, and at the last.
    pub eval_every: usize,
    /// Stop after the first iteration that ends past this many seconds of training (validation included), with
    /// a last validation there; the manifest records the iterations run (rerun with `iterations` = that count to
    /// reproduce it without a clock). `None`: run every iteration.
    pub max_seconds: Option<f64>,
    /// The validation split (its SR + SPL picks the best checkpoint).
    pub val_split: String,
    /// Validation episodes, spread evenly over the split so every house counts ([`spread_episodes`]; 0 = all).
    pub val_episodes: usize,
    /// Splits the best checkpoint is scored on at the end, in full (written into the manifest as `<split>_sr`, …).
    pub report_splits: Vec<String>,
    /// Std of the normal init when no pre-trained weights are given.
    pub init_std: f64,
    /// Seed of minibatch order, sampling, dropout (and of the init without pre-training).
    pub seed: u64,
}

impl PolicyFinetuneConfig {
    /// The scaled-down recipe for `model`: batch 8, lr 1e-4 (a 64-wide model learns too slowly at DUET's 1e-5),
    /// DUET's weights, dropout, action length, clip and optimiser otherwise.
    pub fn small(task: TaskKind, model: Config) -> Self {
        Self {
            task,
            model,
            batch_size: 8,
            iterations: 1000,
            lr: 1e-4,
            teacher_weight: 0.2,
            feat_dropout: 0.4,
            max_action_len: 15,
            grad_clip: 40.0,
            betas: (0.9, 0.999),
            eps: 1e-8,
            weight_decay: 0.01,
            eval_every: 100,
            max_seconds: None,
            val_split: "val_unseen".into(),
            val_episodes: 200,
            report_splits: vec!["test".into()],
            init_std: 0.02,
            seed: 0,
        }
    }

    fn validate(&self) -> Result<()> {
        if self.batch_size == 0 || self.iterations == 0 || self.eval_every == 0 || self.max_action_len == 0 {
            return Err(TrainError::Config(
                "batch_size, iterations, eval_every and max_action_len must be positive".into(),
            ));
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return Err(TrainError::Config(format!("learning rate {} is not positive", self.lr)));
        }
        if !(0.0..1.0).contains(&self.feat_dropout) {
            return Err(TrainError::Config(format!("feat_dropout {} is not in [0, 1)", self.feat_dropout)));
        }
        if (self.task == TaskKind::Reverie) != self.model.has_objects() {
            return Err(TrainError::Config(format!(
                "task {} with a model of obj_feat_size {}",
                self.task.name(),
                self.model.obj_feat_size
            )));
        }
        self.model.validate()?;
        Ok(())
    }
}

/// What [`finetune_policy`] reads.
#[derive(Debug, Clone)]
pub struct PolicyFinetuneInputs {
    /// World directory (`connectivity/`, `r2r/`, `reverie/`).
    pub world: PathBuf,
    /// The world's feature file (`cargo xtask features`).
    pub features: PathBuf,
    /// The tokenizer's `vocab.txt`.
    pub vocab: PathBuf,
    /// A pre-training run's directory (`cargo xtask train policy-pretrain`), converted to the navigation keys;
    /// `None` starts from a seeded random init.
    pub init: Option<PathBuf>,
}

/// The model config and weights of a pre-training run's directory, under the navigation model's keys.
pub fn load_pretrained(dir: &Path) -> Result<(Config, HashMap<String, Tensor>)> {
    let (manifest, model) = pretraining_run(dir)?;
    let path = dir.join(&manifest.weights);
    let tensors = candle_core::safetensors::load(&path, &Device::Cpu)
        .map_err(|e| TrainError::Config(format!("{}: {e}", path.display())))?;
    Ok((model.clone(), sali_policy::pretrain::navigation_weights(tensors, &model)?))
}

/// A pre-training run's manifest and the model config it records (an error for any other kind of run).
pub fn pretraining_run(dir: &Path) -> Result<(Manifest, Config)> {
    let manifest = load_manifest(&dir.join(MANIFEST_FILE))?;
    if !manifest.model.starts_with("policy-pretrain") {
        return Err(TrainError::Config(format!(
            "{}: model {:?}, expected a policy pre-training run",
            dir.display(),
            manifest.model
        )));
    }
    let model: Config = serde_json::from_value(manifest.config.get("model").cloned().unwrap_or_default())
        .map_err(|e| TrainError::Json { path: dir.join(MANIFEST_FILE), message: format!("config.model: {e}") })?;
    Ok((manifest, model))
}

/// One logged iteration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FinetuneRecord {
    /// Iteration (1-based).
    pub iteration: usize,
    /// The teacher rollout's weighted loss.
    pub teacher_loss: f32,
    /// The sampled rollout's weighted loss.
    pub sample_loss: f32,
    /// REVERIE: the weighted OG loss of both rollouts.
    pub og_loss: f32,
    /// Global gradient norm before clipping.
    pub grad_norm: f32,
}

/// One validation by the agent (argmax) under DUET's metrics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AgentValidation {
    /// Iteration (0 = the initial weights).
    pub iteration: usize,
    /// Success rate.
    pub sr: f64,
    /// Success weighted by path length.
    pub spl: f64,
    /// Navigation error, metres.
    pub ne: f64,
    /// REVERIE: remote grounding success.
    pub rgs: Option<f64>,
}

impl AgentValidation {
    /// The selection score ("SALI": SR + SPL).
    pub fn score(&self) -> f64 {
        self.sr + self.spl
    }
}

/// What a run produced.
#[derive(Debug, Clone)]
pub struct PolicyFinetuneReport {
    /// Every iteration.
    pub iterations: Vec<FinetuneRecord>,
    /// Every validation.
    pub validation: Vec<AgentValidation>,
    /// The best validation (highest SR + SPL, a later tie wins as in DUET).
    pub best: AgentValidation,
    /// The best checkpoint on each of `cfg.report_splits`, all episodes, DUET's metrics.
    pub splits: BTreeMap<String, sali_eval::Summary>,
    /// Trainable parameters.
    pub parameters: usize,
    /// Seconds per iteration (both rollouts and the step; validations excluded).
    pub seconds_per_iteration: f64,
    /// The weights at the best iteration, under the navigation model's keys.
    pub best_weights: HashMap<String, Tensor>,
}

/// A world's episodes, graphs, features and annotations, opened once for training and validation.
pub struct PolicyWorld {
    /// The task.
    pub task: TaskKind,
    /// The world's graphs.
    pub connectivity: Connectivity,
    /// The feature file as the agent reads it.
    pub features: FileFeatures,
    /// The tokenizer.
    pub tokenizer: BertTokenizer,
    world: PathBuf,
    visibility: Option<ObjectVisibility>,
}

impl std::fmt::Debug for PolicyWorld {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PolicyWorld").field("world", &self.world).field("task", &self.task).finish_non_exhaustive()
    }
}

impl PolicyWorld {
    /// Open `world` for `task` with its feature file and vocabulary.
    pub fn open(world: &Path, features: &Path, vocab: &Path, task: TaskKind) -> Result<Self> {
        let file = FeatureFile::open(features)?;
        let connectivity = Connectivity::load_all(&world.join("connectivity"))?;
        let tokenizer = BertTokenizer::from_vocab_file(vocab, sali_policy::DUET_MAX_INSTR_LEN)?;
        let visibility = match task {
            TaskKind::R2r => None,
            TaskKind::Reverie => Some(ObjectVisibility::load(&world.join("reverie/BBoxes.json"))?),
        };
        Ok(Self {
            task,
            connectivity,
            features: FileFeatures::new(file, HistogramConfig::default().max_objects),
            tokenizer,
            world: world.to_path_buf(),
            visibility,
        })
    }

    /// REVERIE's object visibility (`None` for R2R).
    pub fn visibility(&self) -> Option<&ObjectVisibility> {
        self.visibility.as_ref()
    }

    /// The split's episodes (an error when the world has none).
    pub fn episodes(&self, split: &str) -> Result<Vec<Episode>> {
        let episodes = load_episodes(&self.world, self.task, split)?;
        if episodes.is_empty() {
            return Err(TrainError::Config(format!(
                "{}: no {} episodes in {split}",
                self.world.display(),
                self.task.name()
            )));
        }
        Ok(episodes)
    }

    /// The annotations `split` is scored against (the test split's goal copy for `test`).
    pub fn annotations(&self, split: &str) -> Result<Annotations> {
        let path = sali_agent::scoring_annotation_path(&self.world, self.task, split);
        Ok(match self.task {
            TaskKind::R2r => Annotations::load_r2r(&[&path])?,
            TaskKind::Reverie => Annotations::load_reverie(&[&path])?,
        })
    }

    /// Run `model` with `feedback` over `episodes` (argmax for evaluation) and score the trajectories against
    /// `annotations` ([`Self::annotations`]) with sali-eval under DUET's protocol (every submitted item).
    pub fn evaluate(
        &self,
        model: &GlocalTextPathNavCMT,
        annotations: &Annotations,
        episodes: &[Episode],
        feedback: Feedback,
    ) -> Result<sali_eval::Summary> {
        let agent = Agent {
            model: model.into(),
            tokenizer: &self.tokenizer,
            features: &self.features,
            connectivity: &self.connectivity,
            source: None,
            imagination: None,
            config: AgentConfig { feedback, ..AgentConfig::default() },
        };
        let results = agent.run(episodes, &mut |_| {})?;
        let json = sali_agent::submission_json(&results, &self.connectivity, self.task)?;
        let origin = Path::new("<agent>");
        let submission = Submission::from_json_str(origin, &json.to_string(), sali_eval::SubmissionFormat::Auto)?;
        let config = EvalConfig { protocol: Protocol::Duet, allow_jumps: true };
        let report =
            Evaluator::new(&self.connectivity, annotations, self.visibility.as_ref()).evaluate(&submission, &config)?;
        Ok(report.summary)
    }
}

/// DUET's minibatches: a seeded shuffle of the training episodes, reshuffled when the next batch would run past
/// the end (its last batch may be short when the batch size exceeds the episodes).
pub(crate) struct Minibatches {
    episodes: Vec<Episode>,
    size: usize,
    rng: ChaCha8Rng,
    cursor: usize,
}

impl Minibatches {
    pub(crate) fn new(mut episodes: Vec<Episode>, size: usize, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        episodes.shuffle(&mut rng);
        Self { episodes, size, rng, cursor: 0 }
    }

    pub(crate) fn next_batch(&mut self) -> &[Episode] {
        if self.cursor + self.size > self.episodes.len() {
            self.episodes.shuffle(&mut self.rng);
            self.cursor = 0;
        }
        let start = self.cursor;
        self.cursor += self.size;
        &self.episodes[start..(start + self.size).min(self.episodes.len())]
    }
}

/// `n` of `episodes` spread evenly over the list (every `len / n`-th, order kept; all when `n ≥ len`).
///
/// A split's episodes come house by house, so its first `n` would validate on a few houses: a noisy selection.
pub fn spread_episodes<T>(episodes: Vec<T>, n: usize) -> Vec<T> {
    let len = episodes.len();
    if n >= len {
        return episodes;
    }
    let keep: Vec<bool> = {
        let mut keep = vec![false; len];
        (0..n).for_each(|k| keep[k * len / n] = true);
        keep
    };
    episodes.into_iter().zip(keep).filter_map(|(e, k)| k.then_some(e)).collect()
}

/// Fine-tune DUET's navigation policy on the world's train split with DAgger, keeping the checkpoint with the
/// best SR + SPL on `cfg.val_split`.
///
/// With `out`, writes there (each atomically): [`POLICY_WEIGHTS_FILE`] (navigation keys), [`POLICY_CONFIG_FILE`],
/// `vocab.txt` (what `cargo xtask eval --weights` reads), [`MANIFEST_FILE`] and [`LOG_FILE`](crate::LOG_FILE). Same seed and
/// thread count ⇒ same losses.
pub fn finetune_policy(
    inputs: &PolicyFinetuneInputs,
    cfg: &PolicyFinetuneConfig,
    provenance: &Provenance,
    out: Option<&Path>,
    progress: bool,
) -> Result<PolicyFinetuneReport> {
    cfg.validate()?;
    let device = Device::Cpu;
    let world = PolicyWorld::open(&inputs.world, &inputs.features, &inputs.vocab, cfg.task)?;
    world.features.file().ensure_feature_size(cfg.model.image_feat_size)?;
    let train = world.episodes("train")?;
    let mut val = world.episodes(&cfg.val_split)?;
    let val_annotations = world.annotations(&cfg.val_split)?;
    if cfg.val_episodes > 0 {
        val = spread_episodes(val, cfg.val_episodes);
    }

    let init: HashMap<String, Tensor> = match &inputs.init {
        Some(dir) => {
            let (model, tensors) = load_pretrained(dir)?;
            if model != cfg.model {
                return Err(TrainError::Config(format!(
                    "{}: the pre-trained model config differs from the fine-tuning config",
                    dir.display()
                )));
            }
            tensors
        }
        None => {
            let random = Weights::random(cfg.seed, cfg.init_std as f32, &device);
            GlocalTextPathNavCMT::load(random.root(), &cfg.model)?;
            random.loaded_tensors()
        }
    };
    let vars: HashMap<String, Var> =
        init.into_iter().map(|(k, t)| Ok((k, Var::from_tensor(&t)?))).collect::<Result<_>>()?;
    let sorted: BTreeMap<String, Var> = vars.clone().into_iter().collect();
    let parameters = sorted.values().map(|v| v.as_tensor().elem_count()).sum();
    let weights = Weights::from_vars(vars, &device);
    let model = GlocalTextPathNavCMT::load(weights.root(), &cfg.model)?;
    weights.ensure_all_used()?;
    let adamw =
        AdamWConfig { betas: cfg.betas, eps: cfg.eps, weight_decay: cfg.weight_decay, order: DecayOrder::BeforeStep };
    let mut opt = AdamW::new(&sorted, adamw, |_| true)?;
    let snapshot = || copy_vars(&sorted);

    let mut log = Log::in_dir(out)?;
    // Validation runs a copy of the weights on the inference backend (no autograd graph to build).
    let validate = |iteration: usize, log: &mut Option<Log>| -> Result<AgentValidation> {
        let eval_model = navigation_model(snapshot()?, &cfg.model)?;
        let s = world.evaluate(&eval_model, &val_annotations, &val, Feedback::Argmax)?;
        let v = AgentValidation { iteration, sr: s.sr, spl: s.spl, ne: s.ne, rgs: s.rgs };
        if let Some(log) = log {
            log.line(&serde_json::json!({"kind": "val", "iteration": iteration, "split": cfg.val_split,
                "episodes": val.len(), "sr": v.sr, "spl": v.spl, "ne": v.ne, "rgs": v.rgs}))?;
        }
        Ok(v)
    };
    let bar = progress_bar(cfg.iterations, progress);
    let mut validation = vec![validate(0, &mut log)?];
    let mut best = (validation[0], snapshot()?);
    // Each new best goes to disk at once, so a run that is stopped keeps it.
    let keep = |weights: &HashMap<String, Tensor>| match out {
        Some(dir) => save_policy(dir, weights, &cfg.model, &inputs.vocab),
        None => Ok(()),
    };
    keep(&best.1)?;

    let train_episodes = train.len();
    let mut train = Minibatches::new(train, cfg.batch_size, mix(cfg.seed, 0xf17e));
    let rollout_cfg = RolloutConfig {
        max_action_len: cfg.max_action_len,
        end: EndRule::BestStopProbability,
        ..RolloutConfig::default()
    };
    let mut records = Vec::with_capacity(cfg.iterations);
    let mut train_seconds = 0f64;
    let clock = std::time::Instant::now();
    for it in 1..=cfg.iterations {
        let started = std::time::Instant::now();
        let mut losses = Vec::with_capacity(2);
        let mut parts = [0f32; 3];
        for (r, feedback) in
            [Feedback::Teacher, Feedback::Sample { seed: mix(cfg.seed, it as u64) }].into_iter().enumerate()
        {
            let batch = train.next_batch().to_vec();
            let weight = if r == 0 { cfg.teacher_weight } else { 1.0 };
            let spec = TrainingRollout {
                model: (&model).into(),
                feedback,
                weight,
                seed: cfg.seed,
                feat_dropout: cfg.feat_dropout,
                iteration: it,
                rollout: r,
            };
            let RolloutLoss { nav: loss, og } = training_rollout(&world, &batch, spec, &rollout_cfg, &mut RealityOnly)?;
            parts[r] = loss.to_scalar::<f32>()?;
            let mut total = loss;
            if let Some(og) = og {
                parts[2] += og.to_scalar::<f32>()?;
                total = (total + og)?;
            }
            losses.push(total);
        }
        let total = (&losses[0] + &losses[1])?;
        let value = total.to_scalar::<f32>()?;
        if !value.is_finite() {
            return Err(TrainError::NonFinite { step: it, value });
        }
        let grads = total.backward()?;
        let grad_norm = opt.step(&grads, cfg.lr, cfg.grad_clip)?;
        train_seconds += started.elapsed().as_secs_f64();
        let rec = FinetuneRecord {
            iteration: it,
            teacher_loss: parts[0],
            sample_loss: parts[1],
            og_loss: parts[2],
            grad_norm,
        };
        if let Some(log) = &mut log {
            log.line(&serde_json::json!({"kind": "train", "iteration": it, "teacher_loss": rec.teacher_loss,
                "sample_loss": rec.sample_loss, "og_loss": rec.og_loss, "grad_norm": grad_norm}))?;
        }
        bar.set_message(format!("teacher {:.3} sample {:.3}", rec.teacher_loss, rec.sample_loss));
        bar.inc(1);
        records.push(rec);
        let out_of_time = cfg.max_seconds.is_some_and(|s| clock.elapsed().as_secs_f64() > s);
        if it % cfg.eval_every == 0 || it == cfg.iterations || out_of_time {
            let v = validate(it, &mut log)?;
            validation.push(v);
            if v.score() >= best.0.score() {
                best = (v, snapshot()?);
                keep(&best.1)?;
            }
        }
        if out_of_time {
            break;
        }
    }
    bar.finish_and_clear();
    let seconds_per_iteration = train_seconds / records.len().max(1) as f64;
    // The best weights are on disk already (written at each improvement); scoring the report splits follows.
    let best_model = navigation_model(best.1.clone(), &cfg.model)?;
    let mut splits = BTreeMap::new();
    for split in &cfg.report_splits {
        let (episodes, annotations) = (world.episodes(split)?, world.annotations(split)?);
        splits.insert(split.clone(), world.evaluate(&best_model, &annotations, &episodes, Feedback::Argmax)?);
    }
    let report = PolicyFinetuneReport {
        iterations: records,
        validation,
        best: best.0,
        splits,
        parameters,
        seconds_per_iteration,
        best_weights: best.1,
    };
    if let Some(dir) = out {
        let first = report.validation[0];
        let mut metrics = BTreeMap::from([
            ("best_iteration".to_owned(), report.best.iteration as f64),
            ("iterations_run".to_owned(), report.iterations.len() as f64),
            ("best_val_sr".to_owned(), report.best.sr),
            ("best_val_spl".to_owned(), report.best.spl),
            ("best_val_ne".to_owned(), report.best.ne),
            ("initial_val_sr".to_owned(), first.sr),
            ("initial_val_spl".to_owned(), first.spl),
            ("parameters".to_owned(), parameters as f64),
            ("train_episodes".to_owned(), train_episodes as f64),
            ("val_episodes".to_owned(), val.len() as f64),
        ]);
        if let Some(rgs) = report.best.rgs {
            metrics.insert("best_val_rgs".to_owned(), rgs);
        }
        for (split, s) in &report.splits {
            for (name, value) in [("n", s.n as f64), ("sr", s.sr), ("spl", s.spl), ("ne", s.ne), ("osr", s.osr)] {
                metrics.insert(format!("{split}_{name}"), value);
            }
            for (name, value) in [("rgs", s.rgs), ("rgspl", s.rgspl)] {
                if let Some(v) = value {
                    metrics.insert(format!("{split}_{name}"), v);
                }
            }
        }
        metrics.insert("seconds_per_iteration".to_owned(), seconds_per_iteration);
        let name = format!("policy-{}", cfg.task.name());
        Manifest::write_run(dir, name, cfg.seed, cfg, provenance, metrics, POLICY_WEIGHTS_FILE)?;
        if let Some(log) = log {
            log.finish()?;
        }
    }
    Ok(report)
}

/// The loadable part of a policy directory: weights, config and vocabulary, each atomically.
pub(crate) fn save_policy(dir: &Path, weights: &HashMap<String, Tensor>, model: &Config, vocab: &Path) -> Result<()> {
    save_tensors(weights, &dir.join(POLICY_WEIGHTS_FILE))?;
    let config = serde_json::to_vec_pretty(model)
        .map_err(|e| TrainError::Json { path: dir.join(POLICY_CONFIG_FILE), message: e.to_string() })?;
    sali_env::write_atomically(&dir.join(POLICY_CONFIG_FILE), |w| w.write_all(&config))?;
    let vocab_bytes = std::fs::read(vocab).map_err(|e| io_err(vocab, e))?;
    sali_env::write_atomically(&dir.join("vocab.txt"), |w| w.write_all(&vocab_bytes))?;
    Ok(())
}

/// How one training rollout runs: the network, the action rule's feedback, the loss weight, and what seeds its
/// feature dropout.
#[derive(Clone, Copy)]
pub(crate) struct TrainingRollout<'a> {
    pub model: Policy<'a>,
    pub feedback: Feedback,
    pub weight: f64,
    pub seed: u64,
    pub feat_dropout: f64,
    pub iteration: usize,
    pub rollout: usize,
}

/// One training rollout of `batch` with `imagination` between the memory update and navigation, and its weighted
/// losses (navigation, and OG for REVERIE): DUET's and SALI's fine-tuning share it.
pub(crate) fn training_rollout(
    world: &PolicyWorld,
    batch: &[Episode],
    spec: TrainingRollout<'_>,
    rollout_cfg: &RolloutConfig,
    imagination: &mut dyn Imagination,
) -> Result<RolloutLoss> {
    let mut sim = SimWorld::new(&world.connectivity, None, batch)?;
    let mut goals = Vec::with_capacity(batch.len());
    let mut targets = Vec::with_capacity(batch.len());
    for (i, ep) in batch.iter().enumerate() {
        let vp =
            ep.goal().ok_or_else(|| TrainError::Config(format!("{}: a training episode needs a goal", ep.instr_id)))?;
        let graph = sim.graph(i).ok_or_else(|| TrainError::Config("batch slot".into()))?;
        goals.push(Some(Goal::new(graph, vp)?));
        targets.push((vp.to_owned(), ep.obj_id.clone()));
    }
    let mut rule = FeedbackRule::new(spec.feedback, goals);
    let texts: Vec<&str> = batch.iter().map(|e| e.instruction.as_str()).collect();
    let dropout_seed = mix(spec.seed ^ 0xd409, (spec.iteration as u64) << 1 | spec.rollout as u64);
    let mut net =
        GradNavigator::new(spec.model, &world.tokenizer, &world.features, &texts, spec.feat_dropout, dropout_seed)?;
    let records = run_rollout(&mut sim, &mut net, &mut rule, imagination, rollout_cfg)?;
    net.loss(&records, spec.weight, &targets)
}

/// A model built on `weights` (navigation keys) for evaluation, on the fast inference backend.
pub fn navigation_model(weights: HashMap<String, Tensor>, cfg: &Config) -> Result<GlocalTextPathNavCMT> {
    let w = Weights::from_tensors(weights, &Device::Cpu);
    let model = GlocalTextPathNavCMT::load(w.root(), cfg)?;
    w.ensure_all_used()?;
    Ok(model)
}

//! SALI fine-tuning (paper §3.3): from a reality-only DUET checkpoint, imitation with imagination in the loop.
//!
//! * **Start**: the DUET checkpoint with the imagination heads copied from DUET's own (`sali_init_from_duet`: an
//!   imagined node is first embedded and scored as a real one, γ = 0.5), or a SALI checkpoint to continue.
//! * **Trained**: the imagination node encoder, score head and γ FFN (`imagination_*`), the map encoder
//!   (`global_encoder.*`) and the text encoder (`embeddings.*`, `lang_encoder.*`) — the paper's list. **Frozen**: the
//!   panorama encoder (`img_embeddings.*`; real and imagined panoramas go through the same frozen weights, so an
//!   imagined node's feature is a constant of its tree), the local branch and DUET's heads.
//! * **Rollouts**: DUET's rollout with `sali-agent`'s [`TreeImagination`] in the loop, teacher-forced, plus sampled
//!   (DAgger) rollouts weighted by `sample_weight`. Every new trajectory costs imagination (about 1.5 s per tree on
//!   2 CPU cores), so the default trains teacher-forced on a fixed subset of training paths, whose trees the cache
//!   keeps after the first epoch — a deviation from DUET's recipe that the manifest records.
//! * **Selection**: SR + SPL on `val_episodes` episodes of `val_split`, run with imagination, every `eval_every`.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use candle_core::{Device, Tensor, Var};
use sali_agent::{
    Agent, AgentConfig, EndRule, Episode, Feedback, ImaginationParts, MemoryMode, Policy, RolloutConfig,
    TreeImagination,
};
use sali_env::ObservationSource;
use sali_eval::{EvalConfig, Evaluator, Protocol, Submission};
use sali_graph::{MemoryConfig, PruningConfig};
use sali_policy::{Config, Gamma, SaliConfig, SaliPolicy, Weights, sali_init_from_duet};
use serde::{Deserialize, Serialize};

use crate::checkpoint::{Manifest, Provenance};
use crate::error::{Result, TrainError};
use crate::optim::{AdamW, AdamWConfig, DecayOrder};
use crate::policy_finetune::{
    AgentValidation, Minibatches, POLICY_CONFIG_FILE, POLICY_WEIGHTS_FILE, PolicyWorld, TrainingRollout, save_policy,
    training_rollout,
};
use crate::view_data::mix;
use crate::view_training::{Log, copy_vars, progress_bar};

/// Key prefixes SALI fine-tuning trains (paper §3.3: imagination node encoder, text and map encoders, γ).
pub const SALI_TRAINED: [&str; 6] = [
    "imagination_encoder.",
    "imagination_sap_head.",
    "imagination_fuse_linear.",
    "global_encoder.",
    "embeddings.",
    "lang_encoder.",
];

/// The recipe.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SaliFinetuneConfig {
    pub task: sali_agent::TaskKind,
    pub model: Config,
    /// `None`: dynamic γ (the learned FFN); `Some(g)`: fixed.
    pub fixed_gamma: Option<f32>,
    /// N̄ of the memory.
    pub max_imagined: usize,
    /// Episodes per rollout.
    pub batch_size: usize,
    pub iterations: usize,
    pub lr: f64,
    /// Weight of the sampled (DAgger) rollout's loss; 0 = teacher forcing only.
    pub sample_weight: f64,
    pub feat_dropout: f64,
    pub max_action_len: usize,
    pub grad_clip: f64,
    pub betas: (f64, f64),
    pub eps: f64,
    pub weight_decay: f64,
    /// Train on the episodes of this many training paths, spread evenly over the split; 0 = all.
    pub train_paths: usize,
    pub eval_every: usize,
    /// Stop after this many seconds of training (at an iteration boundary, validating first).
    pub max_seconds: Option<f64>,
    pub val_split: String,
    pub val_episodes: usize,
    pub seed: u64,
}

impl SaliFinetuneConfig {
    /// Sized for this CPU: batch 8, teacher-forced over 40 training paths spread over the houses, lr 1e-4 (the
    /// reality-only run's).
    pub fn small(task: sali_agent::TaskKind, model: Config) -> Self {
        Self {
            task,
            model,
            fixed_gamma: None,
            max_imagined: 4,
            batch_size: 8,
            iterations: 150,
            lr: 1e-4,
            sample_weight: 0.0,
            feat_dropout: 0.4,
            max_action_len: 15,
            grad_clip: 40.0,
            betas: (0.9, 0.999),
            eps: 1e-8,
            weight_decay: 0.01,
            train_paths: 40,
            eval_every: 50,
            max_seconds: None,
            val_split: "val_unseen".into(),
            val_episodes: 24,
            seed: 0,
        }
    }

    fn gamma(&self) -> Gamma {
        self.fixed_gamma.map_or(Gamma::Dynamic, Gamma::Fixed)
    }

    fn validate(&self) -> Result<()> {
        if self.batch_size == 0 || self.eval_every == 0 || self.max_action_len == 0 {
            return Err(TrainError::Config("batch_size, eval_every and max_action_len must be positive".into()));
        }
        let sample_ok = self.sample_weight.is_finite() && self.sample_weight >= 0.0;
        if !(self.lr.is_finite() && self.lr > 0.0 && sample_ok) {
            return Err(TrainError::Config(format!(
                "learning rate {} must be positive and sample_weight {} non-negative",
                self.lr, self.sample_weight
            )));
        }
        if !(0.0..1.0).contains(&self.feat_dropout) {
            return Err(TrainError::Config(format!("feat_dropout {} is not in [0, 1)", self.feat_dropout)));
        }
        if let Some(g) = self.fixed_gamma
            && !(0.0..=1.0).contains(&g)
        {
            return Err(TrainError::Config(format!("fixed gamma {g} outside [0, 1]")));
        }
        self.model.validate()?;
        Ok(())
    }
}

/// What [`finetune_sali`] reads.
pub struct SaliFinetuneInputs<'a> {
    pub world: PathBuf,
    pub features: PathBuf,
    pub vocab: PathBuf,
    /// A policy run directory (`config.json` + `weights.safetensors`): reality-only DUET, or SALI to continue.
    pub init: PathBuf,
    /// The imagination models (their cache is shared by the training rollouts and the validations).
    pub imagination: ImaginationParts<'a>,
    /// The world's panoramas at the imagination models' height.
    pub source: Arc<dyn ObservationSource>,
}

impl std::fmt::Debug for SaliFinetuneInputs<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SaliFinetuneInputs")
            .field("world", &self.world)
            .field("init", &self.init)
            .finish_non_exhaustive()
    }
}

/// What a run produced.
#[derive(Debug, Clone)]
pub struct SaliFinetuneReport {
    /// The summed imitation loss of each iteration (teacher plus weighted sampled rollout).
    pub losses: Vec<f32>,
    pub validation: Vec<AgentValidation>,
    pub best: AgentValidation,
    pub iterations_run: usize,
    pub trained_parameters: usize,
    pub seconds_per_iteration: f64,
    pub best_weights: HashMap<String, Tensor>,
}

/// The training episodes of `paths` path ids spread evenly over the split's paths in file order, so every house
/// contributes (all when 0).
fn path_subset(episodes: Vec<Episode>, paths: usize) -> Vec<Episode> {
    let path_of = |e: &Episode| e.instr_id.split('_').next().unwrap_or_default().to_owned();
    let mut ids: Vec<String> = Vec::new();
    for e in &episodes {
        let p = path_of(e);
        if ids.last() != Some(&p) && !ids.contains(&p) {
            ids.push(p);
        }
    }
    if paths == 0 || paths >= ids.len() {
        return episodes;
    }
    let keep: BTreeSet<&String> = (0..paths).map(|k| &ids[k * ids.len() / paths]).collect();
    episodes.into_iter().filter(|e| keep.contains(&path_of(e))).collect()
}

/// The starting weights: a SALI checkpoint as is, a DUET one with the imagination heads from DUET's.
fn initial_weights(dir: &Path, cfg: &SaliFinetuneConfig) -> Result<HashMap<String, Tensor>> {
    let (model, tensors) = load_policy_dir(dir)?;
    if model != cfg.model {
        return Err(TrainError::Config(format!(
            "{}: the policy config differs from the fine-tuning config",
            dir.display()
        )));
    }
    let mut weights =
        if tensors.keys().any(|k| k.starts_with("imagination_")) { tensors } else { sali_init_from_duet(&tensors)? };
    if cfg.fixed_gamma.is_some() {
        weights.retain(|k, _| !k.starts_with("imagination_fuse_linear."));
    }
    Ok(weights)
}

/// A policy directory (`config.json` + `weights.safetensors`, what `train policy` / `train sali` write).
pub fn load_policy_dir(dir: &Path) -> Result<(Config, HashMap<String, Tensor>)> {
    let cfg_path = dir.join(POLICY_CONFIG_FILE);
    let cfg = Config::from_file(&cfg_path)?;
    let weights = dir.join(POLICY_WEIGHTS_FILE);
    if !weights.is_file() {
        return Err(TrainError::Config(format!("{}: no {POLICY_WEIGHTS_FILE}", dir.display())));
    }
    let tensors = candle_core::safetensors::load(&weights, &Device::Cpu)
        .map_err(|e| TrainError::Config(format!("{}: {e}", weights.display())))?;
    Ok((cfg, tensors))
}

/// Fine-tune SALI; the best checkpoint by SR + SPL on the validation episodes goes to `out` as a policy directory
/// (what `cargo xtask eval --weights` reads) with its manifest and log.
pub fn finetune_sali(
    inputs: &SaliFinetuneInputs<'_>,
    cfg: &SaliFinetuneConfig,
    provenance: &Provenance,
    out: Option<&Path>,
    progress: bool,
) -> Result<SaliFinetuneReport> {
    cfg.validate()?;
    let device = Device::Cpu;
    let world = PolicyWorld::open(&inputs.world, &inputs.features, &inputs.vocab, cfg.task)?;
    world.features.file().ensure_feature_size(cfg.model.image_feat_size)?;
    let train = path_subset(world.episodes("train")?, cfg.train_paths);
    let val = world.episodes(&cfg.val_split)?;
    let val = crate::policy_finetune::spread_episodes(val, cfg.val_episodes.max(1));
    let val_annotations = world.annotations(&cfg.val_split)?;
    let sali = SaliConfig { gamma: cfg.gamma() };

    let init = initial_weights(&inputs.init, cfg)?;
    let vars: HashMap<String, Var> =
        init.into_iter().map(|(k, t)| Ok((k, Var::from_tensor(&t)?))).collect::<Result<_>>()?;
    let all: BTreeMap<String, Var> = vars.clone().into_iter().collect();
    let trained: BTreeMap<String, Var> = all
        .iter()
        .filter(|(k, _)| SALI_TRAINED.iter().any(|p| k.starts_with(p)))
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    let trained_parameters = trained.values().map(|v| v.as_tensor().elem_count()).sum();
    let weights = Weights::from_vars(vars, &device);
    let model = SaliPolicy::load(weights.root(), &cfg.model, sali)?;
    weights.ensure_all_used()?;
    let adamw =
        AdamWConfig { betas: cfg.betas, eps: cfg.eps, weight_decay: cfg.weight_decay, order: DecayOrder::BeforeStep };
    let mut opt = AdamW::new(&trained, adamw, |_| true)?;
    let snapshot = || copy_vars(&all);
    let memory = MemoryConfig { pruning: PruningConfig { max_imagined: cfg.max_imagined, ..PruningConfig::default() } };

    let mut log = Log::in_dir(out)?;
    let validate = |iteration: usize, log: &mut Option<Log>| -> Result<AgentValidation> {
        let w = Weights::from_tensors(snapshot()?, &device);
        let eval_model = SaliPolicy::load(w.root(), &cfg.model, sali)?;
        let agent = Agent {
            model: Policy::Sali(&eval_model),
            tokenizer: &world.tokenizer,
            features: &world.features,
            connectivity: &world.connectivity,
            source: Some(inputs.source.clone()),
            imagination: Some(inputs.imagination),
            config: AgentConfig { memory_mode: MemoryMode::Hybrid, memory, ..AgentConfig::default() },
        };
        let results = agent.run(&val, &mut |_| {})?;
        let json = sali_agent::submission_json(&results, &world.connectivity, cfg.task)?;
        let submission =
            Submission::from_json_str(Path::new("<agent>"), &json.to_string(), sali_eval::SubmissionFormat::Auto)?;
        let report = Evaluator::new(&world.connectivity, &val_annotations, world.visibility())
            .evaluate(&submission, &EvalConfig { protocol: Protocol::Duet, allow_jumps: true })?;
        let s = report.summary;
        let v = AgentValidation { iteration, sr: s.sr, spl: s.spl, ne: s.ne, rgs: s.rgs };
        if let Some(log) = log {
            log.line(&serde_json::json!({"kind": "val", "iteration": iteration, "split": cfg.val_split,
                "episodes": val.len(), "sr": v.sr, "spl": v.spl, "ne": v.ne, "rgs": v.rgs}))?;
        }
        Ok(v)
    };
    let keep = |weights: &HashMap<String, Tensor>| match out {
        Some(dir) => save_policy(dir, weights, &cfg.model, &inputs.vocab),
        None => Ok(()),
    };
    let mut validation = vec![validate(0, &mut log)?];
    let mut best = (validation[0], snapshot()?);
    keep(&best.1)?;

    let train_episodes = train.len();
    let mut train = Minibatches::new(train, cfg.batch_size, mix(cfg.seed, 0x5a11));
    let rollout_cfg = RolloutConfig {
        max_action_len: cfg.max_action_len,
        end: EndRule::BestStopProbability,
        memory,
        snapshots: None,
    };
    let bar = progress_bar(cfg.iterations, progress);
    let clock = std::time::Instant::now();
    let mut iterations_run = 0;
    let mut loss_log = Vec::with_capacity(cfg.iterations);
    for it in 1..=cfg.iterations {
        let mut rollouts = vec![(Feedback::Teacher, 1.0)];
        if cfg.sample_weight > 0.0 {
            rollouts.push((Feedback::Sample { seed: mix(cfg.seed, it as u64) }, cfg.sample_weight));
        }
        let mut losses = Vec::with_capacity(2);
        let mut parts = [0f32; 2];
        for (r, (feedback, weight)) in rollouts.into_iter().enumerate() {
            let batch = train.next_batch();
            let spec = TrainingRollout {
                model: Policy::Sali(&model),
                feedback,
                weight,
                seed: cfg.seed,
                feat_dropout: cfg.feat_dropout,
                iteration: it,
                rollout: r,
            };
            let mut imagine = TreeImagination::new(
                inputs.imagination,
                model.duet(),
                inputs.source.clone(),
                MemoryMode::Hybrid,
                batch.len(),
            )?;
            let loss = training_rollout(&world, batch, spec, &rollout_cfg, &mut imagine)?.nav;
            parts[r] = loss.to_scalar::<f32>()?;
            losses.push(loss);
        }
        let mut total = losses[0].clone();
        for l in &losses[1..] {
            total = (total + l)?;
        }
        let value = total.to_scalar::<f32>()?;
        if !value.is_finite() {
            return Err(TrainError::NonFinite { step: it, value });
        }
        let grads = total.backward()?;
        let grad_norm = opt.step(&grads, cfg.lr, cfg.grad_clip)?;
        iterations_run = it;
        loss_log.push(value);
        if let Some(log) = &mut log {
            log.line(&serde_json::json!({"kind": "train", "iteration": it, "teacher_loss": parts[0],
                "sample_loss": parts[1], "grad_norm": grad_norm,
                "imagination": inputs.imagination.cache.map(|c| c.stats())}))?;
        }
        bar.set_message(format!("teacher {:.3}", parts[0]));
        bar.inc(1);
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
    let seconds_per_iteration = clock.elapsed().as_secs_f64() / iterations_run.max(1) as f64;
    let report = SaliFinetuneReport {
        losses: loss_log,
        validation,
        best: best.0,
        iterations_run,
        trained_parameters,
        seconds_per_iteration,
        best_weights: best.1,
    };
    if let Some(dir) = out {
        let first = report.validation[0];
        let mut metrics = BTreeMap::from([
            ("best_iteration".to_owned(), report.best.iteration as f64),
            ("iterations_run".to_owned(), iterations_run as f64),
            ("best_val_sr".to_owned(), report.best.sr),
            ("best_val_spl".to_owned(), report.best.spl),
            ("initial_val_sr".to_owned(), first.sr),
            ("initial_val_spl".to_owned(), first.spl),
            ("trained_parameters".to_owned(), trained_parameters as f64),
            ("train_episodes".to_owned(), train_episodes as f64),
            ("val_episodes".to_owned(), val.len() as f64),
            ("seconds_per_iteration".to_owned(), seconds_per_iteration),
        ]);
        if let Some(c) = inputs.imagination.cache {
            let s = c.stats();
            metrics.insert("imagined_trees".to_owned(), s.trees as f64);
            metrics.insert("imagination_seconds".to_owned(), s.tree_seconds + s.encode_seconds);
        }
        let name = format!("sali-{}", cfg.task.name());
        Manifest::write_run(dir, name, cfg.seed, cfg, provenance, metrics, POLICY_WEIGHTS_FILE)?;
        if let Some(log) = log {
            log.finish()?;
        }
    }
    Ok(report)
}

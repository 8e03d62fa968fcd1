//! Pre-training of the view encoder: AdamW over candle `Var`s, seeded batches from the training houses, the
//! best checkpoint by the loss on a fixed set of val_unseen views.

use std::collections::{BTreeMap, HashMap};
use std::io::Write;
use std::path::Path;

use candle_core::{Device, Tensor, Var};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use sali_env::Split;
use sali_env::priors::RoomType;
use sali_env::semantics::NUM_CLASSES;
use sali_policy::Weights;
use sali_policy::{ViewEncoderConfig, ViewEncoderPretraining, parameter_count};
use serde::{Deserialize, Serialize};

use crate::checkpoint::{Manifest, Provenance, save_tensors};
use crate::error::{Result, TrainError, io_err};
use crate::view_data::{ViewBatch, ViewBatches, ViewDataConfig, WorldViews};

/// The best checkpoint in an output directory.
pub const CHECKPOINT_FILE: &str = "model.safetensors";
/// Its manifest.
pub const MANIFEST_FILE: &str = "manifest.json";
/// The training log, one JSON object per line.
pub const LOG_FILE: &str = "train_log.jsonl";

/// Everything a view-encoder run depends on (written into the manifest).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ViewTrainConfig {
    /// Model sizes.
    pub encoder: ViewEncoderConfig,
    /// Rendering and batching.
    pub data: ViewDataConfig,
    /// Optimiser steps.
    pub steps: usize,
    /// Peak learning rate.
    pub lr: f64,
    /// Linear warm-up steps, then linear decay to `lr · final_lr_fraction`.
    pub warmup_steps: usize,
    /// Learning rate at the last step, as a fraction of `lr`.
    pub final_lr_fraction: f64,
    /// AdamW decoupled weight decay (candle's AdamW decays every parameter, biases included).
    pub weight_decay: f64,
    /// Validate (and keep the best checkpoint) every this many steps, and at the last.
    pub eval_every: usize,
    /// Validation viewpoints (all 36 views each) from the val_unseen houses.
    pub val_viewpoints: usize,
    /// Seed of initial weights and batches.
    pub seed: u64,
}

impl Default for ViewTrainConfig {
    fn default() -> Self {
        let encoder = ViewEncoderConfig {
            num_object_classes: sali_env::object_names().len(),
            num_semantic_classes: NUM_CLASSES,
            num_room_types: RoomType::ALL.len(),
            ..ViewEncoderConfig::default()
        };
        Self {
            data: ViewDataConfig::for_encoder(&encoder),
            encoder,
            steps: 2000,
            lr: 2e-3,
            warmup_steps: 100,
            final_lr_fraction: 0.05,
            weight_decay: 1e-4,
            eval_every: 100,
            val_viewpoints: 48,
            seed: 0,
        }
    }
}

impl ViewTrainConfig {
    /// A tiny run for tests: the tiny encoder on 16 × 12 views from a 32-row panorama.
    pub fn tiny(steps: usize, seed: u64) -> Self {
        let base = Self::default();
        let encoder = ViewEncoderConfig { ..ViewEncoderConfig::tiny() };
        let encoder = ViewEncoderConfig {
            num_object_classes: base.encoder.num_object_classes,
            num_semantic_classes: base.encoder.num_semantic_classes,
            num_room_types: base.encoder.num_room_types,
            ..encoder
        };
        let data = ViewDataConfig {
            panorama_height: 32,
            viewpoints_per_batch: 2,
            views_per_viewpoint: 12,
            min_object_pixels: 1,
            ..ViewDataConfig::for_encoder(&encoder)
        };
        Self {
            encoder,
            data,
            steps,
            warmup_steps: 0,
            eval_every: steps.max(1),
            val_viewpoints: 4,
            seed,
            lr: 5e-3,
            ..base
        }
    }

    /// Learning rate at step `s` (0-based).
    pub fn lr_at(&self, s: usize) -> f64 {
        warmup_linear_decay(self.lr, self.warmup_steps, self.steps, self.final_lr_fraction, s)
    }

    fn validate(&self) -> Result<()> {
        if self.steps == 0 || self.eval_every == 0 || self.val_viewpoints == 0 {
            return Err(TrainError::Config("steps, eval_every and val_viewpoints must be positive".into()));
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return Err(TrainError::Config(format!("learning rate {} is not positive", self.lr)));
        }
        Ok(())
    }
}

/// Linear warm-up over `warmup_steps` to `lr`, then linear decay to `lr · final_lr_fraction` at step `steps`
/// (`s` 0-based): the schedule of the view encoder and the imagination models.
pub(crate) fn warmup_linear_decay(lr: f64, warmup_steps: usize, steps: usize, final_lr_fraction: f64, s: usize) -> f64 {
    if s < warmup_steps {
        return lr * (s + 1) as f64 / warmup_steps as f64;
    }
    let span = steps.saturating_sub(warmup_steps).max(1) as f64;
    let t = ((s - warmup_steps) as f64 / span).min(1.0);
    lr * (1.0 - t * (1.0 - final_lr_fraction))
}

/// One logged step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    /// Step (1-based: after this many updates).
    pub step: usize,
    /// Learning rate used.
    pub lr: f64,
    /// Total training loss of the batch.
    pub loss: f32,
    /// Objects BCE.
    pub objects: f32,
    /// Semantic KL.
    pub semantics: f32,
    /// Room CE.
    pub room: f32,
}

/// What a run produced.
#[derive(Debug, Clone)]
pub struct TrainReport {
    /// Every training step.
    pub steps: Vec<StepRecord>,
    /// `(step, validation loss)` at each validation (step 0 = the initial weights).
    pub validation: Vec<(usize, f32)>,
    /// The best validation loss and its step.
    pub best: (usize, f32),
    /// Room-type accuracy on the validation set at the best step.
    pub best_room_accuracy: f32,
    /// Parameters of the encoder (what the policy uses) and of the heads.
    pub parameters: (usize, usize),
    /// The weights at the best step, by key.
    pub best_weights: HashMap<String, Tensor>,
}

/// Mean losses and room accuracy of fixed batches.
fn evaluate(model: &ViewEncoderPretraining, batches: &[ViewBatch]) -> Result<(f32, [f32; 3], f32)> {
    let (mut total, mut parts, mut correct, mut labelled, mut views) = (0.0f64, [0.0f64; 3], 0usize, 0usize, 0usize);
    for b in batches {
        let pred = model.forward(&b.inputs)?;
        let l = model.losses(&pred, &b.targets)?;
        let n = b.len() as f64;
        total += f64::from(l.total.to_scalar::<f32>()?) * n;
        for (p, t) in parts.iter_mut().zip([&l.objects, &l.semantics, &l.room]) {
            *p += f64::from(t.to_scalar::<f32>()?) * n;
        }
        let argmax: Vec<u32> = pred.room_logits.argmax(1)?.to_vec1()?;
        for (&a, &label) in argmax.iter().zip(&b.targets.room) {
            if label >= 0 {
                labelled += 1;
                correct += usize::from(i64::from(a) == label);
            }
        }
        views += b.len();
    }
    let v = views.max(1) as f64;
    Ok(((total / v) as f32, parts.map(|p| (p / v) as f32), correct as f32 / labelled.max(1) as f32))
}

/// Train the view encoder on `world`'s training houses, validating on its val_unseen houses.
///
/// With `out`, writes there (each atomically): the best checkpoint [`CHECKPOINT_FILE`] (keys `encoder.*`,
/// `heads.*`), [`MANIFEST_FILE`] (seed, config, provenance, metrics) and the log [`LOG_FILE`]. Same seed and
/// thread count ⇒ same losses and bytes. `progress` shows a bar on a terminal.
pub fn train_view_encoder(
    world: &WorldViews,
    cfg: &ViewTrainConfig,
    provenance: &Provenance,
    out: Option<&Path>,
    progress: bool,
) -> Result<TrainReport> {
    cfg.validate()?;
    let device = Device::Cpu;
    let train = ViewBatches::new(world, Split::Train, cfg.data.clone(), cfg.encoder.clone(), cfg.seed, &device)?;
    let val = ViewBatches::new(world, Split::ValUnseen, cfg.data.clone(), cfg.encoder.clone(), cfg.seed, &device)?;
    let val_set = val.fixed_set(cfg.val_viewpoints, 8)?;

    let init = ViewEncoderPretraining::init(&cfg.encoder, cfg.seed, &device)?;
    let parameters = (parameter_count(&init, "encoder."), parameter_count(&init, "heads."));
    let vars: HashMap<String, Var> =
        init.into_iter().map(|(k, t)| Ok((k, Var::from_tensor(&t)?))).collect::<Result<_>>()?;
    // Sorted, so the optimiser's parameter order (and its arithmetic) is fixed.
    let sorted: BTreeMap<String, Var> = vars.clone().into_iter().collect();
    let weights = Weights::from_vars(vars, &device);
    let model = ViewEncoderPretraining::load(weights.root(), &cfg.encoder)?;
    weights.ensure_all_used()?;
    let params = ParamsAdamW { lr: cfg.lr_at(0), weight_decay: cfg.weight_decay, ..ParamsAdamW::default() };
    let mut opt = AdamW::new(sorted.values().cloned().collect(), params)?;

    let snapshot = || copy_vars(&sorted);
    let mut log = Log::in_dir(out)?;
    let bar = progress_bar(cfg.steps, progress);

    let (v0, parts0, acc0) = evaluate(&model, &val_set)?;
    let mut validation = vec![(0, v0)];
    let mut best = (0usize, v0, acc0, snapshot()?);
    if let Some(log) = &mut log {
        log.line(&val_line(0, v0, parts0, acc0))?;
    }
    let mut steps = Vec::with_capacity(cfg.steps);
    for s in 0..cfg.steps {
        let batch = train.batch(s as u64)?;
        let lr = cfg.lr_at(s);
        opt.set_learning_rate(lr);
        let pred = model.forward(&batch.inputs)?;
        let losses = model.losses(&pred, &batch.targets)?;
        let loss = losses.total.to_scalar::<f32>()?;
        if !loss.is_finite() {
            return Err(TrainError::NonFinite { step: s + 1, value: loss });
        }
        opt.backward_step(&losses.total)?;
        let rec = StepRecord {
            step: s + 1,
            lr,
            loss,
            objects: losses.objects.to_scalar()?,
            semantics: losses.semantics.to_scalar()?,
            room: losses.room.to_scalar()?,
        };
        if let Some(log) = &mut log {
            log.line(&serde_json::json!({"kind": "train", "step": rec.step, "lr": lr, "loss": rec.loss,
                "objects": rec.objects, "semantics": rec.semantics, "room": rec.room}))?;
        }
        steps.push(rec);
        bar.set_message(format!("loss {loss:.4}"));
        bar.inc(1);
        if (s + 1) % cfg.eval_every == 0 || s + 1 == cfg.steps {
            let (v, parts, acc) = evaluate(&model, &val_set)?;
            validation.push((s + 1, v));
            if let Some(log) = &mut log {
                log.line(&val_line(s + 1, v, parts, acc))?;
            }
            if v < best.1 {
                best = (s + 1, v, acc, snapshot()?);
            }
        }
    }
    bar.finish_and_clear();
    let report = TrainReport {
        steps,
        validation,
        best: (best.0, best.1),
        best_room_accuracy: best.2,
        parameters,
        best_weights: best.3,
    };
    if let Some(dir) = out {
        save_tensors(&report.best_weights, &dir.join(CHECKPOINT_FILE))?;
        let last = report.steps.last().map_or(f32::NAN, |r| r.loss);
        let metrics = BTreeMap::from([
            ("best_step".to_owned(), report.best.0 as f64),
            ("best_val_loss".to_owned(), f64::from(report.best.1)),
            ("best_val_room_accuracy".to_owned(), f64::from(report.best_room_accuracy)),
            ("initial_val_loss".to_owned(), f64::from(v0)),
            ("last_train_loss".to_owned(), f64::from(last)),
            ("encoder_parameters".to_owned(), parameters.0 as f64),
            ("head_parameters".to_owned(), parameters.1 as f64),
        ]);
        Manifest::write_run(dir, "view-encoder", cfg.seed, cfg, provenance, metrics, CHECKPOINT_FILE)?;
        if let Some(log) = log {
            log.finish()?;
        }
    }
    Ok(report)
}

fn val_line(step: usize, loss: f32, parts: [f32; 3], room_accuracy: f32) -> serde_json::Value {
    serde_json::json!({"kind": "val", "step": step, "loss": loss, "objects": parts[0], "semantics": parts[1],
        "room": parts[2], "room_accuracy": room_accuracy})
}

/// A bar on stderr when asked for and stderr is a terminal (indicatif hides it otherwise).
pub(crate) fn progress_bar(len: usize, show: bool) -> indicatif::ProgressBar {
    if !show {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(len as u64);
    if let Ok(style) =
        indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} {msg} (eta {eta})")
    {
        bar.set_style(style.progress_chars("=> "));
    }
    bar
}

/// A copy of every variable's current value (a checkpoint in memory).
pub(crate) fn copy_vars(vars: &BTreeMap<String, Var>) -> Result<HashMap<String, Tensor>> {
    vars.iter().map(|(k, v)| Ok((k.clone(), v.as_tensor().copy()?))).collect()
}

/// The JSONL log: written to a temporary sibling and renamed into place when the run ends, so a log next to a
/// checkpoint always belongs to it. Each line is flushed, so a running job can be followed (`tail -f`).
pub(crate) struct Log {
    path: std::path::PathBuf,
    tmp: std::path::PathBuf,
    file: std::io::BufWriter<std::fs::File>,
}

impl Log {
    /// The run's [`LOG_FILE`] in `out` (created), or no log when the run writes nothing.
    pub(crate) fn in_dir(out: Option<&Path>) -> Result<Option<Self>> {
        let Some(dir) = out else { return Ok(None) };
        std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
        Self::new(&dir.join(LOG_FILE)).map(Some)
    }

    pub(crate) fn new(path: &Path) -> Result<Self> {
        let tmp = path.with_extension(format!("jsonl.tmp-{}", std::process::id()));
        let file = std::fs::File::create(&tmp).map_err(|e| io_err(&tmp, e))?;
        Ok(Self { path: path.to_path_buf(), tmp, file: std::io::BufWriter::new(file) })
    }

    pub(crate) fn line(&mut self, value: &serde_json::Value) -> Result<()> {
        writeln!(self.file, "{value}").and_then(|()| self.file.flush()).map_err(|e| io_err(&self.tmp, e))
    }

    pub(crate) fn finish(mut self) -> Result<()> {
        self.file.flush().map_err(|e| io_err(&self.tmp, e))?;
        std::fs::rename(&self.tmp, &self.path).map_err(|e| io_err(&self.path, e))
    }
}

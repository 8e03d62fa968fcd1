//! Training of the imagination models (TRAINING_SPEC §3): the structure generator (inpaint) and the room-type
//! model, on pairs from [`StructureBatches`], with AdamW, linear warm-up and decay, and the best checkpoint by
//! the validation loss on a fixed set of val_unseen pairs.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;
use std::time::Instant;

use candle_core::{DType, Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW, VarMap};
use sali_env::Split;
use sali_env::priors::RoomType;
use sali_env::semantics::NUM_CLASSES;
use sali_imagine::{
    ANGLE_BINS, AugmentConfig, DEPTH_SCALE_M, DIST_BINS, InpaintConfig, Inpainter, NmsConfig, RoomConfig,
    RoomTypeModel, WaypointConfig, WaypointModel, heatmap_to_waypoints, inpaint_loss, parameter_count, room_loss,
    trainable_vb, waypoint_loss,
};
use serde::{Deserialize, Serialize};

use crate::checkpoint::{Manifest, Provenance, save_tensors};
use crate::curves::{CURVES_FILE, Curves, write_curves};
use crate::error::{Result, TrainError};
use crate::imagine_data::{
    StructureBatch, StructureBatches, StructureDataConfig, WaypointBatch, WaypointBatches, WaypointDataConfig,
};
use crate::view_data::WorldViews;
use crate::view_training::{CHECKPOINT_FILE, Log, copy_vars, progress_bar, warmup_linear_decay};

/// Optimiser and learning-rate schedule of one imagination model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Schedule {
    /// Optimiser steps.
    pub steps: usize,
    /// Peak learning rate.
    pub lr: f64,
    /// Linear warm-up steps, then linear decay to `lr · final_lr_fraction`.
    pub warmup_steps: usize,
    /// Learning rate at the last step, as a fraction of `lr`.
    pub final_lr_fraction: f64,
    /// AdamW decoupled weight decay (candle decays every parameter).
    pub weight_decay: f64,
    /// Adam β₁, β₂.
    pub betas: [f64; 2],
}

impl Default for Schedule {
    fn default() -> Self {
        Self { steps: 300, lr: 1e-3, warmup_steps: 20, final_lr_fraction: 0.1, weight_decay: 1e-4, betas: [0.9, 0.999] }
    }
}

impl Schedule {
    /// Learning rate at step `s` (0-based).
    pub fn lr_at(&self, s: usize) -> f64 {
        warmup_linear_decay(self.lr, self.warmup_steps, self.steps, self.final_lr_fraction, s)
    }

    pub(crate) fn validate(&self, eval_every: usize, val_pairs: usize) -> Result<()> {
        if self.steps == 0 || eval_every == 0 || val_pairs == 0 {
            return Err(TrainError::Config("steps, eval_every and val_pairs must be positive".into()));
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return Err(TrainError::Config(format!("learning rate {} is not positive", self.lr)));
        }
        Ok(())
    }
}

/// A model config's panorama height must be its data's.
pub(crate) fn same_height(model: &str, model_height: usize, data_height: usize) -> Result<()> {
    if model_height != data_height {
        return Err(TrainError::Config(format!(
            "{model} model height {model_height} differs from the data height {data_height}"
        )));
    }
    Ok(())
}

/// A model reading or writing the world's semantics needs at least its classes.
pub(crate) fn enough_classes(model: &str, classes: usize) -> Result<()> {
    if classes < NUM_CLASSES {
        return Err(TrainError::Config(format!(
            "{model} model has {classes} classes; the world's semantics need {NUM_CLASSES}"
        )));
    }
    Ok(())
}

/// Everything an inpaint run depends on (written into the manifest).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InpaintTrainConfig {
    /// Model sizes (`model.height` must equal `data.height`).
    pub model: InpaintConfig,
    /// Pairs and augmentation.
    pub data: StructureDataConfig,
    /// λ of `λ·CE + (1 − λ)·L1` (the paper gives none).
    pub lambda: f64,
    /// Optimiser and schedule.
    pub schedule: Schedule,
    /// Validate (and keep the best checkpoint) every this many steps, and at the last.
    pub eval_every: usize,
    /// Validation pairs from the val_unseen houses (unaugmented, fixed).
    pub val_pairs: usize,
    /// Seed of initial weights, pairs, augmentation and noise.
    pub seed: u64,
}

impl Default for InpaintTrainConfig {
    fn default() -> Self {
        let data = StructureDataConfig::default();
        let model = InpaintConfig { classes: NUM_CLASSES, height: data.height, ..InpaintConfig::default() };
        // Steps sized so that `cargo xtask train imagine` trains all four models in about an hour on 2 cores.
        let schedule = Schedule { steps: 600, ..Schedule::default() };
        Self { model, data, lambda: 0.5, schedule, eval_every: 100, val_pairs: 16, seed: 0 }
    }
}

impl InpaintTrainConfig {
    /// A toy run for tests: a 16 × 32 panorama and a narrow two-level U-Net.
    pub fn tiny(steps: usize, seed: u64) -> Self {
        let data = StructureDataConfig { height: 16, batch: 2, ..StructureDataConfig::default() };
        let model = InpaintConfig {
            classes: NUM_CLASSES,
            height: 16,
            base_channels: 8,
            max_channels: 16,
            levels: 2,
            noise_channels: 1,
        };
        let schedule = Schedule { steps, lr: 1e-2, warmup_steps: 0, final_lr_fraction: 0.5, ..Schedule::default() };
        Self { model, data, schedule, eval_every: steps.max(1), val_pairs: 4, seed, ..Self::default() }
    }

    fn validate(&self) -> Result<()> {
        self.schedule.validate(self.eval_every, self.val_pairs)?;
        same_height("inpaint", self.model.height, self.data.height)?;
        enough_classes("inpaint", self.model.classes)?;
        if !(0.0..=1.0).contains(&self.lambda) {
            return Err(TrainError::Config(format!("lambda {} is not in [0, 1]", self.lambda)));
        }
        Ok(())
    }
}

/// Everything a room-type run depends on (written into the manifest).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RoomTrainConfig {
    /// Model sizes (`model.rooms` = the world's room types; `model.height` = `data.height`).
    pub model: RoomConfig,
    /// Pairs (only the targets are used: ground-truth semantics and depth at the target viewpoint).
    pub data: StructureDataConfig,
    /// Optimiser and schedule.
    pub schedule: Schedule,
    /// Validate every this many steps, and at the last.
    pub eval_every: usize,
    /// Validation pairs from the val_unseen houses (those standing in no room are skipped).
    pub val_pairs: usize,
    /// Seed of initial weights and pairs.
    pub seed: u64,
}

impl Default for RoomTrainConfig {
    fn default() -> Self {
        let data = StructureDataConfig {
            batch: 4,
            // The inputs are targets: only the shared roll matters.
            augment: AugmentConfig { max_column_band: 0.0, max_row_band: 0.0, drop_prob: 0.0, roll: true },
            ..StructureDataConfig::default()
        };
        let model = RoomConfig {
            classes: NUM_CLASSES,
            rooms: RoomType::ALL.len(),
            height: data.height,
            ..RoomConfig::default()
        };
        Self {
            model,
            data,
            schedule: Schedule { steps: 600, ..Schedule::default() },
            eval_every: 100,
            val_pairs: 32,
            seed: 0,
        }
    }
}

impl RoomTrainConfig {
    /// A toy run for tests.
    pub fn tiny(steps: usize, seed: u64) -> Self {
        let base = Self::default();
        let data = StructureDataConfig { height: 16, batch: 8, ..base.data.clone() };
        let model = RoomConfig { height: 16, ..RoomConfig::tiny(RoomType::ALL.len()) };
        let model = RoomConfig { classes: NUM_CLASSES, ..model };
        let schedule = Schedule { steps, lr: 1e-2, warmup_steps: 0, final_lr_fraction: 0.5, ..Schedule::default() };
        Self { model, data, schedule, eval_every: steps.max(1), val_pairs: 8, seed }
    }

    fn validate(&self) -> Result<()> {
        self.schedule.validate(self.eval_every, self.val_pairs)?;
        same_height("room", self.model.height, self.data.height)?;
        if self.model.classes < NUM_CLASSES || self.model.rooms != RoomType::ALL.len() {
            return Err(TrainError::Config(format!(
                "room model has {} classes and {} rooms; the world has {NUM_CLASSES} and {}",
                self.model.classes,
                self.model.rooms,
                RoomType::ALL.len()
            )));
        }
        Ok(())
    }
}

/// One logged training step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImagineStep {
    /// Step (1-based).
    pub step: usize,
    /// Learning rate used.
    pub lr: f64,
    /// Total loss of the batch.
    pub loss: f32,
    /// Its terms by name.
    pub parts: BTreeMap<String, f32>,
}

/// What an imagination-model run produced.
#[derive(Debug, Clone)]
pub struct ImagineReport {
    /// `inpaint` or `room-type`.
    pub model: String,
    /// Every training step that updated the weights.
    pub steps: Vec<ImagineStep>,
    /// `(step, validation loss)` at each validation (step 0 = the initial weights).
    pub validation: Vec<(usize, f32)>,
    /// The best validation loss and its step.
    pub best: (usize, f32),
    /// Validation metrics at the best step.
    pub best_metrics: BTreeMap<String, f64>,
    /// Scalar parameters.
    pub parameters: usize,
    /// The weights at the best step, by key.
    pub best_weights: HashMap<String, Tensor>,
    /// Mean wall time of a training step (data, forward, backward, update), validations excluded.
    pub seconds_per_step: f64,
}

/// A training step's loss and its named terms; `None` when the batch has nothing to learn from.
type StepLoss = Option<(Tensor, Vec<(&'static str, Tensor)>)>;

/// What [`fit`] optimises and what it keeps.
pub(crate) struct FitVars<'a> {
    /// Every variable here is stepped by AdamW on the returned loss.
    pub optimise: &'a VarMap,
    /// The weights validated, snapshotted at the best step and saved (the same map, or an EMA of it).
    pub keep: &'a VarMap,
}

/// The shared loop: AdamW over every variable of `vars.optimise`, `after_step` after each update (an EMA, a
/// second optimiser's bookkeeping), validation at step 0, every `eval_every` steps and at the end; the best
/// `vars.keep` written atomically.
#[allow(clippy::too_many_arguments)]
pub(crate) fn fit(
    model: &'static str,
    vars: FitVars<'_>,
    schedule: &Schedule,
    eval_every: usize,
    seed: u64,
    config: &impl Serialize,
    provenance: &Provenance,
    out: Option<&Path>,
    progress: bool,
    mut train: impl FnMut(usize) -> Result<StepLoss>,
    mut after_step: impl FnMut(usize) -> Result<()>,
    mut validate: impl FnMut() -> Result<(f32, BTreeMap<String, f64>)>,
) -> Result<ImagineReport> {
    // Sorted by key, so the optimiser's parameter order is fixed.
    let sorted_vars = |m: &VarMap| -> BTreeMap<String, candle_core::Var> {
        m.data().lock().unwrap_or_else(|p| p.into_inner()).clone().into_iter().collect()
    };
    let sorted = sorted_vars(vars.optimise);
    let kept = sorted_vars(vars.keep);
    let params = ParamsAdamW {
        lr: schedule.lr_at(0),
        beta1: schedule.betas[0],
        beta2: schedule.betas[1],
        weight_decay: schedule.weight_decay,
        ..ParamsAdamW::default()
    };
    let mut opt = AdamW::new(sorted.values().cloned().collect(), params)?;
    let snapshot = || copy_vars(&kept);
    let mut log = Log::in_dir(out)?;
    let val_line = |step: usize, loss: f32, metrics: &BTreeMap<String, f64>| {
        let mut v = serde_json::json!({"kind": "val", "step": step, "loss": loss});
        for (k, m) in metrics {
            v[k] = serde_json::json!(m);
        }
        v
    };
    let bar = progress_bar(schedule.steps, progress);
    let (v0, m0) = validate()?;
    if let Some(log) = &mut log {
        log.line(&val_line(0, v0, &m0))?;
    }
    let mut validation = vec![(0, v0)];
    let mut best = (0usize, v0, m0, snapshot()?);
    let mut steps = Vec::with_capacity(schedule.steps);
    let mut train_seconds = 0.0;
    for s in 0..schedule.steps {
        let start = Instant::now();
        let lr = schedule.lr_at(s);
        opt.set_learning_rate(lr);
        if let Some((total, terms)) = train(s)? {
            let loss = total.to_scalar::<f32>()?;
            if !loss.is_finite() {
                return Err(TrainError::NonFinite { step: s + 1, value: loss });
            }
            opt.backward_step(&total)?;
            after_step(s)?;
            let parts =
                terms.iter().map(|(k, t)| Ok(((*k).to_owned(), t.to_scalar::<f32>()?))).collect::<Result<_>>()?;
            let rec = ImagineStep { step: s + 1, lr, loss, parts };
            if let Some(log) = &mut log {
                let mut v = serde_json::json!({"kind": "train", "step": rec.step, "lr": lr, "loss": loss});
                for (k, p) in &rec.parts {
                    v[k] = serde_json::json!(p);
                }
                log.line(&v)?;
            }
            bar.set_message(format!("loss {loss:.4}"));
            steps.push(rec);
        }
        train_seconds += start.elapsed().as_secs_f64();
        bar.inc(1);
        if (s + 1) % eval_every == 0 || s + 1 == schedule.steps {
            let (v, m) = validate()?;
            if let Some(log) = &mut log {
                log.line(&val_line(s + 1, v, &m))?;
            }
            validation.push((s + 1, v));
            if v < best.1 {
                best = (s + 1, v, m, snapshot()?);
            }
        }
    }
    bar.finish_and_clear();
    let report = ImagineReport {
        model: model.to_owned(),
        steps,
        validation,
        best: (best.0, best.1),
        best_metrics: best.2,
        parameters: parameter_count(vars.keep),
        best_weights: best.3,
        seconds_per_step: train_seconds / schedule.steps as f64,
    };
    if let Some(dir) = out {
        save_tensors(&report.best_weights, &dir.join(CHECKPOINT_FILE))?;
        let mut metrics: BTreeMap<String, f64> =
            report.best_metrics.iter().map(|(k, v)| (format!("best_val_{k}"), *v)).collect();
        metrics.insert("best_step".into(), report.best.0 as f64);
        metrics.insert("best_val_loss".into(), f64::from(report.best.1));
        metrics.insert("initial_val_loss".into(), f64::from(v0));
        metrics.insert("last_train_loss".into(), report.steps.last().map_or(f64::NAN, |r| f64::from(r.loss)));
        metrics.insert("parameters".into(), report.parameters as f64);
        Manifest::write_run(dir, model, seed, config, provenance, metrics, CHECKPOINT_FILE)?;
        let train: Vec<(f64, f64)> = report.steps.iter().map(|r| (r.step as f64, f64::from(r.loss))).collect();
        let validation: Vec<(f64, f64)> = report.validation.iter().map(|&(s, v)| (s as f64, f64::from(v))).collect();
        let curves = Curves {
            title: model,
            train_label: "training loss",
            train: &train,
            validation_label: "validation loss",
            validation: &validation,
        };
        write_curves(&dir.join(CURVES_FILE), &curves)?;
        if let Some(log) = log {
            log.finish()?;
        }
    }
    Ok(report)
}

/// Validation losses and metrics of the inpaint model over fixed batches: the loss and its terms, semantic
/// accuracy and depth MAE (metres, over target pixels with a return), over all pixels and over the holes (pixels
/// the history did not reach).
fn evaluate_inpaint(
    model: &Inpainter,
    batches: &[StructureBatch],
    lambda: f64,
) -> Result<(f32, BTreeMap<String, f64>)> {
    let (mut total, mut ce, mut l1, mut pairs) = (0.0f64, 0.0f64, 0.0f64, 0usize);
    // [all, holes]: correct pixels, pixels, |depth error| sum, depth pixels.
    let mut acc = [[0.0f64; 4]; 2];
    for b in batches {
        let out = model.forward(&b.input)?;
        let l = inpaint_loss(&out, &b.target_semantics, &b.target_depth, lambda)?;
        let n = b.len() as f64;
        total += f64::from(l.total.to_scalar::<f32>()?) * n;
        ce += f64::from(l.cross_entropy.to_scalar::<f32>()?) * n;
        l1 += f64::from(l.depth_l1.to_scalar::<f32>()?) * n;
        pairs += b.len();
        let pred: Vec<u32> = out.logits.argmax(1)?.flatten_all()?.to_vec1()?;
        let truth: Vec<u32> = b.target_semantics.flatten_all()?.to_dtype(DType::U32)?.to_vec1()?;
        let depth: Vec<f32> = out.depth.flatten_all()?.to_vec1()?;
        let depth_true: Vec<f32> = b.target_depth.flatten_all()?.to_vec1()?;
        let per = pred.len() / b.len().max(1);
        for (i, ((&p, &t), (&d, &dt))) in pred.iter().zip(&truth).zip(depth.iter().zip(&depth_true)).enumerate() {
            let hole = !b.pairs[i / per].input.valid[i % per];
            for (k, a) in acc.iter_mut().enumerate() {
                if k == 1 && !hole {
                    continue;
                }
                a[0] += f64::from(u8::from(p == t));
                a[1] += 1.0;
                if dt > 0.0 {
                    a[2] += f64::from((d - dt).abs() * DEPTH_SCALE_M);
                    a[3] += 1.0;
                }
            }
        }
    }
    let p = pairs.max(1) as f64;
    let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { f64::NAN };
    let metrics = BTreeMap::from([
        ("cross_entropy".to_owned(), ce / p),
        ("depth_l1".to_owned(), l1 / p),
        ("sem_acc".to_owned(), ratio(acc[0][0], acc[0][1])),
        ("depth_mae_m".to_owned(), ratio(acc[0][2], acc[0][3])),
        ("hole_sem_acc".to_owned(), ratio(acc[1][0], acc[1][1])),
        ("hole_depth_mae_m".to_owned(), ratio(acc[1][2], acc[1][3])),
        ("hole_fraction".to_owned(), ratio(acc[1][1], acc[0][1])),
    ]);
    Ok(((total / p) as f32, metrics))
}

/// The projection baseline of DESIGN §4.5 on fixed batches: the guidance alone, holes filled from the nearest
/// valid pixel; the same metrics as [`evaluate_inpaint`]'s, prefixed `baseline_`.
fn projection_baseline(batches: &[StructureBatch]) -> Result<BTreeMap<String, f64>> {
    let mut acc = [[0.0f64; 4]; 2];
    for b in batches {
        for p in b.pairs.iter() {
            let (g, t) = (&p.input, &p.target);
            if !g.valid.iter().any(|&v| v) {
                continue;
            }
            let sem = sali_imagine::quality::fill_holes_nearest(&g.semantics, &g.valid, g.height, 1)?;
            let depth = sali_imagine::quality::fill_holes_nearest(&g.depth_m, &g.valid, g.height, 1)?;
            for i in 0..sem.len() {
                let dt = t.depth_m[i];
                for (k, a) in acc.iter_mut().enumerate() {
                    if k == 1 && g.valid[i] {
                        continue;
                    }
                    a[0] += f64::from(u8::from(sem[i] == t.semantics[i]));
                    a[1] += 1.0;
                    if dt > 0.0 && dt < DEPTH_SCALE_M {
                        a[2] += f64::from((depth[i].min(DEPTH_SCALE_M) - dt).abs());
                        a[3] += 1.0;
                    }
                }
            }
        }
    }
    let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { f64::NAN };
    Ok(BTreeMap::from([
        ("baseline_sem_acc".to_owned(), ratio(acc[0][0], acc[0][1])),
        ("baseline_depth_mae_m".to_owned(), ratio(acc[0][2], acc[0][3])),
        ("baseline_hole_sem_acc".to_owned(), ratio(acc[1][0], acc[1][1])),
        ("baseline_hole_depth_mae_m".to_owned(), ratio(acc[1][2], acc[1][3])),
    ]))
}

/// Train the structure generator on `world`'s training houses, validating on its val_unseen houses.
///
/// With `out`, writes there (each atomically) the best checkpoint [`CHECKPOINT_FILE`] (the `Inpainter` keys),
/// [`MANIFEST_FILE`](crate::MANIFEST_FILE) and the log [`LOG_FILE`](crate::LOG_FILE). Same seed and thread count ⇒ same losses.
pub fn train_inpaint(
    world: &WorldViews,
    cfg: &InpaintTrainConfig,
    provenance: &Provenance,
    out: Option<&Path>,
    progress: bool,
) -> Result<ImagineReport> {
    cfg.validate()?;
    let device = Device::Cpu;
    let train = StructureBatches::new(world, Split::Train, cfg.data.clone(), cfg.seed)?;
    let val = StructureBatches::new(world, Split::ValUnseen, cfg.data.clone(), cfg.seed)?;
    let val_set = val.fixed_set(cfg.val_pairs, 4, &cfg.model, &device)?;
    let baseline = projection_baseline(&val_set)?;
    let varmap = VarMap::new();
    let model = Inpainter::load(trainable_vb(&varmap, cfg.seed, &device), &cfg.model)?;
    let lambda = cfg.lambda;
    fit(
        "inpaint",
        FitVars { optimise: &varmap, keep: &varmap },
        &cfg.schedule,
        cfg.eval_every,
        cfg.seed,
        cfg,
        provenance,
        out,
        progress,
        |s| {
            let b = train.batch(s as u64, &cfg.model, &device)?;
            let l = inpaint_loss(&model.forward(&b.input)?, &b.target_semantics, &b.target_depth, lambda)?;
            Ok(Some((l.total, vec![("cross_entropy", l.cross_entropy), ("depth_l1", l.depth_l1)])))
        },
        |_| Ok(()),
        || {
            let (loss, mut metrics) = evaluate_inpaint(&model, &val_set, lambda)?;
            metrics.extend(baseline.iter().map(|(k, v)| (k.clone(), *v)));
            Ok((loss, metrics))
        },
    )
}

/// The labelled rows of a batch as the room model's inputs and labels; `None` when no target stands in a room.
fn room_rows(b: &StructureBatch) -> Result<Option<(Tensor, Tensor, Vec<usize>)>> {
    let rows: Vec<u32> = (0..b.len() as u32).filter(|&i| b.pairs[i as usize].room.is_some()).collect();
    if rows.is_empty() {
        return Ok(None);
    }
    let labels = rows.iter().filter_map(|&i| b.pairs[i as usize].room).collect();
    let idx = Tensor::new(rows.as_slice(), b.target_one_hot.device())?;
    Ok(Some((b.target_one_hot.index_select(&idx, 0)?, b.target_depth.index_select(&idx, 0)?, labels)))
}

fn evaluate_room(model: &RoomTypeModel, batches: &[StructureBatch]) -> Result<(f32, BTreeMap<String, f64>)> {
    let (mut total, mut correct, mut n) = (0.0f64, 0usize, 0usize);
    for b in batches {
        let Some((sem, depth, labels)) = room_rows(b)? else { continue };
        let logits = model.forward(&sem, &depth)?;
        total += f64::from(room_loss(&logits, &labels)?.to_scalar::<f32>()?) * labels.len() as f64;
        let pred: Vec<u32> = logits.argmax(1)?.to_vec1()?;
        correct += pred.iter().zip(&labels).filter(|&(&p, &l)| p as usize == l).count();
        n += labels.len();
    }
    if n == 0 {
        return Err(TrainError::Config("room-type validation: no validation target stands in a room".into()));
    }
    let metrics =
        BTreeMap::from([("room_accuracy".to_owned(), correct as f64 / n as f64), ("labelled".to_owned(), n as f64)]);
    Ok(((total / n as f64) as f32, metrics))
}

/// Train the room-type model on the ground-truth semantics (one-hot) and depth of target panoramas of the
/// training houses, labelled by the room containing the viewpoint; validation on val_unseen. Outputs as
/// [`train_inpaint`]'s.
pub fn train_room_type(
    world: &WorldViews,
    cfg: &RoomTrainConfig,
    provenance: &Provenance,
    out: Option<&Path>,
    progress: bool,
) -> Result<ImagineReport> {
    cfg.validate()?;
    let device = Device::Cpu;
    // The batches only need the target tensors; an inpaint config of the same height and classes builds them.
    let shape =
        InpaintConfig { classes: cfg.model.classes, height: cfg.data.height, levels: 0, ..InpaintConfig::default() };
    let train = StructureBatches::new(world, Split::Train, cfg.data.clone(), cfg.seed)?;
    let val = StructureBatches::new(world, Split::ValUnseen, cfg.data.clone(), cfg.seed)?;
    let val_set = val.fixed_set(cfg.val_pairs, 8, &shape, &device)?;
    let varmap = VarMap::new();
    let model = RoomTypeModel::load(trainable_vb(&varmap, cfg.seed, &device), &cfg.model)?;
    fit(
        "room-type",
        FitVars { optimise: &varmap, keep: &varmap },
        &cfg.schedule,
        cfg.eval_every,
        cfg.seed,
        cfg,
        provenance,
        out,
        progress,
        |s| {
            let b = train.batch(s as u64, &shape, &device)?;
            let Some((sem, depth, labels)) = room_rows(&b)? else { return Ok(None) };
            let loss = room_loss(&model.forward(&sem, &depth)?, &labels)?;
            Ok(Some((loss.clone(), vec![("room", loss)])))
        },
        |_| Ok(()),
        || evaluate_room(&model, &val_set),
    )
}

/// Everything a waypoint-model run depends on (written into the manifest).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WaypointTrainConfig {
    /// Model sizes (`model.height` = `data.height`).
    pub model: WaypointConfig,
    /// Viewpoints per batch and panorama size.
    pub data: WaypointDataConfig,
    /// Optimiser and schedule. Gradients are zeroed every step (TRAINING_SPEC §6 option (b)), so the learning
    /// rate is far above CWP's 1e-6.
    pub schedule: Schedule,
    /// Validate every this many steps, and at the last.
    pub eval_every: usize,
    /// Validation viewpoints from the val_unseen houses.
    pub val_viewpoints: usize,
    /// NMS of the validation metrics (CWP's).
    pub nms: NmsConfig,
    /// Seed of initial weights and batches.
    pub seed: u64,
}

impl Default for WaypointTrainConfig {
    fn default() -> Self {
        let data = WaypointDataConfig::default();
        let model = WaypointConfig { height: data.height, ..WaypointConfig::default() };
        Self {
            model,
            data,
            schedule: Schedule { steps: 1000, ..Schedule::default() },
            eval_every: 100,
            val_viewpoints: 32,
            nms: NmsConfig::default(),
            seed: 0,
        }
    }
}

impl WaypointTrainConfig {
    /// A toy run for tests.
    pub fn tiny(steps: usize, seed: u64) -> Self {
        let data = WaypointDataConfig { height: 16, batch: 4 };
        let schedule = Schedule { steps, lr: 1e-2, warmup_steps: 0, final_lr_fraction: 0.5, ..Schedule::default() };
        Self {
            model: WaypointConfig::tiny(),
            data,
            schedule,
            eval_every: steps.max(1),
            val_viewpoints: 8,
            seed,
            ..Self::default()
        }
    }

    fn validate(&self) -> Result<()> {
        self.schedule.validate(self.eval_every, self.val_viewpoints)?;
        same_height("waypoint", self.model.height, self.data.height)?;
        Ok(())
    }
}

fn evaluate_waypoints(
    model: &WaypointModel,
    batches: &[WaypointBatch],
    nms: &NmsConfig,
) -> Result<(f32, BTreeMap<String, f64>)> {
    let (mut total, mut n) = (0.0f64, 0usize);
    let (mut count_diff, mut chamfer, mut hausdorff, mut scored) = (0.0f64, 0.0f64, 0.0f64, 0usize);
    for b in batches {
        let logits = model.forward(&b.rgbd)?;
        total += f64::from(waypoint_loss(&logits, &b.target)?.to_scalar::<f32>()?) * b.samples.len() as f64;
        n += b.samples.len();
        let flat: Vec<f32> = logits.flatten_all()?.to_vec1()?;
        let cells = ANGLE_BINS * DIST_BINS;
        for (i, s) in b.samples.iter().enumerate() {
            let pred: Vec<(f64, f64)> = heatmap_to_waypoints(&flat[i * cells..(i + 1) * cells], nms)?
                .iter()
                .map(|w| (w.heading_rad, w.distance_m))
                .collect();
            if pred.is_empty() {
                continue;
            }
            let sc = sali_imagine::quality::waypoint_scores(&pred, &s.waypoints)?;
            count_diff += sc.count_diff;
            chamfer += sc.chamfer_m;
            hausdorff += sc.hausdorff_m;
            scored += 1;
        }
    }
    let m = scored.max(1) as f64;
    let metrics = BTreeMap::from([
        ("count_diff".to_owned(), count_diff / m),
        ("chamfer_m".to_owned(), chamfer / m),
        ("hausdorff_m".to_owned(), hausdorff / m),
        ("scored".to_owned(), scored as f64),
    ]);
    Ok(((total / n.max(1) as f64) as f32, metrics))
}

/// Train the waypoint model on the RGB-D panoramas of the training houses' viewpoints against CWP's target
/// heatmaps of their graph neighbours (raw-logit MSE), validating on val_unseen (loss, and CWP's count
/// difference, Chamfer and Hausdorff distances after NMS). Outputs as [`train_inpaint`]'s. The best checkpoint
/// is chosen by the validation loss, not by CWP's `avg_wayscore`.
pub fn train_waypoint(
    world: &WorldViews,
    cfg: &WaypointTrainConfig,
    provenance: &Provenance,
    out: Option<&Path>,
    progress: bool,
) -> Result<ImagineReport> {
    cfg.validate()?;
    let device = Device::Cpu;
    let train = WaypointBatches::new(world, Split::Train, cfg.data.clone(), cfg.seed)?;
    let val = WaypointBatches::new(world, Split::ValUnseen, cfg.data.clone(), cfg.seed)?;
    let val_set = val.fixed_set(cfg.val_viewpoints, 8, &device)?;
    let varmap = VarMap::new();
    let model = WaypointModel::load(trainable_vb(&varmap, cfg.seed, &device), &cfg.model)?;
    fit(
        "waypoint",
        FitVars { optimise: &varmap, keep: &varmap },
        &cfg.schedule,
        cfg.eval_every,
        cfg.seed,
        cfg,
        provenance,
        out,
        progress,
        |s| {
            let b = train.batch(s as u64, &device)?;
            let loss = waypoint_loss(&model.forward(&b.rgbd)?, &b.target)?;
            Ok(Some((loss.clone(), vec![("heatmap_mse", loss)])))
        },
        |_| Ok(()),
        || evaluate_waypoints(&model, &val_set, &cfg.nms),
    )
}

//! `cargo xtask train <model>`: train a model from seeds on a procedural world and write its weights directory
//! (safetensors + `manifest.json` + `train_log.jsonl`). The loops live in `sali-train`.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use anyhow::Context;
use sali_agent::TaskKind;
use sali_train::{
    CURVES_FILE, Curves, IMAGINE_MODELS, ImagineReport, InpaintTrainConfig, LOG_FILE, LogKeys, PolicyFinetuneConfig,
    PolicyFinetuneInputs, PolicyPretrainConfig, PolicyPretrainInputs, Provenance, RoomTrainConfig, SpadeTrainConfig,
    ViewTrainConfig, WaypointTrainConfig, WorldViews, finetune_policy, load_pretrained, pretrain_policy,
    read_log_curves, train_inpaint, train_room_type, train_spade, train_view_encoder, train_waypoint, write_curves,
};

/// Flags of `train`.
#[derive(Debug, Clone, clap::Args)]
pub struct TrainArgs {
    /// The model to train.
    #[command(subcommand)]
    pub model: TrainModel,
}

/// Trainable models.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum TrainModel {
    /// The view encoder (CNN over a view's RGB + depth), on objects in view, semantic histogram and room type.
    ViewEncoder(ViewEncoderArgs),
    /// The imagination structure generator (inpaint): guidance from K = 2 history frames → semantics + depth.
    Inpaint(ImagineArgs),
    /// The imagination room-type model: ground-truth semantics + depth of a panorama → the room it stands in.
    RoomType(ImagineArgs),
    /// The CWP-style waypoint model: RGB-D panorama → 120 × 12 heatmap of the graph neighbours.
    Waypoint(ImagineArgs),
    /// The SPADE image generator (against a PatchGAN; EMA kept): structure + guide RGB → RGB.
    Spade(ImagineArgs),
    /// All four imagination models in turn (inpaint, room-type, spade, waypoint) with their default steps,
    /// into `fixtures/weights/imagine/<model>`: the committed imagination weights.
    Imagine(ImagineAllArgs),
    /// DUET's policy pre-training (MLM, MRC, SAP; OG too for REVERIE) on a world's annotated paths and features.
    PolicyPretrain(PolicyPretrainArgs),
    /// DUET's fine-tuning (DAgger: teacher + sampled rollouts with the SPL expert), from a pre-training run.
    Policy(PolicyArgs),
    /// SALI fine-tuning with imagination in the loop, from a reality-only policy (imagination heads, map and text
    /// encoders trained; `--iterations 0` writes the starting point).
    Sali(SaliArgs),
}

/// Flags of `train sali`.
#[derive(Debug, Clone, clap::Args)]
pub struct SaliArgs {
    /// World directory (from `cargo xtask gen-world`): trains on its train split.
    #[arg(long)]
    pub world: PathBuf,
    /// The world's feature file (`cargo xtask features`; made with `--view-encoder`).
    #[arg(long)]
    pub features: PathBuf,
    /// The reality-only policy to start from (or a SALI run to continue).
    #[arg(long, default_value = "fixtures/weights/policy-r2r")]
    pub init: PathBuf,
    /// Iterations (each: a teacher-forced rollout, plus a sampled one with `--sample-weight`, one optimiser step).
    #[arg(long, default_value_t = 150)]
    pub iterations: usize,
    /// Constant learning rate.
    #[arg(long, default_value_t = 1e-4)]
    pub lr: f64,
    /// Episodes per rollout.
    #[arg(long, default_value_t = 8)]
    pub batch: usize,
    /// Weight of a sampled (DAgger) rollout per iteration; 0 = teacher forcing only (imagination is then cached
    /// per training path).
    #[arg(long, default_value_t = 0.0)]
    pub sample_weight: f64,
    /// Train on the episodes of this many training paths spread evenly over the split (0 = all).
    #[arg(long, default_value_t = 40)]
    pub train_paths: usize,
    /// Seed of minibatch order, sampling, dropout and imagination's noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output directory; default `fixtures/weights/sali-r2r`.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Validate (the agent with imagination, argmax) every this many iterations.
    #[arg(long, default_value_t = 50)]
    pub eval_every: usize,
    /// Stop after this many minutes of training, validating there.
    #[arg(long)]
    pub minutes: Option<f64>,
    /// The split whose SR + SPL picks the best checkpoint.
    #[arg(long, default_value = "val_unseen")]
    pub val_split: String,
    /// Validation episodes, spread evenly over the split.
    #[arg(long, default_value_t = 24)]
    pub val_episodes: usize,
    /// The tokenizer's vocabulary.
    #[arg(long, default_value = "fixtures/vocab.txt")]
    pub vocab: PathBuf,
    #[command(flatten)]
    pub imagination: crate::imagination::ImaginationFlags,
}

/// Flags of `train policy`.
#[derive(Debug, Clone, clap::Args)]
pub struct PolicyArgs {
    /// World directory (from `cargo xtask gen-world`): trains on its train split.
    #[arg(long)]
    pub world: PathBuf,
    /// The world's feature file (`cargo xtask features`).
    #[arg(long)]
    pub features: PathBuf,
    /// R2R or REVERIE.
    #[arg(long, value_enum)]
    pub task: PolicyTask,
    /// A pre-training run's directory (`cargo xtask train policy-pretrain --out DIR`); without it the policy
    /// starts from a seeded random init of the same sizes.
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// Iterations (each: a teacher and a sampled rollout, one optimiser step).
    #[arg(long, default_value_t = 1000)]
    pub iterations: usize,
    /// Constant learning rate.
    #[arg(long, default_value_t = 1e-4)]
    pub lr: f64,
    /// Episodes per rollout.
    #[arg(long, default_value_t = 8)]
    pub batch: usize,
    /// Seed of minibatch order, sampling and dropout.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output directory (`weights.safetensors`, `config.json`, `vocab.txt`, `manifest.json`,
    /// `train_log.jsonl`); default `fixtures/weights/policy-<task>`.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Validate (the agent, argmax) every this many iterations.
    #[arg(long, default_value_t = 100)]
    pub eval_every: usize,
    /// Stop after this many minutes of training (validations included), validating there; the manifest records
    /// the iterations run.
    #[arg(long)]
    pub minutes: Option<f64>,
    /// The split whose SR + SPL picks the best checkpoint.
    #[arg(long, default_value = "val_unseen")]
    pub val_split: String,
    /// Validation episodes, spread evenly over the split (0 = all).
    #[arg(long, default_value_t = 200)]
    pub val_episodes: usize,
    /// Splits the best checkpoint is scored on in full at the end.
    #[arg(long, default_value = "val_unseen,test", value_delimiter = ',')]
    pub report: Vec<String>,
    /// The tokenizer's vocabulary.
    #[arg(long, default_value = "fixtures/vocab.txt")]
    pub vocab: PathBuf,
}

/// Flags of `train imagine`.
#[derive(Debug, Clone, clap::Args)]
pub struct ImagineAllArgs {
    /// World directory (from `cargo xtask gen-world`): trains on its train houses, validates on val_unseen.
    #[arg(long)]
    pub world: PathBuf,
    /// Seed of every model's initial weights, pairs, augmentation and noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Parent of the four output directories.
    #[arg(long, default_value = "fixtures/weights/imagine")]
    pub out: PathBuf,
    /// Train only these models (comma-separated: inpaint, room-type, spade, waypoint).
    #[arg(long, value_delimiter = ',', default_value = "inpaint,room-type,spade,waypoint")]
    pub models: Vec<String>,
}

/// Flags of `train inpaint`, `train room-type`, `train spade` and `train waypoint`.
#[derive(Debug, Clone, clap::Args)]
pub struct ImagineArgs {
    /// World directory (from `cargo xtask gen-world`): trains on its train houses, validates on val_unseen.
    #[arg(long)]
    pub world: PathBuf,
    /// Optimiser steps (default: the model's training config, sized for `train imagine`).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Seed of initial weights, pairs, augmentation and noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output directory (`model.safetensors`, `manifest.json`, `train_log.jsonl`); default
    /// `fixtures/weights/imagine/<model>`.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Validate every this many steps (default: the model's training config).
    #[arg(long)]
    pub eval_every: Option<usize>,
    /// Pairs per batch (default: the model's training config).
    #[arg(long)]
    pub batch: Option<usize>,
    /// Panorama height H of pairs and model (width 2H; default 64, the imagination tree's size).
    #[arg(long)]
    pub height: Option<usize>,
}

/// The dataset a policy trains on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PolicyTask {
    /// R2R (MLM, MRC, SAP).
    R2r,
    /// REVERIE (MLM, MRC, SAP, OG).
    Reverie,
}

/// Flags of `train policy-pretrain`.
#[derive(Debug, Clone, clap::Args)]
pub struct PolicyPretrainArgs {
    /// World directory (from `cargo xtask gen-world`): trains on its train split.
    #[arg(long)]
    pub world: PathBuf,
    /// The world's feature file (`cargo xtask features`), with view semantics (the MRC target).
    #[arg(long)]
    pub features: PathBuf,
    /// R2R or REVERIE.
    #[arg(long, value_enum)]
    pub task: PolicyTask,
    /// Optimiser steps (10 % of them warm-up).
    #[arg(long, default_value_t = 3000)]
    pub steps: usize,
    /// Seed of initial weights, task draws and batches.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output directory (`model.safetensors`, `manifest.json`, `train_log.jsonl`); default
    /// `fixtures/weights/policy-pretrain-<task>`.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Validate (SAP accuracy) every this many steps.
    #[arg(long, default_value_t = 250)]
    pub eval_every: usize,
    /// Samples per batch (default: the small config's 16).
    #[arg(long)]
    pub batch: Option<usize>,
    /// Peak learning rate after warm-up (default: the small config's 3e-4).
    #[arg(long)]
    pub lr: Option<f64>,
    /// Hidden width of the model (default: the small config's 64); heads = width / 16, FFN = 4 × width.
    #[arg(long, conflicts_with = "init")]
    pub hidden: Option<usize>,
    /// Continue from this pre-training run's checkpoint (its manifest's model config is used).
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// The tasks and their mix ratios, `name[:ratio]` (ratio 1 when omitted), e.g. `sap` or `mlm,mrc:0.5,sap:2`
    /// (default: every task of the task kind, ratio 1 each, as DUET).
    #[arg(long, value_delimiter = ',', value_parser = parse_task_ratio)]
    pub tasks: Option<Vec<(String, f64)>>,
    /// The split whose SAP accuracy picks the best checkpoint.
    #[arg(long, default_value = "val_unseen")]
    pub val_split: String,
    /// The tokenizer's vocabulary.
    #[arg(long, default_value = "fixtures/vocab.txt")]
    pub vocab: PathBuf,
}

/// Flags of `train view-encoder`.
#[derive(Debug, Clone, clap::Args)]
pub struct ViewEncoderArgs {
    /// World directory (from `cargo xtask gen-world`): trains on its train houses, validates on val_unseen.
    #[arg(long)]
    pub world: PathBuf,
    /// Optimiser steps.
    #[arg(long, default_value_t = 2000)]
    pub steps: usize,
    /// Seed of initial weights and batches.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output directory (`model.safetensors`, `manifest.json`, `train_log.jsonl`).
    #[arg(long, default_value = "fixtures/weights/view-encoder")]
    pub out: PathBuf,
    /// Validate every this many steps.
    #[arg(long, default_value_t = 100)]
    pub eval_every: usize,
}

/// `git rev-parse HEAD`, `-dirty` when the tree has changes; `unknown` outside a checkout.
pub(crate) fn commit() -> String {
    let git = |args: &[&str]| {
        std::process::Command::new("git")
            .args(args)
            .current_dir(crate::project_root())
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
    };
    match git(&["rev-parse", "HEAD"]) {
        Some(head) => {
            let dirty = git(&["status", "--porcelain", "--untracked-files=no"]).is_some_and(|s| !s.is_empty());
            if dirty { format!("{head}-dirty") } else { head }
        }
        None => "unknown".into(),
    }
}

/// The command line as typed (for manifests).
pub(crate) fn command_line() -> String {
    let args: Vec<String> = std::env::args().skip(1).collect();
    format!("cargo xtask {}", args.join(" "))
}

pub fn run(args: &TrainArgs) -> anyhow::Result<()> {
    match &args.model {
        TrainModel::ViewEncoder(a) => view_encoder(a),
        TrainModel::Inpaint(a) => imagine("inpaint", a),
        TrainModel::RoomType(a) => imagine("room-type", a),
        TrainModel::Waypoint(a) => imagine("waypoint", a),
        TrainModel::Spade(a) => imagine("spade", a),
        TrainModel::Imagine(a) => {
            for model in &a.models {
                if !IMAGINE_MODELS.contains(&model.as_str()) {
                    anyhow::bail!("unknown imagination model {model:?} (expected one of {IMAGINE_MODELS:?})");
                }
            }
            for model in &a.models {
                let args = ImagineArgs {
                    world: a.world.clone(),
                    steps: None,
                    seed: a.seed,
                    out: Some(a.out.join(model)),
                    eval_every: None,
                    batch: None,
                    height: None,
                };
                imagine(model, &args)?;
            }
            Ok(())
        }
        TrainModel::PolicyPretrain(a) => policy_pretrain(a),
        TrainModel::Policy(a) => policy(a),
        TrainModel::Sali(a) => sali(a),
    }
}

/// Flags of `curves`.
#[derive(Debug, Clone, clap::Args)]
pub struct CurvesArgs {
    /// A training run's directory (holding `train_log.jsonl`); the picture is written there as `curves.png`.
    #[arg(long)]
    pub run: PathBuf,
    /// Title (default: the directory's name).
    #[arg(long)]
    pub title: Option<String>,
    /// The log's step key (fine-tuning logs `iteration`).
    #[arg(long, default_value = "step")]
    pub x: String,
    /// The training lines' value to draw (fine-tuning: `teacher_loss` or `sample_loss`).
    #[arg(long, default_value = "loss")]
    pub train: String,
    /// The validation lines' value to draw (pre-training: `sap_accuracy`; fine-tuning: `sr`).
    #[arg(long, default_value = "loss")]
    pub val: String,
}

pub fn curves(args: &CurvesArgs) -> anyhow::Result<()> {
    let keys = LogKeys { x: &args.x, train: &args.train, validation: &args.val };
    let log = args.run.join(LOG_FILE);
    let (train, validation) = read_log_curves(&log, &keys).with_context(|| format!("reading {}", log.display()))?;
    if train.is_empty() && validation.is_empty() {
        anyhow::bail!("{}: no line has {:?} and {:?} or {:?}", log.display(), args.x, args.train, args.val);
    }
    let name = args.run.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let title = args.title.clone().unwrap_or(name);
    let (train_label, validation_label) = (format!("training {}", args.train), format!("validation {}", args.val));
    let out = args.run.join(CURVES_FILE);
    write_curves(
        &out,
        &Curves {
            title: &title,
            train_label: &train_label,
            train: &train,
            validation_label: &validation_label,
            validation: &validation,
        },
    )?;
    println!("{}: {} training and {} validation points", display(&out), train.len(), validation.len());
    Ok(())
}

fn imagine(model: &str, args: &ImagineArgs) -> anyhow::Result<()> {
    let world = WorldViews::open(&args.world).with_context(|| format!("reading world {}", args.world.display()))?;
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from("fixtures/weights/imagine").join(model));
    let provenance = Provenance { command: command_line(), commit: commit(), world: args.world.clone() };
    let bar = std::io::stderr().is_terminal();
    let start = std::time::Instant::now();
    // The four configs share these field names (sali-train's imagine loops), not a trait: one macro sets them.
    macro_rules! with_flags {
        ($cfg:ty) => {{
            let mut cfg = <$cfg>::default();
            cfg.seed = args.seed;
            cfg.eval_every = args.eval_every.unwrap_or(cfg.eval_every);
            cfg.schedule.steps = args.steps.unwrap_or(cfg.schedule.steps);
            cfg.data.batch = args.batch.unwrap_or(cfg.data.batch);
            cfg.data.height = args.height.unwrap_or(cfg.data.height);
            cfg.model.height = cfg.data.height;
            cfg
        }};
    }
    let out_dir = Some(out.as_path());
    let report: ImagineReport = match model {
        "inpaint" => train_inpaint(&world, &with_flags!(InpaintTrainConfig), &provenance, out_dir, bar)
            .context("training the inpaint model")?,
        "waypoint" => train_waypoint(&world, &with_flags!(WaypointTrainConfig), &provenance, out_dir, bar)
            .context("training the waypoint model")?,
        "spade" => train_spade(&world, &with_flags!(SpadeTrainConfig), &provenance, out_dir, bar)
            .context("training the SPADE generator")?,
        _ => train_room_type(&world, &with_flags!(RoomTrainConfig), &provenance, out_dir, bar)
            .context("training the room-type model")?,
    };
    let secs = start.elapsed().as_secs_f64();
    println!(
        "{model}: {} parameters, {} steps in {secs:.1} s ({:.0} ms per training step, validations excluded)",
        report.parameters,
        report.steps.len(),
        1000.0 * report.seconds_per_step
    );
    for (step, loss) in &report.validation {
        println!("  step {step:>6}  val loss {loss:.4}");
    }
    let metrics: Vec<String> = report.best_metrics.iter().map(|(k, v)| format!("{k} {v:.4}")).collect();
    println!(
        "best: step {} val loss {:.4} ({}); wrote {}",
        report.best.0,
        report.best.1,
        metrics.join(", "),
        display(&out)
    );
    Ok(())
}

/// `name[:ratio]` of `--tasks` (the names are checked by the config).
fn parse_task_ratio(s: &str) -> Result<(String, f64), String> {
    match s.split_once(':') {
        None => Ok((s.to_owned(), 1.0)),
        Some((name, ratio)) => {
            Ok((name.to_owned(), ratio.parse().map_err(|e| format!("ratio of task {name:?}: {e}"))?))
        }
    }
}

fn policy_pretrain(args: &PolicyPretrainArgs) -> anyhow::Result<()> {
    let task = match args.task {
        PolicyTask::R2r => TaskKind::R2r,
        PolicyTask::Reverie => TaskKind::Reverie,
    };
    let inputs = PolicyPretrainInputs {
        world: args.world.clone(),
        features: args.features.clone(),
        vocab: args.vocab.clone(),
        init: args.init.clone(),
    };
    let base = PolicyPretrainConfig::for_inputs(task, &inputs).context("sizing the model to the inputs")?;
    let data =
        sali_train::PolicyDataConfig { batch_size: args.batch.unwrap_or(base.data.batch_size), ..base.data.clone() };
    let model = match (&args.init, args.hidden) {
        (Some(dir), _) => {
            sali_train::pretraining_run(dir)
                .with_context(|| format!("reading the pre-training run {}", dir.display()))?
                .1
        }
        (None, Some(h)) if h == 0 || h % 16 != 0 => anyhow::bail!("--hidden {h}: must be a positive multiple of 16"),
        (None, Some(h)) => sali_policy::Config {
            hidden_size: h,
            num_attention_heads: h / 16,
            intermediate_size: 4 * h,
            ..base.model.clone()
        },
        (None, None) => base.model.clone(),
    };
    let cfg = PolicyPretrainConfig {
        model,
        steps: args.steps,
        warmup_steps: args.steps / 10,
        lr: args.lr.unwrap_or(base.lr),
        tasks: args.tasks.clone().unwrap_or_else(|| base.tasks.clone()),
        data,
        seed: args.seed,
        eval_every: args.eval_every,
        val_split: args.val_split.clone(),
        ..base
    };
    let out =
        args.out.clone().unwrap_or_else(|| PathBuf::from(format!("fixtures/weights/policy-pretrain-{}", task.name())));
    let provenance = Provenance { command: command_line(), commit: commit(), world: args.world.clone() };
    let start = std::time::Instant::now();
    let report = pretrain_policy(&inputs, &cfg, &provenance, Some(&out), std::io::stderr().is_terminal())
        .context("pre-training the policy")?;
    let secs = start.elapsed().as_secs_f64();
    println!(
        "policy pre-training ({}): {} parameters, {} steps in {secs:.1} s ({:.0} ms/step)",
        task.name(),
        report.parameters,
        report.steps.len(),
        1000.0 * secs / report.steps.len().max(1) as f64
    );
    for (t, (before, after)) in &report.probe_losses {
        println!("  {t:<4} train probe loss {before:.4} -> {after:.4}");
    }
    for v in &report.validation {
        println!(
            "  step {:>6}  val SAP accuracy {:.3} (others' instructions {:.3})  loss {:.4}",
            v.step, v.accuracy, v.accuracy_other_text, v.loss
        );
    }
    println!("best: step {} val SAP accuracy {:.3}; wrote {}", report.best.step, report.best.accuracy, display(&out));
    Ok(())
}

fn policy(args: &PolicyArgs) -> anyhow::Result<()> {
    let task = match args.task {
        PolicyTask::R2r => TaskKind::R2r,
        PolicyTask::Reverie => TaskKind::Reverie,
    };
    let model = match &args.init {
        Some(dir) => load_pretrained(dir).with_context(|| format!("reading the pre-training run {}", dir.display()))?.0,
        None => {
            let inputs = PolicyPretrainInputs {
                world: args.world.clone(),
                features: args.features.clone(),
                vocab: args.vocab.clone(),
                init: None,
            };
            PolicyPretrainConfig::for_inputs(task, &inputs).context("sizing the model to the inputs")?.model
        }
    };
    let cfg = PolicyFinetuneConfig {
        iterations: args.iterations,
        lr: args.lr,
        batch_size: args.batch,
        seed: args.seed,
        eval_every: args.eval_every,
        max_seconds: args.minutes.map(|m| m * 60.0),
        val_split: args.val_split.clone(),
        val_episodes: args.val_episodes,
        report_splits: args.report.clone(),
        ..PolicyFinetuneConfig::small(task, model)
    };
    let inputs = PolicyFinetuneInputs {
        world: args.world.clone(),
        features: args.features.clone(),
        vocab: args.vocab.clone(),
        init: args.init.clone(),
    };
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from(format!("fixtures/weights/policy-{}", task.name())));
    let provenance = Provenance { command: command_line(), commit: commit(), world: args.world.clone() };
    let start = std::time::Instant::now();
    let report = finetune_policy(&inputs, &cfg, &provenance, Some(&out), std::io::stderr().is_terminal())
        .context("fine-tuning the policy")?;
    println!(
        "policy fine-tuning ({}): {} parameters, {} iterations in {:.1} s ({:.2} s per iteration, validations excluded)",
        task.name(),
        report.parameters,
        report.iterations.len(),
        start.elapsed().as_secs_f64(),
        report.seconds_per_iteration
    );
    for v in &report.validation {
        let rgs = v.rgs.map(|r| format!("  RGS {r:.3}")).unwrap_or_default();
        println!(
            "  iteration {:>6}  {} SR {:.3}  SPL {:.3}  NE {:.2} m{rgs}",
            v.iteration, cfg.val_split, v.sr, v.spl, v.ne
        );
    }
    println!(
        "best: iteration {} (SR + SPL {:.3}); wrote {}",
        report.best.iteration,
        report.best.score(),
        display(&out)
    );
    for (split, s) in &report.splits {
        let rgs = match (s.rgs, s.rgspl) {
            (Some(r), Some(p)) => format!("  RGS {r:.3}  RGSPL {p:.3}"),
            _ => String::new(),
        };
        println!(
            "  {split:<10} n {:>5}  SR {:.3}  SPL {:.3}  NE {:.2} m  OSR {:.3}{rgs}",
            s.n, s.sr, s.spl, s.ne, s.osr
        );
    }
    Ok(())
}

fn view_encoder(args: &ViewEncoderArgs) -> anyhow::Result<()> {
    let world = WorldViews::open(&args.world).with_context(|| format!("reading world {}", args.world.display()))?;
    let cfg = ViewTrainConfig { steps: args.steps, seed: args.seed, eval_every: args.eval_every, ..Default::default() };
    let provenance = Provenance { command: command_line(), commit: commit(), world: args.world.clone() };
    let start = std::time::Instant::now();
    let report = train_view_encoder(&world, &cfg, &provenance, Some(&args.out), std::io::stderr().is_terminal())
        .context("training the view encoder")?;
    let secs = start.elapsed().as_secs_f64();
    println!(
        "view encoder: {} encoder + {} head parameters, {} steps in {secs:.1} s ({:.0} ms/step)",
        report.parameters.0,
        report.parameters.1,
        report.steps.len(),
        1000.0 * secs / report.steps.len().max(1) as f64
    );
    for (step, loss) in &report.validation {
        println!("  step {step:>6}  val loss {loss:.4}");
    }
    println!(
        "best: step {} val loss {:.4} (room accuracy {:.3}); wrote {}",
        report.best.0,
        report.best.1,
        report.best_room_accuracy,
        display(&args.out)
    );
    Ok(())
}

fn display(p: &Path) -> String {
    p.display().to_string()
}

fn sali(args: &SaliArgs) -> anyhow::Result<()> {
    use crate::imagination::{Memory, load_kit};
    let settings = args.imagination.settings(Memory::Hybrid)?;
    let (model, _) = sali_train::load_policy_dir(&args.init)
        .with_context(|| format!("reading the policy {}", args.init.display()))?;
    let task = if model.has_objects() { TaskKind::Reverie } else { TaskKind::R2r };
    let data =
        sali_env::WorldData::from_dir(&args.world).with_context(|| format!("reading {}", args.world.display()))?;
    let root = crate::project_root();
    let kit = load_kit(&root, &args.imagination, &settings, &data, args.seed)?;
    let scans: Vec<String> = data.scans().map(str::to_owned).collect();
    let source: std::sync::Arc<dyn sali_env::ObservationSource> =
        std::sync::Arc::new(sali_env::RenderSource::from_world_dir(
            &args.world,
            &scans,
            sali_env::PanoramaConfig { height: kit.weights.height() },
            sali_env::ViewConfig::default(),
        )?);
    let cache = sali_agent::ImaginationCache::new();
    let cfg = sali_train::SaliFinetuneConfig {
        fixed_gamma: match settings.gamma {
            sali_policy::Gamma::Dynamic => None,
            sali_policy::Gamma::Fixed(g) => Some(g),
        },
        max_imagined: settings.max_imagined,
        iterations: args.iterations,
        lr: args.lr,
        batch_size: args.batch,
        sample_weight: args.sample_weight,
        train_paths: args.train_paths,
        eval_every: args.eval_every,
        max_seconds: args.minutes.map(|m| m * 60.0),
        val_split: args.val_split.clone(),
        val_episodes: args.val_episodes,
        seed: args.seed,
        ..sali_train::SaliFinetuneConfig::small(task, model)
    };
    let inputs = sali_train::SaliFinetuneInputs {
        world: args.world.clone(),
        features: args.features.clone(),
        vocab: args.vocab.clone(),
        init: args.init.clone(),
        imagination: kit.parts(&kit.tree, Some(&cache)),
        source,
    };
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from(format!("fixtures/weights/sali-{}", task.name())));
    let provenance = Provenance { command: command_line(), commit: commit(), world: args.world.clone() };
    let start = std::time::Instant::now();
    let report = sali_train::finetune_sali(&inputs, &cfg, &provenance, Some(&out), std::io::stderr().is_terminal())
        .context("SALI fine-tuning")?;
    let stats = cache.stats();
    println!(
        "SALI fine-tuning ({}): {} trained parameters, {} iterations in {:.1} s ({:.1} s per iteration); \
         imagination: {} trees, {} from the cache, {:.0} s",
        task.name(),
        report.trained_parameters,
        report.iterations_run,
        start.elapsed().as_secs_f64(),
        report.seconds_per_iteration,
        stats.trees,
        stats.cache_hits,
        stats.tree_seconds + stats.encode_seconds
    );
    for v in &report.validation {
        println!(
            "  iteration {:>6}  {} SR {:.3}  SPL {:.3}  NE {:.2} m",
            v.iteration, cfg.val_split, v.sr, v.spl, v.ne
        );
    }
    println!(
        "best: iteration {} (SR + SPL {:.3}); wrote {}",
        report.best.iteration,
        report.best.score(),
        display(&out)
    );
    Ok(())
}

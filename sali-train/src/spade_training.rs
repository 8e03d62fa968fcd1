//! Training of the SPADE image generator (TRAINING_SPEC §3.3–3.5): hinge GAN against a 2-scale
//! spectral-norm PatchGAN, discriminator feature matching, L1 and a perceptual term on the project's view
//! encoder, TTUR (D's learning rate 4 × G's), Adam β = (0, 0.9), and an EMA of the generator, which is what
//! validation scores and what the checkpoint holds (Pathdreamer releases its `ema_generator`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor, Var};
use candle_nn::{AdamW, Optimizer, ParamsAdamW, VarMap};
use sali_env::Split;
use sali_env::semantics::NUM_CLASSES;
use sali_imagine::quality::{Region, fill_holes_nearest, holes, psnr};
use sali_imagine::{
    Discriminator, DiscriminatorConfig, GeneratorLossWeights, PerceptualFeatures, SpadeConfig, SpadeGenerator,
    discriminator_loss, generator_loss, trainable_vb,
};
use serde::{Deserialize, Serialize};

use crate::checkpoint::Provenance;
use crate::error::{Result, TrainError};
use crate::imagine_training::{FitVars, ImagineReport, Schedule, enough_classes, fit, same_height};
use crate::perceptual::EncoderPerceptual;
use crate::spade_data::{SpadeBatch, SpadeBatches, SpadeDataConfig};
use crate::view_data::WorldViews;

/// Everything a SPADE run depends on (written into the manifest).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpadeTrainConfig {
    /// Generator sizes (`model.height` = `data.height`, `model.classes` ≥ the world's classes).
    pub model: SpadeConfig,
    /// Discriminator sizes (`in_channels` = 3 + the generator's structure channels).
    pub discriminator: DiscriminatorConfig,
    /// Pairs.
    pub data: SpadeDataConfig,
    /// λ of the generator's terms (GAN, feature matching, L1, perceptual).
    pub loss: GeneratorLossWeights,
    /// The generator's optimiser and schedule (SPADE: lr 1e-4, β = (0, 0.9), no decay).
    pub schedule: Schedule,
    /// The discriminator's learning rate as a multiple of the generator's, at every step (TTUR: 4).
    pub discriminator_lr_ratio: f64,
    /// EMA decay of the generator's weights; step t uses `min(decay, (1 + t) / (10 + t))`, so a short run's
    /// average is not dominated by the initial weights.
    pub ema_decay: f64,
    /// The view-encoder run whose convolutions give the perceptual term; `None` drops the term.
    pub perceptual_encoder: Option<PathBuf>,
    /// Validate the EMA generator every this many steps, and at the last.
    pub eval_every: usize,
    /// Validation pairs from the val_unseen houses (unrolled, fixed).
    pub val_pairs: usize,
    /// Seed of initial weights and pairs.
    pub seed: u64,
}

impl Default for SpadeTrainConfig {
    fn default() -> Self {
        let data = SpadeDataConfig::default();
        let model = SpadeConfig { classes: NUM_CLASSES, height: data.height, ..SpadeConfig::default() };
        let schedule = Schedule {
            steps: 500,
            lr: 4e-4,
            warmup_steps: 0,
            final_lr_fraction: 1.0,
            weight_decay: 0.0,
            betas: [0.0, 0.9],
        };
        Self {
            discriminator: DiscriminatorConfig::for_generator(&model),
            model,
            data,
            loss: GeneratorLossWeights::default(),
            schedule,
            discriminator_lr_ratio: 4.0,
            ema_decay: 0.999,
            perceptual_encoder: Some(PathBuf::from("fixtures/weights/view-encoder")),
            eval_every: 100,
            val_pairs: 16,
            seed: 0,
        }
    }
}

impl SpadeTrainConfig {
    /// A toy run for tests: 16 × 32, narrow networks, no perceptual term.
    pub fn tiny(steps: usize, seed: u64) -> Self {
        let data = SpadeDataConfig { height: 16, batch: 2, ..SpadeDataConfig::default() };
        let model = SpadeConfig {
            classes: NUM_CLASSES,
            height: 16,
            base_channels: 4,
            max_channels: 8,
            upsamples: 2,
            spade_hidden: 4,
        };
        let discriminator =
            DiscriminatorConfig { base_channels: 4, layers: 2, ..DiscriminatorConfig::for_generator(&model) };
        let schedule = Schedule { steps, lr: 5e-3, ..Self::default().schedule };
        Self {
            model,
            discriminator,
            data,
            schedule,
            perceptual_encoder: None,
            eval_every: steps.max(1),
            val_pairs: 4,
            seed,
            ..Self::default()
        }
    }

    fn validate(&self) -> Result<()> {
        self.schedule.validate(self.eval_every, self.val_pairs)?;
        if !(self.discriminator_lr_ratio.is_finite() && self.discriminator_lr_ratio > 0.0) {
            return Err(TrainError::Config(format!(
                "spade: discriminator_lr_ratio {} is not positive",
                self.discriminator_lr_ratio
            )));
        }
        if !(0.0..1.0).contains(&self.ema_decay) {
            return Err(TrainError::Config(format!("spade: ema_decay {} is not in [0, 1)", self.ema_decay)));
        }
        same_height("spade", self.model.height, self.data.height)?;
        enough_classes("spade", self.model.classes)?;
        if self.discriminator.in_channels != 3 + self.model.structure_channels() {
            return Err(TrainError::Config(format!(
                "spade discriminator reads {} channels; RGB ⊕ the generator's structure is {}",
                self.discriminator.in_channels,
                3 + self.model.structure_channels()
            )));
        }
        Ok(())
    }
}

/// Planar [3, n] values of one sample of an RGB batch → interleaved [n · 3] (the quality functions' layout).
fn interleaved(planar: &[f32], n: usize) -> Vec<f32> {
    (0..n).flat_map(|i| (0..3).map(move |c| planar[c * n + i])).collect()
}

/// PSNR (all pixels and holes) and L1 of generated against real RGB over fixed batches, and the same PSNRs of
/// the projection baseline (guide RGB, holes filled from the nearest valid pixel). Images with no hole (or no
/// guidance, for the baseline) are left out of the hole (baseline) means.
fn evaluate_spade(
    generator: &SpadeGenerator,
    batches: &[SpadeBatch],
    baseline: &BTreeMap<String, f64>,
) -> Result<(f32, BTreeMap<String, f64>)> {
    let (mut l1, mut psnr_all, mut psnr_holes, mut n_all, mut n_holes) = (0.0f64, 0.0f64, 0.0f64, 0usize, 0usize);
    for b in batches {
        let fake = generator.forward(&b.conditioning)?;
        l1 += f64::from((&fake - &b.real_rgb)?.abs()?.mean_all()?.to_scalar::<f32>()?) * b.len() as f64;
        let (fake, real): (Vec<f32>, Vec<f32>) = (fake.flatten_all()?.to_vec1()?, b.real_rgb.flatten_all()?.to_vec1()?);
        let n = fake.len() / (3 * b.len());
        for (i, p) in b.pairs.iter().enumerate() {
            let (f, r) = (interleaved(&fake[i * 3 * n..][..3 * n], n), interleaved(&real[i * 3 * n..][..3 * n], n));
            psnr_all += psnr(&f, &r, 3, 1.0, Region::All)?;
            n_all += 1;
            let hole = holes(&p.guide_valid);
            if hole.iter().any(|&h| h) {
                psnr_holes += psnr(&f, &r, 3, 1.0, Region::Mask(&hole))?;
                n_holes += 1;
            }
        }
    }
    let mean = |s: f64, k: usize| if k > 0 { s / k as f64 } else { f64::NAN };
    let mut metrics = BTreeMap::from([
        ("l1".to_owned(), mean(l1, n_all)),
        ("psnr".to_owned(), mean(psnr_all, n_all)),
        ("hole_psnr".to_owned(), mean(psnr_holes, n_holes)),
    ]);
    metrics.extend(baseline.iter().map(|(k, v)| (k.clone(), *v)));
    Ok((mean(l1, n_all) as f32, metrics))
}

/// The projection baseline's PSNRs on the validation set (DESIGN §4.5: guidance alone, nearest-pixel holes).
fn projection_baseline(batches: &[SpadeBatch]) -> Result<BTreeMap<String, f64>> {
    let (mut all, mut hole, mut n_all, mut n_hole) = (0.0f64, 0.0f64, 0usize, 0usize);
    for b in batches {
        for p in &b.pairs {
            if !p.guide_valid.iter().any(|&v| v) {
                continue;
            }
            let h = p.structure.height;
            let filled = fill_holes_nearest(&p.guide_rgb, &p.guide_valid, h, 3)?;
            let f: Vec<f32> = filled.iter().map(|&v| f32::from(v) / 255.0).collect();
            let r: Vec<f32> = p.target_rgb.iter().map(|&v| f32::from(v) / 255.0).collect();
            all += psnr(&f, &r, 3, 1.0, Region::All)?;
            n_all += 1;
            let mask = holes(&p.guide_valid);
            if mask.iter().any(|&m| m) {
                hole += psnr(&f, &r, 3, 1.0, Region::Mask(&mask))?;
                n_hole += 1;
            }
        }
    }
    let mean = |s: f64, k: usize| if k > 0 { s / k as f64 } else { f64::NAN };
    Ok(BTreeMap::from([
        ("baseline_psnr".to_owned(), mean(all, n_all)),
        ("baseline_hole_psnr".to_owned(), mean(hole, n_hole)),
    ]))
}

fn sorted_vars(m: &VarMap) -> Vec<(String, Var)> {
    let mut v: Vec<(String, Var)> = m.data().lock().unwrap_or_else(|p| p.into_inner()).clone().into_iter().collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

/// Train the SPADE generator on `world`'s training houses, validating its EMA on val_unseen. Outputs as
/// [`train_inpaint`](crate::train_inpaint)'s; the checkpoint holds the EMA generator's keys (`head`,
/// `blocks.{i}`, `out`), the discriminator is not kept. Same seed and thread count ⇒ same losses.
pub fn train_spade(
    world: &WorldViews,
    cfg: &SpadeTrainConfig,
    provenance: &Provenance,
    out: Option<&Path>,
    progress: bool,
) -> Result<ImagineReport> {
    cfg.validate()?;
    let device = Device::Cpu;
    let perceptual = cfg.perceptual_encoder.as_deref().map(EncoderPerceptual::load).transpose()?;
    let train = SpadeBatches::new(world, Split::Train, cfg.data.clone(), cfg.seed)?;
    let val = SpadeBatches::new(world, Split::ValUnseen, cfg.data.clone(), cfg.seed)?;
    let classes = cfg.model.classes;
    let val_set = val.fixed_set(cfg.val_pairs, 4, classes, &device)?;
    let baseline = projection_baseline(&val_set)?;

    let (g_map, ema_map, d_map) = (VarMap::new(), VarMap::new(), VarMap::new());
    let generator = SpadeGenerator::load(trainable_vb(&g_map, cfg.seed, &device), &cfg.model)?;
    let ema = SpadeGenerator::load(trainable_vb(&ema_map, cfg.seed, &device), &cfg.model)?;
    let disc = Discriminator::load(trainable_vb(&d_map, cfg.seed ^ 0x6469_7363, &device), &cfg.discriminator)?;
    let (g_vars, ema_vars) = (sorted_vars(&g_map), sorted_vars(&ema_map));
    for ((_, g), (_, e)) in g_vars.iter().zip(&ema_vars) {
        e.set(g.as_tensor())?;
    }
    let d_params = ParamsAdamW {
        lr: cfg.schedule.lr_at(0) * cfg.discriminator_lr_ratio,
        beta1: cfg.schedule.betas[0],
        beta2: cfg.schedule.betas[1],
        weight_decay: cfg.schedule.weight_decay,
        ..ParamsAdamW::default()
    };
    let mut opt_d = AdamW::new(sorted_vars(&d_map).into_iter().map(|(_, v)| v).collect(), d_params)?;

    fit(
        "spade",
        FitVars { optimise: &g_map, keep: &ema_map },
        &cfg.schedule,
        cfg.eval_every,
        cfg.seed,
        cfg,
        provenance,
        out,
        progress,
        |s| {
            let b = train.batch(s as u64, classes, &device)?;
            let d_in = |rgb: &Tensor| Tensor::cat(&[rgb, &b.conditioning.structure], 1);
            let fake = generator.forward(&b.conditioning)?;
            // Discriminator first, on a detached fake; then the generator against the updated discriminator.
            opt_d.set_learning_rate(cfg.schedule.lr_at(s) * cfg.discriminator_lr_ratio);
            let d_loss =
                discriminator_loss(&disc.forward(&d_in(&b.real_rgb)?)?, &disc.forward(&d_in(&fake.detach())?)?)?;
            opt_d.backward_step(&d_loss)?;
            let (d_real, d_fake) = (disc.forward(&d_in(&b.real_rgb)?)?, disc.forward(&d_in(&fake)?)?);
            let depth = b.conditioning.structure.narrow(1, classes, 1)?;
            let bound = perceptual.as_ref().map(|p| p.with_depth(&depth));
            let extractor = bound.as_ref().map(|p| p as &dyn PerceptualFeatures);
            let g = generator_loss(&fake, &b.real_rgb, &d_real, &d_fake, &cfg.loss, extractor)?;
            let mut terms = vec![("gan", g.gan), ("feature_matching", g.feature_matching), ("l1", g.l1)];
            if let Some(p) = g.perceptual {
                terms.push(("perceptual", p));
            }
            terms.push(("discriminator", d_loss.detach()));
            Ok(Some((g.total, terms)))
        },
        |s| {
            let decay = cfg.ema_decay.min((1.0 + s as f64) / (10.0 + s as f64));
            for ((_, g), (_, e)) in g_vars.iter().zip(&ema_vars) {
                e.set(&((e.as_tensor() * decay)? + (g.as_tensor() * (1.0 - decay))?)?)?;
            }
            Ok(())
        },
        || evaluate_spade(&ema, &val_set, &baseline),
    )
}

//! Training pairs for the SPADE image generator, rendered on demand from a world.
//!
//! A pair is the structure generator's pair plus colour: the last K real panoramas along an R2R path are
//! splatted with their RGB into the next viewpoint's world-aligned pose (the guide image and its mask, as the
//! generator sees them at inference), and the panorama rendered there gives the target RGB and the
//! conditioning structure. SPADE is conditioned on the ground-truth semantics and depth while it trains
//! (Pathdreamer's and SPADE's recipe); at inference the structure generator's output takes their place.
//! Training pairs share one random roll across guide, structure and target; validation pairs are not rolled.

use candle_core::{Device, Tensor};
use rand::{RngExt, SeedableRng};
use rayon::prelude::*;
use sali_env::{ImaginationSamples, Split};
use sali_imagine::{Conditioning, Structure, structure_targets};
use sali_projector::PanoSize;
use serde::{Deserialize, Serialize};

use crate::error::{Result, TrainError};
use crate::imagine_data::{mix, path_samples, splat_history_rgb, target_structure};
use crate::view_data::WorldViews;

/// How SPADE pairs are drawn.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpadeDataConfig {
    /// Panorama height H (width 2H) of guide, structure and target.
    pub height: usize,
    /// K: real history frames splatted into the target pose (SALI: 2).
    pub history: usize,
    /// Pairs per training batch.
    pub batch: usize,
    /// Roll each training pair by a random whole number of columns (the same for guide, structure, target).
    pub roll: bool,
}

impl Default for SpadeDataConfig {
    fn default() -> Self {
        Self { height: 64, history: 2, batch: 2, roll: true }
    }
}

/// One SPADE pair, before batching.
#[derive(Debug, Clone)]
pub struct SpadePair {
    /// Scan id.
    pub scan: String,
    /// The target viewpoint.
    pub viewpoint: String,
    /// Ground-truth semantics and depth at the target (the conditioning while training).
    pub structure: Structure,
    /// The target panorama's colour, `H · 2H · 3` bytes.
    pub target_rgb: Vec<u8>,
    /// The history's colour splatted into the target pose, `H · 2H · 3` bytes (0 where nothing landed).
    pub guide_rgb: Vec<u8>,
    /// Where a history point landed.
    pub guide_valid: Vec<bool>,
}

impl SpadePair {
    /// The same pair rolled right by `shift` columns.
    fn roll_columns(&self, shift: usize) -> Self {
        let h = self.structure.height;
        Self {
            structure: self.structure.roll_columns(shift),
            target_rgb: roll(&self.target_rgb, h, 3, shift),
            guide_rgb: roll(&self.guide_rgb, h, 3, shift),
            guide_valid: roll(&self.guide_valid, h, 1, shift),
            ..self.clone()
        }
    }
}

/// Rolls an interleaved H × 2H image of `components` values per pixel right by `shift` columns.
fn roll<T: Copy>(data: &[T], height: usize, components: usize, shift: usize) -> Vec<T> {
    let w = 2 * height;
    let mut out = data.to_vec();
    for r in 0..height {
        for c in 0..w {
            let (src, dst) = ((r * w + c) * components, (r * w + (c + shift) % w) * components);
            out[dst..dst + components].copy_from_slice(&data[src..src + components]);
        }
    }
    out
}

/// A batch of SPADE pairs as tensors.
#[derive(Debug, Clone)]
pub struct SpadeBatch {
    /// The pairs.
    pub pairs: Vec<SpadePair>,
    /// Ground-truth structure (one-hot ⊕ depth / 10 m), guide RGB in [0, 1] and guide mask.
    pub conditioning: Conditioning,
    /// Target RGB in [0, 1], [B, 3, H, 2H].
    pub real_rgb: Tensor,
}

impl SpadeBatch {
    /// Pairs in the batch.
    pub fn len(&self) -> usize {
        self.pairs.len()
    }

    /// Whether the batch is empty.
    pub fn is_empty(&self) -> bool {
        self.pairs.is_empty()
    }
}

/// A seeded source of SPADE pairs over one split: batch `s` is a pure function of (seed, s).
#[derive(Debug)]
pub struct SpadeBatches<'a> {
    samples: ImaginationSamples<'a>,
    cfg: SpadeDataConfig,
    seed: u64,
}

impl<'a> SpadeBatches<'a> {
    /// Pairs from the R2R paths of `split`.
    pub fn new(world: &'a WorldViews, split: Split, cfg: SpadeDataConfig, seed: u64) -> Result<Self> {
        if cfg.history == 0 || cfg.batch == 0 {
            return Err(TrainError::Config(format!(
                "spade data: history K ({}) and batch ({}) must be positive",
                cfg.history, cfg.batch
            )));
        }
        PanoSize::new(cfg.height).map_err(|e| TrainError::Config(format!("spade data: height {}: {e}", cfg.height)))?;
        let samples = path_samples(world, split, cfg.history, cfg.height, seed)?;
        Ok(Self { samples, cfg, seed })
    }

    /// The data configuration.
    pub fn config(&self) -> &SpadeDataConfig {
        &self.cfg
    }

    /// Pair `index` of the stream; rolled by a shift drawn from `roll_seed` when given (and rolling is on).
    pub fn pair(&self, index: usize, roll_seed: Option<u64>) -> Result<SpadePair> {
        let sample = self.samples.sample(index)?;
        let target = &sample.next.view;
        let guidance = splat_history_rgb(&sample.history, target, self.cfg.height)?;
        let guide_rgb = guidance.rgb().map(<[u8]>::to_vec).ok_or_else(|| {
            TrainError::Config(format!("viewpoint {}: the splat carried no RGB channel", target.viewpoint))
        })?;
        let pair = SpadePair {
            scan: sample.scan,
            viewpoint: target.viewpoint.clone(),
            structure: target_structure(&target.frame)?,
            target_rgb: target.frame.rgb.clone(),
            guide_rgb,
            guide_valid: guidance.valid().to_vec(),
        };
        Ok(match roll_seed {
            Some(seed) if self.cfg.roll => {
                let shift = rand_chacha::ChaCha8Rng::seed_from_u64(seed).random_range(0..2 * self.cfg.height);
                pair.roll_columns(shift)
            }
            _ => pair,
        })
    }

    /// Training batch `step`: pairs `step·B .. step·B + B`, rolled, seeded by (seed, step).
    pub fn batch(&self, step: u64, classes: usize, device: &Device) -> Result<SpadeBatch> {
        let b = self.cfg.batch as u64;
        let pairs = (0..b)
            .into_par_iter()
            .map(|i| self.pair((step * b + i) as usize, Some(mix(self.seed ^ 0x7370_6164, step, i))))
            .collect::<Result<Vec<_>>>()?;
        spade_batch(pairs, classes, device)
    }

    /// A fixed validation set: pairs `0..n`, not rolled, in batches of at most `batch_size`.
    pub fn fixed_set(&self, n: usize, batch_size: usize, classes: usize, device: &Device) -> Result<Vec<SpadeBatch>> {
        let pairs = (0..n).into_par_iter().map(|i| self.pair(i, None)).collect::<Result<Vec<_>>>()?;
        let mut out = Vec::new();
        let mut rest = pairs.into_iter().peekable();
        while rest.peek().is_some() {
            let chunk: Vec<SpadePair> = rest.by_ref().take(batch_size.max(1)).collect();
            out.push(spade_batch(chunk, classes, device)?);
        }
        Ok(out)
    }
}

/// Interleaved RGB bytes of each pair → planar [B, 3, H, 2H] in [0, 1].
fn rgb_tensor<'p>(images: impl Iterator<Item = &'p [u8]>, b: usize, h: usize, device: &Device) -> Result<Tensor> {
    let n = h * 2 * h;
    let mut data = vec![0f32; b * 3 * n];
    for (k, rgb) in images.enumerate() {
        if rgb.len() != 3 * n {
            return Err(TrainError::Config(format!("spade pair {k}: {} RGB bytes, expected {}", rgb.len(), 3 * n)));
        }
        for i in 0..n {
            for c in 0..3 {
                data[(k * 3 + c) * n + i] = f32::from(rgb[3 * i + c]) / 255.0;
            }
        }
    }
    Ok(Tensor::from_vec(data, (b, 3, h, 2 * h), device)?)
}

fn spade_batch(pairs: Vec<SpadePair>, classes: usize, device: &Device) -> Result<SpadeBatch> {
    let Some(first) = pairs.first() else {
        return Err(TrainError::Config("an empty SPADE batch".into()));
    };
    let (b, h) = (pairs.len(), first.structure.height);
    let structures: Vec<Structure> = pairs.iter().map(|p| p.structure.clone()).collect();
    let (_, depth) = structure_targets(&structures, h, device)?;
    let semantics: Vec<Vec<u8>> = structures.into_iter().map(|s| s.semantics).collect();
    let guide_rgb = rgb_tensor(pairs.iter().map(|p| p.guide_rgb.as_slice()), b, h, device)?;
    let mask: Vec<f32> = pairs.iter().flat_map(|p| p.guide_valid.iter().map(|&v| f32::from(u8::from(v)))).collect();
    let guide_mask = Tensor::from_vec(mask, (b, 1, h, 2 * h), device)?;
    let conditioning = Conditioning::from_semantics(&semantics, &depth, guide_rgb, guide_mask, classes)?;
    let real_rgb = rgb_tensor(pairs.iter().map(|p| p.target_rgb.as_slice()), b, h, device)?;
    Ok(SpadeBatch { pairs, conditioning, real_rgb })
}

#[cfg(test)]
mod tests {
    use super::roll;

    #[test]
    fn roll_moves_whole_pixels_and_wraps() {
        // H = 1, W = 2, three components per pixel.
        let img = [1u8, 2, 3, 4, 5, 6];
        assert_eq!(roll(&img, 1, 3, 1), vec![4, 5, 6, 1, 2, 3]);
        assert_eq!(roll(&img, 1, 3, 2), img.to_vec());
        let mask = [true, false, false, false];
        // H = 1 gives W = 2; use H = 2 (W = 4) for a longer row: rows roll independently.
        let m2 = [true, false, false, false, false, false, false, true];
        assert_eq!(roll(&m2, 2, 1, 1), vec![false, true, false, false, true, false, false, false]);
        assert_eq!(roll(&mask[..2], 1, 1, 1), vec![false, true]);
    }
}

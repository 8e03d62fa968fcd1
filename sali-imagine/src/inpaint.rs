//! The structure generator ("inpaint"): projected semantics + depth + validity (+ noise) → semantic logits and
//! depth at the target pose, with Pathdreamer's gated shortcut `σ·C_S(X) + (1 − σ)·C_F(X)`.

use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{ImagineError, Result, check_dims, check_finite};
use crate::nn::{Conv, ConvNormAct, ConvSpec, ResBlock, one_hot_channels, sigmoid, upsample2, weights};

const MODEL: &str = "inpaint";

/// Pathdreamer normalises depth by 10 m; 0 or ≥ 10 m is "no return".
pub const DEPTH_SCALE_M: f32 = 10.0;

/// Shape of the structure generator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InpaintConfig {
    /// Semantic classes (42: void, mpcat40, masking).
    pub classes: usize,
    /// Panorama height H (width 2H); a multiple of 2^levels.
    pub height: usize,
    /// Channels at full resolution; level l has `base · 2^l` (capped at `max_channels`).
    pub base_channels: usize,
    pub max_channels: usize,
    /// Stride-2 levels of the U-Net.
    pub levels: usize,
    /// Extra input channels of Gaussian noise (SALI's "random noise added to the input"); 0 = none.
    pub noise_channels: usize,
}

impl Default for InpaintConfig {
    fn default() -> Self {
        Self { classes: 42, height: 64, base_channels: 16, max_channels: 64, levels: 3, noise_channels: 1 }
    }
}

impl InpaintConfig {
    /// Toy size for tests.
    pub fn tiny() -> Self {
        Self { classes: 6, height: 8, base_channels: 4, max_channels: 8, levels: 2, noise_channels: 1 }
    }
    /// Input channels: one-hot classes, depth, validity mask, noise.
    pub fn input_channels(&self) -> usize {
        self.classes + 2 + self.noise_channels
    }
    fn channels(&self, level: usize) -> usize {
        (self.base_channels << level).min(self.max_channels)
    }
    fn validate(&self) -> Result<()> {
        let bad = |field, reason: String| Err(ImagineError::Config { model: MODEL, field, reason });
        if self.classes < 2 || self.classes > 256 {
            return bad("classes", format!("{} not in 2..=256", self.classes));
        }
        if self.base_channels == 0 || self.max_channels == 0 {
            return bad("base_channels", "zero channels".into());
        }
        if self.height == 0 || !self.height.is_multiple_of(1 << self.levels) {
            return bad("height", format!("{} is not a positive multiple of 2^{}", self.height, self.levels));
        }
        Ok(())
    }
}

/// One panorama's structure: semantics (class ids), depth (metres) and which pixels hold a projected point.
/// Row-major H × 2H.
#[derive(Debug, Clone, PartialEq)]
pub struct Structure {
    pub height: usize,
    pub semantics: Vec<u8>,
    pub depth_m: Vec<f32>,
    pub valid: Vec<bool>,
}

impl Structure {
    /// Checks lengths and depth values (finite; ≥ 0).
    pub fn new(height: usize, semantics: Vec<u8>, depth_m: Vec<f32>, valid: Vec<bool>) -> Result<Self> {
        let n = height * 2 * height;
        for (what, len) in [("structure semantics", semantics.len()), ("structure depth", depth_m.len())] {
            if len != n {
                return Err(ImagineError::LengthMismatch { what, left: len, right: n });
            }
        }
        if valid.len() != n {
            return Err(ImagineError::LengthMismatch { what: "structure valid", left: valid.len(), right: n });
        }
        if let Some((i, d)) = depth_m.iter().enumerate().find(|(_, d)| !d.is_finite() || **d < 0.0) {
            return Err(ImagineError::BadValue { what: "structure depth_m", index: i, value: *d as f64 });
        }
        Ok(Self { height, semantics, depth_m, valid })
    }

    /// From projector guidance (semantics, depth, validity at the target pose).
    pub fn from_guidance(g: &sali_projector::Guidance) -> Result<Self> {
        Self::new(g.size().height(), g.semantic().to_vec(), g.depth_m().to_vec(), g.valid().to_vec())
    }

    /// A ground-truth panorama: every pixel with a return (0 < d < 10 m) is valid.
    pub fn ground_truth(height: usize, semantics: Vec<u8>, depth_m: Vec<f32>) -> Result<Self> {
        let valid = depth_m.iter().map(|&d| d > 0.0 && d < DEPTH_SCALE_M).collect();
        Self::new(height, semantics, depth_m, valid)
    }

    pub fn width(&self) -> usize {
        2 * self.height
    }

    /// The same panorama rolled right by `shift` columns (a heading change of `shift · 360°/W`).
    pub fn roll_columns(&self, shift: usize) -> Self {
        let (h, w) = (self.height, self.width());
        let mut out = self.clone();
        for r in 0..h {
            for c in 0..w {
                let (src, dst) = (r * w + c, r * w + (c + shift) % w);
                out.semantics[dst] = self.semantics[src];
                out.depth_m[dst] = self.depth_m[src];
                out.valid[dst] = self.valid[src];
            }
        }
        out
    }
}

/// Input augmentation for training (SE3DS-style, TRAINING_SPEC §3.1): a random column band and a random row
/// band of the guidance are masked out (each keeping ≥ `1 − max_band` of the map), single pixels are dropped
/// with `drop_prob`, and input and target get the same random horizontal roll.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AugmentConfig {
    pub max_column_band: f32,
    pub max_row_band: f32,
    pub drop_prob: f32,
    pub roll: bool,
}

impl Default for AugmentConfig {
    fn default() -> Self {
        Self { max_column_band: 0.5, max_row_band: 0.5, drop_prob: 0.05, roll: true }
    }
}

/// Augments one (guidance, target) pair; the same seed gives the same result.
pub fn augment(
    input: &Structure,
    target: &Structure,
    cfg: &AugmentConfig,
    seed: u64,
) -> Result<(Structure, Structure)> {
    if input.height != target.height {
        return Err(ImagineError::LengthMismatch { what: "augment heights", left: input.height, right: target.height });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (h, w) = (input.height, input.width());
    let mut x = input.clone();
    let band = |rng: &mut ChaCha8Rng, n: usize, frac: f32| -> (usize, usize) {
        let len = ((n as f32 * frac.clamp(0.0, 1.0)) * rng.random::<f32>()) as usize;
        (rng.random_range(0..n), len)
    };
    let (c0, clen) = band(&mut rng, w, cfg.max_column_band);
    let (r0, rlen) = band(&mut rng, h, cfg.max_row_band);
    for r in 0..h {
        for c in 0..w {
            let in_col = (c + w - c0) % w < clen;
            let in_row = r >= r0 && r < r0 + rlen;
            let dropped = rng.random::<f32>() < cfg.drop_prob;
            if in_col || in_row || dropped {
                let i = r * w + c;
                x.valid[i] = false;
                x.semantics[i] = 0;
                x.depth_m[i] = 0.0;
            }
        }
    }
    let shift = if cfg.roll { rng.random_range(0..w) } else { 0 };
    Ok((x.roll_columns(shift), target.roll_columns(shift)))
}

/// Builds the network input [B, classes + 2 + noise, H, 2H]: one-hot semantics (void where invalid), depth / 10 m
/// (empty = 1.0, as Pathdreamer), the validity mask, and `noise_channels` of N(0, 1) noise drawn from `seed`.
pub fn structure_input(batch: &[Structure], cfg: &InpaintConfig, seed: u64, device: &Device) -> Result<Tensor> {
    cfg.validate()?;
    let (h, w) = (cfg.height, 2 * cfg.height);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut data = Vec::with_capacity(batch.len() * cfg.input_channels() * h * w);
    for s in batch {
        if s.height != h {
            return Err(ImagineError::Shape {
                model: MODEL,
                input: "structure",
                expected: format!("height {h}"),
                got: vec![s.height, s.width()],
            });
        }
        let sem: Vec<u8> = s.semantics.iter().zip(&s.valid).map(|(&c, &v)| if v { c } else { 0 }).collect();
        data.extend(one_hot_channels(&sem, cfg.classes, "inpaint input semantics")?);
        data.extend(
            s.depth_m.iter().zip(&s.valid).map(
                |(&d, &v)| {
                    if v && d > 0.0 && d < DEPTH_SCALE_M { d / DEPTH_SCALE_M } else { 1.0 }
                },
            ),
        );
        data.extend(s.valid.iter().map(|&v| if v { 1.0f32 } else { 0.0 }));
        for _ in 0..cfg.noise_channels * h * w {
            let u1: f32 = 1.0 - rng.random::<f32>();
            let u2: f32 = rng.random::<f32>();
            data.push((-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos());
        }
    }
    Ok(Tensor::from_vec(data, (batch.len(), cfg.input_channels(), h, w), device)?)
}

/// Targets of a batch: class ids [B, H, W] (u32) and normalised depth [B, 1, H, W] (0 = no return).
pub fn structure_targets(batch: &[Structure], height: usize, device: &Device) -> Result<(Tensor, Tensor)> {
    let (h, w) = (height, 2 * height);
    let mut sem = Vec::with_capacity(batch.len() * h * w);
    let mut depth = Vec::with_capacity(batch.len() * h * w);
    for s in batch {
        if s.height != h {
            return Err(ImagineError::Shape {
                model: MODEL,
                input: "target",
                expected: format!("height {h}"),
                got: vec![s.height, s.width()],
            });
        }
        sem.extend(s.semantics.iter().map(|&c| c as u32));
        depth.extend(s.depth_m.iter().map(|&d| if d > 0.0 && d < DEPTH_SCALE_M { d / DEPTH_SCALE_M } else { 0.0 }));
    }
    let n = batch.len();
    Ok((Tensor::from_vec(sem, (n, h, w), device)?, Tensor::from_vec(depth, (n, 1, h, w), device)?))
}

/// The structure generator. Keys: `stem`, `down.{l}.{conv,res}`, `up.{l}.{conv,res}`, `final` (C_F),
/// `shortcut` (C_S), `gate.{0,1}` (C_G).
#[derive(Debug, Clone)]
pub struct Inpainter {
    cfg: InpaintConfig,
    stem: ConvNormAct,
    down: Vec<(ConvNormAct, ResBlock)>,
    up: Vec<(ConvNormAct, ResBlock)>,
    final_conv: Conv,
    shortcut: Conv,
    gate: (Conv, Conv),
}

/// The structure generator's output: semantic logits [B, classes, H, W] and depth / 10 m in (0, 1) [B, 1, H, W].
#[derive(Debug, Clone)]
pub struct InpaintOutput {
    pub logits: Tensor,
    pub depth: Tensor,
    /// The gate σ [B, 1, H, W] (1 = trust the projected input).
    pub gate: Tensor,
}

impl Inpainter {
    pub fn load(vb: VarBuilder, cfg: &InpaintConfig) -> Result<Self> {
        cfg.validate()?;
        let w = weights(MODEL);
        let cin = cfg.input_channels();
        let out = cfg.classes + 1;
        let stem = ConvNormAct::load(vb.pp("stem"), ConvSpec::same3(cin, cfg.channels(0))).map_err(&w)?;
        let mut down = Vec::new();
        let mut up = Vec::new();
        for l in 1..=cfg.levels {
            let (a, b) = (cfg.channels(l - 1), cfg.channels(l));
            let vbl = vb.pp(format!("down.{l}"));
            down.push((
                ConvNormAct::load(vbl.pp("conv"), ConvSpec::same3(a, b).stride(2)).map_err(&w)?,
                ResBlock::load(vbl.pp("res"), b).map_err(&w)?,
            ));
            let vbl = vb.pp(format!("up.{l}"));
            up.push((
                ConvNormAct::load(vbl.pp("conv"), ConvSpec::same3(b + a, a)).map_err(&w)?,
                ResBlock::load(vbl.pp("res"), a).map_err(&w)?,
            ));
        }
        let c0 = cfg.channels(0);
        Ok(Self {
            cfg: cfg.clone(),
            stem,
            down,
            up,
            final_conv: Conv::load(vb.pp("final"), ConvSpec::same3(c0, out)).map_err(&w)?,
            shortcut: Conv::load(vb.pp("shortcut"), ConvSpec::same3(cin, out)).map_err(&w)?,
            gate: (
                Conv::load(vb.pp("gate.0"), ConvSpec::same3(cin, c0)).map_err(&w)?,
                Conv::load(vb.pp("gate.1"), ConvSpec::same3(c0, 1)).map_err(&w)?,
            ),
        })
    }

    pub fn config(&self) -> &InpaintConfig {
        &self.cfg
    }

    /// `x`: [B, input_channels, H, 2H] as [`structure_input`] builds it.
    pub fn forward(&self, x: &Tensor) -> Result<InpaintOutput> {
        let h = self.cfg.height;
        check_dims(MODEL, "structure", x, &[None, Some(self.cfg.input_channels()), Some(h), Some(2 * h)])?;
        check_finite(MODEL, "structure", x)?;
        let mut skips = vec![self.stem.forward(x)?];
        for (conv, res) in &self.down {
            let y = res.forward(&conv.forward(skips.last().expect("stem pushed"))?)?;
            skips.push(y);
        }
        let mut y = skips.pop().expect("levels ≥ 0");
        for (conv, res) in self.up.iter().rev() {
            let skip = skips.pop().expect("one skip per level");
            y = res.forward(&conv.forward(&Tensor::cat(&[&upsample2(&y)?, &skip], 1)?)?)?;
        }
        let c_f = self.final_conv.forward(&y)?;
        let c_s = self.shortcut.forward(x)?;
        let gate = sigmoid(&self.gate.1.forward(&self.gate.0.forward(x)?.relu()?)?)?;
        let blend = (c_s.broadcast_mul(&gate)? + c_f.broadcast_mul(&(1.0 - &gate)?)?)?;
        let k = self.cfg.classes;
        Ok(InpaintOutput { logits: blend.narrow(1, 0, k)?, depth: sigmoid(&blend.narrow(1, k, 1)?)?, gate })
    }
}

/// The terms of the inpaint loss.
#[derive(Debug, Clone)]
pub struct InpaintLoss {
    pub total: Tensor,
    pub cross_entropy: Tensor,
    pub depth_l1: Tensor,
}

/// `λ·CE(semantics) + (1 − λ)·L1(depth)`; the L1 is averaged over target pixels with a return (0 < d < 1, as
/// SE3DS masks it) and is 0 when there are none. `target_semantics` [B, H, W] u32, `target_depth` [B, 1, H, W].
pub fn inpaint_loss(
    out: &InpaintOutput,
    target_semantics: &Tensor,
    target_depth: &Tensor,
    lambda: f64,
) -> Result<InpaintLoss> {
    let (b, k, h, w) = out.logits.dims4()?;
    check_dims(MODEL, "target_semantics", target_semantics, &[Some(b), Some(h), Some(w)])?;
    check_dims(MODEL, "target_depth", target_depth, &[Some(b), Some(1), Some(h), Some(w)])?;
    check_finite(MODEL, "target_depth", target_depth)?;
    let cross_entropy = cross_entropy_2d(&out.logits, target_semantics, k)?;
    let valid = target_depth.gt(0.0)?.to_dtype(DType::F32)?;
    let count = valid.sum_all()?.to_scalar::<f32>()?;
    let depth_l1 = if count > 0.0 {
        ((&out.depth - target_depth)?.abs()? * &valid)?.sum_all()?.affine(1.0 / count as f64, 0.0)?
    } else {
        Tensor::new(0f32, out.depth.device())?
    };
    let total = ((&cross_entropy * lambda)? + (&depth_l1 * (1.0 - lambda))?)?;
    Ok(InpaintLoss { total, cross_entropy, depth_l1 })
}

/// Mean per-pixel cross-entropy of logits [B, K, H, W] against ids [B, H, W] (u32).
pub(crate) fn cross_entropy_2d(logits: &Tensor, targets: &Tensor, classes: usize) -> Result<Tensor> {
    let flat = logits.permute((0, 2, 3, 1))?.reshape(((), classes))?;
    let ids = targets.flatten_all()?.to_dtype(DType::U32)?;
    let max = ids.max(0)?.to_scalar::<u32>()? as usize;
    if max >= classes {
        return Err(ImagineError::UnknownId { what: "target semantics", id: max, len: classes });
    }
    Ok(candle_nn::loss::cross_entropy(&flat, &ids)?)
}

//! The image generator: a SPADE generator conditioned on imagined semantics + depth and on the guidance RGB
//! projected from history (Pathdreamer's `WCSPADEGenerator` with Multi-SPADE blocks), a multi-scale PatchGAN
//! discriminator for training, and the GAN losses (hinge, discriminator feature matching, L1, a perceptual hook).

use std::sync::Mutex;

use candle_core::Tensor;
use candle_nn::{Init, VarBuilder};
use serde::{Deserialize, Serialize};

use crate::error::{ImagineError, Result, check_dims, check_finite};
use crate::nn::{Conv, ConvSpec, Pad, instance_norm, leaky_relu, resize_nearest, upsample2, weights};

const GEN: &str = "spade";
const DIS: &str = "discriminator";

/// Shape of the SPADE generator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpadeConfig {
    /// Semantic classes of the conditioning map (one-hot, plus one depth channel).
    pub classes: usize,
    /// Output height H (width 2H); a multiple of 2^upsamples.
    pub height: usize,
    /// Channels at full resolution; `base · 2^k` k levels below it, capped at `max_channels`.
    pub base_channels: usize,
    pub max_channels: usize,
    /// ×2 upsamplings of the trunk; it starts at H / 2^upsamples (Pathdreamer: 5, from H/32).
    pub upsamples: usize,
    /// Hidden channels of each SPADE conditioning branch (Pathdreamer: 128).
    pub spade_hidden: usize,
}

impl Default for SpadeConfig {
    fn default() -> Self {
        Self { classes: 42, height: 64, base_channels: 16, max_channels: 64, upsamples: 4, spade_hidden: 16 }
    }
}

impl SpadeConfig {
    pub fn tiny() -> Self {
        Self { classes: 6, height: 8, base_channels: 4, max_channels: 8, upsamples: 2, spade_hidden: 4 }
    }
    /// Channels of the conditioning map: one-hot classes ⊕ depth.
    pub fn structure_channels(&self) -> usize {
        self.classes + 1
    }
    fn channels(&self, level: usize) -> usize {
        (self.base_channels << (self.upsamples - level)).min(self.max_channels)
    }
    fn validate(&self) -> Result<()> {
        if self.classes == 0 || self.base_channels == 0 || self.spade_hidden == 0 {
            return Err(ImagineError::Config { model: GEN, field: "classes/base_channels", reason: "zero".into() });
        }
        if self.height == 0 || !self.height.is_multiple_of(1 << self.upsamples) {
            return Err(ImagineError::Config {
                model: GEN,
                field: "height",
                reason: format!("{} is not a positive multiple of 2^{}", self.height, self.upsamples),
            });
        }
        Ok(())
    }
}

/// A partial convolution (Liu et al. 2018): convolve `x·m`, rescale by `k² / Σm` over the window, zero where
/// the window saw no valid pixel.
#[derive(Debug, Clone)]
struct PartialConv {
    conv: Conv,
    ones: Tensor,
}

impl PartialConv {
    fn load(vb: VarBuilder, spec: ConvSpec) -> candle_core::Result<Self> {
        let k = spec.kernel;
        let ones = Tensor::ones((1, 1, k, k), candle_core::DType::F32, vb.device())?;
        Ok(Self { conv: Conv::load(vb, ConvSpec { bias: false, ..spec })?, ones })
    }

    fn forward(&self, x: &Tensor, mask: &Tensor) -> Result<Tensor> {
        let spec = self.conv.spec();
        let y = self.conv.forward(&x.broadcast_mul(mask)?)?;
        let msum = crate::nn::pad2d(mask, spec.pad)?.conv2d(&self.ones, 0, spec.stride, 1, 1)?;
        let seen = msum.gt(0.0)?.to_dtype(candle_core::DType::F32)?;
        let scale = ((msum.clamp(1.0, f64::MAX)?.recip()? * (spec.kernel * spec.kernel) as f64)? * seen)?;
        Ok(y.broadcast_mul(&scale)?)
    }
}

/// Multi-SPADE: parameter-free instance norm of x, modulated by the structure (γ_s, β_s), then by the guidance
/// RGB through a partial convolution (γ_g, β_g). Keys: `seg.{shared,gamma,beta}`, `guide.{shared,gamma,beta}`.
#[derive(Debug, Clone)]
struct MultiSpade {
    seg: (Conv, Conv, Conv),
    guide: (PartialConv, Conv, Conv),
}

impl MultiSpade {
    fn load(vb: VarBuilder, cfg: &SpadeConfig, channels: usize) -> candle_core::Result<Self> {
        let h = cfg.spade_hidden;
        let s = vb.pp("seg");
        let g = vb.pp("guide");
        Ok(Self {
            seg: (
                Conv::load(s.pp("shared"), ConvSpec::same3(cfg.structure_channels(), h))?,
                Conv::load(s.pp("gamma"), ConvSpec::same3(h, channels))?,
                Conv::load(s.pp("beta"), ConvSpec::same3(h, channels))?,
            ),
            guide: (
                PartialConv::load(g.pp("shared"), ConvSpec::same3(3, h))?,
                Conv::load(g.pp("gamma"), ConvSpec::same3(h, channels))?,
                Conv::load(g.pp("beta"), ConvSpec::same3(h, channels))?,
            ),
        })
    }

    fn forward(&self, x: &Tensor, cond: &Conditioning) -> Result<Tensor> {
        let (_, _, h, w) = x.dims4()?;
        let seg = resize_nearest(&cond.structure, h, w)?;
        let rgb = resize_nearest(&cond.guide_rgb, h, w)?;
        let mask = resize_nearest(&cond.guide_mask, h, w)?;
        let a = self.seg.0.forward(&seg)?.relu()?;
        let y = (instance_norm(x)?.broadcast_mul(&(self.seg.1.forward(&a)? + 1.0)?)? + self.seg.2.forward(&a)?)?;
        let g = self.guide.0.forward(&rgb, &mask)?.relu()?;
        Ok((y.broadcast_mul(&(self.guide.1.forward(&g)? + 1.0)?)? + self.guide.2.forward(&g)?)?)
    }
}

/// MultiSPADE residual block (in → out). Keys: `norm_0`, `conv_0`, `norm_1`, `conv_1`, and `norm_s`, `conv_s`
/// (learned shortcut) when in ≠ out.
#[derive(Debug, Clone)]
struct SpadeResBlock {
    norm_0: MultiSpade,
    conv_0: Conv,
    norm_1: MultiSpade,
    conv_1: Conv,
    shortcut: Option<(MultiSpade, Conv)>,
}

impl SpadeResBlock {
    fn load(vb: VarBuilder, cfg: &SpadeConfig, cin: usize, cout: usize) -> candle_core::Result<Self> {
        let mid = cin.min(cout);
        let shortcut = if cin != cout {
            Some((
                MultiSpade::load(vb.pp("norm_s"), cfg, cin)?,
                Conv::load(
                    vb.pp("conv_s"),
                    ConvSpec { kernel: 1, pad: Pad::Zeros(0), bias: false, ..ConvSpec::same3(cin, cout) },
                )?,
            ))
        } else {
            None
        };
        Ok(Self {
            norm_0: MultiSpade::load(vb.pp("norm_0"), cfg, cin)?,
            conv_0: Conv::load(vb.pp("conv_0"), ConvSpec::same3(cin, mid))?,
            norm_1: MultiSpade::load(vb.pp("norm_1"), cfg, mid)?,
            conv_1: Conv::load(vb.pp("conv_1"), ConvSpec::same3(mid, cout))?,
            shortcut,
        })
    }

    fn forward(&self, x: &Tensor, cond: &Conditioning) -> Result<Tensor> {
        let s = match &self.shortcut {
            Some((n, c)) => c.forward(&n.forward(x, cond)?)?,
            None => x.clone(),
        };
        let y = self.conv_0.forward(&leaky_relu(&self.norm_0.forward(x, cond)?, 0.2)?)?;
        let y = self.conv_1.forward(&leaky_relu(&self.norm_1.forward(&y, cond)?, 0.2)?)?;
        Ok((s + y)?)
    }
}

/// What the generator is conditioned on, all at the output size.
#[derive(Debug, Clone)]
pub struct Conditioning {
    /// One-hot imagined semantics ⊕ imagined depth / 10 m: [B, classes + 1, H, 2H].
    pub structure: Tensor,
    /// Guidance RGB projected from history, in [0, 1]: [B, 3, H, 2H].
    pub guide_rgb: Tensor,
    /// Where a history point landed (1) or not (0): [B, 1, H, 2H].
    pub guide_mask: Tensor,
}

impl Conditioning {
    /// Builds the structure map from class ids (row-major H × 2H per sample) and depth / 10 m [B, 1, H, 2H].
    pub fn from_semantics(
        semantics: &[Vec<u8>],
        depth: &Tensor,
        guide_rgb: Tensor,
        guide_mask: Tensor,
        classes: usize,
    ) -> Result<Self> {
        let (b, _, h, w) = depth.dims4()?;
        if semantics.len() != b {
            return Err(ImagineError::LengthMismatch { what: "spade semantics", left: semantics.len(), right: b });
        }
        let mut data = Vec::with_capacity(b * classes * h * w);
        for s in semantics {
            if s.len() != h * w {
                return Err(ImagineError::LengthMismatch {
                    what: "spade semantics pixels",
                    left: s.len(),
                    right: h * w,
                });
            }
            data.extend(crate::nn::one_hot_channels(s, classes, "spade semantics")?);
        }
        let onehot = Tensor::from_vec(data, (b, classes, h, w), depth.device())?;
        Ok(Self { structure: Tensor::cat(&[&onehot, depth], 1)?, guide_rgb, guide_mask })
    }
}

/// The SPADE generator. Keys: `head` (guidance RGB ⊕ mask at the trunk's size → channels), `blocks.{i}`,
/// `out`. Output RGB in [0, 1] as `(tanh + 1) / 2`.
#[derive(Debug, Clone)]
pub struct SpadeGenerator {
    cfg: SpadeConfig,
    head: Conv,
    blocks: Vec<SpadeResBlock>,
    out: Conv,
}

impl SpadeGenerator {
    pub fn load(vb: VarBuilder, cfg: &SpadeConfig) -> Result<Self> {
        cfg.validate()?;
        let w = weights(GEN);
        let head = Conv::load(vb.pp("head"), ConvSpec::same3(4, cfg.channels(0))).map_err(&w)?;
        let mut blocks =
            vec![SpadeResBlock::load(vb.pp("blocks.0"), cfg, cfg.channels(0), cfg.channels(0)).map_err(&w)?];
        for l in 1..=cfg.upsamples {
            blocks.push(
                SpadeResBlock::load(vb.pp(format!("blocks.{l}")), cfg, cfg.channels(l - 1), cfg.channels(l))
                    .map_err(&w)?,
            );
        }
        let out = Conv::load(vb.pp("out"), ConvSpec::same3(cfg.channels(cfg.upsamples), 3)).map_err(&w)?;
        Ok(Self { cfg: cfg.clone(), head, blocks, out })
    }

    pub fn config(&self) -> &SpadeConfig {
        &self.cfg
    }

    /// RGB [B, 3, H, 2H] in [0, 1].
    pub fn forward(&self, cond: &Conditioning) -> Result<Tensor> {
        let h = self.cfg.height;
        check_dims(
            GEN,
            "structure",
            &cond.structure,
            &[None, Some(self.cfg.structure_channels()), Some(h), Some(2 * h)],
        )?;
        let b = cond.structure.dim(0)?;
        check_dims(GEN, "guide_rgb", &cond.guide_rgb, &[Some(b), Some(3), Some(h), Some(2 * h)])?;
        check_dims(GEN, "guide_mask", &cond.guide_mask, &[Some(b), Some(1), Some(h), Some(2 * h)])?;
        check_finite(GEN, "structure", &cond.structure)?;
        check_finite(GEN, "guide_rgb", &cond.guide_rgb)?;
        check_finite(GEN, "guide_mask", &cond.guide_mask)?;
        let (th, tw) = (h >> self.cfg.upsamples, (2 * h) >> self.cfg.upsamples);
        let guide = Tensor::cat(&[&cond.guide_rgb.broadcast_mul(&cond.guide_mask)?, &cond.guide_mask], 1)?;
        let mut x = self.head.forward(&resize_nearest(&guide, th, tw)?)?;
        x = self.blocks[0].forward(&x, cond)?;
        for block in &self.blocks[1..] {
            x = block.forward(&upsample2(&x)?, cond)?;
        }
        let y = self.out.forward(&leaky_relu(&x, 0.2)?)?.tanh()?;
        Ok(((y + 1.0)? * 0.5)?)
    }
}

/// Shape of the multi-scale PatchGAN discriminator (training only).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DiscriminatorConfig {
    /// Input channels: RGB ⊕ the generator's conditioning structure (SPADE's conditional D).
    pub in_channels: usize,
    /// Channels of the first layer (Pathdreamer: 96); doubled per layer up to 8×.
    pub base_channels: usize,
    /// Convolution groups per PatchGAN before the final 1-channel conv (Pathdreamer: 5).
    pub layers: usize,
    /// Scales; scale s sees the input average-pooled 2×2 s times.
    pub scales: usize,
}

impl DiscriminatorConfig {
    pub fn for_generator(g: &SpadeConfig) -> Self {
        Self { in_channels: 3 + g.structure_channels(), base_channels: 16, layers: 3, scales: 2 }
    }
}

/// A convolution with one-step power-iteration spectral normalisation. The vector `u` (key `weight_u`) is
/// updated on every forward call, as in training; it is not a trainable parameter (no gradient reaches it).
#[derive(Debug)]
struct SnConv {
    conv: Conv,
    u: Mutex<Tensor>,
}

impl SnConv {
    fn load(vb: VarBuilder, spec: ConvSpec) -> candle_core::Result<Self> {
        let conv = Conv::load(vb.clone(), spec)?;
        let u = vb.get_with_hints(spec.out_channels, "weight_u", Init::Randn { mean: 0.0, stdev: 1.0 })?;
        Ok(Self { conv, u: Mutex::new(u.detach()) })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let w = self.conv.weight();
        let out = w.dim(0)?;
        let mat = w.reshape((out, ()))?;
        let detached = mat.detach();
        let mut u = self.u.lock().unwrap_or_else(|p| p.into_inner());
        let normalise =
            |t: &Tensor| -> Result<Tensor> { Ok(t.broadcast_div(&(t.sqr()?.sum_all()?.sqrt()? + 1e-10)?)?) };
        let v = normalise(&detached.t()?.matmul(&u.unsqueeze(1)?)?)?;
        let new_u = normalise(&detached.matmul(&v)?)?;
        let sigma = new_u.t()?.matmul(&mat.matmul(&v)?)?.reshape(())?;
        *u = new_u.squeeze(1)?;
        drop(u);
        self.conv.forward_with(x, &w.broadcast_div(&sigma)?)
    }
}

#[derive(Debug)]
enum DLayer {
    Plain(Conv),
    Spectral(SnConv),
}

/// One PatchGAN. Keys: `layers.{i}` (layer 0 plain, the others spectrally normalised), `out`.
#[derive(Debug)]
struct PatchGan {
    layers: Vec<DLayer>,
    out: Conv,
}

impl PatchGan {
    fn load(vb: VarBuilder, cfg: &DiscriminatorConfig) -> candle_core::Result<Self> {
        let spec = |cin, cout, stride| ConvSpec {
            in_channels: cin,
            out_channels: cout,
            kernel: 4,
            stride,
            pad: Pad::Zeros(2),
            bias: true,
        };
        let mut layers =
            vec![DLayer::Plain(Conv::load(vb.pp("layers.0"), spec(cfg.in_channels, cfg.base_channels, 2))?)];
        let mut c = cfg.base_channels;
        for i in 1..cfg.layers {
            let o = (2 * c).min(8 * cfg.base_channels);
            let stride = if i + 1 == cfg.layers { 1 } else { 2 };
            layers.push(DLayer::Spectral(SnConv::load(vb.pp(format!("layers.{i}")), spec(c, o, stride))?));
            c = o;
        }
        Ok(Self { layers, out: Conv::load(vb.pp("out"), spec(c, 1, 1))? })
    }

    fn forward(&self, x: &Tensor) -> Result<Vec<Tensor>> {
        let mut feats = Vec::with_capacity(self.layers.len() + 1);
        let mut y = x.clone();
        for l in &self.layers {
            y = match l {
                DLayer::Plain(c) => leaky_relu(&c.forward(&y)?, 0.2)?,
                DLayer::Spectral(c) => leaky_relu(&instance_norm(&c.forward(&y)?)?, 0.2)?,
            };
            feats.push(y.clone());
        }
        feats.push(self.out.forward(&y)?);
        Ok(feats)
    }
}

/// Multi-scale PatchGAN discriminator. Keys: `scale_{s}.…`.
#[derive(Debug)]
pub struct Discriminator {
    cfg: DiscriminatorConfig,
    scales: Vec<PatchGan>,
}

impl Discriminator {
    pub fn load(vb: VarBuilder, cfg: &DiscriminatorConfig) -> Result<Self> {
        if cfg.scales == 0 || cfg.layers == 0 || cfg.base_channels == 0 || cfg.in_channels == 0 {
            return Err(ImagineError::Config { model: DIS, field: "scales/layers/channels", reason: "zero".into() });
        }
        let w = weights(DIS);
        let scales = (0..cfg.scales)
            .map(|s| PatchGan::load(vb.pp(format!("scale_{s}")), cfg).map_err(&w))
            .collect::<Result<_>>()?;
        Ok(Self { cfg: cfg.clone(), scales })
    }

    /// `x`: RGB ⊕ structure [B, in_channels, H, W]. Returns, per scale, every layer's output; the last is the
    /// patch logit map.
    pub fn forward(&self, x: &Tensor) -> Result<Vec<Vec<Tensor>>> {
        check_dims(DIS, "image", x, &[None, Some(self.cfg.in_channels), None, None])?;
        check_finite(DIS, "image", x)?;
        let mut out = Vec::with_capacity(self.scales.len());
        let mut y = x.clone();
        for (s, d) in self.scales.iter().enumerate() {
            if s > 0 {
                y = y.avg_pool2d(2)?;
            }
            out.push(d.forward(&y)?);
        }
        Ok(out)
    }
}

/// Hinge loss of the discriminator, averaged over scales: `mean relu(1 − D(real)) + mean relu(1 + D(fake))`
/// (SPADE's code; the paper's `min(0, −1 + D(r̂))` fake term is a slip, TRAINING_SPEC §3.3). Pass fake features
/// computed from a detached generator output.
pub fn discriminator_loss(real: &[Vec<Tensor>], fake: &[Vec<Tensor>]) -> Result<Tensor> {
    if real.len() != fake.len() || real.is_empty() {
        return Err(ImagineError::LengthMismatch { what: "discriminator scales", left: real.len(), right: fake.len() });
    }
    let mut terms = Vec::with_capacity(real.len());
    for (r, f) in real.iter().zip(fake) {
        let (r, f) = (last(r)?, last(f)?);
        terms.push(((1.0 - r)?.relu()?.mean_all()? + (f + 1.0)?.relu()?.mean_all()?)?);
    }
    Ok((Tensor::stack(&terms, 0)?.sum_all()? / real.len() as f64)?)
}

fn last(v: &[Tensor]) -> Result<&Tensor> {
    v.last().ok_or(ImagineError::Empty { what: "discriminator output", over: "layers" })
}

/// Features for the perceptual term. No pretrained VGG exists offline: the project's own view encoder will
/// implement this (TRAINING_SPEC §6); until one is passed, the generator loss has no perceptual term.
pub trait PerceptualFeatures {
    /// Feature maps of an RGB batch [B, 3, H, W] in [0, 1], each paired with its weight.
    fn features(&self, rgb: &Tensor) -> Result<Vec<(f64, Tensor)>>;
}

/// Weights of the generator loss terms (SPADE defaults: GAN 1, feature matching 10, perceptual 10).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GeneratorLossWeights {
    pub gan: f64,
    pub feature_matching: f64,
    pub l1: f64,
    pub perceptual: f64,
}

impl Default for GeneratorLossWeights {
    fn default() -> Self {
        Self { gan: 1.0, feature_matching: 10.0, l1: 10.0, perceptual: 10.0 }
    }
}

/// The terms of the generator loss.
#[derive(Debug, Clone)]
pub struct GeneratorLoss {
    pub total: Tensor,
    pub gan: Tensor,
    pub feature_matching: Tensor,
    pub l1: Tensor,
    /// `None` when no perceptual feature extractor was given.
    pub perceptual: Option<Tensor>,
}

/// Generator loss: `−mean D(fake)` (averaged over scales) + feature matching on every D layer but the last
/// (L1 against detached real features, summed over layers, averaged over scales) + L1(fake, real) + the
/// perceptual term Σ wᵢ·L1(φᵢ(fake), φᵢ(real)) when `perceptual` is given.
pub fn generator_loss(
    fake_rgb: &Tensor,
    real_rgb: &Tensor,
    d_real: &[Vec<Tensor>],
    d_fake: &[Vec<Tensor>],
    weights: &GeneratorLossWeights,
    perceptual: Option<&dyn PerceptualFeatures>,
) -> Result<GeneratorLoss> {
    if fake_rgb.dims() != real_rgb.dims() {
        return Err(ImagineError::Shape {
            model: GEN,
            input: "real_rgb",
            expected: format!("{:?}", fake_rgb.dims()),
            got: real_rgb.dims().to_vec(),
        });
    }
    if d_real.len() != d_fake.len() {
        return Err(ImagineError::LengthMismatch {
            what: "discriminator scales",
            left: d_real.len(),
            right: d_fake.len(),
        });
    }
    let dev = fake_rgb.device();
    let n = d_fake.len().max(1) as f64;
    let mut gan = Tensor::new(0f32, dev)?;
    let mut fm = Tensor::new(0f32, dev)?;
    for (r, f) in d_real.iter().zip(d_fake) {
        gan = (gan - last(f)?.mean_all()?)?;
        for (rj, fj) in r.iter().zip(f).take(f.len().saturating_sub(1)) {
            fm = (fm + (fj - rj.detach())?.abs()?.mean_all()?)?;
        }
    }
    let gan = (gan / n)?;
    let fm = (fm / n)?;
    let l1 = (fake_rgb - real_rgb)?.abs()?.mean_all()?;
    let perceptual = match perceptual {
        Some(p) => {
            let (ff, fr) = (p.features(fake_rgb)?, p.features(real_rgb)?);
            let mut acc = Tensor::new(0f32, dev)?;
            for ((w, a), (_, b)) in ff.iter().zip(&fr) {
                acc = (acc + ((a - b.detach())?.abs()?.mean_all()? * *w)?)?;
            }
            Some(acc)
        }
        None => None,
    };
    let mut total = ((&gan * weights.gan)? + (&fm * weights.feature_matching)?)?;
    total = (total + (&l1 * weights.l1)?)?;
    if let Some(p) = &perceptual {
        total = (total + (p * weights.perceptual)?)?;
    }
    Ok(GeneratorLoss { total, gan, feature_matching: fm, l1, perceptual })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spectral_norm_power_iteration_by_hand() {
        // W = diag(3, 1) as a 1×1 conv; σ_max = 3. From u = (1, 1): v ∝ (3, 1), Wv ∝ (9, 1),
        // σ₁ = √82/√10 ≈ 2.8636; the iteration then converges to 3 (error ∝ (1/3)^2k).
        let dev = candle_core::Device::Cpu;
        let mut t = std::collections::HashMap::new();
        t.insert("weight".to_string(), Tensor::from_vec(vec![3f32, 0., 0., 1.], (2, 2, 1, 1), &dev).unwrap());
        t.insert("bias".to_string(), Tensor::zeros(2, candle_core::DType::F32, &dev).unwrap());
        t.insert("weight_u".to_string(), Tensor::from_vec(vec![1f32, 1.], 2, &dev).unwrap());
        let spec = ConvSpec { in_channels: 2, out_channels: 2, kernel: 1, stride: 1, pad: Pad::Zeros(0), bias: true };
        let sn = SnConv::load(crate::nn::tensors_vb(t, &dev), spec).unwrap();
        let x = Tensor::from_vec(vec![1f32, 0.], (1, 2, 1, 1), &dev).unwrap();
        let y0 = |t: Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap()[0];
        let first = y0(sn.forward(&x).unwrap());
        assert!((first - 3.0 / (82f32.sqrt() / 10f32.sqrt())).abs() < 1e-5, "{first}");
        let mut last = first;
        for _ in 0..10 {
            last = y0(sn.forward(&x).unwrap());
        }
        assert!((last - 1.0).abs() < 1e-5, "{last}");
    }
}

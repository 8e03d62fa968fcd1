//! The view encoder: a small CNN over one view's RGB + depth → a `D`-wide feature, the project's stand-in for
//! DUET's ViT-B/16 features (DESIGN §4.6), with the pre-training heads and losses on targets a procedural world
//! gives for free (objects in view, the view's semantic histogram, the room type at the viewpoint).
//!
//! Key layout (what a checkpoint holds): `encoder.conv.{i}.{weight,bias}` (3×3, stride 2, padding 1, ReLU),
//! `encoder.proj.{weight,bias}` (the flattened last map → `D`), and `heads.{objects,semantics,room}.{weight,bias}`
//! (Linear `D → classes`). The trunk keeps the coarse spatial layout (flatten, no global pooling) because where
//! something is in a view matters to navigation and to object grounding.
//!
//! One forward path: under [`crate::Backend::Autograd`] every op is differentiable (candle's conv2d has a
//! backward pass; `Linear` switches to candle ops); under `Kernels` the same keys run `Linear` on the packed
//! kernel. Inputs are host-side views ([`ViewPixels`]) turned into `[B, 4, H, W]` by [`views_tensor`], which also
//! crops and resizes (object boxes, views of another size).

use std::collections::{BTreeMap, HashMap};

use candle_core::{DType, Device, Tensor};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::Config;
use crate::error::{PolicyError, Result, input_err};
use crate::nn::Linear;
use crate::pretrain::{IGNORE_INDEX, cross_entropy, kl_div_soft};
use crate::weights::{Init, Vb, expected_keys};

/// Depth is normalised by this range, metres (Pathdreamer's 10 m; farther returns saturate).
pub const DEPTH_RANGE_M: f32 = 10.0;

/// Input channels: R, G, B, depth.
pub const INPUT_CHANNELS: usize = 4;

/// Sizes of the view encoder and its pre-training heads.
///
/// Default resolution 64 × 48 (W × H, the 4:3 of Matterport's 640 × 480 frames): a 60°-tall view then has
/// ~1.25° per pixel, about the angular resolution of a 128 × 256 panorama (1.4°), the size imagined panoramas are
/// generated at, so real views (resampled from a rendered panorama) and imagined ones carry the same detail; four
/// stride-2 convolutions leave a 4 × 3 map, coarse enough to be cheap (~3 M multiply-adds per view) and fine
/// enough to say left/right/up/down.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct ViewEncoderConfig {
    /// Input rows.
    pub height: usize,
    /// Input columns.
    pub width: usize,
    /// Output channels of each 3×3 stride-2 convolution, in order.
    pub channels: Vec<usize>,
    /// `D`: the feature width (must equal the policy's `image_feat_size`).
    pub feature_size: usize,
    /// Object categories of the multi-label "objects in view" head.
    pub num_object_classes: usize,
    /// Classes of the semantic-histogram head (mpcat40 ids).
    pub num_semantic_classes: usize,
    /// Room (region) types of the room head.
    pub num_room_types: usize,
}

impl Default for ViewEncoderConfig {
    fn default() -> Self {
        Self {
            height: 48,
            width: 64,
            channels: vec![16, 32, 64, 128],
            feature_size: 128,
            num_object_classes: 64,
            num_semantic_classes: 42,
            num_room_types: 11,
        }
    }
}

impl ViewEncoderConfig {
    /// A tiny encoder for tests (16 × 12 input, 2 convolutions, `D` = 16).
    pub fn tiny() -> Self {
        Self { height: 12, width: 16, channels: vec![8, 16], feature_size: 16, ..Self::default() }
    }

    /// Rows and columns of the last convolution's output map.
    pub fn trunk_map(&self) -> (usize, usize) {
        let shrink = |mut n: usize| {
            for _ in &self.channels {
                n = n.div_ceil(2);
            }
            n
        };
        (shrink(self.height), shrink(self.width))
    }

    /// Width of the flattened trunk output (the input of `encoder.proj`).
    pub fn trunk_size(&self) -> usize {
        let (h, w) = self.trunk_map();
        h * w * self.channels.last().copied().unwrap_or(INPUT_CHANNELS)
    }

    /// Reject sizes the encoder cannot run.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(PolicyError::Config(format!("view encoder: {m}")));
        if self.height == 0 || self.width == 0 || self.height > 1024 || self.width > 1024 {
            return bad(format!("input {}x{} is not in 1..=1024", self.width, self.height));
        }
        if self.channels.is_empty() || self.channels.contains(&0) {
            return bad(format!("channels {:?} must be non-empty and positive", self.channels));
        }
        if self.feature_size == 0 {
            return bad("feature_size is 0".into());
        }
        if self.num_object_classes == 0 || self.num_semantic_classes == 0 || self.num_room_types == 0 {
            return bad("every head needs at least one class".into());
        }
        Ok(())
    }

    /// Fail unless the features fit the policy (`feature_size == image_feat_size`, and `obj_feat_size` when the
    /// policy has objects).
    pub fn check_policy(&self, policy: &Config) -> Result<()> {
        if self.feature_size != policy.image_feat_size {
            return Err(PolicyError::Config(format!(
                "view encoder feature_size {} != policy image_feat_size {}",
                self.feature_size, policy.image_feat_size
            )));
        }
        if policy.has_objects() && self.feature_size != policy.obj_feat_size {
            return Err(PolicyError::Config(format!(
                "view encoder feature_size {} != policy obj_feat_size {}",
                self.feature_size, policy.obj_feat_size
            )));
        }
        Ok(())
    }
}

/// A 3×3, stride-2, padding-1 convolution, `weight [out, in, 3, 3]`, `bias [out]` (PyTorch layout).
#[derive(Debug, Clone)]
pub struct Conv2d {
    weight: Tensor,
    bias: Tensor,
}

impl Conv2d {
    /// Load `weight [out, in, 3, 3]` and `bias [out]`.
    pub fn load(vb: Vb, in_channels: usize, out_channels: usize) -> Result<Self> {
        let weight = vb.get(&[out_channels, in_channels, 3, 3], "weight", Init::Normal)?;
        let bias = vb.get(&[out_channels], "bias", Init::Zeros)?;
        Ok(Self { weight, bias })
    }

    /// `[B, in, H, W] → [B, out, ⌈H/2⌉, ⌈W/2⌉]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let y = x.conv2d(&self.weight, 1, 2, 1, 1)?;
        let out = self.bias.dim(0)?;
        Ok(y.broadcast_add(&self.bias.reshape((1, out, 1, 1))?)?)
    }
}

/// The trunk and projection: `[B, 4, H, W] → [B, D]`.
#[derive(Debug, Clone)]
pub struct ViewEncoder {
    conv: Vec<Conv2d>,
    proj: Linear,
    cfg: ViewEncoderConfig,
}

impl ViewEncoder {
    /// Load `conv.{i}` and `proj` under `vb` (in a checkpoint: `encoder.*`).
    pub fn load(vb: Vb, cfg: &ViewEncoderConfig) -> Result<Self> {
        cfg.validate()?;
        let mut conv = Vec::with_capacity(cfg.channels.len());
        let mut in_channels = INPUT_CHANNELS;
        for (i, &c) in cfg.channels.iter().enumerate() {
            conv.push(Conv2d::load(vb.pp("conv").pp(i), in_channels, c)?);
            in_channels = c;
        }
        let proj = Linear::load(vb.pp("proj"), cfg.trunk_size(), cfg.feature_size)?;
        Ok(Self { conv, proj, cfg: cfg.clone() })
    }

    /// The configuration.
    pub fn config(&self) -> &ViewEncoderConfig {
        &self.cfg
    }

    /// Features `[B, D]` of views `[B, 4, H, W]` (as [`views_tensor`] builds them).
    pub fn forward(&self, views: &Tensor) -> Result<Tensor> {
        let (b, c, h, w) = views.dims4().map_err(|_| {
            input_err("views", format!("expected [B, {INPUT_CHANNELS}, H, W], found {:?}", views.dims()))
        })?;
        if (c, h, w) != (INPUT_CHANNELS, self.cfg.height, self.cfg.width) {
            return Err(input_err(
                "views",
                format!(
                    "expected [B, {INPUT_CHANNELS}, {}, {}], found {:?}",
                    self.cfg.height,
                    self.cfg.width,
                    views.dims()
                ),
            ));
        }
        let mut x = views.contiguous()?;
        for conv in &self.conv {
            x = conv.forward(&x)?.relu()?;
        }
        let flat = x.reshape((b, self.cfg.trunk_size()))?;
        self.proj.forward(&flat)
    }
}

/// Pre-training heads: Linear `D → classes` each.
#[derive(Debug, Clone)]
pub struct ViewHeads {
    objects: Linear,
    semantics: Linear,
    room: Linear,
}

impl ViewHeads {
    /// Load `objects`, `semantics`, `room` under `vb` (in a checkpoint: `heads.*`).
    pub fn load(vb: Vb, cfg: &ViewEncoderConfig) -> Result<Self> {
        let d = cfg.feature_size;
        Ok(Self {
            objects: Linear::load(vb.pp("objects"), d, cfg.num_object_classes)?,
            semantics: Linear::load(vb.pp("semantics"), d, cfg.num_semantic_classes)?,
            room: Linear::load(vb.pp("room"), d, cfg.num_room_types)?,
        })
    }
}

/// What the pre-training model predicts for a batch of views.
#[derive(Debug, Clone)]
pub struct ViewPredictions {
    /// `[B, D]`.
    pub features: Tensor,
    /// `[B, objects]` multi-label logits.
    pub object_logits: Tensor,
    /// `[B, semantic classes]` logits of the histogram.
    pub semantic_logits: Tensor,
    /// `[B, room types]` logits.
    pub room_logits: Tensor,
}

/// Targets of a batch of views.
#[derive(Debug, Clone)]
pub struct ViewTargets {
    /// `[B, objects]`: 1 where the category is in view, else 0.
    pub objects: Tensor,
    /// `[B, semantic classes]`: the fraction of the view's pixels of each class (rows sum to 1).
    pub semantics: Tensor,
    /// Room type index per view; [`IGNORE_INDEX`] where the viewpoint is in no room.
    pub room: Vec<i64>,
}

/// The losses of a batch (scalars).
#[derive(Debug, Clone)]
pub struct ViewLosses {
    /// `objects + semantics + room`.
    pub total: Tensor,
    /// Multi-label binary cross-entropy with logits, mean over views and categories.
    pub objects: Tensor,
    /// `KL(histogram ‖ softmax(logits))`, mean over views.
    pub semantics: Tensor,
    /// Cross-entropy of the room type, mean over views with a room.
    pub room: Tensor,
}

/// The encoder with its pre-training heads (`encoder.*`, `heads.*`).
#[derive(Debug, Clone)]
pub struct ViewEncoderPretraining {
    /// The part the policy uses.
    pub encoder: ViewEncoder,
    heads: ViewHeads,
}

impl ViewEncoderPretraining {
    /// Load `encoder.*` and `heads.*`.
    pub fn load(vb: Vb, cfg: &ViewEncoderConfig) -> Result<Self> {
        Ok(Self { encoder: ViewEncoder::load(vb.pp("encoder"), cfg)?, heads: ViewHeads::load(vb.pp("heads"), cfg)? })
    }

    /// Features and head logits of views `[B, 4, H, W]`.
    pub fn forward(&self, views: &Tensor) -> Result<ViewPredictions> {
        let features = self.encoder.forward(views)?;
        Ok(ViewPredictions {
            object_logits: self.heads.objects.forward(&features)?,
            semantic_logits: self.heads.semantics.forward(&features)?,
            room_logits: self.heads.room.forward(&features)?,
            features,
        })
    }

    /// The pre-training losses of predictions against targets.
    pub fn losses(&self, pred: &ViewPredictions, targets: &ViewTargets) -> Result<ViewLosses> {
        let b = pred.features.dim(0)?;
        if targets.objects.dims() != pred.object_logits.dims() {
            return Err(input_err(
                "object targets",
                format!("{:?} vs logits {:?}", targets.objects.dims(), pred.object_logits.dims()),
            ));
        }
        if targets.room.len() != b {
            return Err(input_err("room targets", format!("{} labels for {b} views", targets.room.len())));
        }
        let objects = bce_with_logits(&pred.object_logits, &targets.objects)?.mean_all()?;
        let semantics = kl_div_soft(&pred.semantic_logits, &targets.semantics)?.mean_all()?;
        let labelled = targets.room.iter().filter(|&&l| l != IGNORE_INDEX).count();
        let room =
            cross_entropy(&pred.room_logits, &targets.room)?.sum_all()?.affine(1.0 / labelled.max(1) as f64, 0.0)?;
        let total = ((&objects + &semantics)? + &room)?;
        Ok(ViewLosses { total, objects, semantics, room })
    }

    /// Seeded initial weights for every key of the model: convolutions He-normal (`std = √(2 / fan_in)`, they
    /// feed ReLUs), linear layers normal with `std = √(1 / fan_in)`, biases 0. Same seed ⇒ same tensors.
    pub fn init(cfg: &ViewEncoderConfig, seed: u64, device: &Device) -> Result<HashMap<String, Tensor>> {
        let keys: BTreeMap<String, Vec<usize>> = expected_keys(|vb| Self::load(vb, cfg))?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut out = HashMap::with_capacity(keys.len());
        // BTreeMap order: the draws depend only on the key names, not on load order.
        for (key, shape) in keys {
            let n: usize = shape.iter().product();
            let data: Vec<f32> = if shape.len() == 1 {
                vec![0.0; n]
            } else {
                let fan_in: usize = shape[1..].iter().product();
                let gain = if shape.len() == 4 { 2.0 } else { 1.0 };
                let std = (gain / fan_in.max(1) as f64).sqrt();
                (0..n).map(|_| (normal(&mut rng) * std) as f32).collect()
            };
            out.insert(key, Tensor::from_vec(data, shape, device)?);
        }
        Ok(out)
    }
}

/// `max(x, 0) − x·y + log(1 + e^{−|x|})` element-wise (stable for any logit).
pub fn bce_with_logits(logits: &Tensor, targets: &Tensor) -> Result<Tensor> {
    let softplus = (logits.abs()?.neg()?.exp()? + 1.0)?.log()?;
    Ok(((logits.relu()? - (logits * targets)?)? + softplus)?)
}

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(f64::MIN_POSITIVE);
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// One view (or panorama) on the host: row-major interleaved RGB bytes and depth in metres.
#[derive(Debug, Clone, Copy)]
pub struct ViewPixels<'a> {
    /// Rows.
    pub height: usize,
    /// Columns.
    pub width: usize,
    /// `height · width · 3` bytes.
    pub rgb: &'a [u8],
    /// `height · width` ray lengths, metres (0 = no return).
    pub depth: &'a [f32],
}

/// A region of a view in its own pixel coordinates, `[x0, y0, x1, y1)` (continuous; `x1 > x0`, `y1 > y0`).
pub type PixelBox = [f64; 4];

impl ViewPixels<'_> {
    fn check(&self) -> Result<()> {
        let n = self.height * self.width;
        if n == 0 || self.rgb.len() != 3 * n || self.depth.len() != n {
            return Err(input_err(
                "view pixels",
                format!(
                    "{}x{} view with {} RGB bytes and {} depths",
                    self.width,
                    self.height,
                    self.rgb.len(),
                    self.depth.len()
                ),
            ));
        }
        if let Some(i) = self.depth.iter().position(|d| !d.is_finite() || *d < 0.0) {
            return Err(input_err("view depth", format!("pixel {i} has depth {}", self.depth[i])));
        }
        Ok(())
    }

    /// Append the encoder input `[4, H, W]` (channel-major) sampled from `region` (the whole view if `None`):
    /// the source pixel nearest each output pixel centre. RGB maps to [−1, 1], depth `d` to
    /// `min(d, 10 m) / 10 m · 2 − 1` (no return, 0, stays at −1).
    fn sample_into(&self, region: Option<PixelBox>, out_h: usize, out_w: usize, out: &mut Vec<f32>) -> Result<()> {
        self.check()?;
        let [x0, y0, x1, y1] = region.unwrap_or([0.0, 0.0, self.width as f64, self.height as f64]);
        if !(x0.is_finite() && y0.is_finite() && x1 > x0 && y1 > y0) {
            return Err(input_err("crop box", format!("[{x0}, {y0}, {x1}, {y1}) is empty or not finite")));
        }
        let src = |lo: f64, hi: f64, k: usize, n: usize, size: usize| -> usize {
            let p = lo + (k as f64 + 0.5) / n as f64 * (hi - lo);
            (p.floor().max(0.0) as usize).min(size - 1)
        };
        let cols: Vec<usize> = (0..out_w).map(|k| src(x0, x1, k, out_w, self.width)).collect();
        let rows: Vec<usize> = (0..out_h).map(|k| src(y0, y1, k, out_h, self.height)).collect();
        let start = out.len();
        out.resize(start + INPUT_CHANNELS * out_h * out_w, 0.0);
        let plane = out_h * out_w;
        for (r, &sr) in rows.iter().enumerate() {
            for (c, &sc) in cols.iter().enumerate() {
                let k = sr * self.width + sc;
                let o = start + r * out_w + c;
                for ch in 0..3 {
                    out[o + ch * plane] = f32::from(self.rgb[3 * k + ch]) / 127.5 - 1.0;
                }
                out[o + 3 * plane] = self.depth[k].min(DEPTH_RANGE_M) / DEPTH_RANGE_M * 2.0 - 1.0;
            }
        }
        Ok(())
    }
}

/// The encoder input `[B, 4, H, W]` of views, each resampled to the config's resolution (nearest pixel) from
/// the whole view or from its crop box.
pub fn views_tensor(
    views: &[(ViewPixels<'_>, Option<PixelBox>)],
    cfg: &ViewEncoderConfig,
    device: &Device,
) -> Result<Tensor> {
    let (h, w) = (cfg.height, cfg.width);
    let mut data = Vec::with_capacity(views.len() * INPUT_CHANNELS * h * w);
    for (view, region) in views {
        view.sample_into(*region, h, w, &mut data)?;
    }
    Ok(Tensor::from_vec(data, (views.len(), INPUT_CHANNELS, h, w), device)?.to_dtype(DType::F32)?)
}

/// Number of parameters of a set of tensors (e.g. [`ViewEncoderPretraining::init`]'s, or the encoder's only).
pub fn parameter_count<'a>(tensors: impl IntoIterator<Item = (&'a String, &'a Tensor)>, prefix: &str) -> usize {
    tensors.into_iter().filter(|(k, _)| k.starts_with(prefix)).map(|(_, t)| t.elem_count()).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::weights::Weights;

    fn solid(h: usize, w: usize, rgb: [u8; 3], depth: f32) -> (Vec<u8>, Vec<f32>) {
        (rgb.iter().copied().cycle().take(3 * h * w).collect(), vec![depth; h * w])
    }

    #[test]
    fn trunk_shapes_follow_the_config() {
        let cfg = ViewEncoderConfig::default();
        assert_eq!(cfg.trunk_map(), (3, 4));
        assert_eq!(cfg.trunk_size(), 3 * 4 * 128);
        let weights = Weights::from_tensors(ViewEncoderPretraining::init(&cfg, 1, &Device::Cpu).unwrap(), &Device::Cpu);
        let model = ViewEncoderPretraining::load(weights.root(), &cfg).unwrap();
        weights.ensure_all_used().unwrap();
        let (rgb, depth) = solid(48, 64, [10, 200, 30], 2.5);
        let view = ViewPixels { height: 48, width: 64, rgb: &rgb, depth: &depth };
        let x = views_tensor(&[(view, None), (view, Some([8.0, 4.0, 20.0, 40.0]))], &cfg, &Device::Cpu).unwrap();
        let pred = model.forward(&x).unwrap();
        assert_eq!(pred.features.dims(), &[2, 128]);
        assert_eq!(pred.object_logits.dims(), &[2, cfg.num_object_classes]);
        // A solid view looks the same whatever the crop.
        let f = pred.features.to_vec2::<f32>().unwrap();
        assert!(f[0].iter().zip(&f[1]).all(|(a, b)| (a - b).abs() < 1e-5));
    }

    #[test]
    fn bad_inputs_are_typed_errors() {
        let cfg = ViewEncoderConfig::tiny();
        let (rgb, mut depth) = solid(12, 16, [1, 2, 3], 1.0);
        depth[5] = f32::NAN;
        let view = ViewPixels { height: 12, width: 16, rgb: &rgb, depth: &depth };
        let err = views_tensor(&[(view, None)], &cfg, &Device::Cpu).unwrap_err();
        assert!(err.to_string().contains("pixel 5"), "{err}");
        let view = ViewPixels { height: 12, width: 15, rgb: &rgb, depth: &depth };
        assert!(views_tensor(&[(view, None)], &cfg, &Device::Cpu).is_err());
        let weights = Weights::from_tensors(ViewEncoderPretraining::init(&cfg, 1, &Device::Cpu).unwrap(), &Device::Cpu);
        let model = ViewEncoder::load(weights.root().pp("encoder"), &cfg).unwrap();
        let wrong = Tensor::zeros((1, 4, 13, 16), DType::F32, &Device::Cpu).unwrap();
        assert!(model.forward(&wrong).unwrap_err().to_string().contains("[B, 4, 12, 16]"));
        let mut policy = Config::tiny();
        policy.image_feat_size = 32;
        assert!(cfg.check_policy(&policy).is_err());
        policy.image_feat_size = 16;
        cfg.check_policy(&policy).unwrap();
    }

    #[test]
    fn nearest_resampling_reads_the_crop() {
        // Left half red, right half blue: a crop of the right half is all blue.
        let (h, w) = (4, 8);
        let mut rgb = vec![0u8; 3 * h * w];
        for r in 0..h {
            for c in 0..w {
                rgb[3 * (r * w + c) + if c < w / 2 { 0 } else { 2 }] = 255;
            }
        }
        let depth = vec![20.0; h * w];
        let cfg = ViewEncoderConfig { height: 2, width: 2, ..ViewEncoderConfig::tiny() };
        let view = ViewPixels { height: h, width: w, rgb: &rgb, depth: &depth };
        let x = views_tensor(&[(view, Some([4.0, 0.0, 8.0, 4.0]))], &cfg, &Device::Cpu).unwrap();
        let v = x.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert_eq!(&v[0..4], &[-1.0; 4]); // red
        assert_eq!(&v[8..12], &[1.0; 4]); // blue
        assert_eq!(&v[12..16], &[1.0; 4]); // depth saturates at 10 m
    }

    #[test]
    fn bce_matches_the_formula() {
        let x = Tensor::new(&[[-3.0f32, 0.0, 2.0]], &Device::Cpu).unwrap();
        let y = Tensor::new(&[[0.0f32, 1.0, 1.0]], &Device::Cpu).unwrap();
        let got = bce_with_logits(&x, &y).unwrap().to_vec2::<f32>().unwrap();
        let want = [(1.0f32 + 3f32.exp()).ln() - 3.0, 2f32.ln(), (1.0 + (-2f32).exp()).ln()];
        for (g, w) in got[0].iter().zip(want) {
            assert!((g - w).abs() < 1e-6, "{g} vs {w}");
        }
    }
}

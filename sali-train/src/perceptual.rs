//! The SPADE generator's perceptual term on the project's own view encoder: no VGG-19 weights exist offline,
//! so the feature maps φᵢ are the activations of the trained view encoder's convolutions (TRAINING_SPEC §6).
//!
//! The encoder reads RGB ⊕ depth; both images of a comparison get the same (target) depth, so the term
//! measures colour alone. Its convolutions are fully convolutional and run on whole panoramas.

use std::path::Path;

use candle_core::{Device, Tensor};
use sali_imagine::{PerceptualFeatures, conv_im2col};
use sali_policy::ViewEncoderConfig;

use crate::checkpoint::load_manifest;
use crate::error::{Result, TrainError};
use crate::view_training::{CHECKPOINT_FILE, MANIFEST_FILE};

/// Weight of each convolution's activations, shallow to deep (SPADE weights VGG's relu1_1 … relu5_1 by
/// 1/32 … 1: deeper, coarser layers count most).
pub const LAYER_WEIGHTS: [f64; 4] = [0.125, 0.25, 0.5, 1.0];

/// The frozen convolutions of a trained view encoder (`encoder.conv.{i}` of its checkpoint).
#[derive(Debug, Clone)]
pub struct EncoderPerceptual {
    /// `(weight [out, in, 3, 3], bias [out])`, stride 2, padding 1, ReLU after each.
    convs: Vec<(Tensor, Tensor)>,
}

impl EncoderPerceptual {
    /// Loads the convolutions of the view-encoder run in `dir` (its `manifest.json` and `model.safetensors`).
    pub fn load(dir: &Path) -> Result<Self> {
        let manifest = load_manifest(&dir.join(MANIFEST_FILE))?;
        let cfg: ViewEncoderConfig = manifest
            .config
            .get("encoder")
            .cloned()
            .map(serde_json::from_value)
            .transpose()
            .map_err(|e| TrainError::Config(format!("{}: encoder config: {e}", dir.display())))?
            .ok_or_else(|| TrainError::Config(format!("{}: the manifest has no encoder config", dir.display())))?;
        let path = dir.join(CHECKPOINT_FILE);
        let tensors = candle_core::safetensors::load(&path, &Device::Cpu)
            .map_err(|e| TrainError::Config(format!("{}: {e}", path.display())))?;
        let mut convs = Vec::with_capacity(cfg.channels.len());
        let mut in_channels = sali_policy::INPUT_CHANNELS;
        for (i, &out) in cfg.channels.iter().enumerate() {
            let get = |name: &str, shape: &[usize]| -> Result<Tensor> {
                let key = format!("encoder.conv.{i}.{name}");
                let t = tensors
                    .get(&key)
                    .ok_or_else(|| TrainError::Config(format!("{}: missing {key}", path.display())))?;
                if t.dims() != shape {
                    return Err(TrainError::Config(format!(
                        "{}: {key} is {:?}, expected {shape:?}",
                        path.display(),
                        t.dims()
                    )));
                }
                Ok(t.clone())
            };
            convs.push((get("weight", &[out, in_channels, 3, 3])?, get("bias", &[out])?));
            in_channels = out;
        }
        if convs.is_empty() {
            return Err(TrainError::Config(format!("{}: the encoder has no convolution", dir.display())));
        }
        Ok(Self { convs })
    }

    /// The extractor for one batch: `depth` is the target's depth / 10 m [B, 1, H, W] (0 = no return).
    pub fn with_depth<'a>(&'a self, depth: &'a Tensor) -> PerceptualBatch<'a> {
        PerceptualBatch { encoder: self, depth }
    }
}

/// [`EncoderPerceptual`] bound to one batch's depth.
#[derive(Debug)]
pub struct PerceptualBatch<'a> {
    encoder: &'a EncoderPerceptual,
    depth: &'a Tensor,
}

impl PerceptualFeatures for PerceptualBatch<'_> {
    fn features(&self, rgb: &Tensor) -> sali_imagine::Result<Vec<(f64, Tensor)>> {
        // The encoder's input scaling (`ViewPixels`): RGB and depth / 10 m mapped to [−1, 1].
        let mut x = Tensor::cat(&[&((rgb * 2.0)? - 1.0)?, &((self.depth * 2.0)? - 1.0)?], 1)?;
        let mut out = Vec::with_capacity(self.encoder.convs.len());
        for (i, (w, b)) in self.encoder.convs.iter().enumerate() {
            let padded = x.pad_with_zeros(2, 1, 1)?.pad_with_zeros(3, 1, 1)?;
            let y = conv_im2col(&padded, w, 2)?.broadcast_add(&b.reshape((1, b.dim(0)?, 1, 1))?)?.relu()?;
            out.push((LAYER_WEIGHTS[i.min(LAYER_WEIGHTS.len() - 1)], y.clone()));
            x = y;
        }
        Ok(out)
    }
}

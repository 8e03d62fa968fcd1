//! SALI's extension of DUET (paper §3.1.2): imagination nodes in the global branch and γ fusion.
//!
//! Tensors and keys this port chooses (DUET has none of them):
//!
//! * Imagination node embedding, the same structure as DUET's real node embedding with its own weights:
//!   `imag_img_embeds + imagination_encoder.gmap_step_embeddings[0] +
//!   LN(imagination_encoder.gmap_pos_embeddings(imag_pos_fts))` (step id 0: imagined nodes were never
//!   visited). Keys `imagination_encoder.gmap_pos_embeddings.{0,1}.{weight,bias}`,
//!   `imagination_encoder.gmap_step_embeddings.weight`.
//! * The tokens `[stop, real nodes, imagination nodes]` go through DUET's global cross-modal layers
//!   (shared weights) with GASA over `hybrid_pair_dists` (the hybrid graph's distances).
//! * Scores: `s^r = global_sap_head(real)`, `s^i = imagination_sap_head(imagined)` (keys
//!   `imagination_sap_head.net.{0,2,3}.*`, ClsPrediction shape).
//! * `γ_t = sigmoid(imagination_fuse_linear([V^r, V^i]))` with `V^r`, `V^i` the masked means of the
//!   real-node (stop excluded) and imagination-node embeddings (keys `imagination_fuse_linear.net.*`,
//!   input 2D), or a fixed γ.
//! * `ŝ(n) = s^r(n) + Σ_{i→n} γ_t s^i(i)` over imagination nodes i whose nearest navigable node is gmap
//!   slot n, applied to the raw global scores before DUET's `* w`, masking and global/local fusion.
//!
//! * Navigable nodes imagination merged into carry the merged feature (the memory's average of their embedding
//!   and the imagined one) in place of their embedding in the global branch.
//!
//! With no imagination tokens and no merged node the forward is DUET's, call for call, so the logits are
//! bit-identical.

use candle_core::{D, DType, Tensor};

use crate::config::Config;
use crate::cross::NodeEmbedding;
use crate::error::{Result, input_err};
use crate::fusion::{imagination_fusion, imagination_fusion_tensors};
use crate::model::{GlocalTextPathNavCMT, NavigationInputs, NavigationOutputs, TextContext};
use crate::nn::ClsPrediction;
use crate::panorama::{PanoramaInputs, PanoramaOutputs, check_finite, dims3};
use crate::weights::Vb;

/// How γ_t is obtained.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Gamma {
    /// `sigmoid(FFN([V^r, V^i]))` with learned weights (`imagination_fuse_linear`).
    Dynamic,
    /// A constant (the paper's ablation uses 0.5).
    Fixed(f32),
}

/// SALI-specific configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SaliConfig {
    /// γ mode.
    pub gamma: Gamma,
}

impl Default for SaliConfig {
    fn default() -> Self {
        Self { gamma: Gamma::Dynamic }
    }
}

/// Imagination-node inputs of one navigation step (built by `sali-graph`).
#[derive(Debug, Clone)]
pub struct ImaginationInputs {
    /// `[B, Li, D]` f32 features of the imagined nodes (pano-encoded imagined views, averaged).
    pub imag_img_embeds: Tensor,
    /// `[B, Li, 7]` f32 position features relative to the current node (as `gmap_pos_fts`).
    pub imag_pos_fts: Tensor,
    /// `[B, Li]` u8 valid imagination slots.
    pub imag_masks: Tensor,
    /// `[B, Li]` i64 gmap index of each imagination node's nearest navigable node; -1 = none left, -2 = padding.
    pub imag_nearest_gmap_idx: Tensor,
    /// `[B, Lg + Li, Lg + Li]` f32 distances over the hybrid graph (replaces `gmap_pair_dists`).
    pub hybrid_pair_dists: Tensor,
    /// Navigable nodes imagination merged into: `[B, Lg, D]` f32 merged features and `[B, Lg]` u8 which slots
    /// carry one (sali-graph's `gmap_imag_embeds` / `gmap_imag_masks`); `None` = no merged node.
    pub gmap_imag: Option<(Tensor, Tensor)>,
}

/// Outputs of a SALI navigation step.
#[derive(Debug, Clone)]
pub struct SaliOutputs {
    /// DUET's outputs, with ŝ in place of the global scores.
    pub navigation: NavigationOutputs,
    /// `[B, Li, D]` imagination node embeddings after the global layers (`None` when none were given).
    pub imag_embeds: Option<Tensor>,
    /// `[B, Lg]` raw real-node scores s^r before fusion (`None` when no imagination).
    pub real_scores: Option<Tensor>,
    /// `[B, Li]` raw imagination scores s^i (padding slots carry garbage; see `imag_masks`).
    pub imag_scores: Option<Tensor>,
    /// `[B]` γ_t per sample (`None` when no imagination).
    pub gamma: Option<Tensor>,
}

impl SaliOutputs {
    /// DUET's outputs with no imagination part.
    fn duet(navigation: NavigationOutputs) -> Self {
        Self { navigation, imag_embeds: None, real_scores: None, imag_scores: None, gamma: None }
    }
}

/// DUET plus the imagination node encoder, score head and γ head.
#[derive(Debug, Clone)]
pub struct SaliPolicy {
    duet: GlocalTextPathNavCMT,
    imagination_encoder: NodeEmbedding,
    imagination_sap_head: ClsPrediction,
    imagination_fuse_linear: Option<ClsPrediction>,
    sali: SaliConfig,
}

impl SaliPolicy {
    /// Load DUET's keys plus `imagination_encoder.*`, `imagination_sap_head.*` and (dynamic γ)
    /// `imagination_fuse_linear.*`.
    pub fn load(vb: Vb, cfg: &Config, sali: SaliConfig) -> Result<Self> {
        let (d, eps) = (cfg.hidden_size, cfg.layer_norm_eps);
        if let Gamma::Fixed(g) = sali.gamma
            && !(0.0..=1.0).contains(&g)
        {
            return Err(crate::PolicyError::Config(format!("fixed gamma {g} outside [0, 1]")));
        }
        Ok(Self {
            duet: GlocalTextPathNavCMT::load(vb.clone(), cfg)?,
            imagination_encoder: NodeEmbedding::load(
                vb.pp("imagination_encoder"),
                cfg,
                "gmap_pos_embeddings",
                "gmap_step_embeddings",
            )?,
            imagination_sap_head: ClsPrediction::load(vb.pp("imagination_sap_head"), d, d, eps)?,
            imagination_fuse_linear: match sali.gamma {
                Gamma::Dynamic => Some(ClsPrediction::load(vb.pp("imagination_fuse_linear"), d, 2 * d, eps)?),
                Gamma::Fixed(_) => None,
            },
            sali,
        })
    }

    /// Load a safetensors file and insist that every key in it is used — except a dynamic-γ head when γ is fixed
    /// (one checkpoint serves both rows of Table 5).
    pub fn from_safetensors(
        path: &std::path::Path,
        cfg: &Config,
        sali: SaliConfig,
        device: &candle_core::Device,
    ) -> Result<Self> {
        let weights = crate::weights::Weights::from_safetensors(path, device)?;
        let model = Self::load(weights.root(), cfg, sali)?;
        let unused: Vec<String> = weights
            .unused_keys()
            .into_iter()
            .filter(|k| !(matches!(sali.gamma, Gamma::Fixed(_)) && k.starts_with("imagination_fuse_linear.")))
            .collect();
        match unused.first() {
            None => Ok(model),
            Some(first) => Err(crate::PolicyError::UnusedWeights { count: unused.len(), first: first.clone() }),
        }
    }

    /// The DUET part.
    pub fn duet(&self) -> &GlocalTextPathNavCMT {
        &self.duet
    }

    /// Mode `language` (DUET's).
    pub fn forward_language(&self, txt_ids: &Tensor, txt_masks: &Tensor) -> Result<TextContext> {
        self.duet.forward_language(txt_ids, txt_masks)
    }

    /// Mode `panorama` (DUET's; imagined views go through it too).
    pub fn forward_panorama(&self, inp: &PanoramaInputs) -> Result<PanoramaOutputs> {
        self.duet.forward_panorama(inp)
    }

    /// Mode `navigation` over the hybrid map. `imag = None` is exactly DUET, call for call.
    ///
    /// Navigable nodes that imagination merged into (`gmap_imag_masks`) enter the global branch with the merged
    /// feature in place of their embedding (the paper's "feature updated using the average pooling"; the memory
    /// keeps that average). Imagination nodes (`Li > 0`) join the global layers as tokens and their scores are
    /// fused with γ. Under autograd every step is a tensor op ([`crate::fusion::imagination_fusion_tensors`]);
    /// otherwise the fusion runs on the host in imagination-node order.
    pub fn forward_navigation(
        &self,
        text: &TextContext,
        inp: &NavigationInputs,
        imag: Option<&ImaginationInputs>,
    ) -> Result<SaliOutputs> {
        let duet = &self.duet;
        let Some(imag) = imag else {
            return Ok(SaliOutputs::duet(duet.forward_navigation(text, inp)?));
        };
        let merged;
        let inp = match self.with_attachments(inp, imag)? {
            Some(m) => {
                merged = m;
                &merged
            }
            None => inp,
        };
        let li = imag.imag_img_embeds.dims().get(1).copied().unwrap_or(0);
        if li == 0 {
            return Ok(SaliOutputs::duet(duet.forward_navigation(text, inp)?));
        }
        let host = duet.check_navigation(text, inp)?;
        let (b, lg, _) = inp.gmap_img_embeds.dims3()?;
        let li = self.check_imagination(imag, b, lg, duet.config().hidden_size)?;
        let real = duet.global_tokens(inp)?;
        let step0 = Tensor::zeros((b, li), DType::U32, real.device())?;
        let imagined = self.imagination_encoder.forward(&imag.imag_img_embeds, &step0, &imag.imag_pos_fts)?;
        let tokens = Tensor::cat(&[&real, &imagined], 1)?;
        let masks = Tensor::cat(&[&inp.gmap_masks.to_dtype(DType::U8)?, &imag.imag_masks.to_dtype(DType::U8)?], 1)?;
        let visn_mask = duet.global_encoder().visn_mask(&masks, &imag.hybrid_pair_dists)?;
        let hybrid = duet.encode_global(text, &tokens, &visn_mask)?;
        let gmap_embeds = hybrid.narrow(1, 0, lg)?;
        let imag_embeds = hybrid.narrow(1, lg, li)?;
        let vp_embeds = duet.encode_local(text, inp)?;

        let imag_scores = self.imagination_sap_head.forward(&imag_embeds)?;
        let gamma = self.gamma(&gmap_embeds, &imag_embeds, &inp.gmap_masks, &imag.imag_masks)?;
        let nearest = imag.imag_nearest_gmap_idx.to_dtype(DType::I64)?.to_vec2::<i64>()?;
        let imag_valid: Vec<Vec<bool>> = imag
            .imag_masks
            .to_dtype(DType::U8)?
            .to_vec2::<u8>()?
            .into_iter()
            .map(|r| r.into_iter().map(|v| v != 0).collect())
            .collect();
        if duet.backend() == crate::weights::Backend::Autograd {
            let real_scores = duet.global_score_tensor(&gmap_embeds)?;
            let fused = imagination_fusion_tensors(&real_scores, &imag_scores, &gamma, &nearest, &imag_valid)?;
            let navigation = duet.finish_tensors(&host, gmap_embeds, vp_embeds, &fused, inp)?;
            return Ok(SaliOutputs {
                navigation,
                imag_embeds: Some(imag_embeds),
                real_scores: Some(real_scores),
                imag_scores: Some(imag_scores),
                gamma: Some(gamma),
            });
        }
        let real_scores = duet.global_scores(&gmap_embeds)?;
        let imag_rows = imag_scores.to_vec2::<f32>()?;
        let gamma_host = gamma.to_vec1::<f32>()?;
        let mut fused_scores = real_scores.clone();
        for i in 0..b {
            imagination_fusion(&mut fused_scores[i], &imag_rows[i], &nearest[i], &imag_valid[i], gamma_host[i])?;
        }
        let device = gmap_embeds.device().clone();
        let real_flat: Vec<f32> = real_scores.into_iter().flatten().collect();
        let navigation = duet.finish(&host, gmap_embeds, vp_embeds, fused_scores, inp)?;
        Ok(SaliOutputs {
            navigation,
            imag_embeds: Some(imag_embeds),
            real_scores: Some(Tensor::from_vec(real_flat, (b, lg), &device)?),
            imag_scores: Some(imag_scores),
            gamma: Some(gamma),
        })
    }

    /// `inp` with the merged features of navigable nodes in place of their embeddings; `None` when no node has one
    /// (so the inputs stay DUET's, bit for bit).
    fn with_attachments(&self, inp: &NavigationInputs, imag: &ImaginationInputs) -> Result<Option<NavigationInputs>> {
        let Some((embeds, masks)) = &imag.gmap_imag else { return Ok(None) };
        if embeds.dims() != inp.gmap_img_embeds.dims() || masks.dims() != inp.gmap_masks.dims() {
            return Err(input_err(
                "gmap_imag_embeds",
                format!(
                    "shapes {:?} / {:?}, expected {:?} / {:?}",
                    embeds.dims(),
                    masks.dims(),
                    inp.gmap_img_embeds.dims(),
                    inp.gmap_masks.dims()
                ),
            ));
        }
        let masks = masks.to_dtype(DType::U8)?;
        if masks.sum_all()?.to_dtype(DType::U32)?.to_scalar::<u32>()? == 0 {
            return Ok(None);
        }
        check_finite("gmap_imag_embeds", embeds)?;
        let cond = masks.unsqueeze(D::Minus1)?.broadcast_as(embeds.dims())?;
        Ok(Some(NavigationInputs { gmap_img_embeds: cond.where_cond(embeds, &inp.gmap_img_embeds)?, ..inp.clone() }))
    }

    /// γ_t per sample, `[B]`.
    fn gamma(
        &self,
        gmap_embeds: &Tensor,
        imag_embeds: &Tensor,
        gmap_masks: &Tensor,
        imag_masks: &Tensor,
    ) -> Result<Tensor> {
        let b = gmap_embeds.dim(0)?;
        match (&self.sali.gamma, &self.imagination_fuse_linear) {
            (Gamma::Fixed(g), _) => Ok(Tensor::full(*g, b, gmap_embeds.device())?),
            (Gamma::Dynamic, Some(head)) => {
                // Real nodes only: the stop token is not a place.
                let lg = gmap_masks.dim(1)?;
                let node_masks = if lg > 1 {
                    let zero = Tensor::zeros((b, 1), DType::F32, gmap_embeds.device())?;
                    Tensor::cat(&[&zero, &gmap_masks.to_dtype(DType::F32)?.narrow(1, 1, lg - 1)?], 1)?
                } else {
                    Tensor::zeros((b, 1), DType::F32, gmap_embeds.device())?
                };
                let v_real = masked_mean(gmap_embeds, &node_masks)?;
                let v_imag = masked_mean(imag_embeds, &imag_masks.to_dtype(DType::F32)?)?;
                let x = Tensor::cat(&[&v_real, &v_imag], D::Minus1)?;
                Ok(candle_nn::ops::sigmoid(&head.forward(&x)?)?)
            }
            (Gamma::Dynamic, None) => {
                Err(crate::PolicyError::Config("dynamic gamma without imagination_fuse_linear".into()))
            }
        }
    }

    fn check_imagination(&self, im: &ImaginationInputs, b: usize, lg: usize, d: usize) -> Result<usize> {
        let (bi, li, di) = dims3("imag_img_embeds", &im.imag_img_embeds)?;
        if bi != b || di != d {
            return Err(input_err(
                "imag_img_embeds",
                format!("shape {:?}, expected [{b}, Li, {d}]", im.imag_img_embeds.dims()),
            ));
        }
        let pos = self.duet.config().angle_feat_size + 3;
        for (name, t, shape) in [
            ("imag_pos_fts", &im.imag_pos_fts, vec![b, li, pos]),
            ("imag_masks", &im.imag_masks, vec![b, li]),
            ("imag_nearest_gmap_idx", &im.imag_nearest_gmap_idx, vec![b, li]),
            ("hybrid_pair_dists", &im.hybrid_pair_dists, vec![b, lg + li, lg + li]),
        ] {
            if t.dims() != shape.as_slice() {
                return Err(input_err(name, format!("shape {:?}, expected {shape:?}", t.dims())));
            }
        }
        check_finite("imag_img_embeds", &im.imag_img_embeds)?;
        check_finite("imag_pos_fts", &im.imag_pos_fts)?;
        check_finite("hybrid_pair_dists", &im.hybrid_pair_dists)?;
        Ok(li)
    }
}

/// Mean of `x [B, L, D]` over rows where `masks [B, L]` is 1 (zeros when no row is valid).
fn masked_mean(x: &Tensor, masks: &Tensor) -> Result<Tensor> {
    let m = masks.unsqueeze(D::Minus1)?;
    let sum = x.broadcast_mul(&m)?.sum(1)?;
    let count = masks.sum_keepdim(1)?.clamp(1.0, f64::MAX)?;
    Ok(sum.broadcast_div(&count)?)
}

/// SALI's weights started from a trained DUET checkpoint (what `cargo xtask train sali` fine-tunes from): DUET's keys
/// unchanged; the imagination node encoder a copy of the global map's node embedding
/// (`global_encoder.gmap_{pos,step}_embeddings`), the imagination score head a copy of `global_sap_head`, so an
/// imagined node is first embedded and scored as a real one would be; the γ head's hidden layers a copy of
/// `sap_fuse_linear`'s (same shape, `[2D] → D`) and its output layer zero, so γ starts at sigmoid(0) = 0.5 — the
/// paper's fixed γ — and training moves it.
pub fn sali_init_from_duet(
    duet: &std::collections::HashMap<String, Tensor>,
) -> Result<std::collections::HashMap<String, Tensor>> {
    let get = |k: &str| {
        duet.get(k).cloned().ok_or_else(|| crate::PolicyError::Config(format!("DUET checkpoint has no `{k}`")))
    };
    let mut out = duet.clone();
    const HEAD: [&str; 6] = ["net.0.weight", "net.0.bias", "net.2.weight", "net.2.bias", "net.3.weight", "net.3.bias"];
    let embedding = ["0.weight", "0.bias", "1.weight", "1.bias"].map(|k| format!("gmap_pos_embeddings.{k}"));
    let copies = embedding
        .iter()
        .map(|k| (format!("imagination_encoder.{k}"), format!("global_encoder.{k}")))
        .chain(std::iter::once((
            "imagination_encoder.gmap_step_embeddings.weight".to_string(),
            "global_encoder.gmap_step_embeddings.weight".to_string(),
        )))
        .chain(HEAD.iter().map(|k| (format!("imagination_sap_head.{k}"), format!("global_sap_head.{k}"))));
    for (to, from) in copies {
        out.insert(to, get(&from)?);
    }
    for k in ["net.0.weight", "net.0.bias", "net.2.weight", "net.2.bias"] {
        out.insert(format!("imagination_fuse_linear.{k}"), get(&format!("sap_fuse_linear.{k}"))?);
    }
    for k in ["net.3.weight", "net.3.bias"] {
        out.insert(format!("imagination_fuse_linear.{k}"), get(&format!("sap_fuse_linear.{k}"))?.zeros_like()?);
    }
    Ok(out)
}

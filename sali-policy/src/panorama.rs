//! Mode `panorama`: view (and object) features to `pano_embeds` (`img_embeddings.*`).
//!
//! Reference: `vilmodel.py` `ImageEmbeddings`, `GlocalTextPathNavCMT.forward_panorama_per_step` and
//! `transformer.py` `TransformerEncoder` (pre-LN, `normalize_before=True`) at VLN-DUET @ 93e8b23.

use candle_core::{DType, Tensor};

use crate::config::Config;
use crate::error::{Result, input_err};
use crate::nn::{Embedding, LayerNorm, Linear, attend, split_fused_heads};
use crate::weights::{Init, Vb};

/// Inputs of mode `panorama`, with DUET's batch names. Masks and ids as in the reference files.
#[derive(Debug, Clone)]
pub struct PanoramaInputs {
    /// `[B, Lview, F]` f32 view features in the agent's order (candidates first).
    pub view_img_fts: Tensor,
    /// `[B, Lobj, F]` f32 object features (REVERIE), `None` for R2R.
    pub obj_img_fts: Option<Tensor>,
    /// `[B, Lp, angle + 3]` f32 location features (views, then objects).
    pub loc_fts: Tensor,
    /// `[B, Lp]` i64/u32: 0 view, 1 candidate, 2 object.
    pub nav_types: Tensor,
    /// `[B]` i64 number of views per sample.
    pub view_lens: Tensor,
    /// `[B]` i64 number of objects per sample (REVERIE).
    pub obj_lens: Option<Tensor>,
}

/// Outputs of mode `panorama`.
#[derive(Debug, Clone)]
pub struct PanoramaOutputs {
    /// `[B, Lp, D]`; rows where `pano_masks` is 0 are not meaningful.
    pub pano_embeds: Tensor,
    /// `[B, Lp]` u8, `arange(Lp) < view_lens (+ obj_lens)`.
    pub pano_masks: Tensor,
}

/// One `pano_encoder.layers.N`: torch `TransformerEncoderLayer` run pre-LN, erf GELU.
#[derive(Debug, Clone)]
struct PanoLayer {
    /// `self_attn.in_proj_*`: rows Wq, Wk, Wv, applied as one projection.
    in_proj: Linear,
    out_proj: Linear,
    linear1: Linear,
    linear2: Linear,
    norm1: LayerNorm,
    norm2: LayerNorm,
    heads: usize,
    backend: crate::weights::Backend,
}

impl PanoLayer {
    fn load(vb: Vb, cfg: &Config) -> Result<Self> {
        let d = cfg.hidden_size;
        let att = vb.pp("self_attn");
        let w = att.get(&[3 * d, d], "in_proj_weight", Init::Normal)?;
        let b = att.get(&[3 * d], "in_proj_bias", Init::Zeros)?;
        let eps = cfg.pano_layer_norm_eps;
        Ok(Self {
            in_proj: Linear::from_parts(w, b, vb.backend())?,
            out_proj: Linear::load(att.pp("out_proj"), d, d)?,
            linear1: Linear::load(vb.pp("linear1"), d, cfg.intermediate_size)?,
            linear2: Linear::load(vb.pp("linear2"), cfg.intermediate_size, d)?,
            norm1: LayerNorm::load(vb.pp("norm1"), d, eps)?,
            norm2: LayerNorm::load(vb.pp("norm2"), d, eps)?,
            heads: cfg.num_attention_heads,
            backend: vb.backend(),
        })
    }

    /// `key_padding` is additive `[B, 1, 1, L]` with -inf at padding keys.
    fn forward(&self, x: &Tensor, key_padding: &Tensor) -> Result<Tensor> {
        let h = self.norm1.forward(x)?;
        let qkv = self.in_proj.forward(&h)?;
        let [q, k, v] = [0, 1, 2].map(|part| split_fused_heads(&qkv, part, self.heads));
        let (q, k, v) = (q?, k?, v?);
        let scale = 1.0 / ((q.dim(3)?) as f64).sqrt();
        let a = attend(&q, &k, &v, Some(key_padding), scale, self.backend)?;
        let x = (x + self.out_proj.forward(&a)?)?;
        let h = self.norm2.forward(&x)?;
        let h = self.linear2.forward(&self.linear1.forward_gelu(&h)?)?;
        Ok((x + h)?)
    }
}

/// `img_embeddings.*`: image/location/nav-type embeddings and the panorama encoder.
#[derive(Debug, Clone)]
pub struct ImageEmbeddings {
    img_linear: Linear,
    img_layer_norm: LayerNorm,
    loc_linear: Linear,
    loc_layer_norm: LayerNorm,
    nav_type_embedding: Embedding,
    layer_norm: LayerNorm,
    layers: Vec<PanoLayer>,
    norm: LayerNorm,
    loc_dim: usize,
    feat_dim: usize,
}

impl ImageEmbeddings {
    /// Load `img_embeddings.*`.
    pub fn load(vb: Vb, cfg: &Config) -> Result<Self> {
        let (d, eps) = (cfg.hidden_size, cfg.layer_norm_eps);
        let loc_dim = cfg.angle_feat_size + 3;
        let enc = vb.pp("pano_encoder");
        let layers =
            (0..cfg.num_pano_layers).map(|n| PanoLayer::load(enc.pp("layers").pp(n), cfg)).collect::<Result<_>>()?;
        Ok(Self {
            img_linear: Linear::load(vb.pp("img_linear"), cfg.image_feat_size, d)?,
            img_layer_norm: LayerNorm::load(vb.pp("img_layer_norm"), d, eps)?,
            loc_linear: Linear::load(vb.pp("loc_linear"), loc_dim, d)?,
            loc_layer_norm: LayerNorm::load(vb.pp("loc_layer_norm"), d, eps)?,
            nav_type_embedding: Embedding::load(vb.pp("nav_type_embedding"), 3, d)?,
            layer_norm: LayerNorm::load(vb.pp("layer_norm"), d, eps)?,
            layers,
            norm: LayerNorm::load(enc.pp("norm"), d, eps)?,
            loc_dim,
            feat_dim: cfg.image_feat_size,
        })
    }

    /// Mode `panorama`. `pano_type` is `embeddings.token_type_embeddings[1]`.
    pub fn forward(&self, inp: &PanoramaInputs, pano_type: &Tensor) -> Result<PanoramaOutputs> {
        let (b, lview, f) = dims3("view_img_fts", &inp.view_img_fts)?;
        if f != self.feat_dim {
            return Err(input_err("view_img_fts", format!("feature width {f}, model expects {}", self.feat_dim)));
        }
        let view_lens = lens("view_lens", &inp.view_lens, b, lview)?;
        let view_embeds = self.img_layer_norm.forward(&self.img_linear.forward(&inp.view_img_fts)?)?;
        let (img_embeds, pano_lens) = match (&inp.obj_img_fts, &inp.obj_lens) {
            (None, None) => (view_embeds, view_lens),
            (Some(obj), Some(obj_lens)) => {
                let (bo, lobj, fo) = dims3("obj_img_fts", obj)?;
                if bo != b || fo != self.feat_dim {
                    return Err(input_err(
                        "obj_img_fts",
                        format!("shape {:?}, expected [{b}, _, {}]", obj.dims(), self.feat_dim),
                    ));
                }
                let obj_lens = lens("obj_lens", obj_lens, b, lobj)?;
                let obj_embeds = self.img_layer_norm.forward(&self.img_linear.forward(obj)?)?;
                // Per sample: valid views then valid objects, zero padded (DUET's pad_tensors_wgrad).
                let pano_lens: Vec<usize> = view_lens.iter().zip(&obj_lens).map(|(v, o)| v + o).collect();
                let lp = pano_lens.iter().copied().max().unwrap_or(0);
                let d = view_embeds.dim(2)?;
                let mut rows = Vec::with_capacity(b);
                for i in 0..b {
                    let mut parts = vec![view_embeds.get(i)?.narrow(0, 0, view_lens[i])?];
                    if obj_lens[i] > 0 {
                        parts.push(obj_embeds.get(i)?.narrow(0, 0, obj_lens[i])?);
                    }
                    if pano_lens[i] < lp {
                        parts.push(Tensor::zeros((lp - pano_lens[i], d), DType::F32, view_embeds.device())?);
                    }
                    rows.push(Tensor::cat(&parts, 0)?);
                }
                (Tensor::stack(&rows, 0)?, pano_lens)
            }
            _ => return Err(input_err("obj_img_fts", "obj_img_fts and obj_lens must be given together")),
        };
        let lp = img_embeds.dim(1)?;
        let (bl, ll, fl) = dims3("loc_fts", &inp.loc_fts)?;
        if (bl, ll, fl) != (b, lp, self.loc_dim) {
            return Err(input_err(
                "loc_fts",
                format!("shape {:?}, expected [{b}, {lp}, {}]", inp.loc_fts.dims(), self.loc_dim),
            ));
        }
        check_finite("loc_fts", &inp.loc_fts)?;
        check_finite("view_img_fts", &inp.view_img_fts)?;
        if inp.nav_types.dims() != [b, lp] {
            return Err(input_err("nav_types", format!("shape {:?}, expected [{b}, {lp}]", inp.nav_types.dims())));
        }
        let nav_types = inp.nav_types.to_dtype(DType::I64)?;
        if nav_types.flatten_all()?.to_vec1::<i64>()?.iter().any(|&t| !(0..3).contains(&t)) {
            return Err(input_err("nav_types", "values must be 0, 1 or 2"));
        }
        let loc = self.loc_layer_norm.forward(&self.loc_linear.forward(&inp.loc_fts)?)?;
        let x = (img_embeds + loc)?.add(&self.nav_type_embedding.forward(&nav_types)?)?.broadcast_add(pano_type)?;
        let mut x = self.layer_norm.forward(&x)?;
        let pano_masks = length_mask(&pano_lens, lp, x.device())?;
        // torch MHA key_padding_mask: -inf on padding keys.
        let zeros = Tensor::zeros((b, lp), DType::F32, x.device())?;
        let neg_inf = Tensor::full(f32::NEG_INFINITY, (b, lp), x.device())?;
        let key_padding = pano_masks.where_cond(&zeros, &neg_inf)?.reshape((b, 1, 1, lp))?;
        for layer in &self.layers {
            x = layer.forward(&x, &key_padding)?;
        }
        Ok(PanoramaOutputs { pano_embeds: self.norm.forward(&x)?, pano_masks })
    }
}

pub(crate) fn dims3(name: &str, t: &Tensor) -> Result<(usize, usize, usize)> {
    t.dims3().map_err(|_| input_err(name, format!("expected rank 3, found shape {:?}", t.dims())))
}

/// Read `[B]` lengths and check them against the padded length.
pub(crate) fn lens(name: &str, t: &Tensor, b: usize, max: usize) -> Result<Vec<usize>> {
    if t.dims() != [b] {
        return Err(input_err(name, format!("shape {:?}, expected [{b}]", t.dims())));
    }
    let v = t.to_dtype(DType::I64)?.to_vec1::<i64>()?;
    v.iter()
        .map(|&n| {
            if n < 0 || n as usize > max {
                Err(input_err(name, format!("length {n} outside 0..={max}")))
            } else {
                Ok(n as usize)
            }
        })
        .collect()
}

/// `[B, L]` u8 mask `arange(L) < lens`.
pub(crate) fn length_mask(lens: &[usize], l: usize, device: &candle_core::Device) -> Result<Tensor> {
    let data: Vec<u8> = lens.iter().flat_map(|&n| (0..l).map(move |j| u8::from(j < n))).collect();
    Ok(Tensor::from_vec(data, (lens.len(), l), device)?)
}

/// Reject NaN or infinite features with an error naming the input.
pub(crate) fn check_finite(name: &str, t: &Tensor) -> Result<()> {
    let v = t.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?;
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(input_err(name, format!("non-finite value {} at flat index {i}", v[i])));
    }
    Ok(())
}

//! The cross-modal branches of mode `navigation`: `global_encoder.*` (map, with GASA) and `local_encoder.*`.
//!
//! Reference: `vilmodel.py` `GraphLXRTXLayer`, `CrossmodalEncoder`, `GlobalMapEncoder`, `LocalVPEncoder`
//! (VLN-DUET @ 93e8b23). Navigation never updates the text; with `use_lang2visn_attn` (pre-training) each
//! x-layer also holds the `lang_*` modules of `forward_lang2visn`, which only MLM uses.

use candle_core::{DType, Tensor};

use crate::config::Config;
use crate::error::Result;
use crate::nn::{Attention, DenseResidual, Embedding, Intermediate, KeyValue, LayerNorm, Linear};
use crate::weights::{Backend, Init, Vb};

/// `x_layers.N`: cross-attention to text, self-attention, FFN; all post-LN.
#[derive(Debug, Clone)]
pub struct XLayer {
    cross_att: Attention,
    cross_output: DenseResidual,
    self_att: Attention,
    self_output: DenseResidual,
    inter: Intermediate,
    output: DenseResidual,
    lang: Option<LangBranch>,
}

/// `lang_self_att`, `lang_inter`, `lang_output` of a pre-training x-layer (`use_lang2visn_attn`).
#[derive(Debug, Clone)]
struct LangBranch {
    self_att: Attention,
    self_output: DenseResidual,
    inter: Intermediate,
    output: DenseResidual,
}

impl XLayer {
    /// Load `visual_attention.*`, `visn_self_att.*`, `visn_inter.*`, `visn_output.*`, and with
    /// `use_lang2visn_attn` also `lang_self_att.*`, `lang_inter.*`, `lang_output.*`.
    pub fn load(vb: Vb, cfg: &Config) -> Result<Self> {
        let (d, eps, h) = (cfg.hidden_size, cfg.layer_norm_eps, cfg.num_attention_heads);
        let lang = if cfg.use_lang2visn_attn {
            Some(LangBranch {
                self_att: Attention::load_self(vb.pp("lang_self_att").pp("self"), d, h)?,
                self_output: DenseResidual::load(vb.pp("lang_self_att").pp("output"), d, d, eps)?,
                inter: Intermediate::load(vb.pp("lang_inter"), d, cfg.intermediate_size)?,
                output: DenseResidual::load(vb.pp("lang_output"), cfg.intermediate_size, d, eps)?,
            })
        } else {
            None
        };
        Ok(Self {
            lang,
            cross_att: Attention::load(vb.pp("visual_attention").pp("att"), d, d, h)?,
            cross_output: DenseResidual::load(vb.pp("visual_attention").pp("output"), d, d, eps)?,
            self_att: Attention::load_self(vb.pp("visn_self_att").pp("self"), d, h)?,
            self_output: DenseResidual::load(vb.pp("visn_self_att").pp("output"), d, d, eps)?,
            inter: Intermediate::load(vb.pp("visn_inter"), d, cfg.intermediate_size)?,
            output: DenseResidual::load(vb.pp("visn_output"), cfg.intermediate_size, d, eps)?,
        })
    }

    /// Project the (per-episode constant) text into this layer's cross-attention keys/values.
    pub fn text_key_value(&self, txt_embeds: &Tensor) -> Result<KeyValue> {
        self.cross_att.key_value(txt_embeds)
    }

    /// One layer. `txt_mask` `[B,1,1,Lt]`, `visn_mask` `[B,1,1,L]` or `[B,1,L,L]` (GASA), both additive.
    pub fn forward(&self, x: &Tensor, text: &KeyValue, txt_mask: &Tensor, visn_mask: &Tensor) -> Result<Tensor> {
        let a = self.cross_att.forward_kv(x, text, Some(txt_mask))?;
        let x = self.cross_output.forward(&a, x)?;
        let a = self.self_att.forward_self(&x, Some(visn_mask))?;
        let x = self.self_output.forward(&a, &x)?;
        let h = self.inter.forward(&x)?;
        self.output.forward(&h, &x)
    }

    /// DUET's `forward_lang2visn`: the text attends to the visual tokens through `visual_attention` (the
    /// same weights as the visual direction), then runs `lang_self_att`, `lang_inter`, `lang_output`.
    /// Masks are additive: `txt_mask [B,1,1,Lt]`, `visn_mask [B,1,1,L]`.
    pub fn forward_lang2visn(
        &self,
        txt: &Tensor,
        txt_mask: &Tensor,
        visn: &Tensor,
        visn_mask: &Tensor,
    ) -> Result<Tensor> {
        let lang = self.lang.as_ref().ok_or_else(|| {
            crate::error::PolicyError::Config("forward_lang2visn needs use_lang2visn_attn = true".into())
        })?;
        let a = self.cross_att.forward(txt, visn, Some(visn_mask))?;
        let a = self.cross_output.forward(&a, txt)?;
        let s = lang.self_att.forward_self(&a, Some(txt_mask))?;
        let a = lang.self_output.forward(&s, &a)?;
        let h = lang.inter.forward(&a)?;
        lang.output.forward(&h, &a)
    }
}

/// `encoder.x_layers.*` of one branch.
#[derive(Debug, Clone)]
pub struct CrossmodalEncoder {
    layers: Vec<XLayer>,
}

impl CrossmodalEncoder {
    /// Load `x_layers.N` for N < num_x_layers.
    pub fn load(vb: Vb, cfg: &Config) -> Result<Self> {
        let layers =
            (0..cfg.num_x_layers).map(|n| XLayer::load(vb.pp("x_layers").pp(n), cfg)).collect::<Result<_>>()?;
        Ok(Self { layers })
    }

    /// Text keys/values of every layer (cache them once per episode).
    pub fn text_key_values(&self, txt_embeds: &Tensor) -> Result<Vec<KeyValue>> {
        self.layers.iter().map(|l| l.text_key_value(txt_embeds)).collect()
    }

    /// The layers, in order.
    pub fn layers(&self) -> &[XLayer] {
        &self.layers
    }

    /// Run every layer.
    pub fn forward(&self, x: &Tensor, text: &[KeyValue], txt_mask: &Tensor, visn_mask: &Tensor) -> Result<Tensor> {
        let mut x = x.clone();
        for (layer, kv) in self.layers.iter().zip(text) {
            x = layer.forward(&x, kv, txt_mask, visn_mask)?;
        }
        Ok(x)
    }
}

/// `Sequential(Linear, BertLayerNorm)` used for position features: keys `.0.*` and `.1.*`.
#[derive(Debug, Clone)]
pub struct PosEmbedding {
    linear: Linear,
    layer_norm: LayerNorm,
}

impl PosEmbedding {
    /// Load `0.{weight,bias}` and `1.{weight,bias}`.
    pub fn load(vb: Vb, in_dim: usize, hidden: usize, eps: f64) -> Result<Self> {
        Ok(Self {
            linear: Linear::load(vb.pp(0), in_dim, hidden)?,
            layer_norm: LayerNorm::load(vb.pp(1), hidden, eps)?,
        })
    }

    /// `LN(Linear(x))`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.layer_norm.forward(&self.linear.forward(x)?)
    }
}

/// Node embedding of the global map: `img + step_emb[step] + LN(pos_linear(pos))` (no LN on the sum).
///
/// SALI's imagination node encoder has the same structure with its own weights.
#[derive(Debug, Clone)]
pub struct NodeEmbedding {
    pos_embeddings: PosEmbedding,
    step_embeddings: Embedding,
}

impl NodeEmbedding {
    /// Load `{pos_name}.{0,1}.*` and `{step_name}.weight` under `vb`.
    pub fn load(vb: Vb, cfg: &Config, pos_name: &str, step_name: &str) -> Result<Self> {
        let d = cfg.hidden_size;
        Ok(Self {
            pos_embeddings: PosEmbedding::load(vb.pp(pos_name), cfg.angle_feat_size + 3, d, cfg.layer_norm_eps)?,
            step_embeddings: Embedding::load(vb.pp(step_name), cfg.max_action_steps, d)?,
        })
    }

    /// Rows of the step table (step ids must be below it).
    pub fn max_steps(&self) -> usize {
        self.step_embeddings.rows()
    }

    /// `img_embeds [B,L,D] + step[step_ids [B,L]] + LN(pos(pos_fts [B,L,7]))`.
    pub fn forward(&self, img_embeds: &Tensor, step_ids: &Tensor, pos_fts: &Tensor) -> Result<Tensor> {
        let steps = self.step_embeddings.forward(&step_ids.to_dtype(DType::U32)?)?;
        Ok((img_embeds + steps)?.add(&self.pos_embeddings.forward(pos_fts)?)?)
    }
}

/// `global_encoder.*`: node embedding, GASA bias, cross-modal layers over the map.
#[derive(Debug, Clone)]
pub struct GlobalMapEncoder {
    node_embedding: NodeEmbedding,
    sprel: Sprel,
    encoder: CrossmodalEncoder,
}

/// `sprel_linear` (GASA's `w * d + b`).
#[derive(Debug, Clone)]
enum Sprel {
    /// No GASA (`graph_sprels = false`).
    Off,
    /// The scalars on the host, applied with one `affine` (inference).
    Host(f64, f64),
    /// The trainable `weight [1, 1]` and `bias [1]` (autograd).
    Tensors { weight: Tensor, bias: Tensor },
}

impl GlobalMapEncoder {
    /// Load `gmap_pos_embeddings`, `gmap_step_embeddings`, `sprel_linear`, `encoder`.
    pub fn load(vb: Vb, cfg: &Config) -> Result<Self> {
        let sprel = if cfg.graph_sprels {
            let s = vb.pp("sprel_linear");
            let (weight, bias) = (s.get(&[1, 1], "weight", Init::Normal)?, s.get(&[1], "bias", Init::Zeros)?);
            match vb.backend() {
                Backend::Autograd => Sprel::Tensors { weight, bias },
                Backend::Kernels => {
                    let w = weight.flatten_all()?.to_vec1::<f32>()?[0];
                    let b = bias.to_vec1::<f32>()?[0];
                    Sprel::Host(f64::from(w), f64::from(b))
                }
            }
        } else {
            Sprel::Off
        };
        Ok(Self {
            node_embedding: NodeEmbedding::load(vb.clone(), cfg, "gmap_pos_embeddings", "gmap_step_embeddings")?,
            sprel,
            encoder: CrossmodalEncoder::load(vb.pp("encoder"), cfg)?,
        })
    }

    /// The real-node embedding (tokens before the cross-modal layers).
    pub fn node_embedding(&self) -> &NodeEmbedding {
        &self.node_embedding
    }

    /// The cross-modal layers.
    pub fn encoder(&self) -> &CrossmodalEncoder {
        &self.encoder
    }

    /// Additive self-attention mask `extend_neg_masks(masks) + (w d + b)`, `[B,1,L,L]` (or `[B,1,1,L]`).
    pub fn visn_mask(&self, masks: &Tensor, pair_dists: &Tensor) -> Result<Tensor> {
        let ext = crate::nn::extend_neg_masks(masks)?;
        let (bs, l, _) = pair_dists.dims3()?;
        let sprel = match &self.sprel {
            Sprel::Off => return Ok(ext),
            // Linear(1,1) on a scalar is w*d + b; affine keeps it elementwise.
            Sprel::Host(w, b) => pair_dists.affine(*w, *b)?,
            Sprel::Tensors { weight, bias } => {
                pair_dists.broadcast_mul(&weight.reshape((1, 1, 1))?)?.broadcast_add(&bias.reshape((1, 1, 1))?)?
            }
        };
        Ok(ext.broadcast_add(&sprel.reshape((bs, 1, l, l))?)?)
    }
}

/// `local_encoder.*`: the current viewpoint's panorama tokens.
#[derive(Debug, Clone)]
pub struct LocalVpEncoder {
    vp_pos_embeddings: PosEmbedding,
    encoder: CrossmodalEncoder,
}

impl LocalVpEncoder {
    /// Load `vp_pos_embeddings`, `encoder`.
    pub fn load(vb: Vb, cfg: &Config) -> Result<Self> {
        Ok(Self {
            vp_pos_embeddings: PosEmbedding::load(
                vb.pp("vp_pos_embeddings"),
                2 * cfg.angle_feat_size + 6,
                cfg.hidden_size,
                cfg.layer_norm_eps,
            )?,
            encoder: CrossmodalEncoder::load(vb.pp("encoder"), cfg)?,
        })
    }

    /// The cross-modal layers.
    pub fn encoder(&self) -> &CrossmodalEncoder {
        &self.encoder
    }

    /// The branch's input tokens `vp_img_embeds + LN(vpos(vp_pos_fts))` (DUET's `vp_input_embedding`).
    pub fn input_embeds(&self, vp_img_embeds: &Tensor, vp_pos_fts: &Tensor) -> Result<Tensor> {
        Ok((vp_img_embeds + self.vp_pos_embeddings.forward(vp_pos_fts)?)?)
    }

    /// `vp_img_embeds + LN(vpos(vp_pos_fts))` through the layers.
    pub fn forward(
        &self,
        vp_img_embeds: &Tensor,
        vp_pos_fts: &Tensor,
        vp_masks: &Tensor,
        text: &[KeyValue],
        txt_mask: &Tensor,
    ) -> Result<Tensor> {
        let x = self.input_embeds(vp_img_embeds, vp_pos_fts)?;
        let mask = crate::nn::extend_neg_masks(vp_masks)?;
        self.encoder.forward(&x, text, txt_mask, &mask)
    }
}

//! Mode `language`: BERT embeddings and the post-LN language encoder (`embeddings.*`, `lang_encoder.*`).
//!
//! Reference: `vilmodel.py` `BertEmbeddings`, `BertLayer`, `LanguageEncoder` (VLN-DUET @ 93e8b23).

use candle_core::{DType, Tensor};

use crate::config::Config;
use crate::error::Result;
use crate::nn::{Attention, DenseResidual, Embedding, Intermediate, LayerNorm, extend_neg_masks};
use crate::weights::Vb;

/// `embeddings.*`: word, position and token-type tables plus LN. The token-type table is shared with
/// the panorama (row 1).
#[derive(Debug, Clone)]
pub struct BertEmbeddings {
    word_embeddings: Embedding,
    position_embeddings: Embedding,
    token_type_embeddings: Embedding,
    layer_norm: LayerNorm,
}

impl BertEmbeddings {
    /// Load `embeddings.*`.
    pub fn load(vb: Vb, cfg: &Config) -> Result<Self> {
        let d = cfg.hidden_size;
        Ok(Self {
            word_embeddings: Embedding::load(vb.pp("word_embeddings"), cfg.vocab_size, d)?,
            position_embeddings: Embedding::load(vb.pp("position_embeddings"), cfg.max_position_embeddings, d)?,
            token_type_embeddings: Embedding::load(vb.pp("token_type_embeddings"), cfg.type_vocab_size, d)?,
            layer_norm: LayerNorm::load(vb.pp("LayerNorm"), d, cfg.layer_norm_eps)?,
        })
    }

    /// Rows of the word table.
    pub fn vocab_size(&self) -> usize {
        self.word_embeddings.rows()
    }

    /// The word table `[vocab, D]` (the MLM decoder is tied to it).
    pub fn word_table(&self) -> &Tensor {
        self.word_embeddings.table()
    }

    /// Rows of the position table.
    pub fn max_positions(&self) -> usize {
        self.position_embeddings.rows()
    }

    /// Row `id` of the token-type table, `[D]`.
    pub fn token_type(&self, id: usize) -> Result<Tensor> {
        self.token_type_embeddings.row(id)
    }

    /// `LN(word[ids] + pos[0..L] + type[0])` for `txt_ids [B, L]`.
    pub fn forward(&self, txt_ids: &Tensor) -> Result<Tensor> {
        let (_, l) = txt_ids.dims2()?;
        let words = self.word_embeddings.forward(txt_ids)?;
        let positions = Tensor::arange(0u32, l as u32, txt_ids.device())?;
        let positions = self.position_embeddings.forward(&positions)?;
        let x = words.broadcast_add(&positions)?.broadcast_add(&self.token_type(0)?)?;
        self.layer_norm.forward(&x)
    }
}

/// `lang_encoder.layer.N`: post-LN BERT layer.
#[derive(Debug, Clone)]
pub struct BertLayer {
    self_attention: Attention,
    attention_output: DenseResidual,
    intermediate: Intermediate,
    output: DenseResidual,
}

impl BertLayer {
    /// Load `attention.{self,output}`, `intermediate`, `output`.
    pub fn load(vb: Vb, cfg: &Config) -> Result<Self> {
        let (d, eps) = (cfg.hidden_size, cfg.layer_norm_eps);
        let att = vb.pp("attention");
        Ok(Self {
            self_attention: Attention::load_self(att.pp("self"), d, cfg.num_attention_heads)?,
            attention_output: DenseResidual::load(att.pp("output"), d, d, eps)?,
            intermediate: Intermediate::load(vb.pp("intermediate"), d, cfg.intermediate_size)?,
            output: DenseResidual::load(vb.pp("output"), cfg.intermediate_size, d, eps)?,
        })
    }

    /// One layer with an additive `[B, 1, 1, L]` mask.
    pub fn forward(&self, x: &Tensor, mask: &Tensor) -> Result<Tensor> {
        let a = self.self_attention.forward_self(x, Some(mask))?;
        let a = self.attention_output.forward(&a, x)?;
        let h = self.intermediate.forward(&a)?;
        self.output.forward(&h, &a)
    }
}

/// `embeddings` + `lang_encoder`: instruction ids to `txt_embeds`.
#[derive(Debug, Clone)]
pub struct LanguageEncoder {
    layers: Vec<BertLayer>,
}

impl LanguageEncoder {
    /// Load `lang_encoder.layer.N` for N < num_l_layers.
    pub fn load(vb: Vb, cfg: &Config) -> Result<Self> {
        let layers =
            (0..cfg.num_l_layers).map(|n| BertLayer::load(vb.pp("layer").pp(n), cfg)).collect::<Result<_>>()?;
        Ok(Self { layers })
    }

    /// Run every layer over embedded text with `txt_masks [B, L]`.
    pub fn forward(&self, x: &Tensor, txt_masks: &Tensor) -> Result<Tensor> {
        let mask = extend_neg_masks(txt_masks)?;
        let mut x = x.clone();
        for layer in &self.layers {
            x = layer.forward(&x, &mask)?;
        }
        Ok(x)
    }
}

pub(crate) fn ids_u32(ids: &Tensor) -> Result<Tensor> {
    Ok(ids.to_dtype(DType::U32)?)
}

//! Building blocks shared by every encoder: Linear, two-pass LayerNorm, BERT attention, ClsPrediction.
//!
//! Reference: `map_nav_src/models/vilmodel.py` (cshizhe/VLN-DUET @ 93e8b23), classes `BertSelfAttention`,
//! `BertSelfOutput`, `BertOutAttention`, `ClsPrediction`.

use candle_core::{D, Module, Tensor};

use crate::error::Result;
use crate::weights::{Init, Vb};

/// `y = x W^T + b` with PyTorch's `[out, in]` weight layout.
#[derive(Debug, Clone)]
pub struct Linear {
    inner: candle_nn::Linear,
}

impl Linear {
    /// Load `weight [out, in]` and `bias [out]`.
    pub fn load(vb: Vb, in_dim: usize, out_dim: usize) -> Result<Self> {
        let weight = vb.get(&[out_dim, in_dim], "weight", Init::Normal)?;
        let bias = vb.get(&[out_dim], "bias", Init::Zeros)?;
        Ok(Self { inner: candle_nn::Linear::new(weight, Some(bias)) })
    }

    /// Build from tensors already sliced (the pano encoder's packed `in_proj_weight`).
    pub fn from_parts(weight: Tensor, bias: Tensor) -> Self {
        Self { inner: candle_nn::Linear::new(weight, Some(bias)) }
    }

    /// Apply to `[.., in]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        Ok(self.inner.forward(x)?)
    }
}

/// LayerNorm over the last dim with biased variance, computed in two passes.
///
/// candle's fused CPU kernel uses `E[x^2] - E[x]^2`, which loses precision against PyTorch; two passes
/// keep the port within 1e-6 of DUET.
#[derive(Debug, Clone)]
pub struct LayerNorm {
    weight: Tensor,
    bias: Tensor,
    eps: f64,
}

impl LayerNorm {
    /// Load `weight [dim]` and `bias [dim]`.
    pub fn load(vb: Vb, dim: usize, eps: f64) -> Result<Self> {
        Ok(Self { weight: vb.get(&[dim], "weight", Init::Ones)?, bias: vb.get(&[dim], "bias", Init::Zeros)?, eps })
    }

    /// Normalise `[.., dim]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mean = x.mean_keepdim(D::Minus1)?;
        let centered = x.broadcast_sub(&mean)?;
        let var = centered.sqr()?.mean_keepdim(D::Minus1)?;
        let inv_std = (var + self.eps)?.sqrt()?.recip()?;
        Ok(centered.broadcast_mul(&inv_std)?.broadcast_mul(&self.weight)?.broadcast_add(&self.bias)?)
    }
}

/// An embedding table `[rows, dim]`.
#[derive(Debug, Clone)]
pub struct Embedding {
    table: Tensor,
    rows: usize,
}

impl Embedding {
    /// Load `weight [rows, dim]`.
    pub fn load(vb: Vb, rows: usize, dim: usize) -> Result<Self> {
        Ok(Self { table: vb.get(&[rows, dim], "weight", Init::Normal)?, rows })
    }

    /// Number of rows (ids must be below it).
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// One row, `[dim]`.
    pub fn row(&self, id: usize) -> Result<Tensor> {
        Ok(self.table.get(id)?)
    }

    /// Look up ids of any shape `[..]` (u32 or i64), giving `[.., dim]`.
    pub fn forward(&self, ids: &Tensor) -> Result<Tensor> {
        let mut out_dims = ids.dims().to_vec();
        out_dims.push(self.table.dim(1)?);
        let flat = ids.flatten_all()?;
        Ok(self.table.index_select(&flat, 0)?.reshape(out_dims)?)
    }
}

/// `[B, L, D] -> [B, H, L, dh]`, contiguous for the matmuls.
pub fn split_heads(x: &Tensor, heads: usize) -> Result<Tensor> {
    let (b, l, d) = x.dims3()?;
    Ok(x.reshape((b, l, heads, d / heads))?.transpose(1, 2)?.contiguous()?)
}

/// `softmax(q k^T * scale + mask) v`, merged back to `[B, Lq, D]`.
///
/// `q`, `k`, `v` are `[B, H, L, dh]`; `mask` is additive and broadcasts to `[B, H, Lq, Lk]`.
pub fn attend(q: &Tensor, k: &Tensor, v: &Tensor, mask: Option<&Tensor>, scale: f64) -> Result<Tensor> {
    let mut scores = (q.matmul(&k.t()?)? * scale)?;
    if let Some(mask) = mask {
        scores = scores.broadcast_add(mask)?;
    }
    let probs = candle_nn::ops::softmax_last_dim(&scores)?;
    let ctx = probs.matmul(v)?;
    let (b, h, l, dh) = ctx.dims4()?;
    Ok(ctx.transpose(1, 2)?.contiguous()?.reshape((b, l, h * dh))?)
}

/// Keys and values of one attention layer, split into heads (the per-episode text cache).
#[derive(Debug, Clone)]
pub struct KeyValue {
    /// `[B, H, Lk, dh]`.
    pub key: Tensor,
    /// `[B, H, Lk, dh]`.
    pub value: Tensor,
}

/// BERT attention projections (`query`, `key`, `value`), DUET's `BertSelfAttention` / `BertOutAttention`.
#[derive(Debug, Clone)]
pub struct Attention {
    query: Linear,
    key: Linear,
    value: Linear,
    heads: usize,
    scale: f64,
}

impl Attention {
    /// Load `{query,key,value}.{weight,bias}`; `ctx_dim` is the width of the key/value input.
    pub fn load(vb: Vb, hidden: usize, ctx_dim: usize, heads: usize) -> Result<Self> {
        Ok(Self {
            query: Linear::load(vb.pp("query"), hidden, hidden)?,
            key: Linear::load(vb.pp("key"), ctx_dim, hidden)?,
            value: Linear::load(vb.pp("value"), ctx_dim, hidden)?,
            heads,
            scale: 1.0 / ((hidden / heads) as f64).sqrt(),
        })
    }

    /// Project a context once (cacheable when the context is fixed).
    pub fn key_value(&self, ctx: &Tensor) -> Result<KeyValue> {
        Ok(KeyValue {
            key: split_heads(&self.key.forward(ctx)?, self.heads)?,
            value: split_heads(&self.value.forward(ctx)?, self.heads)?,
        })
    }

    /// Attend from `x` to a projected context.
    pub fn forward_kv(&self, x: &Tensor, kv: &KeyValue, mask: Option<&Tensor>) -> Result<Tensor> {
        let q = split_heads(&self.query.forward(x)?, self.heads)?;
        attend(&q, &kv.key, &kv.value, mask, self.scale)
    }

    /// Attend from `x` to `ctx`.
    pub fn forward(&self, x: &Tensor, ctx: &Tensor, mask: Option<&Tensor>) -> Result<Tensor> {
        let kv = self.key_value(ctx)?;
        self.forward_kv(x, &kv, mask)
    }
}

/// Post-LN residual `LN(dense(h) + residual)`: DUET's `BertSelfOutput` / `BertOutput`.
#[derive(Debug, Clone)]
pub struct DenseResidual {
    dense: Linear,
    layer_norm: LayerNorm,
}

impl DenseResidual {
    /// Load `dense.*` and `LayerNorm.*`.
    pub fn load(vb: Vb, in_dim: usize, hidden: usize, eps: f64) -> Result<Self> {
        Ok(Self {
            dense: Linear::load(vb.pp("dense"), in_dim, hidden)?,
            layer_norm: LayerNorm::load(vb.pp("LayerNorm"), hidden, eps)?,
        })
    }

    /// `LN(dense(h) + residual)`.
    pub fn forward(&self, h: &Tensor, residual: &Tensor) -> Result<Tensor> {
        self.layer_norm.forward(&(self.dense.forward(h)? + residual)?)
    }
}

/// `gelu_erf(dense(x))`: DUET's `BertIntermediate` (exact erf GELU, not the tanh one).
#[derive(Debug, Clone)]
pub struct Intermediate {
    dense: Linear,
}

impl Intermediate {
    /// Load `dense.*`.
    pub fn load(vb: Vb, hidden: usize, inter: usize) -> Result<Self> {
        Ok(Self { dense: Linear::load(vb.pp("dense"), hidden, inter)? })
    }

    /// `gelu_erf(dense(x))`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        Ok(self.dense.forward(x)?.gelu_erf()?)
    }
}

/// DUET's `ClsPrediction`: `net.3(LN(relu(net.0(x))))`, one score per token.
#[derive(Debug, Clone)]
pub struct ClsPrediction {
    fc: Linear,
    layer_norm: LayerNorm,
    out: Linear,
}

impl ClsPrediction {
    /// Load `net.{0,2,3}`; `input` is the input width (hidden, or 2 x hidden for fusion heads).
    pub fn load(vb: Vb, hidden: usize, input: usize, eps: f64) -> Result<Self> {
        let net = vb.pp("net");
        Ok(Self {
            fc: Linear::load(net.pp(0), input, hidden)?,
            layer_norm: LayerNorm::load(net.pp(2), hidden, eps)?,
            out: Linear::load(net.pp(3), hidden, 1)?,
        })
    }

    /// `[.., input] -> [..]` (the trailing 1 squeezed).
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let h = self.layer_norm.forward(&self.fc.forward(x)?.relu()?)?;
        Ok(self.out.forward(&h)?.squeeze(D::Minus1)?)
    }
}

/// BERT's additive mask `(1 - m) * -10000` as `[B, 1, 1, L]` from a `[B, L]` u8/f32 mask.
pub fn extend_neg_masks(masks: &Tensor) -> Result<Tensor> {
    let (b, l) = masks.dims2()?;
    let m = masks.to_dtype(candle_core::DType::F32)?;
    // (1 - m) * -10000 == m * 10000 - 10000 exactly for m in {0, 1}.
    Ok(m.affine(10000.0, -10000.0)?.reshape((b, 1, 1, l))?)
}

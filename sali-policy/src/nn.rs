//! Building blocks shared by every encoder: Linear, two-pass LayerNorm, BERT attention, ClsPrediction.
//!
//! Reference: `map_nav_src/models/vilmodel.py` (cshizhe/VLN-DUET @ 93e8b23), classes `BertSelfAttention`,
//! `BertSelfOutput`, `BertOutAttention`, `ClsPrediction`.

use candle_core::{CpuStorage, CustomOp1, D, DType, Layout, Shape, Tensor};

use crate::error::{Result, input_err};
use crate::kernel;
use crate::weights::{Backend, Init, Vb};

/// `y = x W^T + b` with PyTorch's `[out, in]` weight layout.
///
/// Under [`Backend::Kernels`], f32 weights on the CPU are repacked once at load for
/// [`kernel::PackedLinear`] (the dense copy is dropped); other devices and dtypes keep the tensor and use
/// candle's matmul. Under [`Backend::Autograd`] the weights stay the loaded variables and every call is
/// candle ops, so gradients reach them.
#[derive(Debug, Clone)]
pub struct Linear {
    weight: LinearWeight,
}

#[derive(Debug, Clone)]
enum LinearWeight {
    /// `weight [out, in]` and `bias [out]` as loaded.
    Dense { weight: Tensor, bias: Tensor },
    /// Both repacked for the CPU kernel.
    Packed(kernel::PackedLinear),
    /// Trainable `weight [out, in]` and `bias [out]`: candle ops only (all with a backward pass).
    Autograd { weight: Tensor, bias: Tensor },
}

impl Linear {
    /// Load `weight [out, in]` and `bias [out]`.
    pub fn load(vb: Vb, in_dim: usize, out_dim: usize) -> Result<Self> {
        let weight = vb.get(&[out_dim, in_dim], "weight", Init::Normal)?;
        let bias = vb.get(&[out_dim], "bias", Init::Zeros)?;
        Self::from_parts(weight, bias, vb.backend())
    }

    /// Build from `weight [out, in]` and `bias [out]` already loaded (the pano encoder's `in_proj_*`,
    /// the stacked q/k/v of [`Attention::load_self`]).
    pub fn from_parts(weight: Tensor, bias: Tensor, backend: Backend) -> Result<Self> {
        let packable = [&weight, &bias].iter().all(|t| t.dtype() == DType::F32 && t.device().is_cpu());
        let weight = if backend == Backend::Autograd {
            LinearWeight::Autograd { weight, bias }
        } else if packable {
            let in_dim = weight.dim(1)?;
            let w = weight.flatten_all()?.to_vec1::<f32>()?;
            let b = bias.to_vec1::<f32>()?;
            LinearWeight::Packed(kernel::PackedLinear::new(&w, &b, in_dim)?)
        } else {
            LinearWeight::Dense { weight, bias }
        };
        Ok(Self { weight })
    }

    /// Apply to `[.., in]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_act(x, kernel::Activation::Identity)
    }

    /// `gelu_erf(self.forward(x))`, fused into the kernel's epilogue on the CPU (same bits).
    pub fn forward_gelu(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_act(x, kernel::Activation::GeluErf)
    }

    fn forward_act(&self, x: &Tensor, act: kernel::Activation) -> Result<Tensor> {
        let dims = x.dims();
        let in_dim = dims.last().copied().unwrap_or(0);
        let rows = x.elem_count().checked_div(in_dim).unwrap_or(0);
        let x2 = x.contiguous()?.reshape((rows, in_dim))?;
        let y = match &self.weight {
            LinearWeight::Packed(op) if x.dtype() == DType::F32 && x.device().is_cpu() => {
                x2.apply_op1_no_bwd(&op.with_activation(act))?
            }
            LinearWeight::Packed(_) => {
                let found = format!("{:?} on {:?}", x.dtype(), x.device().location());
                return Err(input_err("Linear input", format!("f32 CPU weights applied to {found}")));
            }
            LinearWeight::Dense { weight, bias } => {
                let y = x2.matmul(&weight.t()?)?.broadcast_add(bias)?;
                match act {
                    kernel::Activation::Identity => y,
                    kernel::Activation::GeluErf => gelu(&y)?,
                }
            }
            LinearWeight::Autograd { weight, bias } => {
                let y = x2.matmul(&weight.t()?)?.broadcast_add(bias)?;
                match act {
                    kernel::Activation::Identity => y,
                    kernel::Activation::GeluErf => y.gelu_erf()?,
                }
            }
        };
        // `[rows, out]` back to the input's leading dims.
        let mut out_dims = dims.to_vec();
        if let Some(last) = out_dims.last_mut() {
            *last = y.dim(1)?;
        }
        Ok(y.reshape(out_dims)?)
    }
}

/// LayerNorm over the last dim with biased variance, computed in two passes.
///
/// candle's fused CPU kernel uses `E[x^2] - E[x]^2`, which loses precision against PyTorch; two passes
/// keep the port within 1e-6 of DUET. Under [`Backend::Kernels`] on the CPU in f32 the whole norm is one
/// pass over memory ([`LayerNormF32`]) instead of ten candle ops, each with its own allocation and thread
/// hand-off; under [`Backend::Autograd`] it is the (differentiable) candle ops.
#[derive(Debug, Clone)]
pub struct LayerNorm {
    weight: Tensor,
    bias: Tensor,
    eps: f64,
    fused: Option<LayerNormF32>,
}

impl LayerNorm {
    /// Load `weight [dim]` and `bias [dim]`.
    pub fn load(vb: Vb, dim: usize, eps: f64) -> Result<Self> {
        let weight = vb.get(&[dim], "weight", Init::Ones)?;
        let bias = vb.get(&[dim], "bias", Init::Zeros)?;
        let packable = [&weight, &bias].iter().all(|t| t.dtype() == DType::F32 && t.device().is_cpu());
        let fused = if packable && vb.backend() == Backend::Kernels {
            Some(LayerNormF32 { weight: weight.to_vec1::<f32>()?.into(), bias: bias.to_vec1::<f32>()?.into(), eps })
        } else {
            None
        };
        Ok(Self { weight, bias, eps, fused })
    }

    /// Normalise `[.., dim]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        if let Some(op) = &self.fused
            && x.dtype() == DType::F32
            && x.device().is_cpu()
        {
            return Ok(x.contiguous()?.apply_op1_no_bwd(op)?);
        }
        let mean = x.mean_keepdim(D::Minus1)?;
        let centered = x.broadcast_sub(&mean)?;
        let var = centered.sqr()?.mean_keepdim(D::Minus1)?;
        let inv_std = (var + self.eps)?.sqrt()?.recip()?;
        Ok(centered.broadcast_mul(&inv_std)?.broadcast_mul(&self.weight)?.broadcast_add(&self.bias)?)
    }
}

/// Two-pass f32 LayerNorm of contiguous rows, sums in f64 (a candle custom op).
#[derive(Debug, Clone)]
pub struct LayerNormF32 {
    weight: std::sync::Arc<[f32]>,
    bias: std::sync::Arc<[f32]>,
    eps: f64,
}

impl CustomOp1 for LayerNormF32 {
    fn name(&self) -> &'static str {
        "layer-norm-f32"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let CpuStorage::F32(data) = storage else { candle_core::bail!("layer-norm-f32: not an f32 tensor") };
        let Some((start, end)) = layout.contiguous_offsets() else {
            candle_core::bail!("layer-norm-f32: non-contiguous input")
        };
        let dim = self.weight.len();
        if layout.shape().dims().last() != Some(&dim) {
            candle_core::bail!("layer-norm-f32: input {:?}, weight [{dim}]", layout.shape().dims())
        }
        let mut out = vec![0.0f32; end - start];
        let op =
            NormRows { x: &data[start..end], weight: &self.weight, bias: &self.bias, eps: self.eps, out: &mut out };
        pulp::Arch::new().dispatch(op);
        Ok((CpuStorage::F32(out), layout.shape().clone()))
    }
}

/// The rows of one LayerNorm call, vectorised by `pulp` (8 f64 partial sums per pass, fixed order).
struct NormRows<'a> {
    x: &'a [f32],
    weight: &'a [f32],
    bias: &'a [f32],
    eps: f64,
    out: &'a mut [f32],
}

impl pulp::WithSimd for NormRows<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> Self::Output {
        let NormRows { x, weight, bias, eps, out } = self;
        let dim = weight.len();
        if dim == 0 {
            return;
        }
        let n = dim as f64;
        for (row, out_row) in x.chunks_exact(dim).zip(out.chunks_exact_mut(dim)) {
            let mean = lane_sum(row, |v| v) / n;
            let var = lane_sum(row, |v| (v - mean) * (v - mean)) / n;
            let inv_std = 1.0 / (var + eps).sqrt();
            for (((o, &v), &w), &b) in out_row.iter_mut().zip(row).zip(weight).zip(bias) {
                *o = ((f64::from(v) - mean) * inv_std) as f32 * w + b;
            }
        }
    }
}

/// `sum f(x_i)` in f64 over 8 interleaved partial sums (vectorises; same order on every machine).
#[inline(always)]
fn lane_sum(row: &[f32], f: impl Fn(f64) -> f64) -> f64 {
    let mut acc = [0.0f64; 8];
    let chunks = row.chunks_exact(8);
    let tail: f64 = chunks.remainder().iter().map(|&v| f(f64::from(v))).sum();
    for chunk in chunks {
        for (a, &v) in acc.iter_mut().zip(chunk) {
            *a += f(f64::from(v));
        }
    }
    acc.iter().sum::<f64>() + tail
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

    /// The table `[rows, dim]` (tied decoders read it).
    pub fn table(&self) -> &Tensor {
        &self.table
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

/// `[B, L, D] -> [B, H, L, dh]` as a strided view (no copy; [`attend`] reads any layout).
pub fn split_heads(x: &Tensor, heads: usize) -> Result<Tensor> {
    let (b, l, d) = x.dims3()?;
    Ok(x.reshape((b, l, heads, d / heads))?.transpose(1, 2)?)
}

/// Part `part` (0 q, 1 k, 2 v) of a fused `[B, L, 3D]` projection as a `[B, H, L, dh]` view.
pub fn split_fused_heads(qkv: &Tensor, part: usize, heads: usize) -> Result<Tensor> {
    let (b, l, d3) = qkv.dims3()?;
    let dh = d3 / 3 / heads;
    Ok(qkv.reshape((b, l, 3, heads, dh))?.narrow(2, part, 1)?.squeeze(2)?.transpose(1, 2)?)
}

/// `softmax(q k^T * scale + mask) v`, merged back to `[B, Lq, D]`.
///
/// `q`, `k`, `v` are `[B, H, L, dh]`; `mask` is additive and broadcasts to `[B, H, Lq, Lk]`.
/// Under [`Backend::Kernels`], f32 on the CPU runs [`crate::attention::attend_f32`]; other devices and
/// dtypes, and [`Backend::Autograd`], use candle's (differentiable) ops.
pub fn attend(
    q: &Tensor,
    k: &Tensor,
    v: &Tensor,
    mask: Option<&Tensor>,
    scale: f64,
    backend: Backend,
) -> Result<Tensor> {
    if backend == Backend::Kernels
        && let Some(ctx) = crate::attention::attend_f32(q, k, v, mask, scale)?
    {
        return Ok(ctx);
    }
    let (q, k, v) = (q.contiguous()?, k.contiguous()?, v.contiguous()?);
    let mut scores = (q.matmul(&k.t()?)? * scale)?;
    if let Some(mask) = mask {
        scores = scores.broadcast_add(mask)?;
    }
    let probs = match backend {
        Backend::Kernels => candle_nn::ops::softmax_last_dim(&scores)?,
        Backend::Autograd => softmax(&scores)?,
    };
    let ctx = probs.matmul(&v)?;
    let (b, h, l, dh) = ctx.dims4()?;
    Ok(ctx.transpose(1, 2)?.contiguous()?.reshape((b, l, h * dh))?)
}

/// Differentiable softmax over the last dim. The row max is detached: it only shifts the exponent
/// (the gradient through it is zero in exact arithmetic) and candle's `max` backward would add noise.
pub fn softmax(x: &Tensor) -> Result<Tensor> {
    let max = x.max_keepdim(D::Minus1)?.detach();
    let e = x.broadcast_sub(&max)?.exp()?;
    Ok(e.broadcast_div(&e.sum_keepdim(D::Minus1)?)?)
}

/// `log_softmax` over the last dim (differentiable; the max is detached as in [`softmax`]).
pub fn log_softmax(x: &Tensor) -> Result<Tensor> {
    let max = x.max_keepdim(D::Minus1)?.detach();
    let shifted = x.broadcast_sub(&max)?;
    let lse = shifted.exp()?.sum_keepdim(D::Minus1)?.log()?;
    Ok(shifted.broadcast_sub(&lse)?)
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
    proj: Projections,
    heads: usize,
    scale: f64,
    backend: Backend,
}

/// Cross-attention keeps the three projections apart (keys and values come from another input);
/// self-attention stacks them into one `[3D, D]` Linear, one kernel call instead of three.
#[derive(Debug, Clone)]
enum Projections {
    Separate { query: Linear, key: Linear, value: Linear },
    Fused(Linear),
}

impl Attention {
    /// Load `{query,key,value}.{weight,bias}` for cross-attention; `ctx_dim` is the key/value input width.
    pub fn load(vb: Vb, hidden: usize, ctx_dim: usize, heads: usize) -> Result<Self> {
        let proj = Projections::Separate {
            query: Linear::load(vb.pp("query"), hidden, hidden)?,
            key: Linear::load(vb.pp("key"), ctx_dim, hidden)?,
            value: Linear::load(vb.pp("value"), ctx_dim, hidden)?,
        };
        Ok(Self { proj, heads, scale: 1.0 / ((hidden / heads) as f64).sqrt(), backend: vb.backend() })
    }

    /// Load the same keys for self-attention, stacked into one projection (same numbers: each output
    /// column is its own dot product).
    pub fn load_self(vb: Vb, hidden: usize, heads: usize) -> Result<Self> {
        let part = |name: &str| -> Result<(Tensor, Tensor)> {
            let vb = vb.pp(name);
            Ok((vb.get(&[hidden, hidden], "weight", Init::Normal)?, vb.get(&[hidden], "bias", Init::Zeros)?))
        };
        let ((wq, bq), (wk, bk), (wv, bv)) = (part("query")?, part("key")?, part("value")?);
        let backend = vb.backend();
        let scale = 1.0 / ((hidden / heads) as f64).sqrt();
        if backend == Backend::Autograd {
            // The stacked copy would be made once, here: an optimiser updates the `Var`s in place, so the forward
            // would keep the load-time values while only the Vars moved. Training reads the three keys directly.
            let proj = Projections::Separate {
                query: Linear::from_parts(wq, bq, backend)?,
                key: Linear::from_parts(wk, bk, backend)?,
                value: Linear::from_parts(wv, bv, backend)?,
            };
            return Ok(Self { proj, heads, scale, backend });
        }
        let qkv = Linear::from_parts(Tensor::cat(&[wq, wk, wv], 0)?, Tensor::cat(&[bq, bk, bv], 0)?, backend)?;
        Ok(Self { proj: Projections::Fused(qkv), heads, scale, backend })
    }

    /// Project a context once (cacheable when the context is fixed).
    pub fn key_value(&self, ctx: &Tensor) -> Result<KeyValue> {
        match &self.proj {
            Projections::Separate { key, value, .. } => Ok(KeyValue {
                key: split_heads(&key.forward(ctx)?, self.heads)?,
                value: split_heads(&value.forward(ctx)?, self.heads)?,
            }),
            Projections::Fused(qkv) => {
                let qkv = qkv.forward(ctx)?;
                Ok(KeyValue {
                    key: split_fused_heads(&qkv, 1, self.heads)?,
                    value: split_fused_heads(&qkv, 2, self.heads)?,
                })
            }
        }
    }

    /// Attend from `x` to a projected context.
    pub fn forward_kv(&self, x: &Tensor, kv: &KeyValue, mask: Option<&Tensor>) -> Result<Tensor> {
        let q = match &self.proj {
            Projections::Separate { query, .. } => split_heads(&query.forward(x)?, self.heads)?,
            Projections::Fused(qkv) => split_fused_heads(&qkv.forward(x)?, 0, self.heads)?,
        };
        attend(&q, &kv.key, &kv.value, mask, self.scale, self.backend)
    }

    /// Attend from `x` to `ctx`.
    pub fn forward(&self, x: &Tensor, ctx: &Tensor, mask: Option<&Tensor>) -> Result<Tensor> {
        let kv = self.key_value(ctx)?;
        self.forward_kv(x, &kv, mask)
    }

    /// Attend from `x` to itself: one projection call when the projections are fused.
    pub fn forward_self(&self, x: &Tensor, mask: Option<&Tensor>) -> Result<Tensor> {
        match &self.proj {
            Projections::Separate { .. } => self.forward(x, x, mask),
            Projections::Fused(qkv) => {
                let qkv = qkv.forward(x)?;
                let [q, k, v] = [0, 1, 2].map(|part| split_fused_heads(&qkv, part, self.heads));
                attend(&q?, &k?, &v?, mask, self.scale, self.backend)
            }
        }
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
        self.dense.forward_gelu(x)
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
    let m = masks.to_dtype(DType::F32)?;
    // (1 - m) * -10000 == m * 10000 - 10000 exactly for m in {0, 1}.
    Ok(m.affine(10000.0, -10000.0)?.reshape((b, 1, 1, l))?)
}

/// Exact-form GELU `0.5 x (1 + erf(x / sqrt 2))` (PyTorch's default, not the tanh one).
///
/// candle's `gelu_erf` evaluates erf in f64, element by element; on the CPU in f32 this uses
/// [`kernel::gelu_erf`] (Abramowitz-Stegun erf, |error| <= 1.5e-7), far inside the parity
/// tolerances (the tanh form is off by 1e-4). Linear layers fuse it instead ([`Linear::forward_gelu`]).
pub fn gelu(x: &Tensor) -> Result<Tensor> {
    if x.dtype() == DType::F32 && x.device().is_cpu() {
        Ok(x.contiguous()?.apply_op1_no_bwd(&GeluErfF32)?)
    } else {
        Ok(x.gelu_erf()?)
    }
}

struct GeluErfF32;

impl CustomOp1 for GeluErfF32 {
    fn name(&self) -> &'static str {
        "gelu-erf-f32"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let CpuStorage::F32(data) = storage else { candle_core::bail!("gelu-erf-f32: not an f32 tensor") };
        let out: Vec<f32> = match layout.contiguous_offsets() {
            Some((start, end)) => data[start..end].iter().map(|&v| kernel::gelu_erf(v)).collect(),
            None => candle_core::bail!("gelu-erf-f32: non-contiguous input"),
        };
        Ok((CpuStorage::F32(out), layout.shape().clone()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn fused_self_attention_gives_the_bits_of_separate_projections() {
        // Same checkpoint keys, loaded apart (cross-attention style) and stacked (self-attention).
        let dev = Device::Cpu;
        let (d, heads) = (32, 4);
        let mut map = std::collections::HashMap::new();
        for name in ["query", "key", "value"] {
            map.insert(format!("att.{name}.weight"), Tensor::randn(0f32, 0.2, (d, d), &dev).expect("w"));
            map.insert(format!("att.{name}.bias"), Tensor::randn(0f32, 0.2, d, &dev).expect("b"));
        }
        let weights = crate::weights::Weights::from_tensors(map, &dev);
        let separate = Attention::load(weights.root().pp("att"), d, d, heads).expect("separate");
        let fused = Attention::load_self(weights.root().pp("att"), d, heads).expect("fused");
        let x = Tensor::randn(0f32, 1.0, (2, 7, d), &dev).expect("x");
        let mask = Tensor::zeros((2, 1, 1, 7), DType::F32, &dev).expect("mask");
        let a = separate.forward(&x, &x, Some(&mask)).and_then(|t| Ok(t.flatten_all()?.to_vec1::<f32>()?));
        let b = fused.forward_self(&x, Some(&mask)).and_then(|t| Ok(t.flatten_all()?.to_vec1::<f32>()?));
        assert_eq!(a.expect("separate"), b.expect("fused"));
        // The fused layer still serves a separate context (keys and values from its stacked projection).
        let kv = fused.key_value(&x).expect("kv");
        let c = fused.forward_kv(&x, &kv, Some(&mask)).and_then(|t| Ok(t.flatten_all()?.to_vec1::<f32>()?));
        assert_eq!(
            c.expect("kv path"),
            fused.forward_self(&x, Some(&mask)).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap()
        );
    }

    /// Training updates `Var`s in place; a layer must read them at every call, never a copy made at load (the
    /// stacked q/k/v once was one: the forward kept the initial values while the optimiser moved the keys).
    #[test]
    fn self_attention_under_autograd_follows_its_variables() {
        let dev = Device::Cpu;
        let (d, heads) = (16, 2);
        let mut vars = std::collections::HashMap::new();
        for name in ["query", "key", "value"] {
            let w = Tensor::randn(0f32, 0.3, (d, d), &dev).expect("w");
            vars.insert(format!("att.{name}.weight"), candle_core::Var::from_tensor(&w).expect("var"));
            let b = Tensor::randn(0f32, 0.3, d, &dev).expect("b");
            vars.insert(format!("att.{name}.bias"), candle_core::Var::from_tensor(&b).expect("var"));
        }
        let weights = crate::weights::Weights::from_vars(vars.clone(), &dev);
        let live = Attention::load_self(weights.root().pp("att"), d, heads).expect("load");
        let x = Tensor::randn(0f32, 1.0, (2, 5, d), &dev).expect("x");
        let out = |a: &Attention| a.forward_self(&x, None).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let before = out(&live);
        for v in vars.values() {
            v.set(&(v.as_tensor() * 1.5).expect("scaled")).expect("set");
        }
        let reloaded = Attention::load_self(crate::weights::Weights::from_vars(vars, &dev).root().pp("att"), d, heads)
            .expect("reload");
        let after = out(&live);
        assert_ne!(before, after, "the update reaches the forward");
        assert_eq!(after, out(&reloaded), "the live layer and one loaded from the updated variables agree");
    }

    #[test]
    fn fast_gelu_matches_candles_f64_erf_gelu() {
        let xs: Vec<f32> = (-4000..=4000).map(|i| i as f32 * 0.0025).collect();
        let x = Tensor::from_vec(xs, 8001, &Device::Cpu).expect("x");
        let ours = gelu(&x).and_then(|t| Ok(t.to_vec1::<f32>()?)).expect("ours");
        let theirs = x.gelu_erf().and_then(|t| t.to_vec1::<f32>()).expect("candle");
        let max = ours.iter().zip(&theirs).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        assert!(max < 1e-6, "max abs diff {max}");
        // And it is the erf form, not the tanh one: they differ by ~1e-4 around |x| = 2.
        let tanh = x.gelu().and_then(|t| t.to_vec1::<f32>()).expect("tanh");
        let gap = ours.iter().zip(&tanh).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        assert!(gap > 1e-4, "tanh gap {gap}");
    }

    #[test]
    fn fused_gelu_gives_the_same_bits_as_gelu_after_linear() {
        let dev = Device::Cpu;
        let w = Tensor::from_vec(
            (0..600).map(|i| ((i * 37) % 101) as f32 * 0.02 - 1.0).collect::<Vec<_>>(),
            (20, 30),
            &dev,
        )
        .expect("w");
        let b = Tensor::from_vec((0..20).map(|i| i as f32 * 0.1 - 1.0).collect::<Vec<_>>(), 20, &dev).expect("b");
        let lin = Linear::from_parts(w, b, Backend::Kernels).expect("linear");
        let x =
            Tensor::from_vec((0..210).map(|i| ((i * 13) % 17) as f32 * 0.1 - 0.8).collect::<Vec<_>>(), (7, 30), &dev)
                .expect("x");
        let fused = lin.forward_gelu(&x).and_then(|t| Ok(t.to_vec2::<f32>()?)).expect("fused");
        let apart = lin.forward(&x).and_then(|y| gelu(&y)).and_then(|t| Ok(t.to_vec2::<f32>()?)).expect("apart");
        assert_eq!(fused, apart);
    }

    #[test]
    fn fused_layer_norm_matches_the_candle_two_pass_form() {
        let dev = Device::Cpu;
        let dim = 77; // a tail after the 8-wide partial sums
        let x = Tensor::from_vec(
            (0..5 * dim).map(|i| ((i * 29) % 53) as f32 * 0.3 - 7.0).collect::<Vec<_>>(),
            (5, dim),
            &dev,
        )
        .expect("x");
        let w = Tensor::from_vec((0..dim).map(|i| 1.0 + i as f32 * 0.01).collect::<Vec<_>>(), dim, &dev).expect("w");
        let b = Tensor::from_vec((0..dim).map(|i| i as f32 * -0.02).collect::<Vec<_>>(), dim, &dev).expect("b");
        let fused = LayerNormF32 {
            weight: w.to_vec1::<f32>().expect("w").into(),
            bias: b.to_vec1::<f32>().expect("b").into(),
            eps: 1e-12,
        };
        let norm = LayerNorm { weight: w, bias: b, eps: 1e-12, fused: None };
        let plain = norm.forward(&x).and_then(|t| Ok(t.to_vec2::<f32>()?)).expect("candle ops");
        let ours = x.apply_op1_no_bwd(&fused).and_then(|t| t.to_vec2::<f32>()).expect("fused");
        for (p, o) in plain.iter().flatten().zip(ours.iter().flatten()) {
            assert!((p - o).abs() <= 2e-6 * (1.0 + p.abs()), "{p} vs {o}");
        }
        assert!(x.narrow(1, 0, 5).and_then(|t| t.apply_op1_no_bwd(&fused)).is_err(), "wrong width must fail");
    }

    #[test]
    fn small_and_large_row_counts_give_the_same_linear() {
        let dev = Device::Cpu;
        let w = Tensor::from_vec((0..12).map(|i| i as f32 * 0.25 - 1.0).collect::<Vec<_>>(), (3, 4), &dev).expect("w");
        let b = Tensor::new(&[0.5f32, -1.0, 2.0], &dev).expect("b");
        let lin = Linear::from_parts(w, b, Backend::Kernels).expect("linear");
        let x =
            Tensor::from_vec((0..80).map(|i| (i % 7) as f32 - 3.0).collect::<Vec<_>>(), (1, 20, 4), &dev).expect("x");
        let big = lin.forward(&x).and_then(|t| Ok(t.to_vec3::<f32>()?)).expect("20 rows");
        let small = lin.forward(&x.narrow(1, 0, 5).expect("5 rows")).and_then(|t| Ok(t.to_vec3::<f32>()?)).expect("5");
        assert_eq!(&big[0][..5], &small[0][..]);
        // Row 0 by hand: x = [-3, -2, -1, 0]; w row 0 = [-1, -0.75, -0.5, -0.25]; 3 + 1.5 + 0.5 + 0 + 0.5.
        assert_eq!(small[0][0][0], 5.5);
    }
}

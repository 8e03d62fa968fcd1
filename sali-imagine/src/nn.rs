//! Building blocks shared by the four models: seeded trainable weights, panorama convolutions (circular along
//! the width, zeros along the height, as Pathdreamer's `PadLayer`), normalisations (one custom op with an
//! analytic backward; candle-nn's fused softmax-last-dim, layer-norm and RMS-norm kernels have no backward pass)
//! and activations.

use std::collections::HashMap;
use std::path::Path;
use std::sync::Mutex;

use candle_core::{DType, Device, Module, Shape, Tensor, Var};
use candle_nn::var_builder::SimpleBackend;
use candle_nn::{Init, VarBuilder, VarMap};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::{ImagineError, Result};

/// A VarBuilder whose new variables are drawn from a seeded ChaCha stream and stored in `varmap`
/// (candle's own CPU RNG cannot be seeded). Variables already in the map are reused, so a model built twice
/// over one map shares its weights; same seed and same build order ⇒ same values.
pub fn trainable_vb(varmap: &VarMap, seed: u64, device: &Device) -> VarBuilder<'static> {
    let backend = SeededVarMap { varmap: varmap.clone(), rng: Mutex::new(ChaCha8Rng::seed_from_u64(seed)) };
    VarBuilder::from_backend(Box::new(backend), DType::F32, device.clone())
}

/// A VarBuilder over the tensors of a safetensors file (inference; the same keys as training).
pub fn safetensors_vb(path: &Path, device: &Device) -> Result<VarBuilder<'static>> {
    let tensors = candle_core::safetensors::load(path, device)
        .map_err(|source| ImagineError::Weights { model: "safetensors", source })?;
    Ok(VarBuilder::from_tensors(tensors, DType::F32, device))
}

/// A VarBuilder over tensors held in memory.
pub fn tensors_vb(tensors: HashMap<String, Tensor>, device: &Device) -> VarBuilder<'static> {
    VarBuilder::from_tensors(tensors, DType::F32, device)
}

struct SeededVarMap {
    varmap: VarMap,
    rng: Mutex<ChaCha8Rng>,
}

impl SeededVarMap {
    fn sample(&self, shape: &Shape, init: Init) -> Vec<f32> {
        let n = shape.elem_count();
        let mut rng = self.rng.lock().unwrap_or_else(|p| p.into_inner());
        let normal = |rng: &mut ChaCha8Rng, mean: f64, std: f64| -> f32 {
            // Box-Muller; 1 - u keeps the log finite.
            let u1: f64 = 1.0 - rng.random::<f64>();
            let u2: f64 = rng.random::<f64>();
            (mean + std * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
        };
        match init {
            Init::Const(c) => vec![c as f32; n],
            Init::Randn { mean, stdev } => (0..n).map(|_| normal(&mut rng, mean, stdev)).collect(),
            Init::Uniform { lo, up } => (0..n).map(|_| (lo + (up - lo) * rng.random::<f64>()) as f32).collect(),
            Init::Kaiming { dist, fan, non_linearity } => {
                let std = non_linearity.gain() / (fan.for_shape(shape) as f64).sqrt();
                match dist {
                    candle_nn::init::NormalOrUniform::Normal => (0..n).map(|_| normal(&mut rng, 0.0, std)).collect(),
                    candle_nn::init::NormalOrUniform::Uniform => {
                        let b = 3f64.sqrt() * std;
                        (0..n).map(|_| (-b + 2.0 * b * rng.random::<f64>()) as f32).collect()
                    }
                }
            }
        }
    }
}

impl SimpleBackend for SeededVarMap {
    fn get(&self, s: Shape, name: &str, h: Init, dtype: DType, dev: &Device) -> candle_core::Result<Tensor> {
        let mut data = self.varmap.data().lock().unwrap_or_else(|p| p.into_inner());
        if let Some(v) = data.get(name) {
            if v.shape() != &s {
                candle_core::bail!("shape mismatch for {name}: stored {:?}, asked {s:?}", v.shape());
            }
            return Ok(v.as_tensor().clone());
        }
        let values = self.sample(&s, h);
        let var = Var::from_tensor(&Tensor::from_vec(values, s, dev)?.to_dtype(dtype)?)?;
        let t = var.as_tensor().clone();
        data.insert(name.to_string(), var);
        Ok(t)
    }

    fn get_unchecked(&self, name: &str, _dtype: DType, _dev: &Device) -> candle_core::Result<Tensor> {
        let data = self.varmap.data().lock().unwrap_or_else(|p| p.into_inner());
        match data.get(name) {
            Some(v) => Ok(v.as_tensor().clone()),
            None => candle_core::bail!("cannot find tensor {name}"),
        }
    }

    fn contains_tensor(&self, name: &str) -> bool {
        self.varmap.data().lock().unwrap_or_else(|p| p.into_inner()).contains_key(name)
    }
}

/// Number of scalar parameters in a VarMap.
pub fn parameter_count(varmap: &VarMap) -> usize {
    varmap.all_vars().iter().map(|v| v.elem_count()).sum()
}

/// How a convolution pads its input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pad {
    /// `p` columns wrapped around the panorama's width, `p` zero rows above and below (Pathdreamer's `PadLayer`).
    Circular(usize),
    /// `p` zeros on every side.
    Zeros(usize),
}

/// Shape of one convolution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvSpec {
    pub in_channels: usize,
    pub out_channels: usize,
    pub kernel: usize,
    pub stride: usize,
    pub pad: Pad,
    pub bias: bool,
}

impl ConvSpec {
    /// A 3×3, stride-1 convolution with circular width padding and a bias.
    pub fn same3(in_channels: usize, out_channels: usize) -> Self {
        Self { in_channels, out_channels, kernel: 3, stride: 1, pad: Pad::Circular(1), bias: true }
    }
    /// The same, with another stride.
    pub fn stride(self, stride: usize) -> Self {
        Self { stride, ..self }
    }
}

/// Pads `x` ([B, C, H, W]) as `pad` says.
pub fn pad2d(x: &Tensor, pad: Pad) -> Result<Tensor> {
    Ok(match pad {
        Pad::Zeros(0) | Pad::Circular(0) => x.clone(),
        Pad::Zeros(p) => x.pad_with_zeros(2, p, p)?.pad_with_zeros(3, p, p)?,
        Pad::Circular(p) => {
            let x = x.pad_with_zeros(2, p, p)?;
            let w = x.dim(3)?;
            if p > w {
                return Err(ImagineError::Config {
                    model: "conv",
                    field: "padding",
                    reason: format!("circular pad {p} wider than the map ({w})"),
                });
            }
            Tensor::cat(&[&x.narrow(3, w - p, p)?, &x, &x.narrow(3, 0, p)?], 3)?
        }
    })
}

/// A 2-D convolution with explicit padding (keys `weight` [out, in, k, k], `bias` [out]).
#[derive(Debug, Clone)]
pub struct Conv {
    weight: Tensor,
    bias: Option<Tensor>,
    spec: ConvSpec,
}

impl Conv {
    pub fn load(vb: VarBuilder, spec: ConvSpec) -> candle_core::Result<Self> {
        let weight = vb.get_with_hints(
            (spec.out_channels, spec.in_channels, spec.kernel, spec.kernel),
            "weight",
            candle_nn::init::DEFAULT_KAIMING_NORMAL,
        )?;
        let bias = if spec.bias { Some(vb.get_with_hints(spec.out_channels, "bias", Init::Const(0.0))?) } else { None };
        Ok(Self { weight, bias, spec })
    }

    /// Convolution with an explicit weight (the spectrally normalised one of the discriminator).
    pub fn forward_with(&self, x: &Tensor, weight: &Tensor) -> Result<Tensor> {
        let x = pad2d(x, self.spec.pad)?;
        let y = conv_im2col(&x, weight, self.spec.stride)?;
        Ok(match &self.bias {
            Some(b) => y.broadcast_add(&b.reshape((1, self.spec.out_channels, 1, 1))?)?,
            None => y,
        })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_with(x, &self.weight)
    }

    pub fn weight(&self) -> &Tensor {
        &self.weight
    }

    pub fn spec(&self) -> ConvSpec {
        self.spec
    }
}

/// Unpadded convolution as im2col and one matrix product, channels-last: the input is transposed to
/// [B, H·W, C], one gather builds the patch matrix [B, H_o·W_o, k·k·C], and it multiplies the (permuted)
/// weight, so gemm sees a long M and a short N (faster than the channels-first product). candle 0.11's CPU
/// conv2d is a direct loop, and its backward slower still; the gather's backward is one scatter-add.
pub fn conv_im2col(x: &Tensor, weight: &Tensor, stride: usize) -> Result<Tensor> {
    let (b, c, hp, wp) = x.dims4()?;
    let (o, ci, k, _) = weight.dims4()?;
    if ci != c || hp < k || wp < k || stride == 0 {
        return Err(ImagineError::Shape {
            model: "conv",
            input: "x",
            expected: format!("[_, {ci}, ≥{k}, ≥{k}]"),
            got: x.dims().to_vec(),
        });
    }
    let (ho, wo) = ((hp - k) / stride + 1, (wp - k) / stride + 1);
    let n = ho * wo;
    let pixels = x.permute((0, 2, 3, 1))?.reshape((b, hp * wp, c))?;
    let cols = if k == 1 && stride == 1 {
        pixels
    } else {
        // Output pixel (oy, ox), tap (dy, dx) reads input (oy·stride + dy, ox·stride + dx); pixels major.
        let mut idx = Vec::with_capacity(k * k * n);
        for oy in 0..ho {
            for ox in 0..wo {
                for dy in 0..k {
                    let row = (oy * stride + dy) * wp + ox * stride;
                    idx.extend((0..k).map(|dx| (row + dx) as u32));
                }
            }
        }
        let idx = Tensor::from_vec(idx, k * k * n, x.device())?;
        pixels.index_select(&idx, 1)?.reshape((b, n, k * k * c))?
    };
    // One 2-D product over the whole batch: candle's broadcast_matmul backward is slower
    // (docs/benchmarks.md#convolution-and-normalisation).
    let w = weight.permute((0, 2, 3, 1))?.reshape((o, k * k * c))?.t()?;
    let y = cols.reshape((b * n, k * k * c))?.matmul(&w)?.reshape((b, n, o))?;
    Ok(y.transpose(1, 2)?.reshape((b, o, ho, wo))?)
}

/// Group normalisation with affine `weight`/`bias`, in plain ops. Used instead of Pathdreamer's BatchNorm:
/// CPU training runs batches of 1–8, where batch statistics are noise and running statistics diverge from them.
#[derive(Debug, Clone)]
pub struct GroupNorm {
    weight: Tensor,
    bias: Tensor,
    groups: usize,
    channels: usize,
}

/// Groups used for `channels`: the most of 8, 4, 2 that divides them with ≥ 8 channels per group, else 1.
/// Fewer channels per group would be instance norm, which erases the per-sample statistics that a global
/// pooling head (room type) reads.
pub fn groups_for(channels: usize) -> usize {
    [8, 4, 2].into_iter().find(|g| channels.is_multiple_of(*g) && channels / g >= 8).unwrap_or(1)
}

impl GroupNorm {
    pub fn load(vb: VarBuilder, channels: usize) -> candle_core::Result<Self> {
        let weight = vb.get_with_hints(channels, "weight", Init::Const(1.0))?;
        let bias = vb.get_with_hints(channels, "bias", Init::Const(0.0))?;
        Ok(Self { weight, bias, groups: groups_for(channels), channels })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (b, c, h, w) = x.dims4()?;
        let g = x.reshape((b, self.groups, (c / self.groups) * h * w))?;
        let n = normalise_last(&g, 1e-5)?.reshape((b, c, h, w))?;
        let s = (1, self.channels, 1, 1);
        Ok(n.broadcast_mul(&self.weight.reshape(s)?)?.broadcast_add(&self.bias.reshape(s)?)?)
    }
}

/// (x − mean) / sqrt(var + eps) over the last dimension (f32), as one op with an analytic backward
/// `dx = (g − mean(g) − y·mean(g·y)) / σ`, much cheaper than the backward of the same math in plain candle ops.
pub fn normalise_last(x: &Tensor, eps: f64) -> Result<Tensor> {
    Ok(x.contiguous()?.apply_op1(NormaliseLast { eps })?)
}

struct NormaliseLast {
    eps: f64,
}

/// Per-row mean and σ = sqrt(var + eps), accumulated in f64.
fn row_stats(row: &[f32], eps: f64) -> (f64, f64) {
    let n = row.len() as f64;
    let mean = row.iter().map(|&v| v as f64).sum::<f64>() / n;
    let var = row.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n;
    (mean, (var + eps).sqrt())
}

impl candle_core::CustomOp1 for NormaliseLast {
    fn name(&self) -> &'static str {
        "normalise-last"
    }

    fn cpu_fwd(
        &self,
        storage: &candle_core::CpuStorage,
        layout: &candle_core::Layout,
    ) -> candle_core::Result<(candle_core::CpuStorage, Shape)> {
        let candle_core::CpuStorage::F32(data) = storage else {
            candle_core::bail!("normalise-last: f32 only");
        };
        let Some((start, end)) = layout.contiguous_offsets() else {
            candle_core::bail!("normalise-last: contiguous input only");
        };
        let len = layout.dims().last().copied().unwrap_or(1).max(1);
        let x = &data[start..end];
        let mut out = vec![0f32; x.len()];
        for (row, o) in x.chunks(len).zip(out.chunks_mut(len)) {
            let (mean, sigma) = row_stats(row, self.eps);
            for (v, y) in row.iter().zip(o) {
                *y = ((*v as f64 - mean) / sigma) as f32;
            }
        }
        Ok((candle_core::CpuStorage::F32(out), layout.shape().clone()))
    }

    fn bwd(&self, arg: &Tensor, res: &Tensor, grad_res: &Tensor) -> candle_core::Result<Option<Tensor>> {
        let len = arg.dims().last().copied().unwrap_or(1).max(1);
        let x = arg.flatten_all()?.to_vec1::<f32>()?;
        let y = res.flatten_all()?.to_vec1::<f32>()?;
        let g = grad_res.flatten_all()?.to_vec1::<f32>()?;
        let mut dx = vec![0f32; x.len()];
        for (((xr, yr), gr), dr) in x.chunks(len).zip(y.chunks(len)).zip(g.chunks(len)).zip(dx.chunks_mut(len)) {
            let (_, sigma) = row_stats(xr, self.eps);
            let n = len as f64;
            let mg = gr.iter().map(|&v| v as f64).sum::<f64>() / n;
            let mgy = gr.iter().zip(yr).map(|(&a, &b)| a as f64 * b as f64).sum::<f64>() / n;
            for ((d, &gv), &yv) in dr.iter_mut().zip(gr).zip(yr) {
                *d = ((gv as f64 - mg - yv as f64 * mgy) / sigma) as f32;
            }
        }
        Ok(Some(Tensor::from_vec(dx, arg.shape(), arg.device())?))
    }
}

/// Instance normalisation without affine parameters ([B, C, H, W], per sample and channel).
pub fn instance_norm(x: &Tensor) -> Result<Tensor> {
    let (b, c, h, w) = x.dims4()?;
    Ok(normalise_last(&x.reshape((b, c, h * w))?, 1e-5)?.reshape((b, c, h, w))?)
}

/// Layer normalisation with `weight`/`bias` over the last dimension, in plain ops.
#[derive(Debug, Clone)]
pub struct LayerNorm {
    weight: Tensor,
    bias: Tensor,
    eps: f64,
}

impl LayerNorm {
    pub fn load(vb: VarBuilder, dim: usize, eps: f64) -> candle_core::Result<Self> {
        let weight = vb.get_with_hints(dim, "weight", Init::Const(1.0))?;
        let bias = vb.get_with_hints(dim, "bias", Init::Const(0.0))?;
        Ok(Self { weight, bias, eps })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        Ok(normalise_last(x, self.eps)?.broadcast_mul(&self.weight)?.broadcast_add(&self.bias)?)
    }
}

/// A linear layer (`weight` [out, in], `bias` [out]); accepts [.., in].
#[derive(Debug, Clone)]
pub struct Linear(candle_nn::Linear);

impl Linear {
    pub fn load(vb: VarBuilder, in_dim: usize, out_dim: usize) -> candle_core::Result<Self> {
        Ok(Self(candle_nn::linear(in_dim, out_dim, vb)?))
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        Ok(self.0.forward(x)?)
    }
}

/// Logistic sigmoid in plain ops.
pub fn sigmoid(x: &Tensor) -> Result<Tensor> {
    Ok((x.neg()?.exp()? + 1.0)?.recip()?)
}

/// Leaky ReLU with slope `a` for negative inputs.
pub fn leaky_relu(x: &Tensor, a: f64) -> Result<Tensor> {
    Ok(x.maximum(&(x * a)?)?)
}

/// Nearest-neighbour ×2 upsampling of [B, C, H, W] through a broadcast (differentiable everywhere).
pub fn upsample2(x: &Tensor) -> Result<Tensor> {
    let (b, c, h, w) = x.dims4()?;
    Ok(x.reshape((b, c, h, 1, w, 1))?.broadcast_as((b, c, h, 2, w, 2))?.reshape((b, c, 2 * h, 2 * w))?)
}

/// Nearest-neighbour resize of [B, C, H, W] to (h, w), source index `floor(dst · in / out)` as PyTorch's
/// `nearest`.
pub fn resize_nearest(x: &Tensor, h: usize, w: usize) -> Result<Tensor> {
    let (_, _, ih, iw) = x.dims4()?;
    if (ih, iw) == (h, w) {
        return Ok(x.clone());
    }
    let dev = x.device();
    let rows: Vec<u32> = (0..h).map(|i| (i * ih / h) as u32).collect();
    let cols: Vec<u32> = (0..w).map(|j| (j * iw / w) as u32).collect();
    let x = x.index_select(&Tensor::new(rows.as_slice(), dev)?, 2)?;
    Ok(x.index_select(&Tensor::new(cols.as_slice(), dev)?, 3)?)
}

/// Conv · GroupNorm · ReLU.
#[derive(Debug, Clone)]
pub struct ConvNormAct {
    conv: Conv,
    norm: GroupNorm,
}

impl ConvNormAct {
    pub fn load(vb: VarBuilder, spec: ConvSpec) -> candle_core::Result<Self> {
        Ok(Self { conv: Conv::load(vb.pp("conv"), spec)?, norm: GroupNorm::load(vb.pp("norm"), spec.out_channels)? })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        Ok(self.norm.forward(&self.conv.forward(x)?)?.relu()?)
    }
}

/// A basic residual block: conv3 · GN · ReLU · conv3 · GN, plus the input, then ReLU.
#[derive(Debug, Clone)]
pub struct ResBlock {
    a: ConvNormAct,
    conv: Conv,
    norm: GroupNorm,
}

impl ResBlock {
    pub fn load(vb: VarBuilder, channels: usize) -> candle_core::Result<Self> {
        Ok(Self {
            a: ConvNormAct::load(vb.pp("a"), ConvSpec::same3(channels, channels))?,
            conv: Conv::load(vb.pp("b.conv"), ConvSpec::same3(channels, channels))?,
            norm: GroupNorm::load(vb.pp("b.norm"), channels)?,
        })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let y = self.norm.forward(&self.conv.forward(&self.a.forward(x)?)?)?;
        Ok((y + x)?.relu()?)
    }
}

/// One-hot encoding of class ids as channel-first f32 ([C, H·W] layout flattened row-major per channel).
pub fn one_hot_channels(ids: &[u8], classes: usize, what: &'static str) -> Result<Vec<f32>> {
    let n = ids.len();
    let mut out = vec![0.0f32; classes * n];
    for (i, &c) in ids.iter().enumerate() {
        let c = c as usize;
        if c >= classes {
            return Err(ImagineError::UnknownId { what, id: c, len: classes });
        }
        out[c * n + i] = 1.0;
    }
    Ok(out)
}

/// Wraps a load error with the model's name.
pub(crate) fn weights(model: &'static str) -> impl Fn(candle_core::Error) -> ImagineError {
    move |source| ImagineError::Weights { model, source }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalise_last_matches_plain_ops_forward_and_backward() {
        let dev = Device::Cpu;
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut rand = |n: usize| -> Vec<f32> { (0..n).map(|_| 3.0 * rng.random::<f32>() - 1.0).collect() };
        let x = Var::from_tensor(&Tensor::from_vec(rand(3 * 17), (3, 17), &dev).unwrap()).unwrap();
        let r = Tensor::from_vec(rand(3 * 17), (3, 17), &dev).unwrap();
        let plain = |x: &Tensor| -> Tensor {
            let mean = x.mean_keepdim(1).unwrap();
            let c = x.broadcast_sub(&mean).unwrap();
            let var = c.sqr().unwrap().mean_keepdim(1).unwrap();
            c.broadcast_div(&(var + 1e-5).unwrap().sqrt().unwrap()).unwrap()
        };
        let (ours, theirs) = (normalise_last(&x, 1e-5).unwrap(), plain(&x));
        let d = (&ours - &theirs).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
        assert!(d < 1e-5, "forward {d}");
        let g1 = (ours * &r).unwrap().sum_all().unwrap().backward().unwrap();
        let g2 = (theirs * &r).unwrap().sum_all().unwrap().backward().unwrap();
        let (g1, g2) = (g1.get(&x).unwrap(), g2.get(&x).unwrap());
        let d = (g1 - g2).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
        assert!(d < 1e-4, "backward {d}");
        assert!(g1.abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap() > 0.01);
    }

    #[test]
    fn im2col_equals_candle_conv2d() {
        let dev = Device::Cpu;
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut rand = |shape: &[usize]| {
            let n: usize = shape.iter().product();
            let v: Vec<f32> = (0..n).map(|_| rng.random::<f32>() - 0.5).collect();
            Tensor::from_vec(v, shape, &dev).unwrap()
        };
        for (k, stride, h, w) in
            [(3, 1, 8, 16), (3, 2, 8, 16), (4, 2, 12, 20), (4, 1, 9, 13), (1, 1, 5, 7), (4, 2, 13, 21)]
        {
            let x = rand(&[2, 3, h, w]);
            let wt = rand(&[5, 3, k, k]);
            let ours = conv_im2col(&x, &wt, stride).unwrap();
            let theirs = x.conv2d(&wt, 0, stride, 1, 1).unwrap();
            assert_eq!(ours.dims(), theirs.dims(), "k {k} s {stride}");
            let d = (ours - theirs).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
            assert!(d < 1e-5, "k {k} s {stride}: {d}");
        }
    }
}

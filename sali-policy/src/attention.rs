//! CPU kernel for `softmax(q k^T * scale + mask) v` over DUET's short sequences (8–45 tokens).
//!
//! With so few tokens, candle's path (two batched matmuls, a softmax, three copies for the head
//! split and merge) spends far longer on copies and dispatch than on the arithmetic. Here each (sample, head)
//! is one rayon task: it gathers its q, k, v rows through their strides (split-head views need no
//! copy beforehand), runs `q k^T` and `p v` through the packed Linear kernel (one panel each up to
//! 64 keys, so inline in the task) with a `pulp` softmax between, and the results are written straight into the
//! merged `[B, Lq, H * dh]`, so no head is copied twice and no intermediate tensor is allocated; no `unsafe`.

use candle_core::{CpuStorage, DType, Layout, Storage, Tensor};
use pulp::{Arch, Simd, WithSimd};
use rayon::prelude::*;

use crate::error::{Result, input_err};
use crate::kernel::{Activation, PackedWeight, exp_f32};

/// `softmax(q k^T * scale + mask) v` merged to `[B, Lq, H * dh]`, for f32 CPU tensors; `None` when
/// an input is on another device or dtype (the caller then uses candle's ops).
///
/// `q [B, H, Lq, dh]`, `k`/`v [B, H, Lk, dh]` in any layout; `mask` is additive and broadcasts to
/// `[B, H, Lq, Lk]`. A row whose keys are all `-inf` gives NaN, as `torch.softmax` does.
pub fn attend_f32(q: &Tensor, k: &Tensor, v: &Tensor, mask: Option<&Tensor>, scale: f64) -> Result<Option<Tensor>> {
    let all = [Some(q), Some(k), Some(v), mask];
    if all.iter().flatten().any(|t| t.dtype() != DType::F32 || !t.device().is_cpu()) {
        return Ok(None);
    }
    let (b, h, lq, dh) = q.dims4()?;
    let (bk, hk, lk, dhk) = k.dims4()?;
    if (bk, hk, dhk) != (b, h, dh) || v.dims() != k.dims() {
        return Err(input_err(
            "attention",
            format!("q {:?}, k {:?}, v {:?} do not agree", q.dims(), k.dims(), v.dims()),
        ));
    }
    let device = q.device().clone();
    let mask = mask.map(|m| m.broadcast_as((b, h, lq, lk))).transpose()?;
    // Read locks held for the call; the tasks borrow the data through them.
    let (q, k, v) = (q.storage_and_layout(), k.storage_and_layout(), v.storage_and_layout());
    let mask = mask.as_ref().map(|m| m.storage_and_layout());
    let q = Strided::of(&q.0, q.1)?;
    let k = Strided::of(&k.0, k.1)?;
    let v = Strided::of(&v.0, v.1)?;
    let mask = mask.as_ref().map(|m| Strided::of(&m.0, m.1)).transpose()?;
    let scale = scale as f32;
    let heads: Vec<Vec<f32>> = (0..b * h)
        .into_par_iter()
        .map(|bh| {
            let (bi, hi) = (bh / h, bh % h);
            let task = HeadTask {
                q: q.gather(bi, hi, lq, dh),
                k: k.gather(bi, hi, lk, dh),
                v: v.gather(bi, hi, lk, dh),
                mask: mask.as_ref().map(|m| m.gather(bi, hi, lq, lk)),
                lq,
                lk,
                dh,
                scale,
            };
            task.run()
        })
        .collect::<Result<_>>()?;
    let d = h * dh;
    let mut out = vec![0.0f32; b * lq * d];
    for (bh, ctx) in heads.iter().enumerate() {
        let (bi, hi) = (bh / h, bh % h);
        for (i, row) in ctx.chunks_exact(dh.max(1)).enumerate() {
            let o = (bi * lq + i) * d + hi * dh;
            out[o..o + dh].copy_from_slice(row);
        }
    }
    Ok(Some(Tensor::from_vec(out, (b, lq, d), &device)?))
}

/// A rank-4 f32 CPU tensor's data, read through its layout's offset and strides.
struct Strided<'a> {
    data: &'a [f32],
    start: usize,
    stride: [usize; 4],
}

impl<'a> Strided<'a> {
    fn of(storage: &'a Storage, layout: &Layout) -> Result<Self> {
        let Storage::Cpu(CpuStorage::F32(data)) = storage else {
            return Err(input_err("attention", "expected an f32 CPU tensor"));
        };
        let stride: [usize; 4] = layout
            .stride()
            .try_into()
            .map_err(|_| input_err("attention", format!("rank-4 input expected, found {:?}", layout.dims())))?;
        Ok(Self { data, start: layout.start_offset(), stride })
    }

    /// Rows `[n, m]` of sample `bi`, head `hi`, contiguous.
    fn gather(&self, bi: usize, hi: usize, n: usize, m: usize) -> Vec<f32> {
        let [s0, s1, s2, s3] = self.stride;
        let base = self.start + bi * s0 + hi * s1;
        let mut out = Vec::with_capacity(n * m);
        for i in 0..n {
            let row = base + i * s2;
            if s3 == 1 {
                out.extend_from_slice(&self.data[row..row + m]);
            } else {
                out.extend((0..m).map(|j| self.data[row + j * s3]));
            }
        }
        out
    }
}

/// One (sample, head): `q [Lq, dh]`, `k`/`v [Lk, dh]`, `mask [Lq, Lk]` to `ctx [Lq, dh]`.
struct HeadTask {
    q: Vec<f32>,
    k: Vec<f32>,
    v: Vec<f32>,
    mask: Option<Vec<f32>>,
    lq: usize,
    lk: usize,
    dh: usize,
    scale: f32,
}

impl HeadTask {
    /// Scores and context through the packed Linear kernel (up to 64 keys and head dims that is one
    /// panel each, run inline in this task); the softmax in between is vectorised by `pulp`.
    fn run(self) -> Result<Vec<f32>> {
        let HeadTask { q, k, v, mask, lq, lk, dh, scale } = self;
        let no_bias = vec![0.0f32; lk.max(dh)];
        let mut s = PackedWeight::pack(&k, lk, dh)?.forward(&q, lq, &no_bias[..lk], Activation::Identity)?;
        Arch::new().dispatch(Softmax { s: &mut s, mask: mask.as_deref(), lk, scale });
        PackedWeight::pack_transposed(&v, lk, dh)?.forward(&s, lq, &no_bias[..dh], Activation::Identity)
    }
}

/// `s <- softmax(s * scale + mask)` row by row over `[Lq, Lk]`.
struct Softmax<'a> {
    s: &'a mut [f32],
    mask: Option<&'a [f32]>,
    lk: usize,
    scale: f32,
}

impl WithSimd for Softmax<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self, simd: S) {
        let Softmax { s, mask, lk, scale } = self;
        let lk = lk.max(1);
        match mask {
            Some(m) => s.iter_mut().zip(m).for_each(|(x, &mj)| *x = *x * scale + mj),
            None => s.iter_mut().for_each(|x| *x *= scale),
        }
        for row in s.chunks_exact_mut(lk) {
            let (vecs, tail) = S::as_simd_f32s(row);
            let vmax = vecs.iter().fold(simd.splat_f32s(f32::NEG_INFINITY), |m, &x| simd.max_f32s(m, x));
            let max = tail.iter().copied().fold(simd.reduce_max_f32s(vmax), f32::max);
            // All keys masked: torch's softmax gives NaN (x - max is -inf - -inf), and so does this.
            let max = if max == f32::NEG_INFINITY { f32::NAN } else { max };
            row.iter_mut().for_each(|x| *x -= max);
        }
        // One flat pass over the whole [Lq, Lk] block: rows of 36 leave most of a vector as tail.
        s.iter_mut().for_each(|x| *x = exp_or_zero(*x));
        for row in s.chunks_exact_mut(lk) {
            let (vecs, tail) = S::as_simd_f32s(row);
            let vsum = vecs.iter().fold(simd.splat_f32s(0.0), |acc, &x| simd.add_f32s(acc, x));
            let sum = tail.iter().fold(simd.reduce_sum_f32s(vsum), |acc, &x| acc + x);
            row.iter_mut().for_each(|x| *x /= sum);
        }
    }
}

/// `e^x`, exactly 0 below f32's range (masked keys give `-inf`; `exp_f32` alone would clamp to 1e-38).
#[inline(always)]
fn exp_or_zero(x: f32) -> f32 {
    let e = exp_f32(x);
    if x < -87.336_55 { 0.0 } else { e }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    /// candle's own ops, the reference the model used before this kernel.
    fn candle_attend(q: &Tensor, k: &Tensor, v: &Tensor, mask: Option<&Tensor>, scale: f64) -> Tensor {
        let (q, k, v) = (q.contiguous().unwrap(), k.contiguous().unwrap(), v.contiguous().unwrap());
        let mut scores = (q.matmul(&k.t().unwrap()).unwrap() * scale).unwrap();
        if let Some(m) = mask {
            scores = scores.broadcast_add(m).unwrap();
        }
        let p = candle_nn::ops::softmax_last_dim(&scores).unwrap();
        let ctx = p.matmul(&v).unwrap();
        let (b, h, l, dh) = ctx.dims4().unwrap();
        ctx.transpose(1, 2).unwrap().contiguous().unwrap().reshape((b, l, h * dh)).unwrap()
    }

    fn max_diff(a: &Tensor, b: &Tensor) -> f32 {
        let a = a.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let b = b.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert_eq!(a.len(), b.len());
        a.iter().zip(&b).map(|(x, y)| if x.is_nan() && y.is_nan() { 0.0 } else { (x - y).abs() }).fold(0.0, f32::max)
    }

    /// Random `[B, L, H * dh]` viewed as `[B, H, L, dh]` without a copy, as the model passes them.
    fn random_heads(b: usize, l: usize, h: usize, dh: usize) -> Tensor {
        let t = Tensor::randn(0f32, 1.0, (b, l, h * dh), &Device::Cpu).unwrap();
        t.reshape((b, l, h, dh)).unwrap().transpose(1, 2).unwrap()
    }

    #[test]
    fn matches_candle_on_strided_heads_with_padding_masks() {
        let dev = Device::Cpu;
        let (b, h, lq, lk, dh) = (2, 3, 5, 7, 8);
        let (q, k, v) = (random_heads(b, lq, h, dh), random_heads(b, lk, h, dh), random_heads(b, lk, h, dh));
        // Key padding (-inf on the last two keys of sample 1) and a BERT-style -10000 mask.
        let mut pad = vec![0f32; b * lk];
        pad[lk + 5] = f32::NEG_INFINITY;
        pad[lk + 6] = f32::NEG_INFINITY;
        let pad = Tensor::from_vec(pad, (b, 1, 1, lk), &dev).unwrap();
        let bert =
            ((Tensor::randn(0f32, 1.0, (b, 1, lq, lk), &dev).unwrap().ge(0.5).unwrap()).to_dtype(DType::F32).unwrap()
                * -10000.0)
                .unwrap();
        for mask in [None, Some(&pad), Some(&bert)] {
            let ours = attend_f32(&q, &k, &v, mask, 0.35).unwrap().expect("f32 cpu");
            let theirs = candle_attend(&q, &k, &v, mask, 0.35);
            assert!(max_diff(&ours, &theirs) < 1e-6, "{mask:?}: {}", max_diff(&ours, &theirs));
        }
    }

    #[test]
    fn more_keys_and_head_dims_than_one_panel() {
        // 70 keys and 72 head dims: both products span two kernel panels (nested tasks).
        let (b, h, lq, lk, dh) = (1, 2, 5, 70, 72);
        let (q, k, v) = (random_heads(b, lq, h, dh), random_heads(b, lk, h, dh), random_heads(b, lk, h, dh));
        let ours = attend_f32(&q, &k, &v, None, 0.12).unwrap().expect("f32 cpu");
        let theirs = candle_attend(&q, &k, &v, None, 0.12);
        assert!(max_diff(&ours, &theirs) < 1e-6, "{}", max_diff(&ours, &theirs));
    }

    #[test]
    fn a_row_with_every_key_masked_is_nan_like_torch() {
        let dev = Device::Cpu;
        let q = Tensor::ones((1, 1, 2, 4), DType::F32, &dev).unwrap();
        let kv = Tensor::ones((1, 1, 3, 4), DType::F32, &dev).unwrap();
        let mask = Tensor::from_vec(
            vec![0f32, 0.0, 0.0, f32::NEG_INFINITY, f32::NEG_INFINITY, f32::NEG_INFINITY],
            (1, 1, 2, 3),
            &dev,
        )
        .unwrap();
        let out = attend_f32(&q, &kv, &kv, Some(&mask), 0.5)
            .unwrap()
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        assert!(out[..4].iter().all(|&x| (x - 1.0).abs() < 1e-6), "{out:?}");
        assert!(out[4..].iter().all(|x| x.is_nan()), "{out:?}");
    }

    #[test]
    fn disagreeing_shapes_are_typed_errors() {
        let dev = Device::Cpu;
        let q = Tensor::zeros((1, 2, 3, 4), DType::F32, &dev).unwrap();
        let k = Tensor::zeros((1, 2, 5, 8), DType::F32, &dev).unwrap();
        let err = attend_f32(&q, &k, &k, None, 1.0).expect_err("dh 4 vs 8");
        assert!(err.to_string().contains("attention"), "{err}");
    }

    #[test]
    fn other_dtypes_fall_back() {
        let dev = Device::Cpu;
        let q = Tensor::zeros((1, 1, 2, 4), DType::F64, &dev).unwrap();
        assert!(attend_f32(&q, &q, &q, None, 1.0).unwrap().is_none());
    }
}

//! CPU kernel for `y = x W^T + b` with few rows (a navigation step has 8–45 tokens).
//!
//! With so few rows, candle's `gemm` spends as long packing `W` into panels on every call as it does
//! multiplying. Here `W` is packed into panels once, when the model loads, and each call streams
//! the panels front to back through an outer-product register tile, prefetching the next block into
//! L2. SIMD comes from `pulp`'s runtime dispatch (AVX-512, AVX2+FMA or scalar); every instruction set
//! gives the same bits. The only `unsafe` is the prefetch hint (`prefetch_l2`).

use std::sync::Arc;

use candle_core::{CpuStorage, CustomOp1, Layout, Shape};
use pulp::{Arch, Simd, WithSimd};
use rayon::prelude::*;

use crate::error::{Result, input_err};

/// Output columns per panel: four AVX-512 vectors, the register tile's width.
const PANEL: usize = 64;
/// Vectors per row of a register tile.
const TILE_VECS: usize = 4;
/// Panel rows per cache block: 64 x 64 floats = 16 KiB of L1.
const K_BLOCK: usize = 64;

/// What the kernel applies to `x W^T + b` before writing it out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    /// Nothing (a plain `nn.Linear`).
    Identity,
    /// PyTorch's exact-form GELU `0.5 x (1 + erf(x / sqrt 2))`, as BERT's intermediate layer applies it.
    GeluErf,
}

/// `W [out, in]` repacked once into column panels: panel `p` holds `W[64p + c][k]` at `[k][c]`, so a
/// register tile streams it front to back (zero-padded past `out`).
#[derive(Debug, Clone)]
pub struct PackedWeight {
    out_dim: usize,
    in_dim: usize,
    panels: Vec<f32>,
}

impl PackedWeight {
    /// Pack a row-major `[out_dim, in_dim]` weight; a buffer of another length is an error.
    pub fn pack(w: &[f32], out_dim: usize, in_dim: usize) -> Result<Self> {
        let mut packed = Self::zeroed(w.len(), out_dim, in_dim, format!("[{out_dim}, {in_dim}]"))?;
        for (n, row) in w.chunks_exact(in_dim.max(1)).take(out_dim).enumerate() {
            let (p, c) = (n / PANEL, n % PANEL);
            let panel = &mut packed.panels[p * in_dim * PANEL..(p + 1) * in_dim * PANEL];
            for (k, &v) in row.iter().enumerate() {
                panel[k * PANEL + c] = v;
            }
        }
        Ok(packed)
    }

    /// Pack `W^T` given row-major as `[in_dim, out_dim]` (a matrix used as the right-hand factor,
    /// `y = x M`, as attention's values are); a buffer of another length is an error.
    pub fn pack_transposed(w_t: &[f32], in_dim: usize, out_dim: usize) -> Result<Self> {
        let mut packed = Self::zeroed(w_t.len(), out_dim, in_dim, format!("[{in_dim}, {out_dim}]^T"))?;
        for (k, row) in w_t.chunks_exact(out_dim.max(1)).take(in_dim).enumerate() {
            for (p, part) in row.chunks(PANEL).enumerate() {
                let at = p * in_dim * PANEL + k * PANEL;
                packed.panels[at..at + part.len()].copy_from_slice(part);
            }
        }
        Ok(packed)
    }

    /// Zero panels for a weight given as `found` values, which must be `out_dim * in_dim`.
    fn zeroed(found: usize, out_dim: usize, in_dim: usize, shape: String) -> Result<Self> {
        if found != out_dim * in_dim {
            return Err(input_err("Linear weight", format!("{found} values for {shape}")));
        }
        let panels = vec![0.0f32; out_dim.div_ceil(PANEL) * in_dim * PANEL];
        Ok(Self { out_dim, in_dim, panels })
    }

    /// Rows of `W` (output features).
    pub fn out_dim(&self) -> usize {
        self.out_dim
    }

    /// Columns of `W` (input features).
    pub fn in_dim(&self) -> usize {
        self.in_dim
    }

    /// `y [rows, out] = act(x [rows, in] · W^T + b)` for row-major `x`; one task per panel.
    /// `x` must hold `rows * in_dim` values and `bias` `out_dim`; anything else is an error.
    pub fn forward(&self, x: &[f32], rows: usize, bias: &[f32], act: Activation) -> Result<Vec<f32>> {
        if x.len() != rows * self.in_dim {
            let found = x.len();
            return Err(input_err("Linear input", format!("{found} values for [{rows}, {}]", self.in_dim)));
        }
        if bias.len() != self.out_dim {
            return Err(input_err("Linear bias", format!("{} values for [{}]", bias.len(), self.out_dim)));
        }
        Ok(self.forward_on(Arch::new(), x, rows, bias, act))
    }

    /// [`Self::forward`] on a chosen instruction set (tests pin each one against the others).
    fn forward_on(&self, arch: Arch, x: &[f32], rows: usize, bias: &[f32], act: Activation) -> Vec<f32> {
        let (in_dim, out_dim) = (self.in_dim, self.out_dim);
        if rows == 0 || out_dim == 0 {
            return vec![0.0f32; rows * out_dim];
        }
        let panel_len = in_dim * PANEL;
        let tiles: Vec<Vec<f32>> = (0..out_dim.div_ceil(PANEL))
            .into_par_iter()
            .map(|p| {
                let panel = &self.panels[p * panel_len..(p + 1) * panel_len];
                let bias = &bias[p * PANEL..((p + 1) * PANEL).min(out_dim)];
                let mut out = vec![0.0f32; rows * PANEL];
                let rest = &self.panels[(p + 1) * panel_len..];
                let after = &rest[..rest.len().min(K_BLOCK * PANEL)];
                arch.dispatch(PanelTask { x, in_dim, panel, bias, act, after, out: &mut out });
                out
            })
            .collect();
        // Row by row from the panels' outputs, straight into an unfilled buffer (no zeroing pass).
        let mut y = Vec::with_capacity(rows * out_dim);
        for m in 0..rows {
            for (p, out) in tiles.iter().enumerate() {
                let width = PANEL.min(out_dim - p * PANEL);
                y.extend_from_slice(&out[m * PANEL..m * PANEL + width]);
            }
        }
        y
    }
}

/// A packed `nn.Linear` (and its activation) as a candle op on `[rows, in]` f32 CPU tensors.
#[derive(Debug, Clone)]
pub struct PackedLinear {
    weight: Arc<PackedWeight>,
    bias: Arc<[f32]>,
    act: Activation,
}

impl PackedLinear {
    /// From a row-major `[out, in]` weight and its `[out]` bias.
    pub fn new(weight: &[f32], bias: &[f32], in_dim: usize) -> Result<Self> {
        let weight = Arc::new(PackedWeight::pack(weight, bias.len(), in_dim)?);
        Ok(Self { weight, bias: bias.into(), act: Activation::Identity })
    }

    /// The same weights with another activation (shares the packed panels).
    pub fn with_activation(&self, act: Activation) -> Self {
        Self { act, ..self.clone() }
    }

    /// Output features.
    pub fn out_dim(&self) -> usize {
        self.weight.out_dim
    }
}

impl CustomOp1 for PackedLinear {
    fn name(&self) -> &'static str {
        "packed-linear-f32"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let CpuStorage::F32(data) = storage else { candle_core::bail!("packed-linear-f32: input is not f32") };
        let (rows, in_dim) = layout.shape().dims2()?;
        if in_dim != self.weight.in_dim {
            candle_core::bail!("packed-linear-f32: input width {in_dim}, weight expects {}", self.weight.in_dim)
        }
        let Some((start, end)) = layout.contiguous_offsets() else {
            candle_core::bail!("packed-linear-f32: non-contiguous input")
        };
        let y = self.weight.forward(&data[start..end], rows, &self.bias, self.act).map_err(candle_core::Error::wrap)?;
        Ok((CpuStorage::F32(y), Shape::from((rows, self.weight.out_dim))))
    }
}

/// Every input row against one panel, written as `out [rows, 64]` = `act(x W^T + b)`.
struct PanelTask<'a> {
    x: &'a [f32],
    in_dim: usize,
    panel: &'a [f32],
    /// The panel's slice of the bias (shorter than 64 for the last panel).
    bias: &'a [f32],
    act: Activation,
    /// The first block of whatever follows this panel in memory (the next panel), to prefetch.
    after: &'a [f32],
    out: &'a mut [f32],
}

impl WithSimd for PanelTask<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self, simd: S) -> Self::Output {
        let PanelTask { x, in_dim, panel, bias, act, after, out } = self;
        let rows = out.len() / PANEL;
        let tile_cols = TILE_VECS * S::F32_LANES;
        // Rows per tile: 6 x 4 accumulators fill AVX-512's 32 registers; narrower ISAs have 16.
        let tile_rows = if S::F32_LANES >= 16 { 6 } else { 3 };
        // A block of K_BLOCK panel rows (16 KiB) stays in L1 while every row tile uses it, so the
        // panel comes from memory once; the tiles prefetch the next block into L2 meanwhile.
        for k0 in (0..in_dim).step_by(K_BLOCK) {
            let k1 = (k0 + K_BLOCK).min(in_dim);
            let block = Block { k0, k1, first: k0 == 0, panel: &panel[k0 * PANEL..k1 * PANEL] };
            let next = if k1 < in_dim { &panel[k1 * PANEL..(k1 + K_BLOCK).min(in_dim) * PANEL] } else { after };
            for col0 in (0..PANEL).step_by(tile_cols) {
                // Equal tiles (20 rows = 4 x 5, not 6 + 6 + 6 + 2): a short tile wastes its loads.
                let n_tiles = rows.div_ceil(tile_rows);
                let mut m0 = 0;
                for t in 0..n_tiles {
                    let r = (rows - m0) / (n_tiles - t);
                    let x_tile = &x[m0 * in_dim..(m0 + r) * in_dim];
                    let out_tile = &mut out[m0 * PANEL..(m0 + r) * PANEL];
                    // Every tile asks for its share of the next block's cache lines, so the block
                    // arrives in L2 while this one is multiplied.
                    let ahead = if col0 == 0 {
                        let lines = next.len() / 16;
                        &next[t * lines / n_tiles * 16..(t + 1) * lines / n_tiles * 16]
                    } else {
                        &[]
                    };
                    match r {
                        6 => tile::<S, 6>(simd, x_tile, in_dim, &block, col0, ahead, out_tile),
                        5 => tile::<S, 5>(simd, x_tile, in_dim, &block, col0, ahead, out_tile),
                        4 => tile::<S, 4>(simd, x_tile, in_dim, &block, col0, ahead, out_tile),
                        3 => tile::<S, 3>(simd, x_tile, in_dim, &block, col0, ahead, out_tile),
                        2 => tile::<S, 2>(simd, x_tile, in_dim, &block, col0, ahead, out_tile),
                        _ => tile::<S, 1>(simd, x_tile, in_dim, &block, col0, ahead, out_tile),
                    }
                    m0 += r;
                }
            }
        }
        // Epilogue while the tile is in cache, in parallel and vectorised with the rest.
        for row in out.chunks_exact_mut(PANEL) {
            let row = &mut row[..bias.len()];
            match act {
                Activation::Identity => row.iter_mut().zip(bias).for_each(|(v, &b)| *v += b),
                Activation::GeluErf => row.iter_mut().zip(bias).for_each(|(v, &b)| *v = gelu_erf(*v + b)),
            }
        }
    }
}

/// `0.5 x (1 + erf(x / sqrt 2))` with the Abramowitz-Stegun 7.1.26 erf (|error| <= 1.5e-7) and
/// [`exp_f32`], branch-free so that it vectorises (the tanh form would be off by 1e-4).
#[inline(always)]
pub fn gelu_erf(x: f32) -> f32 {
    let a = (x * std::f32::consts::FRAC_1_SQRT_2).abs();
    let t = 1.0 / (1.0 + 0.327_591_1 * a);
    let poly = t * (0.254_829_6 + t * (-0.284_496_74 + t * (1.421_413_8 + t * (-1.453_152_1 + t * 1.061_405_4))));
    let erf_abs = 1.0 - poly * exp_f32(-a * a);
    0.5 * x * (1.0 + erf_abs.copysign(x))
}

/// `e^x` in f32 to ~1 ulp without a libm call (Cephes `expf`: `x = n ln 2 + r`, degree-6 polynomial
/// in `r`, then `2^n` through the exponent bits), so loops over it vectorise. Inputs above 88 clamp
/// to 88 (GELU only asks for `e^(-a^2)`).
#[inline(always)]
pub fn exp_f32(x: f32) -> f32 {
    // Below -87.3 the result is subnormal; clamping gives ~1e-38 instead of 0, far below any tolerance.
    let x = x.clamp(-87.336_55, 88.0);
    let n = (x * std::f32::consts::LOG2_E).round();
    let r = x - n * 0.693_359_4 + n * 2.121_944_4e-4;
    let p = 1.987_569_1e-4;
    let p = p * r + 1.398_199_9e-3;
    let p = p * r + 8.333_452e-3;
    let p = p * r + 4.166_579_6e-2;
    let p = p * r + 0.166_666_65;
    let p = p * r + 0.5;
    let y = p * r * r + r + 1.0;
    // n is in [-126, 127] here, so the biased exponent stays a normal number's.
    y * f32::from_bits(((n as i32 + 127) as u32) << 23)
}

/// Panel rows `k0..k1`; `first` starts the sums at zero instead of the partial sums in `out`.
struct Block<'a> {
    k0: usize,
    k1: usize,
    first: bool,
    panel: &'a [f32],
}

/// `R` rows x `TILE_VECS` vectors of outputs over one block of `k`: per `k`, `TILE_VECS` panel loads,
/// `R` broadcasts and `R * TILE_VECS` FMAs; each output is one sequential FMA chain over `k`.
#[inline(always)]
fn tile<S: Simd, const R: usize>(
    simd: S,
    x: &[f32],
    in_dim: usize,
    block: &Block,
    col0: usize,
    ahead: &[f32],
    out: &mut [f32],
) {
    let lanes = S::F32_LANES;
    let cols = col0..col0 + TILE_VECS * lanes;
    let zero = simd.splat_f32s(0.0);
    let mut acc = [[zero; TILE_VECS]; R];
    if !block.first {
        for (acc_i, out_row) in acc.iter_mut().zip(out.chunks_exact(PANEL)) {
            let (src, _) = S::as_simd_f32s(&out_row[cols.clone()]);
            for (a, &s) in acc_i.iter_mut().zip(src) {
                *a = s;
            }
        }
    }
    let x_rows: [&[f32]; R] = std::array::from_fn(|i| &x[i * in_dim + block.k0..i * in_dim + block.k1]);
    let ahead_lines = ahead.len() / 16;
    let lines_per_k = ahead_lines.div_ceil((block.k1 - block.k0).max(1));
    for (k, panel_row) in block.panel.chunks_exact(PANEL).enumerate() {
        for j in 0..lines_per_k {
            let line = k * lines_per_k + j;
            if line < ahead_lines {
                prefetch_l2(&ahead[line * 16..]);
            }
        }
        let (w, _) = S::as_simd_f32s(&panel_row[cols.clone()]);
        let w: [S::f32s; TILE_VECS] = std::array::from_fn(|j| w[j]);
        for (acc_i, x_row) in acc.iter_mut().zip(&x_rows) {
            let xi = simd.splat_f32s(x_row[k]);
            for (a, &wj) in acc_i.iter_mut().zip(&w) {
                *a = simd.mul_add_f32s(xi, wj, *a);
            }
        }
    }
    for (acc_i, out_row) in acc.iter().zip(out.chunks_exact_mut(PANEL)) {
        let (dst, _) = S::as_mut_simd_f32s(&mut out_row[cols.clone()]);
        for (d, &a) in dst.iter_mut().zip(acc_i) {
            *d = a;
        }
    }
}

/// Ask for the cache line holding `data[0]` to be brought into L2 (a hint; a no-op off x86-64).
#[inline(always)]
fn prefetch_l2(data: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    #[allow(unsafe_code)]
    // SAFETY: `prefetcht1` only hints the cache and cannot fault, whatever the address; it is
    // `unsafe` only for its `sse` target feature, which every x86-64 CPU has.
    unsafe {
        core::arch::x86_64::_mm_prefetch::<{ core::arch::x86_64::_MM_HINT_T1 }>(data.as_ptr().cast());
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = data;
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn linear_rows(x: &[f32], w: &[f32], b: &[f32], rows: usize, in_dim: usize) -> Vec<f32> {
        PackedWeight::pack(w, b.len(), in_dim)
            .and_then(|p| p.forward(x, rows, b, Activation::Identity))
            .expect("kernel")
    }

    fn naive(x: &[f32], w: &[f32], b: &[f32], rows: usize, in_dim: usize) -> Vec<f64> {
        let out = b.len();
        let mut y = vec![0.0f64; rows * out];
        for m in 0..rows {
            for n in 0..out {
                let s: f64 = (0..in_dim).map(|k| f64::from(x[m * in_dim + k]) * f64::from(w[n * in_dim + k])).sum();
                y[m * out + n] = s + f64::from(b[n]);
            }
        }
        y
    }

    #[test]
    fn matches_a_float64_product_on_ragged_shapes() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        // Rows and columns that leave every kind of ragged tile; widths with and without a SIMD tail.
        for &(rows, in_dim, out) in
            &[(1, 1, 1), (3, 7, 5), (4, 16, 4), (5, 33, 130), (8, 768, 68), (37, 100, 9), (13, 200, 64)]
        {
            let x: Vec<f32> = (0..rows * in_dim).map(|_| rng.random_range(-1.0..1.0)).collect();
            let w: Vec<f32> = (0..out * in_dim).map(|_| rng.random_range(-1.0..1.0)).collect();
            let b: Vec<f32> = (0..out).map(|_| rng.random_range(-1.0..1.0)).collect();
            let ours = linear_rows(&x, &w, &b, rows, in_dim);
            let exact = naive(&x, &w, &b, rows, in_dim);
            assert_eq!(ours.len(), exact.len());
            for (idx, (&o, &e)) in ours.iter().zip(&exact).enumerate() {
                // f32 accumulation of in_dim products of magnitude <= 1.
                let tol = 4.0 * f64::from(f32::EPSILON) * (in_dim as f64 + 1.0);
                assert!((f64::from(o) - e).abs() <= tol, "{rows}x{in_dim}x{out} at {idx}: {o} vs {e}");
            }
        }
    }

    #[test]
    fn every_instruction_set_gives_the_same_bits() {
        // Each output is one fused multiply-add chain over k in order, whatever the vector width.
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let (rows, in_dim, out) = (11, 150, 70);
        let x: Vec<f32> = (0..rows * in_dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        let w: Vec<f32> = (0..out * in_dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        let b: Vec<f32> = (0..out).map(|_| rng.random_range(-1.0..1.0)).collect();
        let packed = PackedWeight::pack(&w, out, in_dim).expect("pack");
        for act in [Activation::Identity, Activation::GeluErf] {
            let best = packed.forward(&x, rows, &b, act).expect("best");
            let scalar = packed.forward_on(Arch::Scalar, &x, rows, &b, act);
            assert_eq!(best, scalar, "{act:?}");
            #[cfg(target_arch = "x86_64")]
            if let Some(v3) = pulp::x86::V3::try_new() {
                assert_eq!(best, packed.forward_on(Arch::V3(v3), &x, rows, &b, act), "{act:?}");
            }
            // And a row alone gives the same bits as inside a batch.
            let alone = packed.forward(&x[5 * in_dim..6 * in_dim], 1, &b, act).expect("alone");
            assert_eq!(alone[..], best[5 * out..6 * out], "{act:?}");
        }
    }

    #[test]
    fn packing_the_transpose_gives_the_same_panels() {
        let mut rng = ChaCha8Rng::seed_from_u64(13);
        let (out, in_dim) = (70, 9);
        let w: Vec<f32> = (0..out * in_dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        let w_t: Vec<f32> = (0..in_dim * out).map(|i| w[(i % out) * in_dim + i / out]).collect();
        let a = PackedWeight::pack(&w, out, in_dim).expect("pack");
        let b = PackedWeight::pack_transposed(&w_t, in_dim, out).expect("pack_transposed");
        assert_eq!((a.out_dim, a.in_dim, &a.panels), (b.out_dim, b.in_dim, &b.panels));
        let err = PackedWeight::pack_transposed(&w_t[1..], in_dim, out).expect_err("one value short");
        assert!(err.to_string().contains("[9, 70]^T"), "{err}");
    }

    #[test]
    fn exp_is_within_two_ulp_of_libm() {
        for i in -87_000..88_000 {
            let x = i as f32 * 1e-3;
            let (ours, libm) = (exp_f32(x), x.exp());
            assert!((ours - libm).abs() <= 2.0 * f32::EPSILON * libm, "exp({x}): {ours} vs {libm}");
        }
        assert!(exp_f32(-1e4) < 1e-37 && exp_f32(-1e4) >= 0.0);
        assert!(exp_f32(f32::NEG_INFINITY) >= 0.0);
    }

    #[test]
    fn fused_gelu_matches_the_float64_erf_form() {
        // libm's erf in f64 as the reference; A&S 7.1.26 guarantees 1.5e-7 on erf.
        for i in -8000..=8000 {
            let x = i as f32 * 1e-3;
            let exact = 0.5 * f64::from(x) * (1.0 + erf_f64(f64::from(x) / std::f64::consts::SQRT_2));
            let ours = f64::from(gelu_erf(x));
            assert!((ours - exact).abs() <= 1e-6 * (1.0 + exact.abs()), "gelu({x}): {ours} vs {exact}");
        }
    }

    /// erf by its Maclaurin series (|x| < 3) or the continued fraction tail, both in f64.
    fn erf_f64(x: f64) -> f64 {
        if x.abs() < 3.0 {
            let (mut term, mut sum, mut n) = (x, x, 0.0f64);
            while term.abs() > 1e-17 {
                n += 1.0;
                term *= -x * x / n;
                sum += term / (2.0 * n + 1.0);
            }
            sum * 2.0 / std::f64::consts::PI.sqrt()
        } else {
            // erfc(x) = exp(-x^2)/(x sqrt(pi)) * (1 - 1/(2x^2) + 3/(4x^4) - ...) is < 2.3e-5 here.
            let x2 = x * x;
            let tail = (-x2).exp() / (x.abs() * std::f64::consts::PI.sqrt()) * (1.0 - 0.5 / x2 + 0.75 / (x2 * x2));
            (1.0 - tail).copysign(x)
        }
    }

    #[test]
    fn wrong_lengths_are_typed_errors_naming_the_part() {
        let err = PackedWeight::pack(&[1.0; 5], 2, 3).expect_err("5 values for [2, 3]");
        assert!(err.to_string().contains("Linear weight"), "{err}");
        let packed = PackedWeight::pack(&[1.0; 6], 2, 3).expect("pack");
        let err = packed.forward(&[1.0; 5], 2, &[0.0; 2], Activation::Identity).expect_err("short x");
        assert!(err.to_string().contains("Linear input") && err.to_string().contains("[2, 3]"), "{err}");
        let err = packed.forward(&[1.0; 6], 2, &[0.0; 3], Activation::Identity).expect_err("long bias");
        assert!(err.to_string().contains("Linear bias"), "{err}");
    }

    #[test]
    fn zero_width_input_gives_the_bias() {
        let y = linear_rows(&[], &[], &[1.0, 2.0], 2, 0);
        assert_eq!(y, vec![1.0, 2.0, 1.0, 2.0]);
    }
}

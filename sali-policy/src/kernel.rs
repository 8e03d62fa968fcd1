//! CPU kernel for `y = x W^T + b` with few rows (a navigation step has 8–45 tokens).
//!
//! With so few rows, candle's `gemm` spends as long packing `W` into panels on every call as it does
//! multiplying. Here `W` is packed into panels once, when the model loads, and each call streams
//! the panels front to back through an outer-product register tile. SIMD comes from `pulp`'s runtime dispatch (AVX-512, AVX2+FMA or scalar), so there is no
//! `unsafe` here and a machine without AVX-512 gets the same answer up to summation order.

use std::sync::Arc;

use candle_core::{CpuStorage, CustomOp1, Layout, Shape};
use pulp::{Arch, Simd, WithSimd};
use rayon::prelude::*;

/// Output columns per panel: four AVX-512 vectors, the register tile's width.
const PANEL: usize = 64;
/// Vectors per row of a register tile.
const TILE_VECS: usize = 4;
/// Panel rows per cache block: 64 x 64 floats = 16 KiB of L1.
const K_BLOCK: usize = 64;

/// `W [out, in]` repacked once into column panels: panel `p` holds `W[64p + c][k]` at `[k][c]`, so a
/// register tile streams it front to back (zero-padded past `out`).
#[derive(Debug, Clone)]
pub struct PackedWeight {
    out_dim: usize,
    in_dim: usize,
    panels: Vec<f32>,
}

impl PackedWeight {
    /// Pack a row-major `[out_dim, in_dim]` weight.
    pub fn pack(w: &[f32], out_dim: usize, in_dim: usize) -> Self {
        debug_assert_eq!(w.len(), out_dim * in_dim);
        let n_panels = out_dim.div_ceil(PANEL);
        let mut panels = vec![0.0f32; n_panels * in_dim * PANEL];
        for (n, row) in w.chunks_exact(in_dim.max(1)).take(out_dim).enumerate() {
            let (p, c) = (n / PANEL, n % PANEL);
            let panel = &mut panels[p * in_dim * PANEL..(p + 1) * in_dim * PANEL];
            for (k, &v) in row.iter().enumerate() {
                panel[k * PANEL + c] = v;
            }
        }
        Self { out_dim, in_dim, panels }
    }

    /// Rows of `W` (output features).
    pub fn out_dim(&self) -> usize {
        self.out_dim
    }

    /// Columns of `W` (input features).
    pub fn in_dim(&self) -> usize {
        self.in_dim
    }

    /// `y [rows, out] = x [rows, in] · W^T + b` for row-major `x`; one task per panel.
    pub fn forward(&self, x: &[f32], rows: usize, bias: &[f32]) -> Vec<f32> {
        self.forward_on(Arch::new(), x, rows, bias)
    }

    /// [`Self::forward`] on a chosen instruction set (tests pin each one against the others).
    fn forward_on(&self, arch: Arch, x: &[f32], rows: usize, bias: &[f32]) -> Vec<f32> {
        let (in_dim, out_dim) = (self.in_dim, self.out_dim);
        debug_assert_eq!(x.len(), rows * in_dim);
        debug_assert_eq!(bias.len(), out_dim);
        let mut y = vec![0.0f32; rows * out_dim];
        if rows == 0 || out_dim == 0 {
            return y;
        }
        let panel_len = in_dim * PANEL;
        let tiles: Vec<Vec<f32>> = (0..out_dim.div_ceil(PANEL))
            .into_par_iter()
            .map(|p| {
                let panel = &self.panels[p * panel_len..(p + 1) * panel_len];
                let mut out = vec![0.0f32; rows * PANEL];
                arch.dispatch(PanelTask { x, in_dim, panel, out: &mut out });
                out
            })
            .collect();
        for (p, out) in tiles.iter().enumerate() {
            let n0 = p * PANEL;
            let width = PANEL.min(out_dim - n0);
            for (y_row, out_row) in y.chunks_exact_mut(out_dim).zip(out.chunks_exact(PANEL)) {
                for ((y, &o), &b) in y_row[n0..n0 + width].iter_mut().zip(&out_row[..width]).zip(&bias[n0..n0 + width])
                {
                    *y = o + b;
                }
            }
        }
        y
    }
}

/// A packed `nn.Linear` as a candle op on `[rows, in]` f32 CPU tensors.
#[derive(Debug, Clone)]
pub struct PackedLinear {
    weight: Arc<PackedWeight>,
    bias: Arc<[f32]>,
}

impl PackedLinear {
    /// From a row-major `[out, in]` weight and its `[out]` bias.
    pub fn new(weight: &[f32], bias: &[f32], in_dim: usize) -> Self {
        Self { weight: Arc::new(PackedWeight::pack(weight, bias.len(), in_dim)), bias: bias.into() }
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
        let y = self.weight.forward(&data[start..end], rows, &self.bias);
        Ok((CpuStorage::F32(y), Shape::from((rows, self.weight.out_dim))))
    }
}

/// Every input row against one panel, written as `out [rows, 64]`.
struct PanelTask<'a> {
    x: &'a [f32],
    in_dim: usize,
    panel: &'a [f32],
    out: &'a mut [f32],
}

impl WithSimd for PanelTask<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self, simd: S) -> Self::Output {
        let PanelTask { x, in_dim, panel, out } = self;
        let rows = out.len() / PANEL;
        let tile_cols = TILE_VECS * S::F32_LANES;
        // Rows per tile: 6 x 4 accumulators fill AVX-512's 32 registers; narrower ISAs have 16.
        let tile_rows = if S::F32_LANES >= 16 { 6 } else { 3 };
        // A block of K_BLOCK panel rows (16 KiB) stays in L1 while every row tile uses it, so the
        // panel comes from memory once while the FMAs run (no prefetch intrinsics without unsafe).
        for k0 in (0..in_dim).step_by(K_BLOCK) {
            let k1 = (k0 + K_BLOCK).min(in_dim);
            let block = Block { k0, k1, first: k0 == 0, panel: &panel[k0 * PANEL..k1 * PANEL] };
            for col0 in (0..PANEL).step_by(tile_cols) {
                // Equal tiles (20 rows = 4 x 5, not 6 + 6 + 6 + 2): a short tile wastes its loads.
                let n_tiles = rows.div_ceil(tile_rows);
                let mut m0 = 0;
                for t in 0..n_tiles {
                    let r = (rows - m0) / (n_tiles - t);
                    let x_tile = &x[m0 * in_dim..(m0 + r) * in_dim];
                    let out_tile = &mut out[m0 * PANEL..(m0 + r) * PANEL];
                    match r {
                        6 => tile::<S, 6>(simd, x_tile, in_dim, &block, col0, out_tile),
                        5 => tile::<S, 5>(simd, x_tile, in_dim, &block, col0, out_tile),
                        4 => tile::<S, 4>(simd, x_tile, in_dim, &block, col0, out_tile),
                        3 => tile::<S, 3>(simd, x_tile, in_dim, &block, col0, out_tile),
                        2 => tile::<S, 2>(simd, x_tile, in_dim, &block, col0, out_tile),
                        _ => tile::<S, 1>(simd, x_tile, in_dim, &block, col0, out_tile),
                    }
                    m0 += r;
                }
            }
        }
    }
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
fn tile<S: Simd, const R: usize>(simd: S, x: &[f32], in_dim: usize, block: &Block, col0: usize, out: &mut [f32]) {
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
    for (k, panel_row) in block.panel.chunks_exact(PANEL).enumerate() {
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

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn linear_rows(x: &[f32], w: &[f32], b: &[f32], rows: usize, in_dim: usize) -> Vec<f32> {
        PackedWeight::pack(w, b.len(), in_dim).forward(x, rows, b)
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
        let packed = PackedWeight::pack(&w, out, in_dim);
        let best = packed.forward(&x, rows, &b);
        let scalar = packed.forward_on(Arch::Scalar, &x, rows, &b);
        assert_eq!(best, scalar);
        #[cfg(target_arch = "x86_64")]
        if let Some(v3) = pulp::x86::V3::try_new() {
            assert_eq!(best, packed.forward_on(Arch::V3(v3), &x, rows, &b));
        }
        // And a row alone gives the same bits as inside a batch.
        let alone = packed.forward(&x[5 * in_dim..6 * in_dim], 1, &b);
        assert_eq!(alone[..], best[5 * out..6 * out]);
    }

    #[test]
    fn zero_width_input_gives_the_bias() {
        let y = linear_rows(&[], &[], &[1.0, 2.0], 2, 0);
        assert_eq!(y, vec![1.0, 2.0, 1.0, 2.0]);
    }
}

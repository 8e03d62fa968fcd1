//! The waypoint model (CWP, Hong et al. 2022; IMAGINE_SPEC §4): an RGB-D panorama → a 120 × 12 heatmap (3°
//! angle bins clockwise from the panorama's heading, 0.25 m distance bins) → NMS → waypoints. Post-processing
//! and training targets are CWP's, quirks included.

use candle_core::{D, Device, Tensor};
use candle_nn::VarBuilder;
use serde::{Deserialize, Serialize};

use crate::error::{ImagineError, Result, check_dims, check_finite};
use crate::nn::{ConvNormAct, ConvSpec, LayerNorm, Linear, weights};

const MODEL: &str = "waypoint";
/// Angle bins (3° each).
pub const ANGLE_BINS: usize = 120;
/// Distance bins (0.25 m each).
pub const DIST_BINS: usize = 12;
/// Tokens (12 sectors of 30°, like CWP's 12 views).
pub const SECTORS: usize = 12;
/// Rows are rolled by this many bins so token k is centred on bin 10k (`HEATMAP_OFFSET`).
pub const HEATMAP_OFFSET: usize = 5;
const ANGLES_PER_SECTOR: usize = ANGLE_BINS / SECTORS;

/// Shape of the waypoint model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WaypointConfig {
    /// Input panorama height H (width 2H); a multiple of 2^levels.
    pub height: usize,
    /// Channels of the first encoder level; level l has `base · 2^l`.
    pub base_channels: usize,
    /// Stride-2 encoder levels; the encoded width 2H / 2^levels must be ≥ 12.
    pub levels: usize,
    /// Transformer width, heads, layers and feed-forward width (CWP: 768, 12, 2, 3072).
    pub hidden: usize,
    pub heads: usize,
    pub layers: usize,
    pub ffn: usize,
}

impl Default for WaypointConfig {
    fn default() -> Self {
        Self { height: 64, base_channels: 16, levels: 3, hidden: 64, heads: 4, layers: 2, ffn: 128 }
    }
}

impl WaypointConfig {
    pub fn tiny() -> Self {
        Self { height: 16, base_channels: 4, levels: 1, hidden: 16, heads: 2, layers: 1, ffn: 16 }
    }
    fn validate(&self) -> Result<()> {
        let bad = |field, reason: String| Err(ImagineError::Config { model: MODEL, field, reason });
        if self.height == 0 || !self.height.is_multiple_of(1 << self.levels) {
            return bad("height", format!("{} is not a positive multiple of 2^{}", self.height, self.levels));
        }
        if (2 * self.height) >> self.levels < SECTORS {
            return bad("levels", format!("encoded width {} < 12 sectors", (2 * self.height) >> self.levels));
        }
        if self.heads == 0 || !self.hidden.is_multiple_of(self.heads) {
            return bad("heads", format!("hidden {} not divisible by {} heads", self.hidden, self.heads));
        }
        if self.base_channels == 0 || self.ffn == 0 {
            return bad("base_channels/ffn", "zero".into());
        }
        Ok(())
    }
    fn channels(&self, level: usize) -> usize {
        self.base_channels << level
    }
}

#[derive(Debug, Clone)]
struct Layer {
    q: Linear,
    k: Linear,
    v: Linear,
    o: Linear,
    ln1: LayerNorm,
    ff1: Linear,
    ff2: Linear,
    ln2: LayerNorm,
}

impl Layer {
    fn load(vb: VarBuilder, cfg: &WaypointConfig) -> candle_core::Result<Self> {
        let h = cfg.hidden;
        Ok(Self {
            q: Linear::load(vb.pp("attention.query"), h, h)?,
            k: Linear::load(vb.pp("attention.key"), h, h)?,
            v: Linear::load(vb.pp("attention.value"), h, h)?,
            o: Linear::load(vb.pp("attention.output"), h, h)?,
            ln1: LayerNorm::load(vb.pp("attention.norm"), h, 1e-12)?,
            ff1: Linear::load(vb.pp("intermediate"), h, cfg.ffn)?,
            ff2: Linear::load(vb.pp("output"), cfg.ffn, h)?,
            ln2: LayerNorm::load(vb.pp("output_norm"), h, 1e-12)?,
        })
    }

    /// Post-LN BERT layer; `mask` [12, 12] is 0 where attention is allowed and −10000 elsewhere.
    fn forward(&self, x: &Tensor, mask: &Tensor, heads: usize) -> Result<Tensor> {
        let (b, n, h) = x.dims3()?;
        let d = h / heads;
        let split = |t: Tensor| -> Result<Tensor> { Ok(t.reshape((b, n, heads, d))?.transpose(1, 2)?.contiguous()?) };
        let (q, k, v) = (split(self.q.forward(x)?)?, split(self.k.forward(x)?)?, split(self.v.forward(x)?)?);
        let scores = (q.matmul(&k.t()?.contiguous()?)? / (d as f64).sqrt())?.broadcast_add(mask)?;
        let att = candle_nn::ops::softmax(&scores, D::Minus1)?.matmul(&v)?;
        let att = att.transpose(1, 2)?.reshape((b, n, h))?;
        let x = self.ln1.forward(&(self.o.forward(&att)? + x)?)?;
        let f = self.ff2.forward(&self.ff1.forward(&x)?.gelu_erf()?)?;
        self.ln2.forward(&(f + x)?)
    }
}

/// The waypoint predictor. Keys: `encoder.{l}`, `embed`, `layers.{i}.…`, `head.{0,1}`.
#[derive(Debug, Clone)]
pub struct WaypointModel {
    cfg: WaypointConfig,
    encoder: Vec<ConvNormAct>,
    sector_pool: Tensor,
    embed: Linear,
    layers: Vec<Layer>,
    head: (Linear, Linear),
    mask: Tensor,
}

/// Column weights [W_enc, 12] that pool encoded columns into the 12 sectors: sector k is centred on heading
/// 30k° clockwise from the panorama's centre column, with triangular weights over ±30°.
fn sector_pool(width: usize, device: &Device) -> Result<Tensor> {
    let mut m = vec![0f32; width * SECTORS];
    for k in 0..SECTORS {
        let mut sum = 0.0;
        for c in 0..width {
            // Column centre heading, degrees clockwise from the centre column (world-aligned pano layout).
            let theta = 360.0 * (c as f64 + 0.5) / width as f64 - 180.0;
            let delta = (theta - 30.0 * k as f64).rem_euclid(360.0);
            let delta = delta.min(360.0 - delta);
            let w = (1.0 - delta / 30.0).max(0.0);
            m[c * SECTORS + k] = w as f32;
            sum += w;
        }
        for c in 0..width {
            m[c * SECTORS + k] /= sum as f32;
        }
    }
    Ok(Tensor::from_vec(m, (width, SECTORS), device)?)
}

impl WaypointModel {
    pub fn load(vb: VarBuilder, cfg: &WaypointConfig) -> Result<Self> {
        cfg.validate()?;
        let w = weights(MODEL);
        let mut encoder = Vec::new();
        let mut c = 4;
        for l in 0..cfg.levels {
            encoder.push(
                ConvNormAct::load(vb.pp(format!("encoder.{l}")), ConvSpec::same3(c, cfg.channels(l)).stride(2))
                    .map_err(&w)?,
            );
            c = cfg.channels(l);
        }
        let rows = cfg.height >> cfg.levels;
        let dev = vb.device().clone();
        let mut mask = vec![-10000f32; SECTORS * SECTORS];
        for i in 0..SECTORS {
            for j in [i, (i + 1) % SECTORS, (i + SECTORS - 1) % SECTORS] {
                mask[i * SECTORS + j] = 0.0;
            }
        }
        Ok(Self {
            cfg: cfg.clone(),
            encoder,
            sector_pool: sector_pool((2 * cfg.height) >> cfg.levels, &dev)?,
            embed: Linear::load(vb.pp("embed"), c * rows, cfg.hidden).map_err(&w)?,
            layers: (0..cfg.layers)
                .map(|i| Layer::load(vb.pp(format!("layers.{i}")), cfg).map_err(&w))
                .collect::<Result<_>>()?,
            head: (
                Linear::load(vb.pp("head.0"), cfg.hidden, cfg.hidden).map_err(&w)?,
                Linear::load(vb.pp("head.1"), cfg.hidden, ANGLES_PER_SECTOR * DIST_BINS).map_err(&w)?,
            ),
            mask: Tensor::from_vec(mask, (SECTORS, SECTORS), &dev)?,
        })
    }

    pub fn config(&self) -> &WaypointConfig {
        &self.cfg
    }

    /// `rgbd`: RGB in [0, 1] ⊕ depth / 10 m, [B, 4, H, 2H], world-aligned with the agent's heading at the centre
    /// column. Returns raw heatmap logits [B, 120, 12], row i = 3i° clockwise.
    pub fn forward(&self, rgbd: &Tensor) -> Result<Tensor> {
        let h = self.cfg.height;
        check_dims(MODEL, "rgbd", rgbd, &[None, Some(4), Some(h), Some(2 * h)])?;
        check_finite(MODEL, "rgbd", rgbd)?;
        let b = rgbd.dim(0)?;
        let mut y = rgbd.clone();
        for l in &self.encoder {
            y = l.forward(&y)?;
        }
        let (_, c, rows, w) = y.dims4()?;
        let pooled = y.reshape((b * c * rows, w))?.matmul(&self.sector_pool)?; // [B·C·rows, 12]
        let tokens = pooled.reshape((b, c * rows, SECTORS))?.transpose(1, 2)?.contiguous()?;
        let mut x = self.embed.forward(&tokens)?.relu()?;
        for l in &self.layers {
            x = l.forward(&x, &self.mask, self.cfg.heads)?;
        }
        let raw = self.head.1.forward(&self.head.0.forward(&x)?.relu()?)?; // [B, 12, 120]
        let raw = raw.reshape((b, ANGLE_BINS, DIST_BINS))?;
        // map[i] = raw[(i + 5) mod 120]: token k then covers bins 10k − 5 … 10k + 4.
        Ok(Tensor::cat(
            &[raw.narrow(1, HEATMAP_OFFSET, ANGLE_BINS - HEATMAP_OFFSET)?, raw.narrow(1, 0, HEATMAP_OFFSET)?],
            1,
        )?)
    }
}

/// CWP's loss: `Σ (logits − target)² / B / 120` on raw logits (no sigmoid).
pub fn waypoint_loss(logits: &Tensor, target: &Tensor) -> Result<Tensor> {
    let b = logits.dim(0)?;
    check_dims(MODEL, "logits", logits, &[None, Some(ANGLE_BINS), Some(DIST_BINS)])?;
    check_dims(MODEL, "target", target, &[Some(b), Some(ANGLE_BINS), Some(DIST_BINS)])?;
    check_finite(MODEL, "target", target)?;
    Ok(((logits - target)?.sqr()?.sum_all()? / (b * ANGLE_BINS) as f64)?)
}

/// How NMS turns the flat argmax index into a row: torch ≥ 1.7's true division (`y = row + col / 12`, CWP's
/// pinned torch 1.8.1) or integer division.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum RowDivision {
    #[default]
    True,
    Integer,
}

/// CWP's NMS settings (defaults: 5 picks, half-widths 7 distance bins and 5 angle bins).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NmsConfig {
    pub max_predictions: usize,
    pub sigma_dist: f64,
    pub sigma_angle: f64,
    pub division: RowDivision,
}

impl Default for NmsConfig {
    fn default() -> Self {
        Self { max_predictions: 5, sigma_dist: 7.0, sigma_angle: 5.0, division: RowDivision::True }
    }
}

/// One predicted waypoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Waypoint {
    pub angle_bin: usize,
    pub dist_bin: usize,
    /// 3°·angle_bin clockwise from the panorama's heading, radians (the Matterport heading offset).
    pub heading_rad: f64,
    /// (dist_bin + 1) · 0.25 m, the distance CWP executes.
    pub distance_m: f64,
    /// Softmax probability over all 1440 cells.
    pub prob: f64,
}

impl Waypoint {
    /// Position in the Matterport frame from the source position and the panorama's heading.
    pub fn position(&self, origin: [f64; 3], pano_heading_rad: f64) -> [f64; 3] {
        let th = pano_heading_rad + self.heading_rad;
        [origin[0] + self.distance_m * th.sin(), origin[1] + self.distance_m * th.cos(), origin[2]]
    }
}

/// Softmax over all 1440 cells (f64).
pub fn softmax_flat(logits: &[f32]) -> Result<Vec<f64>> {
    if logits.len() != ANGLE_BINS * DIST_BINS {
        return Err(ImagineError::Shape {
            model: MODEL,
            input: "heatmap",
            expected: "[120, 12]".into(),
            got: vec![logits.len()],
        });
    }
    if let Some((i, v)) = logits.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(ImagineError::BadValue { what: "heatmap logit", index: i, value: *v as f64 });
    }
    let max = logits.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b)) as f64;
    let e: Vec<f64> = logits.iter().map(|&x| (x as f64 - max).exp()).collect();
    let s: f64 = e.iter().sum();
    Ok(e.into_iter().map(|x| x / s).collect())
}

/// CWP's NMS on a probability map [120 × 12] (row-major): wrap to 122 rows (row 119 above, row 0 below), pick
/// `max_predictions` first maxima with no threshold, suppress |Δdist| ≤ σ_d (circular only as
/// `min(|Δ|, |Δ + 12|)`, CWP's quirk) and |Δrow| ≤ σ_a, then drop the wrap rows. Returns the kept map [120 × 12].
pub fn nms(prob: &[f64], cfg: &NmsConfig) -> Result<Vec<f64>> {
    if prob.len() != ANGLE_BINS * DIST_BINS {
        return Err(ImagineError::Shape {
            model: MODEL,
            input: "nms map",
            expected: "[120, 12]".into(),
            got: vec![prob.len()],
        });
    }
    let w = DIST_BINS;
    let rows = ANGLE_BINS + 2;
    let mut wrap = Vec::with_capacity(rows * w);
    wrap.extend_from_slice(&prob[(ANGLE_BINS - 1) * w..]);
    wrap.extend_from_slice(prob);
    wrap.extend_from_slice(&prob[..w]);
    let mut supp = wrap.clone();
    let mut out = vec![0.0; rows * w];
    for _ in 0..cfg.max_predictions {
        // First maximum in row-major order (torch/numpy argmax).
        let mut ix = 0;
        for (i, &v) in supp.iter().enumerate() {
            if v > supp[ix] {
                ix = i;
            }
        }
        out[ix] = wrap[ix];
        let y = match cfg.division {
            RowDivision::True => ix as f64 / w as f64,
            RowDivision::Integer => (ix / w) as f64,
        };
        let x = (ix % w) as f64;
        for r in 0..rows {
            for c in 0..w {
                let xd = c as f64 - x;
                let xd = xd.abs().min((xd + w as f64).abs());
                if xd <= cfg.sigma_dist && (r as f64 - y).abs() <= cfg.sigma_angle {
                    supp[r * w + c] = 0.0;
                }
            }
        }
    }
    for v in &mut out {
        if *v < 0.0 {
            *v = 0.0;
        }
    }
    Ok(out[w..(rows - 1) * w].to_vec())
}

/// Logits [120 × 12] → waypoints in row-major order (sorted by angle bin), as the CWP policy reads them.
pub fn heatmap_to_waypoints(logits: &[f32], cfg: &NmsConfig) -> Result<Vec<Waypoint>> {
    let kept = nms(&softmax_flat(logits)?, cfg)?;
    Ok(kept
        .iter()
        .enumerate()
        .filter(|(_, p)| **p != 0.0)
        .map(|(i, &p)| {
            let (a, d) = (i / DIST_BINS, i % DIST_BINS);
            Waypoint {
                angle_bin: a,
                dist_bin: d,
                heading_rad: (3.0 * a as f64).to_radians(),
                distance_m: (d + 1) as f64 * 0.25,
                prob: p,
            }
        })
        .collect())
}

/// What a ground-truth waypoint outside 0.25 … 3.25 m becomes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum OutOfRange {
    /// CWP's generator: the bin is −2 and numpy writes column 10 ("virtual waypoints").
    #[default]
    Column10,
    /// Dropped.
    Drop,
}

/// (angle bin, distance bin) of a target at `heading_rad` clockwise from the panorama's heading and
/// `distance_m`, as CWP's `edge_vec_to_indexes`: nearest 3° bin (a remainder ≥ 1.5° rounds up, 119 wraps to
/// 0), distance bin `floor(d / 0.25) − 1` when `floor(d / 0.25) ∈ [1, 12]`, else −2.
pub fn gt_bins(heading_rad: f64, distance_m: f64) -> (usize, i64) {
    let angle = heading_rad.rem_euclid(std::f64::consts::TAU);
    let step = std::f64::consts::TAU / ANGLE_BINS as f64;
    let mut a = (angle / step).floor() as usize;
    let rem = angle % step;
    if rem >= std::f64::consts::PI / ANGLE_BINS as f64 {
        a = if a >= ANGLE_BINS - 1 { 0 } else { a + 1 };
    }
    let a = a.min(ANGLE_BINS - 1);
    let di = (distance_m / 0.25).floor() as i64;
    let di = if !(1..=12).contains(&di) { -1 } else { di };
    (a, di - 1)
}

/// A ground-truth heatmap, CWP-style.
#[derive(Debug, Clone, PartialEq)]
pub struct GtHeatmap {
    /// Target [120 × 12] in [0, 10].
    pub target: Vec<f32>,
    /// Obstacle cells (1) [120 × 12].
    pub obstacle: Vec<u8>,
    /// CWP drops a node whose target peak is below 7.5 (all its waypoints blocked).
    pub keep: bool,
}

fn gaussian_kernel(sigma: f64) -> Vec<f64> {
    // scipy.ndimage: radius = int(truncate · σ + 0.5), truncate 4.
    let r = (4.0 * sigma + 0.5) as i64;
    let k: Vec<f64> = (-r..=r).map(|x| (-0.5 * (x * x) as f64 / (sigma * sigma)).exp()).collect();
    let s: f64 = k.iter().sum();
    k.into_iter().map(|v| v / s).collect()
}

/// CWP's target: a binary map (one waypoint per angle bin, the farther wins), a Gaussian blur σ = (1 angle
/// bin, wrapping; 2 distance bins, zero-padded by 10 columns each side as the source pads), scaled to peak
/// 10, zeroed on obstacle cells. `free_m`: per angle bin, the free distance before an obstacle (None = free
/// for 3 m). `waypoints`: (heading clockwise from the panorama's heading, distance m).
pub fn gt_heatmap(waypoints: &[(f64, f64)], free_m: Option<&[f64]>, out_of_range: OutOfRange) -> Result<GtHeatmap> {
    if let Some(f) = free_m
        && f.len() != ANGLE_BINS
    {
        return Err(ImagineError::LengthMismatch { what: "free distances", left: f.len(), right: ANGLE_BINS });
    }
    if let Some((i, v)) =
        free_m.unwrap_or(&[]).iter().enumerate().find(|(_, v)| !v.is_finite() && **v != f64::INFINITY || **v < 0.0)
    {
        return Err(ImagineError::BadValue { what: "free distance", index: i, value: *v });
    }
    for (i, &(h, d)) in waypoints.iter().enumerate() {
        if !h.is_finite() || !d.is_finite() || d < 0.0 {
            return Err(ImagineError::BadValue {
                what: "gt waypoint",
                index: i,
                value: if h.is_finite() { d } else { h },
            });
        }
    }
    // Farthest waypoint per angle bin.
    let mut best: Vec<Option<(f64, usize)>> = vec![None; ANGLE_BINS];
    for &(h, d) in waypoints {
        let (a, di) = gt_bins(h, d);
        let col = match (di, out_of_range) {
            (-2, OutOfRange::Column10) => 10,
            (-2, OutOfRange::Drop) => continue,
            (d, _) => d as usize,
        };
        if best[a].is_none_or(|(bd, _)| d > bd) {
            best[a] = Some((d, col));
        }
    }
    if best.iter().all(Option::is_none) {
        return Err(ImagineError::Empty { what: "gt heatmap", over: "waypoints" });
    }
    const PAD: usize = 10;
    let wp = DIST_BINS + 2 * PAD;
    let mut t = vec![0.0f64; ANGLE_BINS * wp];
    for (a, b) in best.iter().enumerate() {
        if let Some((_, c)) = b {
            t[a * wp + PAD + c] = 1.0;
        }
    }
    let (ka, kd) = (gaussian_kernel(1.0), gaussian_kernel(2.0));
    let (ra, rd) = ((ka.len() / 2) as i64, (kd.len() / 2) as i64);
    // Along distance: the padded map wraps (mode 'wrap'), but 10 zero columns exceed the radius 8, so the
    // wrap only ever reads zeros.
    let mut g1 = vec![0.0; t.len()];
    for a in 0..ANGLE_BINS {
        for c in 0..wp as i64 {
            g1[a * wp + c as usize] =
                (-rd..=rd).map(|o| kd[(o + rd) as usize] * t[a * wp + (c + o).rem_euclid(wp as i64) as usize]).sum();
        }
    }
    let mut g = vec![0.0; t.len()];
    for a in 0..ANGLE_BINS as i64 {
        for c in 0..wp {
            g[a as usize * wp + c] = (-ra..=ra)
                .map(|o| ka[(o + ra) as usize] * g1[(a + o).rem_euclid(ANGLE_BINS as i64) as usize * wp + c])
                .sum();
        }
    }
    let max = g.iter().cloned().fold(0.0, f64::max);
    let mut target = vec![0f32; ANGLE_BINS * DIST_BINS];
    let mut obstacle = vec![1u8; ANGLE_BINS * DIST_BINS];
    for a in 0..ANGLE_BINS {
        let kd = free_m.map_or(100.0, |f| f[a]);
        let ki = (kd / 0.25).floor() as i64;
        for c in 0..DIST_BINS {
            let free = ki > 11 || (c as i64) < ki;
            if free {
                obstacle[a * DIST_BINS + c] = 0;
                target[a * DIST_BINS + c] = (10.0 * g[a * wp + PAD + c] / max) as f32;
            }
        }
    }
    let keep = target.iter().cloned().fold(0.0f32, f32::max) >= 7.5;
    Ok(GtHeatmap { target, obstacle, keep })
}

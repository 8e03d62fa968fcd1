//! The room-type model (SALI §3.2): imagined semantics and depth, each through its own encoder, fused into
//! room-type logits; and the semantic refinement `e · (1 + w[room])` with the world's object weight dictionary.

use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;
use serde::{Deserialize, Serialize};

use crate::error::{ImagineError, Result, check_dims, check_finite};
use crate::nn::{ConvNormAct, ConvSpec, Linear, weights};

const MODEL: &str = "room";

/// Shape of the room-type model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RoomConfig {
    /// Semantic classes of the input.
    pub classes: usize,
    /// Room (region) types: the world's list, in its order.
    pub rooms: usize,
    /// Panorama height H (width 2H); a multiple of 2^levels.
    pub height: usize,
    /// Channels of the first encoder level; level l has `base · 2^l` (capped at `max_channels`).
    pub base_channels: usize,
    pub max_channels: usize,
    /// Stride-2 levels of each encoder.
    pub levels: usize,
    /// Width of the fused hidden layer.
    pub hidden: usize,
}

impl Default for RoomConfig {
    fn default() -> Self {
        Self { classes: 42, rooms: 12, height: 64, base_channels: 16, max_channels: 64, levels: 4, hidden: 64 }
    }
}

impl RoomConfig {
    pub fn tiny(rooms: usize) -> Self {
        Self { classes: 6, rooms, height: 8, base_channels: 8, max_channels: 16, levels: 2, hidden: 16 }
    }
    fn channels(&self, level: usize) -> usize {
        (self.base_channels << level).min(self.max_channels)
    }
    fn validate(&self) -> Result<()> {
        let bad = |field, reason: String| Err(ImagineError::Config { model: MODEL, field, reason });
        if self.rooms == 0 || self.classes == 0 || self.hidden == 0 || self.base_channels == 0 || self.levels == 0 {
            return bad("rooms/classes/hidden/base_channels/levels", "must be positive".into());
        }
        if self.height == 0 || !self.height.is_multiple_of(1 << self.levels) {
            return bad("height", format!("{} is not a positive multiple of 2^{}", self.height, self.levels));
        }
        Ok(())
    }
}

#[derive(Debug, Clone)]
struct Encoder(Vec<ConvNormAct>);

impl Encoder {
    fn load(vb: VarBuilder, cfg: &RoomConfig, input: usize) -> candle_core::Result<Self> {
        let mut layers = Vec::new();
        let mut c = input;
        for l in 0..cfg.levels {
            let o = cfg.channels(l);
            layers.push(ConvNormAct::load(vb.pp(l), ConvSpec::same3(c, o).stride(2))?);
            c = o;
        }
        Ok(Self(layers))
    }
    /// [B, C, H, W] → global average [B, C_last].
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mut y = x.clone();
        for l in &self.0 {
            y = l.forward(&y)?;
        }
        Ok(y.mean(3)?.mean(2)?)
    }
}

/// Room-type classifier. Keys: `semantic.{l}`, `depth.{l}`, `fuse`, `head`.
#[derive(Debug, Clone)]
pub struct RoomTypeModel {
    cfg: RoomConfig,
    semantic: Encoder,
    depth: Encoder,
    fuse: Linear,
    head: Linear,
}

impl RoomTypeModel {
    pub fn load(vb: VarBuilder, cfg: &RoomConfig) -> Result<Self> {
        cfg.validate()?;
        let w = weights(MODEL);
        let last = cfg.channels(cfg.levels - 1);
        Ok(Self {
            cfg: cfg.clone(),
            semantic: Encoder::load(vb.pp("semantic"), cfg, cfg.classes).map_err(&w)?,
            depth: Encoder::load(vb.pp("depth"), cfg, 1).map_err(&w)?,
            fuse: Linear::load(vb.pp("fuse"), 2 * last, cfg.hidden).map_err(&w)?,
            head: Linear::load(vb.pp("head"), cfg.hidden, cfg.rooms).map_err(&w)?,
        })
    }

    pub fn config(&self) -> &RoomConfig {
        &self.cfg
    }

    /// `semantics`: class probabilities or one-hot [B, classes, H, 2H]; `depth`: depth / 10 m [B, 1, H, 2H].
    /// Returns room-type logits [B, rooms].
    pub fn forward(&self, semantics: &Tensor, depth: &Tensor) -> Result<Tensor> {
        let h = self.cfg.height;
        check_dims(MODEL, "semantics", semantics, &[None, Some(self.cfg.classes), Some(h), Some(2 * h)])?;
        let b = semantics.dim(0)?;
        check_dims(MODEL, "depth", depth, &[Some(b), Some(1), Some(h), Some(2 * h)])?;
        check_finite(MODEL, "semantics", semantics)?;
        check_finite(MODEL, "depth", depth)?;
        let f = Tensor::cat(&[self.semantic.forward(semantics)?, self.depth.forward(depth)?], 1)?;
        self.head.forward(&self.fuse.forward(&f)?.relu()?)
    }
}

/// Cross-entropy of room logits [B, rooms] against room ids.
pub fn room_loss(logits: &Tensor, rooms: &[usize]) -> Result<Tensor> {
    let (b, n) = logits.dims2()?;
    if rooms.len() != b {
        return Err(ImagineError::LengthMismatch { what: "room labels", left: rooms.len(), right: b });
    }
    if let Some(&r) = rooms.iter().find(|&&r| r >= n) {
        return Err(ImagineError::UnknownId { what: "room label", id: r, len: n });
    }
    let ids: Vec<u32> = rooms.iter().map(|&r| r as u32).collect();
    Ok(candle_nn::loss::cross_entropy(logits, &Tensor::new(ids.as_slice(), logits.device())?)?)
}

/// The object weight dictionary `w`: for each room type, one weight per semantic class (how much more likely
/// the class is in that room than on average). Comes from the world's priors; this crate only reads it.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectWeights {
    rooms: usize,
    classes: usize,
    values: Vec<f32>,
}

impl ObjectWeights {
    /// `values` row-major [rooms, classes]; every value finite and ≥ −1 (so `1 + w` never flips a sign).
    pub fn new(rooms: usize, classes: usize, values: Vec<f32>) -> Result<Self> {
        if values.len() != rooms * classes {
            return Err(ImagineError::LengthMismatch {
                what: "object weights",
                left: values.len(),
                right: rooms * classes,
            });
        }
        if let Some((i, v)) = values.iter().enumerate().find(|(_, v)| !v.is_finite() || **v < -1.0) {
            return Err(ImagineError::BadValue { what: "object weight", index: i, value: *v as f64 });
        }
        Ok(Self { rooms, classes, values })
    }

    pub fn rooms(&self) -> usize {
        self.rooms
    }

    pub fn classes(&self) -> usize {
        self.classes
    }

    /// Weight of `class` in `room`.
    pub fn get(&self, room: usize, class: usize) -> Option<f32> {
        (room < self.rooms && class < self.classes).then(|| self.values[room * self.classes + class])
    }

    /// As a tensor [rooms, classes].
    pub fn to_tensor(&self, device: &Device) -> Result<Tensor> {
        Ok(Tensor::from_vec(self.values.clone(), (self.rooms, self.classes), device)?)
    }
}

/// `e · (1 + w[room])` per sample. `e`: class scores [B, classes, H, W]. Apply it to probabilities (softmax of
/// the inpaint logits), not to raw logits: a negative logit scaled up would become *less* likely.
pub fn refine(e: &Tensor, rooms: &[usize], w: &ObjectWeights) -> Result<Tensor> {
    let (b, k, _, _) = e.dims4()?;
    if k != w.classes {
        return Err(ImagineError::Shape {
            model: MODEL,
            input: "refine scores",
            expected: format!("[_, {}, _, _]", w.classes),
            got: e.dims().to_vec(),
        });
    }
    if rooms.len() != b {
        return Err(ImagineError::LengthMismatch { what: "refine rooms", left: rooms.len(), right: b });
    }
    if let Some(&r) = rooms.iter().find(|&&r| r >= w.rooms) {
        return Err(ImagineError::UnknownId { what: "refine room", id: r, len: w.rooms });
    }
    let ids: Vec<u32> = rooms.iter().map(|&r| r as u32).collect();
    let table = w.to_tensor(e.device())?;
    let scale = (table.index_select(&Tensor::new(ids.as_slice(), e.device())?, 0)? + 1.0)?;
    Ok(e.broadcast_mul(&scale.reshape((b, k, 1, 1))?)?)
}

/// Per-pixel argmax over classes of [B, K, H, W] → class ids, one Vec per sample.
pub fn argmax_classes(scores: &Tensor) -> Result<Vec<Vec<u8>>> {
    let ids = scores.argmax(1)?.to_dtype(DType::U32)?;
    let (b, _, _) = ids.dims3()?;
    let mut out = Vec::with_capacity(b);
    for i in 0..b {
        out.push(ids.get(i)?.flatten_all()?.to_vec1::<u32>()?.into_iter().map(|c| c as u8).collect());
    }
    Ok(out)
}

//! Training pairs for the structure (inpaint) and room-type models, rendered on demand from a world.
//!
//! A pair comes from `sali_env::ImaginationSamples` (the last K real panoramas along an R2R path and the
//! next viewpoint): the history frames are splatted into the next viewpoint's world-aligned pose by
//! `sali_projector` (the guidance the models see at inference), and the target is the panorama rendered there.
//! Training pairs are augmented by `sali_imagine::augment` (band masking, pixel drops, the same roll on input
//! and target); validation pairs are not. The room label is the house's room containing the target viewpoint.

use std::sync::Arc;

use candle_core::{Device, Tensor};
use nalgebra::Point3;
use rayon::prelude::*;
use sali_env::{Frame, ImaginationConfig, ImaginationSamples, PanoramaConfig, PathSource, PosedFrame, Split};
use sali_imagine::{AugmentConfig, InpaintConfig, Structure, augment, structure_input, structure_targets};
use sali_projector::{Channel, FrameKind, Guidance, History, PanoFrame, PanoPose, PanoSize, Splatter, Threads};
use serde::{Deserialize, Serialize};

use crate::error::{Result, TrainError};
use crate::view_data::WorldViews;

/// How structure pairs are drawn.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StructureDataConfig {
    /// Panorama height H (width 2H) of history, guidance and target.
    pub height: usize,
    /// K: real history frames splatted into the target pose (SALI: 2).
    pub history: usize,
    /// Pairs per training batch.
    pub batch: usize,
    /// Augmentation of training pairs (validation pairs are never augmented).
    pub augment: AugmentConfig,
}

impl Default for StructureDataConfig {
    fn default() -> Self {
        Self { height: 64, history: 2, batch: 2, augment: AugmentConfig::default() }
    }
}

impl StructureDataConfig {
    fn validate(&self) -> Result<()> {
        if self.history == 0 || self.batch == 0 {
            return Err(TrainError::Config(format!(
                "structure data: history K ({}) and batch ({}) must be positive",
                self.history, self.batch
            )));
        }
        PanoSize::new(self.height)
            .map_err(|e| TrainError::Config(format!("structure data: height {}: {e}", self.height)))?;
        Ok(())
    }
}

/// One pair, before batching.
#[derive(Debug, Clone)]
pub struct StructurePair {
    /// Scan id.
    pub scan: String,
    /// The target viewpoint (the next one on the path).
    pub viewpoint: String,
    /// Guidance splatted from the history into the target pose, as the model sees it (augmented when training).
    pub input: Structure,
    /// The target panorama's semantics and depth (rolled with the input when training).
    pub target: Structure,
    /// Room type (`sali_env::priors::RoomType::index`) at the target viewpoint, if it stands in a room.
    pub room: Option<usize>,
    /// Fraction of target pixels the history reached before augmentation.
    pub coverage: f32,
}

/// A batch of pairs as tensors.
#[derive(Debug, Clone)]
pub struct StructureBatch {
    /// The pairs.
    pub pairs: Vec<StructurePair>,
    /// Inpaint input [B, classes + 2 + noise, H, 2H] (`sali_imagine::structure_input`).
    pub input: Tensor,
    /// Target class ids [B, H, 2H] (u32).
    pub target_semantics: Tensor,
    /// Target depth / 10 m [B, 1, H, 2H], 0 = no return.
    pub target_depth: Tensor,
    /// Target one-hot semantics [B, classes, H, 2H] (the room-type model's training input).
    pub target_one_hot: Tensor,
}

impl StructureBatch {
    /// Pairs in the batch.
    pub fn len(&self) -> usize {
        self.pairs.len()
    }

    /// Whether the batch is empty.
    pub fn is_empty(&self) -> bool {
        self.pairs.is_empty()
    }
}

/// SplitMix64 of a seed and two words: independent per-step, per-pair streams.
pub(crate) fn mix(seed: u64, a: u64, b: u64) -> u64 {
    let mut z = seed ^ a.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ b.wrapping_mul(0xd1b5_4a32_d192_ed03);
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The R2R path samples of `split` (K history panoramas and the next viewpoint), for random access by index.
pub(crate) fn path_samples(
    world: &WorldViews,
    split: Split,
    history: usize,
    height: usize,
    seed: u64,
) -> Result<ImaginationSamples<'_>> {
    let icfg = ImaginationConfig {
        history,
        panorama: PanoramaConfig { height },
        // Random access by index: the epoch length only bounds the iterator, which is not used.
        samples_per_epoch: usize::MAX,
        source: PathSource::R2r,
        // The stream always renders neighbours; one is the fewest it allows.
        max_neighbours: Some(1),
    };
    Ok(ImaginationSamples::new(world.data(), split, icfg, seed)?)
}

/// A seeded source of structure pairs over one split: batch `s` is a pure function of (seed, s).
#[derive(Debug)]
pub struct StructureBatches<'a> {
    world: &'a WorldViews,
    samples: ImaginationSamples<'a>,
    cfg: StructureDataConfig,
    seed: u64,
}

impl<'a> StructureBatches<'a> {
    /// Pairs from the R2R paths of `split`.
    pub fn new(world: &'a WorldViews, split: Split, cfg: StructureDataConfig, seed: u64) -> Result<Self> {
        cfg.validate()?;
        let samples = path_samples(world, split, cfg.history, cfg.height, seed)?;
        Ok(Self { world, samples, cfg, seed })
    }

    /// The data configuration.
    pub fn config(&self) -> &StructureDataConfig {
        &self.cfg
    }

    /// Pair `index` of the stream; augmented with `augment_seed` when given.
    pub fn pair(&self, index: usize, augment_seed: Option<u64>) -> Result<StructurePair> {
        let sample = self.samples.sample(index)?;
        let target_view = &sample.next.view;
        let guidance = splat_history(&sample.history, target_view, self.cfg.height)?;
        let coverage = guidance.valid.iter().filter(|&&v| v).count() as f32 / guidance.valid.len().max(1) as f32;
        let target = target_structure(&target_view.frame)?;
        let (input, target) = match augment_seed {
            Some(seed) => augment(&guidance, &target, &self.cfg.augment, seed)?,
            None => (guidance, target),
        };
        let room = self.world.room_type(&sample.scan, &target_view.viewpoint)?;
        Ok(StructurePair { scan: sample.scan, viewpoint: target_view.viewpoint.clone(), input, target, room, coverage })
    }

    /// Training batch `step`: pairs `step·B .. step·B + B`, augmented, with input noise, all seeded by
    /// (seed, step).
    pub fn batch(&self, step: u64, model: &InpaintConfig, device: &Device) -> Result<StructureBatch> {
        let b = self.cfg.batch as u64;
        let pairs = (0..b)
            .into_par_iter()
            .map(|i| self.pair((step * b + i) as usize, Some(mix(self.seed, step, i))))
            .collect::<Result<Vec<_>>>()?;
        to_batch(pairs, model, mix(self.seed ^ 0x006e_6f69_7365, step, 0), device)
    }

    /// A fixed validation set: pairs `0..n` without augmentation, in batches of at most `batch_size`, with
    /// seeded input noise.
    pub fn fixed_set(
        &self,
        n: usize,
        batch_size: usize,
        model: &InpaintConfig,
        device: &Device,
    ) -> Result<Vec<StructureBatch>> {
        let pairs = (0..n).into_par_iter().map(|i| self.pair(i, None)).collect::<Result<Vec<_>>>()?;
        let mut out = Vec::new();
        let mut rest = pairs.into_iter().peekable();
        let mut k = 0u64;
        while rest.peek().is_some() {
            let chunk: Vec<StructurePair> = rest.by_ref().take(batch_size.max(1)).collect();
            out.push(to_batch(chunk, model, mix(self.seed ^ 0x0076_616c, k, 0), device)?);
            k += 1;
        }
        Ok(out)
    }
}

fn to_batch(
    pairs: Vec<StructurePair>,
    model: &InpaintConfig,
    noise_seed: u64,
    device: &Device,
) -> Result<StructureBatch> {
    let inputs: Vec<Structure> = pairs.iter().map(|p| p.input.clone()).collect();
    let targets: Vec<Structure> = pairs.iter().map(|p| p.target.clone()).collect();
    let input = structure_input(&inputs, model, noise_seed, device)?;
    let (target_semantics, target_depth) = structure_targets(&targets, model.height, device)?;
    let target_one_hot = one_hot(&targets, model.classes, device)?;
    Ok(StructureBatch { pairs, input, target_semantics, target_depth, target_one_hot })
}

/// One-hot [B, classes, H, 2H] of the targets' class ids.
fn one_hot(targets: &[Structure], classes: usize, device: &Device) -> Result<Tensor> {
    let Some(first) = targets.first() else {
        return Err(TrainError::Config("an empty batch has no targets".into()));
    };
    let (h, n) = (first.height, first.semantics.len());
    let mut data = vec![0f32; targets.len() * classes * n];
    for (b, t) in targets.iter().enumerate() {
        for (i, &c) in t.semantics.iter().enumerate() {
            let c = c as usize;
            if c >= classes {
                return Err(TrainError::Config(format!(
                    "target {} pixel {i}: class {c} is outside the model's {classes} classes",
                    b
                )));
            }
            data[(b * classes + c) * n + i] = 1.0;
        }
    }
    Ok(Tensor::from_vec(data, (targets.len(), classes, h, 2 * h), device)?)
}

/// A rendered panorama as the projector's world-aligned frame (sali-env panoramas are world-aligned: heading 0
/// at the centre column, depth = ray length in metres, 0 = no hit).
pub fn pano_frame(view: &PosedFrame) -> Result<PanoFrame> {
    let f = &view.frame;
    let size = PanoSize::new(f.height)?;
    if f.width != size.width() {
        return Err(TrainError::Config(format!(
            "viewpoint {}: panorama is {} × {}, not H × 2H",
            view.viewpoint, f.height, f.width
        )));
    }
    let [x, y, z] = view.pose.position;
    let pose = PanoPose::world_aligned(Point3::new(x, y, z))?;
    Ok(PanoFrame::new(size, pose, f.depth.clone(), f.semantic.clone())?)
}

/// The guidance of `target`: the history frames splatted into its world-aligned pose.
pub fn splat_history(history: &[PosedFrame], target: &PosedFrame, height: usize) -> Result<Structure> {
    Ok(Structure::from_guidance(&render_guidance(history, target, height, Carry::Structure)?)?)
}

/// The guidance of `target` with the history's RGB splatted too ([`Guidance::rgb`]): the SPADE generator's
/// guide image.
pub fn splat_history_rgb(history: &[PosedFrame], target: &PosedFrame, height: usize) -> Result<Guidance> {
    render_guidance(history, target, height, Carry::Rgb)
}

/// Which channels the history frames carry into the splat (RGB costs a third channel per point).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Carry {
    Structure,
    Rgb,
}

fn render_guidance(history: &[PosedFrame], target: &PosedFrame, height: usize, carry: Carry) -> Result<Guidance> {
    if history.is_empty() {
        return Err(TrainError::Config(format!("guidance for viewpoint {}: empty history", target.viewpoint)));
    }
    let mut h = History::new(history.len());
    for f in history {
        let mut frame = pano_frame(f)?;
        if carry == Carry::Rgb {
            frame = frame.with_channel(Channel::rgb(f.frame.rgb.clone()))?;
        }
        h.push_frame(FrameKind::Real, Arc::new(frame))?;
    }
    let [x, y, z] = target.pose.position;
    let pose = PanoPose::world_aligned(Point3::new(x, y, z))?;
    let size = PanoSize::new(height)?;
    Ok(h.render(&pose, &mut Splatter::new(size), Threads::Single)?)
}

/// A rendered panorama's semantics and depth as a ground-truth structure (valid where 0 < d < 10 m).
pub fn target_structure(frame: &Frame) -> Result<Structure> {
    if frame.width != 2 * frame.height {
        return Err(TrainError::Config(format!("target panorama is {} × {}, not H × 2H", frame.height, frame.width)));
    }
    Ok(Structure::ground_truth(frame.height, frame.semantic.clone(), frame.depth.clone())?)
}

/// How waypoint-model samples are drawn.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WaypointDataConfig {
    /// Panorama height H (width 2H).
    pub height: usize,
    /// Viewpoints per training batch (CWP: 8).
    pub batch: usize,
}

impl Default for WaypointDataConfig {
    fn default() -> Self {
        Self { height: 64, batch: 8 }
    }
}

/// One waypoint sample: the RGB-D panorama at a viewpoint and CWP's target heatmap of its graph neighbours.
#[derive(Debug, Clone)]
pub struct WaypointSample {
    /// Scan id.
    pub scan: String,
    /// Viewpoint id.
    pub viewpoint: String,
    /// The navigable neighbours as (heading clockwise from +y = the world-aligned panorama's heading, radians;
    /// horizontal distance, metres).
    pub waypoints: Vec<(f64, f64)>,
    /// RGB in [0, 1] ⊕ depth / 10 m, [4 · H · 2H] planar.
    pub rgbd: Vec<f32>,
    /// CWP's target [120 × 12] (`sali_imagine::gt_heatmap`, no obstacle map).
    pub target: Vec<f32>,
}

/// A batch of waypoint samples as tensors.
#[derive(Debug, Clone)]
pub struct WaypointBatch {
    /// The samples.
    pub samples: Vec<WaypointSample>,
    /// [B, 4, H, 2H].
    pub rgbd: Tensor,
    /// [B, 120, 12].
    pub target: Tensor,
}

/// A seeded source of waypoint samples over one split's houses: batch `s` is a pure function of (seed, s).
#[derive(Debug)]
pub struct WaypointBatches<'a> {
    world: &'a WorldViews,
    /// Viewpoints with at least one neighbour, scans sorted, graph order.
    viewpoints: Vec<(String, u32)>,
    cfg: WaypointDataConfig,
    seed: u64,
}

impl<'a> WaypointBatches<'a> {
    /// Samples from every viewpoint (with a neighbour) of the houses of `split`.
    pub fn new(world: &'a WorldViews, split: Split, cfg: WaypointDataConfig, seed: u64) -> Result<Self> {
        if cfg.batch == 0 {
            return Err(TrainError::Config("waypoint data: batch must be positive".into()));
        }
        PanoSize::new(cfg.height)
            .map_err(|e| TrainError::Config(format!("waypoint data: height {}: {e}", cfg.height)))?;
        let mut viewpoints = Vec::new();
        for scan in world.data().split_scans(split) {
            let graph = world.data().scan(scan)?.graph();
            viewpoints.extend(
                (0..graph.len() as u32).filter(|&n| !graph.neighbors(n).is_empty()).map(|n| (scan.to_owned(), n)),
            );
        }
        if viewpoints.is_empty() {
            return Err(TrainError::Config(format!(
                "waypoint data: split {} has no connected viewpoint",
                split.name()
            )));
        }
        Ok(Self { world, viewpoints, cfg, seed })
    }

    /// Viewpoints available.
    pub fn len(&self) -> usize {
        self.viewpoints.len()
    }

    /// Whether there are none (never true for a constructed source).
    pub fn is_empty(&self) -> bool {
        self.viewpoints.is_empty()
    }

    /// The sample at viewpoint `index` (in [`Self::len`]).
    pub fn sample(&self, index: usize) -> Result<WaypointSample> {
        let (scan, node) = self
            .viewpoints
            .get(index)
            .ok_or_else(|| TrainError::Config(format!("waypoint sample {index} of {}", self.viewpoints.len())))?;
        let graph = self.world.data().scan(scan)?.graph();
        let here = graph.position(*node);
        let waypoints: Vec<(f64, f64)> = graph
            .neighbors(*node)
            .iter()
            .map(|&(n, _)| {
                let there = graph.position(n);
                let distance = (there[0] - here[0]).hypot(there[1] - here[1]);
                (sali_env::heading_between(here, there), distance)
            })
            .collect();
        let viewpoint = graph.id(*node).to_owned();
        let frame = self.world.data().panorama(scan, &viewpoint, &PanoramaConfig { height: self.cfg.height })?;
        let target = sali_imagine::gt_heatmap(&waypoints, None, sali_imagine::OutOfRange::Column10)?.target;
        Ok(WaypointSample { scan: scan.clone(), viewpoint, waypoints, rgbd: rgbd_planar(&frame), target })
    }

    /// Training batch `step`: `batch` viewpoints drawn uniformly (with replacement) from a ChaCha8 stream seeded
    /// by (seed, step).
    pub fn batch(&self, step: u64, device: &Device) -> Result<WaypointBatch> {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(mix(self.seed, step, 0x7761_7970));
        let picks: Vec<usize> = (0..self.cfg.batch).map(|_| rng.random_range(0..self.viewpoints.len())).collect();
        let samples = picks.into_par_iter().map(|i| self.sample(i)).collect::<Result<Vec<_>>>()?;
        waypoint_batch(samples, self.cfg.height, device)
    }

    /// A fixed validation set: `n` viewpoints spread evenly over the split (all of them when fewer), in batches
    /// of at most `batch_size`.
    pub fn fixed_set(&self, n: usize, batch_size: usize, device: &Device) -> Result<Vec<WaypointBatch>> {
        let len = self.viewpoints.len();
        let picks: Vec<usize> = if n >= len { (0..len).collect() } else { (0..n).map(|i| i * len / n).collect() };
        let samples = picks.into_par_iter().map(|i| self.sample(i)).collect::<Result<Vec<_>>>()?;
        let mut out = Vec::new();
        let mut rest = samples.into_iter().peekable();
        while rest.peek().is_some() {
            let chunk: Vec<WaypointSample> = rest.by_ref().take(batch_size.max(1)).collect();
            out.push(waypoint_batch(chunk, self.cfg.height, device)?);
        }
        Ok(out)
    }
}

fn waypoint_batch(samples: Vec<WaypointSample>, height: usize, device: &Device) -> Result<WaypointBatch> {
    let b = samples.len();
    let rgbd: Vec<f32> = samples.iter().flat_map(|s| s.rgbd.iter().copied()).collect();
    let target: Vec<f32> = samples.iter().flat_map(|s| s.target.iter().copied()).collect();
    Ok(WaypointBatch {
        rgbd: Tensor::from_vec(rgbd, (b, 4, height, 2 * height), device)?,
        target: Tensor::from_vec(target, (b, sali_imagine::ANGLE_BINS, sali_imagine::DIST_BINS), device)?,
        samples,
    })
}

/// RGB / 255 ⊕ depth / 10 m (clamped to [0, 1]) of a panorama, planar [4 · H · W]: the waypoint model's input.
pub fn rgbd_planar(frame: &Frame) -> Vec<f32> {
    let n = frame.height * frame.width;
    let mut data = vec![0f32; 4 * n];
    for i in 0..n {
        for c in 0..3 {
            data[c * n + i] = f32::from(frame.rgb[3 * i + c]) / 255.0;
        }
        data[3 * n + i] = (frame.depth[i] / sali_imagine::DEPTH_SCALE_M).clamp(0.0, 1.0);
    }
    data
}

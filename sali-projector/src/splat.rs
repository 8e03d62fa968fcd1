//! Z-buffered splatting of world-frame point clouds into a target panorama (Pathdreamer's rule), history
//! accumulation, and the guidance bundle the imagination models take.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};

use nalgebra::Point3;
use rayon::prelude::*;

use crate::Threads;
use crate::cloud::{Channel, PanoFrame, PointCloud, RGB};
use crate::error::{ProjectorError, Result};
use crate::geometry::{DEPTH_SCALE_M, PanoPose, PanoSize, PixelLocator, Z_TOLERANCE_M};

/// Most points one splat tier can hold: the winner key keeps a 25-bit point index (64 frames of 512×1024).
pub const MAX_POINTS_PER_TIER: usize = 1 << 25;

/// Whether a history frame was observed or imagined.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameKind {
    /// An observation; always wins over imagined content.
    Real,
    /// A predicted frame; its points only fill pixels where no real point landed.
    Imagined,
}

/// The projected panorama at a target pose: what the inpainting and SPADE models are conditioned on.
#[derive(Debug, Clone, PartialEq)]
pub struct Guidance {
    size: PanoSize,
    depth_m: Vec<f32>,
    semantic: Vec<u8>,
    valid: Vec<bool>,
    imagined: Vec<bool>,
    channels: Vec<Channel>,
}

impl Guidance {
    /// Panorama size.
    pub fn size(&self) -> PanoSize {
        self.size
    }

    /// Depth (m) of the nearest point per pixel, clipped to 10 m; 0 where no point landed.
    pub fn depth_m(&self) -> &[f32] {
        &self.depth_m
    }

    /// Class of the winning point (largest class among points within 0.1 m of the front); 0 where empty.
    pub fn semantic(&self) -> &[u8] {
        &self.semantic
    }

    /// True where a point won the pixel.
    pub fn valid(&self) -> &[bool] {
        &self.valid
    }

    /// True where the winning point came from an imagined frame.
    pub fn imagined(&self) -> &[bool] {
        &self.imagined
    }

    /// Attribute channels of the winning points (zeros where empty), in the clouds' channel order.
    pub fn channels(&self) -> &[Channel] {
        &self.channels
    }

    /// The channel called `name`.
    pub fn channel(&self, name: &str) -> Option<&Channel> {
        self.channels.iter().find(|c| c.name == name)
    }

    /// Interleaved RGB of the winning points, if the clouds carried an [`RGB`] `U8×3` channel.
    pub fn rgb(&self) -> Option<&[u8]> {
        match self.channel(RGB) {
            Some(Channel { components: 3, data: crate::ChannelData::U8(data), .. }) => Some(data),
            _ => None,
        }
    }

    /// Depth normalised by 10 m with empty pixels at 1.0, as Pathdreamer's `proj_depth`.
    pub fn depth_normalised(&self) -> Vec<f32> {
        let scale = DEPTH_SCALE_M as f32;
        self.depth_m.iter().zip(&self.valid).map(|(&d, &ok)| if ok { d / scale } else { 1.0 }).collect()
    }

    /// The structure generator's input: `num_classes` one-hot semantic planes then the normalised depth plane,
    /// channel-first `[(num_classes + 1), H, W]`. Empty pixels are one-hot class 0 (void) with depth 1.0, as in
    /// Pathdreamer (`NUM_MP3D_CLASSES` = 42).
    pub fn structural_map(&self, num_classes: usize) -> Result<Vec<f32>> {
        let (w, n) = (self.size.width(), self.size.pixels());
        let mut map = vec![0.0f32; (num_classes + 1) * n];
        for (i, &class) in self.semantic.iter().enumerate() {
            if usize::from(class) >= num_classes {
                return Err(ProjectorError::ClassOutOfRange { class, u: i % w, v: i / w, num_classes });
            }
            map[usize::from(class) * n + i] = 1.0;
        }
        map[num_classes * n..].copy_from_slice(&self.depth_normalised());
        Ok(map)
    }
}

/// Splats real clouds, then lets imagined clouds fill the pixels no real point won, into the pano at `target`.
pub fn splat(
    real: &[&PointCloud],
    imagined: &[&PointCloud],
    target: &PanoPose,
    locator: &PixelLocator,
    threads: Threads,
) -> Result<Guidance> {
    let all: Vec<&PointCloud> = real.iter().chain(imagined).copied().collect();
    if let Some(first) = all.first() {
        let expected = first.layout();
        if let Some(other) = all.iter().find(|c| c.layout() != expected) {
            return Err(ProjectorError::ChannelMismatch { expected, found: other.layout() });
        }
    }
    let real_tier = ZBuffer::build(real, target, locator, None, threads)?;
    let imagined_tier = ZBuffer::build(imagined, target, locator, Some(&real_tier.keys), threads)?;

    let size = locator.size();
    let n = size.pixels();
    let mut depth_m = vec![0.0f32; n];
    let mut semantic = vec![0u8; n];
    let mut valid = vec![false; n];
    let mut imagined_mask = vec![false; n];
    // (tier, global point index) of each pixel's winner, for the channel gather below.
    let mut winners: Vec<Option<(usize, usize)>> = vec![None; n];
    for i in 0..n {
        let (tier_index, tier) = if real_tier.keys[i] != 0 {
            (0, &real_tier)
        } else if imagined_tier.keys[i] != 0 {
            (1, &imagined_tier)
        } else {
            continue;
        };
        let key = tier.keys[i];
        depth_m[i] = tier.zmin_m[i] as f32;
        semantic[i] = key_class(key);
        valid[i] = true;
        imagined_mask[i] = tier_index == 1;
        winners[i] = Some((tier_index, key_point(key)));
    }
    let tiers = [(real, &real_tier), (imagined, &imagined_tier)];
    let channels = match all.first() {
        None => Vec::new(),
        Some(first) => first
            .channels()
            .iter()
            .enumerate()
            .map(|(c, template)| {
                let mut data = template.data.empty_like(n * template.components);
                for winner in &winners {
                    match winner {
                        Some((t, point)) => {
                            let (clouds, tier) = tiers[*t];
                            let (cloud, local) = tier.resolve(clouds, *point);
                            data.push_from(&cloud.channels()[c].data, local, template.components);
                        }
                        None => data.push_zeros(template.components),
                    }
                }
                Channel::new(template.name.clone(), template.components, data)
            })
            .collect(),
    };
    Ok(Guidance { size, depth_m, semantic, valid, imagined: imagined_mask, channels })
}

/// Winner key: class (8 bits) | inverted f32 range (31 bits) | inverted point index (25 bits).
/// The maximum key is the largest class, then the nearest point, then the earliest point: a total order, so
/// the result does not depend on thread scheduling. 0 means empty (void points never write).
fn winner_key(class: u8, range_m: f64, point: usize) -> u64 {
    let range_bits = u64::from((range_m as f32).to_bits() & 0x7FFF_FFFF);
    let inverted_range = 0x7FFF_FFFF - range_bits;
    let inverted_point = (MAX_POINTS_PER_TIER - 1 - point) as u64;
    (u64::from(class) << 56) | (inverted_range << 25) | inverted_point
}

fn key_class(key: u64) -> u8 {
    (key >> 56) as u8
}

fn key_point(key: u64) -> usize {
    MAX_POINTS_PER_TIER - 1 - (key & (MAX_POINTS_PER_TIER as u64 - 1)) as usize
}

/// One tier's z-buffer: min range and winner key per target pixel.
struct ZBuffer {
    zmin_m: Vec<f64>,
    keys: Vec<u64>,
    /// Start of each cloud in the tier's global point index.
    offsets: Vec<usize>,
}

/// A located point: target pixel (u32::MAX when it cannot write) and range.
#[derive(Clone, Copy)]
struct Hit {
    pixel: u32,
    class: u8,
    range_m: f64,
}

const NO_HIT: Hit = Hit { pixel: u32::MAX, class: 0, range_m: 0.0 };

impl ZBuffer {
    fn build(
        clouds: &[&PointCloud],
        target: &PanoPose,
        locator: &PixelLocator,
        blocked: Option<&[u64]>,
        threads: Threads,
    ) -> Result<Self> {
        let n = locator.size().pixels();
        let mut offsets = Vec::with_capacity(clouds.len());
        let mut total = 0;
        for c in clouds {
            offsets.push(total);
            total += c.len();
        }
        if total > MAX_POINTS_PER_TIER {
            return Err(ProjectorError::TooManyPoints { points: total, max: MAX_POINTS_PER_TIER });
        }
        let (cos_psi, sin_psi) = target.heading_cos_sin();
        let t = target.position;
        let w = locator.size().width();
        // A point at or beyond 10.1 m fails `range < zmin + 0.1` for every zmin ≤ 10 m, and cannot lower zmin.
        let max_range = DEPTH_SCALE_M + Z_TOLERANCE_M;
        let locate = |p: &Point3<f64>, class: u8| -> Hit {
            if class == 0 {
                return NO_HIT;
            }
            // pano_from_world: q = R_z(ψ)·(p − t).
            let (dx, dy) = (p.x - t.x, p.y - t.y);
            let q = Point3::new(cos_psi * dx - sin_psi * dy, sin_psi * dx + cos_psi * dy, p.z - t.z);
            match locator.locate(&q) {
                Some(px) if px.range_m < max_range => {
                    let pixel = px.v * w + px.u;
                    if blocked.is_some_and(|b| b[pixel] != 0) {
                        NO_HIT
                    } else {
                        Hit { pixel: pixel as u32, class, range_m: px.range_m }
                    }
                }
                _ => NO_HIT,
            }
        };
        let mut hits = vec![NO_HIT; total];
        for (cloud, &offset) in clouds.iter().zip(&offsets) {
            let out = &mut hits[offset..offset + cloud.len()];
            let points = cloud.points_in_world();
            let classes = cloud.semantic();
            match threads {
                Threads::Single => {
                    for ((h, p), &c) in out.iter_mut().zip(points).zip(classes) {
                        *h = locate(p, c);
                    }
                }
                Threads::Rayon => {
                    const CHUNK: usize = 4096;
                    out.par_chunks_mut(CHUNK).enumerate().for_each(|(k, chunk)| {
                        let start = k * CHUNK;
                        let ps = &points[start..start + chunk.len()];
                        let cs = &classes[start..start + chunk.len()];
                        for ((h, p), &c) in chunk.iter_mut().zip(ps).zip(cs) {
                            *h = locate(p, c);
                        }
                    });
                }
            }
        }
        let (zmin_m, keys) = match threads {
            Threads::Single => {
                let mut zmin_m = vec![DEPTH_SCALE_M; n];
                for h in hits.iter().filter(|h| h.pixel != u32::MAX) {
                    let z = &mut zmin_m[h.pixel as usize];
                    *z = z.min(h.range_m);
                }
                let mut keys = vec![0u64; n];
                for (global, h) in hits.iter().enumerate() {
                    if h.pixel != u32::MAX && h.range_m < zmin_m[h.pixel as usize] + Z_TOLERANCE_M {
                        let k = &mut keys[h.pixel as usize];
                        *k = (*k).max(winner_key(h.class, h.range_m, global));
                    }
                }
                (zmin_m, keys)
            }
            Threads::Rayon => {
                // Positive f64s order like their bit patterns, so an integer fetch_min is a float min.
                let zmin_bits: Vec<AtomicU64> = (0..n).map(|_| AtomicU64::new(DEPTH_SCALE_M.to_bits())).collect();
                hits.par_iter().filter(|h| h.pixel != u32::MAX).for_each(|h| {
                    zmin_bits[h.pixel as usize].fetch_min(h.range_m.to_bits(), Ordering::Relaxed);
                });
                let zmin_m: Vec<f64> = zmin_bits.into_iter().map(|z| f64::from_bits(z.into_inner())).collect();
                let keys: Vec<AtomicU64> = (0..n).map(|_| AtomicU64::new(0)).collect();
                hits.par_iter().enumerate().for_each(|(global, h)| {
                    if h.pixel != u32::MAX && h.range_m < zmin_m[h.pixel as usize] + Z_TOLERANCE_M {
                        let key = winner_key(h.class, h.range_m, global);
                        keys[h.pixel as usize].fetch_max(key, Ordering::Relaxed);
                    }
                });
                (zmin_m, keys.into_iter().map(AtomicU64::into_inner).collect())
            }
        };
        Ok(Self { zmin_m, keys, offsets })
    }

    /// The cloud and local index of a tier-global point index.
    fn resolve<'a>(&self, clouds: &[&'a PointCloud], global: usize) -> (&'a PointCloud, usize) {
        let cloud = self.offsets.partition_point(|&o| o <= global) - 1;
        (clouds[cloud], global - self.offsets[cloud])
    }
}

/// The last K frames (real and imagined) as world-frame point clouds: Pathdreamer's memory, bounded.
#[derive(Debug, Clone)]
pub struct History {
    max_frames: usize,
    frames: VecDeque<(FrameKind, PointCloud)>,
}

impl History {
    /// An empty history keeping at most `max_frames` frames (the oldest is dropped first).
    pub fn new(max_frames: usize) -> Self {
        Self { max_frames, frames: VecDeque::with_capacity(max_frames + 1) }
    }

    /// Adds a cloud; errors if its channels differ from the clouds already held.
    pub fn push(&mut self, kind: FrameKind, cloud: PointCloud) -> Result<()> {
        if let Some((_, first)) = self.frames.front()
            && first.layout() != cloud.layout()
        {
            return Err(ProjectorError::ChannelMismatch { expected: first.layout(), found: cloud.layout() });
        }
        self.frames.push_back((kind, cloud));
        while self.frames.len() > self.max_frames {
            self.frames.pop_front();
        }
        Ok(())
    }

    /// Unprojects a frame and adds it.
    pub fn push_frame(&mut self, kind: FrameKind, frame: &PanoFrame, threads: Threads) -> Result<()> {
        self.push(kind, frame.unproject(threads))
    }

    /// Number of frames held.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// True if no frame is held.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// The guidance panorama at `target`.
    pub fn render(&self, target: &PanoPose, locator: &PixelLocator, threads: Threads) -> Result<Guidance> {
        let of_kind = |kind| self.frames.iter().filter(move |(k, _)| *k == kind).map(|(_, c)| c).collect::<Vec<_>>();
        splat(&of_kind(FrameKind::Real), &of_kind(FrameKind::Imagined), target, locator, threads)
    }
}

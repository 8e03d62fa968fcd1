//! Z-buffered splatting of world-frame point clouds into a target panorama (Pathdreamer's rule), history
//! accumulation, and the guidance bundle the imagination models take.

use std::collections::VecDeque;
use std::sync::Arc;

use nalgebra::Point3;
use rayon::prelude::*;

use crate::Threads;
use crate::cloud::{Channel, ChannelData, ColumnTable, PanoFrame, PointCloud, RGB, SmallValues, is_point};
use crate::error::{ProjectorError, Result};
use crate::geometry::{
    DEPTH_SCALE_M, LOCATE_BATCH, LocateScratch, PanoFromWorld, PanoPose, PanoSize, PixelLocator, Z_TOLERANCE_M,
};

/// The z-buffer's empty depth and tolerance in f32, the precision it compares ranges in (Pathdreamer's).
const EMPTY_DEPTH_M: f32 = DEPTH_SCALE_M as f32;
const TOLERANCE_M: f32 = Z_TOLERANCE_M as f32;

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
            Some(Channel { components: 3, data: ChannelData::U8(data), .. }) => Some(data),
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
///
/// Allocates its scratch buffers on every call; use a [`Splatter`] to reuse them.
pub fn splat(
    real: &[&PointCloud],
    imagined: &[&PointCloud],
    target: &PanoPose,
    locator: &PixelLocator,
    threads: Threads,
) -> Result<Guidance> {
    Splatter::with_locator(locator.clone()).splat(real, imagined, target, threads)
}

/// The z-buffer splatter for one target size, keeping its scratch buffers between calls.
#[derive(Debug)]
pub struct Splatter {
    locator: PixelLocator,
    real: ZBuffer,
    imagined: ZBuffer,
    /// Each pixel's winner: a point index over all sources (real first, then imagined; u32::MAX where empty),
    /// then (source slot, point index within the source), slot u32::MAX where empty.
    points: Vec<u32>,
    winners: Vec<(u32, u32)>,
    /// The instruction set the kernels are dispatched to (detected once; tests force the scalar fallback).
    arch: pulp::Arch,
}

impl Splatter {
    /// A splatter for target panoramas of `size`.
    pub fn new(size: PanoSize) -> Self {
        Self::with_locator(PixelLocator::new(size))
    }

    /// A splatter using existing locator tables.
    pub fn with_locator(locator: PixelLocator) -> Self {
        Self {
            locator,
            real: ZBuffer::default(),
            imagined: ZBuffer::default(),
            points: Vec::new(),
            winners: Vec::new(),
            arch: pulp::Arch::new(),
        }
    }

    /// The target size.
    pub fn size(&self) -> PanoSize {
        self.locator.size()
    }

    /// Splats into a new [`Guidance`] (see [`splat`]).
    pub fn splat(
        &mut self,
        real: &[&PointCloud],
        imagined: &[&PointCloud],
        target: &PanoPose,
        threads: Threads,
    ) -> Result<Guidance> {
        let mut out = Guidance::empty(self.size());
        self.splat_into(real, imagined, target, threads, &mut out)?;
        Ok(out)
    }

    /// Splats into `out`, reusing its buffers; on error `out` is left unchanged.
    pub fn splat_into(
        &mut self,
        real: &[&PointCloud],
        imagined: &[&PointCloud],
        target: &PanoPose,
        threads: Threads,
        out: &mut Guidance,
    ) -> Result<()> {
        let real: Vec<Source<'_>> = real.iter().map(|&c| Source::Cloud(c)).collect();
        let imagined: Vec<Source<'_>> = imagined.iter().map(|&c| Source::Cloud(c)).collect();
        self.splat_sources(&real, &imagined, target, threads, out)
    }

    /// [`Self::splat_into`] for clouds and frames (which are unprojected on the fly).
    pub(crate) fn splat_sources(
        &mut self,
        real: &[Source<'_>],
        imagined: &[Source<'_>],
        target: &PanoPose,
        threads: Threads,
        out: &mut Guidance,
    ) -> Result<()> {
        let all: Vec<Source<'_>> = real.iter().chain(imagined).copied().collect();
        if let Some(first) = all.first() {
            let expected = first.layout();
            if let Some(other) = all.iter().find(|c| c.layout() != expected) {
                return Err(ProjectorError::ChannelMismatch { expected, found: other.layout() });
            }
        }
        for sources in [real, imagined] {
            let points = sources.iter().map(|c| c.len()).sum::<usize>();
            if points > MAX_POINTS_PER_TIER {
                return Err(ProjectorError::TooManyPoints { points, max: MAX_POINTS_PER_TIER });
            }
        }
        let tail = all.first().map_or(KeyTail::Index, |first| KeyTail::for_channels(first.channels()));
        let Self { locator, real: real_z, imagined: imagined_z, points, winners, arch } = self;
        real_z.build(real, target, locator, Tier { blocked: None, tail }, threads, *arch);
        let tier = Tier { blocked: Some(&real_z.keys), tail };
        imagined_z.build(imagined, target, locator, tier, threads, *arch);

        let size = locator.size();
        let n = size.pixels();
        out.size = size;
        // Every element is written by the merge, so only a size change costs a fill.
        out.valid.resize(n, false);
        out.imagined.resize(n, false);
        out.depth_m.resize(n, 0.0);
        out.semantic.resize(n, 0);
        points.resize(n, u32::MAX);
        let real_points = real.iter().map(Source::len).sum::<usize>();
        arch.dispatch(Merge {
            real: real_z.view(n, 0),
            imagined: imagined_z.view(n, real_points as u32),
            depth_m: &mut out.depth_m[..n],
            semantic: &mut out.semantic[..n],
            valid: &mut out.valid[..n],
            imagined_out: &mut out.imagined[..n],
            points: &mut points[..n],
            tail,
        });
        if tail == KeyTail::Index {
            // Where each source starts in the index over all sources: the tiers' own offsets, the imagined ones
            // after the real tier's points.
            let real_starts = real_z.offsets.iter().map(|&o| o as u32);
            let imagined_starts = imagined_z.offsets.iter().map(|&o| (real_points + o) as u32);
            let starts: Vec<u32> = real_starts.chain(imagined_starts).collect();
            winners.resize(n, (u32::MAX, 0));
            arch.dispatch(Decode { starts: &starts, points: &points[..n], winners: &mut winners[..n] });
        }
        let layout = all.first().map(|c| c.layout()).unwrap_or_default();
        let out_layout = out.channels.iter().map(Channel::layout).collect::<Vec<_>>().join(",");
        if layout != out_layout {
            out.channels = all
                .first()
                .map(|c| {
                    c.channels()
                        .iter()
                        .map(|ch| Channel::new(ch.name.clone(), ch.components, ch.data.zeros_like(0)))
                        .collect()
                })
                .unwrap_or_default();
        }
        for (c, channel) in out.channels.iter_mut().enumerate() {
            if let KeyTail::Value { components } = tail {
                arch.dispatch(SetFromValues { data: &mut channel.data, values: &points[..n], components });
            } else {
                let sources: Vec<&ChannelData> = all.iter().map(|source| &source.channels()[c].data).collect();
                channel.data.fill_winners(&sources, winners, channel.components);
            }
        }
        Ok(())
    }
}

/// Where a tier's points come from: a cloud's stored points, or a frame's pixels unprojected on the fly (the
/// history's frames: the same points, bit for bit, without writing and re-reading a world-frame cloud).
#[derive(Debug, Clone, Copy)]
pub(crate) enum Source<'a> {
    Cloud(&'a PointCloud),
    /// A frame and its [`PanoFrame::column_directions`]; point i is pixel i (invalid pixels have class 0).
    Frame(&'a PanoFrame, &'a [[f64; 2]]),
}

impl Source<'_> {
    /// Points (a frame's every pixel).
    fn len(&self) -> usize {
        match self {
            Self::Cloud(c) => c.len(),
            Self::Frame(f, _) => f.size().pixels(),
        }
    }

    /// Class per point; a frame's no-return pixels keep theirs, but never reach a z-buffer cell.
    fn semantic(&self) -> &[u8] {
        match self {
            Self::Cloud(c) => c.semantic(),
            Self::Frame(f, _) => f.semantic(),
        }
    }

    fn channels(&self) -> &[Channel] {
        match self {
            Self::Cloud(c) => c.channels(),
            Self::Frame(f, _) => f.channels(),
        }
    }

    fn layout(&self) -> String {
        match self {
            Self::Cloud(c) => c.layout(),
            Self::Frame(f, _) => f.layout(),
        }
    }
}

impl Guidance {
    /// An all-empty bundle (every pixel invalid).
    pub fn empty(size: PanoSize) -> Self {
        let n = size.pixels();
        Self {
            size,
            depth_m: vec![0.0; n],
            semantic: vec![0; n],
            valid: vec![false; n],
            imagined: vec![false; n],
            channels: Vec::new(),
        }
    }
}

/// Winner key: class (8 bits) | inverted f32 range (31 bits) | tail (25 bits), where the tail is the inverted
/// point index ([`KeyTail::Index`]) or the point's value of the only channel ([`KeyTail::Value`]).
/// The maximum key is the largest class, then the nearest point, then the earliest point (or the largest value):
/// a total order, so the result does not depend on thread scheduling. 0 means empty (void points never write).
#[inline(always)]
fn winner_key(class: u8, range_m: f32, tail: u64) -> u64 {
    let range_bits = u64::from(range_m.to_bits() & 0x7FFF_FFFF);
    let inverted_range = 0x7FFF_FFFF - range_bits;
    (u64::from(class) << 56) | (inverted_range << 25) | tail
}

/// The key tail of point `point` of a tier in [`KeyTail::Index`] mode: earlier points rank higher.
#[inline(always)]
fn inverted_index(point: usize) -> u64 {
    (MAX_POINTS_PER_TIER - 1 - point) as u64
}

/// How a tier is built.
#[derive(Debug, Clone, Copy)]
struct Tier<'a> {
    /// The real tier's keys, for the imagined tier: its points only land where no real point won.
    blocked: Option<&'a [u64]>,
    tail: KeyTail,
}

/// What the low 25 bits of the winner keys hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum KeyTail {
    /// The inverted point index: ties go to the earliest point, and the merge finds each pixel's winner, whose
    /// channels are then gathered from its source.
    Index,
    /// The point's element of the only channel, which fits in 24 bits (RGB, say): ties go to the larger value
    /// (as Pathdreamer's per-channel maximum would pick among equals), and the merge reads the channel straight
    /// from the key, with no gather.
    Value { components: usize },
}

impl KeyTail {
    /// `Value` when the sources carry exactly one channel and it fits (see [`ChannelData::small_values`]).
    fn for_channels(channels: &[Channel]) -> Self {
        match channels {
            [only] if only.data.small_values(only.components).is_some() => Self::Value { components: only.components },
            _ => Self::Index,
        }
    }
}

#[inline(always)]
fn key_class(key: u64) -> u8 {
    (key >> 56) as u8
}

/// The channel value of a [`KeyTail::Value`] key.
#[inline(always)]
fn key_value(key: u64) -> u32 {
    (key & 0xFF_FFFF) as u32
}

#[inline(always)]
fn key_point(key: u64) -> usize {
    MAX_POINTS_PER_TIER - 1 - (key & (MAX_POINTS_PER_TIER as u64 - 1)) as usize
}

/// One tier's z-buffer: min range and winner key per target pixel, plus one spare slot at index `pixels` that
/// points which cannot write are sent to, so the z passes need no branch.
///
/// Ranges are compared in f32, as in Pathdreamer (whose z-buffer is a float32 tensor): each point's range is its
/// f64 range rounded to f32, so zmin is the f64 minimum rounded (rounding is monotone) and the key's range field
/// is the f32 range; what f32 changes is the 0.1 m band test `range < zmin + 0.1`, evaluated in f32. Two arrays,
/// not one of pairs: the zmin pass then touches a quarter of the memory, and both fit the caches better.
#[derive(Debug, Default)]
struct ZBuffer {
    /// Per target pixel, then the spare slot.
    zmin: Vec<f32>,
    keys: Vec<u64>,
    /// Per point of the tier: target pixel (or the spare slot) and range.
    pixels: Vec<u32>,
    ranges: Vec<f32>,
    /// Start of each cloud in the tier's point index.
    offsets: Vec<usize>,
    /// True when `zmin` and `keys` may hold points (an inactive tier resets them once).
    dirty: bool,
}

impl ZBuffer {
    /// The first `n` pixels' keys and zmin, and where the tier's points start in the index over all sources.
    /// The merge's view; the merge resets the cells it reads, so the tier is clean afterwards (only its spare
    /// slot is reset by the next build).
    fn view(&mut self, n: usize, base: u32) -> TierView<'_> {
        self.dirty = false;
        TierView { zmin: &mut self.zmin[..n], keys: &mut self.keys[..n], offsets: &self.offsets, base }
    }

    /// Every pixel and the spare slot empty.
    fn reset(&mut self, n: usize) {
        self.zmin.clear();
        self.zmin.resize(n + 1, EMPTY_DEPTH_M);
        self.keys.clear();
        self.keys.resize(n + 1, 0);
    }

    fn build(
        &mut self,
        clouds: &[Source<'_>],
        target: &PanoPose,
        locator: &PixelLocator,
        tier: Tier<'_>,
        threads: Threads,
        arch: pulp::Arch,
    ) {
        let Tier { blocked, tail } = tier;
        let n = locator.size().pixels();
        let clean = !self.dirty && self.zmin.len() == n + 1 && self.keys.len() == n + 1;
        self.offsets.clear();
        if clouds.is_empty() {
            // An empty tier reads as all-empty keys: reset if needed, then keep (the merge reads it without a branch).
            if !clean {
                self.reset(n);
                self.dirty = false;
            }
            return;
        }
        self.dirty = true;
        let spare = n as u32;
        let mut total = 0;
        for c in clouds {
            self.offsets.push(total);
            total += c.len();
        }
        let to_pano = PanoFromWorld::new(target);
        // A point at or beyond 10.1 m fails `range < zmin + 0.1` for every zmin ≤ 10 m, and cannot lower zmin.
        let max_range = DEPTH_SCALE_M + Z_TOLERANCE_M;
        if clean {
            // The last merge reset every pixel; only the spare slot still holds points.
            (self.zmin[n], self.keys[n]) = (EMPTY_DEPTH_M, 0);
        } else {
            self.reset(n);
        }
        let Self { zmin, keys, pixels, ranges, offsets, .. } = self;
        // Every element is overwritten below, so only a size change costs a fill.
        pixels.resize(total, spare);
        ranges.resize(total, 0.0);
        let (zmin, keys) = (&mut zmin[..n + 1], &mut keys[..n + 1]);
        let locate = Locate { locator, to_pano, max_range, spare, blocked: blocked.map(|b| &b[..n + 1]) };
        // Code inlined into a dispatch is compiled for the best instruction set the CPU has (AVX-512, AVX2 or
        // baseline); the loops are plain Rust without fast-math (fused multiply-adds are explicit `mul_add`), so
        // every variant computes the same bits.
        match threads {
            Threads::Single => arch.dispatch(LocateTier { locate: &locate, clouds, offsets, pixels, ranges, zmin }),
            Threads::Rayon => {
                const CHUNK: usize = 16 * LOCATE_BATCH;
                for (&cloud, &offset) in clouds.iter().zip(offsets.iter()) {
                    let px = &mut pixels[offset..offset + cloud.len()];
                    let rg = &mut ranges[offset..offset + cloud.len()];
                    px.par_chunks_mut(CHUNK).zip(rg.par_chunks_mut(CHUNK)).enumerate().for_each(|(k, (px, rg))| {
                        arch.dispatch(LocateChunk { locate: &locate, cloud, start: k * CHUNK, pixels: px, ranges: rg })
                    });
                }
                // The z-buffer passes are a few memory operations per point: on a couple of cores, atomics and
                // fine-grained tasks cost more than they save, so only the pixel lookup above runs in parallel.
                arch.dispatch(LowerZmin { zmin, pixels, ranges });
            }
        }
        // Winner among the points within the tolerance of the front surface; the same pass for both thread modes.
        arch.dispatch(KeyPass { clouds, offsets, pixels, ranges, zmin, keys, tail });
    }
}

// The dispatched kernels are `WithSimd` types rather than closures: pulp inlines `with_simd` (and everything it
// calls is `#[inline(always)]`) into its target-feature function, whereas a closure's body can be compiled out of
// line, for the baseline instruction set.

struct LocateTier<'a, 'b> {
    locate: &'b Locate<'a>,
    clouds: &'b [Source<'b>],
    offsets: &'b [usize],
    pixels: &'b mut [u32],
    ranges: &'b mut [f32],
    zmin: &'b mut [f32],
}

impl pulp::WithSimd for LocateTier<'_, '_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        locate_tier(self.locate, self.clouds, self.offsets, self.pixels, self.ranges, self.zmin)
    }
}

struct LocateChunk<'a, 'b> {
    locate: &'b Locate<'a>,
    cloud: Source<'b>,
    start: usize,
    pixels: &'b mut [u32],
    ranges: &'b mut [f32],
}

impl pulp::WithSimd for LocateChunk<'_, '_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        self.locate.run(self.cloud, self.start, self.pixels, self.ranges, |_, _| {})
    }
}

struct LowerZmin<'b> {
    zmin: &'b mut [f32],
    pixels: &'b [u32],
    ranges: &'b [f32],
}

impl pulp::WithSimd for LowerZmin<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        lower_zmin(self.zmin, self.pixels, self.ranges)
    }
}

struct KeyPass<'b> {
    clouds: &'b [Source<'b>],
    offsets: &'b [usize],
    pixels: &'b [u32],
    ranges: &'b [f32],
    zmin: &'b [f32],
    keys: &'b mut [u64],
    tail: KeyTail,
}

impl pulp::WithSimd for KeyPass<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        let Self { clouds, offsets, pixels, ranges, zmin, keys, tail } = self;
        for (cloud, &offset) in clouds.iter().zip(offsets) {
            let points = TierPoints {
                pixels: &pixels[offset..offset + cloud.len()],
                ranges: &ranges[offset..offset + cloud.len()],
                classes: cloud.semantic(),
            };
            let values = match tail {
                KeyTail::Index => None,
                KeyTail::Value { components } => cloud.channels()[0].data.small_values(components),
            };
            // One monomorphic loop per tail; each fills a batch's tails in a loop of its own over the batch's slice.
            match values {
                None => key_pass(points, zmin, keys, |first, tails| {
                    for (i, t) in tails.iter_mut().enumerate() {
                        *t = inverted_index(offset + first + i);
                    }
                }),
                Some(SmallValues::Bytes(d, 3)) => key_pass(points, zmin, keys, |first, tails| {
                    // Indexed over a slice of exactly 3n bytes, so that the bounds checks go and the loop vectorises.
                    let n = tails.len();
                    let rgb = &d[3 * first..3 * (first + n)];
                    for i in 0..n {
                        let (r, g, b) = (rgb[3 * i], rgb[3 * i + 1], rgb[3 * i + 2]);
                        tails[i] = u64::from(r) | (u64::from(g) << 8) | (u64::from(b) << 16);
                    }
                }),
                Some(other) => key_pass(points, zmin, keys, |first, tails| {
                    for (i, t) in tails.iter_mut().enumerate() {
                        *t = u64::from(other.get(first + i));
                    }
                }),
            }
        }
    }
}

/// One source's located points, as the key pass reads them.
#[derive(Clone, Copy)]
struct TierPoints<'a> {
    pixels: &'a [u32],
    ranges: &'a [f32],
    classes: &'a [u8],
}

/// Single-threaded locate of a whole tier, lowering zmin right after each batch, while it is still in L1.
#[inline(always)]
fn locate_tier(
    locate: &Locate<'_>,
    clouds: &[Source<'_>],
    offsets: &[usize],
    pixels: &mut [u32],
    ranges: &mut [f32],
    zmin: &mut [f32],
) {
    for (cloud, &offset) in clouds.iter().zip(offsets) {
        let px = &mut pixels[offset..offset + cloud.len()];
        let rg = &mut ranges[offset..offset + cloud.len()];
        locate.run(*cloud, 0, px, rg, |px, rg| lower_zmin(zmin, px, rg));
    }
}

/// `keys[p] = max(keys[p], key)` for every point of a source within the tolerance of its pixel's front surface;
/// `tails(first, out)` sets the key tails of the source's points `first..first + out.len()`.
#[inline(always)]
fn key_pass(points: TierPoints<'_>, zmin: &[f32], keys: &mut [u64], tails: impl Fn(usize, &mut [u64])) {
    let TierPoints { pixels, ranges, classes } = points;
    let (mut batch_keys, mut tail) = ([0u64; LOCATE_BATCH], [0u64; LOCATE_BATCH]);
    let batches = pixels.chunks(LOCATE_BATCH).zip(ranges.chunks(LOCATE_BATCH)).zip(classes.chunks(LOCATE_BATCH));
    // Equal lengths, so that one bounds check covers both arrays.
    let keys = &mut keys[..zmin.len()];
    for (k, ((px, rg), classes)) in batches.enumerate() {
        // The keys first, in loops of their own that vectorise; then the scattered updates.
        let n = px.len().min(rg.len()).min(classes.len()).min(LOCATE_BATCH);
        let (tail, batch_keys, rg, classes) = (&mut tail[..n], &mut batch_keys[..n], &rg[..n], &classes[..n]);
        tails(k * LOCATE_BATCH, tail);
        for i in 0..n {
            batch_keys[i] = winner_key(classes[i], rg[i], tail[i]);
        }
        for ((&p, &r), &key) in px.iter().zip(rg).zip(batch_keys.iter()) {
            let p = p as usize;
            let front = r < zmin[p] + TOLERANCE_M;
            // Points that cannot write go to the spare slot, so no branch is needed here; whether a point is in
            // front is data-dependent, so a select, not a branch.
            keys[p] = keys[p].max(std::hint::select_unpredictable(front, key, 0));
        }
    }
}

/// A built tier, as the merge reads it.
struct TierView<'a> {
    /// Read, then reset to empty.
    zmin: &'a mut [f32],
    keys: &'a mut [u64],
    /// Start of each source in the tier's point index (empty for a tier without sources).
    offsets: &'a [usize],
    /// Where the tier's point index starts in the index over all sources (real first, then imagined).
    base: u32,
}

impl TierView<'_> {
    /// False for a tier without sources (all cells empty).
    fn active(&self) -> bool {
        !self.offsets.is_empty()
    }
}

/// Sources that [`Decode`] finds with a fixed-length count, which vectorises; more take a loop.
const FIXED_SOURCES: usize = 8;

/// Turns each pixel's winner, a point index over all sources (`u32::MAX`: empty), into (source slot, index
/// within the source), the form the channel gather reads.
struct Decode<'a> {
    /// Where each source starts in the index over all sources.
    starts: &'a [u32],
    points: &'a [u32],
    winners: &'a mut [(u32, u32)],
}

impl pulp::WithSimd for Decode<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        let Self { starts, points, winners } = self;
        let rest = starts.get(1..).unwrap_or(&[]);
        let pairs = winners.iter_mut().zip(points);
        if rest.len() <= FIXED_SOURCES {
            // Padded with u32::MAX, which no point index reaches; empty pixels are masked below.
            let fixed: [u32; FIXED_SOURCES] = std::array::from_fn(|k| rest.get(k).copied().unwrap_or(u32::MAX));
            for (winner, &w) in pairs {
                let mut slot = 0;
                let mut start = 0;
                for &s in &fixed {
                    let reached = s <= w;
                    slot += u32::from(reached);
                    start = if reached { s } else { start };
                }
                *winner = if w == u32::MAX { (u32::MAX, 0) } else { (slot, w - start) };
            }
        } else {
            for (winner, &w) in pairs {
                let slot = rest.iter().filter(|&&s| s <= w).count();
                *winner = if w == u32::MAX { (u32::MAX, 0) } else { (slot as u32, w - starts[slot]) };
            }
        }
    }
}

/// [`ChannelData::set_from_small_values`] in a dispatch (it is a per-pixel loop that vectorises).
struct SetFromValues<'a> {
    data: &'a mut ChannelData,
    values: &'a [u32],
    components: usize,
}

impl pulp::WithSimd for SetFromValues<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        self.data.set_from_small_values(self.values, self.components)
    }
}

/// The per-pixel merge of the two tiers into the guidance: a real winner first, else an imagined one.
struct Merge<'a> {
    real: TierView<'a>,
    imagined: TierView<'a>,
    depth_m: &'a mut [f32],
    semantic: &'a mut [u8],
    valid: &'a mut [bool],
    imagined_out: &'a mut [bool],
    /// Each pixel's winner as a point index over all sources (u32::MAX where empty); with
    /// [`KeyTail::Value`], its channel value (0 where empty).
    points: &'a mut [u32],
    tail: KeyTail,
}

impl pulp::WithSimd for Merge<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        // Without imagined clouds the merge need not read that tier's cells at all.
        match (self.imagined.active(), self.tail == KeyTail::Index) {
            (true, true) => self.run::<true, true>(),
            (true, false) => self.run::<true, false>(),
            (false, true) => self.run::<false, true>(),
            (false, false) => self.run::<false, false>(),
        }
    }
}

impl Merge<'_> {
    #[inline(always)]
    fn run<const IMAGINED: bool, const INDEX: bool>(self) {
        let Self { real, imagined, depth_m, semantic, valid, imagined_out, points, .. } = self;
        let n = depth_m.len();
        let (real_zmin, real_keys) = (&mut real.zmin[..n], &mut real.keys[..n]);
        let (imagined_zmin, imagined_keys) = (&mut imagined.zmin[..n], &mut imagined.keys[..n]);
        let (semantic, valid, imagined_out, points) =
            (&mut semantic[..n], &mut valid[..n], &mut imagined_out[..n], &mut points[..n]);
        for i in 0..n {
            // Each pixel is read once, then reset, so that the next build need not clear the z-buffer.
            let (rz, rk) = (std::mem::replace(&mut real_zmin[i], EMPTY_DEPTH_M), std::mem::take(&mut real_keys[i]));
            let (iz, ik) = if IMAGINED {
                (std::mem::replace(&mut imagined_zmin[i], EMPTY_DEPTH_M), std::mem::take(&mut imagined_keys[i]))
            } else {
                (EMPTY_DEPTH_M, 0)
            };
            let from_real = rk != 0;
            let (zmin, key) = if from_real { (rz, rk) } else { (iz, ik) };
            let ok = key != 0;
            depth_m[i] = if ok { zmin } else { 0.0 };
            semantic[i] = key_class(key);
            valid[i] = ok;
            imagined_out[i] = ok & !from_real;
            points[i] = if INDEX {
                let base = if from_real { real.base } else { imagined.base };
                if ok { base + key_point(key) as u32 } else { u32::MAX }
            } else {
                key_value(key)
            };
        }
    }
}

/// `zmin[p] = min(zmin[p], range)` per point (NaN ranges only reach the spare slot).
#[inline(always)]
fn lower_zmin(zmin: &mut [f32], pixels: &[u32], ranges: &[f32]) {
    for (&p, &r) in pixels.iter().zip(ranges) {
        let z = &mut zmin[p as usize];
        *z = if r < *z { r } else { *z };
    }
}

/// The per-point part of a tier's splat: world → target pixel and range.
struct Locate<'a> {
    locator: &'a PixelLocator,
    to_pano: PanoFromWorld,
    max_range: f64,
    /// Pixel index of the z-buffer's spare slot.
    spare: u32,
    /// The real tier's keys, for an imagined tier.
    blocked: Option<&'a [u64]>,
}

impl Locate<'_> {
    /// Locates `source`'s points `start..start + pixels.len()` batch by batch; `after_batch` sees each batch.
    #[inline(always)]
    fn run(
        &self,
        source: Source<'_>,
        start: usize,
        pixels: &mut [u32],
        ranges: &mut [f32],
        mut after_batch: impl FnMut(&[u32], &[f32]),
    ) {
        let end = start + pixels.len();
        let mut scratch = LocateScratch::default();
        match source {
            Source::Cloud(cloud) => {
                let (points, classes) = (&cloud.points_in_world()[start..end], &cloud.semantic()[start..end]);
                for first in (start..end).step_by(LOCATE_BATCH) {
                    let len = LOCATE_BATCH.min(end - first);
                    let (ps, cs) = (&points[first - start..][..len], &classes[first - start..][..len]);
                    let (px, rg) = (&mut pixels[first - start..][..len], &mut ranges[first - start..][..len]);
                    self.batch(|i| (ps[i], cs[i]), px, rg, &mut scratch, &mut after_batch);
                }
            }
            Source::Frame(frame, columns) => {
                let w = frame.size().width();
                let (depth, semantic) = (frame.depth_m(), frame.semantic());
                let mut first = start;
                // Batches stay within a row, so that the row's factors are constants of the batch.
                while first < end {
                    let (v, u) = (first / w, first % w);
                    let len = LOCATE_BATCH.min(w - u).min(end - first);
                    let row = frame.pixel_row(v);
                    let (ds, cs, cols) = (&depth[first..][..len], &semantic[first..][..len], &columns[u..][..len]);
                    let (px, rg) = (&mut pixels[first - start..][..len], &mut ranges[first - start..][..len]);
                    let point_in_world = |i: usize| {
                        let class = if is_point(ds[i], cs[i]) { cs[i] } else { 0 };
                        (row.point_in_world(cols[i], ds[i]), class)
                    };
                    self.batch(point_in_world, px, rg, &mut scratch, &mut after_batch);
                    first += len;
                }
            }
        }
    }
}

impl Locate<'_> {
    /// One batch: locate, keep imagined points off pixels a real point won, hand the batch to `after_batch`.
    #[inline(always)]
    fn batch(
        &self,
        point_in_world: impl Fn(usize) -> (Point3<f64>, u8),
        pixels: &mut [u32],
        ranges: &mut [f32],
        scratch: &mut LocateScratch,
        after_batch: &mut impl FnMut(&[u32], &[f32]),
    ) {
        self.locator.locate_batch(&self.to_pano, self.max_range, self.spare, point_in_world, pixels, ranges, scratch);
        if let Some(blocked) = self.blocked {
            // Imagined points only land where no real point won (the spare slot stays spare).
            for p in pixels.iter_mut() {
                *p = if blocked[*p as usize] != 0 { self.spare } else { *p };
            }
        }
        after_batch(pixels, ranges);
    }
}

/// The last K frames (real and imagined): Pathdreamer's memory, bounded.
///
/// Frames added with [`Self::push_frame`] are kept as pixels (shared, not copied) and unprojected on the fly by
/// each render (the same points as [`PanoFrame::unproject`], bit for bit, without writing and re-reading a
/// world-frame cloud); clouds added with [`Self::push`] are kept as they are.
#[derive(Debug, Clone)]
pub struct History {
    max_frames: usize,
    frames: VecDeque<(FrameKind, Memory)>,
    columns: ColumnTable,
}

/// One remembered frame.
#[derive(Debug, Clone)]
enum Memory {
    Cloud(PointCloud),
    /// A frame and its [`PanoFrame::column_directions`].
    Frame {
        frame: Arc<PanoFrame>,
        columns: Vec<[f64; 2]>,
    },
}

impl Memory {
    fn layout(&self) -> String {
        self.source().layout()
    }

    fn source(&self) -> Source<'_> {
        match self {
            Self::Cloud(cloud) => Source::Cloud(cloud),
            Self::Frame { frame, columns } => Source::Frame(frame, columns),
        }
    }
}

impl History {
    /// An empty history keeping at most `max_frames` frames (the oldest is dropped first).
    pub fn new(max_frames: usize) -> Self {
        Self { max_frames, frames: VecDeque::with_capacity(max_frames + 1), columns: ColumnTable::default() }
    }

    fn check_layout(&self, layout: String) -> Result<()> {
        match self.frames.front() {
            Some((_, first)) if first.layout() != layout => {
                Err(ProjectorError::ChannelMismatch { expected: first.layout(), found: layout })
            }
            _ => Ok(()),
        }
    }

    fn push_memory(&mut self, kind: FrameKind, memory: Memory) {
        self.frames.push_back((kind, memory));
        while self.frames.len() > self.max_frames {
            self.frames.pop_front();
        }
    }

    /// Adds a cloud; errors (keeping every frame) if its channels differ from the frames already held.
    pub fn push(&mut self, kind: FrameKind, cloud: PointCloud) -> Result<()> {
        self.check_layout(cloud.layout())?;
        self.push_memory(kind, Memory::Cloud(cloud));
        Ok(())
    }

    /// Adds a frame (moved in, or shared through an [`Arc`]: it is not copied); errors (keeping every frame) if
    /// its channels differ from the frames already held.
    pub fn push_frame(&mut self, kind: FrameKind, frame: impl Into<Arc<PanoFrame>>) -> Result<()> {
        let frame = frame.into();
        self.check_layout(frame.layout())?;
        // The evicted frame's column buffer is reused.
        let evicted = if self.frames.len() >= self.max_frames { self.frames.pop_front() } else { None };
        let mut columns = match evicted {
            Some((_, Memory::Frame { columns, .. })) => columns,
            _ => Vec::new(),
        };
        frame.column_directions(&mut self.columns, &mut columns);
        self.push_memory(kind, Memory::Frame { frame, columns });
        Ok(())
    }

    /// Number of frames held.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// True if no frame is held.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    fn sources(&self, kind: FrameKind) -> Vec<Source<'_>> {
        self.frames.iter().filter(|(k, _)| *k == kind).map(|(_, m)| m.source()).collect()
    }

    /// The guidance panorama at `target`.
    pub fn render(&self, target: &PanoPose, splatter: &mut Splatter, threads: Threads) -> Result<Guidance> {
        let mut out = Guidance::empty(splatter.size());
        self.render_into(target, splatter, threads, &mut out)?;
        Ok(out)
    }

    /// [`Self::render`] into an existing bundle, reusing its buffers.
    pub fn render_into(
        &self,
        target: &PanoPose,
        splatter: &mut Splatter,
        threads: Threads,
        out: &mut Guidance,
    ) -> Result<()> {
        let (real, imagined) = (self.sources(FrameKind::Real), self.sources(FrameKind::Imagined));
        splatter.splat_sources(&real, &imagined, target, threads, out)
    }
}

#[cfg(test)]
mod tests;

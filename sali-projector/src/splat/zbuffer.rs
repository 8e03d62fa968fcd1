//! One tier's two-pass z-buffer (min range, then max winner key) and the key layout that decides ties.

use super::*;

/// Winner key: class (8 bits) | inverted f32 range (31 bits) | tail (25 bits), where the tail is the inverted
/// point index ([`KeyTail::Index`]) or the point's value of the only channel ([`KeyTail::Value`]).
/// The winner has the largest [`rank`] (class, then nearest range); among equal ranks the earliest point wins in
/// both tail modes, because the key pass runs in point order and replaces a key only by a strictly higher rank. So
/// the tail never decides a pixel, and adding a channel cannot change another channel's output. 0 means empty (void
/// points never write).
#[inline(always)]
pub(super) fn winner_key(class: u8, range_m: f32, tail: u64) -> u64 {
    let range_bits = u64::from(range_m.to_bits() & 0x7FFF_FFFF);
    let inverted_range = 0x7FFF_FFFF - range_bits;
    (u64::from(class) << 56) | (inverted_range << TAIL_BITS) | tail
}

/// Bits of a winner key below its rank (the tail).
pub(super) const TAIL_BITS: u32 = 25;

/// What decides a pixel: class, then nearest range (the key without its tail); 0 for an empty key.
#[inline(always)]
pub(super) fn rank(key: u64) -> u64 {
    key >> TAIL_BITS
}

/// The key tail of point `point` of a tier in [`KeyTail::Index`] mode: earlier points rank higher.
#[inline(always)]
pub(super) fn inverted_index(point: usize) -> u64 {
    (MAX_POINTS_PER_TIER - 1 - point) as u64
}

/// How a tier is built.
#[derive(Debug, Clone, Copy)]
pub(super) struct Tier<'a> {
    /// The real tier's keys, for the imagined tier: its points only land where no real point won.
    pub(super) blocked: Option<&'a [u64]>,
    pub(super) tail: KeyTail,
}

/// What the low 25 bits of the winner keys hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum KeyTail {
    /// The inverted point index: the merge finds each pixel's winner from it, whose channels are then gathered
    /// from its source.
    Index,
    /// The point's element of the only channel, which fits in 24 bits (RGB, say): the merge reads the channel
    /// straight from the key, with no gather (ties still go to the earliest point, see [`winner_key`]).
    Value { components: usize },
}

impl KeyTail {
    /// `Value` when the sources carry exactly one channel and it fits (see [`ChannelData::small_values`]).
    pub(super) fn for_channels(channels: &[Channel]) -> Self {
        match channels {
            [only] if only.data.small_values(only.components).is_some() => Self::Value { components: only.components },
            _ => Self::Index,
        }
    }
}

#[inline(always)]
pub(super) fn key_class(key: u64) -> u8 {
    (key >> 56) as u8
}

/// The channel value of a [`KeyTail::Value`] key.
#[inline(always)]
pub(super) fn key_value(key: u64) -> u32 {
    (key & 0xFF_FFFF) as u32
}

#[inline(always)]
pub(super) fn key_point(key: u64) -> usize {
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
pub(super) struct ZBuffer {
    /// Per target pixel, then the spare slot.
    pub(super) zmin: Vec<f32>,
    pub(super) keys: Vec<u64>,
    /// Per point of the tier: target pixel (or the spare slot) and range.
    pub(super) pixels: Vec<u32>,
    pub(super) ranges: Vec<f32>,
    /// Start of each cloud in the tier's point index.
    pub(super) offsets: Vec<usize>,
    /// True when `zmin` and `keys` may hold points (an inactive tier resets them once).
    pub(super) dirty: bool,
}

impl ZBuffer {
    /// The first `n` pixels' keys and zmin, and where the tier's points start in the index over all sources.
    /// The merge's view; the merge resets the cells it reads, so the tier is clean afterwards (only its spare
    /// slot is reset by the next build).
    pub(super) fn view(&mut self, n: usize, base: u32) -> TierView<'_> {
        self.dirty = false;
        TierView { zmin: &mut self.zmin[..n], keys: &mut self.keys[..n], offsets: &self.offsets, base }
    }

    /// Every pixel and the spare slot empty.
    pub(super) fn reset(&mut self, n: usize) {
        self.zmin.clear();
        self.zmin.resize(n + 1, EMPTY_DEPTH_M);
        self.keys.clear();
        self.keys.resize(n + 1, 0);
    }

    pub(super) fn build(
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

/// One source's located points, as the key pass reads them.
#[derive(Clone, Copy)]
pub(super) struct TierPoints<'a> {
    pub(super) pixels: &'a [u32],
    pub(super) ranges: &'a [f32],
    pub(super) classes: &'a [u8],
}

/// Single-threaded locate of a whole tier, lowering zmin right after each batch, while it is still in L1.
#[inline(always)]
pub(super) fn locate_tier(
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

/// `keys[p] = key` for every point of a source within the tolerance of its pixel's front surface whose [`rank`] is
/// higher than the pixel's key so far (so the earliest of equal ranks stays); `tails(first, out)` sets the key tails
/// of the source's points `first..first + out.len()`.
#[inline(always)]
pub(super) fn key_pass(points: TierPoints<'_>, zmin: &[f32], keys: &mut [u64], tails: impl Fn(usize, &mut [u64])) {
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
            let key = std::hint::select_unpredictable(front, key, 0);
            keys[p] = std::hint::select_unpredictable(rank(key) > rank(keys[p]), key, keys[p]);
        }
    }
}

/// A built tier, as the merge reads it.
pub(super) struct TierView<'a> {
    /// Read, then reset to empty.
    pub(super) zmin: &'a mut [f32],
    pub(super) keys: &'a mut [u64],
    /// Start of each source in the tier's point index (empty for a tier without sources).
    pub(super) offsets: &'a [usize],
    /// Where the tier's point index starts in the index over all sources (real first, then imagined).
    pub(super) base: u32,
}

impl TierView<'_> {
    /// False for a tier without sources (all cells empty).
    pub(super) fn active(&self) -> bool {
        !self.offsets.is_empty()
    }
}

/// `zmin[p] = min(zmin[p], range)` per point (NaN ranges only reach the spare slot).
#[inline(always)]
pub(super) fn lower_zmin(zmin: &mut [f32], pixels: &[u32], ranges: &[f32]) {
    for (&p, &r) in pixels.iter().zip(ranges) {
        let z = &mut zmin[p as usize];
        *z = if r < *z { r } else { *z };
    }
}

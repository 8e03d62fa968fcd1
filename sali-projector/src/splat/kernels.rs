//! The z-buffer's passes as `pulp` kernels, dispatched to the best instruction set the CPU has.

use super::*;

pub(super) struct LocateTier<'a, 'b> {
    pub(super) locate: &'b Locate<'a>,
    pub(super) clouds: &'b [Source<'b>],
    pub(super) offsets: &'b [usize],
    pub(super) pixels: &'b mut [u32],
    pub(super) ranges: &'b mut [f32],
    pub(super) zmin: &'b mut [f32],
}

impl pulp::WithSimd for LocateTier<'_, '_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        locate_tier(self.locate, self.clouds, self.offsets, self.pixels, self.ranges, self.zmin)
    }
}

pub(super) struct LocateChunk<'a, 'b> {
    pub(super) locate: &'b Locate<'a>,
    pub(super) cloud: Source<'b>,
    pub(super) start: usize,
    pub(super) pixels: &'b mut [u32],
    pub(super) ranges: &'b mut [f32],
}

impl pulp::WithSimd for LocateChunk<'_, '_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        self.locate.run(self.cloud, self.start, self.pixels, self.ranges, |_, _| {})
    }
}

pub(super) struct LowerZmin<'b> {
    pub(super) zmin: &'b mut [f32],
    pub(super) pixels: &'b [u32],
    pub(super) ranges: &'b [f32],
}

impl pulp::WithSimd for LowerZmin<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        lower_zmin(self.zmin, self.pixels, self.ranges)
    }
}

pub(super) struct KeyPass<'b> {
    pub(super) clouds: &'b [Source<'b>],
    pub(super) offsets: &'b [usize],
    pub(super) pixels: &'b [u32],
    pub(super) ranges: &'b [f32],
    pub(super) zmin: &'b [f32],
    pub(super) keys: &'b mut [u64],
    pub(super) tail: KeyTail,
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

/// Sources that [`Decode`] finds with a fixed-length count, which vectorises; more take a loop.
pub(super) const FIXED_SOURCES: usize = 8;

/// Turns each pixel's winner, a point index over all sources (`u32::MAX`: empty), into (source slot, index
/// within the source), the form the channel gather reads.
pub(super) struct Decode<'a> {
    /// Where each source starts in the index over all sources.
    pub(super) starts: &'a [u32],
    pub(super) points: &'a [u32],
    pub(super) winners: &'a mut [(u32, u32)],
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
pub(super) struct SetFromValues<'a> {
    pub(super) data: &'a mut ChannelData,
    pub(super) values: &'a [u32],
    pub(super) components: usize,
}

impl pulp::WithSimd for SetFromValues<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        self.data.set_from_small_values(self.values, self.components)
    }
}

/// The per-pixel merge of the two tiers into the guidance: a real winner first, else an imagined one.
pub(super) struct Merge<'a> {
    pub(super) real: TierView<'a>,
    pub(super) imagined: TierView<'a>,
    pub(super) depth_m: &'a mut [f32],
    pub(super) semantic: &'a mut [u8],
    pub(super) valid: &'a mut [bool],
    pub(super) imagined_out: &'a mut [bool],
    /// Each pixel's winner as a point index over all sources (u32::MAX where empty); with
    /// [`KeyTail::Value`], its channel value (0 where empty).
    pub(super) points: &'a mut [u32],
    pub(super) tail: KeyTail,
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
    pub(super) fn run<const IMAGINED: bool, const INDEX: bool>(self) {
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

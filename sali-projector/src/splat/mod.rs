//! Z-buffered splatting of world-frame point clouds into a target panorama (Pathdreamer's rule), history
//! accumulation, and the guidance bundle the imagination models take.
//!
//! [`Splatter`] (here) runs the two tiers (real, then imagined where no real point won) of [`zbuffer`] built by the
//! [`kernels`] over points placed by [`locate`], merges them into a [`Guidance`] ([`guidance`]); [`History`]
//! ([`history`]) keeps the last K frames and renders them.

mod channels;
mod guidance;
mod history;
mod kernels;
mod locate;
mod zbuffer;

pub use guidance::Guidance;
pub use history::{FrameKind, History};
// The submodules share one namespace: each reads its siblings' items through `super::*`.
use channels::*;
use kernels::*;
use locate::*;
use zbuffer::*;

use std::collections::VecDeque;
use std::sync::Arc;

use nalgebra::Point3;
use rayon::prelude::*;

use crate::Threads;
use crate::cloud::{Channel, ChannelData, ColumnTable, PanoFrame, PointCloud, RGB, is_point};
use crate::error::{ProjectorError, Result};
use crate::geometry::{
    DEPTH_SCALE_M, LOCATE_BATCH, LocateScratch, PanoFromWorld, PanoPose, PanoSize, PixelLocator, Z_TOLERANCE_M,
};

/// The z-buffer's empty depth and tolerance in f32, the precision it compares ranges in (Pathdreamer's).
const EMPTY_DEPTH_M: f32 = DEPTH_SCALE_M as f32;
const TOLERANCE_M: f32 = Z_TOLERANCE_M as f32;

/// Most points one splat tier can hold: the winner key keeps a 25-bit point index (64 frames of 512×1024).
pub const MAX_POINTS_PER_TIER: usize = 1 << 25;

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

#[cfg(test)]
mod tests;

//! The per-point part of a splat: world point to target pixel and range, batch by batch.

use super::*;

/// The per-point part of a tier's splat: world → target pixel and range.
pub(super) struct Locate<'a> {
    pub(super) locator: &'a PixelLocator,
    pub(super) to_pano: PanoFromWorld,
    pub(super) max_range: f64,
    /// Pixel index of the z-buffer's spare slot.
    pub(super) spare: u32,
    /// The real tier's keys, for an imagined tier.
    pub(super) blocked: Option<&'a [u64]>,
}

impl Locate<'_> {
    /// Locates `source`'s points `start..start + pixels.len()` batch by batch; `after_batch` sees each batch.
    #[inline(always)]
    pub(super) fn run(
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
    pub(super) fn batch(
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

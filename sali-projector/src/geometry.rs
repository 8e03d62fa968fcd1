//! Equirectangular geometry in the Pathdreamer layout (IMAGINE_SPEC §1.2, §2): pixel ↔ ray, pose, and the
//! exact integer pixel a point lands in.
//!
//! Frames: `world` is Matterport's (z up, metres). `pano` is the frame of one panorama: origin at the camera,
//! z up, and its centre column looking along the pano's heading ψ (ψ = 0 is Pathdreamer's world-aligned pano,
//! whose centre column looks along +y). `world_from_pano = T(position) · R_z(−ψ)`.

use nalgebra::{IsometryMatrix3, Point3, Rotation3, Translation3, Vector3};

use crate::error::{ProjectorError, Result};

/// Depth normaliser of Pathdreamer (`constants.DEPTH_SCALE`): ranges at or beyond it are "no return".
pub const DEPTH_SCALE_M: f64 = 10.0;
/// Pathdreamer's z-buffer tolerance: a point writes its feature only if `range < zmin + 0.1 m`.
pub const Z_TOLERANCE_M: f64 = 0.1;

/// Size of an H × 2H equirectangular panorama.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PanoSize {
    height: usize,
}

impl PanoSize {
    /// An H × 2H panorama; errors if H = 0 or the pixel count does not fit in `u32`.
    pub fn new(height: usize) -> Result<Self> {
        let pixels = height.checked_mul(height).and_then(|p| p.checked_mul(2));
        match pixels {
            Some(p) if height > 0 && p < u32::MAX as usize => Ok(Self { height }),
            _ => Err(ProjectorError::InvalidSize { height }),
        }
    }

    /// Rows H.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Columns W = 2H.
    pub fn width(&self) -> usize {
        2 * self.height
    }

    /// H · W.
    pub fn pixels(&self) -> usize {
        2 * self.height * self.height
    }

    /// Matterport heading (rad) of column u's centre, in the pano frame: θ(u) = 2π(u+½)/W − π.
    pub fn column_heading(&self, u: usize) -> f64 {
        2.0 * std::f64::consts::PI * (u as f64 + 0.5) / self.width() as f64 - std::f64::consts::PI
    }

    /// Pathdreamer's "math" heading φ(u) = 1.5π − 2π(u+½)/W (from +x towards +y) of column u's centre.
    pub fn column_phi(&self, u: usize) -> f64 {
        1.5 * std::f64::consts::PI - 2.0 * std::f64::consts::PI * (u as f64 + 0.5) / self.width() as f64
    }

    /// Polar angle from the zenith ε(v) = π(v+½)/H of row v's centre.
    pub fn row_polar(&self, v: usize) -> f64 {
        std::f64::consts::PI * (v as f64 + 0.5) / self.height as f64
    }

    /// Unit ray through the centre of pixel (u, v), in the pano frame.
    pub fn ray_in_pano(&self, u: usize, v: usize) -> Vector3<f64> {
        let (phi, eps) = (self.column_phi(u), self.row_polar(v));
        Vector3::new(eps.sin() * phi.cos(), eps.sin() * phi.sin(), eps.cos())
    }

    /// The point seen at pixel (u, v) at Euclidean range `range_m`, or `None` for no return
    /// (range not finite, ≤ 0 or ≥ 10 m).
    pub fn point_in_pano(&self, u: usize, v: usize, range_m: f64) -> Option<Point3<f64>> {
        is_valid_range(range_m).then(|| Point3::from(self.ray_in_pano(u, v) * range_m))
    }

    /// Continuous pixel coordinates (u*, v*) and range of a point in the pano frame, computed as
    /// Pathdreamer does (`atan2`, `acos`); `None` for the camera centre itself.
    ///
    /// This is the slow reference formula, for inspection; [`PixelLocator`] gives the integer pixel fast.
    pub fn continuous_pixel(&self, point_in_pano: &Point3<f64>) -> Option<ContinuousPixel> {
        let range_m = point_in_pano.coords.norm();
        if range_m <= 0.0 || !range_m.is_finite() {
            return None;
        }
        let two_pi = 2.0 * std::f64::consts::PI;
        let mut h = 1.5 * std::f64::consts::PI - point_in_pano.y.atan2(point_in_pano.x);
        if h <= 0.0 {
            h += two_pi;
        }
        if h > two_pi {
            h -= two_pi;
        }
        let eps = (point_in_pano.z / range_m).acos();
        Some(ContinuousPixel {
            u: h / two_pi * self.width() as f64,
            v: eps / std::f64::consts::PI * self.height as f64,
            range_m,
        })
    }
}

/// Where a point lands before truncation to an integer pixel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContinuousPixel {
    /// u* ∈ (0, W]; pixel centres are at u + ½.
    pub u: f64,
    /// v* ∈ [0, H]; pixel centres are at v + ½.
    pub v: f64,
    /// Euclidean distance from the pano's camera (m).
    pub range_m: f64,
}

/// True for a usable depth return: finite, > 0 and < 10 m (Pathdreamer: 0 < d/10 < 1).
/// Branch-free (`&`, not `&&`), so that the unprojection's row loop that calls it vectorises.
#[inline]
pub fn is_valid_range(range_m: f64) -> bool {
    (range_m > 0.0) & (range_m < DEPTH_SCALE_M)
}

/// Position and heading of a panorama in the world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PanoPose {
    /// Camera centre in the world frame (m).
    pub position: Point3<f64>,
    /// Matterport heading (rad, clockwise from +y) that the pano's centre column looks at; 0 = world-aligned.
    pub heading_rad: f64,
}

impl PanoPose {
    /// A pose; errors if any component is NaN or infinite.
    pub fn new(position: Point3<f64>, heading_rad: f64) -> Result<Self> {
        if position.iter().all(|c| c.is_finite()) && heading_rad.is_finite() {
            Ok(Self { position, heading_rad })
        } else {
            Err(ProjectorError::NonFinitePose { x: position.x, y: position.y, z: position.z, heading_rad })
        }
    }

    /// A world-aligned pose (heading 0), as Pathdreamer uses.
    pub fn world_aligned(position: Point3<f64>) -> Result<Self> {
        Self::new(position, 0.0)
    }

    /// `world_from_pano = T(position) · R_z(−ψ)` (a clockwise heading is a negative rotation about +z).
    pub fn world_from_pano(&self) -> IsometryMatrix3<f64> {
        IsometryMatrix3::from_parts(
            Translation3::from(self.position.coords),
            Rotation3::from_axis_angle(&Vector3::z_axis(), -self.heading_rad),
        )
    }

    /// `pano_from_world`, the inverse of [`Self::world_from_pano`].
    pub fn pano_from_world(&self) -> IsometryMatrix3<f64> {
        self.world_from_pano().inverse()
    }

    /// (cos ψ, sin ψ), the 2-D rotation shared by the fast paths.
    pub(crate) fn heading_cos_sin(&self) -> (f64, f64) {
        (self.heading_rad.cos(), self.heading_rad.sin())
    }
}

/// Integer target pixel of a point, exactly as Pathdreamer's `int(u*)`, `int(v*)`, without calling `atan2`
/// or `acos` per point.
///
/// A lookup table indexed by a cheap monotone stand-in for the angle (the "diamond angle" for the heading,
/// z/r for the polar angle) guesses the column and row; exact half-plane and cosine tests against precomputed
/// pixel borders then correct the guess, so the answer agrees with truncating the `atan2`/`acos` formula of
/// [`PanoSize::continuous_pixel`] except within floating-point rounding of a border (tested by proptest).
/// Two deliberate differences from Pathdreamer: u* = W (a point exactly along the pano's −y axis) wraps to
/// column 0, and v* = H (straight down) lands in row H − 1; Pathdreamer drops both into its pixel-(0,0) bucket.
#[derive(Debug, Clone)]
pub struct PixelLocator {
    size: PanoSize,
    /// (sin θ_k, cos θ_k) of the left border of column k, θ_k = 2πk/W − π, k = 0..=W.
    column_borders: Vec<[f64; 2]>,
    /// cos(πk/H) of the top border of row k, k = 0..=H.
    row_border_cos: Vec<f64>,
    /// Column guess per bin of the diamond angle p ∈ (0, 4].
    column_guess: Vec<u32>,
    /// Row guess per bin of cos ε ∈ [−1, 1].
    row_guess: Vec<u32>,
    /// Column k's two borders side by side, (sin, cos) of θ_k then of θ_{k+1}: one load in the batch path.
    column_pairs: Vec<[f64; 4]>,
    /// Row k's two borders side by side, cos(πk/H) then cos(π(k+1)/H).
    row_pairs: Vec<[f64; 2]>,
}

/// Guess-table bins per pixel: the guess is off by one column or row for about 1/32 of points.
const BINS_PER_PIXEL: usize = 32;

/// A point's target pixel and range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetPixel {
    /// Column.
    pub u: usize,
    /// Row.
    pub v: usize,
    /// Euclidean distance from the target camera (m).
    pub range_m: f64,
}

/// Monotone stand-in for the heading θ = atan2(x, y) ∈ (−π, π]: p ∈ (0, 4], one division, no trig.
#[inline(always)]
fn diamond_angle(x: f64, y: f64) -> f64 {
    let s = x / (x.abs() + y.abs());
    if y >= 0.0 {
        2.0 + s
    } else if x >= 0.0 {
        4.0 - s
    } else {
        -s
    }
}

/// Inverse of [`diamond_angle`]: the heading with diamond angle p.
fn heading_of_diamond(p: f64) -> f64 {
    let (x, y) = if (1.0..=3.0).contains(&p) {
        let s = p - 2.0;
        (s, 1.0 - s.abs())
    } else if p > 3.0 {
        let s = 4.0 - p;
        (s, -(1.0 - s))
    } else {
        let s = -p;
        (s, -(1.0 + s))
    };
    x.atan2(y)
}

impl PixelLocator {
    /// Border and guess tables for one panorama size.
    pub fn new(size: PanoSize) -> Self {
        let (w, h) = (size.width(), size.height());
        let pi = std::f64::consts::PI;
        let column_borders: Vec<[f64; 2]> = (0..=w)
            .map(|k| {
                let theta = 2.0 * pi * k as f64 / w as f64 - pi;
                [theta.sin(), theta.cos()]
            })
            .collect();
        let row_border_cos: Vec<f64> = (0..=h).map(|k| (pi * k as f64 / h as f64).cos()).collect();
        let column_bins = BINS_PER_PIXEL * w;
        let column_guess = (0..column_bins)
            .map(|i| {
                let p = 4.0 * (i as f64 + 0.5) / column_bins as f64;
                let u = ((heading_of_diamond(p) + pi) / (2.0 * pi) * w as f64) as usize;
                u.min(w - 1) as u32
            })
            .collect();
        let row_bins = BINS_PER_PIXEL * h;
        let row_guess = (0..row_bins)
            .map(|i| {
                let c = -1.0 + 2.0 * (i as f64 + 0.5) / row_bins as f64;
                let v = (c.acos() / pi * h as f64) as usize;
                v.min(h - 1) as u32
            })
            .collect();
        let column_pairs = column_borders.windows(2).map(|b| [b[0][0], b[0][1], b[1][0], b[1][1]]).collect();
        let row_pairs = row_border_cos.windows(2).map(|b| [b[0], b[1]]).collect();
        Self { size, column_borders, row_border_cos, column_guess, row_guess, column_pairs, row_pairs }
    }

    /// The panorama size these tables are for.
    pub fn size(&self) -> PanoSize {
        self.size
    }

    /// Pixel of a point given in the target pano frame; `None` for the camera centre.
    #[inline(always)]
    pub fn locate(&self, point_in_pano: &Point3<f64>) -> Option<TargetPixel> {
        let [x, y, z] = [point_in_pano.x, point_in_pano.y, point_in_pano.z];
        let range_m = (x * x + y * y + z * z).sqrt();
        if range_m.is_nan() || range_m <= 0.0 {
            return None;
        }
        Some(TargetPixel { u: self.column(x, y), v: self.row(z / range_m), range_m })
    }

    #[inline(always)]
    fn column(&self, x: f64, y: f64) -> usize {
        let w = self.size.width();
        if x == 0.0 && y == 0.0 {
            // Straight up or down: Pathdreamer's atan2(±0, ±0); keep its answer, including signed zeros.
            let h = 1.5 * std::f64::consts::PI - y.atan2(x);
            let u = (h / (2.0 * std::f64::consts::PI) * w as f64) as usize;
            return u % w;
        }
        let bins = self.column_guess.len();
        let bin = ((diamond_angle(x, y) * 0.25 * bins as f64) as usize).min(bins - 1);
        let mut u = self.column_guess[bin] as usize;
        // Heading ≥ θ_k ⇔ sin(θ − θ_k) ≥ 0 ⇔ x·cos θ_k − y·sin θ_k ≥ 0 (valid near the border).
        let at_or_after = |k: usize| {
            let [s, c] = self.column_borders[k];
            x * c - y * s >= 0.0
        };
        while u > 0 && !at_or_after(u) {
            u -= 1;
        }
        while u < w && at_or_after(u + 1) {
            u += 1;
        }
        // u = W only for heading exactly π, which is the left border of column 0.
        if u == w { 0 } else { u }
    }

    #[inline(always)]
    fn row(&self, cos_polar: f64) -> usize {
        let h = self.size.height();
        let bins = self.row_guess.len();
        let bin = (((cos_polar + 1.0) * 0.5 * bins as f64).max(0.0) as usize).min(bins - 1);
        let mut v = self.row_guess[bin] as usize;
        // ε ≥ ε_k ⇔ cos ε ≤ cos ε_k (cos is decreasing on [0, π]); the same cos ε = z/r Pathdreamer feeds acos.
        while v > 0 && cos_polar > self.row_border_cos[v] {
            v -= 1;
        }
        while v + 1 < h && cos_polar <= self.row_border_cos[v + 1] {
            v += 1;
        }
        v
    }
}

/// Points per [`PixelLocator::locate_batch`] call: its scratch arrays (≈ 90 B per point, 23 KB) stay in L1.
pub(crate) const LOCATE_BATCH: usize = 256;

/// Scratch of [`PixelLocator::locate_batch`] (structure of arrays, ≈ 90 B per point): made once per run of
/// batches, since zeroing it per batch would cost as much as the work.
#[derive(Debug, Clone)]
pub(crate) struct LocateScratch {
    qx: [f64; LOCATE_BATCH],
    qy: [f64; LOCATE_BATCH],
    cos_polar: [f64; LOCATE_BATCH],
    column_bin: [u32; LOCATE_BATCH],
    row_bin: [u32; LOCATE_BATCH],
    valid: [bool; LOCATE_BATCH],
    column: [u32; LOCATE_BATCH],
    row: [u32; LOCATE_BATCH],
    /// (sin, cos) of the guessed column's left and right borders, and cos of the guessed row's top and bottom.
    left_sin: [f64; LOCATE_BATCH],
    left_cos: [f64; LOCATE_BATCH],
    right_sin: [f64; LOCATE_BATCH],
    right_cos: [f64; LOCATE_BATCH],
    top: [f64; LOCATE_BATCH],
    bottom: [f64; LOCATE_BATCH],
    slow: [bool; LOCATE_BATCH],
}

impl Default for LocateScratch {
    fn default() -> Self {
        Self {
            qx: [0.0; LOCATE_BATCH],
            qy: [0.0; LOCATE_BATCH],
            cos_polar: [0.0; LOCATE_BATCH],
            column_bin: [0; LOCATE_BATCH],
            row_bin: [0; LOCATE_BATCH],
            valid: [false; LOCATE_BATCH],
            column: [0; LOCATE_BATCH],
            row: [0; LOCATE_BATCH],
            left_sin: [0.0; LOCATE_BATCH],
            left_cos: [0.0; LOCATE_BATCH],
            right_sin: [0.0; LOCATE_BATCH],
            right_cos: [0.0; LOCATE_BATCH],
            top: [0.0; LOCATE_BATCH],
            bottom: [0.0; LOCATE_BATCH],
            slow: [false; LOCATE_BATCH],
        }
    }
}

/// World → target pano, `q = R_z(ψ)·(p − t)`, as the splat's fast path applies it.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PanoFromWorld {
    pub(crate) cos_psi: f64,
    pub(crate) sin_psi: f64,
    pub(crate) t: Point3<f64>,
}

impl PanoFromWorld {
    pub(crate) fn new(pose: &PanoPose) -> Self {
        let (cos_psi, sin_psi) = pose.heading_cos_sin();
        Self { cos_psi, sin_psi, t: pose.position }
    }

    /// The same operations, in the same order, as the scalar splat path (results are bit-identical).
    #[inline(always)]
    pub(crate) fn apply(&self, p: &Point3<f64>) -> [f64; 3] {
        let (dx, dy) = (p.x - self.t.x, p.y - self.t.y);
        [self.cos_psi * dx - self.sin_psi * dy, self.sin_psi * dx + self.cos_psi * dy, p.z - self.t.z]
    }
}

impl PixelLocator {
    /// Batch form of [`Self::locate`] fused with the world → pano transform, for up to [`LOCATE_BATCH`] points:
    /// `pixels[i] = v·W + u` and `ranges[i]` = range of point i, or `pixels[i] = none` where the point cannot
    /// write (class 0, or range not in (0, `max_range`)).
    ///
    /// Bit-identical to [`Self::locate`]: the same guess tables and border tests, split into branch-free loops
    /// that the compiler vectorises (inside a `pulp` dispatch, with AVX2 / AVX-512). A guess that the two
    /// border tests do not confirm at once (about 1 point in 65 in the benchmark scene) is finished by the
    /// scalar loops of [`Self::locate`] from the same guess, so both paths reach the same pixel.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    // The negated comparisons are the exit conditions of `column`'s and `row`'s loops, NaN behaviour included.
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    pub(crate) fn locate_batch(
        &self,
        to_pano: &PanoFromWorld,
        max_range: f64,
        none: u32,
        points: &[Point3<f64>],
        classes: &[u8],
        pixels: &mut [u32],
        ranges: &mut [f64],
        scratch: &mut LocateScratch,
    ) {
        let n = points.len().min(LOCATE_BATCH).min(classes.len()).min(pixels.len()).min(ranges.len());
        let (points, classes) = (&points[..n], &classes[..n]);
        let (pixels, ranges) = (&mut pixels[..n], &mut ranges[..n]);
        let (w, h) = (self.size.width(), self.size.height());
        let (column_bins, row_bins) = (self.column_guess.len(), self.row_guess.len());
        // (Never true for tables made by `new`; stating it lets the compiler drop the bounds checks below.)
        if n == 0
            || w == 0
            || h == 0
            || self.column_pairs.len() != w
            || self.row_pairs.len() != h
            || column_bins == 0
            || row_bins == 0
        {
            return;
        }
        // Fixed-length views let the compiler drop the bounds checks of the table loads below.
        let (column_guess, row_guess) = (&self.column_guess[..column_bins], &self.row_guess[..row_bins]);
        let (column_pairs, row_pairs) = (&self.column_pairs[..w], &self.row_pairs[..h]);
        let LocateScratch {
            qx,
            qy,
            cos_polar,
            column_bin,
            row_bin,
            valid,
            column,
            row,
            left_sin,
            left_cos,
            right_sin,
            right_cos,
            top,
            bottom,
            slow,
        } = scratch;
        // Pass 1, arithmetic only: transform, range, cos ε and the two guess-table bins (as `locate`). The bin is
        // clamped in f64 and truncated with the 2^52 trick, which vectorises where a saturating cast does not; it
        // equals `locate`'s `(b as usize).min(bins − 1)` for every b ≥ 0 that is not NaN. A NaN bin only occurs
        // for (x, y) = (0, 0), which the slow path recomputes, or for points that cannot write.
        let (column_scale, row_scale) = (column_bins as f64, row_bins as f64);
        let (last_column_bin, last_row_bin) = ((column_bins - 1) as f64, (row_bins - 1) as f64);
        for i in 0..n {
            let [x, y, z] = to_pano.apply(&points[i]);
            let r = (x * x + y * y + z * z).sqrt();
            let c = z / r;
            let p = diamond_angle_branchless(x, y);
            column_bin[i] = truncate_small((p * 0.25 * column_scale).min(last_column_bin));
            row_bin[i] = truncate_small(((c + 1.0) * 0.5 * row_scale).max(0.0).min(last_row_bin));
            qx[i] = x;
            qy[i] = y;
            cos_polar[i] = c;
            ranges[i] = r;
            // `r > 0` also rejects NaN; `locate` returns None there and the splat drops r ≥ max_range.
            valid[i] = (classes[i] != 0) & (r > 0.0) & (r < max_range);
        }
        // Pass 2, table loads only (the compiler does not vectorise gathers here): the guesses and their borders.
        for i in 0..n {
            let u = (column_guess[(column_bin[i] as usize).min(column_bins - 1)] as usize).min(w - 1);
            let [s0, c0, s1, c1] = column_pairs[u];
            let v = (row_guess[(row_bin[i] as usize).min(row_bins - 1)] as usize).min(h - 1);
            column[i] = u as u32;
            row[i] = v as u32;
            (left_sin[i], left_cos[i], right_sin[i], right_cos[i]) = (s0, c0, s1, c1);
            [top[i], bottom[i]] = row_pairs[v];
        }
        // Pass 3, arithmetic again (vectorised): the two border tests per axis that confirm the guesses.
        let (w32, h32) = (w as u32, h as u32);
        for i in 0..n {
            let (x, y, c) = (qx[i], qy[i], cos_polar[i]);
            let (u, v) = (column[i], row[i]);
            let (s0, c0, s1, c1) = (left_sin[i], left_cos[i], right_sin[i], right_cos[i]);
            // As `column`: at or after border u, and not at or after border u + 1; (0, 0) takes the slow path.
            let column_ok =
                ((u == 0) | (x * c0 - y * s0 >= 0.0)) & !(x * c1 - y * s1 >= 0.0) & !((x == 0.0) & (y == 0.0));
            // As `row`: not above border v, and not at or below border v + 1.
            let row_ok = ((v == 0) | !(c > top[i])) & ((v + 1 >= h32) | !(c <= bottom[i]));
            slow[i] = valid[i] & !(column_ok & row_ok);
            pixels[i] = if valid[i] { v * w32 + u } else { none };
        }
        // Pass 4: finish the unconfirmed guesses (about 1 point in 65) with the scalar loops.
        for i in 0..n {
            if slow[i] {
                pixels[i] = (self.row(cos_polar[i]) * w + self.column(qx[i], qy[i])) as u32;
            }
        }
    }
}

/// `b as u32` for 0 ≤ b < 2^32 (not NaN): b's floor is an integer below 2^52, so adding 2^52 is exact and leaves
/// it in the low mantissa bits.
#[inline(always)]
fn truncate_small(b: f64) -> u32 {
    (b.floor() + 4_503_599_627_370_496.0).to_bits() as u32
}

/// [`diamond_angle`] with selects instead of branches (the same value for every input, NaN included).
#[inline(always)]
fn diamond_angle_branchless(x: f64, y: f64) -> f64 {
    let s = x / (x.abs() + y.abs());
    let negative_y = if x >= 0.0 { 4.0 - s } else { -s };
    if y >= 0.0 { 2.0 + s } else { negative_y }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn diamond_angle_is_monotone_and_inverts() {
        let mut last = 0.0;
        for i in 1..=10_000 {
            let theta = -std::f64::consts::PI + 2.0 * std::f64::consts::PI * i as f64 / 10_000.0;
            let p = diamond_angle(theta.sin() * 2.5, theta.cos() * 2.5);
            assert!(p > last && p <= 4.0, "not increasing at θ = {theta}: {p} after {last}");
            last = p;
            let back = heading_of_diamond(p);
            let wrapped = (back - theta + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI);
            assert!((wrapped - std::f64::consts::PI).abs() < 1e-12, "θ = {theta}, back {back}");
        }
    }

    #[test]
    fn size_rejects_zero_and_huge() {
        assert!(PanoSize::new(0).is_err());
        assert!(PanoSize::new(1 << 16).is_err());
        assert_eq!(PanoSize::new(256).map(|s| s.width()).ok(), Some(512));
    }
}

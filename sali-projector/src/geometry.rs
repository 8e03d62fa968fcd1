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
    /// Scales and margins of the batch path.
    fast: FastLocate,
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
        Self { size, column_borders, row_border_cos, column_guess, row_guess, fast: FastLocate::new(size) }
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

/// Points per [`PixelLocator::locate_batch`] call: its scratch arrays (18 B per point, 9 KB) stay in L1.
pub(crate) const LOCATE_BATCH: usize = 512;

/// Scratch of [`PixelLocator::locate_batch`] (structure of arrays): made once per run of batches, since zeroing
/// it per batch would cost as much as the work.
#[derive(Debug, Clone)]
pub(crate) struct LocateScratch {
    /// The point in the target pano frame in f32, and its squared horizontal distance (pass 2 hands it to the
    /// scalar loops where it is at or below [`MIN_HORIZONTAL2`]).
    x32: [f32; LOCATE_BATCH],
    y32: [f32; LOCATE_BATCH],
    z32: [f32; LOCATE_BATCH],
    rho2_32: [f32; LOCATE_BATCH],
    /// Whether each point can write (a class, and a range in (0, max_range)).
    valid: [bool; LOCATE_BATCH],
    slow: [bool; LOCATE_BATCH],
}

impl Default for LocateScratch {
    fn default() -> Self {
        let f32s = [0.0; LOCATE_BATCH];
        Self {
            x32: f32s,
            y32: f32s,
            z32: f32s,
            rho2_32: f32s,
            valid: [false; LOCATE_BATCH],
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
    /// Batch form of [`Self::locate`] fused with the world → pano transform, for up to [`LOCATE_BATCH`] points
    /// `point_in_world(i)` (with their classes; a clouds' stored points or a frame's pixels unprojected on the
    /// fly): `pixels[i] = v·W + u` and `ranges[i]` = range of point i rounded to f32 (the z-buffer's
    /// precision), or `pixels[i] = none` where the point cannot write (class 0, or range not in (0, `max_range`)).
    ///
    /// Bit-identical to [`Self::locate`]: the range is the same f64 expression (then rounded), validity is
    /// decided on it, and the pixel is `locate`'s. The pixel comes from an f32
    /// `atan2` approximation ([`heading_coordinate`], [`polar_coordinate`]) with a proven error bound: where
    /// the continuous pixel coordinate is farther than that bound from a pixel border, the exact border tests
    /// of `locate` cannot disagree with it, so the truncated approximation *is* `locate`'s pixel. The other
    /// points, the few within the bound of a border (a share that grows with the width), go through `locate`'s
    /// scalar loops.
    /// Every step is branch-free arithmetic that the compiler vectorises inside a `pulp` dispatch; no table
    /// is read per point.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn locate_batch(
        &self,
        to_pano: &PanoFromWorld,
        max_range: f64,
        none: u32,
        point_in_world: impl Fn(usize) -> (Point3<f64>, u8),
        pixels: &mut [u32],
        ranges: &mut [f32],
        scratch: &mut LocateScratch,
    ) {
        let n = pixels.len().min(LOCATE_BATCH).min(ranges.len());
        let (pixels, ranges) = (&mut pixels[..n], &mut ranges[..n]);
        let LocateScratch { x32, y32, z32, rho2_32, valid, slow } = scratch;
        let (w, h) = (self.size.width(), self.size.height());
        // Copied into locals: read through `self`, LLVM reloads them (even by a gather) after every store.
        let FastLocate { column_scale, column_offset, row_scale, column_margin, row_margin, width } = self.fast;
        // Pass 1, f64: the transform and range exactly as `locate`, and the f32 inputs of pass 2.
        for i in 0..n {
            let (point, point_class) = point_in_world(i);
            let [x, y, z] = to_pano.apply(&point);
            // The same expression as `locate`'s range, `(x·x + y·y) + z·z`, so the same bits.
            let horizontal2 = x * x + y * y;
            let r = (horizontal2 + z * z).sqrt();
            ranges[i] = r as f32;
            // `r > 0` also rejects NaN; `locate` returns None there and the splat drops r ≥ max_range.
            valid[i] = (point_class != 0) & (r > 0.0) & (r < max_range);
            (x32[i], y32[i], z32[i], rho2_32[i]) = (x as f32, y as f32, z as f32, horizontal2 as f32);
        }
        // Pass 2, f32 (twice the lanes): the continuous pixel, whether it is certain, and the integer pixel.
        for i in 0..n {
            let u_star = heading_coordinate(x32[i], y32[i]).mul_add(column_scale, column_offset);
            let v_star = polar_coordinate(rho2_32[i].sqrt(), z32[i]) * row_scale;
            let (u_floor, v_floor) = (u_star.floor(), v_star.floor());
            let (du, dv) = (u_star - u_floor, v_star - v_floor);
            // Certain only clear of both borders on each axis (NaN fails every comparison, so is not certain).
            let certain = (du >= column_margin)
                & (du <= 1.0 - column_margin)
                & (dv >= row_margin)
                & (dv <= 1.0 - row_margin)
                & (rho2_32[i] > MIN_HORIZONTAL2);
            // A certain point's floors are in [0, W − 1] and [0, H − 1] (its exact coordinates are in [0, W)
            // and [0, H)), so no clamp is needed; the others' pixels are recomputed below.
            let (u, v) = (small_index(u_floor), small_index(v_floor));
            pixels[i] = if valid[i] { v.wrapping_mul(width).wrapping_add(u) } else { none };
            slow[i] = valid[i] & !certain;
        }
        // The uncertain points: `locate`'s own loops (cos ε = z/r as there), on the point recomputed (the same
        // bits; cheaper than keeping every point's f64 coordinates for the few that need them).
        const GROUP: usize = 16;
        for (g, group) in slow[..n].chunks(GROUP).enumerate() {
            // Most groups have no uncertain point; testing a group at once is one vector compare.
            if !group.iter().fold(false, |any, &s| any | s) {
                continue;
            }
            for (k, _) in group.iter().enumerate().filter(|(_, s)| **s) {
                let i = g * GROUP + k;
                let [x, y, z] = to_pano.apply(&point_in_world(i).0);
                // An uncertain point is valid, so its range is positive and `locate` finds it a pixel.
                pixels[i] = match self.locate(&Point3::new(x, y, z)) {
                    Some(TargetPixel { u, v, .. }) => (v * w + u) as u32,
                    None => none,
                };
            }
        }
        debug_assert!(pixels.iter().all(|&p| p == none || (p as usize) < w * h));
    }
}

/// Constants of [`PixelLocator::locate_batch`]'s f32 path for one panorama size.
#[derive(Debug, Clone, Copy)]
struct FastLocate {
    /// u* = θ·W/2π + W/2 for heading θ = atan2(x, y).
    column_scale: f32,
    column_offset: f32,
    /// v* = ε·H/π for polar angle ε.
    row_scale: f32,
    /// A coordinate whose fractional part is within this of 0 or 1 may be in the neighbouring pixel.
    column_margin: f32,
    row_margin: f32,
    width: u32,
}

impl FastLocate {
    fn new(size: PanoSize) -> Self {
        let (w, h) = (size.width() as f64, size.height() as f64);
        // |u*_f32 − u*| ≤ E·W/2π + W·2^-23: the angle's error, then the rounding of one product and one sum of
        // magnitude ≤ W (and of the f32 scale). Twice that, so that the exact f64 border tests of `locate` (whose
        // own rounding is ~1e-16 rad) are on the same side.
        let margin = |pixels_per_rad: f64, extent: f64| {
            (2.0 * (ANGLE_ERROR_RAD * pixels_per_rad + extent * f64::from(f32::EPSILON))) as f32
        };
        Self {
            column_scale: (w / (2.0 * std::f64::consts::PI)) as f32,
            column_offset: (w / 2.0) as f32,
            row_scale: (h / std::f64::consts::PI) as f32,
            column_margin: margin(w / (2.0 * std::f64::consts::PI), w),
            row_margin: margin(h / std::f64::consts::PI, h),
            width: size.width() as u32,
        }
    }
}

/// At or below this squared horizontal distance (m², in f32) the f32 path hands over to the scalar loops: f32
/// keeps its relative precision only for normal values, and above it ρ² is normal, and so is the larger of |x|
/// and |y| (≥ ρ/√2 ≥ 7e-16 m); the smaller, or z, may be subnormal, but then its absolute error (≤ 2^-150)
/// moves the angle by nothing measurable. Straight up or down, (0, 0), has no heading.
const MIN_HORIZONTAL2: f32 = 1e-30;

/// Bound on |[`heading_coordinate`] − atan2(x, y)| and |[`polar_coordinate`] − atan2(ρ, z)| (rad) for f64 inputs
/// rounded to f32: 2^-24 (6e-8) from rounding the inputs, 2^-24 from the ratio's division, 2.6e-7 of the
/// polynomial, the f32 constants π and π/2 (≤ 9e-8) and the roundings of `π − a` and `π/2 − a` (≤ 1.2e-7
/// each), about 7e-7 in all; `angle_error_is_bounded` measures 5.4e-7.
const ANGLE_ERROR_RAD: f64 = 1.5e-6;

/// Odd minimax polynomial for atan on [0, 1]: |error| ≤ 2.6e-7 rad with these f32 coefficients.
const ATAN_COEFFICIENTS: [f32; 7] =
    [0.999_996_1, -0.333_173_7, 0.198_078_16, -0.132_333_43, 0.079_623_684, -0.033_604_23, 0.006_811_797];

/// atan(t) for t ∈ [0, 1], Horner with fused multiply-adds (one rounding per step, fewer instructions).
#[inline(always)]
fn atan_unit(t: f32) -> f32 {
    let t2 = t * t;
    let [c0, c1, c2, c3, c4, c5, c6] = ATAN_COEFFICIENTS;
    let p = t2.mul_add(c6, c5).mul_add(t2, c4).mul_add(t2, c3).mul_add(t2, c2).mul_add(t2, c1).mul_add(t2, c0);
    t * p
}

/// atan2(across, along) ∈ [0, π/2] for across, along ≥ 0 (NaN for (0, 0)); selects, not branches.
#[inline(always)]
fn first_quadrant_angle(across: f32, along: f32) -> f32 {
    // Plain comparisons rather than `f32::min`/`max`, whose NaN rules cost three instructions each: NaN only
    // reaches here for points that are not valid or not certain anyway. Two selects rather than one select
    // of the pair, which LLVM turns into both divisions.
    let smaller = if across < along { across } else { along };
    let larger = if across < along { along } else { across };
    let a = atan_unit(smaller / larger);
    if across > along { std::f32::consts::FRAC_PI_2 - a } else { a }
}

/// Heading θ = atan2(x, y) ∈ [−π, π] of a pano-frame point, approximately (see [`ANGLE_ERROR_RAD`]).
#[inline(always)]
fn heading_coordinate(x: f32, y: f32) -> f32 {
    let a = first_quadrant_angle(x.abs(), y.abs());
    let a = if y < 0.0 { std::f32::consts::PI - a } else { a };
    // a ≥ 0; its sign is x's (x = −0 gives −a: the same direction, or heading −π, which no test accepts).
    a.copysign(x)
}

/// Polar angle ε = atan2(ρ, z) ∈ [0, π] from the zenith, ρ ≥ 0 the horizontal distance, approximately.
#[inline(always)]
fn polar_coordinate(rho: f32, z: f32) -> f32 {
    let a = first_quadrant_angle(rho, z.abs());
    if z < 0.0 { std::f32::consts::PI - a } else { a }
}

/// The integer of an integer-valued `b` in [0, 2^23) (2^23 leaves it in the low mantissa bits). Anything
/// else gives a meaningless value, for points that are not certain and get their pixel from the scalar loops.
#[inline(always)]
fn small_index(b: f32) -> u32 {
    (b + 8_388_608.0).to_bits() & 0x7F_FFFF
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

    /// The f32 angles against f64 `atan2` on 4M directions (every octant, ratios near 0 and 1, magnitudes from
    /// 1e-12 to 10 m): the worst error must leave [`ANGLE_ERROR_RAD`] a factor-2 reserve.
    #[test]
    fn angle_error_is_bounded() {
        let mut state = 0x5A11_A7A2_u64;
        let mut uniform = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let (mut worst_heading, mut worst_polar) = (0.0f64, 0.0f64);
        for i in 0..4_000_000 {
            let angle = match i % 4 {
                // Uniform, then near the octant borders where the ratio is ~1, then near the axes (ratio ~0).
                0 | 1 => uniform() * 2.0 * std::f64::consts::PI - std::f64::consts::PI,
                2 => (i % 8) as f64 * std::f64::consts::FRAC_PI_4 + (uniform() - 0.5) * 1e-3,
                _ => (i % 8) as f64 * std::f64::consts::FRAC_PI_2 + (uniform() - 0.5) * 1e-6,
            };
            let magnitude = 10f64.powf(-12.0 + 13.0 * uniform());
            let (a, b) = (magnitude * angle.sin(), magnitude * angle.cos());
            let heading = f64::from(heading_coordinate(a as f32, b as f32));
            let exact = a.atan2(b);
            // ±π are the same direction.
            let d = (heading - exact).abs();
            worst_heading = worst_heading.max(d.min((d - 2.0 * std::f64::consts::PI).abs()));
            let (rho, z) = (a.abs(), b);
            let polar = f64::from(polar_coordinate(rho as f32, z as f32));
            worst_polar = worst_polar.max((polar - rho.atan2(z)).abs());
        }
        println!("worst angle error: heading {worst_heading:.3e} rad, polar {worst_polar:.3e} rad");
        assert!(worst_heading <= ANGLE_ERROR_RAD / 2.0, "heading error {worst_heading:e}");
        assert!(worst_polar <= ANGLE_ERROR_RAD / 2.0, "polar error {worst_polar:e}");
    }

    #[test]
    fn size_rejects_zero_and_huge() {
        assert!(PanoSize::new(0).is_err());
        assert!(PanoSize::new(1 << 16).is_err());
        assert_eq!(PanoSize::new(256).map(|s| s.width()).ok(), Some(512));
    }
}

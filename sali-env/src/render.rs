//! Ray casting of houses: equirectangular panoramas and the 36 discrete (DUET) views, each with RGB (procedural
//! texture and simple shading), Euclidean depth, mpcat40 semantics and instance ids from the same rays.
//!
//! Conventions (DESIGN.md §3): world frame z up; heading θ from +y turning right; a panorama of H rows × 2H columns
//! has pixel-centre heading `θ(u) = 2π(u+½)/W − π` and polar angle `ε(v) = π(v+½)/H` (row 0 looks up), so the
//! centre column looks along +y. Depth is the ray length in metres (0 = no return). Views are pinhole cameras with a
//! vertical field of view (60° as the Matterport simulator), index `12·e + h` for elevation
//! `e ∈ {−30°, 0°, +30°}` and heading `30°·h`.
//!
//! Speed: the floor and ceiling are planes solved in closed form, and every other solid is found by walking a
//! 2-D grid of 0.5 m cells along the ray (a DDA), stopping at the first cell that ends beyond the nearest hit.

use rayon::prelude::*;

use crate::error::{EnvError, Result};
use crate::house::{House, Shape};
use crate::priors::RoomType;
use crate::semantics::{class, class_colour};

/// Grid cell size, metres.
const CELL: f32 = 0.5;
/// Rays stop after this length (houses are smaller).
const MAX_RANGE: f32 = 40.0;

/// One rendered image (a panorama or a view): row-major, `rgb` interleaved.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Rows.
    pub height: usize,
    /// Columns.
    pub width: usize,
    /// `height · width · 3` bytes.
    pub rgb: Vec<u8>,
    /// Ray length in metres per pixel, 0 where nothing was hit.
    pub depth: Vec<f32>,
    /// mpcat40 id per pixel.
    pub semantic: Vec<u8>,
    /// Instance id per pixel (0 = walls, floor, ceiling).
    pub instance: Vec<u32>,
}

impl Frame {
    fn from_samples(height: usize, width: usize, samples: Vec<Sample>) -> Self {
        let mut frame = Frame {
            height,
            width,
            rgb: Vec::with_capacity(samples.len() * 3),
            depth: Vec::with_capacity(samples.len()),
            semantic: Vec::with_capacity(samples.len()),
            instance: Vec::with_capacity(samples.len()),
        };
        for s in samples {
            frame.rgb.extend_from_slice(&s.rgb);
            frame.depth.push(s.depth);
            frame.semantic.push(s.semantic);
            frame.instance.push(s.instance);
        }
        frame
    }

    /// Linear index of pixel (row, column).
    pub fn index(&self, row: usize, col: usize) -> usize {
        row * self.width + col
    }
}

/// Resolution of a panorama.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PanoramaConfig {
    /// Rows; the width is twice this.
    pub height: usize,
}

impl Default for PanoramaConfig {
    fn default() -> Self {
        Self { height: 256 }
    }
}

/// Resolution and field of view of the discrete views.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewConfig {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Vertical field of view in degrees.
    pub vfov_degrees: f64,
}

impl Default for ViewConfig {
    /// 160 × 120 (the 640 × 480 Matterport frame at a quarter of the size), 60° vertical field of view.
    fn default() -> Self {
        Self { width: 160, height: 120, vfov_degrees: 60.0 }
    }
}

/// Number of discrete views.
pub const NUM_VIEWS: usize = 36;

/// Heading and elevation (radians) of discrete view `index` (`12·e + h`).
pub fn view_angles(index: usize) -> (f64, f64) {
    let heading = (index % 12) as f64 * 30f64.to_radians();
    let elevation = ((index / 12) as f64 - 1.0) * 30f64.to_radians();
    (heading, elevation)
}

/// The discrete view whose direction is nearest to (heading, elevation): nearest 30° heading step and nearest of
/// the three elevations.
pub fn nearest_view(heading: f64, elevation: f64) -> usize {
    let step = 30f64.to_radians();
    let h = ((heading.rem_euclid(std::f64::consts::TAU) / step).round() as usize) % 12;
    let e = ((elevation / step).round().clamp(-1.0, 1.0) + 1.0) as usize;
    12 * e + h
}

/// Unit direction of (heading, elevation) in the world frame.
pub fn direction(heading: f64, elevation: f64) -> [f64; 3] {
    [elevation.cos() * heading.sin(), elevation.cos() * heading.cos(), elevation.sin()]
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Texture {
    Wall,
    Ceiling,
    Planks,
    Tiles,
    Grain,
    Fabric,
    Glass,
}

#[derive(Debug, Clone, Copy)]
enum Solid {
    Box { min: [f32; 3], max: [f32; 3] },
    Cylinder { center: [f32; 2], radius: f32, z: [f32; 2] },
}

#[derive(Debug, Clone, Copy)]
struct Prim {
    solid: Solid,
    instance: u32,
    category: u8,
    albedo: [f32; 3],
    texture: Texture,
}

/// A solid met by a panorama column's horizontal ray: horizontal distances of entry and exit, its height range,
/// and the 2-D normal of the entry face (zero when the camera stands inside the footprint).
#[derive(Debug, Clone, Copy)]
struct Span {
    enter: f32,
    exit: f32,
    prim: u32,
    normal: [f32; 2],
    z: [f32; 2],
}

/// What one ray returns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Ray length to the hit, metres (0 = no hit).
    pub depth: f32,
    /// mpcat40 id.
    pub semantic: u8,
    /// Instance id.
    pub instance: u32,
    /// Shaded colour.
    pub rgb: [u8; 3],
}

/// A house prepared for ray casting.
#[derive(Debug, Clone)]
pub struct Scene {
    prims: Vec<Prim>,
    /// Grid origin (x, y) and size.
    origin: [f32; 2],
    nx: usize,
    ny: usize,
    /// CSR lists of primitive indices per cell.
    cell_start: Vec<u32>,
    cell_prims: Vec<u32>,
    /// Room index per cell (cell centre), `u8::MAX` outside.
    cell_room: Vec<u8>,
    rooms: Vec<RoomType>,
    ceiling: f32,
}

fn hash(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^ (x >> 16)
}

fn hash2(i: i32, j: i32, seed: u32) -> f32 {
    let h = hash((i as u32).wrapping_mul(0x9e37_79b9) ^ (j as u32).wrapping_mul(0x85eb_ca6b) ^ seed);
    (h >> 8) as f32 / (1u32 << 24) as f32
}

/// 2-D value noise in [0, 1).
/// `floor` without a libm call (baseline x86-64 has no rounding instruction).
fn fast_floor(x: f32) -> f32 {
    let t = x as i32 as f32;
    if t > x { t - 1.0 } else { t }
}

/// Cell noise in [0, 1): one hash per unit cell, blended with the next cell along x so it is not blocky in that
/// direction (two hashes; full bilinear value noise cost a third of the frame time).
fn noise(x: f32, y: f32, seed: u32) -> f32 {
    let (xf, yf) = (fast_floor(x), fast_floor(y));
    let (i, j) = (xf as i32, yf as i32);
    let fx = x - xf;
    let a = hash2(i, j, seed);
    let b = hash2(i + 1, j, seed);
    a + (b - a) * fx
}

fn to_f32_3(v: [f64; 3]) -> [f32; 3] {
    [v[0] as f32, v[1] as f32, v[2] as f32]
}

fn albedo_of(category: u8, instance: u32) -> [f32; 3] {
    let base = class_colour(category);
    // Instances of one class differ a little in tint, as real furniture does.
    let jitter = 0.88 + 0.24 * hash2(instance as i32, 17, 3);
    base.map(|c| (f32::from(c) / 255.0 * jitter).min(1.0))
}

fn texture_of(name: &str, category: u8) -> Texture {
    match (name, category) {
        (_, class::WINDOW) => Texture::Glass,
        (_, class::DOOR) => Texture::Grain,
        ("sofa" | "bed" | "armchair" | "clothes" | "towel", _) => Texture::Fabric,
        (
            "dining table" | "coffee table" | "desk" | "wardrobe" | "dresser" | "nightstand" | "bookshelf" | "shelf"
            | "cabinet" | "bench" | "chair" | "stool",
            _,
        ) => Texture::Grain,
        _ => Texture::Fabric,
    }
}

impl Scene {
    /// Prepare `house` for rendering.
    pub fn new(house: &House) -> Scene {
        let mut prims = Vec::new();
        let push = |prims: &mut Vec<Prim>, shape: &Shape, instance: u32, category: u8, texture: Texture| {
            let solid = match *shape {
                Shape::Box { min, max } => Solid::Box { min: to_f32_3(min), max: to_f32_3(max) },
                Shape::Cylinder { center, radius, z } => Solid::Cylinder {
                    center: [center[0] as f32, center[1] as f32],
                    radius: radius as f32,
                    z: [z[0] as f32, z[1] as f32],
                },
            };
            prims.push(Prim { solid, instance, category, albedo: albedo_of(category, instance), texture });
        };
        for wall in house.walls() {
            push(&mut prims, &wall.shape, 0, class::WALL, Texture::Wall);
        }
        for obj in &house.objects {
            let texture = texture_of(&obj.name, obj.category);
            for shape in &obj.shapes {
                push(&mut prims, shape, obj.instance, obj.category, texture);
            }
        }
        let margin = house.wall_thickness as f32 + CELL;
        let origin = [house.bounds.min[0] as f32 - margin, house.bounds.min[1] as f32 - margin];
        let nx = ((house.bounds.width() as f32 + 2.0 * margin) / CELL).ceil() as usize;
        let ny = ((house.bounds.depth() as f32 + 2.0 * margin) / CELL).ceil() as usize;
        let mut lists: Vec<Vec<u32>> = vec![Vec::new(); nx * ny];
        for (p, prim) in prims.iter().enumerate() {
            let (lo, hi) = match prim.solid {
                Solid::Box { min, max } => ([min[0], min[1]], [max[0], max[1]]),
                Solid::Cylinder { center, radius, .. } => {
                    ([center[0] - radius, center[1] - radius], [center[0] + radius, center[1] + radius])
                }
            };
            let cx = |x: f32| (((x - origin[0]) / CELL).floor().max(0.0) as usize).min(nx - 1);
            let cy = |y: f32| (((y - origin[1]) / CELL).floor().max(0.0) as usize).min(ny - 1);
            for j in cy(lo[1] - 1e-3)..=cy(hi[1] + 1e-3) {
                for i in cx(lo[0] - 1e-3)..=cx(hi[0] + 1e-3) {
                    lists[j * nx + i].push(p as u32);
                }
            }
        }
        let mut cell_start = Vec::with_capacity(nx * ny + 1);
        let mut cell_prims = Vec::new();
        for list in &lists {
            cell_start.push(cell_prims.len() as u32);
            cell_prims.extend_from_slice(list);
        }
        cell_start.push(cell_prims.len() as u32);
        let mut cell_room = vec![u8::MAX; nx * ny];
        for j in 0..ny {
            for i in 0..nx {
                let c =
                    [f64::from(origin[0] + (i as f32 + 0.5) * CELL), f64::from(origin[1] + (j as f32 + 0.5) * CELL)];
                if let Some(room) = house.room_at(c) {
                    cell_room[j * nx + i] = room.id as u8;
                }
            }
        }
        Scene {
            prims,
            origin,
            nx,
            ny,
            cell_start,
            cell_prims,
            cell_room,
            rooms: house.rooms.iter().map(|r| r.room_type).collect(),
            ceiling: house.ceiling_height as f32,
        }
    }

    fn room_at(&self, x: f32, y: f32) -> Option<u8> {
        let i = fast_floor((x - self.origin[0]) / CELL);
        let j = fast_floor((y - self.origin[1]) / CELL);
        if i < 0.0 || j < 0.0 || i as usize >= self.nx || j as usize >= self.ny {
            return None;
        }
        let r = self.cell_room[j as usize * self.nx + i as usize];
        (r != u8::MAX).then_some(r)
    }

    /// Nearest hit of a primitive: (t, normal).
    fn hit_prim(prim: &Prim, o: [f32; 3], d: [f32; 3], inv: [f32; 3], t_best: f32) -> Option<(f32, [f32; 3])> {
        match prim.solid {
            Solid::Box { min, max } => {
                let mut t0 = 0.0f32;
                let mut t1 = t_best;
                let mut axis = 3usize;
                for a in 0..3 {
                    let (mut lo, mut hi) = ((min[a] - o[a]) * inv[a], (max[a] - o[a]) * inv[a]);
                    if lo > hi {
                        std::mem::swap(&mut lo, &mut hi);
                    }
                    // NaN (a ray in the slab plane) compares false and keeps the interval.
                    if lo > t0 {
                        t0 = lo;
                        axis = a;
                    }
                    if hi < t1 {
                        t1 = hi;
                    }
                    if t0 > t1 {
                        return None;
                    }
                }
                if axis == 3 {
                    return None; // The origin is inside the box.
                }
                let mut n = [0.0; 3];
                n[axis] = if d[axis] > 0.0 { -1.0 } else { 1.0 };
                Some((t0, n))
            }
            Solid::Cylinder { center, radius, z } => {
                let (ox, oy) = (o[0] - center[0], o[1] - center[1]);
                let a = d[0] * d[0] + d[1] * d[1];
                let mut best: Option<(f32, [f32; 3])> = None;
                if a > 1e-12 {
                    let b = ox * d[0] + oy * d[1];
                    let c = ox * ox + oy * oy - radius * radius;
                    let disc = b * b - a * c;
                    if disc >= 0.0 && c > 0.0 {
                        let t = (-b - disc.sqrt()) / a;
                        let hz = o[2] + t * d[2];
                        if t > 0.0 && t < t_best && hz >= z[0] && hz <= z[1] {
                            let (nx, ny) = ((ox + t * d[0]) / radius, (oy + t * d[1]) / radius);
                            best = Some((t, [nx, ny, 0.0]));
                        }
                    }
                }
                // Top cap, seen from above.
                if d[2] < 0.0 && o[2] > z[1] {
                    let t = (z[1] - o[2]) * inv[2];
                    let (hx, hy) = (ox + t * d[0], oy + t * d[1]);
                    if t < best.map_or(t_best, |b| b.0) && hx * hx + hy * hy <= radius * radius {
                        best = Some((t, [0.0, 0.0, 1.0]));
                    }
                }
                best
            }
        }
    }

    /// Cast one ray from `origin` along the unit vector `dir` (world frame).
    pub fn trace(&self, origin: [f32; 3], dir: [f32; 3]) -> Sample {
        let (best_t, best, t_plane) = self.nearest(origin, dir, f32::INFINITY);
        self.finish(origin, dir, best_t, best, t_plane)
    }

    /// The instance id [`Self::trace`] returns for this ray when its hit is nearer than `max_t`; otherwise 0 or an
    /// instance whose hit lies at `max_t` or beyond. Skips shading and stops the grid walk at `max_t`.
    pub fn trace_instance(&self, origin: [f32; 3], dir: [f32; 3], max_t: f32) -> u32 {
        match self.nearest(origin, dir, max_t) {
            (_, Some((p, _)), _) => self.prims[p].instance,
            _ => 0,
        }
    }

    /// The nearest solid hit along a ray before `max_t` (also before the floor/ceiling plane and `MAX_RANGE`):
    /// (ray length, primitive and normal, ray length to the floor/ceiling plane). Every hit nearer than `max_t` is
    /// found exactly as with `max_t = ∞` (same tests in the same order), so a shorter limit only drops far hits.
    fn nearest(&self, origin: [f32; 3], dir: [f32; 3], max_t: f32) -> (f32, Option<(usize, [f32; 3])>, f32) {
        let inv = dir.map(|v| 1.0 / v);
        // Floor or ceiling, in closed form.
        let t_plane = if dir[2] < 0.0 {
            -origin[2] * inv[2]
        } else if dir[2] > 0.0 {
            (self.ceiling - origin[2]) * inv[2]
        } else {
            f32::INFINITY
        };
        let t_limit = t_plane.min(MAX_RANGE).min(max_t);
        let mut best_t = t_limit;
        let mut best: Option<(usize, [f32; 3])> = None;

        // 2-D DDA over the grid.
        let gx = (origin[0] - self.origin[0]) / CELL;
        let gy = (origin[1] - self.origin[1]) / CELL;
        // `fast_floor` equals `floor` here (grid coordinates are far inside i32) without a libm call.
        let mut i = fast_floor(gx) as i64;
        let mut j = fast_floor(gy) as i64;
        let step_i: i64 = if dir[0] > 0.0 { 1 } else { -1 };
        let step_j: i64 = if dir[1] > 0.0 { 1 } else { -1 };
        let delta_x = (CELL * inv[0]).abs();
        let delta_y = (CELL * inv[1]).abs();
        let next_x = if dir[0] > 0.0 { (i as f32 + 1.0 - gx) * CELL } else { (gx - i as f32) * CELL };
        let next_y = if dir[1] > 0.0 { (j as f32 + 1.0 - gy) * CELL } else { (gy - j as f32) * CELL };
        let mut t_max_x = if dir[0] == 0.0 { f32::INFINITY } else { next_x * inv[0].abs() };
        let mut t_max_y = if dir[1] == 0.0 { f32::INFINITY } else { next_y * inv[1].abs() };
        loop {
            if i >= 0 && j >= 0 && (i as usize) < self.nx && (j as usize) < self.ny {
                let cell = j as usize * self.nx + i as usize;
                let (s, e) = (self.cell_start[cell] as usize, self.cell_start[cell + 1] as usize);
                for &p in &self.cell_prims[s..e] {
                    if let Some((t, n)) = Self::hit_prim(&self.prims[p as usize], origin, dir, inv, best_t)
                        && t < best_t
                    {
                        best_t = t;
                        best = Some((p as usize, n));
                    }
                }
            } else if (i < 0 && step_i < 0)
                || (j < 0 && step_j < 0)
                || (i >= self.nx as i64 && step_i > 0)
                || (j >= self.ny as i64 && step_j > 0)
            {
                break;
            }
            let t_exit = t_max_x.min(t_max_y);
            if best_t <= t_exit || t_exit > t_limit {
                break;
            }
            if t_max_x < t_max_y {
                t_max_x += delta_x;
                i += step_i;
            } else {
                t_max_y += delta_y;
                j += step_j;
            }
        }
        (best_t, best, t_plane)
    }

    /// Material and shading of the nearest hit (`best`: primitive and normal; else the floor or ceiling plane at
    /// `t_plane`).
    fn finish(
        &self,
        origin: [f32; 3],
        dir: [f32; 3],
        best_t: f32,
        best: Option<(usize, [f32; 3])>,
        t_plane: f32,
    ) -> Sample {
        let point = [origin[0] + best_t * dir[0], origin[1] + best_t * dir[1], origin[2] + best_t * dir[2]];
        let (category, instance, albedo, texture, normal) = match best {
            Some((p, n)) => {
                let prim = &self.prims[p];
                (prim.category, prim.instance, prim.albedo, prim.texture, n)
            }
            None if t_plane <= MAX_RANGE => {
                if dir[2] < 0.0 {
                    let room = self.room_at(point[0], point[1]);
                    let tiles = room.is_some_and(|r| {
                        matches!(
                            self.rooms[usize::from(r)],
                            RoomType::Kitchen | RoomType::Bathroom | RoomType::LaundryRoom | RoomType::Entryway
                        )
                    });
                    let albedo = if tiles {
                        [0.78, 0.76, 0.72]
                    } else {
                        class_colour(class::FLOOR).map(|c| f32::from(c) / 255.0)
                    };
                    (class::FLOOR, 0, albedo, if tiles { Texture::Tiles } else { Texture::Planks }, [0.0, 0.0, 1.0])
                } else {
                    (class::CEILING, 0, [0.92, 0.92, 0.9], Texture::Ceiling, [0.0, 0.0, -1.0])
                }
            }
            None => return Sample { depth: 0.0, semantic: class::VOID, instance: 0, rgb: [0; 3] },
        };
        let rgb = self.shade(point, dir, normal, albedo, texture, best_t);
        Sample { depth: best_t, semantic: category, instance, rgb }
    }

    fn shade(&self, p: [f32; 3], dir: [f32; 3], n: [f32; 3], albedo: [f32; 3], texture: Texture, t: f32) -> [u8; 3] {
        // Surface coordinates: the two axes orthogonal to the normal's dominant axis.
        let (u, v) = if n[2].abs() > 0.5 {
            (p[0], p[1])
        } else if n[0].abs() > 0.5 {
            (p[1], p[2])
        } else {
            (p[0], p[2])
        };
        let mut albedo = albedo;
        let factor = match texture {
            Texture::Wall => {
                // Room-tinted paint, fine stipple, darker skirting board.
                if let Some(r) = self.room_at(p[0] - 0.15 * dir[0], p[1] - 0.15 * dir[1]) {
                    let tint = hash2(i32::from(r), 5, 11);
                    albedo = [albedo[0] * (0.9 + 0.15 * tint), albedo[1], albedo[2] * (1.05 - 0.15 * tint)];
                }
                let base = 0.94 + 0.08 * noise(u * 9.0, v * 9.0, 1);
                if p[2] < 0.1 { base * 0.6 } else { base }
            }
            Texture::Ceiling => 0.96 + 0.05 * noise(u * 4.0, v * 4.0, 2),
            Texture::Planks => {
                let plank = fast_floor(v / 0.18);
                let seam = (v / 0.18).fract() < 0.05;
                let shade = 0.8 + 0.3 * hash2(plank as i32, fast_floor(u / 1.3 + plank * 0.37) as i32, 4);
                let grain = 0.92 + 0.12 * noise(u * 1.5, v * 40.0, 5);
                if seam { 0.55 } else { shade * grain }
            }
            Texture::Tiles => {
                let (fu, fv) = ((u / 0.4).fract().abs(), (v / 0.4).fract().abs());
                let grout = fu < 0.04 || fv < 0.04;
                if grout { 0.6 } else { 0.92 + 0.1 * hash2(fast_floor(u / 0.4) as i32, fast_floor(v / 0.4) as i32, 6) }
            }
            Texture::Grain => 0.82 + 0.25 * noise(u * 3.0, v * 30.0 + u * 2.0, 7),
            Texture::Fabric => 0.86 + 0.2 * noise(u * 14.0, v * 14.0, 8),
            Texture::Glass => {
                // Bright sky, lighter towards the top of the pane.
                return [(200.0 + 40.0 * (p[2] - 0.9).clamp(0.0, 1.0)) as u8, 225, 245];
            }
        };
        const LIGHT: [f32; 3] = [0.372_104_2, -0.478_419_7, 0.795_399_4];
        let diffuse = (n[0] * LIGHT[0] + n[1] * LIGHT[1] + n[2] * LIGHT[2]).max(0.0);
        let facing = -(n[0] * dir[0] + n[1] * dir[1] + n[2] * dir[2]).max(-1.0);
        let light = (0.38 + 0.35 * diffuse + 0.32 * facing.max(0.0)) / (1.0 + 0.035 * t);
        albedo.map(|a| (a * factor * light * 255.0).clamp(0.0, 255.0) as u8)
    }

    /// The primitives met by the horizontal ray from `origin` along the unit vector `h` (x, y), as horizontal-distance
    /// intervals sorted by entry. All pixels of a panorama column share this ray, so it is walked once per column.
    fn column_spans(&self, origin: [f32; 3], h: [f32; 2], spans: &mut Vec<Span>, seen: &mut Vec<u32>) {
        spans.clear();
        seen.clear();
        let inv = [1.0 / h[0], 1.0 / h[1]];
        let gx = (origin[0] - self.origin[0]) / CELL;
        let gy = (origin[1] - self.origin[1]) / CELL;
        let (mut i, mut j) = (gx.floor() as i64, gy.floor() as i64);
        let step_i: i64 = if h[0] > 0.0 { 1 } else { -1 };
        let step_j: i64 = if h[1] > 0.0 { 1 } else { -1 };
        let (delta_x, delta_y) = ((CELL * inv[0]).abs(), (CELL * inv[1]).abs());
        let next_x = if h[0] > 0.0 { (i as f32 + 1.0 - gx) * CELL } else { (gx - i as f32) * CELL };
        let next_y = if h[1] > 0.0 { (j as f32 + 1.0 - gy) * CELL } else { (gy - j as f32) * CELL };
        let mut t_max_x = if h[0] == 0.0 { f32::INFINITY } else { next_x * inv[0].abs() };
        let mut t_max_y = if h[1] == 0.0 { f32::INFINITY } else { next_y * inv[1].abs() };
        while i >= 0 && j >= 0 && (i as usize) < self.nx && (j as usize) < self.ny {
            let cell = j as usize * self.nx + i as usize;
            let (a, b) = (self.cell_start[cell] as usize, self.cell_start[cell + 1] as usize);
            seen.extend_from_slice(&self.cell_prims[a..b]);
            if t_max_x.min(t_max_y) > MAX_RANGE {
                break;
            }
            if t_max_x < t_max_y {
                t_max_x += delta_x;
                i += step_i;
            } else {
                t_max_y += delta_y;
                j += step_j;
            }
        }
        seen.sort_unstable();
        seen.dedup();
        for &p in seen.iter() {
            let prim = &self.prims[p as usize];
            let span = match prim.solid {
                Solid::Box { min, max } => {
                    let (mut t0, mut t1, mut axis) = (f32::NEG_INFINITY, f32::INFINITY, 2usize);
                    for a in 0..2 {
                        let (mut lo, mut hi) = ((min[a] - origin[a]) * inv[a], (max[a] - origin[a]) * inv[a]);
                        if lo > hi {
                            std::mem::swap(&mut lo, &mut hi);
                        }
                        if lo > t0 {
                            t0 = lo;
                            axis = a;
                        }
                        t1 = t1.min(hi);
                    }
                    if t0.partial_cmp(&t1).is_none_or(|o| o == std::cmp::Ordering::Greater) || t1 < 0.0 {
                        continue;
                    }
                    let mut normal = [0.0; 2];
                    if t0 >= 0.0 && axis < 2 {
                        normal[axis] = if h[axis] > 0.0 { -1.0 } else { 1.0 };
                    }
                    Span { enter: t0.max(0.0), exit: t1, prim: p, normal, z: [min[2], max[2]] }
                }
                Solid::Cylinder { center, radius, z } => {
                    let (ox, oy) = (origin[0] - center[0], origin[1] - center[1]);
                    let b = ox * h[0] + oy * h[1];
                    let c = ox * ox + oy * oy - radius * radius;
                    let disc = b * b - c;
                    if disc < 0.0 {
                        continue;
                    }
                    let root = disc.sqrt();
                    let (t0, t1) = (-b - root, -b + root);
                    if t1 < 0.0 {
                        continue;
                    }
                    let normal =
                        if t0 >= 0.0 { [(ox + t0 * h[0]) / radius, (oy + t0 * h[1]) / radius] } else { [0.0; 2] };
                    Span { enter: t0.max(0.0), exit: t1, prim: p, normal, z }
                }
            };
            spans.push(span);
        }
        spans.sort_by(|a, b| a.enter.total_cmp(&b.enter));
    }

    /// Render an equirectangular panorama (heading 0 = +y at the centre column) from `camera_in_world`.
    ///
    /// Column by column: the horizontal ray of a column is intersected once with the solids it passes
    /// (`column_spans`), then each pixel finds its hit from the height its ray has at each span.
    pub fn render_panorama(&self, camera_in_world: [f64; 3], config: &PanoramaConfig) -> Result<Frame> {
        let h = config.height;
        if h == 0 || h > 8192 {
            return Err(EnvError::config(format!("panorama height {h} is not in 1..=8192")));
        }
        check_camera(camera_in_world)?;
        let w = 2 * h;
        let origin = to_f32_3(camera_in_world);
        let rows: Vec<(f32, f32)> = (0..h)
            .map(|v| {
                let polar = std::f64::consts::PI * (v as f64 + 0.5) / h as f64;
                (polar.sin() as f32, polar.cos() as f32)
            })
            .collect();
        // The spans of every column first (small: a few per column), then rows in parallel, written in place.
        let columns: Vec<([f32; 2], Vec<Span>)> = (0..w)
            .into_par_iter()
            .map_init(Vec::new, |seen, u| {
                let theta = std::f64::consts::TAU * (u as f64 + 0.5) / w as f64 - std::f64::consts::PI;
                let hdir = [theta.sin() as f32, theta.cos() as f32];
                let mut spans = Vec::new();
                self.column_spans(origin, hdir, &mut spans, seen);
                (hdir, spans)
            })
            .collect();
        let mut frame = Frame {
            height: h,
            width: w,
            rgb: vec![0; 3 * w * h],
            depth: vec![0.0; w * h],
            semantic: vec![0; w * h],
            instance: vec![0; w * h],
        };
        frame
            .rgb
            .par_chunks_mut(3 * w)
            .zip(frame.depth.par_chunks_mut(w))
            .zip(frame.semantic.par_chunks_mut(w))
            .zip(frame.instance.par_chunks_mut(w))
            .zip(rows.par_iter())
            .for_each(|((((rgb, depth), semantic), instance), &(sp, cp))| {
                for (u, (hdir, spans)) in columns.iter().enumerate() {
                    let s = self.column_pixel(origin, *hdir, sp, cp, spans);
                    rgb[3 * u..3 * u + 3].copy_from_slice(&s.rgb);
                    depth[u] = s.depth;
                    semantic[u] = s.semantic;
                    instance[u] = s.instance;
                }
            });
        Ok(frame)
    }

    /// One panorama pixel: polar angle with sine `sp` and cosine `cp`, on the column with horizontal direction `hdir`.
    fn column_pixel(&self, origin: [f32; 3], hdir: [f32; 2], sp: f32, cp: f32, spans: &[Span]) -> Sample {
        let dir = [sp * hdir[0], sp * hdir[1], cp];
        // Height gained per metre of horizontal travel.
        let slope = cp / sp;
        let s_plane = if cp < 0.0 {
            -origin[2] / slope
        } else if cp > 0.0 {
            (self.ceiling - origin[2]) / slope
        } else {
            f32::INFINITY
        };
        let mut best_s = s_plane.min(MAX_RANGE * sp);
        let mut best: Option<(usize, [f32; 3])> = None;
        for span in spans {
            if span.enter >= best_s {
                break;
            }
            // Horizontal distances at which the ray is within the solid's height.
            let (lo, hi) = if slope > 0.0 {
                ((span.z[0] - origin[2]) / slope, (span.z[1] - origin[2]) / slope)
            } else if slope < 0.0 {
                ((span.z[1] - origin[2]) / slope, (span.z[0] - origin[2]) / slope)
            } else if origin[2] >= span.z[0] && origin[2] <= span.z[1] {
                (f32::NEG_INFINITY, f32::INFINITY)
            } else {
                continue;
            };
            let (enter, exit) = (span.enter.max(lo), span.exit.min(hi));
            if enter <= exit && enter < best_s {
                let normal = if lo <= span.enter {
                    if span.normal == [0.0, 0.0] {
                        continue; // The camera is inside the solid's footprint and height: not a visible face.
                    }
                    [span.normal[0], span.normal[1], 0.0]
                } else if slope > 0.0 {
                    [0.0, 0.0, -1.0]
                } else {
                    [0.0, 0.0, 1.0]
                };
                best_s = enter;
                best = Some((span.prim as usize, normal));
            }
        }
        let t = best_s / sp;
        let t_plane = s_plane / sp;
        self.finish(origin, dir, t, best, t_plane)
    }

    /// Render a pinhole view looking at (heading, elevation) in radians.
    pub fn render_view(
        &self,
        camera_in_world: [f64; 3],
        heading: f64,
        elevation: f64,
        config: &ViewConfig,
    ) -> Result<Frame> {
        check_view_config(config)?;
        check_camera(camera_in_world)?;
        if !(heading.is_finite() && elevation.is_finite()) {
            return Err(EnvError::config(format!("view direction ({heading}, {elevation}) is not finite")));
        }
        let origin = to_f32_3(camera_in_world);
        let (w, h) = (config.width, config.height);
        let camera = ViewCamera::new(heading, elevation, config);
        let rows: Vec<Vec<Sample>> =
            (0..h).into_par_iter().map(|y| (0..w).map(|x| self.trace(origin, camera.ray(x, y))).collect()).collect();
        Ok(Frame::from_samples(h, w, rows.into_iter().flatten().collect()))
    }

    /// Instance ids for rays from `camera_in_world` along the unit directions `rays` (for a view: [`ViewCamera::rays`],
    /// which [`Self::render_view`] traces), each for a hit nearer than its `max_t`; 0 where the limit is not positive
    /// or nothing is hit before it (see [`Self::trace_instance`]). One thread: callers render many views in parallel.
    pub fn ray_instances(&self, camera_in_world: [f64; 3], rays: &[[f32; 3]], max_t: &[f32]) -> Result<Vec<u32>> {
        check_camera(camera_in_world)?;
        if max_t.len() != rays.len() {
            return Err(EnvError::config(format!("{} ray limits for {} rays", max_t.len(), rays.len())));
        }
        let origin = to_f32_3(camera_in_world);
        Ok(rays
            .iter()
            .zip(max_t)
            .map(|(&dir, &limit)| if limit > 0.0 { self.trace_instance(origin, dir, limit) } else { 0 })
            .collect())
    }

    /// Render the 36 discrete views, in index order.
    pub fn render_views(&self, camera_in_world: [f64; 3], config: &ViewConfig) -> Result<Vec<Frame>> {
        (0..NUM_VIEWS)
            .map(|i| {
                let (heading, elevation) = view_angles(i);
                self.render_view(camera_in_world, heading, elevation, config)
            })
            .collect()
    }
}

/// A pinhole camera of a discrete view: orthonormal basis and focal length in pixels.
#[derive(Debug, Clone, Copy)]
pub struct ViewCamera {
    /// Viewing direction.
    pub forward: [f64; 3],
    /// Image x axis.
    pub right: [f64; 3],
    /// Image up axis (rows grow downwards).
    pub up: [f64; 3],
    /// Focal length, pixels.
    pub focal: f64,
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
}

impl ViewCamera {
    /// The camera looking at (heading, elevation) with `config`'s size and field of view.
    pub fn new(heading: f64, elevation: f64, config: &ViewConfig) -> Self {
        let h = config.height;
        Self {
            forward: direction(heading, elevation),
            right: [heading.cos(), -heading.sin(), 0.0],
            up: [-heading.sin() * elevation.sin(), -heading.cos() * elevation.sin(), elevation.cos()],
            focal: (h as f64 / 2.0) / (config.vfov_degrees.to_radians() / 2.0).tan(),
            width: config.width,
            height: h,
        }
    }

    /// Unit direction (world frame) of the ray through the centre of pixel (column `x`, row `y`).
    pub fn ray(&self, x: usize, y: usize) -> [f32; 3] {
        let b = (y as f64 + 0.5 - self.height as f64 / 2.0) / self.focal;
        let a = (x as f64 + 0.5 - self.width as f64 / 2.0) / self.focal;
        let d: [f64; 3] = std::array::from_fn(|k| self.forward[k] + a * self.right[k] - b * self.up[k]);
        let norm = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        to_f32_3(d.map(|c| c / norm))
    }

    /// The rays of every pixel, row-major.
    pub fn rays(&self) -> Vec<[f32; 3]> {
        (0..self.height).flat_map(|y| (0..self.width).map(move |x| self.ray(x, y))).collect()
    }

    /// Continuous pixel coordinates (column, row; pixel centres at `k + ½`) of a point given relative to the camera,
    /// and its depth along `forward`.
    pub fn project(&self, p: [f64; 3]) -> ([f64; 2], f64) {
        let dot = |v: [f64; 3]| p[0] * v[0] + p[1] * v[1] + p[2] * v[2];
        let z = dot(self.forward);
        let (a, b) = (dot(self.right) / z, -dot(self.up) / z);
        ([a * self.focal + self.width as f64 / 2.0, b * self.focal + self.height as f64 / 2.0], z)
    }
}

fn check_camera(camera: [f64; 3]) -> Result<()> {
    if camera.iter().all(|c| c.is_finite()) {
        Ok(())
    } else {
        Err(EnvError::config(format!("camera position {camera:?} is not finite")))
    }
}

pub(crate) fn check_view_config(config: &ViewConfig) -> Result<()> {
    if config.width == 0 || config.height == 0 || config.width > 8192 || config.height > 8192 {
        return Err(EnvError::config(format!("view size {}x{} is not in 1..=8192", config.width, config.height)));
    }
    if !(config.vfov_degrees > 1.0 && config.vfov_degrees < 179.0) {
        return Err(EnvError::config(format!(
            "vertical field of view {} is not in (1, 179) degrees",
            config.vfov_degrees
        )));
    }
    Ok(())
}

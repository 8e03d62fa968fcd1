//! Ray casting of houses: equirectangular panoramas and the 36 discrete (DUET) views, each with RGB (procedural
//! texture and simple shading), Euclidean depth, mpcat40 semantics and instance ids from the same rays.
//!
//! Conventions (DESIGN.md §3): world frame z up; heading θ from +y turning right; a panorama of H rows × 2H columns
//! has pixel-centre heading `θ(u) = 2π(u+½)/W − π` and polar angle `ε(v) = π(v+½)/H` (row 0 looks up), so the
//! centre column looks along +y. Depth is the ray length in metres (0 = no return). Views are pinhole cameras with a
//! vertical field of view (60° as the Matterport simulator), index `12·e + h` for elevation
//! `e ∈ {−30°, 0°, +30°}` and heading `30°·h`.
//!
//! Why it is fast: the floor and ceiling are planes solved in closed form, and every other solid is found by walking
//! a 2-D grid of 0.5 m cells along the ray (one DDA, `trace::GridWalk`, for 3-D rays and panorama columns alike),
//! stopping at the first cell that ends beyond the nearest hit. The parts: `view` (view angles and cameras),
//! `shading` (materials, textures, light), `trace` (primitives, the grid walk, intersections).

mod shading;
mod trace;
mod view;

use rayon::prelude::*;

// The submodules share one namespace: each reads its siblings' items through `super::*`.
use shading::*;
use trace::*;
use view::check_camera;
pub(crate) use view::check_view_config;
pub use view::{NUM_VIEWS, ViewCamera, direction_in_world, nearest_view, view_angles};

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
    fn from_samples(height: usize, width: usize, samples: Vec<RaySample>) -> Self {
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

/// What one ray returns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RaySample {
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

/// `floor` without a libm call (baseline x86-64 has no rounding instruction).
fn fast_floor(x: f32) -> f32 {
    let t = x as i32 as f32;
    if t > x { t - 1.0 } else { t }
}

/// A world-frame point in the tracer's precision.
fn to_f32_3(v: [f64; 3]) -> [f32; 3] {
    [v[0] as f32, v[1] as f32, v[2] as f32]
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
        let rows: Vec<Vec<RaySample>> =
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

//! The tracer: scene primitives, the grid walk every ray takes, and ray–solid intersections (3-D rays and the
//! horizontal spans a panorama column shares).

use super::*;

#[derive(Debug, Clone, Copy)]
pub(super) enum Solid {
    Box { min: [f32; 3], max: [f32; 3] },
    Cylinder { center: [f32; 2], radius: f32, z: [f32; 2] },
}

#[derive(Debug, Clone, Copy)]
pub(super) struct Prim {
    pub(super) solid: Solid,
    pub(super) instance: u32,
    pub(super) category: u8,
    pub(super) albedo: [f32; 3],
    pub(super) texture: Texture,
}

/// A solid met by a panorama column's horizontal ray: horizontal distances of entry and exit, its height range,
/// and the 2-D normal of the entry face (zero when the camera stands inside the footprint).
#[derive(Debug, Clone, Copy)]
pub(super) struct Span {
    pub(super) enter: f32,
    pub(super) exit: f32,
    pub(super) prim: u32,
    pub(super) normal: [f32; 2],
    pub(super) z: [f32; 2],
}

/// The grid walk (2-D DDA) of every ray: the 0.5 m cells a ray's horizontal part crosses, in order, with the ray
/// length at which each ends. Panorama columns and 3-D rays use the same walk, so they see the same cells.
#[derive(Debug, Clone, Copy)]
pub(super) struct GridWalk {
    /// Current cell (may be outside the grid).
    pub(super) cell: [i64; 2],
    pub(super) step: [i64; 2],
    /// Ray length across one cell, per axis.
    pub(super) delta: [f32; 2],
    /// Ray length at which the walk next crosses a cell border, per axis.
    pub(super) t_max: [f32; 2],
}

impl GridWalk {
    /// The walk from `origin` along the horizontal direction `dir` (any length; `inv` = 1 / `dir`).
    pub(super) fn new(scene: &Scene, origin: [f32; 3], dir: [f32; 2], inv: [f32; 2]) -> Self {
        let g = [(origin[0] - scene.origin[0]) / CELL, (origin[1] - scene.origin[1]) / CELL];
        // `fast_floor` equals `floor` here (grid coordinates are far inside i32) without a libm call.
        let cell = g.map(|v| fast_floor(v) as i64);
        let step = dir.map(|d| if d > 0.0 { 1 } else { -1 });
        let delta = inv.map(|v| (CELL * v).abs());
        let t_max: [f32; 2] = std::array::from_fn(|a| {
            let next = if dir[a] > 0.0 { (cell[a] as f32 + 1.0 - g[a]) * CELL } else { (g[a] - cell[a] as f32) * CELL };
            if dir[a] == 0.0 { f32::INFINITY } else { next * inv[a].abs() }
        });
        Self { cell, step, delta, t_max }
    }

    /// The current cell's index in the scene's grid, or `None` outside it.
    pub(super) fn cell(&self, scene: &Scene) -> Option<usize> {
        let [i, j] = self.cell;
        (i >= 0 && j >= 0 && (i as usize) < scene.nx && (j as usize) < scene.ny)
            .then(|| j as usize * scene.nx + i as usize)
    }

    /// Outside the grid and moving away from it: no later cell is inside.
    pub(super) fn leaving(&self, scene: &Scene) -> bool {
        let ([i, j], [si, sj]) = (self.cell, self.step);
        (i < 0 && si < 0) || (j < 0 && sj < 0) || (i >= scene.nx as i64 && si > 0) || (j >= scene.ny as i64 && sj > 0)
    }

    /// Ray length at which the current cell ends.
    pub(super) fn t_exit(&self) -> f32 {
        self.t_max[0].min(self.t_max[1])
    }

    /// Step into the next cell.
    pub(super) fn advance(&mut self) {
        let a = if self.t_max[0] < self.t_max[1] { 0 } else { 1 };
        self.t_max[a] += self.delta[a];
        self.cell[a] += self.step[a];
    }
}

impl Scene {
    /// Nearest hit of a primitive: (t, normal).
    pub(super) fn hit_prim(
        prim: &Prim,
        o: [f32; 3],
        d: [f32; 3],
        inv: [f32; 3],
        t_best: f32,
    ) -> Option<(f32, [f32; 3])> {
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
    pub fn trace(&self, origin: [f32; 3], dir: [f32; 3]) -> RaySample {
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
    pub(super) fn nearest(&self, origin: [f32; 3], dir: [f32; 3], max_t: f32) -> (f32, Option<(usize, [f32; 3])>, f32) {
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

        let mut walk = GridWalk::new(self, origin, [dir[0], dir[1]], [inv[0], inv[1]]);
        loop {
            if let Some(cell) = walk.cell(self) {
                let (s, e) = (self.cell_start[cell] as usize, self.cell_start[cell + 1] as usize);
                for &p in &self.cell_prims[s..e] {
                    if let Some((t, n)) = Self::hit_prim(&self.prims[p as usize], origin, dir, inv, best_t)
                        && t < best_t
                    {
                        best_t = t;
                        best = Some((p as usize, n));
                    }
                }
            } else if walk.leaving(self) {
                break;
            }
            let t_exit = walk.t_exit();
            if best_t <= t_exit || t_exit > t_limit {
                break;
            }
            walk.advance();
        }
        (best_t, best, t_plane)
    }

    /// The primitives met by the horizontal ray from `origin` along the unit vector `h` (x, y), as horizontal-distance
    /// intervals sorted by entry. All pixels of a panorama column share this ray, so it is walked once per column.
    pub(super) fn column_spans(&self, origin: [f32; 3], h: [f32; 2], spans: &mut Vec<Span>, seen: &mut Vec<u32>) {
        spans.clear();
        seen.clear();
        let inv = [1.0 / h[0], 1.0 / h[1]];
        let mut walk = GridWalk::new(self, origin, h, inv);
        while let Some(cell) = walk.cell(self) {
            let (a, b) = (self.cell_start[cell] as usize, self.cell_start[cell + 1] as usize);
            seen.extend_from_slice(&self.cell_prims[a..b]);
            if walk.t_exit() > MAX_RANGE {
                break;
            }
            walk.advance();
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

    /// One panorama pixel: polar angle with sine `sp` and cosine `cp`, on the column with horizontal direction `hdir`.
    pub(super) fn column_pixel(&self, origin: [f32; 3], hdir: [f32; 2], sp: f32, cp: f32, spans: &[Span]) -> RaySample {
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
}

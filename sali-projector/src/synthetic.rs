//! Analytic ray-cast panoramas of a box room with box obstacles: known geometry for round-trip tests,
//! occlusion tests, benchmarks and a quick look at the projector without Matterport data.

use nalgebra::{Point3, Vector3};

use crate::cloud::{Channel, PanoFrame};
use crate::error::Result;
use crate::geometry::{PanoPose, PanoSize};

/// mpcat40 ids used by the synthetic scenes.
const WALL: u8 = 1;
const FLOOR: u8 = 2;
const CEILING: u8 = 17;

/// An axis-aligned box; as an obstacle it is seen from outside.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Block {
    /// Lower corner (world, m).
    pub min: Point3<f64>,
    /// Upper corner (world, m).
    pub max: Point3<f64>,
    /// mpcat40 class of its faces.
    pub class: u8,
}

/// A room seen from inside (walls 1, floor 2, ceiling 17) with obstacle blocks in it.
#[derive(Debug, Clone, PartialEq)]
pub struct BoxRoom {
    /// Lower corner of the room (world, m).
    pub min: Point3<f64>,
    /// Upper corner of the room (world, m).
    pub max: Point3<f64>,
    /// Obstacles, seen from outside.
    pub blocks: Vec<Block>,
}

/// What a ray hits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayHit {
    /// Distance along the unit ray (m).
    pub range_m: f64,
    /// mpcat40 class of the surface.
    pub class: u8,
    /// Surface id: 0..6 for the room's faces (−x, +x, −y, +y, floor, ceiling), 6 + i for block i.
    pub instance: u32,
}

impl BoxRoom {
    /// An empty room.
    pub fn new(min: Point3<f64>, max: Point3<f64>) -> Self {
        Self { min, max, blocks: Vec::new() }
    }

    /// True if `p` is inside the room and outside every block (where a camera may stand).
    pub fn is_free(&self, p: &Point3<f64>) -> bool {
        let inside = |min: &Point3<f64>, max: &Point3<f64>| (0..3).all(|i| p[i] > min[i] && p[i] < max[i]);
        inside(&self.min, &self.max) && !self.blocks.iter().any(|b| inside(&b.min, &b.max))
    }

    /// First surface along the unit ray `origin + t·dir`, t > 0; `origin` must be free.
    pub fn cast(&self, origin: &Point3<f64>, dir: &Vector3<f64>) -> RayHit {
        // Leaving the room: nearest positive exit over the three slabs.
        let mut best = RayHit { range_m: f64::INFINITY, class: 0, instance: 0 };
        for axis in 0..3 {
            let d = dir[axis];
            if d == 0.0 {
                continue;
            }
            let (bound, face) = if d > 0.0 { (self.max[axis], 1) } else { (self.min[axis], 0) };
            let t = (bound - origin[axis]) / d;
            if t > 0.0 && t < best.range_m {
                let class = match (axis, face) {
                    (2, 0) => FLOOR,
                    (2, _) => CEILING,
                    _ => WALL,
                };
                best = RayHit { range_m: t, class, instance: (2 * axis + face) as u32 };
            }
        }
        for (i, block) in self.blocks.iter().enumerate() {
            if let Some(t) = slab_entry(origin, dir, block)
                && t < best.range_m
            {
                best = RayHit { range_m: t, class: block.class, instance: 6 + i as u32 };
            }
        }
        best
    }

    /// Renders the panorama at `pose`: depth (m), semantics, an [`crate::RGB`] channel (face colour with a
    /// 0.5 m checker so it is not flat) and an [`crate::INSTANCE`] channel.
    pub fn render(&self, size: PanoSize, pose: PanoPose) -> Result<PanoFrame> {
        let world_from_pano = pose.world_from_pano();
        let n = size.pixels();
        let (mut depth, mut semantic) = (Vec::with_capacity(n), Vec::with_capacity(n));
        let (mut rgb, mut instance) = (Vec::with_capacity(3 * n), Vec::with_capacity(n));
        for v in 0..size.height() {
            for u in 0..size.width() {
                let dir = world_from_pano.rotation * size.ray_in_pano(u, v);
                let hit = self.cast(&pose.position, &dir);
                depth.push(hit.range_m as f32);
                semantic.push(hit.class);
                instance.push(hit.instance);
                let p = pose.position + dir * hit.range_m;
                let checker = ((p.x / 0.5).floor() + (p.y / 0.5).floor() + (p.z / 0.5).floor()) as i64 & 1;
                let base = 40 + 25 * (hit.instance % 8) as u8;
                let shade = if checker == 0 { 0 } else { 30 };
                rgb.extend_from_slice(&[base, base / 2 + shade, 200 - base / 2 + shade / 2]);
            }
        }
        PanoFrame::new(size, pose, depth, semantic)?
            .with_channel(Channel::rgb(rgb))?
            .with_channel(Channel::instance(instance))
    }
}

/// Entry distance of a ray into a block from outside, if it hits.
fn slab_entry(origin: &Point3<f64>, dir: &Vector3<f64>, block: &Block) -> Option<f64> {
    let (mut t_near, mut t_far) = (f64::NEG_INFINITY, f64::INFINITY);
    for axis in 0..3 {
        let (o, d) = (origin[axis], dir[axis]);
        if d == 0.0 {
            if o <= block.min[axis] || o >= block.max[axis] {
                return None;
            }
            continue;
        }
        let (t0, t1) = ((block.min[axis] - o) / d, (block.max[axis] - o) / d);
        t_near = t_near.max(t0.min(t1));
        t_far = t_far.min(t0.max(t1));
    }
    (t_near <= t_far && t_near > 0.0).then_some(t_near)
}

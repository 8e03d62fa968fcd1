//! Materials and shading: per-class colours with instance tints, procedural textures, simple lighting.

use super::*;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Texture {
    Wall,
    Ceiling,
    Planks,
    Tiles,
    Grain,
    Fabric,
    Glass,
}

pub(super) fn hash(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^ (x >> 16)
}

pub(super) fn hash2(i: i32, j: i32, seed: u32) -> f32 {
    let h = hash((i as u32).wrapping_mul(0x9e37_79b9) ^ (j as u32).wrapping_mul(0x85eb_ca6b) ^ seed);
    (h >> 8) as f32 / (1u32 << 24) as f32
}

/// Cell noise in [0, 1): one hash per unit cell, blended with the next cell along x so it is not blocky in that
/// direction (two hashes; full bilinear value noise cost a third of the frame time).
pub(super) fn noise(x: f32, y: f32, seed: u32) -> f32 {
    let (xf, yf) = (fast_floor(x), fast_floor(y));
    let (i, j) = (xf as i32, yf as i32);
    let fx = x - xf;
    let a = hash2(i, j, seed);
    let b = hash2(i + 1, j, seed);
    a + (b - a) * fx
}

pub(super) fn albedo_of(category: u8, instance: u32) -> [f32; 3] {
    let base = class_colour(category);
    // Instances of one class differ a little in tint, as real furniture does.
    let jitter = 0.88 + 0.24 * hash2(instance as i32, 17, 3);
    base.map(|c| (f32::from(c) / 255.0 * jitter).min(1.0))
}

pub(super) fn texture_of(name: &str, category: u8) -> Texture {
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
    /// Material and shading of the nearest hit (`best`: primitive and normal; else the floor or ceiling plane at
    /// `t_plane`).
    pub(super) fn finish(
        &self,
        origin: [f32; 3],
        dir: [f32; 3],
        best_t: f32,
        best: Option<(usize, [f32; 3])>,
        t_plane: f32,
    ) -> RaySample {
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
            None => return RaySample { depth: 0.0, semantic: class::VOID, instance: 0, rgb: [0; 3] },
        };
        let rgb = self.shade(point, dir, normal, albedo, texture, best_t);
        RaySample { depth: best_t, semantic: category, instance, rgb }
    }

    pub(super) fn shade(
        &self,
        p: [f32; 3],
        dir: [f32; 3],
        n: [f32; 3],
        albedo: [f32; 3],
        texture: Texture,
        t: f32,
    ) -> [u8; 3] {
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
}

//! REVERIE object visibility (`BBoxes.json`) from the renderer's instance ids: per viewpoint, every object within
//! 3 m of the camera with the discrete views it appears in and its 2-D box in each, in 640 × 480 view pixels.

use std::collections::BTreeMap;

use sali_eval::BBoxObject;

use std::sync::{Arc, Mutex};

use rayon::prelude::*;

use crate::error::Result;
use crate::house::{House, Object, Shape};
use crate::render::{NUM_VIEWS, Scene, ViewCamera, ViewConfig, view_angles};

/// How visibility is computed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BBoxConfig {
    /// Views are rendered at this size and boxes scaled to `frame`.
    pub view: ViewConfig,
    /// Objects farther than this from the camera (nearest point) are not listed, metres (REVERIE: 3 m).
    pub max_distance: f64,
    /// Pixel size of the frame boxes are given in (Matterport's 640 × 480).
    pub frame: [usize; 2],
    /// Least number of rendered pixels for an object to count as visible in a view.
    pub min_pixels: usize,
}

impl Default for BBoxConfig {
    fn default() -> Self {
        Self {
            view: ViewConfig { width: 80, height: 60, vfov_degrees: 60.0 },
            max_distance: 3.0,
            frame: [640, 480],
            min_pixels: 2,
        }
    }
}

/// Points nearer the camera plane than this (metres along the view direction) are left out of a shape's projection;
/// a ray of a view meets them only within ~1.5 µm of the camera, below f32 resolution at house coordinates.
const NEAR_PLANE: f64 = 1e-6;

/// The 36 view cameras of `view` with their pixel rays. They depend on the view settings only, so the last set is kept
/// for the next viewpoint (every viewpoint of a world uses the same settings).
fn view_cameras(view: &ViewConfig) -> Arc<Vec<(ViewCamera, Vec<[f32; 3]>)>> {
    type Cameras = Arc<Vec<(ViewCamera, Vec<[f32; 3]>)>>;
    static LAST: Mutex<Option<(ViewConfig, Cameras)>> = Mutex::new(None);
    if let Ok(last) = LAST.lock()
        && let Some((v, cameras)) = last.as_ref()
        && v == view
    {
        return cameras.clone();
    }
    let cameras: Cameras = Arc::new(
        (0..NUM_VIEWS)
            .map(|index| {
                let (heading, elevation) = view_angles(index);
                let camera = ViewCamera::new(heading, elevation, view);
                (camera, camera.rays())
            })
            .collect(),
    );
    if let Ok(mut last) = LAST.lock() {
        *last = Some((*view, cameras.clone()));
    }
    cameras
}

/// Corners of a shape's bounding box relative to the camera.
fn corners(shape: &Shape, camera: [f64; 3]) -> [[f64; 3]; 8] {
    let (min, max) = match *shape {
        Shape::Box { min, max } => (min, max),
        Shape::Cylinder { center, radius, z } => {
            ([center[0] - radius, center[1] - radius, z[0]], [center[0] + radius, center[1] + radius, z[1]])
        }
    };
    std::array::from_fn(|k| {
        let c = [
            if k & 1 == 0 { min[0] } else { max[0] },
            if k & 2 == 0 { min[1] } else { max[1] },
            if k & 4 == 0 { min[2] } else { max[2] },
        ];
        [c[0] - camera[0], c[1] - camera[1], c[2] - camera[2]]
    })
}

/// The pixel window `[x0, y0, x1, y1)` holding every pixel of `camera` whose ray can meet the box with these corners
/// (empty when none can), with a pixel of margin for rounding. The part of a convex box in front of the camera
/// projects into the convex hull of the projections of its corners in front and of its edges' crossings of the near
/// plane.
fn window(camera: &ViewCamera, corners: &[[f64; 3]; 8]) -> Option<[usize; 4]> {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    let depth = corners.map(|c| c[0] * camera.forward[0] + c[1] * camera.forward[1] + c[2] * camera.forward[2]);
    let mut add = |p: [f64; 3]| {
        let (uv, _) = camera.project(p);
        for k in 0..2 {
            lo[k] = lo[k].min(uv[k]);
            hi[k] = hi[k].max(uv[k]);
        }
    };
    for (c, &z) in corners.iter().zip(&depth) {
        if z >= NEAR_PLANE {
            add(*c);
        }
    }
    // Box edges join corners differing in one bit.
    for a in 0..8 {
        for bit in [1, 2, 4] {
            let b = a | bit;
            if b == a || (depth[a] >= NEAR_PLANE) == (depth[b] >= NEAR_PLANE) {
                continue;
            }
            let s = (NEAR_PLANE - depth[a]) / (depth[b] - depth[a]);
            add(std::array::from_fn(|k| corners[a][k] + s * (corners[b][k] - corners[a][k])));
        }
    }
    if !(lo[0] <= hi[0] && lo[1] <= hi[1]) {
        return None;
    }
    // Pixel k's ray passes through continuous coordinate k + ½.
    let size = [camera.width as f64, camera.height as f64];
    let first = |v: f64, k: usize| (v - 0.5 - 1.0).floor().clamp(0.0, size[k]) as usize;
    let end = |v: f64, k: usize| ((v - 0.5).ceil() + 2.0).clamp(0.0, size[k]) as usize;
    let w = [first(lo[0], 0), first(lo[1], 1), end(hi[0], 0), end(hi[1], 1)];
    (w[0] < w[2] && w[1] < w[3]).then_some(w)
}

/// The objects visible from `camera_in_world`, keyed by instance id (as a string, like the released file).
///
/// Only instance ids matter here, so rays are traced only where a near object can appear (its projected bounding
/// box, per view) and only as far as the farthest near object, without shading; the result equals that of counting
/// instance ids in the full [`Scene::render_views`] frames.
pub fn viewpoint_bboxes(
    scene: &Scene,
    house: &House,
    camera_in_world: [f64; 3],
    config: &BBoxConfig,
) -> Result<BTreeMap<String, BBoxObject>> {
    crate::render::check_view_config(&config.view)?;
    let near_objects: Vec<&Object> =
        house.objects.iter().filter(|o| o.distance_to(camera_in_world) < config.max_distance).collect();
    let near: BTreeMap<u32, &str> = near_objects.iter().map(|o| (o.instance, o.name.as_str())).collect();
    let mut out: BTreeMap<u32, BBoxObject> = BTreeMap::new();
    if near.is_empty() {
        return Ok(BTreeMap::new());
    }
    // Per shape: its box corners and how far a ray may travel to meet it (its farthest corner; the margin covers
    // f32 rounding of hit lengths).
    let shapes: Vec<([[f64; 3]; 8], f32)> = near_objects
        .iter()
        .flat_map(|o| &o.shapes)
        .map(|s| {
            let c = corners(s, camera_in_world);
            let farthest = c.iter().map(|p| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt()).fold(0.0, f64::max);
            (c, (farthest + 0.05) as f32)
        })
        .collect();
    let (width, height) = (config.view.width, config.view.height);
    let cameras = view_cameras(&config.view);
    let views: Vec<Option<Vec<u32>>> = cameras
        .par_iter()
        .map(|(camera, rays)| {
            // A pixel's ray can show a near shape only inside that shape's window and before its farthest corner.
            let mut limits: Option<Vec<f32>> = None;
            for (c, reach) in &shapes {
                let Some([x0, y0, x1, y1]) = window(camera, c) else { continue };
                let limits = limits.get_or_insert_with(|| vec![0.0; width * height]);
                for row in limits[y0 * width..y1 * width].chunks_exact_mut(width) {
                    for l in &mut row[x0..x1] {
                        *l = l.max(*reach);
                    }
                }
            }
            limits.map(|l| scene.ray_instances(camera_in_world, rays, &l)).transpose()
        })
        .collect::<Result<_>>()?;
    let sx = config.frame[0] as f64 / config.view.width as f64;
    let sy = config.frame[1] as f64 / config.view.height as f64;
    for (index, view) in views.iter().enumerate() {
        let Some(view) = view else { continue };
        // Pixel bounds and counts per instance in this view.
        let mut boxes: BTreeMap<u32, [usize; 5]> = BTreeMap::new();
        for (k, &inst) in view.iter().enumerate() {
            if inst == 0 || !near.contains_key(&inst) {
                continue;
            }
            let (row, col) = (k / width, k % width);
            let b = boxes.entry(inst).or_insert([col, row, col, row, 0]);
            b[0] = b[0].min(col);
            b[1] = b[1].min(row);
            b[2] = b[2].max(col);
            b[3] = b[3].max(row);
            b[4] += 1;
        }
        for (inst, [c0, r0, c1, r1, count]) in boxes {
            if count < config.min_pixels {
                continue;
            }
            let x = (c0 as f64 * sx).floor() as i64;
            let y = (r0 as f64 * sy).floor() as i64;
            let w = ((c1 + 1) as f64 * sx).ceil() as i64 - x;
            let h = ((r1 + 1) as f64 * sy).ceil() as i64 - y;
            let entry = out.entry(inst).or_insert_with(|| BBoxObject {
                name: near.get(&inst).copied().unwrap_or("object").to_owned(),
                visible_pos: Vec::new(),
                bbox2d: Vec::new(),
            });
            entry.visible_pos.push(index as u32);
            entry.bbox2d.push([x, y, w, h]);
        }
    }
    Ok(out.into_iter().map(|(k, v)| (k.to_string(), v)).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::house::HouseConfig;
    use crate::navgraph::{GraphConfig, NavGraph};

    /// The visibility rule by brute force: count instance ids in the fully rendered views.
    fn reference(
        scene: &Scene,
        house: &House,
        camera: [f64; 3],
        config: &BBoxConfig,
    ) -> BTreeMap<u32, Vec<[usize; 5]>> {
        let near: Vec<u32> =
            house.objects.iter().filter(|o| o.distance_to(camera) < config.max_distance).map(|o| o.instance).collect();
        let mut out: BTreeMap<u32, Vec<[usize; 5]>> = BTreeMap::new();
        for (index, view) in scene.render_views(camera, &config.view).unwrap().iter().enumerate() {
            let mut boxes: BTreeMap<u32, [usize; 5]> = BTreeMap::new();
            for (k, &inst) in view.instance.iter().enumerate() {
                if inst == 0 || !near.contains(&inst) {
                    continue;
                }
                let (row, col) = (k / view.width, k % view.width);
                let b = boxes.entry(inst).or_insert([col, row, col, row, 0]);
                *b = [b[0].min(col), b[1].min(row), b[2].max(col), b[3].max(row), b[4] + 1];
            }
            for (inst, b) in boxes {
                if b[4] >= config.min_pixels {
                    out.entry(inst).or_default().push([index, b[0], b[1], b[2], b[3]]);
                }
            }
        }
        out
    }

    #[test]
    fn culled_instance_rendering_equals_full_rendering() {
        // Native resolution boxes, so pixel bounds compare one to one.
        let config = BBoxConfig {
            view: ViewConfig { width: 40, height: 30, vfov_degrees: 60.0 },
            frame: [40, 30],
            ..Default::default()
        };
        let mut checked = 0;
        let big = HouseConfig { rooms: [14, 22], ..HouseConfig::default() };
        for (seed, house_config) in [(0, HouseConfig::default()), (1, HouseConfig::default()), (2, big)] {
            let house = House::generate("BBoxScan001", seed, &house_config).unwrap();
            let graph = NavGraph::build(&house, seed, &GraphConfig::default()).unwrap();
            let scene = Scene::new(&house);
            for vp in graph.viewpoints.iter().step_by(3) {
                let fast = viewpoint_bboxes(&scene, &house, vp.position, &config).unwrap();
                let slow = reference(&scene, &house, vp.position, &config);
                let fast: BTreeMap<u32, Vec<[usize; 5]>> = fast
                    .into_iter()
                    .map(|(id, o)| {
                        let boxes = o
                            .visible_pos
                            .iter()
                            .zip(&o.bbox2d)
                            .map(|(&v, b)| {
                                let [x, y, w, h] = b.map(|c| c as usize);
                                [v as usize, x, y, x + w - 1, y + h - 1]
                            })
                            .collect();
                        (id.parse().unwrap(), boxes)
                    })
                    .collect();
                assert_eq!(fast, slow, "house {seed}, viewpoint {}", vp.id);
                checked += 1;
            }
        }
        assert!(checked > 10);
    }
}

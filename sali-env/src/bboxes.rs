//! REVERIE object visibility (`BBoxes.json`) from the renderer's instance ids: per viewpoint, every object within
//! 3 m of the camera with the discrete views it appears in and its 2-D box in each, in 640 × 480 view pixels.

use std::collections::BTreeMap;

use sali_eval::BBoxObject;

use crate::error::Result;
use crate::house::House;
use crate::render::{NUM_VIEWS, Scene, ViewConfig};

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

/// The objects visible from `camera_in_world`, keyed by instance id (as a string, like the released file).
pub fn viewpoint_bboxes(
    scene: &Scene,
    house: &House,
    camera_in_world: [f64; 3],
    config: &BBoxConfig,
) -> Result<BTreeMap<String, BBoxObject>> {
    let near: BTreeMap<u32, &str> = house
        .objects
        .iter()
        .filter(|o| o.distance_to(camera_in_world) < config.max_distance)
        .map(|o| (o.instance, o.name.as_str()))
        .collect();
    let mut out: BTreeMap<u32, BBoxObject> = BTreeMap::new();
    if near.is_empty() {
        return Ok(BTreeMap::new());
    }
    let views = scene.render_views(camera_in_world, &config.view)?;
    let sx = config.frame[0] as f64 / config.view.width as f64;
    let sy = config.frame[1] as f64 / config.view.height as f64;
    for (index, view) in views.iter().enumerate().take(NUM_VIEWS) {
        // Pixel bounds and counts per instance in this view.
        let mut boxes: BTreeMap<u32, [usize; 5]> = BTreeMap::new();
        for (k, &inst) in view.instance.iter().enumerate() {
            if inst == 0 || !near.contains_key(&inst) {
                continue;
            }
            let (row, col) = (k / view.width, k % view.width);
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

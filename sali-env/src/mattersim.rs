//! The Matterport3D Simulator's discrete action space on real connectivity, bit for bit: its navigable locations
//! (`Simulator.cpp` `populateNavigable`), its camera snapping (`setHeadingElevation` with discretised views), its
//! `makeAction`, and DUET's candidate lists built from them (`R2RNavBatch.make_candidate`, fresh and cached).
//!
//! Why a second rule beside [`crate::Simulator`]'s: DUET's policy reads MatterSim's candidates, and MatterSim builds
//! them its own way. A neighbour is visible in a view when its relative heading is within vfov · 640/480 / 2 = 40°
//! (not the pinhole 37.6°), elevation ignored; a candidate is attached to the view minimising
//! √(Δheading² + Δelevation²) with Δelevation measured from that view's own pitch; candidates keep the order in
//! which DUET's 36-view sweep first sees them. Positions and the vector maths are f32 (glm `vec3`, the pose parsed
//! as `asFloat`), the relative heading is an f32 `atan2f`, everything else is f64, and this module does every
//! operation in the same order and precision, so `../shared/reference/mattersim/` is reproduced bit for bit
//! (`tests/mattersim_reference.rs`). `atan2f` is the platform libm's (`f32::atan2`): glibc's on
//! x86_64-unknown-linux-gnu, as MatterSim's; another libm may differ by one ulp in a relative heading, which never
//! changed a visibility, an order, a `pointId` or an `idx` in the reference.
//!
//! The procedural world keeps [`crate::Simulator`]'s rule (graph neighbours, nearest view): its graphs are built by
//! `sali-env` itself with walkable edges only, and its policies are trained and evaluated on that rule; MatterSim's
//! rule is for real Matterport connectivity and for checkpoints trained on it (DUET's).

use std::collections::HashMap;
use std::f64::consts::{FRAC_PI_2, PI, TAU};
use std::path::Path;

use sali_eval::ViewpointRecord;
use sali_eval::connectivity::{connectivity_path, read_records};

use crate::error::{EnvError, Result};
use crate::render::view_angles;

/// MatterSim's heading increment, `M_PI * 2.0 / 12` (equal to `math.radians(30)` bit for bit).
pub const HEADING_INCREMENT: f64 = PI * 2.0 / 12.0;
/// MatterSim's elevation increment, `M_PI / 6.0`.
pub const ELEVATION_INCREMENT: f64 = PI / 6.0;
/// The 36 discrete views DUET sweeps.
const VIEWS: usize = 36;

/// DUET's camera settings: 640 × 480, vertical field of view 60°.
const WIDTH: f64 = 640.0;
const HEIGHT: f64 = 480.0;

/// cos of MatterSim's half horizontal field of view, `cos(vfov * width / height / 2)` (40°, in double).
fn cos_half_hfov() -> f64 {
    (60f64.to_radians() * WIDTH / HEIGHT / 2.0).cos()
}

/// The camera of a MatterSim state with discretised views: heading and elevation on the 30° grid, and the view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MatterSimCamera {
    /// Heading, radians in [0, 2π) (from +y, turning right), `step · HEADING_INCREMENT`.
    pub heading: f64,
    /// Elevation: −π/6, 0 or +π/6.
    pub elevation: f64,
    /// `viewIndex` = heading step + 12 · elevation row.
    pub view_index: usize,
}

impl MatterSimCamera {
    /// `setHeadingElevation` with discretised views: the heading wrapped by `fmod` (then +2π while negative) and
    /// snapped by `lround` (half away from zero: 15° goes to view 13), 12 → 0; the elevation to its row by
    /// ±π/12. Refuses a non-finite angle.
    pub fn snap(heading: f64, elevation: f64) -> Result<Self> {
        if !heading.is_finite() || !elevation.is_finite() {
            return Err(EnvError::config(format!("camera heading {heading} / elevation {elevation} is not finite")));
        }
        // Rust's `%` on f64 is C's fmod; `round` is half away from zero, as `lround`.
        let mut h = heading % TAU;
        while h < 0.0 {
            h += TAU;
        }
        let mut step = (h / HEADING_INCREMENT).round() as usize;
        if step == 12 {
            step = 0;
        }
        let heading = step as f64 * HEADING_INCREMENT;
        let (elevation, row) = if elevation < -ELEVATION_INCREMENT / 2.0 {
            (-ELEVATION_INCREMENT, 0)
        } else if elevation > ELEVATION_INCREMENT / 2.0 {
            (ELEVATION_INCREMENT, 2)
        } else {
            (0.0, 1)
        };
        Ok(Self { heading, elevation, view_index: step + 12 * row })
    }

    /// The camera DUET's teleport leaves after a move seen in view `point_id`: `newEpisode` at heading
    /// `(p % 12) · radians(30)` and elevation `(p // 12 − 1) · radians(30)`, snapped.
    pub fn duet_view(point_id: usize) -> Result<Self> {
        if point_id >= VIEWS {
            return Err(EnvError::config(format!("pointId {point_id} is not < 36")));
        }
        let (heading, elevation) = view_angles(point_id);
        Self::snap(heading, elevation)
    }

    /// The camera of view `ix` of DUET's sweep (`newEpisode(0, −30°)` then `makeAction` right / up).
    fn sweep(ix: usize) -> Self {
        let elevation = [-ELEVATION_INCREMENT, 0.0, ELEVATION_INCREMENT][ix / 12];
        Self { heading: (ix % 12) as f64 * HEADING_INCREMENT, elevation, view_index: ix }
    }
}

/// One of MatterSim's `navigableLocations` (index 0 is the current viewpoint, all zeros).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavigableLocation {
    /// Index of the viewpoint in the scan's connectivity array (`ix`).
    pub ix: usize,
    /// Heading of the direction to it relative to the camera, radians (positive = to the right); an f32
    /// `atan2f` value.
    pub rel_heading: f32,
    /// Elevation of the direction relative to the camera's, radians (double).
    pub rel_elevation: f64,
    /// Camera-to-camera distance, metres (f32).
    pub rel_distance: f32,
    /// Its camera centre in the world frame (the pose's translation parsed as f32).
    pub position_in_world: [f32; 3],
}

/// One entry of DUET's `ob['candidate']` on a fresh (unbuffered) `make_candidate` call.
#[derive(Debug, Clone, PartialEq)]
pub struct DuetCandidate {
    /// Index of the viewpoint in the connectivity array (the id is [`MatterSimScan::id`]).
    pub ix: usize,
    /// The view it is attached to (`pointId`).
    pub point_id: usize,
    /// Its rank + 1 in that view's navigable list (`idx`, the `makeAction` index).
    pub idx: usize,
    /// `(sweep heading − base heading) + rel_heading`, radians.
    pub heading: f64,
    /// `(sweep elevation − base elevation) + rel_elevation`, radians.
    pub elevation: f64,
    /// `sweep heading + rel_heading` (absolute, not wrapped).
    pub normalized_heading: f64,
    /// `sweep elevation + rel_elevation` (absolute).
    pub normalized_elevation: f64,
    /// √(rel_heading² + rel_elevation²) in the attached view (an angle, radians, not metres).
    pub distance: f64,
    /// Its camera centre (f32).
    pub position_in_world: [f32; 3],
}

/// One entry of DUET's candidate list served from `buffered_state_dict` (a revisit): DUET rebuilds the angles
/// from the normalised ones, a different double rounding, and keeps no distance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CachedDuetCandidate {
    /// As [`DuetCandidate::ix`].
    pub ix: usize,
    /// As [`DuetCandidate::point_id`].
    pub point_id: usize,
    /// As [`DuetCandidate::idx`].
    pub idx: usize,
    /// `normalized_heading − base heading`.
    pub heading: f64,
    /// `normalized_elevation − base elevation`.
    pub elevation: f64,
    /// As [`DuetCandidate::normalized_heading`] (DUET keeps it inside the buffer).
    pub normalized_heading: f64,
    /// As [`DuetCandidate::normalized_elevation`].
    pub normalized_elevation: f64,
    /// Its camera centre (f32).
    pub position_in_world: [f32; 3],
}

impl DuetCandidate {
    /// The entry as a later visit with the agent at view `view_index` gets it from DUET's buffer.
    pub fn cached(&self, view_index: usize) -> CachedDuetCandidate {
        let (base_heading, base_elevation) = view_angles(view_index);
        CachedDuetCandidate {
            ix: self.ix,
            point_id: self.point_id,
            idx: self.idx,
            heading: self.normalized_heading - base_heading,
            elevation: self.normalized_elevation - base_elevation,
            normalized_heading: self.normalized_heading,
            normalized_elevation: self.normalized_elevation,
            position_in_world: self.position_in_world,
        }
    }
}

/// One scan's connectivity as MatterSim holds it: ids, f32 positions, `included`, and each viewpoint's own
/// `unobstructed` row (MatterSim does not symmetrise it).
#[derive(Debug, Clone)]
pub struct MatterSimScan {
    scan: String,
    ids: Vec<String>,
    index: HashMap<String, usize>,
    positions: Vec<[f32; 3]>,
    included: Vec<bool>,
    unobstructed: Vec<Vec<bool>>,
}

impl MatterSimScan {
    /// Read `<dir>/<scan>_connectivity.json`.
    pub fn load(dir: &Path, scan: &str) -> Result<Self> {
        let path = connectivity_path(dir, scan);
        if !path.exists() {
            return Err(EnvError::UnknownScan { scan: scan.into() });
        }
        Self::from_records(scan, &read_records(&path)?)
    }

    /// From parsed records; every `unobstructed` row must have one entry per record.
    pub fn from_records(scan: &str, records: &[ViewpointRecord]) -> Result<Self> {
        let n = records.len();
        if let Some((k, r)) = records.iter().enumerate().find(|(_, r)| r.unobstructed.len() != n) {
            return Err(EnvError::InvalidScanGraph {
                scan: scan.into(),
                message: format!(
                    "viewpoint {} (record {k}) has {} unobstructed entries for {n} records",
                    r.image_id,
                    r.unobstructed.len()
                ),
            });
        }
        let mut index = HashMap::with_capacity(n);
        for (k, r) in records.iter().enumerate() {
            if index.insert(r.image_id.clone(), k).is_some() {
                return Err(EnvError::InvalidScanGraph {
                    scan: scan.into(),
                    message: format!("viewpoint {} appears twice", r.image_id),
                });
            }
        }
        Ok(Self {
            scan: scan.into(),
            ids: records.iter().map(|r| r.image_id.clone()).collect(),
            index,
            // jsoncpp's `asFloat`: decimal → double → float.
            positions: records.iter().map(|r| [r.pose[3] as f32, r.pose[7] as f32, r.pose[11] as f32]).collect(),
            included: records.iter().map(|r| r.included).collect(),
            unobstructed: records.iter().map(|r| r.unobstructed.clone()).collect(),
        })
    }

    /// The scan id.
    pub fn scan(&self) -> &str {
        &self.scan
    }

    /// The id of viewpoint `ix`.
    pub fn id(&self, ix: usize) -> &str {
        &self.ids[ix]
    }

    /// Number of records.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// Whether the scan has no record.
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// The index of `viewpoint`, or [`EnvError::UnknownViewpoint`].
    pub fn index_of(&self, viewpoint: &str) -> Result<usize> {
        self.index
            .get(viewpoint)
            .copied()
            .ok_or_else(|| EnvError::UnknownViewpoint { scan: self.scan.clone(), viewpoint: viewpoint.into() })
    }

    /// The f32 camera centre of viewpoint `ix`.
    pub fn position_in_world(&self, ix: usize) -> [f32; 3] {
        self.positions[ix]
    }

    /// `populateNavigable` at viewpoint `k` with camera `heading` / `elevation` (any values: MatterSim computes
    /// the list from the state's angles): the current location, then every included viewpoint of `k`'s
    /// unobstructed row within 40° of the heading, sorted by √(rel_heading² + rel_elevation²).
    pub fn navigable(&self, k: usize, heading: f64, elevation: f64) -> Vec<NavigableLocation> {
        let cur = self.positions[k];
        let mut out = vec![NavigableLocation {
            ix: k,
            rel_heading: 0.0,
            rel_elevation: 0.0,
            rel_distance: 0.0,
            position_in_world: cur,
        }];
        let adjusted = FRAC_PI_2 - heading;
        // The camera direction is computed in double and stored as float.
        let (cx, cy) = (adjusted.cos() as f32, adjusted.sin() as f32);
        let cos_half = cos_half_hfov();
        for (i, &p) in self.positions.iter().enumerate() {
            if i == k || !(self.unobstructed[k][i] && self.included[i]) {
                continue;
            }
            let (dx, dy, dz) = (p[0] - cur[0], p[1] - cur[1], p[2] - cur[2]);
            let rel_distance = ((dx * dx + dy * dy) + dz * dz).sqrt();
            // glm's dot of the horizontal vec3 (z = 0): the `+ 0` turns −0 into +0.
            let sq = (dx * dx + dy * dy) + 0.0;
            let len_xy = sq.sqrt();
            let rel_elevation = f64::from(dz).atan2(f64::from(len_xy)) - elevation;
            let inv = 1.0f32 / sq.sqrt();
            let (nx, ny) = (dx * inv, dy * inv);
            let cos_angle = (nx * cx + ny * cy) + 0.0;
            if f64::from(cos_angle) >= cos_half {
                let rel_heading = (dx * cy - dy * cx).atan2(dx * cx + dy * cy);
                out.push(NavigableLocation { ix: i, rel_heading, rel_elevation, rel_distance, position_in_world: p });
            }
        }
        // `std::sort` on the angular distance; no two keys are equal in the 90 scans, and a stable sort keeps the
        // current location (key 0) first.
        out.sort_by(|a, b| angular_distance(a).total_cmp(&angular_distance(b)));
        out
    }

    /// DUET's fresh candidate list at viewpoint `k` for an agent at view `view_index`: for each of the 36 sweep
    /// views and each navigable location beyond the first, an entry is created the first time a viewpoint is seen
    /// and replaced (in place) only by a view with a strictly smaller angular distance.
    pub fn duet_candidates(&self, k: usize, view_index: usize) -> Vec<DuetCandidate> {
        let (base_heading, base_elevation) = view_angles(view_index);
        let mut out: Vec<DuetCandidate> = Vec::new();
        let mut slot: HashMap<usize, usize> = HashMap::new();
        for ix in 0..VIEWS {
            let cam = MatterSimCamera::sweep(ix);
            let (heading, elevation) = (cam.heading - base_heading, cam.elevation - base_elevation);
            for (j, r) in self.navigable(k, cam.heading, cam.elevation).iter().enumerate().skip(1) {
                let rh = f64::from(r.rel_heading);
                let distance = (rh * rh + r.rel_elevation * r.rel_elevation).sqrt();
                let entry = DuetCandidate {
                    ix: r.ix,
                    point_id: ix,
                    idx: j,
                    heading: heading + rh,
                    elevation: elevation + r.rel_elevation,
                    normalized_heading: cam.heading + rh,
                    normalized_elevation: cam.elevation + r.rel_elevation,
                    distance,
                    position_in_world: r.position_in_world,
                };
                match slot.get(&r.ix) {
                    None => {
                        slot.insert(r.ix, out.len());
                        out.push(entry);
                    }
                    Some(&s) if distance < out[s].distance => out[s] = entry,
                    Some(_) => {}
                }
            }
        }
        out
    }
}

fn angular_distance(r: &NavigableLocation) -> f64 {
    let rh = f64::from(r.rel_heading);
    (rh * rh + r.rel_elevation * r.rel_elevation).sqrt()
}

/// A MatterSim agent on one scan: `newEpisode` and `makeAction` with discretised views.
#[derive(Debug, Clone)]
pub struct MatterSimState {
    /// Index of the current viewpoint.
    pub ix: usize,
    /// The camera.
    pub camera: MatterSimCamera,
    /// `navigableLocations` for this state.
    pub navigable: Vec<NavigableLocation>,
}

impl MatterSimState {
    /// `newEpisode(scan, viewpoint, heading, elevation)`.
    pub fn new_episode(scan: &MatterSimScan, viewpoint: &str, heading: f64, elevation: f64) -> Result<Self> {
        let ix = scan.index_of(viewpoint)?;
        let camera = MatterSimCamera::snap(heading, elevation)?;
        Ok(Self { ix, camera, navigable: scan.navigable(ix, camera.heading, camera.elevation) })
    }

    /// `makeAction(index, heading, elevation)`: move to `navigableLocations[index]`, then turn by one increment
    /// in the sign of each angle (0 stays), snap, and recompute the list. An index past the list is refused.
    pub fn make_action(&mut self, scan: &MatterSimScan, index: usize, heading: f64, elevation: f64) -> Result<()> {
        let target = self.navigable.get(index).ok_or_else(|| {
            EnvError::config(format!(
                "makeAction index {index} at {}/{}: {} navigable locations",
                scan.scan(),
                scan.id(self.ix),
                self.navigable.len()
            ))
        })?;
        let sign = |v: f64, inc: f64| {
            if v > 0.0 {
                inc
            } else if v < 0.0 {
                -inc
            } else {
                v
            }
        };
        self.ix = target.ix;
        self.camera = MatterSimCamera::snap(
            self.camera.heading + sign(heading, HEADING_INCREMENT),
            self.camera.elevation + sign(elevation, ELEVATION_INCREMENT),
        )?;
        self.navigable = scan.navigable(self.ix, self.camera.heading, self.camera.elevation);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn snapping_rounds_half_away_from_zero_and_wraps() {
        // 15° is exactly half a step: MatterSim's lround goes up (Python's round would go down).
        assert_eq!(MatterSimCamera::snap(15f64.to_radians(), 0.0).expect("snap").view_index, 13);
        assert_eq!(MatterSimCamera::snap(345f64.to_radians(), 0.0).expect("snap").view_index, 12);
        assert_eq!(MatterSimCamera::snap(-HEADING_INCREMENT, 0.3).expect("snap").view_index, 35);
        assert_eq!(MatterSimCamera::snap(4.0 * PI + 0.1, -0.3).expect("snap").view_index, 0);
        assert!(MatterSimCamera::snap(f64::NAN, 0.0).is_err());
        assert!(MatterSimCamera::duet_view(36).is_err());
    }
}

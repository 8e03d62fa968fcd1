//! Houses: the scene description (rooms, walls, doors, objects), its JSON form and its validation.
//!
//! A house is a rectangle tiled by axis-aligned rooms, each of a Matterport region type. Walls stand on the room
//! boundaries, with door gaps between adjacent rooms; floor at z = 0, ceiling at `ceiling_height`. Objects are boxes
//! and vertical cylinders. A house serialises to JSON (`houses/<scan>.json`) with everything needed to re-render it.
//! [`House::generate`] (the private `floorplan` and `furnish` modules) builds one from a seed.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{EnvError, Result, read_file, write_file};
pub use crate::floorplan::HouseConfig;
use crate::priors::{OBJECT_KINDS, RoomType};
use crate::semantics::NUM_CLASSES;

/// An axis-aligned rectangle on the floor plane, metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Rect {
    /// Lower corner (x, y).
    pub min: [f64; 2],
    /// Upper corner (x, y).
    pub max: [f64; 2],
}

impl Rect {
    /// A rectangle from its corners.
    pub fn new(min: [f64; 2], max: [f64; 2]) -> Self {
        Self { min, max }
    }

    /// Extent along x.
    pub fn width(&self) -> f64 {
        self.max[0] - self.min[0]
    }

    /// Extent along y.
    pub fn depth(&self) -> f64 {
        self.max[1] - self.min[1]
    }

    /// Area in m².
    pub fn area(&self) -> f64 {
        self.width() * self.depth()
    }

    /// The rectangle grown by `margin` on every side (shrunk when negative).
    pub fn grow(&self, margin: f64) -> Rect {
        Rect::new([self.min[0] - margin, self.min[1] - margin], [self.max[0] + margin, self.max[1] + margin])
    }

    /// Whether `point` lies inside (boundary included).
    pub fn contains(&self, point: [f64; 2]) -> bool {
        (self.min[0]..=self.max[0]).contains(&point[0]) && (self.min[1]..=self.max[1]).contains(&point[1])
    }

    /// Whether `other` lies inside.
    pub fn contains_rect(&self, other: &Rect) -> bool {
        self.contains(other.min) && self.contains(other.max)
    }

    /// Whether the interiors overlap.
    pub fn overlaps(&self, other: &Rect) -> bool {
        self.min[0] < other.max[0]
            && other.min[0] < self.max[0]
            && self.min[1] < other.max[1]
            && other.min[1] < self.max[1]
    }

    /// Distance from `point` to the rectangle (0 inside).
    pub fn distance_to(&self, point: [f64; 2]) -> f64 {
        let dx = (self.min[0] - point[0]).max(point[0] - self.max[0]).max(0.0);
        let dy = (self.min[1] - point[1]).max(point[1] - self.max[1]).max(0.0);
        dx.hypot(dy)
    }

    /// Centre point.
    pub fn center(&self) -> [f64; 2] {
        [(self.min[0] + self.max[0]) / 2.0, (self.min[1] + self.max[1]) / 2.0]
    }

    /// Whether the 2-D segment `a`–`b` intersects the rectangle (slab test).
    pub fn intersects_segment(&self, a: [f64; 2], b: [f64; 2]) -> bool {
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        for axis in 0..2 {
            let d = b[axis] - a[axis];
            if d.abs() < 1e-12 {
                if a[axis] < self.min[axis] || a[axis] > self.max[axis] {
                    return false;
                }
                continue;
            }
            let (mut lo, mut hi) = ((self.min[axis] - a[axis]) / d, (self.max[axis] - a[axis]) / d);
            if lo > hi {
                std::mem::swap(&mut lo, &mut hi);
            }
            t0 = t0.max(lo);
            t1 = t1.min(hi);
            if t0 > t1 {
                return false;
            }
        }
        true
    }

    fn is_valid(&self) -> bool {
        self.min.iter().chain(&self.max).all(|v| v.is_finite())
            && self.min[0] < self.max[0]
            && self.min[1] < self.max[1]
    }
}

/// A solid: an axis-aligned box or a vertical cylinder, world frame, metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Shape {
    /// Axis-aligned box.
    Box {
        /// Lower corner.
        min: [f64; 3],
        /// Upper corner.
        max: [f64; 3],
    },
    /// Vertical cylinder.
    Cylinder {
        /// Axis position (x, y).
        center: [f64; 2],
        /// Radius.
        radius: f64,
        /// Bottom and top heights.
        z: [f64; 2],
    },
}

impl Shape {
    /// Footprint on the floor plane.
    pub fn footprint(&self) -> Rect {
        match *self {
            Shape::Box { min, max } => Rect::new([min[0], min[1]], [max[0], max[1]]),
            Shape::Cylinder { center, radius, .. } => {
                Rect::new([center[0] - radius, center[1] - radius], [center[0] + radius, center[1] + radius])
            }
        }
    }

    /// Bottom and top heights.
    pub fn z_range(&self) -> [f64; 2] {
        match *self {
            Shape::Box { min, max } => [min[2], max[2]],
            Shape::Cylinder { z, .. } => z,
        }
    }

    /// Distance from a point to the solid (0 inside).
    pub fn distance_to(&self, point_in_world: [f64; 3]) -> f64 {
        let [z0, z1] = self.z_range();
        let dz = (z0 - point_in_world[2]).max(point_in_world[2] - z1).max(0.0);
        let dxy = match *self {
            Shape::Box { .. } => self.footprint().distance_to([point_in_world[0], point_in_world[1]]),
            Shape::Cylinder { center, radius, .. } => {
                ((point_in_world[0] - center[0]).hypot(point_in_world[1] - center[1]) - radius).max(0.0)
            }
        };
        dxy.hypot(dz)
    }

    fn is_valid(&self) -> bool {
        match *self {
            Shape::Box { min, max } => min.iter().chain(&max).all(|v| v.is_finite()) && (0..3).all(|i| min[i] < max[i]),
            Shape::Cylinder { center, radius, z } => {
                center.iter().chain(&z).all(|v| v.is_finite()) && radius.is_finite() && radius > 0.0 && z[0] < z[1]
            }
        }
    }
}

/// One room: a region of a Matterport type bounded by wall centre lines.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Room {
    /// Room index in the house.
    pub id: u32,
    /// Region type.
    pub room_type: RoomType,
    /// Rectangle between the wall centre lines.
    pub rect: Rect,
}

/// Orientation of a wall line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum WallAxis {
    /// The wall runs along x at a fixed y.
    X,
    /// The wall runs along y at a fixed x.
    Y,
}

/// A doorway between two rooms: a gap in the wall line `axis` at coordinate `at`, over `span`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Door {
    /// Instance id of its frame (an object named `door`).
    pub instance: u32,
    /// The two rooms it joins.
    pub rooms: [u32; 2],
    /// Orientation of the wall it is in.
    pub axis: WallAxis,
    /// Fixed coordinate of that wall (y for [`WallAxis::X`], x for [`WallAxis::Y`]).
    pub at: f64,
    /// Extent of the gap along the wall.
    pub span: [f64; 2],
    /// Height of the opening.
    pub height: f64,
}

impl Door {
    /// Centre of the opening on the floor plane.
    pub fn center(&self) -> [f64; 2] {
        let s = (self.span[0] + self.span[1]) / 2.0;
        match self.axis {
            WallAxis::X => [s, self.at],
            WallAxis::Y => [self.at, s],
        }
    }
}

/// A furnishing (or door frame, or window) with its instance id.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Object {
    /// Instance id, unique in the house, ≥ 1 (0 is structure).
    pub instance: u32,
    /// Fine-grained name (what instructions say).
    pub name: String,
    /// mpcat40 id (what semantics say).
    pub category: u8,
    /// Room it belongs to.
    pub room: u32,
    /// Its solids (one for furniture; jambs and header for a door frame).
    pub shapes: Vec<Shape>,
}

impl Object {
    /// Distance from a point to the object.
    pub fn distance_to(&self, point_in_world: [f64; 3]) -> f64 {
        self.shapes.iter().map(|s| s.distance_to(point_in_world)).fold(f64::INFINITY, f64::min)
    }

    /// Union of the footprints.
    pub fn footprint(&self) -> Rect {
        let mut r = self.shapes.first().map_or(Rect::new([0.0; 2], [0.0; 2]), Shape::footprint);
        for s in self.shapes.iter().skip(1) {
            let f = s.footprint();
            r = Rect::new(
                [r.min[0].min(f.min[0]), r.min[1].min(f.min[1])],
                [r.max[0].max(f.max[0]), r.max[1].max(f.max[1])],
            );
        }
        r
    }

    /// Whether it stands on the floor (and so blocks walking).
    pub fn on_floor(&self) -> bool {
        self.shapes.iter().any(|s| s.z_range()[0] < 0.3)
    }
}

/// A straight piece of wall, as a box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wall {
    /// Orientation.
    pub axis: WallAxis,
    /// The solid.
    pub shape: Shape,
}

/// A whole house.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct House {
    /// Scan id (11 alphanumerics, like Matterport's).
    pub scan: String,
    /// Seed it was generated from.
    pub seed: u64,
    /// Outer rectangle (wall centre lines).
    pub bounds: Rect,
    /// Ceiling height, metres.
    pub ceiling_height: f64,
    /// Wall thickness, metres.
    pub wall_thickness: f64,
    /// Rooms, tiling `bounds`.
    pub rooms: Vec<Room>,
    /// Doorways.
    pub doors: Vec<Door>,
    /// Objects, including door frames and windows.
    pub objects: Vec<Object>,
}

impl House {
    /// Read and validate `houses/<scan>.json`.
    pub fn load(path: &Path) -> Result<Self> {
        let bytes = read_file(path)?;
        Self::from_json_bytes(path, &bytes)
    }

    /// Parse and validate the bytes of a house JSON (`path` names it in errors).
    pub fn from_json_bytes(path: &Path, bytes: &[u8]) -> Result<Self> {
        let house: House = serde_json::from_slice(bytes).map_err(|e| EnvError::json(path, &e))?;
        house.validate()?;
        Ok(house)
    }

    /// Write as pretty JSON.
    pub fn save(&self, path: &Path) -> Result<()> {
        write_file(path, &self.to_json())
    }

    /// Pretty JSON bytes (deterministic).
    pub fn to_json(&self) -> Vec<u8> {
        let mut bytes = serde_json::to_vec_pretty(self).unwrap_or_default();
        bytes.push(b'\n');
        bytes
    }

    /// Check that the scene is well formed: finite numbers, non-degenerate solids, rooms inside the bounds,
    /// references to existing rooms, unique positive instance ids, valid mpcat40 ids.
    pub fn validate(&self) -> Result<()> {
        let bad = |message: String| Err(EnvError::InvalidHouse { scan: self.scan.clone(), message });
        if self.scan.is_empty() || self.scan.contains('_') {
            return bad(format!("scan id {:?} must be non-empty and contain no '_'", self.scan));
        }
        if !self.bounds.is_valid() {
            return bad(format!("degenerate or non-finite bounds {:?}", self.bounds));
        }
        // The renderer grids the plan in 0.5 m cells and stores room ids in a byte.
        if self.bounds.width() > 1000.0 || self.bounds.depth() > 1000.0 {
            return bad(format!("bounds {:?} are larger than 1 km", self.bounds));
        }
        if self.rooms.len() > 254 {
            return bad(format!("{} rooms (at most 254)", self.rooms.len()));
        }
        if !(self.ceiling_height.is_finite() && self.ceiling_height > 0.5) {
            return bad(format!("ceiling height {} is not a finite height above 0.5 m", self.ceiling_height));
        }
        if !(self.wall_thickness.is_finite() && self.wall_thickness > 0.0 && self.wall_thickness < 1.0) {
            return bad(format!("wall thickness {} is not in (0, 1) m", self.wall_thickness));
        }
        if self.rooms.is_empty() {
            return bad("no rooms".into());
        }
        for (i, room) in self.rooms.iter().enumerate() {
            if room.id as usize != i {
                return bad(format!("room {i} has id {} (ids must be 0..n in order)", room.id));
            }
            if !room.rect.is_valid() || !self.bounds.grow(1e-6).contains_rect(&room.rect) {
                return bad(format!("room {i} rectangle {:?} is degenerate or outside the bounds", room.rect));
            }
        }
        let mut instances = std::collections::HashSet::new();
        for door in &self.doors {
            if door.rooms.iter().any(|&r| r as usize >= self.rooms.len()) {
                return bad(format!("door {} joins unknown room(s) {:?}", door.instance, door.rooms));
            }
            if !(door.at.is_finite() && door.span.iter().all(|v| v.is_finite()) && door.span[0] < door.span[1]) {
                return bad(format!("door {} has a degenerate or non-finite opening", door.instance));
            }
            if !(door.height.is_finite() && door.height > 0.0) {
                return bad(format!("door {} has height {}", door.instance, door.height));
            }
        }
        for obj in &self.objects {
            if obj.instance == 0 || !instances.insert(obj.instance) {
                return bad(format!("object {:?}: instance id {} is 0 or repeated", obj.name, obj.instance));
            }
            if usize::from(obj.category) >= NUM_CLASSES {
                return bad(format!("object {}: mpcat40 id {} out of range", obj.instance, obj.category));
            }
            if obj.room as usize >= self.rooms.len() {
                return bad(format!("object {}: unknown room {}", obj.instance, obj.room));
            }
            if obj.shapes.is_empty() || !obj.shapes.iter().all(Shape::is_valid) {
                return bad(format!(
                    "object {} ({}): no shape, or a degenerate or non-finite one",
                    obj.instance, obj.name
                ));
            }
        }
        Ok(())
    }

    /// The room whose rectangle contains `point` (the first, on a shared boundary).
    pub fn room_at(&self, point: [f64; 2]) -> Option<&Room> {
        self.rooms.iter().find(|r| r.rect.contains(point))
    }

    /// An object by instance id.
    pub fn object(&self, instance: u32) -> Option<&Object> {
        self.objects.iter().find(|o| o.instance == instance)
    }

    /// The wall boxes: room boundaries merged per wall line, minus the door gaps, plus lintels above the doors.
    pub fn walls(&self) -> Vec<Wall> {
        let half = self.wall_thickness / 2.0;
        let mut lines: BTreeMap<(WallAxis, i64), Vec<[f64; 2]>> = BTreeMap::new();
        let key = |v: f64| (v * 1000.0).round() as i64;
        for room in &self.rooms {
            let r = room.rect;
            for (axis, at, span) in [
                (WallAxis::X, r.min[1], [r.min[0], r.max[0]]),
                (WallAxis::X, r.max[1], [r.min[0], r.max[0]]),
                (WallAxis::Y, r.min[0], [r.min[1], r.max[1]]),
                (WallAxis::Y, r.max[0], [r.min[1], r.max[1]]),
            ] {
                lines.entry((axis, key(at))).or_default().push([span[0] - half, span[1] + half]);
            }
        }
        let mut walls = Vec::new();
        let solid = |axis: WallAxis, at: f64, s: [f64; 2], z: [f64; 2]| match axis {
            WallAxis::X => Shape::Box { min: [s[0], at - half, z[0]], max: [s[1], at + half, z[1]] },
            WallAxis::Y => Shape::Box { min: [at - half, s[0], z[0]], max: [at + half, s[1], z[1]] },
        };
        for ((axis, at_key), mut spans) in lines {
            let at = at_key as f64 / 1000.0;
            spans.sort_by(|a, b| a[0].total_cmp(&b[0]));
            let mut merged: Vec<[f64; 2]> = Vec::new();
            for s in spans {
                match merged.last_mut() {
                    Some(last) if s[0] <= last[1] => last[1] = last[1].max(s[1]),
                    _ => merged.push(s),
                }
            }
            let gaps: Vec<&Door> = self.doors.iter().filter(|d| d.axis == axis && key(d.at) == at_key).collect();
            for span in merged {
                let mut pieces = vec![span];
                for gap in &gaps {
                    pieces = pieces
                        .into_iter()
                        .flat_map(|p| {
                            if gap.span[1] <= p[0] || gap.span[0] >= p[1] {
                                vec![p]
                            } else {
                                [[p[0], gap.span[0]], [gap.span[1], p[1]]]
                                    .into_iter()
                                    .filter(|q| q[1] - q[0] > 1e-6)
                                    .collect()
                            }
                        })
                        .collect();
                }
                for p in pieces {
                    walls.push(Wall { axis, shape: solid(axis, at, p, [0.0, self.ceiling_height]) });
                }
            }
            for gap in gaps {
                if gap.height < self.ceiling_height {
                    walls.push(Wall { axis, shape: solid(axis, at, gap.span, [gap.height, self.ceiling_height]) });
                }
            }
        }
        walls
    }
}

/// Every fine-grained name a house can contain (catalogue + door + window).
pub fn object_names() -> Vec<&'static str> {
    let mut names: Vec<&'static str> = OBJECT_KINDS.iter().map(|k| k.name).collect();
    names.extend(["door", "window"]);
    names
}

#[cfg(test)]
mod tests {
    use super::*;

    fn house(seed: u64) -> House {
        House::generate("TestScan001", seed, &HouseConfig::default()).unwrap()
    }

    #[test]
    fn door_gaps_are_open_walls() {
        let h = house(3);
        let walls = h.walls();
        for d in &h.doors {
            let c = d.center();
            let blocked = walls.iter().any(|w| {
                let Shape::Box { min, max } = w.shape else { return false };
                min[2] < 1.0 && (min[0]..=max[0]).contains(&c[0]) && (min[1]..=max[1]).contains(&c[1])
            });
            assert!(!blocked, "door {} is walled up", d.instance);
        }
    }

    #[test]
    fn json_round_trip_and_bad_input() {
        let h = house(5);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("h.json");
        h.save(&path).unwrap();
        assert_eq!(House::load(&path).unwrap(), h);

        std::fs::write(&path, b"{\"scan\": 3").unwrap();
        assert!(matches!(House::load(&path), Err(EnvError::Json { .. })));

        let mut broken = h.clone();
        broken.doors[0].rooms[1] = 99;
        std::fs::write(&path, broken.to_json()).unwrap();
        let err = House::load(&path).unwrap_err();
        assert!(matches!(&err, EnvError::InvalidHouse { message, .. } if message.contains("unknown room")), "{err}");

        let mut nan = h.clone();
        nan.objects[0].shapes[0] = Shape::Cylinder { center: [f64::NAN, 0.0], radius: 0.2, z: [0.0, 1.0] };
        assert!(matches!(nan.validate(), Err(EnvError::InvalidHouse { .. })));
        assert!(matches!(House::load(&dir.path().join("missing.json")), Err(EnvError::Io { .. })));
        let mut huge = h.clone();
        huge.bounds.max[0] = 5000.0;
        assert!(matches!(huge.validate(), Err(EnvError::InvalidHouse { message, .. }) if message.contains("1 km")));
        let mut empty = h.clone();
        empty.objects[0].shapes.clear();
        assert!(matches!(empty.validate(), Err(EnvError::InvalidHouse { .. })));
        assert_eq!(empty.objects[0].footprint(), Rect::new([0.0; 2], [0.0; 2]));
    }
}

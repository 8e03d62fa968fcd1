//! Houses: the scene description (rooms, walls, doors, objects) and its seeded generator.
//!
//! A house is a rectangle split into axis-aligned rooms (a binary space partition), each of a Matterport region
//! type. Walls stand on the room boundaries, with door gaps between adjacent rooms; floor at z = 0, ceiling at
//! `ceiling_height`. Objects are boxes and vertical cylinders placed by the room-type priors of [`crate::priors`].
//! A house serialises to JSON (`houses/<scan>.json`) with everything needed to re-render it.

use std::collections::BTreeMap;
use std::path::Path;

use rand::seq::{IndexedRandom, SliceRandom};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{EnvError, Result, read_file, write_file};
use crate::priors::{OBJECT_KINDS, ObjectKind, Placement, RoomType, ShapeKind, object_kind, priors};
use crate::semantics::{NUM_CLASSES, class, class_id};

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

/// Sizes and counts of generated houses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HouseConfig {
    /// Inclusive range of the number of rooms.
    pub rooms: [usize; 2],
    /// Mean floor area per room, m² (range).
    pub area_per_room: [f64; 2],
    /// Shortest side of a room, metres.
    pub min_room_side: f64,
    /// Ceiling height range, metres.
    pub ceiling_height: [f64; 2],
    /// Wall thickness, metres.
    pub wall_thickness: f64,
}

impl Default for HouseConfig {
    fn default() -> Self {
        Self {
            rooms: [4, 9],
            area_per_room: [14.0, 22.0],
            min_room_side: 2.0,
            ceiling_height: [2.5, 2.9],
            wall_thickness: 0.12,
        }
    }
}

fn uniform(rng: &mut ChaCha8Rng, range: [f64; 2]) -> f64 {
    if range[1] > range[0] { rng.random_range(range[0]..range[1]) } else { range[0] }
}

/// Round to centimetres, so that house files stay short and walls line up exactly.
fn cm(v: f64) -> f64 {
    (v * 100.0).round() / 100.0
}

impl House {
    /// Read and validate `houses/<scan>.json`.
    pub fn load(path: &Path) -> Result<Self> {
        let bytes = read_file(path)?;
        let house: House = serde_json::from_slice(&bytes).map_err(|e| EnvError::json(path, &e))?;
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

    /// Generate a house from a seed.
    pub fn generate(scan: &str, seed: u64, config: &HouseConfig) -> Result<House> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n_rooms = rng.random_range(config.rooms[0]..=config.rooms[1].max(config.rooms[0]));
        let mut house = House {
            scan: scan.to_owned(),
            seed,
            bounds: Rect::new([0.0; 2], [0.0; 2]),
            ceiling_height: cm(uniform(&mut rng, config.ceiling_height)),
            wall_thickness: config.wall_thickness,
            rooms: Vec::new(),
            doors: Vec::new(),
            objects: Vec::new(),
        };
        let rects = floor_plan(&mut rng, n_rooms, config);
        house.bounds = rects.iter().fold(rects[0], |a, r| {
            Rect::new(
                [a.min[0].min(r.min[0]), a.min[1].min(r.min[1])],
                [a.max[0].max(r.max[0]), a.max[1].max(r.max[1])],
            )
        });
        let types = assign_types(&mut rng, &rects);
        house.rooms = rects
            .iter()
            .zip(types)
            .enumerate()
            .map(|(i, (rect, room_type))| Room { id: i as u32, room_type, rect: *rect })
            .collect();
        let mut next_instance = 1u32;
        house.doors = place_doors(&mut rng, &house.rooms, &mut next_instance);
        if house.doors.len() + 1 < house.rooms.len() {
            return Err(EnvError::Generation {
                scan: scan.into(),
                message: "rooms could not all be joined by doors".into(),
            });
        }
        house.objects = door_frames(&house);
        let mut furnisher = Furnisher::new(&house);
        for room in &house.rooms {
            furnisher.furnish(&mut rng, &house, room, &mut next_instance);
        }
        house.objects.extend(furnisher.objects);
        house.validate()?;
        Ok(house)
    }
}

/// Binary space partition of a random rectangle into `n` rooms.
fn floor_plan(rng: &mut ChaCha8Rng, n: usize, config: &HouseConfig) -> Vec<Rect> {
    let area = n as f64 * uniform(rng, config.area_per_room);
    let aspect = uniform(rng, [1.1, 1.6]);
    let width = cm((area * aspect).sqrt());
    let depth = cm(area / width);
    let mut rects = vec![Rect::new([0.0, 0.0], [width, depth])];
    let min_side = config.min_room_side;
    while rects.len() < n {
        // Split the largest splittable rectangle across its longer side.
        let mut order: Vec<usize> = (0..rects.len()).collect();
        order.sort_by(|&a, &b| rects[b].area().total_cmp(&rects[a].area()));
        let Some(&i) = order.iter().find(|&&i| rects[i].width().max(rects[i].depth()) >= 2.0 * min_side) else {
            break;
        };
        let r = rects[i];
        let along_x = r.width() >= r.depth();
        let (lo, hi) = if along_x { (r.min[0], r.max[0]) } else { (r.min[1], r.max[1]) };
        let len = hi - lo;
        let fraction = uniform(rng, [0.35, 0.65]);
        let cut = cm((lo + len * fraction).clamp(lo + min_side, hi - min_side));
        let (a, b) = if along_x {
            (Rect::new(r.min, [cut, r.max[1]]), Rect::new([cut, r.min[1]], r.max))
        } else {
            (Rect::new(r.min, [r.max[0], cut]), Rect::new([r.min[0], cut], r.max))
        };
        rects[i] = a;
        rects.push(b);
    }
    rects
}

/// Room types for the rectangles: the four every home has, then draws from a pool; large types to large rooms,
/// a hallway (if drawn) to the most elongated room.
fn assign_types(rng: &mut ChaCha8Rng, rects: &[Rect]) -> Vec<RoomType> {
    use RoomType::*;
    let mut types = vec![LivingRoom, Kitchen, Bedroom, Bathroom];
    let pool = [
        (Bedroom, 3.0),
        (Bathroom, 2.0),
        (DiningRoom, 2.0),
        (Office, 1.5),
        (LaundryRoom, 1.2),
        (Closet, 1.0),
        (Hallway, 1.2),
        (Entryway, 0.8),
        (FamilyRoom, 0.6),
    ];
    let unique = [DiningRoom, Office, LaundryRoom, Hallway, Entryway, FamilyRoom];
    while types.len() < rects.len() {
        let candidates: Vec<(RoomType, f64)> =
            pool.iter().copied().filter(|(t, _)| !(unique.contains(t) && types.contains(t))).collect();
        let total: f64 = candidates.iter().map(|c| c.1).sum();
        let mut x = rng.random_range(0.0..total);
        let mut pick = candidates[0].0;
        for (t, w) in &candidates {
            if x < *w {
                pick = *t;
                break;
            }
            x -= w;
        }
        types.push(pick);
    }
    types.truncate(rects.len());
    types.shuffle(rng);
    types.sort_by_key(|t| t.size_class());
    let mut by_area: Vec<usize> = (0..rects.len()).collect();
    by_area.sort_by(|&a, &b| rects[b].area().total_cmp(&rects[a].area()).then(a.cmp(&b)));
    let mut assigned = vec![Bedroom; rects.len()];
    for (rank, &i) in by_area.iter().enumerate() {
        assigned[i] = types[rank];
    }
    let elongation = |r: &Rect| r.width().max(r.depth()) / r.width().min(r.depth());
    if let Some(h) = assigned.iter().position(|&t| t == Hallway) {
        let most = (0..rects.len())
            .filter(|&i| assigned[i].size_class() != crate::priors::SizeClass::Large)
            .max_by(|&a, &b| elongation(&rects[a]).total_cmp(&elongation(&rects[b])));
        if let Some(m) = most {
            assigned.swap(h, m);
        }
    }
    assigned
}

/// A wall shared by two rooms: orientation, coordinate and the overlap of their sides.
fn shared_wall(a: &Rect, b: &Rect) -> Option<(WallAxis, f64, [f64; 2])> {
    let eps = 1e-6;
    let overlap = |a0: f64, a1: f64, b0: f64, b1: f64| [a0.max(b0), a1.min(b1)];
    if (a.max[0] - b.min[0]).abs() < eps || (b.max[0] - a.min[0]).abs() < eps {
        let at = if (a.max[0] - b.min[0]).abs() < eps { a.max[0] } else { a.min[0] };
        let span = overlap(a.min[1], a.max[1], b.min[1], b.max[1]);
        return (span[1] - span[0] > eps).then_some((WallAxis::Y, at, span));
    }
    if (a.max[1] - b.min[1]).abs() < eps || (b.max[1] - a.min[1]).abs() < eps {
        let at = if (a.max[1] - b.min[1]).abs() < eps { a.max[1] } else { a.min[1] };
        let span = overlap(a.min[0], a.max[0], b.min[0], b.max[0]);
        return (span[1] - span[0] > eps).then_some((WallAxis::X, at, span));
    }
    None
}

/// Doors along a random spanning tree of the room adjacency (small private rooms become leaves where they can),
/// plus a few extra doors between public rooms, so some paths have alternatives.
fn place_doors(rng: &mut ChaCha8Rng, rooms: &[Room], next_instance: &mut u32) -> Vec<Door> {
    use RoomType::*;
    let private = |t: RoomType| matches!(t, Closet | Bathroom | LaundryRoom);
    let mut candidates = Vec::new();
    for i in 0..rooms.len() {
        for j in i + 1..rooms.len() {
            if let Some((axis, at, span)) = shared_wall(&rooms[i].rect, &rooms[j].rect)
                && span[1] - span[0] >= 1.5
            {
                let penalty = f64::from(u8::from(private(rooms[i].room_type)) + u8::from(private(rooms[j].room_type)));
                candidates.push((penalty + rng.random_range(0.0..1.0), i, j, axis, at, span));
            }
        }
    }
    candidates.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut parent: Vec<usize> = (0..rooms.len()).collect();
    fn find(parent: &mut [usize], i: usize) -> usize {
        let mut r = i;
        while parent[r] != r {
            r = parent[r];
        }
        parent[i] = r;
        r
    }
    let mut doors = Vec::new();
    for (_, i, j, axis, at, span) in candidates {
        let (ri, rj) = (find(&mut parent, i), find(&mut parent, j));
        let extra = ri == rj;
        if extra && (private(rooms[i].room_type) || private(rooms[j].room_type) || !rng.random_bool(0.3)) {
            continue;
        }
        parent[ri] = rj;
        let width = cm(uniform(rng, [0.9, 1.1]));
        let lo = span[0] + 0.25 + width / 2.0;
        let hi = span[1] - 0.25 - width / 2.0;
        let centre = cm(uniform(rng, [lo, hi.max(lo)]));
        doors.push(Door {
            instance: *next_instance,
            rooms: [i as u32, j as u32],
            axis,
            at,
            span: [cm(centre - width / 2.0), cm(centre + width / 2.0)],
            height: 2.05,
        });
        *next_instance += 1;
    }
    doors
}

/// One `door` object per doorway: two jambs and a header inside the gap.
fn door_frames(house: &House) -> Vec<Object> {
    let depth = house.wall_thickness / 2.0 + 0.02;
    let jamb = 0.05;
    house
        .doors
        .iter()
        .map(|d| {
            let part = |s0: f64, s1: f64, z0: f64, z1: f64| match d.axis {
                WallAxis::X => Shape::Box { min: [s0, d.at - depth, z0], max: [s1, d.at + depth, z1] },
                WallAxis::Y => Shape::Box { min: [d.at - depth, s0, z0], max: [d.at + depth, s1, z1] },
            };
            Object {
                instance: d.instance,
                name: "door".into(),
                category: class::DOOR,
                room: d.rooms[0],
                shapes: vec![
                    part(d.span[0], d.span[0] + jamb, 0.0, d.height),
                    part(d.span[1] - jamb, d.span[1], 0.0, d.height),
                    part(d.span[0], d.span[1], d.height - 0.06, d.height),
                ],
            }
        })
        .collect()
}

/// Which side of a room a wall object stands on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Side {
    South,
    North,
    West,
    East,
}

const SIDES: [Side; 4] = [Side::South, Side::North, Side::West, Side::East];

/// Places objects in rooms without overlaps, keeping doorways free.
struct Furnisher {
    objects: Vec<Object>,
    /// Floor footprints already taken, per room.
    floor: Vec<Vec<(Rect, f64)>>,
    /// Wall intervals taken by hung objects and windows, per room and side: (s0, s1, z0, z1).
    hung: Vec<Vec<(Side, [f64; 4])>>,
    /// Door keep-out zones per room (floor) and door spans per room and side (walls).
    door_zones: Vec<Vec<Rect>>,
    door_spans: Vec<Vec<(Side, [f64; 2])>>,
}

impl Furnisher {
    fn new(house: &House) -> Self {
        let n = house.rooms.len();
        let mut f = Furnisher {
            objects: Vec::new(),
            floor: vec![Vec::new(); n],
            hung: vec![Vec::new(); n],
            door_zones: vec![Vec::new(); n],
            door_spans: vec![Vec::new(); n],
        };
        for d in &house.doors {
            for &r in &d.rooms {
                let rect = house.rooms[r as usize].rect;
                let side = match d.axis {
                    WallAxis::X if (d.at - rect.min[1]).abs() < 1e-6 => Side::South,
                    WallAxis::X => Side::North,
                    WallAxis::Y if (d.at - rect.min[0]).abs() < 1e-6 => Side::West,
                    WallAxis::Y => Side::East,
                };
                let (s0, s1) = (d.span[0] - 0.35, d.span[1] + 0.35);
                let zone = match d.axis {
                    WallAxis::X => Rect::new([s0, d.at - 1.1], [s1, d.at + 1.1]),
                    WallAxis::Y => Rect::new([d.at - 1.1, s0], [d.at + 1.1, s1]),
                };
                f.door_zones[r as usize].push(zone);
                f.door_spans[r as usize].push((side, [d.span[0] - 0.1, d.span[1] + 0.1]));
            }
        }
        f
    }

    fn furnish(&mut self, rng: &mut ChaCha8Rng, house: &House, room: &Room, next_instance: &mut u32) {
        let inner = room.rect.grow(-house.wall_thickness / 2.0);
        // Windows first, on outer walls of rooms other than closets.
        if room.room_type != RoomType::Closet && rng.random_bool(0.7) {
            let outer: Vec<Side> = SIDES
                .into_iter()
                .filter(|s| match s {
                    Side::South => (room.rect.min[1] - house.bounds.min[1]).abs() < 1e-6,
                    Side::North => (room.rect.max[1] - house.bounds.max[1]).abs() < 1e-6,
                    Side::West => (room.rect.min[0] - house.bounds.min[0]).abs() < 1e-6,
                    Side::East => (room.rect.max[0] - house.bounds.max[0]).abs() < 1e-6,
                })
                .collect();
            if let Some(&side) = outer.as_slice().choose(rng) {
                let kind = WINDOW_KIND;
                let size = [uniform(rng, [0.8, 1.5]), 0.03, 1.1];
                if let Some(shape) = self.hang(rng, inner, room.id, side, size, 0.9) {
                    self.push(room.id, &kind, shape, next_instance);
                }
            }
        }
        for prior in priors(room.room_type) {
            if !rng.random_bool(prior.probability) {
                continue;
            }
            let Some(kind) = object_kind(prior.object) else { continue };
            let count = rng.random_range(prior.count[0]..=prior.count[1]);
            for _ in 0..count {
                let size = [uniform(rng, kind.width), uniform(rng, kind.depth), uniform(rng, kind.height)];
                let size = [cm(size[0]), cm(size[1]), cm(size[2])];
                let shape = match kind.placement {
                    Placement::AgainstWall => self.against_wall(rng, inner, room.id, size),
                    Placement::Free => self.free(rng, inner, room.id, kind, size),
                    Placement::OnWall => {
                        let side = SIDES[rng.random_range(0..4)];
                        self.hang(rng, inner, room.id, side, size, kind.lift)
                    }
                };
                if let Some(shape) = shape {
                    self.push(room.id, kind, shape, next_instance);
                }
            }
        }
    }

    fn push(&mut self, room: u32, kind: &ObjectKind, shape: Shape, next_instance: &mut u32) {
        let r = room as usize;
        match kind.placement {
            Placement::OnWall => {}
            _ => self.floor[r].push((shape.footprint(), shape.z_range()[1])),
        }
        self.objects.push(Object {
            instance: *next_instance,
            name: kind.name.into(),
            category: class_id(kind.category).unwrap_or(40),
            room,
            shapes: vec![shape],
        });
        *next_instance += 1;
    }

    fn floor_ok(&self, room: u32, footprint: &Rect, inner: &Rect, clearance: f64) -> bool {
        let r = room as usize;
        inner.contains_rect(footprint)
            && !self.floor[r].iter().any(|(f, _)| f.grow(clearance).overlaps(footprint))
            && !self.door_zones[r].iter().any(|z| z.overlaps(footprint))
    }

    fn against_wall(&mut self, rng: &mut ChaCha8Rng, inner: Rect, room: u32, size: [f64; 3]) -> Option<Shape> {
        let [w, d, h] = size;
        for _ in 0..40 {
            let side = SIDES[rng.random_range(0..4)];
            let (lo, hi) = match side {
                Side::South | Side::North => (inner.min[0], inner.max[0]),
                Side::West | Side::East => (inner.min[1], inner.max[1]),
            };
            if hi - lo < w + 0.1 {
                continue;
            }
            let s = cm(rng.random_range(lo + 0.05..hi - w - 0.05 + 1e-9));
            let fp = match side {
                Side::South => Rect::new([s, inner.min[1]], [s + w, inner.min[1] + d]),
                Side::North => Rect::new([s, inner.max[1] - d], [s + w, inner.max[1]]),
                Side::West => Rect::new([inner.min[0], s], [inner.min[0] + d, s + w]),
                Side::East => Rect::new([inner.max[0] - d, s], [inner.max[0], s + w]),
            };
            if self.floor_ok(room, &fp, &inner, 0.05) && self.wall_free(room, side, [s, s + w], [0.0, h]) {
                return Some(Shape::Box { min: [fp.min[0], fp.min[1], 0.0], max: [fp.max[0], fp.max[1], h] });
            }
        }
        None
    }

    fn free(
        &mut self,
        rng: &mut ChaCha8Rng,
        inner: Rect,
        room: u32,
        kind: &ObjectKind,
        size: [f64; 3],
    ) -> Option<Shape> {
        let [w, d, h] = size;
        // Chairs go around a dining table or desk when there is one.
        let anchor = if kind.name == "chair" {
            self.objects
                .iter()
                .rev()
                .find(|o| o.room == room && (o.name == "dining table" || o.name == "desk"))
                .map(Object::footprint)
        } else {
            None
        };
        for attempt in 0..60 {
            let centre = match anchor {
                Some(t) if attempt < 30 => {
                    let along_x = t.width() >= t.depth();
                    let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                    if along_x {
                        let x =
                            rng.random_range(t.min[0] + w / 2.0..(t.max[0] - w / 2.0).max(t.min[0] + w / 2.0 + 1e-9));
                        let c = t.center()[1] + side * (t.depth() / 2.0 + d / 2.0 + 0.08);
                        [x, c]
                    } else {
                        let y =
                            rng.random_range(t.min[1] + w / 2.0..(t.max[1] - w / 2.0).max(t.min[1] + w / 2.0 + 1e-9));
                        [t.center()[0] + side * (t.width() / 2.0 + d / 2.0 + 0.08), y]
                    }
                }
                _ => {
                    let m = 0.55 + w.max(d) / 2.0;
                    if inner.width() < 2.0 * m || inner.depth() < 2.0 * m {
                        return None;
                    }
                    [
                        rng.random_range(inner.min[0] + m..inner.max[0] - m),
                        rng.random_range(inner.min[1] + m..inner.max[1] - m),
                    ]
                }
            };
            let centre = [cm(centre[0]), cm(centre[1])];
            let clearance = if anchor.is_some() && attempt < 30 { 0.02 } else { 0.45 };
            let shape = match kind.shape {
                ShapeKind::Cylinder => Shape::Cylinder { center: centre, radius: cm(w / 2.0), z: [0.0, h] },
                ShapeKind::Box => {
                    let (hx, hy) = if rng.random_bool(0.5) { (w / 2.0, d / 2.0) } else { (d / 2.0, w / 2.0) };
                    Shape::Box { min: [centre[0] - hx, centre[1] - hy, 0.0], max: [centre[0] + hx, centre[1] + hy, h] }
                }
            };
            if self.floor_ok(room, &shape.footprint(), &inner, clearance) {
                return Some(shape);
            }
        }
        None
    }

    /// Whether the wall strip `side` over `span` is free of hung objects overlapping `z`.
    fn wall_free(&self, room: u32, side: Side, span: [f64; 2], z: [f64; 2]) -> bool {
        let r = room as usize;
        !self.hung[r].iter().any(|(s, b)| *s == side && span[0] < b[1] && b[0] < span[1] && z[0] < b[3] && b[2] < z[1])
    }

    fn hang(
        &mut self,
        rng: &mut ChaCha8Rng,
        inner: Rect,
        room: u32,
        side: Side,
        size: [f64; 3],
        lift: f64,
    ) -> Option<Shape> {
        let [w, d, h] = size;
        let (lo, hi) = match side {
            Side::South | Side::North => (inner.min[0], inner.max[0]),
            Side::West | Side::East => (inner.min[1], inner.max[1]),
        };
        if hi - lo < w + 0.3 {
            return None;
        }
        let r = room as usize;
        let z = [lift, lift + h];
        for _ in 0..20 {
            let s = cm(rng.random_range(lo + 0.15..hi - w - 0.15 + 1e-9));
            let span = [s, s + w];
            let fp = match side {
                Side::South => Rect::new([s, inner.min[1]], [s + w, inner.min[1] + d]),
                Side::North => Rect::new([s, inner.max[1] - d], [s + w, inner.max[1]]),
                Side::West => Rect::new([inner.min[0], s], [inner.min[0] + d, s + w]),
                Side::East => Rect::new([inner.max[0] - d, s], [inner.max[0], s + w]),
            };
            let door = self.door_spans[r].iter().any(|(ds, b)| *ds == side && span[0] < b[1] && b[0] < span[1]);
            // Floor objects under it must be lower than its bottom.
            let blocked = self.floor[r].iter().any(|(f, top)| f.grow(0.02).overlaps(&fp) && *top > lift - 0.05);
            if !door && !blocked && self.wall_free(room, side, span, z) {
                self.hung[r].push((side, [span[0], span[1], z[0], z[1]]));
                return Some(Shape::Box { min: [fp.min[0], fp.min[1], z[0]], max: [fp.max[0], fp.max[1], z[1]] });
            }
        }
        None
    }
}

/// Windows are placed like hung objects.
const WINDOW_KIND: ObjectKind = ObjectKind {
    name: "window",
    category: "window",
    placement: Placement::OnWall,
    shape: ShapeKind::Box,
    width: [0.8, 1.5],
    depth: [0.03, 0.03],
    height: [1.1, 1.1],
    lift: 0.9,
    actions: &["open", "close", "clean"],
};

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
    fn same_seed_same_house() {
        assert_eq!(house(7), house(7));
        assert_ne!(house(7), house(8));
    }

    #[test]
    fn rooms_tile_the_bounds_and_are_joined_by_doors() {
        for seed in 0..20 {
            let h = house(seed);
            assert!((4..=9).contains(&h.rooms.len()), "seed {seed}: {} rooms", h.rooms.len());
            let area: f64 = h.rooms.iter().map(|r| r.rect.area()).sum();
            assert!((area - h.bounds.area()).abs() < 1e-6, "seed {seed}");
            for (i, a) in h.rooms.iter().enumerate() {
                for b in &h.rooms[i + 1..] {
                    assert!(!a.rect.overlaps(&b.rect), "seed {seed}: rooms {} and {} overlap", a.id, b.id);
                }
            }
            // Doors form a connected room graph.
            let mut reached = vec![false; h.rooms.len()];
            reached[0] = true;
            for _ in 0..h.rooms.len() {
                for d in &h.doors {
                    let [a, b] = d.rooms.map(|r| r as usize);
                    if reached[a] || reached[b] {
                        reached[a] = true;
                        reached[b] = true;
                    }
                }
            }
            assert!(reached.iter().all(|&r| r), "seed {seed}: rooms not all joined");
        }
    }

    #[test]
    fn objects_follow_priors_and_do_not_overlap() {
        for seed in 0..20 {
            let h = house(seed);
            for room in &h.rooms {
                let allowed: Vec<&str> = priors(room.room_type).iter().map(|p| p.object).collect();
                let floor: Vec<&Object> =
                    h.objects.iter().filter(|o| o.room == room.id && o.name != "door" && o.on_floor()).collect();
                for o in h.objects.iter().filter(|o| o.room == room.id && o.name != "door" && o.name != "window") {
                    assert!(allowed.contains(&o.name.as_str()), "seed {seed}: {} in a {:?}", o.name, room.room_type);
                    assert!(room.rect.contains_rect(&o.footprint()), "seed {seed}: {} outside its room", o.name);
                }
                for (i, a) in floor.iter().enumerate() {
                    for b in &floor[i + 1..] {
                        assert!(!a.footprint().overlaps(&b.footprint()), "seed {seed}: {} overlaps {}", a.name, b.name);
                    }
                }
            }
            let kitchen_fridge =
                h.rooms.iter().filter(|r| r.room_type == RoomType::Kitchen).any(|r| {
                    h.objects.iter().any(|o| o.room == r.id && (o.name == "refrigerator" || o.name == "counter"))
                });
            assert!(kitchen_fridge, "seed {seed}: a kitchen without fridge or counter");
        }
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

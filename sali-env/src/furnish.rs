//! Furnishing a house: objects placed in each room by the room-type priors and ensembles of [`crate::priors`],
//! without overlaps, keeping doorways free. Members of an ensemble stand next to each other (the kitchen's counter
//! run along one wall, nightstands beside the bed, the mirror above the sink).

use rand::RngExt;
use rand::seq::IndexedRandom;
use rand_chacha::ChaCha8Rng;

use crate::floorplan::{cm, uniform};
use crate::house::{House, Object, Rect, Room, Shape, WallAxis};
use crate::priors::{
    ENSEMBLE_ABSENT_FACTOR, ObjectKind, Placement, RoomType, ShapeKind, ensemble, object_kind, priors,
};
use crate::semantics::class_id;

/// Furnish every room of `house` (doors and rooms already set); returns the objects with fresh instance ids.
pub(crate) fn furnish_house(rng: &mut ChaCha8Rng, house: &House, next_instance: &mut u32) -> Vec<Object> {
    let mut furnisher = Furnisher::new(house, *next_instance);
    for room in &house.rooms {
        furnisher.furnish(rng, house, room);
    }
    *next_instance = furnisher.next_instance;
    furnisher.objects
}

/// Where the previous member of an ensemble went, so the next one stands beside it.
#[derive(Debug, Clone, Copy)]
struct Anchor {
    footprint: Rect,
    /// The wall it stands against (floor objects against a wall) and its extent along that wall.
    wall: Option<(Side, [f64; 2])>,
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
    /// Instance id of the next object.
    next_instance: u32,
    /// Floor footprints already taken, per room.
    floor: Vec<Vec<(Rect, f64)>>,
    /// Wall intervals taken by hung objects and windows, per room and side: (s0, s1, z0, z1).
    hung: Vec<Vec<(Side, [f64; 4])>>,
    /// Door keep-out zones per room (floor) and door spans per room and side (walls).
    door_zones: Vec<Vec<Rect>>,
    door_spans: Vec<Vec<(Side, [f64; 2])>>,
}

impl Furnisher {
    fn new(house: &House, next_instance: u32) -> Self {
        let n = house.rooms.len();
        let mut f = Furnisher {
            objects: Vec::new(),
            next_instance,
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

    fn furnish(&mut self, rng: &mut ChaCha8Rng, house: &House, room: &Room) {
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
                    self.push(room.id, &kind, shape);
                }
            }
        }
        // The ensemble first (its members are the room's main pieces), then the other priors in table order.
        let drawn = ensemble(room.room_type).filter(|e| rng.random_bool(e.probability));
        let members: &[&str] = ensemble(room.room_type).map_or(&[], |e| e.objects);
        let mut placed: Vec<Anchor> = Vec::new();
        let narrow = room.room_type == RoomType::Hallway && inner.width().min(inner.depth()) < 2.0;
        for name in drawn.map_or(&[][..], |e| e.objects) {
            let (Some(prior), Some(kind)) =
                (priors(room.room_type).iter().find(|p| p.object == *name), object_kind(name))
            else {
                continue;
            };
            let count = rng.random_range(prior.count[0]..=prior.count[1]);
            for _ in 0..count {
                if let Some(anchor) = self.place(rng, inner, room.id, kind, &placed, placed.is_empty()) {
                    placed.push(anchor);
                }
            }
        }
        for prior in priors(room.room_type) {
            let member = members.contains(&prior.object);
            if member && drawn.is_some() {
                continue;
            }
            // Without its ensemble a member is rare, except the first (the room's defining piece: bed, counter).
            let scaled = member && members.first() != Some(&prior.object);
            let probability = if scaled { prior.probability * ENSEMBLE_ABSENT_FACTOR } else { prior.probability };
            if !rng.random_bool(probability) {
                continue;
            }
            let Some(kind) = object_kind(prior.object) else { continue };
            let count = rng.random_range(prior.count[0]..=prior.count[1]);
            // A narrow corridor keeps its floor clear, so it stays walkable end to end.
            if narrow && kind.placement != Placement::OnWall {
                continue;
            }
            for _ in 0..count {
                self.place(rng, inner, room.id, kind, &[], false);
            }
        }
    }

    /// Place one object of `kind`, next to the earliest of `anchors` (the ensemble's members placed so far) that has
    /// room beside it, else anywhere it fits; returns where it went.
    fn place(
        &mut self,
        rng: &mut ChaCha8Rng,
        inner: Rect,
        room: u32,
        kind: &ObjectKind,
        anchors: &[Anchor],
        ensemble_first: bool,
    ) -> Option<Anchor> {
        let size = [uniform(rng, kind.width), uniform(rng, kind.depth), uniform(rng, kind.height)];
        let size = [cm(size[0]), cm(size[1]), cm(size[2])];
        let (shape, wall) = match kind.placement {
            Placement::AgainstWall => {
                let beside =
                    anchors.iter().filter_map(|a| a.wall).find_map(|wall| self.beside(rng, inner, room, size, wall));
                // An ensemble's first piece keeps room on both sides for the members that go beside it.
                let first = beside.is_none() && ensemble_first;
                let roomy = first.then(|| self.against_wall_with_margin(rng, inner, room, size, 0.6)).flatten();
                match beside.or(roomy).or_else(|| self.against_wall(rng, inner, room, size)) {
                    Some((shape, side, span)) => (shape, Some((side, span))),
                    None => return None,
                }
            }
            Placement::Free => {
                let anchor = anchors.last().map(|a| a.footprint);
                (self.free(rng, inner, room, kind, size, anchor)?, None)
            }
            Placement::OnWall => {
                // Above the latest member against a wall (a mirror over the sink), else on any wall.
                let above = anchors.iter().rev().filter_map(|a| a.wall).find_map(|(side, span)| {
                    let centre = (span[0] + span[1]) / 2.0;
                    self.hang_at(inner, room, side, size, kind.lift, cm(centre - size[0] / 2.0))
                });
                let shape = above.or_else(|| {
                    let side = SIDES[rng.random_range(0..4)];
                    self.hang(rng, inner, room, side, size, kind.lift)
                })?;
                (shape, None)
            }
        };
        self.push(room, kind, shape);
        Some(Anchor { footprint: shape.footprint(), wall })
    }

    fn push(&mut self, room: u32, kind: &ObjectKind, shape: Shape) {
        let r = room as usize;
        match kind.placement {
            Placement::OnWall => {}
            _ => self.floor[r].push((shape.footprint(), shape.z_range()[1])),
        }
        self.objects.push(Object {
            instance: self.next_instance,
            name: kind.name.into(),
            category: class_id(kind.category).unwrap_or(40),
            room,
            shapes: vec![shape],
        });
        self.next_instance += 1;
    }

    fn floor_ok(&self, room: u32, footprint: &Rect, inner: &Rect, clearance: f64) -> bool {
        let r = room as usize;
        inner.contains_rect(footprint)
            && !self.floor[r].iter().any(|(f, _)| f.grow(clearance).overlaps(footprint))
            && !self.door_zones[r].iter().any(|z| z.overlaps(footprint))
    }

    /// A footprint of depth `d` and width `w` against wall `side` of `inner`, starting at `s` along it.
    fn wall_footprint(inner: Rect, side: Side, s: f64, w: f64, d: f64) -> Rect {
        match side {
            Side::South => Rect::new([s, inner.min[1]], [s + w, inner.min[1] + d]),
            Side::North => Rect::new([s, inner.max[1] - d], [s + w, inner.max[1]]),
            Side::West => Rect::new([inner.min[0], s], [inner.min[0] + d, s + w]),
            Side::East => Rect::new([inner.max[0] - d, s], [inner.max[0], s + w]),
        }
    }

    /// Extent of wall `side` of `inner` along the wall.
    fn wall_range(inner: Rect, side: Side) -> (f64, f64) {
        match side {
            Side::South | Side::North => (inner.min[0], inner.max[0]),
            Side::West | Side::East => (inner.min[1], inner.max[1]),
        }
    }

    /// The floor box against `side` at `s` if it is free.
    fn try_wall(&self, inner: Rect, room: u32, size: [f64; 3], side: Side, s: f64) -> Option<(Shape, Side, [f64; 2])> {
        let [w, d, h] = size;
        let (lo, hi) = Self::wall_range(inner, side);
        if s < lo + 0.05 - 1e-9 || s + w > hi - 0.05 + 1e-9 {
            return None;
        }
        let fp = Self::wall_footprint(inner, side, s, w, d);
        (self.floor_ok(room, &fp, &inner, 0.05) && self.wall_free(room, side, [s, s + w], [0.0, h])).then(|| {
            (Shape::Box { min: [fp.min[0], fp.min[1], 0.0], max: [fp.max[0], fp.max[1], h] }, side, [s, s + w])
        })
    }

    fn against_wall(
        &mut self,
        rng: &mut ChaCha8Rng,
        inner: Rect,
        room: u32,
        size: [f64; 3],
    ) -> Option<(Shape, Side, [f64; 2])> {
        let w = size[0];
        for _ in 0..40 {
            let side = SIDES[rng.random_range(0..4)];
            let (lo, hi) = Self::wall_range(inner, side);
            if hi - lo < w + 0.1 {
                continue;
            }
            let s = cm(rng.random_range(lo + 0.05..hi - w - 0.05 + 1e-9));
            if let Some(placed) = self.try_wall(inner, room, size, side, s) {
                return Some(placed);
            }
        }
        None
    }

    /// Against a wall with `margin` free along the wall on both sides (checked, not reserved), else `None`.
    fn against_wall_with_margin(
        &mut self,
        rng: &mut ChaCha8Rng,
        inner: Rect,
        room: u32,
        size: [f64; 3],
        margin: f64,
    ) -> Option<(Shape, Side, [f64; 2])> {
        let wide = [size[0] + 2.0 * margin, size[1], size[2]];
        let (_, side, span) = self.against_wall(rng, inner, room, wide)?;
        self.try_wall(inner, room, size, side, cm(span[0] + margin))
    }

    /// Against the same wall as `anchor`, just after or before it (a counter run, nightstands by the bed).
    fn beside(
        &mut self,
        rng: &mut ChaCha8Rng,
        inner: Rect,
        room: u32,
        size: [f64; 3],
        anchor: (Side, [f64; 2]),
    ) -> Option<(Shape, Side, [f64; 2])> {
        let (side, span) = anchor;
        // Gaps a little over the 0.05 m floor clearance, so neighbours do not touch.
        let gap = cm(uniform(rng, [0.06, 0.15]));
        let after = cm(span[1] + gap);
        let before = cm(span[0] - gap - size[0]);
        let order = if rng.random_bool(0.5) { [after, before] } else { [before, after] };
        order.into_iter().find_map(|s| self.try_wall(inner, room, size, side, s))
    }

    fn free(
        &mut self,
        rng: &mut ChaCha8Rng,
        inner: Rect,
        room: u32,
        kind: &ObjectKind,
        size: [f64; 3],
        anchor: Option<Rect>,
    ) -> Option<Shape> {
        let [w, d, h] = size;
        // Chairs go around a dining table or desk when there is one; other free members of an ensemble beside the
        // previous member.
        let anchor = if kind.name == "chair" {
            self.objects
                .iter()
                .rev()
                .find(|o| o.room == room && (o.name == "dining table" || o.name == "desk"))
                .map(Object::footprint)
                .or(anchor)
        } else {
            anchor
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
                    let (x0, x1, y0, y1) = (inner.min[0] + m, inner.max[0] - m, inner.min[1] + m, inner.max[1] - m);
                    // Compared as computed: a width of exactly 2m can round either way.
                    if x1 <= x0 || y1 <= y0 {
                        return None;
                    }
                    [rng.random_range(x0..x1), rng.random_range(y0..y1)]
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
        let w = size[0];
        let (lo, hi) = Self::wall_range(inner, side);
        if hi - lo < w + 0.3 {
            return None;
        }
        (0..20).find_map(|_| {
            let s = cm(rng.random_range(lo + 0.15..hi - w - 0.15 + 1e-9));
            self.hang_at(inner, room, side, size, lift, s)
        })
    }

    /// Hang a box on wall `side` starting at `s` along it, if the wall there is free of doors and hung objects and
    /// the floor objects below it are lower than its bottom.
    fn hang_at(&mut self, inner: Rect, room: u32, side: Side, size: [f64; 3], lift: f64, s: f64) -> Option<Shape> {
        let [w, d, h] = size;
        let (lo, hi) = Self::wall_range(inner, side);
        if s < lo + 0.15 - 1e-9 || s + w > hi - 0.15 + 1e-9 {
            return None;
        }
        let r = room as usize;
        let z = [lift, lift + h];
        let span = [s, s + w];
        let fp = Self::wall_footprint(inner, side, s, w, d);
        let door = self.door_spans[r].iter().any(|(ds, b)| *ds == side && span[0] < b[1] && b[0] < span[1]);
        let blocked = self.floor[r].iter().any(|(f, top)| f.grow(0.02).overlaps(&fp) && *top > lift - 0.05);
        if door || blocked || !self.wall_free(room, side, span, z) {
            return None;
        }
        self.hung[r].push((side, [span[0], span[1], z[0], z[1]]));
        Some(Shape::Box { min: [fp.min[0], fp.min[1], z[0]], max: [fp.max[0], fp.max[1], z[1]] })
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

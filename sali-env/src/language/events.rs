//! What a path passes, read from the house: the start turn, turns, doors (with their order along the walk), rooms
//! entered and passed, landmarks, distances walked and the goal. Everything recorded here is on the path or within
//! 3 m of it, so whatever the realiser names from it keeps the instructions' invariant.

use crate::episodes::{EpisodeConfig, SampledPath, heading_between, wrap_angle};
use crate::house::{House, Object};
use crate::navgraph::NavGraph;
use crate::priors::{RoomType, SizeClass, object_kind};

/// A side of the walking direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Side {
    Left,
    Right,
}

impl Side {
    pub(crate) fn word(self) -> &'static str {
        match self {
            Side::Left => "left",
            Side::Right => "right",
        }
    }
}

/// A change of heading at a viewpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Turn {
    Straight,
    Slight(Side),
    Sharp(Side),
    Around,
}

pub(crate) fn classify_turn(rel: f64) -> Turn {
    let deg = rel.to_degrees();
    let side = if deg > 0.0 { Side::Right } else { Side::Left };
    match deg.abs() {
        a if a < 25.0 => Turn::Straight,
        a if a < 55.0 => Turn::Slight(side),
        a if a <= 145.0 => Turn::Sharp(side),
        _ => Turn::Around,
    }
}

/// How a room compares with others of its type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Size {
    Small,
    Typical,
    Large,
}

/// A room the instruction may name, with the facts its adjectives rest on.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct RoomRef {
    pub id: u32,
    pub kind: RoomType,
    pub size: Size,
    /// Its long side is at least twice its short side.
    pub long: bool,
    /// The house's largest bedroom, of two or more.
    pub master: bool,
    /// A bathroom with neither bathtub nor shower.
    pub powder: bool,
    /// No furniture at all.
    pub empty: bool,
    /// No window.
    pub windowless: bool,
    /// A room sharing a door with it that the path is in or passes within 3 m (for "the bathroom next to the
    /// bedroom").
    pub neighbour: Option<Box<RoomRef>>,
}

/// An object the instruction may name.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ObjRef {
    pub name: String,
    pub category: u8,
    /// Taller (`Some(true)`) or lower (`Some(false)`) than most of its kind.
    pub tall: Option<bool>,
    /// Wider (`Some(true)`) or narrower (`Some(false)`) than most of its kind.
    pub wide: Option<bool>,
}

/// Where the door taken lies among the doors of the room being left, counted along the walk.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum DoorPlace {
    /// Roughly straight ahead.
    Ahead,
    /// The `n`-th (1-based) of `of` doors on `side`.
    Side { side: Side, n: usize, of: usize },
    /// Unknown (a path starting in the doorway).
    Unknown,
}

/// One event along a path.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Event {
    /// `angle`: the signed turn in degrees (positive to the right), as for [`Event::Turn`].
    Start {
        turn: Turn,
        angle: f64,
        room: Option<RoomRef>,
        leaves: bool,
    },
    /// A straight stretch of this many metres ending at the next event.
    Walk {
        metres: f64,
    },
    Turn {
        turn: Turn,
        angle: f64,
        at: Option<ObjRef>,
    },
    Door {
        place: DoorPlace,
        into: Option<RoomRef>,
    },
    Enter(RoomRef),
    PassRoom {
        room: RoomRef,
        side: Side,
    },
    Pass {
        object: ObjRef,
        side: Side,
    },
    Goal {
        room: Option<RoomRef>,
        object: Option<ObjRef>,
        between: Option<ObjRef>,
    },
}

/// Typical floor area of a room of this size class, m² (the generator's, measured; only the ratio matters).
fn typical_area(kind: RoomType) -> f64 {
    match kind.size_class() {
        SizeClass::Large => 24.0,
        SizeClass::Medium => 14.0,
        SizeClass::Small => 7.0,
    }
}

/// Heading unit vector and its right-hand normal: heading h walks along (sin h, cos h).
fn side_of(origin: [f64; 2], heading: f64, point: [f64; 2]) -> (f64, f64) {
    let (dx, dy) = (point[0] - origin[0], point[1] - origin[1]);
    let along = dx * heading.sin() + dy * heading.cos();
    let right = dx * heading.cos() - dy * heading.sin();
    (along, right)
}

fn xy(p: [f64; 3]) -> [f64; 2] {
    [p[0], p[1]]
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Reads events off paths of one house.
#[derive(Debug)]
pub(crate) struct Analyst<'a> {
    pub house: &'a House,
    pub graph: &'a NavGraph,
    pub config: EpisodeConfig,
}

/// Rooms are named when a path viewpoint is in them or within this distance, metres (the invariant's bound).
pub(crate) const NEAR_ROOM: f64 = 3.0;
/// A room is passed when one of its doors is within this distance of a path viewpoint, metres.
const PASS_DOOR: f64 = 2.0;

impl<'a> Analyst<'a> {
    fn largest_bedroom(&self) -> Option<u32> {
        let bedrooms: Vec<_> = self.house.rooms.iter().filter(|r| r.room_type == RoomType::Bedroom).collect();
        if bedrooms.len() < 2 {
            return None;
        }
        bedrooms.iter().max_by(|a, b| a.rect.area().total_cmp(&b.rect.area()).then(b.id.cmp(&a.id))).map(|r| r.id)
    }

    /// The facts of room `id`; `near` lists the rooms the path is in or passes (for its neighbour).
    pub(crate) fn room_ref(&self, id: u32, near: &[u32]) -> Option<RoomRef> {
        let room = self.house.rooms.get(id as usize)?;
        let kind = room.room_type;
        let ratio = room.rect.area() / typical_area(kind);
        let size = if ratio < 0.75 {
            Size::Small
        } else if ratio > 1.35 {
            Size::Large
        } else {
            Size::Typical
        };
        let (w, d) = (room.rect.width(), room.rect.depth());
        let long = w.max(d) >= 2.0 * w.min(d).max(1e-6);
        let has = |name: &str| self.house.objects.iter().any(|o| o.room == id && o.name == name);
        let powder = kind == RoomType::Bathroom && !has("bathtub") && !has("shower");
        let empty = !self.house.objects.iter().any(|o| o.room == id && o.name != "door" && o.name != "window");
        let windowless = !has("window");
        let neighbour = self
            .house
            .doors
            .iter()
            .filter_map(|d| match d.rooms {
                [a, b] if a == id => Some(b),
                [a, b] if b == id => Some(a),
                _ => None,
            })
            .filter(|n| near.contains(n))
            .filter_map(|n| self.house.rooms.get(n as usize))
            .find(|n| n.room_type != kind)
            .map(|n| Box::new(self.plain_ref(n.id)));
        let master = self.largest_bedroom() == Some(id);
        Some(RoomRef { id, kind, size, long, master, powder, empty, windowless, neighbour })
    }

    fn plain_ref(&self, id: u32) -> RoomRef {
        let mut r = self.room_ref(id, &[]).unwrap_or(RoomRef {
            id,
            kind: RoomType::Hallway,
            size: Size::Typical,
            long: false,
            master: false,
            powder: false,
            empty: false,
            windowless: false,
            neighbour: None,
        });
        r.neighbour = None;
        r
    }

    fn obj_ref(o: &Object) -> ObjRef {
        // Where a size falls in its kind's range: the top or bottom quarter earns an adjective.
        let grade = |v: f64, [lo, hi]: [f64; 2]| {
            let t = (v - lo) / (hi - lo);
            if hi - lo < 0.05 {
                None
            } else if t > 0.75 {
                Some(true)
            } else if t < 0.25 {
                Some(false)
            } else {
                None
            }
        };
        let kind = object_kind(&o.name);
        let f = o.footprint();
        let z = o.shapes.first().map_or([0.0, 0.0], |s| s.z_range());
        let tall = kind.and_then(|k| grade(z[1] - z[0], k.height));
        // The catalogue's width runs along the wall, the longer side unless its depth range is the larger.
        let wide = kind.and_then(|k| {
            let side = if k.width[1] >= k.depth[1] { f.width().max(f.depth()) } else { f.width().min(f.depth()) };
            grade(side, k.width)
        });
        ObjRef { name: o.name.clone(), category: o.category, tall, wide }
    }

    /// Furniture (not doors or windows) in `room` within `radius` of `p`, nearest first.
    fn objects_near(&self, p: [f64; 2], room: Option<u32>, radius: f64) -> Vec<(f64, &'a Object)> {
        let mut near: Vec<(f64, &Object)> = self
            .house
            .objects
            .iter()
            .filter(|o| o.name != "door" && o.name != "window" && room.is_none_or(|r| o.room == r))
            .map(|o| (o.footprint().distance_to(p), o))
            .filter(|(d, _)| *d <= radius)
            .collect();
        near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.name.cmp(&b.1.name)).then(a.1.instance.cmp(&b.1.instance)));
        near
    }

    /// The events of `path`, in walking order.
    pub(crate) fn events(&self, path: &SampledPath) -> Vec<Event> {
        let Some(stops) = path.nodes.iter().map(|&n| self.graph.viewpoints.get(n)).collect::<Option<Vec<_>>>() else {
            return Vec::new();
        };
        let n = stops.len();
        if n < 2 {
            return Vec::new();
        }
        let pos: Vec<[f64; 2]> = stops.iter().map(|s| xy(s.position)).collect();
        let heading = |i: usize| heading_between(stops[i].position, stops[(i + 1).min(n - 1)].position);
        // A doorway viewpoint belongs to the room after it.
        let room_of = |i: usize| {
            stops[i]
                .room
                .or_else(|| stops.get(i + 1).and_then(|s| s.room))
                .or_else(|| i.checked_sub(1).and_then(|p| stops[p].room))
        };
        let on_path: Vec<u32> = (0..n).filter_map(room_of).collect();
        let near: Vec<u32> = self
            .house
            .rooms
            .iter()
            .filter(|r| pos.iter().any(|&p| r.rect.distance_to(p) <= NEAR_ROOM))
            .map(|r| r.id)
            .collect();
        let rref = |id: u32| self.room_ref(id, &near);

        let first_room = room_of(0);
        let leaves = (1..n).any(|i| room_of(i) != first_room);
        let start = wrap_angle(heading(0) - path.heading);
        let mut events = vec![Event::Start {
            turn: classify_turn(start),
            angle: start.to_degrees(),
            room: first_room.and_then(rref),
            leaves,
        }];
        let mut current = first_room;
        let mut entered_at = 0usize;
        let mut mentioned: Vec<&str> = Vec::new();
        let mut passed_rooms: Vec<u32> = Vec::new();
        let mut walked = 0.0;
        for i in 1..n {
            walked += dist(pos[i - 1], pos[i]);
            let angle = if i < n - 1 { wrap_angle(heading(i) - heading(i - 1)) } else { 0.0 };
            let turn = classify_turn(angle);
            if turn != Turn::Straight {
                events.push(Event::Walk { metres: walked });
                walked = 0.0;
                let at = self
                    .objects_near(pos[i], stops[i].room, self.config.landmark_radius)
                    .into_iter()
                    .find(|(_, o)| !mentioned.contains(&o.name.as_str()))
                    .map(|(_, o)| o);
                if let Some(o) = at {
                    mentioned.push(&o.name);
                }
                events.push(Event::Turn { turn, angle: angle.to_degrees(), at: at.map(Self::obj_ref) });
            }
            let room = room_of(i);
            let changed = room != current;
            if let Some(door) = stops[i].door {
                let place = match current {
                    Some(from) => {
                        self.door_place(door, from, pos[entered_at], heading(entered_at), i == entered_at + 1)
                    }
                    None => DoorPlace::Unknown,
                };
                events.push(Event::Door { place, into: if changed { room.and_then(rref) } else { None } });
            } else if changed && let Some(r) = room.and_then(rref) {
                events.push(Event::Enter(r));
            }
            if changed {
                current = room;
                entered_at = i;
            }
            if i < n - 1 {
                // Rooms off the path whose doors open within reach.
                for d in &self.house.doors {
                    if dist(d.center(), pos[i]) > PASS_DOOR || stops[i].door == Some(d.instance) {
                        continue;
                    }
                    let [a, b] = d.rooms;
                    let other = if Some(a) == current {
                        b
                    } else if Some(b) == current {
                        a
                    } else {
                        continue;
                    };
                    if on_path.contains(&other) || passed_rooms.contains(&other) {
                        continue;
                    }
                    let (along, right) = side_of(pos[i], heading(i), d.center());
                    if along < -0.5 || right.abs() < 0.5 {
                        continue;
                    }
                    if let Some(r) = rref(other) {
                        passed_rooms.push(other);
                        let side = if right > 0.0 { Side::Right } else { Side::Left };
                        events.push(Event::PassRoom { room: r, side });
                    }
                }
            }
            if i < n - 1 && stops[i].door.is_none() {
                let found = self
                    .objects_near(pos[i], stops[i].room, self.config.landmark_radius)
                    .into_iter()
                    .find(|(_, o)| !mentioned.contains(&o.name.as_str()));
                if let Some((_, o)) = found {
                    mentioned.push(&o.name);
                    let (_, right) = side_of(pos[i], heading(i - 1), o.footprint().center());
                    let side = if right > 0.0 { Side::Right } else { Side::Left };
                    events.push(Event::Pass { object: Self::obj_ref(o), side });
                }
            }
        }
        events.push(Event::Walk { metres: walked });
        let goal = pos[n - 1];
        // The goal's room (a doorway goal belongs to the room before it), so "the oven in the kitchen" holds.
        let goal_room = room_of(n - 1);
        let near_goal = self.objects_near(goal, goal_room, self.config.stop_radius);
        let object = near_goal.first().map(|(_, o)| *o);
        // "Between" only when the goal lies between the two (they are on opposite sides of it).
        let between = object.and_then(|first| {
            near_goal.iter().skip(1).map(|(_, o)| *o).find(|o| {
                let (c1, c2) = (first.footprint().center(), o.footprint().center());
                o.name != first.name
                    && (c1[0] - goal[0]) * (c2[0] - goal[0]) + (c1[1] - goal[1]) * (c2[1] - goal[1]) < 0.0
            })
        });
        events.push(Event::Goal {
            room: goal_room.and_then(rref),
            object: object.map(Self::obj_ref),
            between: between.map(Self::obj_ref),
        });
        events
    }

    /// Where door `instance` lies among the doors of `room`, seen walking from `origin` along `heading`. `direct`: the
    /// door is the first stop after `origin`, so it lies ahead by construction.
    fn door_place(&self, instance: u32, room: u32, origin: [f64; 2], heading: f64, direct: bool) -> DoorPlace {
        let Some(taken) = self.house.doors.iter().find(|d| d.instance == instance) else { return DoorPlace::Unknown };
        let (along, right) = side_of(origin, heading, taken.center());
        if direct || right.abs() < 0.6 * along.abs().max(1.0) || along < 0.3 {
            return if along > 0.3 { DoorPlace::Ahead } else { DoorPlace::Unknown };
        }
        let side = if right > 0.0 { Side::Right } else { Side::Left };
        // The doors of this room on the same side and ahead of the origin, in walking order.
        let mut on_side: Vec<f64> = self
            .house
            .doors
            .iter()
            .filter(|d| d.rooms.contains(&room))
            .map(|d| side_of(origin, heading, d.center()))
            .filter(|&(a, r)| a > 0.3 && r.abs() >= 0.5 && (r > 0.0) == (right > 0.0))
            .map(|(a, _)| a)
            .collect();
        on_side.sort_by(f64::total_cmp);
        let n = on_side.iter().filter(|&&a| a < along - 1e-6).count() + 1;
        DoorPlace::Side { side, n, of: on_side.len().max(n) }
    }
}

//! Generating a house from a seed: the floor plan (rectangles, corridors), room types and doors drawn from the
//! room-adjacency priors of [`crate::adjacency`], then furnishing ([`crate::furnish`]).
//!
//! The plan is a binary space partition of a rectangle; large houses first get corridor strips along their long
//! axis, which become hallways. Room types come from a house programme (every home has a living room, kitchen,
//! bedroom and bathroom; larger homes draw more from a pool) and are assigned to rectangles by Metropolis sampling of
//! one score: the log-odds of the door tree's room-type pairs plus how well each room's size suits its type. The door
//! tree grows from the entrance along the best-scoring shared walls, entering bathrooms, closets and laundry rooms
//! only as dead ends where the plan allows; a few extra doors join related public rooms. The priors shape the
//! distribution of houses without fixing any one of them: the annealing's noise and the random geometry make
//! houses that break a prior when their plan offers nothing better.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::adjacency::{Affinity, affinity, is_dead_end};
use crate::error::{EnvError, Result};
use crate::furnish::furnish_house;
use crate::house::{Door, House, Object, Rect, Room, Shape, WallAxis};
use crate::priors::{RoomType, SizeClass};
use crate::semantics::class;

/// Sizes and counts of generated houses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HouseConfig {
    /// Inclusive range of the number of rooms (corridors included).
    pub rooms: [usize; 2],
    /// Mean floor area per room, m² (range).
    pub area_per_room: [f64; 2],
    /// Aspect ratio of the house's outline (range, ≥ 1).
    pub aspect: [f64; 2],
    /// Shortest side of a room, metres.
    pub min_room_side: f64,
    /// Where a room is cut, as a fraction of its longer side (range within (0, 1)).
    pub split_fraction: [f64; 2],
    /// One corridor strip per this many rooms (0: no corridors; small houses have none).
    pub rooms_per_corridor: usize,
    /// Corridor width range, metres.
    pub corridor_width: [f64; 2],
    /// Ceiling height range, metres.
    pub ceiling_height: [f64; 2],
    /// Wall thickness, metres.
    pub wall_thickness: f64,
    /// Scale of the noise on each shared wall's door score: larger makes houses depart further from the priors.
    pub door_noise: f64,
    /// Temperature the room-type assignment is sampled at, in log-odds units: 1 draws plans with probability
    /// proportional to the product of their doors' odds and size fits; towards 0 the single best plan.
    pub type_temperature: f64,
}

impl HouseConfig {
    /// Small houses of 4–9 rooms (~32 viewpoints): tests and the committed fixture world.
    pub fn small() -> Self {
        Self {
            rooms: [4, 9],
            area_per_room: [14.0, 22.0],
            aspect: [1.1, 1.6],
            min_room_side: 2.0,
            split_fraction: [0.35, 0.65],
            rooms_per_corridor: 0,
            corridor_width: [1.4, 1.8],
            ceiling_height: [2.5, 2.9],
            wall_thickness: 0.12,
            door_noise: 1.5,
            type_temperature: 1.0,
        }
    }

    /// Matterport-sized houses: 14–26 rooms with corridors, ~117 viewpoints per scan as in Matterport3D.
    pub fn matterport() -> Self {
        Self {
            rooms: [14, 26],
            area_per_room: [18.0, 24.0],
            aspect: [1.3, 2.0],
            split_fraction: [0.25, 0.75],
            rooms_per_corridor: 7,
            ..Self::small()
        }
    }

    /// Check the ranges; a configuration that cannot give a valid house is an error naming the field.
    pub fn validate(&self) -> Result<()> {
        let bad = |message: String| Err(EnvError::InvalidConfig { message });
        let range_ok = |r: [f64; 2], lo: f64| r[0].is_finite() && r[1].is_finite() && r[0] >= lo && r[0] <= r[1];
        if self.rooms[0] == 0 || self.rooms[0] > self.rooms[1] || self.rooms[1] > 200 {
            return bad(format!("house rooms {:?}: need 1 ≤ min ≤ max ≤ 200", self.rooms));
        }
        if !range_ok(self.area_per_room, 1.0) {
            return bad(format!("area per room {:?} m²: need 1 ≤ min ≤ max", self.area_per_room));
        }
        if !range_ok(self.aspect, 1.0) {
            return bad(format!("aspect {:?}: need 1 ≤ min ≤ max", self.aspect));
        }
        if !(self.min_room_side.is_finite() && self.min_room_side >= 1.0) {
            return bad(format!("min room side {} m: need ≥ 1 m", self.min_room_side));
        }
        if !(range_ok(self.split_fraction, 0.05) && self.split_fraction[1] <= 0.95) {
            return bad(format!("split fraction {:?}: need 0.05 ≤ min ≤ max ≤ 0.95", self.split_fraction));
        }
        if !range_ok(self.corridor_width, 1.2) {
            return bad(format!("corridor width {:?} m: need 1.2 ≤ min ≤ max", self.corridor_width));
        }
        if !range_ok(self.ceiling_height, 2.1) {
            return bad(format!("ceiling height {:?} m: need 2.1 ≤ min ≤ max (doors are 2.05 m)", self.ceiling_height));
        }
        if !(self.wall_thickness.is_finite() && self.wall_thickness > 0.0 && self.wall_thickness < 0.5) {
            return bad(format!("wall thickness {} m: need (0, 0.5)", self.wall_thickness));
        }
        if !(self.door_noise.is_finite() && self.door_noise >= 0.0) {
            return bad(format!("door noise {}: need ≥ 0", self.door_noise));
        }
        if !(self.type_temperature.is_finite() && self.type_temperature > 0.0) {
            return bad(format!("type temperature {}: need > 0", self.type_temperature));
        }
        Ok(())
    }
}

impl Default for HouseConfig {
    fn default() -> Self {
        Self::small()
    }
}

/// A uniform draw from `range` (its lower end when the range is empty).
pub(crate) fn uniform(rng: &mut ChaCha8Rng, range: [f64; 2]) -> f64 {
    if range[1] > range[0] { rng.random_range(range[0]..range[1]) } else { range[0] }
}

/// Round to centimetres, so that house files stay short and walls line up exactly.
pub(crate) fn cm(v: f64) -> f64 {
    (v * 100.0).round() / 100.0
}

impl House {
    /// Generate a house from a seed.
    pub fn generate(scan: &str, seed: u64, config: &HouseConfig) -> Result<House> {
        config.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n_rooms = rng.random_range(config.rooms[0]..=config.rooms[1]);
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
        let plan = floor_plan(&mut rng, n_rooms, config);
        house.bounds = plan.rects.iter().fold(plan.rects[0], |a, r| {
            Rect::new(
                [a.min[0].min(r.min[0]), a.min[1].min(r.min[1])],
                [a.max[0].max(r.max[0]), a.max[1].max(r.max[1])],
            )
        });
        let walls = shared_walls(&plan.rects);
        let noise: Vec<f64> = walls.iter().map(|_| config.door_noise * gumbel(&mut rng)).collect();
        let programme = programme(&mut rng, plan.rects.len() - plan.corridors);
        let types = assign_types(&mut rng, &plan, &walls, &noise, programme, config.type_temperature);
        let tree = door_tree(&types, &walls, &noise).ok_or_else(|| EnvError::Generation {
            scan: scan.into(),
            message: "rooms could not all be joined by doors".into(),
        })?;
        house.rooms = plan
            .rects
            .iter()
            .zip(&types)
            .enumerate()
            .map(|(i, (rect, &room_type))| Room { id: i as u32, room_type, rect: *rect })
            .collect();
        let mut next_instance = 1u32;
        house.doors = place_doors(&mut rng, &types, &walls, &tree.edges, &mut next_instance);
        house.objects = door_frames(&house);
        let furniture = furnish_house(&mut rng, &house, &mut next_instance);
        house.objects.extend(furniture);
        house.validate()?;
        Ok(house)
    }
}

/// A standard Gumbel draw: adding it to log-odds and taking the best samples in proportion to the odds.
fn gumbel(rng: &mut ChaCha8Rng) -> f64 {
    let u: f64 = rng.random_range(1e-12..1.0);
    -(-u.ln()).ln()
}

/// Rectangles of a floor plan; the first `corridors` are corridor strips (hallways).
#[derive(Debug, Clone)]
struct Plan {
    rects: Vec<Rect>,
    corridors: usize,
}

/// Corridor strips through the largest rectangles, then a binary space partition of the rest into `n` rooms.
fn floor_plan(rng: &mut ChaCha8Rng, n: usize, config: &HouseConfig) -> Plan {
    let area = n as f64 * uniform(rng, config.area_per_room);
    let aspect = uniform(rng, config.aspect);
    let width = cm((area * aspect).sqrt());
    let depth = cm(area / width);
    let mut rooms = vec![Rect::new([0.0, 0.0], [width, depth])];
    let mut corridors: Vec<Rect> = Vec::new();
    let min_side = config.min_room_side;
    let wanted = n.checked_div(config.rooms_per_corridor).unwrap_or(0);
    while corridors.len() < wanted && rooms.len() + corridors.len() + 2 <= n {
        // The largest room rectangle long enough for a corridor with rooms on both sides.
        let cw = cm(uniform(rng, config.corridor_width));
        let fits = |r: &Rect| r.width().max(r.depth()) >= 4.0 && r.width().min(r.depth()) >= cw + 2.0 * min_side;
        let Some(i) = (0..rooms.len())
            .filter(|&i| fits(&rooms[i]))
            .max_by(|&a, &b| rooms[a].area().total_cmp(&rooms[b].area()).then(b.cmp(&a)))
        else {
            break;
        };
        let r = rooms[i];
        // The strip runs along the longer side, so the rooms cut from the two halves all open onto it.
        let along_x = r.width() >= r.depth();
        let (lo, hi) = if along_x { (r.min[1], r.max[1]) } else { (r.min[0], r.max[0]) };
        let c0 = cm((lo + (hi - lo) * uniform(rng, [0.35, 0.65]) - cw / 2.0).clamp(lo + min_side, hi - min_side - cw));
        let c1 = cm(c0 + cw);
        let (a, strip, b) = if along_x {
            (
                Rect::new(r.min, [r.max[0], c0]),
                Rect::new([r.min[0], c0], [r.max[0], c1]),
                Rect::new([r.min[0], c1], r.max),
            )
        } else {
            (
                Rect::new(r.min, [c0, r.max[1]]),
                Rect::new([c0, r.min[1]], [c1, r.max[1]]),
                Rect::new([c1, r.min[1]], r.max),
            )
        };
        rooms[i] = a;
        rooms.push(b);
        corridors.push(strip);
    }
    while rooms.len() + corridors.len() < n {
        // Split the largest splittable rectangle across its longer side.
        let mut order: Vec<usize> = (0..rooms.len()).collect();
        order.sort_by(|&a, &b| rooms[b].area().total_cmp(&rooms[a].area()));
        let Some(&i) = order.iter().find(|&&i| rooms[i].width().max(rooms[i].depth()) >= 2.0 * min_side) else {
            break;
        };
        let r = rooms[i];
        let along_x = r.width() >= r.depth();
        let (lo, hi) = if along_x { (r.min[0], r.max[0]) } else { (r.min[1], r.max[1]) };
        let fraction = uniform(rng, config.split_fraction);
        let cut = cm((lo + (hi - lo) * fraction).clamp(lo + min_side, hi - min_side));
        let (a, b) = if along_x {
            (Rect::new(r.min, [cut, r.max[1]]), Rect::new([cut, r.min[1]], r.max))
        } else {
            (Rect::new(r.min, [r.max[0], cut]), Rect::new([r.min[0], cut], r.max))
        };
        rooms[i] = a;
        rooms.push(b);
    }
    let n_corridors = corridors.len();
    corridors.extend(rooms);
    Plan { rects: corridors, corridors: n_corridors }
}

/// The room types of a house's non-corridor rooms: the four every home has, then draws from a pool (some types at
/// most once per house).
fn programme(rng: &mut ChaCha8Rng, n: usize) -> Vec<RoomType> {
    use RoomType::*;
    let mut types = vec![LivingRoom, Kitchen, Bedroom, Bathroom];
    let pool = [
        (Bedroom, 3.0),
        (Bathroom, 2.0),
        (DiningRoom, 2.0),
        (Office, 1.2),
        (LaundryRoom, 1.2),
        (Closet, 1.5),
        (Hallway, 1.0),
        (Entryway, 1.0),
        (FamilyRoom, 0.6),
    ];
    let unique = [DiningRoom, LaundryRoom, Entryway, FamilyRoom];
    while types.len() < n {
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
    types.truncate(n);
    types
}

/// A wall shared by two rooms, long enough for a door: the rooms, orientation, coordinate and overlap.
#[derive(Debug, Clone, Copy, PartialEq)]
struct SharedWall {
    rooms: [usize; 2],
    axis: WallAxis,
    at: f64,
    span: [f64; 2],
}

/// Shortest shared wall a door is put in, metres.
const MIN_DOOR_WALL: f64 = 1.5;

fn shared_walls(rects: &[Rect]) -> Vec<SharedWall> {
    let mut walls = Vec::new();
    for i in 0..rects.len() {
        for j in i + 1..rects.len() {
            if let Some((axis, at, span)) = shared_wall(&rects[i], &rects[j])
                && span[1] - span[0] >= MIN_DOOR_WALL
            {
                walls.push(SharedWall { rooms: [i, j], axis, at, span });
            }
        }
    }
    walls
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

/// The door tree of an assignment and its score.
#[derive(Debug, Clone)]
struct DoorTree {
    /// Indices into the shared walls.
    edges: Vec<usize>,
    /// Sum of the tree's door log-odds (with their noise), less a penalty for each dead-end room walked through.
    score: f64,
}

/// Penalty for a door tree that reaches a room through a bathroom, closet or laundry room.
const THROUGH_DEAD_END: f64 = 4.0;

/// Grow the door tree from the entrance (the entryway, else the living room, else room 0): at each step the best
/// door from a reached room to an unreached one. Rooms one walks through come first; bathrooms, closets and laundry
/// rooms are attached once every such room is reached, each through its best door to any reached neighbour (so its
/// host is drawn in proportion to the pairs' odds, the door noise being Gumbel), and no room is entered through a
/// dead end while another door is open. `None` when some room cannot be reached.
fn door_tree(types: &[RoomType], walls: &[SharedWall], noise: &[f64]) -> Option<DoorTree> {
    let n = types.len();
    let root = types
        .iter()
        .position(|&t| t == RoomType::Entryway)
        .or_else(|| types.iter().position(|&t| t == RoomType::LivingRoom))
        .unwrap_or(0);
    let mut reached = vec![false; n];
    reached[root] = true;
    let weight = |w: &SharedWall, k: usize| affinity(types[w.rooms[0]], types[w.rooms[1]]).odds().ln() + noise[k];
    let mut tree = DoorTree { edges: Vec::with_capacity(n.saturating_sub(1)), score: 0.0 };
    for _ in 1..n {
        // Ranked by (not through a dead end, not into a dead end, weight).
        let mut best: Option<((bool, bool), f64, usize, usize)> = None;
        for (k, w) in walls.iter().enumerate() {
            let [a, b] = w.rooms;
            let (from, to) = match (reached[a], reached[b]) {
                (true, false) => (a, b),
                (false, true) => (b, a),
                _ => continue,
            };
            let rank = (!(from != root && is_dead_end(types[from])), !is_dead_end(types[to]));
            let candidate = (rank, weight(w, k), k, to);
            let better = match best {
                None => true,
                Some((best_rank, best_weight, _, _)) => {
                    rank > best_rank || (rank == best_rank && candidate.1 > best_weight)
                }
            };
            if better {
                best = Some(candidate);
            }
        }
        let ((open, _), w, k, to) = best?;
        reached[to] = true;
        tree.edges.push(k);
        tree.score += w - if open { 0.0 } else { THROUGH_DEAD_END };
    }
    Some(tree)
}

/// How well a rectangle suits a room type: 0 at its preferred size, negative away from it (log-area squared), and
/// hallways want elongated rectangles.
fn size_fit(room: RoomType, rect: &Rect, mean_area: f64) -> f64 {
    let target = mean_area
        * match (room, room.size_class()) {
            (RoomType::Closet, _) => 0.35,
            (RoomType::Hallway, _) => 0.8,
            (_, SizeClass::Large) => 1.6,
            (_, SizeClass::Medium) => 1.0,
            (_, SizeClass::Small) => 0.55,
        };
    let misfit = (rect.area() / target).ln();
    let elongation = rect.width().max(rect.depth()) / rect.width().min(rect.depth());
    let shape = if room == RoomType::Hallway { (2.5 - elongation).max(0.0) } else { (elongation - 2.5).max(0.0) };
    -misfit * misfit - shape
}

/// Assign the programme's types to the non-corridor rectangles by Metropolis sampling of swaps: annealed from a hot
/// start down to `temperature`, then the state reached is the house's (not the best one seen), so plans are drawn
/// in proportion to `exp(score / temperature)` — the door tree's log-odds plus the size fits. Corridors are
/// hallways.
fn assign_types(
    rng: &mut ChaCha8Rng,
    plan: &Plan,
    walls: &[SharedWall],
    noise: &[f64],
    mut programme: Vec<RoomType>,
    temperature: f64,
) -> Vec<RoomType> {
    let n = plan.rects.len();
    let mean_area = plan.rects.iter().map(Rect::area).sum::<f64>() / n.max(1) as f64;
    // Start from large types in large rooms, as a person sketching a plan would.
    programme.sort_by_key(|t| t.size_class());
    let mut free: Vec<usize> = (plan.corridors..n).collect();
    free.sort_by(|&a, &b| plan.rects[b].area().total_cmp(&plan.rects[a].area()).then(a.cmp(&b)));
    let mut types = vec![RoomType::Hallway; n];
    for (&i, &t) in free.iter().zip(&programme) {
        types[i] = t;
    }
    let score = |types: &[RoomType]| {
        let fit: f64 = types.iter().zip(&plan.rects).map(|(&t, r)| size_fit(t, r, mean_area)).sum();
        door_tree(types, walls, noise).map_or(f64::NEG_INFINITY, |t| t.score) + fit
    };
    if free.len() < 2 {
        return types;
    }
    let mut current = score(&types);
    let steps = 60 * free.len();
    let hot = 3.0f64.max(temperature);
    for step in 0..steps {
        // Geometric cooling over the first half, then sampling at the final temperature.
        let t = (step as f64 / (steps as f64 / 2.0)).min(1.0);
        let temp = hot * (temperature / hot).powf(t);
        let a = free[rng.random_range(0..free.len())];
        let b = free[rng.random_range(0..free.len())];
        if types[a] == types[b] {
            continue;
        }
        types.swap(a, b);
        let next = score(&types);
        let accept = next >= current || rng.random_range(0.0..1.0) < ((next - current) / temp).exp();
        if accept {
            current = next;
        } else {
            types.swap(a, b);
        }
    }
    if current == f64::NEG_INFINITY {
        // No swap found a connected plan; the caller reports it.
        return types;
    }
    types
}

/// Doors of the tree, plus extra doors between non-dead-end rooms whose pair is common or related (an arch between
/// kitchen and dining room, a second way into the living room), so some paths have alternatives.
fn place_doors(
    rng: &mut ChaCha8Rng,
    types: &[RoomType],
    walls: &[SharedWall],
    tree: &[usize],
    next_instance: &mut u32,
) -> Vec<Door> {
    let mut chosen: Vec<usize> = tree.to_vec();
    for (k, w) in walls.iter().enumerate() {
        if chosen.contains(&k) {
            continue;
        }
        let [a, b] = w.rooms.map(|r| types[r]);
        let p = match affinity(a, b) {
            Affinity::Related => 0.45,
            Affinity::Common => 0.2,
            _ => 0.0,
        };
        if !is_dead_end(a) && !is_dead_end(b) && p > 0.0 && rng.random_bool(p) {
            chosen.push(k);
        }
    }
    chosen.sort_unstable();
    chosen
        .into_iter()
        .map(|k| {
            let w = walls[k];
            let width = cm(uniform(rng, [0.9, 1.1]));
            let lo = w.span[0] + 0.25 + width / 2.0;
            let hi = w.span[1] - 0.25 - width / 2.0;
            let centre = cm(uniform(rng, [lo, hi.max(lo)]));
            let door = Door {
                instance: *next_instance,
                rooms: w.rooms.map(|r| r as u32),
                axis: w.axis,
                at: w.at,
                span: [cm(centre - width / 2.0), cm(centre + width / 2.0)],
                height: 2.05,
            };
            *next_instance += 1;
            door
        })
        .collect()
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::priors::priors;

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
        }
    }

    /// Rooms of `h` holding an object named `name`.
    fn rooms_with(h: &House, name: &str) -> Vec<u32> {
        h.objects.iter().filter(|o| o.name == name).map(|o| o.room).collect()
    }

    #[test]
    fn ensembles_make_objects_predict_each_other() {
        // In kitchens, a sink is far likelier where there is an oven than where there is none.
        let (mut with, mut with_sink, mut without, mut without_sink) = (0, 0, 0, 0);
        for seed in 0..60 {
            let h = house(seed);
            for room in h.rooms.iter().filter(|r| r.room_type == RoomType::Kitchen) {
                let oven = rooms_with(&h, "oven").contains(&room.id);
                let sink = rooms_with(&h, "sink").contains(&room.id);
                if oven {
                    with += 1;
                    with_sink += usize::from(sink);
                } else {
                    without += 1;
                    without_sink += usize::from(sink);
                }
            }
        }
        let p_with = with_sink as f64 / with.max(1) as f64;
        let p_without = without_sink as f64 / without.max(1) as f64;
        assert!(with >= 30 && without >= 3, "{with} kitchens with an oven, {without} without");
        assert!(p_with > 0.8 && p_without < 0.5, "P(sink | oven) = {p_with}, P(sink | no oven) = {p_without}");
    }

    #[test]
    fn ensemble_members_stand_side_by_side() {
        // A bed's nightstands, when the bed drew its ensemble, stand against the same wall right beside it.
        let mut beside = 0;
        let mut nightstands = 0;
        for seed in 0..30 {
            let h = house(seed);
            for bed in h.objects.iter().filter(|o| o.name == "bed") {
                let b = bed.footprint();
                for n in h.objects.iter().filter(|o| o.name == "nightstand" && o.room == bed.room) {
                    nightstands += 1;
                    let f = n.footprint();
                    let gap = b.grow(0.2).overlaps(&f);
                    beside += usize::from(gap);
                }
            }
        }
        assert!(nightstands >= 20 && beside * 10 >= nightstands * 7, "{beside} of {nightstands} beside their bed");
    }

    #[test]
    fn matterport_houses_have_corridors_and_dead_end_service_rooms() {
        let config = HouseConfig::matterport();
        let (mut dead_ends, mut dead_end_leaves, mut corridors) = (0, 0, 0);
        for seed in 0..12 {
            let h = House::generate("TestScan002", seed, &config).unwrap();
            assert!((14..=26).contains(&h.rooms.len()), "seed {seed}: {} rooms", h.rooms.len());
            corridors += h.rooms.iter().filter(|r| r.room_type == RoomType::Hallway).count();
            for room in h.rooms.iter().filter(|r| is_dead_end(r.room_type)) {
                dead_ends += 1;
                let doors = h.doors.iter().filter(|d| d.rooms.contains(&room.id)).count();
                dead_end_leaves += usize::from(doors == 1);
            }
        }
        assert!(corridors >= 24, "{corridors} hallways in 12 houses");
        assert!(dead_end_leaves * 10 >= dead_ends * 9, "{dead_end_leaves} of {dead_ends} service rooms are dead ends");
    }

    #[test]
    fn bad_configurations_are_refused() {
        let bad = [
            HouseConfig { rooms: [0, 3], ..HouseConfig::small() },
            HouseConfig { rooms: [5, 4], ..HouseConfig::small() },
            HouseConfig { area_per_room: [f64::NAN, 3.0], ..HouseConfig::small() },
            HouseConfig { split_fraction: [0.5, 1.0], ..HouseConfig::small() },
            HouseConfig { ceiling_height: [1.5, 2.0], ..HouseConfig::small() },
        ];
        for config in bad {
            let err = House::generate("TestScan003", 1, &config).unwrap_err();
            assert!(matches!(err, EnvError::InvalidConfig { .. }), "{config:?}: {err}");
        }
    }
}

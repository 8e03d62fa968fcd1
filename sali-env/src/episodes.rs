//! Episodes: R2R-style paths with generated instructions and REVERIE-style object goals.
//!
//! Paths are shortest paths of the evaluators' own graph ([`sali_eval::ScanGraph`]), rebuilt from its Dijkstra
//! distances so that summing the path left to right gives the distance bit for bit (SPL = 1 exactly). Instructions
//! are written from the path: the start turn, turns at viewpoints, rooms entered, doors and landmarks passed, and
//! where to stop, in four styles so that the paper's S1 (rooms only), S2 (objects only) and S3 (rich) subsets all
//! occur. Every room or object named is on the path or within a few metres of it.

use std::collections::BTreeMap;
use std::f64::consts::PI;

use rand::seq::IndexedRandom;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sali_eval::{BBoxesFile, R2rEpisode, ReverieEpisode, ScanGraph};

use crate::house::House;
use crate::navgraph::NavGraph;
use crate::priors::object_kind;

/// How an instruction talks about the path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Style {
    /// Rooms and turns only (aims at S1).
    Rooms,
    /// Objects, doors and turns only (aims at S2).
    Objects,
    /// Rooms, objects and turns (aims at S3).
    Mixed,
    /// One sentence: the goal room and the object to stop by.
    Brief,
}

/// Path lengths and sampling rules.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeConfig {
    /// Inclusive range of edges on a path (R2R paths have 4–6 edges, 5–7 viewpoints).
    pub hops: [usize; 2],
    /// Landmarks are objects within this distance of a path viewpoint, metres.
    pub landmark_radius: f64,
    /// The stop object is the nearest object within this distance of the goal, metres.
    pub stop_radius: f64,
}

impl Default for EpisodeConfig {
    fn default() -> Self {
        Self { hops: [4, 6], landmark_radius: 1.6, stop_radius: 2.5 }
    }
}

/// A sampled path: viewpoint indices of the [`NavGraph`] and its length.
#[derive(Debug, Clone, PartialEq)]
pub struct SampledPath {
    /// Viewpoint indices, start first.
    pub nodes: Vec<usize>,
    /// Graph length in metres (the evaluators' distance).
    pub length: f64,
    /// Start heading, radians.
    pub heading: f64,
}

/// Samples shortest paths of one house.
#[derive(Debug)]
pub struct PathSampler<'a> {
    graph: &'a NavGraph,
    scan_graph: ScanGraph,
    /// NavGraph index -> ScanGraph index.
    to_scan: Vec<u32>,
    to_nav: Vec<usize>,
}

/// Round to centimetres as the released `distance` fields.
fn round2(v: f64) -> f64 {
    (v * 100.0).round() / 100.0
}

/// Round a heading to milliradians as the released files.
fn round3(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}

/// Heading of the horizontal move a → b, radians in [0, 2π).
pub fn heading_between(a: [f64; 3], b: [f64; 3]) -> f64 {
    (b[0] - a[0]).atan2(b[1] - a[1]).rem_euclid(2.0 * PI)
}

/// Angle wrapped to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let w = a.rem_euclid(2.0 * PI);
    if w > PI { w - 2.0 * PI } else { w }
}

impl<'a> PathSampler<'a> {
    /// A sampler over `graph` (with `scan_graph` built from its records).
    pub fn new(graph: &'a NavGraph, scan_graph: ScanGraph) -> Self {
        let to_scan: Vec<u32> =
            graph.viewpoints.iter().map(|v| scan_graph.index_of(&v.id).unwrap_or(u32::MAX)).collect();
        let mut to_nav = vec![usize::MAX; scan_graph.len()];
        for (i, &s) in to_scan.iter().enumerate() {
            if s != u32::MAX {
                to_nav[s as usize] = i;
            }
        }
        Self { graph, scan_graph, to_scan, to_nav }
    }

    /// The evaluators' graph.
    pub fn scan_graph(&self) -> &ScanGraph {
        &self.scan_graph
    }

    /// The shortest path start → goal, rebuilt from Dijkstra distances so its left-to-right sum is exact.
    pub fn shortest_path(&self, start: usize, goal: usize) -> Option<SampledPath> {
        let s = self.to_scan[start];
        let dist = self.scan_graph.dijkstra(s);
        self.rebuild(&dist, s, self.to_scan[goal])
    }

    fn rebuild(&self, dist: &[f64], s: u32, g: u32) -> Option<SampledPath> {
        if !dist.get(g as usize)?.is_finite() {
            return None;
        }
        let mut nodes = vec![g];
        let mut v = g;
        while v != s {
            let &(u, _) =
                self.scan_graph.neighbors(v).iter().find(|&&(u, w)| dist[u as usize] + w == dist[v as usize])?;
            nodes.push(u);
            v = u;
        }
        nodes.reverse();
        Some(SampledPath {
            nodes: nodes.iter().map(|&n| self.to_nav[n as usize]).collect(),
            length: dist[g as usize],
            heading: 0.0,
        })
    }

    /// A random path with a hop count in `config.hops`, avoiding (start, goal) pairs in `used`.
    pub fn sample(
        &self,
        rng: &mut ChaCha8Rng,
        config: &EpisodeConfig,
        used: &mut std::collections::BTreeSet<(usize, usize)>,
    ) -> Option<SampledPath> {
        let n = self.graph.viewpoints.len();
        for _ in 0..50 {
            let start = rng.random_range(0..n);
            let s = self.to_scan[start];
            let dist = self.scan_graph.dijkstra(s);
            let mut goals: Vec<SampledPath> = (0..n)
                .filter(|&g| g != start && !used.contains(&(start, g)))
                .filter_map(|g| self.rebuild(&dist, s, self.to_scan[g]))
                .filter(|p| (config.hops[0]..=config.hops[1]).contains(&(p.nodes.len() - 1)))
                .collect();
            if goals.is_empty() {
                continue;
            }
            let mut path = goals.swap_remove(rng.random_range(0..goals.len()));
            used.insert((start, *path.nodes.last().unwrap_or(&start)));
            path.heading = round3(rng.random_range(0.0..2.0 * PI));
            return Some(path);
        }
        None
    }
}

/// What the instruction writer knows about one path viewpoint.
#[derive(Debug, Clone)]
struct Stop {
    position: [f64; 3],
    room: Option<u32>,
    door: Option<u32>,
}

/// One event along a path.
#[derive(Debug, Clone, PartialEq)]
enum Event {
    Start { turn: Turn, room: Option<String>, leaves: bool },
    Turn(Turn),
    Enter(String),
    Door,
    Pass { object: String, side: &'static str },
    Goal { room: Option<String>, object: Option<String> },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Turn {
    Straight,
    Left,
    Right,
    Around,
}

fn classify_turn(rel: f64) -> Turn {
    let deg = rel.to_degrees();
    if deg.abs() < 40.0 {
        Turn::Straight
    } else if deg.abs() > 140.0 {
        Turn::Around
    } else if deg > 0.0 {
        Turn::Right
    } else {
        Turn::Left
    }
}

/// Writes instructions for paths of one house.
#[derive(Debug)]
pub struct InstructionWriter<'a> {
    house: &'a House,
    graph: &'a NavGraph,
    config: EpisodeConfig,
}

fn pick<'s>(rng: &mut ChaCha8Rng, options: &[&'s str]) -> &'s str {
    options.choose(rng).copied().unwrap_or("")
}

fn capitalise(s: &str) -> String {
    let mut c = s.chars();
    match c.next() {
        Some(f) => f.to_uppercase().collect::<String>() + c.as_str(),
        None => String::new(),
    }
}

impl<'a> InstructionWriter<'a> {
    /// A writer for `house` and its `graph`.
    pub fn new(house: &'a House, graph: &'a NavGraph, config: EpisodeConfig) -> Self {
        Self { house, graph, config }
    }

    fn stop(&self, node: usize) -> Stop {
        let vp = &self.graph.viewpoints[node];
        Stop { position: vp.position, room: vp.room, door: vp.door }
    }

    fn room_name(&self, room: u32) -> String {
        self.house.rooms[room as usize].room_type.name().to_owned()
    }

    /// Objects (not doors or windows) in `room` within `radius` of `p`, nearest first.
    fn objects_near(&self, p: [f64; 3], room: Option<u32>, radius: f64) -> Vec<(f64, &'a str)> {
        let mut near: Vec<(f64, &str)> = self
            .house
            .objects
            .iter()
            .filter(|o| o.name != "door" && o.name != "window" && room.is_none_or(|r| o.room == r))
            .map(|o| (o.footprint().distance_to([p[0], p[1]]), o.name.as_str()))
            .filter(|(d, _)| *d <= radius)
            .collect();
        near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(b.1)));
        near
    }

    fn events(&self, path: &SampledPath) -> Vec<Event> {
        let stops: Vec<Stop> = path.nodes.iter().map(|&n| self.stop(n)).collect();
        let n = stops.len();
        let heading = |i: usize| heading_between(stops[i].position, stops[i + 1].position);
        // Rooms along the path (a doorway viewpoint belongs to the room after it).
        let room_of = |i: usize| {
            stops[i]
                .room
                .or_else(|| stops.get(i + 1).and_then(|s| s.room))
                .or_else(|| i.checked_sub(1).and_then(|p| stops[p].room))
        };
        let first_room = room_of(0);
        let leaves = (1..n).any(|i| room_of(i) != first_room);
        let mut events = vec![Event::Start {
            turn: classify_turn(wrap_angle(heading(0) - path.heading)),
            room: first_room.map(|r| self.room_name(r)),
            leaves,
        }];
        let mut current = first_room;
        let mut mentioned: Vec<&str> = Vec::new();
        #[allow(clippy::needless_range_loop)] // i indexes stops and their headings together.
        for i in 1..n {
            if i < n - 1 {
                let turn = classify_turn(wrap_angle(heading(i) - heading(i - 1)));
                if turn != Turn::Straight {
                    events.push(Event::Turn(turn));
                }
            }
            if stops[i].door.is_some() {
                events.push(Event::Door);
            }
            let room = room_of(i);
            if room != current {
                if let Some(r) = room {
                    events.push(Event::Enter(self.room_name(r)));
                }
                current = room;
            }
            if i < n - 1 && stops[i].door.is_none() {
                let dir = heading(i - 1);
                if let Some(&(_, name)) = self
                    .objects_near(stops[i].position, stops[i].room, self.config.landmark_radius)
                    .iter()
                    .find(|(_, name)| !mentioned.contains(name))
                {
                    mentioned.push(name);
                    let side = self.side_of(stops[i].position, dir, name, stops[i].room);
                    events.push(Event::Pass { object: name.to_owned(), side });
                }
            }
        }
        let goal = &stops[n - 1];
        let object =
            self.objects_near(goal.position, goal.room, self.config.stop_radius).first().map(|(_, n)| (*n).to_owned());
        events.push(Event::Goal { room: room_of(n - 1).map(|r| self.room_name(r)), object });
        events
    }

    /// Whether the named object near `p` is to the left or right of the walking direction.
    fn side_of(&self, p: [f64; 3], heading: f64, name: &str, room: Option<u32>) -> &'static str {
        let Some(obj) =
            self.house.objects.iter().filter(|o| o.name == name && room.is_none_or(|r| o.room == r)).min_by(|a, b| {
                a.footprint().distance_to([p[0], p[1]]).total_cmp(&b.footprint().distance_to([p[0], p[1]]))
            })
        else {
            return "left";
        };
        let c = obj.footprint().center();
        let (dx, dy) = (c[0] - p[0], c[1] - p[1]);
        // Heading direction (sin h, cos h); right is (cos h, -sin h).
        if dx * heading.cos() - dy * heading.sin() > 0.0 { "right" } else { "left" }
    }

    /// Write one instruction in `style`; `None` when the path lacks what the style needs (for example fewer than two
    /// objects for [`Style::Objects`]).
    pub fn write(&self, rng: &mut ChaCha8Rng, path: &SampledPath, style: Style) -> Option<String> {
        let events = self.events(path);
        let objects = events.iter().filter(|e| matches!(e, Event::Door | Event::Pass { .. })).count()
            + usize::from(matches!(events.last(), Some(Event::Goal { object: Some(_), .. })));
        match style {
            Style::Objects if objects < 2 => return None,
            Style::Mixed if objects < 1 => return None,
            Style::Brief if !matches!(events.last(), Some(Event::Goal { room: Some(_), object: Some(_) })) => {
                return None;
            }
            _ => {}
        }
        let (rooms, things) = match style {
            Style::Rooms => (true, false),
            Style::Objects => (false, true),
            Style::Mixed | Style::Brief => (true, true),
        };
        if style == Style::Brief {
            let Some(Event::Goal { room: Some(room), object: Some(object) }) = events.last() else { return None };
            let verb = pick(rng, &["Go to the", "Head to the", "Walk into the", "Make your way to the"]);
            let stop = pick(rng, &["stop next to the", "wait by the", "stand in front of the", "stop near the"]);
            return Some(format!("{verb} {room} and {stop} {object}."));
        }
        let mut clauses: Vec<String> = Vec::new();
        let mut previous_door = false;
        for event in &events {
            // Mixed instructions leave out some doors and landmarks, as people do, to stay near R2R's length.
            if style == Style::Mixed {
                let skip = match event {
                    Event::Door => rng.random_bool(0.7),
                    Event::Pass { .. } => rng.random_bool(0.5),
                    Event::Turn(_) => rng.random_bool(0.3),
                    _ => false,
                };
                if skip {
                    continue;
                }
            }
            let door_again = previous_door && matches!(event, Event::Door);
            previous_door = matches!(event, Event::Door) && things;
            if door_again {
                clauses.push("go through the next door".to_owned());
                continue;
            }
            let clause = match event {
                Event::Start { turn, room, leaves } => {
                    let turn_words = match turn {
                        Turn::Straight => {
                            pick(rng, &["walk forward", "go straight ahead", "head forward", "move straight ahead"])
                        }
                        Turn::Left => pick(rng, &["turn left", "turn to your left", "make a left"]),
                        Turn::Right => pick(rng, &["turn right", "turn to your right", "make a right"]),
                        Turn::Around => {
                            pick(rng, &["turn around", "turn all the way around", "face the opposite direction"])
                        }
                    };
                    match room {
                        Some(r) if rooms && *leaves => {
                            let verb = pick(rng, &["walk out of the", "exit the", "leave the", "head out of the"]);
                            format!("{turn_words} and {verb} {r}")
                        }
                        Some(r) if rooms => {
                            let verb = pick(rng, &["walk across the", "go through the", "move across the"]);
                            format!("{turn_words} and {verb} {r}")
                        }
                        _ => turn_words.to_owned(),
                    }
                }
                Event::Turn(turn) => match turn {
                    Turn::Left => pick(rng, &["turn left", "take a left", "make a left turn", "go left"]).to_owned(),
                    Turn::Right => {
                        pick(rng, &["turn right", "take a right", "make a right turn", "go right"]).to_owned()
                    }
                    Turn::Around => pick(rng, &["turn around", "double back"]).to_owned(),
                    Turn::Straight => continue,
                },
                Event::Enter(r) if rooms => {
                    format!(
                        "{} {r}",
                        pick(rng, &["walk into the", "enter the", "go into the", "continue into the", "head into the"])
                    )
                }
                Event::Door if things => {
                    pick(rng, &["go through the door", "walk through the door", "pass through the door"]).to_owned()
                }
                Event::Pass { object, side } if things => match rng.random_range(0..3) {
                    0 => format!(
                        "{} {object}",
                        pick(rng, &["walk past the", "go past the", "continue past the", "pass the"])
                    ),
                    1 => format!(
                        "{} with the {object} on your {side}",
                        pick(rng, &["keep going", "continue forward", "walk on"])
                    ),
                    _ => format!("go past the {object} on your {side}"),
                },
                Event::Goal { room, object } => {
                    let room = room.as_ref().filter(|_| rooms);
                    let object = object.as_ref().filter(|_| things);
                    match (room, object) {
                        (Some(r), Some(o)) => format!(
                            "{} {r} {} {o}",
                            pick(rng, &["stop in the", "wait inside the", "come to a stop in the"]),
                            pick(rng, &["next to the", "by the", "in front of the", "near the"])
                        ),
                        (Some(r), None) => {
                            format!(
                                "{} {r}",
                                pick(
                                    rng,
                                    &[
                                        "stop once you are inside the",
                                        "wait in the",
                                        "stop just inside the",
                                        "stand in the middle of the"
                                    ]
                                )
                            )
                        }
                        (None, Some(o)) => {
                            format!(
                                "{} {o}",
                                pick(
                                    rng,
                                    &["stop next to the", "wait by the", "stop in front of the", "stand near the"]
                                )
                            )
                        }
                        (None, None) => pick(rng, &["stop there", "wait there"]).to_owned(),
                    }
                }
                _ => continue,
            };
            clauses.push(clause);
        }
        // The rooms style needs two room terms: a path inside one room names it again at the stop.
        Some(self.join(rng, clauses))
    }

    fn join(&self, rng: &mut ChaCha8Rng, clauses: Vec<String>) -> String {
        let mut sentences: Vec<String> = Vec::new();
        let mut current: Vec<String> = Vec::new();
        let last = clauses.len().saturating_sub(1);
        for (i, clause) in clauses.into_iter().enumerate() {
            current.push(clause);
            let full = current.len() >= 2 + usize::from(rng.random_bool(0.3));
            if full || i == last {
                let text = match current.len() {
                    1 => current[0].clone(),
                    2 => format!("{} {} {}", current[0], pick(rng, &["and", "and then", ", then"]), current[1]),
                    _ => {
                        let head = current[..current.len() - 1].join(", ");
                        format!("{head} and {}", current[current.len() - 1])
                    }
                };
                sentences.push(capitalise(&text.replace(" , ", ", ")) + ".");
                current.clear();
            }
        }
        sentences.join(" ")
    }

    /// Three instructions in three different styles; styles that cannot describe the path are skipped for others.
    pub fn three(&self, rng: &mut ChaCha8Rng, path: &SampledPath) -> Vec<(Style, String)> {
        let mut styles = vec![Style::Rooms, Style::Objects, Style::Mixed, Style::Mixed, Style::Brief];
        rand::seq::SliceRandom::shuffle(styles.as_mut_slice(), rng);
        let mut out: Vec<(Style, String)> = Vec::new();
        for style in styles {
            if out.len() == 3 {
                break;
            }
            if style == Style::Brief && out.iter().any(|(s, _)| *s == Style::Brief) {
                continue;
            }
            if let Some(text) = self.write(rng, path, style)
                && !out.iter().any(|(_, t)| *t == text)
            {
                out.push((style, text));
            }
        }
        while out.len() < 3 {
            let text = self.write(rng, path, Style::Rooms).unwrap_or_default();
            out.push((Style::Rooms, text));
        }
        out
    }

    /// A REVERIE-style high-level instruction for the object `instance`.
    pub fn object_goal(&self, rng: &mut ChaCha8Rng, instance: u32) -> Option<String> {
        let obj = self.house.object(instance)?;
        let room = self.room_name(obj.room);
        let actions: &[&str] = object_kind(&obj.name).map_or(&["clean", "check"], |k| k.actions);
        let action = pick(rng, actions);
        let name = &obj.name;
        let text = match rng.random_range(0..4) {
            0 => format!("Go to the {room} and {action} the {name}"),
            1 => format!("{} the {name} in the {room}", capitalise(action)),
            2 => format!("Please {action} the {name} that is in the {room}"),
            _ => format!("Enter the {room} and {action} the {name} there"),
        };
        Some(text)
    }
}

/// Generated episodes of one house.
#[derive(Debug, Clone, Default)]
pub struct HouseEpisodes {
    /// R2R episodes with the style of each instruction.
    pub r2r: Vec<(R2rEpisode, Vec<Style>)>,
    /// REVERIE episodes.
    pub reverie: Vec<ReverieEpisode>,
}

/// How many episodes a house gets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EpisodeCounts {
    /// R2R paths.
    pub r2r: usize,
    /// REVERIE object goals.
    pub reverie: usize,
}

/// Sample R2R and REVERIE episodes for one house. `path_ids` yields fresh ids; `used` holds the (start, goal) pairs
/// already taken in this house (so val_seen paths differ from train paths); `bboxes` gives object visibility.
#[allow(clippy::too_many_arguments)]
pub fn house_episodes(
    house: &House,
    graph: &NavGraph,
    sampler: &PathSampler<'_>,
    bboxes: &BBoxesFile,
    counts: EpisodeCounts,
    config: &EpisodeConfig,
    seed: u64,
    path_ids: &mut impl Iterator<Item = u64>,
    used: &mut std::collections::BTreeSet<(usize, usize)>,
) -> HouseEpisodes {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let writer = InstructionWriter::new(house, graph, *config);
    let mut out = HouseEpisodes::default();
    while out.r2r.len() < counts.r2r {
        let Some(path) = sampler.sample(&mut rng, config, used) else { break };
        let Some(path_id) = path_ids.next() else { break };
        let instructions = writer.three(&mut rng, &path);
        out.r2r.push((
            R2rEpisode {
                distance: Some(round2(path.length)),
                scan: house.scan.clone(),
                path_id,
                path: path.nodes.iter().map(|&i| graph.viewpoints[i].id.clone()).collect(),
                heading: path.heading,
                instructions: instructions.iter().map(|(_, t)| t.clone()).collect(),
            },
            instructions.iter().map(|(s, _)| *s).collect(),
        ));
    }
    let mut tries = 0;
    while out.reverie.len() < counts.reverie && tries < 20 * counts.reverie.max(1) {
        tries += 1;
        let Some(path) = sampler.sample(&mut rng, config, used) else { break };
        let goal = &graph.viewpoints[*path.nodes.last().unwrap_or(&0)];
        let key = format!("{}_{}", house.scan, goal.id);
        // Targets: furniture visible from the goal, in the goal's room when it has one.
        let visible: BTreeMap<u32, &sali_eval::BBoxObject> = bboxes
            .get(&key)
            .map(|m| m.iter().filter_map(|(id, o)| id.parse::<u32>().ok().map(|i| (i, o))).collect())
            .unwrap_or_default();
        let targets: Vec<u32> = visible
            .iter()
            .filter(|(_, o)| !o.visible_pos.is_empty() && o.name != "door" && o.name != "window")
            .map(|(&id, _)| id)
            .filter(|&id| goal.room.is_none_or(|r| house.object(id).is_some_and(|o| o.room == r)))
            .collect();
        let Some(&target) = targets.choose(&mut rng) else { continue };
        let Some(path_id) = path_ids.next() else { break };
        let instructions: Vec<String> = (0..3).filter_map(|_| writer.object_goal(&mut rng, target)).collect();
        let detailed = writer.three(&mut rng, &path);
        out.reverie.push(ReverieEpisode {
            distance: Some(round2(path.length)),
            ix: None,
            scan: house.scan.clone(),
            heading: path.heading,
            instructions_l: Some(detailed.into_iter().map(|(_, t)| t).collect()),
            path_id: Some(path_id),
            obj_id: Some(u64::from(target)),
            path: path.nodes.iter().map(|&i| graph.viewpoints[i].id.clone()).collect(),
            id: format!("{path_id}_{target}"),
            instructions,
        });
    }
    out
}

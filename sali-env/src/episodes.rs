//! Episodes: R2R-style paths with generated instructions and REVERIE-style object goals.
//!
//! Paths are shortest paths of the evaluators' own graph ([`sali_eval::ScanGraph`]), rebuilt from its Dijkstra
//! distances so that summing the path left to right gives the distance bit for bit (SPL = 1 exactly). Instructions
//! are written from the path: the start turn, turns at viewpoints, rooms entered, doors and landmarks passed, and
//! where to stop, in four styles so that the paper's S1 (rooms only), S2 (objects only) and S3 (rich) subsets all
//! occur ([`crate::language`] writes them). Every room or object named is on the path or within 3 m of it.

use std::collections::BTreeMap;
use std::f64::consts::PI;

use rand::seq::IndexedRandom;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sali_eval::{BBoxesFile, R2rEpisode, ReverieEpisode, ScanGraph};

use crate::house::House;
pub use crate::language::{InstructionWriter, Style};
use crate::navgraph::NavGraph;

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

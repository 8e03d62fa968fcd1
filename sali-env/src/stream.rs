//! Streaming training data: panoramas, discrete views and imagination samples rendered on demand from a world (a
//! directory written by [`World::write`] or an in-memory [`World`]), deterministic by seed, no image files.
//!
//! [`WorldData`] holds, per scan, the evaluators' graph and a [`Scene`] built once and shared (`Arc`); it is
//! `Send + Sync`, so a trainer may render from many threads. [`ImaginationSamples`] walks the R2R paths of a split (or
//! seeded random walks on its houses' graphs) and yields [`ImaginationSample`]s: the last K real frames up to a
//! viewpoint and, as targets, the next viewpoint of the path and the viewpoints one and two graph steps away.
//!
//! Determinism: sample `i` of epoch `e` is planned from its own ChaCha8 stream seeded by `(seed, e, i)`, and
//! rendering is a pure function of the pose, so the same seed gives the same samples whatever the thread count or
//! batch size.

use std::collections::{BTreeMap, BTreeSet, HashMap, VecDeque};
use std::path::Path;
use std::sync::Arc;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use sali_eval::{R2rEpisode, ScanGraph, ViewpointRecord};

use crate::episodes::heading_between;
use crate::error::{EnvError, Result};
use crate::house::House;
use crate::render::{Frame, PanoramaConfig, Scene, ViewConfig};
use crate::world::{Split, World};

/// One scan of a [`WorldData`]: its graph (as the evaluators build it) and its prepared scene.
#[derive(Debug)]
pub struct ScanData {
    graph: ScanGraph,
    scene: Arc<Scene>,
}

impl ScanData {
    fn new(house: &House, records: &[ViewpointRecord], path: &Path) -> Result<Self> {
        let graph = ScanGraph::from_records(&house.scan, records, path)?;
        Ok(Self { graph, scene: Arc::new(Scene::new(house)) })
    }

    /// The navigation graph.
    pub fn graph(&self) -> &ScanGraph {
        &self.graph
    }

    /// The scene, shared.
    pub fn scene(&self) -> &Arc<Scene> {
        &self.scene
    }
}

/// A path of a split: a scan, its viewpoints (graph node indices, start first) and the start heading.
#[derive(Debug, Clone, PartialEq)]
pub struct DataPath {
    /// Scan id.
    pub scan: String,
    /// R2R `path_id`.
    pub path_id: u64,
    /// Node indices in the scan's [`ScanGraph`].
    pub nodes: Vec<u32>,
    /// Start heading, radians.
    pub heading: f64,
}

/// A world ready for streaming: scans with graphs and scenes, and the R2R paths of each split.
#[derive(Debug)]
pub struct WorldData {
    scans: BTreeMap<String, ScanData>,
    paths: BTreeMap<Split, Vec<DataPath>>,
}

/// The camera pose of a frame: where it stands and the heading it arrived with (radians, from +y turning right).
/// Panoramas are world-aligned (heading 0 at the centre column) whatever the heading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Camera position in the world frame.
    pub position: [f64; 3],
    /// Heading of arrival, radians in [0, 2π).
    pub heading: f64,
}

/// A panorama at a viewpoint with its pose.
#[derive(Debug, Clone, PartialEq)]
pub struct PosedFrame {
    /// Viewpoint id.
    pub viewpoint: String,
    /// Camera pose.
    pub pose: Pose,
    /// The rendered panorama (shared between the samples of a batch that see the same viewpoint).
    pub frame: Arc<Frame>,
}

/// A viewpoint an imagination module must predict, with its graph distance from the current viewpoint.
#[derive(Debug, Clone, PartialEq)]
pub struct ImaginationTarget {
    /// The panorama there; the pose's heading is that of the straight move from the current viewpoint.
    pub view: PosedFrame,
    /// Fewest graph edges from the current viewpoint (1 or 2).
    pub hops: usize,
    /// Shortest-path length from the current viewpoint, metres (the evaluators' distance).
    pub distance: f64,
}

/// One imagination training sample.
#[derive(Debug, Clone, PartialEq)]
pub struct ImaginationSample {
    /// Scan id.
    pub scan: String,
    /// The last real frames along the path, oldest first; the last one is the current viewpoint. Up to K frames
    /// (fewer near the start of a path).
    pub history: Vec<PosedFrame>,
    /// The next viewpoint on the path.
    pub next: ImaginationTarget,
    /// Every viewpoint one or two graph steps from the current one, except those in the history (already seen),
    /// nearest first (by hops, then distance, then id); capped by [`ImaginationConfig::max_neighbours`].
    pub neighbours: Vec<ImaginationTarget>,
}

/// Where the paths of imagination samples come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PathSource {
    /// The split's R2R paths (each sample picks a path, then a position along it).
    R2r,
    /// Seeded random walks on the split's houses: a uniform start viewpoint and heading, then a step count in the
    /// inclusive range, each step to a uniform neighbour other than the one just left (when there is another).
    RandomWalk {
        /// Inclusive range of steps of a walk (at least 1).
        steps: [usize; 2],
    },
}

/// Sizes of imagination samples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImaginationConfig {
    /// K: real history frames per sample (at least 1).
    pub history: usize,
    /// Panorama resolution of every frame.
    pub panorama: PanoramaConfig,
    /// Samples per epoch.
    pub samples_per_epoch: usize,
    /// Paths to sample along.
    pub source: PathSource,
    /// At most this many neighbour targets per sample (a seeded subset, kept in nearest-first order); `None` = all.
    pub max_neighbours: Option<usize>,
}

impl Default for ImaginationConfig {
    fn default() -> Self {
        Self {
            history: 3,
            panorama: PanoramaConfig { height: 64 },
            samples_per_epoch: 1000,
            source: PathSource::R2r,
            max_neighbours: None,
        }
    }
}

fn unknown_scan(scan: &str) -> EnvError {
    EnvError::UnknownScan { scan: scan.into() }
}

fn unknown_viewpoint(scan: &str, viewpoint: &str) -> EnvError {
    EnvError::UnknownViewpoint { scan: scan.into(), viewpoint: viewpoint.into() }
}

impl WorldData {
    /// Read a world directory written by [`World::write`]: `connectivity/scans.txt`, `houses/<scan>.json`,
    /// `connectivity/<scan>_connectivity.json` and the R2R files present in `r2r/` (released test paths hold only a
    /// start viewpoint, so they serve random walks, not [`PathSource::R2r`]).
    pub fn from_dir(dir: &Path) -> Result<Self> {
        let list = dir.join("connectivity").join("scans.txt");
        let text = String::from_utf8_lossy(&crate::error::read_file(&list)?).into_owned();
        let mut scans = BTreeMap::new();
        for scan in text.lines().map(str::trim).filter(|s| !s.is_empty()) {
            let house_path = dir.join("houses").join(format!("{scan}.json"));
            if !house_path.is_file() {
                return Err(unknown_scan(scan));
            }
            let house = House::load(&house_path)?;
            let records_path = dir.join("connectivity").join(format!("{scan}_connectivity.json"));
            let records = sali_eval::connectivity::read_records(&records_path)?;
            scans.insert(scan.to_owned(), ScanData::new(&house, &records, &records_path)?);
        }
        let mut episodes = BTreeMap::new();
        for split in Split::ALL {
            let path = dir.join("r2r").join(format!("R2R_{}.json", split.name()));
            if path.is_file() {
                let bytes = crate::error::read_file(&path)?;
                let eps: Vec<R2rEpisode> = serde_json::from_slice(&bytes).map_err(|e| EnvError::json(&path, &e))?;
                episodes.insert(split, eps);
            }
        }
        Self::assemble(scans, &episodes)
    }

    /// The data of an in-memory world.
    pub fn from_world(world: &World) -> Result<Self> {
        let mut scans = BTreeMap::new();
        for h in &world.houses {
            scans.insert(h.house.scan.clone(), ScanData::new(&h.house, &h.records, Path::new("<memory>"))?);
        }
        Self::assemble(scans, &world.r2r)
    }

    fn assemble(scans: BTreeMap<String, ScanData>, episodes: &BTreeMap<Split, Vec<R2rEpisode>>) -> Result<Self> {
        let mut paths = BTreeMap::new();
        for (&split, eps) in episodes {
            let mut out = Vec::with_capacity(eps.len());
            for ep in eps {
                let data = scans.get(&ep.scan).ok_or_else(|| unknown_scan(&ep.scan))?;
                let nodes = ep
                    .path
                    .iter()
                    .map(|vp| data.graph.index_of(vp).ok_or_else(|| unknown_viewpoint(&ep.scan, vp)))
                    .collect::<Result<Vec<u32>>>()?;
                out.push(DataPath { scan: ep.scan.clone(), path_id: ep.path_id, nodes, heading: ep.heading });
            }
            paths.insert(split, out);
        }
        Ok(Self { scans, paths })
    }

    /// Scan ids, sorted.
    pub fn scans(&self) -> impl Iterator<Item = &str> {
        self.scans.keys().map(String::as_str)
    }

    /// One scan.
    pub fn scan(&self, scan: &str) -> Result<&ScanData> {
        self.scans.get(scan).ok_or_else(|| unknown_scan(scan))
    }

    /// The shared scene of a scan.
    pub fn scene(&self, scan: &str) -> Result<Arc<Scene>> {
        Ok(self.scan(scan)?.scene.clone())
    }

    /// The R2R paths of a split (empty when the world has none).
    pub fn paths(&self, split: Split) -> &[DataPath] {
        self.paths.get(&split).map_or(&[], Vec::as_slice)
    }

    /// The scans of a split: those its R2R file names (val_seen: the training houses).
    pub fn split_scans(&self, split: Split) -> Vec<&str> {
        let set: BTreeSet<&str> = self.paths(split).iter().map(|p| p.scan.as_str()).collect();
        set.into_iter().collect()
    }

    /// Camera position of a viewpoint.
    pub fn position(&self, scan: &str, viewpoint: &str) -> Result<[f64; 3]> {
        let graph = &self.scan(scan)?.graph;
        let node = graph.index_of(viewpoint).ok_or_else(|| unknown_viewpoint(scan, viewpoint))?;
        Ok(graph.position(node))
    }

    /// Render the panorama at a viewpoint.
    pub fn panorama(&self, scan: &str, viewpoint: &str, config: &PanoramaConfig) -> Result<Frame> {
        let position = self.position(scan, viewpoint)?;
        self.scan(scan)?.scene.render_panorama(position, config)
    }

    /// Render the 36 discrete views at a viewpoint, index `12·e + h`.
    pub fn views(&self, scan: &str, viewpoint: &str, config: &ViewConfig) -> Result<Vec<Frame>> {
        let position = self.position(scan, viewpoint)?;
        self.scan(scan)?.scene.render_views(position, config)
    }

    /// Render many panoramas in parallel, in the order asked.
    pub fn panoramas(&self, at: &[(&str, &str)], config: &PanoramaConfig) -> Result<Vec<Frame>> {
        at.par_iter().map(|&(scan, viewpoint)| self.panorama(scan, viewpoint, config)).collect()
    }
}

/// SplitMix64 of three words: the seed of one sample's stream.
fn mix(seed: u64, a: u64, b: u64) -> u64 {
    let mut z = seed ^ a.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ b.wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// What a sample shows, before rendering: graph nodes with poses.
#[derive(Debug, Clone)]
struct Plan<'a> {
    scan: &'a str,
    data: &'a ScanData,
    history: Vec<(u32, Pose)>,
    next: (u32, Pose, usize, f64),
    neighbours: Vec<(u32, Pose, usize, f64)>,
}

/// A seeded stream of [`ImaginationSample`]s over one split; iterate it, or draw batches rendered in parallel.
#[derive(Debug)]
pub struct ImaginationSamples<'a> {
    data: &'a WorldData,
    config: ImaginationConfig,
    seed: u64,
    epoch: u64,
    /// R2R paths of the split with at least two viewpoints.
    paths: Vec<&'a DataPath>,
    /// Scans of the split (random walks).
    scans: Vec<&'a str>,
    cursor: usize,
}

impl<'a> ImaginationSamples<'a> {
    /// Samples of `split` with `config`; epoch 0 (see [`Self::with_epoch`]).
    pub fn new(data: &'a WorldData, split: Split, config: ImaginationConfig, seed: u64) -> Result<Self> {
        if config.history == 0 {
            return Err(EnvError::config("imagination history K must be at least 1"));
        }
        let h = config.panorama.height;
        if h == 0 || h > 8192 {
            return Err(EnvError::config(format!("panorama height {h} is not in 1..=8192")));
        }
        if config.max_neighbours == Some(0) {
            // Not an error for the model, but almost certainly a mistake: use `Some(n > 0)` or `None`.
            return Err(EnvError::config("max_neighbours is Some(0); use None for all neighbours"));
        }
        let paths: Vec<&DataPath> = data.paths(split).iter().filter(|p| p.nodes.len() >= 2).collect();
        let scans = data.split_scans(split);
        match config.source {
            PathSource::R2r if paths.is_empty() => {
                return Err(EnvError::config(format!(
                    "split {} has no R2R path of two or more viewpoints",
                    split.name()
                )));
            }
            PathSource::RandomWalk { steps } if steps[0] == 0 || steps[1] < steps[0] => {
                return Err(EnvError::config(format!("random-walk steps {steps:?} are not a range of at least 1")));
            }
            PathSource::RandomWalk { .. } if scans.is_empty() => {
                return Err(EnvError::config(format!("split {} has no houses", split.name())));
            }
            _ => {}
        }
        Ok(Self { data, config, seed, epoch: 0, paths, scans, cursor: 0 })
    }

    /// The same stream at another epoch (a different, equally deterministic sequence), from its start.
    pub fn with_epoch(mut self, epoch: u64) -> Self {
        self.epoch = epoch;
        self.cursor = 0;
        self
    }

    /// Samples per epoch.
    pub fn len(&self) -> usize {
        self.config.samples_per_epoch
    }

    /// Whether an epoch has no samples.
    pub fn is_empty(&self) -> bool {
        self.config.samples_per_epoch == 0
    }

    /// Sample `index` of the current epoch (random access; the iterator yields 0, 1, …).
    pub fn sample(&self, index: usize) -> Result<ImaginationSample> {
        let plan = self.plan(index)?;
        let frames = self.render(&[&plan])?;
        assemble(&plan, &frames)
    }

    /// The next `n` samples (fewer at the end of the epoch, `None` after it), their distinct panoramas rendered in
    /// parallel.
    pub fn next_batch(&mut self, n: usize) -> Option<Result<Vec<ImaginationSample>>> {
        let end = (self.cursor + n).min(self.len());
        if self.cursor >= end {
            return None;
        }
        let range = self.cursor..end;
        self.cursor = end;
        let plans = match range.map(|i| self.plan(i)).collect::<Result<Vec<_>>>() {
            Ok(p) => p,
            Err(e) => return Some(Err(e)),
        };
        let refs: Vec<&Plan<'_>> = plans.iter().collect();
        Some(self.render(&refs).and_then(|frames| plans.iter().map(|p| assemble(p, &frames)).collect()))
    }

    /// Render every distinct viewpoint of `plans` once, in parallel.
    fn render(&self, plans: &[&Plan<'a>]) -> Result<Frames<'a>> {
        let mut wanted: BTreeMap<(&'a str, u32), &'a ScanData> = BTreeMap::new();
        for p in plans {
            let nodes = p.history.iter().map(|h| h.0).chain([p.next.0]).chain(p.neighbours.iter().map(|t| t.0));
            for n in nodes {
                wanted.insert((p.scan, n), p.data);
            }
        }
        let wanted: Vec<((&'a str, u32), &'a ScanData)> = wanted.into_iter().collect();
        let frames: Vec<Frame> = wanted
            .par_iter()
            .map(|&((_, node), data)| data.scene.render_panorama(data.graph.position(node), &self.config.panorama))
            .collect::<Result<_>>()?;
        Ok(wanted.into_iter().map(|(key, _)| key).zip(frames.into_iter().map(Arc::new)).collect())
    }

    /// Choose the path, the position along it and the targets of sample `index`.
    fn plan(&self, index: usize) -> Result<Plan<'a>> {
        let mut rng = ChaCha8Rng::seed_from_u64(mix(self.seed, self.epoch, index as u64));
        // A walk of nodes with the heading of arrival at each, and the position `t` of the current node.
        let (scan, data, walk, t): (&'a str, &'a ScanData, Vec<(u32, f64)>, usize) = match self.config.source {
            PathSource::R2r => {
                let path = self.paths[rng.random_range(0..self.paths.len())];
                let data = self.data.scan(&path.scan)?;
                let graph = &data.graph;
                let walk = with_headings(graph, &path.nodes, path.heading);
                let t = rng.random_range(0..path.nodes.len() - 1);
                (path.scan.as_str(), data, walk, t)
            }
            PathSource::RandomWalk { steps } => {
                let scan = self.scans[rng.random_range(0..self.scans.len())];
                let data = self.data.scan(scan)?;
                let graph = &data.graph;
                if graph.is_empty() {
                    return Err(EnvError::config(format!("scan {scan} has no viewpoints")));
                }
                let start = rng.random_range(0..graph.len() as u32);
                let heading = rng.random_range(0.0..std::f64::consts::TAU);
                let n_steps = rng.random_range(steps[0]..=steps[1]);
                let mut nodes = vec![start];
                for _ in 0..n_steps {
                    let here = nodes[nodes.len() - 1];
                    let back = nodes.len().checked_sub(2).map(|i| nodes[i]);
                    let options: Vec<u32> = graph.neighbors(here).iter().map(|&(n, _)| n).collect();
                    let forward: Vec<u32> = options.iter().copied().filter(|&n| Some(n) != back).collect();
                    let pool = if forward.is_empty() { &options } else { &forward };
                    if pool.is_empty() {
                        break;
                    }
                    nodes.push(pool[rng.random_range(0..pool.len())]);
                }
                if nodes.len() < 2 {
                    return Err(EnvError::config(format!(
                        "scan {scan}: viewpoint {} has no neighbour",
                        graph.id(start)
                    )));
                }
                let t = rng.random_range(0..nodes.len() - 1);
                (scan, data, with_headings(graph, &nodes, heading), t)
            }
        };
        let graph = &data.graph;
        let history: Vec<(u32, Pose)> = walk[t.saturating_sub(self.config.history - 1)..=t]
            .iter()
            .map(|&(n, heading)| (n, Pose { position: graph.position(n), heading }))
            .collect();
        let current = walk[t].0;
        let dist = graph.dijkstra(current);
        let here = graph.position(current);
        let pose_from_here =
            |n: u32| Pose { position: graph.position(n), heading: heading_between(here, graph.position(n)) };
        let hops = hop_counts(graph, current, 2);
        let next_node = walk[t + 1].0;
        let next = (next_node, pose_from_here(next_node), 1, dist[next_node as usize]);
        let seen: BTreeSet<u32> = history.iter().map(|h| h.0).collect();
        let mut neighbours: Vec<(u32, Pose, usize, f64)> = hops
            .iter()
            .filter(|(n, _)| !seen.contains(n))
            .map(|&(n, h)| (n, pose_from_here(n), h, dist[n as usize]))
            .collect();
        neighbours.sort_by(|a, b| a.2.cmp(&b.2).then(a.3.total_cmp(&b.3)).then(graph.id(a.0).cmp(graph.id(b.0))));
        if let Some(cap) = self.config.max_neighbours
            && neighbours.len() > cap
        {
            let mut keep: Vec<usize> = rand::seq::index::sample(&mut rng, neighbours.len(), cap).into_vec();
            keep.sort_unstable();
            neighbours = keep.into_iter().map(|i| neighbours[i]).collect();
        }
        Ok(Plan { scan, data, history, next, neighbours })
    }
}

/// Rendered panoramas of a batch by (scan, node).
type Frames<'a> = HashMap<(&'a str, u32), Arc<Frame>>;

/// A planned sample with its rendered frames.
fn assemble(plan: &Plan<'_>, frames: &Frames<'_>) -> Result<ImaginationSample> {
    let graph = &plan.data.graph;
    let posed = |node: u32, pose: Pose| -> Result<PosedFrame> {
        let frame = frames.get(&(plan.scan, node)).cloned().ok_or_else(|| EnvError::Generation {
            scan: plan.scan.to_owned(),
            message: format!("viewpoint {} was planned but not rendered", graph.id(node)),
        })?;
        Ok(PosedFrame { viewpoint: graph.id(node).to_owned(), pose, frame })
    };
    let target = |&(node, pose, hops, distance): &(u32, Pose, usize, f64)| -> Result<ImaginationTarget> {
        Ok(ImaginationTarget { view: posed(node, pose)?, hops, distance })
    };
    Ok(ImaginationSample {
        scan: plan.scan.to_owned(),
        history: plan.history.iter().map(|&(n, p)| posed(n, p)).collect::<Result<_>>()?,
        next: target(&plan.next)?,
        neighbours: plan.neighbours.iter().map(target).collect::<Result<_>>()?,
    })
}

/// Each node of a walk with its heading of arrival (the start heading for the first).
fn with_headings(graph: &ScanGraph, nodes: &[u32], start_heading: f64) -> Vec<(u32, f64)> {
    nodes
        .iter()
        .enumerate()
        .map(|(i, &n)| {
            let heading = if i == 0 {
                start_heading.rem_euclid(std::f64::consts::TAU)
            } else {
                heading_between(graph.position(nodes[i - 1]), graph.position(n))
            };
            (n, heading)
        })
        .collect()
}

/// Nodes 1..=`max_hops` edges from `source` (breadth first), with their hop counts.
fn hop_counts(graph: &ScanGraph, source: u32, max_hops: usize) -> Vec<(u32, usize)> {
    let mut hops = vec![usize::MAX; graph.len()];
    hops[source as usize] = 0;
    let mut queue = VecDeque::from([source]);
    let mut out = Vec::new();
    while let Some(v) = queue.pop_front() {
        let h = hops[v as usize];
        if h == max_hops {
            continue;
        }
        for &(u, _) in graph.neighbors(v) {
            if hops[u as usize] == usize::MAX {
                hops[u as usize] = h + 1;
                out.push((u, h + 1));
                queue.push_back(u);
            }
        }
    }
    out
}

impl Iterator for ImaginationSamples<'_> {
    type Item = Result<ImaginationSample>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.cursor >= self.len() {
            return None;
        }
        let index = self.cursor;
        self.cursor += 1;
        Some(self.sample(index))
    }
}

//! Navigation graphs of houses: viewpoints clear of furniture plus one in every doorway, edges where a person could
//! walk straight between them, written as Matterport connectivity records.
//!
//! Viewpoints are dart-thrown in each room (at least `min_spacing` apart, clear of walls and furniture). Candidate
//! edges join viewpoints at most `max_edge` apart whose straight segment, widened by a body radius, misses every wall
//! and floor object. Candidates are then thinned to their Gabriel graph, witnessed only by viewpoints joined to both
//! ends, within a shrunken circle (`witness_radius`): this keeps every candidate-connected pair connected (a dropped
//! edge has a path of shorter candidate edges) while removing the near-collinear shortcuts. Furnished rooms of a few
//! metres give a mean degree near 4 (Matterport: 4.07). The largest component is kept.

use std::collections::VecDeque;
use std::path::Path;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sali_eval::{ScanGraph, ViewpointRecord};

use crate::error::{EnvError, Result};
use crate::house::{House, Rect, Shape};

/// Sampling and connection rules.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraphConfig {
    /// Least distance between viewpoints, metres.
    pub min_spacing: f64,
    /// Least distance from a room viewpoint to the room's wall faces, metres.
    pub wall_margin: f64,
    /// Least distance from a viewpoint to furniture, metres.
    pub furniture_clearance: f64,
    /// Longest edge, metres.
    pub max_edge: f64,
    /// Half-width of the walking corridor an edge must leave free, metres.
    pub body_radius: f64,
    /// Camera height range above the floor, metres.
    pub camera_height: [f64; 2],
    /// Dart-throwing attempts per m² of room.
    pub attempts_per_m2: f64,
    /// A candidate edge is dropped when a common neighbour lies within this fraction of its half-length from its
    /// midpoint (1 = the Gabriel graph, 0 = keep every candidate).
    pub witness_radius: f64,
}

impl Default for GraphConfig {
    fn default() -> Self {
        Self {
            min_spacing: 1.3,
            wall_margin: 0.35,
            furniture_clearance: 0.3,
            max_edge: 4.0,
            body_radius: 0.1,
            camera_height: [1.45, 1.6],
            attempts_per_m2: 12.0,
            witness_radius: 0.2,
        }
    }
}

/// One panoramic viewpoint.
#[derive(Debug, Clone, PartialEq)]
pub struct Viewpoint {
    /// 32 hex digits, like Matterport's.
    pub id: String,
    /// Camera position in the world frame (z = camera height above the floor).
    pub position: [f64; 3],
    /// The room it stands in (`None` for doorway viewpoints).
    pub room: Option<u32>,
    /// The door it stands in, for doorway viewpoints.
    pub door: Option<u32>,
}

/// The navigation graph of one house.
#[derive(Debug, Clone, PartialEq)]
pub struct NavGraph {
    /// Scan id.
    pub scan: String,
    /// Viewpoints, sorted by id.
    pub viewpoints: Vec<Viewpoint>,
    /// Undirected edges as index pairs `(a, b)`, `a < b`, sorted.
    pub edges: Vec<(usize, usize)>,
}

fn hex_id(rng: &mut ChaCha8Rng) -> String {
    let bits: u128 = rng.random();
    format!("{bits:032x}")
}

fn dist2(a: [f64; 3], b: [f64; 3]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Floor-plane obstacles for walking: walls below door height as they are (an edge may cross a wall line only
/// through a doorway) and floor objects grown by `radius` (room to pass). Door jambs count as walls.
fn walk_obstacles(house: &House, radius: f64) -> Vec<Rect> {
    let mut rects: Vec<Rect> =
        house.walls().iter().filter(|w| w.shape.z_range()[0] < 1.0).map(|w| w.shape.footprint()).collect();
    for obj in &house.objects {
        let grow = if obj.name == "door" { 0.0 } else { radius };
        for shape in &obj.shapes {
            if shape.z_range()[0] < 0.3 {
                rects.push(shape.footprint().grow(grow));
            }
        }
    }
    rects
}

/// Whether the sight line between two cameras is blocked by a wall or an object spanning its height.
fn sight_blocked(house: &House, walls: &[Shape], a: [f64; 3], b: [f64; 3]) -> bool {
    let zmin = a[2].min(b[2]);
    let zmax = a[2].max(b[2]);
    let blocks = |s: &Shape| {
        let [z0, z1] = s.z_range();
        z0 <= zmin && z1 >= zmax && s.footprint().intersects_segment([a[0], a[1]], [b[0], b[1]])
    };
    walls.iter().any(blocks) || house.objects.iter().flat_map(|o| &o.shapes).any(blocks)
}

impl NavGraph {
    /// Build the graph of `house`; `seed` drives sampling and ids.
    pub fn build(house: &House, seed: u64, config: &GraphConfig) -> Result<NavGraph> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let height = |rng: &mut ChaCha8Rng| {
            let [lo, hi] = config.camera_height;
            if hi > lo { (rng.random_range(lo..hi) * 1000.0).round() / 1000.0 } else { lo }
        };
        let mut points: Vec<Viewpoint> = Vec::new();
        for door in &house.doors {
            let c = door.center();
            points.push(Viewpoint {
                id: hex_id(&mut rng),
                position: [c[0], c[1], height(&mut rng)],
                room: None,
                door: Some(door.instance),
            });
        }
        let furniture: Vec<Rect> = house
            .objects
            .iter()
            .filter(|o| o.name != "door")
            .flat_map(|o| o.shapes.iter())
            .filter(|s| s.z_range()[0] < 0.3)
            .map(Shape::footprint)
            .collect();
        for room in &house.rooms {
            let area = room.rect.grow(-house.wall_thickness / 2.0 - config.wall_margin);
            if area.width() <= 0.0 || area.depth() <= 0.0 {
                continue;
            }
            let attempts = (room.rect.area() * config.attempts_per_m2).ceil() as usize;
            for _ in 0..attempts {
                let p = [rng.random_range(area.min[0]..area.max[0]), rng.random_range(area.min[1]..area.max[1])];
                let p = [(p[0] * 1000.0).round() / 1000.0, (p[1] * 1000.0).round() / 1000.0];
                let clear = furniture.iter().all(|f| f.distance_to(p) >= config.furniture_clearance);
                let spaced =
                    points.iter().all(|q| (q.position[0] - p[0]).hypot(q.position[1] - p[1]) >= config.min_spacing);
                if clear && spaced {
                    points.push(Viewpoint {
                        id: hex_id(&mut rng),
                        position: [p[0], p[1], height(&mut rng)],
                        room: Some(room.id),
                        door: None,
                    });
                }
            }
        }
        let obstacles = walk_obstacles(house, config.body_radius);
        let n = points.len();
        let mut candidate = vec![vec![false; n]; n];
        for a in 0..n {
            for b in a + 1..n {
                let (pa, pb) = (points[a].position, points[b].position);
                if dist2(pa, pb) <= config.max_edge
                    && !obstacles.iter().any(|r| r.intersects_segment([pa[0], pa[1]], [pb[0], pb[1]]))
                {
                    candidate[a][b] = true;
                    candidate[b][a] = true;
                }
            }
        }
        let mut edges = Vec::new();
        for a in 0..n {
            for b in a + 1..n {
                if !candidate[a][b] {
                    continue;
                }
                let (pa, pb) = (points[a].position, points[b].position);
                let mid = [(pa[0] + pb[0]) / 2.0, (pa[1] + pb[1]) / 2.0, 0.0];
                let r = config.witness_radius * dist2(pa, pb) / 2.0;
                let witnessed = (0..n).any(|c| {
                    c != a && c != b && candidate[a][c] && candidate[c][b] && dist2(points[c].position, mid) < r
                });
                if !witnessed {
                    edges.push((a, b));
                }
            }
        }
        // Keep the largest connected component.
        let mut adjacency = vec![Vec::new(); n];
        for &(a, b) in &edges {
            adjacency[a].push(b);
            adjacency[b].push(a);
        }
        let mut component = vec![usize::MAX; n];
        let mut sizes = Vec::new();
        for s in 0..n {
            if component[s] != usize::MAX {
                continue;
            }
            let c = sizes.len();
            let mut size = 0;
            let mut queue = VecDeque::from([s]);
            component[s] = c;
            while let Some(v) = queue.pop_front() {
                size += 1;
                for &u in &adjacency[v] {
                    if component[u] == usize::MAX {
                        component[u] = c;
                        queue.push_back(u);
                    }
                }
            }
            sizes.push(size);
        }
        let Some((main, &main_size)) = sizes.iter().enumerate().max_by_key(|&(i, s)| (*s, std::cmp::Reverse(i))) else {
            return Err(EnvError::Generation {
                scan: house.scan.clone(),
                message: "no viewpoint could be placed".into(),
            });
        };
        if main_size < 4 {
            return Err(EnvError::Generation {
                scan: house.scan.clone(),
                message: format!("largest connected set of viewpoints has only {main_size}"),
            });
        }
        let mut keep: Vec<usize> = (0..n).filter(|&i| component[i] == main).collect();
        keep.sort_by(|&a, &b| points[a].id.cmp(&points[b].id));
        let mut new_index = vec![usize::MAX; n];
        for (k, &i) in keep.iter().enumerate() {
            new_index[i] = k;
        }
        let mut kept_edges: Vec<(usize, usize)> = edges
            .iter()
            .filter(|(a, _)| component[*a] == main)
            .map(|&(a, b)| {
                let (x, y) = (new_index[a], new_index[b]);
                (x.min(y), x.max(y))
            })
            .collect();
        kept_edges.sort_unstable();
        Ok(NavGraph {
            scan: house.scan.clone(),
            viewpoints: keep.iter().map(|&i| points[i].clone()).collect(),
            edges: kept_edges,
        })
    }

    /// Neighbour lists.
    pub fn adjacency(&self) -> Vec<Vec<usize>> {
        let mut adjacency = vec![Vec::new(); self.viewpoints.len()];
        for &(a, b) in &self.edges {
            adjacency[a].push(b);
            adjacency[b].push(a);
        }
        adjacency
    }

    /// Connectivity records in Matterport's schema: `pose` is camera-to-world with the camera looking along +y
    /// (x right, y down, z forward, as Matterport's cameras), `visible` from sight lines at camera height.
    pub fn records(&self, house: &House) -> Vec<ViewpointRecord> {
        let n = self.viewpoints.len();
        let mut unobstructed = vec![vec![false; n]; n];
        for &(a, b) in &self.edges {
            unobstructed[a][b] = true;
            unobstructed[b][a] = true;
        }
        let walls: Vec<Shape> = house.walls().iter().map(|w| w.shape).collect();
        self.viewpoints
            .iter()
            .enumerate()
            .map(|(i, vp)| {
                let [x, y, z] = vp.position;
                let visible = (0..n)
                    .map(|j| {
                        j != i
                            && (unobstructed[i][j]
                                || !sight_blocked(house, &walls, vp.position, self.viewpoints[j].position))
                    })
                    .collect();
                ViewpointRecord {
                    image_id: vp.id.clone(),
                    pose: [1.0, 0.0, 0.0, x, 0.0, 0.0, 1.0, y, 0.0, -1.0, 0.0, z, 0.0, 0.0, 0.0, 1.0],
                    included: true,
                    visible,
                    unobstructed: unobstructed[i].clone(),
                    height: z,
                }
            })
            .collect()
    }

    /// The graph as the evaluators build it.
    pub fn scan_graph(&self, house: &House) -> Result<ScanGraph> {
        let path = Path::new("<memory>");
        Ok(ScanGraph::from_records(&self.scan, &self.records(house), path)?)
    }

    /// Index of a viewpoint id.
    pub fn index_of(&self, id: &str) -> Option<usize> {
        self.viewpoints.binary_search_by(|v| v.id.as_str().cmp(id)).ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::house::HouseConfig;

    fn graph(seed: u64) -> (House, NavGraph) {
        let house = House::generate("GraphScan01", seed, &HouseConfig::default()).unwrap();
        let g = NavGraph::build(&house, seed, &GraphConfig::default()).unwrap();
        (house, g)
    }

    #[test]
    fn graphs_are_connected_and_edges_are_walkable() {
        let config = GraphConfig::default();
        for seed in 0..12 {
            let (house, g) = graph(seed);
            let adjacency = g.adjacency();
            let mut seen = vec![false; g.viewpoints.len()];
            let mut stack = vec![0];
            seen[0] = true;
            while let Some(v) = stack.pop() {
                for &u in &adjacency[v] {
                    if !seen[u] {
                        seen[u] = true;
                        stack.push(u);
                    }
                }
            }
            assert!(seen.iter().all(|&s| s), "seed {seed}: graph not connected");
            let obstacles = walk_obstacles(&house, config.body_radius);
            for &(a, b) in &g.edges {
                let (pa, pb) = (g.viewpoints[a].position, g.viewpoints[b].position);
                assert!(dist2(pa, pb) <= config.max_edge);
                assert!(!obstacles.iter().any(|r| r.intersects_segment([pa[0], pa[1]], [pb[0], pb[1]])));
            }
            for vp in &g.viewpoints {
                let p = [vp.position[0], vp.position[1]];
                for o in house.objects.iter().filter(|o| o.name != "door" && o.on_floor()) {
                    assert!(
                        o.footprint().distance_to(p) >= config.furniture_clearance - 1e-9,
                        "seed {seed}: vp in {}",
                        o.name
                    );
                }
            }
        }
    }

    #[test]
    fn statistics_are_matterport_like() {
        let (mut edges, mut degree_sum, mut nodes, mut length) = (0usize, 0usize, 0usize, 0.0);
        for seed in 0..12 {
            let (_, g) = graph(seed);
            nodes += g.viewpoints.len();
            edges += g.edges.len();
            degree_sum += 2 * g.edges.len();
            length +=
                g.edges.iter().map(|&(a, b)| dist2(g.viewpoints[a].position, g.viewpoints[b].position)).sum::<f64>();
        }
        let mean_degree = degree_sum as f64 / nodes as f64;
        let mean_edge = length / edges as f64;
        assert!((2.8..5.0).contains(&mean_degree), "mean degree {mean_degree}");
        assert!((1.6..2.8).contains(&mean_edge), "mean edge {mean_edge}");
    }

    #[test]
    fn records_build_the_same_graph_in_sali_eval() {
        let (house, g) = graph(2);
        let sg = g.scan_graph(&house).unwrap();
        assert_eq!(sg.len(), g.viewpoints.len());
        assert_eq!(sg.edge_count(), g.edges.len());
        for &(a, b) in &g.edges {
            let (ia, ib) = (sg.index_of(&g.viewpoints[a].id).unwrap(), sg.index_of(&g.viewpoints[b].id).unwrap());
            assert!(sg.has_edge(ia, ib));
        }
        assert_eq!(g.index_of(&g.viewpoints[3].id), Some(3));
    }
}

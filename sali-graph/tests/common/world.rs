//! Seeded synthetic navigation graphs and an agent that explores them the way DUET does
//! (teleporting to any navigable node of its map), for property tests and the benchmark.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use sali_graph::{Candidate, HybridMemory, MemoryConfig, Observation, PanoramaTokens};

/// Viewpoint positions and undirected navigability.
#[derive(Debug, Clone)]
pub struct World {
    pub positions: Vec<[f64; 3]>,
    pub adjacency: Vec<Vec<usize>>,
}

impl World {
    /// `n` viewpoints scattered in a `side` x `side` m square; each joins its nearest earlier
    /// viewpoint (so the graph is connected) and, with probability 0.3, another near one.
    pub fn random(rng: &mut ChaCha8Rng, n: usize, side: f64) -> Self {
        let positions: Vec<[f64; 3]> = (0..n)
            .map(|_| [rng.random_range(0.0..side), rng.random_range(0.0..side), rng.random_range(-0.2..0.2)])
            .collect();
        let mut adjacency = vec![Vec::new(); n];
        let link = |a: usize, b: usize, adjacency: &mut Vec<Vec<usize>>| {
            if a != b && !adjacency[a].contains(&b) {
                adjacency[a].push(b);
                adjacency[b].push(a);
            }
        };
        for i in 1..n {
            let d2 = |j: usize| {
                let (p, q) = (positions[i], positions[j]);
                (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)
            };
            let nearest = (0..i).min_by(|&a, &b| d2(a).total_cmp(&d2(b))).unwrap_or(0);
            link(i, nearest, &mut adjacency);
            if rng.random_bool(0.3) {
                let other = rng.random_range(0..i);
                if d2(other) < 16.0 {
                    link(i, other, &mut adjacency);
                }
            }
        }
        Self { positions, adjacency }
    }

    /// A `side` x `side` lattice 2 m apart with jitter, 4-connected (Matterport-like spacing).
    pub fn grid(rng: &mut ChaCha8Rng, side: usize) -> Self {
        let mut positions = Vec::with_capacity(side * side);
        for r in 0..side {
            for c in 0..side {
                positions.push([
                    2.0 * c as f64 + rng.random_range(-0.3..0.3),
                    2.0 * r as f64 + rng.random_range(-0.3..0.3),
                    rng.random_range(-0.1..0.1),
                ]);
            }
        }
        let mut adjacency = vec![Vec::new(); side * side];
        for r in 0..side {
            for c in 0..side {
                let i = r * side + c;
                if c + 1 < side {
                    adjacency[i].push(i + 1);
                    adjacency[i + 1].push(i);
                }
                if r + 1 < side {
                    adjacency[i].push(i + side);
                    adjacency[i + side].push(i);
                }
            }
        }
        Self { positions, adjacency }
    }

    pub fn vp(i: usize) -> String {
        format!("vp{i:03}")
    }

    pub fn index(vp: &str) -> usize {
        vp[2..].parse().expect("a vpNNN id")
    }

    pub fn observation(&self, i: usize, heading: f64, elevation: f64) -> Observation {
        Observation {
            viewpoint: Self::vp(i),
            position_in_world: self.positions[i],
            heading,
            elevation,
            candidates: self.adjacency[i]
                .iter()
                .map(|&j| Candidate { viewpoint_id: Self::vp(j), position_in_world: self.positions[j] })
                .collect(),
        }
    }
}

/// An agent exploring a world with DUET's memory updates and random panorama tokens.
#[derive(Debug, Clone)]
pub struct Explorer {
    pub world: World,
    pub memory: HybridMemory,
    pub obs: Observation,
    pub tokens: Vec<f32>,
    pub view_lens: usize,
    pub dim: usize,
    pub t: usize,
    pub rng: ChaCha8Rng,
}

impl Explorer {
    pub fn new(world: World, start: usize, dim: usize, config: MemoryConfig, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let obs = world.observation(start, rng.random_range(0.0..std::f64::consts::TAU), 0.0);
        let mut memory = HybridMemory::new(World::vp(start), config).expect("memory");
        memory.update_graph(&obs).expect("update_graph");
        let mut me = Self { world, memory, obs, tokens: Vec::new(), view_lens: 0, dim, t: 0, rng };
        me.draw_tokens();
        me
    }

    fn draw_tokens(&mut self) {
        self.view_lens = 36.max(self.obs.candidates.len());
        let rng = &mut self.rng;
        self.tokens = (0..self.view_lens * self.dim).map(|_| rng.random_range(-1.0f32..1.0)).collect();
    }

    pub fn panorama(&self) -> PanoramaTokens<'_> {
        PanoramaTokens { embeds: &self.tokens, dim: self.dim, view_lens: self.view_lens, obj_lens: 0 }
    }

    /// DUET's per-step bookkeeping at the current viewpoint.
    pub fn record(&mut self) {
        let pano = PanoramaTokens { embeds: &self.tokens, dim: self.dim, view_lens: self.view_lens, obj_lens: 0 };
        self.memory.record_step(self.t, &self.obs, &pano).expect("record_step");
    }

    /// Moves to a random navigable node of the map (any, not only adjacent, as DUET's actions)
    /// and updates the graph there; `false` when nothing is left to visit.
    pub fn move_random(&mut self) -> bool {
        let targets = self.memory.action_targets();
        if targets.is_empty() {
            return false;
        }
        let target = targets[self.rng.random_range(0..targets.len())];
        let vp = self.memory.graph().viewpoint(target).expect("target").to_owned();
        let heading = (self.rng.random_range(0..12) as f64) * 30f64.to_radians();
        let elevation = (self.rng.random_range(0..3) as f64 - 1.0) * 30f64.to_radians();
        self.obs = self.world.observation(World::index(&vp), heading, elevation);
        self.memory.update_graph(&self.obs).expect("update_graph");
        self.t += 1;
        self.draw_tokens();
        true
    }
}

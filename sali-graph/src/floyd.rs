//! DUET's `FloydGraph`: shortest paths relaxed incrementally, one node at a time, when it is visited.
//!
//! Mirrors `map_nav_src/models/graph_utils.py::FloydGraph` of cshizhe/VLN-DUET at commit 93e8b23.
//! Distances that were never set read as [`UNKNOWN_DISTANCE`] (DUET's `defaultdict` value 95959595),
//! not infinity, so downstream attention biases stay finite. `distance(x, x)` is 0, but the raw
//! diagonal entry used inside a relaxation is the unknown value, as in DUET's `_dis[k][k]`; this
//! makes a relaxation through `k` leave every distance to `k` untouched, so the order of the pair
//! loop does not matter and a dense matrix reproduces DUET's dict-of-dicts exactly.

use serde::{Deserialize, Serialize};

/// DUET's value for a pair without a known path (`defaultdict(lambda: 95959595)`).
pub const UNKNOWN_DISTANCE: f64 = 95_959_595.0;

/// Incremental all-pairs shortest paths over dense node indices `0..len()`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FloydGraph {
    /// `dist[x][y]`; the diagonal holds [`UNKNOWN_DISTANCE`] like DUET's untouched `_dis[k][k]`.
    dist: Vec<Vec<f64>>,
    /// `via[x][y]`: the intermediate node of the stored path, `None` for a direct edge (DUET's `""`).
    via: Vec<Vec<Option<u32>>>,
    visited: Vec<bool>,
}

impl FloydGraph {
    /// Number of nodes the matrix holds.
    pub fn len(&self) -> usize {
        self.dist.len()
    }

    /// Whether the graph holds no node.
    pub fn is_empty(&self) -> bool {
        self.dist.is_empty()
    }

    /// Grows the matrices so that indices `0..n` exist; new pairs are unknown.
    pub fn ensure_nodes(&mut self, n: usize) {
        while self.dist.len() < n {
            for row in &mut self.dist {
                row.push(UNKNOWN_DISTANCE);
            }
            for row in &mut self.via {
                row.push(None);
            }
            let len = self.dist.len() + 1;
            self.dist.push(vec![UNKNOWN_DISTANCE; len]);
            self.via.push(vec![None; len]);
            self.visited.push(false);
        }
    }

    /// DUET's `distance(x, y)`: 0 on the diagonal, else the stored value; a pair never stored
    /// (indices past `len()` included) reads as [`UNKNOWN_DISTANCE`], like DUET's `defaultdict`.
    pub fn distance(&self, x: usize, y: usize) -> f64 {
        if x == y {
            return 0.0;
        }
        self.dist.get(x).and_then(|row| row.get(y)).copied().unwrap_or(UNKNOWN_DISTANCE)
    }

    /// DUET's `add_edge`: keeps the smaller of the stored and the new distance; a new direct edge
    /// forgets the stored intermediate.
    pub fn add_edge(&mut self, x: usize, y: usize, dis: f64) {
        self.ensure_nodes(x.max(y) + 1);
        if dis < self.dist[x][y] {
            self.dist[x][y] = dis;
            self.dist[y][x] = dis;
            self.via[x][y] = None;
            self.via[y][x] = None;
        }
    }

    /// DUET's `update(k)`: one Floyd relaxation through `k`, then `k` is visited.
    pub fn update(&mut self, k: usize) {
        self.ensure_nodes(k + 1);
        let n = self.dist.len();
        let k_u32 = k as u32;
        for x in 0..n {
            if x == k {
                continue; // DUET's `_dis[k][k]` is the unknown value: nothing can improve through it.
            }
            let dxk = self.dist[x][k];
            for y in 0..n {
                if y == x || y == k {
                    continue;
                }
                let through = dxk + self.dist[k][y];
                if through < self.dist[x][y] {
                    self.dist[x][y] = through;
                    self.dist[y][x] = through;
                    self.via[x][y] = Some(k_u32);
                    self.via[y][x] = Some(k_u32);
                }
            }
        }
        self.visited[k] = true;
    }

    /// Whether the tables are square and every intermediate is a node (checked after deserialising).
    pub(crate) fn is_consistent(&self) -> bool {
        let n = self.dist.len();
        self.via.len() == n
            && self.visited.len() == n
            && self.dist.iter().all(|row| row.len() == n)
            && self.via.iter().all(|row| row.len() == n && row.iter().flatten().all(|&k| (k as usize) < n))
    }

    /// Whether `k` was relaxed through (DUET's `visited`).
    pub fn visited(&self, k: usize) -> bool {
        self.visited.get(k).copied().unwrap_or(false)
    }

    /// DUET's `path(x, y)`: the nodes after `x` up to and including `y` (`[]` when `x == y`).
    ///
    /// Returns `None` if the `via` table does not terminate, which DUET would meet as a recursion error.
    pub fn path(&self, x: usize, y: usize) -> Option<Vec<usize>> {
        let mut out = Vec::new();
        self.walk_path(x, y, |node| out.push(node))?;
        Some(out)
    }

    /// `len(path(x, y))` without allocating the path.
    pub fn path_len(&self, x: usize, y: usize) -> Option<usize> {
        let mut count = 0;
        self.walk_path(x, y, |_| count += 1)?;
        Some(count)
    }

    /// Expands DUET's recursive `path(x, k) + path(k, y)` with an explicit stack and a step budget.
    fn walk_path(&self, x: usize, y: usize, mut visit: impl FnMut(usize)) -> Option<()> {
        let n = self.dist.len().max(1);
        // A well-formed table expands each emitted node at most twice; anything far beyond is a cycle.
        let mut budget = 4 * n * n + 16;
        let mut stack = vec![(x, y)];
        while let Some((a, b)) = stack.pop() {
            if a == b {
                continue;
            }
            budget = budget.checked_sub(1)?;
            match self.via.get(a).and_then(|row| row.get(b)).copied().flatten() {
                None => visit(b),
                Some(k) => {
                    // Second half pushed first so that `path(a, k)` is emitted first.
                    stack.push((k as usize, b));
                    stack.push((a, k as usize));
                }
            }
        }
        Some(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A chain 0 - 1 - 2 visited in order: the far pair is only known after the middle is visited.
    #[test]
    fn relaxation_happens_only_at_visits() {
        let mut g = FloydGraph::default();
        g.add_edge(0, 1, 1.0);
        g.update(0);
        g.add_edge(1, 2, 2.0);
        assert_eq!(g.distance(0, 2), UNKNOWN_DISTANCE);
        assert_eq!(g.path(0, 2), Some(vec![2]), "an unknown pair reads as a direct edge, as in DUET");
        g.update(1);
        assert_eq!(g.distance(0, 2), 3.0);
        assert_eq!(g.distance(2, 0), 3.0);
        assert_eq!(g.path(0, 2), Some(vec![1, 2]));
        assert_eq!(g.path_len(2, 0), Some(2));
        assert_eq!(g.path(1, 1), Some(vec![]));
        assert!(g.visited(1) && !g.visited(2));
        assert_eq!(g.distance(0, 42), UNKNOWN_DISTANCE, "never-seen nodes read as unknown");
        assert_eq!(g.path(0, 42), Some(vec![42]));
    }

    /// A shorter direct edge found later replaces the relaxed path and clears its intermediate.
    #[test]
    fn add_edge_keeps_the_minimum() {
        let mut g = FloydGraph::default();
        g.add_edge(0, 1, 1.0);
        g.add_edge(1, 2, 1.0);
        g.update(1);
        assert_eq!(g.path(0, 2), Some(vec![1, 2]));
        g.add_edge(0, 2, 5.0);
        assert_eq!(g.distance(0, 2), 2.0);
        g.add_edge(0, 2, 1.5);
        assert_eq!(g.distance(0, 2), 1.5);
        assert_eq!(g.path(0, 2), Some(vec![2]));
    }
}

//! The controls an agent's score is read against: a random walk (no model, no language), and the same episodes
//! with the instructions of other paths (does the agent read the language at all?), and REVERIE's random visible
//! object at the agent's own stop (does it ground the object?).

use std::collections::{BTreeMap, HashSet};

use rand::seq::SliceRandom;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sali_eval::Connectivity;
use serde::{Deserialize, Serialize};

use crate::agent::EpisodeResult;
use crate::episodes::Episode;
use crate::error::{AgentError, Result};
use crate::rollout::{EndReason, EpisodeRecord};

/// Settings of [`random_walk`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct RandomWalkConfig {
    /// Moves per episode (R2R's paths have 4–6 edges; the baseline of Anderson et al. walks about 5).
    pub hops: usize,
    /// Seed of the walks (episode `k` draws from `seed + k`).
    pub seed: u64,
}

impl Default for RandomWalkConfig {
    fn default() -> Self {
        Self { hops: 5, seed: 0 }
    }
}

/// The random-walk baseline: from each episode's start, `hops` moves to a uniformly drawn neighbour not yet
/// visited (any neighbour when all are), then stop. Unknown scans or starts are errors naming the episode.
pub fn random_walk(
    episodes: &[Episode],
    connectivity: &Connectivity,
    config: RandomWalkConfig,
) -> Result<Vec<EpisodeResult>> {
    episodes
        .iter()
        .enumerate()
        .map(|(k, ep)| {
            let graph = connectivity
                .graph(&ep.scan)
                .map_err(|_| AgentError::UnknownScan { instr_id: ep.instr_id.clone(), scan: ep.scan.clone() })?;
            let mut here = graph.index_of(&ep.start).ok_or_else(|| AgentError::UnknownViewpoint {
                instr_id: ep.instr_id.clone(),
                scan: ep.scan.clone(),
                viewpoint: ep.start.clone(),
            })?;
            let mut rng = ChaCha8Rng::seed_from_u64(config.seed.wrapping_add(k as u64));
            let mut visited = HashSet::from([here]);
            let mut legs = vec![vec![ep.start.clone()]];
            for _ in 0..config.hops {
                let around = graph.neighbors(here);
                if around.is_empty() {
                    break;
                }
                let fresh: Vec<_> = around.iter().map(|n| n.0).filter(|n| !visited.contains(n)).collect();
                here = if fresh.is_empty() {
                    around[rng.random_range(0..around.len())].0
                } else {
                    fresh[rng.random_range(0..fresh.len())]
                };
                visited.insert(here);
                legs.push(vec![graph.id(here).to_owned()]);
            }
            Ok(EpisodeResult {
                instr_id: ep.instr_id.clone(),
                scan: ep.scan.clone(),
                heading: ep.heading,
                record: EpisodeRecord {
                    legs,
                    stop_probs: BTreeMap::new(),
                    steps: Vec::new(),
                    end: Some(EndReason::Stop),
                    pred_obj_id: None,
                },
            })
        })
        .collect()
}

/// The episodes with their instructions shuffled among them (seeded): every episode gets the instruction of an
/// episode with another annotated path, so the language no longer describes the route. Fewer than two distinct
/// paths cannot be shuffled (an error).
pub fn shuffle_instructions(episodes: &[Episode], seed: u64) -> Result<Vec<Episode>> {
    let n = episodes.len();
    let mut order: Vec<usize> = (0..n).collect();
    order.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
    // Repair the draws that kept an instruction of the same path: swap with the first slot where both sides
    // then differ from their own path.
    for i in 0..n {
        if episodes[order[i]].path != episodes[i].path {
            continue;
        }
        let swap = (0..n)
            .find(|&j| episodes[order[j]].path != episodes[i].path && episodes[order[i]].path != episodes[j].path);
        match swap {
            Some(j) => order.swap(i, j),
            None => {
                return Err(AgentError::Config(format!(
                    "cannot shuffle instructions: `{}` has no episode of another path to swap with",
                    episodes[i].instr_id
                )));
            }
        }
    }
    Ok(episodes
        .iter()
        .zip(&order)
        .map(|(ep, &src)| Episode { instruction: episodes[src].instruction.clone(), ..ep.clone() })
        .collect())
}

/// The object-grounding control of REVERIE: each episode keeps its trajectory but names an object drawn uniformly
/// from those visible where it stopped (none when nothing is visible there), episode `k` drawing from `seed + k`.
/// Its RGS is what stopping in the right place earns without reading which object the instruction means.
pub fn random_objects(results: &mut [EpisodeResult], features: &dyn crate::FeatureSource, seed: u64) -> Result<()> {
    for (k, r) in results.iter_mut().enumerate() {
        let path = r.record.path();
        let Some(stop) = path.last() else { continue };
        let objects = &features.features(&r.scan, stop)?.objects;
        let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_add(k as u64));
        r.record.pred_obj_id =
            (!objects.is_empty()).then(|| objects[rng.random_range(0..objects.len())].obj_id.clone());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn episodes() -> Vec<Episode> {
        (0..12)
            .map(|k| Episode {
                instr_id: format!("{}_{}", k / 3, k % 3),
                scan: "s".into(),
                start: "a".into(),
                heading: 0.0,
                instruction: format!("instruction {k}"),
                path: vec!["a".into(), format!("goal {}", k / 3)],
                obj_id: None,
            })
            .collect()
    }

    #[test]
    fn shuffled_instructions_always_come_from_another_path() {
        let eps = episodes();
        for seed in 0..50 {
            let shuffled = shuffle_instructions(&eps, seed).unwrap();
            let mut used: Vec<&str> = shuffled.iter().map(|e| e.instruction.as_str()).collect();
            for (a, b) in eps.iter().zip(&shuffled) {
                let source = eps.iter().find(|e| e.instruction == b.instruction).unwrap();
                assert_ne!(source.path, a.path, "seed {seed}: {} kept its own path's instruction", a.instr_id);
                assert_eq!((a.instr_id.as_str(), &a.path), (b.instr_id.as_str(), &b.path));
            }
            used.sort_unstable();
            used.dedup();
            assert_eq!(used.len(), eps.len(), "a permutation");
        }
        assert_eq!(shuffle_instructions(&eps, 3).unwrap(), shuffle_instructions(&eps, 3).unwrap());
        let one_path: Vec<Episode> = eps.iter().take(3).cloned().collect();
        assert!(shuffle_instructions(&one_path, 0).is_err());
    }

    /// Visible objects of viewpoint `vp`: "o1".."oN" where N is the viewpoint's number.
    struct Objects;

    impl crate::FeatureSource for Objects {
        fn dim(&self) -> usize {
            1
        }

        fn features(&self, _scan: &str, vp: &str) -> Result<std::sync::Arc<crate::ViewpointFeatures>> {
            let n: usize = vp.trim_start_matches("v").parse().unwrap_or(0);
            let objects = (1..=n)
                .map(|k| crate::ObjectFeature {
                    obj_id: format!("o{k}"),
                    feature: vec![0.0],
                    heading: 0.0,
                    elevation: 0.0,
                    box_fts: [0.0; 3],
                })
                .collect();
            Ok(std::sync::Arc::new(crate::ViewpointFeatures { dim: 1, views: vec![0.0; 36], objects }))
        }
    }

    #[test]
    fn random_objects_name_an_object_visible_at_the_stop() {
        let result = |stop: &str| EpisodeResult {
            instr_id: stop.into(),
            scan: "s".into(),
            heading: 0.0,
            record: EpisodeRecord {
                legs: vec![vec!["v9".into()], vec![stop.into()]],
                stop_probs: BTreeMap::new(),
                steps: Vec::new(),
                end: Some(EndReason::Stop),
                pred_obj_id: Some("model's".into()),
            },
        };
        let draw = |seed| {
            let mut results: Vec<EpisodeResult> = (0..40).map(|k| result(&format!("v{}", k % 4))).collect();
            random_objects(&mut results, &Objects, seed).unwrap();
            results.into_iter().map(|r| r.record.pred_obj_id).collect::<Vec<_>>()
        };
        let picked = draw(3);
        for (k, p) in picked.iter().enumerate() {
            let visible = k % 4;
            match p {
                None => assert_eq!(visible, 0, "episode {k}: nothing visible, nothing named"),
                Some(id) => assert!((1..=visible).any(|j| *id == format!("o{j}")), "episode {k}: {id}"),
            }
        }
        let distinct: HashSet<_> = picked.iter().skip(3).step_by(4).collect();
        assert!(distinct.len() > 1, "a draw, not always the first object");
        assert_eq!(picked, draw(3), "same seed, same objects");
    }
}

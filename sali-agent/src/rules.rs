//! DUET's feedback modes and expert (`GMapNavAgent.rollout`, `_teacher_action_r4r`; TRAINING_SPEC §2.3–2.4).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sali_eval::ScanGraph;
use serde::{Deserialize, Serialize};

use crate::error::{AgentError, Result};
use crate::rollout::{ActionRule, ChoiceContext, Decision, argmax};

/// How the executed action is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Feedback {
    /// Evaluation: the highest fused logit (slot 0 = stop).
    Argmax,
    /// Training: draw from `softmax(fused)` with a seeded ChaCha8 stream; the episode stops at the goal.
    Sample {
        /// Seed of the batch's stream.
        seed: u64,
    },
    /// Training (imitation): execute the expert's action; the episode stops at the goal.
    Teacher,
}

impl Feedback {
    /// `argmax` / `sample` / `teacher`.
    pub fn name(self) -> &'static str {
        match self {
            Feedback::Argmax => "argmax",
            Feedback::Sample { .. } => "sample",
            Feedback::Teacher => "teacher",
        }
    }

    /// Training modes need each episode's goal (the expert, and DUET's forced stop at the goal).
    pub fn needs_goal(self) -> bool {
        !matches!(self, Feedback::Argmax)
    }
}

/// A sample's goal with the scan's true shortest distances (the expert's `env.shortest_distances`).
#[derive(Debug, Clone)]
pub struct Goal {
    /// Goal viewpoint (`gt_path[-1]`).
    pub viewpoint: String,
    /// Dijkstra distances from the goal to every node of the scan, by node index.
    to_goal: Vec<f64>,
    graph: ScanGraph,
}

impl Goal {
    /// The goal `viewpoint` in `graph`.
    pub fn new(graph: &ScanGraph, viewpoint: &str) -> Result<Self> {
        let node = graph.index_of(viewpoint).ok_or_else(|| AgentError::UnknownViewpoint {
            instr_id: String::new(),
            scan: graph.scan().into(),
            viewpoint: viewpoint.into(),
        })?;
        Ok(Self { viewpoint: viewpoint.into(), to_goal: graph.dijkstra(node), graph: graph.clone() })
    }

    /// DUET's SPL expert at `ctx`: 0 (stop) at the goal; otherwise the unvisited map node `j ≥ 1` minimising
    /// `d(cur, v_j) + d(v_j, goal)` over the scan's true distances, first in gmap order on ties; `None` when no
    /// unvisited node is left (DUET's ignore index).
    pub fn expert(&self, ctx: &ChoiceContext<'_>) -> Result<Option<usize>> {
        let cur = &ctx.observation.observation.viewpoint;
        if *cur == self.viewpoint {
            return Ok(Some(0));
        }
        let unknown = |vp: &str| AgentError::UnknownViewpoint {
            instr_id: String::new(),
            scan: self.graph.scan().into(),
            viewpoint: vp.into(),
        };
        let from = self.graph.dijkstra(self.graph.index_of(cur).ok_or_else(|| unknown(cur))?);
        let mut best: Option<(usize, f64)> = None;
        for (k, vp) in ctx.gmap_vpids.iter().enumerate().skip(1) {
            let (Some(vp), false) = (vp, ctx.visited[k]) else { continue };
            let n = self.graph.index_of(vp).ok_or_else(|| unknown(vp))? as usize;
            let d = from[n] + self.to_goal[n];
            if best.is_none_or(|(_, b)| d < b) {
                best = Some((k, d));
            }
        }
        Ok(best.map(|(k, _)| k))
    }
}

/// The real loop's rule: [`Feedback`] over each sample's fused logits, with the expert where goals are given.
#[derive(Debug)]
pub struct FeedbackRule {
    feedback: Feedback,
    goals: Vec<Option<Goal>>,
    rng: ChaCha8Rng,
}

impl FeedbackRule {
    /// A rule for a batch; `goals[i]` is sample i's goal (required by the training modes).
    pub fn new(feedback: Feedback, goals: Vec<Option<Goal>>) -> Self {
        let seed = match feedback {
            Feedback::Sample { seed } => seed,
            _ => 0,
        };
        Self { feedback, goals, rng: ChaCha8Rng::seed_from_u64(seed) }
    }
}

impl ActionRule for FeedbackRule {
    fn choose(&mut self, ctx: &ChoiceContext<'_>) -> Result<Decision> {
        let goal = self.goals.get(ctx.sample).and_then(Option::as_ref);
        let expert = goal.map(|g| g.expert(ctx)).transpose()?.flatten();
        let at_goal = goal.is_some_and(|g| g.viewpoint == ctx.observation.observation.viewpoint);
        let slot = match self.feedback {
            Feedback::Argmax => argmax(ctx.logits).unwrap_or(0),
            // DUET's training rollouts are forced to stop iff the agent is at the goal.
            _ if at_goal => 0,
            Feedback::Teacher => expert.unwrap_or(0),
            Feedback::Sample { .. } => {
                use rand::RngExt;
                let total: f64 = ctx.probs.iter().map(|&p| f64::from(p.max(0.0))).sum();
                if !(total > 0.0 && total.is_finite()) {
                    return Err(AgentError::NonFinite {
                        what: "fused probabilities",
                        item: ctx.observation.observation.viewpoint.clone(),
                    });
                }
                let mut u = self.rng.random_range(0.0..total);
                // Rounding can leave u past the last slot: fall back to the last slot with mass.
                let mut pick = ctx.probs.iter().rposition(|&p| p > 0.0).unwrap_or(0);
                for (k, &p) in ctx.probs.iter().enumerate() {
                    let p = f64::from(p.max(0.0));
                    if p > 0.0 && u < p {
                        pick = k;
                        break;
                    }
                    u -= p;
                }
                pick
            }
        };
        Ok(Decision { slot, expert })
    }
}

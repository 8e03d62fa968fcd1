//! check-parity's closed loop: DUET's recorded rollouts (`shared/reference/duet-small*/scene.json`) replayed
//! through the same driver as the real loop ([`run_rollout`]), with candle in the loop.
//!
//! The world is the scene's recorded observations ([`SceneWorld`]), the actions are DUET's recorded teacher
//! actions ([`RecordedActions`]), and the network is candle on the recorded text and panorama inputs: candle's
//! panorama embeddings feed the memory, the memory builds the navigation inputs, candle runs navigation on them,
//! and every graph-side input, output, the stop probabilities and the final trajectories are compared with
//! DUET's. Rows are labelled `closed-loop episode` / `closed-loop batch`; for node ids (`gmap_vpids`,
//! `vp_cand_vpids`), `trajectory` and the stop-probability key sets, the pattern column counts differing entries.

use std::collections::BTreeMap;
use std::path::Path;

use candle_core::{DType, Tensor};
use sali_graph::{DuetScene, PolicyInputs, RolloutKind, SceneRollout, StepPanorama, TEACHER_ENDED};
use sali_policy::duet::parity::{Comparison, Tolerances, compare, navigation_outputs};
use sali_policy::duet::reference::TensorFile;
use sali_policy::{GlocalTextPathNavCMT, TextContext};

use crate::error::{AgentError, Result};
use crate::navigator::{host_f32, navigation_inputs};
use crate::rollout::{
    ActionRule, ChoiceContext, Decision, EndRule, EpisodeWorld, NavigationStep, Navigator, PanoramaStep, RealityOnly,
    RolloutConfig, StepObservation, run_rollout,
};

/// The closed loop's comparison rows, and notes on rows that could not be compared (shape mismatches).
#[derive(Debug, Clone, Default)]
pub struct ReplayReport {
    /// One row per compared tensor or id list.
    pub rows: Vec<Comparison>,
    /// Why a row failed without a number (printed by the caller).
    pub notes: Vec<String>,
}

/// Runs the closed loop on both rollouts of `dir/scene.json`; `None` when the folder has no scene.
pub fn check(model: &GlocalTextPathNavCMT, dir: &Path, tol: Tolerances) -> Result<Option<ReplayReport>> {
    let scene_path = dir.join("scene.json");
    if !scene_path.is_file() {
        return Ok(None);
    }
    let text =
        std::fs::read_to_string(&scene_path).map_err(|source| AgentError::Io { path: scene_path.clone(), source })?;
    let scene = DuetScene::from_json(&text)?;
    let mut report = ReplayReport::default();
    for kind in RolloutKind::ALL {
        let rollout = scene.rollout(kind);
        let file = TensorFile::load(&dir.join(&rollout.file))?;
        let r = check_rollout(model, &file, rollout, scene.has_objects(), tol)?;
        report.rows.extend(r.rows);
        report.notes.extend(r.notes);
    }
    Ok(Some(report))
}

/// One rollout: recorded text and panorama inputs in, everything after the panorama encoder ours.
pub fn check_rollout(
    model: &GlocalTextPathNavCMT,
    file: &TensorFile,
    rollout: &SceneRollout,
    has_objects: bool,
    tol: Tolerances,
) -> Result<ReplayReport> {
    let text = model.forward_language(file.get("txt_ids")?, file.get("txt_masks")?)?;
    let label = format!("closed-loop {}", rollout.kind.key());
    let mut net = CandleReplay {
        model,
        file,
        text,
        rollout,
        has_objects,
        tol,
        rows: Rows { label: label.clone(), report: ReplayReport::default() },
    };
    let config = RolloutConfig { end: EndRule::BestStopProbability, ..RolloutConfig::default() };
    let records = run_rollout(
        &mut SceneWorld { rollout },
        &mut net,
        &mut RecordedActions { rollout },
        &mut RealityOnly,
        &config,
    )?;
    let mut rows = net.rows;

    let differing = records.iter().zip(&rollout.trajectories).filter(|(a, b)| a.legs != b.path).count();
    let count_gap = records.len().abs_diff(rollout.trajectories.len());
    rows.push_counts("trajectory", differing + count_gap);
    // DUET's `details`: the stop probability the agent recorded at each node the model ran at.
    let (mut max, mut missing) = (0.0f32, 0usize);
    for (ours, theirs) in records.iter().zip(&rollout.trajectories) {
        missing += key_differences(&ours.stop_probs, &theirs.stop_probs);
        for (vp, p) in &ours.stop_probs {
            if let Some(q) = theirs.stop_probs.get(vp) {
                max = max.max((p - q).abs());
            }
        }
    }
    rows.report.rows.push(Comparison {
        file: label,
        name: "stop_probs".into(),
        max_abs_diff: max,
        tolerance: tol.logits,
        pattern_mismatches: missing,
    });
    Ok(rows.report)
}

fn key_differences(a: &BTreeMap<String, f32>, b: &BTreeMap<String, f32>) -> usize {
    a.keys().filter(|k| !b.contains_key(*k)).count() + b.keys().filter(|k| !a.contains_key(*k)).count()
}

/// A recorded rollout as the loop's world: observations as DUET saw them, moves checked against them.
#[derive(Debug, Clone, Copy)]
pub struct SceneWorld<'a> {
    /// The rollout.
    pub rollout: &'a SceneRollout,
}

impl EpisodeWorld for SceneWorld<'_> {
    fn batch(&self) -> usize {
        self.rollout.batch()
    }

    fn observe(&mut self, t: usize, i: usize) -> Result<StepObservation> {
        let key = self.rollout.kind.key();
        let step = self.rollout.steps.get(t).ok_or_else(|| AgentError::Scene {
            item: format!("{key}.steps[{t}]"),
            reason: format!("the loop ran past the {} recorded steps", self.rollout.steps.len()),
        })?;
        let ob = step.observations.get(i).ok_or_else(|| AgentError::Scene {
            item: format!("{key}.steps[{t}].obs[{i}]"),
            reason: format!("{} observations for {} samples", step.observations.len(), self.rollout.batch()),
        })?;
        // Recorded scenes carry their panoramas as tensors, so no view geometry is needed here.
        Ok(StepObservation { scan: String::new(), view_index: 0, observation: ob.clone(), candidate_views: Vec::new() })
    }

    fn advance(&mut self, t: usize, i: usize, path: &[String]) -> Result<()> {
        let key = self.rollout.kind.key();
        let Some(next) = self.rollout.steps.get(t + 1) else { return Ok(()) };
        let seen = next.observations.get(i).map(|o| o.viewpoint.as_str());
        if path.last().map(String::as_str) != seen {
            return Err(AgentError::Scene {
                item: format!("{key}.steps[{}].obs[{i}].viewpoint", t + 1),
                reason: format!(
                    "`{}`, but the teacher moved the agent to `{}`",
                    seen.unwrap_or("?"),
                    path.last().map_or("?", String::as_str)
                ),
            });
        }
        Ok(())
    }
}

/// DUET's recorded teacher actions as the loop's rule.
#[derive(Debug, Clone, Copy)]
pub struct RecordedActions<'a> {
    /// The rollout.
    pub rollout: &'a SceneRollout,
}

impl ActionRule for RecordedActions<'_> {
    fn choose(&mut self, ctx: &ChoiceContext<'_>) -> Result<Decision> {
        let key = self.rollout.kind.key();
        let item = || format!("{key}.steps[{}].teacher_action[{}]", ctx.t, ctx.sample);
        let action = self
            .rollout
            .steps
            .get(ctx.t)
            .and_then(|s| s.teacher_actions.get(ctx.sample))
            .copied()
            .ok_or_else(|| AgentError::Scene { item: item(), reason: "missing".into() })?;
        if action == TEACHER_ENDED {
            return Err(AgentError::Scene { item: item(), reason: "-100 for a sample that has not ended".into() });
        }
        let slot =
            usize::try_from(action).ok().filter(|&k| k < ctx.gmap_vpids.len()).ok_or_else(|| AgentError::Scene {
                item: item(),
                reason: format!("{action} is not a gmap index (Lg = {})", ctx.gmap_vpids.len()),
            })?;
        Ok(Decision { slot, expert: Some(slot) })
    }
}

/// Comparison rows of one rollout.
struct Rows {
    label: String,
    report: ReplayReport,
}

impl Rows {
    /// Compare one tensor; a shape mismatch is a failed row (infinite difference), not an abort, so the table
    /// still shows everything else.
    fn tensor(&mut self, name: String, ours: &Tensor, theirs: &Tensor, rows: Option<&Tensor>, tolerance: f32) {
        let (max_abs_diff, pattern_mismatches) = if ours.dims() == theirs.dims() {
            match compare(ours, theirs, rows) {
                Ok(r) => r,
                Err(e) => {
                    self.report.notes.push(format!("{} {name}: {e}", self.label));
                    (f32::INFINITY, 0)
                }
            }
        } else {
            self.report.notes.push(format!("{} {name}: shape {:?}, DUET {:?}", self.label, ours.dims(), theirs.dims()));
            (f32::INFINITY, 0)
        };
        self.report.rows.push(Comparison {
            file: self.label.clone(),
            name,
            max_abs_diff,
            tolerance,
            pattern_mismatches,
        });
    }

    /// A row for exact, non-numeric data: `differing` entries differ.
    fn push_counts(&mut self, name: &str, differing: usize) {
        self.report.rows.push(Comparison {
            file: self.label.clone(),
            name: name.to_owned(),
            max_abs_diff: 0.0,
            tolerance: 0.0,
            pattern_mismatches: differing,
        });
    }
}

/// Entries of two id lists that differ (a missing entry counts once).
fn id_differences(ours: &[Vec<Option<String>>], theirs: &[Vec<Option<String>>]) -> usize {
    let mut n = ours.len().abs_diff(theirs.len());
    for (a, b) in ours.iter().zip(theirs) {
        n += a.len().abs_diff(b.len()) + a.iter().zip(b).filter(|(x, y)| x != y).count();
    }
    n
}

/// Candle on the recorded text and panorama inputs; compares as it goes.
struct CandleReplay<'a> {
    model: &'a GlocalTextPathNavCMT,
    file: &'a TensorFile,
    text: TextContext,
    rollout: &'a SceneRollout,
    has_objects: bool,
    tol: Tolerances,
    rows: Rows,
}

impl Navigator for CandleReplay<'_> {
    fn panorama(&mut self, t: usize, _: &[StepObservation]) -> Result<PanoramaStep> {
        let prefix = format!("t{t}.");
        let out = self.model.forward_panorama(&self.file.panorama_inputs(&prefix)?)?;
        let lens = |name: &str| -> Result<Vec<usize>> {
            let v = self.file.get(&format!("{prefix}{name}"))?.to_dtype(DType::I64)?.to_vec1::<i64>()?;
            v.into_iter()
                .map(|n| {
                    usize::try_from(n).map_err(|_| AgentError::Scene {
                        item: format!("{prefix}{name}"),
                        reason: format!("negative length {n}"),
                    })
                })
                .collect()
        };
        let view_lens = lens("view_lens")?;
        let obj_lens = if self.has_objects { lens("obj_lens")? } else { vec![0; view_lens.len()] };
        Ok(PanoramaStep {
            object_ids: vec![Vec::new(); view_lens.len()],
            panorama: StepPanorama { embeds: host_f32(&out.pano_embeds)?, view_lens, obj_lens },
        })
    }

    fn navigation(&mut self, t: usize, inputs: &PolicyInputs) -> Result<NavigationStep> {
        let n = |s: &str| format!("t{t}.{s}");
        let f = self.file;
        let tol = self.tol;
        let inp = navigation_inputs(inputs, self.has_objects)?;
        let step = self.rollout.steps.get(t).ok_or_else(|| AgentError::Scene {
            item: format!("{}.steps[{t}]", self.rollout.kind.key()),
            reason: "past the scene's rollout".into(),
        })?;
        let rows = &mut self.rows;

        // Graph-side inputs built from our panorama embeddings. Masks, ids and indices must be exact; node
        // embeddings are means of our pano embeddings (embedding tolerance); positions and distances are geometry
        // alone (the stricter logits tolerance).
        rows.push_counts(&n("gmap_vpids"), id_differences(&inputs.gmap_vpids, &step.gmap_vpids));
        rows.push_counts(&n("vp_cand_vpids"), id_differences(&inputs.vp_cand_vpids, &step.vp_cand_vpids));
        rows.tensor(n("gmap_img_embeds"), &inp.gmap_img_embeds, f.get(&n("gmap_img_embeds"))?, None, tol.embeds);
        rows.tensor(n("gmap_step_ids"), &inp.gmap_step_ids, f.get(&n("gmap_step_ids"))?, None, 0.0);
        rows.tensor(n("gmap_pos_fts"), &inp.gmap_pos_fts, f.get(&n("gmap_pos_fts"))?, None, tol.logits);
        rows.tensor(n("gmap_masks"), &inp.gmap_masks, f.get(&n("gmap_masks"))?, None, 0.0);
        rows.tensor(n("gmap_pair_dists"), &inp.gmap_pair_dists, f.get(&n("gmap_pair_dists"))?, None, tol.logits);
        rows.tensor(n("gmap_visited_masks"), &inp.gmap_visited_masks, f.get(&n("gmap_visited_masks"))?, None, 0.0);
        let vp_masks = f.get(&n("vp_masks"))?;
        rows.tensor(n("vp_img_embeds"), &inp.vp_img_embeds, f.get(&n("vp_img_embeds"))?, Some(vp_masks), tol.embeds);
        rows.tensor(n("vp_pos_fts"), &inp.vp_pos_fts, f.get(&n("vp_pos_fts"))?, None, tol.logits);
        rows.tensor(n("vp_masks"), &inp.vp_masks, vp_masks, None, 0.0);
        rows.tensor(n("vp_nav_masks"), &inp.vp_nav_masks, f.get(&n("vp_nav_masks"))?, None, 0.0);
        if let Some(ours) = &inp.vp_obj_masks {
            rows.tensor(n("vp_obj_masks"), ours, f.get(&n("vp_obj_masks"))?, None, 0.0);
        }
        rows.tensor(n("vp_cand_gmap_idx"), &inp.vp_cand_gmap_idx, f.get(&n("vp_cand_gmap_idx"))?, None, 0.0);

        // Outputs of navigation on our inputs; valid rows by DUET's masks, as the recorded check does.
        let nav = self.model.forward_navigation(&self.text, &inp)?;
        let probs = candle_nn::ops::softmax_last_dim(&nav.fused_logits)?;
        for r in navigation_outputs(&nav, &probs, f, &n(""), tol)? {
            rows.tensor(r.name, r.ours, r.theirs, r.rows, r.tolerance);
        }
        match (&nav.obj_logits, f.opt(&n("obj_logits"))) {
            (Some(ours), Some(theirs)) => rows.tensor(n("obj_logits"), ours, theirs, None, tol.logits),
            (None, None) => {}
            (ours, _) => {
                return Err(AgentError::ModelOutput {
                    what: "obj_logits",
                    reason: format!(
                        "{}: {} by the model but {} in {}",
                        n(""),
                        if ours.is_some() { "produced" } else { "not produced" },
                        if ours.is_some() { "absent" } else { "present" },
                        f.path().display()
                    ),
                });
            }
        }
        Ok(NavigationStep {
            fused_logits: host_f32(&nav.fused_logits)?,
            fused_probs: host_f32(&probs)?,
            obj_logits: nav.obj_logits.as_ref().map(host_f32).transpose()?,
            gamma: None,
        })
    }
}

//! The closed loop of `check-parity`: candle's panorama embeddings drive sali-graph's teacher-forced
//! rollout of the folder's `scene.json`, sali-graph builds the navigation inputs, candle runs navigation
//! on them, and every graph-side input, output and the final trajectories are compared with DUET's.
//!
//! The recorded-input check (`sali_policy::parity`) tests the network alone; this tests the network and
//! the graph memory together, the way the agent runs them. It lives here because xtask is the one crate
//! that depends on both (sali-graph stays free of candle, sali-policy of the graph).
//!
//! Rows are labelled `closed-loop episode` / `closed-loop batch`. For node ids (`gmap_vpids`,
//! `vp_cand_vpids`), `trajectory` and the stop-probability key sets, the `-inf` column counts differing
//! entries.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, anyhow};
use candle_core::{DType, Device, Tensor, WithDType};
use sali_graph::{
    DuetScene, HostTensor, MemoryConfig, Observation, PolicyInputs, RolloutKind, RolloutModel, SceneRollout,
    StepPanorama, teacher_forced_rollout,
};
use sali_policy::parity::{Comparison, Tolerances, compare, navigation_outputs};
use sali_policy::reference::TensorFile;
use sali_policy::{GlocalTextPathNavCMT, NavigationInputs, TextContext};

/// Run the closed loop on both rollouts of `dir/scene.json`; `None` when the folder has no scene.
pub fn check(model: &GlocalTextPathNavCMT, dir: &Path, tol: Tolerances) -> anyhow::Result<Option<Vec<Comparison>>> {
    let scene_path = dir.join("scene.json");
    if !scene_path.is_file() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&scene_path).with_context(|| format!("reading {}", scene_path.display()))?;
    let scene = DuetScene::from_json(&text).with_context(|| format!("parsing {}", scene_path.display()))?;
    let mut rows = Vec::new();
    for kind in RolloutKind::ALL {
        let rollout = scene.rollout(kind);
        let path = dir.join(&rollout.file);
        let file = TensorFile::load(&path).with_context(|| format!("loading {}", path.display()))?;
        rows.extend(
            check_rollout(model, &file, rollout, scene.has_objects(), tol)
                .with_context(|| format!("closed loop over scene.{}", kind.key()))?,
        );
    }
    Ok(Some(rows))
}

/// One rollout: recorded text and panorama inputs in, everything after the panorama encoder ours.
pub fn check_rollout(
    model: &GlocalTextPathNavCMT,
    file: &TensorFile,
    rollout: &SceneRollout,
    has_objects: bool,
    tol: Tolerances,
) -> anyhow::Result<Vec<Comparison>> {
    let text = model.forward_language(file.get("txt_ids")?, file.get("txt_masks")?)?;
    let mut run = CandleLoop {
        model,
        file,
        text,
        rollout,
        has_objects,
        tol,
        rows: Rows { label: format!("closed-loop {}", rollout.kind.key()), rows: Vec::new() },
    };
    let record = teacher_forced_rollout(rollout, MemoryConfig::default(), &mut run)?;
    let mut rows = run.rows;

    let differing = record.trajectories.iter().zip(&rollout.trajectories).filter(|(a, b)| **a != b.path).count();
    let count_gap = record.trajectories.len().abs_diff(rollout.trajectories.len());
    rows.push_counts("trajectory", differing + count_gap);
    // DUET's `details`: the stop probability the agent recorded at each node the model ran at.
    let (mut max, mut missing) = (0.0f32, 0usize);
    for (ours, theirs) in record.stop_probs.iter().zip(&rollout.trajectories) {
        missing += key_differences(ours, &theirs.stop_probs);
        for (vp, p) in ours {
            if let Some(q) = theirs.stop_probs.get(vp) {
                max = max.max((p - q).abs());
            }
        }
    }
    rows.rows.push(Comparison {
        file: rows.label.clone(),
        name: "stop_probs".into(),
        max_abs_diff: max,
        tolerance: tol.logits,
        pattern_mismatches: missing,
    });
    Ok(rows.rows)
}

fn key_differences(a: &BTreeMap<String, f32>, b: &BTreeMap<String, f32>) -> usize {
    a.keys().filter(|k| !b.contains_key(*k)).count() + b.keys().filter(|k| !a.contains_key(*k)).count()
}

/// Comparison rows of one rollout.
struct Rows {
    label: String,
    rows: Vec<Comparison>,
}

impl Rows {
    /// Compare one tensor; a shape mismatch is a failed row (infinite difference), not an abort, so
    /// the table still shows everything else.
    fn tensor(&mut self, name: String, ours: &Tensor, theirs: &Tensor, rows: Option<&Tensor>, tolerance: f32) {
        let (max_abs_diff, pattern_mismatches) = if ours.dims() == theirs.dims() {
            match compare(ours, theirs, rows) {
                Ok(r) => r,
                Err(e) => {
                    eprintln!("{} {name}: {e}", self.label);
                    (f32::INFINITY, 0)
                }
            }
        } else {
            eprintln!("{} {name}: shape {:?}, DUET {:?}", self.label, ours.dims(), theirs.dims());
            (f32::INFINITY, 0)
        };
        self.rows.push(Comparison { file: self.label.clone(), name, max_abs_diff, tolerance, pattern_mismatches });
    }

    /// A row for exact, non-numeric data: `differing` entries differ.
    fn push_counts(&mut self, name: &str, differing: usize) {
        self.rows.push(Comparison {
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

/// The candle model as the network of sali-graph's rollout; compares as it goes.
struct CandleLoop<'a> {
    model: &'a GlocalTextPathNavCMT,
    file: &'a TensorFile,
    text: TextContext,
    rollout: &'a SceneRollout,
    has_objects: bool,
    tol: Tolerances,
    rows: Rows,
}

impl RolloutModel for CandleLoop<'_> {
    type Error = anyhow::Error;

    fn panorama(&mut self, t: usize, _: &[Observation]) -> anyhow::Result<StepPanorama> {
        let prefix = format!("t{t}.");
        let out = self.model.forward_panorama(&self.file.panorama_inputs(&prefix)?)?;
        let lens = |name: &str| -> anyhow::Result<Vec<usize>> {
            let v = self.file.get(&format!("{prefix}{name}"))?.to_dtype(DType::I64)?.to_vec1::<i64>()?;
            v.into_iter()
                .map(|n| usize::try_from(n).map_err(|_| anyhow!("{prefix}{name}: negative length {n}")))
                .collect()
        };
        let view_lens = lens("view_lens")?;
        let obj_lens = if self.has_objects { lens("obj_lens")? } else { vec![0; view_lens.len()] };
        Ok(StepPanorama { embeds: host_f32(&out.pano_embeds)?, view_lens, obj_lens })
    }

    fn fused_probs(&mut self, t: usize, inputs: &PolicyInputs) -> anyhow::Result<HostTensor<f32>> {
        let n = |s: &str| format!("t{t}.{s}");
        let f = self.file;
        let tol = self.tol;
        let inp = navigation_inputs(inputs, self.has_objects)?;
        let step = self.rollout.steps.get(t).ok_or_else(|| anyhow!("step {t} is past the scene's rollout"))?;
        let rows = &mut self.rows;

        // Graph-side inputs built from our panorama embeddings. Masks, ids and indices must be exact;
        // node embeddings are means of our pano embeddings (embedding tolerance); positions and
        // distances are geometry alone (the stricter logits tolerance).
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
                return Err(anyhow!(
                    "{}: obj_logits {} by the model but {} in {}",
                    n(""),
                    if ours.is_some() { "produced" } else { "not produced" },
                    if ours.is_some() { "absent" } else { "present" },
                    f.path().display()
                ));
            }
        }
        host_f32(&probs)
    }
}

/// sali-graph's host tensors as the policy's candle tensors (one copy each, CPU).
pub fn navigation_inputs(p: &PolicyInputs, has_objects: bool) -> anyhow::Result<NavigationInputs> {
    Ok(NavigationInputs {
        gmap_img_embeds: tensor(&p.gmap_img_embeds)?,
        gmap_step_ids: tensor(&p.gmap_step_ids)?,
        gmap_pos_fts: tensor(&p.gmap_pos_fts)?,
        gmap_masks: tensor(&p.gmap_masks)?,
        gmap_pair_dists: tensor(&p.gmap_pair_dists)?,
        gmap_visited_masks: tensor(&p.gmap_visited_masks)?,
        vp_img_embeds: tensor(&p.vp_img_embeds)?,
        vp_pos_fts: tensor(&p.vp_pos_fts)?,
        vp_masks: tensor(&p.vp_masks)?,
        vp_nav_masks: tensor(&p.vp_nav_masks)?,
        // R2R models have no object head and DUET passes no object mask.
        vp_obj_masks: if has_objects { Some(tensor(&p.vp_obj_masks)?) } else { None },
        vp_cand_gmap_idx: tensor(&p.vp_cand_gmap_idx)?,
    })
}

fn tensor<T: WithDType>(h: &HostTensor<T>) -> anyhow::Result<Tensor> {
    Ok(Tensor::from_slice(&h.data, h.shape.as_slice(), &Device::Cpu)?)
}

fn host_f32(t: &Tensor) -> anyhow::Result<HostTensor<f32>> {
    Ok(HostTensor { shape: t.dims().to_vec(), data: t.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()? })
}

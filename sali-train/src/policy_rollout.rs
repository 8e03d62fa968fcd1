//! DUET's training rollout (TRAINING_SPEC §2.3): the agent's own driver (`sali_agent::run_rollout`) with a
//! navigator that keeps every step in candle's autograd graph, so the imitation loss at step t reaches the
//! panorama encoder of every earlier step through the stored node embeddings (DUET detaches nothing).
//!
//! The memory (`sali-graph`) keeps host copies, which choose actions and build the map's tensors; this navigator
//! mirrors the memory's embedding bookkeeping (a visited node: the mean of its valid panorama tokens at its last
//! visit; an unvisited node: the mean of the candidate rows it was seen in) over the graph-carrying panorama
//! outputs, and checks the mirror against the host copy at every step.

use std::collections::HashMap;

use candle_core::{DType, Device, Tensor};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sali_agent::{
    EpisodeRecord, FeatureSource, NavigationStep, Navigator, PanoramaStep, Policy, StepObservation,
    encode_instructions, host_f32, imagination_inputs, navigation_inputs, panorama_inputs,
};
use sali_graph::{PolicyInputs, StepPanorama};
use sali_policy::pretrain::{IGNORE_INDEX, cross_entropy, imitation_loss};
use sali_policy::{PanoramaInputs, TextContext};

/// How far the mirrored node embeddings may drift from the memory's host copy (f32 sums in another order).
const MIRROR_ATOL: f32 = 1e-4;

/// Where one gmap node's embedding comes from, in one sample's episode.
#[derive(Debug, Default)]
struct Mirror {
    /// Node → the step it was last current at.
    visited_at: HashMap<String, usize>,
    /// Node → the (step, token row) it was seen at as a candidate while unvisited.
    seen_at: HashMap<String, Vec<(usize, usize)>>,
    /// The viewpoint at the previous step (an ended sample stays put; moving samples never do).
    last: Option<String>,
}

/// `GlocalTextPathNavCMT` on trainable weights, recording each step's graph-carrying outputs.
pub(crate) struct GradNavigator<'a> {
    model: Policy<'a>,
    features: &'a dyn FeatureSource,
    text: TextContext,
    with_objects: bool,
    feat_dropout: f64,
    rng: ChaCha8Rng,
    mirrors: Vec<Mirror>,
    /// Per step: `pano_embeds` `[B, Lp, D]` flattened to `[B·Lp, D]`, and `Lp`.
    panos: Vec<(Tensor, usize)>,
    /// Per step and sample: valid panorama tokens (views + objects).
    valid: Vec<Vec<usize>>,
    /// Per step and sample: view tokens and object ids (REVERIE's OG target).
    view_lens: Vec<Vec<usize>>,
    object_ids: Vec<Vec<Vec<String>>>,
    /// Per step: fused logits `[B, Lg]` and object logits `[B, Lv]`.
    fused: Vec<Tensor>,
    objects: Vec<Option<Tensor>>,
}

impl<'a> GradNavigator<'a> {
    /// Encode the instructions once (DUET shares `txt_embeds` across the rollout's steps).
    pub(crate) fn new(
        model: impl Into<Policy<'a>>,
        tokenizer: &sali_policy::BertTokenizer,
        features: &'a dyn FeatureSource,
        instructions: &[&str],
        feat_dropout: f64,
        seed: u64,
    ) -> crate::Result<Self> {
        let model = model.into();
        Ok(Self {
            model,
            features,
            text: encode_instructions(model.duet(), tokenizer, instructions)?,
            with_objects: model.duet().config().has_objects(),
            feat_dropout,
            rng: ChaCha8Rng::seed_from_u64(seed),
            mirrors: (0..instructions.len()).map(|_| Mirror::default()).collect(),
            panos: Vec::new(),
            valid: Vec::new(),
            view_lens: Vec::new(),
            object_ids: Vec::new(),
            fused: Vec::new(),
            objects: Vec::new(),
        })
    }

    /// `nn.Dropout(p)` in training mode on a feature tensor, from the navigator's seeded stream.
    fn dropout(&mut self, t: &Tensor) -> candle_core::Result<Tensor> {
        let p = self.feat_dropout;
        if p <= 0.0 {
            return Ok(t.clone());
        }
        let keep = (1.0 / (1.0 - p)) as f32;
        let mask: Vec<f32> =
            (0..t.elem_count()).map(|_| if self.rng.random::<f64>() < p { 0.0 } else { keep }).collect();
        t.mul(&Tensor::from_vec(mask, t.dims(), t.device())?)
    }

    /// `[B, Lg, D]` node embeddings with gradient: one averaging matrix over every step's panorama rows so far.
    fn gmap_img_embeds(&self, inputs: &PolicyInputs) -> crate::Result<Tensor> {
        let (b, lg, d) =
            (inputs.gmap_masks.shape[0], inputs.gmap_masks.shape[1], self.model.duet().config().hidden_size);
        let offsets: Vec<usize> = self
            .panos
            .iter()
            .scan(0, |acc, (_, lp)| {
                let o = *acc;
                *acc += b * lp;
                Some(o)
            })
            .collect();
        let rows = offsets.last().map_or(0, |o| o + b * self.panos.last().map_or(0, |p| p.1));
        let mut weights = vec![0f32; b * lg * rows];
        for i in 0..b {
            let mirror = &self.mirrors[i];
            for (k, vp) in inputs.gmap_vpids[i].iter().enumerate() {
                let Some(vp) = vp else { continue };
                let w = &mut weights[(i * lg + k) * rows..][..rows];
                if let Some(&s) = mirror.visited_at.get(vp) {
                    let n = self.valid[s][i];
                    let base = offsets[s] + i * self.panos[s].1;
                    w[base..base + n].iter_mut().for_each(|x| *x = 1.0 / n as f32);
                } else if let Some(seen) = mirror.seen_at.get(vp) {
                    for &(s, j) in seen {
                        w[offsets[s] + i * self.panos[s].1 + j] += 1.0 / seen.len() as f32;
                    }
                } else {
                    return Err(crate::TrainError::Config(format!(
                        "training rollout: gmap node `{vp}` of sample {i} was never observed"
                    )));
                }
            }
        }
        let bank = Tensor::cat(&self.panos.iter().map(|p| &p.0).collect::<Vec<_>>(), 0)?;
        let w = Tensor::from_vec(weights, (b * lg, rows), &Device::Cpu)?;
        Ok(w.matmul(&bank)?.reshape((b, lg, d))?)
    }

    /// The summed imitation loss of a finished rollout: `weight · Σ_t CE_sum(fused_t, expert_t) / B` (DUET's
    /// `ml_loss`), plus REVERIE's `og_loss` with the same weight where `goals` names each sample's goal
    /// viewpoint and object. Ended samples and steps without an expert are ignored (−100).
    pub(crate) fn loss(
        &self,
        records: &[EpisodeRecord],
        weight: f64,
        goals: &[(String, Option<String>)],
    ) -> crate::Result<RolloutLoss> {
        let b = records.len();
        let mut nav_sums = Vec::with_capacity(self.fused.len());
        let mut og_sums = Vec::new();
        for (t, fused) in self.fused.iter().enumerate() {
            let mut labels = vec![IGNORE_INDEX; b];
            let mut obj_labels = vec![IGNORE_INDEX; b];
            for (i, r) in records.iter().enumerate() {
                let Some(step) = r.steps.iter().find(|s| s.t == t) else { continue };
                if let Some(e) = step.expert {
                    labels[i] = e as i64;
                }
                let (goal_vp, goal_obj) = &goals[i];
                if let Some(obj) = goal_obj
                    && step.viewpoint == *goal_vp
                    && let Some(j) = self.object_ids[t][i].iter().position(|o| o == obj)
                {
                    obj_labels[i] = (self.view_lens[t][i] + 1 + j) as i64;
                }
            }
            nav_sums.push(cross_entropy(fused, &labels)?.sum_all()?);
            if let Some(o) = &self.objects[t]
                && obj_labels.iter().any(|&l| l != IGNORE_INDEX)
            {
                og_sums.push(cross_entropy(o, &obj_labels)?.sum_all()?);
            }
        }
        let nav = imitation_loss(&nav_sums, weight, b)?;
        let og = if og_sums.is_empty() { None } else { Some(imitation_loss(&og_sums, weight, b)?) };
        Ok(RolloutLoss { nav, og })
    }
}

/// One rollout's losses (scalars in the autograd graph).
pub(crate) struct RolloutLoss {
    /// The navigation imitation loss (fused logits).
    pub nav: Tensor,
    /// REVERIE's object-grounding loss, when some step stood at the goal with the object in view.
    pub og: Option<Tensor>,
}

impl Navigator for GradNavigator<'_> {
    fn panorama(&mut self, t: usize, observations: &[StepObservation]) -> sali_agent::Result<PanoramaStep> {
        let (inputs, object_ids) = panorama_inputs(self.features, observations, self.with_objects)?;
        let inputs = PanoramaInputs {
            view_img_fts: self.dropout(&inputs.view_img_fts)?,
            obj_img_fts: inputs.obj_img_fts.as_ref().map(|o| self.dropout(o)).transpose()?,
            ..inputs
        };
        let out = self.model.duet().forward_panorama(&inputs)?;
        let view_lens: Vec<usize> = inputs.view_lens.to_vec1::<i64>()?.into_iter().map(|n| n as usize).collect();
        let obj_lens: Vec<usize> = object_ids.iter().map(Vec::len).collect();
        let (b, lp, d) = out.pano_embeds.dims3()?;
        let valid: Vec<usize> = view_lens.iter().zip(&obj_lens).map(|(v, o)| v + o).collect();
        // The memory's `record_step`: the current node is visited (rewritten each visit), unvisited candidates
        // accumulate their token row. Ended samples are not recorded (they stay where they stopped).
        for (i, o) in observations.iter().enumerate() {
            let m = &mut self.mirrors[i];
            let cur = &o.observation.viewpoint;
            if m.last.as_ref() == Some(cur) {
                continue;
            }
            m.last = Some(cur.clone());
            m.visited_at.insert(cur.clone(), t);
            for (j, c) in o.observation.candidates.iter().enumerate() {
                if !m.visited_at.contains_key(&c.viewpoint_id) {
                    m.seen_at.entry(c.viewpoint_id.clone()).or_default().push((t, j));
                }
            }
        }
        debug_assert_eq!(self.panos.len(), t);
        self.panos.push((out.pano_embeds.reshape((b * lp, d))?, lp));
        self.valid.push(valid);
        self.view_lens.push(view_lens.clone());
        self.object_ids.push(object_ids.clone());
        Ok(PanoramaStep {
            panorama: StepPanorama { embeds: host_f32(&out.pano_embeds)?, view_lens, obj_lens },
            object_ids,
        })
    }

    fn navigation(&mut self, t: usize, inputs: &PolicyInputs) -> sali_agent::Result<NavigationStep> {
        let mut nav = navigation_inputs(inputs, self.with_objects)?;
        let gmap = self.gmap_img_embeds(inputs).map_err(|e| sali_agent::AgentError::Config(e.to_string()))?;
        // The mirror must agree with the memory wherever a sample is still running.
        let ours = gmap.flatten_all()?.to_vec1::<f32>()?;
        let (b, lg) = (inputs.gmap_masks.shape[0], inputs.gmap_masks.shape[1]);
        let d = ours.len() / (b * lg).max(1);
        for i in 0..b {
            let moving = self.mirrors[i].visited_at.get(self.mirrors[i].last.as_deref().unwrap_or("")) == Some(&t);
            if !moving {
                continue;
            }
            let range = i * lg * d..(i + 1) * lg * d;
            let worst = ours[range.clone()]
                .iter()
                .zip(&inputs.gmap_img_embeds.data[range])
                .map(|(a, b)| (a - b).abs())
                // NaN anywhere must fail the check (`f32::max` would drop it).
                .fold(0f32, |m, d| if m.is_nan() || d.is_nan() { f32::NAN } else { m.max(d) });
            if worst.is_nan() || worst > MIRROR_ATOL {
                return Err(sali_agent::AgentError::ModelOutput {
                    what: "training node embeddings",
                    reason: format!("sample {i} at step {t}: mirror differs from the memory by {worst}"),
                });
            }
        }
        nav.gmap_img_embeds = gmap;
        let (pano, lp) = &self.panos[t];
        let d_model = pano.dim(1)?;
        let pano = pano.reshape((b, *lp, d_model))?;
        let zeros = Tensor::zeros((b, 1, d_model), DType::F32, &Device::Cpu)?;
        let vp = Tensor::cat(&[&zeros, &pano], 1)?;
        let lv = inputs.vp_masks.shape[1];
        nav.vp_img_embeds = if vp.dim(1)? >= lv {
            vp.narrow(1, 0, lv)?
        } else {
            Tensor::cat(&[&vp, &Tensor::zeros((b, lv - vp.dim(1)?, d_model), DType::F32, &Device::Cpu)?], 1)?
        };
        // SALI: imagination nodes and merged features are host constants (imagined panoramas went through the
        // frozen panorama encoder); the gradient reaches the imagination encoder, the map and text encoders and γ.
        let out = match self.model {
            Policy::Duet(m) => m.forward_navigation(&self.text, &nav)?,
            Policy::Sali(s) => s.forward_navigation(&self.text, &nav, imagination_inputs(inputs)?.as_ref())?.navigation,
        };
        let probs = candle_nn::ops::softmax_last_dim(&out.fused_logits)?;
        let step = NavigationStep {
            fused_logits: host_f32(&out.fused_logits)?,
            fused_probs: host_f32(&probs)?,
            obj_logits: out.obj_logits.as_ref().map(host_f32).transpose()?,
            gamma: None,
        };
        self.fused.push(out.fused_logits);
        self.objects.push(out.obj_logits);
        Ok(step)
    }
}

//! The policy as the loop's network: DUET's panorama inputs from a [`FeatureSource`] (DUET_SPEC §5), the memory's
//! inputs as candle tensors, and the three modes of `sali-policy`'s `GlocalTextPathNavCMT` — or of its
//! `SaliPolicy`, which also reads the memory's imagination nodes and merged features.

use std::collections::BTreeSet;

use candle_core::{DType, Device, Tensor, WithDType};
use sali_env::{NUM_VIEWS, view_angles};
use sali_graph::{HostTensor, PolicyInputs, StepPanorama};
use sali_policy::BertTokenizer;
use sali_policy::{GlocalTextPathNavCMT, ImaginationInputs, NavigationInputs, PanoramaInputs, TextContext};

use crate::error::{AgentError, Result};
use crate::features::{FeatureSource, ViewpointFeatures};
use crate::policy::Policy;
use crate::rollout::{NavigationStep, Navigator, PanoramaStep, StepObservation};

/// DUET's `loc_fts` row: `[sin h, cos h, sin e, cos e]` then the three box features.
fn loc_row(heading: f64, elevation: f64, boxes: [f32; 3]) -> [f32; 7] {
    // DUET computes the angles in f64 and casts before sin/cos (DUET_SPEC §6.1's note applies to §5 too).
    let (h, e) = (heading as f32, elevation as f32);
    [h.sin(), h.cos(), e.sin(), e.cos(), boxes[0], boxes[1], boxes[2]]
}

/// One sample's panorama tokens before padding.
struct SamplePano {
    views: Vec<f32>,
    objects: Vec<f32>,
    loc: Vec<[f32; 7]>,
    nav_types: Vec<i64>,
    view_lens: usize,
    obj_ids: Vec<String>,
}

/// DUET's `_panorama_feature_variable(_object)` for one sample: candidates first (the feature of the view each is
/// seen in, the angle of the candidate itself), then the views no candidate is seen in, in index order, then the
/// objects; angles relative to the agent's discrete view.
fn sample_pano(obs: &StepObservation, feats: &ViewpointFeatures, with_objects: bool) -> Result<SamplePano> {
    let dim = feats.dim;
    let n_cand = obs.observation.candidates.len();
    if obs.candidate_views.len() != n_cand {
        return Err(AgentError::Config(format!(
            "{}/{}: {} candidates but {} candidate views",
            obs.scan,
            obs.observation.viewpoint,
            n_cand,
            obs.candidate_views.len()
        )));
    }
    let (base_h, base_e) = view_angles(obs.view_index);
    let mut p = SamplePano {
        views: Vec::with_capacity((n_cand + NUM_VIEWS) * dim),
        objects: Vec::new(),
        loc: Vec::new(),
        nav_types: Vec::new(),
        view_lens: 0,
        obj_ids: Vec::new(),
    };
    let mut used = BTreeSet::new();
    for c in &obs.candidate_views {
        if c.view_index >= NUM_VIEWS {
            return Err(AgentError::Config(format!("candidate view index {} is not < 36", c.view_index)));
        }
        used.insert(c.view_index);
        p.views.extend_from_slice(feats.view(c.view_index));
        p.loc.push(loc_row(c.heading - base_h, c.elevation - base_e, [1.0; 3]));
        p.nav_types.push(1);
    }
    for ix in (0..NUM_VIEWS).filter(|ix| !used.contains(ix)) {
        let (h, e) = view_angles(ix);
        p.views.extend_from_slice(feats.view(ix));
        p.loc.push(loc_row(h - base_h, e - base_e, [1.0; 3]));
        p.nav_types.push(0);
    }
    p.view_lens = p.nav_types.len();
    if with_objects {
        for o in &feats.objects {
            p.objects.extend_from_slice(&o.feature);
            p.loc.push(loc_row(o.heading - base_h, o.elevation - base_e, o.box_fts));
            p.nav_types.push(2);
            p.obj_ids.push(o.obj_id.clone());
        }
    }
    Ok(p)
}

/// The panorama inputs of a batch, padded as DUET pads them; also the object ids per sample.
pub fn panorama_inputs(
    features: &dyn FeatureSource,
    observations: &[StepObservation],
    with_objects: bool,
) -> Result<(PanoramaInputs, Vec<Vec<String>>)> {
    let dim = features.dim();
    let mut samples = Vec::with_capacity(observations.len());
    for o in observations {
        let f = features.features(&o.scan, &o.observation.viewpoint)?;
        f.validate(&o.scan, &o.observation.viewpoint, dim)?;
        samples.push(sample_pano(o, &f, with_objects)?);
    }
    let b = samples.len();
    let lview = samples.iter().map(|s| s.view_lens).max().unwrap_or(0);
    let lobj = samples.iter().map(|s| s.obj_ids.len()).max().unwrap_or(0);
    let lp = samples.iter().map(|s| s.nav_types.len()).max().unwrap_or(0);
    let mut view_fts = vec![0f32; b * lview * dim];
    let mut obj_fts = vec![0f32; b * lobj * dim];
    let mut loc = vec![0f32; b * lp * 7];
    let mut nav = vec![0i64; b * lp];
    for (i, s) in samples.iter().enumerate() {
        view_fts[i * lview * dim..][..s.views.len()].copy_from_slice(&s.views);
        obj_fts[i * lobj * dim..][..s.objects.len()].copy_from_slice(&s.objects);
        for (r, row) in s.loc.iter().enumerate() {
            loc[(i * lp + r) * 7..][..7].copy_from_slice(row);
        }
        nav[i * lp..][..s.nav_types.len()].copy_from_slice(&s.nav_types);
    }
    let dev = Device::Cpu;
    let view_lens: Vec<i64> = samples.iter().map(|s| s.view_lens as i64).collect();
    let obj_lens: Vec<i64> = samples.iter().map(|s| s.obj_ids.len() as i64).collect();
    let inputs = PanoramaInputs {
        view_img_fts: Tensor::from_vec(view_fts, (b, lview, dim), &dev)?,
        obj_img_fts: if with_objects { Some(Tensor::from_vec(obj_fts, (b, lobj, dim), &dev)?) } else { None },
        loc_fts: Tensor::from_vec(loc, (b, lp, 7), &dev)?,
        nav_types: Tensor::from_vec(nav, (b, lp), &dev)?,
        view_lens: Tensor::from_vec(view_lens, b, &dev)?,
        obj_lens: if with_objects { Some(Tensor::from_vec(obj_lens, b, &dev)?) } else { None },
    };
    Ok((inputs, samples.into_iter().map(|s| s.obj_ids).collect()))
}

/// sali-graph's host tensors as the policy's candle tensors (one copy each, CPU); the object mask only for models
/// with an object head (DUET passes none for R2R).
pub fn navigation_inputs(p: &PolicyInputs, has_objects: bool) -> Result<NavigationInputs> {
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
        vp_obj_masks: if has_objects { Some(tensor(&p.vp_obj_masks)?) } else { None },
        vp_cand_gmap_idx: tensor(&p.vp_cand_gmap_idx)?,
    })
}

/// The memory's imagination part as SALI's inputs: imagination nodes and the merged features of navigable nodes;
/// `None` when the batch has neither (the step is then DUET's exactly).
pub fn imagination_inputs(p: &PolicyInputs) -> Result<Option<ImaginationInputs>> {
    let li = p.imag_masks.shape.get(1).copied().unwrap_or(0);
    let merged = p.gmap_imag_masks.data.iter().any(|&m| m != 0);
    if li == 0 && !merged {
        return Ok(None);
    }
    Ok(Some(ImaginationInputs {
        imag_img_embeds: tensor(&p.imag_img_embeds)?,
        imag_pos_fts: tensor(&p.imag_pos_fts)?,
        imag_masks: tensor(&p.imag_masks)?,
        imag_nearest_gmap_idx: tensor(&p.imag_nearest_gmap_idx)?,
        hybrid_pair_dists: tensor(&p.hybrid_pair_dists())?,
        gmap_imag: if merged { Some((tensor(&p.gmap_imag_embeds)?, tensor(&p.gmap_imag_masks)?)) } else { None },
    }))
}

fn tensor<T: WithDType>(h: &HostTensor<T>) -> Result<Tensor> {
    Ok(Tensor::from_slice(&h.data, h.shape.as_slice(), &Device::Cpu)?)
}

/// A candle tensor on the host as f32.
pub fn host_f32(t: &Tensor) -> Result<HostTensor<f32>> {
    Ok(HostTensor { shape: t.dims().to_vec(), data: t.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()? })
}

/// The policy with view features from a [`FeatureSource`]: the real loop's network.
#[derive(Debug)]
pub struct ModelNavigator<'a> {
    model: Policy<'a>,
    features: &'a dyn FeatureSource,
    text: TextContext,
    with_objects: bool,
}

impl std::fmt::Debug for dyn FeatureSource + '_ {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "FeatureSource(dim {})", self.dim())
    }
}

impl<'a> ModelNavigator<'a> {
    /// Encode the batch's instructions (mode `language`, once per episode) and check that the features fit the
    /// model (`image_feat_size`).
    pub fn new(
        model: impl Into<Policy<'a>>,
        tokenizer: &BertTokenizer,
        features: &'a dyn FeatureSource,
        instructions: &[&str],
    ) -> Result<Self> {
        let model = model.into();
        Self::check_features(model, features)?;
        let text = encode_instructions(model.duet(), tokenizer, instructions)?;
        Ok(Self::with_text(model, features, text))
    }

    /// The features must be as wide as the model's `image_feat_size`.
    pub(crate) fn check_features(model: Policy<'_>, features: &dyn FeatureSource) -> Result<()> {
        let cfg = model.duet().config();
        if features.dim() != cfg.image_feat_size {
            return Err(AgentError::Config(format!(
                "feature source width {} != the model's image_feat_size {}",
                features.dim(),
                cfg.image_feat_size
            )));
        }
        Ok(())
    }

    /// Over instructions the caller encoded (mode `language` already run); the caller checked the features.
    pub(crate) fn with_text(model: Policy<'a>, features: &'a dyn FeatureSource, text: TextContext) -> Self {
        Self { model, features, text, with_objects: model.duet().config().has_objects() }
    }
}

/// Mode `language` of a batch: tokenised, cut to the model's `max_position_embeddings`, encoded once per episode
/// (DUET shares `txt_embeds` across a rollout's steps).
pub fn encode_instructions(
    model: &GlocalTextPathNavCMT,
    tokenizer: &BertTokenizer,
    instructions: &[&str],
) -> Result<TextContext> {
    let (ids, masks) = tokenizer.encode_batch(instructions)?;
    let max = model.config().max_position_embeddings;
    let (ids, masks) =
        if ids.dim(1)? > max { (ids.narrow(1, 0, max)?, masks.narrow(1, 0, max)?) } else { (ids, masks) };
    Ok(model.forward_language(&ids, &masks)?)
}

impl Navigator for ModelNavigator<'_> {
    fn panorama(&mut self, _t: usize, observations: &[StepObservation]) -> Result<PanoramaStep> {
        let (inputs, object_ids) = panorama_inputs(self.features, observations, self.with_objects)?;
        let out = self.model.duet().forward_panorama(&inputs)?;
        let view_lens = inputs.view_lens.to_vec1::<i64>()?.into_iter().map(|n| n as usize).collect();
        let obj_lens = object_ids.iter().map(Vec::len).collect();
        Ok(PanoramaStep {
            panorama: StepPanorama { embeds: host_f32(&out.pano_embeds)?, view_lens, obj_lens },
            object_ids,
        })
    }

    fn navigation(&mut self, _t: usize, inputs: &PolicyInputs) -> Result<NavigationStep> {
        let nav_inputs = navigation_inputs(inputs, self.with_objects)?;
        let (nav, gamma) = match self.model {
            Policy::Duet(m) => (m.forward_navigation(&self.text, &nav_inputs)?, None),
            Policy::Sali(s) => {
                let out = s.forward_navigation(&self.text, &nav_inputs, imagination_inputs(inputs)?.as_ref())?;
                let gamma = out.gamma.as_ref().map(|g| g.to_vec1::<f32>()).transpose()?;
                (out.navigation, gamma)
            }
        };
        let probs = candle_nn::ops::softmax_last_dim(&nav.fused_logits)?;
        Ok(NavigationStep {
            fused_logits: host_f32(&nav.fused_logits)?,
            fused_probs: host_f32(&probs)?,
            obj_logits: nav.obj_logits.as_ref().map(host_f32).transpose()?,
            gamma,
        })
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use sali_graph::{Candidate, Observation};

    use super::*;
    use crate::features::ViewpointFeatures;
    use crate::rollout::CandidateView;

    /// View `ix`'s feature is `[ix, ix]`; one object.
    struct Indexed;

    impl FeatureSource for Indexed {
        fn dim(&self) -> usize {
            2
        }
        fn features(&self, _: &str, _: &str) -> Result<Arc<ViewpointFeatures>> {
            let views = (0..NUM_VIEWS).flat_map(|ix| [ix as f32; 2]).collect();
            let objects = vec![crate::features::ObjectFeature {
                obj_id: "7".into(),
                feature: vec![-1.0, -1.0],
                heading: 0.5,
                elevation: 0.0,
                box_fts: [0.1, 0.2, 0.02],
            }];
            Ok(Arc::new(ViewpointFeatures { dim: 2, views, objects }))
        }
    }

    fn obs(views: &[usize]) -> StepObservation {
        let candidates = (0..views.len())
            .map(|k| Candidate { viewpoint_id: format!("c{k}"), position_in_world: [k as f64 + 1.0, 0.0, 0.0] })
            .collect();
        StepObservation {
            scan: "s".into(),
            view_index: 13,
            observation: Observation {
                viewpoint: "here".into(),
                position_in_world: [0.0; 3],
                heading: 0.0,
                elevation: 0.0,
                candidates,
            },
            candidate_views: views
                .iter()
                .map(|&v| CandidateView { view_index: v, heading: 1.0 + v as f64, elevation: 0.1 })
                .collect(),
        }
    }

    #[test]
    fn candidates_come_first_then_unused_views_then_objects() {
        // Two candidates share view 14: its feature appears twice, and view_lens = 3 + 36 - 2 = 37.
        let batch = [obs(&[14, 3, 14]), obs(&[5])];
        let (inp, ids) = panorama_inputs(&Indexed, &batch, true).expect("inputs");
        assert_eq!(inp.view_lens.to_vec1::<i64>().expect("lens"), [37, 36]);
        assert_eq!(inp.obj_lens.as_ref().expect("objects").to_vec1::<i64>().expect("lens"), [1, 1]);
        assert_eq!(ids, [vec!["7".to_string()], vec!["7".to_string()]]);
        let fts = inp.view_img_fts.to_vec3::<f32>().expect("fts");
        let order: Vec<f32> = fts[0].iter().map(|r| r[0]).collect();
        let rest: Vec<f32> = (0..36).filter(|ix| ![3, 14].contains(ix)).map(|ix| ix as f32).collect();
        assert_eq!(order[..3], [14.0, 3.0, 14.0]);
        assert_eq!(order[3..37], rest[..]);
        // Sample 1 is padded to 37 view rows with zeros.
        assert_eq!(fts[1][36], [0.0, 0.0]);
        let nav = inp.nav_types.to_vec2::<i64>().expect("nav");
        assert_eq!(&nav[0][..4], [1, 1, 1, 0]);
        assert_eq!(nav[0][37], 2);
        assert_eq!(nav[1][36], 2);
        assert_eq!(nav[1][37], 0);
        // Angles relative to view 13 (heading 30°, elevation 0): the candidate's own angle, then the view's.
        let loc = inp.loc_fts.to_vec3::<f32>().expect("loc");
        let base = 30f64.to_radians();
        assert!((loc[0][0][0] - ((15.0 - base) as f32).sin()).abs() < 1e-6);
        assert!((loc[0][0][2] - 0.1f32.sin()).abs() < 1e-6);
        assert_eq!(loc[0][0][4..], [1.0, 1.0, 1.0]);
        let (h0, e0) = view_angles(0);
        assert!((loc[0][3][1] - ((h0 - base) as f32).cos()).abs() < 1e-6);
        assert!((loc[0][3][2] - (e0 as f32).sin()).abs() < 1e-6);
        assert_eq!(loc[0][37][4..], [0.1, 0.2, 0.02]);
    }

    #[test]
    fn short_or_wide_features_are_refused() {
        struct Wrong;
        impl FeatureSource for Wrong {
            fn dim(&self) -> usize {
                2
            }
            fn features(&self, _: &str, _: &str) -> Result<Arc<ViewpointFeatures>> {
                Ok(Arc::new(ViewpointFeatures { dim: 3, views: vec![0.0; 36 * 3], objects: Vec::new() }))
            }
        }
        let err = panorama_inputs(&Wrong, &[obs(&[1])], false).expect_err("wrong width");
        assert!(matches!(err, AgentError::FeatureShape { expected: 2, got: 3, .. }), "{err}");
        let mut bad = obs(&[1]);
        bad.candidate_views.clear();
        assert!(matches!(panorama_inputs(&Indexed, &[bad], false), Err(AgentError::Config(_))));
    }
}

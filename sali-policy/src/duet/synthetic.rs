//! Seeded synthetic inputs of DUET's shapes, for benchmarks and smoke runs (values are random, layout real).

use candle_core::{Device, Tensor};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::config::Config;
use crate::error::Result;
use crate::model::NavigationInputs;
use crate::panorama::PanoramaInputs;

/// Sizes of one synthetic step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StepShape {
    /// Instruction tokens (incl. `[CLS]`/`[SEP]`).
    pub txt_len: usize,
    /// Panorama views (36 for R2R).
    pub views: usize,
    /// Navigable candidates among the views.
    pub candidates: usize,
    /// Global map tokens (stop + nodes).
    pub gmap_len: usize,
}

impl Default for StepShape {
    /// The benchmark: 20 tokens, 36 views, 8 global and 37 local tokens.
    fn default() -> Self {
        Self { txt_len: 20, views: 36, candidates: 4, gmap_len: 8 }
    }
}

/// Language, panorama and navigation inputs of one step, batch 1.
#[derive(Debug, Clone)]
pub struct SyntheticStep {
    /// `[1, Lt]` i64.
    pub txt_ids: Tensor,
    /// `[1, Lt]` u8.
    pub txt_masks: Tensor,
    /// Mode `panorama` inputs.
    pub panorama: PanoramaInputs,
    /// Mode `navigation` inputs (`vp_img_embeds` random, not from the panorama).
    pub navigation: NavigationInputs,
}

fn uniform(rng: &mut ChaCha8Rng, shape: &[usize], scale: f32, dev: &Device) -> Result<Tensor> {
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n).map(|_| (rng.random::<f32>() * 2.0 - 1.0) * scale).collect();
    Ok(Tensor::from_vec(v, shape, dev)?)
}

/// Build a seeded step of the given shape for `cfg`.
pub fn synthetic_step(cfg: &Config, shape: StepShape, seed: u64, dev: &Device) -> Result<SyntheticStep> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (d, lt, lp, lg) = (cfg.hidden_size, shape.txt_len, shape.views, shape.gmap_len);
    let lv = lp + 1;
    let nc = shape.candidates.min(lp).min(lg.saturating_sub(2));
    let mut ids: Vec<i64> = (0..lt).map(|_| rng.random_range(1000..cfg.vocab_size.max(1001) as i64)).collect();
    ids[0] = 101;
    ids[lt - 1] = 102;
    let ids: Vec<i64> = ids.into_iter().map(|i| i.min(cfg.vocab_size as i64 - 1)).collect();
    let nav_types: Vec<i64> = (0..lp).map(|j| i64::from(j < nc)).collect();
    let loc = 7;
    let panorama = PanoramaInputs {
        view_img_fts: uniform(&mut rng, &[1, lp, cfg.image_feat_size], 1.0, dev)?,
        obj_img_fts: None,
        loc_fts: uniform(&mut rng, &[1, lp, loc], 1.0, dev)?,
        nav_types: Tensor::from_vec(nav_types, (1, lp), dev)?,
        view_lens: Tensor::new(&[lp as i64], dev)?,
        obj_lens: None,
    };
    // gmap: [stop, current (visited), candidates.., other unvisited..].
    let mut dists = vec![0f32; lg * lg];
    for i in 1..lg {
        for j in 1..lg {
            if i != j {
                dists[i * lg + j] = 1.0 + (i + j) as f32 * 0.7;
            }
        }
    }
    let visited: Vec<u8> = (0..lg).map(|k| u8::from(k == 1)).collect();
    let steps: Vec<i64> = (0..lg).map(|k| i64::from(k == 1)).collect();
    let mut cand: Vec<i64> = vec![-1];
    cand.extend((0..nc).map(|j| (j + 2) as i64));
    let nav_masks: Vec<u8> = (0..lv).map(|j| u8::from(j <= nc)).collect();
    let navigation = NavigationInputs {
        gmap_img_embeds: uniform(&mut rng, &[1, lg, d], 1.0, dev)?,
        gmap_step_ids: Tensor::from_vec(steps, (1, lg), dev)?,
        gmap_pos_fts: uniform(&mut rng, &[1, lg, 7], 1.0, dev)?,
        gmap_masks: Tensor::ones((1, lg), candle_core::DType::U8, dev)?,
        gmap_pair_dists: Tensor::from_vec(dists, (1, lg, lg), dev)?,
        gmap_visited_masks: Tensor::from_vec(visited, (1, lg), dev)?,
        vp_img_embeds: uniform(&mut rng, &[1, lv, d], 1.0, dev)?,
        vp_pos_fts: uniform(&mut rng, &[1, lv, 14], 1.0, dev)?,
        vp_masks: Tensor::ones((1, lv), candle_core::DType::U8, dev)?,
        vp_nav_masks: Tensor::from_vec(nav_masks, (1, lv), dev)?,
        vp_obj_masks: None,
        vp_cand_gmap_idx: Tensor::from_vec(cand, (1, nc + 1), dev)?,
    };
    Ok(SyntheticStep {
        txt_ids: Tensor::from_vec(ids, (1, lt), dev)?,
        txt_masks: Tensor::ones((1, lt), candle_core::DType::U8, dev)?,
        panorama,
        navigation,
    })
}

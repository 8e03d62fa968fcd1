//! `GlocalTextPathNavCMT`: DUET's policy network with its three modes (language, panorama, navigation).
//!
//! Reference: `vilmodel.py` `GlocalTextPathNavCMT` (VLN-DUET @ 93e8b23,
//! <https://github.com/cshizhe/VLN-DUET/blob/93e8b23/map_nav_src/models/vilmodel.py>).

use candle_core::{D, DType, Device, Tensor};

use crate::config::Config;
use crate::cross::{GlobalMapEncoder, LocalVpEncoder};
use crate::error::{Result, input_err};
use crate::fusion::{FusedLogitTensors, FusionMasks, duet_fusion, duet_fusion_tensors};
use crate::language::{BertEmbeddings, LanguageEncoder, ids_u32};
use crate::nn::{ClsPrediction, KeyValue, extend_neg_masks};
use crate::panorama::{ImageEmbeddings, PanoramaInputs, PanoramaOutputs, check_finite, dims3};
use crate::weights::{Backend, Vb, Weights};

/// Mode `language` output plus the per-episode cache of text keys/values of all cross-attention layers.
#[derive(Debug, Clone)]
pub struct TextContext {
    /// `[B, Lt, D]`.
    pub txt_embeds: Tensor,
    /// `[B, Lt]` u8.
    pub txt_masks: Tensor,
    txt_mask_ext: Tensor,
    global_kv: Vec<KeyValue>,
    local_kv: Vec<KeyValue>,
}

impl TextContext {
    /// Batch size.
    pub fn batch(&self) -> usize {
        self.txt_embeds.dims()[0]
    }
}

/// Inputs of mode `navigation`, with DUET's names (`_nav_gmap_variable`, `_nav_vp_variable`).
#[derive(Debug, Clone)]
pub struct NavigationInputs {
    /// `[B, Lg, D]` f32: zeros for stop, then node embeddings.
    pub gmap_img_embeds: Tensor,
    /// `[B, Lg]` i64: last step (1-based) a node was current, else 0.
    pub gmap_step_ids: Tensor,
    /// `[B, Lg, 7]` f32.
    pub gmap_pos_fts: Tensor,
    /// `[B, Lg]` u8 valid slots.
    pub gmap_masks: Tensor,
    /// `[B, Lg, Lg]` f32 graph distances in metres (row/col 0 and padding 0).
    pub gmap_pair_dists: Tensor,
    /// `[B, Lg]` u8 visited nodes.
    pub gmap_visited_masks: Tensor,
    /// `[B, Lv, D]` f32: zeros (stop) then `pano_embeds`.
    pub vp_img_embeds: Tensor,
    /// `[B, Lv, 14]` f32.
    pub vp_pos_fts: Tensor,
    /// `[B, Lv]` u8 valid slots.
    pub vp_masks: Tensor,
    /// `[B, Lv]` u8 stop + navigable candidates.
    pub vp_nav_masks: Tensor,
    /// `[B, Lv]` u8 object slots (REVERIE), `None` for R2R.
    pub vp_obj_masks: Option<Tensor>,
    /// `[B, Nc]` i64 gmap index of local slot j (DUET matches `vp_cand_vpids` to `gmap_vpids`):
    /// -1 = stop slot, -2 = padding.
    pub vp_cand_gmap_idx: Tensor,
}

/// Outputs of mode `navigation`.
#[derive(Debug, Clone)]
pub struct NavigationOutputs {
    /// `[B, Lg, D]`.
    pub gmap_embeds: Tensor,
    /// `[B, Lv, D]`.
    pub vp_embeds: Tensor,
    /// `[B, 1]` the global/local fusion weight w.
    pub fuse_weights: Tensor,
    /// `[B, Lg]`.
    pub global_logits: Tensor,
    /// `[B, Lv]`.
    pub local_logits: Tensor,
    /// `[B, Lg]` action logits (0 = stop).
    pub fused_logits: Tensor,
    /// `[B, Lv]` REVERIE object logits, -inf outside object slots.
    pub obj_logits: Option<Tensor>,
}

/// Checked host copies of the navigation masks (bool semantics).
#[derive(Debug, Clone)]
pub(crate) struct HostMasks {
    pub gmap_masks: Vec<Vec<bool>>,
    pub gmap_visited: Vec<Vec<bool>>,
    pub vp_nav: Vec<Vec<bool>>,
    pub cand_idx: Vec<Vec<i64>>,
}

/// DUET's `GlocalTextPathNavCMT`. Fields mirror the checkpoint's top-level key prefixes.
#[derive(Debug, Clone)]
pub struct GlocalTextPathNavCMT {
    embeddings: BertEmbeddings,
    lang_encoder: LanguageEncoder,
    img_embeddings: ImageEmbeddings,
    local_encoder: LocalVpEncoder,
    global_encoder: GlobalMapEncoder,
    global_sap_head: ClsPrediction,
    local_sap_head: ClsPrediction,
    sap_fuse_linear: Option<ClsPrediction>,
    og_head: Option<ClsPrediction>,
    cfg: Config,
    backend: Backend,
}

impl GlocalTextPathNavCMT {
    /// Build from weights under DUET's key names.
    pub fn load(vb: Vb, cfg: &Config) -> Result<Self> {
        cfg.validate()?;
        let (d, eps) = (cfg.hidden_size, cfg.layer_norm_eps);
        Ok(Self {
            embeddings: BertEmbeddings::load(vb.pp("embeddings"), cfg)?,
            lang_encoder: LanguageEncoder::load(vb.pp("lang_encoder"), cfg)?,
            img_embeddings: ImageEmbeddings::load(vb.pp("img_embeddings"), cfg)?,
            local_encoder: LocalVpEncoder::load(vb.pp("local_encoder"), cfg)?,
            global_encoder: GlobalMapEncoder::load(vb.pp("global_encoder"), cfg)?,
            global_sap_head: ClsPrediction::load(vb.pp("global_sap_head"), d, d, eps)?,
            local_sap_head: ClsPrediction::load(vb.pp("local_sap_head"), d, d, eps)?,
            sap_fuse_linear: if cfg.glocal_fuse {
                Some(ClsPrediction::load(vb.pp("sap_fuse_linear"), d, 2 * d, eps)?)
            } else {
                None
            },
            og_head: if cfg.has_objects() { Some(ClsPrediction::load(vb.pp("og_head"), d, d, eps)?) } else { None },
            cfg: cfg.clone(),
            backend: vb.backend(),
        })
    }

    /// Load a safetensors file (mmap) and insist that every key in it is used.
    pub fn from_safetensors(path: &std::path::Path, cfg: &Config, device: &Device) -> Result<Self> {
        let weights = Weights::from_safetensors(path, device)?;
        let model = Self::load(weights.root(), cfg)?;
        weights.ensure_all_used()?;
        Ok(model)
    }

    /// The configuration the model was built with.
    pub fn config(&self) -> &Config {
        &self.cfg
    }

    /// Mode `language`: `txt_ids [B, Lt]` (i64/u32), `txt_masks [B, Lt]` u8. Also caches the text
    /// keys/values of the 2 x num_x_layers cross-attention layers.
    pub fn forward_language(&self, txt_ids: &Tensor, txt_masks: &Tensor) -> Result<TextContext> {
        let (b, lt) = txt_ids
            .dims2()
            .map_err(|_| input_err("txt_ids", format!("expected [B, Lt], found {:?}", txt_ids.dims())))?;
        if txt_masks.dims() != [b, lt] {
            return Err(input_err("txt_masks", format!("shape {:?}, expected [{b}, {lt}]", txt_masks.dims())));
        }
        if lt > self.embeddings.max_positions() {
            return Err(input_err(
                "txt_ids",
                format!("{lt} tokens > max_position_embeddings {}", self.embeddings.max_positions()),
            ));
        }
        let ids = txt_ids.to_dtype(DType::I64)?.flatten_all()?.to_vec1::<i64>()?;
        let vocab = self.embeddings.vocab_size() as i64;
        if let Some(bad) = ids.iter().find(|&&i| i < 0 || i >= vocab) {
            return Err(input_err("txt_ids", format!("token id {bad} outside 0..{vocab}")));
        }
        let txt_masks = txt_masks.to_dtype(DType::U8)?;
        let x = self.embeddings.forward(&ids_u32(txt_ids)?)?;
        let txt_embeds = self.lang_encoder.forward(&x, &txt_masks)?;
        Ok(TextContext {
            txt_mask_ext: extend_neg_masks(&txt_masks)?,
            global_kv: self.global_encoder.encoder().text_key_values(&txt_embeds)?,
            local_kv: self.local_encoder.encoder().text_key_values(&txt_embeds)?,
            txt_embeds,
            txt_masks,
        })
    }

    /// Mode `panorama`.
    pub fn forward_panorama(&self, inp: &PanoramaInputs) -> Result<PanoramaOutputs> {
        if inp.obj_img_fts.is_some() && !self.cfg.has_objects() {
            return Err(input_err("obj_img_fts", "objects given to a model without obj_feat_size"));
        }
        let pano_type = self.embeddings.token_type(1)?;
        self.img_embeddings.forward(inp, &pano_type)
    }

    /// How the model computes (from how its weights were loaded).
    pub fn backend(&self) -> Backend {
        self.backend
    }

    /// Mode `navigation`: both branches, the heads and DUET's dynamic fusion. Under [`Backend::Autograd`]
    /// this is [`Self::forward_navigation_tensors`] (outputs in the autograd graph); otherwise the fusion runs
    /// on the host in DUET's loop order.
    pub fn forward_navigation(&self, text: &TextContext, inp: &NavigationInputs) -> Result<NavigationOutputs> {
        if self.backend == Backend::Autograd {
            return self.forward_navigation_tensors(text, inp);
        }
        let host = self.check_navigation(text, inp)?;
        let tokens = self.global_tokens(inp)?;
        let visn_mask = self.global_encoder.visn_mask(&inp.gmap_masks, &inp.gmap_pair_dists)?;
        let gmap_embeds = self.encode_global(text, &tokens, &visn_mask)?;
        let vp_embeds = self.encode_local(text, inp)?;
        let global_scores = self.global_scores(&gmap_embeds)?;
        self.finish(&host, gmap_embeds, vp_embeds, global_scores, inp)
    }

    /// Mode `navigation` with every output a tensor of the autograd graph: the training form (DUET's
    /// rollout keeps the graph; the IL loss back-propagates through it). The encoders are the ones
    /// [`Self::forward_navigation`] runs; the heads, masking and fusion are differentiable tensor ops
    /// (the fusion module's `duet_fusion_tensors`) instead of the host loop.
    pub fn forward_navigation_tensors(&self, text: &TextContext, inp: &NavigationInputs) -> Result<NavigationOutputs> {
        let host = self.check_navigation(text, inp)?;
        let tokens = self.global_tokens(inp)?;
        let visn_mask = self.global_encoder.visn_mask(&inp.gmap_masks, &inp.gmap_pair_dists)?;
        let gmap_embeds = self.encode_global(text, &tokens, &visn_mask)?;
        let vp_embeds = self.encode_local(text, inp)?;
        let global_scores = self.global_sap_head.forward(&gmap_embeds)?;
        self.finish_tensors(&host, gmap_embeds, vp_embeds, &global_scores, inp)
    }

    /// Raw `global_sap_head` scores `[B, Lg]` as a tensor (the autograd form of [`Self::global_scores`]).
    pub(crate) fn global_score_tensor(&self, gmap_embeds: &Tensor) -> Result<Tensor> {
        self.global_sap_head.forward(gmap_embeds)
    }

    /// The differentiable tail of [`Self::forward_navigation_tensors`] given the (possibly SALI-adjusted) global
    /// scores `[B, Lg]`: fusion weight, local head, masking and fusion as tensor ops.
    pub(crate) fn finish_tensors(
        &self,
        host: &HostMasks,
        gmap_embeds: Tensor,
        vp_embeds: Tensor,
        global_scores: &Tensor,
        inp: &NavigationInputs,
    ) -> Result<NavigationOutputs> {
        let fuse_weights = crate::pretrain::fuse_weights(self.sap_fuse_linear.as_ref(), &gmap_embeds, &vp_embeds)?;
        let local_scores = self.local_sap_head.forward(&vp_embeds)?;
        let masks: Vec<FusionMasks> = (0..host.gmap_masks.len())
            .map(|i| FusionMasks {
                gmap_masks: &host.gmap_masks[i],
                gmap_visited_masks: &host.gmap_visited[i],
                vp_nav_masks: &host.vp_nav[i],
                vp_cand_gmap_idx: &host.cand_idx[i],
            })
            .collect();
        let FusedLogitTensors { global_logits, local_logits, fused_logits } =
            duet_fusion_tensors(global_scores, &local_scores, &fuse_weights, &masks)?;
        let obj_logits = match (&self.og_head, &inp.vp_obj_masks) {
            (Some(head), Some(masks)) => {
                let scores = head.forward(&vp_embeds)?;
                let neg_inf = Tensor::full(f32::NEG_INFINITY, scores.dims(), scores.device())?;
                Some(masks.to_dtype(DType::U8)?.where_cond(&scores, &neg_inf)?)
            }
            _ => None,
        };
        Ok(NavigationOutputs {
            gmap_embeds,
            vp_embeds,
            fuse_weights,
            global_logits,
            local_logits,
            fused_logits,
            obj_logits,
        })
    }

    /// Validate navigation inputs and copy the masks to the host.
    pub(crate) fn check_navigation(&self, text: &TextContext, inp: &NavigationInputs) -> Result<HostMasks> {
        let d = self.cfg.hidden_size;
        let (b, lg, dg) = dims3("gmap_img_embeds", &inp.gmap_img_embeds)?;
        let (bv, lv, dv) = dims3("vp_img_embeds", &inp.vp_img_embeds)?;
        if dg != d || dv != d || bv != b {
            return Err(input_err(
                "vp_img_embeds",
                format!(
                    "gmap {:?} / vp {:?}: width must be {d}, batch equal",
                    inp.gmap_img_embeds.dims(),
                    inp.vp_img_embeds.dims()
                ),
            ));
        }
        if text.batch() != b {
            return Err(input_err("txt_embeds", format!("text batch {} != navigation batch {b}", text.batch())));
        }
        let pos = self.cfg.angle_feat_size + 3;
        let expect = |name: &str, t: &Tensor, shape: &[usize]| -> Result<()> {
            if t.dims() != shape {
                return Err(input_err(name, format!("shape {:?}, expected {shape:?}", t.dims())));
            }
            Ok(())
        };
        expect("gmap_step_ids", &inp.gmap_step_ids, &[b, lg])?;
        expect("gmap_pos_fts", &inp.gmap_pos_fts, &[b, lg, pos])?;
        expect("gmap_masks", &inp.gmap_masks, &[b, lg])?;
        expect("gmap_pair_dists", &inp.gmap_pair_dists, &[b, lg, lg])?;
        expect("gmap_visited_masks", &inp.gmap_visited_masks, &[b, lg])?;
        expect("vp_pos_fts", &inp.vp_pos_fts, &[b, lv, 2 * pos])?;
        expect("vp_masks", &inp.vp_masks, &[b, lv])?;
        expect("vp_nav_masks", &inp.vp_nav_masks, &[b, lv])?;
        match (&inp.vp_obj_masks, self.og_head.is_some()) {
            (Some(m), true) => expect("vp_obj_masks", m, &[b, lv])?,
            (None, false) => {}
            (Some(_), false) => return Err(input_err("vp_obj_masks", "given to a model without og_head")),
            (None, true) => return Err(input_err("vp_obj_masks", "required by a model with og_head")),
        }
        let (bc, nc) = inp.vp_cand_gmap_idx.dims2().map_err(|_| {
            input_err("vp_cand_gmap_idx", format!("expected [B, Nc], found {:?}", inp.vp_cand_gmap_idx.dims()))
        })?;
        if bc != b || nc > lv {
            return Err(input_err(
                "vp_cand_gmap_idx",
                format!("shape {:?}, expected [{b}, <= {lv}]", inp.vp_cand_gmap_idx.dims()),
            ));
        }
        for (name, t) in [
            ("gmap_img_embeds", &inp.gmap_img_embeds),
            ("gmap_pos_fts", &inp.gmap_pos_fts),
            ("gmap_pair_dists", &inp.gmap_pair_dists),
            ("vp_img_embeds", &inp.vp_img_embeds),
            ("vp_pos_fts", &inp.vp_pos_fts),
        ] {
            check_finite(name, t)?;
        }
        let steps = inp.gmap_step_ids.to_dtype(DType::I64)?.flatten_all()?.to_vec1::<i64>()?;
        let max = self.global_encoder.node_embedding().max_steps() as i64;
        if let Some(s) = steps.iter().find(|&&s| s < 0 || s >= max) {
            return Err(input_err("gmap_step_ids", format!("step id {s} outside 0..{max} (max_action_steps)")));
        }
        Ok(HostMasks {
            gmap_masks: bool_rows(&inp.gmap_masks)?,
            gmap_visited: bool_rows(&inp.gmap_visited_masks)?,
            vp_nav: bool_rows(&inp.vp_nav_masks)?,
            cand_idx: inp.vp_cand_gmap_idx.to_dtype(DType::I64)?.to_vec2::<i64>()?,
        })
    }

    /// Real-node tokens before the global cross-modal layers.
    pub(crate) fn global_tokens(&self, inp: &NavigationInputs) -> Result<Tensor> {
        self.global_encoder.node_embedding().forward(&inp.gmap_img_embeds, &inp.gmap_step_ids, &inp.gmap_pos_fts)
    }

    pub(crate) fn global_encoder(&self) -> &GlobalMapEncoder {
        &self.global_encoder
    }

    /// The global cross-modal layers over any token set (real, or real + imagined).
    pub(crate) fn encode_global(&self, text: &TextContext, tokens: &Tensor, visn_mask: &Tensor) -> Result<Tensor> {
        self.global_encoder.encoder().forward(tokens, &text.global_kv, &text.txt_mask_ext, visn_mask)
    }

    pub(crate) fn encode_local(&self, text: &TextContext, inp: &NavigationInputs) -> Result<Tensor> {
        self.local_encoder.forward(
            &inp.vp_img_embeds,
            &inp.vp_pos_fts,
            &inp.vp_masks,
            &text.local_kv,
            &text.txt_mask_ext,
        )
    }

    /// Raw `global_sap_head` scores, host rows `[B][Lg]`.
    pub(crate) fn global_scores(&self, gmap_embeds: &Tensor) -> Result<Vec<Vec<f32>>> {
        Ok(self.global_sap_head.forward(gmap_embeds)?.to_vec2::<f32>()?)
    }

    /// Fusion weight, heads, masking and fusion, given the (possibly SALI-adjusted) global scores.
    pub(crate) fn finish(
        &self,
        host: &HostMasks,
        gmap_embeds: Tensor,
        vp_embeds: Tensor,
        global_scores: Vec<Vec<f32>>,
        inp: &NavigationInputs,
    ) -> Result<NavigationOutputs> {
        let device = gmap_embeds.device().clone();
        let b = global_scores.len();
        let weights: Vec<f32> = match &self.sap_fuse_linear {
            // Order as DUET: global stop token first, then local stop token.
            Some(head) => {
                let g0 = gmap_embeds.narrow(1, 0, 1)?.squeeze(1)?;
                let v0 = vp_embeds.narrow(1, 0, 1)?.squeeze(1)?;
                let x = Tensor::cat(&[&g0, &v0], D::Minus1)?;
                candle_nn::ops::sigmoid(&head.forward(&x)?)?.to_vec1::<f32>()?
            }
            None => vec![0.5; b],
        };
        let local_scores = self.local_sap_head.forward(&vp_embeds)?.to_vec2::<f32>()?;
        let (mut gl, mut ll, mut fl) = (vec![], vec![], vec![]);
        for i in 0..b {
            let out = duet_fusion(
                &global_scores[i],
                &local_scores[i],
                weights[i],
                FusionMasks {
                    gmap_masks: &host.gmap_masks[i],
                    gmap_visited_masks: &host.gmap_visited[i],
                    vp_nav_masks: &host.vp_nav[i],
                    vp_cand_gmap_idx: &host.cand_idx[i],
                },
            )?;
            gl.push(out.global_logits);
            ll.push(out.local_logits);
            fl.push(out.fused_logits);
        }
        let obj_logits = match (&self.og_head, &inp.vp_obj_masks) {
            (Some(head), Some(masks)) => {
                let scores = head.forward(&vp_embeds)?;
                let neg_inf = Tensor::full(f32::NEG_INFINITY, scores.dims(), &device)?;
                Some(masks.to_dtype(DType::U8)?.where_cond(&scores, &neg_inf)?)
            }
            _ => None,
        };
        Ok(NavigationOutputs {
            fuse_weights: Tensor::from_vec(weights, (b, 1), &device)?,
            global_logits: rows_tensor(gl, &device)?,
            local_logits: rows_tensor(ll, &device)?,
            fused_logits: rows_tensor(fl, &device)?,
            gmap_embeds,
            vp_embeds,
            obj_logits,
        })
    }
}

fn bool_rows(t: &Tensor) -> Result<Vec<Vec<bool>>> {
    Ok(t.to_dtype(DType::U8)?.to_vec2::<u8>()?.into_iter().map(|r| r.into_iter().map(|v| v != 0).collect()).collect())
}

fn rows_tensor(rows: Vec<Vec<f32>>, device: &Device) -> Result<Tensor> {
    let b = rows.len();
    let l = rows.first().map_or(0, Vec::len);
    let flat: Vec<f32> = rows.into_iter().flatten().collect();
    Ok(Tensor::from_vec(flat, (b, l), device)?)
}

//! DUET pre-training: `GlocalTextPathCMTPreTraining` (the encoders under `bert.*` and one head per task) and
//! the losses of MLM, MRC, SAP and OG exactly as DUET computes them, plus the cross-entropy of imitation.
//!
//! Reference: `pretrain_src/model/pretrain_cmt.py` and `pretrain_src/model/vilmodel.py` (VLN-DUET @ 93e8b23).
//! Every task returns DUET's unreduced loss vector and its mean (the training-step loss). Loops, optimisers
//! and data sampling are not here. Build the model from [`Weights::trainable_from_safetensors`] (or
//! [`Weights::from_vars`]) to get gradients; with inference weights the same code runs without them.
//!
//! [`Weights::trainable_from_safetensors`]: crate::Weights::trainable_from_safetensors
//! [`Weights::from_vars`]: crate::Weights::from_vars

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use candle_core::{D, DType, Tensor};

use crate::config::Config;
use crate::cross::{GlobalMapEncoder, LocalVpEncoder};
use crate::duet::reference::TensorFile;
use crate::error::{PolicyError, Result, input_err};
use crate::fusion::{FusionMasks, duet_fusion_tensors};
use crate::language::{BertEmbeddings, LanguageEncoder, ids_u32};
use crate::nn::{ClsPrediction, LayerNorm, Linear, extend_neg_masks, log_softmax};
use crate::panorama::{ImageEmbeddings, PanoramaInputs, length_mask};
use crate::weights::Vb;

/// A pre-training task of DUET (`pretrain_tasks`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Task {
    /// Masked language modelling.
    Mlm,
    /// Masked region classification (soft labels, KL).
    Mrc,
    /// Single-step action prediction (global, local and fused logits).
    Sap,
    /// Object grounding (REVERIE).
    Og,
}

impl Task {
    /// DUET's task name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Mlm => "mlm",
            Self::Mrc => "mrc",
            Self::Sap => "sap",
            Self::Og => "og",
        }
    }

    /// Parse DUET's task name.
    pub fn from_name(name: &str) -> Result<Self> {
        match name {
            "mlm" => Ok(Self::Mlm),
            "mrc" => Ok(Self::Mrc),
            "sap" => Ok(Self::Sap),
            "og" => Ok(Self::Og),
            other => Err(PolicyError::Config(format!("unknown pre-training task {other:?}"))),
        }
    }
}

/// The supervision of one batch (what DUET's task collate functions add to the common inputs).
#[derive(Debug, Clone)]
pub enum TaskLabels {
    /// `txt_labels [B][Lt]`: the original id at masked positions, -1 elsewhere.
    Mlm {
        /// Per sample and token.
        txt_labels: Vec<Vec<i64>>,
    },
    /// Masked views (and objects) of the last panorama, with their soft targets.
    Mrc {
        /// `[B][views of last step]` (padded).
        vp_view_mrc_masks: Vec<Vec<bool>>,
        /// `[B, views, C]` target distributions.
        vp_view_probs: Tensor,
        /// `[B][objects of last step]` (REVERIE).
        vp_obj_mrc_masks: Option<Vec<Vec<bool>>>,
        /// `[B, objects, C]` (REVERIE).
        vp_obj_probs: Option<Tensor>,
    },
    /// Gmap index and 1 + candidate index of the action (0 = stop, -100 = none).
    Sap {
        /// `[B]`.
        global_act_labels: Vec<i64>,
        /// `[B]`.
        local_act_labels: Vec<i64>,
    },
    /// Index of the target among the last panorama's objects (-100 = absent).
    Og {
        /// `[B]`.
        obj_labels: Vec<i64>,
    },
}

impl TaskLabels {
    /// The task these labels supervise.
    pub fn task(&self) -> Task {
        match self {
            Self::Mlm { .. } => Task::Mlm,
            Self::Mrc { .. } => Task::Mrc,
            Self::Sap { .. } => Task::Sap,
            Self::Og { .. } => Task::Og,
        }
    }
}

/// One collated pre-training batch with DUET's names (`data/common.py` / `data/tasks.py` collates).
///
/// `N` panoramas of all samples are stacked (sample 0's steps first); vpid lists are host strings.
#[derive(Debug, Clone)]
pub struct PretrainBatch {
    /// `[B, Lt]` (masked for MLM).
    pub txt_ids: Tensor,
    /// Text lengths.
    pub txt_lens: Vec<usize>,
    /// `[N, Lview, F]`.
    pub traj_view_img_fts: Tensor,
    /// `[N, Lobj, F]` (REVERIE).
    pub traj_obj_img_fts: Option<Tensor>,
    /// `[N, Lp, 7]`.
    pub traj_loc_fts: Tensor,
    /// `[N, Lp]`: 0 view, 1 candidate, 2 object.
    pub traj_nav_types: Tensor,
    /// Panoramas per sample.
    pub traj_step_lens: Vec<usize>,
    /// Views per panorama.
    pub traj_vp_view_lens: Vec<usize>,
    /// Objects per panorama (REVERIE).
    pub traj_vp_obj_lens: Option<Vec<usize>>,
    /// Viewpoint of each panorama, per sample.
    pub traj_vpids: Vec<Vec<String>>,
    /// Candidates of each panorama (in token order), per sample.
    pub traj_cand_vpids: Vec<Vec<Vec<String>>>,
    /// `[None] + visited + unvisited`, per sample.
    pub gmap_vpids: Vec<Vec<Option<String>>>,
    /// Gmap lengths (stop included).
    pub gmap_lens: Vec<usize>,
    /// `[B, Lg]`.
    pub gmap_step_ids: Tensor,
    /// `[B, Lg, 7]`.
    pub gmap_pos_fts: Tensor,
    /// `[B, Lg, Lg]`.
    pub gmap_pair_dists: Tensor,
    /// `[B][Lg]`.
    pub gmap_visited_masks: Vec<Vec<bool>>,
    /// `[B, Lvp, 14]`.
    pub vp_pos_fts: Tensor,
    /// The task's labels.
    pub labels: TaskLabels,
}

fn usizes(t: &Tensor) -> Result<Vec<usize>> {
    Ok(t.to_dtype(DType::I64)?.flatten_all()?.to_vec1::<i64>()?.into_iter().map(|v| v.max(0) as usize).collect())
}

fn i64s(t: &Tensor) -> Result<Vec<i64>> {
    Ok(t.to_dtype(DType::I64)?.flatten_all()?.to_vec1::<i64>()?)
}

fn bool_rows(t: &Tensor) -> Result<Vec<Vec<bool>>> {
    Ok(t.to_dtype(DType::U8)?.to_vec2::<u8>()?.into_iter().map(|r| r.into_iter().map(|v| v != 0).collect()).collect())
}

impl PretrainBatch {
    /// Read a `<run>_batch.safetensors` of `duet-train-small` (tensors plus the `json` metadata with the
    /// vpid lists and the task).
    pub fn load(path: &Path) -> Result<Self> {
        let file = TensorFile::load(path)?;
        let meta = crate::weights::read_safetensors_metadata(path)?;
        let bad = |m: String| PolicyError::Safetensors { path: path.to_path_buf(), message: m };
        let json: serde_json::Value =
            serde_json::from_str(meta.get("json").ok_or_else(|| bad("no `json` metadata".into()))?)
                .map_err(|e| bad(format!("metadata JSON: {e}")))?;
        let field = |name: &str| json.get(name).cloned().ok_or_else(|| bad(format!("metadata has no `{name}`")));
        let parse = |name: &str| -> Result<serde_json::Value> { field(name) };
        let traj_vpids: Vec<Vec<String>> =
            serde_json::from_value(parse("traj_vpids")?).map_err(|e| bad(format!("traj_vpids: {e}")))?;
        let traj_cand_vpids: Vec<Vec<Vec<String>>> =
            serde_json::from_value(parse("traj_cand_vpids")?).map_err(|e| bad(format!("traj_cand_vpids: {e}")))?;
        let gmap_vpids: Vec<Vec<Option<String>>> =
            serde_json::from_value(parse("gmap_vpids")?).map_err(|e| bad(format!("gmap_vpids: {e}")))?;
        let task = Task::from_name(parse("task")?.as_str().unwrap_or_default())?;
        let labels = match task {
            Task::Mlm => {
                TaskLabels::Mlm { txt_labels: file.get("txt_labels")?.to_dtype(DType::I64)?.to_vec2::<i64>()? }
            }
            Task::Mrc => TaskLabels::Mrc {
                vp_view_mrc_masks: bool_rows(file.get("vp_view_mrc_masks")?)?,
                vp_view_probs: file.get("vp_view_probs")?.clone(),
                vp_obj_mrc_masks: file.opt("vp_obj_mrc_masks").map(bool_rows).transpose()?,
                vp_obj_probs: file.opt("vp_obj_probs").cloned(),
            },
            Task::Sap => TaskLabels::Sap {
                global_act_labels: i64s(file.get("global_act_labels")?)?,
                local_act_labels: i64s(file.get("local_act_labels")?)?,
            },
            Task::Og => TaskLabels::Og { obj_labels: i64s(file.get("obj_labels")?)? },
        };
        Ok(Self {
            txt_ids: file.get("txt_ids")?.clone(),
            txt_lens: usizes(file.get("txt_lens")?)?,
            traj_view_img_fts: file.get("traj_view_img_fts")?.clone(),
            traj_obj_img_fts: file.opt("traj_obj_img_fts").cloned(),
            traj_loc_fts: file.get("traj_loc_fts")?.clone(),
            traj_nav_types: file.get("traj_nav_types")?.clone(),
            traj_step_lens: usizes(file.get("traj_step_lens")?)?,
            traj_vp_view_lens: usizes(file.get("traj_vp_view_lens")?)?,
            traj_vp_obj_lens: file.opt("traj_vp_obj_lens").map(usizes).transpose()?,
            traj_vpids,
            traj_cand_vpids,
            gmap_vpids,
            gmap_lens: usizes(file.get("gmap_lens")?)?,
            gmap_step_ids: file.get("gmap_step_ids")?.clone(),
            gmap_pos_fts: file.get("gmap_pos_fts")?.clone(),
            gmap_pair_dists: file.get("gmap_pair_dists")?.clone(),
            gmap_visited_masks: bool_rows(file.get("gmap_visited_masks")?)?,
            vp_pos_fts: file.get("vp_pos_fts")?.clone(),
            labels,
        })
    }

    /// Batch size.
    pub fn batch(&self) -> usize {
        self.traj_step_lens.len()
    }

    /// Row (in the stacked panoramas) of sample `i`'s last panorama.
    fn last_row(&self, i: usize) -> usize {
        self.traj_step_lens[..=i].iter().sum::<usize>() - 1
    }

    fn check(&self) -> Result<()> {
        let b = self.batch();
        let n: usize = self.traj_step_lens.iter().sum();
        let lists = [self.txt_lens.len(), self.traj_vpids.len(), self.traj_cand_vpids.len(), self.gmap_vpids.len()];
        if lists.iter().any(|&l| l != b) || self.gmap_lens.len() != b || self.traj_vp_view_lens.len() != n {
            return Err(input_err(
                "traj_step_lens",
                format!("batch {b} / {n} panoramas disagree with the other inputs"),
            ));
        }
        for i in 0..b {
            let steps = self.traj_step_lens[i];
            if steps == 0 || self.traj_vpids[i].len() != steps || self.traj_cand_vpids[i].len() != steps {
                return Err(input_err("traj_vpids", format!("sample {i}: {steps} steps, vpid lists disagree")));
            }
        }
        Ok(())
    }
}

/// What a task returns: DUET's unreduced loss vector, its mean, and the named logits and activations
/// (names as in the `duet-train-small` out files).
#[derive(Debug, Clone)]
pub struct TaskOutput {
    /// `[U]` per unit (masked token, masked view/object, sample).
    pub losses: Tensor,
    /// `losses.mean()`: the training-step loss.
    pub loss: Tensor,
    /// Logits and intermediate activations by name.
    pub tensors: BTreeMap<String, Tensor>,
}

/// `mlm_head.predictions`: transform (dense, erf GELU, LN), then the decoder tied to the word table.
#[derive(Debug, Clone)]
pub struct MlmHead {
    dense: Linear,
    layer_norm: LayerNorm,
    decoder: Linear,
}

impl MlmHead {
    /// Load `predictions.transform.{dense,LayerNorm}` and `predictions.bias`; `word_table [V, D]` is the
    /// tied decoder weight (the file's `predictions.decoder.weight` is a copy of it and is not read).
    pub fn load(vb: Vb, cfg: &Config, word_table: &Tensor) -> Result<Self> {
        let (d, v) = (cfg.hidden_size, cfg.vocab_size);
        let p = vb.pp("predictions");
        let bias = p.get(&[v], "bias", crate::weights::Init::Zeros)?;
        Ok(Self {
            dense: Linear::load(p.pp("transform").pp("dense"), d, d)?,
            layer_norm: LayerNorm::load(p.pp("transform").pp("LayerNorm"), d, cfg.layer_norm_eps)?,
            decoder: Linear::from_parts(word_table.clone(), bias, vb.backend())?,
        })
    }

    /// `[.., D] -> [.., V]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.decoder.forward(&self.layer_norm.forward(&self.dense.forward_gelu(x)?)?)
    }
}

/// DUET's `RegionClassification`: `net.3(LN(relu(net.0(x))))` with `label_dim` outputs (MRC).
#[derive(Debug, Clone)]
pub struct RegionClassification {
    fc: Linear,
    layer_norm: LayerNorm,
    out: Linear,
}

impl RegionClassification {
    /// Load `net.{0,2,3}`.
    pub fn load(vb: Vb, hidden: usize, label_dim: usize) -> Result<Self> {
        let net = vb.pp("net");
        Ok(Self {
            fc: Linear::load(net.pp(0), hidden, hidden)?,
            layer_norm: LayerNorm::load(net.pp(2), hidden, 1e-12)?,
            out: Linear::load(net.pp(3), hidden, label_dim)?,
        })
    }

    /// `[.., D] -> [.., label_dim]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.out.forward(&self.layer_norm.forward(&self.fc.forward(x)?.relu()?)?)
    }
}

/// `bert.*` of the pre-training model: DUET's pre-training `GlocalTextPathCMT` (encoders only).
#[derive(Debug, Clone)]
pub struct GlocalTextPathCmt {
    embeddings: BertEmbeddings,
    lang_encoder: LanguageEncoder,
    img_embeddings: ImageEmbeddings,
    local_encoder: LocalVpEncoder,
    global_encoder: GlobalMapEncoder,
}

impl GlocalTextPathCmt {
    /// Load `embeddings`, `lang_encoder`, `img_embeddings`, `local_encoder`, `global_encoder`.
    pub fn load(vb: Vb, cfg: &Config) -> Result<Self> {
        Ok(Self {
            embeddings: BertEmbeddings::load(vb.pp("embeddings"), cfg)?,
            lang_encoder: LanguageEncoder::load(vb.pp("lang_encoder"), cfg)?,
            img_embeddings: ImageEmbeddings::load(vb.pp("img_embeddings"), cfg)?,
            local_encoder: LocalVpEncoder::load(vb.pp("local_encoder"), cfg)?,
            global_encoder: GlobalMapEncoder::load(vb.pp("global_encoder"), cfg)?,
        })
    }
}

/// The encoded text of a batch.
struct Text {
    embeds: Tensor,
    mask_ext: Tensor,
}

/// The encoded panoramas of a batch and the inputs both branches derive from them.
struct Traj {
    pano_embeds: Tensor,
    pano_lens: Vec<usize>,
}

/// DUET's `GlocalTextPathCMTPreTraining`: `bert` plus the heads of the configured tasks.
#[derive(Debug, Clone)]
pub struct GlocalTextPathCmtPreTraining {
    bert: GlocalTextPathCmt,
    mlm_head: Option<MlmHead>,
    image_classifier: Option<RegionClassification>,
    obj_classifier: Option<RegionClassification>,
    global_sap_head: Option<ClsPrediction>,
    local_sap_head: Option<ClsPrediction>,
    sap_fuse_linear: Option<ClsPrediction>,
    og_head: Option<ClsPrediction>,
    cfg: Config,
}

impl GlocalTextPathCmtPreTraining {
    /// Build from weights under DUET's pre-training key names (`bert.*`, `mlm_head.*`, `image_classifier.*`,
    /// `global_sap_head.*`, `local_sap_head.*`, `sap_fuse_linear.*`, `og_head.*`), with the heads of `tasks`.
    pub fn load(vb: Vb, cfg: &Config, tasks: &[Task]) -> Result<Self> {
        cfg.validate()?;
        if tasks.contains(&Task::Mlm) && !cfg.use_lang2visn_attn {
            return Err(PolicyError::Config("MLM needs use_lang2visn_attn = true (the x-layers' lang_*)".into()));
        }
        let (d, eps) = (cfg.hidden_size, cfg.layer_norm_eps);
        let bert = GlocalTextPathCmt::load(vb.pp("bert"), cfg)?;
        let has = |t: Task| tasks.contains(&t);
        let mlm_head = if has(Task::Mlm) {
            Some(MlmHead::load(vb.pp("mlm_head"), cfg, bert.embeddings.word_table())?)
        } else {
            None
        };
        let (image_classifier, obj_classifier) = if has(Task::Mrc) {
            let image = RegionClassification::load(vb.pp("image_classifier"), d, cfg.image_prob_size)?;
            let obj = if cfg.obj_prob_size > 0 && cfg.obj_prob_size != cfg.image_prob_size {
                Some(RegionClassification::load(vb.pp("obj_classifier"), d, cfg.obj_prob_size)?)
            } else {
                None
            };
            (Some(image), obj)
        } else {
            (None, None)
        };
        let sap = has(Task::Sap);
        Ok(Self {
            bert,
            mlm_head,
            image_classifier,
            obj_classifier,
            global_sap_head: if sap { Some(ClsPrediction::load(vb.pp("global_sap_head"), d, d, eps)?) } else { None },
            local_sap_head: if sap { Some(ClsPrediction::load(vb.pp("local_sap_head"), d, d, eps)?) } else { None },
            sap_fuse_linear: if sap && cfg.glocal_fuse {
                Some(ClsPrediction::load(vb.pp("sap_fuse_linear"), d, 2 * d, eps)?)
            } else {
                None
            },
            og_head: if has(Task::Og) { Some(ClsPrediction::load(vb.pp("og_head"), d, d, eps)?) } else { None },
            cfg: cfg.clone(),
        })
    }

    /// The configuration the model was built with.
    pub fn config(&self) -> &Config {
        &self.cfg
    }

    /// Run the batch's task with its loss (DUET's `model(batch, task, compute_loss=True)`, then `.mean()`).
    pub fn forward(&self, batch: &PretrainBatch) -> Result<TaskOutput> {
        batch.check()?;
        let mut tensors = BTreeMap::new();
        let text = self.encode_text(batch)?;
        tensors.insert("lang_txt_embeds".to_string(), text.embeds.clone());
        let traj = self.encode_traj(batch)?;
        tensors.insert("pano_embeds".to_string(), traj.pano_embeds.clone());
        let losses = match &batch.labels {
            TaskLabels::Mlm { txt_labels } => self.forward_mlm(batch, &text, &traj, txt_labels, &mut tensors)?,
            TaskLabels::Mrc { vp_view_mrc_masks, vp_view_probs, vp_obj_mrc_masks, vp_obj_probs } => {
                let obj = vp_obj_mrc_masks.as_ref().zip(vp_obj_probs.as_ref());
                self.forward_mrc(batch, &text, &traj, (vp_view_mrc_masks, vp_view_probs), obj, &mut tensors)?
            }
            TaskLabels::Sap { global_act_labels, local_act_labels } => {
                self.forward_sap(batch, &text, &traj, global_act_labels, local_act_labels, &mut tensors)?
            }
            TaskLabels::Og { obj_labels } => self.forward_og(batch, &text, &traj, obj_labels, &mut tensors)?,
        };
        let loss = losses.mean_all()?;
        Ok(TaskOutput { losses, loss, tensors })
    }

    fn encode_text(&self, batch: &PretrainBatch) -> Result<Text> {
        let (_, lt) = batch.txt_ids.dims2()?;
        let masks = length_mask(&batch.txt_lens, lt, batch.txt_ids.device())?;
        let x = self.bert.embeddings.forward(&ids_u32(&batch.txt_ids)?)?;
        let embeds = self.bert.lang_encoder.forward(&x, &masks)?;
        Ok(Text { embeds, mask_ext: extend_neg_masks(&masks)? })
    }

    fn encode_traj(&self, batch: &PretrainBatch) -> Result<Traj> {
        let dev = batch.traj_view_img_fts.device();
        let to_tensor = |v: &[usize]| Tensor::from_vec(v.iter().map(|&x| x as i64).collect::<Vec<_>>(), v.len(), dev);
        let inp = PanoramaInputs {
            view_img_fts: batch.traj_view_img_fts.clone(),
            obj_img_fts: batch.traj_obj_img_fts.clone(),
            loc_fts: batch.traj_loc_fts.clone(),
            nav_types: batch.traj_nav_types.clone(),
            view_lens: to_tensor(&batch.traj_vp_view_lens)?,
            obj_lens: batch.traj_vp_obj_lens.as_deref().map(to_tensor).transpose()?,
        };
        let out = self.bert.img_embeddings.forward(&inp, &self.bert.embeddings.token_type(1)?)?;
        let pano_lens = match &batch.traj_vp_obj_lens {
            Some(obj) => batch.traj_vp_view_lens.iter().zip(obj).map(|(v, o)| v + o).collect(),
            None => batch.traj_vp_view_lens.clone(),
        };
        Ok(Traj { pano_embeds: out.pano_embeds, pano_lens })
    }

    /// DUET's `_aggregate_gmap_features`: a visited node is the mean of its panorama's valid tokens, an
    /// unvisited one the mean of the candidate tokens that showed it; stop slot and padding are zeros.
    fn gmap_img_embeds(&self, batch: &PretrainBatch, traj: &Traj) -> Result<Tensor> {
        let pano = &traj.pano_embeds;
        let (_, _, d) = pano.dims3()?;
        let dev = pano.device();
        let lg = batch.gmap_step_ids.dim(1)?;
        let mut rows = Vec::with_capacity(batch.batch());
        let mut offset = 0;
        for i in 0..batch.batch() {
            let mut visited: HashMap<&str, Tensor> = HashMap::new();
            let mut unvisited: HashMap<&str, Vec<Tensor>> = HashMap::new();
            for t in 0..batch.traj_step_lens[i] {
                let row = offset + t;
                let n = traj.pano_lens[row];
                let p = pano.get(row)?;
                let mean = p.narrow(0, 0, n)?.sum(0)?.broadcast_div(&Tensor::new(n as f32, dev)?)?;
                visited.insert(batch.traj_vpids[i][t].as_str(), mean);
                for (j, vp) in batch.traj_cand_vpids[i][t].iter().enumerate() {
                    if !visited.contains_key(vp.as_str()) {
                        unvisited.entry(vp.as_str()).or_default().push(p.get(j)?);
                    }
                }
            }
            offset += batch.traj_step_lens[i];
            let mut nodes = vec![Tensor::zeros(d, DType::F32, dev)?];
            for vp in batch.gmap_vpids[i].iter().skip(1) {
                let vp =
                    vp.as_deref().ok_or_else(|| input_err("gmap_vpids", format!("sample {i}: null after slot 0")))?;
                let node = match (visited.get(vp), unvisited.get(vp)) {
                    (Some(v), _) => v.clone(),
                    (None, Some(list)) => {
                        let k = list.len() as f32;
                        Tensor::stack(list, 0)?.sum(0)?.broadcast_div(&Tensor::new(k, dev)?)?
                    }
                    (None, None) => return Err(input_err("gmap_vpids", format!("sample {i}: {vp} never observed"))),
                };
                nodes.push(node);
            }
            if nodes.len() > lg {
                return Err(input_err("gmap_vpids", format!("sample {i}: {} slots > Lg {lg}", nodes.len())));
            }
            while nodes.len() < lg {
                nodes.push(Tensor::zeros(d, DType::F32, dev)?);
            }
            rows.push(Tensor::stack(&nodes, 0)?);
        }
        Ok(Tensor::stack(&rows, 0)?)
    }

    /// `gmap_input_embedding`: node tokens `[B, Lg, D]` and `gmap_masks [B, Lg]` u8.
    fn gmap_inputs(&self, batch: &PretrainBatch, traj: &Traj) -> Result<(Tensor, Tensor)> {
        let img = self.gmap_img_embeds(batch, traj)?;
        let tokens =
            self.bert.global_encoder.node_embedding().forward(&img, &batch.gmap_step_ids, &batch.gmap_pos_fts)?;
        let lg = batch.gmap_step_ids.dim(1)?;
        Ok((tokens, length_mask(&batch.gmap_lens, lg, img.device())?))
    }

    /// `vp_input_embedding`: `[stop] + last panorama` tokens `[B, Lvp, D]` and `vp_masks [B, Lvp]` u8.
    fn vp_inputs(&self, batch: &PretrainBatch, traj: &Traj) -> Result<(Tensor, Tensor)> {
        let pano = &traj.pano_embeds;
        let (_, lp, d) = pano.dims3()?;
        let b = batch.batch();
        let lvp = batch.vp_pos_fts.dim(1)?;
        if lvp > lp + 1 {
            return Err(input_err("vp_pos_fts", format!("{lvp} slots > 1 + {lp} panorama tokens")));
        }
        let last: Vec<Tensor> = (0..b).map(|i| pano.get(batch.last_row(i))).collect::<candle_core::Result<_>>()?;
        let zeros = Tensor::zeros((b, 1, d), DType::F32, pano.device())?;
        let img = Tensor::cat(&[zeros, Tensor::stack(&last, 0)?], 1)?.narrow(1, 0, lvp)?;
        let vp_lens: Vec<usize> = (0..b).map(|i| traj.pano_lens[batch.last_row(i)] + 1).collect();
        let tokens = self.bert.local_encoder.input_embeds(&img, &batch.vp_pos_fts)?;
        Ok((tokens, length_mask(&vp_lens, lvp, pano.device())?))
    }

    /// The local branch (`vp_embeds [B, Lvp, D]`).
    fn encode_local(&self, batch: &PretrainBatch, text: &Text, traj: &Traj) -> Result<Tensor> {
        let (tokens, masks) = self.vp_inputs(batch, traj)?;
        let kv = self.bert.local_encoder.encoder().text_key_values(&text.embeds)?;
        self.bert.local_encoder.encoder().forward(&tokens, &kv, &text.mask_ext, &extend_neg_masks(&masks)?)
    }

    /// The global branch with GASA (`gmap_embeds [B, Lg, D]`).
    fn encode_global(&self, batch: &PretrainBatch, text: &Text, traj: &Traj) -> Result<Tensor> {
        let (tokens, masks) = self.gmap_inputs(batch, traj)?;
        let visn_mask = self.bert.global_encoder.visn_mask(&masks, &batch.gmap_pair_dists)?;
        let kv = self.bert.global_encoder.encoder().text_key_values(&text.embeds)?;
        self.bert.global_encoder.encoder().forward(&tokens, &kv, &text.mask_ext, &visn_mask)
    }

    fn forward_mlm(
        &self,
        batch: &PretrainBatch,
        text: &Text,
        traj: &Traj,
        txt_labels: &[Vec<i64>],
        tensors: &mut BTreeMap<String, Tensor>,
    ) -> Result<Tensor> {
        let head = self.mlm_head.as_ref().ok_or_else(|| PolicyError::Config("model built without mlm".into()))?;
        // `bert.forward_mlm`: the text passes every x-layer's lang2visn against each branch's raw inputs.
        let (gmap_tokens, gmap_masks) = self.gmap_inputs(batch, traj)?;
        let (vp_tokens, vp_masks) = self.vp_inputs(batch, traj)?;
        let branch = |enc: &crate::cross::CrossmodalEncoder, visn: &Tensor, masks: &Tensor| -> Result<Tensor> {
            let visn_mask = extend_neg_masks(masks)?;
            let mut txt = text.embeds.clone();
            for layer in enc.layers() {
                txt = layer.forward_lang2visn(&txt, &text.mask_ext, visn, &visn_mask)?;
            }
            Ok(txt)
        };
        let txt_global = branch(self.bert.global_encoder.encoder(), &gmap_tokens, &gmap_masks)?;
        let txt_local = branch(self.bert.local_encoder.encoder(), &vp_tokens, &vp_masks)?;
        let txt = (txt_global + txt_local)?;
        tensors.insert("mlm_txt_embeds".to_string(), txt.clone());
        // Masked positions in row-major order (`txt_embeds[txt_labels != -1]`).
        let (b, lt, d) = txt.dims3()?;
        if txt_labels.len() != b || txt_labels.iter().any(|r| r.len() != lt) {
            return Err(input_err("txt_labels", format!("expected [{b}, {lt}]")));
        }
        let (mut rows, mut labels) = (vec![], vec![]);
        for (i, row) in txt_labels.iter().enumerate() {
            for (j, &l) in row.iter().enumerate() {
                if l != -1 {
                    rows.push((i * lt + j) as u32);
                    labels.push(l);
                }
            }
        }
        let n = rows.len();
        let rows = Tensor::from_vec(rows, n, txt.device())?;
        let masked = txt.reshape((b * lt, d))?.index_select(&rows, 0)?;
        let logits = head.forward(&masked)?;
        tensors.insert("mlm_logits".to_string(), logits.clone());
        cross_entropy(&logits, &labels)
    }

    fn forward_mrc(
        &self,
        batch: &PretrainBatch,
        text: &Text,
        traj: &Traj,
        (view_masks, view_probs): (&Vec<Vec<bool>>, &Tensor),
        obj: Option<(&Vec<Vec<bool>>, &Tensor)>,
        tensors: &mut BTreeMap<String, Tensor>,
    ) -> Result<Tensor> {
        let head =
            self.image_classifier.as_ref().ok_or_else(|| PolicyError::Config("model built without mrc".into()))?;
        let vp_embeds = self.encode_local(batch, text, traj)?;
        tensors.insert("vp_embeds".to_string(), vp_embeds.clone());
        let (b, lvp, d) = vp_embeds.dims3()?;
        let flat = vp_embeds.reshape((b * lvp, d))?;
        let view_lens: Vec<usize> = (0..b).map(|i| batch.traj_vp_view_lens[batch.last_row(i)]).collect();
        // Masked token (i, j) of the last panorama is vp_embeds[i, 1 + offset + j] (slot 0 is stop).
        let masked = |masks: &Vec<Vec<bool>>, probs: &Tensor, offsets: &[usize]| -> Result<(Tensor, Tensor)> {
            let (bp, lm, c) = probs.dims3()?;
            let (mut rows, mut targets) = (vec![], vec![]);
            for (i, row) in masks.iter().enumerate() {
                for (j, &m) in row.iter().enumerate() {
                    if m {
                        rows.push((i * lvp + 1 + offsets[i] + j) as u32);
                        targets.push((i * lm + j) as u32);
                    }
                }
            }
            if bp != b || masks.len() != b {
                return Err(input_err("vp_view_mrc_masks", format!("batch {} / {bp}, expected {b}", masks.len())));
            }
            let n = rows.len();
            let rows = Tensor::from_vec(rows, n, probs.device())?;
            let targets = Tensor::from_vec(targets, n, probs.device())?;
            Ok((flat.index_select(&rows, 0)?, probs.reshape((bp * lm, c))?.index_select(&targets, 0)?))
        };
        let (view_out, view_targets) = masked(view_masks, view_probs, &vec![0; b])?;
        let view_logits = head.forward(&view_out)?;
        tensors.insert("mrc_view_logits".to_string(), view_logits.clone());
        tensors.insert("mrc_view_targets".to_string(), view_targets.clone());
        let mut losses = vec![kl_div_soft(&view_logits, &view_targets)?];
        if let Some((obj_masks, obj_probs)) = obj {
            let (obj_out, obj_targets) = masked(obj_masks, obj_probs, &view_lens)?;
            let obj_head = self.obj_classifier.as_ref().unwrap_or(head);
            let obj_logits = obj_head.forward(&obj_out)?;
            tensors.insert("mrc_obj_logits".to_string(), obj_logits.clone());
            tensors.insert("mrc_obj_targets".to_string(), obj_targets.clone());
            losses.push(kl_div_soft(&obj_logits, &obj_targets)?);
        }
        Ok(Tensor::cat(&losses, 0)?)
    }

    fn forward_sap(
        &self,
        batch: &PretrainBatch,
        text: &Text,
        traj: &Traj,
        global_labels: &[i64],
        local_labels: &[i64],
        tensors: &mut BTreeMap<String, Tensor>,
    ) -> Result<Tensor> {
        let missing = || PolicyError::Config("model built without sap".into());
        let (global_head, local_head) =
            (self.global_sap_head.as_ref().ok_or_else(missing)?, self.local_sap_head.as_ref().ok_or_else(missing)?);
        let gmap_embeds = self.encode_global(batch, text, traj)?;
        let vp_embeds = self.encode_local(batch, text, traj)?;
        tensors.insert("gmap_embeds".to_string(), gmap_embeds.clone());
        tensors.insert("vp_embeds".to_string(), vp_embeds.clone());
        let (b, lg, _) = gmap_embeds.dims3()?;
        let lvp = vp_embeds.dim(1)?;
        let w = fuse_weights(self.sap_fuse_linear.as_ref(), &gmap_embeds, &vp_embeds)?;
        // Host bookkeeping: valid gmap slots, stop + candidate slots of the last panorama, and where each
        // candidate's local logit goes in the gmap.
        let nav_types = batch.traj_nav_types.to_dtype(DType::I64)?.to_vec2::<i64>()?;
        let gmap_masks: Vec<Vec<bool>> = batch.gmap_lens.iter().map(|&n| (0..lg).map(|k| k < n).collect()).collect();
        let mut vp_nav = vec![];
        let mut cand_idx = vec![];
        for i in 0..b {
            let types = &nav_types[batch.last_row(i)];
            vp_nav.push((0..lvp).map(|j| j == 0 || types.get(j - 1) == Some(&1)).collect::<Vec<bool>>());
            let mut idx = vec![-1i64];
            for vp in batch.traj_cand_vpids[i].last().into_iter().flatten() {
                let k = batch.gmap_vpids[i].iter().position(|g| g.as_deref() == Some(vp.as_str()));
                idx.push(k.map_or(-2, |k| k as i64));
            }
            cand_idx.push(idx);
        }
        let masks: Vec<FusionMasks> = (0..b)
            .map(|i| FusionMasks {
                gmap_masks: &gmap_masks[i],
                gmap_visited_masks: &batch.gmap_visited_masks[i],
                vp_nav_masks: &vp_nav[i],
                vp_cand_gmap_idx: &cand_idx[i],
            })
            .collect();
        let global_scores = global_head.forward(&gmap_embeds)?;
        let local_scores = local_head.forward(&vp_embeds)?;
        let fused = duet_fusion_tensors(&global_scores, &local_scores, &w, &masks)?;
        tensors.insert("sap_global_logits".to_string(), fused.global_logits.clone());
        tensors.insert("sap_local_logits".to_string(), fused.local_logits.clone());
        tensors.insert("sap_fused_logits".to_string(), fused.fused_logits.clone());
        let global = cross_entropy(&fused.global_logits, global_labels)?;
        let local = cross_entropy(&fused.local_logits, local_labels)?;
        let fused = cross_entropy(&fused.fused_logits, global_labels)?;
        Ok(((global + local)? + fused)?)
    }

    fn forward_og(
        &self,
        batch: &PretrainBatch,
        text: &Text,
        traj: &Traj,
        obj_labels: &[i64],
        tensors: &mut BTreeMap<String, Tensor>,
    ) -> Result<Tensor> {
        let head = self.og_head.as_ref().ok_or_else(|| PolicyError::Config("model built without og".into()))?;
        let obj_lens =
            batch.traj_vp_obj_lens.as_ref().ok_or_else(|| input_err("traj_vp_obj_lens", "OG needs objects"))?;
        let vp_embeds = self.encode_local(batch, text, traj)?;
        tensors.insert("vp_embeds".to_string(), vp_embeds.clone());
        let (b, lvp, d) = vp_embeds.dims3()?;
        let last: Vec<usize> = (0..b).map(|i| batch.last_row(i)).collect();
        let max_obj = last.iter().map(|&r| obj_lens[r]).max().unwrap_or(0);
        // Object j of sample i is token 1 + view_len + j; padding rows read slot 0 and are masked to -inf.
        let (mut rows, mut valid) = (vec![], vec![]);
        for (i, &r) in last.iter().enumerate() {
            for j in 0..max_obj {
                let ok = j < obj_lens[r];
                rows.push(if ok { (i * lvp + 1 + batch.traj_vp_view_lens[r] + j) as u32 } else { (i * lvp) as u32 });
                valid.push(u8::from(ok));
            }
        }
        let dev = vp_embeds.device();
        let rows = Tensor::from_vec(rows, b * max_obj, dev)?;
        let obj_embeds = vp_embeds.reshape((b * lvp, d))?.index_select(&rows, 0)?.reshape((b, max_obj, d))?;
        let scores = head.forward(&obj_embeds)?;
        let valid = Tensor::from_vec(valid, (b, max_obj), dev)?;
        let logits = valid.where_cond(&scores, &Tensor::full(f32::NEG_INFINITY, (b, max_obj), dev)?)?;
        tensors.insert("og_obj_logits".to_string(), logits.clone());
        cross_entropy(&logits, obj_labels)
    }
}

/// `sigmoid(sap_fuse_linear([g_0; v_0]))` as `[B, 1]` (DUET's order: global stop token first), or 0.5.
pub fn fuse_weights(head: Option<&ClsPrediction>, gmap_embeds: &Tensor, vp_embeds: &Tensor) -> Result<Tensor> {
    let b = gmap_embeds.dim(0)?;
    match head {
        Some(head) => {
            let g0 = gmap_embeds.narrow(1, 0, 1)?.squeeze(1)?;
            let v0 = vp_embeds.narrow(1, 0, 1)?.squeeze(1)?;
            let x = Tensor::cat(&[&g0, &v0], D::Minus1)?;
            Ok(candle_nn::ops::sigmoid(&head.forward(&x)?)?.reshape((b, 1))?)
        }
        None => Ok(Tensor::full(0.5f32, (b, 1), gmap_embeds.device())?),
    }
}

/// Label torch's `CrossEntropyLoss` ignores by default.
pub const IGNORE_INDEX: i64 = -100;

/// `F.cross_entropy(logits, labels, reduction='none')`: `[N, C]` logits (-inf allowed) to `[N]`, 0 where
/// the label is [`IGNORE_INDEX`].
pub fn cross_entropy(logits: &Tensor, labels: &[i64]) -> Result<Tensor> {
    let (n, c) = logits.dims2()?;
    if labels.len() != n {
        return Err(input_err("labels", format!("{} labels for {n} rows", labels.len())));
    }
    if let Some(bad) = labels.iter().find(|&&l| l != IGNORE_INDEX && (l < 0 || l as usize >= c)) {
        return Err(input_err("labels", format!("label {bad} outside 0..{c}")));
    }
    let dev = logits.device();
    // Ignored rows gather class 0 and are then replaced by an exact 0 (no gradient reaches them).
    let idx: Vec<u32> = labels.iter().map(|&l| if l == IGNORE_INDEX { 0 } else { l as u32 }).collect();
    let idx = Tensor::from_vec(idx, (n, 1), dev)?;
    let nll = log_softmax(logits)?.gather(&idx, 1)?.squeeze(1)?.neg()?;
    if labels.contains(&IGNORE_INDEX) {
        let valid: Vec<u8> = labels.iter().map(|&l| u8::from(l != IGNORE_INDEX)).collect();
        let valid = Tensor::from_vec(valid, n, dev)?;
        return Ok(valid.where_cond(&nll, &nll.zeros_like()?)?);
    }
    Ok(nll)
}

/// MRC's soft-label loss `F.kl_div(log_softmax(logits), p, reduction='none').sum(1)`, i.e.
/// `Σ_c xlogy(p_c, p_c) − p_c log q_c` per row, in torch's order of operations.
pub fn kl_div_soft(logits: &Tensor, targets: &Tensor) -> Result<Tensor> {
    if logits.dims() != targets.dims() {
        return Err(input_err("mrc targets", format!("{:?} vs logits {:?}", targets.dims(), logits.dims())));
    }
    let logq = log_softmax(logits)?;
    // xlogy(p, p): 0 where p == 0 (log 0 would give NaN through 0 * -inf).
    let positive = targets.gt(0.0)?;
    let plogp = positive.where_cond(&(targets * targets.log()?)?, &targets.zeros_like()?)?;
    Ok((plogp - (targets * logq)?)?.sum(1)?)
}

/// DUET's imitation loss of one rollout (`r2r/agent.GMapNavAgent.rollout`): `step_sums[t]` is
/// `CrossEntropyLoss(ignore_index=-100, reduction='sum')(fused_logits_t, nav_targets_t)`, and the loss is
/// `(0 + Σ_t step_sums[t]) * train_ml / batch` (f32, the scalars applied as DUET's Python floats are).
pub fn imitation_loss(step_sums: &[Tensor], train_ml: f64, batch: usize) -> Result<Tensor> {
    let first = step_sums.first().ok_or_else(|| input_err("step_sums", "a rollout has at least one step"))?;
    let mut total = first.clone();
    for s in &step_sums[1..] {
        total = (total + s)?;
    }
    let dev = first.device();
    let scaled = total.affine(train_ml, 0.0)?;
    Ok(scaled.broadcast_div(&Tensor::new(batch as f32, dev)?)?)
}

/// The fine-tuning state dict from a pre-training one, as DUET's `vlnbert_init.get_vlnbert_models` derives it:
/// `bert.*` loses its prefix, the SAP heads (and `og_head`) keep their names, the pre-training-only heads
/// (`mlm_head`, `image_classifier`, `obj_classifier`) are dropped. Every key the navigation model built from
/// `cfg` loads must be there with its shape: a missing or mis-shaped key is an error naming it.
pub fn navigation_weights(pretrained: HashMap<String, Tensor>, cfg: &Config) -> Result<HashMap<String, Tensor>> {
    let expected = crate::weights::expected_keys(|vb| crate::model::GlocalTextPathNavCMT::load(vb, cfg))?;
    let mut renamed: HashMap<String, Tensor> =
        pretrained.into_iter().map(|(k, v)| (k.strip_prefix("bert.").map(str::to_owned).unwrap_or(k), v)).collect();
    let mut out = HashMap::with_capacity(expected.len());
    for (key, shape) in expected {
        let t = renamed.remove(&key).ok_or_else(|| PolicyError::MissingWeight { key: key.clone() })?;
        if t.dims() != shape.as_slice() {
            return Err(PolicyError::WeightShape { key, expected: shape, found: t.dims().to_vec() });
        }
        out.insert(key, t);
    }
    Ok(out)
}

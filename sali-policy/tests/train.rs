//! The candle training path against DUET's own training numbers (`shared/reference/duet-train-small`):
//! pre-training losses (MLM, MRC, SAP, OG), the teacher-forced imitation loss, and their gradients.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use candle_core::backprop::GradStore;
use candle_core::{DType, Device, Tensor, Var};
use sali_policy::duet::reference::TensorFile;
use sali_policy::pretrain::{GlocalTextPathCmtPreTraining, PretrainBatch, Task, cross_entropy, imitation_loss};
use sali_policy::{Config, GlocalTextPathNavCMT, NavigationInputs, PanoramaInputs, Weights};

use crate::common::shared;

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).expect("summary.json")).expect("JSON")
}

/// The README's tolerances (4x above the measured f64-vs-f32 drift, below a tanh-GELU's effect).
const LOSS_ATOL: f32 = 2e-6;
const GRAD_REL: f32 = 1e-4;
const ZERO_GRAD_ATOL: f32 = 1e-6;
const ACT_ATOL: f32 = 2e-5;

/// Max |a - b| over finite entries; `None` when the -inf patterns or shapes differ.
fn max_diff(a: &Tensor, b: &Tensor) -> Option<f32> {
    if a.dims() != b.dims() {
        return None;
    }
    let a = a.to_dtype(DType::F32).ok()?.flatten_all().ok()?.to_vec1::<f32>().ok()?;
    let b = b.to_dtype(DType::F32).ok()?.flatten_all().ok()?.to_vec1::<f32>().ok()?;
    let mut max = 0f32;
    for (x, y) in a.iter().zip(&b) {
        if x.is_finite() != y.is_finite() || (!x.is_finite() && x != y) {
            return None;
        }
        if x.is_finite() {
            max = max.max((x - y).abs());
        }
    }
    Some(max)
}

fn max_abs(t: &Tensor) -> f32 {
    t.flatten_all().unwrap().to_vec1::<f32>().unwrap().iter().fold(0f32, |m, v| m.max(v.abs()))
}

/// Collects comparisons and failures of one run.
#[derive(Default)]
struct Report {
    lines: String,
    failures: Vec<String>,
    worst_grad_rel: f32,
}

impl Report {
    fn value(&mut self, name: &str, ours: &Tensor, reference: &Tensor, atol: f32) {
        match max_diff(ours, reference) {
            Some(d) => {
                let _ = writeln!(self.lines, "  {name:<28} max|diff| {d:.3e}");
                if d > atol {
                    self.failures.push(format!("{name}: {d:.3e} > {atol:.0e}"));
                }
            }
            None => self.failures.push(format!(
                "{name}: shape or -inf pattern differs ({:?} vs {:?})",
                ours.dims(),
                reference.dims()
            )),
        }
    }

    /// Every `grad.<key>` of the out file against our gradient of `vars[prefix + key]`.
    fn grads(&mut self, out: &TensorFile, names: &[String], grads: &GradStore, vars: &BTreeMap<String, Var>) {
        for name in names {
            let key = &name["grad.".len()..];
            let reference = out.get(name).expect("listed");
            let var = vars.get(key).unwrap_or_else(|| panic!("no variable {key}"));
            let Some(ours) = grads.get(var.as_tensor()) else {
                self.failures.push(format!("{key}: no gradient"));
                continue;
            };
            let Some(d) = max_diff(ours, reference) else {
                self.failures.push(format!("{key}: shape {:?} vs {:?}", ours.dims(), reference.dims()));
                continue;
            };
            let scale = max_abs(reference);
            // sprel_linear.bias: its gradient is zero in exact arithmetic (the same b on a whole softmax row).
            let (ok, rel) = if key.ends_with("sprel_linear.bias") {
                (d <= ZERO_GRAD_ATOL, f32::NAN)
            } else {
                let rel = d / scale.max(f32::MIN_POSITIVE);
                self.worst_grad_rel = self.worst_grad_rel.max(rel);
                (rel <= GRAD_REL, rel)
            };
            let _ = writeln!(self.lines, "  grad {key:<70} max|diff| {d:.3e}  max|g| {scale:.3e}  rel {rel:.2e}");
            if !ok {
                self.failures.push(format!("grad {key}: {d:.3e} (max|g| {scale:.3e})"));
            }
        }
    }

    /// The L2 norm of every parameter's gradient against `summary.json` (`null` = DUET computed none): this
    /// covers the parameters whose gradients were not saved, and which ones get a gradient at all.
    fn grad_norms(
        &mut self,
        norms: &serde_json::Map<String, serde_json::Value>,
        grads: &GradStore,
        vars: &BTreeMap<String, Var>,
    ) {
        let (mut compared, mut none, mut zero, mut worst) = (0, 0, 0, 0f64);
        for (key, norm) in norms {
            let Some(var) = vars.get(key) else {
                self.failures.push(format!("grad_norms: no variable {key}"));
                continue;
            };
            let ours = grads.get(var.as_tensor()).map(|g| {
                g.sqr().unwrap().sum_all().unwrap().to_dtype(DType::F64).unwrap().to_scalar::<f64>().unwrap().sqrt()
            });
            match (norm.as_f64(), ours) {
                (None, None) => none += 1,
                (None, Some(n)) => self.failures.push(format!("{key}: DUET has no gradient, ours has norm {n:.3e}")),
                (Some(r), None) => self.failures.push(format!("{key}: no gradient, DUET's norm {r:.3e}")),
                (Some(r), Some(n)) => {
                    compared += 1;
                    let d = (n - r).abs();
                    // Gradients that are zero in exact arithmetic (attention key biases, sprel_linear.bias, a
                    // bias that shifts a whole softmax row) are f32 noise on both sides (1e-10 .. 6e-8 here):
                    // the README's absolute check of sprel_linear.bias applies to them.
                    if r <= f64::from(ZERO_GRAD_ATOL) {
                        zero += 1;
                        if n > f64::from(ZERO_GRAD_ATOL) {
                            self.failures.push(format!("{key}: norm {n:.3e}, DUET's {r:.3e} is numerically zero"));
                        }
                    } else {
                        worst = worst.max(d / r.max(f64::MIN_POSITIVE));
                        if d > f64::from(GRAD_REL) * r {
                            self.failures.push(format!("{key}: norm {n:.6e} vs DUET {r:.6e}"));
                        }
                    }
                }
            }
        }
        let _ = writeln!(
            self.lines,
            "  grad_norms: {compared} compared (worst rel {worst:.2e}; {zero} numerically zero, |g| <= 1e-6 on both \
             sides), {none} without gradient in both"
        );
    }

    fn finish(self, run: &str) {
        println!("{run}: worst gradient diff / max|g| {:.2e}\n{}", self.worst_grad_rel, self.lines);
        assert!(self.failures.is_empty(), "{run}: {}\n{}", self.failures.join("; "), self.lines);
    }
}

fn grad_names(out: &TensorFile, names: impl Iterator<Item = String>) -> Vec<String> {
    let mut v: Vec<String> = names.filter(|n| n.starts_with("grad.") && out.opt(n).is_some()).collect();
    v.sort();
    v
}

fn tensor_names(path: &Path) -> Vec<String> {
    let st = candle_core::safetensors::load(path, &Device::Cpu).expect("out file");
    st.into_keys().collect()
}

fn pretrain_run(run: &str) {
    let Some(dir) = shared("reference/duet-train-small") else { return };
    let cfg = Config::from_file(&dir.join("config.json")).expect("config");
    let weights = Weights::trainable_from_safetensors(&dir.join("weights.safetensors"), &Device::Cpu).expect("weights");
    let tasks = [Task::Mlm, Task::Mrc, Task::Sap, Task::Og];
    let model = GlocalTextPathCmtPreTraining::load(weights.root(), &cfg, &tasks).expect("model");
    let batch = PretrainBatch::load(&dir.join(format!("{run}_batch.safetensors"))).expect("batch");
    let out_path = dir.join(format!("{run}_out.safetensors"));
    let reference = TensorFile::load(&out_path).expect("out");
    let names = tensor_names(&out_path);

    let out = model.forward(&batch).expect("forward");
    let mut report = Report::default();
    report.value("loss", &out.loss, reference.get("loss").expect("loss"), LOSS_ATOL);
    report.value("losses", &out.losses, reference.get("losses").expect("losses"), LOSS_ATOL);
    for name in
        names.iter().filter(|n| !n.starts_with("grad.") && !["loss", "losses", "mlm_labels"].contains(&n.as_str()))
    {
        match out.tensors.get(name) {
            Some(ours) => report.value(name, ours, reference.get(name).expect("listed"), ACT_ATOL),
            None => report.failures.push(format!("{name}: not produced")),
        }
    }
    let grads = out.loss.backward().expect("backward");
    report.grads(&reference, &grad_names(&reference, names.into_iter()), &grads, &weights.vars());
    let norms = summary(&dir)["pretrain"][run]["grad_norms"].as_object().cloned().expect("grad_norms");
    report.grad_norms(&norms, &grads, &weights.vars());
    report.finish(run);
}

#[test]
fn r2r_mlm_matches_duet() {
    pretrain_run("r2r_mlm");
}

#[test]
fn r2r_mrc_matches_duet() {
    pretrain_run("r2r_mrc");
}

#[test]
fn r2r_sap_matches_duet() {
    pretrain_run("r2r_sap");
}

#[test]
fn reverie_mlm_matches_duet() {
    pretrain_run("reverie_mlm");
}

#[test]
fn reverie_mrc_matches_duet() {
    pretrain_run("reverie_mrc");
}

#[test]
fn reverie_sap_matches_duet() {
    pretrain_run("reverie_sap");
}

#[test]
fn reverie_og_matches_duet() {
    pretrain_run("reverie_og");
}

/// One gmap slot's recipe from `il_batch`'s `gmap_img_src`: the learned node embedding, with gradient.
fn gmap_slot(src: &serde_json::Value, i: usize, panos: &[(Tensor, Vec<Vec<u8>>)], d: usize) -> Tensor {
    if src.is_null() {
        return Tensor::zeros(d, DType::F32, &Device::Cpu).unwrap();
    }
    if let Some(s) = src.get("visited_at_step").and_then(|s| s.as_u64()) {
        // sum(pano_embeds * pano_masks) / sum(pano_masks) over the valid tokens.
        let (embeds, masks) = &panos[s as usize];
        let n = masks[i].iter().filter(|&&m| m != 0).count();
        let sum = embeds.get(i).unwrap().narrow(0, 0, n).unwrap().sum(0).unwrap();
        return sum.broadcast_div(&Tensor::new(n as f32, &Device::Cpu).unwrap()).unwrap();
    }
    let rows: Vec<Tensor> = src["cand_rows"]
        .as_array()
        .expect("cand_rows")
        .iter()
        .map(|sj| {
            let (s, j) = (sj[0].as_u64().unwrap() as usize, sj[1].as_u64().unwrap() as usize);
            panos[s].0.get(i).unwrap().get(j).unwrap()
        })
        .collect();
    let k = rows.len() as f32;
    Tensor::stack(&rows, 0).unwrap().sum(0).unwrap().broadcast_div(&Tensor::new(k, &Device::Cpu).unwrap()).unwrap()
}

/// DUET's teacher-forced IL rollout replayed from the recorded per-step inputs, with no environment:
/// `ml_loss = Σ_t CE_sum(fused_t, target_t) · 0.2 / B`, gradients through every step (no detach).
/// Whether the replay keeps the gmap node embeddings in the graph (DUET) or detaches them (a bug).
#[derive(Clone, Copy, PartialEq)]
enum Nodes {
    Attached,
    Detached,
}

#[test]
fn imitation_rollout_matches_duet() {
    if let Some(report) = imitation_run(Nodes::Attached) {
        report.finish("il");
    }
}

/// The README's "node embeddings detached" bug must fail the gradient check (the loss itself is unchanged).
/// An optimiser step updates the `Var`s in place: the live model must compute with the new values, exactly as a
/// model loaded from them does (a weight copied at load once stayed behind, frozen at its initial values).
#[test]
fn the_navigation_model_under_training_follows_its_variables() {
    let (Some(dir), Some(small)) = (shared("reference/duet-train-small"), shared("reference/duet-small")) else {
        return;
    };
    let cfg = Config::from_file(&small.join("config.json")).expect("config");
    let weights = Weights::trainable_from_safetensors(&small.join("weights.safetensors"), &Device::Cpu).expect("w");
    let live = GlocalTextPathNavCMT::load(weights.root(), &cfg).expect("model");
    let batch_path = dir.join("il_batch.safetensors");
    let batch = TensorFile::load(&batch_path).expect("il_batch");
    let reference = TensorFile::load(&dir.join("il_out.safetensors")).expect("il_out");
    let meta = sali_policy::read_safetensors_metadata(&batch_path).expect("meta");
    let meta: serde_json::Value = serde_json::from_str(&meta["json"]).expect("json");
    let loss = |m: &GlocalTextPathNavCMT| {
        let t = rollout_loss(m, &cfg, &batch, &reference, &meta, Nodes::Attached, &mut Report::default());
        t.to_scalar::<f32>().expect("scalar")
    };
    let before = loss(&live);
    let vars = weights.vars();
    for (i, v) in vars.values().enumerate() {
        // A different nudge per tensor, so no layer's change cancels out.
        v.set(&v.as_tensor().affine(1.0 + 0.01 * (1 + i % 7) as f64, 0.003).expect("nudge")).expect("set");
    }
    let reloaded =
        GlocalTextPathNavCMT::load(Weights::from_vars(vars.into_iter().collect(), &Device::Cpu).root(), &cfg)
            .expect("reload");
    let after = loss(&live);
    assert_ne!(before, after, "the update reaches the loss");
    assert_eq!(after, loss(&reloaded), "the live model and one loaded from the updated variables agree");
}

#[test]
fn detached_node_embeddings_fail_the_imitation_gradients() {
    let Some(report) = imitation_run(Nodes::Detached) else { return };
    println!("{}", report.lines);
    assert!(report.failures.iter().any(|f| f.contains("pano_encoder")), "detach went unnoticed: {:?}", report.failures);
    assert!(!report.failures.iter().any(|f| f.starts_with("ml_loss")), "{:?}", report.failures);
}

fn imitation_run(nodes: Nodes) -> Option<Report> {
    let dir = shared("reference/duet-train-small")?;
    let small = shared("reference/duet-small")?;
    let cfg = Config::from_file(&small.join("config.json")).expect("config");
    // The fine-tuning state dict DUET derived from this folder's weights equals duet-small's (README).
    let weights = Weights::trainable_from_safetensors(&small.join("weights.safetensors"), &Device::Cpu).expect("w");
    let model = GlocalTextPathNavCMT::load(weights.root(), &cfg).expect("model");
    let batch_path = dir.join("il_batch.safetensors");
    let batch = TensorFile::load(&batch_path).expect("il_batch");
    let out_path = dir.join("il_out.safetensors");
    let reference = TensorFile::load(&out_path).expect("il_out");
    let meta = sali_policy::read_safetensors_metadata(&batch_path).expect("meta");
    let meta: serde_json::Value = serde_json::from_str(&meta["json"]).expect("json");

    let mut report = Report::default();
    let ml_loss = rollout_loss(&model, &cfg, &batch, &reference, &meta, nodes, &mut report);
    report.value("ml_loss", &ml_loss, reference.get("ml_loss").unwrap(), LOSS_ATOL);
    let grads = ml_loss.backward().expect("backward");
    let names = grad_names(&reference, tensor_names(&out_path).into_iter());
    assert_eq!(names.len(), 26, "the README lists 26 IL gradients");
    report.grads(&reference, &names, &grads, &weights.vars());
    let norms = summary(&dir)["finetune_il"]["grad_norms"].as_object().cloned().expect("grad_norms");
    report.grad_norms(&norms, &grads, &weights.vars());
    Some(report)
}

/// The teacher-forced rollout of `il_batch` through `model`: its imitation loss, every activation compared on the way.
fn rollout_loss(
    model: &GlocalTextPathNavCMT,
    cfg: &Config,
    batch: &TensorFile,
    reference: &TensorFile,
    meta: &serde_json::Value,
    nodes: Nodes,
    report: &mut Report,
) -> Tensor {
    let b = meta["batch_size"].as_u64().unwrap() as usize;
    let train_ml = meta["train_ml"].as_f64().unwrap();
    let d = cfg.hidden_size;
    let text = model.forward_language(batch.get("txt_ids").unwrap(), batch.get("txt_masks").unwrap()).expect("text");
    report.value("txt_embeds", &text.txt_embeds, reference.get("txt_embeds").unwrap(), ACT_ATOL);
    let mut panos: Vec<(Tensor, Vec<Vec<u8>>)> = vec![];
    let mut step_sums = vec![];
    for (t, step) in meta["steps"].as_array().expect("steps").iter().enumerate() {
        let p = format!("t{t}.");
        let g = |n: &str| batch.get(&format!("{p}{n}")).unwrap().clone();
        let pano = model
            .forward_panorama(&PanoramaInputs {
                view_img_fts: g("view_img_fts"),
                obj_img_fts: None,
                loc_fts: g("loc_fts"),
                nav_types: g("nav_types"),
                view_lens: g("view_lens"),
                obj_lens: None,
            })
            .expect("panorama");
        let r = |n: &str| reference.get(&format!("{p}{n}")).unwrap();
        report.value(&format!("{p}pano_embeds"), &pano.pano_embeds, r("pano_embeds"), ACT_ATOL);
        panos.push((pano.pano_embeds.clone(), pano.pano_masks.to_vec2::<u8>().unwrap()));

        let lg = g("gmap_masks").dim(1).unwrap();
        let gmap_img: Vec<Tensor> = (0..b)
            .map(|i| {
                let srcs = step["gmap_img_src"][i].as_array().expect("gmap_img_src");
                let rows: Vec<Tensor> = (0..lg)
                    .map(|k| match srcs.get(k) {
                        Some(src) => gmap_slot(src, i, &panos, d),
                        None => Tensor::zeros(d, DType::F32, &Device::Cpu).unwrap(),
                    })
                    .collect();
                Tensor::stack(&rows, 0).unwrap()
            })
            .collect();
        let mut gmap_img_embeds = Tensor::stack(&gmap_img, 0).unwrap();
        if nodes == Nodes::Detached {
            gmap_img_embeds = gmap_img_embeds.detach();
        }
        report.value(&format!("{p}gmap_img_embeds"), &gmap_img_embeds, r("gmap_img_embeds"), ACT_ATOL);
        let zeros = Tensor::zeros((b, 1, d), DType::F32, &Device::Cpu).unwrap();
        let vp_img_embeds = Tensor::cat(&[&zeros, &pano.pano_embeds], 1).unwrap();
        // Local slot j -> gmap index (DUET matches vp_cand_vpids to gmap_vpids); -1 stop, -2 padding.
        let lc = (0..b).map(|i| step["vp_cand_vpids"][i].as_array().unwrap().len()).max().unwrap();
        let mut idx = vec![];
        for i in 0..b {
            let gmap = step["gmap_vpids"][i].as_array().unwrap();
            let cands = step["vp_cand_vpids"][i].as_array().unwrap();
            for j in 0..lc {
                idx.push(match cands.get(j) {
                    None => -2i64,
                    Some(c) if c.is_null() => -1,
                    Some(c) => gmap.iter().position(|v| v == c).expect("candidate in gmap") as i64,
                });
            }
        }
        let inp = NavigationInputs {
            gmap_img_embeds,
            gmap_step_ids: g("gmap_step_ids"),
            gmap_pos_fts: g("gmap_pos_fts"),
            gmap_masks: g("gmap_masks"),
            gmap_pair_dists: g("gmap_pair_dists"),
            gmap_visited_masks: g("gmap_visited_masks"),
            vp_img_embeds,
            vp_pos_fts: g("vp_pos_fts"),
            vp_masks: g("vp_masks"),
            vp_nav_masks: g("vp_nav_masks"),
            vp_obj_masks: None,
            vp_cand_gmap_idx: Tensor::from_vec(idx, (b, lc), &Device::Cpu).unwrap(),
        };
        let out = model.forward_navigation(&text, &inp).expect("navigation"); // autograd: the tensor form
        for (name, ours) in [
            ("gmap_embeds", &out.gmap_embeds),
            ("vp_embeds", &out.vp_embeds),
            ("global_logits", &out.global_logits),
            ("local_logits", &out.local_logits),
            ("fused_logits", &out.fused_logits),
        ] {
            report.value(&format!("{p}{name}"), ours, r(name), ACT_ATOL);
        }
        let targets = g("nav_targets").to_vec1::<i64>().unwrap();
        let ce_sum = cross_entropy(&out.fused_logits, &targets).unwrap().sum_all().unwrap();
        report.value(&format!("{p}ce_sum"), &ce_sum, r("ce_sum"), LOSS_ATOL);
        step_sums.push(ce_sum);
    }
    imitation_loss(&step_sums, train_ml, b).expect("ml_loss")
}

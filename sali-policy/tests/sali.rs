//! SALI's extension: exactly DUET without imagination nodes; hand-checkable γ fusion with them.

use candle_core::{DType, Device, Tensor};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sali_policy::duet::reference::TensorFile;
use sali_policy::{
    Config, Gamma, GlocalTextPathNavCMT, ImaginationInputs, NavigationInputs, PolicyError, SaliConfig, SaliPolicy,
    TextContext, Weights,
};

use crate::common::shared;

fn randn(rng: &mut ChaCha8Rng, shape: &[usize]) -> Tensor {
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect();
    Tensor::from_vec(v, shape, &Device::Cpu).expect("tensor")
}

fn u8s(v: Vec<u8>, shape: &[usize]) -> Tensor {
    Tensor::from_vec(v, shape, &Device::Cpu).expect("tensor")
}

/// One step for a tiny model: gmap [stop, visited A, B, C], local [stop, cand->A, cand->B, view, view, pad].
fn step_inputs(cfg: &Config, seed: u64) -> NavigationInputs {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let d = cfg.hidden_size;
    let dists = vec![
        0.0, 0.0, 0.0, 0.0, //
        0.0, 0.0, 2.0, 3.5, //
        0.0, 2.0, 0.0, 1.5, //
        0.0, 3.5, 1.5, 0.0f32,
    ];
    NavigationInputs {
        gmap_img_embeds: randn(&mut rng, &[1, 4, d]),
        gmap_step_ids: Tensor::new(&[[0i64, 1, 0, 0]], &Device::Cpu).expect("ids"),
        gmap_pos_fts: randn(&mut rng, &[1, 4, 7]),
        gmap_masks: u8s(vec![1, 1, 1, 1], &[1, 4]),
        gmap_pair_dists: Tensor::from_vec(dists, (1, 4, 4), &Device::Cpu).expect("dists"),
        gmap_visited_masks: u8s(vec![0, 1, 0, 0], &[1, 4]),
        vp_img_embeds: randn(&mut rng, &[1, 6, d]),
        vp_pos_fts: randn(&mut rng, &[1, 6, 14]),
        vp_masks: u8s(vec![1, 1, 1, 1, 1, 0], &[1, 6]),
        vp_nav_masks: u8s(vec![1, 1, 1, 0, 0, 0], &[1, 6]),
        vp_obj_masks: None,
        vp_cand_gmap_idx: Tensor::new(&[[-1i64, 1, 2]], &Device::Cpu).expect("idx"),
    }
}

fn text(model: &GlocalTextPathNavCMT) -> TextContext {
    let ids = Tensor::new(&[[2i64, 9, 11, 40, 3]], &Device::Cpu).expect("ids");
    let masks = u8s(vec![1, 1, 1, 1, 1], &[1, 5]);
    model.forward_language(&ids, &masks).expect("language")
}

/// Two imagination nodes near B (gmap 2), one near C (gmap 3).
fn imagination(cfg: &Config, seed: u64, masks: Vec<u8>) -> ImaginationInputs {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (lg, li) = (4, 3);
    let n = lg + li;
    let mut dists = vec![0.0f32; n * n];
    for i in 1..n {
        for j in 1..n {
            if i != j {
                dists[i * n + j] = 1.0 + ((i * 7 + j * 3) % 5) as f32 * 0.5;
            }
        }
    }
    for i in 1..n {
        for j in 0..i {
            dists[i * n + j] = dists[j * n + i];
        }
    }
    ImaginationInputs {
        imag_img_embeds: randn(&mut rng, &[1, li, cfg.hidden_size]),
        imag_pos_fts: randn(&mut rng, &[1, li, 7]),
        imag_masks: u8s(masks, &[1, li]),
        imag_nearest_gmap_idx: Tensor::new(&[[2i64, 2, 3]], &Device::Cpu).expect("idx"),
        hybrid_pair_dists: Tensor::from_vec(dists, (1, n, n), &Device::Cpu).expect("dists"),
        gmap_imag: None,
    }
}

fn bits(t: &Tensor) -> Vec<u32> {
    t.flatten_all().and_then(|t| t.to_vec1::<f32>()).expect("f32").into_iter().map(f32::to_bits).collect()
}

fn row(t: &Tensor) -> Vec<f32> {
    t.flatten_all().and_then(|t| t.to_vec1::<f32>()).expect("f32")
}

#[test]
fn no_imagination_is_duet_bit_for_bit() {
    let cfg = Config::tiny();
    // SaliPolicy loads DUET's keys first, so the same seed gives the same DUET weights.
    let duet = GlocalTextPathNavCMT::load(Weights::random(11, 0.1, &Device::Cpu).root(), &cfg).expect("duet");
    let sali =
        SaliPolicy::load(Weights::random(11, 0.1, &Device::Cpu).root(), &cfg, SaliConfig::default()).expect("sali");
    let inp = step_inputs(&cfg, 5);
    let want = duet.forward_navigation(&text(&duet), &inp).expect("duet step");
    let text_s = text(sali.duet());
    let empty = ImaginationInputs {
        imag_img_embeds: Tensor::zeros((1, 0, cfg.hidden_size), DType::F32, &Device::Cpu).expect("z"),
        imag_pos_fts: Tensor::zeros((1, 0, 7), DType::F32, &Device::Cpu).expect("z"),
        imag_masks: Tensor::zeros((1, 0), DType::U8, &Device::Cpu).expect("z"),
        imag_nearest_gmap_idx: Tensor::zeros((1, 0), DType::I64, &Device::Cpu).expect("z"),
        hybrid_pair_dists: inp.gmap_pair_dists.clone(),
        gmap_imag: Some((
            Tensor::ones((1, 4, cfg.hidden_size), DType::F32, &Device::Cpu).expect("z"),
            Tensor::zeros((1, 4), DType::U8, &Device::Cpu).expect("z"),
        )),
    };
    for imag in [None, Some(&empty)] {
        let got = sali.forward_navigation(&text_s, &inp, imag).expect("sali step");
        assert!(got.gamma.is_none());
        for (a, b) in [
            (&got.navigation.fused_logits, &want.fused_logits),
            (&got.navigation.global_logits, &want.global_logits),
            (&got.navigation.local_logits, &want.local_logits),
            (&got.navigation.gmap_embeds, &want.gmap_embeds),
        ] {
            assert_eq!(bits(a), bits(b));
        }
    }
}

#[test]
fn no_imagination_is_duet_on_the_reference_step() {
    let Some(dir) = shared("reference/duet-small") else { return };
    let cfg = Config::from_file(&dir.join("config.json")).expect("config");
    // Reference DUET weights plus seeded imagination weights.
    let extra = Weights::random(21, 0.07, &Device::Cpu);
    SaliPolicy::load(extra.root(), &cfg, SaliConfig::default()).expect("random sali");
    let mut tensors = candle_core::safetensors::load(dir.join("weights.safetensors"), &Device::Cpu).expect("weights");
    for (k, t) in extra.loaded_tensors() {
        if k.starts_with("imagination_") {
            tensors.insert(k, t);
        }
    }
    let weights = Weights::from_tensors(tensors, &Device::Cpu);
    let sali = SaliPolicy::load(weights.root(), &cfg, SaliConfig::default()).expect("sali");
    weights.ensure_all_used().expect("every key used");
    let step = TensorFile::load(&dir.join("step.safetensors")).expect("step");
    let text = sali
        .forward_language(step.get("txt_ids").expect("ids"), step.get("txt_masks").expect("masks"))
        .expect("language");
    let inp = step.navigation_inputs("").expect("inputs");
    let got = sali.forward_navigation(&text, &inp, None).expect("sali");
    let duet = sali.duet().forward_navigation(&text, &inp).expect("duet");
    assert_eq!(bits(&got.navigation.fused_logits), bits(&duet.fused_logits));
    let (diff, pattern) =
        sali_policy::duet::parity::compare(&got.navigation.fused_logits, step.get("fused_logits").expect("ref"), None)
            .expect("cmp");
    assert!(diff <= 1e-5 && pattern == 0, "{diff} {pattern}");
}

#[test]
fn fixed_gamma_fusion_matches_the_formula() {
    let cfg = Config::tiny();
    let gamma = 0.5f32;
    let sali = SaliPolicy::load(
        Weights::random(12, 0.1, &Device::Cpu).root(),
        &cfg,
        SaliConfig { gamma: Gamma::Fixed(gamma) },
    )
    .expect("sali");
    let inp = step_inputs(&cfg, 6);
    let text = text(sali.duet());
    let out = sali.forward_navigation(&text, &inp, Some(&imagination(&cfg, 7, vec![1, 1, 1]))).expect("step");
    let s_r = row(out.real_scores.as_ref().expect("real"));
    let s_i = row(out.imag_scores.as_ref().expect("imag"));
    assert_eq!(row(out.gamma.as_ref().expect("gamma")), vec![gamma]);
    // ŝ(B) = s^r(B) + γ s^i(0) + γ s^i(1); ŝ(C) = s^r(C) + γ s^i(2); stop and A untouched.
    let hat = [s_r[0], s_r[1], s_r[2] + gamma * s_i[0] + gamma * s_i[1], s_r[3] + gamma * s_i[2]];
    let w = row(&out.navigation.fuse_weights)[0];
    let gl = row(&out.navigation.global_logits);
    for k in [0, 2, 3] {
        assert!((gl[k] - hat[k] * w).abs() <= 1e-6, "global {k}: {} vs {}", gl[k], hat[k] * w);
    }
    assert_eq!(gl[1], f32::NEG_INFINITY, "visited A");
    // Then DUET's fusion, unchanged: stop + local stop, B + its candidate, C + back-track through A.
    let ll = row(&out.navigation.local_logits);
    let fl = row(&out.navigation.fused_logits);
    assert_eq!(fl, vec![gl[0] + ll[0], f32::NEG_INFINITY, gl[2] + ll[2], gl[3] + ll[1]]);
    // The reference point: the same step without imagination gives other global logits.
    let plain = sali.forward_navigation(&text, &inp, None).expect("plain");
    assert_ne!(row(&plain.navigation.global_logits), gl);
}

#[test]
fn masked_imagination_nodes_add_nothing_and_gamma_zero_adds_nothing() {
    let cfg = Config::tiny();
    let sali =
        SaliPolicy::load(Weights::random(13, 0.1, &Device::Cpu).root(), &cfg, SaliConfig { gamma: Gamma::Fixed(0.0) })
            .expect("sali");
    let inp = step_inputs(&cfg, 8);
    let text = text(sali.duet());
    let out = sali.forward_navigation(&text, &inp, Some(&imagination(&cfg, 9, vec![1, 0, 1]))).expect("step");
    let s_r = row(out.real_scores.as_ref().expect("real"));
    let w = row(&out.navigation.fuse_weights)[0];
    let gl = row(&out.navigation.global_logits);
    // γ = 0: ŝ = s^r exactly.
    for k in [0, 2, 3] {
        assert_eq!(gl[k], s_r[k] * w);
    }

    let dynamic =
        SaliPolicy::load(Weights::random(13, 0.1, &Device::Cpu).root(), &cfg, SaliConfig::default()).expect("sali");
    let a = dynamic.forward_navigation(&text, &inp, Some(&imagination(&cfg, 9, vec![1, 0, 1]))).expect("a");
    let g = row(a.gamma.as_ref().expect("gamma"))[0];
    assert!(g > 0.0 && g < 1.0, "{g}");
    let s_r = row(a.real_scores.as_ref().expect("real"));
    let s_i = row(a.imag_scores.as_ref().expect("imag"));
    let w = row(&a.navigation.fuse_weights)[0];
    let gl = row(&a.navigation.global_logits);
    // Node B gets only imagination node 0 (node 1 is masked), C gets node 2.
    assert!((gl[2] - (s_r[2] + g * s_i[0]) * w).abs() <= 1e-6);
    assert!((gl[3] - (s_r[3] + g * s_i[2]) * w).abs() <= 1e-6);
}

#[test]
fn imagination_inputs_are_checked() {
    let cfg = Config::tiny();
    let sali =
        SaliPolicy::load(Weights::random(14, 0.1, &Device::Cpu).root(), &cfg, SaliConfig::default()).expect("sali");
    let inp = step_inputs(&cfg, 10);
    let text = text(sali.duet());
    let mut bad = imagination(&cfg, 11, vec![1, 1, 1]);
    bad.imag_nearest_gmap_idx = Tensor::new(&[[2i64, 0, 3]], &Device::Cpu).expect("idx");
    let err = sali.forward_navigation(&text, &inp, Some(&bad)).expect_err("index 0 is the stop token");
    assert!(matches!(&err, PolicyError::Input { name, .. } if name == "imag_nearest_gmap_idx"), "{err}");
    let mut bad = imagination(&cfg, 11, vec![1, 1, 1]);
    bad.hybrid_pair_dists = inp.gmap_pair_dists.clone();
    let err = sali.forward_navigation(&text, &inp, Some(&bad)).expect_err("needs Lg + Li");
    assert!(matches!(&err, PolicyError::Input { name, .. } if name == "hybrid_pair_dists"), "{err}");
    let mut bad = imagination(&cfg, 11, vec![1, 1, 1]);
    bad.imag_pos_fts = bad.imag_pos_fts.affine(0.0, f64::NAN).expect("nan");
    let err = sali.forward_navigation(&text, &inp, Some(&bad)).expect_err("NaN");
    assert!(err.to_string().contains("non-finite"), "{err}");
    let err =
        SaliPolicy::load(Weights::random(1, 0.1, &Device::Cpu).root(), &cfg, SaliConfig { gamma: Gamma::Fixed(1.5) })
            .expect_err("gamma > 1");
    assert!(matches!(err, PolicyError::Config(_)), "{err}");
}

#[test]
fn navigation_inputs_are_checked() {
    let cfg = Config::tiny();
    let duet = GlocalTextPathNavCMT::load(Weights::random(15, 0.1, &Device::Cpu).root(), &cfg).expect("duet");
    let text = text(&duet);
    let mut inp = step_inputs(&cfg, 12);
    inp.gmap_step_ids = Tensor::new(&[[0i64, 1, 0, 99]], &Device::Cpu).expect("ids");
    let err = duet.forward_navigation(&text, &inp).expect_err("step 99 >= max_action_steps 20");
    assert!(matches!(&err, PolicyError::Input { name, .. } if name == "gmap_step_ids"), "{err}");
    let mut inp = step_inputs(&cfg, 12);
    inp.vp_pos_fts = Tensor::zeros((1, 6, 7), DType::F32, &Device::Cpu).expect("z");
    let err = duet.forward_navigation(&text, &inp).expect_err("14 columns needed");
    assert!(matches!(&err, PolicyError::Input { name, .. } if name == "vp_pos_fts"), "{err}");
    let ids = Tensor::new(&[[2i64, 500]], &Device::Cpu).expect("ids");
    let err = duet.forward_language(&ids, &u8s(vec![1, 1], &[1, 2])).expect_err("id 500 >= vocab 120");
    assert!(matches!(&err, PolicyError::Input { name, .. } if name == "txt_ids"), "{err}");
}

/// A navigable node imagination merged into enters the global branch with the merged feature instead of its
/// embedding: the same as DUET on inputs with that row replaced, and different from DUET without it.
#[test]
fn merged_feature_replaces_the_navigable_embedding() {
    let cfg = Config::tiny();
    let duet = GlocalTextPathNavCMT::load(Weights::random(11, 0.1, &Device::Cpu).root(), &cfg).expect("duet");
    let sali =
        SaliPolicy::load(Weights::random(11, 0.1, &Device::Cpu).root(), &cfg, SaliConfig::default()).expect("sali");
    let inp = step_inputs(&cfg, 5);
    let d = cfg.hidden_size;
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    let merged = randn(&mut rng, &[1, 4, d]);
    let imag = ImaginationInputs {
        imag_img_embeds: Tensor::zeros((1, 0, d), DType::F32, &Device::Cpu).expect("z"),
        imag_pos_fts: Tensor::zeros((1, 0, 7), DType::F32, &Device::Cpu).expect("z"),
        imag_masks: Tensor::zeros((1, 0), DType::U8, &Device::Cpu).expect("z"),
        imag_nearest_gmap_idx: Tensor::zeros((1, 0), DType::I64, &Device::Cpu).expect("z"),
        hybrid_pair_dists: inp.gmap_pair_dists.clone(),
        // Node B (slot 2) carries a merged feature.
        gmap_imag: Some((merged.clone(), u8s(vec![0, 0, 1, 0], &[1, 4]))),
    };
    let got = sali.forward_navigation(&text(sali.duet()), &inp, Some(&imag)).expect("sali step");
    let mut rows = row(&inp.gmap_img_embeds);
    rows[2 * d..3 * d].copy_from_slice(&row(&merged)[2 * d..3 * d]);
    let replaced = NavigationInputs {
        gmap_img_embeds: Tensor::from_vec(rows, (1, 4, d), &Device::Cpu).expect("rows"),
        ..inp.clone()
    };
    let want = duet.forward_navigation(&text(&duet), &replaced).expect("duet on replaced");
    assert_eq!(bits(&got.navigation.fused_logits), bits(&want.fused_logits));
    let plain = duet.forward_navigation(&text(&duet), &inp).expect("duet");
    assert_ne!(bits(&got.navigation.fused_logits), bits(&plain.fused_logits), "the merged feature must matter");

    // Wrong shape and NaN are named.
    let bad = ImaginationInputs {
        gmap_imag: Some((merged.narrow(1, 0, 3).expect("n"), u8s(vec![0, 0, 1], &[1, 3]))),
        ..imag.clone()
    };
    let err = sali.forward_navigation(&text(sali.duet()), &inp, Some(&bad)).expect_err("shape");
    assert!(err.to_string().contains("gmap_imag_embeds"), "{err}");
    let nan = Tensor::full(f32::NAN, (1, 4, d), &Device::Cpu).expect("nan");
    let bad = ImaginationInputs { gmap_imag: Some((nan, u8s(vec![0, 0, 1, 0], &[1, 4]))), ..imag };
    let err = sali.forward_navigation(&text(sali.duet()), &inp, Some(&bad)).expect_err("nan");
    assert!(err.to_string().contains("gmap_imag_embeds"), "{err}");
}

/// The training form (autograd) of the hybrid step gives the inference form's logits, and the imitation loss
/// reaches the imagination node encoder, the imagination score head and the γ head.
#[test]
fn hybrid_step_trains() {
    let cfg = Config::tiny();
    let seeded = Weights::random(11, 0.1, &Device::Cpu);
    let sali = SaliPolicy::load(seeded.root(), &cfg, SaliConfig::default()).expect("sali");
    let vars: std::collections::HashMap<String, candle_core::Var> = seeded
        .loaded_tensors()
        .into_iter()
        .map(|(k, t)| (k, candle_core::Var::from_tensor(&t).expect("var")))
        .collect();
    let trainable = Weights::from_vars(vars.clone(), &Device::Cpu);
    let grad_model = SaliPolicy::load(trainable.root(), &cfg, SaliConfig::default()).expect("trainable sali");
    let inp = step_inputs(&cfg, 5);
    let imag = imagination(&cfg, 9, vec![1, 1, 1]);
    let want = sali.forward_navigation(&text(sali.duet()), &inp, Some(&imag)).expect("kernels");
    let got = grad_model.forward_navigation(&text(grad_model.duet()), &inp, Some(&imag)).expect("autograd");
    for (a, b) in row(&got.navigation.fused_logits).iter().zip(row(&want.navigation.fused_logits)) {
        assert!(a == &b || (a - b).abs() < 1e-4, "autograd {a} vs kernels {b}");
    }
    let logits = &got.navigation.fused_logits;
    // Cross-entropy towards node C (slot 3), with -inf slots excluded.
    let probs = candle_nn::ops::log_softmax(logits, 1).expect("log_softmax");
    let loss = probs.narrow(1, 3, 1).expect("c").neg().expect("neg").sum_all().expect("sum");
    let grads = loss.backward().expect("backward");
    for key in [
        "imagination_encoder.gmap_pos_embeddings.0.weight",
        "imagination_sap_head.net.0.weight",
        "imagination_fuse_linear.net.0.weight",
    ] {
        let g = grads.get(vars[key].as_tensor()).unwrap_or_else(|| panic!("no gradient for {key}"));
        let norm = g.sqr().and_then(|t| t.sum_all()).and_then(|t| t.to_scalar::<f32>()).expect("norm");
        assert!(norm > 0.0 && norm.is_finite(), "{key}: gradient norm {norm}");
    }
}

/// SALI started from DUET: γ is exactly 0.5 (the paper's fixed value), so the dynamic and fixed forms agree bit for
/// bit, and the checkpoint loads with and without the γ head.
#[test]
fn sali_from_duet_starts_at_gamma_one_half() {
    let cfg = Config::tiny();
    let duet_weights = Weights::random(11, 0.1, &Device::Cpu);
    GlocalTextPathNavCMT::load(duet_weights.root(), &cfg).expect("duet");
    let init = sali_policy::sali_init_from_duet(&duet_weights.loaded_tensors()).expect("init");
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("sali.safetensors");
    candle_core::safetensors::save(&init, &path).expect("save");
    let dynamic = SaliPolicy::from_safetensors(&path, &cfg, SaliConfig::default(), &Device::Cpu).expect("dynamic");
    let fixed = SaliPolicy::from_safetensors(&path, &cfg, SaliConfig { gamma: Gamma::Fixed(0.5) }, &Device::Cpu)
        .expect("fixed ignores the γ head");
    let inp = step_inputs(&cfg, 5);
    let imag = imagination(&cfg, 9, vec![1, 1, 1]);
    let a = dynamic.forward_navigation(&text(dynamic.duet()), &inp, Some(&imag)).expect("dynamic step");
    let b = fixed.forward_navigation(&text(fixed.duet()), &inp, Some(&imag)).expect("fixed step");
    assert_eq!(row(a.gamma.as_ref().expect("gamma")), vec![0.5]);
    assert_eq!(bits(&a.navigation.fused_logits), bits(&b.navigation.fused_logits));

    let mut missing = init.clone();
    missing.remove("imagination_sap_head.net.0.weight");
    candle_core::safetensors::save(&missing, &path).expect("save");
    let err = SaliPolicy::from_safetensors(&path, &cfg, SaliConfig::default(), &Device::Cpu).expect_err("missing");
    assert!(err.to_string().contains("imagination_sap_head.net.0.weight"), "{err}");
    let mut duet_only = duet_weights.loaded_tensors();
    duet_only.remove("global_sap_head.net.0.weight");
    let err = sali_policy::sali_init_from_duet(&duet_only).expect_err("no head");
    assert!(err.to_string().contains("global_sap_head.net.0.weight"), "{err}");
}

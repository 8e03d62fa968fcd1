//! Exactness against the tensors DUET's own code recorded (`shared/reference/duet-small*`).

use std::collections::HashMap;

use candle_core::{Device, Tensor};
use sali_policy::duet::parity::{Tolerances, check_dir, check_dir_with};
use sali_policy::{Config, GlocalTextPathNavCMT, Weights};

use crate::common::shared;

fn check_reference(folder: &str) {
    let Some(dir) = shared(&format!("reference/{folder}")) else { return };
    let report = check_dir(&dir, Tolerances::default()).expect("reference folder loads and runs");
    println!("{report}");
    assert!(report.passed(), "{folder}: parity failed\n{report}");
    // Every recorded call of all three files was compared (3 steps in episode and batch, 1 in step).
    let fused = report.comparisons.iter().filter(|c| c.name.ends_with("fused_logits")).count();
    assert_eq!(fused, 7, "{report}");
}

#[test]
fn duet_small_r2r_matches_duet() {
    check_reference("duet-small");
}

#[test]
fn duet_small_reverie_matches_duet() {
    check_reference("duet-small-reverie");
}

fn reference_tensors(folder: &str) -> Option<(std::path::PathBuf, HashMap<String, Tensor>, Config)> {
    let dir = shared(&format!("reference/{folder}"))?;
    let tensors = candle_core::safetensors::load(dir.join("weights.safetensors"), &Device::Cpu).expect("weights");
    let cfg = Config::from_file(&dir.join("config.json")).expect("config");
    Some((dir, tensors, cfg))
}

/// A port that forgets one bias (the README's `no_bias` bug) must fail the parity check.
#[test]
fn dropped_bias_fails_parity() {
    let Some((dir, mut tensors, cfg)) = reference_tensors("duet-small") else { return };
    let key = "local_encoder.encoder.x_layers.0.visn_inter.dense.bias";
    let bias = tensors.get(key).expect("bias present");
    let zeros = bias.zeros_like().expect("zeros");
    tensors.insert(key.to_string(), zeros);
    let weights = Weights::from_tensors(tensors, &Device::Cpu);
    let model = GlocalTextPathNavCMT::load(weights.root(), &cfg).expect("loads");
    let report = check_dir_with(&model, &dir, Tolerances::default()).expect("runs");
    assert!(!report.passed(), "a dropped bias went unnoticed:\n{report}");
    // The local branch is wrong by far more than the tolerance; the text is untouched.
    assert!(report.max_diff("vp_embeds") > 1e-2, "{report}");
    assert!(report.max_diff("txt_embeds") <= 2e-5, "{report}");
}

/// Dropping GASA (sprel w = 0, b = 0) must also be caught, on the global branch.
#[test]
fn dropped_gasa_fails_parity() {
    let Some((dir, mut tensors, cfg)) = reference_tensors("duet-small") else { return };
    for key in ["global_encoder.sprel_linear.weight", "global_encoder.sprel_linear.bias"] {
        let z = tensors[key].zeros_like().expect("zeros");
        tensors.insert(key.to_string(), z);
    }
    let weights = Weights::from_tensors(tensors, &Device::Cpu);
    let model = GlocalTextPathNavCMT::load(weights.root(), &cfg).expect("loads");
    let report = check_dir_with(&model, &dir, Tolerances::default()).expect("runs");
    assert!(!report.passed());
    assert!(report.max_diff("gmap_embeds") > 1e-2, "{report}");
    assert!(report.max_diff("vp_embeds") <= 2e-5, "{report}");
}

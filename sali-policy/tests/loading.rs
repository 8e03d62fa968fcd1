//! Loading errors and key layout: missing key, wrong shape, wrong dtype, unused keys, bad inputs.

use std::collections::HashMap;

use candle_core::{DType, Device, Tensor};
use sali_policy::expected_keys;
use sali_policy::{Config, GlocalTextPathNavCMT, PolicyError, Weights};

use crate::common::shared;

fn small() -> Option<(HashMap<String, Tensor>, Config)> {
    let dir = shared("reference/duet-small")?;
    let tensors = candle_core::safetensors::load(dir.join("weights.safetensors"), &Device::Cpu).expect("weights");
    Some((tensors, Config::from_file(&dir.join("config.json")).expect("config")))
}

fn load(tensors: HashMap<String, Tensor>, cfg: &Config) -> Result<GlocalTextPathNavCMT, PolicyError> {
    let weights = Weights::from_tensors(tensors, &Device::Cpu);
    let model = GlocalTextPathNavCMT::load(weights.root(), cfg)?;
    weights.ensure_all_used()?;
    Ok(model)
}

#[test]
fn missing_key_is_named() {
    let Some((mut t, cfg)) = small() else { return };
    t.remove("global_encoder.encoder.x_layers.1.visn_output.LayerNorm.bias");
    let err = load(t, &cfg).expect_err("a key is missing");
    assert!(
        matches!(&err, PolicyError::MissingWeight { key } if key == "global_encoder.encoder.x_layers.1.visn_output.LayerNorm.bias"),
        "{err}"
    );
}

#[test]
fn wrong_shape_names_key_and_shapes() {
    let Some((mut t, cfg)) = small() else { return };
    let key = "img_embeddings.loc_linear.weight";
    t.insert(key.into(), Tensor::zeros((64, 6), DType::F32, &Device::Cpu).expect("zeros"));
    let err = load(t, &cfg).expect_err("wrong shape");
    match &err {
        PolicyError::WeightShape { key: k, expected, found } => {
            assert_eq!(k, key);
            assert_eq!(expected, &vec![64, 7]);
            assert_eq!(found, &vec![64, 6]);
        }
        other => panic!("unexpected error {other}"),
    }
    assert!(err.to_string().contains("[64, 7]") && err.to_string().contains("[64, 6]"), "{err}");
}

#[test]
fn wrong_dtype_is_named() {
    let Some((mut t, cfg)) = small() else { return };
    let key = "embeddings.word_embeddings.weight";
    let half = t[key].to_dtype(DType::F16).expect("f16");
    t.insert(key.into(), half);
    let err = load(t, &cfg).expect_err("wrong dtype");
    assert!(matches!(&err, PolicyError::WeightDtype { key: k, found, .. } if k == key && found == "f16"), "{err}");
}

#[test]
fn unused_key_is_reported() {
    let Some((mut t, cfg)) = small() else { return };
    t.insert("og_head.net.0.weight".into(), Tensor::zeros((64, 64), DType::F32, &Device::Cpu).expect("zeros"));
    let err = load(t, &cfg).expect_err("an R2R config does not use og_head");
    assert!(matches!(&err, PolicyError::UnusedWeights { count: 1, first } if first == "og_head.net.0.weight"), "{err}");
}

#[test]
fn wrong_config_gives_shape_error_through_mmap() {
    let Some(dir) = shared("reference/duet-small") else { return };
    let cfg = Config {
        num_x_layers: 2,
        hidden_size: 64,
        intermediate_size: 128, // the file has 256
        ..Config::from_file(&dir.join("config.json")).expect("config")
    };
    let err = GlocalTextPathNavCMT::from_safetensors(&dir.join("weights.safetensors"), &cfg, &Device::Cpu)
        .expect_err("intermediate size differs");
    assert!(
        matches!(&err, PolicyError::WeightShape { expected, found, .. } if expected[0] == 128 && found[0] == 256),
        "{err}"
    );
}

#[test]
fn missing_and_corrupt_files_are_typed_errors() {
    let cfg = Config::tiny();
    let dir = tempfile::tempdir().expect("tempdir");
    let absent = dir.path().join("absent.safetensors");
    let err = GlocalTextPathNavCMT::from_safetensors(&absent, &cfg, &Device::Cpu).expect_err("absent");
    assert!(matches!(err, PolicyError::Io { .. }), "{err}");
    let garbage = dir.path().join("garbage.safetensors");
    std::fs::write(&garbage, b"\x10\x00\x00\x00\x00\x00\x00\x00{not json at all").expect("write");
    let err = GlocalTextPathNavCMT::from_safetensors(&garbage, &cfg, &Device::Cpu).expect_err("garbage");
    assert!(matches!(err, PolicyError::Safetensors { .. }), "{err}");
    let err = Config::from_json(r#"{"hidden_act": "relu"}"#).expect_err("relu");
    assert!(matches!(err, PolicyError::Config(_)), "{err}");
    let err = Config::from_json(r#"{"hidden_size": 100, "num_attention_heads": 12}"#).expect_err("100 % 12");
    assert!(err.to_string().contains("multiple"), "{err}");
}

/// The model asks for exactly DUET's full-size R2R and REVERIE state dicts (names and shapes).
#[test]
fn full_size_keys_match_duet_state_dict() {
    for (file, cfg) in [
        ("r2r_state_dict_keys.txt", Config::default()),
        ("reverie_state_dict_keys.txt", Config { obj_feat_size: 768, ..Config::default() }),
    ] {
        let Some(path) = shared(&format!("reference/duet-keys/{file}")) else { continue };
        let text = std::fs::read_to_string(&path).expect("key list");
        let mut want = std::collections::BTreeMap::new();
        for line in text.lines().filter(|l| !l.starts_with('#') && !l.trim().is_empty()) {
            let mut parts = line.split('\t');
            let name = parts.next().expect("name").to_string();
            let shape: Vec<usize> = serde_json::from_str(parts.next().expect("shape")).expect("shape json");
            want.insert(name, shape);
        }
        let got = expected_keys(|vb| GlocalTextPathNavCMT::load(vb, &cfg)).expect("keys");
        assert_eq!(got, want, "{file}");
        let params: usize = got.values().map(|s| s.iter().product::<usize>()).sum();
        let expect = if cfg.has_objects() { 181_082_118 } else { 180_489_221 };
        assert_eq!(params, expect, "{file}");
    }
}

/// Random weights saved to safetensors and memory-mapped back give bit-identical outputs.
#[test]
fn random_weights_round_trip_through_safetensors() {
    let cfg = Config::tiny();
    let weights = Weights::random(3, 0.05, &Device::Cpu);
    let model = GlocalTextPathNavCMT::load(weights.root(), &cfg).expect("random model");
    let tensors = weights.loaded_tensors();
    assert_eq!(tensors.len(), weights.used_keys().len());
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("tiny.safetensors");
    candle_core::safetensors::save(&tensors, &path).expect("save");
    let mapped = GlocalTextPathNavCMT::from_safetensors(&path, &cfg, &Device::Cpu).expect("mmap load");
    let ids = Tensor::new(&[[2i64, 5, 7, 3]], &Device::Cpu).expect("ids");
    let masks = Tensor::new(&[[1u8, 1, 1, 0]], &Device::Cpu).expect("masks");
    let flat = |m: &GlocalTextPathNavCMT| {
        let t = m.forward_language(&ids, &masks).expect("language").txt_embeds;
        t.flatten_all().and_then(|t| t.to_vec1::<f32>()).expect("vec")
    };
    let (a, b) = (flat(&model), flat(&mapped));
    assert_eq!(a, b);
    // Seeded: the same seed gives the same weights, another seed other weights.
    let other = GlocalTextPathNavCMT::load(Weights::random(4, 0.05, &Device::Cpu).root(), &cfg).expect("seed 4");
    assert_ne!(a, flat(&other));
    let same = GlocalTextPathNavCMT::load(Weights::random(3, 0.05, &Device::Cpu).root(), &cfg).expect("seed 3");
    assert_eq!(a, flat(&same));
}

//! `convert`: DUET's on-disk checkpoint to safetensors, exactly the reference weights.

use candle_core::{Device, Tensor};
use sali_policy::checkpoint::{convert, model_key};
use sali_policy::weights::read_safetensors_metadata;
use sali_policy::{Config, PolicyError};

use crate::common::shared;

fn bits(t: &Tensor) -> Vec<u32> {
    t.flatten_all().and_then(|t| t.to_vec1::<f32>()).expect("f32").into_iter().map(f32::to_bits).collect()
}

#[test]
fn converts_duet_checkpoint_to_the_reference_weights() {
    let Some(dir) = shared("reference/duet-small") else { return };
    let cfg = Config::from_file(&dir.join("config.json")).expect("config");
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("converted.safetensors");
    let report = convert(&dir.join("checkpoint.pt"), &out, &cfg).expect("converts");
    let ours = candle_core::safetensors::load(&out, &Device::Cpu).expect("written file loads");
    let theirs = candle_core::safetensors::load(dir.join("weights.safetensors"), &Device::Cpu).expect("reference");
    let mut a: Vec<_> = ours.keys().collect();
    let mut b: Vec<_> = theirs.keys().collect();
    a.sort();
    b.sort();
    assert_eq!(a, b);
    assert_eq!(report.written, theirs.len());
    assert!(report.dropped.is_empty(), "{:?}", report.dropped);
    for (k, t) in &theirs {
        assert_eq!(ours[k].dims(), t.dims(), "{k}");
        assert_eq!(bits(&ours[k]), bits(t), "{k}");
    }
    let meta = read_safetensors_metadata(&out).expect("metadata");
    let back = Config::from_json(&meta["config"]).expect("config in metadata");
    assert_eq!(back, cfg);
}

#[test]
fn converter_checks_against_the_config() {
    let Some(dir) = shared("reference/duet-small") else { return };
    let cfg = Config { num_x_layers: 3, ..Config::from_file(&dir.join("config.json")).expect("config") };
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("x.safetensors");
    let err = convert(&dir.join("checkpoint.pt"), &out, &cfg).expect_err("the checkpoint has 2 x-layers");
    assert!(matches!(&err, PolicyError::MissingWeight { key } if key.contains("x_layers.2")), "{err}");
    assert!(!out.exists(), "nothing is written on error");
}

#[test]
fn converter_rejects_non_checkpoints() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let bad = tmp.path().join("bad.pt");
    std::fs::write(&bad, b"definitely not a zip").expect("write");
    let err = convert(&bad, &tmp.path().join("o.safetensors"), &Config::tiny()).expect_err("not a zip");
    assert!(matches!(err, PolicyError::Checkpoint { .. }), "{err}");
    let err =
        convert(&tmp.path().join("absent.pt"), &tmp.path().join("o.safetensors"), &Config::tiny()).expect_err("absent");
    assert!(matches!(err, PolicyError::Io { .. }), "{err}");
}

#[test]
fn stored_keys_map_to_model_keys() {
    assert_eq!(model_key("vln_bert.embeddings.LayerNorm.bias"), "embeddings.LayerNorm.bias");
    assert_eq!(model_key("module.vln_bert.global_sap_head.net.0.weight"), "global_sap_head.net.0.weight");
    assert_eq!(model_key("bert.lang_encoder.layer.0.output.dense.bias"), "lang_encoder.layer.0.output.dense.bias");
    assert_eq!(model_key("sap_fuse_linear.net.3.bias"), "sap_fuse_linear.net.3.bias");
}

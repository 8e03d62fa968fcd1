//! `convert`: DUET's on-disk checkpoint to safetensors, exactly the reference weights.

use candle_core::{Device, Tensor};
use sali_policy::duet::checkpoint::{convert, model_key};
use sali_policy::read_safetensors_metadata;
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

#[test]
fn reads_the_fuzz_seed_checkpoint() {
    // fuzz/seeds/make_checkpoint_seed.py: a contiguous 2x3 tensor and a strided view of 2 elements.
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz/seeds/checkpoint/tiny.pt");
    let tensors = sali_policy::duet::checkpoint::read_state_dict(&path).expect("the seed reads");
    let mut values: Vec<(String, Vec<f32>)> =
        tensors.into_iter().map(|(k, t)| (k, t.flatten_all().and_then(|t| t.to_vec1()).expect("f32"))).collect();
    // A pickled dict's order is not the state dict's contract (the converter writes keys sorted).
    values.sort_by(|a, b| a.0.cmp(&b.0));
    assert_eq!(
        values,
        [
            ("module.vln_bert.a.weight".to_string(), vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]),
            ("module.vln_bert.b.bias".to_string(), vec![-2.0, -4.0]),
        ]
    );
}

#[test]
fn a_pickle_claiming_more_elements_than_its_storage_is_refused_before_allocating() {
    // Shapes of 2^70 (overflows usize) and 2^40 elements (stride 0) over a 6-element storage.
    for name in ["huge_shape.pt", "huge_count.pt"] {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data").join(name);
        let err = sali_policy::duet::checkpoint::read_state_dict(&path).expect_err(name);
        // Refused either by candle's shape conversion or by our element count against the storage; both name the
        // tensor, and neither allocates the claimed size (the test would abort on a 2^40-element buffer).
        let text = err.to_string();
        assert!(matches!(err, PolicyError::Checkpoint { .. }) && text.contains("tensor `"), "{name}: {text}");
        assert!(
            text.contains("more elements than its 6-element storage") || text.contains("conversion error"),
            "{name}: {text}"
        );
    }
}

#[test]
fn a_safetensors_header_longer_than_the_file_is_refused() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let path = tmp.path().join("huge.safetensors");
    let mut bytes = (1u64 << 60).to_le_bytes().to_vec();
    bytes.extend_from_slice(b"{}");
    std::fs::write(&path, &bytes).expect("write");
    let err = read_safetensors_metadata(&path).expect_err("2^60-byte header");
    assert!(matches!(err, PolicyError::Safetensors { .. }), "{err}");
    let err = sali_policy::Weights::from_safetensors(&path, &Device::Cpu).expect_err("2^60-byte header");
    assert!(matches!(err, PolicyError::Safetensors { .. }), "{err}");
    // A tensor whose offsets reach past the end of the data.
    let header = br#"{"w":{"dtype":"F32","shape":[1048576,1048576],"data_offsets":[0,4398046511104]}}"#;
    let mut bytes = (header.len() as u64).to_le_bytes().to_vec();
    bytes.extend_from_slice(header);
    bytes.extend_from_slice(&[0; 16]);
    std::fs::write(&path, &bytes).expect("write");
    let err = sali_policy::Weights::from_safetensors(&path, &Device::Cpu).expect_err("tensor larger than the file");
    assert!(matches!(err, PolicyError::Safetensors { .. }), "{err}");
}

#[test]
fn fuzz_regressions_of_the_checkpoint_reader_are_typed_errors() {
    // Every input that once crashed `fuzz/` target `checkpoint`: a persistent storage id with 4 fields, on which
    // candle's pickle reader indexed past the tuple; a LONG1 of 9 bytes, on which it shifted past 64 bits.
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz/regressions/checkpoint");
    let mut seen = 0;
    for entry in std::fs::read_dir(&dir).expect("fuzz/regressions/checkpoint") {
        let path = entry.expect("entry").path();
        let err = sali_policy::duet::checkpoint::read_state_dict(&path).expect_err("a broken checkpoint");
        assert!(matches!(err, PolicyError::Checkpoint { .. }), "{}: {err}", path.display());
        seen += 1;
    }
    assert!(seen >= 1);
}

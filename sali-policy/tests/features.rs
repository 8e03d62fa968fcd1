//! The feature file: round trip, unknown ids, malformed and truncated files, wrong widths.

use std::path::{Path, PathBuf};

use candle_core::Device;
use sali_policy::PolicyError;
use sali_policy::{FeatureFile, FeatureWriter, ObjectRecord};

const D: usize = 5;
const C: usize = 3;

fn view_values(seed: usize) -> (Vec<f32>, Vec<f32>) {
    let fts = (0..36 * D).map(|i| (seed * 1000 + i) as f32 * 0.5).collect();
    let sem = (0..36 * C).map(|i| ((seed + i) % 7) as f32 / 7.0).collect();
    (fts, sem)
}

fn object(id: &str, v: f32) -> ObjectRecord {
    ObjectRecord { id: id.into(), feature: vec![v; D], direction: [v, -v / 10.0], size: [64.0, 48.0 * v] }
}

/// Two scans, three viewpoints; the middle one has no objects.
fn write_sample(dir: &Path) -> PathBuf {
    let mut w = FeatureWriter::new(D, C);
    w.set_metadata("encoder", "{\"feature_size\":5}").unwrap();
    let (f0, s0) = view_values(0);
    let (f1, s1) = view_values(1);
    let (f2, s2) = view_values(2);
    w.push("scanA", "vp0", &f0, &s0, &[object("7", 1.0), object("12", 2.0)]).unwrap();
    w.push("scanA", "vp1", &f1, &s1, &[]).unwrap();
    w.push("scanB", "vp0", &f2, &s2, &[object("3", 3.0)]).unwrap();
    let path = dir.join("features.safetensors");
    w.write(&path).unwrap();
    path
}

#[test]
fn round_trip_returns_what_was_written() {
    let dir = tempfile::tempdir().unwrap();
    let file = FeatureFile::open(&write_sample(dir.path())).unwrap();
    assert_eq!(file.feature_size(), D);
    assert_eq!(file.viewpoints().len(), 3);
    assert_eq!(file.metadata().get("encoder").map(String::as_str), Some("{\"feature_size\":5}"));
    for (k, (scan, vp)) in [("scanA", "vp0"), ("scanA", "vp1"), ("scanB", "vp0")].iter().enumerate() {
        let (fts, sem) = view_values(k);
        let got = file.view_features(scan, vp).unwrap();
        assert_eq!(got.dims(), &[36, D]);
        assert_eq!(got.flatten_all().unwrap().to_vec1::<f32>().unwrap(), fts);
        let got = file.view_semantics(scan, vp).unwrap().expect("histograms were written");
        assert_eq!(got.flatten_all().unwrap().to_vec1::<f32>().unwrap(), sem);
    }
    let objs = file.object_features("scanA", "vp0").unwrap();
    assert_eq!(objs.ids, ["7", "12"]);
    assert_eq!(objs.features.dims(), &[2, D]);
    assert_eq!(objs.features.to_vec2::<f32>().unwrap()[1], vec![2.0; D]);
    assert_eq!(objs.directions[1], [2.0, -0.2]);
    let loc = objs.loc_fts(0.5, 0.0, &Device::Cpu).unwrap().to_vec2::<f32>().unwrap();
    // DUET's obj_loc_fts: angle features of (heading - base), then h/480, w/640, their product.
    let want = [0.5f32.sin(), 0.5f32.cos(), (-0.1f32).sin(), (-0.1f32).cos(), 0.1, 0.1, 0.01];
    for (g, w) in loc[0].iter().zip(want) {
        assert!((g - w).abs() < 1e-6, "{:?}", loc[0]);
    }
    let none = file.object_features("scanA", "vp1").unwrap();
    assert!(none.is_empty());
    assert_eq!(none.features.dims(), &[0, D]);
    assert_eq!(file.object_features("scanB", "vp0").unwrap().ids, ["3"]);
}

#[test]
fn unknown_scan_or_viewpoint_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let file = FeatureFile::open(&write_sample(dir.path())).unwrap();
    let err = file.view_features("scanA", "nowhere").unwrap_err();
    assert!(
        matches!(&err, PolicyError::UnknownViewpoint { scan, viewpoint, .. } if scan == "scanA" && viewpoint == "nowhere")
    );
    assert!(err.to_string().contains("nowhere"));
    assert!(matches!(file.object_features("scanC", "vp0"), Err(PolicyError::UnknownViewpoint { .. })));
    assert!(!file.contains("scanB", "vp1"));
}

#[test]
fn truncated_and_malformed_files_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_sample(dir.path());
    let bytes = std::fs::read(&path).unwrap();
    let bad = dir.path().join("bad.safetensors");
    // Cut inside the data, inside the header, and inside the length prefix.
    for cut in [bytes.len() - 4, 40, 5] {
        std::fs::write(&bad, &bytes[..cut]).unwrap();
        let err = FeatureFile::open(&bad).unwrap_err();
        assert!(matches!(err, PolicyError::Safetensors { .. }), "cut at {cut}: {err}");
    }
    // A header length far beyond the file: refused before anything of that size is read.
    let mut huge = bytes.clone();
    huge[..8].copy_from_slice(&(u64::MAX / 2).to_le_bytes());
    std::fs::write(&bad, &huge).unwrap();
    assert!(matches!(FeatureFile::open(&bad), Err(PolicyError::Safetensors { .. })));
    // Valid safetensors, but not a feature file.
    let t = candle_core::Tensor::zeros((2, 2), candle_core::DType::F32, &Device::Cpu).unwrap();
    candle_core::safetensors::save(&std::collections::HashMap::from([("x".to_string(), t)]), &bad).unwrap();
    let err = FeatureFile::open(&bad).unwrap_err();
    assert!(matches!(err, PolicyError::FeatureFile { .. }), "{err}");
    // Missing file.
    assert!(matches!(FeatureFile::open(&dir.path().join("absent")), Err(PolicyError::Io { .. })));
}

#[test]
fn wrong_feature_width_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_sample(dir.path());
    let file = FeatureFile::open(&path).unwrap();
    assert!(matches!(file.ensure_feature_size(768), Err(PolicyError::FeatureSize { expected: 768, found: D, .. })));
    file.ensure_feature_size(D).unwrap();
    // A file whose metadata claims another width than its tensors hold.
    let bytes = std::fs::read(&path).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header = std::str::from_utf8(&bytes[8..8 + n]).unwrap();
    let forged = header.replace("\"feature_size\":\"5\"", "\"feature_size\":\"6\"");
    assert_ne!(forged, header, "the header spells feature_size as expected");
    let mut out = (forged.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(forged.as_bytes());
    out.extend_from_slice(&bytes[8 + n..]);
    let bad = dir.path().join("wide.safetensors");
    std::fs::write(&bad, out).unwrap();
    assert!(matches!(FeatureFile::open(&bad), Err(PolicyError::FeatureSize { expected: 6, found: 5, .. })));
}

#[test]
fn writer_refuses_bad_rows_and_writes_atomically() {
    let mut w = FeatureWriter::new(D, C);
    let (f, s) = view_values(0);
    assert!(w.push("s", "v", &f[1..], &s, &[]).is_err());
    let mut nan = f.clone();
    nan[3] = f32::NAN;
    assert!(w.push("s", "v", &nan, &s, &[]).is_err());
    let mut short = object("1", 1.0);
    short.feature.pop();
    assert!(w.push("s", "v", &f, &s, &[short]).is_err());
    w.push("s", "v", &f, &s, &[]).unwrap();
    assert!(w.push("s", "v", &f, &s, &[]).is_err(), "a viewpoint twice");
    assert!(w.set_metadata("viewpoints", "[]").is_err());
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("f.safetensors");
    w.write(&path).unwrap();
    let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(names.len(), 1, "no temporary file is left: {names:?}");
    assert_eq!(FeatureFile::open(&path).unwrap().viewpoints(), &[("s".to_string(), "v".to_string())]);
}

#[test]
fn the_fuzz_seed_feature_file_reads_back_whole() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("seed.safetensors");
    sali_policy::fuzzing::tiny_feature_file(&path).expect("seed written");
    sali_policy::fuzzing::read_feature_file(&path).expect("seed reads");
    // A truncated copy is an error, not a panic.
    let bytes = std::fs::read(&path).expect("read");
    std::fs::write(&path, &bytes[..bytes.len() / 2]).expect("write");
    assert!(sali_policy::fuzzing::read_feature_file(&path).is_err());
}

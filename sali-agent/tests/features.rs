//! The semantic-histogram baseline source on the fixture world.

use std::path::Path;
use std::sync::Arc;

use sali_agent::{AgentError, FeatureSource, HISTOGRAM_RAW_DIM, HistogramConfig, SemanticHistogramFeatures};
use sali_env::WorldData;

fn data() -> Arc<WorldData> {
    Arc::new(WorldData::from_dir(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/world")).expect("world"))
}

#[test]
fn padded_histograms_are_class_fractions_and_projections_are_seeded() {
    let data = data();
    let scan = data.scans().next().expect("scan").to_owned();
    let vp = data.scan(&scan).expect("scan").graph().id(0).to_owned();
    let padded = SemanticHistogramFeatures::new(data.clone(), None, HistogramConfig::default()).expect("source");
    let f = padded.features(&scan, &vp).expect("features");
    f.validate(&scan, &vp, 64).expect("valid");
    for ix in 0..36 {
        let row = f.view(ix);
        let classes: f32 = row[..41].iter().sum();
        assert!((classes - 1.0).abs() < 1e-4, "view {ix}: class fractions sum to {classes}");
        assert!(row[HISTOGRAM_RAW_DIM..].iter().all(|&v| v == 0.0), "view {ix}: padding is not zero");
    }
    assert_ne!(f.view(0), f.view(18), "a view looking down and one at the horizon look the same");

    let small = |seed| {
        SemanticHistogramFeatures::new(data.clone(), None, HistogramConfig { dim: 16, seed, ..Default::default() })
            .expect("source")
    };
    let (a, b, c) = (small(3), small(3), small(4));
    let fa = a.features(&scan, &vp).expect("a");
    assert_eq!(fa.views.len(), 36 * 16);
    assert_eq!(fa, b.features(&scan, &vp).expect("b"));
    assert_ne!(fa, c.features(&scan, &vp).expect("c"));

    let err = padded.features(&scan, "nowhere").expect_err("unknown viewpoint");
    assert!(matches!(err, AgentError::UnknownViewpoint { .. }), "{err}");
    let err = padded.features("NoScan", &vp).expect_err("unknown scan");
    assert!(matches!(err, AgentError::UnknownScan { .. }), "{err}");
}

#[test]
fn a_feature_file_serves_views_and_objects_in_duets_layout() {
    use sali_policy::{FeatureFile, FeatureWriter, ObjectRecord};
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("features.safetensors");
    let d = 3;
    let mut writer = FeatureWriter::new(d, 0);
    let views: Vec<f32> = (0..36 * d).map(|i| i as f32 * 0.5).collect();
    let objects: Vec<ObjectRecord> = (0..3)
        .map(|k| ObjectRecord {
            id: format!("obj{k}"),
            feature: vec![k as f32; d],
            direction: [0.25 * k as f32, -0.1],
            size: [64.0, 48.0 * (k + 1) as f32],
        })
        .collect();
    writer.push("scanA", "vp1", &views, &[], &objects).expect("push");
    writer.push("scanA", "vp2", &vec![1.0; 36 * d], &[], &[]).expect("push");
    writer.write(&path).expect("write");

    let source = sali_agent::FileFeatures::new(FeatureFile::open(&path).expect("open"), 2);
    assert_eq!(source.dim(), d);
    let f = source.features("scanA", "vp1").expect("vp1");
    f.validate("scanA", "vp1", d).expect("valid");
    assert_eq!(f.views, views);
    // At most `max_objects`, in the file's order; DUET's box features put the height first.
    assert_eq!(f.objects.iter().map(|o| o.obj_id.as_str()).collect::<Vec<_>>(), ["obj0", "obj1"]);
    let o = &f.objects[1];
    assert_eq!(o.feature, vec![1.0; d]);
    assert_eq!((o.heading as f32, o.elevation as f32), (0.25, -0.1));
    assert_eq!(o.box_fts, [96.0 / 480.0, 64.0 / 640.0, 96.0 * 64.0 / (480.0 * 640.0)]);
    assert!(source.features("scanA", "vp2").expect("vp2").objects.is_empty());
    let err = source.features("scanA", "nowhere").expect_err("unknown viewpoint");
    assert!(matches!(err, AgentError::UnknownViewpoint { ref viewpoint, .. } if viewpoint == "nowhere"), "{err}");
}

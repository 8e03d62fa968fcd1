//! The semantic-histogram baseline source on the fixture world.

use std::path::Path;
use std::sync::Arc;

use sali_agent::{AgentError, FeatureSource, HISTOGRAM_RAW_DIM, HistogramConfig, SemanticHistogramFeatures};
use sali_env::stream::WorldData;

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

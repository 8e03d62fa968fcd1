//! Bad input gives a typed error naming the item, never a panic or silent garbage.

use sali_graph::{
    Candidate, GraphError, HybridMemory, ImaginedId, ImaginedNodeSpec, MemoryConfig, NodeRef, PanoramaHandle,
    PanoramaTokens, PruningConfig, RealNodeId, SampleInput, build_policy_inputs,
};

use crate::imagination::{at_a, memory_at_a, pano_a};

fn fresh() -> HybridMemory {
    HybridMemory::new("A", MemoryConfig::default()).expect("memory")
}

#[test]
fn non_finite_positions_and_angles() {
    let mut obs = at_a();
    obs.position_in_world[1] = f64::NAN;
    assert_eq!(fresh().update_graph(&obs), Err(GraphError::NonFinite { what: "position", item: "A".into() }));
    let mut obs = at_a();
    obs.candidates[0].position_in_world[2] = f64::INFINITY;
    assert_eq!(fresh().update_graph(&obs), Err(GraphError::NonFinite { what: "candidate position", item: "B".into() }));
    let mut obs = at_a();
    obs.heading = f64::NAN;
    assert!(matches!(
        fresh().update_graph(&obs),
        Err(GraphError::NonFinite { item, .. }) if item == "A"
    ));
}

#[test]
fn malformed_candidate_lists() {
    let mut obs = at_a();
    obs.candidates.push(Candidate { viewpoint_id: "A".into(), position_in_world: [0.0; 3] });
    assert_eq!(fresh().update_graph(&obs), Err(GraphError::SelfCandidate { viewpoint: "A".into() }));
    let mut obs = at_a();
    obs.candidates.push(obs.candidates[0].clone());
    assert_eq!(
        fresh().update_graph(&obs),
        Err(GraphError::DuplicateCandidate { viewpoint: "A".into(), candidate: "B".into() })
    );
}

#[test]
fn record_step_needs_an_observed_viewpoint() {
    let mut m = fresh();
    assert_eq!(m.record_step(0, &at_a(), &pano_a()), Err(GraphError::UnknownViewpoint { viewpoint: "A".into() }));
}

#[test]
fn panorama_shapes_and_values() {
    let obs = at_a();
    let mut m = fresh();
    m.update_graph(&obs).expect("update_graph");
    let bad = |tokens: PanoramaTokens<'_>, m: &mut HybridMemory| m.record_step(0, &obs, &tokens);
    let three = [1.0f32, 2.0, 3.0];
    let ragged = PanoramaTokens { embeds: &three, dim: 2, view_lens: 1, obj_lens: 0 };
    assert!(matches!(bad(ragged, &mut m), Err(GraphError::BadPanorama { viewpoint, .. }) if viewpoint == "A"));
    let four = [1.0f32; 4];
    let too_long = PanoramaTokens { embeds: &four, dim: 2, view_lens: 2, obj_lens: 1 };
    assert!(matches!(bad(too_long, &mut m), Err(GraphError::BadPanorama { .. })));
    let empty = PanoramaTokens { embeds: &four, dim: 2, view_lens: 0, obj_lens: 0 };
    assert!(matches!(bad(empty, &mut m), Err(GraphError::BadPanorama { .. })));
    let zero_dim = PanoramaTokens { embeds: &[], dim: 0, view_lens: 1, obj_lens: 0 };
    assert!(matches!(bad(zero_dim, &mut m), Err(GraphError::BadPanorama { .. })));
    let nan = [1.0f32, f32::NAN, 0.0, 0.0];
    let with_nan = PanoramaTokens { embeds: &nan, dim: 2, view_lens: 2, obj_lens: 0 };
    assert_eq!(bad(with_nan, &mut m), Err(GraphError::NonFinite { what: "panorama embedding", item: "A".into() }));
    // Padding rows past the valid length may hold anything.
    let padded = [1.0f32, 0.0, 0.0, 1.0, f32::NAN, f32::NAN];
    let ok = PanoramaTokens { embeds: &padded, dim: 2, view_lens: 2, obj_lens: 0 };
    assert_eq!(bad(ok, &mut m), Ok(()));
    let wider = [1.0f32; 6];
    let other_dim = PanoramaTokens { embeds: &wider, dim: 3, view_lens: 2, obj_lens: 0 };
    assert_eq!(
        bad(other_dim, &mut m),
        Err(GraphError::DimensionMismatch { what: "panorama embedding", item: "A".into(), expected: 2, got: 3 })
    );
}

#[test]
fn more_candidates_than_view_tokens() {
    let obs = at_a();
    let mut m = fresh();
    m.update_graph(&obs).expect("update_graph");
    let two = [1.0f32, 0.0];
    let tokens = PanoramaTokens { embeds: &two, dim: 2, view_lens: 0, obj_lens: 1 };
    assert!(matches!(m.record_step(0, &obs, &tokens), Err(GraphError::BadPanorama { .. })));
}

#[test]
fn inputs_need_samples_and_embeddings() {
    assert_eq!(build_policy_inputs(&[]), Err(GraphError::EmptyBatch));
    let obs = at_a();
    let mut m = fresh();
    m.update_graph(&obs).expect("update_graph");
    let sample = SampleInput { memory: &m, observation: &obs, panorama: pano_a() };
    assert_eq!(build_policy_inputs(&[sample]), Err(GraphError::MissingEmbedding { viewpoint: "A".into() }));
    let other = fresh();
    let sample = SampleInput { memory: &other, observation: &obs, panorama: pano_a() };
    assert_eq!(build_policy_inputs(&[sample]), Err(GraphError::UnknownViewpoint { viewpoint: "A".into() }));
}

#[test]
fn bad_imagination_proposals() {
    let mut m = memory_at_a(PruningConfig::default());
    let b = NodeRef::Real(m.graph().node("B").expect("B"));
    let spec = |parent, feature: Vec<f32>, position: [f64; 3]| ImaginedNodeSpec {
        parent,
        position_in_world: position,
        feature,
        panorama: PanoramaHandle(0),
    };
    assert_eq!(
        m.imagine(spec(NodeRef::Imagined(ImaginedId(9)), vec![0.0, 1.0], [0.0; 3])),
        Err(GraphError::UnknownImagined { id: 9 })
    );
    assert_eq!(
        m.imagine(spec(NodeRef::Real(RealNodeId(5)), vec![0.0, 1.0], [0.0; 3])),
        Err(GraphError::NodeIndexOutOfRange { index: 5, len: 2 })
    );
    assert_eq!(
        m.imagine(spec(b, vec![0.0, f32::NAN], [0.0; 3])),
        Err(GraphError::NonFinite { what: "imagined feature", item: "child of B".into() })
    );
    assert_eq!(
        m.imagine(spec(b, vec![0.0, 1.0], [f64::NAN, 0.0, 0.0])),
        Err(GraphError::NonFinite { what: "imagined position", item: "child of B".into() })
    );
    assert_eq!(
        m.imagine(spec(b, vec![0.0, 1.0, 2.0], [0.0; 3])),
        Err(GraphError::DimensionMismatch { what: "imagined feature", item: "child of B".into(), expected: 2, got: 3 })
    );
    assert!(m.imagination().is_empty(), "failed proposals leave no trace");
}

#[test]
fn bad_configuration_and_json() {
    let config = MemoryConfig { pruning: PruningConfig { merge_threshold: f64::NAN, max_imagined: 4 } };
    assert!(matches!(HybridMemory::new("A", config), Err(GraphError::InvalidConfig { .. })));
    assert!(matches!(HybridMemory::from_json("{\"graph\": 3}"), Err(GraphError::Serialization { .. })));
    assert!(matches!(HybridMemory::from_json("not json"), Err(GraphError::Serialization { .. })));
}

/// Edits one field of a valid memory's JSON and loads it.
fn corrupted(edit: impl FnOnce(&mut serde_json::Value)) -> sali_graph::Result<HybridMemory> {
    let mut m = memory_at_a(PruningConfig::default());
    let b = NodeRef::Real(m.graph().node("B").expect("B"));
    m.imagine(ImaginedNodeSpec {
        parent: b,
        position_in_world: [0.0, 3.5, 0.0],
        feature: vec![0.0, 1.0],
        panorama: PanoramaHandle(0),
    })
    .expect("imagine");
    let mut json: serde_json::Value = serde_json::from_str(&m.to_json().expect("to_json")).expect("json");
    edit(&mut json);
    HybridMemory::from_json(&json.to_string())
}

#[test]
fn corrupt_memory_json_is_refused() {
    assert!(corrupted(|_| {}).is_ok(), "the untouched JSON loads");
    type Edit = Box<dyn FnOnce(&mut serde_json::Value)>;
    let cases: Vec<(&str, Edit)> = vec![
        (
            "missing position",
            Box::new(|j| {
                j["graph"]["positions"].as_array_mut().expect("positions").pop();
            }),
        ),
        ("duplicate id", Box::new(|j| j["graph"]["ids"][1] = "A".into())),
        ("edge out of range", Box::new(|j| j["graph"]["edges"][0][1] = 9.into())),
        (
            "ragged floyd",
            Box::new(|j| {
                j["graph"]["floyd"]["dist"][0].as_array_mut().expect("row").pop();
            }),
        ),
        (
            "imagined parent from the future",
            Box::new(|j| {
                j["imagination"]["nodes"]["0"]["parent"] = serde_json::json!({"Imagined": 5});
            }),
        ),
        ("cap exceeded", Box::new(|j| j["config"]["pruning"]["max_imagined"] = 0.into())),
    ];
    for (what, edit) in cases {
        // The graph part is checked while serde reads it, so its complaint arrives through serde.
        match corrupted(edit) {
            Err(GraphError::CorruptMemory { .. }) => {}
            Err(GraphError::Serialization { reason }) if reason.starts_with("corrupt memory") => {}
            other => panic!("{what}: {other:?}"),
        }
    }
}

#[test]
fn unknown_nodes_in_queries() {
    let m = memory_at_a(PruningConfig::default());
    assert_eq!(m.graph().node("Z"), Err(GraphError::UnknownViewpoint { viewpoint: "Z".into() }));
    assert_eq!(m.kind(NodeRef::Imagined(ImaginedId(3))), Err(GraphError::UnknownImagined { id: 3 }));
    assert_eq!(
        m.graph().distance(RealNodeId(0), RealNodeId(7)),
        Err(GraphError::NodeIndexOutOfRange { index: 7, len: 2 })
    );
    assert_eq!(m.nearest_navigable(ImaginedId(0)), Err(GraphError::UnknownImagined { id: 0 }));
}

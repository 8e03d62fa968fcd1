//! JSON export: the picture snapshot says what the memory holds, and the lossless form round-trips.

use sali_graph::{
    ExportConfig, HybridMemory, ImaginedNodeSpec, MemorySnapshot, NodeKind, NodeRef, PanoramaHandle, PruningConfig,
    SampleInput, build_policy_inputs,
};

use crate::imagination::{at_a, memory_at_a, pano_a};

fn imagined_memory() -> HybridMemory {
    let mut m = memory_at_a(PruningConfig::default());
    let b = NodeRef::Real(m.graph().node("B").expect("B"));
    m.record_stop_prob(m.graph().node("A").expect("A"), 0.25).expect("stop prob");
    m.imagine(ImaginedNodeSpec {
        parent: b,
        position_in_world: [0.0, 3.5, 0.0],
        feature: vec![0.0, 1.0],
        panorama: PanoramaHandle(11),
    })
    .expect("imagine");
    m.imagine(ImaginedNodeSpec {
        parent: b,
        position_in_world: [0.0, 2.3, 0.0],
        feature: vec![1.0, 0.1],
        panorama: PanoramaHandle(12),
    })
    .expect("attach");
    m
}

#[test]
fn snapshot_lists_nodes_edges_and_imagination() {
    let m = imagined_memory();
    let snap = m.snapshot(ExportConfig::default()).expect("snapshot");
    assert_eq!(snap.start_vp, "A");
    assert_eq!(snap.current.as_deref(), Some("A"));
    let kinds: Vec<_> = snap.nodes.iter().map(|n| (n.viewpoint.as_str(), n.kind)).collect();
    assert_eq!(kinds, vec![("A", NodeKind::Current), ("B", NodeKind::Navigable)]);
    assert_eq!(snap.nodes[0].step_id, 1);
    assert_eq!(snap.nodes[0].stop_prob, Some(0.25));
    assert_eq!(snap.nodes[1].imagined_merges, 1);
    assert_eq!(snap.nodes[1].imagined_panoramas, vec![PanoramaHandle(12)]);
    assert!(snap.nodes.iter().all(|n| n.feature.is_none()));
    assert_eq!(snap.edges.len(), 1);
    assert_eq!((snap.edges[0].a.as_str(), snap.edges[0].b.as_str()), ("A", "B"));
    assert_eq!(snap.edges[0].euclidean, 2.0);
    assert_eq!(snap.distances.len(), 1);
    assert_eq!(snap.imagined.len(), 1);
    let i0 = &snap.imagined[0];
    assert_eq!(i0.parent, "B");
    assert_eq!(i0.nearest_navigable.as_deref(), Some("B"));
    assert_eq!(i0.edge_to_parent, 1.5);

    let json = m.snapshot_json(ExportConfig { include_features: true }).expect("json");
    let back: MemorySnapshot = serde_json::from_str(&json).expect("parse snapshot");
    assert_eq!(back.nodes[0].feature.as_deref(), Some(&[0.5f32, 0.5][..]));
    assert_eq!(back.imagined[0].feature.as_deref(), Some(&[0.0f32, 1.0][..]));
    assert!(json.contains("\"kind\": \"navigable\""), "{json}");
}

#[test]
fn lossless_json_round_trip_gives_the_same_inputs() {
    let m = imagined_memory();
    let json = m.to_json().expect("to_json");
    let back = HybridMemory::from_json(&json).expect("from_json");
    assert_eq!(back, m);
    let obs = at_a();
    let build = |mem: &HybridMemory| {
        build_policy_inputs(&[SampleInput { memory: mem, observation: &obs, panorama: pano_a() }]).expect("inputs")
    };
    assert_eq!(build(&back), build(&m));
    // The id lookup is rebuilt, so the restored memory keeps working.
    assert_eq!(back.graph().node("B"), m.graph().node("B"));
}

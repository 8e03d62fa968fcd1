//! Imagination nodes on a hand-checked line world A (0,0) - B (0,2) - C (0,4): pruning outcomes,
//! the cap, nearest navigable nodes and hybrid distances, with expected values worked out by hand.

use sali_graph::{
    Candidate, GraphError, HybridMemory, ImagineOutcome, ImaginedId, ImaginedNodeSpec, MemoryConfig, NodeKind, NodeRef,
    Observation, PanoramaHandle, PanoramaTokens, PruningConfig, RealNodeId, SampleInput, build_policy_inputs,
};

pub fn at_a() -> Observation {
    Observation {
        viewpoint: "A".into(),
        position_in_world: [0.0, 0.0, 0.0],
        heading: 0.0,
        elevation: 0.0,
        candidates: vec![Candidate { viewpoint_id: "B".into(), position_in_world: [0.0, 2.0, 0.0] }],
    }
}

/// Tokens of the panorama at A: row 0 (candidate B) = [1, 0], row 1 = [0, 1]; A's mean is [0.5, 0.5].
pub const TOKENS_A: [f32; 4] = [1.0, 0.0, 0.0, 1.0];

pub fn pano_a() -> PanoramaTokens<'static> {
    PanoramaTokens { embeds: &TOKENS_A, dim: 2, view_lens: 2, obj_lens: 0 }
}

/// A memory standing at A after its first step, with B navigable.
pub fn memory_at_a(pruning: PruningConfig) -> HybridMemory {
    let mut m = HybridMemory::new("A", MemoryConfig { pruning }).expect("memory");
    m.update_graph(&at_a()).expect("update_graph");
    m.record_step(0, &at_a(), &pano_a()).expect("record_step");
    m
}

fn b(m: &HybridMemory) -> RealNodeId {
    m.graph().node("B").expect("B")
}

fn spec(parent: NodeRef, position: [f64; 3], feature: [f32; 2], pano: u64) -> ImaginedNodeSpec {
    ImaginedNodeSpec { parent, position_in_world: position, feature: feature.to_vec(), panorama: PanoramaHandle(pano) }
}

#[test]
fn a_far_node_is_inserted_with_its_edge_and_level() {
    let mut m = memory_at_a(PruningConfig::default());
    let out = m.imagine(spec(NodeRef::Real(b(&m)), [0.0, 3.5, 0.0], [0.0, 1.0], 7)).expect("imagine");
    assert_eq!(out, ImagineOutcome::Inserted { id: ImaginedId(0), evicted: None });
    let node = m.imagination().get(ImaginedId(0)).expect("node");
    assert_eq!(node.edge_to_parent, 1.5);
    assert_eq!(node.level, 1);
    assert_eq!(node.panoramas, vec![PanoramaHandle(7)]);
    assert_eq!(m.kind(NodeRef::Imagined(ImaginedId(0))), Ok(NodeKind::Imagined));
    assert_eq!(m.nearest_navigable(ImaginedId(0)), Ok(Some(b(&m))));
    assert_eq!(m.action_targets(), vec![b(&m)], "imagined nodes are never action targets");
}

#[test]
fn a_close_similar_imagined_node_is_merged_and_stays_imagined() {
    let mut m = memory_at_a(PruningConfig::default());
    m.imagine(spec(NodeRef::Real(b(&m)), [0.0, 3.5, 0.0], [0.0, 1.0], 1)).expect("first");
    // cos = 1, MSE = 0.1^2 / 3: criterion 0.99667 > 0.5.
    let out = m.imagine(spec(NodeRef::Real(b(&m)), [0.0, 3.6, 0.0], [0.0, 3.0], 2)).expect("second");
    let ImagineOutcome::MergedIntoImagined { id, criterion } = out else {
        panic!("expected a merge into the imagined node, got {out:?}");
    };
    assert_eq!(id, ImaginedId(0));
    assert!((criterion - (1.0 - 0.01 / 3.0)).abs() < 1e-9);
    let node = m.imagination().get(id).expect("node");
    assert_eq!(node.feature, vec![0.0, 2.0], "mean of both features");
    assert_eq!(node.position_in_world, [0.0, 3.5, 0.0], "the existing node is kept");
    assert_eq!(node.panoramas, vec![PanoramaHandle(1), PanoramaHandle(2)]);
    assert_eq!(m.imagination().len(), 1);
}

#[test]
fn a_node_matching_a_navigable_node_is_attached_and_the_node_stays_navigable() {
    let mut m = memory_at_a(PruningConfig::default());
    let before = m.graph().node_embed(b(&m)).expect("embed");
    let out = m.imagine(spec(NodeRef::Real(b(&m)), [0.0, 2.3, 0.0], [1.0, 0.1], 3)).expect("imagine");
    assert!(matches!(out, ImagineOutcome::MergedIntoNavigable { node, .. } if node == b(&m)), "{out:?}");
    assert_eq!(m.kind(NodeRef::Real(b(&m))), Ok(NodeKind::Navigable));
    let att = m.imagination().attachment(b(&m)).expect("attachment");
    assert_eq!(att.feature, vec![1.0, 0.05]);
    assert_eq!(att.panoramas, vec![PanoramaHandle(3)]);
    assert_eq!(m.graph().node_embed(b(&m)).expect("embed"), before, "DUET embedding untouched");
    assert!(m.imagination().is_empty());
}

#[test]
fn a_node_matching_the_current_node_is_dropped() {
    let mut m = memory_at_a(PruningConfig::default());
    let a = m.graph().node("A").expect("A");
    let out = m.imagine(spec(NodeRef::Real(b(&m)), [0.0, 0.1, 0.0], [0.5, 0.5], 4)).expect("imagine");
    assert!(matches!(out, ImagineOutcome::AbsorbedByVisited { node, .. } if node == a), "{out:?}");
    assert!(m.imagination().is_empty());
    assert_eq!(out.resulting_node(), Some(NodeRef::Real(a)));
}

#[test]
fn visited_and_current_nodes_cannot_be_parents() {
    let mut m = memory_at_a(PruningConfig::default());
    let a = m.graph().node("A").expect("A");
    let err = m.imagine(spec(NodeRef::Real(a), [5.0, 5.0, 0.0], [0.0, 1.0], 0)).expect_err("current parent");
    assert_eq!(err, GraphError::InvalidParent { parent: "A".into(), kind: "current" });
}

#[test]
fn the_cap_evicts_the_oldest_leaf() {
    let mut m = memory_at_a(PruningConfig { merge_threshold: 0.5, max_imagined: 2 });
    let bn = NodeRef::Real(b(&m));
    let far = |k: f64| [10.0 * k, 10.0, 0.0];
    m.imagine(spec(bn, far(1.0), [0.0, 1.0], 0)).expect("0");
    m.imagine(spec(bn, far(2.0), [0.0, 1.0], 1)).expect("1");
    let out = m.imagine(spec(bn, far(3.0), [0.0, 1.0], 2)).expect("2");
    assert_eq!(out, ImagineOutcome::Inserted { id: ImaginedId(2), evicted: Some(ImaginedId(0)) });
    let ids: Vec<_> = m.imagination().nodes().map(|n| n.id.0).collect();
    assert_eq!(ids, vec![1, 2]);
}

#[test]
fn the_cap_rejects_when_only_ancestors_remain() {
    let mut m = memory_at_a(PruningConfig { merge_threshold: 0.5, max_imagined: 2 });
    let bn = NodeRef::Real(b(&m));
    m.imagine(spec(bn, [10.0, 0.0, 0.0], [0.0, 1.0], 0)).expect("0");
    let p1 = NodeRef::Imagined(ImaginedId(0));
    m.imagine(spec(p1, [20.0, 0.0, 0.0], [0.0, 1.0], 1)).expect("1");
    let p2 = NodeRef::Imagined(ImaginedId(1));
    // Node 0 has a child and node 1 is the parent: nothing can go.
    let out = m.imagine(spec(p2, [30.0, 0.0, 0.0], [0.0, 1.0], 2)).expect("2");
    assert_eq!(out, ImagineOutcome::Rejected);
    assert_eq!(m.imagination().len(), 2);
    let mut none = memory_at_a(PruningConfig { merge_threshold: 0.5, max_imagined: 0 });
    let bn = NodeRef::Real(b(&none));
    assert_eq!(none.imagine(spec(bn, [9.0, 9.0, 0.0], [0.0, 1.0], 0)), Ok(ImagineOutcome::Rejected));
}

/// B's imagined child I0 at (0, 3.5) and I0's child I1 at (1, 3.5): every distance by hand.
#[test]
fn hybrid_distances_and_policy_inputs() {
    let mut m = memory_at_a(PruningConfig::default());
    let bn = NodeRef::Real(b(&m));
    let a = NodeRef::Real(m.graph().node("A").expect("A"));
    m.imagine(spec(bn, [0.0, 3.5, 0.0], [0.0, 1.0], 0)).expect("I0");
    let i0 = NodeRef::Imagined(ImaginedId(0));
    m.imagine(spec(i0, [1.0, 3.5, 0.0], [1.0, -1.0], 1)).expect("I1");
    let i1 = NodeRef::Imagined(ImaginedId(1));
    assert_eq!(m.imagination().get(ImaginedId(1)).expect("I1").level, 2);
    assert_eq!(m.hybrid_distance(a, i0), Ok((3.5, 2)));
    assert_eq!(m.hybrid_distance(i1, a), Ok((4.5, 3)));
    assert_eq!(m.hybrid_distance(i0, i1), Ok((1.0, 1)));
    assert_eq!(m.hybrid_distance(bn, i1), Ok((2.5, 2)));

    let obs = at_a();
    let inputs =
        build_policy_inputs(&[SampleInput { memory: &m, observation: &obs, panorama: pano_a() }]).expect("inputs");
    assert_eq!(inputs.imag_ids, vec![vec![ImaginedId(0), ImaginedId(1)]]);
    assert_eq!(inputs.imag_masks.data, vec![1, 1]);
    assert_eq!(inputs.imag_step_ids.data, vec![0, 0]);
    assert_eq!(inputs.imag_img_embeds.data, vec![0.0, 1.0, 1.0, -1.0]);
    assert_eq!(inputs.imag_pair_dists.data, vec![0.0, 1.0, 1.0, 0.0]);
    // gmap order [stop, A, B]: stop column 0, then hybrid distances to A and B.
    assert_eq!(inputs.imag_gmap_dists.data, vec![0.0, 3.5, 1.5, 0.0, 4.5, 2.5]);
    assert_eq!(inputs.imag_nearest_gmap_idx.data, vec![2, 2]);
    // Joint order [stop, A, B, I0, I1]; A - B is 2 m.
    #[rustfmt::skip]
    let joint = vec![
        0.0, 0.0, 0.0, 0.0, 0.0,
        0.0, 0.0, 2.0, 3.5, 4.5,
        0.0, 2.0, 0.0, 1.5, 2.5,
        0.0, 3.5, 1.5, 0.0, 1.0,
        0.0, 4.5, 2.5, 1.0, 0.0,
    ];
    assert_eq!(inputs.hybrid_pair_dists().data, joint);
    assert_eq!(inputs.hybrid_masks().data, vec![1, 1, 1, 1, 1]);
    let row1 = &inputs.imag_pos_fts.data[7..14];
    let h = (1.0f64 / 3.5f64.hypot(1.0)).asin() as f32;
    let expect = [h.sin(), h.cos(), 0.0, 1.0, (3.5f64.hypot(1.0) / 30.0) as f32, (4.5 / 30.0) as f32, 0.3];
    for (got, want) in row1.iter().zip(expect) {
        assert!((got - want).abs() < 1e-6, "{row1:?} vs {expect:?}");
    }
}

#[test]
fn clearing_keeps_ids_growing() {
    let mut m = memory_at_a(PruningConfig::default());
    let bn = NodeRef::Real(b(&m));
    m.imagine(spec(bn, [0.0, 3.5, 0.0], [0.0, 1.0], 0)).expect("I0");
    m.imagine(spec(bn, [0.0, 2.3, 0.0], [1.0, 0.1], 1)).expect("attach");
    m.clear_imagination();
    assert!(m.imagination().is_empty());
    assert!(m.imagination().attachment(b(&m)).is_none());
    let out = m.imagine(spec(bn, [0.0, 3.5, 0.0], [0.0, 1.0], 2)).expect("again");
    assert_eq!(out, ImagineOutcome::Inserted { id: ImaginedId(1), evicted: None });
}

/// Two samples with 1 and 0 imagination nodes: the second one's imagination slots are padding.
#[test]
fn batches_pad_the_imagination_part() {
    let mut with = memory_at_a(PruningConfig::default());
    let bn = NodeRef::Real(b(&with));
    with.imagine(spec(bn, [0.0, 3.5, 0.0], [0.0, 1.0], 0)).expect("I0");
    let without = memory_at_a(PruningConfig::default());
    let obs = at_a();
    let sample = |memory| SampleInput { memory, observation: &obs, panorama: pano_a() };
    let inputs = build_policy_inputs(&[sample(&with), sample(&without)]).expect("inputs");
    assert_eq!(inputs.imag_masks.shape, vec![2, 1]);
    assert_eq!(inputs.imag_masks.data, vec![1, 0]);
    assert_eq!(inputs.imag_nearest_gmap_idx.data, vec![2, -2]);
    assert_eq!(inputs.imag_ids, vec![vec![ImaginedId(0)], vec![]]);
    assert_eq!(inputs.hybrid_masks().data, vec![1, 1, 1, 1, 1, 1, 1, 0]);
    let joint = inputs.hybrid_pair_dists();
    assert_eq!(joint.shape, vec![2, 4, 4]);
    assert_eq!(joint.get(&[0, 3, 1]), Some(3.5));
    assert_eq!(joint.get(&[1, 3, 1]), Some(0.0), "padding is 0");
    assert_eq!(joint.get(&[1, 1, 2]), Some(2.0), "the real part is the sample's own");
}

#[test]
fn imagination_only_attaches_the_imagined_feature_alone() {
    let mut m = memory_at_a(PruningConfig::default());
    let node = b(&m);
    m.attach_imagined(node, vec![0.0, 4.0], PanoramaHandle(5)).expect("attach");
    let att = m.imagination().attachment(node).expect("attachment");
    assert_eq!(att.feature, vec![0.0, 4.0], "no average with B's real embedding [1, 0]");
    m.attach_imagined(node, vec![2.0, 0.0], PanoramaHandle(6)).expect("second");
    let att = m.imagination().attachment(node).expect("attachment");
    assert_eq!(att.feature, vec![1.0, 2.0], "two imagined features average");
    assert_eq!(att.panoramas, vec![PanoramaHandle(5), PanoramaHandle(6)]);
    assert_eq!(m.imagination().len(), 0, "no imagination node is created");

    let a = m.graph().node("A").expect("A");
    let err = m.attach_imagined(a, vec![0.0, 1.0], PanoramaHandle(7)).expect_err("A is current");
    assert!(err.to_string().contains('A'), "{err}");
    assert!(m.attach_imagined(node, vec![f32::NAN, 0.0], PanoramaHandle(8)).is_err());
    assert!(matches!(
        m.attach_imagined(node, vec![1.0], PanoramaHandle(9)),
        Err(GraphError::DimensionMismatch { expected: 2, got: 1, .. })
    ));
}

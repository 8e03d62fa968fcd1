//! Property tests of the memory on seeded random worlds explored the way DUET explores.

use proptest::prelude::*;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use sali_graph::{
    HybridMemory, ImagineOutcome, ImaginedNodeSpec, MemoryConfig, NodeKind, NodeRef, PanoramaHandle, PolicyInputs,
    PruningConfig, RealNodeId, SampleInput, UNKNOWN_DISTANCE, build_policy_inputs, euclidean,
};

use crate::common::world::{Explorer, World};

const DIM: usize = 8;

fn inputs(ex: &Explorer) -> PolicyInputs {
    build_policy_inputs(&[SampleInput { memory: &ex.memory, observation: &ex.obs, panorama: ex.panorama() }])
        .expect("policy inputs")
}

/// The real-node part of the inputs: everything DUET's policy reads.
fn real_part(p: &PolicyInputs) -> impl PartialEq + std::fmt::Debug + '_ {
    (
        (
            &p.gmap_vpids,
            &p.gmap_img_embeds,
            &p.gmap_step_ids,
            &p.gmap_pos_fts,
            &p.gmap_masks,
            &p.gmap_pair_dists,
            &p.gmap_visited_masks,
            &p.no_vp_left,
        ),
        (&p.vp_cand_vpids, &p.vp_img_embeds, &p.vp_pos_fts, &p.vp_masks, &p.vp_nav_masks, &p.vp_cand_gmap_idx),
    )
}

/// A proposal near a random possible parent; half of them copy an existing feature (plus noise)
/// so that merges of every kind happen.
fn proposal(memory: &HybridMemory, rng: &mut ChaCha8Rng) -> Option<ImaginedNodeSpec> {
    let mut parents: Vec<NodeRef> = memory.action_targets().into_iter().map(NodeRef::Real).collect();
    parents.extend(memory.imagination().nodes().map(|n| NodeRef::Imagined(n.id)));
    if parents.is_empty() {
        return None;
    }
    let parent = parents[rng.random_range(0..parents.len())];
    let base = memory.position(parent).expect("parent position");
    let position = [base[0] + rng.random_range(-2.0..2.0), base[1] + rng.random_range(-2.0..2.0), base[2]];
    let feature = if rng.random_bool(0.5) {
        let mut f = memory.feature(parent).unwrap_or_else(|_| vec![0.5; DIM]);
        f.iter_mut().for_each(|v| *v += rng.random_range(-0.05f32..0.05));
        f
    } else {
        (0..DIM).map(|_| rng.random_range(-1.0f32..1.0)).collect()
    };
    Some(ImaginedNodeSpec {
        parent,
        position_in_world: position,
        feature,
        panorama: PanoramaHandle(rng.random_range(0..1000)),
    })
}

fn check_outcome(
    before: &HybridMemory,
    after: &HybridMemory,
    spec: &ImaginedNodeSpec,
    outcome: ImagineOutcome,
    cap: usize,
) -> usize {
    let (n0, n1) = (before.imagination().len(), after.imagination().len());
    assert!(n1 <= cap, "cap {cap} exceeded: {n1}");
    match outcome {
        ImagineOutcome::Inserted { id, evicted } => {
            assert_eq!(n1, n0 + 1 - usize::from(evicted.is_some()));
            assert_eq!(after.kind(NodeRef::Imagined(id)), Ok(NodeKind::Imagined));
            if let Some(e) = evicted {
                assert!(after.imagination().get(e).is_err());
            }
        }
        ImagineOutcome::MergedIntoImagined { id, criterion } => {
            assert_eq!(n1, n0);
            assert!(criterion > after.config().pruning.merge_threshold);
            assert_eq!(after.kind(NodeRef::Imagined(id)), Ok(NodeKind::Imagined));
            let old = &before.imagination().get(id).expect("merged node existed").feature;
            let new = &after.imagination().get(id).expect("merged node kept").feature;
            for ((o, s), m) in old.iter().zip(&spec.feature).zip(new) {
                assert_eq!(*m, 0.5 * (o + s), "merged feature is the mean");
            }
        }
        ImagineOutcome::MergedIntoNavigable { node, criterion } => {
            assert_eq!(n1, n0);
            assert!(criterion > after.config().pruning.merge_threshold);
            assert_eq!(after.kind(NodeRef::Real(node)), Ok(NodeKind::Navigable));
            let merges = |m: &HybridMemory| m.imagination().attachment(node).map_or(0, |a| a.merges);
            assert_eq!(merges(after), merges(before) + 1);
        }
        ImagineOutcome::AbsorbedByVisited { node, .. } => {
            assert_eq!(n1, n0);
            assert!(after.graph().is_visited(node));
        }
        ImagineOutcome::Rejected => {
            assert_eq!(n1, n0);
            assert!(n0 >= cap);
        }
    }
    match outcome {
        ImagineOutcome::Inserted { evicted: None, .. } => 0,
        ImagineOutcome::Inserted { evicted: Some(_), .. } => 1,
        ImagineOutcome::MergedIntoImagined { .. } => 2,
        ImagineOutcome::MergedIntoNavigable { .. } => 3,
        ImagineOutcome::AbsorbedByVisited { .. } => 4,
        ImagineOutcome::Rejected => 5,
    }
}

fn check_distances(memory: &HybridMemory) {
    let g = memory.graph();
    let visited: Vec<RealNodeId> = (0..g.len()).map(RealNodeId).filter(|&n| g.is_visited(n)).collect();
    for &a in &visited {
        for &b in &visited {
            let (dab, dba) = (g.distance(a, b).expect("d"), g.distance(b, a).expect("d"));
            assert!((dab - dba).abs() <= 1e-9, "asymmetric {dab} vs {dba}");
        }
    }
    // Every pair of the map is known after each visit, and no path beats the straight line.
    for i in 0..g.len() {
        for j in 0..g.len() {
            let (a, b) = (RealNodeId(i), RealNodeId(j));
            let d = g.distance(a, b).expect("d");
            assert!(d < UNKNOWN_DISTANCE, "pair {i} {j} unknown");
            let straight = euclidean(g.position(a).expect("p"), g.position(b).expect("p"));
            assert!(d >= straight - 1e-9, "shorter than the straight line");
        }
    }
}

fn check_inputs(p: &PolicyInputs, memory: &HybridMemory) {
    let lg = p.gmap_masks.shape[1];
    let li = p.imag_masks.shape[1];
    for vp in p.gmap_vpids[0].iter().flatten() {
        memory.graph().node(vp).expect("gmap slots hold real viewpoints only");
    }
    let ids = &p.imag_ids[0];
    for m in 0..li {
        let me = NodeRef::Imagined(ids[m]);
        // The input builder's fast path agrees with the memory's reference query.
        for (k, vp) in p.gmap_vpids[0].iter().enumerate().skip(1) {
            let node = memory.graph().node(vp.as_deref().expect("vp")).expect("node");
            let (d, _) = memory.hybrid_distance(me, NodeRef::Real(node)).expect("distance");
            assert_eq!(p.imag_gmap_dists.data[m * lg + k], d as f32);
        }
        for (m2, &other) in ids.iter().enumerate() {
            if m2 != m {
                let (d, _) = memory.hybrid_distance(me, NodeRef::Imagined(other)).expect("distance");
                assert_eq!(p.imag_pair_dists.data[m * li + m2], d as f32);
            }
        }
        let k = p.imag_nearest_gmap_idx.data[m];
        if k == -1 {
            assert!(memory.action_targets().is_empty());
        } else {
            assert!(k >= 1 && (k as usize) < lg, "nearest index {k}");
            assert_eq!(p.gmap_visited_masks.data[k as usize], 0, "fused into a navigable node");
        }
        for m2 in 0..li {
            let (a, b) = (p.imag_pair_dists.data[m * li + m2], p.imag_pair_dists.data[m2 * li + m]);
            assert_eq!(a, b, "imagination pair distances are symmetric");
            assert!(a >= 0.0);
        }
    }
}

/// Explores, imagines and checks everything; returns how often each outcome occurred
/// (inserted, inserted with eviction, merged imagined, merged navigable, absorbed, rejected).
fn run(seed: u64, n: usize, steps: usize, per_step: usize, pruning: PruningConfig) -> [usize; 6] {
    let mut counts = [0; 6];
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let world = World::random(&mut rng, n, 12.0);
    let mut ex = Explorer::new(world, 0, DIM, MemoryConfig { pruning }, seed ^ 0x5a11);
    for _ in 0..steps {
        ex.record();
        check_distances(&ex.memory);
        let real_before = inputs(&ex);
        for target in ex.memory.action_targets() {
            assert_eq!(ex.memory.kind(NodeRef::Real(target)), Ok(NodeKind::Navigable));
        }
        for _ in 0..per_step {
            let Some(spec) = proposal(&ex.memory, &mut rng) else {
                break;
            };
            let before = ex.memory.clone();
            let outcome = ex.memory.imagine(spec.clone()).expect("imagine");
            counts[check_outcome(&before, &ex.memory, &spec, outcome, pruning.max_imagined)] += 1;
        }
        let with_imagination = inputs(&ex);
        assert_eq!(real_part(&real_before), real_part(&with_imagination), "imagination changed the real part");
        check_inputs(&with_imagination, &ex.memory);
        if rng.random_bool(0.5) {
            // Sometimes imagination survives the move, so parents turn visited under it.
            ex.memory.clear_imagination();
            assert_eq!(real_part(&inputs(&ex)), real_part(&real_before));
        }
        if !ex.move_random() {
            break;
        }
    }
    counts
}

/// Guards the property test against vacuity: its generator reaches every outcome.
#[test]
fn the_generator_reaches_every_outcome() {
    let mut total = [0; 6];
    for seed in 0..40 {
        let pruning = PruningConfig { merge_threshold: 0.5, max_imagined: (seed % 5) as usize };
        let counts = run(seed, 15, 8, 10, pruning);
        total.iter_mut().zip(counts).for_each(|(t, c)| *t += c);
    }
    assert!(total.iter().all(|&c| c > 0), "outcome counts {total:?}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn memory_invariants_hold(
        seed in any::<u64>(),
        n in 3usize..25,
        steps in 1usize..10,
        per_step in 0usize..12,
        max_imagined in 0usize..6,
        merge_threshold in -0.5f64..1.2,
    ) {
        run(seed, n, steps, per_step, PruningConfig { merge_threshold, max_imagined });
    }
}

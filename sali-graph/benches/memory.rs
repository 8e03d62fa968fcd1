//! One memory update plus input building at about 100 real and 16 imagined nodes (D = 768).
//!
//! World: a seeded 12 x 12 lattice 2 m apart (tests/common/world.rs), explored by teleporting to
//! random navigable nodes as DUET's actions do, until the map holds >= 100 real nodes.
//! Run: `CARGO_TARGET_DIR=target-graph cargo bench -p sali-graph --bench memory`.
//! The DUET side (its Python `GraphMap` on the same workload) is `benches/duet_peer.py`.

use std::hint::black_box;

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use sali_graph::{
    HybridMemory, ImagineOutcome, ImaginedNodeSpec, MemoryConfig, NodeRef, Observation, PanoramaHandle, PanoramaTokens,
    PruningConfig, SampleInput, build_policy_inputs,
};

// Shared with the property tests; each side uses part of it.
#[allow(dead_code)]
#[path = "../tests/common/world.rs"]
mod world;

use world::{Explorer, World};

const DIM: usize = 768;
const REAL: usize = 100;
const IMAGINED: usize = 16;

/// An explorer standing at its latest node with >= REAL real nodes, its step recorded.
fn explored(seed: u64) -> Explorer {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let world = World::grid(&mut rng, 12);
    let config = MemoryConfig { pruning: PruningConfig { merge_threshold: 0.5, max_imagined: IMAGINED } };
    let mut ex = Explorer::new(world, 0, DIM, config, seed);
    ex.record();
    while ex.memory.graph().len() < REAL {
        assert!(ex.move_random(), "the lattice has more than {REAL} nodes");
        ex.record();
    }
    ex
}

/// Fills the imagination up to N̄ with distinct nodes one metre beyond navigable nodes.
fn imagine_full(ex: &mut Explorer, rng: &mut ChaCha8Rng) {
    let targets = ex.memory.action_targets();
    let mut k = 0;
    while ex.memory.imagination().len() < IMAGINED {
        let parent = targets[k % targets.len()];
        k += 1;
        let p = ex.memory.graph().position(parent).expect("position");
        let spec = ImaginedNodeSpec {
            parent: NodeRef::Real(parent),
            position_in_world: [p[0] + 1.0, p[1] + 0.5 * (k as f64), p[2]],
            feature: (0..DIM).map(|_| rng.random_range(-1.0f32..1.0)).collect(),
            panorama: PanoramaHandle(k as u64),
        };
        ex.memory.imagine(spec).expect("imagine");
    }
}

/// The state before one step: the memory and the observation at the node the agent moves to.
fn before_step(ex: &Explorer) -> (HybridMemory, Observation) {
    let mut next = ex.clone();
    assert!(next.move_random(), "a node is left to visit");
    (ex.memory.clone(), next.obs)
}

/// The per-step work: DUET's graph update and bookkeeping at the new node, then every policy input.
fn step(memory: &mut HybridMemory, obs: &Observation, t: usize, pano: PanoramaTokens<'_>) -> usize {
    memory.update_graph(obs).expect("update_graph");
    memory.record_step(t, obs, &pano).expect("record_step");
    let inputs = build_policy_inputs(&[SampleInput { memory, observation: obs, panorama: pano }]).expect("inputs");
    inputs.gmap_masks.data.len() + inputs.imag_masks.data.len()
}

fn benches(c: &mut Criterion) {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let real_only = explored(1);
    let mut hybrid = real_only.clone();
    imagine_full(&mut hybrid, &mut rng);
    eprintln!(
        "bench state: {} real nodes, {} imagined, D = {DIM}",
        hybrid.memory.graph().len(),
        hybrid.memory.imagination().len()
    );

    let mut group = c.benchmark_group("memory");
    for (name, ex) in
        [("update+inputs/100 real + 16 imagined", &hybrid), ("update+inputs/100 real (DUET parity)", &real_only)]
    {
        let (memory, next_obs) = before_step(ex);
        // The same 36 x 768 tokens every time: drawing random numbers is not the memory's work.
        let pano = ex.panorama();
        group.bench_function(name, |b| {
            b.iter_batched(
                || memory.clone(),
                |mut memory| black_box(step(&mut memory, &next_obs, ex.t + 1, pano)),
                BatchSize::LargeInput,
            )
        });
    }
    group.bench_function("inputs only/100 real + 16 imagined", |b| {
        b.iter(|| {
            build_policy_inputs(&[SampleInput {
                memory: &hybrid.memory,
                observation: &hybrid.obs,
                panorama: hybrid.panorama(),
            }])
            .expect("inputs")
        })
    });
    group.bench_function("imagine one node at N̄ = 16 (prune scan + eviction)", |b| {
        let parent = hybrid.memory.action_targets()[0];
        let spec = ImaginedNodeSpec {
            parent: NodeRef::Real(parent),
            position_in_world: [50.0, 50.0, 0.0],
            feature: (0..DIM).map(|_| rng.random_range(-1.0f32..1.0)).collect(),
            panorama: PanoramaHandle(999),
        };
        b.iter_batched(
            || (hybrid.memory.clone(), spec.clone()),
            |(mut memory, spec)| {
                let out = memory.imagine(spec).expect("imagine");
                assert!(matches!(out, ImagineOutcome::Inserted { evicted: Some(_), .. }));
                black_box(memory)
            },
            BatchSize::LargeInput,
        )
    });
    group.finish();
}

criterion_group!(memory, benches);
criterion_main!(memory);

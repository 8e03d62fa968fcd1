//! The integration tests of sali-graph, one binary.

mod common;

// Exactness: replaying DUET's recorded rollouts reproduces its graph-side tensors.
mod reference;

// Exactness on larger maps: DUET's GraphMap on seeded random worlds (committed fixture).
mod floyd_worlds;

// Imagination nodes on a hand-checked world: pruning outcomes, cap, distances, inputs.
mod imagination;

// Bad input: typed errors naming the item.
mod errors;

// JSON export and round trip.
mod export;

// Property tests: cap, action targets, merge kinds, symmetric distances, real part untouched.
mod invariants;

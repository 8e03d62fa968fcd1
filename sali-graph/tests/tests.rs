//! The integration tests of sali-graph, one binary.

mod common;

// Exactness: replaying DUET's recorded rollouts reproduces its graph-side tensors.
mod reference;

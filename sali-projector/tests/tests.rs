//! The crate's one integration-test binary.

mod common;

// Every case of the shared Pathdreamer reference file (`SALI_PROJECTION_CASES` overrides its path).
mod reference;

// Round trips, column roll under heading changes, occlusion, fast locator vs atan2/acos (proptest).
mod properties;

// IMAGINE_SPEC / PROJECTION_CASES edge cases E1–E5, history tiers, structural map, bad input.
mod edge_cases;

// PNG readers and writers.
mod io;

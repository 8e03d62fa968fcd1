//! Helpers shared by the integration tests (each test binary uses some of them).
#![allow(dead_code)]

use std::sync::OnceLock;

use sali_env::world::{World, WorldConfig};

#[allow(unused_imports)]
pub use sali_testkit::{shared as shared_file, shared_dir};

/// A small world, generated once per test binary.
pub fn small_config(seed: u64) -> WorldConfig {
    WorldConfig {
        seed,
        train_houses: 2,
        val_unseen_houses: 2,
        test_houses: 1,
        paths_per_house: 8,
        val_seen_paths_per_house: 3,
        reverie_per_house: 4,
        ..WorldConfig::default()
    }
}

/// The world of [`small_config`]`(7)`.
pub fn small_world() -> &'static World {
    static WORLD: OnceLock<World> = OnceLock::new();
    WORLD.get_or_init(|| World::generate(&small_config(7)).expect("small world"))
}

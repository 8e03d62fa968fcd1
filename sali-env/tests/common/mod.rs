//! Helpers shared by the integration tests (each test binary uses some of them).
#![allow(dead_code)]

use std::path::PathBuf;
use std::sync::OnceLock;

use sali_env::world::{World, WorldConfig};

/// `$SALI_SHARED`, else `../shared` next to the workspace.
pub fn shared_dir() -> PathBuf {
    std::env::var_os("SALI_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared")))
}

/// A file under the shared directory, or `None` (with a printed reason) when it is absent; with
/// `SALI_REQUIRE_SHARED=1` an absent file fails the test instead.
pub fn shared_file(relative: &str) -> Option<PathBuf> {
    let path = shared_dir().join(relative);
    if path.exists() {
        return Some(path);
    }
    if std::env::var("SALI_REQUIRE_SHARED").is_ok_and(|v| v == "1") {
        panic!("SALI_REQUIRE_SHARED=1 but {} is absent", path.display());
    }
    eprintln!("skipping: {} is absent", path.display());
    None
}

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

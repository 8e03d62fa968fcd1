//! Test support shared by the workspace's crates: finding `../shared` and skipping (or failing) when a file is absent.
//!
//! Tests that read the shared data (the real Matterport/R2R/REVERIE files and the peers' reference outputs) find it
//! through `SALI_SHARED`, by default `../shared` beside the workspace. When a file is absent they print why and skip;
//! with `SALI_REQUIRE_SHARED=1` (as `.ci/run` sets) an absent file fails the test instead.

use std::path::PathBuf;

/// `$SALI_SHARED`, or `../shared` beside the workspace.
pub fn shared_dir() -> PathBuf {
    match std::env::var_os("SALI_SHARED") {
        Some(dir) => PathBuf::from(dir),
        // Every member crate sits one level below the workspace root, as this one does.
        None => PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared")),
    }
}

/// `path` if it exists; otherwise `None` after printing why, or a test failure under `SALI_REQUIRE_SHARED=1`.
pub fn existing_or_skip(path: PathBuf) -> Option<PathBuf> {
    if path.exists() {
        return Some(path);
    }
    let required = std::env::var("SALI_REQUIRE_SHARED").is_ok_and(|v| v == "1");
    assert!(!required, "SALI_REQUIRE_SHARED=1 but {} is missing", path.display());
    eprintln!("skipped: {} is missing (set SALI_SHARED to the shared directory)", path.display());
    None
}

/// The shared file or directory at `rel`, as [`existing_or_skip`] decides.
pub fn shared(rel: &str) -> Option<PathBuf> {
    existing_or_skip(shared_dir().join(rel))
}

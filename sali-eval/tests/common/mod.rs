//! Finding `../shared` (the real data and the peers' reference outputs) from tests.

use std::path::PathBuf;

/// `$SALI_SHARED`, or `../shared` beside the workspace.
pub fn shared_dir() -> PathBuf {
    match std::env::var_os("SALI_SHARED") {
        Some(dir) => PathBuf::from(dir),
        None => PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared")),
    }
}

/// The shared file at `rel`, or `None` (with the reason printed) when it is absent and absence is allowed.
/// With `SALI_REQUIRE_SHARED=1` (as in CI) a missing file fails the test.
pub fn shared(rel: &str) -> Option<PathBuf> {
    let path = shared_dir().join(rel);
    if path.exists() {
        return Some(path);
    }
    let required = std::env::var("SALI_REQUIRE_SHARED").is_ok_and(|v| v == "1");
    assert!(!required, "SALI_REQUIRE_SHARED=1 but {} is missing", path.display());
    eprintln!("skipped: {} is missing (set SALI_SHARED to the shared directory)", path.display());
    None
}

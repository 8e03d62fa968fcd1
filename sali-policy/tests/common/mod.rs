//! Finding `/work/shared` reference data from tests (`SALI_SHARED`, `SALI_REQUIRE_SHARED`).
#![allow(dead_code)]

use std::path::PathBuf;

/// The shared folder: `$SALI_SHARED`, else `../shared` beside the workspace root.
pub fn shared_dir() -> PathBuf {
    std::env::var_os("SALI_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared")))
}

/// `shared/<rel>` if it exists. Otherwise print why the test is skipped and return `None`, or fail
/// when `SALI_REQUIRE_SHARED=1`.
pub fn shared(rel: &str) -> Option<PathBuf> {
    let path = shared_dir().join(rel);
    if path.exists() {
        return Some(path);
    }
    let required = std::env::var("SALI_REQUIRE_SHARED").is_ok_and(|v| v == "1");
    assert!(!required, "SALI_REQUIRE_SHARED=1 but {} is missing", path.display());
    eprintln!("skipping: {} is missing (set SALI_SHARED)", path.display());
    None
}

//! Test support shared by the workspace's crates: finding `../shared` and skipping (or failing) when a file is absent.
//!
//! Tests that read the shared data (the real Matterport/R2R/REVERIE files and the peers' reference outputs) find it
//! through `SALI_SHARED`, by default `../shared` beside the workspace. When a file is absent they skip, and the first such
//! file is named once per test binary (visibly: not through the captured test output);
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
    announce_skip(&path);
    None
}

/// One line per test binary on the real stderr. The test harness captures `eprintln!` of passing tests, which
/// would make the skip silent; a write to the stderr handle itself is not captured.
fn announce_skip(path: &std::path::Path) {
    use std::io::Write as _;
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let binary = std::env::args().next().unwrap_or_default();
        let binary = std::path::Path::new(&binary).file_name().map(|n| n.to_string_lossy().into_owned());
        let _ = writeln!(
            std::io::stderr().lock(),
            "sali-testkit: {}: skipping the tests that need {} (missing; set SALI_SHARED to the shared directory)",
            binary.unwrap_or_default(),
            path.display()
        );
    });
}

/// The shared file or directory at `rel`, as [`existing_or_skip`] decides.
pub fn shared(rel: &str) -> Option<PathBuf> {
    existing_or_skip(shared_dir().join(rel))
}

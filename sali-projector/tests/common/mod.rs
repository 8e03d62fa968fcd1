//! Finding `/work/shared` files: `SALI_SHARED` (default `../shared` next to the workspace); a missing file
//! skips the test with a reason unless `SALI_REQUIRE_SHARED=1`, which makes it fail.

use std::path::PathBuf;

use nalgebra::Point3;
use sali_projector::{Block, BoxRoom};

/// Root of the shared folder.
pub fn shared_dir() -> PathBuf {
    std::env::var_os("SALI_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared")))
}

/// `path` if it exists; otherwise `None` after printing why (or a failure under `SALI_REQUIRE_SHARED=1`).
pub fn existing_or_skip(path: PathBuf) -> Option<PathBuf> {
    if path.is_file() {
        return Some(path);
    }
    let required = std::env::var("SALI_REQUIRE_SHARED").is_ok_and(|v| v == "1");
    assert!(!required, "SALI_REQUIRE_SHARED=1 but {} is missing", path.display());
    eprintln!("skipping: {} not found (set SALI_SHARED)", path.display());
    None
}

/// A 6 × 5 × 2.8 m room with two obstacles, used by several tests.
pub fn furnished_room() -> BoxRoom {
    let mut room = BoxRoom::new(Point3::new(-3.0, -2.0, 0.0), Point3::new(3.0, 3.0, 2.8));
    room.blocks.push(Block { min: Point3::new(1.0, 1.0, 0.0), max: Point3::new(2.0, 2.2, 0.9), class: 7 });
    room.blocks.push(Block { min: Point3::new(-2.5, -1.5, 0.0), max: Point3::new(-1.8, -0.2, 1.8), class: 11 });
    room
}

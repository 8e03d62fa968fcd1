//! Finding `/work/shared` files: `SALI_SHARED` (default `../shared` next to the workspace); a missing file
//! skips the test with a reason unless `SALI_REQUIRE_SHARED=1`, which makes it fail.

use nalgebra::Point3;
use sali_projector::{Block, BoxRoom};

#[allow(unused_imports)]
pub use sali_testkit::{existing_or_skip, shared_dir};

/// A 6 × 5 × 2.8 m room with two obstacles, used by several tests.
pub fn furnished_room() -> BoxRoom {
    let mut room = BoxRoom::new(Point3::new(-3.0, -2.0, 0.0), Point3::new(3.0, 3.0, 2.8));
    room.blocks.push(Block { min: Point3::new(1.0, 1.0, 0.0), max: Point3::new(2.0, 2.2, 0.9), class: 7 });
    room.blocks.push(Block { min: Point3::new(-2.5, -1.5, 0.0), max: Point3::new(-1.8, -0.2, 1.8), class: 11 });
    room
}

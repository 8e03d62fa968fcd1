//! The benchmark scene, shared by `benches/reproject.rs` and `examples/reproject_timing.rs` and restated in
//! `benches/numpy_peer.py`: a 6 × 5 × 2.8 m room with two obstacles, two source frames and one target.

use std::sync::Arc;

use nalgebra::Point3;
use sali_projector::{Block, BoxRoom, Channel, ChannelData, PanoFrame, PanoPose, PanoSize};

/// The room.
pub fn room() -> BoxRoom {
    let mut room = BoxRoom::new(Point3::new(-3.0, -2.0, 0.0), Point3::new(3.0, 3.0, 2.8));
    room.blocks.push(Block { min: Point3::new(1.0, 1.0, 0.0), max: Point3::new(2.0, 2.2, 0.9), class: 7 });
    room.blocks.push(Block { min: Point3::new(-2.5, -1.5, 0.0), max: Point3::new(-1.8, -0.2, 1.8), class: 11 });
    room
}

/// Source poses (x, y, z, heading rad) and the target pose.
pub const SOURCES: [[f64; 4]; 2] = [[-1.0, -0.5, 1.5, 0.0], [0.8, 0.3, 1.5, 0.7]];
pub const TARGET: [f64; 4] = [0.2, 1.2, 1.5, -0.4];

pub fn pose(p: [f64; 4]) -> PanoPose {
    PanoPose::new(Point3::new(p[0], p[1], p[2]), p[3]).expect("finite pose")
}

/// Frames with semantics and RGB (no instance channel: the numpy peer carries class + RGB too).
/// Shared (`Arc`): the history keeps a reference, as an agent's history keeps the frames it was given.
pub fn frames(size: PanoSize) -> Vec<Arc<PanoFrame>> {
    SOURCES
        .iter()
        .map(|&p| {
            let full = room().render(size, pose(p)).expect("render");
            let rgb = match &full.channels()[0].data {
                ChannelData::U8(d) => d.clone(),
                _ => Vec::new(),
            };
            PanoFrame::new(size, *full.pose(), full.depth_m().to_vec(), full.semantic().to_vec())
                .and_then(|f| f.with_channel(Channel::rgb(rgb)))
                .map(Arc::new)
                .expect("frame")
        })
        .collect()
}

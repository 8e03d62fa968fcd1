//! Minimum and median wall time of the benchmark's step (K = 2 frames into the history, then the splat into the
//! target), over many iterations, single-threaded (or with rayon): the numbers `benches/numpy_peer.py` prints for
//! numpy, so the two can be run alternately in one sitting on a noisy machine.
//!
//! `cargo run --release -p sali-projector --example reproject_timing -- [HEIGHT ...] [--iterations N] [--rayon]`

use std::sync::Arc;
use std::time::Instant;

use sali_projector::{FrameKind, Guidance, History, PanoSize, Splatter, Threads};

#[path = "../benches/scene/mod.rs"]
mod scene;
use scene::{SOURCES, TARGET, frames, pose};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut heights = Vec::new();
    let mut iterations = 300usize;
    let mut threads = Threads::Single;
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        match arg.as_str() {
            "--iterations" => iterations = args.next().ok_or("--iterations needs a value")?.parse()?,
            "--rayon" => threads = Threads::Rayon,
            h => heights.push(h.parse::<usize>()?),
        }
    }
    if heights.is_empty() {
        heights = vec![256, 512];
    }
    for height in heights {
        let size = PanoSize::new(height)?;
        let frames = frames(size);
        let (mut history, mut splatter, mut guidance) =
            (History::new(SOURCES.len()), Splatter::new(size), Guidance::empty(size));
        let target = pose(TARGET);
        let mut times = Vec::with_capacity(iterations);
        for _ in 0..iterations.max(1) {
            let start = Instant::now();
            for f in &frames {
                history.push_frame(FrameKind::Real, Arc::clone(f))?;
            }
            history.render_into(&target, &mut splatter, threads, &mut guidance)?;
            times.push(start.elapsed().as_secs_f64() * 1e3);
        }
        times.sort_by(f64::total_cmp);
        let valid = guidance.valid().iter().filter(|&&v| v).count();
        let source_pixels = SOURCES.len() * size.pixels();
        println!(
            "{height}x{} K=2{}: min {:.3} ms, median {:.3} ms, {:.1} ns/source pixel; valid target pixels {valid}",
            2 * height,
            if threads == Threads::Rayon { " rayon" } else { "" },
            times[0],
            times[times.len() / 2],
            times[0] * 1e6 / source_pixels as f64
        );
    }
    Ok(())
}

//! CPU time per 256 × 512 panorama on one thread, robust to a busy machine (wall time is printed too):
//! `cargo run -p sali-env --release --example render_timing -- [N]`.

use std::time::Instant;

use sali_env::{GraphConfig, House, HouseConfig, NavGraph, PanoramaConfig, Scene};

/// User + system CPU seconds of this process (Linux `/proc/self/stat`, clock ticks of 10 ms).
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = stat.rsplit_once(')').map_or("", |(_, rest)| rest);
    let fields: Vec<&str> = after.split_whitespace().collect();
    let ticks = |i: usize| fields.get(i).and_then(|f| f.parse::<f64>().ok()).unwrap_or(0.0);
    (ticks(11) + ticks(12)) / 100.0
}

fn main() -> anyhow::Result<()> {
    let n: usize = std::env::args().nth(1).and_then(|a| a.parse().ok()).unwrap_or(200);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    let mut total_wall = 0.0;
    let mut total_cpu = 0.0;
    let mut renders = 0;
    for seed in 0..4u64 {
        let house = House::generate("TimingScan1", seed, &HouseConfig::default())?;
        let graph = NavGraph::build(&house, seed, &GraphConfig::default())?;
        let scene = Scene::new(&house);
        let (wall, cpu) = (Instant::now(), cpu_seconds());
        for i in 0..n / 4 {
            let camera = graph.viewpoints[i % graph.viewpoints.len()].position;
            pool.install(|| scene.render_panorama(camera, &PanoramaConfig { height: 256 }))?;
            renders += 1;
        }
        total_wall += wall.elapsed().as_secs_f64();
        total_cpu += cpu_seconds() - cpu;
    }
    println!(
        "{renders} panoramas 256x512 on one thread: {:.2} ms CPU, {:.2} ms wall per panorama",
        1e3 * total_cpu / renders as f64,
        1e3 * total_wall / renders as f64
    );
    Ok(())
}

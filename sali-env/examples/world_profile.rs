//! Time each stage of generating one house as `World::generate` does (house, graph, records, evaluator graph, scene,
//! BBoxes, path sampling, episodes), for default or Matterport-sized houses:
//! `cargo run --release -p sali-env --example world_profile -- --houses 4 --rooms 14 22`.
//! Run with `RAYON_NUM_THREADS=1` for single-core stage times.

use std::collections::BTreeSet;
use std::path::Path;
use std::time::Instant;

use clap::Parser;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sali_env::{
    BBoxConfig, EpisodeConfig, EpisodeCounts, GraphConfig, House, HouseConfig, NavGraph, PathSampler, Scene,
    house_episodes, viewpoint_bboxes,
};

#[derive(Debug, Parser)]
struct Cli {
    /// Houses to generate (seeds 0..houses).
    #[arg(long, default_value_t = 4)]
    houses: u64,
    /// Inclusive room-count range.
    #[arg(long, num_args = 2, default_values_t = [4, 9])]
    rooms: Vec<usize>,
    /// R2R paths per house.
    #[arg(long, default_value_t = 17)]
    paths: usize,
    /// REVERIE goals per house.
    #[arg(long, default_value_t = 6)]
    reverie: usize,
    /// Instead of per-stage times, time `World::generate` (all cores) with this many houses: 72 % train, the rest
    /// split between val_unseen and test, `--paths` R2R paths and `--reverie` goals per house, 3 val_seen paths per
    /// training house.
    #[arg(long)]
    world: Option<usize>,
}

fn time_world(cli: &Cli, houses: usize, house: HouseConfig) -> anyhow::Result<()> {
    let train = houses * 72 / 100;
    let config = sali_env::WorldConfig {
        train_houses: train,
        val_unseen_houses: (houses - train) / 2,
        test_houses: houses - train - (houses - train) / 2,
        paths_per_house: cli.paths,
        val_seen_paths_per_house: 3,
        reverie_per_house: cli.reverie,
        house,
        ..sali_env::WorldConfig::default()
    };
    let started = Instant::now();
    let world = sali_env::World::generate(&config)?;
    let viewpoints: usize = world.houses.iter().map(|h| h.graph.viewpoints.len()).sum();
    let r2r: usize = world.r2r.values().map(Vec::len).sum();
    let reverie: usize = world.reverie.values().map(Vec::len).sum();
    println!(
        "World::generate: {} houses, {viewpoints} viewpoints ({:.1} per house), {r2r} R2R paths ({} instructions), \
         {reverie} REVERIE goals in {:.1} s wall",
        world.houses.len(),
        viewpoints as f64 / world.houses.len().max(1) as f64,
        3 * r2r,
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

/// CPU time of the whole process so far (all threads), seconds, from Linux's per-thread schedstat (ns); wall time
/// where that is not readable. The machine is shared, so CPU time is the steadier measure.
fn cpu_seconds() -> f64 {
    let Ok(tasks) = std::fs::read_dir("/proc/self/task") else { return 0.0 };
    let mut ns = 0u64;
    for t in tasks.flatten() {
        if let Ok(text) = std::fs::read_to_string(t.path().join("schedstat")) {
            ns += text.split_whitespace().next().and_then(|v| v.parse::<u64>().ok()).unwrap_or(0);
        }
    }
    ns as f64 * 1e-9
}

const STAGES: [&str; 8] = ["house", "navgraph", "records", "scan_graph", "scene", "bboxes", "sample", "episodes"];

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let house_config = HouseConfig { rooms: [cli.rooms[0], cli.rooms[1]], ..HouseConfig::default() };
    if let Some(houses) = cli.world {
        return time_world(&cli, houses, house_config);
    }
    let mut totals = [0.0f64; STAGES.len()];
    let mut wall_total = 0.0;
    let (mut viewpoints, mut built) = (0usize, 0usize);
    for seed in 0..cli.houses {
        let mut t = [0.0f64; STAGES.len()];
        let mut wall = [0.0f64; STAGES.len()];
        let mut clock = (Instant::now(), cpu_seconds());
        let mut lap = |k: usize, clock: &mut (Instant, f64)| {
            let cpu = cpu_seconds();
            t[k] += cpu - clock.1;
            wall[k] += clock.0.elapsed().as_secs_f64();
            *clock = (Instant::now(), cpu);
        };
        let Ok(house) = House::generate(&format!("Prof{seed:07}"), seed, &house_config) else { continue };
        lap(0, &mut clock);
        let Ok(graph) = NavGraph::build(&house, seed + 1, &GraphConfig::default()) else { continue };
        lap(1, &mut clock);
        let records = graph.records(&house);
        lap(2, &mut clock);
        let scan_graph = sali_eval::ScanGraph::from_records(&house.scan, &records, Path::new("<memory>"))?;
        lap(3, &mut clock);
        let scene = Scene::new(&house);
        lap(4, &mut clock);
        let mut bboxes = sali_eval::BBoxesFile::new();
        for vp in &graph.viewpoints {
            let objects = viewpoint_bboxes(&scene, &house, vp.position, &BBoxConfig::default())?;
            bboxes.insert(format!("{}_{}", house.scan, vp.id), objects);
        }
        lap(5, &mut clock);
        let sampler = PathSampler::new(&graph, scan_graph);
        let config = EpisodeConfig::default();
        {
            // As many samples as the episodes below draw at least (R2R paths + REVERIE goals).
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let mut used = BTreeSet::new();
            for _ in 0..cli.paths + cli.reverie {
                std::hint::black_box(sampler.sample(&mut rng, &config, &mut used));
            }
        }
        lap(6, &mut clock);
        let mut ids = 1000u64..;
        let mut used = BTreeSet::new();
        let counts = EpisodeCounts { r2r: cli.paths, reverie: cli.reverie };
        let eps = house_episodes(&house, &graph, &sampler, &bboxes, counts, &config, seed, &mut ids, &mut used);
        lap(7, &mut clock);
        built += 1;
        viewpoints += graph.viewpoints.len();
        println!(
            "house {seed}: {} rooms, {} viewpoints, {} objects, {} r2r; {}",
            house.rooms.len(),
            graph.viewpoints.len(),
            house.objects.len(),
            eps.r2r.len(),
            STAGES.iter().zip(&t).map(|(s, v)| format!("{s} {:.0} ms", v * 1e3)).collect::<Vec<_>>().join(", ")
        );
        for (a, b) in totals.iter_mut().zip(&t) {
            *a += b;
        }
        wall_total += wall.iter().sum::<f64>();
    }
    let n = built.max(1) as f64;
    println!("mean CPU time over {built} houses ({:.1} viewpoints):", viewpoints as f64 / n);
    let total: f64 = totals.iter().sum();
    for (s, v) in STAGES.iter().zip(&totals) {
        println!("  {s:<10} {:8.1} ms  {:5.1} %", v / n * 1e3, 100.0 * v / total);
    }
    println!("  {:<10} {:8.1} ms  (episodes include their own sampling)", "total", total / n * 1e3);
    println!("  {:<10} {:8.1} ms", "wall", wall_total / n * 1e3);
    Ok(())
}

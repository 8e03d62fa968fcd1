//! Door-adjacency statistics of generated houses alone (no graphs, no episodes), to see how the generator's settings
//! shape the floor plans: `cargo run --release -p sali-env --example floorplan_stats -- matterport 200 [type_temperature [door_noise]]`.

use sali_env::plan_stats::{AdjacencyStats, cooccurrence, cooccurrence_markdown};
use sali_env::{House, HouseConfig};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let mut config = match args.get(1).map(String::as_str) {
        Some("small") => HouseConfig::small(),
        _ => HouseConfig::matterport(),
    };
    let houses: u64 = args.get(2).map_or(Ok(200), |s| s.parse())?;
    if let Some(t) = args.get(3) {
        config.type_temperature = t.parse()?;
    }
    if let Some(noise) = args.get(4) {
        config.door_noise = noise.parse()?;
    }
    // Seeds far from gen-world's (which mixes its master seed per house), so nothing here tunes a written world.
    let generated: Vec<House> =
        (0..houses).filter_map(|s| House::generate("PlanStats01", 1 << 40 | s, &config).ok()).collect();
    println!("{} of {houses} seeds gave a house\n", generated.len());
    print!("{}", AdjacencyStats::compute(&generated, 0).markdown());
    println!();
    print!("{}", cooccurrence_markdown(&cooccurrence(&generated)));
    Ok(())
}

//! `cargo xtask gen-world`: write a procedural Matterport-format world (connectivity, R2R, REVERIE, BBoxes, houses).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use sali_env::world::{World, WorldConfig};

/// Flags of `gen-world`.
#[derive(Debug, Clone, clap::Args)]
pub struct GenWorldArgs {
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Master seed: the same seed writes the same bytes.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Houses of train (their new paths form val_seen).
    #[arg(long, default_value_t = 12)]
    pub train_houses: usize,
    /// Houses of val_unseen.
    #[arg(long, default_value_t = 4)]
    pub val_unseen_houses: usize,
    /// Houses of test.
    #[arg(long, default_value_t = 4)]
    pub test_houses: usize,
    /// R2R paths per house (three instructions each).
    #[arg(long, default_value_t = 12)]
    pub paths_per_house: usize,
    /// R2R val_seen paths per training house.
    #[arg(long, default_value_t = 3)]
    pub val_seen_paths_per_house: usize,
    /// REVERIE object goals per house.
    #[arg(long, default_value_t = 6)]
    pub reverie_per_house: usize,
}

/// Generate and write the world.
pub fn run(args: &GenWorldArgs) -> anyhow::Result<()> {
    let config = WorldConfig {
        seed: args.seed,
        train_houses: args.train_houses,
        val_unseen_houses: args.val_unseen_houses,
        test_houses: args.test_houses,
        paths_per_house: args.paths_per_house,
        val_seen_paths_per_house: args.val_seen_paths_per_house,
        reverie_per_house: args.reverie_per_house,
        ..WorldConfig::default()
    };
    let started = Instant::now();
    let world = World::generate(&config).context("generating the world")?;
    world.write(&args.out).with_context(|| format!("writing {}", args.out.display()))?;
    let r2r: usize = world.r2r.values().map(Vec::len).sum();
    let reverie: usize = world.reverie.values().map(Vec::len).sum();
    println!(
        "wrote {} houses, {} viewpoints, {r2r} R2R paths, {reverie} REVERIE goals to {} in {:.1} s",
        world.houses.len(),
        world.houses.iter().map(|h| h.graph.viewpoints.len()).sum::<usize>(),
        args.out.display(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

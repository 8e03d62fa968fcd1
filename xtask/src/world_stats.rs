//! `cargo xtask world-stats`: statistics of a procedural world next to the real Matterport/R2R/REVERIE data, and how
//! far its floor plans follow the room-adjacency and object-ensemble priors.

use std::path::PathBuf;

use anyhow::Context;
use sali_env::plan_stats::{AdjacencyStats, cooccurrence, cooccurrence_markdown};
use sali_env::stats::{DatasetPaths, DatasetStats, load_houses, markdown_table};

/// Flags of `world-stats`.
#[derive(Debug, Clone, clap::Args)]
pub struct WorldStatsArgs {
    /// A world written by `gen-world`.
    #[arg(long, default_value = "fixtures/world")]
    pub world: PathBuf,
    /// The real data (`matterport/connectivity`, `r2r/`, `reverie/BBoxes.json`); skipped when absent.
    #[arg(long, default_value = "../shared/data")]
    pub real: PathBuf,
    /// Seed of the control's room-type shuffles.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// Print the markdown tables.
pub fn run(args: &WorldStatsArgs) -> anyhow::Result<()> {
    let ours = DatasetStats::compute(&DatasetPaths::procedural(&args.world))
        .with_context(|| format!("reading the world in {}", args.world.display()))?;
    let real = if args.real.join("matterport").join("connectivity").is_dir() {
        Some(
            DatasetStats::compute(&DatasetPaths::real(&args.real))
                .with_context(|| format!("reading {}", args.real.display()))?,
        )
    } else {
        eprintln!("{} has no real data; printing the procedural column only", args.real.display());
        None
    };
    print!("{}", markdown_table(Some(&ours), real.as_ref()));
    let houses_dir = args.world.join("houses");
    let houses = load_houses(&houses_dir).with_context(|| format!("reading {}", houses_dir.display()))?;
    println!();
    print!("{}", AdjacencyStats::compute(&houses, args.seed).markdown());
    println!("\nObjects of one ensemble predict each other (rooms of the ensemble's type):\n");
    print!("{}", cooccurrence_markdown(&cooccurrence(&houses)));
    Ok(())
}

//! `cargo xtask world-stats`: statistics of a procedural world next to the real Matterport/R2R/REVERIE data.

use std::path::PathBuf;

use anyhow::Context;
use sali_env::stats::{DatasetPaths, DatasetStats, markdown_table};

/// Flags of `world-stats`.
#[derive(Debug, Clone, clap::Args)]
pub struct WorldStatsArgs {
    /// A world written by `gen-world`.
    #[arg(long, default_value = "fixtures/world")]
    pub world: PathBuf,
    /// The real data (`matterport/connectivity`, `r2r/`, `reverie/BBoxes.json`); skipped when absent.
    #[arg(long, default_value = "../shared/data")]
    pub real: PathBuf,
}

/// Print the markdown table.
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
    Ok(())
}

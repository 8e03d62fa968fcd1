//! Statistics table: `cargo run -p sali-env --release --example world_stats -- --world DIR --real ../shared/data`.
//!
//! This is the `cargo xtask world-stats` task (`xtask/src/world_stats.rs`) compiled as an example.

#[path = "../../xtask/src/world_stats.rs"]
mod world_stats;

use clap::Parser;

#[derive(Debug, Parser)]
#[command(about = "Statistics of a procedural world next to the real data")]
struct Cli {
    #[command(flatten)]
    args: world_stats::WorldStatsArgs,
}

fn main() -> anyhow::Result<()> {
    world_stats::run(&Cli::parse().args)
}

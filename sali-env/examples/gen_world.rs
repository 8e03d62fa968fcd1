//! Write a procedural world: `cargo run -p sali-env --release --example gen_world -- --out DIR --seed N`.
//!
//! This is the `cargo xtask gen-world` task (`xtask/src/gen_world.rs`) compiled as an example, so that a release
//! build of it can be timed without building xtask's other dependencies.

#[path = "../../xtask/src/gen_world.rs"]
mod gen_world;

use clap::Parser;

#[derive(Debug, Parser)]
#[command(about = "Write a procedural Matterport-format world")]
struct Cli {
    #[command(flatten)]
    args: gen_world::GenWorldArgs,
}

fn main() -> anyhow::Result<()> {
    gen_world::run(&Cli::parse().args)
}

//! `cargo xtask <task>`: the project's tasks as subcommands of one binary (the cargo-xtask convention).
//!
//! Each task lives in its own module with a `run` function; `main` only parses flags and dispatches.

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(name = "cargo xtask", about = "Project tasks for the SALI workspace")]
struct Cli {
    #[command(subcommand)]
    task: Task,
}

#[derive(Debug, Subcommand)]
enum Task {}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.task {}
}

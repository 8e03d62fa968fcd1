//! `cargo xtask <task>`: the project's tasks as subcommands of one binary (the cargo-xtask convention).
//!
//! Each task lives in its own module with a `run` function; `main` only parses flags and dispatches.

mod ablate;
mod bench_eval;
mod check_parity;
mod convert_duet;
mod eval;
mod eval_agent;
mod eval_pictures;
mod eval_real;
mod features;
mod fuzz;
mod gen_vocab;
mod gen_world;
mod imagination;
mod imagine_quality;
mod output;
mod reproject;
mod train;
mod world_stats;

use std::path::PathBuf;

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(name = "cargo xtask", about = "Project tasks for the SALI workspace")]
struct Cli {
    #[command(subcommand)]
    task: Task,
}

#[derive(Debug, Subcommand)]
enum Task {
    /// The main job: the SALI agent on the committed world's val_unseen split, scored; flags select the ablations.
    Eval(eval::EvalArgs),
    /// Every row of the paper's Tables 2–5 on the same episodes, with paired bootstrap intervals against reality.
    Ablate(ablate::AblateArgs),
    /// Benchmarks that compare with the peers' Python code.
    #[command(subcommand)]
    Bench(BenchTask),
    /// Generate the procedural Matterport-format world (connectivity, R2R, REVERIE, BBoxes, houses).
    GenWorld(gen_world::GenWorldArgs),
    /// Write the WordPiece vocabulary of the instruction grammar (`fixtures/vocab.txt`).
    GenVocab(gen_vocab::GenVocabArgs),
    /// Statistics of a world (or of real Matterport/R2R data) as a markdown table.
    WorldStats(world_stats::WorldStatsArgs),
    /// Reproject a panorama (RGB, depth, semantics PNGs) from one pose into another and write the guidance images.
    Reproject(reproject::ReprojectArgs),
    /// Convert a DUET PyTorch checkpoint to safetensors with the model's key names.
    ConvertDuet(convert_duet::ConvertDuetArgs),
    /// Run the candle policy on a reference folder and compare every tensor with DUET's.
    CheckParity(check_parity::CheckParityArgs),
    /// Train a model from seeds on a procedural world (weights + manifest + JSONL log).
    Train(train::TrainArgs),
    /// Draw a training run's curves (`curves.png`) from its `train_log.jsonl`.
    Curves(train::CurvesArgs),
    /// Precompute a world's view and REVERIE object features with a trained view encoder (one file per world).
    Features(features::FeaturesArgs),
    /// Score the trained imagination models on a held-out split (paper Fig. 6): imagined vs real panoramas one and
    /// two steps ahead, against the projection and copy baselines; waypoints against random directions.
    ImagineQuality(imagine_quality::ImagineQualityArgs),
    /// Fuzz the readers of users' files (cargo-fuzz on nightly; `fuzz/`, outside the workspace).
    Fuzz(fuzz::FuzzArgs),
}

#[derive(Debug, Subcommand)]
enum BenchTask {
    /// Time loading + scoring R2R val_seen / val_unseen from ../shared, beside the official evaluator if given.
    Eval(bench_eval::BenchEvalArgs),
}

/// The workspace root (the parent of this crate's manifest directory).
pub(crate) fn project_root() -> PathBuf {
    let manifest = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    manifest.parent().map(PathBuf::from).unwrap_or(manifest)
}

/// Runs the task; a failure prints one `error:` line with its causes and exits with code 2.
fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.task {
        Task::Eval(args) => eval::run(&args),
        Task::Ablate(args) => ablate::run(&args),
        Task::Bench(BenchTask::Eval(args)) => bench_eval::run(&args),
        Task::GenWorld(args) => gen_world::run(&args),
        Task::GenVocab(args) => gen_vocab::run(&args),
        Task::WorldStats(args) => world_stats::run(&args),
        Task::Reproject(args) => reproject::run(args),
        Task::ConvertDuet(args) => convert_duet::run(args),
        Task::CheckParity(args) => check_parity::run(args),
        Task::Train(args) => train::run(&args),
        Task::Curves(args) => train::curves(&args),
        Task::Features(args) => features::run(&args),
        Task::Fuzz(args) => fuzz::run(&args),
        Task::ImagineQuality(args) => imagine_quality::run(&args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}

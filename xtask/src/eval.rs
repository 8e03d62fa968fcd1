//! `cargo xtask eval`: the project's main job.
//!
//! With no flags: the SALI agent (hybrid memory, M = 2, N̄ = 4, K = 2) with the committed weights on the committed
//! world's val_unseen split (`crate::eval_agent`), its submission scored by sali-eval. Flags select the world, split,
//! task, memory and the imagination ablations of the paper's Tables 2–5. `--example` scores the committed tiny
//! example instead (`fixtures/tiny`: a hand-made graph, R2R and REVERIE annotations and submissions) under both
//! protocols, writing `metrics_<task>_<protocol>.json` and per-item scores to the output folder.

use std::path::{Path, PathBuf};

use anyhow::Context;
use sali_eval::report::{JsonOutput, results_table, subset_summaries};
use sali_eval::{
    Annotations, Connectivity, EvalConfig, Evaluator, ObjectVisibility, Protocol, Submission, SubmissionFormat,
};

use crate::imagination::{ImaginationFlags, Memory};

/// Flags of `cargo xtask eval`.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// Score the committed tiny example (both protocols) instead of running the agent.
    #[arg(long)]
    pub example: bool,
    /// Folder of the example (connectivity/, R2R_tiny.json, REVERIE_tiny.json, BBoxes_tiny.json, submissions).
    #[arg(long, default_value = "fixtures/tiny", requires = "example")]
    pub data: PathBuf,
    /// Output folder for the submission, metrics and pictures.
    #[arg(long, default_value = "runs/eval")]
    pub out: PathBuf,
    /// World folder (written by `gen-world`) the agent runs on.
    #[arg(long, default_value = "fixtures/world")]
    pub world: PathBuf,
    /// Split of the world to run.
    #[arg(long, default_value = "val_unseen")]
    pub split: String,
    /// Task.
    #[arg(long, value_enum, default_value_t = Task::R2r)]
    pub task: Task,
    /// Memory of the agent.
    #[arg(long, value_enum, default_value_t = Memory::Hybrid)]
    pub memory: Memory,
    /// Policy folder with config.json, weights.safetensors and optionally vocab.txt (default
    /// `fixtures/weights/sali-<task>` for an imagination or hybrid memory, `fixtures/weights/policy-<task>` for reality).
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// View (and REVERIE object) features of the world, written by `cargo xtask features` (default: the world's
    /// `features.safetensors` if it has one, else computed now with `--view-encoder` into the output folder); with
    /// --connectivity, DUET's HDF5 view features.
    #[arg(long)]
    pub features: Option<PathBuf>,
    /// Use the oracle-style semantic-histogram features (computed from the world's renderer) instead.
    #[arg(long, conflicts_with = "features")]
    pub histogram_features: bool,
    /// Run the first N episodes of the split, or `all` (default: all for reality; the first
    /// 12 with imagination, which costs seconds per episode on a CPU).
    #[arg(long, value_parser = parse_episodes)]
    pub episodes: Option<Episodes>,
    /// Print sali-eval's JSON object instead of the tables.
    #[arg(long)]
    pub json: bool,
    /// A control to read the agent's score against: its episodes with other paths' instructions, or a random walk
    /// without a model.
    #[arg(long, value_enum, default_value_t = crate::eval_agent::Control::None)]
    pub control: crate::eval_agent::Control,
    /// Seed of the control's draws and of imagination's noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[command(flatten)]
    pub imagination: ImaginationFlags,
    /// A DUET checkpoint on real scans (`--connectivity`, `crate::eval_real`).
    #[command(flatten)]
    pub real: crate::eval_real::RealArgs,
}

/// `--episodes`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Episodes {
    All,
    First(usize),
}

/// Episodes an imagination run covers unless told: about two minutes on two cores.
pub const DEFAULT_IMAGINATION_EPISODES: usize = 12;

fn parse_episodes(s: &str) -> Result<Episodes, String> {
    match s {
        "all" => Ok(Episodes::All),
        _ => match s.parse::<usize>() {
            Ok(n) if n > 0 => Ok(Episodes::First(n)),
            _ => Err(format!("`{s}` is neither `all` nor a positive number")),
        },
    }
}

/// `--task`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Task {
    /// Room-to-Room.
    R2r,
    /// REVERIE (writes predObjId).
    Reverie,
}

pub fn run(args: &EvalArgs) -> anyhow::Result<()> {
    let root = crate::project_root();
    if args.real.connectivity.is_some() {
        let features = args.features.as_deref();
        return crate::eval_real::run(&args.real, features, &root, &root.join(&args.out), args.json);
    }
    if !args.example {
        let task = match args.task {
            Task::R2r => sali_agent::TaskKind::R2r,
            Task::Reverie => sali_agent::TaskKind::Reverie,
        };
        let imagination = args.imagination.settings(args.memory)?;
        let weights = match &args.weights {
            Some(w) => root.join(w),
            None => default_weights(&root, args.memory, task),
        };
        let world = root.join(&args.world);
        let out = root.join(&args.out);
        let features = if args.histogram_features {
            None
        } else {
            Some(match &args.features {
                Some(f) => root.join(f),
                None => world_features(&world, &root.join(&args.imagination.view_encoder), &out)?,
            })
        };
        return crate::eval_agent::run(&crate::eval_agent::AgentRun {
            world: &world,
            split: &args.split,
            task,
            memory: args.memory,
            imagination,
            imagination_flags: &args.imagination,
            weights: &weights,
            features: features.as_deref(),
            max_episodes: match (args.episodes, args.memory) {
                (Some(Episodes::All), _) | (None, Memory::Reality) => None,
                (Some(Episodes::First(n)), _) => Some(n),
                (None, _) => {
                    eprintln!(
                        "imagination run: the first {DEFAULT_IMAGINATION_EPISODES} episodes (`--episodes all` for the \
                         whole split)"
                    );
                    Some(DEFAULT_IMAGINATION_EPISODES)
                }
            },
            out: &out,
            json: args.json,
            control: args.control,
            seed: args.seed,
        });
    }
    let data = root.join(&args.data);
    let out = root.join(&args.out);
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;

    let r2r = Annotations::load_r2r(&[&data.join("R2R_tiny.json")])?;
    let reverie = Annotations::load_reverie(&[&data.join("REVERIE_tiny.json")])?;
    let mut scans = r2r.scans();
    scans.extend(reverie.scans());
    let connectivity = Connectivity::load(&data.join("connectivity"), &scans)?;
    let visibility = ObjectVisibility::load(&data.join("BBoxes_tiny.json"))?;
    let r2r_sub = Submission::load(&data.join("submission_r2r.json"), SubmissionFormat::Auto)?;
    let reverie_sub = Submission::load(&data.join("submission_reverie.json"), SubmissionFormat::Auto)?;

    for protocol in [Protocol::Official, Protocol::Duet] {
        let config = EvalConfig { protocol, allow_jumps: false };
        for (name, ann, vis, sub) in
            [("r2r", &r2r, None, &r2r_sub), ("reverie", &reverie, Some(&visibility), &reverie_sub)]
        {
            let report = Evaluator::new(&connectivity, ann, vis).evaluate(sub, &config)?;
            let subsets = subset_summaries(&report, ann);
            let label = format!("{name} {protocol:?}").to_lowercase();
            println!("{}", results_table(&report, &label, Some(&subsets)));
            let json = JsonOutput {
                task: report.task,
                protocol,
                summary: &report.summary,
                warnings: report.warnings.len(),
                subsets: Some(subsets),
            };
            let stem = format!("{name}_{protocol:?}").to_lowercase();
            write(&out.join(format!("metrics_{stem}.json")), &serde_json::to_string_pretty(&json)?)?;
            write(&out.join(format!("per_item_{stem}.json")), &serde_json::to_string_pretty(&report.items)?)?;
        }
    }
    println!("wrote metrics and per-item scores to {}", out.display());
    Ok(())
}

fn write(path: &Path, text: &str) -> anyhow::Result<()> {
    crate::output::write(path, text.as_bytes())
}

/// The committed policy of a memory and task.
pub fn default_weights(root: &Path, memory: Memory, task: sali_agent::TaskKind) -> PathBuf {
    let kind = if memory == Memory::Reality { "policy" } else { "sali" };
    root.join("fixtures/weights").join(format!("{kind}-{}", task.name()))
}

/// The world's feature file: its own `features.safetensors`, or one computed now with the view encoder into `out`.
pub fn world_features(world: &Path, view_encoder: &Path, out: &Path) -> anyhow::Result<PathBuf> {
    let own = world.join("features.safetensors");
    if own.is_file() {
        return Ok(own);
    }
    let path = out.join("features.safetensors");
    eprintln!("computing the view-encoder features of {} into {}", world.display(), path.display());
    crate::features::run(&crate::features::FeaturesArgs {
        world: world.to_path_buf(),
        weights: view_encoder.to_path_buf(),
        out: Some(path.clone()),
    })?;
    Ok(path)
}

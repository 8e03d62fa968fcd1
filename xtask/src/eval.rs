//! `cargo xtask eval`: the project's main job.
//!
//! With `--world DIR`, the agent runs a split of that world (`crate::eval_agent`) and its submission is scored.
//! Without it (until trained weights are committed), the main job scores the committed tiny example
//! (`fixtures/tiny`: a hand-made graph, R2R and REVERIE annotations and submissions) under both protocols, prints the
//! results tables and writes `metrics_<task>_<protocol>.json` and per-item scores to the output folder.

use std::path::{Path, PathBuf};

use anyhow::Context;
use sali_eval::report::{JsonOutput, results_table, subset_summaries};
use sali_eval::{
    Annotations, Connectivity, EvalConfig, Evaluator, ObjectVisibility, Protocol, Submission, SubmissionFormat,
};

/// Flags of `cargo xtask eval`.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// Folder with the example data (connectivity/, R2R_tiny.json, REVERIE_tiny.json, BBoxes_tiny.json, submissions).
    #[arg(long, default_value = "fixtures/tiny")]
    pub data: PathBuf,
    /// Output folder for metrics and per-item scores.
    #[arg(long, default_value = "runs/eval")]
    pub out: PathBuf,
    /// Run the agent on this world folder (written by `gen-world`) instead of scoring the tiny example.
    #[arg(long)]
    pub world: Option<PathBuf>,
    /// Split of the world to run (with --world).
    #[arg(long, default_value = "val_unseen", requires = "world")]
    pub split: String,
    /// Task (with --world).
    #[arg(long, value_enum, default_value_t = Task::R2r, requires = "world")]
    pub task: Task,
    /// Memory of the agent (with --world).
    #[arg(long, value_enum, default_value_t = crate::eval_agent::Memory::Reality, requires = "world")]
    pub memory: crate::eval_agent::Memory,
    /// Policy folder with config.json, weights.safetensors and optionally vocab.txt (with --world; default
    /// `fixtures/weights/policy-<task>`).
    #[arg(long, requires = "world")]
    pub weights: Option<PathBuf>,
    /// View (and REVERIE object) features of the world, written by `cargo xtask features` (with --world; default:
    /// the oracle-style semantic-histogram baseline, computed from the world's renderer); with --connectivity,
    /// DUET's HDF5 view features.
    #[arg(long)]
    pub features: Option<PathBuf>,
    /// Print sali-eval's JSON object instead of the tables (with --world).
    #[arg(long, requires = "world")]
    pub json: bool,
    /// A control to read the agent's score against (with --world): its episodes with other paths' instructions,
    /// or a random walk without a model.
    #[arg(long, value_enum, default_value_t = crate::eval_agent::Control::None, requires = "world")]
    pub control: crate::eval_agent::Control,
    /// Seed of the control's draws.
    #[arg(long, default_value_t = 0, requires = "world")]
    pub seed: u64,
    /// A DUET checkpoint on real scans (`--connectivity`, `crate::eval_real`).
    #[command(flatten)]
    pub real: crate::eval_real::RealArgs,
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
    if args.features.is_some() && args.world.is_none() && args.real.connectivity.is_none() {
        anyhow::bail!("--features needs --world DIR or --connectivity DIR");
    }
    if args.real.connectivity.is_some() {
        let features = args.features.as_deref();
        return crate::eval_real::run(&args.real, features, &root, &root.join(&args.out), args.json);
    }
    if let Some(world) = &args.world {
        let task = match args.task {
            Task::R2r => sali_agent::TaskKind::R2r,
            Task::Reverie => sali_agent::TaskKind::Reverie,
        };
        let weights = match &args.weights {
            Some(w) => root.join(w),
            None => root.join("fixtures/weights").join(format!("policy-{}", task.name())),
        };
        return crate::eval_agent::run(&crate::eval_agent::AgentRun {
            world: &root.join(world),
            split: &args.split,
            task,
            memory: args.memory,
            weights: &weights,
            features: args.features.as_ref().map(|f| root.join(f)).as_deref(),
            out: &root.join(&args.out),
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

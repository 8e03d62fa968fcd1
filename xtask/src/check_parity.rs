//! `cargo xtask check-parity`: run the candle policy on a reference folder recorded from DUET and print
//! the max abs difference per tensor; exits non-zero above tolerance.
//!
//! Two checks, one table: `sali_policy::duet::parity` runs the model on the recorded inputs of every call, and
//! `sali_agent::replay` replays the folder's `scene.json` through the agent's own driver, with sali-graph
//! building the navigation inputs from candle's panorama embeddings (rows `closed-loop episode` / `closed-loop
//! batch`).

use std::path::PathBuf;

use anyhow::{Context, bail};
use candle_core::Device;
use sali_policy::duet::parity::{Tolerances, check_dir_with};
use sali_policy::{Config, GlocalTextPathNavCMT};

/// Flags of `check-parity`.
#[derive(Debug, clap::Args)]
pub struct CheckParityArgs {
    /// Folder laid out like `shared/reference/duet-small/`: config.json, weights.safetensors and any of
    /// step/episode/batch.safetensors.
    #[arg(long)]
    pub reference: PathBuf,
    /// Weights to test instead of the folder's `weights.safetensors` (e.g. your converted checkpoint).
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Tolerance on embeddings (max abs diff).
    #[arg(long, default_value_t = 2e-5)]
    pub embeds_tol: f32,
    /// Tolerance on logits, fusion weights and probabilities (max abs diff).
    #[arg(long, default_value_t = 1e-5)]
    pub logits_tol: f32,
}

/// Compare every recorded call and the closed loop; fail if any tensor is out of tolerance, its -inf
/// pattern differs, or a node order or trajectory differs from DUET's.
pub fn run(args: CheckParityArgs) -> anyhow::Result<()> {
    let cfg_path = args.reference.join("config.json");
    let cfg = Config::from_file(&cfg_path).with_context(|| format!("reading {}", cfg_path.display()))?;
    let weights = args.weights.clone().unwrap_or_else(|| args.reference.join("weights.safetensors"));
    let model = GlocalTextPathNavCMT::from_safetensors(&weights, &cfg, &Device::Cpu)
        .with_context(|| format!("loading {}", weights.display()))?;
    let tol = Tolerances { embeds: args.embeds_tol, logits: args.logits_tol };
    let mut report = check_dir_with(&model, &args.reference, tol)
        .with_context(|| format!("checking {}", args.reference.display()))?;
    match sali_agent::replay::check(&model, &args.reference, tol) {
        Ok(Some(replay)) => {
            for note in &replay.notes {
                eprintln!("{note}");
            }
            report.comparisons.extend(replay.rows);
        }
        Ok(None) => eprintln!("no scene.json in {}: closed loop skipped", args.reference.display()),
        Err(e) => {
            // The recorded-input rows still help; the rollout error names the offending scene item.
            println!("{report}");
            return Err(anyhow::Error::new(e).context(format!("closed loop of {}", args.reference.display())));
        }
    }
    println!("{report}");
    println!(
        "max abs diff: embeds {:.3e}, logits {:.3e}",
        ["txt_embeds", "pano_embeds", "gmap_embeds", "vp_embeds"]
            .iter()
            .map(|s| report.max_diff(s))
            .fold(0.0, f32::max),
        ["logits", "fuse_weights", "fused_probs"].iter().map(|s| report.max_diff(s)).fold(0.0, f32::max)
    );
    let closed: Vec<_> = report.comparisons.iter().filter(|c| c.file.starts_with("closed-loop")).collect();
    if !closed.is_empty() {
        println!(
            "closed loop: {} rows, max abs diff {:.3e}, {} failed",
            closed.len(),
            closed.iter().map(|c| c.max_abs_diff).fold(0.0, f32::max),
            closed.iter().filter(|c| !c.passed()).count()
        );
    }
    if !report.passed() {
        bail!("parity failed for {}", args.reference.display());
    }
    Ok(())
}

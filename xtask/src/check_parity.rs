//! `cargo xtask check-parity`: run the candle policy on a reference folder recorded from DUET and print
//! the max abs difference per tensor; exits non-zero above tolerance.
//!
//! The logic is `sali_policy::parity`; this only parses flags, prints the table and sets the exit code.

use std::path::PathBuf;

use anyhow::{Context, bail};
use candle_core::Device;
use sali_policy::parity::{Tolerances, check_dir_with};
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

/// Compare every recorded call; fail if any tensor is out of tolerance or its -inf pattern differs.
pub fn run(args: CheckParityArgs) -> anyhow::Result<()> {
    let cfg_path = args.reference.join("config.json");
    let cfg = Config::from_file(&cfg_path).with_context(|| format!("reading {}", cfg_path.display()))?;
    let weights = args.weights.clone().unwrap_or_else(|| args.reference.join("weights.safetensors"));
    let model = GlocalTextPathNavCMT::from_safetensors(&weights, &cfg, &Device::Cpu)
        .with_context(|| format!("loading {}", weights.display()))?;
    let tol = Tolerances { embeds: args.embeds_tol, logits: args.logits_tol };
    let report = check_dir_with(&model, &args.reference, tol)
        .with_context(|| format!("checking {}", args.reference.display()))?;
    println!("{report}");
    println!(
        "max abs diff: embeds {:.3e}, logits {:.3e}",
        ["txt_embeds", "pano_embeds", "gmap_embeds", "vp_embeds"]
            .iter()
            .map(|s| report.max_diff(s))
            .fold(0.0, f32::max),
        ["logits", "fuse_weights", "fused_probs"].iter().map(|s| report.max_diff(s)).fold(0.0, f32::max)
    );
    if !report.passed() {
        bail!("parity failed for {}", args.reference.display());
    }
    Ok(())
}

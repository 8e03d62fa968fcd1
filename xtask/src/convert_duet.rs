//! `cargo xtask convert-duet`: a DUET PyTorch checkpoint to safetensors under the model's key names.
//!
//! The logic is `sali_policy::duet::checkpoint::convert`; this only parses flags and prints the summary.

use std::path::PathBuf;

use anyhow::Context;
use sali_policy::Config;

/// Flags of `convert-duet`.
#[derive(Debug, clap::Args)]
pub struct ConvertDuetArgs {
    /// DUET checkpoint written by `torch.save` (`ckpt['vln_bert']['state_dict']`, or a pre-training dict).
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// Output safetensors file (flat f32, the config JSON in its metadata under `config`).
    #[arg(long)]
    pub out: PathBuf,
    /// Model config JSON with DUET/BERT field names; default: DUET's R2R size (bert-base, 9/2/4 layers).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Without --config: REVERIE/SOON model (objects, `og_head`), i.e. obj_feat_size = image_feat_size.
    #[arg(long)]
    pub reverie: bool,
}

/// Convert, checking every name and shape against a model built from the config.
pub fn run(args: ConvertDuetArgs) -> anyhow::Result<()> {
    let cfg = match &args.config {
        Some(path) => Config::from_file(path).with_context(|| format!("reading config {}", path.display()))?,
        None => {
            let mut cfg = Config::default();
            if args.reverie {
                cfg.obj_feat_size = cfg.image_feat_size;
            }
            cfg
        }
    };
    let report = sali_policy::duet::checkpoint::convert(&args.checkpoint, &args.out, &cfg)
        .with_context(|| format!("converting {}", args.checkpoint.display()))?;
    println!("wrote {} tensors ({} parameters) to {}", report.written, report.parameters, args.out.display());
    if !report.dropped.is_empty() {
        println!("dropped {} pre-training-only tensors:", report.dropped.len());
        for key in &report.dropped {
            println!("  {key}");
        }
    }
    Ok(())
}

//! `cargo xtask features`: precompute a world's view and REVERIE object features with a trained view encoder
//! into one memory-mappable file (`sali_policy::FeatureFile`).

use std::io::IsTerminal;
use std::path::PathBuf;

use anyhow::{Context, bail};
use candle_core::Device;
use sali_policy::{ViewEncoderPretraining, Weights};
use sali_train::{FeatureConfig, ViewTrainConfig, WorldViews, extract_features, load_manifest, read_bboxes};

/// Flags of `features`.
#[derive(Debug, Clone, clap::Args)]
pub struct FeaturesArgs {
    /// World directory (from `cargo xtask gen-world`).
    #[arg(long)]
    pub world: PathBuf,
    /// Weights directory of `cargo xtask train view-encoder` (`manifest.json` + `model.safetensors`).
    #[arg(long)]
    pub weights: PathBuf,
    /// Output file (default `<world>/features.safetensors`).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// A trained view encoder (`cargo xtask train view-encoder`): the model, its training config and its manifest.
pub(crate) struct ViewEncoderRun {
    pub model: ViewEncoderPretraining,
    pub cfg: ViewTrainConfig,
    pub manifest: sali_train::Manifest,
    pub weights_path: PathBuf,
}

/// Load a view-encoder run folder (`manifest.json` + its weights), every key used.
pub(crate) fn load_view_encoder(dir: &std::path::Path) -> anyhow::Result<ViewEncoderRun> {
    let manifest_path = dir.join(sali_train::MANIFEST_FILE);
    let manifest = load_manifest(&manifest_path).context("reading the view encoder's manifest")?;
    if manifest.model != "view-encoder" {
        bail!("{}: model {:?}, expected \"view-encoder\"", manifest_path.display(), manifest.model);
    }
    let cfg: ViewTrainConfig = serde_json::from_value(manifest.config.clone())
        .with_context(|| format!("{}: config", manifest_path.display()))?;
    let weights_path = dir.join(&manifest.weights);
    let weights = Weights::from_safetensors(&weights_path, &Device::Cpu)?;
    let model = ViewEncoderPretraining::load(weights.root(), &cfg.encoder)
        .with_context(|| format!("loading {}", weights_path.display()))?;
    weights.ensure_all_used().with_context(|| format!("{}", weights_path.display()))?;
    Ok(ViewEncoderRun { model, cfg, manifest, weights_path })
}

pub fn run(args: &FeaturesArgs) -> anyhow::Result<()> {
    let ViewEncoderRun { model, cfg, manifest, weights_path } = load_view_encoder(&args.weights)?;
    let world = WorldViews::open(&args.world).with_context(|| format!("reading world {}", args.world.display()))?;
    let bboxes = read_bboxes(&args.world)?;
    let (mut writer, stats) = extract_features(
        &world,
        bboxes.as_ref(),
        &model,
        &FeatureConfig::new(cfg.data.clone()),
        std::io::stderr().is_terminal(),
    )?;
    writer.set_metadata("encoder", serde_json::to_string(&cfg.encoder)?)?;
    writer.set_metadata("views", serde_json::to_string(&cfg.data)?)?;
    writer.set_metadata("weights", weights_path.display().to_string())?;
    writer.set_metadata("weights_commit", manifest.provenance.commit.clone())?;
    writer.set_metadata("command", crate::train::command_line())?;
    writer.set_metadata("commit", crate::train::commit())?;
    let out = args.out.clone().unwrap_or_else(|| args.world.join("features.safetensors"));
    writer.write(&out)?;
    println!(
        "features: {} viewpoints, {} objects, D = {} in {:.1} s ({:.1} ms per viewpoint); wrote {}",
        stats.viewpoints,
        stats.objects,
        cfg.encoder.feature_size,
        stats.seconds,
        1000.0 * stats.seconds / stats.viewpoints.max(1) as f64,
        out.display()
    );
    Ok(())
}

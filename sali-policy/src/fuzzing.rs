//! Entry points for the fuzz targets in `fuzz/` (outside the workspace); not a stable API.
//!
//! They take a user's file and run it through every reader of this crate that accepts one, so that a target needs
//! no dependency of its own beyond this crate.

use std::path::Path;

use candle_core::Device;

use crate::sali::{SaliConfig, SaliPolicy};
use crate::{Config, GlocalTextPathNavCMT, Result, Weights};

/// Read a safetensors file's metadata, then load DUET's and SALI's models (tiny config) from it; the first error.
pub fn load_models(path: &Path) -> Result<()> {
    let _metadata = crate::weights::read_safetensors_metadata(path);
    let cfg = Config::tiny();
    let duet = Weights::from_safetensors(path, &Device::Cpu).and_then(|w| GlocalTextPathNavCMT::load(w.root(), &cfg));
    let sali = Weights::from_safetensors(path, &Device::Cpu)
        .and_then(|w| SaliPolicy::load(w.root(), &cfg, SaliConfig::default()));
    duet.and(sali).map(|_| ())
}

/// The seed of [`load_models`]: SALI's (a superset of DUET's) keys at the tiny config, seeded random values.
pub fn tiny_model_tensors() -> Result<std::collections::HashMap<String, candle_core::Tensor>> {
    let weights = Weights::random(0, 0.02, &Device::Cpu);
    SaliPolicy::load(weights.root(), &Config::tiny(), SaliConfig::default())?;
    Ok(weights.loaded_tensors())
}

/// Open a feature file and read every row it lists (views, histograms, objects with DUET's `loc_fts`); the first
/// error.
pub fn read_feature_file(path: &Path) -> Result<()> {
    let file = crate::features::FeatureFile::open(path)?;
    for (scan, viewpoint) in file.viewpoints().to_vec() {
        file.view_features(&scan, &viewpoint)?;
        file.view_semantics(&scan, &viewpoint)?;
        file.object_features(&scan, &viewpoint)?.loc_fts(0.0, 0.0, &Device::Cpu)?;
    }
    Ok(())
}

/// A seed of [`read_feature_file`]: two viewpoints of `D = 4`, histograms of 3 classes, two objects.
pub fn tiny_feature_file(path: &Path) -> Result<()> {
    let mut writer = crate::features::FeatureWriter::new(4, 3);
    let object = |k: usize| crate::features::ObjectRecord {
        id: format!("{k}"),
        feature: vec![0.5 * k as f32; 4],
        direction: [0.1 * k as f32, 0.0],
        size: [32.0, 24.0],
    };
    writer.push("scan", "vp0", &[0.25; 144], &[1.0 / 3.0; 108], &[object(1), object(2)])?;
    writer.push("scan", "vp1", &[0.5; 144], &[1.0 / 3.0; 108], &[])?;
    writer.write(path)
}

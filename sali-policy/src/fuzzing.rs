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

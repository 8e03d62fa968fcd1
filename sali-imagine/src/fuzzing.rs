//! Entry points for the fuzz targets in `fuzz/` (outside the workspace); not a stable API.

use std::path::Path;

use candle_core::Device;
use candle_nn::{VarBuilder, VarMap};

use crate::{
    Discriminator, DiscriminatorConfig, InpaintConfig, Inpainter, Result, RoomConfig, RoomTypeModel, SpadeConfig,
    SpadeGenerator, WaypointConfig, WaypointModel, safetensors_vb, trainable_vb,
};

/// Rooms of the tiny room-type model.
const ROOMS: usize = 4;

/// Load the five models at their tiny configs under `inpaint.`, `room.`, `spade.`, `discriminator.` and `waypoint.`.
fn load_all(vb: &VarBuilder<'static>) -> Result<()> {
    let spade = SpadeConfig::tiny();
    Inpainter::load(vb.pp("inpaint"), &InpaintConfig::tiny())?;
    RoomTypeModel::load(vb.pp("room"), &RoomConfig::tiny(ROOMS))?;
    SpadeGenerator::load(vb.pp("spade"), &spade)?;
    Discriminator::load(vb.pp("discriminator"), &DiscriminatorConfig::for_generator(&spade))?;
    WaypointModel::load(vb.pp("waypoint"), &WaypointConfig::tiny())?;
    Ok(())
}

/// A safetensors file through [`safetensors_vb`] and every imagination model's `load` (tiny configs); the first
/// error.
pub fn load_models(path: &Path) -> Result<()> {
    load_all(&safetensors_vb(path, &Device::Cpu)?)
}

/// The seed of [`load_models`]: every key at the tiny configs, seeded random values, written to `path`.
pub fn write_tiny_models(path: &Path) -> Result<()> {
    let varmap = VarMap::new();
    load_all(&trainable_vb(&varmap, 0, &Device::Cpu))?;
    varmap.save(path)?;
    Ok(())
}

//! Checkpoints (safetensors under the model's key names) and their manifest, written atomically.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use candle_core::Tensor;
use serde::{Deserialize, Serialize};

use crate::error::{Result, TrainError, io_err};

/// Where a run came from, supplied by the caller (the task layer knows the command line and the commit).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// The command that produced the run, as typed.
    pub command: String,
    /// `git rev-parse HEAD` of the code, with `-dirty` when the tree had changes.
    pub commit: String,
    /// The world directory trained on.
    pub world: PathBuf,
}

/// What a weights directory says about itself (`manifest.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Which model (`view-encoder`).
    pub model: String,
    /// The training seed.
    pub seed: u64,
    /// The full training configuration (model sizes included).
    pub config: serde_json::Value,
    /// Command, commit, world.
    pub provenance: Provenance,
    /// Final and best metrics (validation loss, step of the best checkpoint, parameter counts, …).
    pub metrics: BTreeMap<String, f64>,
    /// The checkpoint file, relative to the manifest.
    pub weights: String,
}

impl Manifest {
    /// Write `manifest.json` atomically (pretty JSON).
    pub fn save(&self, path: &Path) -> Result<()> {
        let bytes = serde_json::to_vec_pretty(self)
            .map_err(|e| TrainError::Json { path: path.to_path_buf(), message: e.to_string() })?;
        sali_env::write_atomically(path, |w| w.write_all(&bytes)).map_err(TrainError::from)
    }
}

impl Manifest {
    /// The manifest of a run that wrote `weights` into `dir`: `config` serialised in full, then saved atomically as
    /// `dir/manifest.json`.
    pub(crate) fn write_run(
        dir: &Path,
        model: impl Into<String>,
        seed: u64,
        config: &impl Serialize,
        provenance: &Provenance,
        metrics: BTreeMap<String, f64>,
        weights: &str,
    ) -> Result<()> {
        let path = dir.join(crate::view_training::MANIFEST_FILE);
        let config = serde_json::to_value(config)
            .map_err(|e| TrainError::Json { path: path.clone(), message: e.to_string() })?;
        Manifest { model: model.into(), seed, config, provenance: provenance.clone(), metrics, weights: weights.into() }
            .save(&path)
    }
}

/// Read a `manifest.json`.
pub fn load_manifest(path: &Path) -> Result<Manifest> {
    let bytes = std::fs::read(path).map_err(|e| io_err(path, e))?;
    serde_json::from_slice(&bytes).map_err(|e| TrainError::Json { path: path.to_path_buf(), message: e.to_string() })
}

/// Save tensors as safetensors, atomically (temp + rename), keys sorted (same tensors ⇒ same bytes).
pub fn save_tensors(tensors: &HashMap<String, Tensor>, path: &Path) -> Result<()> {
    let sorted: BTreeMap<&String, &Tensor> = tensors.iter().collect();
    let bytes = safetensors::serialize(sorted, None)
        .map_err(|e| TrainError::Json { path: path.to_path_buf(), message: format!("safetensors: {e}") })?;
    sali_env::write_atomically(path, |w| w.write_all(&bytes)).map_err(TrainError::from)
}

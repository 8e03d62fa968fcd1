//! The committed imagination weights as one set: each of `{inpaint,room-type,spade,waypoint}/` holds a
//! `manifest.json` (whose `config.model` is the model's config) and its checkpoint; every key and shape is checked
//! against a model built from that config, and the four models against each other and the world, before use.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use candle_core::Device;
use candle_nn::VarMap;
use sali_env::priors::{RoomType, object_weights};
use sali_env::semantics::NUM_CLASSES;
use sali_imagine::{
    ImaginationModels, InpaintConfig, Inpainter, ObjectWeights, RoomConfig, RoomTypeModel, SpadeConfig, SpadeGenerator,
    WaypointConfig, WaypointModel, tensors_vb, trainable_vb,
};

use crate::checkpoint::{Manifest, load_manifest};
use crate::error::{Result, TrainError};
use crate::view_training::MANIFEST_FILE;

/// The four model directories of an imagination weights directory, in loading order.
pub const IMAGINE_MODELS: [&str; 4] = ["inpaint", "room-type", "spade", "waypoint"];

/// What is wrong with one imagination model's weights directory.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WeightsProblem {
    /// The manifest or the checkpoint it names does not exist.
    #[error("{path}: no such file")]
    MissingFile {
        /// The file looked for.
        path: PathBuf,
    },
    /// The manifest cannot be read, or its `config.model` is not this model's config.
    #[error("{path}: {reason}")]
    Manifest {
        /// The manifest.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The checkpoint is not a readable safetensors file.
    #[error("{path}: {reason}")]
    Unreadable {
        /// The checkpoint.
        path: PathBuf,
        /// What the reader said.
        reason: String,
    },
    /// The configured model has a parameter the file lacks.
    #[error("key `{key}` is missing (the config expects shape {expected:?})")]
    MissingKey {
        /// Parameter name.
        key: String,
        /// Its shape under the manifest's config.
        expected: Vec<usize>,
    },
    /// A parameter's shape in the file differs from the one the config gives it.
    #[error("key `{key}` has shape {found:?}, the config expects {expected:?}")]
    Shape {
        /// Parameter name.
        key: String,
        /// Shape in the file.
        found: Vec<usize>,
        /// Shape under the manifest's config.
        expected: Vec<usize>,
    },
    /// The file holds a tensor the configured model does not have.
    #[error("key `{key}` is not a parameter of the configured model")]
    UnexpectedKey {
        /// Tensor name.
        key: String,
    },
    /// A parameter holds NaN or an infinity.
    #[error("key `{key}` holds a non-finite value")]
    NonFinite {
        /// Parameter name.
        key: String,
    },
    /// The config cannot be built, or the weights cannot be loaded into it.
    #[error("{reason}")]
    Build {
        /// What the model said.
        reason: String,
    },
    /// Two models (or a model and the world) disagree on a size.
    #[error("{field} is {found}, but {other} has {expected}")]
    SizeMismatch {
        /// Which size.
        field: &'static str,
        /// This model's value.
        found: usize,
        /// What it is compared with (`inpaint`, `the world`).
        other: &'static str,
        /// That value.
        expected: usize,
    },
}

fn weights_err(model: &'static str, problem: WeightsProblem) -> TrainError {
    TrainError::ImagineWeights { model, problem }
}

/// The four trained imagination models and the world's object weight dictionary, checked against each other.
#[derive(Debug, Clone)]
pub struct ImagineWeights {
    /// Structure generator.
    pub inpaint: Inpainter,
    /// Room-type model.
    pub room: RoomTypeModel,
    /// SPADE generator.
    pub spade: SpadeGenerator,
    /// Waypoint model.
    pub waypoint: WaypointModel,
    /// `sali_env::priors::object_weights` of every room type, rows in [`RoomType::ALL`] order.
    pub object_weights: ObjectWeights,
    /// Each model's manifest, by directory name.
    pub manifests: BTreeMap<&'static str, Manifest>,
}

/// One model's directory: manifest → config (`config.model`) → checkpoint, with every key and shape checked
/// against a model built from that config before the weights are loaded.
fn load_model<C, M>(
    dir: &Path,
    model: &'static str,
    build: impl Fn(candle_nn::VarBuilder<'static>, &C) -> sali_imagine::Result<M>,
    device: &Device,
) -> Result<(M, C, Manifest)>
where
    C: serde::de::DeserializeOwned,
{
    let err = |p| weights_err(model, p);
    let mpath = dir.join(model).join(MANIFEST_FILE);
    if !mpath.is_file() {
        return Err(err(WeightsProblem::MissingFile { path: mpath }));
    }
    let manifest = load_manifest(&mpath)
        .map_err(|e| err(WeightsProblem::Manifest { path: mpath.clone(), reason: e.to_string() }))?;
    let value = manifest.config.get("model").ok_or_else(|| {
        err(WeightsProblem::Manifest { path: mpath.clone(), reason: "config has no `model` entry".into() })
    })?;
    let cfg: C = serde_json::from_value(value.clone()).map_err(|e| {
        err(WeightsProblem::Manifest {
            path: mpath.clone(),
            reason: format!("config.model is not a {model} config: {e}"),
        })
    })?;
    let wpath = dir.join(model).join(&manifest.weights);
    if !wpath.is_file() {
        return Err(err(WeightsProblem::MissingFile { path: wpath }));
    }
    let tensors = candle_core::safetensors::load(&wpath, device)
        .map_err(|e| err(WeightsProblem::Unreadable { path: wpath.clone(), reason: e.to_string() }))?;
    // The config's parameters and shapes: the same model built over an empty, seeded map.
    let varmap = VarMap::new();
    build(trainable_vb(&varmap, 0, device), &cfg)
        .map_err(|e| err(WeightsProblem::Build { reason: format!("config.model: {e}") }))?;
    let expected: BTreeMap<String, Vec<usize>> = varmap
        .data()
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .iter()
        .map(|(k, v)| (k.clone(), v.dims().to_vec()))
        .collect();
    for (key, shape) in &expected {
        match tensors.get(key) {
            None => return Err(err(WeightsProblem::MissingKey { key: key.clone(), expected: shape.clone() })),
            Some(t) if t.dims() != shape.as_slice() => {
                return Err(err(WeightsProblem::Shape {
                    key: key.clone(),
                    found: t.dims().to_vec(),
                    expected: shape.clone(),
                }));
            }
            Some(t) => {
                let sum = t
                    .to_dtype(candle_core::DType::F64)
                    .and_then(|t| t.abs()?.sum_all()?.to_scalar::<f64>())
                    .map_err(|e| err(WeightsProblem::Unreadable { path: wpath.clone(), reason: e.to_string() }))?;
                if !sum.is_finite() {
                    return Err(err(WeightsProblem::NonFinite { key: key.clone() }));
                }
            }
        }
    }
    if let Some(key) = tensors.keys().filter(|k| !expected.contains_key(*k)).min() {
        return Err(err(WeightsProblem::UnexpectedKey { key: key.clone() }));
    }
    let m =
        build(tensors_vb(tensors, device), &cfg).map_err(|e| err(WeightsProblem::Build { reason: e.to_string() }))?;
    Ok((m, cfg, manifest))
}

/// The world's object weight dictionary for a model with `classes` semantic classes (classes beyond the world's
/// get weight 0).
pub fn world_object_weights(classes: usize) -> Result<ObjectWeights> {
    let mut values = vec![0f32; RoomType::ALL.len() * classes];
    for (r, &room) in RoomType::ALL.iter().enumerate() {
        for (c, w) in object_weights(room).iter().enumerate().take(classes) {
            values[r * classes + c] = *w;
        }
    }
    Ok(ObjectWeights::new(RoomType::ALL.len(), classes, values)?)
}

impl ImagineWeights {
    /// Load `dir/{inpaint,room-type,spade,waypoint}/` (each a `manifest.json` whose `config.model` is the model's
    /// config, and the checkpoint it names, keys at the root). Every problem is a
    /// [`TrainError::ImagineWeights`] naming the model and the file or key.
    pub fn load(dir: &Path, device: &Device) -> Result<Self> {
        let (inpaint, ic, m_inpaint) =
            load_model(dir, "inpaint", |vb, c: &InpaintConfig| Inpainter::load(vb, c), device)?;
        let (room, rc, m_room) = load_model(dir, "room-type", |vb, c: &RoomConfig| RoomTypeModel::load(vb, c), device)?;
        let (spade, sc, m_spade) = load_model(dir, "spade", |vb, c: &SpadeConfig| SpadeGenerator::load(vb, c), device)?;
        let (waypoint, wc, m_waypoint) =
            load_model(dir, "waypoint", |vb, c: &WaypointConfig| WaypointModel::load(vb, c), device)?;
        let mismatch = |model, field, found, other, expected| {
            if found == expected {
                Ok(())
            } else {
                Err(weights_err(model, WeightsProblem::SizeMismatch { field, found, other, expected }))
            }
        };
        mismatch("inpaint", "classes", ic.classes.min(NUM_CLASSES), "the world", NUM_CLASSES)?;
        mismatch("room-type", "height", rc.height, "inpaint", ic.height)?;
        mismatch("room-type", "classes", rc.classes, "inpaint", ic.classes)?;
        mismatch("room-type", "rooms", rc.rooms, "the world", RoomType::ALL.len())?;
        mismatch("spade", "height", sc.height, "inpaint", ic.height)?;
        mismatch("spade", "classes", sc.classes, "inpaint", ic.classes)?;
        mismatch("waypoint", "height", wc.height, "inpaint", ic.height)?;
        let object_weights = world_object_weights(ic.classes)?;
        let manifests = BTreeMap::from([
            ("inpaint", m_inpaint),
            ("room-type", m_room),
            ("spade", m_spade),
            ("waypoint", m_waypoint),
        ]);
        Ok(Self { inpaint, room, spade, waypoint, object_weights, manifests })
    }

    /// Panorama height H of every model.
    pub fn height(&self) -> usize {
        self.inpaint.config().height
    }

    /// The models as the tree takes them (cheap: tensors are shared).
    pub fn models(&self) -> ImaginationModels {
        ImaginationModels {
            inpaint: self.inpaint.clone(),
            room: Some((self.room.clone(), self.object_weights.clone())),
            spade: self.spade.clone(),
            waypoint: Some(self.waypoint.clone()),
        }
    }
}

//! Named, shape-checked weights: a safetensors file (mmap), an in-memory map, or seeded random values.
//!
//! The model asks for every tensor by its full DUET key and expected shape, so a missing key, a wrong
//! shape or a wrong dtype becomes a typed error naming the key instead of a panic deep in a matmul.

use std::cell::RefCell;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use candle_core::safetensors::MmapedSafetensors;
use candle_core::{Device, Tensor, Var};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::{PolicyError, Result};

/// How a random weight is initialised (only used by [`Weights::random`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Init {
    /// Matrix or embedding: normal(0, std).
    Normal,
    /// LayerNorm gain: 1.
    Ones,
    /// Bias or LayerNorm shift: 0.
    Zeros,
}

/// How the modules built from a [`Weights`] compute: chosen by how the weights were loaded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    /// Inference: f32 CPU `Linear`s, attention, LayerNorm and GELU run the crate's packed kernels
    /// (candle custom ops without a backward pass); other devices and dtypes use candle's ops.
    Kernels,
    /// Training: every module runs on differentiable candle ops over [`Var`] weights, so
    /// `loss.backward()` reaches every parameter the loss depends on.
    Autograd,
}

enum Source {
    Mmap(Box<MmapedSafetensors>, PathBuf),
    Map(HashMap<String, Tensor>),
    /// Trainable parameters: every `get` hands out the variable itself (gradients flow into it).
    Vars(HashMap<String, Var>),
    Random {
        rng: Box<RefCell<ChaCha8Rng>>,
        std: f32,
    },
    /// Zero-cost broadcast zeros: only the key names and shapes matter.
    Shapes,
}

/// A set of named weights the model loads from. Records which keys were used.
pub struct Weights {
    source: Source,
    device: Device,
    used: RefCell<BTreeMap<String, Tensor>>,
}

impl std::fmt::Debug for Weights {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let kind = match &self.source {
            Source::Mmap(_, p) => format!("mmap {}", p.display()),
            Source::Map(m) => format!("map of {} tensors", m.len()),
            Source::Vars(m) => format!("{} trainable variables", m.len()),
            Source::Random { std, .. } => format!("random (std {std})"),
            Source::Shapes => "shapes only".to_string(),
        };
        f.debug_struct("Weights").field("source", &kind).finish()
    }
}

impl Weights {
    /// Memory-map a safetensors file.
    pub fn from_safetensors(path: &Path, device: &Device) -> Result<Self> {
        if !path.is_file() {
            return Err(PolicyError::Io {
                path: path.to_path_buf(),
                source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
            });
        }
        // SAFETY: the file is mapped read-only; like every mmap user we rely on nobody truncating it
        // while the model is alive. One of the crate's two unsafe blocks (the other: `kernel::prefetch_l2`).
        #[allow(unsafe_code)]
        let st = unsafe { MmapedSafetensors::new(path) }
            .map_err(|e| PolicyError::Safetensors { path: path.to_path_buf(), message: e.to_string() })?;
        Ok(Self::new(Source::Mmap(Box::new(st), path.to_path_buf()), device))
    }

    /// Weights held in memory (tests, the converter, `VarMap`s).
    pub fn from_tensors(tensors: HashMap<String, Tensor>, device: &Device) -> Self {
        Self::new(Source::Map(tensors), device)
    }

    /// Trainable weights: every tensor of a safetensors file becomes a [`Var`], and the model built
    /// from them runs on [`Backend::Autograd`].
    pub fn trainable_from_safetensors(path: &Path, device: &Device) -> Result<Self> {
        if !path.is_file() {
            return Err(PolicyError::Io {
                path: path.to_path_buf(),
                source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
            });
        }
        let tensors = candle_core::safetensors::load(path, device)
            .map_err(|e| PolicyError::Safetensors { path: path.to_path_buf(), message: e.to_string() })?;
        let vars = tensors
            .into_iter()
            .map(|(k, t)| Ok((k, Var::from_tensor(&t)?)))
            .collect::<candle_core::Result<HashMap<_, _>>>()?;
        Ok(Self::from_vars(vars, device))
    }

    /// Trainable weights from variables (e.g. the contents of a `candle_nn::VarMap`): the model runs on
    /// [`Backend::Autograd`] and shares the variables, so an optimiser over them trains it.
    pub fn from_vars(vars: HashMap<String, Var>, device: &Device) -> Self {
        Self::new(Source::Vars(vars), device)
    }

    /// Trainable weights sharing the variables of a `candle_nn::VarMap` (what candle's optimisers step).
    pub fn from_varmap(varmap: &candle_nn::VarMap, device: &Device) -> Self {
        let vars = varmap.data().lock().map(|m| m.clone()).unwrap_or_else(|poisoned| poisoned.into_inner().clone());
        Self::from_vars(vars, device)
    }

    /// The trainable variables by key (empty unless built by [`Weights::from_vars`] or
    /// [`Weights::trainable_from_safetensors`]).
    pub fn vars(&self) -> BTreeMap<String, Var> {
        match &self.source {
            Source::Vars(m) => m.iter().map(|(k, v)| (k.clone(), v.clone())).collect(),
            _ => BTreeMap::new(),
        }
    }

    /// How modules loaded from these weights compute.
    pub fn backend(&self) -> Backend {
        match self.source {
            Source::Vars(_) => Backend::Autograd,
            _ => Backend::Kernels,
        }
    }

    /// Seeded random weights of whatever shapes the model asks for (benchmarks, fusion tests).
    ///
    /// Matrices are normal(0, `std`), LayerNorm gains 1, biases 0. Values depend only on the seed and
    /// on the order the model loads its keys, which is fixed by the code.
    pub fn random(seed: u64, std: f32, device: &Device) -> Self {
        Self::new(Source::Random { rng: Box::new(RefCell::new(ChaCha8Rng::seed_from_u64(seed))), std }, device)
    }

    fn new(source: Source, device: &Device) -> Self {
        Self { source, device: device.clone(), used: RefCell::new(BTreeMap::new()) }
    }

    /// The device tensors are loaded on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Root path for model loading.
    pub fn root(&self) -> Vb<'_> {
        Vb { weights: self, prefix: String::new() }
    }

    /// Every key the model has asked for so far, with its expected shape.
    pub fn used_keys(&self) -> BTreeMap<String, Vec<usize>> {
        self.used.borrow().iter().map(|(k, t)| (k.clone(), t.dims().to_vec())).collect()
    }

    /// Every tensor the model has loaded so far, by key (e.g. to save random weights).
    pub fn loaded_tensors(&self) -> HashMap<String, Tensor> {
        self.used.borrow().iter().map(|(k, t)| (k.clone(), t.clone())).collect()
    }

    /// Keys in the source the model did not use (empty for random weights).
    pub fn unused_keys(&self) -> Vec<String> {
        let used = self.used.borrow();
        let mut names: Vec<String> = match &self.source {
            Source::Mmap(st, _) => st.tensors().into_iter().map(|(n, _)| n).collect(),
            Source::Map(m) => m.keys().cloned().collect(),
            Source::Vars(m) => m.keys().cloned().collect(),
            Source::Random { .. } | Source::Shapes => vec![],
        };
        names.retain(|n| !used.contains_key(n));
        names.sort();
        names
    }

    /// Fail with [`PolicyError::UnusedWeights`] if the source holds keys the model did not load.
    pub fn ensure_all_used(&self) -> Result<()> {
        let unused = self.unused_keys();
        match unused.first() {
            None => Ok(()),
            Some(first) => Err(PolicyError::UnusedWeights { count: unused.len(), first: first.clone() }),
        }
    }

    fn get(&self, key: &str, shape: &[usize], init: Init) -> Result<Tensor> {
        let tensor = match &self.source {
            Source::Mmap(st, _) => {
                let view = st.get(key).map_err(|_| PolicyError::MissingWeight { key: key.into() })?;
                check_meta(key, shape, view.shape(), format!("{:?}", view.dtype()), "F32")?;
                st.load(key, &self.device)?
            }
            Source::Map(m) => {
                let t = m.get(key).ok_or_else(|| PolicyError::MissingWeight { key: key.into() })?;
                check_meta(key, shape, t.dims(), format!("{:?}", t.dtype()), "F32")?;
                t.to_device(&self.device)?
            }
            Source::Vars(m) => {
                let v = m.get(key).ok_or_else(|| PolicyError::MissingWeight { key: key.into() })?;
                check_meta(key, shape, v.dims(), format!("{:?}", v.dtype()), "F32")?;
                v.as_tensor().clone()
            }
            Source::Random { rng, std } => {
                let n: usize = shape.iter().product();
                let data: Vec<f32> = match init {
                    Init::Ones => vec![1.0; n],
                    Init::Zeros => vec![0.0; n],
                    Init::Normal => {
                        let mut rng = rng.borrow_mut();
                        (0..n).map(|_| normal(&mut rng) * std).collect()
                    }
                };
                Tensor::from_vec(data, shape, &self.device)?
            }
            Source::Shapes => Tensor::new(0f32, &self.device)?.broadcast_as(shape)?,
        };
        self.used.borrow_mut().insert(key.to_string(), tensor.clone());
        Ok(tensor)
    }
}

fn check_meta(key: &str, expected: &[usize], found: &[usize], dtype: String, want: &str) -> Result<()> {
    // safetensors spells it F32, candle f32: compare case-insensitively.
    if !dtype.eq_ignore_ascii_case(want) {
        return Err(PolicyError::WeightDtype {
            key: key.into(),
            expected: want.to_lowercase(),
            found: dtype.to_lowercase(),
        });
    }
    if expected != found {
        return Err(PolicyError::WeightShape { key: key.into(), expected: expected.to_vec(), found: found.to_vec() });
    }
    Ok(())
}

/// Standard normal sample (Box-Muller) from a seeded stream.
fn normal(rng: &mut ChaCha8Rng) -> f32 {
    let u1: f64 = rng.random::<f64>().max(f64::MIN_POSITIVE);
    let u2: f64 = rng.random::<f64>();
    ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
}

/// A key prefix into [`Weights`], like candle's `VarBuilder`: `vb.pp("layer").pp(0).get(..)`.
#[derive(Debug, Clone)]
pub struct Vb<'a> {
    weights: &'a Weights,
    prefix: String,
}

impl<'a> Vb<'a> {
    /// Descend one key segment.
    pub fn pp(&self, segment: impl std::fmt::Display) -> Self {
        let prefix = if self.prefix.is_empty() { segment.to_string() } else { format!("{}.{segment}", self.prefix) };
        Self { weights: self.weights, prefix }
    }

    /// Load `prefix.name` with the expected shape.
    pub fn get(&self, shape: &[usize], name: &str, init: Init) -> Result<Tensor> {
        self.weights.get(&self.pp(name).prefix, shape, init)
    }

    /// The device of the underlying weights.
    pub fn device(&self) -> &Device {
        self.weights.device()
    }

    /// How modules loaded from here compute.
    pub fn backend(&self) -> Backend {
        self.weights.backend()
    }
}

/// Names of every key a model built from `cfg` loads, with shapes (what a converter checks against).
pub fn expected_keys<F, T>(build: F) -> Result<BTreeMap<String, Vec<usize>>>
where
    F: FnOnce(Vb<'_>) -> Result<T>,
{
    let weights = Weights::new(Source::Shapes, &Device::Cpu);
    build(weights.root())?;
    Ok(weights.used_keys())
}

/// The safetensors `__metadata__` map of a file (empty if it has none); reads only the header.
pub fn read_safetensors_metadata(path: &Path) -> Result<BTreeMap<String, String>> {
    use std::io::Read;
    let io = |source| PolicyError::Io { path: path.to_path_buf(), source };
    let bad = |message: String| PolicyError::Safetensors { path: path.to_path_buf(), message };
    let mut file = std::fs::File::open(path).map_err(io)?;
    let mut len = [0u8; 8];
    file.read_exact(&mut len).map_err(io)?;
    let len = u64::from_le_bytes(len);
    // The header length is read from the file: never allocate more than the file holds.
    let file_len = file.metadata().map_err(io)?.len();
    if len > file_len.saturating_sub(8) || len > 100_000_000 {
        return Err(bad(format!("header length {len} is longer than the {file_len}-byte file can hold")));
    }
    let mut header = vec![0u8; len as usize];
    file.read_exact(&mut header).map_err(io)?;
    let header: serde_json::Value = serde_json::from_slice(&header).map_err(|e| bad(format!("header JSON: {e}")))?;
    let mut out = BTreeMap::new();
    if let Some(meta) = header.get("__metadata__").and_then(|m| m.as_object()) {
        for (k, v) in meta {
            if let Some(s) = v.as_str() {
                out.insert(k.clone(), s.to_string());
            }
        }
    }
    Ok(out)
}

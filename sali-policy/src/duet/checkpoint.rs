//! DUET's on-disk PyTorch checkpoint (`torch.save` zip) to flat f32 safetensors under the model's keys.
//!
//! Handles the fine-tuned layout `ckpt['vln_bert']['state_dict']` (keys `vln_bert.` / `module.vln_bert.`),
//! a bare `{'state_dict': ..}` and the flat pre-training layout (`bert.` prefix, heads at top level). The
//! pickle is parsed with candle's reader (`candle_core::pickle`), whose `key` argument only reaches one
//! level, so the nested dicts are walked here. No Python needed.

use std::collections::{BTreeMap, HashMap};
use std::io::Read;
use std::path::Path;

use candle_core::pickle::{Object, Stack, TensorInfo};
use candle_core::{DType, Device, Tensor};

use crate::config::Config;
use crate::error::{PolicyError, Result};
use crate::model::GlocalTextPathNavCMT;
use crate::weights::expected_keys;

/// Keys of pre-training heads and text-update layers that a navigation model does not have.
const PRETRAIN_ONLY: [&str; 6] =
    ["mlm_head.", "image_classifier.", "mrc_head.", ".lang_self_att.", ".lang_inter.", ".lang_output."];

/// What a conversion did.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvertReport {
    /// Tensors written.
    pub written: usize,
    /// Parameters written.
    pub parameters: usize,
    /// Checkpoint keys dropped because they belong to pre-training only.
    pub dropped: Vec<String>,
}

fn ckpt_err(path: &Path, message: impl Into<String>) -> PolicyError {
    PolicyError::Checkpoint { path: path.to_path_buf(), message: message.into() }
}

fn dict_get(obj: Object, key: &str) -> std::result::Result<Object, Object> {
    match obj {
        Object::Dict(kv) => {
            let mut found = None;
            let mut rest = vec![];
            for (k, v) in kv {
                if found.is_none() && k == Object::Unicode(key.to_string()) {
                    found = Some(v);
                } else {
                    rest.push((k, v));
                }
            }
            found.ok_or(Object::Dict(rest))
        }
        other => Err(other),
    }
}

fn dict_has(obj: &Object, key: &str) -> bool {
    matches!(obj, Object::Dict(kv) if kv.iter().any(|(k, _)| *k == Object::Unicode(key.to_string())))
}

/// Read every tensor of the model state dict in a DUET checkpoint, with its stored key (prefixes kept).
pub fn read_state_dict(path: &Path) -> Result<Vec<(String, Tensor)>> {
    let file = std::fs::File::open(path).map_err(|source| PolicyError::Io { path: path.to_path_buf(), source })?;
    let mut zip = zip::ZipArchive::new(std::io::BufReader::new(file))
        .map_err(|e| ckpt_err(path, format!("not a torch.save zip archive: {e}")))?;
    let pkl_name = zip
        .file_names()
        .filter_map(|n| n.ok().map(|n| n.into_owned()))
        .find(|n| n.ends_with("data.pkl"))
        .ok_or_else(|| ckpt_err(path, "no data.pkl in the archive"))?;
    let dir_name = std::path::PathBuf::from(pkl_name.trim_end_matches(".pkl"));
    let obj = {
        let entry = zip.by_name(&pkl_name).map_err(|e| ckpt_err(path, e.to_string()))?;
        let mut pickle = Vec::new();
        entry
            .take(MAX_PICKLE_BYTES + 1)
            .read_to_end(&mut pickle)
            .map_err(|e| ckpt_err(path, format!("reading {pkl_name}: {e}")))?;
        if pickle.len() as u64 > MAX_PICKLE_BYTES {
            return Err(ckpt_err(path, format!("{pkl_name} is larger than {MAX_PICKLE_BYTES} bytes")));
        }
        check_pickle(&pickle).map_err(|m| ckpt_err(path, format!("pickle: {m}")))?;
        let mut stack = Stack::empty();
        stack.read_loop(&mut std::io::Cursor::new(&pickle)).map_err(|e| ckpt_err(path, format!("pickle: {e}")))?;
        stack.finalize().map_err(|e| ckpt_err(path, format!("pickle: {e}")))?
    };
    // Fine-tuned: {'vln_bert': {'state_dict': ..}}; plain: {'state_dict': ..}; pre-training: flat.
    let state = if dict_has(&obj, "vln_bert") {
        let inner = dict_get(obj, "vln_bert").map_err(|_| ckpt_err(path, "vln_bert"))?;
        dict_get(inner, "state_dict").map_err(|_| ckpt_err(path, "ckpt['vln_bert'] has no 'state_dict'"))?
    } else if dict_has(&obj, "state_dict") {
        dict_get(obj, "state_dict").map_err(|_| ckpt_err(path, "state_dict"))?
    } else {
        obj
    };
    let Object::Dict(entries) = state else {
        return Err(ckpt_err(path, "the state dict is not a dict"));
    };
    let mut infos: Vec<TensorInfo> = vec![];
    for (k, v) in entries {
        let name = k.clone().unicode().unwrap_or_else(|_| format!("{k:?}"));
        if !rebuild_args_well_formed(&v) {
            return Err(ckpt_err(path, format!("tensor `{name}`: malformed torch rebuild arguments")));
        }
        match v.into_tensor_info(k, &dir_name) {
            Ok(Some(info)) => infos.push(info),
            Ok(None) => {}
            Err(e) => return Err(ckpt_err(path, format!("tensor `{name}`: {e}"))),
        }
    }
    if infos.is_empty() {
        return Err(ckpt_err(path, "no tensors in the state dict"));
    }
    infos
        .into_iter()
        .map(|info| {
            let t = read_tensor(&mut zip, &info).map_err(|m| ckpt_err(path, format!("tensor `{}`: {m}", info.name)))?;
            Ok((info.name, t))
        })
        .collect()
}

/// A state dict's pickle is tens of kilobytes (the tensors live in separate archive entries); more is refused.
const MAX_PICKLE_BYTES: u64 = 64 << 20;

/// Walk the opcodes candle's pickle reader knows, with its argument layouts, and refuse what it would panic on or
/// over-allocate for: a `LONG1` of more than 8 bytes (candle shifts past 64 bits) and a string length beyond the
/// bytes left (candle allocates the claimed length first). An opcode candle does not know ends the walk: candle
/// itself reports it.
fn check_pickle(bytes: &[u8]) -> std::result::Result<(), String> {
    let mut at = 0usize;
    let take = |at: &mut usize, n: usize| -> std::result::Result<&[u8], String> {
        let end = at.checked_add(n).filter(|&e| e <= bytes.len()).ok_or_else(|| format!("truncated at byte {at}"))?;
        let s = &bytes[*at..end];
        *at = end;
        Ok(s)
    };
    while at < bytes.len() {
        let op = bytes[at];
        let pos = at;
        at += 1;
        match op {
            b'.' => return Ok(()),
            // PROTO, BINPUT, BINGET, BININT1 / LONG_BINPUT, LONG_BINGET, BININT / BININT2 / BINFLOAT.
            0x80 | b'q' | b'h' | b'K' => {
                take(&mut at, 1)?;
            }
            b'r' | b'j' | b'J' => {
                take(&mut at, 4)?;
            }
            b'M' => {
                take(&mut at, 2)?;
            }
            b'G' => {
                take(&mut at, 8)?;
            }
            // GLOBAL: module and name, each up to a newline.
            b'c' => {
                for _ in 0..2 {
                    let rest = &bytes[at..];
                    let n = rest
                        .iter()
                        .position(|&b| b == b'\n')
                        .ok_or_else(|| format!("GLOBAL at byte {pos}: no newline"))?;
                    at += n + 1;
                }
            }
            b'X' => {
                let len = take(&mut at, 4)?;
                let len = u32::from_le_bytes([len[0], len[1], len[2], len[3]]) as usize;
                take(&mut at, len).map_err(|_| format!("BINUNICODE at byte {pos} claims {len} bytes"))?;
            }
            0x8a => {
                let n = take(&mut at, 1)?[0] as usize;
                if n > 8 {
                    return Err(format!("LONG1 at byte {pos} has {n} bytes (at most 8 fit an i64)"));
                }
                take(&mut at, n)?;
            }
            b')' | b'R' | b'(' | b't' | b'Q' | 0x85 | 0x86 | 0x87 | 0x88 | 0x89 | b'N' | b's' | b'u' | b'}' | b'd'
            | b'b' | 0x81 | b']' | b'a' | b'e' => {}
            _ => return Ok(()),
        }
    }
    Ok(())
}

/// Whether candle's `Object::into_tensor_info` can take `v` apart without indexing past a tuple: it removes fixed
/// positions from the tuples of `_rebuild_from_type_v2`, `_rebuild_parameter`, `_rebuild_tensor_v2` and the
/// persistent storage id, and panics on shorter ones (found by `fuzz/` target `checkpoint`). Anything else it rejects
/// with an error or skips, so this only checks those lengths.
fn rebuild_args_well_formed(v: &Object) -> bool {
    let is = |o: &Object, module: &str, class: &str| matches!(o, Object::Class { module_name, class_name } if module_name == module && class_name == class);
    let Object::Reduce { callable, args } = v else { return true };
    let (callable, args): (&Object, &Object) = if is(callable, "torch._tensor", "_rebuild_from_type_v2") {
        match &**args {
            Object::Tuple(a) if a.len() >= 3 => (&a[0], &a[2]),
            Object::Tuple(_) => return false,
            _ => return true,
        }
    } else if is(callable, "torch._utils", "_rebuild_parameter") {
        match &**args {
            Object::Tuple(a) if a.is_empty() => return false,
            Object::Tuple(a) => match &a[0] {
                Object::Reduce { callable, args } => (callable, args),
                _ => return true,
            },
            _ => return true,
        }
    } else {
        (callable, args)
    };
    if !is(callable, "torch._utils", "_rebuild_tensor_v2") {
        return true;
    }
    // candle scales the storage offset to bytes (`offset as usize * 8` at most): it must not overflow.
    let offset_fits = |o: &Object| match *o {
        Object::Int(i) => (i as usize).checked_mul(8).is_some(),
        Object::Long(l) => (l as usize).checked_mul(8).is_some(),
        _ => true,
    };
    match args {
        Object::Tuple(a) if a.len() < 4 || !offset_fits(&a[1]) => false,
        Object::Tuple(a) => match &a[0] {
            Object::PersistentLoad(id) => !matches!(&**id, Object::Tuple(t) if t.len() < 5),
            _ => true,
        },
        _ => true,
    }
}

/// Read one tensor's storage and apply its (possibly strided) layout; the result is f32.
fn read_tensor<R: Read + std::io::Seek>(
    zip: &mut zip::ZipArchive<R>,
    info: &TensorInfo,
) -> std::result::Result<Tensor, String> {
    let mut bytes = vec![];
    zip.by_name(&info.path)
        .map_err(|e| format!("storage {}: {e}", info.path))?
        .read_to_end(&mut bytes)
        .map_err(|e| e.to_string())?;
    let elem = info.dtype.size_in_bytes();
    if !matches!(info.dtype, DType::F32 | DType::F16 | DType::BF16 | DType::F64) {
        return Err(format!("dtype {:?} is not a float type", info.dtype));
    }
    let n_storage = bytes.len() / elem;
    let storage = Tensor::from_raw_buffer(&bytes[..n_storage * elem], info.dtype, &[n_storage], &Device::Cpu)
        .and_then(|t| t.to_dtype(DType::F32))
        .and_then(|t| t.to_vec1::<f32>())
        .map_err(|e| e.to_string())?;
    // candle's pickle reader stores the storage offset in bytes.
    let offset = info.layout.start_offset() / elem;
    let dims = info.layout.dims().to_vec();
    let strides = info.layout.stride().to_vec();
    // The shape comes from the pickle: check it against the storage the archive really holds before allocating
    // (a state dict's tensors never have more elements than their storage).
    let count = dims.iter().try_fold(1usize, |acc, &d| acc.checked_mul(d));
    let count = match count {
        Some(count) if count <= n_storage => count,
        _ => return Err(format!("shape {dims:?} has more elements than its {n_storage}-element storage")),
    };
    let mut data = Vec::with_capacity(count);
    let mut index = vec![0usize; dims.len()];
    let out_of_storage = || format!("layout {dims:?} / strides {strides:?} reaches past a {n_storage}-element storage");
    for _ in 0..count {
        let pos = index
            .iter()
            .zip(&strides)
            .try_fold(offset, |acc, (i, s)| i.checked_mul(*s).and_then(|x| acc.checked_add(x)))
            .ok_or_else(out_of_storage)?;
        data.push(*storage.get(pos).ok_or_else(out_of_storage)?);
        for d in (0..dims.len()).rev() {
            index[d] += 1;
            if index[d] < dims[d] {
                break;
            }
            index[d] = 0;
        }
    }
    Tensor::from_vec(data, dims, &Device::Cpu).map_err(|e| e.to_string())
}

/// DUET's stored key to the model key: strip `module.`, then `vln_bert.` or `bert.`.
pub fn model_key(stored: &str) -> &str {
    let k = stored.strip_prefix("module.").unwrap_or(stored);
    k.strip_prefix("vln_bert.").or_else(|| k.strip_prefix("bert.")).unwrap_or(k)
}

/// Map a checkpoint to the model's keys and check names and shapes against a model built from `cfg`.
/// Returns the tensors to write and the dropped pre-training keys.
pub fn map_to_model(
    path: &Path,
    stored: Vec<(String, Tensor)>,
    cfg: &Config,
) -> Result<(BTreeMap<String, Tensor>, Vec<String>)> {
    let expected = expected_keys(|vb| GlocalTextPathNavCMT::load(vb, cfg))?;
    let mut out = BTreeMap::new();
    let mut dropped = vec![];
    for (name, t) in stored {
        let key = model_key(&name).to_string();
        match expected.get(&key) {
            Some(shape) => {
                if t.dims() != shape.as_slice() {
                    return Err(PolicyError::WeightShape { key, expected: shape.clone(), found: t.dims().to_vec() });
                }
                if out.insert(key.clone(), t).is_some() {
                    return Err(ckpt_err(path, format!("key `{key}` appears twice after stripping prefixes")));
                }
            }
            None if PRETRAIN_ONLY.iter().any(|p| key.starts_with(p.trim_start_matches('.')) || key.contains(p)) => {
                dropped.push(name)
            }
            None => {
                return Err(ckpt_err(path, format!("key `{name}` (model key `{key}`) is not a weight of this config")));
            }
        }
    }
    if let Some(missing) = expected.keys().find(|k| !out.contains_key(*k)) {
        return Err(PolicyError::MissingWeight { key: missing.clone() });
    }
    Ok((out, dropped))
}

/// Convert `checkpoint` to a flat f32 safetensors file at `out`, with the config JSON in its metadata
/// under `config`.
pub fn convert(checkpoint: &Path, out: &Path, cfg: &Config) -> Result<ConvertReport> {
    cfg.validate()?;
    let stored = read_state_dict(checkpoint)?;
    let (tensors, dropped) = map_to_model(checkpoint, stored, cfg)?;
    let parameters = tensors.values().map(Tensor::elem_count).sum();
    let mut meta = HashMap::new();
    meta.insert("config".to_string(), serde_json::to_string(cfg).map_err(|e| PolicyError::Config(e.to_string()))?);
    meta.insert("format".to_string(), "pt".to_string());
    let bytes = safetensors::serialize(tensors.iter(), Some(meta))
        .map_err(|e| PolicyError::Safetensors { path: out.to_path_buf(), message: e.to_string() })?;
    // Through a temporary file: a failed conversion leaves a previous `out` whole.
    sali_io::write_atomically(out, |w| w.write_all(&bytes))
        .map_err(|source| PolicyError::Io { path: out.to_path_buf(), source })?;
    Ok(ConvertReport { written: tensors.len(), parameters, dropped })
}

//! Parity against a reference folder recorded from DUET's own code (`shared/reference/duet-small/`).
//!
//! For every recorded model call the candle model is run on the recorded inputs and each output is
//! compared with DUET's: max abs difference over valid rows, and the exact `-inf` pattern of logits.

use std::fmt;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};

use crate::config::Config;
use crate::duet::reference::TensorFile;
use crate::error::{PolicyError, Result};
use crate::model::{GlocalTextPathNavCMT, NavigationOutputs};
use crate::weights::Weights;

/// Tolerances of the comparison.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tolerances {
    /// Max abs diff on embeddings (`txt/pano/gmap/vp_embeds`).
    pub embeds: f32,
    /// Max abs diff on logits, fusion weights and probabilities.
    pub logits: f32,
}

impl Default for Tolerances {
    fn default() -> Self {
        Self { embeds: 2e-5, logits: 1e-5 }
    }
}

/// One compared tensor.
#[derive(Debug, Clone, PartialEq)]
pub struct Comparison {
    /// File name (`step.safetensors`, ...).
    pub file: String,
    /// Tensor name with its step prefix (`t1.fused_logits`).
    pub name: String,
    /// Max abs difference over valid, finite entries.
    pub max_abs_diff: f32,
    /// Tolerance applied.
    pub tolerance: f32,
    /// Number of entries where one side is -inf/NaN and the other is not (must be 0).
    pub pattern_mismatches: usize,
}

impl Comparison {
    /// Within tolerance with an identical non-finite pattern.
    pub fn passed(&self) -> bool {
        self.pattern_mismatches == 0 && self.max_abs_diff <= self.tolerance
    }
}

/// All comparisons of a reference folder.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ParityReport {
    /// In the order they were made.
    pub comparisons: Vec<Comparison>,
}

impl ParityReport {
    /// Every comparison passed (and there was at least one).
    pub fn passed(&self) -> bool {
        !self.comparisons.is_empty() && self.comparisons.iter().all(Comparison::passed)
    }

    /// The largest difference over tensors whose name ends with `suffix` (e.g. `"logits"`).
    pub fn max_diff(&self, suffix: &str) -> f32 {
        self.comparisons.iter().filter(|c| c.name.ends_with(suffix)).map(|c| c.max_abs_diff).fold(0.0, f32::max)
    }
}

impl fmt::Display for ParityReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "{:<20} {:<26} {:>12} {:>9} {:>8}  result", "file", "tensor", "max|diff|", "tol", "-inf")?;
        for c in &self.comparisons {
            writeln!(
                f,
                "{:<20} {:<26} {:>12.3e} {:>9.1e} {:>8}  {}",
                c.file,
                c.name,
                c.max_abs_diff,
                c.tolerance,
                if c.pattern_mismatches == 0 { "same".to_string() } else { c.pattern_mismatches.to_string() },
                if c.passed() { "ok" } else { "FAIL" }
            )?;
        }
        let failed = self.comparisons.iter().filter(|c| !c.passed()).count();
        write!(f, "{} tensors compared, {failed} failed", self.comparisons.len())
    }
}

/// Compare `ours` with `theirs` (same shape). For `[B, L, D]` embeddings, `rows [B, L]` selects the
/// valid rows; padding rows are not meaningful in DUET's outputs.
pub fn compare(ours: &Tensor, theirs: &Tensor, rows: Option<&Tensor>) -> Result<(f32, usize)> {
    if ours.dims() != theirs.dims() {
        return Err(PolicyError::Input {
            name: "reference".into(),
            message: format!("shape {:?} vs reference {:?}", ours.dims(), theirs.dims()),
        });
    }
    let a = ours.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?;
    let b = theirs.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?;
    let row_len = match (rows, ours.rank()) {
        (Some(_), 3) => ours.dims()[2],
        _ => 1,
    };
    let valid: Option<Vec<u8>> = match rows {
        Some(r) => Some(r.to_dtype(DType::U8)?.flatten_all()?.to_vec1::<u8>()?),
        None => None,
    };
    let (mut max, mut mismatches) = (0.0f32, 0usize);
    for (i, (&x, &y)) in a.iter().zip(&b).enumerate() {
        if let Some(v) = &valid
            && v.get(i / row_len).copied().unwrap_or(0) == 0
        {
            continue;
        }
        match (x.is_finite(), y.is_finite()) {
            (true, true) => max = max.max((x - y).abs()),
            (false, false) if x == y => {}
            _ => mismatches += 1,
        }
    }
    Ok((max, mismatches))
}

/// One of our tensors beside DUET's recording of it, compared over `rows` (an embedding's valid rows).
#[derive(Debug, Clone)]
pub struct Recorded<'a> {
    /// Tensor name with its step prefix.
    pub name: String,
    /// Ours.
    pub ours: &'a Tensor,
    /// DUET's.
    pub theirs: &'a Tensor,
    /// `[B, L]` valid rows, for `[B, L, D]` embeddings.
    pub rows: Option<&'a Tensor>,
    /// Tolerance to apply.
    pub tolerance: f32,
}

/// Navigation's outputs and `probs` (softmax of the fused logits) beside what DUET recorded under
/// `prefix` in `file`, in the table's order; the embeddings count DUET's `gmap_masks` / `vp_masks` rows.
/// The object logits (REVERIE only) are left to the caller, which decides what a one-sided head means.
pub fn navigation_outputs<'a>(
    nav: &'a NavigationOutputs,
    probs: &'a Tensor,
    file: &'a TensorFile,
    prefix: &str,
    tol: Tolerances,
) -> Result<Vec<Recorded<'a>>> {
    let (gmap_masks, vp_masks) = (file.get(&format!("{prefix}gmap_masks"))?, file.get(&format!("{prefix}vp_masks"))?);
    let pairs = [
        ("gmap_embeds", &nav.gmap_embeds, Some(gmap_masks), tol.embeds),
        ("vp_embeds", &nav.vp_embeds, Some(vp_masks), tol.embeds),
        ("fuse_weights", &nav.fuse_weights, None, tol.logits),
        ("global_logits", &nav.global_logits, None, tol.logits),
        ("local_logits", &nav.local_logits, None, tol.logits),
        ("fused_logits", &nav.fused_logits, None, tol.logits),
        ("fused_probs", probs, None, tol.logits),
    ];
    pairs
        .into_iter()
        .map(|(name, ours, rows, tolerance)| {
            let name = format!("{prefix}{name}");
            Ok(Recorded { theirs: file.get(&name)?, name, ours, rows, tolerance })
        })
        .collect()
}

/// Run the model on every recorded call in `file` and compare with the recorded outputs.
pub fn check_file(model: &GlocalTextPathNavCMT, file: &TensorFile, tol: Tolerances) -> Result<Vec<Comparison>> {
    let fname = file.path().file_name().map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    let mut out = vec![];
    let mut push =
        |name: String, ours: &Tensor, theirs: &Tensor, rows: Option<&Tensor>, tolerance: f32| -> Result<()> {
            let (max_abs_diff, pattern_mismatches) = compare(ours, theirs, rows)?;
            out.push(Comparison { file: fname.clone(), name, max_abs_diff, tolerance, pattern_mismatches });
            Ok(())
        };
    let txt_masks = file.get("txt_masks")?;
    let text = model.forward_language(file.get("txt_ids")?, txt_masks)?;
    push("txt_embeds".into(), &text.txt_embeds, file.get("txt_embeds")?, Some(txt_masks), tol.embeds)?;
    for prefix in file.step_prefixes() {
        let n = |s: &str| format!("{prefix}{s}");
        let pano = model.forward_panorama(&file.panorama_inputs(&prefix)?)?;
        let ref_masks = file.get(&n("pano_masks"))?;
        push(n("pano_masks"), &pano.pano_masks, ref_masks, None, 0.0)?;
        push(n("pano_embeds"), &pano.pano_embeds, file.get(&n("pano_embeds"))?, Some(ref_masks), tol.embeds)?;

        let inp = file.navigation_inputs(&prefix)?;
        let nav = model.forward_navigation(&text, &inp)?;
        let probs = candle_nn::ops::softmax_last_dim(&nav.fused_logits)?;
        for r in navigation_outputs(&nav, &probs, file, &prefix, tol)? {
            push(r.name, r.ours, r.theirs, r.rows, r.tolerance)?;
        }
        match (&nav.obj_logits, file.opt(&n("obj_logits"))) {
            (Some(ours), Some(theirs)) => push(n("obj_logits"), ours, theirs, None, tol.logits)?,
            (None, None) => {}
            _ => {
                return Err(PolicyError::MissingTensor { path: file.path().to_path_buf(), name: n("obj_logits") });
            }
        }
    }
    Ok(out)
}

/// The files of a reference folder, in the order they are checked.
pub const REFERENCE_FILES: [&str; 3] = ["step.safetensors", "episode.safetensors", "batch.safetensors"];

/// Load `config.json` + `weights.safetensors` of a reference folder.
pub fn load_reference_model(dir: &Path, device: &Device) -> Result<GlocalTextPathNavCMT> {
    let cfg = Config::from_file(&dir.join("config.json"))?;
    let weights = Weights::from_safetensors(&dir.join("weights.safetensors"), device)?;
    let model = GlocalTextPathNavCMT::load(weights.root(), &cfg)?;
    weights.ensure_all_used()?;
    Ok(model)
}

/// Check a model against every tensor file present in `dir` (at least one must be).
pub fn check_dir_with(model: &GlocalTextPathNavCMT, dir: &Path, tol: Tolerances) -> Result<ParityReport> {
    let mut report = ParityReport::default();
    let mut found = false;
    for name in REFERENCE_FILES {
        let path: PathBuf = dir.join(name);
        if !path.is_file() {
            continue;
        }
        found = true;
        report.comparisons.extend(check_file(model, &TensorFile::load(&path)?, tol)?);
    }
    if !found {
        return Err(PolicyError::MissingTensor { path: dir.to_path_buf(), name: REFERENCE_FILES.join(" / ") });
    }
    Ok(report)
}

/// Load the folder's model and check it against the folder's recordings.
pub fn check_dir(dir: &Path, tol: Tolerances) -> Result<ParityReport> {
    let model = load_reference_model(dir, &Device::Cpu)?;
    check_dir_with(&model, dir, tol)
}

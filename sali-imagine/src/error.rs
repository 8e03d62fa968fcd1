//! The crate's one error type.

/// Everything that can go wrong in `sali-imagine`; each variant names the model and the input, key or item.
#[derive(Debug, thiserror::Error)]
pub enum ImagineError {
    /// A tensor or slice given to a model or function has the wrong shape.
    #[error("{model}: input `{input}` has shape {got:?}, expected {expected}")]
    Shape { model: &'static str, input: &'static str, expected: String, got: Vec<usize> },
    /// Weights are missing, mis-shaped or unreadable (candle's message names the key).
    #[error("{model}: weights: {source}")]
    Weights {
        model: &'static str,
        #[source]
        source: candle_core::Error,
    },
    /// A configuration value cannot work (zero sizes, a height the network cannot halve often enough, ...).
    #[error("{model}: bad config `{field}`: {reason}")]
    Config { model: &'static str, field: &'static str, reason: String },
    /// A value is NaN, infinite or outside its documented range.
    #[error("{what}: bad value at index {index}: {value}")]
    BadValue { what: &'static str, index: usize, value: f64 },
    /// A tensor given to a model holds NaN or an infinity (flat index of the first one).
    #[error("{model}: input `{input}` has a non-finite value {value} at flat index {index}")]
    NonFinite { model: &'static str, input: &'static str, index: usize, value: f64 },
    /// An id (room type, semantic class) is outside the table it indexes.
    #[error("{what}: id {id} out of range (have {len})")]
    UnknownId { what: &'static str, id: usize, len: usize },
    /// Two inputs that must have the same length do not.
    #[error("{what}: lengths differ ({left} vs {right})")]
    LengthMismatch { what: &'static str, left: usize, right: usize },
    /// A metric was asked for over no pixels / no items.
    #[error("{what}: empty {over}")]
    Empty { what: &'static str, over: &'static str },
    /// A metric is mathematically undefined for these inputs (e.g. Pearson correlation of a constant image).
    #[error("{what}: undefined: {reason}")]
    Undefined { what: &'static str, reason: &'static str },
    /// A history frame given to the tree cannot be used.
    #[error("history frame {frame}: {reason}")]
    History { frame: usize, reason: String },
    /// An error inside a candle computation.
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
    /// An error from the projector (building guidance for the tree).
    #[error("projector: {0}")]
    Projector(#[from] sali_projector::ProjectorError),
}

/// `Result` with [`ImagineError`].
pub type Result<T> = std::result::Result<T, ImagineError>;

/// Checks that `t` has exactly `expected` dimensions (`None` = any size), naming the model and input.
pub(crate) fn check_dims(
    model: &'static str,
    input: &'static str,
    t: &candle_core::Tensor,
    expected: &[Option<usize>],
) -> Result<()> {
    let got = t.dims();
    let ok = got.len() == expected.len() && got.iter().zip(expected).all(|(g, e)| e.is_none_or(|e| e == *g));
    if ok {
        Ok(())
    } else {
        let exp: Vec<String> = expected.iter().map(|e| e.map_or("_".to_string(), |v| v.to_string())).collect();
        Err(ImagineError::Shape { model, input, expected: format!("[{}]", exp.join(", ")), got: got.to_vec() })
    }
}

/// Checks that every value of `t` is finite (one reduction: NaN or ±inf make the sum non-finite; a finite sum
/// can only overflow for values near f32::MAX, which no model input has).
pub(crate) fn check_finite(model: &'static str, input: &'static str, t: &candle_core::Tensor) -> Result<()> {
    let s = t.abs()?.sum_all()?.to_dtype(candle_core::DType::F64)?.to_scalar::<f64>()?;
    if s.is_finite() {
        Ok(())
    } else {
        let flat = t.flatten_all()?.to_dtype(candle_core::DType::F32)?.to_vec1::<f32>()?;
        let index = flat.iter().position(|v| !v.is_finite()).unwrap_or(0);
        Err(ImagineError::NonFinite { model, input, index, value: flat.get(index).copied().unwrap_or(f32::NAN) as f64 })
    }
}

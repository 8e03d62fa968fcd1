//! Plain host tensors: a shape and a row-major buffer, no ML framework.

use serde::{Deserialize, Serialize};

/// A dense row-major array with its shape, the exchange format between this crate and the policy.
///
/// The policy turns it into its own tensor type with one copy (`Tensor::from_vec(t.data, t.shape, dev)`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HostTensor<T> {
    /// Dimensions, batch first.
    pub shape: Vec<usize>,
    /// `shape.iter().product()` values, row-major.
    pub data: Vec<T>,
}

impl<T: Copy> HostTensor<T> {
    /// A tensor of `shape` filled with `value`.
    pub fn full(shape: &[usize], value: T) -> Self {
        let len = shape.iter().product();
        Self { shape: shape.to_vec(), data: vec![value; len] }
    }

    /// Flat offset of a multi-index, or `None` when it is out of bounds or of the wrong rank.
    pub fn offset(&self, index: &[usize]) -> Option<usize> {
        if index.len() != self.shape.len() {
            return None;
        }
        let mut offset = 0;
        for (&i, &n) in index.iter().zip(&self.shape) {
            if i >= n {
                return None;
            }
            offset = offset * n + i;
        }
        Some(offset)
    }

    /// The value at a multi-index, or `None` when it is out of bounds.
    pub fn get(&self, index: &[usize]) -> Option<T> {
        self.offset(index).map(|o| self.data[o])
    }

    /// Mutable row `index` (all but the last dimension given) as a slice of the last dimension.
    pub(crate) fn row_mut(&mut self, index: &[usize]) -> &mut [T] {
        let last = self.shape.last().copied().unwrap_or(1);
        let mut offset = 0;
        for (&i, &n) in index.iter().zip(&self.shape) {
            offset = offset * n + i;
        }
        let start = offset * last;
        &mut self.data[start..start + last]
    }
}

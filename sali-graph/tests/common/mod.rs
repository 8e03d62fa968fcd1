//! Test helpers: where `/work/shared` is, skipping when it is absent, reading reference tensors.

// Shared with the benchmark; each side uses part of it.
#[allow(dead_code)]
pub mod world;

use safetensors::{Dtype, SafeTensors};

#[allow(unused_imports)]
pub use sali_testkit::{shared as shared_file, shared_dir};

/// A reference tensor converted to a flat vector with its shape.
#[derive(Debug, Clone, PartialEq)]
pub struct RefTensor<T> {
    pub shape: Vec<usize>,
    pub data: Vec<T>,
}

fn view<'a>(st: &'a SafeTensors<'a>, name: &str) -> safetensors::tensor::TensorView<'a> {
    st.tensor(name).unwrap_or_else(|e| panic!("reference tensor `{name}`: {e}"))
}

pub fn f32s(st: &SafeTensors<'_>, name: &str) -> RefTensor<f32> {
    let v = view(st, name);
    assert_eq!(v.dtype(), Dtype::F32, "{name} dtype");
    let data = v.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
    RefTensor { shape: v.shape().to_vec(), data }
}

pub fn i64s(st: &SafeTensors<'_>, name: &str) -> RefTensor<i64> {
    let v = view(st, name);
    assert_eq!(v.dtype(), Dtype::I64, "{name} dtype");
    let data = v
        .data()
        .chunks_exact(8)
        .map(|c| i64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
        .collect();
    RefTensor { shape: v.shape().to_vec(), data }
}

pub fn u8s(st: &SafeTensors<'_>, name: &str) -> RefTensor<u8> {
    let v = view(st, name);
    assert_eq!(v.dtype(), Dtype::U8, "{name} dtype");
    RefTensor { shape: v.shape().to_vec(), data: v.data().to_vec() }
}

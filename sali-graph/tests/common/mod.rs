//! Test helpers: where `/work/shared` is, skipping when it is absent, reading reference tensors.

// Shared with the benchmark; each side uses part of it.
#[allow(dead_code)]
pub mod world;

use std::path::PathBuf;

use safetensors::{Dtype, SafeTensors};

/// `$SALI_SHARED`, else `../shared` relative to the workspace root.
pub fn shared_dir() -> PathBuf {
    match std::env::var_os("SALI_SHARED") {
        Some(dir) => PathBuf::from(dir),
        None => PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared")),
    }
}

/// The path of a shared file, or `None` (after saying why) when it is absent and
/// `SALI_REQUIRE_SHARED` is not `1`; with `SALI_REQUIRE_SHARED=1` a missing file fails the test.
pub fn shared_file(relative: &str) -> Option<PathBuf> {
    let path = shared_dir().join(relative);
    if path.is_file() {
        return Some(path);
    }
    let required = std::env::var("SALI_REQUIRE_SHARED").is_ok_and(|v| v == "1");
    assert!(!required, "SALI_REQUIRE_SHARED=1 but {} is missing", path.display());
    eprintln!("skipping: {} not found (set SALI_SHARED)", path.display());
    None
}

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

// Shared by the targets (included with `#[path]`): a scratch file for the readers that only take a path.
#![allow(dead_code)]

use std::path::PathBuf;

/// Write `data` to this process's scratch file with extension `ext` and return its path.
pub fn scratch_file(ext: &str, data: &[u8]) -> PathBuf {
    let path = std::env::temp_dir().join(format!("sali-fuzz-{}.{ext}", std::process::id()));
    std::fs::write(&path, data).expect("scratch file");
    path
}

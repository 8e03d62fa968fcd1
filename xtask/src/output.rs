//! How tasks write their outputs: through a temporary file renamed over the target (`sali_policy::duet::checkpoint::
//! write_atomically`), so a task that fails or is interrupted leaves the previous file whole.

use std::path::Path;

use anyhow::Context;

/// Write `bytes` to `path` atomically.
pub fn write(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    sali_policy::write_atomically(path, |w| w.write_all(bytes)).with_context(|| format!("writing {}", path.display()))
}

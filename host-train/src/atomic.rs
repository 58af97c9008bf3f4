//! Files replaced whole or not at all: a run killed mid-write leaves the
//! previous `checkpoint.bin` (or `policy.bin`, `es.csv`) intact.

use std::io::Write;
use std::path::{Path, PathBuf};

/// Writes `bytes` to `path.tmp`, syncs it and renames it over `path`; an
/// error names the file it happened on.
pub(crate) fn write(path: &Path, bytes: &[u8]) -> Result<(), (PathBuf, std::io::Error)> {
    let tmp = path.with_extension("tmp");
    let on_tmp = |e| (tmp.clone(), e);
    let mut f = std::fs::File::create(&tmp).map_err(on_tmp)?;
    f.write_all(bytes).map_err(on_tmp)?;
    f.sync_all().map_err(on_tmp)?;
    std::fs::rename(&tmp, path).map_err(|e| (path.to_owned(), e))
}

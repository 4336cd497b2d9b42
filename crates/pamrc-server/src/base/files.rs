//! Files of the data directory: atomic, durable writes, and their errors worded without the
//! server's own paths ([`super::redact`]).

use std::fs;
use std::io::Write;
use std::path::Path;

use super::error::{ApiError, ApiResult};
use super::redact::{scrub_paths, shown};

/// INTERNAL: `e` happened on the data directory's file `path` (shown as [`shown`], and any
/// path in `e` too).
pub fn io_error(path: &Path, e: impl std::fmt::Display) -> ApiError {
    ApiError::Internal(format!("data file {}: {}", shown(path), scrub_paths(&e.to_string())))
}

/// Makes the entries of `dir` durable (after a rename or a new file in it).
pub fn fsync_dir(dir: &Path) -> ApiResult<()> {
    fs::File::open(dir)
        .and_then(|f| f.sync_all())
        .map_err(|e| io_error(dir, e))
}

/// Writes `bytes` to `path` atomically (a temporary file renamed over it) and durably.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> ApiResult<()> {
    let dir = path.parent().ok_or_else(|| io_error(path, "no parent directory"))?;
    let mut tmp = tempfile::NamedTempFile::new_in(dir).map_err(|e| io_error(path, e))?;
    tmp.write_all(bytes)
        .and_then(|()| tmp.as_file().sync_all())
        .map_err(|e| io_error(path, e))?;
    tmp.persist(path).map_err(|e| io_error(path, e))?;
    fsync_dir(dir)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_atomic_write_replaces_the_file_whole() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(fs::read(&p).unwrap(), b"two");
        let e = write_atomic(&dir.path().join("missing/x"), b"")
            .unwrap_err()
            .to_string();
        assert!(e.contains("missing/x") || e.contains("x"), "{e}");
        assert!(!e.contains(&dir.path().display().to_string()), "{e}");
    }
}

//! Session ids that stay unique across restarts of a server on the same data directory: the
//! counter lives in `DATA/session-ids` (written atomically before an id is handed out), and
//! at start it also moves past every session id its recordings name. Without it the first
//! session after a restart was `s1` again, and a client holding an old id silently read
//! someone else's new session.

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, PoisonError};

use crate::base::error::{ApiError, ApiResult};

/// File of the counter in the data directory: the next session number, as text.
pub const COUNTER_FILE: &str = "session-ids";

/// The source of session ids.
#[derive(Debug)]
pub struct SessionIds {
    path: PathBuf,
    next: Mutex<u64>,
}

/// The number of a session id `s{n}` (also the prefix of a recording id `s{n}-{ms}`).
fn number(id: &str) -> Option<u64> {
    id.strip_prefix('s')?.split('-').next()?.parse().ok()
}

impl SessionIds {
    /// Opens the counter of `data_dir`, past every id recorded under `data_dir/recordings`.
    pub fn open(data_dir: &Path) -> ApiResult<Self> {
        fs::create_dir_all(data_dir)
            .map_err(|e| ApiError::Internal(format!("data directory {}: {e}", data_dir.display())))?;
        let path = data_dir.join(COUNTER_FILE);
        let stored = fs::read_to_string(&path)
            .ok()
            .and_then(|t| t.trim().parse::<u64>().ok());
        let recorded = fs::read_dir(data_dir.join("recordings"))
            .into_iter()
            .flatten()
            .filter_map(|e| e.ok()?.file_name().into_string().ok())
            .filter_map(|name| number(&name))
            .max()
            .map_or(0, |n| n + 1);
        let next = stored.unwrap_or(1).max(recorded).max(1);
        Ok(Self {
            path,
            next: Mutex::new(next),
        })
    }

    /// A new id `s{n}`; the counter on disk moves past it first.
    pub fn next(&self) -> ApiResult<String> {
        let mut next = self.next.lock().unwrap_or_else(PoisonError::into_inner);
        let n = *next;
        super::files::write_atomic(&self.path, (n + 1).to_string().as_bytes())?;
        *next = n + 1;
        Ok(format!("s{n}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_continue_after_a_restart_and_past_recordings() {
        let dir = tempfile::tempdir().unwrap();
        let ids = SessionIds::open(dir.path()).unwrap();
        assert_eq!(ids.next().unwrap(), "s1");
        assert_eq!(ids.next().unwrap(), "s2");
        drop(ids);
        let ids = SessionIds::open(dir.path()).unwrap();
        assert_eq!(ids.next().unwrap(), "s3");
        // A lost counter: the recordings still tell which ids were used.
        fs::remove_file(dir.path().join(COUNTER_FILE)).unwrap();
        fs::create_dir_all(dir.path().join("recordings/s41-1700000000000")).unwrap();
        let ids = SessionIds::open(dir.path()).unwrap();
        assert_eq!(ids.next().unwrap(), "s42");
    }
}

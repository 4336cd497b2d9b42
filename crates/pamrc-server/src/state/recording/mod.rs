//! Recordings: every step of a session as a row of Apache Parquet, plus a JSON manifest, in
//! the data directory (`DATA/recordings/{id}/`).
//!
//! Crash safety: rows are written as part files `parts/part-NNNNN.parquet`, each a complete
//! Parquet file (written to a temporary name, fsynced, renamed, directory fsynced) at least
//! every [`FLUSH_INTERVAL`]; a crash loses at most the rows of the unflushed interval, never
//! a finished part. The manifest says `recording`, `complete` or `interrupted` with the
//! reason (the data directory filled up: the writer keeps [`RESERVE_BYTES`] free for that
//! manifest; or a server found a `recording` manifest at start). Readers take the `parts/` directory
//! (`pandas.read_parquet(".../parts")`, pyarrow and polars read it as one dataset);
//! [`RecordingStore::export`] merges the parts into one file.
//!
//! One row per step: `n`, `t_s`, `phase`, `phase_kind`, `closed`, then per rig
//! `u_mpa[r]`, `load_n[r]`, per output `y_hat[k]`, `target[k]` (null when absent), then
//! every sensor sub-sample of every rig, `{rig}.{sensor}[k]`.

//!
//! # Layout
//!
//! - `format`: the rows, their columns and schema, the manifest.
//! - `catalog`: the recordings of a data directory ([`RecordingStore`]): open (marking
//!   unfinished ones interrupted), list, describe, read, scan, export, delete, retention.
//! - `writer`: a live recording ([`Recorder`]) and its writer thread (parts, flushes, the
//!   disk-full reserve).
//! - `replay`: the steps of a recording read back as `StepEvent`s.

mod catalog;
mod format;
mod replay;
mod writer;

use std::fs;
use std::path::Path;
use std::time::Duration;

use crate::base::error::{ApiError, ApiResult};

pub use catalog::{not_found, stream_file, RecordingStore};
pub use format::{Layout, Manifest, ReadoutRow, Row, Status};
pub use replay::ReplayCursor;
pub use writer::Recorder;

/// Rows are flushed to a new part at least this often.
pub const FLUSH_INTERVAL: Duration = Duration::from_secs(1);
/// A part is also flushed when it holds this many rows.
pub const MAX_ROWS_PER_PART: usize = 100_000;
/// Rows in flight between a session and its recorder; a full queue blocks the session (rows
/// are never dropped).
pub const QUEUE_ROWS: usize = 8192;
/// Bytes kept free for the manifest of each live recording (a file `reserve` beside it,
/// removed before the manifest is rewritten after a write failed): when the disk fills,
/// the manifest can still say `interrupted` and why.
pub const RESERVE_BYTES: usize = 64 << 10;
/// Rows per batch when a recording is read for analysis or export (memory per batch, not
/// per recording).
pub const READ_BATCH_ROWS: usize = 8192;
/// The reserve file of a recording.
pub(super) const RESERVE_FILE: &str = "reserve";

/// Whether an error is the disk being full (ENOSPC, or a quota).
pub(super) fn is_disk_full(message: &str) -> bool {
    message.contains("No space left on device")
        || message.contains("os error 28")
        || message.contains("Disk quota exceeded")
}

/// Bytes of the files under `dir` (not following links).
pub(super) fn dir_bytes(dir: &Path) -> u64 {
    let Ok(entries) = fs::read_dir(dir) else { return 0 };
    entries
        .filter_map(|e| e.ok())
        .map(|e| match e.metadata() {
            Ok(m) if m.is_dir() => dir_bytes(&e.path()),
            Ok(m) => m.len(),
            Err(_) => 0,
        })
        .sum()
}

/// INTERNAL: `e` happened on recording file `path` (shown from the `recordings` directory
/// on, never the server's own path).
pub(super) fn io(path: &Path, e: impl std::fmt::Display) -> ApiError {
    ApiError::Internal(format!(
        "recording file {}: {}",
        crate::base::redact::shown(path),
        crate::base::redact::scrub_paths(&e.to_string())
    ))
}

/// Makes the entries of `dir` durable.
pub(super) fn fsync_dir(dir: &Path) -> ApiResult<()> {
    fs::File::open(dir).and_then(|f| f.sync_all()).map_err(|e| io(dir, e))
}

/// The client that recorded `m` (its session's owner).
pub(super) fn owner_of(m: &Manifest) -> String {
    if !m.owner.is_empty() {
        return m.owner.clone();
    }
    m.session
        .get("owner")
        .and_then(serde_json::Value::as_str)
        .unwrap_or_default()
        .to_string()
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use arrow_array::{BooleanArray, Float64Array};
    use pamrc_core::cancel::Cancel;
    use pamrc_proto::v1;

    use super::*;

    fn layout() -> Layout {
        Layout {
            rigs: vec!["sim-0".into()],
            sensors: vec![vec!["pressure".into(), "length".into()]],
            subsamples: vec![2],
            outputs: 1,
        }
    }

    fn row(n: u64) -> Row {
        Row {
            n,
            t_s: n as f64 * 0.1,
            phase: Arc::from("collect"),
            phase_kind: "collect",
            closed: false,
            u_mpa: vec![0.3],
            load_n: vec![100.0],
            y_hat: vec![None],
            target: vec![Some(0.31)],
            samples: vec![vec![0.3, 100.0, 0.31, 100.1]],
        }
    }

    #[test]
    fn rows_round_trip_and_unfinished_recordings_are_marked_interrupted() {
        let dir = tempfile::tempdir().unwrap();
        let store = RecordingStore::open(dir.path()).unwrap();
        let rec = store.start("s1", layout(), serde_json::json!({})).unwrap();
        let id = rec.id().to_string();
        for n in 0..10 {
            rec.record(row(n)).unwrap();
        }
        rec.finish().unwrap();
        let info = store.describe(&id).unwrap();
        assert_eq!(info.rows, 10);
        assert_eq!(info.status, v1::RecordingStatus::Complete as i32);
        assert_eq!(info.columns.len(), 5 + 2 + 2 + 4);
        let (_, batches) = store.read(&id).unwrap();
        assert_eq!(batches.iter().map(|b| b.num_rows()).sum::<usize>(), 10);
        let bytes = store.export(&id).unwrap();
        assert_eq!(&bytes[..4], b"PAR1");

        // A manifest left `recording` (a crash) becomes `interrupted` at the next open.
        let mut m = store.manifest(&id).unwrap();
        m.status = Status::Recording;
        store.write_manifest(&m).unwrap();
        let store = RecordingStore::open(dir.path()).unwrap();
        let info = store.describe(&id).unwrap();
        assert_eq!(info.status, v1::RecordingStatus::Interrupted as i32);
        assert_eq!(info.rows, 10);
        assert!(store.describe("nope").is_err());
        assert!(store.describe("../etc").is_err());
        assert!(info.path.is_empty(), "no server path in a response");
        assert_eq!(
            crate::base::redact::shown(Path::new("/srv/data/recordings/s1-2/parts/p")),
            "recordings/s1-2/parts/p"
        );
    }

    #[test]
    fn a_scan_gives_the_columns_in_the_order_asked() {
        use arrow_array::Array;
        let dir = tempfile::tempdir().unwrap();
        let store = RecordingStore::open(dir.path()).unwrap();
        let rec = store.start("s1", layout(), serde_json::json!({})).unwrap();
        let id = rec.id().to_string();
        for n in 0..3 {
            rec.record(row(n)).unwrap();
        }
        rec.finish().unwrap();
        // Not the file's order (u_mpa[0] comes before load_n[0] there), and one twice.
        let asked: Vec<String> = ["closed", "load_n[0]", "u_mpa[0]", "load_n[0]"]
            .map(String::from)
            .into();
        let mut seen = 0;
        store
            .scan(&id, &asked, &Cancel::default(), |b| {
                assert_eq!(b.num_columns(), 4);
                assert!(b.column(0).as_any().downcast_ref::<BooleanArray>().is_some());
                let f = |k: usize| b.column(k).as_any().downcast_ref::<Float64Array>().unwrap().value(0);
                assert_eq!((f(1), f(2), f(3)), (100.0, 0.3, 100.0));
                seen += b.num_rows();
                Ok(())
            })
            .unwrap();
        assert_eq!(seen, 3);
    }
}
